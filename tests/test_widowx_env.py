"""The WidowX scenes: kinematics, Cartesian control, grasping, exact reset, camera, registration,
bad input."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import susie_bench
from susie_bench.envs import WIDOWX_ENV_IDS, widowx_env_id
from susie_bench.envs.calvin.transforms import euler_to_mat, rotation_error
from susie_bench.envs.widowx import placement, robot
from susie_bench.envs.widowx.env import ACTION_HIGH, LEASH, WidowXEnv
from susie_bench.envs.widowx.scene import CAMERA_FOVY_DEG, SCENE_B, TABLETOP_CAMERA

gym.register_envs(susie_bench)

# The Interbotix wx250s chain as published (offset from the previous joint, axis), then the
# end effector 0.043 + 0.0055 m along the last joint's x: written out here, not read from the
# package, so the test checks the model against the table.
WX250S_CHAIN = (
    ((0.0, 0.0, 0.072), "z"), ((0.0, 0.0, 0.03865), "y"), ((0.04975, 0.0, 0.25), "y"),
    ((0.175, 0.0, 0.0), "x"), ((0.075, 0.0, 0.0), "y"), ((0.065, 0.0, 0.0), "x"),
)
EE_FROM_WRIST_ROTATE = np.array([0.043 + 0.0055, 0.0, 0.0])
SIMPLERENV_HOME = np.array([-0.0184, 0.0399, 0.2224, -0.0046, 1.3652, 0.0015])


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def chain_fk(q) -> tuple[np.ndarray, np.ndarray]:
    pos, mat = np.zeros(3), np.eye(3)
    for (offset, axis), angle in zip(WX250S_CHAIN, q):
        pos = pos + mat @ np.array(offset)
        mat = mat @ _rot(axis, angle)
    return pos + mat @ EE_FROM_WRIST_ROTATE, mat


@pytest.fixture(scope="module")
def env_b():
    env = WidowXEnv("B", obs_mode="state")
    yield env
    env.close()


def _layout_b(pepper_xy=(0.30, -0.10)):
    return {
        "bell_pepper": placement.resting("bell_pepper", *pepper_xy, 0.0, 0.0),
        "orange_pot": placement.resting("orange_pot", 0.30, 0.16, 0.0, 0.0),
        "ceramic_bowl": placement.resting("ceramic_bowl", 0.20, -0.32, 0.0, 0.0),
        "sponge": placement.resting("sponge", 0.50, 0.20, 0.0, 0.0),
        "cup": placement.resting("cup", 0.50, -0.20, 0.0, 0.0),
        "banana": placement.resting("banana", 0.15, 0.32, 0.0, 0.0),
    }


def _drive(env, info, pinch_target, gripper, steps=20, tol=0.002):
    """Move the pinch point toward ``pinch_target`` with position actions (a P controller)."""
    for _ in range(steps):
        err = np.asarray(pinch_target) - info["robot"]["pinch_pos"]
        if np.abs(err).max() < tol:
            break
        _, _, _, _, info = env.step(np.r_[np.clip(err, -0.03, 0.03), 0, 0, 0, gripper])
    return info


def test_home_pose_forward_kinematics_matches_the_published_chain(env_b):
    assert np.array_equal(robot.HOME_JOINTS, SIMPLERENV_HOME)
    _, info = env_b.reset(seed=0)
    pos, mat = chain_fk(SIMPLERENV_HOME)
    np.testing.assert_allclose(info["robot"]["ee_pos"], pos, atol=1e-3)
    np.testing.assert_allclose(info["robot"]["joints"], SIMPLERENV_HOME, atol=1e-3)  # the servos hold home
    rng = np.random.default_rng(0)
    for q in rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, (5, 6)):
        model_pos, model_mat = env_b._controller.forward(q)
        chain_pos, chain_mat = chain_fk(q)
        np.testing.assert_allclose(model_pos, chain_pos, atol=1e-6)
        np.testing.assert_allclose(model_mat, chain_mat, atol=1e-6)


def test_ik_tracks_cartesian_deltas(env_b):
    obs, info = env_b.reset(seed=1)
    start_pos, start_quat = info["robot"]["ee_pos"].copy(), info["robot"]["ee_quat"].copy()
    for _ in range(5):  # 5 x 2 cm forward
        obs, _, _, _, info = env_b.step(np.r_[0.02, 0, 0, 0, 0, 0, 1])
    np.testing.assert_allclose(info["robot"]["ee_pos"] - start_pos, [0.10, 0, 0], atol=3e-3)
    mid_pos = info["robot"]["ee_pos"].copy()
    for _ in range(3):  # 3 x 0.1 rad of yaw about the world z axis through the end effector
        obs, _, _, _, info = env_b.step(np.r_[0, 0, 0, 0, 0, 0.1, 1])
    np.testing.assert_allclose(info["robot"]["ee_pos"], mid_pos, atol=3e-3)
    start = np.empty(9)
    mujoco.mju_quat2Mat(start, start_quat)
    expected = euler_to_mat(np.array([0, 0, 0.3])) @ start.reshape(3, 3)
    now = np.empty(9)
    mujoco.mju_quat2Mat(now, info["robot"]["ee_quat"])
    assert np.linalg.norm(rotation_error(expected, now.reshape(3, 3))) < 0.02
    # robot_obs reports the same end-effector pose
    np.testing.assert_allclose(obs["robot_obs"][:3], info["robot"]["ee_pos"])


def test_actions_are_clipped_and_the_commanded_pose_is_leashed(env_b):
    _, info = env_b.reset(seed=2)
    start = info["robot"]["ee_pos"].copy()
    _, _, _, _, info = env_b.step(np.r_[0.5, 0, 0, 0, 0, 0, 1])  # 50 cm asked, 5 cm allowed
    assert info["robot"]["ee_pos"][0] - start[0] == pytest.approx(ACTION_HIGH[0], abs=4e-3)
    for _ in range(8):  # push down into the table: the command stays near the hand
        _, _, _, _, info = env_b.step(np.r_[0, 0, -0.05, 0, 0, 0, 1])
    # (the leash holds when the command is set; the hand may then move back a little)
    lead = np.linalg.norm(info["robot"]["target_pos"] - info["robot"]["ee_pos"])
    assert lead <= LEASH[0] + 0.005
    assert info["robot"]["target_pos"][2] >= SCENE_B.workspace_low[2] - 1e-9


def test_gripper_lifts_and_holds_the_bell_pepper(env_b):
    _, info = env_b.reset(options={"layout": _layout_b()})
    pepper = info["objects"]["bell_pepper"]["pos"].copy()
    info = _drive(env_b, info, pepper + [0, 0, 0.12], 1.0)
    info = _drive(env_b, info, pepper + [0, 0, 0.012], 1.0)
    for _ in range(3):
        _, _, _, _, info = env_b.step(np.r_[0, 0, 0, 0, 0, 0, 0.0])
    assert info["grasped"]["bell_pepper"]
    assert info["robot"]["gripper_gap"] == pytest.approx(0.066, abs=1.5e-3)  # the pepper's width, barely squeezed
    offset = info["objects"]["bell_pepper"]["pos"] - info["robot"]["pinch_pos"]
    info = _drive(env_b, info, pepper + [0, 0, 0.16], 0.0)
    info = _drive(env_b, info, pepper + [0.08, 0.12, 0.16], 0.0)
    for _ in range(5):  # hold still, then turn the hand about the vertical
        _, _, _, _, info = env_b.step(np.r_[0, 0, 0, 0, 0, 0.2, 0.0])
    assert info["grasped"]["bell_pepper"]
    assert info["objects"]["bell_pepper"]["pos"][2] > pepper[2] + 0.13
    slip = info["objects"]["bell_pepper"]["pos"] - info["robot"]["pinch_pos"]
    assert abs(slip[2] - offset[2]) < 0.005  # it has not slid down the pads
    for _ in range(4):  # open: it drops back to the table
        _, _, _, _, info = env_b.step(np.r_[0, 0, 0, 0, 0, 0, 1.0])
    assert not info["grasped"]["bell_pepper"]
    assert info["objects"]["bell_pepper"]["pos"][2] < 0.05


def test_reset_to_a_state_repeats_what_followed_it_exactly(env_b):
    rng = np.random.default_rng(3)
    actions = rng.uniform(env_b.action_space.low, env_b.action_space.high, (10, 7))
    env_b.reset(seed=4)
    for a in actions[:5]:
        env_b.step(a)
    state = env_b.get_state()
    after = [env_b.step(a)[0] for a in actions[5:]]
    obs, _ = env_b.reset(options={"state": state})
    again = [env_b.step(a)[0] for a in actions[5:]]
    for first, second in zip(after, again):
        assert np.array_equal(first["robot_obs"], second["robot_obs"])
        assert np.array_equal(first["scene_obs"], second["scene_obs"])


def test_a_random_start_whose_objects_overlap_is_redrawn(env_b):
    """Seed 136 of scene B first draws the cup 4.1 mm into the orange pot's handle (footprints
    are bounding boxes; the handle overhangs): reset redraws instead of refusing its own draw."""
    from susie_bench.envs.widowx.env import MAX_PENETRATION

    rng = np.random.default_rng(136)
    first = placement.sample_layout(env_b.scene, rng)
    with pytest.raises(ValueError, match="cup.*deep into orange_pot"):
        env_b.reset(options={"layout": first})
    _, info = env_b.reset(seed=136)
    placed = {name: tuple(obj["pos"]) for name, obj in info["objects"].items()}
    assert placed["cup"] != pytest.approx(first["cup"][:3], abs=0.01)  # another draw
    d = env_b.data
    assert min(d.contact.dist[: d.ncon], default=0.0) >= -MAX_PENETRATION


def test_reset_with_a_layout_places_and_settles_the_objects(env_b):
    layout = _layout_b((0.33, -0.05))
    obs, info = env_b.reset(options={"layout": layout})
    for i, name in enumerate(SCENE_B.objects):
        pos = info["objects"][name]["pos"]
        np.testing.assert_allclose(pos[:2], layout[name][:2], atol=3e-3)
        assert np.abs(info["objects"][name]["lin_vel"]).max() < 0.02
        np.testing.assert_allclose(obs["scene_obs"][7 * i: 7 * i + 3], pos)
    assert info["contacts"]["bell_pepper"] == ("table",)
    np.testing.assert_allclose(info["robot"]["joints"], robot.HOME_JOINTS, atol=1e-3)


def test_random_resets_are_seeded(env_b):
    first = env_b.reset(seed=5)[0]["scene_obs"]
    other = env_b.reset(seed=6)[0]["scene_obs"]
    again = env_b.reset(seed=5)[0]["scene_obs"]
    assert np.array_equal(first, again) and not np.array_equal(first, other)


@pytest.mark.parametrize("scene", sorted(WIDOWX_ENV_IDS))
def test_registered_ids_make_envs_that_pass_gymnasiums_checker(scene):
    from gymnasium.utils.env_checker import check_env

    env_id = widowx_env_id(f"widowx-{scene}")
    assert env_id == WIDOWX_ENV_IDS[scene]
    env = gym.make(env_id, obs_mode="state")
    assert env.spec.max_episode_steps == 120
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_camera_image_is_bridges_view_at_the_asked_size():
    assert CAMERA_FOVY_DEG == pytest.approx(42.1, abs=0.05)
    env = gym.make("susie_bench/WidowXTabletopC-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    image = obs["rgb_static"]
    assert image.shape == (256, 256, 3) and image.dtype == np.uint8 and image.std() > 20
    assert obs in env.observation_space
    assert env.render().shape == (480, 640, 3)
    env.close()
    env = gym.make("susie_bench/WidowXTabletopC-v0", obs_mode="rgbd", image_size=(120, 160))
    clear_of_the_centre = {  # nothing where the optical axis meets the table, (0.33, 0.02)
        "toothpaste": placement.resting("toothpaste", 0.25, -0.2, 0.0, 0.0),
        "crayon": placement.resting("crayon", 0.45, -0.2, 0.0, 0.0),
        "spoon": placement.resting("spoon", 0.2, 0.0, 0.0, 0.0),
        "wooden_bowl": placement.resting("wooden_bowl", 0.31, 0.2, 0.0, 0.0),
    }
    obs, _ = env.reset(options={"layout": clear_of_the_centre})
    assert obs["rgb_static"].shape == (120, 160, 3) and obs["depth_static"].shape == (120, 160)
    # the optical axis meets the table (z = 0) where SimplerEnv's calibration puts it
    eye, forward = np.array(TABLETOP_CAMERA.eye), np.array(TABLETOP_CAMERA.forward)
    forward /= np.linalg.norm(forward)
    assert obs["depth_static"][59:61, 79:81].mean() == pytest.approx(-eye[2] / forward[2], abs=0.01)
    env.close()


def test_bad_input_is_refused_with_a_clear_error(env_b):
    env_b.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env_b.step(np.zeros(6))
    with pytest.raises(ValueError, match="NaN"):
        env_b.step(np.r_[np.nan, 0, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="unknown reset option"):
        env_b.reset(options={"robot_obs": np.zeros(14)})
    with pytest.raises(ValueError, match="not both"):
        env_b.reset(options={"layout": _layout_b(), "state": env_b.get_state()})
    layout = _layout_b()
    with pytest.raises(ValueError, match="missing"):
        env_b.reset(options={"layout": {k: v for k, v in layout.items() if k != "cup"}})
    with pytest.raises(ValueError, match="unknown object"):
        env_b.reset(options={"layout": {**layout, "eggplant": (0.3, 0, 0.03, 0)}})
    with pytest.raises(ValueError, match="outside scene B's box"):
        env_b.reset(options={"layout": {**layout, "cup": (0.3, 2.0, 0.05, 0)}})
    with pytest.raises(ValueError, match="4 finite numbers"):
        env_b.reset(options={"layout": {**layout, "cup": (0.3, 0.0, 0.05)}})
    with pytest.raises(ValueError, match="deep into"):  # the pepper inside the pot's wall
        env_b.reset(options={"layout": {**layout, "bell_pepper": placement.resting("bell_pepper", 0.30, 0.08, 0, 0)}})
    with pytest.raises(ValueError, match="state must have shape"):
        env_b.reset(options={"state": np.zeros(3)})
    with pytest.raises(ValueError, match="unknown WidowX scene"):
        WidowXEnv("D")
    with pytest.raises(ValueError, match="obs_mode"):
        WidowXEnv("A", obs_mode="pixels")
    with pytest.raises(ValueError, match="render_mode"):
        WidowXEnv("A", render_mode="human")
    with pytest.raises(ValueError, match="image size"):
        WidowXEnv("A", image_size=(0, 10))
