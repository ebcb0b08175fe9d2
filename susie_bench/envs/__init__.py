"""Environment registration: the one place where susie_bench's env ids are defined."""

from __future__ import annotations

import gymnasium as gym

CALVIN_SCENES = ("A", "B", "C", "D")
# 360 steps per instruction x 5 instructions is the longest a CALVIN chain runs; an env made
# without a TimeLimit would never truncate, so the registered default bounds an episode there.
CALVIN_MAX_EPISODE_STEPS = 1800


# The SuSIE paper's real-world scenes on the WidowX (susie_bench.envs.widowx): the toy sink (A)
# and two tabletops (B, C). The registered step limit is a trial's budget, 120 steps of 0.2 s.
WIDOWX_ENV_IDS = {
    "A": "susie_bench/WidowXSinkA-v0",
    "B": "susie_bench/WidowXTabletopB-v0",
    "C": "susie_bench/WidowXTabletopC-v0",
}
WIDOWX_ENTRY_POINT = "susie_bench.envs.widowx.env:WidowXEnv"
WIDOWX_MAX_EPISODE_STEPS = 120


def widowx_env_id(scene: str) -> str:
    """``"A"`` or ``"widowx-A"`` -> ``"susie_bench/WidowXSinkA-v0"``."""
    name = scene.removeprefix("widowx-").removeprefix("widowx_").upper()
    if name not in WIDOWX_ENV_IDS:
        raise ValueError(f"unknown WidowX scene {scene!r}; expected one of {tuple(WIDOWX_ENV_IDS)}")
    return WIDOWX_ENV_IDS[name]


def is_widowx_env(env_id: str) -> bool:
    """Whether a registered env id (``"module:Id"`` allowed) is one of the WidowX scenes."""
    spec = gym.spec(env_id.rpartition(":")[2])
    return spec.entry_point == WIDOWX_ENTRY_POINT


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
    for scene, env_id in WIDOWX_ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=WIDOWX_ENTRY_POINT, kwargs={"scene": scene},
                         max_episode_steps=WIDOWX_MAX_EPISODE_STEPS)
