"""Where everything stands in CALVIN's environments A, B, C and D.

Pure data (no MuJoCo): the scene builder, the reset samplers and the evaluation's
symbolic-to-physical start conversion all read these numbers. Values are CALVIN's, already at
its global scale of 0.8 (see ``shared/spec/calvin.md``); the few derived quantities (cabinet
extent, block slots) are computed from them so every scene stays self-consistent.

World frame: x to the right as seen by the robot, y away from the robot, z up. The desk top is
at ``TABLE_TOP_Z`` and a block resting on it has its centre at ``TABLE_TOP_Z + 0.02`` (the
0.46 of CALVIN's block coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

SceneName = Literal["A", "B", "C", "D"]
BLOCK_NAMES: tuple[str, ...] = ("red_block", "blue_block", "pink_block")
BLOCK_COLORS: dict[str, tuple[float, float, float]] = {
    "red_block": (0.80, 0.10, 0.10),
    "blue_block": (0.10, 0.25, 0.85),
    "pink_block": (0.95, 0.45, 0.70),
}
# Full extents (x, y, z) in metres.
BLOCK_SIZES: dict[str, tuple[float, float, float]] = {
    "small": (0.04, 0.04, 0.04),
    "middle": (0.056, 0.04, 0.04),
    "big": (0.08, 0.04, 0.04),
}

TABLE_TOP_Z = 0.44
BLOCK_REST_Z = TABLE_TOP_Z + 0.02  # centre height of a block lying on the desk
SLIDER_SURFACE_Z = TABLE_TOP_Z + 0.001  # the shelf plank is 1 mm proud of the desk top
SLIDER_REST_Z = SLIDER_SURFACE_Z + 0.02  # centre height of a block lying on the shelf
DESK_X = (-0.62, 0.62)
DESK_Y = (-0.28, 0.20)  # front (robot side) to back
CABINET_Y = (0.02, 0.20)  # front face to back wall
# Underside of the cabinet's top plate, which is 1 cm thick (its top, where the lights sit, is at
# 0.65): high enough for the hand to lift a block off the shelf by the 3 cm lift_*_slider needs.
CABINET_TOP_Z = 0.64
SLIDER_Y = (0.035, 0.165)  # usable depth of the shelf behind the door
DOOR_Y = 0.012  # centre plane of the sliding door, just in front of the shelf
LIGHT_Z = 0.648  # LED and lightbulb centres, on top of the cabinet
LED_Y = 0.16
LIGHTBULB_Y = 0.132
BUTTON_Y = -0.12
SWITCH_Y = 0.061

DRAWER_TRAVEL = 0.22
BUTTON_TRAVEL = 0.02
SWITCH_TRAVEL = 0.088
DRAWER_Y = 0.0
DRAWER_Z = 0.32
TABLE_SPAWN_Y = (-0.15, -0.03)
SLIDER_SPAWN_Y = (0.05, 0.12)

ROBOT_BASE = (-0.34, -0.46, 0.24)


@dataclass(frozen=True)
class Wood:
    """A procedurally generated wood texture: base colour, grain colour and direction."""

    base: tuple[float, float, float]
    grain: tuple[float, float, float]
    vertical: bool  # grain runs along y (away from the robot) when True, along x otherwise


WALNUT = Wood(base=(0.36, 0.20, 0.13), grain=(0.22, 0.11, 0.07), vertical=True)
BLOND = Wood(base=(0.86, 0.76, 0.58), grain=(0.74, 0.62, 0.44), vertical=False)
HONEY_OAK = Wood(base=(0.74, 0.52, 0.26), grain=(0.58, 0.38, 0.17), vertical=False)
TEAK = Wood(base=(0.55, 0.37, 0.21), grain=(0.40, 0.25, 0.13), vertical=True)


# The hand housing reaches 0.1 m either side of the fingers along the shelf: a block nearer a
# side wall than this cannot be gripped from its side. The sliding door's edge needs more room:
# a door pushed to within a couple of centimetres of its end is left there.
SHELF_WALL_CLEARANCE = 0.105
SHELF_DOOR_CLEARANCE = 0.12
# The Panda's TCP reaches about 0.79 m (horizontally) from its base at shelf height; shelf spots
# keep a margin from that for the approach.
ARM_REACH = 0.76
SLOT_Y, SLOT_Y_NEAR = 0.0924, 0.065  # CALVIN's shelf-spot depth; as near the front as fits


def reach_x(y: float) -> float:
    """The largest x within ARM_REACH of the robot's base at depth ``y`` (the shelf is at the
    far right of the arm's reach in B and C)."""
    return ROBOT_BASE[0] + float(np.sqrt(ARM_REACH**2 - (y - ROBOT_BASE[1]) ** 2))


@dataclass(frozen=True)
class SceneLayout:
    """Everything that differs between CALVIN's four environments."""

    name: SceneName
    desk_wood: Wood
    furniture_wood: Wood  # drawer front and sliding door
    button_x: float
    switch_x: float
    door_origin_x: float
    slider_travel: float
    drawer_x: float
    block_sizes: dict[str, str]  # block name -> key of BLOCK_SIZES
    table_spawn_x: tuple[float, float]
    slider_left_spawn_x: tuple[float, float]
    slider_right_spawn_x: tuple[float, float]

    # -- derived geometry -------------------------------------------------------------------
    @property
    def slider_x(self) -> tuple[float, float]:
        """x extent of the shelf behind the door: one door width on either side of its origin.

        At joint value 0 the door covers ``[origin, origin + travel]`` (the right half); a
        positive joint value slides it left by that amount, uncovering the right half.
        """
        return (self.door_origin_x - self.slider_travel, self.door_origin_x + self.slider_travel)

    @property
    def cabinet_x(self) -> tuple[float, float]:
        """The cabinet spans the shelf plus a solid section that carries the switch."""
        lo, hi = self.slider_x
        return (min(lo, self.switch_x - 0.08) - 0.02, max(hi, self.switch_x + 0.08) + 0.02)

    def block_extent(self, block: str) -> np.ndarray:
        return np.asarray(BLOCK_SIZES[self.block_sizes[block]])

    # -- block slots for the evaluation's symbolic starts --------------------------------------
    # CALVIN hard-codes scene D's spots for every scene, which hides blocks in A, B and C. Here
    # each spot sits at a fixed offset from the low-x edge of its spawn box, with the offsets
    # taken from CALVIN's D numbers (so D gets exactly CALVIN's spots), then moved as little as
    # needed to where the expert can lift it: clear of the side wall and the door's edge, and
    # within ARM_REACH (moving it toward the shelf's front first).
    @property
    def slider_left_slot(self) -> np.ndarray:
        return self._shelf_slot(self.slider_left_spawn_x[0] + 0.0791, *self.liftable_shelf_x("left"))

    @property
    def slider_right_slot(self) -> np.ndarray:
        return self._shelf_slot(self.slider_right_spawn_x[0] + 0.1203, *self.liftable_shelf_x("right"))

    def liftable_shelf_x(self, side: Literal["left", "right"]) -> tuple[float, float]:
        """x range of a shelf half (uncovered, the door at its end) where the hand fits beside a
        block: clear of the side wall and of the door's edge."""
        if side == "left":
            return self.slider_x[0] + SHELF_WALL_CLEARANCE, self.door_origin_x - SHELF_DOOR_CLEARANCE
        return self.door_origin_x + SHELF_DOOR_CLEARANCE, self.slider_x[1] - SHELF_WALL_CLEARANCE

    @staticmethod
    def _shelf_slot(x: float, lo: float, hi: float) -> np.ndarray:
        x = min(max(x, lo), hi)
        for y in (SLOT_Y, SLOT_Y_NEAR):
            if x <= reach_x(y):
                return np.array([x, y, SLIDER_REST_Z])
        if reach_x(SLOT_Y_NEAR) < lo:
            raise ValueError(f"no shelf spot in [{lo:.3f}, {hi:.3f}] is within the arm's reach")
        return np.array([reach_x(SLOT_Y_NEAR), SLOT_Y_NEAR, SLIDER_REST_Z])

    @property
    def table_slots(self) -> tuple[np.ndarray, np.ndarray]:
        lo = self.table_spawn_x[0]
        return (np.array([lo + 0.05, -0.12, BLOCK_REST_Z]), np.array([lo + 0.23, -0.12, BLOCK_REST_Z]))


SCENES: dict[str, SceneLayout] = {
    "A": SceneLayout(
        name="A", desk_wood=WALNUT, furniture_wood=WALNUT,
        button_x=-0.28, switch_x=0.30, door_origin_x=-0.10, slider_travel=0.28, drawer_x=0.10,
        block_sizes={"red_block": "middle", "blue_block": "big", "pink_block": "small"},
        table_spawn_x=(-0.20, 0.35), slider_left_spawn_x=(-0.32, -0.16),
        slider_right_spawn_x=(-0.05, 0.13),
    ),
    "B": SceneLayout(
        name="B", desk_wood=BLOND, furniture_wood=BLOND,
        button_x=0.28, switch_x=-0.32, door_origin_x=0.088, slider_travel=0.304, drawer_x=0.18,
        block_sizes={"red_block": "small", "blue_block": "big", "pink_block": "middle"},
        table_spawn_x=(-0.35, 0.15), slider_left_spawn_x=(-0.12, 0.06),
        slider_right_spawn_x=(0.15, 0.33),
    ),
    "C": SceneLayout(
        name="C", desk_wood=HONEY_OAK, furniture_wood=WALNUT,
        button_x=-0.12, switch_x=-0.32, door_origin_x=0.06, slider_travel=0.24, drawer_x=0.10,
        block_sizes={"red_block": "big", "blue_block": "small", "pink_block": "middle"},
        table_spawn_x=(0.00, 0.35), slider_left_spawn_x=(-0.12, 0.06),
        slider_right_spawn_x=(0.15, 0.30),
    ),
    "D": SceneLayout(
        name="D", desk_wood=TEAK, furniture_wood=TEAK,
        button_x=-0.12, switch_x=0.30, door_origin_x=-0.10, slider_travel=0.28, drawer_x=0.18,
        block_sizes={"red_block": "middle", "blue_block": "small", "pink_block": "big"},
        table_spawn_x=(0.00, 0.35), slider_left_spawn_x=(-0.32, -0.16),
        slider_right_spawn_x=(-0.05, 0.13),
    ),
}
