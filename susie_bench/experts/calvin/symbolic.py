"""What the CALVIN expert reads off the simulator: the symbolic state of the physical one, and
which tasks it can do from there.

:func:`symbolic_state` names where each block is (table, shelf half, drawer, stacked, in the
hand), the door's and drawer's halves and the lights, in :mod:`susie_bench.tasks.calvin`'s
terms; :func:`feasible_tasks` keeps the tasks whose symbolic precondition holds and that the
expert can reach from here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from susie_bench.envs.calvin import geometry as L
from susie_bench.tasks.calvin import TASKS, get_task
from susie_bench.tasks.instructions import InstructionRefused

DRAWER_OPEN_JOINT = L.DRAWER_TRAVEL / 2  # symbolic "open" past half travel
IN_DRAWER_Z = L.TABLE_TOP_Z - 0.04  # a block whose centre is below this is in the drawer
DOOR_SETTLED = 0.02  # a door (or drawer) this close to the end of its travel is left as it is


class PreconditionError(InstructionRefused, ValueError):
    """The task's symbolic precondition does not hold in the current physical state (or the
    expert cannot reach what the task needs), so the expert refuses instead of flailing (in an
    evaluation, the instruction counts as failed)."""


def unwrapped(env: Any) -> Any:
    return getattr(env, "unwrapped", env)


def block_yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def held_block(info: Mapping[str, Any]) -> str | None:
    """The block the robot holds in the air (it touches the robot and nothing else)."""
    for block in L.BLOCK_NAMES:
        if info["contacts"][block] == ("robot",):
            return block
    return None


def block_places(layout: L.SceneLayout, info: Mapping[str, Any]) -> dict[str, str]:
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
    env = unwrapped(env)
    info, layout = env.current_info(), env.layout
    places = block_places(layout, info)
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


def precondition_problem(task_name: str, env: Any) -> str | None:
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
    env = unwrapped(env)
    return [task.name for task in TASKS if precondition_problem(task.name, env) is None]
