"""What the study scripts share: run a step's command with its output in the study's log, find
what earlier steps left, and draw what they measured."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from susie_bench.files import atomic_path


def run(command: list[str], log: Path) -> None:
    """Run ``command``, its output appended to ``log``; exit with its status if it fails (each
    step resumes, so rerunning the script after fixing the cause picks up there)."""
    print(f"$ {shlex.join(command)}", flush=True)
    with open(log, "a") as out:
        out.write(f"$ {shlex.join(command)}\n")
        out.flush()
        status = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT).returncode
    if status:
        sys.exit(f"error: exit status {status}; see {log}")


def complete(results: Path) -> bool:
    """Whether ``results`` (a ``susie-bench run``'s results.json) exists and is of a finished run."""
    return results.exists() and bool(json.loads(results.read_text()).get("complete"))


def final_model(run_dir: Path, steps: int) -> Path:
    """The model directory of a training run's checkpoint at ``steps``."""
    return run_dir / "checkpoints" / f"{steps:07d}" / "model"


def export(model: Path, dest: Path, log: Path) -> Path:
    """``dest``: the trained ``model`` as it ships (``susie-bench export``, fp16), exported unless
    ``dest`` already is its copy (its meta.json names ``model`` as where it came from)."""
    meta = dest / "meta.json"
    if not (meta.is_file() and json.loads(meta.read_text()).get("exported_from") == str(model.resolve())):
        run(["susie-bench", "export", str(model), str(dest)], log)
    return dest


def task_table(columns: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """Successes / attempts per task (rows) of runs (columns: a label and the run's ``task_info``)."""
    tasks = sorted({task for _, per_task in columns for task in per_task})
    lines = ["| task | " + " | ".join(label for label, _ in columns) + " |", "|---|" + "---:|" * len(columns)]
    for task in tasks:
        cells = [f"{t['success']}/{t['total']}" if (t := per_task.get(task)) else "" for _, per_task in columns]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(path: Path, curves: Mapping[str, Sequence[tuple[float, float, float, float]]], ylabel: str) -> bool:
    """``path`` (a PNG): each curve's (samples seen, score, 95% low, high) points with error bars,
    one line per label; nothing is written (False) when no curve has a point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    drawn = {label: sorted(points) for label, points in curves.items() if points}
    if not drawn:
        return False
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    for label, points in drawn.items():
        samples, score, low, high = map(list, zip(*points))
        ax.errorbar(samples, score, yerr=[[s - lo for s, lo in zip(score, low)], [hi - s for s, hi in zip(score, high)]],
                    marker="o", ms=3, capsize=2, label=label)
    ax.set_xlabel("training samples seen")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return True


def samples_to_reach(points: Sequence[tuple[float, float]], target: float) -> tuple[float, float, float | None]:
    """The least-squares line score = a + b ln(samples) through ``points`` (samples, score) and
    the samples at which it reaches ``target``: (a, b, samples), samples None when the line does
    not rise. An extrapolation of a noisy curve: an order of magnitude, not a promise."""
    import numpy as np

    x, y = np.log([p[0] for p in points]), np.array([p[1] for p in points])
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b), float(np.exp((target - a) / b)) if b > 0 else None
