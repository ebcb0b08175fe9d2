"""Export a split in CALVIN's layout (ours or CALVIN's own) as a LeRobotDataset v3.0.

One LeRobot episode per language window (frames ``start..end`` inclusive), its instruction as
the episode's task: for CALVIN play data each labelled window (unlabelled play is not
exported), for the WidowX data each demonstration or clip (each is one window). Features as
:mod:`susie_bench.data.lerobot.features` lists them; vectors are stored as float32 (our files
hold float64: the cast rounds at about 1e-7 relative), images as mp4 (lossy, yuv420p).
``scene_obs`` of CALVIN's own files is reordered to red, blue, pink blocks, the order its
feature names say (ours already is).

Everything is written into a temporary directory beside ``out`` and renamed into place at
the end, so ``out`` is either absent or complete. The same split gives the same bytes (the
parquet and JSON files always; the mp4s as far as the encoder is deterministic, which
libsvtav1 and libx264 are here).
"""

from __future__ import annotations

import importlib.metadata
import os
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import CalvinDataset
from susie_bench.data.lerobot import features as F
from susie_bench.data.lerobot import v3
from susie_bench.data.lerobot.v3 import LeRobotError
from susie_bench.files import atomic_path

SIDECAR_VERSION = 1


def check_out_dir(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise LeRobotError(f"{out} is not empty; choose a new --out")


def _reorder_blocks(scene_obs: np.ndarray, order: tuple[str, ...]) -> np.ndarray:
    """scene_obs (frames, 24) with its block poses put in our order (red, blue, pink)."""
    if tuple(order) == calvin_format.OUR_BLOCK_ORDER:
        return scene_obs
    out = scene_obs.copy()
    for slot, colour in enumerate(calvin_format.OUR_BLOCK_ORDER):
        source = order.index(colour)
        out[:, 6 + 6 * slot:12 + 6 * slot] = scene_obs[:, 6 + 6 * source:12 + 6 * source]
    return out


def _version() -> str:
    try:
        return importlib.metadata.version("susie_bench")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def export_lerobot(root: str | os.PathLike, out: str | os.PathLike, *, split: str = "training",
                   fps: int | None = None, video_codec: str = v3.DEFAULT_VIDEO_CODEC, crf: int = v3.DEFAULT_CRF,
                   progress: bool = True) -> Path:
    """Write ``<root>/<split>`` as a LeRobotDataset v3.0 at ``out`` (absent or empty); returns ``out``."""
    import pyarrow as pa
    from tqdm import tqdm

    out = Path(out)
    check_out_dir(out)
    v3.check_codec(video_codec)
    if not 0 <= crf <= 63:
        raise LeRobotError(f"crf must lie in [0, 63], got {crf}")
    ds = CalvinDataset(root, split)
    if not ds.annotations:
        raise LeRobotError(f"{ds.dir}: no language windows, so no episodes to export")
    kind = (ds.manifest or {}).get("format", "calvin")
    if kind not in F.KINDS:
        raise LeRobotError(f"{ds.dir}: collection format {kind!r} is not one of {sorted(F.KINDS)}")
    default_fps, robot_type, spec = F.KINDS[kind]
    fps = default_fps if fps is None else int(fps)
    if fps < 1:
        raise LeRobotError(f"fps must be >= 1, got {fps}")

    first = ds.frame(ds.annotations[0].start, keys=None)
    columns = [(key, feature, names) for key, feature, names, required in spec if key in first]
    missing = [key for key, _, _, required in spec if required and key not in first]
    if missing:
        raise LeRobotError(f"{ds.frame_path(ds.annotations[0].start)}: no {missing} (has {sorted(first)}), "
                           f"which a {kind} export needs")
    features: dict[str, dict[str, Any]] = {}
    for key, feature, names in columns:
        value = np.asarray(first[key])
        if names is None:
            if value.ndim != 3 or value.shape[2] != 3 or value.dtype != np.uint8:
                raise LeRobotError(f"{key}: expected (H, W, 3) uint8 images, got {value.dtype} {value.shape}")
            features[feature] = v3.video_feature(*value.shape[:2])
        else:
            if value.shape != (len(names),):
                raise LeRobotError(f"{key}: expected shape ({len(names)},) for {kind} data, got {value.shape}")
            features[feature] = v3.vector_feature(len(names), names)
    features.update({k: dict(v) for k, v in v3.DEFAULT_FEATURES.items()})
    video_keys = [f for f, ft in features.items() if ft["dtype"] == "video"]
    keys = [key for key, _, _ in columns]

    with atomic_path(out) as tmp:  # out is empty, or not there (checked before the work began)
        tmp.mkdir()
        schema = v3.data_schema(features)
        data = v3.RollingParquet(tmp, v3.DATA_PATH, schema, v3.DEFAULT_DATA_FILE_SIZE_IN_MB)
        videos = {f: v3.RollingVideo(tmp, f, fps, video_codec, crf) for f in video_keys}
        tasks: dict[str, int] = {}
        rows: list[dict[str, Any]] = []
        sidecar_episodes, total = [], 0
        bar = tqdm(total=sum(a.end - a.start + 1 for a in ds.annotations), unit="frame", disable=not progress,
                   desc=f"export {ds.dir.name}", dynamic_ncols=True)
        try:
            for episode, ann in enumerate(ds.annotations):
                window = ds.window(episode, keys)
                n = ann.end - ann.start + 1
                if "scene_obs" in window and kind == "calvin":
                    window["scene_obs"] = _reorder_blocks(window["scene_obs"], ds.block_order(ann.start))
                task_index = tasks.setdefault(ann.instruction, len(tasks))
                frame_index = np.arange(n, dtype=np.int64)
                values: dict[str, np.ndarray] = {}
                for key, feature, names in columns:
                    array = np.asarray(window[key])
                    if array.shape[1:] != first[key].shape:
                        raise LeRobotError(f"{ds.dir}: {key} of window {episode} has shape {array.shape[1:]}, "
                                           f"the first {first[key].shape}")
                    values[feature] = array if names is None else array.astype(np.float32)
                values.update({
                    "timestamp": (frame_index / fps).astype(np.float32), "frame_index": frame_index,
                    "episode_index": np.full(n, episode, dtype=np.int64),
                    "index": np.arange(total, total + n, dtype=np.int64),
                    "task_index": np.full(n, task_index, dtype=np.int64),
                })
                chunk, file = data.write(pa.Table.from_arrays(
                    [_arrow_column(values[field.name], field.type) for field in schema], schema=schema))
                # LeRobot's episode row: its columns in LeRobot's order
                row: dict[str, Any] = {"episode_index": episode, "tasks": [ann.instruction], "length": n,
                                       "data/chunk_index": chunk, "data/file_index": file,
                                       "dataset_from_index": total, "dataset_to_index": total + n}
                for f in video_keys:
                    row.update(videos[f].add_episode(values[f]))
                for f, ft in features.items():
                    stats = v3.image_stats(values[f]) if ft["dtype"] == "video" else v3.vector_stats(values[f])
                    row.update({f"stats/{f}/{k}": v for k, v in stats.items()})
                rows.append(row)
                sidecar_episodes.append({"episode_index": episode, "source_start": ann.start, "source_end": ann.end,
                                         "task": ann.task})
                total += n
                bar.update(n)
        finally:
            bar.close()
            data.close()
            for video in videos.values():
                video.close()

        v3.write_tasks(tmp / v3.TASKS_PATH, list(tasks))
        _write_episodes(tmp, rows)
        episode_stats = [{f: {k[len(f"stats/{f}/"):]: v for k, v in row.items() if k.startswith(f"stats/{f}/")}
                          for f in features} for row in rows]
        v3.write_json(tmp / v3.STATS_PATH, v3.stats_json(v3.aggregate_stats(episode_stats)))
        for f in video_keys:
            features[f]["info"] = v3.video_info(videos[f].path())
        info = {
            "codebase_version": v3.CODEBASE_VERSION, "robot_type": robot_type,
            "total_episodes": len(rows), "total_frames": total, "total_tasks": len(tasks),
            "chunks_size": v3.DEFAULT_CHUNK_SIZE, "data_files_size_in_mb": v3.DEFAULT_DATA_FILE_SIZE_IN_MB,
            "video_files_size_in_mb": v3.DEFAULT_VIDEO_FILE_SIZE_IN_MB, "fps": fps,
            "splits": {"train": f"0:{len(rows)}"}, "data_path": v3.DATA_PATH,
            "video_path": v3.VIDEO_PATH if video_keys else None, "features": features,
        }
        v3.write_json(tmp / v3.INFO_PATH, info)
        v3.write_json(tmp / v3.SIDECAR_PATH, {
            "format": "susie_bench LeRobot export", "version": SIDECAR_VERSION, "susie_bench": _version(),
            "source": {
                "root": str(root), "split": split, "kind": kind, "fingerprint": ds.fingerprint(),
                "collection": None if ds.manifest is None else {
                    k: ds.manifest.get(k) for k in ("format", "version", "config", "block_order")},
            },
            "export": {"fps": fps, "video_codec": video_codec, "encoder_options": v3.encoder_options(video_codec, crf),
                       "pix_fmt": v3.PIX_FMT, "vector_dtype": "float32",
                       "episodes": "one per language window", "has_actions": "action" in features},
            "keys": {feature: key for key, feature, _ in columns},
            "episodes": sidecar_episodes,
        })
    return out


def _arrow_column(values: np.ndarray, type_):
    import pyarrow as pa

    if values.ndim == 2:
        return pa.FixedSizeListArray.from_arrays(pa.array(values.ravel(), type_.value_type), values.shape[1])
    return pa.array(values, type_)


def _write_episodes(root: Path, rows: list[dict[str, Any]]) -> None:
    """``meta/episodes/chunk-*/file-*.parquet``: LeRobot's episode rows (built with
    ``pa.Table.from_pydict`` from Python lists, as LeRobot does), as many per file as fit in
    ``data_files_size_in_mb``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    def table(part: list[dict[str, Any]]):
        return pa.Table.from_pydict({k: [v.tolist() if isinstance(v, np.ndarray) else v for v in (r[k] for r in part)]
                                     for k in part[0]})

    whole = table([{**r, "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0} for r in rows])
    per_row = max(1, whole.nbytes // len(rows))
    per_file = max(1, v3.DEFAULT_DATA_FILE_SIZE_IN_MB * 1024 ** 2 // per_row)
    chunk = file = 0
    for start in range(0, len(rows), per_file):
        if start:
            chunk, file = v3.next_chunk_file(chunk, file)
        part = [{**r, "meta/episodes/chunk_index": chunk, "meta/episodes/file_index": file}
                for r in rows[start:start + per_file]]
        path = root / v3.EPISODES_PATH.format(chunk_index=chunk, file_index=file)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table(part), path, compression="snappy", use_dictionary=True)
