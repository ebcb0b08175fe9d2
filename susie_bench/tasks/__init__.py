"""Task suites: what an agent is asked to do, how success is judged, and in which order.

:mod:`susie_bench.tasks.calvin` holds CALVIN's 34 tasks and its long-horizon evaluation;
:mod:`susie_bench.tasks.calvin.task_env` one task as an RL environment.

This package's ``__init__`` stays light (no task data, no torch): importing ``susie_bench``
calls :func:`register_task_envs`, which only names the entry point.
"""

from __future__ import annotations

import gymnasium as gym

CALVIN_TASK_ENV_ID = "susie_bench/CalvinTask-v0"
# CALVIN's step budget per subtask; kept equal to task_env.TASK_MAX_EPISODE_STEPS (a test checks).
CALVIN_TASK_MAX_EPISODE_STEPS = 360


def register_task_envs() -> None:
    """Register ``susie_bench/CalvinTask-v0`` (``gym.make(id, scene="D", task="open_drawer")``)."""
    if CALVIN_TASK_ENV_ID not in gym.registry:
        gym.register(
            id=CALVIN_TASK_ENV_ID,
            entry_point="susie_bench.tasks.calvin.task_env:CalvinTaskEnv",
            max_episode_steps=CALVIN_TASK_MAX_EPISODE_STEPS,
        )
