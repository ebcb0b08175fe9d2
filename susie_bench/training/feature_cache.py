"""Feature caches: a trained state encoder run once over every frame of a split, so that policy
heads train on features without touching an image.

    <root>/<encoder sha256[:16]>/<split>-<split dir hash>/
        meta.json          version, encoder (path, sha256, digest), split (path, fingerprint), dims
        frame_ids.npy      (n,) int64, the split's frames in CalvinDataset order
        static.npy         (n, feature_dim) float16, the static camera's features
        gripper.npy        (n, feature_dim) float16, the gripper camera's features
        robot_obs.npy      (n, 15) float32
        rel_actions.npy    (n, 7) float32

A cache is keyed by the encoder model directory's sha256 (its configs and weights,
:func:`susie_bench.provenance.model_dir_sha256`) and the split's
:meth:`~susie_bench.data.calvin_dataset.CalvinDataset.fingerprint`: reused when both match,
rebuilt (into a temporary directory renamed into place, :func:`susie_bench.files.atomic_path`)
when either changes. Frames come from the packed cache (:mod:`susie_bench.data.packed`, built
on first use from the split's files, the state-encoder trainer's keys so that one packed cache
serves both), in batches, with a progress bar.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.data.images import resize_rgb
from susie_bench.data.packed import PackedFrames, build_packed
from susie_bench.files import atomic_path
from susie_bench.models.state_encoder import StateEncoder
from susie_bench.provenance import model_dir_sha256
from susie_bench.text_encoder import CACHE_ENV_VAR

CACHE_VERSION = 1
# What the packed frames hold: everything the encoder trains on and a head needs.
PACKED_KEYS = ("rel_actions", "rgb_gripper", "rgb_static", "robot_obs", "scene_obs")
PACK_DIR = ".packed-state"  # beside the policies' .packed, whose keys differ
IMAGE_KEYS = ("rgb_gripper", "rgb_static")


def default_cache_root() -> Path:
    """``$SUSIE_BENCH_CACHE/features``, by default ``~/.cache/susie_bench/features``."""
    root = os.environ.get(CACHE_ENV_VAR) or Path.home() / ".cache" / "susie_bench"
    return Path(root) / "features"


def packed_frames(ds: CalvinDataset, pack_dir: str | os.PathLike | None = None, progress: bool = False,
                  pack_images: bool = True) -> PackedFrames:
    """The split's packed frames (:data:`PACKED_KEYS`) at ``pack_dir/<split>`` (default
    ``<split dir>/.packed-state``), built on first use; ``pack_images=False`` leaves the images
    in the frame files (a CALVIN-scale split's would not fit the disk twice)."""
    path = Path(pack_dir) / ds.split if pack_dir is not None else ds.dir / PACK_DIR
    return build_packed(ds, PACKED_KEYS, path, progress=progress, file_keys=() if pack_images else IMAGE_KEYS)


def resized(images: np.ndarray, size: int) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> uint8 (B, 3, size, size), resized as the collector and agents do."""
    if images.shape[1:3] != (size, size):
        images = resize_rgb(images, size)
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).contiguous()


@dataclass
class FeatureCache:
    """A split's cached features and low-dimensional data, in memory, rows in frame order."""

    path: Path
    meta: dict
    frame_ids: np.ndarray
    static: np.ndarray
    gripper: np.ndarray
    robot_obs: np.ndarray
    rel_actions: np.ndarray
    rebuilt: bool  # whether this call (re)built it

    def __len__(self) -> int:
        return len(self.frame_ids)

    @classmethod
    def load(cls, path: Path, rebuilt: bool = False) -> FeatureCache:
        meta = json.loads((path / "meta.json").read_text())
        arrays = {name: np.load(path / f"{name}.npy") for name in ("frame_ids", "static", "gripper", "robot_obs",
                                                                    "rel_actions")}
        return cls(path, meta, rebuilt=rebuilt, **arrays)


def cache_path(root: Path, encoder_sha256: str, ds: CalvinDataset) -> Path:
    where = hashlib.sha256(str(ds.dir.resolve()).encode()).hexdigest()[:12]
    return root / encoder_sha256[:16] / f"{ds.split}-{where}"


def feature_cache(encoder_dir: str | os.PathLike, data: str | os.PathLike, split: str = "training", *,
                  cache_root: str | os.PathLike | None = None, pack_dir: str | os.PathLike | None = None,
                  batch_size: int = 128, device: str | torch.device = "cpu", progress: bool = False,
                  pack_images: bool = True) -> FeatureCache:
    """The features of the encoder in ``encoder_dir`` over every frame of ``data``'s ``split``:
    the cache, reused if its encoder sha256 and split fingerprint match, else (re)built."""
    encoder_dir = Path(encoder_dir)
    ds = CalvinDataset(data, split)
    sha = model_dir_sha256(encoder_dir)
    fingerprint = ds.fingerprint()
    path = cache_path(Path(cache_root) if cache_root is not None else default_cache_root(), sha, ds)
    if (path / "meta.json").exists():
        try:
            cached = FeatureCache.load(path)
            if (cached.meta.get("version"), cached.meta.get("encoder", {}).get("sha256"),
                    cached.meta.get("split", {}).get("fingerprint")) == (CACHE_VERSION, sha, fingerprint):
                return cached
        except (OSError, ValueError, KeyError, json.JSONDecodeError):
            pass  # a broken cache is rebuilt below
    if not len(ds):
        raise DatasetError(f"{ds.dir}: no frames to encode")
    encoder = StateEncoder.from_pretrained(encoder_dir, device)
    packed = packed_frames(ds, pack_dir, progress=progress, pack_images=pack_images)
    from tqdm import tqdm

    c, n = encoder.config, len(ds)
    static = np.empty((n, c.feature_dim), np.float16)
    gripper = np.empty((n, c.feature_dim), np.float16)
    ids = ds.frame_ids.astype(np.int64)
    with torch.no_grad(), tqdm(total=n, desc=f"features of {ds.dir}", unit="frame", disable=not progress) as bar:
        for start in range(0, n, batch_size):
            rows = ids[start:start + batch_size]
            images = packed.read(IMAGE_KEYS, rows)
            fs, fg = encoder.features(resized(images["rgb_static"], c.static_size).to(device),
                                      resized(images["rgb_gripper"], c.gripper_size).to(device))
            static[start:start + len(rows)] = fs.cpu().numpy()
            gripper[start:start + len(rows)] = fg.cpu().numpy()
            bar.update(len(rows))
    meta = {"version": CACHE_VERSION, "frames": n, "feature_dim": c.feature_dim,
            "encoder": {"path": str(encoder_dir.resolve()), "sha256": sha, "digest": encoder.digest()},
            "split": {"path": str(ds.dir.resolve()), "fingerprint": fingerprint}}
    with atomic_path(path) as tmp:
        tmp.mkdir()
        np.save(tmp / "frame_ids.npy", ids)
        np.save(tmp / "static.npy", static)
        np.save(tmp / "gripper.npy", gripper)
        np.save(tmp / "robot_obs.npy", packed.get("robot_obs", ids).astype(np.float32))
        np.save(tmp / "rel_actions.npy", packed.get("rel_actions", ids).astype(np.float32))
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")  # last: a cache is whole or absent
    return FeatureCache.load(path, rebuilt=True)
