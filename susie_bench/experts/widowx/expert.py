"""A scripted expert for the WidowX scenes, planning from the simulator's privileged state.

Like CALVIN's expert (:mod:`susie_bench.experts.calvin.expert`) it acts only through the env's
actions (BridgeData's: end-effector position and rotation deltas, an absolute gripper command)
and reads the env it was ``attach``-ed to: ``env.current_info()`` (object poses, contacts,
which object both finger pads touch, the pinch point, the commanded pose) and ``env.scene``
(the scene's objects and scenery). It works out the goal from the instruction and runs a
script, a Python generator of actions that reads the state afresh at every step:

* **pick and place** ("put X in / on Y", a :class:`~susie_bench.tasks.widowx.success.PlacedIn`
  goal): come over X at a travel height, open the fingers a little wider than X, turn them
  across X's width (each object's grasp is in :data:`~susie_bench.experts.widowx.hand_geometry.GRASPS`),
  go down, close, lift, check that both pads hold X (else open and try again), carry X so that
  X's centre (not the hand) is over the middle of Y's receptacle, lower it until its bottom is
  a little above Y's floor (or, when X is longer than Y is wide, above Y's rim), open and rise.
  If X did not end up in Y and there is time, it starts again.
* **push** ("move X to the top of the table", a
  :class:`~susie_bench.tasks.widowx.success.MovedPast` goal; "push the pot to the left" in
  the training scenes, a :class:`~susie_bench.tasks.widowx.success.MovedBy` goal): the
  fingers, across the push (spread open on things wider than the open hand, closed on
  smaller ones), come down behind X and drive it on, steering so that the push goes through
  X's centre, then back off.

The scripts are made of the motion primitives of
:class:`~susie_bench.experts.widowx.motions.WidowXMotions` (routes past the scenery, grasp
planning, picking up), which :class:`WidowXExpert` extends; the shapes of the gripper, the
wells and the obstacles they plan with are in :mod:`susie_bench.experts.widowx.hand_geometry`.

``variation=True`` (the data collector's setting) draws from the agent's seeded generator the
speed (1.6-3.2 cm per step), travel and approach heights, grasp offsets along the object and
in yaw, the opening, the drop height and point, short pauses, and a Gaussian noise of 1.5 mm
on free-space steps, so no two demonstrations are the same trajectory. Without it the expert
is deterministic. ``benchmarks/widowx_expert.py`` measures both on every task's protocol
trials and on random placements.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from susie_bench.tasks.instructions import InstructionRefused
from susie_bench.envs.widowx import robot
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.tasks.widowx import bridge
from susie_bench.tasks.widowx import TASKS
from susie_bench.envs.widowx.objects import half_height, rotation
from susie_bench.tasks.widowx.success import MovedBy, MovedPast, PlacedIn, receptacle_floor
from susie_bench.experts.widowx.hand_geometry import (
    GRASPS,
    PAD_REACH,
    Hand,
    Well,
    gripper_fits,
    gripper_orientation,
    nearest_half_turn,
    scenery_obstacles,
    wrap,
)
from susie_bench.experts.widowx.motions import CLOSED, OPEN, Action, GaveUp, Script, WidowXMotions


class ExpertRefused(InstructionRefused, ValueError):
    """The expert cannot do what the instruction asks in this scene (an object it names is not
    there, or it has no grasp for it)."""


def _unwrapped(env: Any) -> Any:
    return getattr(env, "unwrapped", env)


def goal_of(task: Any) -> PlacedIn | MovedPast | MovedBy:
    """The success test of a task (a WidowX or training task, or the test itself)."""
    goal = getattr(task, "success_test", task)
    if not isinstance(goal, (PlacedIn, MovedPast, MovedBy)):
        raise ExpertRefused(f"the WidowX expert has no script for a {type(goal).__name__} goal")
    return goal


class WidowXExpert(WidowXMotions):
    """Privileged scripted expert for the WidowX scenes (and the training scenes built like them).

    Call :meth:`attach` with the env (the harness does this when an episode starts), then
    :meth:`reset` with an instruction (or :meth:`reset_task` with a task) and :meth:`act` every
    step; :attr:`done` says the script has finished (it then holds still) and :attr:`failure`
    why it gave up, if it did. The motion primitives the scripts are made of come from
    :class:`~susie_bench.experts.widowx.motions.WidowXMotions`.
    """

    obs_mode = "state"

    def __init__(self, seed: int | None = None, variation: bool = False) -> None:
        super().__init__(seed, variation)
        self._script: Script | None = None
        self._goal: PlacedIn | MovedPast | MovedBy | None = None
        self._task: str | None = None
        self._done = True
        self.failure: str | None = None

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

    # -- scripts -----------------------------------------------------------------------------
    def _pick_and_place(self, goal: PlacedIn) -> Script:
        try:
            for _ in range(3):
                yield from self._pick(goal.obj)
                yield from self._place(goal)
                yield from self._hold(2)
                if goal(self._info, self._info):
                    break
        except GaveUp as error:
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
            if abs(wrap(yaw - heading)) > 2.2:  # past what the last wrist joint turns to comfortably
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
                except GaveUp:
                    continue
                return drop, mat, hand, wells
        raise GaveUp(f"no way to bring {obj} over {target} past the scenery")

    def _push(self, goal: MovedPast | MovedBy) -> Script:
        try:
            yield from self._push_along(goal)
        except GaveUp as error:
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
        yaw = nearest_half_turn(float(np.arctan2(unit[1], unit[0])), heading)  # fingers' axis across the push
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
