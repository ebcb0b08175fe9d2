"""Environment registration: the one place where susie_bench's env ids are defined."""

from __future__ import annotations

import importlib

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


def env_action_convention(env_id: str) -> str:
    """The actions an env takes: ``"bridge"`` (BridgeData's, the WidowX scenes) or ``"calvin"``
    (CALVIN's relative actions, every other env)."""
    return "bridge" if is_widowx_env(env_id) else "calvin"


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


def resolve_env_id(env: str) -> str:
    """A gymnasium id (``"module:Id"`` imports the module first), a CALVIN scene alias
    (``"calvin-D"``, ``"D"``) or a WidowX scene alias (``"widowx-A"``) -> the id to ``gym.make``."""
    module, _, name = env.rpartition(":")
    if module:
        importlib.import_module(module)
    if name in gym.registry:
        return env
    for alias in (widowx_env_id, calvin_env_id) if env.lower().startswith("widowx") else (calvin_env_id,):
        try:
            return alias(env)
        except ValueError:
            pass
    raise ValueError(
        f"unknown env {env!r}: neither a registered gymnasium id, a CALVIN scene (calvin-A, calvin-B, "
        "calvin-C, calvin-D) nor a WidowX scene (widowx-A, widowx-B, widowx-C)"
    )


def env_scene(env_id: str) -> str:
    """The CALVIN scene an env id was registered with (its ``scene`` kwarg)."""
    spec = gym.spec(env_id.rpartition(":")[2])
    scene = spec.kwargs.get("scene")
    if scene is None:
        raise ValueError(f"env {env_id!r} has no 'scene' kwarg; needed to lay out chain starts")
    return scene
