"""Ground-truth boxes of each bridge-like trajectory's objects, for training MOO on WidowX data
(torch-free; the WidowX counterpart of :mod:`susie_bench.data.boxes`).

A MOO agent detects its instruction's objects once, when the instruction arrives, so a
trajectory needs the boxes of its first frame only: the task's thing (the object of interest)
and its container (the target place; none for a push). They are found by resetting the
trajectory's scene to its recorded placement, which reproduces the first frame exactly
(:func:`susie_bench.collection.bridge.replay` checks that), and segmenting the camera image at
the collection's image size:

    boxes = build_trajectory_boxes(CalvinDataset("data/bridge", "training"))  # reused if up to date
    object_box, target_box = boxes.boxes(frame_id, annotation)                  # None where not visible
    boxes.entities(annotation).masked_instruction   # "put the object of interest in the target place"

The objects come from the trajectory's task, the masked instruction from the caption
(:func:`susie_bench.tasks.widowx.entities.extract_entities`, as the agent reads its
instruction); a caption whose extraction names other objects than the task is counted and
warned about. The cache, ``trajectory_boxes_<size>.npz`` in the split directory, is written
atomically and keyed by a fingerprint of the manifest's trajectories and of this module's
rules; a long build is checkpointed (``.partial.npz``) and resumes after a kill.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.data.calvin_format import save_frame
from susie_bench.envs.boxes import Box
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.envs.widowx.segmentation import ObjectLocator
from susie_bench.tasks.entities import Entities
from susie_bench.tasks.widowx.entities import extract_entities

TRAJECTORY_BOXES_VERSION = 1  # bump when the rules or the file format change
NO_BOX = -1


def trajectory_boxes_path(split_dir: str | Path, size: int) -> Path:
    return Path(split_dir) / f"trajectory_boxes_{size}.npz"


def _records(ds: CalvinDataset) -> list[dict[str, Any]]:
    """The manifest records of the split's trajectories, in annotation order."""
    manifest = ds.manifest or {}
    if manifest.get("format") != "bridge":
        raise DatasetError(f"{ds.dir}: not a bridge-like robot collection (format {manifest.get('format')!r}); "
                           "trajectory boxes need its recorded scenes, tasks and placements")
    trajectories = manifest["trajectories"]
    records = [trajectories.get(f"{a:07d}") for a in range(len(ds.annotations))]
    if any(r is None for r in records):
        raise DatasetError(f"{ds.dir}: the language windows and the manifest's trajectories disagree")
    return records


def fingerprint(records: list[dict[str, Any]], size: int) -> str:
    """Hash of the trajectories' manifest records (:func:`_records`) and of this module's rules."""
    digest = hashlib.sha256(f"trajectory boxes v{TRAJECTORY_BOXES_VERSION} size={size}\n".encode())
    digest.update(json.dumps(records, sort_keys=True).encode())
    return digest.hexdigest()


def _row(box: Box | None) -> list[int]:
    return [NO_BOX] * 4 if box is None else [int(v) for v in box]


def _box(row: np.ndarray) -> Box | None:
    return None if row[0] == NO_BOX else tuple(int(v) for v in row)


def _task_objects(task: str) -> tuple[str, str | None]:
    """(thing, container or None) of a bridge task name ``family:thing:container-or-direction``."""
    family, thing, other = task.split(":")
    return thing, (other if family != "move" else None)


class TrajectoryBoxes:
    """Reads a split's trajectory boxes: ``boxes(frame_id, annotation)`` (the trajectory's first
    frame's, whatever frame of it is asked for) and ``entities(annotation)``; boxes in pixels of
    the camera image at ``size``. The interface of :class:`~susie_bench.data.boxes.EntityBoxes`
    that :class:`~susie_bench.data.moo.MooTrainingDataset` reads."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            with np.load(self.path) as npz:
                data = {key: npz[key] for key in npz.files}
        except (OSError, ValueError, EOFError) as e:
            raise DatasetError(f"{self.path}: unreadable trajectory boxes ({type(e).__name__}: {e})") from None
        if int(data.get("version", -1)) != TRAJECTORY_BOXES_VERSION or not bool(data.get("complete", False)):
            raise DatasetError(f"{self.path}: not complete trajectory boxes of version {TRAJECTORY_BOXES_VERSION}")
        self.fingerprint, self.size = str(data["fingerprint"]), int(data["size"])
        self.object_box, self.target_box = data["object_box"], data["target_box"]
        self._entities = [Entities(o or None, t or None, m) for o, t, m in
                          zip(data["object_name"].tolist(), data["target_name"].tolist(), data["masked_instruction"].tolist())]
        self.disagreements = int(data["disagree"].sum())  # captions read as naming other objects

    def __getstate__(self) -> dict:
        return {"path": self.path}  # DataLoader workers re-read the file

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"])

    def __len__(self) -> int:
        return len(self._entities)

    def entities(self, annotation: int) -> Entities:
        return self._entities[annotation]

    def boxes(self, frame_id: int, annotation: int) -> tuple[Box | None, Box | None]:
        return _box(self.object_box[annotation]), _box(self.target_box[annotation])


def build_trajectory_boxes(ds: CalvinDataset, *, progress: bool = True,
                           checkpoint_seconds: float = 60.0) -> TrajectoryBoxes:
    """The trajectory boxes of a bridge-like split: reused if up to date, else built (resuming a
    checkpoint of the same data if there is one)."""
    from tqdm import tqdm

    records = _records(ds)
    size = int(ds.manifest["config"]["image_size"])
    key = fingerprint(records, size)
    path = trajectory_boxes_path(ds.dir, size)
    if path.exists():
        try:
            cached = TrajectoryBoxes(path)
            if cached.fingerprint == key:
                return cached
        except DatasetError:
            pass  # an old or broken cache is rebuilt
    partial = path.with_name(path.name.removesuffix(".npz") + ".partial.npz")
    rows: dict[str, list] = {"object_box": [], "target_box": [], "object_name": [], "target_name": [],
                             "masked_instruction": [], "disagree": []}
    if partial.exists():
        try:
            with np.load(partial) as npz:
                if str(npz["fingerprint"]) == key:
                    rows = {name: npz[name].tolist() for name in rows}
        except (OSError, ValueError, EOFError, KeyError):
            pass  # a broken checkpoint: start over

    def arrays(complete: bool) -> dict[str, np.ndarray]:
        return {"object_box": np.asarray(rows["object_box"], np.int16).reshape(-1, 4),
                "target_box": np.asarray(rows["target_box"], np.int16).reshape(-1, 4),
                "object_name": np.asarray(rows["object_name"], dtype=str),
                "target_name": np.asarray(rows["target_name"], dtype=str),
                "masked_instruction": np.asarray(rows["masked_instruction"], dtype=str),
                "disagree": np.asarray(rows["disagree"], dtype=bool),
                "fingerprint": np.asarray(key), "size": np.asarray(size),
                "version": np.asarray(TRAJECTORY_BOXES_VERSION), "complete": np.asarray(complete)}

    envs: dict[str, tuple[WidowXEnv, ObjectLocator]] = {}
    bar = tqdm(total=len(records), initial=len(rows["object_box"]), desc=f"trajectory boxes {ds.dir}",
               unit="trajectory", disable=not progress)
    last = time.monotonic()
    try:
        for record in records[len(rows["object_box"]):]:
            if record["scene"] not in envs:
                env = WidowXEnv(record["scene"], obs_mode="state")
                envs[record["scene"]] = (env, ObjectLocator(env.model, size))
            env, locator = envs[record["scene"]]
            env.reset(options={"layout": record["layout"]})
            thing, container = _task_objects(record["task"])
            found = locator.boxes(env, (thing, container))
            read = extract_entities(record["instruction"], env.scene.objects)
            rows["object_box"].append(_row(found[thing]))
            rows["target_box"].append(_row(found.get(container)))
            rows["object_name"].append(thing)
            rows["target_name"].append(container or "")
            rows["masked_instruction"].append(read.masked_instruction)
            rows["disagree"].append((read.object, read.target) != (thing, container))
            bar.update(1)
            if time.monotonic() - last > checkpoint_seconds:
                save_frame(partial, arrays(complete=False))
                last = time.monotonic()
    finally:
        bar.close()
        for env, locator in envs.values():
            locator.close()
            env.close()
    save_frame(path, arrays(complete=True))
    partial.unlink(missing_ok=True)
    boxes = TrajectoryBoxes(path)
    if boxes.disagreements:
        warnings.warn(f"{ds.dir}: {boxes.disagreements} of {len(boxes)} captions name other objects than their "
                      "task; their boxes are the task's, their masked instructions the caption's reading")
    return boxes
