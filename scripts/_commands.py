"""What the study scripts share: run a step's command with its output in the study's log, and
find what earlier steps left."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path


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
