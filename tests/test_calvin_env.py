"""The CALVIN environments: registration, API conformance, control, physics, A-D differences,
bad input."""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import susie_bench
from susie_bench.envs import calvin_env_id
from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.physics import PhysicsError
from susie_bench.envs.calvin.robot import FINGER_JOINTS
from susie_bench.envs.calvin.scene import STATIC_EYE, STATIC_LOOKAT
from susie_bench.envs.calvin.transforms import mat_to_euler

from conftest import drive_to, hold, scene_obs

gym.register_envs(susie_bench)
ENV_IDS = [calvin_env_id(s) for s in "ABCD"]


def test_make_with_module_prefix_in_fresh_interpreter():
    # gymnasium imports the module named before the colon; MUJOCO_GL unset must still render.
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('susie_bench:susie_bench/CalvinD-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, *_ = env.step(env.action_space.sample())\n"
        "assert obs['rgb_static'].shape == (200, 200, 3) and obs['rgb_static'].std() > 10\n"
    )
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    subprocess.run([sys.executable, "-c", code], check=True, env=environ, timeout=120)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_env_checkers(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    env.close()


def test_observation_layout_and_spaces():
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="rgbd", static_size=(120, 160), gripper_size=64)
    obs, info = env.reset(seed=3)
    assert obs["rgb_static"].shape == (120, 160, 3) and obs["rgb_static"].dtype == np.uint8
    assert obs["rgb_gripper"].shape == (64, 64, 3)
    assert obs["depth_static"].shape == (120, 160) and obs["depth_static"].dtype == np.float32
    assert obs in env.observation_space
    robot_obs = obs["robot_obs"]
    np.testing.assert_allclose(robot_obs[:3], [0.026, -0.231, 0.571], atol=2e-3)  # neutral TCP
    np.testing.assert_allclose(robot_obs[3:6], [3.090, -0.029, 1.500], atol=2e-3)
    assert robot_obs[6] == pytest.approx(0.08) and robot_obs[14] == 1.0
    # blocks are always red, blue, pink in scene_obs
    for i, block in enumerate(L.BLOCK_NAMES):
        np.testing.assert_allclose(obs["scene_obs"][6 + 6 * i: 9 + 6 * i], info["blocks"][block]["pos"])
    env.close()


def test_depth_is_metric():
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="rgbd")
    obs, _ = env.reset(seed=0)
    # The static camera's central ray is its view axis; it meets the desk top (z = 0.44).
    axis = (STATIC_LOOKAT - STATIC_EYE) / np.linalg.norm(STATIC_LOOKAT - STATIC_EYE)
    expected = (L.TABLE_TOP_Z - STATIC_EYE[2]) / axis[2]
    centre = obs["depth_static"][99:101, 99:101].mean()
    assert centre == pytest.approx(expected, abs=0.01)
    env.close()


def test_state_mode_renders_nothing(state_env):
    obs, _ = state_env.reset(seed=0)
    obs, *_ = state_env.step(np.zeros(7))
    assert set(obs) == {"robot_obs", "scene_obs"}
    assert state_env._renderer is None  # not even a GL context


def test_async_vector_env_with_cameras():
    envs = gym.make_vec("susie_bench/CalvinD-v0", num_envs=2, vectorization_mode="async",
                        vector_kwargs={"context": "spawn"})
    obs, info = envs.reset(seed=0)
    assert obs["rgb_static"].shape == (2, 200, 200, 3)
    obs, *_ = envs.step(np.zeros((2, 7)))
    assert obs["rgb_static"].std() > 10
    assert not np.array_equal(obs["scene_obs"][0], obs["scene_obs"][1])  # seeds 0 and 1
    envs.close()


def _render_in_forked_child(queue):
    try:
        env = gym.make("susie_bench/CalvinD-v0")
        env.reset(seed=0)
        queue.put("rendered")
    except RuntimeError as err:
        queue.put(str(err))


def test_rendering_after_fork_fails_loudly_instead_of_hanging():
    import multiprocessing

    env = gym.make("susie_bench/CalvinD-v0")
    env.reset(seed=0)  # this process now owns an OpenGL context
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_render_in_forked_child, args=(queue,))
    child.start()
    message = queue.get(timeout=60)
    child.join(timeout=60)
    assert "spawn" in message
    env.close()


def test_render_rgb_array():
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="state", render_mode="rgb_array", render_size=96)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (96, 96, 3) and frame.std() > 10
    env.close()


def test_same_seed_same_actions_same_observations():
    rollouts = []
    for _ in range(2):
        env = gym.make("susie_bench/CalvinB-v0")
        obs, _ = env.reset(seed=7)
        rng = np.random.default_rng(0)
        trace = [obs]
        for _ in range(15):
            obs, *_ = env.step(rng.uniform(-1, 1, 7))
            trace.append(obs)
        rollouts.append(trace)
        env.close()
    for a, b in zip(*rollouts, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


def test_different_seeds_give_different_starts(state_env):
    a, _ = state_env.reset(seed=0)
    b, _ = state_env.reset(seed=1)
    assert not np.allclose(a["scene_obs"], b["scene_obs"])


def test_state_round_trip(state_env):
    obs, _ = state_env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(20):
        obs, *_ = state_env.step(rng.uniform(-1, 1, 7))
    restored, _ = state_env.reset(options={"robot_obs": obs["robot_obs"], "scene_obs": obs["scene_obs"]})
    np.testing.assert_allclose(restored["robot_obs"], obs["robot_obs"], atol=1e-9)
    np.testing.assert_allclose(restored["scene_obs"], obs["scene_obs"], atol=1e-9)


def test_relative_x_steps_move_tcp_two_centimetres_each(state_env):
    obs, _ = state_env.reset(seed=0)
    start = obs["robot_obs"][:3].copy()
    n = 10
    for _ in range(n):
        obs, *_ = state_env.step(np.array([1, 0, 0, 0, 0, 0, 1.0]))
    obs, _ = hold(state_env, 1.0, 5)  # let the servos catch up with the commanded pose
    moved = obs["robot_obs"][:3] - start
    assert moved[0] == pytest.approx(0.02 * n, rel=0.03)
    assert np.abs(moved[1:]).max() < 2e-3


def test_relative_yaw_steps_rotate_about_world_z(state_env):
    obs, _ = state_env.reset(seed=0)
    yaw0 = obs["robot_obs"][5]
    for _ in range(6):
        state_env.step(np.array([0, 0, 0, 0, 0, 1.0, 1.0]))
    obs, _ = hold(state_env, 1.0, 5)
    assert obs["robot_obs"][5] - yaw0 == pytest.approx(0.3, abs=0.01)


def test_actions_are_clipped_to_unit_box(state_env):
    state_env.reset(seed=0)
    obs_clipped, *_ = state_env.step(np.array([5, 0, 0, 0, 0, 0, 1.0]))
    state_env.reset(seed=0)
    obs_unit, *_ = state_env.step(np.array([1, 0, 0, 0, 0, 0, 1.0]))
    np.testing.assert_array_equal(obs_clipped["robot_obs"], obs_unit["robot_obs"])


def test_absolute_actions_reach_target():
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="state", action_mode="absolute").unwrapped
    obs, _ = env.reset(seed=0)
    target = np.array([0.10, -0.15, 0.55, *obs["robot_obs"][3:6], 1.0])
    for _ in range(40):
        obs, *_ = env.step(target)
    np.testing.assert_allclose(obs["robot_obs"][:3], target[:3], atol=3e-3)


def test_grasp_lift_and_hold_without_slip(state_env):
    obs, info = state_env.reset(options={"scene_obs": scene_obs(red=(0.10, -0.10))})
    obs, _ = drive_to(state_env, obs, [0.10, -0.10, 0.55], 1.0)
    obs, _ = drive_to(state_env, obs, [0.10, -0.10, 0.465], 1.0)
    obs, _ = hold(state_env, -1.0, 15)
    obs, info = drive_to(state_env, obs, [0.10, -0.10, 0.565], -1.0)
    obs, info = hold(state_env, -1.0, 30)  # let the arm and the block settle
    assert info["contacts"]["red_block"] == ("robot",)
    assert info["robot_contacts"] == ("red_block",)
    assert obs["scene_obs"][8] - L.BLOCK_REST_Z > 0.09  # lifted about 0.1 m
    offset = obs["scene_obs"][6:9] - obs["robot_obs"][:3]
    obs, info = hold(state_env, -1.0, 150)  # 5 s at 30 Hz
    assert info["contacts"]["red_block"] == ("robot",)
    assert np.linalg.norm(obs["scene_obs"][6:9] - obs["robot_obs"][:3] - offset) < 1e-3


def _hand_frame_offset(env, obs, block_pos):
    """Where the block sits relative to the TCP, in the hand's frame."""
    return env.data.site("tcp").xmat.reshape(3, 3).T @ (np.asarray(block_pos) - obs["robot_obs"][:3])


def test_held_block_stays_put_through_full_speed_moves_and_turns(state_env):
    """Full-rate actions (2 cm and 0.05 rad a step) must not shake a held cube loose or make it
    walk along the pads: the servos' set points are filtered, the fingers geared together."""
    obs, info = state_env.reset(options={"scene_obs": scene_obs(red=(0.25, -0.05), blue=(0.0, -0.10))})
    obs, _ = drive_to(state_env, obs, [0.0, -0.10, 0.55], 1.0)
    obs, _ = drive_to(state_env, obs, [0.0, -0.10, 0.465], 1.0)
    obs, _ = hold(state_env, -1.0, 15)
    obs, _ = drive_to(state_env, obs, [0.0, -0.10, 0.55], -1.0)
    before = _hand_frame_offset(state_env, obs, obs["scene_obs"][12:15])
    yaw = obs["robot_obs"][5]
    for action in [[1, 0, 0, 0, 0, 1], [-1, 0, 0, 0, 0, 1], [0, -1, 0, 0, 0, 1], [0, 1, 0, 0, 0, -1]]:
        for _ in range(10):
            obs, _, _, _, info = state_env.step(np.array([*action, -1.0], dtype=float))
    obs, _, _, _, info = state_env.step(np.array([0, 0, 0, 0, 0, 1.0, -1.0]))
    for _ in range(20):  # and on, a quarter turn and more
        obs, _, _, _, info = state_env.step(np.array([0, 0, 0, 0, 0, 1.0, -1.0]))
    obs, info = hold(state_env, -1.0, 10)
    assert abs(np.angle(np.exp(1j * (obs["robot_obs"][5] - yaw)))) > 1.2
    assert info["contacts"]["blue_block"] == ("robot",)
    after = _hand_frame_offset(state_env, obs, obs["scene_obs"][12:15])
    assert np.linalg.norm(after - before) < 3e-3, (before, after)
    fingers = [state_env.data.joint(name).qpos[0] for name in FINGER_JOINTS]
    assert abs(fingers[0] - fingers[1]) < 3e-4


def test_button_toggles_led_on_each_press(state_env):
    obs, info = state_env.reset(options={"scene_obs": scene_obs()})
    assert info["lights"]["led"] == 0
    x, y = state_env.layout.button_x, L.BUTTON_Y
    for expected_led in (1, 0):
        obs, _ = drive_to(state_env, obs, [x, y, 0.53], -1.0)
        obs, info = drive_to(state_env, obs, [x, y, 0.455], -1.0, max_steps=30)
        assert info["joints"]["button"] > 0.01
        assert info["lights"]["led"] == expected_led
        obs, info = drive_to(state_env, obs, [x, y, 0.53], -1.0)
        assert info["joints"]["button"] < 1e-3  # sprang back
        assert info["lights"]["led"] == expected_led


def test_reset_with_led_on_needs_one_press_to_turn_off(state_env):
    for button in (0.0, 0.02):  # released or held down at reset: never counts as a press
        obs, info = state_env.reset(options={"scene_obs": scene_obs(led=1, button=button)})
        assert info["lights"]["led"] == 1
        obs, info = hold(state_env, -1.0, 10)
        assert info["lights"]["led"] == 1 and info["joints"]["button"] < 1e-3
    x, y = state_env.layout.button_x, L.BUTTON_Y
    obs, _ = drive_to(state_env, obs, [x, y, 0.53], -1.0)
    obs, info = drive_to(state_env, obs, [x, y, 0.455], -1.0, max_steps=30)
    assert info["lights"]["led"] == 0


def test_switch_drives_lightbulb_and_stays_where_left(state_env):
    obs, info = state_env.reset(options={"scene_obs": scene_obs(switch=0.06)})
    assert info["lights"]["lightbulb"] == 1
    obs, info = hold(state_env, 1.0, 30)
    assert info["joints"]["switch"] == pytest.approx(0.06, abs=1e-3)
    # press the bar's top face down the slope with the closed fingertips (0.015 m below the TCP)
    # (from 0.06: higher up, the bar is at the edge of the arm's reach)
    up = np.array(L.SLOPE_UP[1:])
    top_face = (np.array(L.SWITCH_ORIGIN_YZ) + np.mean(L.SWITCH_BAR_OUT) * np.array(L.SLOPE_OUT[1:])
                - L.SWITCH_BAR_ALONG[0] * up + 0.06 * up)
    x, (y, z) = state_env.layout.switch_x, top_face + np.array([0.0, 0.018])
    obs, _ = drive_to(state_env, obs, [x, -0.05, z + 0.01], -1.0, max_steps=150)
    obs, _ = drive_to(state_env, obs, [x, y, z], -1.0)
    obs, _ = drive_to(state_env, obs, [x, *(np.array([y, z]) - 0.05 * up)], -1.0, max_steps=120)
    obs, info = hold(state_env, 1.0, 10)
    assert 0.005 < info["joints"]["switch"] < 0.044 and info["lights"]["lightbulb"] == 0


def test_drawer_and_sliding_door_open_and_stay(state_env):
    obs, info = state_env.reset(options={"scene_obs": scene_obs()})
    # hook the closed fingers into the drawer handle's U and pull
    x, hook_y = state_env.layout.drawer_x, L.DESK_Y[0] - 0.033
    obs, _ = drive_to(state_env, obs, [x, hook_y, 0.50], -1.0)
    obs, _ = drive_to(state_env, obs, [x, hook_y, 0.366], -1.0)
    # (targets the hand can reach: CALVIN's commanded pose runs on if it cannot)
    obs, _ = drive_to(state_env, obs, [x, hook_y - 0.23, 0.366], -1.0)
    obs, _ = drive_to(state_env, obs, [x, hook_y - 0.23, 0.50], -1.0)
    obs, info = hold(state_env, -1.0, 20)
    assert info["joints"]["drawer"] > 0.2

    # push the door's handle sideways, high on its loop
    handle_x = state_env.layout.door_handle_x(0.0)
    obs, _ = drive_to(state_env, obs, [handle_x + 0.045, -0.06, 0.60], -1.0)
    obs, _ = drive_to(state_env, obs, [handle_x + 0.045, 0.016, 0.578], -1.0)
    obs, _ = drive_to(state_env, obs, [handle_x - 0.2, 0.016, 0.578], -1.0, max_steps=120)
    obs, info = hold(state_env, -1.0, 20)
    assert info["joints"]["slider"] > 0.2


@pytest.mark.parametrize("scene", "ABCD")
def test_random_reset_follows_the_scene_spawn_regions(scene):
    env = gym.make(calvin_env_id(scene), obs_mode="state").unwrapped
    lay = L.SCENES[scene]
    for seed in range(15):
        obs, info = env.reset(seed=seed)
        for i, block in enumerate(L.BLOCK_NAMES):
            x, y = obs["scene_obs"][6 + 6 * i: 8 + 6 * i]
            contacts = info["contacts"][block]
            assert contacts in (("table",), ("slider",)), contacts
            if contacts == ("table",):
                assert lay.table_spawn_x[0] <= x <= lay.table_spawn_x[1]
                assert L.TABLE_SPAWN_Y[0] <= y <= L.TABLE_SPAWN_Y[1]
            else:
                in_left = lay.slider_left_spawn_x[0] <= x <= lay.slider_left_spawn_x[1]
                in_right = lay.slider_right_spawn_x[0] <= x <= lay.slider_right_spawn_x[1]
                assert in_left or in_right
                assert L.SLIDER_SPAWN_Y[0] <= y <= L.SLIDER_SPAWN_Y[1]
    env.close()


def _desk_texture_mean(model: mujoco.MjModel, name: str) -> np.ndarray:
    tex = model.texture(f"{name}_texture")
    data = model.tex_data[tex.adr[0]: tex.adr[0] + tex.width[0] * tex.height[0] * 3]
    return data.reshape(tex.height[0], tex.width[0], 3)


def test_scenes_differ_as_calvin_specifies():
    models = {s: gym.make(calvin_env_id(s), obs_mode="state").unwrapped.model for s in "ABCD"}
    for s, m in models.items():
        lay = L.SCENES[s]
        assert m.body("button").pos[0] == pytest.approx(lay.button_x)
        assert m.body("switch").pos[0] == pytest.approx(lay.switch_x)
        assert m.body("drawer").pos[0] == pytest.approx(lay.drawer_x)
        assert m.body("sliding_door").pos[0] == pytest.approx(lay.door_origin_x)
        assert m.joint("sliding_door").range[1] == pytest.approx(lay.slider_travel)
        for block in L.BLOCK_NAMES:
            np.testing.assert_allclose(2 * m.geom(block).size, L.BLOCK_SIZES[lay.block_sizes[block]])
    # red is middle/small/big/middle in A/B/C/D; blue big/big/small/small
    assert [L.SCENES[s].block_sizes["red_block"] for s in "ABCD"] == ["middle", "small", "big", "middle"]
    # wood: four different desk tones; grain along y (B, C) varies across the texture's columns,
    # along x (A, D) across its rows
    textures = {s: _desk_texture_mean(m, "desk_wood").astype(float) for s, m in models.items()}
    tones = [textures[s].mean(axis=(0, 1)) for s in "ABCD"]
    assert min(np.linalg.norm(a - b) for i, a in enumerate(tones) for b in tones[i + 1:]) > 10
    for s, tex in textures.items():
        across_columns = np.abs(np.diff(tex.mean(axis=(0, 2)))).mean()
        across_rows = np.abs(np.diff(tex.mean(axis=(1, 2)))).mean()
        assert (across_columns > across_rows) == L.SCENES[s].desk_wood.along_y, s
    # C's drawer and door are walnut like A's, not C's honey-oak desk
    np.testing.assert_array_equal(
        _desk_texture_mean(models["A"], "furniture_wood").mean(axis=(0, 1)).round(),
        _desk_texture_mean(models["C"], "furniture_wood").mean(axis=(0, 1)).round(),
    )


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(6), "shape"),
        (np.zeros((7, 1)), "shape"),
        (np.array([np.nan, 0, 0, 0, 0, 0, 1]), "NaN or inf"),
        (np.array([0, np.inf, 0, 0, 0, 0, 1]), "NaN or inf"),
    ],
)
def test_bad_actions_raise(state_env, action, message):
    state_env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        state_env.step(action)


def test_bad_reset_options_raise(state_env):
    with pytest.raises(ValueError, match="unknown reset option"):
        state_env.reset(options={"robotobs": np.zeros(15)})
    with pytest.raises(ValueError, match="shape"):
        state_env.reset(options={"scene_obs": np.zeros(23)})
    with pytest.raises(ValueError, match="contradicts the switch"):
        bad = scene_obs()
        bad[4] = 1.0
        state_env.reset(options={"scene_obs": bad})
    with pytest.raises(ValueError, match="outside"):
        state_env.reset(options={"scene_obs": scene_obs(drawer=0.5)})


def _neutral_tcp_robot_obs(env):
    obs, _ = env.reset(seed=0)
    return obs["robot_obs"].copy()


@pytest.mark.parametrize(
    "field, change, message",
    [
        ("scene_obs", lambda s, r: s.__setitem__(slice(6, 9), (10.0, 10.0, 10.0)),
         r"scene_obs\[6:9\] \(red_block position\).*outside the workspace box x in \[-0.74, 0.74\]"),
        ("scene_obs", lambda s, r: s.__setitem__(14, -0.01),
         r"scene_obs\[12:15\] \(blue_block position\).*z in \[0.00, 1.00\]"),
        # the red block's centre at the desk top: half of it inside the desk
        ("scene_obs", lambda s, r: s.__setitem__(8, L.TABLE_TOP_Z),
         r"scene_obs\[6:9\] \(red_block position\) puts it 20.\d mm deep into the desk or cabinet \(table\); "
         r"at most 10 mm"),
        # pink 2 cm into blue
        ("scene_obs", lambda s, r: s.__setitem__(slice(18, 21), s[12:15] + (0.02, 0.0, 0.0)),
         r"scene_obs\[(12:15|18:21)\] \((blue|pink)_block position\) puts it \d+\.\d mm deep into (pink|blue)_block; at most 10 mm"),
        # a block 10 cm above the TCP: inside the hand
        ("scene_obs", lambda s, r: s.__setitem__(slice(6, 9), r[0:3] + (0.0, 0.0, 0.10)),
         r"scene_obs\[6:9\] \(red_block position\).*into the robot \(robot_obs\); at most 15 mm"),
        ("robot_obs", lambda s, r: r.__setitem__(0, r[0] + 0.02),
         r"robot_obs\[0:3\] TCP position .* 0.0200 m from the joints' forward kinematics .*allowed 0.01 m"),
        ("robot_obs", lambda s, r: r.__setitem__(5, r[5] + 0.1),
         r"robot_obs\[3:6\] TCP orientation .* 0.1000 rad from the joints' forward kinematics .*allowed 0.05 rad"),
        ("robot_obs", lambda s, r: r.__setitem__(7, 5.0), r"robot_obs\[7:14\] joint angles .* outside the Panda's limits"),
        ("robot_obs", lambda s, r: r.__setitem__(6, 0.2), r"robot_obs\[6\] gripper width 0.2 outside \[0, 0.08"),
        ("scene_obs", lambda s, r: s.__setitem__(4, 1.0), r"scene_obs\[4\] \(lightbulb 1.0\) contradicts the switch"),
        ("scene_obs", lambda s, r: s.__setitem__(1, 0.5), r"scene_obs\[1\] \(drawer\) = 0.5 outside \[0, 0.22\]"),
    ],
)
def test_bad_reset_states_raise_naming_the_field(state_env, field, change, message):
    robot_obs, scene = _neutral_tcp_robot_obs(state_env), scene_obs()
    state_env.reset(options={"robot_obs": robot_obs, "scene_obs": scene})  # valid as it stands
    change(scene, robot_obs)
    with pytest.raises(ValueError, match=message):
        state_env.reset(options={"robot_obs": robot_obs, "scene_obs": scene})


def test_tcp_within_tolerance_and_equivalent_euler_angles_pass(state_env):
    robot_obs = _neutral_tcp_robot_obs(state_env)
    near = robot_obs.copy()
    near[0:3] += 0.005  # 8.7 mm
    near[3:6] += (0.02, -0.02, 0.02)
    state_env.reset(options={"robot_obs": near})
    # the same rotation written with other euler angles
    roll, pitch, yaw = robot_obs[3:6]
    other = robot_obs.copy()
    other[3:6] = (roll - np.pi, np.pi - pitch, yaw + np.pi)
    obs, _ = state_env.reset(options={"robot_obs": other})
    np.testing.assert_allclose(obs["robot_obs"], robot_obs, atol=1e-9)


def test_one_reset_option_alone_keeps_the_other_default(state_env):
    neutral, seeded = _neutral_tcp_robot_obs(state_env), state_env.reset(seed=5)[0]
    obs, _ = state_env.reset(seed=5, options={"scene_obs": scene_obs()})
    np.testing.assert_allclose(obs["robot_obs"], neutral, atol=1e-12)
    np.testing.assert_allclose(obs["scene_obs"][6:], scene_obs()[6:], atol=1e-12)
    moved = neutral.copy()
    moved[7:14] = neutral[7:14] + 0.1
    pos, mat = state_env._controller.forward(moved[7:14])
    moved[0:3], moved[3:6] = pos, mat_to_euler(mat)
    obs, _ = state_env.reset(seed=5, options={"robot_obs": moved})
    np.testing.assert_allclose(obs["robot_obs"][7:14], moved[7:14], atol=1e-12)
    np.testing.assert_allclose(obs["scene_obs"][6:], seeded["scene_obs"][6:], atol=1e-12)


@pytest.mark.parametrize("scene", ["A", "B", "C", "D"])
def test_calvin_starts_and_random_resets_pass_validation(scene):
    from susie_bench.tasks.calvin import eval_sequences, initial_obs

    env = gym.make(f"susie_bench/Calvin{scene}-v0", obs_mode="state").unwrapped
    for i, (state, _) in enumerate(eval_sequences(50)):
        env.reset(options=initial_obs(state, scene, np.random.default_rng(i)))
        obs, _ = env.reset(seed=i)
        env.reset(options=obs)  # an observation is a valid reset state
    env.close()


def test_bad_constructor_arguments_raise():
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make("susie_bench/CalvinD-v0", obs_mode="pixels")
    with pytest.raises(ValueError, match="action_mode"):
        gym.make("susie_bench/CalvinD-v0", action_mode="joint")
    with pytest.raises(ValueError, match="scene"):
        calvin_env_id("calvin-E")
    with pytest.raises(gym.error.Error):
        gym.make("susie_bench/CalvinE-v0")


def test_physics_blow_up_is_reported(state_env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the warning to MUJOCO_LOG.TXT in the cwd
    state_env.reset(seed=0)
    state_env.data.qvel[:] = 1e12  # what an exploding contact looks like to the integrator
    with pytest.raises(PhysicsError, match="unstable"):
        state_env.step(np.zeros(7))
