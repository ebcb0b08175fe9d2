"""A scripted expert for the 34 CALVIN tasks, planning from the simulator's privileged state.

The expert is an ordinary agent (``reset(instruction)``, ``act(obs)``) that acts only through
the env's relative actions, but it also reads the env it was ``attach``-ed to: the scene
geometry (``env.layout``) and the current physical state (``env.current_info()``). It works out
the task from the instruction with :func:`task_from_instruction`, checks the task's symbolic
precondition against :func:`symbolic_state` and then runs a short script of Cartesian moves.

A script is a Python generator of actions. It reads the latest observation and ``info`` while
it runs, so pushes track the block and placements use where the block really sits in the hand.
Scripts are parametrised by block, direction and surface; there is one per kind of task. They
are built from the motion primitives of :class:`~susie_bench.experts.calvin.motions.CalvinMotions`
(moving, gripping, getting clear, grasping, letting go), which :class:`ScriptedAgent` extends.

``variation=True`` draws gains, speed limits, approach offsets, pauses and small recoveries (a
missed approach point, corrected) from the agent's seed, so repeated runs of one task are not
one fixed trajectory. Without it the expert is deterministic.

The WidowX scenes: :class:`ScriptedAgent` is the one expert registered as ``scripted``; attached
to a WidowX env (``susie-bench run --agent scripted --env widowx-A``) it hands ``seed``,
``reset`` and ``act`` over to :class:`~susie_bench.experts.widowx.WidowXExpert` (same
``variation``), which has the scripts for those scenes' robot and tasks.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.experts.widowx.expert import WidowXExpert
from susie_bench.tasks.calvin import TASKS, apply, get_task, initial_states, task_from_instruction
from susie_bench.tasks.calvin.start import NEUTRAL_TCP_EULER
from susie_bench.experts.calvin.motions import (
    CLOSED,
    DESK_FRONT_Y,
    DOOR_HANDLE_HALF_X,
    GRASP_YAW_TOL,
    HOUSING_HALF_LENGTH,
    HOUSING_HALF_WIDTH,
    HOUSING_SWEEP,
    LOW_TRAVEL_Z,
    OPEN,
    SAFE_Z,
    SHELF_DESCENT_Y,
    Action,
    CalvinMotions,
    Script,
    housing_reach_y,
    wrap,
)
from susie_bench.experts.calvin.symbolic import (
    DOOR_SETTLED,
    PreconditionError,
    block_places,
    block_yaw,
    held_block,
    precondition_problem,
    unwrapped,
)

# The drawer handle is a U 8 cm proud of the drawer front: closed fingers hook it from above,
# TCP high enough that the hand housing (from 0.077 m above the TCP) stays over the desk top.
DRAWER_HOOK_Y = DESK_FRONT_Y - 0.033  # between the handle's bar and the drawer front
DRAWER_HOOK_Z = 0.366
# Pushing the door's handle sideways: the finger pads meet the loop's outer bar high up, where
# the hand housing (0.077 m above the TCP) passes over the top of the loop.
DOOR_PUSH_Y, DOOR_PUSH_Z = 0.016, 0.578
CLEAR_OF_HANDLE_Y = -0.10  # a hand this far out passes the door's handle, open and turning
# The door's handle leans out over the desk: its front is at y 0.011 at a block's top (z 0.48)
# and at y -0.016 where a pusher's hand housing starts (z 0.537).
HANDLE_FRONT_AT_BLOCK_TOP_Y, HANDLE_FRONT_AT_HOUSING_Y = 0.011, -0.016
# Push tasks need 0.10 m; not much more, or a block pushed toward the button lands on it.
PUSH_DISTANCE = 0.11
MIN_PUSH_DISTANCE = 0.104  # short of something in the way, a push this long still succeeds
BUTTON_RADIUS = L.BUTTON_COLLAR[1]  # the collar round the button
PUSH_STEER = 0.1  # m of contact offset per radian the block has turned
FINGERTIP_BELOW_TCP = 0.015  # the closed fingers' pads reach this far below the TCP
FINGER_REACH_X = 0.024  # closed, the fingers reach this far either side along their travel
SWITCH_PUSHER_Y = 0.011 + 0.002  # TCP in front of what the fingers' back (pads 0.011) pushes
SWITCH_PUSHER_HALF_X = 0.02  # the closed fingers are 0.028 m across x; a little margin
SWITCH_FAR_LEAN = -0.5
# Shelf: the hand comes in from the front over the open half, its housing (top 0.133 m above
# the TCP) under the top plate at the back.
SHELF_GRIP_DZ = -0.002  # TCP height relative to the block centre when gripping on the shelf
SHELF_MAX_TCP_Z = L.TOP_PLATE_Z - 0.133 - 0.004
# Where the open hand comes in to the shelf: clear of the door handle's lowest corner (y -0.034)
# with the fingers open (it goes down and comes up at SHELF_DESCENT_Y).
SHELF_APPROACH_Y = -0.07
SHELF_PLACE_Y = 0.085


def _half_extent(layout: L.SceneLayout, info: Mapping[str, Any], block: str) -> np.ndarray:
    """Half the block's axis-aligned world extent in x and y (it lies flat)."""
    lx, ly, _ = layout.block_extent(block) / 2
    yaw = block_yaw(info["blocks"][block]["quat"])
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return np.array([c * lx + s * ly, s * lx + c * ly])


# -- the agent ------------------------------------------------------------------------------------
class ScriptedAgent(CalvinMotions):
    """Privileged scripted expert: does any of the 34 tasks from a state where it is feasible.

    Call :meth:`attach` with the env (the harness does this when a chain starts), then
    :meth:`reset` with an instruction and :meth:`act` every step; :attr:`done` says the script
    has finished (it then holds still). The motion primitives the scripts are made of come
    from :class:`~susie_bench.experts.calvin.motions.CalvinMotions`.
    """

    obs_mode = "state"

    def __init__(self, seed: int | None = None, variation: bool = False) -> None:
        super().__init__(seed, variation)
        self._script: Script | None = None
        self._task: str | None = None
        self._done = True
        self._failure: str | None = None  # why the last script gave up, if it did
        self._widowx: Any = None  # the WidowX expert, while attached to a WidowX env

    # -- protocol ----------------------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        if self._widowx is not None:
            self._widowx.seed(seed)

    def attach(self, env: Any) -> None:
        """Privileged access: the env whose state the expert plans from (a WidowX env hands the
        expert's work to :class:`~susie_bench.experts.widowx.expert.WidowXExpert`)."""
        self._env = unwrapped(env)
        if isinstance(self._env, WidowXEnv):
            if self._widowx is None:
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
        problem = precondition_problem(task_name, self._env)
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

    # -- blocks -----------------------------------------------------------------------------------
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
        if out_y + housing_reach_y(self._yaw_target) > L.TOP_PLATE_Y - 0.005:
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
        start_yaw = block_yaw(self._info["blocks"][block]["quat"])
        gain = (sign if axis == 0 else -sign) * PUSH_STEER * steer
        for _ in range(150):
            now = self._block_pos(block)
            if done(now):
                break
            turn = wrap(block_yaw(self._info["blocks"][block]["quat"]) - start_yaw)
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
        held = held_block(self._info)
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
        self._yaw_target = min((0.0, np.pi), key=lambda target: abs(wrap(target - yaw)))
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
        places = block_places(self._layout, self._info)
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
        places = block_places(self._layout, self._info)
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
            places = block_places(self._layout, self._info)
            block = next(b for b in L.BLOCK_NAMES if places[b] == "table")
            return self._push_into_drawer(block)
        raise ValueError(f"no script for task {name!r}")


# -- rollouts -------------------------------------------------------------------------------------
def start_for_task(task_name: str, rng: np.random.Generator) -> tuple[dict[str, Any], tuple[str, ...]]:
    """A random evaluation start state (one of CALVIN's 192) from which ``task_name`` can run,
    and the shortest prefix of tasks that leads there (empty when the task applies at once;
    e.g. ``("lift_red_block_table",)`` before ``place_in_slider``)."""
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
    env = unwrapped(env)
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
