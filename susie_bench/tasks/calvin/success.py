"""CALVIN's success tests: each compares the env's ``info`` at a subtask's start with now.

Every test is a small frozen dataclass, parametrised by block, direction, surface or light,
called as ``test(start_info, info) -> bool``. They read only these parts of ``info``:

- ``contacts[block]``: names of what the block touches ("table", "slider", "drawer",
  "robot", a block name, or "furniture" for any other fixed part);
- ``robot_contacts``: names of what the robot touches;
- ``joints[name]``, ``lights[name]``;
- ``blocks[block]``: ``pos`` (3), ``quat`` (4, w x y z), ``lin_vel`` (3), ``ang_vel`` (3).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np

from susie_bench.envs.calvin.transforms import mat_to_euler
from susie_bench.envs.calvin.geometry import BLOCK_NAMES

Info = Mapping[str, Any]
Direction = Literal["left", "right"]
Surface = Literal["table", "slider", "drawer"]

ROBOT = "robot"
MAX_SETTLED_VELOCITY = 1.0  # stack/unstack: every velocity component must be below this


def relative_rotation_deg(start_quat: np.ndarray, end_quat: np.ndarray) -> np.ndarray:
    """xyz Euler angles (degrees) of ``end * start^-1``, the rotation applied in world frame.

    Extrinsic xyz, the convention of the env's observations and of scipy's
    ``Rotation.as_euler("xyz")``, which CALVIN's rotation test uses.
    """
    start_inverse, relative, mat = np.empty(4), np.empty(4), np.empty(9)
    mujoco.mju_negQuat(start_inverse, np.asarray(start_quat, dtype=float))
    mujoco.mju_mulQuat(relative, np.asarray(end_quat, dtype=float), start_inverse)
    mujoco.mju_normalize4(relative)
    mujoco.mju_quat2Mat(mat, relative)
    return np.degrees(mat_to_euler(mat.reshape(3, 3)))


def _contacts(info: Info, block: str) -> frozenset[str]:
    return frozenset(info["contacts"][block])


def _surfaces(info: Info, block: str) -> frozenset[str]:
    """What a block touches apart from the robot."""
    return _contacts(info, block) - {ROBOT}


def _touches_only_blocks(info: Info, block: str) -> bool:
    contacts = _contacts(info, block)
    return bool(contacts) and contacts <= set(BLOCK_NAMES)


def _touches_a_block(info: Info, block: str) -> bool:
    return bool(_contacts(info, block) & set(BLOCK_NAMES))


def _settled(info: Info, block: str) -> bool:
    state = info["blocks"][block]
    velocities = np.concatenate([state["lin_vel"], state["ang_vel"]])
    return bool(np.all(np.abs(velocities) < MAX_SETTLED_VELOCITY))


def _pos(info: Info, block: str) -> np.ndarray:
    return np.asarray(info["blocks"][block]["pos"], dtype=float)


@dataclass(frozen=True)
class RotateBlock:
    """Turn a block about the vertical by 60-180 deg (left = counter-clockwise seen from
    above), keeping it level and within 0.1 m of where it was, ending in contact with
    something besides the robot."""

    block: str
    direction: Direction
    min_angle: float = 60.0
    max_angle: float = 180.0
    max_tilt: float = 30.0
    max_shift: float = 0.1

    def __call__(self, start_info: Info, info: Info) -> bool:
        shift = float(np.linalg.norm(_pos(info, self.block) - _pos(start_info, self.block)))
        if shift > self.max_shift or not _surfaces(info, self.block):
            return False
        x, y, z = map(float, relative_rotation_deg(
            start_info["blocks"][self.block]["quat"], info["blocks"][self.block]["quat"]
        ))
        turn = z if self.direction == "left" else -z
        level = abs(x) < self.max_tilt and abs(y) < self.max_tilt
        return self.min_angle < turn < self.max_angle and level


@dataclass(frozen=True)
class PushBlock:
    """Slide a block along world x by more than 0.1 m (right = +x) without lifting it off
    what it stood on: its non-robot contacts at the start must all still hold at the end."""

    block: str
    direction: Direction
    min_distance: float = 0.10

    def __call__(self, start_info: Info, info: Info) -> bool:
        start_surfaces = _surfaces(start_info, self.block)
        end_surfaces = _surfaces(info, self.block)
        if not start_surfaces or not end_surfaces or not start_surfaces <= end_surfaces:
            return False
        dx = float(_pos(info, self.block)[0] - _pos(start_info, self.block)[0])
        return dx > self.min_distance if self.direction == "right" else dx < -self.min_distance


@dataclass(frozen=True)
class MoveJoint:
    """Move a furniture joint by more than ``|change|`` in the sign of ``change``."""

    joint: Literal["slider", "drawer"]
    change: float

    def __call__(self, start_info: Info, info: Info) -> bool:
        delta = float(info["joints"][self.joint] - start_info["joints"][self.joint])
        return delta > self.change if self.change > 0 else delta < self.change


@dataclass(frozen=True)
class LiftBlock:
    """Raise a block that stood on ``surface`` by more than ``min_rise``, held by the robot
    alone."""

    block: str
    surface: Surface
    min_rise: float

    def __call__(self, start_info: Info, info: Info) -> bool:
        rise = float(_pos(info, self.block)[2] - _pos(start_info, self.block)[2])
        return (
            rise > self.min_rise
            and _contacts(info, self.block) == {ROBOT}
            and self.surface in _contacts(start_info, self.block)
        )


@dataclass(frozen=True)
class PlaceBlock:
    """Let go of the one block the robot held in the air, leaving it on ``surface``."""

    surface: Literal["slider", "drawer"]

    def __call__(self, start_info: Info, info: Info) -> bool:
        held = frozenset(start_info["robot_contacts"])
        if len(held) != 1:
            return False
        (block,) = held
        return (
            block in BLOCK_NAMES
            and _contacts(start_info, block) == {ROBOT}
            and block not in info["robot_contacts"]
            and self.surface in _contacts(info, block)
        )


@dataclass(frozen=True)
class StackBlock:
    """Some block that touched no block now rests on blocks only, and has settled."""

    def __call__(self, start_info: Info, info: Info) -> bool:
        return any(
            not _touches_a_block(start_info, block)
            and _touches_only_blocks(info, block)
            and _settled(info, block)
            for block in BLOCK_NAMES
        )


@dataclass(frozen=True)
class UnstackBlock:
    """Some block that rested, settled, on blocks only now touches no block."""

    def __call__(self, start_info: Info, info: Info) -> bool:
        return any(
            _touches_only_blocks(start_info, block)
            and _settled(start_info, block)
            and not _touches_a_block(info, block)
            for block in BLOCK_NAMES
        )


@dataclass(frozen=True)
class SwitchLight:
    """A light that was in the other state at the start is now ``on`` (1) or off (0)."""

    light: Literal["lightbulb", "led"]
    on: int

    def __call__(self, start_info: Info, info: Info) -> bool:
        before, now = start_info["lights"][self.light], info["lights"][self.light]
        return bool(before == 1 - self.on and now == self.on)


@dataclass(frozen=True)
class PushIntoDrawer:
    """Some block went from touching only the table top to touching the drawer bottom, and
    the robot does not touch it now (at the start "only the table top" already excludes it).

    CALVIN means the same but its end-of-task robot check compares a body id with
    (body, link) pairs and so never fires; this follows the stated intent.
    """

    def __call__(self, start_info: Info, info: Info) -> bool:
        return any(
            _contacts(start_info, block) == {"table"}
            and "drawer" in _contacts(info, block)
            and ROBOT not in _contacts(info, block)
            for block in BLOCK_NAMES
        )


SuccessTest = (
    RotateBlock | PushBlock | MoveJoint | LiftBlock | PlaceBlock | StackBlock | UnstackBlock
    | SwitchLight | PushIntoDrawer
)
