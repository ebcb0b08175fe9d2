"""Symbolic start state -> the physical ``robot_obs`` / ``scene_obs`` to reset the env with."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from susie_bench.envs.calvin.geometry import (
    BLOCK_NAMES,
    DRAWER_TRAVEL,
    SCENES,
    SWITCH_TRAVEL,
    SceneLayout,
)
from susie_bench.envs.calvin.robot import FINGER_TRAVEL, NEUTRAL_JOINTS
from susie_bench.tasks.calvin.symbolic import Value, check_state

# CALVIN's TCP pose at the neutral joints; informative only, the env recomputes it.
NEUTRAL_TCP_POS = (0.026, -0.231, 0.571)
NEUTRAL_TCP_EULER = (3.090, -0.029, 1.500)
BLOCK_YAW_RANGE = (np.pi / 2 - np.pi / 8, np.pi / 2 + np.pi / 8)
START_PLACES = ("table", "slider_left", "slider_right")


def scene_layout(scene: str | SceneLayout) -> SceneLayout:
    """``"D"``, ``"calvin-D"`` or a SceneLayout -> the SceneLayout."""
    if isinstance(scene, SceneLayout):
        return scene
    name = str(scene).removeprefix("calvin-").removeprefix("calvin_").upper()
    if name not in SCENES:
        raise ValueError(f"unknown CALVIN scene {scene!r}; expected one of {sorted(SCENES)}")
    return SCENES[name]


def neutral_robot_obs() -> np.ndarray:
    """The robot at rest: neutral joints, gripper open, last gripper action "open"."""
    robot_obs = np.zeros(15)
    robot_obs[0:3] = NEUTRAL_TCP_POS
    robot_obs[3:6] = NEUTRAL_TCP_EULER
    robot_obs[6] = 2 * FINGER_TRAVEL
    robot_obs[7:14] = NEUTRAL_JOINTS
    robot_obs[14] = 1.0
    return robot_obs


def initial_obs(
    state: Mapping[str, Value], scene: str | SceneLayout, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """The physical start of an evaluation chain, as ``env.reset(options=...)`` takes it.

    The robot is at neutral; the door, drawer and switch are at the ends of their travel;
    blocks on the slider sit at the scene's slider slots and blocks on the table at its two
    table slots, in an ``rng``-shuffled order (red, blue, pink take the slots in turn), each
    with a yaw uniform in ``[pi/2 - pi/8, pi/2 + pi/8]``. Unlike CALVIN, which hard-codes
    scene D's positions, the slots come from ``scene``'s layout.
    """
    check_state(state)
    layout = scene_layout(scene)
    places = [state[block] for block in BLOCK_NAMES]
    if state["grasped"] != 0 or any(place not in START_PLACES for place in places):
        raise ValueError(
            f"a start state has every block in {START_PLACES} and grasped 0: {dict(state)}"
        )
    on_table = [block for block in BLOCK_NAMES if state[block] == "table"]
    crowded = places.count("slider_left") > 1 or places.count("slider_right") > 1
    if len(on_table) > len(layout.table_slots) or crowded:
        raise ValueError(
            f"more blocks than slots in {dict(state)}: at most 2 on the table, 1 per slider half"
        )

    table_slots = [layout.table_slots[i] for i in rng.permutation(len(layout.table_slots))]
    slots = {"slider_left": layout.slider_left_slot, "slider_right": layout.slider_right_slot}
    scene_obs = np.zeros(24)
    scene_obs[0] = layout.slider_travel if state["slider"] == "left" else 0.0
    scene_obs[1] = DRAWER_TRAVEL if state["drawer"] == "open" else 0.0
    scene_obs[3] = SWITCH_TRAVEL if state["lightbulb"] == 1 else 0.0
    scene_obs[4] = state["lightbulb"]
    scene_obs[5] = state["led"]
    for i, block in enumerate(BLOCK_NAMES):
        pose = scene_obs[6 + 6 * i: 12 + 6 * i]
        if block in on_table:
            pose[0:3] = table_slots[on_table.index(block)]
        else:
            pose[0:3] = slots[state[block]]
        pose[5] = rng.uniform(*BLOCK_YAW_RANGE)
    return {"robot_obs": neutral_robot_obs(), "scene_obs": scene_obs}
