"""gymnasium.make_vec over susie_bench's envs: sync and async (worker processes, each rendering
headless), batched Dict observations, merged nested infos, gymnasium's seeding rule (env i gets
seed s + i) and next-step autoreset, bit for bit against single envs."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
import textwrap
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import susie_bench
from susie_bench.envs.widowx.env import ACTION_HIGH, ACTION_LOW

gym.register_envs(susie_bench)

CALVIN_ID = "susie_bench/CalvinD-v0"
CALVIN_KWARGS = {"static_size": 32, "gripper_size": 24, "max_episode_steps": 3}
WIDOWX_ID = "susie_bench/WidowXSinkA-v0"
WIDOWX_KWARGS = {"image_size": 32, "max_episode_steps": 3}
SEED = 7
# three steps, the third truncates (max_episode_steps=3), the fourth is the autoreset
N_STEPS = 4


def _actions(space: gym.spaces.Box, seed: int = 0) -> np.ndarray:
    """(N_STEPS, num_envs=2, 7) actions: a different sequence for each env."""
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, (N_STEPS, 2, space.shape[0])).astype(np.float32)


def _single_runs(env_id: str, kwargs: dict[str, Any], actions: np.ndarray) -> list[list[tuple]]:
    """What two single envs seeded SEED and SEED + 1 do with ``actions``, with next-step
    autoreset done by hand: per env, a list of (obs, reward, terminated, truncated, info)."""
    runs = []
    for i in range(2):
        env = gym.make(env_id, **kwargs)
        obs, info = env.reset(seed=SEED + i)
        rows, done = [(obs, 0.0, False, False, info)], False
        for action in actions[:, i]:
            if done:  # gymnasium 1.x NEXT_STEP autoreset: this step resets, the action is ignored
                obs, info = env.reset()
                rows.append((obs, 0.0, False, False, info))
                done = False
            else:
                obs, reward, terminated, truncated, info = env.step(action)
                rows.append((obs, reward, terminated, truncated, info))
                done = terminated or truncated
        env.close()
        runs.append(rows)
    return runs


def _vector_run(envs: gym.vector.VectorEnv, actions: np.ndarray) -> list[tuple]:
    obs, info = envs.reset(seed=SEED)
    rows = [(obs, np.zeros(2), np.zeros(2, bool), np.zeros(2, bool), info)]
    for action in actions:
        rows.append(envs.step(action))
    return rows


def _env_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Env ``i``'s info out of a vector env's merged one (every key has its ``_key`` mask)."""
    out = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        assert info[f"_{key}"][i], key
        out[key] = _env_info(value, i) if isinstance(value, dict) else value[i]
    return out


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, tuple):
        assert a == b, (where, a, b)  # contacts: tuples of names, whole
    else:
        assert np.array_equal(a, b), (where, a, b)


def _assert_matches_single_envs(rows: list[tuple], singles: list[list[tuple]], space: gym.Space) -> None:
    for t, (obs, reward, terminated, truncated, info) in enumerate(rows):
        assert obs in space
        for i in range(2):
            s_obs, s_reward, s_terminated, s_truncated, s_info = singles[i][t]
            for key in s_obs:
                assert np.array_equal(obs[key][i], s_obs[key]), (t, i, key)
            assert (reward[i], terminated[i], truncated[i]) == (s_reward, s_terminated, s_truncated), (t, i)
            _assert_same(_env_info(info, i), s_info, f"step {t} env {i}")
    # what the rows show: the third step truncates, the fourth starts a new (unseeded) episode
    assert [bool(row[3].all()) for row in rows] == [False, False, False, True, False]
    assert not np.array_equal(rows[4][0]["scene_obs"], rows[0][0]["scene_obs"])


@pytest.fixture(scope="module")
def calvin_actions():
    return _actions(gym.spaces.Box(-1, 1, (7,), np.float32))


@pytest.fixture(scope="module")
def calvin_singles(calvin_actions):
    return _single_runs(CALVIN_ID, CALVIN_KWARGS, calvin_actions)


@pytest.mark.parametrize("mode, context", [("sync", None), ("async", "forkserver"), ("async", "spawn")])
def test_calvin_vector_env_equals_single_envs_seeded_s_and_s_plus_1(mode, context, calvin_actions,
                                                                     calvin_singles):
    vector_kwargs = {"context": context} if context else {}
    envs = gym.make_vec(CALVIN_ID, num_envs=2, vectorization_mode=mode, vector_kwargs=vector_kwargs,
                        **CALVIN_KWARGS)
    try:
        assert envs.single_observation_space["rgb_static"].shape == (32, 32, 3)
        assert envs.observation_space["rgb_gripper"].shape == (2, 24, 24, 3)
        rows = _vector_run(envs, calvin_actions)
    finally:
        envs.close()
    first = rows[0][0]
    for key in ("rgb_static", "rgb_gripper"):
        assert all(first[key][i].std() > 10 for i in range(2)), key  # real images in every worker
    assert not np.array_equal(first["scene_obs"][0], first["scene_obs"][1])  # seeds s, s + 1
    info = rows[1][4]
    contacts = info["contacts"]["red_block"]
    assert contacts.dtype == object and isinstance(contacts[0], tuple)
    assert info["blocks"]["red_block"]["pos"].shape == (2, 3)
    _assert_matches_single_envs(rows, calvin_singles, envs.observation_space)


def test_widowx_async_vector_env_renders_in_every_worker():
    actions = _actions(gym.spaces.Box(ACTION_LOW, ACTION_HIGH), seed=1)
    singles = _single_runs(WIDOWX_ID, WIDOWX_KWARGS, actions)
    envs = gym.make_vec(WIDOWX_ID, num_envs=2, vectorization_mode="async",
                        vector_kwargs={"context": "forkserver"}, **WIDOWX_KWARGS)
    try:
        rows = _vector_run(envs, actions)
    finally:
        envs.close()
    assert all(rows[0][0]["rgb_static"][i].std() > 10 for i in range(2))
    assert rows[1][4]["robot"]["joints"].shape == (2, 6) and rows[1][4]["grasped"]["carrot"].dtype == bool
    _assert_matches_single_envs(rows, singles, envs.observation_space)


FORK_SCRIPT = """
import gymnasium as gym, multiprocessing, numpy as np, susie_bench
from susie_bench.envs import rendering

kwargs = {"static_size": 32, "gripper_size": 24}
single = gym.make("susie_bench/CalvinD-v0", **kwargs)
expected = single.reset(seed=5)[0]["rgb_static"]  # the parent renders first ...
single.close()  # ... and closes its renderer, then forks its workers
assert rendering.live_contexts() == 0
fork = {"context": "fork"}  # AsyncVectorEnv's default on Linux before Python 3.14
envs = gym.make_vec("susie_bench/CalvinD-v0", num_envs=2, vectorization_mode="async",
                    vector_kwargs=fork, **kwargs)
obs, _ = envs.reset(seed=5)
envs.close()
assert np.array_equal(obs["rgb_static"][0], expected) and obs["rgb_static"][1].std() > 10
print("forked workers render; default start method:", multiprocessing.get_start_method())

open_env = gym.make("susie_bench/CalvinD-v0", **kwargs)
open_env.reset(seed=5)  # a renderer open in the parent: a forked child cannot render
envs = gym.make_vec("susie_bench/CalvinD-v0", num_envs=2, vectorization_mode="async",
                    vector_kwargs=fork, **kwargs)
try:
    envs.reset(seed=5)
except RuntimeError as error:
    assert "'spawn' or 'forkserver'" in str(error), error
    print("refused with a clear error")
else:
    raise AssertionError("a child forked with the parent's renderer open rendered")
finally:
    envs.close(terminate=True)
"""


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="no fork() here")
def test_forked_async_workers_render_or_refuse_clearly():
    """Workers started with fork (AsyncVectorEnv's default on Linux up to Python 3.13), in a
    fresh interpreter: forked after the parent rendered and closed its env, they render; forked
    while it has a renderer open, they raise a RuntimeError naming spawn / forkserver (Mesa
    would hang)."""
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(FORK_SCRIPT)], capture_output=True,
                            text=True, timeout=180)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "forked workers render" in result.stdout and "refused with a clear error" in result.stdout
