"""Where everything stands in CALVIN's environments A, B, C and D.

Pure data (no MuJoCo): the scene builder, the reset samplers and the evaluation's
symbolic-to-physical start conversion all read these numbers. They are CALVIN's, as its
simulator loads them (calvin_env, github mees/calvin_env, ``conf/scene/calvin_scene_*.yaml`` and
the ``calvin_table_*`` URDFs at PyBullet's global scale 0.8), measured as world-frame boxes of
the table's parts, joint origins, axes and ranges, and rendered colours.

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
# CALVIN's blocks are untextured pure red, blue and magenta.
BLOCK_COLORS: dict[str, tuple[float, float, float]] = {
    "red_block": (1.0, 0.0, 0.0),
    "blue_block": (0.0, 0.0, 1.0),
    "pink_block": (1.0, 0.0, 1.0),
}
# Full extents (x, y, z) in metres.
BLOCK_SIZES: dict[str, tuple[float, float, float]] = {
    "small": (0.04, 0.04, 0.04),
    "middle": (0.056, 0.04, 0.04),
    "big": (0.08, 0.04, 0.04),
}

# -- the desk: one slab on four legs, a body under it that holds the drawer --------------------
TABLE_TOP_Z = 0.44
DESK_SLAB_Z = 0.40  # underside of the 4 cm slab
DESK_BODY_Z = 0.30  # underside of the body between the legs
BLOCK_REST_Z = TABLE_TOP_Z + 0.02  # centre height of a block lying on the desk
DESK_X = (-0.44, 0.44)
DESK_Y = (-0.18, 0.18)  # front (robot side) to back
LEG_SIZE = (0.04, 0.032)
DESK_BODY_INSET = 0.02  # the body's front and back faces sit this far inside the slab's

# -- the cabinet on the back of the desk ------------------------------------------------------
# Solid sections either side of the shelf opening have a trapezoid side profile: a front face
# sloping at 60 deg from (y 0.02, z 0.44) up to (y 0.14, CABINET_TOP_Z), a flat top to the back.
CABINET_Y = (0.02, 0.18)
CABINET_TOP_Z = 0.6479
SLOPE_ANGLE = np.pi / 3
SLOPE_UP = (0.0, float(np.cos(SLOPE_ANGLE)), float(np.sin(SLOPE_ANGLE)))  # up the front face
SLOPE_OUT = (0.0, -float(np.sin(SLOPE_ANGLE)), float(np.cos(SLOPE_ANGLE)))  # its outward normal
# Over the shelf opening: a back wall and a 2 cm top plate that covers only the back.
BACK_WALL_Y = 0.16
TOP_PLATE_Y = 0.1285
TOP_PLATE_Z = 0.6279  # its underside
# The shelf plank ("slider" surface) fills a recess in the desk top; its collision surface is
# 1 mm proud of the desk, so a block on it rests at 0.461.
SLIDER_Y = (0.02, 0.16)
SLIDER_SURFACE_Z = TABLE_TOP_Z + 0.001
SLIDER_RECESS_Z = TABLE_TOP_Z - 0.02  # bottom of the recess in the desk top that it fills
SLIDER_REST_Z = SLIDER_SURFACE_Z + 0.02  # centre height of a block lying on the shelf

# -- the sliding door: a 0.28 x 0.22 x 0.02 panel lying on the slope, moving along -x -------------
DOOR_ORIGIN_YZ = (0.075, 0.5353)  # its joint frame, on the slope, 0.11 m up it
DOOR_SIZE = (0.28, 0.22, 0.02)  # along x, up the slope, out of it
# Loop handle on the door (door frame: x from the door's left edge, y up the slope, z out):
# 4 cm wide, 16 cm along the slope, standing 2 to 8 cm out, with a 12 x 4 cm hole.
DOOR_HANDLE_X = (0.12, 0.16)
DOOR_HANDLE_Y = (-0.08, 0.08)
DOOR_HANDLE_Z = (0.02, 0.08)
DOOR_HANDLE_BAR = 0.02  # thickness of the loop's sides

# -- switch: a 12 cm bar on two posts, sliding up the slope by 0.088 ------------------------------
# Its frame sits 8 mm behind the slanted face (the posts run in grooves); in it, y points out of
# the face and z down the slope; the bar stands 4.4 to 6.4 cm off the frame.
SWITCH_ORIGIN_YZ = (0.0609, 0.4949)
SWITCH_BAR_X = 0.06  # half length
SWITCH_BAR_OUT = (0.044, 0.064)
SWITCH_BAR_ALONG = (-0.024, 0.008)  # along the frame's z (down the slope)
SWITCH_POST_WIDTH = 0.0279

# -- button, lights ---------------------------------------------------------------------------
BUTTON_Y = -0.12
BUTTON_RADIUS, BUTTON_HEIGHT = 0.032, 0.024  # black cylinder, its bottom 2 cm above the desk
BUTTON_COLLAR = (0.03, 0.04, 0.02)  # wooden ring round it: inner, outer radius, height
LED_SIZE = (0.16, 0.04, 0.016)  # a bar lying on the cabinet top, above the button
LED_Y = 0.16
LIGHTBULB_Y = 0.16  # a dome on the cabinet top, above the switch
LIGHTBULB_RADII = (0.028, 0.028, 0.0248)
LIGHT_Z = CABINET_TOP_Z

# -- the drawer (in the desk body, opening toward the robot) ------------------------------------
DRAWER_TRAVEL = 0.22
BUTTON_TRAVEL = 0.02
SWITCH_TRAVEL = 0.088
DRAWER_Y = 0.0  # joint frame: the back of the drawer body is 6 cm in front of it
DRAWER_Z = 0.32
DRAWER_HALF_WIDTH = 0.22  # front panel; the body is 0.20, its inside 0.18
DRAWER_BACK_Y = 0.06
DRAWER_FLOOR_Z = 0.3424  # collision floor (visual 0.34): a block in it rests at 0.3624
DRAWER_HANDLE = ((-0.12, 0.12), (-0.26, -0.18), (0.34, 0.38))  # x (from the drawer's centre), y, z
DRAWER_HANDLE_BAR = 0.02

TABLE_SPAWN_Y = (-0.15, -0.03)
SLIDER_SPAWN_Y = (0.05, 0.12)

ROBOT_BASE = (-0.34, -0.46, 0.24)
ROBOT_PEDESTAL = ((-0.39, -0.46), 0.13)  # white cylinder under the base: centre xy, radius


@dataclass(frozen=True)
class Wood:
    """A procedurally generated wood texture: the mean colour of CALVIN's texture and the
    direction its grain lines run in."""

    mean: tuple[float, float, float]  # albedo, 0-1
    along_y: bool  # grain lines run along y (away from the robot) when True, along x otherwise
    contrast: float = 0.25  # grain lines this much darker than the wood between them

    @property
    def base(self) -> tuple[float, float, float]:
        # The texture is about 27% grain (see furniture.wood_texture): lighten the base so the
        # mean comes out at ``mean``.
        return tuple(min(1.0, c / (1 - 0.27 * self.contrast)) for c in self.mean)

    @property
    def grain(self) -> tuple[float, float, float]:
        return tuple(c * (1 - self.contrast) for c in self.base)


def _rgb(r: int, g: int, b: int) -> tuple[float, float, float]:
    return (r / 255, g / 255, b / 255)


# Mean albedo of CALVIN's textures (dark_wood in A and the C furniture, light_wood in B, wood in
# C, D's dark_wood); CALVIN's desk grain runs along x in A and D and along y in B and C.
DARK_WOOD = _rgb(121, 70, 46)
A_DESK = Wood(DARK_WOOD, along_y=False, contrast=0.12)  # A's grain is faint (anisotropy 2)
B_DESK = Wood(_rgb(244, 196, 140), along_y=True)
C_DESK = Wood(_rgb(159, 108, 64), along_y=True)
D_DESK = Wood(_rgb(156, 117, 78), along_y=False)
DARK_FURNITURE = Wood(DARK_WOOD, along_y=False)

# The Panda's TCP reaches about 0.79 m (horizontally) from its base at shelf height; shelf spots
# keep a margin from that for the approach.
ARM_REACH = 0.77
# The hand housing reaches 0.1 m either side of the fingers (0.104 m turned by a grasp's small
# yaw): a block nearer a side wall of the shelf than this cannot be gripped with the fingers
# across the shelf, and the walls' slanted fronts lean over the shelf's front; the door's edge
# needs a little less.
SHELF_WALL_CLEARANCE = 0.11
SHELF_DOOR_CLEARANCE = 0.105
TABLE_SLOT_PUSH_ROOM = 0.13  # a 0.1 m push and then some, for a block 0.04 m wide along x
# CALVIN's shelf-spot depth; and as near the front as fits: the sliding door's back face leans
# over the shelf (y 0.044 at a block's top), which the front of a block there clears unless it
# is the big one lying along y.
SLOT_Y, SLOT_Y_NEAR = 0.0924, 0.08


def reach_x(y: float) -> float:
    """The largest x within ARM_REACH of the robot's base at depth ``y`` (the shelf is at the
    far right of the arm's reach in B and C)."""
    return ROBOT_BASE[0] + float(np.sqrt(ARM_REACH**2 - (y - ROBOT_BASE[1]) ** 2))


@dataclass(frozen=True)
class SceneLayout:
    """Everything that differs between CALVIN's four environments."""

    name: SceneName
    desk_wood: Wood
    furniture_wood: Wood  # drawer and sliding door
    button_x: float  # the LED bar sits above it on the cabinet top
    switch_x: float  # the lightbulb sits above it
    slider_x: tuple[float, float]  # the shelf opening in the cabinet
    door_origin_x: float  # the door's left edge at joint value 0
    slider_travel: float
    drawer_x: float
    block_sizes: dict[str, str]  # block name -> key of BLOCK_SIZES
    table_spawn_x: tuple[float, float]
    slider_left_spawn_x: tuple[float, float]
    slider_right_spawn_x: tuple[float, float]

    def door_x(self, joint: float = 0.0) -> tuple[float, float]:
        """x extent of the door panel at ``joint``: at 0 it covers the shelf's right half, a
        positive value slides it left by that much."""
        left = self.door_origin_x - joint
        return (left, left + DOOR_SIZE[0])

    def door_handle_x(self, joint: float = 0.0) -> float:
        """x of the middle of the door's handle at ``joint``."""
        return self.door_x(joint)[0] + sum(DOOR_HANDLE_X) / 2

    def block_extent(self, block: str) -> np.ndarray:
        return np.asarray(BLOCK_SIZES[self.block_sizes[block]])

    # -- block slots for the evaluation's symbolic starts --------------------------------------
    # CALVIN hard-codes scene D's spots for every scene, which hides blocks in A, B and C. Here
    # each spot sits at a fixed offset from the low-x edge of its spawn box, with the offsets
    # taken from CALVIN's D numbers (so D gets CALVIN's spots where they are liftable), then
    # moved as little as needed to where the expert can lift it: clear of the side wall and the
    # door's edge, and within ARM_REACH (moving it toward the shelf's front first).
    @property
    def slider_left_slot(self) -> np.ndarray:
        return self._shelf_slot(self.slider_left_spawn_x[0] + 0.0791, *self.liftable_shelf_x("left"))

    @property
    def slider_right_slot(self) -> np.ndarray:
        return self._shelf_slot(self.slider_right_spawn_x[0] + 0.1203, *self.liftable_shelf_x("right"))

    def liftable_shelf_x(self, side: Literal["left", "right"]) -> tuple[float, float]:
        """x range of a shelf half (uncovered, the door at its end) where the hand fits beside a
        block: clear of the side wall and of the door's edge."""
        if side == "left":  # the door at 0, its left edge at its origin
            return self.slider_x[0] + SHELF_WALL_CLEARANCE, self.door_x(0.0)[0] - SHELF_DOOR_CLEARANCE
        # the door at the end of its travel, which is not its width in B and C
        return self.door_x(self.slider_travel)[1] + SHELF_DOOR_CLEARANCE, self.slider_x[1] - SHELF_WALL_CLEARANCE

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
        """Two spots 0.18 m apart near the low-x end of the table's spawn box (CALVIN's D
        spots in D), moved right where the first is so near the button that a block pushed
        left from it would run into the button's collar before the push task's 0.1 m."""
        x = self.table_spawn_x[0] + 0.05
        if x > self.button_x:
            x = max(x, self.button_x + BUTTON_COLLAR[1] + TABLE_SLOT_PUSH_ROOM)
        return (np.array([x, -0.12, BLOCK_REST_Z]), np.array([x + 0.18, -0.12, BLOCK_REST_Z]))


SCENES: dict[str, SceneLayout] = {
    "A": SceneLayout(
        name="A", desk_wood=A_DESK, furniture_wood=DARK_FURNITURE,
        button_x=-0.28, switch_x=0.30, slider_x=(-0.36, 0.16), door_origin_x=-0.10,
        slider_travel=0.28, drawer_x=0.10,
        block_sizes={"red_block": "middle", "blue_block": "big", "pink_block": "small"},
        table_spawn_x=(-0.20, 0.35), slider_left_spawn_x=(-0.32, -0.16),
        slider_right_spawn_x=(-0.05, 0.13),
    ),
    "B": SceneLayout(
        name="B", desk_wood=B_DESK, furniture_wood=Wood(B_DESK.mean, along_y=False),
        button_x=0.28, switch_x=-0.32, slider_x=(-0.18, 0.34), door_origin_x=0.088,
        slider_travel=0.304, drawer_x=0.18,
        block_sizes={"red_block": "small", "blue_block": "big", "pink_block": "middle"},
        table_spawn_x=(-0.35, 0.15), slider_left_spawn_x=(-0.12, 0.06),
        slider_right_spawn_x=(0.15, 0.33),
    ),
    "C": SceneLayout(
        name="C", desk_wood=C_DESK, furniture_wood=DARK_FURNITURE,
        button_x=-0.12, switch_x=-0.32, slider_x=(-0.18, 0.34), door_origin_x=0.06,
        slider_travel=0.24, drawer_x=0.10,
        block_sizes={"red_block": "big", "blue_block": "small", "pink_block": "middle"},
        table_spawn_x=(0.00, 0.35), slider_left_spawn_x=(-0.12, 0.06),
        slider_right_spawn_x=(0.15, 0.30),
    ),
    "D": SceneLayout(
        name="D", desk_wood=D_DESK, furniture_wood=Wood(D_DESK.mean, along_y=False),
        button_x=-0.12, switch_x=0.30, slider_x=(-0.36, 0.16), door_origin_x=-0.10,
        slider_travel=0.28, drawer_x=0.18,
        block_sizes={"red_block": "middle", "blue_block": "small", "pink_block": "big"},
        table_spawn_x=(0.00, 0.35), slider_left_spawn_x=(-0.32, -0.16),
        slider_right_spawn_x=(-0.05, 0.13),
    ),
}
