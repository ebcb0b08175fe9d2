"""The dm_env adapter: dm_env's own conformance tests, specs matching the gym spaces, episode ends."""

from __future__ import annotations

import unittest

import numpy as np
import pytest

dm_env = pytest.importorskip("dm_env")
from dm_env import specs, test_utils  # noqa: E402

from susie_bench.envs.dm import CalvinDmEnv  # noqa: E402

STEP_LIMIT = 5


class CalvinDmEnvConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return CalvinDmEnv("D", seed=0, max_episode_steps=STEP_LIMIT, obs_mode="state")

    def make_action_sequence(self):
        for _ in range(2 * STEP_LIMIT + 3):  # crosses two episode ends
            yield self.make_action()


def test_specs_match_the_gym_spaces():
    env = CalvinDmEnv("B", seed=0, obs_mode="rgbd", static_size=32, gripper_size=24)
    obs_spec = env.observation_spec()
    space = env.gym_env.observation_space
    assert set(obs_spec) == set(space.spaces)
    for key, spec in obs_spec.items():
        assert spec.shape == space[key].shape and spec.dtype == space[key].dtype and spec.name == key
    assert type(obs_spec["robot_obs"]) is specs.Array and type(obs_spec["scene_obs"]) is specs.Array
    assert isinstance(obs_spec["rgb_static"], specs.BoundedArray)
    assert np.all(obs_spec["rgb_static"].minimum == 0) and np.all(obs_spec["rgb_static"].maximum == 255)
    assert np.all(obs_spec["depth_gripper"].minimum == 0) and np.all(np.isinf(obs_spec["depth_gripper"].maximum))
    action = env.action_spec()
    assert isinstance(action, specs.BoundedArray) and action.shape == (7,) and action.dtype == np.float32
    assert np.all(action.minimum == -1) and np.all(action.maximum == 1)
    timestep = env.reset()
    for key, spec in obs_spec.items():
        spec.validate(timestep.observation[key])
    env.close()


def test_last_at_the_step_limit_with_discount_one_and_seeded_resets():
    env = CalvinDmEnv("D", seed=3, max_episode_steps=3, obs_mode="state")
    first = env.reset()
    assert first.first() and first.reward is None and first.discount is None
    steps = [env.step(np.zeros(7, np.float32)) for _ in range(3)]
    assert [s.step_type for s in steps] == [dm_env.StepType.MID, dm_env.StepType.MID, dm_env.StepType.LAST]
    assert all(s.discount == 1.0 and s.reward == 0.0 for s in steps)
    assert env.step(np.zeros(7, np.float32)).first()  # a step after LAST starts the next episode
    again = CalvinDmEnv("D", seed=3, obs_mode="state")
    np.testing.assert_array_equal(again.reset().observation["scene_obs"], first.observation["scene_obs"])
    env.close()
    again.close()
