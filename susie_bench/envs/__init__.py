"""Environment registration: the one place where susie_bench's env ids are defined."""

from __future__ import annotations

import gymnasium as gym

CALVIN_SCENES = ("A", "B", "C", "D")
# 360 steps per instruction x 5 instructions is the longest a CALVIN chain runs; an env made
# without a TimeLimit would never truncate, so the registered default bounds an episode there.
CALVIN_MAX_EPISODE_STEPS = 1800


def calvin_env_id(scene: str) -> str:
    """``"D"`` or ``"calvin-D"`` -> ``"susie_bench/CalvinD-v0"``."""
    name = scene.removeprefix("calvin-").removeprefix("calvin_").upper()
    if name not in CALVIN_SCENES:
        raise ValueError(f"unknown CALVIN scene {scene!r}; expected one of {CALVIN_SCENES}")
    return f"susie_bench/Calvin{name}-v0"


def register_envs() -> None:
    for scene in CALVIN_SCENES:
        env_id = calvin_env_id(scene)
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="susie_bench.envs.calvin.env:CalvinEnv",
                kwargs={"scene": scene},
                max_episode_steps=CALVIN_MAX_EPISODE_STEPS,
            )
