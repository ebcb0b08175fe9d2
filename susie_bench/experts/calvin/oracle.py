"""Oracle goal images: what the scene looks like once the scripted expert has done a task.

:func:`oracle_goal` runs the expert on the env's own simulation from its current state, renders
the result, and puts everything back exactly as it was (MuJoCo's full state plus the env's own
fields: commanded pose, joint targets, gripper command, LED and button edge detector), so the
env's next step is bit-identical to never having asked. Oracle goal-conditioned policies
(SuSIE's "oracle GCBC") use these images as their goals.
"""

from __future__ import annotations

import copy
from contextlib import contextmanager
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np

from susie_bench.experts.calvin.expert import ScriptedAgent, run_task
from susie_bench.experts.calvin.symbolic import PreconditionError

__all__ = ["PreconditionError", "oracle_goal", "preserved_state"]

# The env's own state outside MjData (see CalvinEnv): what a step reads and writes.
_ENV_FIELDS = ("_target_pos", "_target_euler", "_q_target", "_gripper_action", "_led",
               "_button_was_pressed", "_bad_physics_count")
_FULL_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@contextmanager
def preserved_state(env: Any) -> Iterator[Any]:
    """Run the body on the env's simulation, then restore its exact state (MuJoCo's full
    integration state, derived quantities, the env's own fields, its light colours)."""
    env = getattr(env, "unwrapped", env)
    model, data = env.model, env.data
    state = np.empty(mujoco.mj_stateSize(model, _FULL_STATE))
    mujoco.mj_getState(model, data, state, _FULL_STATE)
    fields = {name: copy.deepcopy(getattr(env, name)) for name in _ENV_FIELDS}
    rgba = model.geom_rgba.copy()
    warnings = [(w.lastinfo, w.number) for w in data.warning]
    try:
        yield env
    finally:
        mujoco.mj_setState(model, data, state, _FULL_STATE)
        for i, (lastinfo, number) in enumerate(warnings):
            data.warning[i].lastinfo, data.warning[i].number = lastinfo, number
        # Positions, contacts and sensors as the step that produced this state left them.
        mujoco.mj_forward(model, data)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        for name, value in fields.items():
            setattr(env, name, value)
        model.geom_rgba[:] = rgba


def oracle_goal(env: Any, task_name: str, camera: str = "static", max_steps: int = 360,
                seed: int = 0) -> np.ndarray:
    """The ``camera`` image (``"static"`` or ``"gripper"``, uint8) of the scene after the
    scripted expert has completed ``task_name`` from the env's current state.

    The env is left exactly as it was. Raises :class:`PreconditionError` if the task is not
    feasible here, and RuntimeError if the expert fails to complete it in ``max_steps``.
    """
    env = getattr(env, "unwrapped", env)
    if camera not in ("static", "gripper"):
        raise ValueError(f"camera must be 'static' or 'gripper', got {camera!r}")
    if camera not in env._views:
        raise ValueError("oracle_goal renders images: make the env with obs_mode 'rgb' or 'rgbd'")
    obs_mode = env.obs_mode
    with preserved_state(env):
        env.obs_mode = "state"  # the expert needs no images: render only the goal
        try:
            success, steps = run_task(env, ScriptedAgent(seed=seed), task_name, max_steps=max_steps)
        finally:
            env.obs_mode = obs_mode
        if not success:
            raise RuntimeError(f"the scripted expert did not complete {task_name} in {steps} steps")
        return env._render((camera,))[camera][0].copy()
