"""susie_bench's envs as ``dm_env.Environment`` (needs the ``dm`` extra: dm-control, which brings
dm_env).

    from susie_bench.envs.dm import CalvinDmEnv
    env = CalvinDmEnv("D", seed=0, obs_mode="state")
    timestep = env.reset()                      # StepType.FIRST, reward and discount None
    timestep = env.step(env.action_spec().generate_value())

:func:`to_dm_env` wraps any gymnasium env with ``Box`` or ``Dict``-of-``Box`` observations and a
``Box`` action space. Specs mirror the gym spaces exactly: an observation key whose ``Box`` has a
finite bound becomes a ``BoundedArray`` with those bounds (images uint8 [0, 255], depth float32
[0, inf)), an unbounded one an ``Array``; the action spec is the action ``Box`` as a
``BoundedArray`` (``[-1, 1]``, float32, for ``action_mode="relative"``); reward is a float64
scalar, discount a float64 scalar in [0, 1]. ``step`` returns ``MID`` until the gym episode ends:
``LAST`` with discount 1.0 when gymnasium's ``TimeLimit`` truncates it (the registered step
limit, 1800 for CALVIN, or ``max_episode_steps``), discount 0.0 if it terminated (CALVIN's env
never does). A ``step`` after ``LAST`` starts a new episode, as dm_env asks. The first reset is
seeded with ``seed``; later ones continue that random stream, so a seed fixes every episode.
"""

from __future__ import annotations

from typing import Any

import dm_env
import gymnasium as gym
import numpy as np
from dm_env import specs
from gymnasium import spaces

from susie_bench.envs import calvin_env_id, register_envs


def _box_spec(box: spaces.Box, name: str) -> specs.Array:
    if not isinstance(box, spaces.Box):
        raise TypeError(f"{name}: only Box spaces convert to dm_env specs, got {box!r}")
    if np.all(np.isinf(box.low)) and np.all(np.isinf(box.high)):
        return specs.Array(box.shape, box.dtype, name=name)
    return specs.BoundedArray(box.shape, box.dtype, box.low, box.high, name=name)


class GymDmEnv(dm_env.Environment):
    """A gymnasium env seen through dm_env's interface (see the module docstring)."""

    def __init__(self, gym_env: gym.Env, seed: int | None = None):
        self.gym_env = gym_env
        self._seed = seed
        self._seeded = False
        self._needs_reset = True
        space = gym_env.observation_space
        if isinstance(space, spaces.Dict):
            self._obs_spec: Any = {key: _box_spec(sub, key) for key, sub in space.spaces.items()}
        else:
            self._obs_spec = _box_spec(space, "observation")
        self._action_spec = _box_spec(gym_env.action_space, "action")

    def reset(self) -> dm_env.TimeStep:
        seed = None if self._seeded else self._seed
        self._seeded = True
        obs, _ = self.gym_env.reset(seed=seed)
        self._needs_reset = False
        return dm_env.restart(self._observation(obs))

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        obs, reward, terminated, truncated, _ = self.gym_env.step(np.asarray(action, self._action_spec.dtype))
        obs, reward = self._observation(obs), float(reward)
        if terminated:
            self._needs_reset = True
            return dm_env.termination(reward, obs)
        if truncated:
            self._needs_reset = True
            return dm_env.truncation(reward, obs, discount=1.0)
        return dm_env.transition(reward, obs, discount=1.0)

    def observation_spec(self):
        return self._obs_spec

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, name="reward")

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    def close(self) -> None:
        self.gym_env.close()

    def _observation(self, obs):
        if isinstance(obs, dict):
            return {key: np.asarray(obs[key], self._obs_spec[key].dtype) for key in self._obs_spec}
        return np.asarray(obs, self._obs_spec.dtype)


def to_dm_env(gym_env: gym.Env, seed: int | None = None) -> GymDmEnv:
    """``gym_env`` (keep its ``TimeLimit`` wrapper for episode ends) as a ``dm_env.Environment``."""
    return GymDmEnv(gym_env, seed=seed)


def CalvinDmEnv(scene: str = "D", seed: int | None = None, max_episode_steps: int | None = None,
                **env_kwargs) -> GymDmEnv:
    """CALVIN scene ``scene`` (``"A"``-``"D"``) as a ``dm_env.Environment``; ``env_kwargs`` go to
    :class:`~susie_bench.envs.calvin.env.CalvinEnv` (``obs_mode``, ``action_mode``, image sizes...),
    ``max_episode_steps`` overrides the registered step limit."""
    register_envs()  # gym.make needs the ids, whether or not susie_bench itself was imported
    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return to_dm_env(gym.make(calvin_env_id(scene), **limit, **env_kwargs), seed=seed)
