"""Atomic file writes: a reader, or a run killed half way, never sees a partial file.

Everything the package writes that someone may read back (results, manifests, frames,
checkpoints, caches, pictures) goes through :func:`atomic_path`: the content is written to a
temporary name beside the target and renamed onto it, which POSIX makes atomic on one file
system. The helpers below are its common cases.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "", fsync: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` to write a file or fill a directory at; renamed onto
    ``path`` (replacing a file or directory there) when the block ends, removed if it raises.

    ``suffix`` ends the temporary name, for writers that choose a format by extension
    (``".png"``); ``fsync`` flushes a file to disk before the rename (for records whose loss
    would cost a rerun, such as a collection's manifest)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")
    _remove(tmp)  # left by a killed process with the same pid
    try:
        yield tmp
        if fsync and tmp.is_file():
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)  # os.replace needs the name free for a directory
        os.replace(tmp, path)
    finally:
        _remove(tmp)


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove what :func:`atomic_path` left beside ``path`` in processes of this machine that
    are gone (a killed build of a cache many GB in size would otherwise keep its disk); the
    temporaries of live processes stay. Returns what was removed."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp*"):
        pid = tmp.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            _remove(tmp)
            removed.append(tmp)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, fsync: bool = False) -> None:
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str, fsync: bool = False) -> None:
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int | None = 2, sort_keys: bool = False,
                      fsync: bool = True) -> None:
    """``obj`` as JSON (and a final newline), fsynced before the rename by default."""
    write_text_atomic(path, json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n", fsync=fsync)
