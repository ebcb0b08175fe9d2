"""Read a split of a dataset in CALVIN's layout: ours or CALVIN's own files (torch-free).

    ds = CalvinDataset("data/abc_d", "training")
    ds.frame(ds.frame_ids[0])            # {"rgb_static": ..., "rel_actions": ..., ...}
    ds.episode(0, keys=("rel_actions",))  # arrays stacked over a contiguous recording
    ds.annotations[0]                     # Annotation(start, end, task, instruction, embedding)
    ds.window(0)                          # the frames of a language window, stacked

The data contract is CALVIN's files and nothing else (see :mod:`susie_bench.data.calvin_format`):
``ep_start_end_ids.npy`` gives inclusive frame ranges, frame indices are global (a split's ids
need not start at 0 or be contiguous across recordings), and ``scene_obs`` lists the blocks in
whatever order the files were written with: :meth:`CalvinDataset.block_order` says which.
``collection.json`` (written by our collector) is optional; when present and not marked
complete, the split is refused unless ``allow_incomplete=True``.

Every read error (missing, unreadable, truncated, wrong-shaped file) is a
:class:`DatasetError` naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data import calvin_format

# What every CALVIN frame has; depth and CALVIN's tactile images are read only when asked for.
DEFAULT_KEYS = ("actions", "rel_actions", "robot_obs", "scene_obs", "rgb_static", "rgb_gripper")


class DatasetError(ValueError):
    """A dataset file is missing, unreadable or not what CALVIN's layout says it is."""


@dataclass(frozen=True)
class Annotation:
    """A language-labelled window: frames ``start..end`` (inclusive, global ids)."""

    start: int
    end: int
    task: str
    instruction: str
    embedding: np.ndarray  # (384,) float32


def _load_npy(path: Path, pickled: bool) -> Any:
    try:
        value = np.load(path, allow_pickle=pickled)
    except FileNotFoundError:
        raise DatasetError(f"{path}: file not found") from None
    except (OSError, ValueError, EOFError, pickle.UnpicklingError) as e:
        raise DatasetError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    return value.item() if pickled and value.dtype == object and value.shape == () else value


class CalvinDataset:
    """Random access to the frames, recordings and language windows of one split."""

    def __init__(self, root: str | os.PathLike, split: str = "training", *, allow_incomplete: bool = False):
        self.root = Path(root)
        self.split = split
        self.dir = self.root / split
        if not self.dir.is_dir():
            raise DatasetError(f"{self.dir}: no such split directory (expected {calvin_format.SPLITS})")
        self.manifest = self._read_manifest(allow_incomplete)

        ids = np.asarray(_load_npy(self.dir / calvin_format.EP_START_END_FILE, pickled=False))
        if ids.ndim != 2 or ids.shape[1] != 2 or not np.issubdtype(ids.dtype, np.integer) or np.any(ids[:, 1] < ids[:, 0]):
            raise DatasetError(f"{self.dir / calvin_format.EP_START_END_FILE}: expected int (n, 2) inclusive [start, end] rows, "
                               f"got {ids.dtype} {ids.shape}")
        self.episodes: list[tuple[int, int]] = [(int(s), int(e)) for s, e in ids]
        self.frame_ids = np.concatenate([np.arange(s, e + 1) for s, e in self.episodes]) if self.episodes \
            else np.zeros(0, dtype=np.int64)
        # frame id -> (episode number) by binary search over the sorted episode starts
        order = np.argsort(ids[:, 0]) if len(ids) else np.zeros(0, dtype=np.int64)
        self._starts, self._order = ids[order, 0], order

        scene_path = self.dir / calvin_format.SCENE_INFO_FILE
        self.scene_info: dict[str, list[int]] = (
            {str(k): [int(v[0]), int(v[1])] for k, v in _load_npy(scene_path, pickled=True).items()}
            if scene_path.exists() else {}
        )
        self.annotations = self._read_annotations()

    # -- index files -----------------------------------------------------------------------
    def _read_manifest(self, allow_incomplete: bool) -> dict[str, Any] | None:
        path = self.dir / calvin_format.MANIFEST_FILE
        if not path.exists():
            return None  # CALVIN's own data has no manifest
        try:
            manifest = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"{path}: unreadable ({e})") from None
        if not manifest.get("complete") and not allow_incomplete:
            raise DatasetError(f"{path}: the collection of this split is not complete "
                               "(resume it with `susie-bench collect ... --resume`, or pass allow_incomplete=True)")
        return manifest

    def _read_annotations(self) -> list[Annotation]:
        path = self.dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE
        if not path.exists():
            return []
        lang = _load_npy(path, pickled=True)
        try:
            anns, tasks, embs = lang["language"]["ann"], lang["language"]["task"], np.asarray(lang["language"]["emb"])
            indx = lang["info"]["indx"]
        except (KeyError, TypeError) as e:
            raise DatasetError(f"{path}: not CALVIN's auto_lang_ann structure (missing {e})") from None
        if not len(anns) == len(tasks) == len(indx) == len(embs):
            raise DatasetError(f"{path}: ann, task, emb and indx lengths differ "
                               f"({len(anns)}, {len(tasks)}, {len(embs)}, {len(indx)})")
        embs = embs.reshape(len(anns), embs.shape[-1]).astype(np.float32, copy=False)  # CALVIN: (N, 1, 384)
        return [Annotation(int(s), int(e), str(t), str(a), embs[k])
                for k, ((s, e), t, a) in enumerate(zip(indx, tasks, anns))]

    def fingerprint(self) -> str:
        """sha256 of what defines the split's content: its index files and, for our
        collections, the collection settings and episode records (deterministic, unlike file
        times). Training records it beside every checkpoint."""
        digest = hashlib.sha256()
        for name in (calvin_format.EP_START_END_FILE, calvin_format.SCENE_INFO_FILE, f"{calvin_format.LANG_DIR}/{calvin_format.LANG_FILE}"):
            path = self.dir / name
            digest.update(name.encode() + (path.read_bytes() if path.exists() else b"-"))
        manifest = self.dir / calvin_format.MANIFEST_FILE
        if manifest.exists():
            stored = json.loads(manifest.read_text())
            digest.update(json.dumps([stored.get("config"), stored.get("episodes")], sort_keys=True).encode())
        return digest.hexdigest()

    # -- lookups ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.frame_ids)

    def episode_of(self, frame_id: int) -> int:
        """The number of the recording (row of ``ep_start_end_ids``) holding ``frame_id``."""
        k = int(np.searchsorted(self._starts, frame_id, side="right")) - 1
        if k < 0 or frame_id > self.episodes[self._order[k]][1]:
            raise IndexError(f"frame {frame_id} lies in no episode of {self.dir}")
        return int(self._order[k])

    def scene_of(self, frame_id: int) -> str | None:
        for name, (first, last) in self.scene_info.items():
            if first <= frame_id <= last:
                return name
        return None

    def block_order(self, frame_id: int) -> tuple[str, str, str]:
        """The colours of scene_obs's three block poses (6-11, 12-17, 18-23) at ``frame_id``:
        red, blue, pink for our data (the manifest says so), else CALVIN's order per scene."""
        if self.manifest is not None:
            return tuple(self.manifest.get("block_order", calvin_format.OUR_BLOCK_ORDER))
        scene = self.scene_of(frame_id)
        if scene not in calvin_format.CALVIN_BLOCK_ORDER:
            raise DatasetError(f"{self.dir}: frame {frame_id} is in no known scene ({self.scene_info}); block order unknown")
        return calvin_format.CALVIN_BLOCK_ORDER[scene]

    # -- frames ----------------------------------------------------------------------------
    def frame_path(self, frame_id: int) -> Path:
        return calvin_format.frame_path(self.dir, frame_id)

    def frame(self, frame_id: int, keys: Sequence[str] | None = DEFAULT_KEYS) -> dict[str, np.ndarray]:
        """The arrays of one frame (``keys=None``: every key in the file)."""
        path = self.frame_path(int(frame_id))
        try:
            with np.load(path) as npz:
                wanted = npz.files if keys is None else keys
                missing = [k for k in wanted if k not in npz.files]
                if missing:
                    raise DatasetError(f"{path}: missing keys {missing} (has {npz.files})")
                return {k: npz[k] for k in wanted}
        except FileNotFoundError:
            raise DatasetError(f"{path}: file not found (frame {frame_id} of {self.dir})") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
            if isinstance(e, DatasetError):
                raise
            raise DatasetError(f"{path}: unreadable or truncated ({type(e).__name__}: {e})") from None

    def frames(self, frame_ids: Iterable[int], keys: Sequence[str] | None = DEFAULT_KEYS) -> dict[str, np.ndarray]:
        """Several frames, each key stacked along a new first axis."""
        loaded = [self.frame(i, keys) for i in frame_ids]
        if not loaded:
            return {}
        return {k: np.stack([f[k] for f in loaded]) for k in loaded[0]}

    def episode(self, number: int, keys: Sequence[str] | None = DEFAULT_KEYS) -> dict[str, np.ndarray]:
        start, end = self.episodes[number]
        return self.frames(range(start, end + 1), keys)

    def window(self, number: int, keys: Sequence[str] | None = DEFAULT_KEYS) -> dict[str, np.ndarray]:
        ann = self.annotations[number]
        return self.frames(range(ann.start, ann.end + 1), keys)

    def labelled_fraction(self) -> float:
        """The fraction of frames lying in some language window (CALVIN: about 0.35)."""
        if not len(self):
            return 0.0
        in_windows = [np.arange(a.start, a.end + 1) for a in self.annotations]
        if not in_windows:
            return 0.0
        return float(np.isin(self.frame_ids, np.concatenate(in_windows)).mean())
