"""The WidowX expert's motion primitives: :class:`WidowXMotions`, the base of
:class:`~susie_bench.experts.widowx.expert.WidowXExpert`.

A primitive is a Python generator of actions, like the task scripts built from it
(:mod:`susie_bench.experts.widowx.expert`): a step toward a pose, a move, holding still, setting
the gripper, a route past the scenery and a move along it (:meth:`WidowXMotions._go`), and
picking an object up (:meth:`WidowXMotions._pick`: planning a grasp that fits, rolling the
object away from a wall first if none does). It reads the state afresh at every step.

Walls and obstacles. Below the rim of a *well* (the sink's basin, or a pot X lies in) the
gripper must fit inside it: the finger pads once they reach below the rim, the gripper's 9 cm
bar too once it does; its pads must not land on a taller neighbour either.
:meth:`WidowXMotions._grasp_plans` searches grasps near the preferred one (other points along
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

The style of an episode's motions (speed, travel and approach heights, grasp offsets, opening,
drop height, pauses, noise) is drawn from the agent's seed when ``variation`` is on; without it
the motions are deterministic. The shapes they plan with are in
:mod:`susie_bench.experts.widowx.hand_geometry`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from susie_bench.envs.calvin.transforms import mat_to_euler, rotation_error, rotvec_to_mat
from susie_bench.envs.widowx import robot
from susie_bench.envs.widowx.objects import OBJECTS, half_height, rotation
from susie_bench.envs.widowx.placement import footprint
from susie_bench.experts.widowx.hand_geometry import (
    GRASPS,
    PAD_REACH,
    TIP_CLEARANCE,
    Hand,
    Obstacle,
    Section,
    Well,
    gripper_fits,
    gripper_orientation,
    lean_of,
    nearest_half_turn,
    yaw_of,
)

Action = np.ndarray
Script = Iterator[Action]

OPEN, CLOSED = 1.0, 0.0
PINCH_FROM_EE = robot.PINCH_OFFSET - robot.EE_OFFSET  # along the approach axis
MAX_TURN = 0.2  # rad of orientation change per step
REACH_START_LEAN = 0.45  # m from the base where the hand starts leaning outwards
LEAN_PER_METRE = 6.0  # rad of lean per metre beyond it
MAX_LEAN = 0.5
STALL_STEPS = 2  # a move ends after this many steps without progress against an obstacle


class GaveUp(Exception):
    """A script ran out of ways to go on (the reason is the message)."""


def opening_command(half_gap: float) -> float:
    """The gripper command that opens each pad's face ``half_gap`` from the centre line."""
    span = robot.FINGER_TARGET_OPEN - robot.FINGER_TARGET_CLOSE
    return float(np.clip((half_gap - robot.FINGER_TARGET_CLOSE) / span, 0.0, 1.0))


@dataclass(frozen=True)
class _GraspPlan:
    point: np.ndarray  # the pinch point
    yaw: float
    half_gap: float


class WidowXMotions:
    """The motion primitives of the WidowX expert, and the state they move by: the env it is
    attached to (``_env``) and its scenery, the gripper command, what the hand holds, and the
    style drawn for the current task."""

    def __init__(self, seed: int | None = None, variation: bool = False) -> None:
        self.variation = bool(variation)
        self._rng = np.random.default_rng(seed)
        self._env: Any = None
        self._gripper = OPEN
        self._scenery: list[Obstacle] = []
        self._holding: str | None = None  # the object the script has picked up
        self.phase = ""  # what the script is doing (for debugging)
        self._draw_style()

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
            corners = footprint(other, opos[0], opos[1], yaw_of(oquat))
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
            hand = self._hand(yaw, lean_of(mat, yaw))
        current = self._commanded_mat()
        current_yaw = float(np.arctan2(-current[0, 1], current[1, 1]))
        hand_now = self._hand(current_yaw, lean_of(current, current_yaw))  # as it is, before turning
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
                raise GaveUp(f"no way round the scenery to {np.round(point, 3).tolist()}")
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
        base_yaw = heading if grasp.round else nearest_half_turn(yaw_of(quat), heading)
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
            except GaveUp:
                continue
            return mat, False
        return gripper_orientation(yaw, base), True

    def _roll_away(self, name: str) -> Script:
        """Roll a round-sectioned object lying against a wall away from it: the closed fingers,
        their axis along the object, press on its top and move out from the wall."""
        pos, quat = self._object(name)
        wells = self._wells_around(name)
        if not wells:
            raise GaveUp(f"{name} has no wall to roll away from, yet no grasp fits")
        axis = rotation(quat)[:2, 0]
        axis = axis / np.linalg.norm(axis)
        out, _ = min((well.inward(pos) for well in wells), key=lambda option: option[1])
        side = np.array([-axis[1], axis[0]])  # across the object
        side = side if side @ out > 0 else -side
        radius = GRASPS[name].sections[0].half_width
        yaw = float(np.arctan2(axis[1], axis[0])) + np.pi / 2  # fingers along the object
        yaw = nearest_half_turn(yaw, float(np.arctan2(pos[1], pos[0])))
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
        """Grasp ``name`` and lift it to the travel height; GaveUp after ``attempts``."""
        rolls = 0
        for _ in range(attempts + 2):
            wells = self._wells_around(name)
            plan, mat, slide = self._reachable_grasp(name, wells)
            if plan is None:
                if not GRASPS[name].rolls or rolls >= 2:
                    raise GaveUp(f"no grasp of {name} fits between the walls round it")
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
        raise GaveUp(f"could not grasp {name}")
