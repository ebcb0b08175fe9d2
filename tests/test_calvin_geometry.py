"""The four scenes' geometry against CALVIN's own: world bounding boxes of every part the cameras
see or the robot touches, at joint value 0 and at the joint's limit, and the joints' axes.

The boxes were measured from calvin_env (github mees/calvin_env, commit 797142c) as PyBullet
loads the ``calvin_table_{A,B,C,D}`` URDFs at global scale 0.8: world-frame extents of each
link's visual mesh. Matching within 1 cm is the target.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import susie_bench
from susie_bench.envs import calvin_env_id
from susie_bench.envs.calvin import furniture

gym.register_envs(susie_bench)
TOLERANCE = 0.01

# Parts common to the four scenes.
COMMON = {
    "desk top": [[-0.44, -0.18, 0.40], [0.44, 0.18, 0.44]],
    "cabinet": [[-0.44, 0.02, 0.44], [0.44, 0.18, 0.6479]],
}
# Per scene: part -> (box at joint value 0, box at the joint's upper limit or None).
SCENE_PARTS = {
    "A": {
        "drawer": ([[-0.12, -0.26, 0.30], [0.32, 0.06, 0.40]], [[-0.12, -0.48, 0.30], [0.32, -0.16, 0.40]]),
        "drawer handle": ([[-0.02, -0.26, 0.34], [0.22, -0.18, 0.38]], None),
        "door panel": ([[-0.10, 0.0027, 0.44], [0.18, 0.13, 0.6405]], [[-0.38, 0.0027, 0.44], [-0.10, 0.13, 0.6405]]),
        "door handle": ([[0.02, -0.0343, 0.476], [0.06, 0.0977, 0.6445]], None),
        "button": ([[-0.3119, -0.152, 0.46], [-0.2481, -0.088, 0.484]], [[-0.3119, -0.152, 0.44], [-0.2481, -0.088, 0.464]]),
        "button collar": ([[-0.32, -0.16, 0.44], [-0.24, -0.08, 0.46]], None),
        "switch bar": ([[0.24, 0.0015, 0.51], [0.36, 0.0348, 0.5477]], [[0.24, 0.0455, 0.5862], [0.36, 0.0788, 0.6239]]),
        "switch": ([[0.24, 0.0015, 0.488], [0.36, 0.0729, 0.5477]], None),
        "led": ([[-0.36, 0.14, 0.6478], [-0.20, 0.18, 0.6638]], None),
        "lightbulb": ([[0.272, 0.1321, 0.6478], [0.328, 0.1879, 0.6974]], None),
        "shelf plank": ([[-0.36, 0.02, 0.42], [0.16, 0.16, 0.44]], None),
    },
    "B": {
        "drawer": ([[-0.04, -0.26, 0.30], [0.40, 0.06, 0.40]], [[-0.04, -0.48, 0.30], [0.40, -0.16, 0.40]]),
        "drawer handle": ([[0.06, -0.26, 0.34], [0.30, -0.18, 0.38]], None),
        "door panel": ([[0.088, 0.0027, 0.44], [0.368, 0.13, 0.6405]], [[-0.216, 0.0027, 0.44], [0.064, 0.13, 0.6405]]),
        "door handle": ([[0.208, -0.0343, 0.476], [0.248, 0.0977, 0.6445]], None),
        "button": ([[0.2481, -0.152, 0.46], [0.3119, -0.088, 0.484]], [[0.2481, -0.152, 0.44], [0.3119, -0.088, 0.464]]),
        "button collar": ([[0.24, -0.16, 0.44], [0.32, -0.08, 0.46]], None),
        "switch bar": ([[-0.38, 0.0015, 0.51], [-0.26, 0.0348, 0.5477]], [[-0.38, 0.0455, 0.5862], [-0.26, 0.0788, 0.6239]]),
        "switch": ([[-0.38, 0.0015, 0.488], [-0.26, 0.0729, 0.5477]], None),
        "led": ([[0.20, 0.14, 0.6478], [0.36, 0.18, 0.6638]], None),
        "lightbulb": ([[-0.348, 0.1321, 0.6478], [-0.292, 0.1879, 0.6974]], None),
        "shelf plank": ([[-0.18, 0.02, 0.42], [0.34, 0.16, 0.44]], None),
    },
    "C": {
        "drawer": ([[-0.12, -0.26, 0.30], [0.32, 0.06, 0.40]], [[-0.12, -0.48, 0.30], [0.32, -0.16, 0.40]]),
        "drawer handle": ([[-0.02, -0.26, 0.34], [0.22, -0.18, 0.38]], None),
        "door panel": ([[0.06, 0.0027, 0.44], [0.34, 0.13, 0.6405]], [[-0.18, 0.0027, 0.44], [0.10, 0.13, 0.6405]]),
        "door handle": ([[0.18, -0.0343, 0.476], [0.22, 0.0977, 0.6445]], None),
        "button": ([[-0.1519, -0.152, 0.46], [-0.0881, -0.088, 0.484]], [[-0.1519, -0.152, 0.44], [-0.0881, -0.088, 0.464]]),
        "button collar": ([[-0.16, -0.16, 0.44], [-0.08, -0.08, 0.46]], None),
        "switch bar": ([[-0.38, 0.0015, 0.51], [-0.26, 0.0348, 0.5477]], [[-0.38, 0.0455, 0.5862], [-0.26, 0.0788, 0.6239]]),
        "switch": ([[-0.38, 0.0015, 0.488], [-0.26, 0.0729, 0.5477]], None),
        "led": ([[-0.20, 0.14, 0.6478], [-0.04, 0.18, 0.6638]], None),
        "lightbulb": ([[-0.348, 0.1321, 0.6478], [-0.292, 0.1879, 0.6974]], None),
        "shelf plank": ([[-0.18, 0.02, 0.42], [0.34, 0.16, 0.44]], None),
    },
    "D": {
        "drawer": ([[-0.04, -0.26, 0.30], [0.40, 0.06, 0.40]], [[-0.04, -0.48, 0.30], [0.40, -0.16, 0.40]]),
        "drawer handle": ([[0.06, -0.26, 0.34], [0.30, -0.18, 0.38]], None),
        "door panel": ([[-0.10, 0.0027, 0.44], [0.18, 0.13, 0.6405]], [[-0.38, 0.0027, 0.44], [-0.10, 0.13, 0.6405]]),
        "door handle": ([[0.02, -0.0343, 0.476], [0.06, 0.0977, 0.6445]], None),
        "button": ([[-0.1519, -0.152, 0.46], [-0.0881, -0.088, 0.484]], [[-0.1519, -0.152, 0.44], [-0.0881, -0.088, 0.464]]),
        "button collar": ([[-0.16, -0.16, 0.44], [-0.08, -0.08, 0.46]], None),
        "switch bar": ([[0.24, 0.0015, 0.51], [0.36, 0.0348, 0.5477]], [[0.24, 0.0455, 0.5862], [0.36, 0.0788, 0.6239]]),
        "switch": ([[0.24, 0.0015, 0.488], [0.36, 0.0729, 0.5477]], None),
        "led": ([[-0.20, 0.14, 0.6478], [-0.04, 0.18, 0.6638]], None),
        "lightbulb": ([[0.272, 0.1321, 0.6478], [0.328, 0.1879, 0.6974]], None),
        "shelf plank": ([[-0.36, 0.02, 0.42], [0.16, 0.16, 0.44]], None),
    },
}
# Part -> (how to pick its geoms by name, the joint that moves it).
PART_GEOMS = {
    "desk top": (lambda n: n in ("table/top", "table/top_back", "table/top_left", "table/top_right", "table/slab"),
                 None),
    "cabinet": (lambda n: n.startswith("table/solid_section") or n in ("table/back_wall", "table/top_plate"), None),
    "drawer": (lambda n: n.startswith(furniture.DRAWER_PREFIX), "drawer"),
    "drawer handle": (lambda n: n.startswith("drawer/handle"), "drawer"),
    "door panel": (lambda n: n == "door_panel", "sliding_door"),
    "door handle": (lambda n: n.startswith("door_handle"), "sliding_door"),
    "button": (lambda n: n == "button_cap", "button"),
    "button collar": (lambda n: n.startswith("table/button_collar"), None),
    "switch bar": (lambda n: n == "switch_bar", "switch"),
    "switch": (lambda n: n.startswith("switch_"), "switch"),
    "led": (lambda n: n == furniture.LED_GEOM, None),
    "lightbulb": (lambda n: n == furniture.LIGHTBULB_GEOM, None),
    "shelf plank": (lambda n: n == furniture.SLIDER_GEOM, None),
}
# CALVIN's joint axes (world frame) and ranges.
JOINT_AXES = {"drawer": (0, -1, 0), "sliding_door": (-1, 0, 0), "button": (0, 0, -1), "switch": (0, 0.5, 0.866)}
DOOR_TRAVEL = {"A": 0.28, "B": 0.304, "C": 0.24, "D": 0.28}


def _geom_aabb(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    """World-frame [[min], [max]] of one geom."""
    rot = data.geom_xmat[g].reshape(3, 3)
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        points = model.mesh_vert[start:start + count] @ rot.T + data.geom_xpos[g]
        return np.stack([points.min(axis=0), points.max(axis=0)])
    size = model.geom_size[g]
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        size = np.array([size[0], size[0], size[1]])
    half = np.abs(rot) @ size
    return np.stack([data.geom_xpos[g] - half, data.geom_xpos[g] + half])


def _part_aabb(model, data, part: str) -> np.ndarray:
    select = PART_GEOMS[part][0]
    boxes = [_geom_aabb(model, data, g) for g in range(model.ngeom) if select(model.geom(g).name)]
    assert boxes, f"no geom for {part}"
    return np.stack([np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)])


@pytest.fixture(scope="module", params="ABCD")
def scene_env(request):
    env = gym.make(calvin_env_id(request.param), obs_mode="state").unwrapped
    yield request.param, env
    env.close()


def test_parts_match_calvins_boxes(scene_env):
    scene, env = scene_env
    model, data = env.model, env.data
    expected = {**{part: (box, None) for part, box in COMMON.items()}, **SCENE_PARTS[scene]}
    for part, (at_zero, at_max) in expected.items():
        joint = PART_GEOMS[part][1]
        for value, box in ((0.0, at_zero), (None, at_max)):
            if box is None:
                continue
            mujoco.mj_resetData(model, data)
            if joint is not None:
                adr = model.joint(joint).qposadr[0]
                data.qpos[adr] = model.joint(joint).range[1] if value is None else value
            mujoco.mj_kinematics(model, data)
            np.testing.assert_allclose(_part_aabb(model, data, part), box, atol=TOLERANCE,
                                       err_msg=f"{scene}: {part} at {'max' if value is None else 0}")


def test_joints_move_as_calvins(scene_env):
    scene, env = scene_env
    model, data = env.model, env.data
    mujoco.mj_resetData(model, data)
    mujoco.mj_kinematics(model, data)
    for joint, axis in JOINT_AXES.items():
        j = model.joint(joint)
        world_axis = data.xmat[j.bodyid[0]].reshape(3, 3) @ j.axis
        np.testing.assert_allclose(world_axis, axis, atol=1e-3, err_msg=joint)
    assert model.joint("sliding_door").range[1] == pytest.approx(DOOR_TRAVEL[scene])
    assert model.joint("drawer").range[1] == pytest.approx(0.22)
    assert model.joint("switch").range[1] == pytest.approx(0.088)
    assert model.joint("button").range[1] == pytest.approx(0.02)


def test_gripper_camera_sits_on_calvins_mount():
    """At CALVIN's neutral pose calvin_env's gripper camera is at (0.0114, -0.3346, 0.7081),
    looking along (0.0702, 0.2911, -0.9541) with image-up (0.0546, 0.9539, 0.2951)."""
    env = gym.make(calvin_env_id("D"), obs_mode="state").unwrapped
    env.reset(seed=0)  # the neutral joints
    cam = env.model.camera("gripper_camera").id
    axes = env.data.cam_xmat[cam].reshape(3, 3)
    np.testing.assert_allclose(env.data.cam_xpos[cam], [0.0114, -0.3346, 0.7081], atol=1e-3)
    np.testing.assert_allclose(-axes[:, 2], [0.0702, 0.2911, -0.9541], atol=1e-3)  # MuJoCo looks along -z
    np.testing.assert_allclose(axes[:, 1], [0.0546, 0.9539, 0.2951], atol=1e-3)
    env.close()
