"""A scripted expert for the WidowX scenes, planning from the simulator's privileged state.

Like CALVIN's expert (:mod:`susie_bench.agents.scripted`) it acts only through the env's
actions (BridgeData's: end-effector position and rotation deltas, an absolute gripper command)
and reads the env it was ``attach``-ed to: ``env.current_info()`` (object poses, contacts,
which object both finger pads touch, the pinch point, the commanded pose) and ``env.scene``
(the scene's objects and scenery). It works out the goal from the instruction and runs a
script, a Python generator of actions that reads the state afresh at every step:

* **pick and place** ("put X in / on Y", a :class:`~susie_bench.tasks.widowx.success.PlacedIn`
  goal): come over X at a travel height, open the fingers a little wider than X, turn them
  across X's width (each object's grasp is in :data:`GRASPS`), go down, close, lift, check that
  both pads hold X (else open and try again), carry X so that X's centre (not the hand) is over
  the middle of Y's receptacle, lower it until its bottom is a little above Y's floor (or, when
  X is longer than Y is wide, above Y's rim), open and rise. If X did not end up in Y and there
  is time, it starts again.
* **push** ("move X to the top of the table", a
  :class:`~susie_bench.tasks.widowx.success.MovedPast` goal; "push the pot to the left" in
  the training scenes, a :class:`~susie_bench.tasks.widowx.success.MovedBy` goal): the
  fingers, across the push (spread open on things wider than the open hand, closed on
  smaller ones), come down behind X and drive it on, steering so that the push goes through
  X's centre, then back off.

Walls and obstacles. Below the rim of a *well* (the sink's basin, or a pot X lies in) the
gripper must fit inside it: the finger pads once they reach below the rim, the gripper's 9 cm
bar too once it does; its pads must not land on a taller neighbour either.
:meth:`WidowXExpert._grasp_plans` searches grasps near the preferred one (other points along
X or another part of it, turned fingers, a narrower opening, a grip off X's middle that pushes
it to the middle as the fingers close, a higher grip) for ones that fit. An object that rolls
(the eggplant, the corn) lying too close along a wall for any of them is first rolled away: the
closed fingers press on its top and move out from the wall, as a teleoperator would nudge it.
Tall scenery (the faucet and its spout, the drying rack's slats) and the other objects are
boxes the hand and what it holds keep clear of: the hand travels high enough over them, turns
a held object about the vertical to keep it off them, leans its wrist away from a spout over
the grasp, or as a last resort slides in under it.

Motion: each step the wanted pinch point and gripper orientation (pointing straight down, the
fingers' axis at a chosen yaw, leaning outwards for targets near the edge of the arm's reach)
give the end-effector pose they need, and the action is its difference from the env's
*commanded* pose, capped at the step's speed (the servos follow the command to a fraction of a
millimetre within one 0.2 s step) and 0.2 rad of turn. A move ends when the pinch point is
within tolerance, or when the hand has stopped against something.

``variation=True`` (the data collector's setting) draws from the agent's seeded generator the
speed (1.6-3.2 cm per step), travel and approach heights, grasp offsets along the object and
in yaw, the opening, the drop height and point, short pauses, and a Gaussian noise of 1.5 mm
on free-space steps, so no two demonstrations are the same trajectory. Without it the expert
is deterministic. ``benchmarks/widowx_expert.py`` measures both on every task's protocol
trials and on random placements.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from susie_bench.agents.base import InstructionRefused
from susie_bench.envs.calvin.transforms import mat_to_euler, rotation_error, rotvec_to_mat
from susie_bench.envs.widowx import robot
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.envs.widowx.placement import footprint, footprints_apart
from susie_bench.tasks.widowx.success import MovedBy, MovedPast, PlacedIn, half_height, receptacle_floor, rotation

Action = np.ndarray
Script = Iterator[Action]

OPEN, CLOSED = 1.0, 0.0
PINCH_FROM_EE = robot.PINCH_OFFSET - robot.EE_OFFSET  # along the approach axis
PAD_REACH = robot.PAD_LENGTH / 2  # the fingertips lie this far past the pinch point
PAD_HALF_WIDTH = robot.PAD_HALF_HEIGHT  # across the fingers' axis, seen from above
PAD_THICKNESS = robot.PAD_THICKNESS
BAR_HALF_LENGTH, BAR_HALF_WIDTH = 0.045, 0.012  # the bar that carries the fingers
WALL_MARGIN = 0.003  # m kept between the gripper and a well's wall
TIP_CLEARANCE = 0.003  # m between the fingertips and what the object lies on
MAX_TURN = 0.2  # rad of orientation change per step
REACH_START_LEAN = 0.45  # m from the base where the hand starts leaning outwards
LEAN_PER_METRE = 6.0  # rad of lean per metre beyond it
MAX_LEAN = 0.5
STALL_STEPS = 2  # a move ends after this many steps without progress against an obstacle
# The gripper pointing straight down, its fingers' axis along world y (the home pose's).
DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


class ExpertRefused(InstructionRefused, ValueError):
    """The expert cannot do what the instruction asks in this scene (an object it names is not
    there, or it has no grasp for it)."""


class _GaveUp(Exception):
    """A script ran out of ways to go on (the reason is the message)."""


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


def _unwrapped(env: Any) -> Any:
    return getattr(env, "unwrapped", env)


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _yaw_of(quat) -> float:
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


def opening_command(half_gap: float) -> float:
    """The gripper command that opens each pad's face ``half_gap`` from the centre line."""
    span = robot.FINGER_TARGET_OPEN - robot.FINGER_TARGET_CLOSE
    return float(np.clip((half_gap - robot.FINGER_TARGET_CLOSE) / span, 0.0, 1.0))


def _nearest_half_turn(yaw: float, heading: float) -> float:
    """``yaw`` or ``yaw`` + pi (the same two-finger grasp), whichever is nearer ``heading``."""
    diff = _wrap(yaw - heading)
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


def _lean_of(mat: np.ndarray, yaw: float) -> float:
    """The lean of a gripper orientation (as :func:`gripper_orientation` takes it)."""
    return float(np.arctan2(-(mat[:2, 0] @ np.array([np.cos(yaw), np.sin(yaw)])), -mat[2, 0]))


def goal_of(task: Any) -> PlacedIn | MovedPast | MovedBy:
    """The success test of a task (a WidowX or training task, or the test itself)."""
    goal = getattr(task, "success_test", task)
    if not isinstance(goal, (PlacedIn, MovedPast, MovedBy)):
        raise ExpertRefused(f"the WidowX expert has no script for a {type(goal).__name__} goal")
    return goal


@dataclass(frozen=True)
class _GraspPlan:
    point: np.ndarray  # the pinch point
    yaw: float
    half_gap: float


class WidowXExpert:
    """Privileged scripted expert for the WidowX scenes (and the training scenes built like them).

    Call :meth:`attach` with the env (the harness does this when an episode starts), then
    :meth:`reset` with an instruction (or :meth:`reset_task` with a task) and :meth:`act` every
    step; :attr:`done` says the script has finished (it then holds still) and :attr:`failure`
    why it gave up, if it did.
    """

    obs_mode = "state"

    def __init__(self, seed: int | None = None, variation: bool = False) -> None:
        self.variation = bool(variation)
        self._rng = np.random.default_rng(seed)
        self._env: Any = None
        self._script: Script | None = None
        self._goal: PlacedIn | MovedPast | MovedBy | None = None
        self._task: str | None = None
        self._gripper = OPEN
        self._done = True
        self.failure: str | None = None
        self._scenery: list[Obstacle] = []
        self._holding: str | None = None  # the object the script has picked up
        self.phase = ""  # what the script is doing (for debugging)
        self._draw_style()

    # -- protocol ----------------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def attach(self, env: Any) -> None:
        """Privileged access: the env whose state the expert plans from."""
        self._env = _unwrapped(env)
        self._scenery = scenery_obstacles(self._env.scene)

    @property
    def done(self) -> bool:
        return self._done

    @property
    def goal(self) -> PlacedIn | MovedPast | MovedBy | None:
        return self._goal

    @property
    def task(self) -> str | None:
        """The name of the task being done (None for a bare success test)."""
        return self._task

    def reset(self, instruction: str) -> None:
        if self._env is None:
            raise RuntimeError("WidowXExpert needs the env: call attach(env) before reset()")
        self.reset_task(task_from_instruction(instruction, self._env))

    def reset_task(self, task: Any) -> None:
        """Start the script for ``task`` (anything with a ``success_test``, or the test)."""
        if self._env is None:
            raise RuntimeError("WidowXExpert needs the env: call attach(env) before reset_task()")
        goal = goal_of(task)
        present = set(self._env.scene.objects)
        named = {goal.obj} | ({goal.target} if isinstance(goal, PlacedIn) else set())
        if named - present:
            raise ExpertRefused(f"this scene has no {', '.join(sorted(named - present))} "
                                f"(it has {', '.join(self._env.scene.objects)})")
        if isinstance(goal, PlacedIn) and goal.obj not in GRASPS:
            raise ExpertRefused(f"the expert has no grasp for {goal.obj!r}")
        self._goal = goal
        self._task = getattr(task, "name", None)
        self._draw_style()
        self._holding = None
        self._gripper = float(self._info["robot"]["gripper_command"])
        self._script = self._pick_and_place(goal) if isinstance(goal, PlacedIn) else self._push(goal)
        self._done, self.failure = False, None

    def act(self, obs: Mapping[str, np.ndarray] | None = None) -> Action:
        if self._script is not None and not self._done:
            try:
                return next(self._script)
            except StopIteration:
                self._done = True
        return self._still()

    # -- style (natural variation) -----------------------------------------------------------
    def _draw_style(self) -> None:
        rng, vary = self._rng, self.variation
        self._speed = rng.uniform(0.016, 0.032) if vary else 0.025  # m per step in free space
        self._travel_z = rng.uniform(0.13, 0.19) if vary else 0.16  # pinch height of a carry
        self._approach_dz = rng.uniform(0.04, 0.1) if vary else 0.06  # above the grasp, before going down
        self._drop_dz = rng.uniform(0.005, 0.025) if vary else 0.012  # object bottom over the floor at release
        self._clearance = rng.uniform(0.006, 0.014) if vary else 0.01  # opening beyond the object's half width
        self._noise = 0.0015 if vary else 0.0
        self._pause_chance = 0.25 if vary else 0.0

    def _jitter(self, scale: float) -> float:
        return float(self._rng.uniform(-scale, scale)) if self.variation else 0.0

    # -- reading the state -------------------------------------------------------------------
    @property
    def _info(self) -> dict[str, Any]:
        return self._env.current_info()

    def _object(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        state = self._info["objects"][name]
        return np.asarray(state["pos"], float), np.asarray(state["quat"], float)

    def _pinch(self) -> np.ndarray:
        return np.asarray(self._info["robot"]["pinch_pos"], float)

    def _wells_around(self, name: str) -> list[Well]:
        """The wells that ``name`` lies in: the sink's basin, a container it is inside."""
        pos, quat = self._object(name)
        wells = []
        sink = getattr(self._env.scene, "sink", None)
        if sink is not None:
            basin = Well(rim=0.0, box=(*sink.basin_x, *sink.basin_y))
            if basin.contains(pos) and pos[2] < basin.rim:
                wells.append(basin)
        bottom = pos[2] - half_height(name, quat)
        for other in self._env.scene.objects:
            model = OBJECTS[other]
            if other == name or model.receptacle is None or not model.receptacle.deep:
                continue
            opos, _ = self._object(other)
            well = Well(rim=float(opos[2] + model.half_extents[2]), centre=tuple(opos[:2]),
                        radius=float(model.receptacle.half_extents[0]))
            if well.contains(pos) and bottom < well.rim:
                wells.append(well)
        return wells

    # -- motion ------------------------------------------------------------------------------
    def _lean(self, xy, yaw: float) -> float:
        """A lean that keeps a target far from the base within reach: the fingertips tip
        outwards (about the fingers' axis) by up to MAX_LEAN."""
        r = float(np.hypot(xy[0], xy[1]))
        amount = float(np.clip((r - REACH_START_LEAN) * LEAN_PER_METRE, 0.0, MAX_LEAN))
        if amount == 0.0:
            return 0.0
        toward = -np.array([np.cos(yaw), np.sin(yaw)])  # where a positive lean tips the fingertips
        outward = toward @ (np.asarray(xy[:2], float) / r)
        return amount * float(np.sign(outward) or 1.0) * min(1.0, abs(outward) * 2)

    def _step_to(self, pinch, mat: np.ndarray, speed: float, noise: bool = True) -> Action:
        robot_info = self._info["robot"]
        ee_wanted = np.asarray(pinch, float) - mat[:, 0] * PINCH_FROM_EE
        delta = ee_wanted - np.asarray(robot_info["target_pos"], float)
        dist = float(np.linalg.norm(delta))
        if dist > speed:
            delta *= speed / dist
        if noise and self._noise:
            delta = delta + self._rng.normal(0.0, self._noise, 3)
        turn = rotation_error(mat, rotation(robot_info["target_quat"]))
        angle = float(np.linalg.norm(turn))
        if angle > MAX_TURN:
            turn *= MAX_TURN / angle
        action = np.zeros(7)
        action[:3] = delta
        action[3:6] = mat_to_euler(rotvec_to_mat(turn))
        action[6] = self._gripper
        return action.astype(np.float32)

    def _move(self, pinch, mat: np.ndarray, speed: float | None = None, tol: float = 0.004,
              max_steps: int = 40, noise: bool = True, rot_tol: float = 0.05) -> Script:
        """Drive the pinch point to ``pinch`` and the gripper to ``mat``; stops when there, or
        when the hand has made no progress for STALL_STEPS steps (it is against something)."""
        pinch = np.asarray(pinch, float)
        stalled, last = 0, None
        for _ in range(max_steps):
            robot_info = self._info["robot"]
            here = np.asarray(robot_info["pinch_pos"], float)
            rot_error = float(np.linalg.norm(rotation_error(mat, rotation(robot_info["ee_quat"]))))
            if np.abs(here - pinch).max() < tol and rot_error < rot_tol:
                return
            if last is not None and np.linalg.norm(here - last[0]) < 0.001 and rot_error > last[1] - 0.01:
                stalled += 1
                if stalled >= STALL_STEPS:
                    return
            else:
                stalled = 0
            last = (here, rot_error)
            yield self._step_to(pinch, mat, speed or self._speed, noise)

    def _still(self) -> Action:
        return np.array([0, 0, 0, 0, 0, 0, self._gripper], dtype=np.float32)

    def _hold(self, steps: int) -> Script:
        for _ in range(steps):
            yield self._still()

    def _grip(self, command: float, steps: int = 2) -> Script:
        self._gripper = command
        yield from self._hold(steps)

    def _maybe_pause(self) -> Script:
        if self._pause_chance and self._rng.random() < self._pause_chance:
            yield from self._hold(int(self._rng.integers(1, 4)))

    def _commanded_mat(self) -> np.ndarray:
        return rotation(self._info["robot"]["target_quat"])

    # -- routes round obstacles ----------------------------------------------------------------
    def _hand(self, yaw: float, lean: float = 0.0) -> Hand:
        """The hand at fingers' yaw ``yaw`` and ``lean``, with the box of what it holds."""
        if self._holding is None or not self._info["grasped"][self._holding]:
            return Hand(yaw, lean=lean)
        pos, quat = self._object(self._holding)
        extents = np.abs(rotation(quat)) @ np.asarray(OBJECTS[self._holding].half_extents)
        rel = pos - self._pinch()
        return Hand(yaw, (rel[0] - extents[0], rel[0] + extents[0], rel[1] - extents[1], rel[1] + extents[1],
                          rel[2] - extents[2], rel[2] + extents[2]), lean)

    def _neighbours(self, name: str) -> list[tuple[np.ndarray, float]]:
        """The other objects near ``name`` (but not a container it lies in): each one's
        footprint (corners, seen from above) and the height of its top."""
        pos, _ = self._object(name)
        near = []
        for other in self._env.scene.objects:
            if other in (name, self._holding):
                continue
            opos, oquat = self._object(other)
            model = OBJECTS[other]
            if np.hypot(*(opos[:2] - pos[:2])) > model.footprint + OBJECTS[name].footprint + 0.06:
                continue
            if model.receptacle is not None and model.receptacle.deep and \
                    np.hypot(*(opos[:2] - pos[:2])) < model.receptacle.half_extents[0]:
                continue  # it lies inside this one: the container's wall is a well
            corners = footprint(other, opos[0], opos[1], _yaw_of(oquat))
            near.append((corners, float(opos[2] + half_height(other, oquat))))
        return near

    def _object_obstacles(self, exclude: Sequence[str]) -> list[Obstacle]:
        obstacles = []
        for name in self._env.scene.objects:
            if name in exclude or name == self._holding:
                continue
            pos, quat = self._object(name)
            ex, ey, ez = np.abs(rotation(quat)) @ np.asarray(OBJECTS[name].half_extents)
            obstacles.append(Obstacle((pos[0] - ex, pos[0] + ex, pos[1] - ey, pos[1] + ey), pos[2] - ez, pos[2] + ez))
        return obstacles

    @staticmethod
    def _column_clear(xy, z_low: float, z_high: float, obstacles, hand: Hand) -> bool:
        return not any(o.hits((xy[0], xy[1], z), hand) for o in obstacles
                       for z in np.arange(z_low, z_high + 0.005, 0.01))

    @staticmethod
    def _segment_clear(a, b, z: float, obstacles, hand: Hand, wells=()) -> bool:
        """Whether the hand moves from ``a`` to ``b`` at height ``z`` clear of ``obstacles``
        and inside ``wells`` (not checked at ``b``: where the hand is, or the grasp planned
        to fit)."""
        a, b = np.asarray(a[:2], float), np.asarray(b[:2], float)
        count = max(2, int(np.linalg.norm(b - a) / 0.01) + 1)
        for t in np.linspace(0.0, 1.0, count):
            xy = a + t * (b - a)
            if any(o.hits((xy[0], xy[1], z), hand) for o in obstacles):
                return False
            if wells and t < 1.0 and not gripper_fits(wells, (xy[0], xy[1], z), hand.yaw, robot.FINGER_OPEN):
                return False
        return True

    def _side_point(self, xy, z: float, z_high: float, obstacles, hand: Hand, wells) -> np.ndarray | None:
        """The nearest point to ``xy`` from which the hand can go straight up to ``z_high`` and
        slide across to ``xy`` at height ``z``."""
        xy = np.asarray(xy[:2], float)
        for distance in np.arange(0.03, 0.15, 0.015):
            for angle in np.linspace(-np.pi, np.pi, 16, endpoint=False):
                side = xy + distance * np.array([np.cos(angle), np.sin(angle)])
                if (self._column_clear(side, z, z_high, obstacles, hand)
                        and (not wells or gripper_fits(wells, (side[0], side[1], z), hand.yaw, robot.FINGER_OPEN))
                        and self._segment_clear(side, xy, z, obstacles, hand, wells)):
                    return side
        return None

    def _route(self, point, mat: np.ndarray, approach_dz: float, exclude: Sequence[str] = (),
               wells: Sequence[Well] = (), slide: bool = True, hand: Hand | None = None) -> list[tuple[np.ndarray, str]]:
        """Waypoints from the hand to ``point`` past the scenery: out from under anything over
        the hand, up to a travel height that clears what lies between, across, and down
        (sliding in from the side under anything over ``point``), the last ``approach_dz``
        slowly. Each waypoint is tagged "leave", "rise" (both in the hand's present orientation),
        "travel", "approach" or "final"; ``hand`` is the hand as it will be at ``point``."""
        point = np.asarray(point, float)
        here = self._pinch()
        if hand is None:
            yaw = float(np.arctan2(-mat[0, 1], mat[1, 1]))
            hand = self._hand(yaw, _lean_of(mat, yaw))
        current = self._commanded_mat()
        current_yaw = float(np.arctan2(-current[0, 1], current[1, 1]))
        hand_now = self._hand(current_yaw, _lean_of(current, current_yaw))  # as it is, before turning
        scenery = self._scenery
        everything = scenery + self._object_obstacles(exclude)
        travel = max(self._travel_z, here[2], point[2] + approach_dz)
        while travel < 0.3 and not (self._segment_clear(here, point, travel, everything, hand)
                                    and self._segment_clear(here, point, travel, everything, hand_now)):
            travel += 0.01
        waypoints: list[tuple[np.ndarray, str]] = []
        start = here
        if not self._column_clear(here, here[2], travel, scenery, hand_now):
            side = self._side_point(here, here[2], travel, scenery, hand_now, self._wells_at(here))
            if side is not None:
                start = np.array([side[0], side[1], here[2]])
                waypoints.append((start, "leave"))
        waypoints.append((np.array([start[0], start[1], travel]), "rise"))
        above = point + np.array([0.0, 0.0, approach_dz])
        if self._column_clear(point, point[2], travel, scenery, hand):
            waypoints.append((np.array([point[0], point[1], travel]), "travel"))
            waypoints.append((above, "approach"))
        else:
            # slide in under what is over ``point``
            side = None
            if slide:
                slide_z = point[2] + 0.002
                side = self._side_point(point, slide_z, travel, scenery, hand, wells)
            if side is None:
                raise _GaveUp(f"no way round the scenery to {np.round(point, 3).tolist()}")
            waypoints.append((np.array([side[0], side[1], travel]), "travel"))
            waypoints.append((np.array([side[0], side[1], slide_z]), "approach"))
            waypoints.append((np.array([point[0], point[1], slide_z]), "approach"))
        waypoints.append((point, "final"))
        return waypoints

    def _go(self, point, mat: np.ndarray, approach_dz: float = 0.04, exclude: Sequence[str] = (),
            wells: Sequence[Well] = (), final_speed: float = 0.02, tol: float = 0.003, slide: bool = True,
            hand: Hand | None = None) -> Script:
        """Move to ``point`` by :meth:`_route` (turning the hand to ``mat`` once up and away)."""
        current = self._commanded_mat()
        for waypoint, kind in self._route(point, mat, approach_dz, exclude, wells, slide, hand):
            self.phase = kind
            # on the way the hand need not have finished turning; at the end it must
            if kind in ("leave", "rise"):
                yield from self._move(waypoint, current, tol=0.012 if kind == "rise" else 0.006, rot_tol=0.25)
            elif kind == "travel":
                yield from self._move(waypoint, mat, tol=0.012, rot_tol=0.2)
            elif kind == "approach":
                yield from self._move(waypoint, mat, tol=0.006, rot_tol=0.1)
            else:
                yield from self._maybe_pause()
                yield from self._move(waypoint, mat, speed=min(self._speed, final_speed), tol=tol, noise=False)

    def _wells_at(self, point) -> list[Well]:
        sink = getattr(self._env.scene, "sink", None)
        if sink is None:
            return []
        basin = Well(rim=0.0, box=(*sink.basin_x, *sink.basin_y))
        return [basin] if basin.contains(point) and point[2] - PAD_REACH < basin.rim else []

    # -- grasping ----------------------------------------------------------------------------
    def _plan_grasp(self, name: str, moved=(0.0, 0.0, 0.0)) -> _GraspPlan | None:
        """The first of :meth:`_grasp_plans`, or None."""
        return next(self._grasp_plans(name, moved), None)

    def _grasp_plans(self, name: str, moved=(0.0, 0.0, 0.0)) -> Iterator[_GraspPlan]:
        """Grasps of ``name`` as it lies now (or ``moved`` by that much) that fit the wells round
        it: the preferred one (with this demonstration's offsets), then others, nearest the
        preferred first."""
        grasp = GRASPS[name]
        wells = self._wells_around(name)
        neighbours = self._neighbours(name)
        pos, quat = self._object(name)
        pos = pos + np.asarray(moved, float)
        mat = rotation(quat)
        bottom = pos[2] - half_height(name, quat)
        heading = float(np.arctan2(pos[1], pos[0]))
        base_yaw = heading if grasp.round else _nearest_half_turn(_yaw_of(quat), heading)
        first_section = grasp.sections[0]
        preferred_along = float(np.clip(grasp.along + self._jitter(0.008), first_section.start, first_section.end))
        preferred_yaw = base_yaw + self._jitter(0.08)
        clearance = self._clearance

        def heights(section: Section) -> np.ndarray:
            # from the fingertips just clear of the support up to the pads' lower edge 0.6 of the
            # section's half width over its middle
            middle = pos[2] + section.dz
            low = max(middle + grasp.height, bottom + PAD_REACH + TIP_CLEARANCE)
            return np.linspace(low, max(low, middle + 0.6 * section.half_width + PAD_REACH), 7)

        def plan(section: Section, along: float, yaw_offset: float, gap: float, z: float,
                 shift: float = 0.0) -> _GraspPlan | None:
            if grasp.round:
                yaw = heading + yaw_offset
            else:
                yaw = preferred_yaw if yaw_offset == 0.0 else base_yaw + yaw_offset
            across = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # the fingers' axis
            point = pos + mat[:, 0] * along + across * shift
            point[2] = z
            # a grasp off the section's middle (``shift`` along the fingers' axis) opens wider by
            # as much; closing, the farther pad then pushes the object to the middle
            width = section.half_width if grasp.round else section.half_width / max(np.cos(yaw - base_yaw), 0.5)
            half_gap = min(robot.FINGER_OPEN, width + abs(shift) + gap)
            if half_gap < width + abs(shift) + 0.0015:
                return None
            # a neighbour lower than the section's middle does no harm: a pad that lands on it
            # stops there, still beside the section
            tall = [(corners, top) for corners, top in neighbours if top > pos[2] + section.dz - 0.003]
            fits = gripper_fits(wells, point, yaw, half_gap, tall)
            return _GraspPlan(point, yaw, half_gap) if fits else None

        first = plan(first_section, preferred_along, 0.0, clearance, float(heights(first_section)[0]))
        if first is not None:
            yield first
        elif not wells and not neighbours:
            return
        yaw_offsets = (list(np.linspace(0, np.pi, 12, endpoint=False)) if grasp.round
                       else [0.0, 0.15, -0.15, 0.3, -0.3])
        shifts = [0.0] + [sign * step for step in np.arange(0.0025, 0.026, 0.0025) for sign in (1, -1)]
        for section in grasp.sections:
            nearest = float(np.clip(preferred_along, section.start, section.end))
            alongs = [nearest] + sorted((a for a in np.linspace(section.start, section.end, 4) if abs(a - nearest) > 1e-4),
                                        key=lambda a: abs(a - nearest))
            for z in heights(section):
                for shift in shifts:
                    for gap in (clearance, 0.006, 0.004):
                        for yaw_offset in yaw_offsets:
                            for along in alongs:
                                found = plan(section, float(along), yaw_offset, gap, float(z), shift)
                                if found is not None:
                                    yield found

    def _reachable_grasp(self, name: str, wells, tries: int = 40):
        """The first grasp plan that the hand can come down to without sliding in under the
        scenery (leaning if it must), else the first plan with a slide; (None, None, True) if
        no grasp fits."""
        fallback = None
        for k, plan in enumerate(self._grasp_plans(name)):
            mat, slide = self._clear_orientation(plan.point, plan.yaw, self._approach_dz, (name,), wells)
            if not slide:
                return plan, mat, False
            fallback = fallback or (plan, mat, True)
            if k >= tries:
                break
        return fallback or (None, None, True)

    def _clear_orientation(self, point, yaw: float, approach_dz: float, exclude, wells) -> tuple[np.ndarray, bool]:
        """The gripper pointing down at ``yaw`` (leaning outwards near the edge of the reach),
        or, if the scenery blocks the way down to ``point``, leaning the wrist away from it;
        failing that, coming in from the side (the second value: whether the route may slide)."""
        base = self._lean(point, yaw)
        for lean in (base, base + 0.35, base - 0.35, base + 0.55, base - 0.55):
            mat = gripper_orientation(yaw, lean)
            try:
                self._route(point, mat, approach_dz, exclude, wells, slide=False)
            except _GaveUp:
                continue
            return mat, False
        return gripper_orientation(yaw, base), True

    def _roll_away(self, name: str) -> Script:
        """Roll a round-sectioned object lying against a wall away from it: the closed fingers,
        their axis along the object, press on its top and move out from the wall."""
        pos, quat = self._object(name)
        wells = self._wells_around(name)
        if not wells:
            raise _GaveUp(f"{name} has no wall to roll away from, yet no grasp fits")
        axis = rotation(quat)[:2, 0]
        axis = axis / np.linalg.norm(axis)
        out, _ = min((well.inward(pos) for well in wells), key=lambda option: option[1])
        side = np.array([-axis[1], axis[0]])  # across the object
        side = side if side @ out > 0 else -side
        radius = GRASPS[name].sections[0].half_width
        yaw = float(np.arctan2(axis[1], axis[0])) + np.pi / 2  # fingers along the object
        yaw = _nearest_half_turn(yaw, float(np.arctan2(pos[1], pos[0])))
        mat = gripper_orientation(yaw)
        top = pos[2] + radius
        contact = np.array([*(pos[:2] - side * 0.5 * radius), top + PAD_REACH - 0.006])
        yield from self._grip(CLOSED, 1)
        yield from self._go(contact, mat, approach_dz=0.04, exclude=(name,), final_speed=0.015)
        # as far as a grasp needs, and a centimetre more; the hand travels twice as far as the
        # object rolls, and slows down at the end so that the object stops under it
        distance = next((d for d in np.arange(0.01, 0.06, 0.005)
                         if self._plan_grasp(name, moved=(*(side * d), 0.0)) is not None), 0.05) + 0.01
        self.phase = "roll"
        end = np.r_[contact[:2] + side * 2 * distance, contact[2]]
        yield from self._move(end - np.r_[side * 0.01, 0.0], mat, speed=0.012, tol=0.004, noise=False)
        yield from self._move(end, mat, speed=0.004, tol=0.002, noise=False)
        yield from self._hold(2)
        yield from self._move(self._pinch() + np.array([0.0, 0.0, 0.04]), mat, speed=0.01, tol=0.01, noise=False)

    def _pick(self, name: str, attempts: int = 3) -> Script:
        """Grasp ``name`` and lift it to the travel height; _GaveUp after ``attempts``."""
        rolls = 0
        for _ in range(attempts + 2):
            wells = self._wells_around(name)
            plan, mat, slide = self._reachable_grasp(name, wells)
            if plan is None:
                if not GRASPS[name].rolls or rolls >= 2:
                    raise _GaveUp(f"no grasp of {name} fits between the walls round it")
                rolls += 1
                yield from self._roll_away(name)
                continue
            attempts -= 1
            self._gripper = opening_command(plan.half_gap)
            yield from self._go(plan.point, mat, self._approach_dz, exclude=(name,), wells=wells, slide=slide)
            self.phase = "grasp"
            yield from self._grip(CLOSED, 2)
            self._holding = name
            lift = plan.point + np.array([0.0, 0.0, 0.04])
            if self._column_clear(plan.point, plan.point[2], lift[2], self._scenery, self._hand(plan.yaw)):
                yield from self._move(lift, mat, speed=0.02, tol=0.01, noise=False)
            if self._info["grasped"][name]:
                return
            self._holding = None
            yield from self._grip(OPEN, 2)
            if attempts <= 0:
                break
        raise _GaveUp(f"could not grasp {name}")

    # -- scripts -----------------------------------------------------------------------------
    def _pick_and_place(self, goal: PlacedIn) -> Script:
        try:
            for _ in range(3):
                yield from self._pick(goal.obj)
                yield from self._place(goal)
                yield from self._hold(2)
                if goal(self._info, self._info):
                    break
        except _GaveUp as error:
            self.failure = str(error)
        yield from self._hold(1)

    def _place(self, goal: PlacedIn) -> Script:
        drop, mat, hand, wells = self._plan_drop(goal)
        yield from self._go(drop, mat, approach_dz=0.03, exclude=(goal.target,), wells=wells, final_speed=0.025,
                            tol=0.005, hand=hand)
        self.phase = "release"
        yield from self._grip(OPEN, 2)
        self._holding = None
        up = self._pinch() + np.array([0.0, 0.0, 0.06])
        if self._column_clear(up, up[2] - 0.06, up[2], self._scenery, Hand(hand.yaw, lean=hand.lean)):
            yield from self._move(up, mat, speed=0.025, tol=0.01, noise=False)

    def _plan_drop(self, goal: PlacedIn) -> tuple[np.ndarray, np.ndarray, Hand, list[Well]]:
        """Where the pinch point goes to let the held object go over ``goal.target``, the
        gripper's orientation there, the hand as it will be (holding the object turned with it)
        and the wells round the drop: the object's centre over the receptacle's middle, its
        bottom a little above the floor (or above the rim, if it is too long to lower in). The
        hand may turn the object on the way (about the vertical, to keep it off the scenery)
        and let it go from higher up."""
        obj, target = goal.obj, goal.target
        current = self._commanded_mat()
        yaw0 = float(np.arctan2(-current[0, 1], current[1, 1]))
        receptacle = OBJECTS[target].receptacle
        floor = receptacle_floor(target, self._info)
        target_pos, _ = self._object(target)
        rim = float(target_pos[2] + OBJECTS[target].half_extents[2])
        wells = [Well(rim=rim, centre=tuple(target_pos[:2]), radius=float(receptacle.half_extents[0]))] \
            if receptacle.deep else []
        wells += self._wells_at((*target_pos[:2], rim - 0.05))
        obj_pos, obj_quat = self._object(obj)
        offset0 = obj_pos - self._pinch()  # where in the hand the object is held
        half = np.asarray(OBJECTS[obj].half_extents)
        centre = floor[:2] + np.array([self._jitter(0.01), self._jitter(0.01)])
        heading = float(np.arctan2(centre[1], centre[0]))
        for delta in (0.0, np.pi / 2, -np.pi / 2, np.pi / 4, -np.pi / 4, np.pi):
            yaw = yaw0 + delta
            if abs(_wrap(yaw - heading)) > 2.2:  # past what the last wrist joint turns to comfortably
                continue
            lean = self._lean(centre - offset0[:2], yaw)
            mat = gripper_orientation(yaw, lean)
            turn = mat @ current.T  # the held object turns with the hand about the pinch point
            offset = turn @ offset0
            extents = np.abs(turn @ rotation(obj_quat)) @ half
            release = floor[2] + self._drop_dz
            if receptacle.deep and float(np.hypot(*extents[:2])) > receptacle.half_extents[0] - 0.005:
                release = max(release, rim + 0.01)  # too long to lower in: let it drop in from the rim
            hand = Hand(yaw, (offset[0] - extents[0], offset[0] + extents[0], offset[1] - extents[1],
                              offset[1] + extents[1], offset[2] - extents[2], offset[2] + extents[2]), lean)
            for lift in (0.0, 0.01, 0.02, 0.035, 0.05):
                drop = np.array([*(centre - offset[:2]), release + lift - (offset[2] - extents[2])])
                # the pads open fully at the release; they must fit in the wells there
                while drop[2] < self._travel_z and not gripper_fits(wells, drop, yaw, robot.FINGER_OPEN):
                    drop[2] += 0.005
                try:
                    self._route(drop, mat, 0.03, (target,), wells, hand=hand)
                except _GaveUp:
                    continue
                return drop, mat, hand, wells
        raise _GaveUp(f"no way to bring {obj} over {target} past the scenery")

    def _push(self, goal: MovedPast | MovedBy) -> Script:
        try:
            yield from self._push_along(goal)
        except _GaveUp as error:
            self.failure = str(error)
        yield from self._hold(1)

    def _push_along(self, goal: MovedPast | MovedBy) -> Script:
        """Push the object along the goal's direction (MovedPast: forward, past its line) with
        the fingers across the push: spread open (two contacts) on things wider than the open
        hand, closed on smaller ones; the push steers to keep going through the object's
        centre."""
        name = goal.obj
        start, quat = self._object(name)
        unit = np.array([1.0, 0.0]) if isinstance(goal, MovedPast) else goal.unit
        side = np.array([-unit[1], unit[0]])
        extents = np.abs(rotation(quat)[:2, :]) @ np.asarray(OBJECTS[name].half_extents)
        depth = float(np.abs(unit) @ extents[:2])  # from its centre to its back, along the push
        width = float(np.abs(side) @ extents[:2])
        margin = 0.02 + abs(self._jitter(0.02))
        if isinstance(goal, MovedPast):
            done = lambda pos: pos[0] >= goal.line_x + margin  # noqa: E731
        else:
            done = lambda pos: (pos[:2] - start[:2]) @ unit >= goal.distance + margin  # noqa: E731
        heading = float(np.arctan2(start[1], start[0]))
        yaw = _nearest_half_turn(float(np.arctan2(unit[1], unit[0])), heading)  # fingers' axis across the push
        mat = gripper_orientation(yaw)
        self._gripper = OPEN if width > robot.FINGER_OPEN + 0.01 else CLOSED
        bottom = start[2] - half_height(name, quat)
        height = bottom + PAD_REACH + 0.006 + abs(self._jitter(0.004))  # fingertips just over the surface
        behind = np.r_[start[:2] - unit * (depth + 0.03), height]
        yield from self._go(behind, mat, approach_dz=0.06, exclude=(name,), tol=0.004)
        speed = 0.012 + abs(self._jitter(0.006))
        self.phase = "push"
        for _ in range(60):
            pos, _ = self._object(name)
            if done(pos):
                break
            pinch = self._pinch()
            # on along the push; across it, toward the line through the object's centre
            lateral = (pos[:2] - pinch[:2]) @ side
            target = pinch[:2] + unit * speed + side * lateral
            yield self._step_to((target[0], target[1], height), mat, speed + 0.01, noise=False)
        back = self._pinch() - np.r_[unit * 0.03, 0.0]
        yield from self._move(back, mat, speed=0.02, tol=0.006, noise=False)
        yield from self._move(self._pinch() + np.array([0.0, 0.0, 0.08]), mat, speed=0.025, tol=0.01, noise=False)

def task_from_instruction(instruction: str, env: Any) -> Any:
    """The task an instruction names: one of the WidowX suite's sentences (the paper's and the
    training paraphrases), or in a bridge-like training scene one of its tasks' phrasings."""
    from susie_bench.tasks import bridge
    from susie_bench.tasks.widowx import TASKS

    text = " ".join(str(instruction).lower().split())
    for task in TASKS:
        if text in (task.instruction_eval, *task.instructions_train):
            return task
    scene = _unwrapped(env).scene
    for task in bridge.all_tasks(scene):
        if text in bridge.phrasings(task):
            return task
    raise ExpertRefused(f"the WidowX expert does not know the instruction {instruction!r}")


def run_task(env: Any, agent: WidowXExpert, task: Any, max_steps: int = 120,
             instruction: str | None = None) -> tuple[bool, int]:
    """Let the expert do ``task`` from the env's current state, testing the task's success
    after every step as the evaluation does. Returns (success, steps taken)."""
    env = _unwrapped(env)
    agent.attach(env)
    if instruction is None:
        agent.reset_task(task)
    else:
        agent.reset(instruction)
    start_info = env.current_info()
    for step in range(1, max_steps + 1):
        _, _, _, _, info = env.step(agent.act())
        if task.success(start_info, info):
            return True, step
    return False, max_steps
