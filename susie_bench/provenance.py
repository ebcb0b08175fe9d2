"""Where a result came from: the git revision of the susie_bench checkout that made it, and
digests of the files (sources, model directories) that computed it."""

from __future__ import annotations

import hashlib
import os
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


def tree_sha256(root: str | os.PathLike, suffixes: tuple[str, ...], skip_names: tuple[str, ...] = ()) -> str:
    """sha256 over the files under ``root`` that end in one of ``suffixes`` (except those named
    in ``skip_names``), each with its relative path, in sorted order."""
    root = Path(root)
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file() and path.suffix in suffixes and path.name not in skip_names:
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def model_dir_sha256(path: str | os.PathLike) -> str:
    """A model directory's digest: its configs and weights, what computes its outputs. Not its
    ``meta.json`` (how it was made) or training curves, which a copy may reword or drop."""
    return tree_sha256(path, (".json", ".safetensors"), skip_names=("meta.json",))
