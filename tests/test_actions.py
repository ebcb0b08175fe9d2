"""Relative actions, arm lag and gripper timing match CALVIN's.

The reference numbers were measured in calvin_env (github mees/calvin_env, commit
797142c588c21e76717268b7b430958dbd13bf48, robot/robot.py; PyBullet 3.2.7, scene D) by replaying
30-step action sequences from CALVIN's evaluation start (NEUTRAL_ROBOT_OBS below).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import susie_bench  # noqa: F401
from susie_bench.envs.calvin.transforms import euler_to_mat, rotation_error

from conftest import scene_obs

# CALVIN's robot_obs at its evaluation start (TCP xyz, euler, width, 7 joints, gripper action).
NEUTRAL_ROBOT_OBS = np.array([
    0.02586889, -0.2313129, 0.5712808, 3.09045411, -0.02908596, 1.50013585, 0.07999963,
    -1.21779124, 1.03987629, 2.11978254, -2.34205014, -0.87015899, 1.64119093, 0.55344928, 1.0,
])
# calvin_env, +x at 0.5 for 30 steps: the TCP after the last step.
CALVIN_POS_X_FINAL = np.array([0.307461, -0.235495, 0.568227])
# calvin_env, one step's measured world rotation vector mid-sequence: +roll at 1.0, +pitch at
# 0.8, +yaw at 1.0 (roll turns about world +y here, pitch about world -x).
CALVIN_ROTVEC_STEP = {
    3: ([0.003642, 0.049818, 0.001421], 1.0),
    4: ([-0.039828, 0.002762, 0.000084], 0.8),
    5: ([-0.000007, -0.000006, 0.049978], 1.0),
}
# calvin_env gripper opening width after each of 10 close (-1) then 10 open (+1) steps.
CALVIN_WIDTHS = [0.08, 0.0344, 0.0148, 0.0064, 0.0027, 0.0012, 0.0005, 0.0002, 0.0001, 0.0, 0.0,
                 0.025, 0.0563, 0.0698, 0.0756, 0.0781, 0.0792, 0.0796, 0.0798, 0.0799, 0.08]


@pytest.fixture(scope="module")
def env():
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="state").unwrapped
    yield env
    env.close()


def _reset(env):
    obs, _ = env.reset(options={"robot_obs": NEUTRAL_ROBOT_OBS, "scene_obs": scene_obs()})
    return obs


def _mat(obs):
    return euler_to_mat(obs["robot_obs"][3:6])


@pytest.mark.parametrize("axis", [3, 4, 5])
def test_rotation_steps_turn_the_tcp_as_calvins(env, axis):
    expected, scale = CALVIN_ROTVEC_STEP[axis]
    _reset(env)
    action = np.zeros(7)
    action[axis], action[6] = scale, 1.0
    for _ in range(10):
        obs, *_ = env.step(action)
    before = _mat(obs)
    obs, *_ = env.step(action)
    step = rotation_error(_mat(obs), before)
    np.testing.assert_allclose(step, expected, atol=0.006)


def test_rotation_adds_to_the_commanded_euler_angles(env):
    _reset(env)
    start = env._target_euler.copy()
    for _ in range(30):
        env.step(np.array([0, 0, 0, 1.0, 0, 0, 1.0]))
    # calvin_env never wraps: the commanded roll goes 3.09 -> 4.59 rad
    np.testing.assert_allclose(env._target_euler - start, [1.5, 0, 0], atol=1e-9)


def test_thirty_x_steps_end_where_calvins_do(env):
    _reset(env)
    for _ in range(30):
        obs, *_ = env.step(np.array([0.5, 0, 0, 0, 0, 0, 1.0]))
    assert np.linalg.norm(obs["robot_obs"][:3] - CALVIN_POS_X_FINAL) < 0.01


def test_arm_lags_its_target_as_calvins(env):
    """CALVIN's TCP trails its commanded position by ~1 cm at 1 cm per step."""
    _reset(env)
    for _ in range(10):
        obs, *_ = env.step(np.array([0.5, 0, 0, 0, 0, 0, 1.0]))
    lag = np.linalg.norm(env._target_pos - obs["robot_obs"][:3])
    assert 0.008 < lag < 0.013


def test_gripper_timing_as_calvins(env):
    obs = _reset(env)
    widths = [obs["robot_obs"][6]]
    for gripper in [-1.0] * 10 + [1.0] * 10:
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, gripper]))
        widths.append(obs["robot_obs"][6])
    np.testing.assert_allclose(widths, CALVIN_WIDTHS, atol=0.005)
    assert widths[3] < 0.01 and widths[14] > 0.07


def test_commanded_pose_is_not_leashed_by_default(env):
    """Pushing down into the desk: the commanded position keeps going, as in CALVIN."""
    _reset(env)
    for _ in range(40):
        obs, _, _, _, info = env.step(np.array([0, 0, -1.0, 0, 0, 0, -1.0]))
    assert info["robot_contacts"]  # the hand is on the desk
    assert env._target_pos[2] == pytest.approx(NEUTRAL_ROBOT_OBS[2] - 0.8, abs=1e-4)
    assert obs["robot_obs"][2] - env._target_pos[2] > 0.3


def test_target_leash_option_bounds_the_commanded_pose():
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="state", target_leash=(0.05, 0.3)).unwrapped
    env.reset(options={"robot_obs": NEUTRAL_ROBOT_OBS, "scene_obs": scene_obs()})
    for _ in range(40):
        obs, *_ = env.step(np.array([0, 0, -1.0, 0, 0, 1.0, -1.0]))
        tcp, tcp_mat = obs["robot_obs"][:3], _mat(obs)
        # the leash applies before the step; the TCP moves during it
        assert np.linalg.norm(env._target_pos - tcp) < 0.05 + 0.03
        assert np.linalg.norm(rotation_error(euler_to_mat(env._target_euler), tcp_mat)) < 0.3 + 0.06
    env.close()
    with pytest.raises(ValueError, match="target_leash"):
        gym.make("susie_bench/CalvinD-v0", obs_mode="state", target_leash=(0.05,))
