"""The geometry the WidowX expert plans with: the gripper's shape and orientation, where each
object can be held, and what the hand must fit inside or keep clear of.

- the gripper: its finger pads and the bar that carries them, and :func:`gripper_orientation`
  (pointing down, the fingers' axis at a yaw, leaning by an angle);
- :data:`GRASPS`: how the expert holds each object (a :class:`Grasp`: the :class:`Section` parts the fingers can close on);
- :class:`Well`: a hollow the gripper must fit inside below its rim (the sink's basin, a pot),
  and :func:`gripper_fits`, whether a gripper at a pinch point does (and keeps off the
  neighbours' tops);
- :class:`Hand` and :class:`Obstacle`: the hand (and what it holds) at a pinch point, and the
  boxes it must not run into: tall scenery (:func:`scenery_obstacles`) and other objects.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from susie_bench.envs.widowx import robot
from susie_bench.envs.widowx.objects import rotation
from susie_bench.envs.widowx.placement import footprints_apart

PAD_REACH = robot.PAD_LENGTH / 2  # the fingertips lie this far past the pinch point
PAD_HALF_WIDTH = robot.PAD_HALF_HEIGHT  # across the fingers' axis, seen from above
PAD_THICKNESS = robot.PAD_THICKNESS
BAR_HALF_LENGTH, BAR_HALF_WIDTH = 0.045, 0.012  # the bar that carries the fingers
WALL_MARGIN = 0.003  # m kept between the gripper and a well's wall
TIP_CLEARANCE = 0.003  # m between the fingertips and what the object lies on
# The gripper pointing straight down, its fingers' axis along world y (the home pose's).
DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class Section:
    """A part of an object that the fingers can close on: pinch points along its body x axis
    from ``start`` to ``end`` (from its origin; the 2.2 cm wide pads fit on the part there),
    ``half_width`` across, its middle ``dz`` above the origin."""

    start: float
    end: float
    half_width: float
    dz: float = 0.0


@dataclass(frozen=True)
class Grasp:
    """How the expert holds an object: the pinch point ``along`` its body x axis from its
    origin, in the first of its ``sections`` (any point of any section if a wall is in the
    way), ``height`` above its origin; the fingers close across its body y axis (``round``
    objects: at any yaw). ``rolls``: a round-sectioned object that stays where it is rolled,
    so one lying against a wall can be rolled away from it."""

    along: float
    sections: tuple[Section, ...]
    height: float = 0.0
    round: bool = False
    rolls: bool = False


# Grasp points of the objects (their shapes: susie_bench.envs.widowx.objects): long objects
# across their width near the centre of mass, the carrot by its thick end (or its thin part
# beside a wall), the spoon by its bowl.
GRASPS: dict[str, Grasp] = {
    "eggplant": Grasp(-0.01, (Section(-0.035, 0.025, 0.024),), rolls=True),
    "carrot": Grasp(-0.022, (Section(-0.03, -0.012, 0.0175), Section(0.027, 0.042, 0.01, dz=-0.0075))),
    "bell_pepper": Grasp(0.0, (Section(0.0, 0.0, 0.033),), round=True),
    "toothpaste": Grasp(-0.01, (Section(-0.04, 0.02, 0.024),)),
    "crayon": Grasp(-0.012, (Section(-0.04, 0.015, 0.0175),)),
    "spoon": Grasp(0.062, (Section(0.05, 0.075, 0.022),)),
    "sponge": Grasp(0.0, (Section(-0.015, 0.015, 0.03),)),
    "banana": Grasp(0.0, (Section(-0.02, 0.02, 0.017),)),
    "cup": Grasp(0.0, (Section(0.0, 0.0, 0.04),), height=0.015, round=True),
    # the training scenes' own objects
    "corn": Grasp(0.0, (Section(-0.03, 0.03, 0.021),), rolls=True),
    "lemon": Grasp(0.0, (Section(-0.006, 0.006, 0.026),)),
    "block": Grasp(0.0, (Section(-0.004, 0.004, 0.02),)),
    "tin": Grasp(0.0, (Section(0.0, 0.0, 0.028),), round=True),
}


def wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def yaw_of(quat) -> float:
    mat = rotation(quat)
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def gripper_orientation(yaw: float, lean: float = 0.0) -> np.ndarray:
    """The gripper pointing down, its fingers' axis at ``yaw`` (0: along world y; the axis is
    ``(-sin yaw, cos yaw, 0)``), tipped by ``lean`` about that axis (positive: the fingertips
    toward ``-(cos yaw, sin yaw)``)."""
    return _rz(yaw) @ DOWN @ _ry(lean)


def lean_of(mat: np.ndarray, yaw: float) -> float:
    """The lean of a gripper orientation (as :func:`gripper_orientation` takes it)."""
    return float(np.arctan2(-(mat[:2, 0] @ np.array([np.cos(yaw), np.sin(yaw)])), -mat[2, 0]))


def nearest_half_turn(yaw: float, heading: float) -> float:
    """``yaw`` or ``yaw`` + pi (the same two-finger grasp), whichever is nearer ``heading``."""
    diff = wrap(yaw - heading)
    if diff > np.pi / 2:
        diff -= np.pi
    elif diff < -np.pi / 2:
        diff += np.pi
    return heading + diff


def _rectangle(centre, along, across, lo: float, hi: float, half_width: float) -> np.ndarray:
    """Corners of the rectangle from ``lo`` to ``hi`` along ``along`` and +-``half_width``
    across, about ``centre`` (all 2-d)."""
    return np.array([centre + along * a + across * b for a in (lo, hi) for b in (-half_width, half_width)])


@dataclass(frozen=True)
class Well:
    """A hollow the gripper must fit inside below its rim: a rectangle (``box``: (x0, x1, y0,
    y1)) or a circle (``centre``, ``radius``)."""

    rim: float
    box: tuple[float, float, float, float] | None = None
    centre: tuple[float, float] | None = None
    radius: float = 0.0

    def holds(self, points: np.ndarray, margin: float = WALL_MARGIN) -> bool:
        points = np.atleast_2d(points)
        if self.box is not None:
            x0, x1, y0, y1 = self.box
            return bool(np.all(points[:, 0] >= x0 + margin) and np.all(points[:, 0] <= x1 - margin)
                        and np.all(points[:, 1] >= y0 + margin) and np.all(points[:, 1] <= y1 - margin))
        return bool(np.all(np.hypot(*(points - self.centre).T) <= self.radius - margin))

    def contains(self, xy) -> bool:
        return self.holds(np.asarray(xy)[None, :2], margin=0.0)

    def inward(self, xy) -> tuple[np.ndarray, float]:
        """The direction away from the nearest wall at ``xy``, and that wall's distance."""
        xy = np.asarray(xy[:2], float)
        if self.box is not None:
            x0, x1, y0, y1 = self.box
            options = [(np.array([1.0, 0.0]), xy[0] - x0), (np.array([-1.0, 0.0]), x1 - xy[0]),
                       (np.array([0.0, 1.0]), xy[1] - y0), (np.array([0.0, -1.0]), y1 - xy[1])]
            return min(options, key=lambda option: option[1])
        out = xy - np.asarray(self.centre)
        r = float(np.linalg.norm(out))
        return (-out / r if r > 1e-9 else np.array([1.0, 0.0])), self.radius - r


def gripper_fits(wells: Sequence[Well], pinch, yaw: float, half_gap: float,
                 neighbours: Sequence[tuple[np.ndarray, float]] = ()) -> bool:
    """Whether a straight-down gripper with its pinch point at ``pinch`` (x, y, z), fingers'
    axis at ``yaw`` and pads ``half_gap`` from the centre line, keeps inside every well whose
    rim it reaches below, and off the ``neighbours`` (each its footprint's corners and its
    top's height) it reaches below the top of."""
    pinch = np.asarray(pinch, float)
    centre = pinch[:2]
    along = np.array([-np.sin(yaw), np.cos(yaw)])
    across = np.array([np.cos(yaw), np.sin(yaw)])
    pad_a = _rectangle(centre, along, across, half_gap, half_gap + PAD_THICKNESS, PAD_HALF_WIDTH)
    pad_b = _rectangle(centre, along, across, -half_gap - PAD_THICKNESS, -half_gap, PAD_HALF_WIDTH)
    pads = np.concatenate([pad_a, pad_b])
    bar = _rectangle(centre, along, across, -BAR_HALF_LENGTH, BAR_HALF_LENGTH, BAR_HALF_WIDTH)
    for well in wells:
        if pinch[2] - PAD_REACH < well.rim and not well.holds(pads):
            return False
        if pinch[2] + PAD_REACH < well.rim + WALL_MARGIN and not well.holds(bar):
            return False
    margin = WALL_MARGIN / 2  # objects are placed 1 cm apart, and one nudged aside does no harm
    for corners, top in neighbours:
        if pinch[2] - PAD_REACH < top + margin and not all(
                footprints_apart(pad[[0, 1, 3, 2]], corners, margin) for pad in (pad_a, pad_b)):
            return False
        if pinch[2] + PAD_REACH < top + margin and not footprints_apart(bar[[0, 1, 3, 2]], corners, margin):
            return False
    return True


HAND_LOW_TOP = 0.04  # m above the pinch point where the fingers' bar ends
HAND_HIGH_RADIUS = 0.03  # the gripper's servo and the wrist above the bar
HAND_TOP = 0.14  # m above the pinch point: the wrist's top, where the forearm leaves it
OBSTACLE_MARGIN = 0.006  # m kept from obstacles


@dataclass(frozen=True)
class Hand:
    """What of the hand can run into things at a pinch point: the fingers and their bar (a
    rectangle turned by ``yaw``, from the fingertips to HAND_LOW_TOP over the pinch point), the
    wrist above them (a disc), and what it holds (``held``: its box relative to the pinch
    point, (x0, x1, y0, y1, z0, z1), or None)."""

    yaw: float = 0.0
    held: tuple[float, float, float, float, float, float] | None = None
    lean: float = 0.0  # gripper_orientation's: the wrist moves toward (cos yaw, sin yaw) for lean > 0

    @property
    def wrist_offset(self) -> np.ndarray:
        return np.array([np.cos(self.yaw), np.sin(self.yaw)]) * HAND_TOP * np.sin(self.lean)

    def footprint(self, xy) -> np.ndarray:
        along = np.array([-np.sin(self.yaw), np.cos(self.yaw)])
        across = np.array([np.cos(self.yaw), np.sin(self.yaw)])
        return _rectangle(np.asarray(xy[:2], float), along, across, -BAR_HALF_LENGTH, BAR_HALF_LENGTH,
                          BAR_HALF_WIDTH)[[0, 1, 3, 2]]


@dataclass(frozen=True)
class Obstacle:
    """Fixed scenery or an object the hand must not run into: an axis-aligned box."""

    box: tuple[float, float, float, float]  # x0, x1, y0, y1
    bottom: float
    top: float

    def corners(self) -> np.ndarray:
        x0, x1, y0, y1 = self.box
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])

    def distance(self, xy) -> float:
        x0, x1, y0, y1 = self.box
        dx = max(x0 - xy[0], 0.0, xy[0] - x1)
        dy = max(y0 - xy[1], 0.0, xy[1] - y1)
        return float(np.hypot(dx, dy))

    def hits(self, pinch, hand: Hand) -> bool:
        """Whether ``hand`` with its pinch point at ``pinch`` runs into this."""
        x, y, z = pinch
        if z - PAD_REACH < self.top + OBSTACLE_MARGIN and z + HAND_LOW_TOP > self.bottom - OBSTACLE_MARGIN \
                and not footprints_apart(hand.footprint(pinch), self.corners(), OBSTACLE_MARGIN):
            return True
        if z + HAND_LOW_TOP < self.top and z + HAND_TOP * np.cos(hand.lean) > self.bottom \
                and self.distance(np.asarray(pinch[:2]) + 0.5 * hand.wrist_offset) < HAND_HIGH_RADIUS \
                and self.distance(np.asarray(pinch[:2]) + hand.wrist_offset) < HAND_HIGH_RADIUS + 0.02:
            return True
        if hand.held is not None:
            x0, x1, y0, y1, z0, z1 = hand.held
            x0b, x1b, y0b, y1b = self.box
            m = OBSTACLE_MARGIN
            return (z + z0 < self.top + m and z + z1 > self.bottom - m and x + x0 < x1b + m and x + x1 > x0b - m
                    and y + y0 < y1b + m and y + y1 > y0b - m)
        return False


def scenery_obstacles(scene: Any) -> list[Obstacle]:
    """The tall fixed parts of a scene: the faucet (its riser and the spout over the sink) and
    the drying rack."""
    obstacles = []
    sink = getattr(scene, "sink", None)
    if sink is not None:
        fx, fy = sink.faucet_xy  # its base, riser and spout (furniture.add_toy_sink)
        obstacles.append(Obstacle((fx - 0.022, fx + 0.022, fy - 0.022, fy + 0.022), 0.0, 0.024))
        obstacles.append(Obstacle((fx - 0.011, fx + 0.011, fy - 0.011, fy + 0.011), 0.0, 0.161))
        obstacles.append(Obstacle((fx - 0.079, fx + 0.009, fy - 0.009, fy + 0.009), 0.141, 0.159))
    rack = getattr(scene, "rack", None)
    if rack is not None:  # the tray, its three rails, the slats at the far end (furniture.add_drying_rack)
        (x0, x1), (y0, y1), z, rail = rack.x, rack.y, rack.tray_z, 0.008
        obstacles.append(Obstacle((x0, x1, y0, y1), 0.0, z))
        for box in ((x0, x1, y0, y0 + rail), (x0, x1, y1 - rail, y1), (x0, x0 + rail, y0, y1)):
            obstacles.append(Obstacle(box, 0.0, 0.035))
        obstacles.append(Obstacle((x1 - 0.012, x1, y0, y1), 0.0, 0.11))
    return obstacles
