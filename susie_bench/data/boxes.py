"""Ground-truth boxes of each language window's entities, for training MOO (torch-free).

For every language annotation of a split, the entities its instruction names
(:func:`~susie_bench.tasks.calvin.entities.extract_entities`) are located in every frame of its
window: a :class:`CalvinEnv` of the frame's scene is reset to the frame's ``robot_obs`` and
``scene_obs`` and the static camera is segmented (one render per frame, both entities):

    boxes = build_boxes(CalvinDataset("data/abc_d", "training"))   # reused if up to date
    object_box, target_box = boxes.boxes(frame_id)                  # None where not visible

The cache is one file in the split directory, ``entity_boxes_<size>.npz``, written atomically
and keyed by a fingerprint of the split's index files (frame ranges, scenes, language
annotations) and of this module's rules, so it is rebuilt when the data or the rules change
and reused otherwise. A frame rewritten without its index files changing is not noticed.
A long build is checkpointed (``entity_boxes_<size>.partial.npz``, every
``checkpoint_seconds``) and resumes from there after a kill.

A frame lies in several windows when CALVIN's windows overlap: its boxes are kept per
(window, frame), and ``boxes(frame_id)`` without a window gives those of the first window
holding the frame, the one :class:`~susie_bench.data.torch_dataset.CalvinTrainingDataset`
labels it with. A frame whose state the env refuses to reset to (CALVIN's own recordings
can sink a block a little deeper than the env allows) has no boxes and is counted in
``failed_frames``.
"""

from __future__ import annotations

import hashlib
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.envs.calvin.env import CalvinEnv
from susie_bench.envs.calvin.geometry import BLOCK_NAMES, BUTTON_TRAVEL, DRAWER_TRAVEL, SWITCH_TRAVEL, SceneLayout
from susie_bench.envs.calvin.robot import FINGER_TRAVEL
from susie_bench.envs.boxes import Box
from susie_bench.envs.calvin.segmentation import STATIC_IMAGE_SIZE, EntityLocator
from susie_bench.tasks.calvin.entities import extract_entities
from susie_bench.tasks.entities import Entities

BOXES_VERSION = 1  # bump when the entity table, the block rules or the file format change
NO_BOX = -1
INDEX_FILES = (calvin_format.EP_START_END_FILE, calvin_format.SCENE_INFO_FILE, f"{calvin_format.LANG_DIR}/{calvin_format.LANG_FILE}")
SCENE_LETTERS = {name: letter for letter, name in calvin_format.SCENE_NAMES.items()}  # "calvin_scene_D" -> "D"


def boxes_path(split_dir: str | os.PathLike, size: int) -> Path:
    return Path(split_dir) / f"entity_boxes_{size}.npz"


def static_image_size(ds: CalvinDataset) -> int:
    """The side of the split's static camera images (our collections can use other sizes than
    CALVIN's 200), read from its first labelled frame; 200 for a split without windows."""
    if not ds.annotations:
        return STATIC_IMAGE_SIZE
    h, w = ds.frame(ds.annotations[0].start, keys=("rgb_static",))["rgb_static"].shape[:2]
    if h != w:
        raise DatasetError(f"{ds.dir}: static images are {h}x{w}; entity boxes need square ones")
    return int(h)


def _partial_path(path: Path) -> Path:
    return path.with_name(path.name.removesuffix(".npz") + ".partial.npz")


def fingerprint(ds: CalvinDataset, size: int, min_pixels: int = 1) -> str:
    """Hash of the split's index files and of what decides the boxes (rules, size)."""
    digest = hashlib.sha256(f"entity boxes v{BOXES_VERSION} size={size} min_pixels={min_pixels}\n".encode())
    for name in INDEX_FILES:
        path = ds.dir / name
        digest.update(name.encode() + (path.read_bytes() if path.exists() else b"-"))
    return digest.hexdigest()


# -- the file ---------------------------------------------------------------------------------
def _box_row(box: Box | None) -> list[int]:
    return [NO_BOX] * 4 if box is None else [int(round(v)) for v in box]


def _box_of(row: np.ndarray) -> Box | None:
    return None if row[0] == NO_BOX else tuple(int(v) for v in row)


@dataclass
class _Rows:
    """What a build has computed so far: one row per (window, frame), windows in order."""

    annotation: list[int]
    frame_id: list[int]
    object_box: list[list[int]]
    target_box: list[list[int]]
    failed: list[bool]
    annotations_done: int = 0

    @classmethod
    def empty(cls) -> "_Rows":
        return cls([], [], [], [], [])

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "annotation": np.asarray(self.annotation, dtype=np.int32),
            "frame_id": np.asarray(self.frame_id, dtype=np.int64),
            "object_box": np.asarray(self.object_box, dtype=np.int16).reshape(-1, 4),
            "target_box": np.asarray(self.target_box, dtype=np.int16).reshape(-1, 4),
            "failed": np.asarray(self.failed, dtype=bool),
            "annotations_done": np.asarray(self.annotations_done),
        }

    @classmethod
    def from_file(cls, npz) -> "_Rows":
        return cls(npz["annotation"].tolist(), npz["frame_id"].tolist(), npz["object_box"].tolist(),
                   npz["target_box"].tolist(), npz["failed"].tolist(), int(npz["annotations_done"]))


def _write(path: Path, rows: _Rows, entities: list[Entities], key: str, size: int, complete: bool) -> None:
    calvin_format.save_frame(path, {
        **rows.arrays(),
        "object_name": np.asarray([e.object or "" for e in entities], dtype=str),
        "target_name": np.asarray([e.target or "" for e in entities], dtype=str),
        "masked_instruction": np.asarray([e.masked_instruction for e in entities], dtype=str),
        "fingerprint": np.asarray(key), "size": np.asarray(size), "version": np.asarray(BOXES_VERSION),
        "complete": np.asarray(complete),
    })


class EntityBoxes:
    """Reads a split's boxes cache: ``boxes(frame_id, annotation=None)`` and each annotation's
    ``entities(annotation)``. Boxes are in pixels of the static image at ``size``."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            with np.load(self.path) as npz:
                data = {key: npz[key] for key in npz.files}
        except (OSError, ValueError, EOFError) as e:
            raise DatasetError(f"{self.path}: unreadable boxes cache ({type(e).__name__}: {e})") from None
        if int(data.get("version", -1)) != BOXES_VERSION or not bool(data.get("complete", False)):
            raise DatasetError(f"{self.path}: not a complete boxes cache of version {BOXES_VERSION}")
        self.fingerprint, self.size = str(data["fingerprint"]), int(data["size"])
        names = zip(data["object_name"].tolist(), data["target_name"].tolist(), data["masked_instruction"].tolist())
        self._entities = [Entities(o or None, t or None, m) for o, t, m in names]
        self.annotation, self.frame_id = data["annotation"].astype(np.int64), data["frame_id"]
        self.object_box, self.target_box, self.failed = data["object_box"], data["target_box"], data["failed"]
        # Rows ordered by (frame, window): the first row of a frame is its first window's.
        self._stride = max(len(self._entities), 1)
        keys = self.frame_id * self._stride + self.annotation
        self._order = np.argsort(keys, kind="stable")
        self._keys = keys[self._order]

    def __getstate__(self) -> dict:
        return {"path": self.path}  # DataLoader workers re-read the file instead of a pickled copy

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"])

    def __len__(self) -> int:
        return len(self.frame_id)

    @property
    def failed_frames(self) -> int:
        return int(self.failed.sum())

    def entities(self, annotation: int) -> Entities:
        return self._entities[annotation]

    def _row(self, frame_id: int, annotation: int | None) -> int | None:
        key = int(frame_id) * self._stride + (0 if annotation is None else int(annotation))
        k = int(np.searchsorted(self._keys, key))
        if k == len(self._keys):
            return None
        found = int(self._keys[k])
        if (annotation is None and found // self._stride == frame_id) or found == key:
            return int(self._order[k])
        return None

    def boxes(self, frame_id: int, annotation: int | None = None) -> tuple[Box | None, Box | None]:
        """(object box, target box) of ``frame_id`` in window ``annotation`` (default: the
        first window holding it); (None, None) for a frame in no window."""
        row = self._row(frame_id, annotation)
        if row is None:
            return None, None
        return _box_of(self.object_box[row]), _box_of(self.target_box[row])


# -- building -----------------------------------------------------------------------------------
def env_state(robot_obs: np.ndarray, scene_obs: np.ndarray, block_order: tuple[str, ...],
              scene: SceneLayout) -> dict[str, np.ndarray]:
    """The ``env.reset`` options for a recorded frame of ``scene``: ``scene_obs`` with the
    blocks' poses in the env's order (red, blue, pink), and the gripper width and the door,
    drawer, button and switch joints clipped into the ranges reset accepts. The simulation
    itself leaves them by a few millimetres (fingers closing on nothing reach -3 mm, wide open
    0.0801; the sprung button rebounds to -1.5 mm), and reset clips what it sets anyway, so
    clipping here moves nothing by more than that."""
    poses = {color: scene_obs[6 + 6 * i: 12 + 6 * i] for i, color in enumerate(block_order)}
    scene_state = np.concatenate([scene_obs[:6], *(poses[b.removesuffix("_block")] for b in BLOCK_NAMES)])
    travel = (scene.slider_travel, DRAWER_TRAVEL, BUTTON_TRAVEL, SWITCH_TRAVEL)
    scene_state[0:4] = np.clip(scene_state[0:4], 0.0, travel)
    robot_state = np.array(robot_obs, dtype=np.float64)
    robot_state[6] = np.clip(robot_state[6], 0.0, 2 * FINGER_TRAVEL)
    return {"robot_obs": robot_state, "scene_obs": scene_state}


class _SceneLocators:
    """One state-only env and its locator per scene, made when first needed."""

    def __init__(self, size: int, min_pixels: int):
        self.size, self.min_pixels = size, min_pixels
        self._made: dict[str, tuple[CalvinEnv, EntityLocator]] = {}

    def get(self, scene: str) -> tuple[CalvinEnv, EntityLocator]:
        if scene not in self._made:
            env = CalvinEnv(scene, obs_mode="state")
            self._made[scene] = (env, EntityLocator(env.model, self.size, self.min_pixels))
        return self._made[scene]

    def close(self) -> None:
        for env, locator in self._made.values():
            locator.close()
            env.close()


def _frame_scene(ds: CalvinDataset, frame_id: int) -> str:
    name = ds.scene_of(frame_id)
    if name not in SCENE_LETTERS:
        raise DatasetError(f"{ds.dir}: frame {frame_id} lies in no known scene of {calvin_format.SCENE_INFO_FILE} "
                           f"({ds.scene_info}); its boxes need the scene")
    return SCENE_LETTERS[name]


def window_boxes(ds: CalvinDataset, annotation: int, locators: _SceneLocators) -> tuple[list, list, list]:
    """(object boxes, target boxes, failed flags) of every frame of one window."""
    ann = ds.annotations[annotation]
    entities = extract_entities(ann.instruction)
    objects, targets, failed = [], [], []
    for frame_id in range(ann.start, ann.end + 1):
        frame = ds.frame(frame_id, keys=("robot_obs", "scene_obs"))
        env, locator = locators.get(_frame_scene(ds, frame_id))
        try:
            env.reset(options=env_state(frame["robot_obs"], frame["scene_obs"], ds.block_order(frame_id), env.layout))
        except ValueError:  # a state the env refuses (see the module docstring)
            object_box, target_box, refused = None, None, True
        else:
            object_box, target_box = locator.boxes(env, entities.object, entities.target)
            refused = False
        objects.append(object_box)
        targets.append(target_box)
        failed.append(refused)
    return objects, targets, failed


def _resume_rows(partial: Path, key: str) -> _Rows:
    if not partial.exists():
        return _Rows.empty()
    try:
        with np.load(partial) as npz:
            if str(npz["fingerprint"]) == key and int(npz["version"]) == BOXES_VERSION:
                return _Rows.from_file(npz)
    except (OSError, ValueError, EOFError, KeyError):
        pass  # a broken checkpoint: start over
    return _Rows.empty()


def build_boxes(ds: CalvinDataset, size: int | None = None, *, path: str | os.PathLike | None = None,
                min_pixels: int = 1, progress: bool = True, checkpoint_seconds: float = 60.0) -> EntityBoxes:
    """The boxes cache of ``ds``: reused if its fingerprint matches, else built (resuming a
    checkpoint of the same data if one is there). ``size``: the side of the image the boxes
    are in, by default the split's own static images'."""
    size = static_image_size(ds) if size is None else int(size)
    path = Path(path) if path is not None else boxes_path(ds.dir, size)
    key = fingerprint(ds, size, min_pixels)
    if path.exists():
        try:
            cached = EntityBoxes(path)
            if cached.fingerprint == key:
                return cached
        except DatasetError:
            pass  # an old or broken cache is rebuilt below
    entities = [extract_entities(ann.instruction) for ann in ds.annotations]
    partial = _partial_path(path)
    rows = _resume_rows(partial, key)
    locators = _SceneLocators(size, min_pixels)
    from tqdm import tqdm

    total = sum(ann.end - ann.start + 1 for ann in ds.annotations)
    bar = tqdm(total=total, initial=len(rows.frame_id), desc=f"entity boxes {ds.dir}", unit="frame",
               disable=not progress)
    last_checkpoint = time.monotonic()
    try:
        for a in range(rows.annotations_done, len(ds.annotations)):
            objects, targets, failed = window_boxes(ds, a, locators)
            ann = ds.annotations[a]
            rows.annotation += [a] * len(objects)
            rows.frame_id += list(range(ann.start, ann.end + 1))
            rows.object_box += [_box_row(b) for b in objects]
            rows.target_box += [_box_row(b) for b in targets]
            rows.failed += failed
            rows.annotations_done = a + 1
            bar.update(len(objects))
            if time.monotonic() - last_checkpoint > checkpoint_seconds:
                _write(partial, rows, entities, key, size, complete=False)
                last_checkpoint = time.monotonic()
    finally:
        bar.close()
        locators.close()
    _write(path, rows, entities, key, size, complete=True)
    partial.unlink(missing_ok=True)
    boxes = EntityBoxes(path)
    if boxes.failed_frames:
        warnings.warn(f"{ds.dir}: {boxes.failed_frames} of {len(boxes)} frames could not be reset to; "
                      "they have no boxes")
    return boxes
