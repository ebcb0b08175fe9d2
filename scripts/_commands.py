"""What the study scripts share: run a step's command with its output in the study's log."""

from __future__ import annotations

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
