"""Oracle goal images for the WidowX scenes: the camera's view once the scripted expert has done
the trial's task, as CALVIN's (:mod:`susie_bench.experts.calvin.oracle`) are for CALVIN.

:func:`oracle_goal` runs :class:`~susie_bench.experts.widowx.expert.WidowXExpert` on the env's own
simulation from its current state, renders the result and restores the exact state
(``get_state`` / ``reset(options={"state": ...})``), so the env's next step is bit-identical to
never having asked. The paper's Table 3 gives Oracle GCBC such an image of the trial's final
scene.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from susie_bench.experts.widowx.expert import WidowXExpert, run_task

__all__ = ["oracle_goal"]


def oracle_goal(env: Any, task: Any, max_steps: int = 120, seed: int = 0) -> np.ndarray:
    """The camera image (uint8 ``(H, W, 3)``) of the scene after the expert has completed
    ``task`` (a WidowX task) from the env's current state; the env is left exactly as it was.
    RuntimeError if the expert fails within ``max_steps`` (the trial's budget)."""
    env = getattr(env, "unwrapped", env)
    if env.obs_mode == "state":
        raise ValueError("oracle_goal renders images: make the env with obs_mode 'rgb' or 'rgbd'")
    state, obs_mode = env.get_state(), env.obs_mode
    env.obs_mode = "state"  # the expert needs no images: render only the goal
    try:
        success, steps = run_task(env, WidowXExpert(seed=seed), task, max_steps=max_steps)
        if not success:
            raise RuntimeError(f"the scripted expert did not complete {task.name} in {steps} steps")
        return env._render(("static",))["static"][0].copy()
    finally:
        env.obs_mode = obs_mode
        env.reset(options={"state": state})
