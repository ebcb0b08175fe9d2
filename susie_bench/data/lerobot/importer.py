"""Import a LeRobotDataset v3.0 with CALVIN-like features into CALVIN's calvin_format.

Each LeRobot episode becomes a recording (``ep_start_end_ids.npy``) whose frame ids are the
dataset's global ``index``; each run of equal ``task_index`` inside it becomes a language
window with the task string as its instruction (``auto_lang_ann.npy``: the annotation text,
its 384-d embedding from the bundled sentence encoder, and a task name: the one our export
recorded, else the CALVIN task whose bundled sentence it is, else the sentence itself). Frames
are ``episode_XXXXXXX.npz`` with our keys, filled from the features by a map:

* an export of ours names its features' keys in ``meta/susie_bench.json``, and that map is used;
* any other dataset gets our own names with CALVIN's meaning (``observation.images.static`` ->
  ``rgb_static``, ``observation.images.gripper`` -> ``rgb_gripper``, ``observation.state`` ->
  ``robot_obs``, ``observation.environment_state`` -> ``scene_obs``, ``action`` ->
  ``rel_actions``, ``absolute_action`` -> ``actions``), each used where the dataset has it;
* ``mapping`` (``--map FEATURE=KEY``, repeatable) overrides either: ``observation.images.top=rgb_static``
  reads the static camera from another feature, ``observation.images.wrist=`` leaves one out.

The static camera (``rgb_static``) is required; a named feature that the dataset lacks is an
error naming what it has. Images decode from the mp4s (LeRobot's ``video`` dtype; frames are
looked up by ``from_timestamp + timestamp``, within LeRobot's 1e-4 s), vectors are stored as the
dataset holds them (float32 for our exports). ``collection.json`` records the source, the map
and ``"complete": true``, with ``"format"`` our export's kind (``"calvin"``, ``"bridge"`` or
``"video"``, so :func:`~susie_bench.data.bridge_dataset.bridge_dataset` reads WidowX data back),
else ``"calvin"``, or ``"video"`` for a dataset imported without actions.

The split is built in a temporary directory beside ``out`` and renamed into place.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data import calvin_format
from susie_bench.data.calvin_format import write_manifest
from susie_bench.data.lerobot import features as F
from susie_bench.data.lerobot import v3
from susie_bench.data.lerobot.export import check_out_dir
from susie_bench.data.lerobot.v3 import LeRobotError
from susie_bench.files import atomic_path

MANIFEST_VERSION = 1
MAX_FRAME_ID = 10 ** 7  # the layout's 7-digit file names


def parse_map(items: Iterable[str]) -> dict[str, str | None]:
    """``["feature=key", "feature="]`` -> ``{"feature": "key", "feature": None}`` (None: leave it out)."""
    mapping: dict[str, str | None] = {}
    for item in items:
        feature, sep, key = item.partition("=")
        feature, key = feature.strip(), key.strip()
        if not sep or not feature:
            raise LeRobotError(f"--map expects FEATURE=KEY (or FEATURE= to leave it out), got {item!r}")
        if key and key not in F.OUR_KEYS:
            raise LeRobotError(f"--map {item}: {key!r} is not one of our keys {list(F.OUR_KEYS)}")
        mapping[feature] = key or None
    return mapping


@dataclass
class _Manifest:
    """The imported split's ``collection.json`` (what :func:`susie_bench.data.calvin_format.write_manifest` writes)."""

    body: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return self.body


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise LeRobotError(f"{path}: not found; {what}") from None
    except (OSError, json.JSONDecodeError) as e:
        raise LeRobotError(f"{path}: unreadable ({e})") from None


def read_info(root: Path) -> dict[str, Any]:
    """``meta/info.json`` of a v3 dataset, or LeRobotError saying what it is instead."""
    info = _read_json(root / v3.INFO_PATH, f"{root} is not a LeRobot dataset")
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3"):
        hint = (" (LeRobot converts v2.1 with `python -m lerobot.datasets.v30.convert_dataset_v21_to_v30`)"
                if version.startswith("v2") else "")
        raise LeRobotError(f"{root}: a LeRobot dataset of codebase_version {version or '(none)'!r}; "
                           f"import-data reads v3.0{hint}")
    for field in ("fps", "features", "data_path"):
        if field not in info:
            raise LeRobotError(f"{root / v3.INFO_PATH}: no {field!r}")
    return info


def read_episodes(root: Path) -> list[dict[str, Any]]:
    """The episode rows (stats columns left out), by episode_index."""
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not files:
        raise LeRobotError(f"{root}: no meta/episodes/chunk-*/file-*.parquet")
    rows = []
    for path in files:
        schema = pq.read_schema(path)
        table = pq.read_table(path, columns=[n for n in schema.names if not n.startswith("stats/")])
        rows += table.to_pylist()
    needed = ("episode_index", "length", "dataset_from_index", "dataset_to_index", "data/chunk_index",
              "data/file_index")
    absent = [k for k in needed if k not in rows[0]]
    if absent:
        raise LeRobotError(f"{files[0]}: episode rows lack {absent}")
    return sorted(rows, key=lambda r: r["episode_index"])


def _task_name(instruction: str) -> str:
    from susie_bench.tasks.calvin import task_from_instruction

    try:
        return task_from_instruction(instruction)
    except ValueError:
        return instruction


class _DataFiles:
    """The data parquet rows of one episode at a time; one file is held in memory."""

    def __init__(self, root: Path, template: str, columns: Sequence[str]):
        self.root, self.template, self.columns = root, template, list(columns)
        self.path: Path | None = None
        self.arrays: dict[str, np.ndarray] = {}

    def episode(self, chunk: int, file: int, episode: int) -> dict[str, np.ndarray]:
        import pyarrow.parquet as pq

        path = self.root / self.template.format(chunk_index=chunk, file_index=file,
                                                episode_chunk=chunk, episode_index=file)
        if path != self.path:
            if not path.is_file():
                raise LeRobotError(f"{path}: data file not found")
            names = pq.read_schema(path).names
            absent = [c for c in self.columns if c not in names]
            if absent:
                raise LeRobotError(f"{path}: no columns {absent}")
            table = pq.read_table(path, columns=self.columns)
            self.arrays = {c: v3.column_to_numpy(table.column(c)) for c in self.columns}
            self.path = path
        rows = np.flatnonzero(self.arrays["episode_index"] == episode)
        if not len(rows):
            raise LeRobotError(f"{path}: no rows of episode {episode}")
        return {c: a[rows] for c, a in self.arrays.items()}


def import_lerobot(src: str | os.PathLike, out: str | os.PathLike, *, split: str = "training",
                   mapping: dict[str, str | None] | None = None, compress: bool = False, progress: bool = True,
                   embed_fn: Callable[[list[str]], np.ndarray] | None = None) -> Path:
    """Write the LeRobot v3 dataset ``src`` as ``<out>/<split>`` in CALVIN's layout; ``out``
    must be absent or empty. Returns the split directory."""
    from tqdm import tqdm

    src, out = Path(src), Path(out)
    if split not in calvin_format.SPLITS:
        raise LeRobotError(f"unknown split {split!r}; expected one of {calvin_format.SPLITS}")
    check_out_dir(out)
    info = read_info(src)
    features: dict[str, dict[str, Any]] = info["features"]
    sidecar_path = src / v3.SIDECAR_PATH
    sidecar = _read_json(sidecar_path, "") if sidecar_path.is_file() else None
    keys_of = dict(sidecar["keys"]) if sidecar else {f: k for f, k in F.DEFAULT_IMPORT_MAP.items() if f in features}
    named = dict(mapping or {})
    unknown = [f for f in named if f not in features]
    if unknown:
        raise LeRobotError(f"{src}: no features {unknown} (--map); it has {sorted(features)}")
    for feature, key in named.items():  # a key mapped anew is taken from wherever it was
        keys_of = {f: k for f, k in keys_of.items() if k != key}
        keys_of[feature] = key
    keys_of = {f: k for f, k in keys_of.items() if k is not None}
    absent = [f for f in keys_of if f not in features]
    if absent:
        raise LeRobotError(f"{src}: no features {absent} (its sidecar names them); it has {sorted(features)}")
    if len(set(keys_of.values())) != len(keys_of):
        raise LeRobotError(f"two features map to one key: {keys_of}")
    if "rgb_static" not in keys_of.values():
        images = sorted(f for f, ft in features.items() if ft.get("dtype") in ("video", "image"))
        raise LeRobotError(f"{src}: no {F.STATIC} feature for rgb_static (the static camera, which every "
                           f"trainer reads); its images are {images}: pass --map FEATURE=rgb_static")
    for feature, key in keys_of.items():
        dtype = features[feature].get("dtype")
        if key in F.IMAGE_KEYS and dtype != "video":
            raise LeRobotError(f"{feature}: dtype {dtype!r}; {key} is read from mp4 video features only")
        if key not in F.IMAGE_KEYS and (dtype in ("video", "image", "string") or len(features[feature]["shape"]) != 1):
            raise LeRobotError(f"{feature}: dtype {dtype!r} shape {features[feature].get('shape')} is not a vector "
                               f"for {key}")
    video_keys = [f for f, k in keys_of.items() if k in F.IMAGE_KEYS]
    if video_keys and not info.get("video_path"):
        raise LeRobotError(f"{src / v3.INFO_PATH}: video features but no video_path")
    tasks = v3.read_tasks(src / v3.TASKS_PATH)
    episodes = read_episodes(src)
    has_actions = any(k in ("rel_actions", "actions") for k in keys_of.values())
    kind = sidecar["source"]["kind"] if sidecar else "calvin" if has_actions else "video"
    sidecar_tasks = {e["episode_index"]: e["task"] for e in sidecar["episodes"]} if sidecar else {}
    if embed_fn is None:
        from susie_bench.text_encoder import embed as embed_fn
        from susie_bench.text_encoder import require_encoder

        require_encoder(sorted(set(tasks.values())))
    order = [k for k in F.OUR_KEYS if k in keys_of.values()]  # a frame's keys in our collectors' order
    feature_of = {k: f for f, k in keys_of.items()}

    # out is empty, or not there (checked before the work began)
    with atomic_path(out) as split_dir_tmp:
        split_dir = split_dir_tmp / split
        split_dir.mkdir(parents=True)
        data = _DataFiles(src, info["data_path"],
                          ["episode_index", "frame_index", "timestamp", "index", "task_index",
                           *(f for f in keys_of if f not in video_keys)])
        cursors = {f: v3.VideoCursor() for f in video_keys}
        ranges, windows, records = [], [], {}
        bar = tqdm(total=sum(int(e["length"]) for e in episodes), unit="frame", disable=not progress,
                   desc=f"import {src.name}", dynamic_ncols=True)
        try:
            for ep in episodes:
                e = int(ep["episode_index"])
                rows = data.episode(int(ep["data/chunk_index"]), int(ep["data/file_index"]), e)
                order_in_ep = np.argsort(rows["frame_index"], kind="stable")
                rows = {c: a[order_in_ep] for c, a in rows.items()}
                ids = rows["index"].astype(np.int64)
                if len(ids) != int(ep["length"]) or np.any(np.diff(ids) != 1):
                    raise LeRobotError(f"{src}: episode {e} has {len(ids)} rows (length {ep['length']}), "
                                       "global indices not consecutive")
                if ids[0] < 0 or ids[-1] >= MAX_FRAME_ID:
                    raise LeRobotError(f"{src}: frame index {ids[-1]} does not fit CALVIN's 7-digit frame names")
                for position, frame_id in enumerate(ids):
                    arrays: dict[str, np.ndarray] = {}
                    for key in order:
                        feature = feature_of[key]
                        if feature in cursors:
                            path = src / info["video_path"].format(
                                video_key=feature, chunk_index=int(ep[f"videos/{feature}/chunk_index"]),
                                file_index=int(ep[f"videos/{feature}/file_index"]))
                            t = float(ep[f"videos/{feature}/from_timestamp"]) + float(rows["timestamp"][position])
                            arrays[key] = cursors[feature].frame_at(path, t)
                        else:
                            arrays[key] = rows[feature][position]
                    calvin_format.save_frame(calvin_format.frame_path(split_dir, int(frame_id)), arrays, compress=compress)
                    bar.update(1)
                ranges.append((int(ids[0]), int(ids[-1])))
                task_index = rows["task_index"].astype(np.int64)
                cuts = [0, *(np.flatnonzero(np.diff(task_index)) + 1), len(ids)]
                for a, b in zip(cuts[:-1], cuts[1:]):
                    if int(task_index[a]) not in tasks:
                        raise LeRobotError(f"{src}: task_index {task_index[a]} of episode {e} is not in tasks.parquet")
                    text = tasks[int(task_index[a])]
                    name = sidecar_tasks.get(e) if len(cuts) == 2 and e in sidecar_tasks else _task_name(text)
                    windows.append((int(ids[a]), int(ids[b - 1]), text, name))
                records[f"{e:07d}"] = {"episode_index": e, "start": int(ids[0]), "end": int(ids[-1]),
                                       "tasks": list(ep.get("tasks") or [])}
        finally:
            bar.close()
            for cursor in cursors.values():
                cursor.close()

        sentences = [w[2] for w in windows]
        embeddings = embed_fn(sentences) if sentences else np.zeros((0, 384), np.float32)
        lang = calvin_format.language_annotations([(w[0], w[1]) for w in windows], sentences, [w[3] for w in windows],
                                           embeddings)
        calvin_format.save_npy(split_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE, lang)
        calvin_format.save_npy(split_dir / calvin_format.EP_START_END_FILE, np.array(ranges, dtype=np.int64).reshape(-1, 2))
        write_manifest(split_dir, _Manifest({
            "format": kind, "version": MANIFEST_VERSION, "complete": True,
            "actions": has_actions,
            "block_order": list(calvin_format.OUR_BLOCK_ORDER),
            "config": {"imported_from": str(src), "codebase_version": info["codebase_version"], "fps": info["fps"],
                       "robot_type": info.get("robot_type"), "map": keys_of, "compress": compress,
                       "source": sidecar["source"] if sidecar else None},
            "frames_done": int(sum(b - a + 1 for a, b in ranges)), "episodes": records,
        }))
    return out / split
