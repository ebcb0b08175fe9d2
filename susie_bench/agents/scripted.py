"""A scripted expert for the 34 CALVIN tasks, planning from the simulator's privileged state.

The expert is an ordinary agent (``reset(instruction)``, ``act(obs)``) that acts only through
the env's relative actions, but it also reads the env it was ``attach``-ed to: the scene
geometry (``env.layout``) and the current physical state (``env.current_info()``). It works out
the task from the instruction with :func:`task_from_instruction`, checks the task's symbolic
precondition against :func:`symbolic_state` and then runs a short script of Cartesian moves.

A script is a Python generator of actions. It reads the latest observation and ``info`` while
it runs, so pushes track the block and placements use where the block really sits in the hand.
Scripts are parametrised by block, direction and surface; there is one per kind of task.

Motion: a proportional controller on the measured TCP (gain <= 0.5; higher gains oscillate
against the env's commanded-pose servo) for position, and on the wrapped euler-angle differences
to the wanted gripper orientation (pointing straight down, or leaning for the far end of the
switch, at a chosen yaw) for orientation, keeping the env's commanded pose within a few
centimetres of the measured one (CALVIN never pulls it back itself).

``variation=True`` draws gains, speed limits, approach offsets, pauses and small recoveries (a
missed approach point, corrected) from the agent's seed, so repeated runs of one task are not
one fixed trajectory. Without it the expert is deterministic.

The WidowX scenes: :class:`ScriptedAgent` is the one expert registered as ``scripted``; attached
to a WidowX env (``susie-bench run --agent scripted --env widowx-A``) it hands ``seed``,
``reset`` and ``act`` over to :class:`~susie_bench.agents.widowx_expert.WidowXExpert` (same
``variation``), which has the scripts for those scenes' robot and tasks.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import mujoco
import numpy as np

from susie_bench.agents.base import InstructionRefused
from susie_bench.envs.calvin import layout as L
from susie_bench.envs.calvin.transforms import euler_to_mat, mat_to_euler, rotation_error
from susie_bench.tasks.calvin import TASKS, get_task, task_from_instruction
from susie_bench.tasks.calvin.start import NEUTRAL_TCP_EULER

Action = np.ndarray
Script = Iterator[Action]

OPEN, CLOSED = 1.0, -1.0
POS_STEP, ROT_STEP = 0.02, 0.05  # the env's scale of one unit of relative action
EXPERT_LEAD, EXPERT_LEAD_ANGLE = 0.04, 0.2  # how far the expert lets the commanded pose lead
WRIST_YAW_LOW = -2.6  # gripper yaw from neutral where the yaw window starts (see _yaw_in_wrist_range)
LOW_TRAVEL_Z = 0.53  # clears blocks standing on the table, not stacks
SAFE_Z = 0.60  # travel height: clears stacked blocks, stays under the arm's comfortable reach
# The gripper pointing straight down at the neutral yaw. Level rather than CALVIN's neutral
# roll/pitch (3.09, -0.03): the hand housing is 0.2 m long, and a tilt of 0.03 rad lifts its
# ends 3 mm, which matters under the cabinet's top plate.
LEVEL_MAT = euler_to_mat(np.array([np.pi, 0.0, NEUTRAL_TCP_EULER[2]]))
DRAWER_OPEN_JOINT = L.DRAWER_TRAVEL / 2  # symbolic "open" past half travel
DESK_FRONT_Y = L.DESK_Y[0]
IN_DRAWER_Z = L.TABLE_TOP_Z - 0.04  # a block whose centre is below this is in the drawer
# The drawer handle is a U 8 cm proud of the drawer front: closed fingers hook it from above,
# TCP high enough that the hand housing (from 0.077 m above the TCP) stays over the desk top.
DRAWER_HOOK_Y = DESK_FRONT_Y - 0.033  # between the handle's bar and the drawer front
DRAWER_HOOK_Z = 0.366
# Pushing the door's handle sideways: the finger pads meet the loop's outer bar high up, where
# the hand housing (0.077 m above the TCP) passes over the top of the loop.
DOOR_PUSH_Y, DOOR_PUSH_Z = 0.016, 0.578
DOOR_HANDLE_FRONT_Y, DOOR_HANDLE_HALF_X = -0.035, (L.DOOR_HANDLE_X[1] - L.DOOR_HANDLE_X[0]) / 2
CLEAR_OF_HANDLE_Y = -0.10  # a hand this far out passes the door's handle, open and turning
# The door's handle leans out over the desk: its front is at y 0.011 at a block's top (z 0.48)
# and at y -0.016 where a pusher's hand housing starts (z 0.537).
HANDLE_FRONT_AT_BLOCK_TOP_Y, HANDLE_FRONT_AT_HOUSING_Y = 0.011, -0.016
DOOR_SETTLED = 0.02  # a door (or drawer) this close to the end of its travel is left as it is
# Push tasks need 0.10 m; not much more, or a block pushed toward the button lands on it.
PUSH_DISTANCE = 0.11
MIN_PUSH_DISTANCE = 0.104  # short of something in the way, a push this long still succeeds
BUTTON_RADIUS = L.BUTTON_COLLAR[1]  # the collar round the button
# Close the fingers squarely: a grip a few hundredths of a radian askew bears on one pad corner,
# and the block can walk along the pads as the hand moves.
GRASP_YAW_TOL = 0.02
PUSH_STEER = 0.1  # m of contact offset per radian the block has turned
# The hand housing is 0.2 m long across the fingers and 0.056 m wide; turning about the TCP it
# reaches HOUSING_SWEEP from it in any direction. The switch knob stands 0.05 m proud.
HOUSING_HALF_LENGTH, HOUSING_HALF_WIDTH = 0.1, 0.028
HOUSING_SWEEP = float(np.hypot(HOUSING_HALF_LENGTH, HOUSING_HALF_WIDTH))
SWITCH_FRONT_Y, SWITCH_HALF_X = 0.0015, L.SWITCH_BAR_X  # the switch bar's front, at rest
FINGERTIP_BELOW_TCP = 0.015  # the closed fingers' pads reach this far below the TCP
FINGER_REACH_X = 0.024  # closed, the fingers reach this far either side along their travel
SWITCH_PUSHER_Y = 0.011 + 0.002  # TCP in front of what the fingers' back (pads 0.011) pushes
SWITCH_PUSHER_HALF_X = 0.02  # the closed fingers are 0.028 m across x; a little margin
SWITCH_FAR_LEAN = -0.5
# Shelf: the hand comes in from the front over the open half, its housing (top 0.133 m above
# the TCP) under the top plate at the back.
SHELF_GRIP_DZ = -0.002  # TCP height relative to the block centre when gripping on the shelf
SHELF_MAX_TCP_Z = L.TOP_PLATE_Z - 0.133 - 0.004
# In front of the cabinet, where the hand goes down and comes up: behind the button (y -0.088)
# with a held block (long side along y) below it, and clear of the door handle's lowest corner
# (y -0.034) with the fingers open.
SHELF_DESCENT_Y, SHELF_APPROACH_Y = -0.04, -0.07
SHELF_PLACE_Y = 0.085


class PreconditionError(InstructionRefused, ValueError):
    """The task's symbolic precondition does not hold in the current physical state (or the
    expert cannot reach what the task needs), so the expert refuses instead of flailing (in an
    evaluation, the instruction counts as failed)."""


# -- physical -> symbolic -------------------------------------------------------------------------
def _unwrapped(env: Any) -> Any:
    return getattr(env, "unwrapped", env)


def _yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _held_block(info: Mapping[str, Any]) -> str | None:
    """The block the robot holds in the air (it touches the robot and nothing else)."""
    for block in L.BLOCK_NAMES:
        if info["contacts"][block] == ("robot",):
            return block
    return None


def _block_places(layout: L.SceneLayout, info: Mapping[str, Any]) -> dict[str, str]:
    places: dict[str, str] = {}
    pos = {b: np.asarray(info["blocks"][b]["pos"]) for b in L.BLOCK_NAMES}
    for block in L.BLOCK_NAMES:
        contacts = set(info["contacts"][block])
        x, y, z = pos[block]
        if contacts == {"robot"}:
            places[block] = "grasped"
        elif z < IN_DRAWER_Z or "drawer" in contacts:
            places[block] = "drawer"
        elif "slider" in contacts or (y > L.SLIDER_Y[0] - 0.01 and z < L.BLOCK_REST_Z + 0.03):
            places[block] = "slider_left" if x < layout.door_origin_x else "slider_right"
        else:
            places[block] = "table"
    # A block resting on another block (higher, touching it, off the surfaces) is stacked.
    for top in L.BLOCK_NAMES:
        contacts = set(info["contacts"][top])
        for bottom in L.BLOCK_NAMES:
            if (bottom in contacts and pos[top][2] > pos[bottom][2] + 0.02
                    and not contacts & {"table", "slider", "drawer", "robot"}):
                places[top], places[bottom] = "stacked_top", "stacked_bottom"
    return places


def symbolic_state(env: Any) -> dict[str, Any]:
    """CALVIN's symbolic state of the env's current physical state (keys as in
    :mod:`susie_bench.tasks.calvin`): lights, door and drawer halves, where each block is."""
    env = _unwrapped(env)
    info, layout = env.current_info(), env.layout
    places = _block_places(layout, info)
    return {
        "led": int(info["lights"]["led"]),
        "lightbulb": int(info["lights"]["lightbulb"]),
        "slider": "left" if info["joints"]["slider"] > layout.slider_travel / 2 else "right",
        "drawer": "open" if info["joints"]["drawer"] > DRAWER_OPEN_JOINT else "closed",
        **places,
        "grasped": int("grasped" in places.values()),
    }


def _unreachable(task_name: str, env: Any, state: Mapping[str, Any]) -> str | None:
    """Why the expert cannot do a symbolically possible task here, or None."""
    info = env.current_info()
    if task_name.startswith("lift_") and task_name.endswith("_slider"):
        block = task_name.removeprefix("lift_").removesuffix("_slider")
        x, y, _ = info["blocks"][block]["pos"]
        # the half it lies on, once the lift has pushed the door to its end, with a little less
        # clearance than the evaluation's spots keep (a door within DOOR_SETTLED stays put)
        wall_slack, door_slack = 0.005, DOOR_SETTLED
        if x < env.layout.door_origin_x:
            lo, hi = env.layout.liftable_shelf_x("left")
            lo, hi = lo - wall_slack, hi + door_slack
        else:
            lo, hi = env.layout.liftable_shelf_x("right")
            lo, hi = lo - door_slack, min(hi + wall_slack, L.reach_x(y) + wall_slack)
        if not lo <= x <= hi:
            return f"{block} on the shelf at x {x:.3f} is out of the hand's reach (x {lo:.3f} to {hi:.3f})"
    if task_name == "push_into_drawer":
        block = next(b for b in L.BLOCK_NAMES if state[b] == "table")
        if block in info["robot_contacts"]:  # e.g. just after pushing it
            return f"push_into_drawer: the robot touches {block}, and the task's test wants it untouched at the start"
    return None


def _precondition_problem(task_name: str, env: Any) -> str | None:
    state = symbolic_state(env)
    task = get_task(task_name)
    if not task.next_states(state) and state["grasped"]:
        # A task that ends on a lift (unstack_block, lift_*) leaves the block in the hand; a
        # next task that does not use it starts by putting it down on the table.
        released = {**state, "grasped": 0}
        released.update({b: "table" for b in L.BLOCK_NAMES if state[b] == "grasped"})
        if task.next_states(released):
            state = released
    if not task.next_states(state):
        return f"{task_name}: its symbolic precondition does not hold in {state}"
    return _unreachable(task_name, env, state)


def feasible_tasks(env: Any) -> list[str]:
    """The tasks (CALVIN's order) whose symbolic precondition holds now and that the expert can
    do from here."""
    env = _unwrapped(env)
    return [task.name for task in TASKS if _precondition_problem(task.name, env) is None]


def _half_extent(layout: L.SceneLayout, info: Mapping[str, Any], block: str) -> np.ndarray:
    """Half the block's axis-aligned world extent in x and y (it lies flat)."""
    lx, ly, _ = layout.block_extent(block) / 2
    yaw = _yaw(info["blocks"][block]["quat"])
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return np.array([c * lx + s * ly, s * lx + c * ly])


def _housing_reach_y(yaw: float) -> float:
    """How far the hand housing reaches from the TCP along y, at gripper yaw ``yaw`` (relative
    to neutral, where it lies along x)."""
    return HOUSING_HALF_LENGTH * abs(np.sin(yaw)) + HOUSING_HALF_WIDTH * abs(np.cos(yaw))


def _yaw_in_wrist_range(yaw: float) -> float:
    """A gripper yaw (world euler) as an angle from neutral inside the window that the last
    wrist joint can turn through (its limit comes at about 2.8 rad clockwise of neutral)."""
    return float((yaw - NEUTRAL_TCP_EULER[2] - WRIST_YAW_LOW) % (2 * np.pi) + WRIST_YAW_LOW)


def _wrap_angles(angles: np.ndarray) -> np.ndarray:
    return (angles + np.pi) % (2 * np.pi) - np.pi


def _wrap(angle: float) -> float:
    return float(_wrap_angles(angle))


# -- the agent ------------------------------------------------------------------------------------
class ScriptedAgent:
    """Privileged scripted expert: does any of the 34 tasks from a state where it is feasible.

    Call :meth:`attach` with the env (the harness does this when a chain starts), then
    :meth:`reset` with an instruction and :meth:`act` every step; :attr:`done` says the script
    has finished (it then holds still).
    """

    obs_mode = "state"

    def __init__(self, seed: int | None = None, variation: bool = False) -> None:
        self.variation = variation
        self._rng = np.random.default_rng(seed)
        self._env: Any = None
        self._script: Script | None = None
        self._task: str | None = None
        self._obs: dict[str, np.ndarray] | None = None
        self._yaw_target = 0.0  # gripper yaw relative to neutral, radians
        self._lean = 0.0  # gripper tilt about world y (negative: fingertips toward +x), radians
        self._gripper = OPEN
        self._done = True
        self._failure: str | None = None  # why the last script gave up, if it did
        self._widowx: Any = None  # the WidowX expert, while attached to a WidowX env
        self._draw_style()

    # -- protocol ----------------------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        if self._widowx is not None:
            self._widowx.seed(seed)

    def attach(self, env: Any) -> None:
        """Privileged access: the env whose state the expert plans from (a WidowX env hands the
        expert's work to :class:`~susie_bench.agents.widowx_expert.WidowXExpert`)."""
        self._env = _unwrapped(env)
        from susie_bench.envs.widowx.env import WidowXEnv

        if isinstance(self._env, WidowXEnv):
            if self._widowx is None:
                from susie_bench.agents.widowx_expert import WidowXExpert

                self._widowx = WidowXExpert(variation=self.variation)
                self._widowx._rng = self._rng
            self._widowx.attach(self._env)
        else:
            self._widowx = None

    @property
    def task(self) -> str | None:
        return self._task

    @property
    def done(self) -> bool:
        """Whether the current script has finished."""
        return self._widowx.done if self._widowx is not None else self._done

    @property
    def failure(self) -> str | None:
        """Why the last script gave up, if it did."""
        return self._widowx.failure if self._widowx is not None else self._failure

    @failure.setter
    def failure(self, value: str | None) -> None:
        self._failure = value

    def reset(self, instruction: str) -> None:
        if self._widowx is not None:
            self._widowx.reset(instruction)
            self._task = self._widowx.task
            return
        task_name = task_from_instruction(instruction)  # ValueError for an unknown sentence
        if self._env is None:
            raise RuntimeError("ScriptedAgent needs the env: call attach(env) before reset()")
        problem = _precondition_problem(task_name, self._env)
        if problem is not None:
            raise PreconditionError(problem)
        self._task = task_name
        self._draw_style()
        self._script = self._task_script(task_name)
        self._done, self.failure = False, None
        self._obs = None
        self._lean = 0.0

    def act(self, obs: Mapping[str, np.ndarray]) -> Action:
        if self._widowx is not None:
            return self._widowx.act(obs)
        self._obs = obs
        if self._script is not None and not self._done:
            try:
                return next(self._script)
            except StopIteration:
                self._done = True
            except PreconditionError as error:  # the world changed under the plan: stop, say why
                self._done, self.failure = True, str(error)
        return self._action(np.zeros(3), self._gripper)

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
        held = _held_block(self._info)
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
            out_y = min(-0.05, L.CABINET_Y[0] - _housing_reach_y(yaw) - 0.015)
            yield from self._move((x, out_y, max(z, L.BLOCK_REST_Z + 0.01)), tol=0.01)
        if held is not None and not keep_block:
            yield from self._put_down_on_table(held)
            return
        x, y, z = self._tcp()
        if z < SAFE_Z - 0.03:
            yield from self._move((x, y, SAFE_Z), tol=0.02)
        yaw = float(self._obs["robot_obs"][5]) - NEUTRAL_TCP_EULER[2]
        if abs(_wrap(yaw)) > 0.6 and y > SHELF_DESCENT_Y - 0.05 and held is None:
            # turn the hand back before moving on: turned, it reaches over the cabinet's top
            self._yaw_target = 0.0
            yield from self._move((x, min(y, SHELF_DESCENT_Y), SAFE_Z), tol=0.02, yaw_tol=0.3)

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

    # -- blocks -----------------------------------------------------------------------------------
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
                candidates.append(preferred + _wrap(2 * (closing - preferred)) / 2)  # mod pi
        x, y, _ = self._block_pos(block)
        room = self._cabinet_front(x) - y - 0.005
        return min(candidates, key=lambda yaw: (_housing_reach_y(yaw) > room, abs(yaw - preferred)))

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

    def _lift(self, block: str, surface: str) -> Script:
        yield from self._get_clear(keep_block=False)
        if surface == "slider":
            yield from self._finish_door()
            yield from self._lift_from_shelf(block)
        elif surface == "drawer":
            yield from self._lift_from_drawer(block)
        else:
            z = self._block_pos(block)[2]
            yield from self._grasp_from_above(block, lift_to=z + 0.10)
        yield from self._hold(10)

    def _lift_from_shelf(self, block: str) -> Script:
        """The shelf is open to the front and above, under a top plate at the back: come in
        from the front a little above the block, fingers open either side of it, go down, grip
        it, lift it while drawing it out from under the plate."""
        self._yaw_target = self._grasp_yaw(block)
        x, y, z = self._block_pos(block)
        above = z + SHELF_GRIP_DZ + 0.03
        self._gripper = OPEN
        # low over the table but clear of the door's handle while the open hand turns, then in
        yield from self._travel(x, CLEAR_OF_HANDLE_Y, z=LOW_TRAVEL_Z, tol=0.01)
        yield from self._move((x, SHELF_APPROACH_Y, above), tol=0.006, yaw_tol=0.03)
        yield from self._maybe_pause()
        x, y, z = self._block_pos(block)
        yield from self._move((x, y, above), tol=0.005, speed=0.6)
        x, y, z = self._block_pos(block)
        self._yaw_target = self._grasp_yaw(block, self._yaw_target)
        yield from self._move((x, y, z + SHELF_GRIP_DZ), tol=0.0015, max_steps=40, yaw_tol=GRASP_YAW_TOL)
        yield from self._grip(CLOSED, 15)
        # draw it toward the robot just clear of the shelf, so a turned housing comes out from
        # under the plate, then lift (the task's test fires 0.03 m up: nothing may touch then)
        out_y = y - 0.04
        lift_z = z + SHELF_GRIP_DZ + 0.05
        if out_y + _housing_reach_y(self._yaw_target) > L.TOP_PLATE_Y - 0.005:
            lift_z = min(lift_z, SHELF_MAX_TCP_Z)
        yield from self._move((x, out_y, z + SHELF_GRIP_DZ + 0.008), tol=0.004, max_steps=40)
        yield from self._move((x, out_y, lift_z), tol=0.003, max_steps=60)
        yield from self._move((x, SHELF_DESCENT_Y, lift_z), tol=0.01)

    def _lift_from_drawer(self, block: str) -> Script:
        x, y, z = self._block_pos(block)
        self._yaw_target = self._grasp_yaw(block)
        self._gripper = OPEN
        yield from self._travel(x, y, tol=0.01)
        yield from self._move((x, y, z + 0.04), tol=0.006)
        yield from self._move((x, y, z + 0.005), tol=0.004, max_steps=40, yaw_tol=GRASP_YAW_TOL)
        yield from self._grip(CLOSED, 15)
        yield from self._move((x, y, z + 0.15), tol=0.01)

    def _rotate(self, block: str, direction: str) -> Script:
        """Pick the block up a little, turn it a quarter turn and a bit, set it down."""
        turn = np.pi / 2 + 0.2 if direction == "left" else -(np.pi / 2 + 0.2)
        # start the grasp on the side that keeps the wrist within its joint range after the turn
        preferred = -np.pi / 4 if direction == "left" else np.pi / 4
        yield from self._get_clear(keep_block=False)
        x, y, z = self._block_pos(block)
        yield from self._grasp_from_above(block, lift_to=z + 0.025, preferred_yaw=preferred)
        # Turn where the sweeping hand housing clears the cabinet's front, door handle and
        # switch knob (the test allows the block 0.1 m of travel).
        y = max(min(self._tcp()[1], self._cabinet_front(x) - HOUSING_SWEEP - 0.01), y - 0.09)
        self._yaw_target += turn
        yield from self._move((self._tcp()[0], y, z + 0.025), tol=0.01, max_steps=80, yaw_tol=0.05)
        yield from self._lower_held(block, z + 0.002)
        yield from self._release()

    def _slide(self, block: str, axis: int, sign: float, done, steer: bool = False,
               max_across: float = np.inf) -> Script:
        """Push ``block`` along world ``axis`` (0: x, 1: y) in direction ``sign`` with the
        closed fingers against its side at mid height until ``done(block position)``.

        The pusher tracks the block's centre across the push. With ``steer`` it also pushes
        off-centre against any turn: an offset e from the centre turns the block at a rate
        proportional to -sign * e (for x; the opposite for y), so e = k * turn undoes the turn,
        at the price of some sideways drift. The pusher stays at or below ``max_across`` in the
        other coordinate (off-centre if need be).
        """
        self._yaw_target = 0.0
        self._gripper = CLOSED
        across = 1 - axis
        start = self._block_pos(block)
        half = _half_extent(self._layout, self._info, block)
        contact = start[:2].copy()
        contact[axis] -= sign * (half[axis] + 0.03)
        contact[across] = min(contact[across], max_across)
        z = start[2] + 0.01  # pads from 0.015 below the TCP up: they meet the block's side
        yield from self._travel(*contact)
        yield from self._move((*contact, z + 0.02), tol=0.008)
        yield from self._move((*contact, z), tol=0.005)
        yield from self._maybe_pause()
        start_yaw = _yaw(self._info["blocks"][block]["quat"])
        gain = (sign if axis == 0 else -sign) * PUSH_STEER * steer
        for _ in range(150):
            now = self._block_pos(block)
            if done(now):
                break
            turn = _wrap(_yaw(self._info["blocks"][block]["quat"]) - start_yaw)
            goal = self._tcp().copy()
            goal[axis] += sign * 0.03
            goal[across] = min(now[across] + float(np.clip(gain * turn, -0.015, 0.015)), max_across)
            goal[2] = z
            yield self._action(goal - self._tcp(), self._gripper)
        # back off before rising: fingers dragged up the block's side would tip it over
        back = self._tcp().copy()
        back[axis] -= sign * 0.025
        yield from self._move(back, tol=0.008, max_steps=30)
        yield from self._move((back[0], back[1], SAFE_Z), tol=0.02)

    def _carry_on_table(self, block: str, x: float, y: float, square: bool = False) -> Script:
        """Pick the block up just off the table, set its centre down at (x, y), let go; with
        ``square``, turn it on the way so its long side lies along y."""
        z = self._block_pos(block)[2]
        yield from self._grasp_from_above(block, lift_to=z + 0.02)
        if square:
            long_axis_yaw = _yaw(self._info["blocks"][block]["quat"])  # its local x is the long side
            self._yaw_target += _wrap(2 * (np.pi / 2 - long_axis_yaw)) / 2  # nearest turn, mod pi
        grip_offset = self._tcp()[:2] - self._block_pos(block)[:2]  # a grasp can hold it off-centre
        yield from self._move((*(np.array([x, y]) + grip_offset), z + 0.02), tol=0.005)
        yield from self._lower_held(block, L.BLOCK_REST_Z + 0.003)
        yield from self._release()

    def _push(self, block: str, direction: str) -> Script:
        """Slide the block a little over 0.1 m along x; first sideways (y) if it would
        otherwise end up on the button (pressing it) or against another block."""
        sign = 1.0 if direction == "right" else -1.0
        yield from self._get_clear(keep_block=False)
        lay, info, start = self._layout, self._info, self._block_pos(block)
        half = _half_extent(lay, info, block)
        # What the block must not end up against: the button (it would press it) and the other
        # blocks on the table, as (x, y, half extent x, half extent y).
        obstacles = [(lay.button_x, L.BUTTON_Y, BUTTON_RADIUS, BUTTON_RADIUS)] + [
            (*info["blocks"][b]["pos"][:2], *_half_extent(lay, info, b))
            for b in L.BLOCK_NAMES
            if b != block and info["blocks"][b]["pos"][1] < L.CABINET_Y[0]
        ]
        lo_x, hi_x = sorted((start[0], start[0] + sign * (PUSH_DISTANCE + 0.01)))
        in_the_way = [
            (ox, oy, oh_x, oh_y) for ox, oy, oh_x, oh_y in obstacles
            if ox + oh_x + half[0] + 0.01 > lo_x and ox - oh_x - half[0] - 0.01 < hi_x
            and abs(start[1] - oy) < oh_y + half[1] + 0.012
        ]
        # Stop short of what lies ahead if the test's 0.1 m still fits before it.
        free = min((sign * (ox - start[0]) - oh_x - half[0] for ox, _, oh_x, _ in in_the_way
                    if sign * (ox - start[0]) > 0), default=np.inf)
        distance = min(PUSH_DISTANCE, free - 0.003)
        if distance < MIN_PUSH_DISTANCE:
            # Square it up (long side along y, so it is narrowest along the push), in place if
            # that gives the room, else set aside toward the robot or the cabinet, whichever is
            # nearer and still on the desk, clear of the door's handle. Carried: a push along y
            # drifts.
            squared = np.array([0.02, lay.block_extent(block)[0] / 2])
            target_y, distance = start[1], min(PUSH_DISTANCE, free + half[0] - squared[0] - 0.003)
            if distance < MIN_PUSH_DISTANCE:
                below = min(oy - oh_y for _, oy, _, oh_y in in_the_way) - squared[1] - 0.035
                above = max(oy + oh_y for _, oy, _, oh_y in in_the_way) + squared[1] + 0.02
                room = (DESK_FRONT_Y + squared[1] + 0.015, self._max_pushed_y(squared, lo_x, hi_x))
                options = [y for y in (below, above) if room[0] <= y <= room[1]]
                if not options:
                    raise PreconditionError(f"no room on the desk to push {block} {direction}")
                target_y, distance = min(options, key=lambda y: abs(y - start[1])), PUSH_DISTANCE
            yield from self._carry_on_table(block, start[0], target_y, square=True)
        yield from self._slide(block, 0, sign, lambda now: sign * (now[0] - start[0]) > distance,
                               steer=True, max_across=self._max_pusher_y(lo_x, hi_x))

    def _handle_near(self, lo_x: float, hi_x: float, reach: float) -> bool:
        handle_x = self._door_handle_x()
        return lo_x - reach - DOOR_HANDLE_HALF_X < handle_x < hi_x + reach + DOOR_HANDLE_HALF_X

    def _max_pushed_y(self, half: np.ndarray, lo_x: float, hi_x: float) -> float:
        """The largest y of a block pushed along x over [lo_x, hi_x]: its back stays clear of
        the door's handle where it passes under it, and of the cabinet's front."""
        back = HANDLE_FRONT_AT_BLOCK_TOP_Y if self._handle_near(lo_x, hi_x, half[0]) else L.CABINET_Y[0]
        return back - 0.005 - half[1]

    def _max_pusher_y(self, lo_x: float, hi_x: float) -> float:
        """The largest TCP y of a pusher along x over [lo_x, hi_x]: the hand housing, 0.1 m
        either side of the fingers, passes in front of the door's handle."""
        if self._handle_near(lo_x, hi_x, 0.05 + HOUSING_HALF_LENGTH):
            return HANDLE_FRONT_AT_HOUSING_Y - HOUSING_HALF_WIDTH - 0.004
        return np.inf

    def _push_into_drawer(self, block: str) -> Script:
        """Carry the block in front of the drawer, then push it off the desk's front edge into
        the open drawer below."""
        yield from self._get_clear(keep_block=False)
        if self._info["joints"]["drawer"] < L.DRAWER_TRAVEL - DOOR_SETTLED:
            # open_drawer succeeds after 0.12 m: a block pushed off the edge then misses it
            yield from self._open_drawer()
        drawer_x = self._layout.drawer_x
        # Centred on the drawer it lands clear of the drawer's side walls, where a later lift
        # can reach it. Set down just short of the desk's edge: a long push lets the block turn
        # and drift sideways, and then it tips in end first against a wall. Carried, not
        # pushed there: a push along x drifts in y (the other blocks are on the shelf).
        half_y = _half_extent(self._layout, self._info, block)[1]
        start_y = DESK_FRONT_Y + half_y + 0.03
        for _ in range(3):  # a carried block can shift in the hand: carry it again from near by
            x, y, _ = self._block_pos(block)
            if abs(x - drawer_x) <= 0.03 and y <= start_y + 0.01:
                break
            yield from self._carry_on_table(block, drawer_x, start_y)
        yield from self._slide(block, 1, -1.0, lambda now: now[2] < L.TABLE_TOP_Z - 0.01)  # fell
        yield from self._hold(10)

    def _held_or_fail(self) -> str:
        held = _held_block(self._info)
        if held is None:
            raise PreconditionError(f"{self._task}: the robot holds no block")
        return held

    def _place(self, surface: str) -> Script:
        block = self._held_or_fail()
        yield from self._get_clear(keep_block=True)
        if surface == "drawer":
            x = self._layout.drawer_x
            y = DESK_FRONT_Y - 0.10  # the middle of the open drawer, in front of the desk
            yield from self._travel(x, y)
            yield from self._lower_held(block, L.DRAWER_FLOOR_Z + 0.03)
            yield from self._release()
            return
        # Fingers across x: the 0.2 m hand housing then lies along the shelf, clear of the back
        # wall; the held block (gripped across its 0.04 m side) lies along y.
        yaw = float(self._obs["robot_obs"][5]) - NEUTRAL_TCP_EULER[2]
        self._yaw_target = min((0.0, np.pi), key=lambda target: abs(_wrap(target - yaw)))
        x = self._free_shelf_x(block)
        z_in = SHELF_MAX_TCP_Z - 0.004
        # across clear of the door's handle, then down behind the button
        yield from self._travel(x, CLEAR_OF_HANDLE_Y - 0.03, tol=0.01)
        yield from self._move((x, SHELF_DESCENT_Y, SAFE_Z), tol=0.01)
        yield from self._move((x, SHELF_DESCENT_Y, z_in), tol=0.004, yaw_tol=0.05)
        yield from self._move((x, SHELF_PLACE_Y, z_in), tol=0.006)
        yield from self._lower_held(block, L.SLIDER_REST_Z + 0.004)
        yield from self._grip(OPEN, 8)
        x, y, _ = self._tcp()
        yield from self._move((x, y, SHELF_MAX_TCP_Z), tol=0.003, max_steps=40)
        yield from self._move((x, SHELF_DESCENT_Y, SHELF_MAX_TCP_Z), tol=0.01)
        yield from self._move((x, SHELF_DESCENT_Y, SAFE_Z), tol=0.02)

    def _free_shelf_x(self, block: str) -> float:
        """x on the uncovered half of the shelf, as far as possible from blocks already there
        (the held block lies along x, the hand across it)."""
        lay, info = self._layout, self._info
        # take the wider part the door leaves open (a door left half-way by a previous push
        # leaves less than half the shelf open)
        shelf_lo, shelf_hi = lay.slider_x
        door_lo, door_hi = lay.door_x(info["joints"]["slider"])
        lo, hi = max([(shelf_lo, door_lo), (door_hi, shelf_hi)], key=lambda part: part[1] - part[0])
        margin = max(lay.block_extent(block)[0] / 2 + 0.03, 0.07)  # the hand is 0.056 m wide
        hi = min(hi, L.reach_x(SHELF_PLACE_Y) + margin)
        if hi - lo < 2 * margin:
            raise PreconditionError("place_in_slider: the sliding door leaves no room on the shelf"
                                    " within the arm's reach")
        xs = np.linspace(lo + margin, hi - margin, 25)
        others = [b for b in L.BLOCK_NAMES if b != block]

        def clearance(x: float) -> float:
            """Room beside shelf blocks, and above table blocks near where the hand comes down."""
            room = [1.0]
            for b in others:
                bx, by, _ = info["blocks"][b]["pos"]
                if by > L.SLIDER_Y[0] - 0.01:
                    room.append(abs(x - bx) - _half_extent(lay, info, b)[0])
                elif abs(by - SHELF_DESCENT_Y) < 0.08:
                    room.append(abs(x - bx) - 0.03)
            return min(room)

        centre = (lo + hi) / 2
        return float(max(xs, key=lambda x: (min(clearance(x), 0.12), -abs(x - centre))))

    def _stack(self) -> Script:
        block = self._held_or_fail()
        yield from self._get_clear(keep_block=True)
        places = _block_places(self._layout, self._info)
        bases = [b for b in L.BLOCK_NAMES if b != block and places[b] == "table"]
        if not bases:
            raise PreconditionError("stack_block: no block on the table to stack on")
        tcp = self._tcp()
        base = min(bases, key=lambda b: np.linalg.norm(self._block_pos(b)[:2] - tcp[:2]))
        z = self._block_pos(base)[2]

        def hand_over_base() -> np.ndarray:
            # line up the held block, not the hand: a grasp can hold it off-centre
            return self._block_pos(base)[:2] + self._tcp()[:2] - self._block_pos(block)[:2]

        yield from self._travel(*hand_over_base())
        for tol in (0.004, 0.003):  # once more after the swing has settled
            yield from self._move((*hand_over_base(), SAFE_Z - 0.02), tol=tol)
        yield from self._lower_held(block, z + 0.04 + 0.006)
        yield from self._release()

    def _unstack(self) -> Script:
        yield from self._get_clear(keep_block=False)
        places = _block_places(self._layout, self._info)
        top = next((b for b in L.BLOCK_NAMES if places[b] == "stacked_top"), None)
        if top is None:  # knocked over while the hand got clear
            raise PreconditionError("unstack_block: no block is stacked any more")
        z = self._block_pos(top)[2]
        yield from self._grasp_from_above(top, lift_to=z + 0.08)
        yield from self._put_down_on_table(top)

    # -- furniture --------------------------------------------------------------------------------
    def _open_drawer(self) -> Script:
        """Hook the closed fingers into the handle's U from above and pull."""
        x, joint = self._layout.drawer_x, self._info["joints"]["drawer"]
        yield from self._get_clear(keep_block=False)
        self._yaw_target = 0.0
        self._gripper = CLOSED
        hook_y = DRAWER_HOOK_Y - joint
        yield from self._travel(x, hook_y, z=0.50)
        yield from self._move((x, hook_y, DRAWER_HOOK_Z), tol=0.006)
        yield from self._maybe_pause()
        yield from self._move((x, DRAWER_HOOK_Y - L.DRAWER_TRAVEL - 0.03, DRAWER_HOOK_Z), tol=0.01, max_steps=150)
        x, y, _ = self._tcp()
        yield from self._move((x, y, 0.50), tol=0.02)

    def _close_drawer(self) -> Script:
        """Push the handle's bar back in with the closed fingers."""
        x = self._layout.drawer_x
        yield from self._get_clear(keep_block=False)
        self._yaw_target = 0.0
        self._gripper = CLOSED
        bar_front = L.DRAWER_HANDLE[1][0] - self._info["joints"]["drawer"]
        start_y = bar_front - 0.04
        yield from self._travel(x, start_y, z=0.50)  # high over the table's blocks, then down
        yield from self._move((x, start_y, DRAWER_HOOK_Z), tol=0.008)
        yield from self._move((x, L.DRAWER_HANDLE[1][0] - 0.005, DRAWER_HOOK_Z), tol=0.008, max_steps=150)
        x, y, _ = self._tcp()
        yield from self._move((x, y - 0.04, DRAWER_HOOK_Z), tol=0.01)
        yield from self._move((x, y - 0.04, 0.50), tol=0.02)

    def _move_door(self, direction: str) -> Script:
        yield from self._get_clear(keep_block=False)
        yield from self._push_door(direction)

    def _finish_door(self) -> Script:
        """Push a door left part-way (a move_slider task succeeds after 0.15 m of its travel) to
        the end it is nearer, so it is out of the hand's way on the shelf."""
        joint, travel = self._info["joints"]["slider"], self._layout.slider_travel
        if DOOR_SETTLED < joint <= travel / 2:
            yield from self._push_door("right")
        elif travel / 2 < joint < travel - DOOR_SETTLED:
            yield from self._push_door("left")

    def _push_door(self, direction: str) -> Script:
        """Push the sliding door's handle sideways with the closed fingers."""
        lay = self._layout
        sign = -1.0 if direction == "left" else 1.0
        handle_x = self._door_handle_x()
        self._yaw_target = 0.0
        self._gripper = CLOSED
        # Everything of the hand stays in front of the door's plane (the housing reaches 0.028 m
        # behind the TCP), so only the finger pads meet the handle, never the cabinet.
        start_x, y, z = handle_x - sign * (DOOR_HANDLE_HALF_X + FINGER_REACH_X + 0.012), DOOR_PUSH_Y, DOOR_PUSH_Z
        yield from self._travel(start_x, -0.06, z=z + 0.03)
        yield from self._move((start_x, y, z), tol=0.006)
        yield from self._maybe_pause()
        joint, travel = self._info["joints"]["slider"], lay.slider_travel
        room = joint if direction == "right" else travel - joint  # how far the door can go
        # pushing, the fingers' centre trails the handle's by its half width and their reach
        end_x = handle_x + sign * (min(room, 0.24) - DOOR_HANDLE_HALF_X - FINGER_REACH_X - 0.01)
        yield from self._move((end_x, y, z), tol=0.01, max_steps=150)
        x, _, _ = self._tcp()
        yield from self._move((x, CLEAR_OF_HANDLE_Y, 0.56), tol=0.015)

    def _switch(self, on: bool) -> Script:
        """Slide the switch's bar up the slope (on) or down it (off) with the closed fingers:
        up by pushing its lower front edge with the fingers' back, moving with it along the
        slope; down by pressing on its top face with the fingertips."""
        yield from self._get_clear(keep_block=False)
        # on the part of the 0.12 m bar nearest the robot's base: the bar's far end is at the
        # edge of the arm's reach
        sx, room = self._layout.switch_x, L.SWITCH_BAR_X - SWITCH_PUSHER_HALF_X
        x, joint = float(np.clip(L.ROBOT_BASE[0], sx - room, sx + room)), self._info["joints"]["switch"]
        self._yaw_target = 0.0
        # leaning the fingertips outward brings the wrist nearer the base: on the far side the
        # bar's upper end of travel is out of a level hand's reach
        self._lean = SWITCH_FAR_LEAN if x > 0 else 0.0
        self._gripper = CLOSED
        up = np.array(L.SLOPE_UP[1:])
        if on:
            start = self._switch_point(L.SWITCH_BAR_ALONG[1], joint) + np.array([-SWITCH_PUSHER_Y, 0.0])
            travel = L.SWITCH_TRAVEL + 0.004 - joint
        else:
            start = self._switch_point(L.SWITCH_BAR_ALONG[0], joint, out=L.SWITCH_BAR_OUT[1] - 0.006)
            start = start + np.array([0.0, FINGERTIP_BELOW_TCP + 0.002])
            travel = -(joint - 0.01)
        yield from self._travel(x, start[0] - 0.04, z=start[1] + 0.02)
        if not on:  # come down onto the top face from above, not into the bar's front
            yield from self._move((x, start[0], start[1] + 0.025), tol=0.006)
        yield from self._move((x, *start), tol=0.004, max_steps=40)  # the top end is at the edge of reach
        yield from self._move((x, *(start + travel * up)), tol=0.005, max_steps=120)
        y, z = start + travel * up
        yield from self._move((x, y - 0.05, z + 0.02), tol=0.015)

    @staticmethod
    def _switch_point(along: float, joint: float, out: float = L.SWITCH_BAR_OUT[1]) -> np.ndarray:
        """(y, z) of a point of the switch's bar at ``joint``: ``out`` from its frame (out of
        the slanted face) and ``along`` down the slope."""
        up, outward = np.array(L.SLOPE_UP[1:]), np.array(L.SLOPE_OUT[1:])
        return np.array(L.SWITCH_ORIGIN_YZ) + out * outward + (joint - along) * up

    def _press_button(self) -> Script:
        x, y = self._layout.button_x, L.BUTTON_Y
        yield from self._get_clear(keep_block=False)
        self._yaw_target = 0.0
        self._gripper = CLOSED
        top = L.TABLE_TOP_Z + L.BUTTON_COLLAR[2] + L.BUTTON_HEIGHT
        yield from self._travel(x, y, z=top + 0.05)
        yield from self._move((x, y, top + FINGERTIP_BELOW_TCP - 0.016), tol=0.004, max_steps=30)  # 0.016 down
        yield from self._move((x, y, top + 0.05), tol=0.015)

    # -- dispatch ---------------------------------------------------------------------------------
    def _task_script(self, name: str) -> Script:
        parts = name.split("_")
        if parts[0] in ("rotate", "push") and name != "push_into_drawer":
            block, direction = f"{parts[1]}_block", parts[3]
            return self._rotate(block, direction) if parts[0] == "rotate" else self._push(block, direction)
        if parts[0] == "lift":
            return self._lift(f"{parts[1]}_block", parts[3])
        if name in ("move_slider_left", "move_slider_right"):
            return self._move_door(parts[2])
        if name == "open_drawer":
            return self._open_drawer()
        if name == "close_drawer":
            return self._close_drawer()
        if name in ("place_in_slider", "place_in_drawer"):
            return self._place(parts[2])
        if name == "stack_block":
            return self._stack()
        if name == "unstack_block":
            return self._unstack()
        if name in ("turn_on_lightbulb", "turn_off_lightbulb"):
            return self._switch(on=parts[1] == "on")
        if name in ("turn_on_led", "turn_off_led"):
            return self._press_button()
        if name == "push_into_drawer":
            places = _block_places(self._layout, self._info)
            block = next(b for b in L.BLOCK_NAMES if places[b] == "table")
            return self._push_into_drawer(block)
        raise ValueError(f"no script for task {name!r}")


def _yaw_mat(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# -- rollouts -------------------------------------------------------------------------------------
def start_for_task(task_name: str, rng: np.random.Generator) -> tuple[dict[str, Any], tuple[str, ...]]:
    """A random evaluation start state (one of CALVIN's 192) from which ``task_name`` can run,
    and the shortest prefix of tasks that leads there (empty when the task applies at once;
    e.g. ``("lift_red_block_table",)`` before ``place_in_slider``)."""
    from susie_bench.tasks.calvin import apply, initial_states

    starts = initial_states()
    frontier: list[tuple[dict[str, Any], dict[str, Any], tuple[str, ...]]] = [(s, s, ()) for s in starts]
    for _ in range(3):
        found = [(s, p) for s, now, p in frontier if get_task(task_name).next_states(now)]
        if found:
            state, prefix = found[int(rng.integers(len(found)))]
            return dict(state), prefix
        frontier = [
            (s, apply(t.name, now), (*p, t.name))
            for s, now, p in frontier for t in TASKS
            if len(t.next_states(now)) == 1 and t.name not in p
        ]
    raise ValueError(f"no start within 2 tasks of CALVIN's start states allows {task_name}")


def run_task(env: Any, agent: ScriptedAgent, task_name: str, max_steps: int = 360,
             instruction: str | None = None) -> tuple[bool, int]:
    """Let the expert do one task from the env's current state, testing the task's success
    after every step as the evaluation does. Returns (success, steps taken)."""
    env = _unwrapped(env)
    task = get_task(task_name)
    agent.attach(env)
    agent.reset(instruction or task.instruction_eval)
    start_info = env.current_info()
    obs = {"robot_obs": env._robot_obs(), "scene_obs": env._scene_obs()}
    for step in range(1, max_steps + 1):
        obs, _, _, _, info = env.step(agent.act(obs))
        if task.success(start_info, info):
            return True, step
    return False, max_steps
