"""The CALVIN expert's motion primitives: :class:`CalvinMotions`, the base of
:class:`~susie_bench.experts.calvin.expert.ScriptedAgent`.

A primitive is a Python generator of the env's relative actions, like the task scripts built
from it (:mod:`susie_bench.experts.calvin.expert`): moving the TCP to a point, holding still,
closing or opening the fingers, travelling at a safe height, getting clear of wherever the last
task left the hand, grasping a block from above, lowering a held block, letting go, putting a
block down on a free spot of the table. It reads the latest observation (``_obs``) and the env's
``info`` while it runs.

Motion: a proportional controller on the measured TCP (gain <= 0.5; higher gains oscillate
against the env's commanded-pose servo) for position, and on the wrapped euler-angle differences
to the wanted gripper orientation (pointing straight down, or leaning for the far end of the
switch, at a chosen yaw) for orientation, keeping the env's commanded pose within a few
centimetres of the measured one (CALVIN never pulls it back itself).

The style of a task's motions (gain, speed limit, approach offsets, pauses, small recoveries) is
drawn from the agent's seed when ``variation`` is on; without it the motions are deterministic.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np

from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.calvin.transforms import euler_to_mat, mat_to_euler, rotation_error
from susie_bench.tasks.calvin.start import NEUTRAL_TCP_EULER
from susie_bench.experts.calvin.symbolic import PreconditionError, block_yaw, held_block

Action = np.ndarray
Script = Iterator[Action]

OPEN, CLOSED = 1.0, -1.0
POS_STEP, ROT_STEP = 0.02, 0.05  # the env's scale of one unit of relative action
EXPERT_LEAD, EXPERT_LEAD_ANGLE = 0.04, 0.2  # how far the expert lets the commanded pose lead
WRIST_YAW_LOW = -2.6  # gripper yaw from neutral where the yaw window starts (see _yaw_in_wrist_range)
# Close the fingers squarely: a grip a few hundredths of a radian askew bears on one pad corner,
# and the block can walk along the pads as the hand moves.
GRASP_YAW_TOL = 0.02
# The gripper pointing straight down at the neutral yaw. Level rather than CALVIN's neutral
# roll/pitch (3.09, -0.03): the hand housing is 0.2 m long, and a tilt of 0.03 rad lifts its
# ends 3 mm, which matters under the cabinet's top plate.
LEVEL_MAT = euler_to_mat(np.array([np.pi, 0.0, NEUTRAL_TCP_EULER[2]]))

# Travel heights.
LOW_TRAVEL_Z = 0.53  # clears blocks standing on the table, not stacks
SAFE_Z = 0.60  # travel height: clears stacked blocks, stays under the arm's comfortable reach

# What the hand keeps clear of. The hand housing is 0.2 m long across the fingers and 0.056 m
# wide; turning about the TCP it reaches HOUSING_SWEEP from it in any direction. The switch knob
# stands 0.05 m proud.
HOUSING_HALF_LENGTH, HOUSING_HALF_WIDTH = 0.1, 0.028
HOUSING_SWEEP = float(np.hypot(HOUSING_HALF_LENGTH, HOUSING_HALF_WIDTH))
DESK_FRONT_Y = L.DESK_Y[0]
DOOR_HANDLE_FRONT_Y, DOOR_HANDLE_HALF_X = -0.035, (L.DOOR_HANDLE_X[1] - L.DOOR_HANDLE_X[0]) / 2
SWITCH_FRONT_Y, SWITCH_HALF_X = 0.0015, L.SWITCH_BAR_X  # the switch bar's front, at rest
# In front of the cabinet, where the hand goes down and comes up: behind the button (y -0.088)
# with a held block (long side along y) below it.
SHELF_DESCENT_Y = -0.04


def housing_reach_y(yaw: float) -> float:
    """How far the hand housing reaches from the TCP along y, at gripper yaw ``yaw`` (relative
    to neutral, where it lies along x)."""
    return HOUSING_HALF_LENGTH * abs(np.sin(yaw)) + HOUSING_HALF_WIDTH * abs(np.cos(yaw))


def _yaw_in_wrist_range(yaw: float) -> float:
    """A gripper yaw (world euler) as an angle from neutral inside the window that the last
    wrist joint can turn through (its limit comes at about 2.8 rad clockwise of neutral)."""
    return float((yaw - NEUTRAL_TCP_EULER[2] - WRIST_YAW_LOW) % (2 * np.pi) + WRIST_YAW_LOW)


def _wrap_angles(angles: np.ndarray) -> np.ndarray:
    return (angles + np.pi) % (2 * np.pi) - np.pi


def wrap(angle: float) -> float:
    return float(_wrap_angles(angle))


def _yaw_mat(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class CalvinMotions:
    """The motion primitives of the CALVIN expert, and the state they move by: the env it is
    attached to (``_env``), the latest observation (``_obs``), the wanted gripper yaw and lean,
    the gripper command, and the style drawn for the current task."""

    def __init__(self, seed: int | None = None, variation: bool = False) -> None:
        self.variation = variation
        self._rng = np.random.default_rng(seed)
        self._env: Any = None
        self._obs: dict[str, np.ndarray] | None = None
        self._yaw_target = 0.0  # gripper yaw relative to neutral, radians
        self._lean = 0.0  # gripper tilt about world y (negative: fingertips toward +x), radians
        self._gripper = OPEN
        self._draw_style()

    # -- style (natural variation) ---------------------------------------------------------------
    def _draw_style(self) -> None:
        rng, vary = self._rng, self.variation
        self._gain = rng.uniform(0.3, 0.5) if vary else 0.4
        self._max_speed = rng.uniform(0.6, 1.0) if vary else 1.0
        self._offset_scale = 0.01 if vary else 0.0

    def _offset(self) -> np.ndarray:
        """A small random xy offset for approach waypoints (zero without variation)."""
        return self._rng.uniform(-1, 1, 2) * self._offset_scale

    def _maybe_pause(self) -> Script:
        if self.variation and self._rng.random() < 0.2:
            yield from self._hold(int(self._rng.integers(2, 9)))

    def _maybe_recover(self, x: float, y: float, z: float) -> Script:
        """Now and then (with variation) miss the approach point a little and correct, as a
        teleoperator does."""
        if self.variation and self._rng.random() < 0.15:
            miss = np.array([x, y, z + 0.02]) + np.append(self._rng.uniform(-0.02, 0.02, 2), 0.0)
            yield from self._move(miss, tol=0.006, max_steps=30)
            yield from self._move((x, y, z), tol=0.006, max_steps=40)

    # -- reading the state -------------------------------------------------------------------------
    @property
    def _info(self) -> dict[str, Any]:
        return self._env.current_info()

    @property
    def _layout(self) -> L.SceneLayout:
        return self._env.layout

    def _tcp(self) -> np.ndarray:
        if self._obs is not None:
            return np.asarray(self._obs["robot_obs"][:3], dtype=float)
        return self._env._robot_obs()[:3]

    def _block_pos(self, block: str) -> np.ndarray:
        return np.asarray(self._info["blocks"][block]["pos"], dtype=float)

    # -- primitive motions ------------------------------------------------------------------------
    def _action(self, pos_error: np.ndarray, gripper: float, speed: float = 1.0) -> Action:
        action = np.zeros(7)
        limit = self._max_speed * speed
        action[:3] = np.clip(self._gain * pos_error / POS_STEP, -limit, limit)
        if self._obs is not None:
            # The env adds a[3:6] * ROT_STEP to its commanded euler angles (CALVIN's rule), so
            # steer each angle by its wrapped difference to the wanted one.
            wanted = mat_to_euler(self._wanted_mat())
            current = np.asarray(self._obs["robot_obs"][3:6], dtype=float)
            error = _wrap_angles(wanted - current)
            # Yaw turns the way that stays inside the last wrist joint's range, not the shorter
            # way round, which can run it into its limit.
            error[2] = _yaw_in_wrist_range(wanted[2]) - _yaw_in_wrist_range(current[2])
            action[3:6] = np.clip(0.5 * error / ROT_STEP, -1.0, 1.0)
            self._limit_lead(action, current)
        action[6] = gripper
        return action.astype(np.float32)

    def _limit_lead(self, action: np.ndarray, euler: np.ndarray) -> None:
        """Keep the env's commanded pose within EXPERT_LEAD of the measured TCP, as a careful
        operator does: CALVIN's commanded pose is never pulled back, so pushing on for a hand
        that a handle or the cabinet holds up would wind it up (and then the hand lurches)."""
        lead_pos = self._env._target_pos - self._obs["robot_obs"][:3]
        lead_rot = _wrap_angles(self._env._target_euler - euler)
        np.clip(action[:3], (-EXPERT_LEAD - lead_pos) / POS_STEP, (EXPERT_LEAD - lead_pos) / POS_STEP,
                out=action[:3])
        np.clip(action[3:6], (-EXPERT_LEAD_ANGLE - lead_rot) / ROT_STEP,
                (EXPERT_LEAD_ANGLE - lead_rot) / ROT_STEP, out=action[3:6])
        np.clip(action[:6], -1.0, 1.0, out=action[:6])

    def _wanted_mat(self) -> np.ndarray:
        """The gripper pointing straight down (or leaning by ``_lean``), turned by the wanted
        yaw."""
        c, s = np.cos(self._lean), np.sin(self._lean)
        lean = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return lean @ _yaw_mat(self._yaw_target) @ LEVEL_MAT

    def _yaw_error(self) -> float:
        wanted = self._wanted_mat()
        current = euler_to_mat(np.asarray(self._obs["robot_obs"][3:6], dtype=float))
        return float(np.linalg.norm(rotation_error(wanted, current)))

    def _move(self, target, tol: float = 0.006, max_steps: int = 120, yaw_tol: float = 0.08,
              speed: float = 1.0) -> Script:
        """Drive the TCP to ``target`` (and the gripper to the wanted yaw); ``speed`` scales
        the largest step, for careful moves among obstacles."""
        target = np.asarray(target, dtype=float)
        for _ in range(max_steps):
            if self._obs is None:
                yield self._action(np.zeros(3), self._gripper)
                continue
            error = target - self._tcp()
            if np.abs(error).max() < tol and self._yaw_error() < yaw_tol:
                return
            yield self._action(error, self._gripper, speed)

    def _hold(self, steps: int) -> Script:
        for _ in range(steps):
            yield self._action(np.zeros(3), self._gripper)

    def _grip(self, gripper: float, steps: int) -> Script:
        self._gripper = gripper
        yield from self._hold(steps)

    def _travel(self, x: float, y: float, z: float = SAFE_Z, tol: float = 0.015) -> Script:
        """Rise to ``z`` where the hand is, then move across at that height."""
        tcp = self._tcp() if self._obs is not None else None
        if tcp is None:
            yield self._action(np.zeros(3), self._gripper)
            tcp = self._tcp()
        if tcp[2] < z - 0.02:
            yield from self._move((tcp[0], tcp[1], z), tol=0.02)
        yield from self._move((x, y, z), tol=tol)

    # -- getting clear at the start of a task -----------------------------------------------------
    def _get_clear(self, keep_block: bool) -> Script:
        """From wherever the last task left the hand: let go of what it holds (unless the task
        needs the held block), back out from under the desk or out of the cabinet, rise."""
        if self._obs is None:
            yield self._action(np.zeros(3), self._gripper)
        held = held_block(self._info)
        if held is None:
            touched = [b for b in L.BLOCK_NAMES if b in self._info["robot_contacts"]]
            gripping = self._obs["robot_obs"][14] < 0 and self._obs["robot_obs"][6] > 0.015
            if touched and not gripping:
                # pushed it: back away before opening, or the opening fingers shove it
                tcp = self._tcp()
                away = tcp[:2] - self._block_pos(touched[0])[:2]
                away = away / max(np.linalg.norm(away), 1e-6) * 0.03
                yield from self._move((*(tcp[:2] + away), tcp[2]), tol=0.008, max_steps=30)
            self._gripper = OPEN
            if self._info["robot_contacts"] or self._obs["robot_obs"][14] < 0:
                yield from self._hold(6)
        x, y, z = self._tcp()
        if z < L.TABLE_TOP_Z and y < DESK_FRONT_Y:  # in front of the desk or in the drawer
            yield from self._move((x, y, L.TABLE_TOP_Z + 0.06), tol=0.01)
        elif y > -0.045 and z < L.CABINET_TOP_Z:  # at the shelf, door, or switch
            # far enough out that the 0.2 m hand housing, whichever way it points, clears the
            # cabinet's front before rising
            yaw = float(self._obs["robot_obs"][5]) - NEUTRAL_TCP_EULER[2]
            out_y = min(-0.05, L.CABINET_Y[0] - housing_reach_y(yaw) - 0.015)
            yield from self._move((x, out_y, max(z, L.BLOCK_REST_Z + 0.01)), tol=0.01)
        if held is not None and not keep_block:
            yield from self._put_down_on_table(held)
            return
        x, y, z = self._tcp()
        if z < SAFE_Z - 0.03:
            yield from self._move((x, y, SAFE_Z), tol=0.02)
        yaw = float(self._obs["robot_obs"][5]) - NEUTRAL_TCP_EULER[2]
        if abs(wrap(yaw)) > 0.6 and y > SHELF_DESCENT_Y - 0.05 and held is None:
            # turn the hand back before moving on: turned, it reaches over the cabinet's top
            self._yaw_target = 0.0
            yield from self._move((x, min(y, SHELF_DESCENT_Y), SAFE_Z), tol=0.02, yaw_tol=0.3)

    # -- where the hand has room ------------------------------------------------------------------
    def _door_handle_x(self) -> float:
        return self._layout.door_handle_x(self._info["joints"]["slider"])

    def _cabinet_front(self, x: float) -> float:
        """y of the frontmost part of the cabinet (face, door handle, switch bar) within the
        hand housing's sweep of ``x``."""
        fronts = [L.CABINET_Y[0]]
        if abs(x - self._door_handle_x()) < DOOR_HANDLE_HALF_X + HOUSING_SWEEP:
            fronts.append(DOOR_HANDLE_FRONT_Y)
        if abs(x - self._layout.switch_x) < SWITCH_HALF_X + HOUSING_SWEEP:
            fronts.append(SWITCH_FRONT_Y)
        return min(fronts)

    def _free_table_spot(self, block: str) -> np.ndarray:
        """A spot on the table for ``block``, near the hand, clear of the other blocks."""
        lay, info, tcp = self._layout, self._info, self._tcp()
        others = [np.asarray(info["blocks"][b]["pos"][:2]) for b in L.BLOCK_NAMES if b != block]
        xs = np.linspace(*lay.table_spawn_x, 12)
        ys = np.linspace(L.TABLE_SPAWN_Y[0], L.TABLE_SPAWN_Y[1] - 0.02, 4)
        best, best_cost = None, np.inf
        for x in xs:
            for y in ys:
                spot = np.array([x, y])
                clear = min((np.linalg.norm(spot - o) for o in others), default=1.0)
                if clear < 0.11 or np.linalg.norm(spot - (lay.button_x, L.BUTTON_Y)) < 0.09:
                    continue
                cost = np.linalg.norm(spot - tcp[:2])
                if cost < best_cost:
                    best, best_cost = spot, cost
        if best is None:
            raise PreconditionError(f"no free spot on the table to put {block} down")
        return best

    # -- blocks in the hand -----------------------------------------------------------------------
    def _put_down_on_table(self, block: str) -> Script:
        spot = self._free_table_spot(block)
        yield from self._travel(*spot)
        yield from self._lower_held(block, L.BLOCK_REST_Z + 0.004)
        yield from self._release()

    def _lower_held(self, block: str, block_z: float) -> Script:
        """Lower the hand until the held block's centre is at ``block_z``."""
        grip_offset = self._tcp()[2] - self._block_pos(block)[2]
        x, y, _ = self._tcp()
        yield from self._move((x, y, block_z + grip_offset), tol=0.004)

    def _release(self, rise_to: float = SAFE_Z) -> Script:
        yield from self._grip(OPEN, 8)
        x, y, _ = self._tcp()
        yield from self._move((x, y, rise_to), tol=0.02)

    def _grasp_yaw(self, block: str, preferred: float = 0.0) -> float:
        """Gripper yaw (relative to neutral, where the fingers close along world x) that closes
        across one of the block's 0.04 m sides, whichever way up it lies, choosing among the
        symmetric options the one nearest ``preferred``, and where it can, one that keeps the
        hand housing clear of the cabinet's front (a cube can be gripped either way)."""
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, np.asarray(self._info["blocks"][block]["quat"], dtype=float))
        axes = mat.reshape(3, 3)  # columns: the block's local axes in the world
        extent = self._layout.block_extent(block)
        vertical = int(np.argmax(np.abs(axes[2])))
        candidates = []
        for i in range(3):
            if i != vertical and extent[i] <= min(extent) + 1e-9:
                closing = float(np.arctan2(axes[1, i], axes[0, i]))
                candidates.append(preferred + wrap(2 * (closing - preferred)) / 2)  # mod pi
        x, y, _ = self._block_pos(block)
        room = self._cabinet_front(x) - y - 0.005
        return min(candidates, key=lambda yaw: (housing_reach_y(yaw) > room, abs(yaw - preferred)))

    def _grasp_from_above(self, block: str, lift_to: float, preferred_yaw: float = 0.0) -> Script:
        """Open, come down on the block from above, close, lift the hand to ``lift_to``."""
        self._yaw_target = self._grasp_yaw(block, preferred_yaw)
        x, y, z = self._block_pos(block)
        approach = np.array([x, y]) + self._offset()
        self._gripper = OPEN
        yield from self._travel(*approach, z=max(SAFE_Z - 0.05, z + 0.09))
        yield from self._maybe_pause()
        x, y, z = self._block_pos(block)
        yield from self._move((x, y, z + 0.03), tol=0.006)
        yield from self._maybe_recover(x, y, z + 0.03)
        yield from self._move((x, y, z + 0.005), tol=0.004, max_steps=40, yaw_tol=GRASP_YAW_TOL)
        yield from self._grip(CLOSED, 15)
        x, y, _ = self._tcp()
        yield from self._move((x, y, lift_to), tol=0.01)

    def _carry_on_table(self, block: str, x: float, y: float, square: bool = False) -> Script:
        """Pick the block up just off the table, set its centre down at (x, y), let go; with
        ``square``, turn it on the way so its long side lies along y."""
        z = self._block_pos(block)[2]
        yield from self._grasp_from_above(block, lift_to=z + 0.02)
        if square:
            long_axis_yaw = block_yaw(self._info["blocks"][block]["quat"])  # its local x is the long side
            self._yaw_target += wrap(2 * (np.pi / 2 - long_axis_yaw)) / 2  # nearest turn, mod pi
        grip_offset = self._tcp()[:2] - self._block_pos(block)[:2]  # a grasp can hold it off-centre
        yield from self._move((*(np.array([x, y]) + grip_offset), z + 0.02), tol=0.005)
        yield from self._lower_held(block, L.BLOCK_REST_Z + 0.003)
        yield from self._release()
