"""Merge collections into one dataset in CALVIN's layout (``susie-bench merge-data``).

CALVIN's ``scene_info.npy`` gives each scene one contiguous range of frame ids, so frames of a
scene collected later (a supplement that tops up the rare tasks of scenes A, B and C) cannot
simply be added beside a split: the merge renumbers. Each split (``training``, ``validation``)
of the output holds every source's recordings of that split, grouped by scene in the order the
scenes first appear (within a scene, in source order), with frame ids contiguous from the
first source's first id; the validation split's ids continue after the training split's, as a
zero-shot collection's do. Frame files are hard links to the sources' (no copy, same bytes;
``copy=True`` for another file system). The index files, the language windows (with their
sentences and embeddings) and the per-recording records of the manifests are rewritten with the
new ids; the manifest also names every source, its settings and its split fingerprint, so the
merged data's fingerprint changes with any source. The output is written into a temporary
directory and renamed into place: a killed merge leaves nothing.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.files import atomic_path, write_json_atomic
from susie_bench.text_encoder import EMBEDDING_DIM

MERGE_VERSION = 1


@dataclass(frozen=True)
class _Recording:
    source: int  # index into the sources
    scene: str  # "A" .. "D"
    start: int  # the source's frame ids
    end: int


def _source_split(root: Path, split: str) -> CalvinDataset | None:
    if not (root / split).is_dir():
        return None
    ds = CalvinDataset(root, split)  # refuses an incomplete collection
    if ds.manifest is None or ds.manifest.get("format") != "calvin":
        raise DatasetError(f"{ds.dir}: not a CALVIN collection of susie_bench (susie-bench collect); merge-data "
                           "reads their manifests")
    return ds


def _scene_letter(ds: CalvinDataset, frame_id: int) -> str:
    name = ds.scene_of(frame_id)
    letters = {v: k for k, v in calvin_format.SCENE_NAMES.items()}
    if name not in letters:
        raise DatasetError(f"{ds.dir}: frame {frame_id} lies in no scene of scene_info.npy")
    return letters[name]


def merge_split(sources: Sequence[CalvinDataset | None], out_dir: Path, first_id: int, copy: bool = False) -> int:
    """Write the merged split into ``out_dir`` (a new directory); returns the id after its last frame."""
    splits = [(k, ds) for k, ds in enumerate(sources) if ds is not None]
    recordings = [_Recording(k, _scene_letter(ds, start), start, end) for k, ds in splits for start, end in ds.episodes]
    scenes = list(dict.fromkeys(r.scene for r in recordings))
    ordered = sorted(recordings, key=lambda r: scenes.index(r.scene))  # stable: source, then recording order
    shift: dict[tuple[int, int], int] = {}  # (source, old start) -> new start
    next_id, ranges, scene_info = first_id, [], {}
    for r in ordered:
        shift[(r.source, r.start)] = next_id
        ranges.append((next_id, next_id + r.end - r.start))
        first, _ = scene_info.get(calvin_format.SCENE_NAMES[r.scene], (next_id, None))
        scene_info[calvin_format.SCENE_NAMES[r.scene]] = [first, next_id + r.end - r.start]
        next_id += r.end - r.start + 1

    def new_id(source: int, frame_id: int) -> int:
        ds = sources[source]
        start = ds.episodes[ds.episode_of(frame_id)][0]
        return shift[(source, start)] + frame_id - start

    out_dir.mkdir(parents=True)
    place = shutil.copy2 if copy else os.link
    for r in ordered:
        ds, offset = sources[r.source], shift[(r.source, r.start)] - r.start
        for frame_id in range(r.start, r.end + 1):
            place(ds.frame_path(frame_id), calvin_format.frame_path(out_dir, frame_id + offset))
    calvin_format.save_npy(out_dir / calvin_format.EP_START_END_FILE, np.array(ranges, dtype=np.int64))
    calvin_format.save_npy(out_dir / calvin_format.SCENE_INFO_FILE, scene_info)

    windows = sorted(((new_id(k, a.start), new_id(k, a.end)), a) for k, ds in splits for a in ds.annotations)
    if any((ds.dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE).exists() for _, ds in splits):
        dim = next((len(a.embedding) for _, a in windows), EMBEDDING_DIM)
        lang = calvin_format.language_annotations([w for w, _ in windows], [a.instruction for _, a in windows],
                                                  [a.task for _, a in windows],
                                                  np.array([a.embedding for _, a in windows]).reshape(-1, dim))
        calvin_format.save_npy(out_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE, lang)

    records = {k: {rec["start"]: rec for rec in ds.manifest.get("episodes", {}).values()} for k, ds in splits}
    episodes: dict[str, Any] = {}
    for number, r in enumerate(ordered):
        if r.start not in records[r.source]:
            raise DatasetError(f"{sources[r.source].dir / calvin_format.MANIFEST_FILE}: no record of the recording "
                               f"starting at {r.start}")
        record = dict(records[r.source][r.start])
        record |= {"episode": number, "start": new_id(r.source, r.start), "end": new_id(r.source, r.end),
                   "source": r.source,
                   "windows": [w | {"start": new_id(r.source, w["start"]), "end": new_id(r.source, w["end"])}
                               for w in record.get("windows", [])]}
        episodes[f"{number:07d}"] = record
    block_orders = {tuple(ds.manifest.get("block_order", calvin_format.OUR_BLOCK_ORDER)) for _, ds in splits}
    if len(block_orders) > 1:
        raise DatasetError(f"the sources' block orders differ ({sorted(block_orders)}); merge collections of one "
                           "susie_bench version")
    manifest = {"format": "calvin", "version": MERGE_VERSION, "merged": True, "complete": True,
                "block_order": list(block_orders.pop()),
                "config": {"sources": [{"root": str(ds.root.resolve()), "fingerprint": ds.fingerprint(),
                                        "config": ds.manifest.get("config")} for _, ds in splits]},
                "frames_done": next_id - first_id, "episodes": episodes}
    write_json_atomic(out_dir / calvin_format.MANIFEST_FILE, manifest, indent=1, sort_keys=True)
    return next_id


def merge_collections(roots: Sequence[str | os.PathLike], out: str | os.PathLike, copy: bool = False) -> Path:
    """Merge the collections ``roots`` (each a dataset root of ``susie-bench collect``) into the
    new dataset root ``out``; see the module docstring. Returns ``out``."""
    out = Path(out)
    if len(roots) < 2:
        raise ValueError("merge-data needs at least two collections")
    if out.exists():
        raise FileExistsError(f"{out} exists; merge into a new directory")
    roots = [Path(r) for r in roots]
    training = [_source_split(r, "training") for r in roots]
    validation = [_source_split(r, "validation") for r in roots]
    if not any(training) and not any(validation):
        raise DatasetError(f"none of {[str(r) for r in roots]} has a training or validation split")
    firsts = [int(ds.frame_ids.min()) for ds in training if ds is not None and len(ds)]
    with atomic_path(out) as tmp:
        tmp.mkdir()
        next_id = merge_split(training, tmp / "training", min(firsts, default=0), copy) if any(training) else 0
        if any(validation):
            merge_split(validation, tmp / "validation", next_id, copy)
    return out
