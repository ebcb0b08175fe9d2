"""The SuSIE paper's real-world tables (``susie-bench table``), our WidowX runs beside them.

The paper lays these tables out with tasks as rows (grouped by scene, each scene closed by its
average) and methods as columns; so do we, with one column per agent of ours next to the
paper's methods:

* Table 2: LCBC, MOO, UniPi, RT-2-X and SuSIE on all nine tasks;
* Table 3, real-world part: Oracle GCBC (given the true final goal image) and SuSIE;
* Table 4: SuSIE's subgoal model trained on BridgeData only vs BridgeData + Something-Something,
  scenes B and C.

Our columns come from single-task runs of the WidowX scenes (``susie-bench run --env
widowx-A ...``; one ``results.json`` per scene, those of one agent, its options and its trials
per task merged into one column, headed by the agent's name, the notes saying the rest). Each
table holds the columns of our agents that run its methods, and those of agents the paper does
not run (the scripted expert, the random agent, a served or user's policy) as references. A
scene's average is the mean of its tasks' success rates, shown once every task of the scene has
a number. Paper numbers are success over 10 trials per task, as reported (its averages too).
Each of our numbers carries its 95% Wilson interval (an average's over all of its scene's trials
pooled): at 10 trials per task a rate of 0.5 is anything from 0.24 to 0.76, so rankings need
``--episodes 50`` (the protocol's trials 10 to 49 are further placements drawn the same way).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from susie_bench.evaluation.chain_runner import WIDOWX_TASK_SUITE
from susie_bench.evaluation.metrics import wilson_interval
from susie_bench.tables import (PAPER_SOURCE, PROTOCOL_SINGLE_TASK, _latex_escape, method_label, read_results,
                                results_protocol, simulator_note)
from susie_bench.tasks.widowx.tasks import SCENE_NAMES, TASKS, TASKS_BY_NAME, scene_tasks
from susie_bench.tasks.widowx.trials import TRIALS_PER_TASK

_TASK_ORDER = tuple(task.name for task in TASKS)


@dataclass(frozen=True)
class PaperColumn:
    method: str
    rates: Mapping[str, float]  # task -> success rate
    averages: Mapping[str, float]  # scene -> the average the paper reports
    source: str = PAPER_SOURCE


def _column(method: str, values: Sequence[float], averages: Mapping[str, float], tasks=_TASK_ORDER) -> PaperColumn:
    return PaperColumn(method, dict(zip(tasks, values, strict=True)), dict(averages))


# SuSIE (Black et al., ICLR 2024), Table 2: real-world success over 10 trials per task.
PAPER_TABLE_2 = (
    _column("LCBC", (0.9, 0.4, 0.6, 0.1, 0.3, 0.0, 0.0, 0.1, 0.6), {"A": 0.63, "B": 0.20, "C": 0.18}),
    _column("MOO", (0.4, 0.3, 0.7, 0.0, 0.1, 0.0, 0.0, 0.3, 0.1), {"A": 0.47, "B": 0.05, "C": 0.10}),
    _column("UniPi", (0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.1, 0.1), {"A": 0.0, "B": 0.05, "C": 0.05}),
    _column("RT-2-X", (0.3, 0.6, 0.4, 0.0, 0.0, 0.5, 0.9, 0.7, 0.9), {"A": 0.43, "B": 0.00, "C": 0.75}),
    _column("SuSIE", (1.0, 0.9, 0.7, 0.5, 0.5, 0.6, 1.0, 0.9, 1.0), {"A": 0.87, "B": 0.50, "C": 0.88}),
)
# Table 3, real-world part: Oracle GCBC vs SuSIE.
PAPER_TABLE_3_REAL = (
    _column("Oracle GCBC", (0.7, 0.8, 1.0, 0.1, 0.0, 0.7, 1.0, 0.8, 0.6), {"A": 0.83, "B": 0.05, "C": 0.78}),
    _column("SuSIE", (1.0, 0.9, 0.7, 0.5, 0.5, 0.6, 1.0, 0.9, 1.0), {"A": 0.87, "B": 0.50, "C": 0.88}),
)
# Table 4: SuSIE with its subgoal model trained on BridgeData only vs with Something-Something.
_TABLE_4_TASKS = tuple(name for name in _TASK_ORDER if TASKS_BY_NAME[name].scene in ("B", "C"))
PAPER_TABLE_4 = (
    _column("BridgeData only", (0.2, 0.4, 0.7, 0.9, 0.9, 0.7), {"B": 0.30, "C": 0.80}, _TABLE_4_TASKS),
    _column("BridgeData + Smthn-Smthn", (0.5, 0.5, 0.6, 1.0, 0.9, 1.0), {"B": 0.50, "C": 0.88}, _TABLE_4_TASKS),
)


@dataclass(frozen=True)
class RealTable:
    number: str  # "2", "3 (real)", "4"
    title: str
    scenes: tuple[str, ...]
    paper: tuple[PaperColumn, ...]
    agents: frozenset[str]  # our agents that run the table's methods


TABLES = (
    RealTable("2", "real-world success rates", SCENE_NAMES, PAPER_TABLE_2, frozenset({"lcbc", "moo", "unipi", "susie"})),
    RealTable("3 (real)", "vs. GCBC with oracle goals, real-world part", SCENE_NAMES, PAPER_TABLE_3_REAL,
              frozenset({"oracle-gcbc", "susie"})),
    RealTable("4", "BridgeData-only subgoal model", ("B", "C"), PAPER_TABLE_4, frozenset({"susie"})),
)
_TABLED_AGENTS = frozenset().union(*(table.agents for table in TABLES))


def belongs_in(table: RealTable, agent: str) -> bool:
    """Whether our ``agent``'s column is in ``table``: where the paper runs its method (a
    feature-cache variant with its method), and an agent the paper does not run (the scripted
    expert, the random agent, a served or user's policy) in every table, as a reference."""
    method = agent.removeprefix("feature-")
    return method in table.agents or method not in _TABLED_AGENTS


@dataclass
class OurColumn:
    """One agent of ours: its success rate per task, merged over its runs (one per scene) with
    the same options and trials per task."""

    method: str  # the agent and its options
    agent: str
    header: str = ""  # the column's heading: the agent, and what tells its columns apart
    rates: dict[str, float] = field(default_factory=dict)
    trials: dict[str, int] = field(default_factory=dict)  # task -> episodes scored
    steps: dict[str, int] = field(default_factory=dict)  # task -> steps per episode
    paths: dict[str, str] = field(default_factory=dict)  # task -> the results.json it came from
    partial: bool = False
    mujoco: str | None = None
    source: str = "ours"

    successes: dict[str, int] = field(default_factory=dict)  # task -> successful episodes

    @property
    def path(self) -> str:
        return ", ".join(dict.fromkeys(self.paths.values()))

    def average(self, scene: str) -> float | None:
        tasks = scene_tasks(scene)
        if not all(task in self.rates for task in tasks):
            return None
        return sum(self.rates[task] for task in tasks) / len(tasks)

    def interval(self, tasks: Sequence[str]) -> tuple[float, float] | None:
        """The 95% Wilson interval of the success over ``tasks``' trials pooled (None if any
        task has no number)."""
        if not all(task in self.rates for task in tasks):
            return None
        return wilson_interval(sum(self.successes[t] for t in tasks), sum(self.trials[t] for t in tasks))


def is_real_world(results: Mapping) -> bool:
    """Whether a results.json is a run of the WidowX scenes' tasks."""
    return results_protocol(results) == PROTOCOL_SINGLE_TASK and results.get("task_suite") == WIDOWX_TASK_SUITE


def split_real_world(paths: Sequence[str | os.PathLike]) -> tuple[list, list]:
    """(WidowX runs, other runs) among single-task results ``paths``, each in the order given."""
    real, other = [], []
    for path in paths:
        _, results = read_results(path)
        (real if is_real_world(results) else other).append(path)
    return real, other


def our_columns(paths: Sequence[str | os.PathLike]) -> list[OurColumn]:
    """One column per agent, agent arguments and trials per task over the given WidowX runs
    (a 50-trial run beside the protocol's 10); ValueError if two such runs hold the same task."""
    columns: dict[tuple[str, int], OurColumn] = {}
    for path in paths:
        path, results = read_results(path)
        if not is_real_world(results):
            raise ValueError(f"{path} is not a run of the WidowX scenes (susie-bench run --env widowx-A ...)")
        if not results["num_episodes_scored"]:
            raise ValueError(f"{path} has no finished episodes yet")
        label, trials = method_label(results), results["episodes_per_task"]
        column = columns.setdefault((label, trials), OurColumn(label, results["agent"]["name"]))
        for task in results["tasks"]:
            if task not in TASKS_BY_NAME:
                raise ValueError(f"{path} has the task {task!r}, which is not a WidowX task")
            if task in column.paths:
                raise ValueError(f"two runs of {label!r} with {trials} trials per task both hold {task!r}: "
                                 f"{column.paths[task]} and {path}; give one run per scene, agent and trials")
            counts = results["task_info"][task]
            column.paths[task] = str(path)
            if counts["total"]:
                column.rates[task] = counts["success"] / counts["total"]
            column.trials[task], column.successes[task] = counts["total"], counts["success"]
            column.steps[task] = results["ep_len"]
        column.partial = column.partial or not results["complete"]
        versions = results.get("versions")
        column.mujoco = column.mujoco or (versions.get("mujoco") if isinstance(versions, dict) else None)
    _name_headers(columns)
    return list(columns.values())


def _name_headers(columns: Mapping[tuple[str, int], OurColumn]) -> None:
    """Short headings (the notes hold each column's options): the agent's name, its trials per
    task where they are not the protocol's, and a number where that still leaves two alike."""
    for (_, trials), column in columns.items():
        column.header = column.agent + (f", {trials} trials" if trials != TRIALS_PER_TASK else "")
    alike: dict[str, list[OurColumn]] = {}
    for column in columns.values():
        alike.setdefault(column.header, []).append(column)
    for group in (group for group in alike.values() if len(group) > 1):
        for number, column in enumerate(group, 1):
            column.header += f" #{number}"


def _rate(value: float | None, interval: tuple[float, float] | None = None) -> str:
    if value is None:
        return "–"
    return f"{value:.2f}" + (" ({:.2f}–{:.2f})".format(*interval) if interval else "")


def _rows(table: RealTable, ours: Sequence[OurColumn], include_paper: bool) -> tuple[list[str], list[list[str]]]:
    paper = table.paper if include_paper else ()
    header = ["Scene", "Task", *(f"{c.method} (paper)" for c in paper),
              *(c.header + (" (partial)" if c.partial else "") for c in ours)]
    rows = []
    for scene in table.scenes:
        for task in scene_tasks(scene):
            rows.append([scene, TASKS_BY_NAME[task].label, *(_rate(c.rates.get(task)) for c in paper),
                         *(_rate(c.rates.get(task), c.interval([task])) for c in ours)])
        rows.append([scene, "Average", *(_rate(c.averages.get(scene)) for c in paper),
                     *(_rate(c.average(scene), c.interval(scene_tasks(scene))) for c in ours)])
    return header, rows


def _notes(table: RealTable, ours: Sequence[OurColumn], include_paper: bool) -> list[str]:
    notes = []
    if include_paper:
        notes.append(f"Paper columns: SuSIE paper, Table {table.number.split()[0]} (success over 10 real-world "
                     "trials per task, as reported).")
        if any(c.method == "RT-2-X" for c in table.paper):
            notes.append("RT-2-X: the paper's numbers only; a served RT-2-X policy could be run here with "
                         "`susie-bench run --agent remote` (openpi's protocol).")
    if ours:
        notes.append("Ours: success rate (95% Wilson interval; an average's over its scene's trials pooled).")
    for column in ours:
        trials = sorted(set(column.trials.values()))
        steps = sorted(set(column.steps.values()))
        options = f"{column.method}, " if column.method != column.agent else ""
        notes.append(f"{column.header}: {options}{'/'.join(map(str, trials))} trials per task, "
                     f"{'/'.join(map(str, steps))} steps each ({column.path}).")
    note = simulator_note(list(ours))
    return notes + ([note] if note else [])


def markdown(table: RealTable, ours: Sequence[OurColumn], include_paper: bool = True) -> str:
    header, rows = _rows(table, ours, include_paper)
    lines = [f"Table {table.number}: {table.title}", "",
             "| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(header) - 2)) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines + ["", *_notes(table, ours, include_paper)])


def latex(table: RealTable, ours: Sequence[OurColumn], include_paper: bool = True) -> str:
    header, rows = _rows(table, ours, include_paper)
    lines = [f"% Table {table.number}: {table.title}", r"\begin{tabular}{ll" + "c" * (len(header) - 2) + "}",
             r"\toprule", " & ".join(_latex_escape(cell) for cell in header) + r" \\", r"\midrule"]
    for i, row in enumerate(rows):
        if row[1] == "Average":
            lines.append(r"\cmidrule(lr){2-" + str(len(header)) + "}")
        lines.append(" & ".join(_latex_escape(cell) for cell in row) + r" \\")
        if row[1] == "Average" and i + 1 < len(rows):
            lines.append(r"\midrule")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines + ["% " + note for note in _notes(table, ours, include_paper)])


def real_world_tables(paths: Sequence[str | os.PathLike], include_paper: bool = True,
                      formats: Sequence[str] = ("markdown", "latex")) -> list[str]:
    """The rendered tables (each requested format of Table 2, then 3, then 4, each with our
    columns that :func:`belongs_in` it; without the paper's columns, Table 2 alone with every
    column of ours, as the others would repeat it)."""
    ours = our_columns(paths)
    render = {"markdown": markdown, "latex": latex}
    if not include_paper:
        return [render[fmt](TABLES[0], ours, include_paper) for fmt in formats]
    return [render[fmt](table, [c for c in ours if belongs_in(table, c.agent)], include_paper)
            for table in TABLES for fmt in formats]
