"""The CALVIN tables (``susie-bench table``): our runs beside the SuSIE paper's Tables 1 and 3.

Table 1 (chained runs): rows are methods, columns the success rate with 1..5 instructions in a
row and the average length (expected number of instructions completed in a row, 0..5), with
our rows' 95% interval of it (a seeded bootstrap over the run's chains, from its chains.jsonl).
Table 3 (single-task runs, CALVIN part): rows are methods, columns the success rate per task
(slider, lightbulb, drawer, LED) and their average.

A row of ours is labelled by its agent's name and the options it was run with
(``--agent-kwarg``: for ``susie`` its subgoal model, policy and sampler settings, which together
make the method), so two runs of one agent with other settings get two labels. Options that
only say where it runs (``threads``, ``device``) are listed under the table instead.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from susie_bench.evaluation.metrics import intervals
from susie_bench.evaluation.protocols import SINGLE_TASK_EP_LEN, TABLE_3_TASKS
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE

# SuSIE (Black et al., ICLR 2024), Table 1: CALVIN ABC -> D, 100 chains (UniPi rows: 25).
PAPER_TABLE_1: tuple[tuple[str, tuple[float, ...], int], ...] = (
    ("HULC", (0.43, 0.14, 0.04, 0.01, 0.00), 100),
    ("MCIL", (0.20, 0.00, 0.00, 0.00, 0.00), 100),
    ("MdetrLC", (0.69, 0.38, 0.20, 0.07, 0.04), 100),
    ("AugLC", (0.69, 0.43, 0.22, 0.09, 0.05), 100),
    ("LCBC", (0.67, 0.31, 0.17, 0.10, 0.06), 100),
    ("UniPi (HiP)", (0.08, 0.04, 0.00, 0.00, 0.00), 25),
    ("UniPi (Ours)", (0.56, 0.16, 0.08, 0.08, 0.04), 25),
    ("SuSIE", (0.87, 0.69, 0.49, 0.38, 0.26), 100),
)
PAPER_SOURCE = "paper"
PAPER_EVAL = "ABC→D"
DERIVED_MARK = "†"
FOOTNOTE = (
    f"Paper rows: SuSIE paper, Table 1 (paper-reported rates). {DERIVED_MARK} Average length "
    "derived as the sum of the five rates (the paper reports the rates only)."
)


# SuSIE, Table 3 (CALVIN part): Oracle GCBC (given the true final goal image) vs SuSIE, success
# per task with 144 steps per episode, and the average the paper reports.
PAPER_TABLE_3: tuple[tuple[str, Mapping[str, float], float], ...] = (
    ("Oracle GCBC", {"move_slider_left": 0.52, "turn_on_lightbulb": 0.74, "open_drawer": 1.00, "turn_on_led": 0.36},
     0.66),
    ("SuSIE", {"move_slider_left": 0.86, "turn_on_lightbulb": 0.96, "open_drawer": 0.98, "turn_on_led": 1.00}, 0.95),
)
PAPER_TABLE_3_EVAL = "CALVIN"
# The paper's column names for CALVIN's tasks.
TABLE_3_COLUMNS = {"move_slider_left": "Slider", "turn_on_lightbulb": "Lightbulb", "open_drawer": "Drawer",
                   "turn_on_led": "LED"}
OWN_TASKS_MARK = "‡"
TABLE_3_FOOTNOTE = (
    "Paper rows: SuSIE paper, Table 3, CALVIN part (paper-reported success rates, "
    f"{SINGLE_TASK_EP_LEN} steps per episode)."
)
TABLE_3_COLUMNS_NOTE = ", ".join(f"{label} = {task}" for task, label in TABLE_3_COLUMNS.items()) + " (CALVIN's tasks)."
OWN_TASKS_NOTE = f"{OWN_TASKS_MARK} Average over the row's own tasks, not Table 3's four."

PROTOCOL_CHAINS, PROTOCOL_SINGLE_TASK = "chains", "single-task"
COMMON_RESULT_KEYS = ("agent", "complete", "instructions")
RESULT_KEYS = (*COMMON_RESULT_KEYS, "num_chains", "num_chains_scored", "chain_sr", "avg_seq_len")
SINGLE_TASK_RESULT_KEYS = (*COMMON_RESULT_KEYS, "tasks", "episodes_per_task", "num_episodes", "num_episodes_scored",
                           "ep_len", "success_rates", "average_success_rate")
KEYS_BY_PROTOCOL = {PROTOCOL_CHAINS: RESULT_KEYS, PROTOCOL_SINGLE_TASK: SINGLE_TASK_RESULT_KEYS}


@dataclass(frozen=True)
class TableRow:
    method: str
    source: str  # "paper" (reported in the SuSIE paper) or "ours" (a results.json)
    evaluation: str  # which env the chains ran on
    num_chains: int
    rates: tuple[float, ...]  # success with 1..5 instructions in a row
    avg_len: float
    avg_len_derived: bool = False
    mujoco: str | None = None  # the simulator version a results.json was made with
    path: str | None = None  # the results.json it came from
    options: str | None = None  # the agent's runtime options (RUNTIME_OPTIONS), "key=value, ..."
    avg_len_interval: tuple[float, float] | None = None  # 95%, over the run's chains


def paper_rows() -> list[TableRow]:
    return [
        TableRow(method, PAPER_SOURCE, PAPER_EVAL, chains, rates, sum(rates), avg_len_derived=True)
        for method, rates, chains in PAPER_TABLE_1
    ]


def read_results(path: str | os.PathLike) -> tuple[Path, dict]:
    """The path and content of a ``results.json`` (or of the one in a run directory); ValueError
    naming the path when it is missing, unreadable or not a results file of ``susie-bench run``."""
    path = Path(path)
    if path.is_dir():
        if not (path / RESULTS_FILE).is_file():
            raise ValueError(f"{path} is a directory without a {RESULTS_FILE} (not a run directory)")
        path = path / RESULTS_FILE
    elif not path.exists():
        raise ValueError(f"{path} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read {path}: {getattr(e, 'strerror', None) or e}") from None
    try:
        results = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is {'empty' if not text.strip() else f'not valid JSON ({e})'}") from None
    protocol = results.get("protocol", PROTOCOL_CHAINS) if isinstance(results, dict) else None
    if isinstance(results, dict) and protocol not in KEYS_BY_PROTOCOL:
        raise ValueError(f"{path} is a run of the unknown protocol {protocol!r}")
    expected = KEYS_BY_PROTOCOL.get(protocol, RESULT_KEYS)
    missing = [key for key in expected if not isinstance(results, dict) or key not in results]
    if missing:
        raise ValueError(f"{path} is not a results file of susie-bench run (it lacks {', '.join(missing)})")
    return path, results


def results_protocol(results: Mapping) -> str:
    """"chains" or "single-task"; results files from before protocols existed are chained runs."""
    return results.get("protocol", PROTOCOL_CHAINS)


# Agent options that choose where a run executes, not what it computes: not part of a row's label.
RUNTIME_OPTIONS = ("threads", "device")


def agent_options(results: Mapping, runtime: bool) -> str | None:
    """``"key=value, ..."`` of the agent's constructor arguments in a results.json, the runtime
    ones (:data:`RUNTIME_OPTIONS`) or the others (None: none); paths shortened to their last
    four parts."""
    kwargs = results.get("agent", {}).get("kwargs") or {}
    if not isinstance(kwargs, Mapping):
        return None
    kwargs = {key: value for key, value in kwargs.items() if (key in RUNTIME_OPTIONS) == runtime}
    if not kwargs:
        return None

    def short(value) -> str:
        text = str(value)
        parts = Path(text).parts
        return str(Path(*parts[-4:])) if "/" in text and len(parts) > 4 else text

    return ", ".join(f"{key}={short(value)}" for key, value in sorted(kwargs.items()))


def method_label(results: Mapping) -> str:
    """A row's label: the agent's name and the options that make its method."""
    options = agent_options(results, runtime=False)
    return results["agent"]["name"] + (f" ({options})" if options else "")


def _options_notes(rows: Sequence) -> list[str]:
    """One note per distinct method and runtime options (rows that differ in their evaluation
    only, such as the phrasings, share it)."""
    return list(dict.fromkeys(f"{row.method}: {row.options}." for row in rows
                              if row.source != PAPER_SOURCE and row.options))


def _mujoco_version(results: Mapping) -> str | None:
    versions = results.get("versions")
    return versions.get("mujoco") if isinstance(versions, dict) else None


def results_row(path: str | os.PathLike) -> TableRow:
    """A Table 1 row from a chained run's ``results.json`` (or a run directory holding one)."""
    path, results = read_results(path)
    if results_protocol(results) != PROTOCOL_CHAINS:
        raise ValueError(f"{path} is a {results_protocol(results)} run: its row belongs in Table 3")
    if results.get("avg_seq_len") is None:
        raise ValueError(f"{path} has no finished chains yet")
    method = method_label(results)
    if not results["complete"]:
        method += f" (partial: {results['num_chains_scored']}/{results['num_chains']} chains)"
    evaluation = _evaluation(results)
    rates = tuple(results["chain_sr"][str(i)] for i in range(1, len(results["chain_sr"]) + 1))
    return TableRow(method, "ours", evaluation, results["num_chains_scored"], rates, results["avg_seq_len"],
                    mujoco=_mujoco_version(results), path=str(path), options=agent_options(results, runtime=True),
                    avg_len_interval=_avg_len_interval(path.parent / CHAINS_FILE, len(rates)))


def _avg_len_interval(chains: Path, chain_length: int) -> tuple[float, float] | None:
    """The 95% interval of the average length over the chains recorded in ``chains`` (None
    without the file); only whole lines count, as the harness reads them."""
    try:
        text = chains.read_text(encoding="utf-8")
    except OSError:
        return None
    try:
        records = [json.loads(line) for line in text[:text.rfind("\n") + 1].splitlines()]
    except json.JSONDecodeError as e:
        raise ValueError(f"{chains} is not valid JSON lines ({e})") from None
    return intervals(records, chain_length)["avg_seq_len"]


def _evaluation(results: Mapping) -> str:
    scene = results.get("scene")
    evaluation = f"calvin-{scene}" if scene else results["env"]
    if results["instructions"]["set"] != "eval":
        evaluation += f", {results['instructions']['set']} instructions"
    return evaluation


def simulator_note(rows: Sequence[TableRow | SingleTaskRow], *, paths: bool = False) -> str | None:
    """A warning when our rows were made with different MuJoCo versions (None when they agree).

    Physics changes between MuJoCo releases, so such rows compare the simulators as well as the
    agents. Rows whose results.json records no version are left out of the comparison.
    """
    ours = [row for row in rows if row.source != PAPER_SOURCE and row.mujoco is not None]
    if len({row.mujoco for row in ours}) < 2:
        return None
    made = "; ".join(f"{row.path if paths else row.method}: {row.mujoco}" for row in ours)
    return (f"Warning: these results were made with different MuJoCo versions ({made}); "
            "the physics differs between versions, so their numbers do not compare like for like.")


def _cells(row: TableRow) -> list[str]:
    avg = f"{row.avg_len:.2f}" + (DERIVED_MARK if row.avg_len_derived else "")
    interval = "{:.2f}–{:.2f}".format(*row.avg_len_interval) if row.avg_len_interval else ""
    return [row.method, row.source, row.evaluation, str(row.num_chains), *(f"{r:.2f}" for r in row.rates), avg,
            interval]


HEADER = ["Method", "Source", "Eval", "Chains", "1", "2", "3", "4", "5", "Avg. Len.", "95% CI"]


def markdown_table(rows: Sequence[TableRow]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(["---"] * 4 + ["---:"] * 7) + "|"]
    lines += ["| " + " | ".join(_cells(row)) + " |" for row in rows]
    notes = _notes(rows)
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)


def _notes(rows: Sequence[TableRow]) -> list[str]:
    notes = [FOOTNOTE] if any(row.source == PAPER_SOURCE for row in rows) else []
    note = simulator_note(rows)
    return notes + _options_notes(rows) + ([note] if note else [])


def _latex_escape(text: str) -> str:
    for char, escaped in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"),
                          ("#", r"\#"), ("$", r"\$"), ("{", r"\{"), ("}", r"\}")):
        text = text.replace(char, escaped)
    return (text.replace("→", r"$\rightarrow$").replace(DERIVED_MARK, r"$^\dagger$")
            .replace(OWN_TASKS_MARK, r"$^\ddagger$").replace("–", "--"))


def _latex_body(rows: Sequence, cells) -> list[str]:
    """One LaTeX line per row (``cells(row)``), a rule wherever the source changes, the closing rules."""
    lines, previous_source = [], None
    for row in rows:
        if previous_source is not None and row.source != previous_source:
            lines.append(r"\midrule")
        lines.append(" & ".join(_latex_escape(cell) for cell in cells(row)) + r" \\")
        previous_source = row.source
    return lines + [r"\bottomrule", r"\end{tabular}"]


def latex_table(rows: Sequence[TableRow]) -> str:
    """A booktabs ``tabular``; ours first, a rule, then the paper's rows."""
    lines = [
        r"\begin{tabular}{llllrrrrrrr}",
        r"\toprule",
        r"Method & Source & Eval & Chains & \multicolumn{5}{c}{Tasks completed in a row} & Avg. Len. & 95\% CI \\",
        r" & & & & 1 & 2 & 3 & 4 & 5 & & \\",
        r"\midrule",
    ]
    lines += _latex_body(rows, _cells)
    lines += ["% " + note for note in _notes(rows)]
    return "\n".join(lines)


def calvin_table(results_paths: Sequence[str | os.PathLike], include_paper: bool = True) -> list[TableRow]:
    rows = [results_row(path) for path in results_paths]
    return rows + (paper_rows() if include_paper else [])


# -- Table 3: single-task runs ---------------------------------------------------------------------
@dataclass(frozen=True)
class SingleTaskRow:
    method: str
    source: str  # "paper" or "ours"
    evaluation: str
    episodes: int | None  # per task (None: not given)
    ep_len: int  # steps per episode
    rates: Mapping[str, float | None]  # task -> success rate, in the run's task order
    average: float | None  # the mean of the per-task rates (None: a task has no episode yet)
    mujoco: str | None = None
    path: str | None = None
    options: str | None = None

    @property
    def own_tasks(self) -> bool:
        """Whether the row's tasks are not Table 3's four (its average is then not the paper's)."""
        return set(self.rates) != set(TABLE_3_TASKS)


def paper_table_3_rows() -> list[SingleTaskRow]:
    return [
        SingleTaskRow(method, PAPER_SOURCE, PAPER_TABLE_3_EVAL, None, SINGLE_TASK_EP_LEN, dict(rates), average)
        for method, rates, average in PAPER_TABLE_3
    ]


def single_task_row(path: str | os.PathLike) -> SingleTaskRow:
    """A Table 3 row from a single-task run's ``results.json`` (or a run directory holding one)."""
    path, results = read_results(path)
    if results_protocol(results) != PROTOCOL_SINGLE_TASK:
        raise ValueError(f"{path} is a {results_protocol(results)} run: its row belongs in Table 1")
    if not results["num_episodes_scored"]:
        raise ValueError(f"{path} has no finished episodes yet")
    method = method_label(results)
    if not results["complete"]:
        method += f" (partial: {results['num_episodes_scored']}/{results['num_episodes']} episodes)"
    rates = {task: results["success_rates"].get(task) for task in results["tasks"]}
    return SingleTaskRow(method, "ours", _evaluation(results), results["episodes_per_task"], results["ep_len"],
                         rates, results["average_success_rate"], mujoco=_mujoco_version(results), path=str(path),
                         options=agent_options(results, runtime=True))


def table_3_columns(rows: Sequence[SingleTaskRow]) -> list[str]:
    """The tasks to show: Table 3's in the paper's order, then any other task of our rows."""
    present = [task for row in rows for task in row.rates]
    return [task for task in TABLE_3_TASKS if task in present] + [
        task for task in dict.fromkeys(present) if task not in TABLE_3_TASKS
    ]


def _rate(rate: float | None) -> str:
    return "–" if rate is None else f"{rate:.2f}"


def _table_3_cells(row: SingleTaskRow, columns: Sequence[str]) -> list[str]:
    episodes = "–" if row.episodes is None else str(row.episodes)
    average = _rate(row.average) + (OWN_TASKS_MARK if row.own_tasks and row.average is not None else "")
    return [row.method, row.source, row.evaluation, episodes, str(row.ep_len),
            *(_rate(row.rates.get(task)) for task in columns), average]


def _table_3_header(columns: Sequence[str]) -> list[str]:
    return ["Method", "Source", "Eval", "Episodes", "Steps", *(TABLE_3_COLUMNS.get(t, t) for t in columns), "Avg."]


def _table_3_notes(rows: Sequence[SingleTaskRow], columns: Sequence[str]) -> list[str]:
    notes = [TABLE_3_FOOTNOTE] if any(row.source == PAPER_SOURCE for row in rows) else []
    if any(task in TABLE_3_COLUMNS for task in columns):
        notes.append(TABLE_3_COLUMNS_NOTE)
    if any(row.own_tasks for row in rows):
        notes.append(OWN_TASKS_NOTE)
    note = simulator_note(rows)
    return notes + _options_notes(rows) + ([note] if note else [])


def markdown_table_3(rows: Sequence[SingleTaskRow]) -> str:
    columns = table_3_columns(rows)
    header = _table_3_header(columns)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * (len(header) - 3)) + "|"]
    lines += ["| " + " | ".join(_table_3_cells(row, columns)) + " |" for row in rows]
    notes = _table_3_notes(rows, columns)
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)


def latex_table_3(rows: Sequence[SingleTaskRow]) -> str:
    """A booktabs ``tabular`` like Table 1's: ours first, a rule, then the paper's rows."""
    columns = table_3_columns(rows)
    task_labels = " & ".join(_latex_escape(TABLE_3_COLUMNS.get(task, task)) for task in columns)
    lines = [
        r"\begin{tabular}{lllrr" + "r" * len(columns) + "r}",
        r"\toprule",
        rf"Method & Source & Eval & Episodes & Steps & \multicolumn{{{len(columns)}}}{{c}}{{Success rate per task}}"
        r" & Avg. \\",
        rf" & & & & & {task_labels} & \\",
        r"\midrule",
    ]
    lines += _latex_body(rows, lambda row: _table_3_cells(row, columns))
    lines += ["% " + note for note in _table_3_notes(rows, columns)]
    return "\n".join(lines)


def table_3(results_paths: Sequence[str | os.PathLike], include_paper: bool = True) -> list[SingleTaskRow]:
    rows = [single_task_row(path) for path in results_paths]
    return rows + (paper_table_3_rows() if include_paper else [])


def split_by_protocol(results_paths: Sequence[str | os.PathLike]) -> tuple[list, list]:
    """(chained runs, single-task runs) among ``results_paths``, each in the order given."""
    chained, single_task = [], []
    for path in results_paths:
        _, results = read_results(path)
        (single_task if results_protocol(results) == PROTOCOL_SINGLE_TASK else chained).append(path)
    return chained, single_task
