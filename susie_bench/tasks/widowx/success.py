"""Success tests of the WidowX tasks, in the spirit of SimplerEnv's Bridge criteria.

Each test is a small frozen dataclass called as ``test(start_info, info) -> bool`` on the env's
``info`` (see :mod:`susie_bench.envs.widowx.env`). They read ``objects`` (poses), ``contacts``
and ``grasped``; the objects' sizes and the containers' receptacles come from
:data:`susie_bench.envs.widowx.objects.OBJECTS`.

:class:`PlacedIn` ("put X on / in Y"), SimplerEnv's test measured from Y's receptacle floor
(as its sink task measures from a target plane on the basket's floor):

* X's centre lies within half of the receptacle's xy bounding-box diagonal (+3 mm) of the
  receptacle's centre, horizontally;
* X's centre is above the floor, and X's bottom (its centre minus the half height of its
  bounding box turned as X lies now) at most ``window`` above it: 2 cm on a plate, 6 cm in a
  deep container, where X may lie on something else in it or lean on the wall;
* X touches Y and no scenery (table, counter, sink, rack, faucet): it rests on Y alone, other
  objects and the robot aside; Y stands upright (tilted less than 30 deg);
* X is not grasped (both finger pads on it): it was let go.

:class:`MovedPast` ("move the bowl to the top of the table"): a region test. The object's
centre is past a line across the table, it stands upright on the table, and it is not grasped.

:class:`MovedBy` ("push the pot to the left", the bridge-like training scenes): the object's
centre has moved at least ``distance`` in a direction from where it started, and no more than
that sideways; it rests upright on the table, counter or stove, and is not grasped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from susie_bench.envs.widowx.furniture import SCENERY_LABELS, TABLE
from susie_bench.envs.widowx.objects import OBJECTS, half_height, rotation

Info = Mapping[str, Any]
XY_TOLERANCE = 0.003  # m beyond the half diagonal (SimplerEnv's)
ON_WINDOW = 0.02  # m between X's bottom and a plate's top
IN_WINDOW = 0.06  # m between X's bottom and a deep container's floor
MAX_TILT = np.radians(30.0)  # a container (or the moved bowl) must stand this upright


def upright(quat) -> bool:
    return bool(rotation(quat)[2, 2] >= np.cos(MAX_TILT))


def receptacle_floor(name: str, info: Info) -> np.ndarray:
    """World position of the centre of ``name``'s receptacle floor."""
    state = info["objects"][name]
    floor = np.array([0.0, 0.0, OBJECTS[name].receptacle.floor])
    return np.asarray(state["pos"], float) + rotation(state["quat"]) @ floor


@dataclass(frozen=True)
class PlacedIn:
    """``obj`` on (a plate) or in (a pot, a bowl) ``target``."""

    obj: str
    target: str

    def __post_init__(self) -> None:
        if OBJECTS[self.target].receptacle is None:
            raise ValueError(f"{self.target!r} has no receptacle to put things in or on")

    @property
    def window(self) -> float:
        return IN_WINDOW if OBJECTS[self.target].receptacle.deep else ON_WINDOW

    def __call__(self, start_info: Info, info: Info) -> bool:
        state = info["objects"][self.obj]
        pos, quat = np.asarray(state["pos"], float), state["quat"]
        offset = pos - receptacle_floor(self.target, info)
        reach = float(np.linalg.norm(OBJECTS[self.target].receptacle.half_extents)) + XY_TOLERANCE
        if np.linalg.norm(offset[:2]) > reach:
            return False
        if not (offset[2] > 0 and offset[2] - half_height(self.obj, quat) <= self.window):
            return False
        contacts = set(info["contacts"][self.obj])
        if self.target not in contacts or contacts & set(SCENERY_LABELS):
            return False
        return upright(info["objects"][self.target]["quat"]) and not info["grasped"][self.obj]


@dataclass(frozen=True)
class MovedPast:
    """``obj``'s centre at ``line_x`` or beyond (away from the robot), upright on the table,
    within the table's ``y`` range, and not grasped."""

    obj: str
    line_x: float
    y: tuple[float, float]

    def __call__(self, start_info: Info, info: Info) -> bool:
        state = info["objects"][self.obj]
        x, y, _ = np.asarray(state["pos"], float)
        if x < self.line_x or not self.y[0] <= y <= self.y[1]:
            return False
        return TABLE in info["contacts"][self.obj] and upright(state["quat"]) and not info["grasped"][self.obj]


DIRECTIONS = {"left": (0.0, 1.0), "right": (0.0, -1.0), "forward": (1.0, 0.0), "back": (-1.0, 0.0)}
SURFACES = ("table", "counter", "stove")


@dataclass(frozen=True)
class MovedBy:
    """``obj`` moved ``distance`` or more toward ``direction`` (a key of :data:`DIRECTIONS`,
    seen from the robot: left is +y, forward +x) from its start, at most as far sideways,
    upright on a flat surface, not grasped."""

    obj: str
    direction: str
    distance: float = 0.08

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ValueError(f"unknown direction {self.direction!r}; expected one of {sorted(DIRECTIONS)}")

    @property
    def unit(self) -> np.ndarray:
        return np.array(DIRECTIONS[self.direction])

    def __call__(self, start_info: Info, info: Info) -> bool:
        start = np.asarray(start_info["objects"][self.obj]["pos"], float)
        state = info["objects"][self.obj]
        moved = np.asarray(state["pos"], float)[:2] - start[:2]
        along = float(moved @ self.unit)
        sideways = abs(float(moved @ np.array([-self.unit[1], self.unit[0]])))
        if along < self.distance or sideways > self.distance:
            return False
        on_surface = bool(set(info["contacts"][self.obj]) & set(SURFACES))
        return on_surface and upright(state["quat"]) and not info["grasped"][self.obj]
