"""Composes a CALVIN scene (robot + furniture + blocks + cameras) into one MuJoCo model.

``build_spec(layout)`` returns the editable :class:`mujoco.MjSpec` (inspect it, ``to_xml()``
it, attach your own parts); :class:`CalvinModel` compiles it and resolves the ids that the env
reads every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from susie_bench.envs.calvin import furniture, geometry as L, robot
from susie_bench.envs.calvin.geometry import SceneLayout
from susie_bench.envs.calvin.transforms import camera_xyaxes

CONTROL_HZ = 30
PHYSICS_HZ = 240
SUBSTEPS = PHYSICS_HZ // CONTROL_HZ
STATIC_CAMERA = "static_camera"
# CALVIN's static camera: eye, look-at point and up vector; vertical field of view 10 deg.
STATIC_EYE = np.array([2.87146, -2.16660, 2.55516])
STATIC_LOOKAT = np.array([-0.02624, -0.03023, 0.39200])
STATIC_UP = np.array([0.40414, 0.22630, 0.88626])
TINYRENDERER_LIGHT = (-50.0, 30.0, 100.0)  # toward the light, PyBullet's default

# Contact labels reported in info["contacts"].
ROBOT_LABEL, FURNITURE_LABEL = "robot", "furniture"


def build_spec(scene: SceneLayout) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = f"calvin_{scene.name}"
    spec.compiler.degree = False  # every angle in this package is in radians
    opt = spec.option
    opt.timestep = 1.0 / PHYSICS_HZ
    opt.gravity = [0, 0, -9.8]
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Elliptic cones with a high friction-to-normal impedance ratio keep a pinched block from
    # creeping out of the gripper (pyramidal cones let it slip centimetres; impratio 10 still
    # lets it creep 0.2 mm/s; 50 holds it to a few micrometres per second).
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 50
    # (Solver iterations stay at MuJoCo's defaults: capping them lets a squeezed block's
    # unconverged contact forces inject energy and eject it from the gripper.)

    # Render settings chosen for software rendering (llvmpipe), measured in
    # benchmarks/render_settings.py: no shadow map and no multisampling (together ~40 ms a
    # frame at MuJoCo's defaults), and coarse tessellation of round primitives (halves the
    # remaining cost; at 200x200 px the facets are invisible).
    vis = spec.visual
    vis.quality.shadowsize = 0
    vis.quality.offsamples = 0
    vis.quality.numslices = 12
    vis.quality.numstacks = 4
    vis.quality.numquads = 1
    vis.global_.offwidth = 640
    vis.global_.offheight = 640
    # CALVIN renders with PyBullet's TinyRenderer: one white light from (-50, 30, 100) (z up),
    # ambient 0.6, diffuse 0.35, specular 0.05, no shadows. The same here, so a top face shows
    # ~0.94 x its colour and a face turned from the light 0.6 x, as in CALVIN's images.
    vis.headlight.active = 0
    vis.map.znear = 0.01
    light_dir = -np.array(TINYRENDERER_LIGHT) / np.linalg.norm(TINYRENDERER_LIGHT)
    spec.worldbody.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, 0, 3],
                             dir=list(light_dir), ambient=[0.6] * 3, diffuse=[0.35] * 3,
                             specular=[0.05] * 3, castshadow=False)
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, width=8, height=8,
                     rgb1=[1, 1, 1], rgb2=[1, 1, 1])  # CALVIN's white background

    desk_wood = furniture.add_wood_material(spec, "desk_wood", scene.desk_wood, seed=1)
    door_wood = furniture.add_wood_material(spec, "furniture_wood", scene.furniture_wood, seed=2)
    furniture.add_floor(spec)
    furniture.add_desk(spec, scene, desk_wood)
    furniture.add_drawer(spec, scene, door_wood)
    furniture.add_cabinet(spec, scene, desk_wood, door_wood)
    furniture.add_button(spec, scene)
    furniture.add_switch(spec, scene)
    furniture.add_blocks(spec, scene)
    robot.add_panda(spec, base_pos=L.ROBOT_BASE)
    (px, py), radius = L.ROBOT_PEDESTAL
    spec.worldbody.add_geom(  # CALVIN's white pedestal under the robot (visual only)
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[px, py, L.ROBOT_BASE[2] / 2],
        size=[radius, L.ROBOT_BASE[2] / 2, 0], rgba=[1, 1, 1, 1], **furniture.VISUAL,
    )
    spec.worldbody.add_camera(
        name=STATIC_CAMERA, pos=list(STATIC_EYE),
        xyaxes=camera_xyaxes(STATIC_EYE, STATIC_LOOKAT, STATIC_UP), fovy=10,
    )
    return spec


@dataclass
class CalvinModel:
    """A compiled scene plus the ids and address arrays the env needs every step."""

    scene: SceneLayout
    model: mujoco.MjModel

    def __post_init__(self) -> None:
        m = self.model
        jnt = lambda name: m.joint(name)  # noqa: E731
        self.arm_qpos = np.array([jnt(j).qposadr[0] for j in robot.ARM_JOINTS])
        self.arm_dof = np.array([jnt(j).dofadr[0] for j in robot.ARM_JOINTS])
        self.finger_qpos = np.array([jnt(j).qposadr[0] for j in robot.FINGER_JOINTS])
        self.arm_actuators = np.array([m.actuator(f"servo_{j}").id for j in robot.ARM_JOINTS])
        self.finger_actuators = np.array([m.actuator(f"servo_{j}").id for j in robot.FINGER_JOINTS])
        self.tcp_site = m.site(robot.TCP_SITE).id
        self.furniture_qpos = {
            key: jnt(name).qposadr[0] for key, name in furniture.FURNITURE_JOINTS.items()
        }
        self.block_qpos = {b: jnt(b).qposadr[0] for b in L.BLOCK_NAMES}
        self.block_dof = {b: jnt(b).dofadr[0] for b in L.BLOCK_NAMES}
        self.block_body = {b: m.body(b).id for b in L.BLOCK_NAMES}
        self.led_geom = m.geom(furniture.LED_GEOM).id
        self.lightbulb_geom = m.geom(furniture.LIGHTBULB_GEOM).id
        # Contact label of every geom: CALVIN's table / slider / drawer, a block, the robot, or
        # other furniture.
        labels = []
        for g in range(m.ngeom):
            body_name = m.body(m.geom_bodyid[g]).name
            if body_name in L.BLOCK_NAMES:
                labels.append(body_name)
            elif body_name.startswith(robot.ROBOT_BODY_PREFIX):
                labels.append(ROBOT_LABEL)
            else:
                labels.append(furniture.contact_label(m.geom(g).name) or FURNITURE_LABEL)
        self.geom_label: list[str] = labels

    @classmethod
    def build(cls, scene: SceneLayout) -> "CalvinModel":
        return cls(scene=scene, model=build_spec(scene).compile())
