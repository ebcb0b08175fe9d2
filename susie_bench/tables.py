"""The CALVIN table (``susie-bench table``): our runs beside the SuSIE paper's Table 1.

Rows are methods, columns the success rate with 1..5 instructions in a row and the average
length (expected number of instructions completed in a row, 0..5).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from susie_bench.evaluation.rundir import RESULTS_FILE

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


RESULT_KEYS = ("agent", "complete", "num_chains", "num_chains_scored", "chain_sr", "avg_seq_len", "instructions")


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
    missing = [key for key in RESULT_KEYS if not isinstance(results, dict) or key not in results]
    if missing:
        raise ValueError(f"{path} is not a results file of susie-bench run (it lacks {', '.join(missing)})")
    return path, results


def results_row(path: str | os.PathLike) -> TableRow:
    """A row from a ``results.json`` (or a run directory holding one)."""
    path, results = read_results(path)
    if results.get("avg_seq_len") is None:
        raise ValueError(f"{path} has no finished chains yet")
    method = results["agent"]["name"]
    if not results["complete"]:
        method += f" (partial: {results['num_chains_scored']}/{results['num_chains']} chains)"
    scene = results.get("scene")
    evaluation = f"calvin-{scene}" if scene else results["env"]
    if results["instructions"]["set"] != "eval":
        evaluation += f", {results['instructions']['set']} instructions"
    rates = tuple(results["chain_sr"][str(i)] for i in range(1, len(results["chain_sr"]) + 1))
    versions = results.get("versions")
    mujoco = versions.get("mujoco") if isinstance(versions, dict) else None
    return TableRow(method, "ours", evaluation, results["num_chains_scored"], rates, results["avg_seq_len"],
                    mujoco=mujoco, path=str(path))


def simulator_note(rows: Sequence[TableRow], *, paths: bool = False) -> str | None:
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
    return [row.method, row.source, row.evaluation, str(row.num_chains), *(f"{r:.2f}" for r in row.rates), avg]


HEADER = ["Method", "Source", "Eval", "Chains", "1", "2", "3", "4", "5", "Avg. Len."]


def markdown_table(rows: Sequence[TableRow]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(["---"] * 4 + ["---:"] * 6) + "|"]
    lines += ["| " + " | ".join(_cells(row)) + " |" for row in rows]
    notes = _notes(rows)
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)


def _notes(rows: Sequence[TableRow]) -> list[str]:
    notes = [FOOTNOTE] if any(row.source == PAPER_SOURCE for row in rows) else []
    note = simulator_note(rows)
    return notes + ([note] if note else [])


def _latex_escape(text: str) -> str:
    for char, escaped in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"),
                          ("#", r"\#"), ("$", r"\$"), ("{", r"\{"), ("}", r"\}")):
        text = text.replace(char, escaped)
    return text.replace("→", r"$\rightarrow$").replace(DERIVED_MARK, r"$^\dagger$")


def latex_table(rows: Sequence[TableRow]) -> str:
    """A booktabs ``tabular``; ours first, a rule, then the paper's rows."""
    lines = [
        r"\begin{tabular}{llllrrrrrr}",
        r"\toprule",
        r"Method & Source & Eval & Chains & \multicolumn{5}{c}{Tasks completed in a row} & Avg. Len. \\",
        r" & & & & 1 & 2 & 3 & 4 & 5 & \\",
        r"\midrule",
    ]
    previous_source = None
    for row in rows:
        if previous_source is not None and row.source != previous_source:
            lines.append(r"\midrule")
        lines.append(" & ".join(_latex_escape(cell) for cell in _cells(row)) + r" \\")
        previous_source = row.source
    lines += [r"\bottomrule", r"\end{tabular}"]
    lines += ["% " + note for note in _notes(rows)]
    return "\n".join(lines)


def calvin_table(results_paths: Sequence[str | os.PathLike], include_paper: bool = True) -> list[TableRow]:
    rows = [results_row(path) for path in results_paths]
    return rows + (paper_rows() if include_paper else [])
