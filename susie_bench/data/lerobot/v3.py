"""LeRobotDataset v3.0 on disk, as LeRobot's own writer (lerobot >= 0.4, ``LeRobotDataset``)
lays it out, written and read with pyarrow and PyAV alone (no lerobot, torch or pandas):

    meta/info.json                                   codebase_version "v3.0", fps, features, totals, templates
    meta/stats.json                                  per feature: min, max, mean, std, count, q01 .. q99
    meta/tasks.parquet                               task_index, the task string as the (pandas) index
    meta/episodes/chunk-000/file-000.parquet         one row per episode: tasks, length, where its rows
                                                     and video frames are, its stats/<feature>/<stat>
    data/chunk-000/file-000.parquet                  one row per frame: the non-video features and
                                                     timestamp, frame_index, episode_index, index, task_index
    videos/<key>/chunk-000/file-000.mp4              every episode's frames of camera <key>, one after another

Files roll over as LeRobot's do: a data or episodes file holds episodes until it would pass
``data_files_size_in_mb`` (100), a video file until ``video_files_size_in_mb`` (200); after
``chunks_size`` (1000) files the chunk index moves on. An episode is never split between files.
Sizes here are counted in bytes of arrow data and of muxed video packets (deterministic), not
read back from the files being written.

Statistics follow ``lerobot.datasets.compute_stats``: vectors per dimension over an episode's
frames; images per channel over sampled frames (every frame up to 100, then a sub-sample),
scaled to [0, 1], shaped (3, 1, 1); ``count`` is the number of frames. The quantiles are exact
(``numpy.quantile``) where LeRobot estimates them from 5000-bin histograms. ``stats.json``
aggregates the episodes' stats with LeRobot's formulas (count-weighted means and quantiles, the
pooled variance).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

CODEBASE_VERSION = "v3.0"
DEFAULT_CHUNK_SIZE = 1000  # files per chunk directory
DEFAULT_DATA_FILE_SIZE_IN_MB = 100
DEFAULT_VIDEO_FILE_SIZE_IN_MB = 200
CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE_PATTERN + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
# Ours: where an export came from. LeRobot reads only the files above and ignores this one.
SIDECAR_PATH = "meta/susie_bench.json"

# What LeRobot adds to every dataset's features, in its order (after the dataset's own).
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{int(q * 100):02d}" for q in QUANTILES)

# LeRobot's video codecs, as it spells them, and the PyAV encoder behind each. LeRobot's
# default is libsvtav1 (AV1) in yuv420p with a keyframe every 2 frames, CRF 30, preset 12.
VIDEO_CODECS = {"libsvtav1": "libsvtav1", "h264": "libx264", "hevc": "libx265"}
DEFAULT_VIDEO_CODEC = "libsvtav1"
DEFAULT_CRF = 30
GOP = 2
PIX_FMT = "yuv420p"
# LeRobot's decoders look a frame up by timestamp within this tolerance.
TIMESTAMP_TOLERANCE_S = 1e-4


class LeRobotError(ValueError):
    """A LeRobot dataset is not what this module writes or reads, or cannot be written as asked."""


def next_chunk_file(chunk_index: int, file_index: int, chunks_size: int = DEFAULT_CHUNK_SIZE) -> tuple[int, int]:
    """LeRobot's ``update_chunk_file_indices``: the file after ``(chunk, file)``."""
    return (chunk_index + 1, 0) if file_index == chunks_size - 1 else (chunk_index, file_index + 1)


# -- features -----------------------------------------------------------------------------------
def vector_feature(length: int, names: Sequence[str] | None, dtype: str = "float32") -> dict[str, Any]:
    if names is not None and len(names) != length:
        raise ValueError(f"{len(names)} names for a feature of length {length}")
    return {"dtype": dtype, "shape": [int(length)], "names": list(names) if names is not None else None}


def video_feature(height: int, width: int) -> dict[str, Any]:
    # "info" is filled in from the written file (video_info) once it exists.
    return {"dtype": "video", "shape": [int(height), int(width), 3], "names": ["height", "width", "channels"],
            "info": None}


def arrow_type(feature: dict[str, Any]):
    """The arrow type LeRobot (through Hugging Face ``datasets``) stores a non-video feature as."""
    import pyarrow as pa

    scalar = pa.from_numpy_dtype(np.dtype(feature["dtype"]))
    shape = list(feature["shape"])
    if shape == [1]:
        return scalar
    if len(shape) == 1:
        return pa.list_(scalar, shape[0])
    raise LeRobotError(f"features of shape {shape} are not supported (vectors and scalars only)")


def data_schema(features: dict[str, dict[str, Any]]):
    import pyarrow as pa

    return pa.schema([(name, arrow_type(ft)) for name, ft in features.items() if ft["dtype"] != "video"])


def column_to_numpy(column) -> np.ndarray:
    """A parquet column (scalars, or fixed- or variable-size lists of equal length) as a numpy array."""
    import pyarrow as pa

    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if pa.types.is_fixed_size_list(column.type) or pa.types.is_list(column.type) \
            or pa.types.is_large_list(column.type):
        if column.null_count:
            raise LeRobotError("a list column has missing values")
        values = column.flatten().to_numpy(zero_copy_only=False)
        return values.reshape(len(column), -1) if len(column) else values.reshape(0, 0)
    return column.to_numpy(zero_copy_only=False)


# -- statistics ---------------------------------------------------------------------------------
def _sample_indices(length: int) -> np.ndarray:
    """LeRobot's ``sample_indices``: every frame up to 100, then about length ** 0.75 of them."""
    samples = max(min(100, length), min(int(length ** 0.75), 10_000))
    return np.round(np.linspace(0, length - 1, samples)).astype(int)


def _stats(values: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """(samples, dims) -> per-dimension stats (float64)."""
    values = values.astype(np.float64, copy=False)
    stats = {"min": values.min(0), "max": values.max(0), "mean": values.mean(0), "std": values.std(0),
             "count": np.array([count], dtype=np.int64)}
    for key, q in zip(QUANTILE_KEYS, np.quantile(values, QUANTILES, axis=0)):
        stats[key] = q
    return stats


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """An episode's stats of a (frames,) or (frames, dims) feature; scalars give shape (1,)."""
    values = np.asarray(values)
    return _stats(values.reshape(len(values), -1), len(values))


def image_stats(images: np.ndarray) -> dict[str, np.ndarray]:
    """An episode's stats of (frames, H, W, 3) uint8 images: per channel over LeRobot's sample
    of frames (downsampled as LeRobot does above 300 px), in [0, 1], shaped (3, 1, 1)."""
    sampled = images[_sample_indices(len(images))]
    height, width = sampled.shape[1:3]
    if max(height, width) >= 300:  # LeRobot's auto_downsample_height_width
        step = int(width / 150) if width > height else int(height / 150)
        sampled = sampled[:, ::step, ::step]
    stats = _uint8_stats(sampled.reshape(-1, sampled.shape[-1]), len(sampled))
    return {k: v if k == "count" else (v / 255.0).reshape(-1, 1, 1) for k, v in stats.items()}


def _uint8_stats(values: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """:func:`_stats` of (samples, channels) uint8 values from per-channel 256-bin histograms
    (the same numbers, quantiles included, at a small part of the cost of sorting)."""
    levels = np.arange(256, dtype=np.float64)
    columns: dict[str, list[float]] = {k: [] for k in ("min", "max", "mean", "std", *QUANTILE_KEYS)}
    for channel in range(values.shape[1]):
        counts = np.bincount(values[:, channel], minlength=256).astype(np.float64)
        n = counts.sum()
        mean = (counts * levels).sum() / n
        present = np.flatnonzero(counts)
        columns["min"].append(levels[present[0]])
        columns["max"].append(levels[present[-1]])
        columns["mean"].append(mean)
        columns["std"].append(np.sqrt((counts * (levels - mean) ** 2).sum() / n))
        cumulative = np.cumsum(counts)
        for key, q in zip(QUANTILE_KEYS, QUANTILES):  # numpy's default (linear) quantile
            h = (n - 1) * q
            low = int(np.floor(h))
            below, above = np.searchsorted(cumulative, [low, min(low + 1, n - 1)], side="right")
            columns[key].append(levels[below] + (h - low) * (levels[above] - levels[below]))
    stats = {k: np.array(v) for k, v in columns.items()}
    stats["count"] = np.array([count], dtype=np.int64)
    return {k: stats[k] for k in ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)}


def aggregate_stats(stats_list: Sequence[dict[str, dict[str, np.ndarray]]]) -> dict[str, dict[str, np.ndarray]]:
    """LeRobot's ``aggregate_stats``: min of mins, max of maxes, count-weighted means and
    quantiles, the pooled standard deviation; features in first-seen order."""
    keys: list[str] = []
    for stats in stats_list:
        keys += [k for k in stats if k not in keys]
    out = {}
    for key in keys:
        parts = [s[key] for s in stats_list if key in s]
        means = np.stack([p["mean"] for p in parts])
        counts = np.stack([p["count"] for p in parts]).astype(np.float64)
        total = counts.sum(axis=0)
        while counts.ndim < means.ndim:
            counts = counts[..., None]
        mean = (means * counts).sum(axis=0) / total
        variance = ((np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2) * counts).sum(axis=0) / total
        agg = {"min": np.min(np.stack([p["min"] for p in parts]), axis=0),
               "max": np.max(np.stack([p["max"] for p in parts]), axis=0),
               "mean": mean, "std": np.sqrt(variance),
               "count": np.stack([p["count"] for p in parts]).sum(axis=0)}
        for q in QUANTILE_KEYS:
            if all(q in p for p in parts):
                agg[q] = (np.stack([p[q] for p in parts]) * counts).sum(axis=0) / total
        out[key] = agg
    return out


def stats_json(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
    return {key: {k: np.asarray(v).tolist() for k, v in ft.items()} for key, ft in stats.items()}


# -- small files --------------------------------------------------------------------------------
def write_json(path: Path, obj: Any) -> None:
    """As LeRobot writes its JSON files (indent 4, UTF-8 kept)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=4, ensure_ascii=False), encoding="utf-8")


def write_tasks(path: Path, tasks: Sequence[str]) -> None:
    """``meta/tasks.parquet`` as LeRobot writes it with pandas (``DataFrame({"task_index": ...},
    index=tasks).to_parquet``): a task_index column and the task strings as the frame's index,
    so that ``pandas.read_parquet`` gives LeRobot its task -> index table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
             "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "__index_level_0__": pa.array(list(tasks), pa.string())})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), path, compression="snappy")


def read_tasks(path: Path) -> dict[int, str]:
    """task_index -> task string of a ``tasks.parquet`` (the pandas index LeRobot writes, or a
    plain ``task`` column)."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    names = table.column_names
    text = "task" if "task" in names else "__index_level_0__" if "__index_level_0__" in names else None
    if text is None and table.schema.metadata and b"pandas" in table.schema.metadata:
        index = json.loads(table.schema.metadata[b"pandas"]).get("index_columns") or []
        text = index[0] if index and isinstance(index[0], str) and index[0] in names else None
    if text is None or "task_index" not in names:
        raise LeRobotError(f"{path}: no task_index and task columns (has {names})")
    return {int(i): str(t) for i, t in zip(table.column("task_index").to_pylist(), table.column(text).to_pylist())}


# -- parquet files that roll over ------------------------------------------------------------------
class RollingParquet:
    """Episodes' tables appended to ``template`` files, a new file whenever the current one
    would pass ``limit_mb`` (LeRobot's rule; an episode never spans two files)."""

    def __init__(self, root: Path, template: str, schema, limit_mb: int, chunks_size: int = DEFAULT_CHUNK_SIZE):
        self.root, self.template, self.schema = root, template, schema
        self.limit, self.chunks_size = limit_mb * 1024 ** 2, chunks_size
        self.chunk = self.file = 0
        self.writer = None
        self.bytes = self.rows = 0

    def write(self, table) -> tuple[int, int]:
        """Append one episode's rows; returns the (chunk, file) they went to."""
        import pyarrow.parquet as pq

        if self.writer is not None and self.rows:
            estimate = self.bytes + self.bytes / self.rows * table.num_rows
            if estimate >= self.limit:
                self.close()
                self.chunk, self.file = next_chunk_file(self.chunk, self.file, self.chunks_size)
        if self.writer is None:
            path = self.root / self.template.format(chunk_index=self.chunk, file_index=self.file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = pq.ParquetWriter(path, self.schema, compression="snappy", use_dictionary=True)
            self.bytes = self.rows = 0
        self.writer.write_table(table.cast(self.schema))
        self.bytes += table.nbytes
        self.rows += table.num_rows
        return self.chunk, self.file

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


# -- video -------------------------------------------------------------------------------------
def _quiet_svt() -> None:
    # SVT-AV1 prints its configuration to stderr for every stream it opens; errors only, unless
    # the caller chose a level.
    os.environ.setdefault("SVT_LOG", "1")


def encoder_options(codec: str, crf: int) -> dict[str, str]:
    """LeRobot's ``_get_codec_options`` for the software encoders (g=2, crf, libsvtav1 preset 12)."""
    options = {"g": str(GOP), "crf": str(crf)}
    if codec == "libsvtav1":
        options["preset"] = "12"
    return options


def check_codec(codec: str) -> str:
    """The PyAV encoder for one of LeRobot's codec names, or LeRobotError."""
    import av

    if codec not in VIDEO_CODECS:
        raise LeRobotError(f"unknown video codec {codec!r}; LeRobot's are {sorted(VIDEO_CODECS)}")
    try:
        av.codec.Codec(VIDEO_CODECS[codec], "w")
    except Exception:  # noqa: BLE001 - PyAV raises several kinds for an unknown encoder
        raise LeRobotError(f"this PyAV's ffmpeg has no {VIDEO_CODECS[codec]} encoder "
                           f"for --video-codec {codec}") from None
    return VIDEO_CODECS[codec]


class RollingVideo:
    """One camera's frames, episode after episode, as mp4 files at ``fps`` (frame ``n`` of a
    file at ``n / fps`` s), a new file whenever the current one would pass ``limit_mb``."""

    def __init__(self, root: Path, key: str, fps: int, codec: str = DEFAULT_VIDEO_CODEC, crf: int = DEFAULT_CRF,
                 limit_mb: int = DEFAULT_VIDEO_FILE_SIZE_IN_MB, chunks_size: int = DEFAULT_CHUNK_SIZE):
        self.root, self.key, self.fps = root, key, int(fps)
        self.encoder, self.options = check_codec(codec), encoder_options(codec, crf)
        self.limit, self.chunks_size = limit_mb * 1024 ** 2, chunks_size
        self.chunk = self.file = 0
        self.container = self.stream = None
        self.frames = self.bytes = 0
        self.size: tuple[int, int] | None = None

    def path(self, chunk: int = 0, file: int = 0) -> Path:
        return self.root / VIDEO_PATH.format(video_key=self.key, chunk_index=chunk, file_index=file)

    def add_episode(self, images: np.ndarray) -> dict[str, Any]:
        """Encode one episode's (frames, H, W, 3) uint8 images; returns its episode columns."""
        import av

        if self.size is None:
            self.size = images.shape[1:3]
        elif images.shape[1:3] != self.size:
            raise LeRobotError(f"{self.key}: images of {images.shape[1:3]} after {self.size}; one size per camera")
        if self.container is not None and self.frames:
            if self.bytes + self.bytes / self.frames * len(images) >= self.limit:
                self.close()
                self.chunk, self.file = next_chunk_file(self.chunk, self.file, self.chunks_size)
        if self.container is None:
            _quiet_svt()
            path = self.path(self.chunk, self.file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.container = av.open(str(path), "w")
            self.stream = self.container.add_stream(self.encoder, self.fps, options=self.options)
            self.stream.pix_fmt = PIX_FMT
            self.stream.height, self.stream.width = self.size
            self.frames = self.bytes = 0
        first = self.frames
        try:
            for image in images:
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
                frame.pts, frame.time_base = self.frames, Fraction(1, self.fps)
                self._mux(self.stream.encode(frame))
                self.frames += 1
        except av.error.FFmpegError as e:
            raise LeRobotError(f"{self.key}: the {self.encoder} encoder refused a {self.size[1]}x{self.size[0]} "
                               f"frame ({e}); try --video-codec libsvtav1") from None
        return {f"videos/{self.key}/chunk_index": self.chunk, f"videos/{self.key}/file_index": self.file,
                f"videos/{self.key}/from_timestamp": first / self.fps,
                f"videos/{self.key}/to_timestamp": self.frames / self.fps}

    def _mux(self, packets: Iterable) -> None:
        for packet in packets:
            self.bytes += packet.size
            self.container.mux(packet)

    def close(self) -> None:
        if self.container is not None:
            self._mux(self.stream.encode())
            self.container.close()
            self.container = self.stream = None


def video_info(path: Path) -> dict[str, Any]:
    """LeRobot's ``get_video_info`` of a written file: what the stream is, read back from it."""
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        info = {
            "video.height": stream.height, "video.width": stream.width,
            "video.codec": stream.codec.canonical_name, "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False, "video.fps": int(stream.base_rate),
            "video.channels": 3,  # yuv420p: LeRobot's get_video_pixel_channels
            "has_audio": len(container.streams.audio) > 0,
        }
    return info


class VideoCursor:
    """Frames of one camera by timestamp, decoding each file once from start to end while the
    requested times increase (as an importer asks for them); reopens a file to go back."""

    def __init__(self, tolerance_s: float = TIMESTAMP_TOLERANCE_S):
        self.tolerance = tolerance_s
        self.path: Path | None = None
        self.container = None
        self.frames = None
        self.current: tuple[float, Any] | None = None

    def _open(self, path: Path) -> None:
        import av

        self.close()
        if not path.is_file():
            raise LeRobotError(f"{path}: video file not found")
        self.container = av.open(str(path))
        self.frames = self.container.decode(video=0)
        self.path, self.current = path, None

    def _advance(self) -> bool:
        try:
            frame = next(self.frames)
        except StopIteration:
            return False
        self.current = (float(frame.time), frame)
        return True

    def frame_at(self, path: Path, t: float) -> np.ndarray:
        """The (H, W, 3) uint8 frame of ``path`` shown at ``t`` seconds."""
        if path != self.path or (self.current is not None and self.current[0] > t + self.tolerance):
            self._open(path)
        while self.current is None or self.current[0] < t - self.tolerance:
            if not self._advance():
                raise LeRobotError(f"{path}: no frame at {t:.4f} s (the video ends at "
                                   f"{self.current[0] if self.current else 0:.4f} s)")
        if abs(self.current[0] - t) > self.tolerance:
            raise LeRobotError(f"{path}: no frame at {t:.4f} s (nearest at {self.current[0]:.4f} s)")
        return self.current[1].to_ndarray(format="rgb24")

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
        self.container = self.frames = self.current = self.path = None
