"""CALVIN's dataset layout: file names and the writers that produce it (torch-free).

    <root>/<split>/episode_0000123.npz        one frame per file, 7-digit global index
    <root>/<split>/ep_start_end_ids.npy       int (n, 2): inclusive [start, end] per recording
    <root>/<split>/scene_info.npy             pickled {scene_name: [first, last]}
    <root>/<split>/lang_annotations/auto_lang_ann.npy
        pickled {"language": {"ann": [str], "task": [str], "emb": float32 (N, 1, 384)},
                 "info": {"episodes": [], "indx": [(start, end), ...]}}

Writers are atomic (a temporary file beside the target, then ``os.replace``) so a reader or a
killed writer never leaves half a file under a final name, and deterministic (fixed zip
timestamps, no pickled timestamps) so the same data always gives the same bytes.
"""

from __future__ import annotations

import io
import os
import sys
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.files import write_bytes_atomic, write_json_atomic

SPLITS = ("training", "validation")
FRAME_PATTERN = "episode_{:07d}.npz"
EP_START_END_FILE = "ep_start_end_ids.npy"
SCENE_INFO_FILE = "scene_info.npy"
LANG_DIR = "lang_annotations"
LANG_FILE = "auto_lang_ann.npy"
MANIFEST_FILE = "collection.json"  # ours, not CALVIN's: what produced the split, and whether it is complete
# CALVIN's scene names (scene_info.npy keys) and, for reading CALVIN's own files, the order in
# which its scene_obs lists the blocks (it follows each scene's config file). Our data always
# lists red, blue, pink.
SCENE_NAMES = {scene: f"calvin_scene_{scene}" for scene in "ABCD"}
CALVIN_BLOCK_ORDER = {
    "calvin_scene_A": ("pink", "blue", "red"),
    "calvin_scene_B": ("red", "blue", "pink"),
    "calvin_scene_C": ("blue", "red", "pink"),
    "calvin_scene_D": ("red", "blue", "pink"),
}
OUR_BLOCK_ORDER = ("red", "blue", "pink")
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # the earliest date a zip entry can carry


def frame_path(split_dir: str | os.PathLike, index: int) -> Path:
    return Path(split_dir) / FRAME_PATTERN.format(index)


def save_frame(path: str | os.PathLike, arrays: Mapping[str, np.ndarray], compress: bool = False) -> None:
    """``np.savez`` (or, with ``compress``, ``np.savez_compressed``: both are what ``np.load``
    reads) with fixed entry timestamps, written atomically. ``np.savez`` itself stamps each
    entry with the current time. Compression is zlib level 1: rendered frames shrink about
    2.6x for ~3 ms a frame."""
    buffer = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buffer, "w") as archive:
        for key, value in arrays.items():
            entry = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_EPOCH)
            entry.compress_type = method
            entry._compresslevel = 1 if compress else None  # what ZipFile.open(entry, "w") reads
            with archive.open(entry, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    write_bytes_atomic(path, buffer.getvalue())


def save_npy(path: str | os.PathLike, value: Any) -> None:
    """``np.save`` atomically; dicts are pickled (as CALVIN's index files are)."""
    buffer = io.BytesIO()
    np.save(buffer, value, allow_pickle=isinstance(value, dict))
    write_bytes_atomic(path, buffer.getvalue())


def write_manifest(split_dir: str | os.PathLike, manifest: Any) -> None:
    """``manifest.to_json()`` as the split's ``collection.json``, atomically and fsynced."""
    write_json_atomic(Path(split_dir) / MANIFEST_FILE, manifest.to_json(), indent=1, sort_keys=True)


def language_annotations(starts_ends: list[tuple[int, int]], sentences: list[str], tasks: list[str],
                         embeddings: np.ndarray) -> dict[str, Any]:
    """The ``auto_lang_ann.npy`` dict, exactly CALVIN's structure."""
    # Pickle writes a repeated object once and refers back to it, so whether two equal
    # sentences are one object or two changes the bytes; interning makes that the same always.
    sentences, tasks = [sys.intern(str(s)) for s in sentences], [sys.intern(str(t)) for t in tasks]
    embeddings = np.asarray(embeddings, dtype=np.float32)
    embeddings = embeddings.reshape(len(sentences), 1, embeddings.shape[-1])
    return {
        "language": {"ann": list(sentences), "task": list(tasks), "emb": embeddings},
        "info": {"episodes": [], "indx": [(int(s), int(e)) for s, e in starts_ends]},
    }
