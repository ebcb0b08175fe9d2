"""The single-task RL env ``susie_bench/CalvinTask-v0``: checkers, reward, termination,
truncation, instruction, starts, bounds, and that the plain envs stay torch-free."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import susie_bench  # noqa: F401  (registers the ids)
from susie_bench.experts.calvin import ScriptedAgent, feasible_tasks
from susie_bench.tasks import CALVIN_TASK_ENV_ID, CALVIN_TASK_MAX_EPISODE_STEPS
from susie_bench.tasks.calvin import applicable, get_task
from susie_bench.tasks.calvin.task_env import (
    TASK_ENV_TASKS,
    TASK_MAX_EPISODE_STEPS,
    CalvinTaskEnv,
    state_bounds,
)


def _make(task="open_drawer", scene="D", **kwargs):
    return gym.make(CALVIN_TASK_ENV_ID, task=task, scene=scene, **kwargs)


def test_registered_with_calvin_step_limit():
    assert CALVIN_TASK_MAX_EPISODE_STEPS == TASK_MAX_EPISODE_STEPS == 360
    env = _make()
    assert env.spec.max_episode_steps == 360
    assert isinstance(env.unwrapped, CalvinTaskEnv)
    env.close()


def test_task_list_and_unsupported_tasks():
    assert len(TASK_ENV_TASKS) == 27
    for name in ("place_in_slider", "place_in_drawer", "stack_block", "unstack_block", "lift_red_block_drawer"):
        assert name not in TASK_ENV_TASKS
        with pytest.raises(ValueError, match="needs other tasks"):
            CalvinTaskEnv(task=name)
    with pytest.raises(ValueError, match="unknown CALVIN task"):
        CalvinTaskEnv(task="open_drawr")


@pytest.mark.parametrize("obs_mode", ["state", "rgbd"])
def test_checkers_pass_without_warnings(obs_mode):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    kwargs = {"static_size": 48, "gripper_size": 40} if obs_mode != "state" else {}
    env = CalvinTaskEnv(task="turn_on_led", scene="B", obs_mode=obs_mode, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check(env, skip_render_check=True)
    assert not caught, [str(w.message) for w in caught]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check(env, warn=True)
    messages = [str(w.message) for w in caught]
    if obs_mode == "rgbd":
        # SB3's advisories for metric depth (float32 metres, not uint8 in [0, 255]): its CNN
        # wants uint8 images, so depth needs a custom features extractor. Nothing else warns.
        messages = [m for m in messages if not ("depth_" in m and "is an image but" in m)]
    assert not messages, messages
    if obs_mode == "rgbd":
        obs, _ = env.reset(seed=0)
        assert obs["depth_static"].shape == (48, 48, 1) and obs["depth_gripper"].shape == (40, 40, 1)
        assert obs["depth_static"].dtype == np.float32
    env.close()


def test_observations_stay_inside_bounds_over_random_rollouts():
    env = _make(task="move_slider_left", scene="C", obs_mode="state")
    space = env.observation_space
    rng = np.random.default_rng(0)
    for episode in range(3):
        obs, _ = env.reset(seed=episode)
        assert space.contains(obs)
        for _ in range(120):
            obs, *_ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
            assert space.contains(obs), {k: v for k, v in obs.items()}
    env.close()
    # the bounds are physical, not infinite, and wrap every scene's joint travel
    for scene in "ABCD":
        for low, high in state_bounds(scene).values():
            assert np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)


def test_starts_are_task_feasible_and_instruction_in_info():
    env = CalvinTaskEnv(task="lift_pink_block_slider", scene="A")
    for seed in range(4):
        _, info = env.reset(seed=seed)
        assert info["task"] == "lift_pink_block_slider"
        assert info["instruction"] == get_task("lift_pink_block_slider").instruction_eval
        assert info["success"] is False
        assert "lift_pink_block_slider" in feasible_tasks(env.calvin)
    _, _, _, _, info = env.step(np.zeros(7, np.float32))
    assert info["instruction"] == env.instruction and "instruction_embedding" not in info
    # a chosen symbolic start, and refusal of one the task does not apply to
    state = {"led": 1, "lightbulb": 0, "slider": "right", "drawer": "closed", "red_block": "table",
             "blue_block": "table", "pink_block": "slider_left", "grasped": 0}
    assert applicable("lift_pink_block_slider", state)
    obs, _ = env.reset(seed=0, options={"start_state": state})
    assert obs["scene_obs"][5] == 1
    with pytest.raises(ValueError, match="does not apply"):
        env.reset(options={"start_state": dict(state, pink_block="slider_right")})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"task": "open_drawer"})


def _run_expert(env, max_steps=360):
    agent = ScriptedAgent(seed=0)
    obs, info = env.reset(seed=3)
    agent.attach(env.unwrapped.calvin)
    agent.reset(info["instruction"])
    rewards, terminations = [], []
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        rewards.append(reward)
        terminations.append(terminated)
        assert not truncated
        if terminated:
            break
    return rewards, terminations, info


@pytest.mark.parametrize("task", ["open_drawer", "turn_on_led"])
def test_reward_and_termination_once_on_success(task):
    env = _make(task=task, scene="D")
    rewards, terminations, info = _run_expert(env)
    assert terminations[-1] and sum(terminations) == 1
    assert rewards[-1] == 1.0 and sum(rewards) == 1.0
    assert info["success"] is True
    env.close()


def test_truncation_at_the_step_limit():
    env = _make(task="open_drawer", max_episode_steps=25)
    env.reset(seed=0)
    for step in range(1, 26):
        _, reward, terminated, truncated, _ = env.step(np.zeros(7, np.float32))
        assert reward == 0.0 and not terminated
        assert truncated == (step == 25)
    env.close()


def test_plain_and_task_env_do_not_import_torch():
    code = (
        "import sys, gymnasium as gym, susie_bench\n"
        "gym.make('susie_bench/CalvinD-v0', obs_mode='state').reset(seed=0)\n"
        "gym.make('susie_bench/CalvinTask-v0', task='open_drawer').reset(seed=0)\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_instruction_embedding_option():
    pytest.importorskip("torch")
    env = CalvinTaskEnv(task="turn_on_led", embed_instruction=True)
    _, info = env.reset(seed=0)
    emb = info["instruction_embedding"]
    assert emb.shape == (384,) and emb.dtype == np.float32 and np.all(np.isfinite(emb))
    _, _, _, _, info = env.step(np.zeros(7, np.float32))
    np.testing.assert_array_equal(info["instruction_embedding"], emb)
