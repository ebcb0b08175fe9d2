"""A packed copy of a split for training: one memory-mapped ``.npy`` array per key (torch-free).

Reading a CALVIN split means one zip archive per frame, and a training sample touches several
frames (observation, action chunk, goal). The packed cache stores each key as a single
``(n_frames, ...)`` array in frame order, which the OS pages in on demand:

    <split>/.packed/meta.json        version, fingerprint of the source, keys, shapes
    <split>/.packed/frame_ids.npy    the global frame id of each row
    <split>/.packed/<key>.npy        e.g. rgb_static.npy (n, 200, 200, 3) uint8

It is built once (into a temporary directory, renamed into place when finished, so a killed
build leaves no cache) and rebuilt when the split changes: the fingerprint hashes the index
files and the name, size and modification time of every frame file.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.files import atomic_path, remove_stale_temporaries

logger = logging.getLogger(__name__)

PACK_VERSION = 1
PACK_DIR = ".packed"
PACK_CHUNK = 4096  # rows per task of a parallel build


def fingerprint(ds: CalvinDataset, keys: Sequence[str]) -> str:
    digest = hashlib.sha256(f"pack v{PACK_VERSION} keys={list(keys)}\n".encode())
    for name in (calvin_format.EP_START_END_FILE, calvin_format.SCENE_INFO_FILE, f"{calvin_format.LANG_DIR}/{calvin_format.LANG_FILE}"):
        path = ds.dir / name
        digest.update(name.encode() + (path.read_bytes() if path.exists() else b"-"))
    for frame_id in ds.frame_ids:
        try:
            st = os.stat(ds.frame_path(int(frame_id)))
        except FileNotFoundError:
            raise DatasetError(f"{ds.frame_path(int(frame_id))}: file not found (frame {frame_id} of {ds.dir})") from None
        digest.update(f"{frame_id}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return digest.hexdigest()


class PackedFrames:
    """Rows of the packed arrays, looked up by global frame id; with ``files`` (the split), the
    keys the pack leaves out (``file_keys`` of :func:`build_packed`: images too large to pack
    twice) come from the frame files instead."""

    def __init__(self, path: str | os.PathLike, files: CalvinDataset | None = None):
        self.path, self.files = Path(path), files
        meta_path = self.path / "meta.json"
        try:
            self.meta = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"{meta_path}: unreadable packed cache ({e})") from None
        if self.meta.get("version") != PACK_VERSION:
            raise DatasetError(f"{meta_path}: packed cache version {self.meta.get('version')}, expected {PACK_VERSION}")
        self.frame_ids = np.load(self.path / "frame_ids.npy")
        self._order = np.argsort(self.frame_ids, kind="stable")
        self._sorted_ids = self.frame_ids[self._order]
        self.arrays = {key: np.load(self.path / f"{key}.npy", mmap_mode="r") for key in self.meta["keys"]}

    def __getstate__(self) -> dict:
        # DataLoader workers started with "spawn" get the path and map the files themselves,
        # instead of a pickled copy of every array.
        return {"path": self.path, "files": self.files}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"], state["files"])

    def rows(self, frame_ids: np.ndarray | Sequence[int]) -> np.ndarray:
        ids = np.asarray(frame_ids)
        k = np.minimum(np.searchsorted(self._sorted_ids, ids), len(self._sorted_ids) - 1)
        if np.any(self._sorted_ids[k] != ids):
            raise IndexError(f"frames {ids[self._sorted_ids[k] != ids]} are not in the packed cache {self.path}")
        return self._order[k]

    def get(self, key: str, frame_ids: np.ndarray | Sequence[int]) -> np.ndarray:
        """``key``'s rows for ``frame_ids`` (any shape of ids), copied out of the memory map (or
        read from the frame files, for a key the pack leaves there)."""
        return self.read((key,), frame_ids)[key]

    def read(self, keys: Sequence[str], frame_ids: np.ndarray | Sequence[int]) -> dict[str, np.ndarray]:
        """Several keys' rows for ``frame_ids``: the packed ones from the memory maps, the rest
        from the frame files, each file opened once for all of them."""
        ids = np.asarray(frame_ids)
        out = {key: np.asarray(self.arrays[key][self.rows(ids)]) for key in keys if key in self.arrays}
        rest = [key for key in keys if key not in out]
        if rest:
            if self.files is None:
                raise KeyError(f"{rest} are not in the packed cache {self.path} (keys {list(self.arrays)})")
            flat = self.files.frames(ids.reshape(-1), rest)
            out |= {key: flat[key].reshape(*ids.shape, *flat[key].shape[1:]) for key in rest}
        return out


_WORKER: dict[str, Any] = {}  # a packing process's split, keys and arrays (set once, by _start_worker)


def _start_worker(ds: CalvinDataset, keys: Sequence[str], tmp: Path) -> None:
    _WORKER.update(ds=ds, keys=keys, tmp=tmp)


def _pack_chunk(rows: tuple[int, int]) -> int:
    return _pack_rows(_WORKER["ds"], _WORKER["keys"], _WORKER["tmp"], rows)


def _pack_rows(ds: CalvinDataset, keys: Sequence[str], tmp: Path, rows: tuple[int, int]) -> int:
    """Fill rows ``rows[0] .. rows[1] - 1`` of the arrays being built in ``tmp`` from their frame
    files; returns how many."""
    arrays = {key: np.load(tmp / f"{key}.npy", mmap_mode="r+") for key in keys}
    for row in range(*rows):
        frame_id = int(ds.frame_ids[row])
        frame = ds.frame(frame_id, keys)
        for key in keys:
            if frame[key].shape != arrays[key].shape[1:]:
                raise DatasetError(f"{ds.frame_path(frame_id)}: {key} has shape {frame[key].shape}, "
                                   f"the split's first frame {arrays[key].shape[1:]}")
            arrays[key][row] = frame[key]
    for array in arrays.values():
        array.flush()
    return rows[1] - rows[0]


def build_packed(ds: CalvinDataset, keys: Sequence[str], path: str | os.PathLike | None = None,
                 progress: bool = False, workers: int | None = None, file_keys: Sequence[str] = ()) -> PackedFrames:
    """The packed cache of ``ds`` for ``keys``: reused if its fingerprint matches, else (re)built,
    by ``workers`` processes (default: one per core) each filling chunks of rows. ``file_keys``
    (some of ``keys``) stay in the frame files: the returned cache reads them from there."""
    path = Path(path) if path is not None else ds.dir / PACK_DIR
    files = ds if file_keys else None
    keys = [key for key in keys if key not in file_keys]
    expected = fingerprint(ds, keys)
    if (path / "meta.json").exists():
        try:
            cached = PackedFrames(path, files)
            if cached.meta.get("fingerprint") == expected:
                return cached
        except DatasetError:
            pass  # an old or broken cache is rebuilt below
    if not len(ds):
        raise DatasetError(f"{ds.dir}: no frames to pack")

    from tqdm import tqdm

    first = ds.frame(int(ds.frame_ids[0]), keys)
    needed = len(ds) * sum(first[key].nbytes for key in keys)
    for stale in remove_stale_temporaries(path):  # a killed build's, before the free space is measured
        logger.warning("removed %s, left by a build that was stopped", stale)
    existing = next(p for p in path.parents if p.exists())
    free = shutil.disk_usage(existing).free
    if needed > free:
        raise DatasetError(f"{path}: packing {keys} of {len(ds):,} frames takes {needed / 1e9:.1f} GB and "
                           f"{existing} has {free / 1e9:.1f} GB free; free some, pack elsewhere, or pack the small "
                           "arrays only and read the images from the frame files (the trainers' --no-pack-images)")
    with atomic_path(path) as tmp:  # replaces a stale cache
        tmp.mkdir()
        for key in keys:  # the arrays, filled below by row chunks
            np.lib.format.open_memmap(tmp / f"{key}.npy", mode="w+", dtype=first[key].dtype,
                                      shape=(len(ds), *first[key].shape)).flush()
        chunks = [(row, min(row + PACK_CHUNK, len(ds))) for row in range(0, len(ds), PACK_CHUNK)]
        workers = min(len(chunks), workers if workers is not None else os.cpu_count() or 1)
        with tqdm(total=len(ds), desc=f"packing {ds.dir}", unit="frame", disable=not progress) as bar:
            if workers > 1:  # the frame files' reads and decompression are the cost: one process per core
                with multiprocessing.get_context("spawn").Pool(workers, _start_worker, (ds, keys, tmp)) as pool:
                    for done in pool.imap_unordered(_pack_chunk, chunks):
                        bar.update(done)
            else:
                for chunk in chunks:
                    bar.update(_pack_rows(ds, keys, tmp, chunk))
        np.save(tmp / "frame_ids.npy", ds.frame_ids)
        meta = {"version": PACK_VERSION, "fingerprint": expected, "keys": keys, "frames": len(ds)}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return PackedFrames(path, files)
