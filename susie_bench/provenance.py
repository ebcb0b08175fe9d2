"""Where a result came from: the git revision of the susie_bench checkout that made it."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any


def git_revision() -> dict[str, Any]:
    """HEAD and whether tracked files differ from it, if susie_bench runs from a git checkout."""
    package_root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=package_root, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()

    try:
        # An installed copy inside some other repository (a venv in a checkout) must not
        # report that repository's revision.
        if Path(git("rev-parse", "--show-toplevel")).resolve() != package_root:
            return {"git_revision": None, "git_dirty": None}
        return {
            "git_revision": git("rev-parse", "HEAD"),
            "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        }
    except (OSError, subprocess.SubprocessError):
        return {"git_revision": None, "git_dirty": None}
