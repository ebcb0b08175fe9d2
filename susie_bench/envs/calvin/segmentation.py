"""Where CALVIN's named things appear in the static camera's image: ground-truth bounding boxes
from MuJoCo's segmentation rendering (for MOO's object masks; see
:mod:`susie_bench.tasks.calvin.entities` for which instruction names which entity).

    locator = EntityLocator(env.model, size=200)
    object_box, target_box = locator.boxes(env, "block", "drawer")   # one segmentation render

A box (:mod:`susie_bench.envs.boxes`) is in pixels of the static camera's image at ``size``. It bounds
the entity's *visible* pixels: a part hidden behind the arm is left out, and an entity with
fewer than ``min_pixels`` visible pixels (occluded, out of view) has no box (None).

Entities (:data:`ENTITY_NAMES`) and the geoms they are:

* ``"red block"``, ``"blue block"``, ``"pink block"``: that block.
* ``"block"``: a block picked by the state (simple rules, documented at :func:`resolve_block`
  and :func:`resolve_stack_target`). As the object: the block the robot touches (nearest the
  TCP if several), else the top block of a stack, else the block on the table nearest the TCP,
  else the block nearest the TCP. As the target (a block to stack on): of the other blocks,
  the one nearest in x, y to the object block, among those on the table or under it if any.
* ``"drawer handle"``: the drawer's U-shaped handle; ``"drawer"``: every part of the drawer.
* ``"sliding door"``: the door panel with its handle; ``"shelf"``: the shelf plank behind it.
* ``"switch"``: its bar and posts; ``"button"``: the push button's cap; ``"lightbulb"``, ``"led"``.

:func:`susie_bench.envs.boxes.mask_image` draws MOO's mask channel from an object and a target box.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import mujoco
import numpy as np

from susie_bench.envs.boxes import Box, pixels_box
from susie_bench.envs.calvin import furniture, geometry as L, robot
from susie_bench.envs.calvin.scene import STATIC_CAMERA
from susie_bench.envs.rendering import SegmentationRenderer

BLOCK = "block"
BLOCK_ENTITIES = {f"{name.removesuffix('_block')} block": name for name in L.BLOCK_NAMES}  # "red block" -> body
# Each concrete entity as (bodies, geom names): all geoms of the bodies plus the named geoms.
_DRAWER_HANDLE_GEOMS = tuple(f"{furniture.DRAWER_PREFIX}handle_{part}" for part in ("bar", "left", "right"))
ENTITY_PARTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    **{entity: ((body,), ()) for entity, body in BLOCK_ENTITIES.items()},
    "drawer handle": ((), _DRAWER_HANDLE_GEOMS),
    "drawer": (("drawer",), ()),
    "sliding door": (("sliding_door",), ()),
    "shelf": ((), (furniture.SLIDER_GEOM,)),
    "switch": (("switch",), ()),
    "button": (("button",), ()),
    "lightbulb": ((), (furniture.LIGHTBULB_GEOM,)),
    "led": ((), (furniture.LED_GEOM,)),
}
ENTITY_NAMES: tuple[str, ...] = (*ENTITY_PARTS, BLOCK)
STATIC_IMAGE_SIZE = 200  # CALVIN's static camera images
STACKED_RISE = 0.02  # a block resting on another has its centre at least this much higher


def _hw(size: int | tuple[int, int]) -> tuple[int, int]:
    return (size, size) if isinstance(size, (int, np.integer)) else (int(size[0]), int(size[1]))


def entity_geoms(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Concrete entity name -> the ids of its geoms in ``model``."""
    out = {}
    for entity, (bodies, geoms) in ENTITY_PARTS.items():
        body_ids = [model.body(name).id for name in bodies]
        ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in body_ids]
        ids += [model.geom(name).id for name in geoms]
        out[entity] = np.array(sorted(set(ids)), dtype=np.int32)
    return out


def check_entity(name: str | None) -> None:
    if name is not None and name not in ENTITY_NAMES:
        raise ValueError(f"unknown entity {name!r}; expected one of {ENTITY_NAMES} or None")


# -- which block "block" means ------------------------------------------------------------------
def _tcp(env: Any) -> np.ndarray:
    return env.data.site(robot.TCP_SITE).xpos


def _stacked_tops(info: Mapping[str, Any]) -> list[str]:
    """Blocks resting on another block: touching it, higher, and on no surface or the robot."""
    pos = {b: np.asarray(info["blocks"][b]["pos"]) for b in L.BLOCK_NAMES}
    tops = []
    for top in L.BLOCK_NAMES:
        contacts = set(info["contacts"][top])
        if contacts & {"table", "slider", "drawer", "robot"}:
            continue
        if any(b in contacts and pos[top][2] > pos[b][2] + STACKED_RISE for b in L.BLOCK_NAMES if b != top):
            tops.append(top)
    return tops


def resolve_block(info: Mapping[str, Any], tcp: np.ndarray) -> str:
    """The block body that "block" names as the object of interest, from the env's ``info``
    (:meth:`CalvinEnv.current_info`) and the TCP position: the first non-empty group of
    (blocks touching the robot, tops of stacks, blocks on the table, all blocks), and in it
    the block nearest the TCP. Stateless, so over a task the answer can change, e.g. a block
    put into the drawer is no longer held; the rules keep it the same block in the usual cases."""
    groups = (
        [b for b in L.BLOCK_NAMES if "robot" in info["contacts"][b]],
        _stacked_tops(info),
        [b for b in L.BLOCK_NAMES if "table" in info["contacts"][b]],
        list(L.BLOCK_NAMES),
    )
    candidates = next(group for group in groups if group)
    return min(candidates, key=lambda b: float(np.linalg.norm(np.asarray(info["blocks"][b]["pos"]) - tcp)))


def resolve_stack_target(info: Mapping[str, Any], object_block: str) -> str:
    """The block body that "block" names as the target of a stack: of the other blocks, those
    on the table or touching the object block (under it once stacked) if any, and of them the
    one nearest in x, y to the object block."""
    others = [b for b in L.BLOCK_NAMES if b != object_block]
    below = [b for b in others if {"table", object_block} & set(info["contacts"][b])]
    here = np.asarray(info["blocks"][object_block]["pos"])[:2]
    return min(below or others, key=lambda b: float(np.linalg.norm(np.asarray(info["blocks"][b]["pos"])[:2] - here)))


def _block_entity(body: str) -> str:
    return f"{body.removesuffix('_block')} block"


# -- boxes ----------------------------------------------------------------------------------------
class EntityLocator:
    """Ground-truth boxes of entities in the static camera's image of one CALVIN model.

    Holds an offscreen GL context of its own (like the env's renderer, made on first use so
    the locator can be built before a fork). ``env`` arguments are an unwrapped
    :class:`~susie_bench.envs.calvin.env.CalvinEnv` built on this model, in the state to look at.
    """

    def __init__(self, model: mujoco.MjModel, size: int | tuple[int, int] = STATIC_IMAGE_SIZE, min_pixels: int = 1):
        self.model = model
        self.size = _hw(size)
        self.min_pixels = int(min_pixels)
        # Per entity, a lookup from (geom id + 1) to "is part of it"; index 0 is "no geom".
        self._member: dict[str, np.ndarray] = {}
        for entity, ids in entity_geoms(model).items():
            member = np.zeros(model.ngeom + 1, dtype=bool)
            member[ids + 1] = True
            self._member[entity] = member
        self._renderer: SegmentationRenderer | None = None

    def segment(self, env: Any) -> np.ndarray:
        """(h, w) int32 model geom id seen at each pixel of the static camera, -1 for none."""
        self._check_env(env)
        if self._renderer is None:
            self._renderer = SegmentationRenderer(self.model, STATIC_CAMERA, *self.size)
        return self._renderer.render(env.data)

    def resolve(self, env: Any, object: str | None, target: str | None) -> tuple[str | None, str | None]:
        """The concrete entities (no "block") that ``object`` and ``target`` name in ``env``'s state."""
        check_entity(object)
        check_entity(target)
        if BLOCK not in (object, target):
            return object, target
        info, tcp = env.current_info(), _tcp(env)
        if object == BLOCK:
            object = _block_entity(resolve_block(info, tcp))
        if target == BLOCK:  # stacked on: the object block's, or with none the nearest block's
            reference = BLOCK_ENTITIES.get(object) or resolve_block(info, tcp)
            target = _block_entity(resolve_stack_target(info, reference))
        return object, target

    def boxes(self, env: Any, object: str | None, target: str | None) -> tuple[Box | None, Box | None]:
        """The boxes of ``object`` and ``target`` (None for a None name), from one render."""
        object, target = self.resolve(env, object, target)
        if object is None and target is None:
            return None, None
        segment = self.segment(env)
        return self.box_in(segment, object), self.box_in(segment, target)

    def named_boxes(self, env: Any, names: Iterable[str]) -> dict[str, Box | None]:
        """Boxes of several concrete entities, from one render."""
        names = list(names)
        for name in names:
            if name not in ENTITY_PARTS:
                raise ValueError(f"named_boxes takes concrete entities {tuple(ENTITY_PARTS)}, got {name!r}")
        segment = self.segment(env)
        return {name: self.box_in(segment, name) for name in names}

    def box_in(self, segment: np.ndarray, entity: str | None) -> Box | None:
        """The bounding box of a concrete entity's pixels in a :meth:`segment` map."""
        if entity is None:
            return None
        return pixels_box(self._member[entity][segment + 1], self.min_pixels)

    def _check_env(self, env: Any) -> None:
        if env.model is not self.model:
            raise ValueError("this EntityLocator was built for another env's model")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def project_to_static_image(env: Any, point: np.ndarray,
                            size: int | tuple[int, int] = STATIC_IMAGE_SIZE) -> np.ndarray:
    """Pixel coordinates ``(x, y)`` (as in a box) of a world point in the static camera's image
    at ``size``, by the camera's pinhole model (MuJoCo cameras look along their -z, y up)."""
    h, w = _hw(size)
    camera = env.data.camera(STATIC_CAMERA)
    local = camera.xmat.reshape(3, 3).T @ (np.asarray(point, dtype=float) - camera.xpos)
    focal = (h / 2) / np.tan(np.deg2rad(env.model.camera(STATIC_CAMERA).fovy[0]) / 2)
    return np.array([w / 2 + focal * local[0] / -local[2], h / 2 - focal * local[1] / -local[2]])
