"""The SuSIE paper's three real-world WidowX scenes, composed with MjSpec from the robot, the
scenery and the objects.

* **A**, the toy kitchen: a sink in a cream counter, a drying rack with a steel pot on it, a
  pink plate, an eggplant and a carrot.
* **B**, a light wooden tabletop (like BridgeData's) before a novel striped curtain, with a
  yellow bell pepper, an orange pot, a white ceramic bowl and three distractors (a sponge, a
  red cup, a banana).
* **C**, a blue gingham tablecloth (unlike any table in BridgeData) with toothpaste, a jumbo
  orange crayon, a spoon and a wooden bowl.

:data:`SCENES` holds each scene's :class:`SceneLayout` (which objects, where they may start,
the camera); :func:`build_spec` returns the editable spec and :class:`WidowXModel` compiles it
and resolves the ids the env reads every step.

Camera: BridgeData's fixed over-the-shoulder Logitech C920 as SimplerEnv calibrates it on the
real evaluation setups: 640 x 480 pixels with focal length 623.588 px (a vertical field of view
of 2 atan(240 / 623.588) = 42.1 deg, horizontal 54.3 deg), placed relative to the robot's base.
The camera is modelled by its intrinsics (sensor size and focal length), so an image of any
size shows the full 4:3 field: 256 x 256 is squeezed horizontally exactly as BridgeData's
640 x 480 frames are when resized to SuSIE's 256 x 256.

Timing: 5 Hz control as BridgeData's, physics at 250 Hz (SimplerEnv simulates at 500 Hz). At
this 4 ms step the overdamped servos, the geared fingers (their coupling as stiff as two steps
allow) and the objects' contacts (time constant two steps) are stable: a held pepper stays in
the pads through lifting, carrying and turning, every trial placement settles, and the random
agent's flailing raises no physics error (the tests). Half the steps doubles the state-only
speed; the physics is most of a step's cost.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from susie_bench.envs.calvin.transforms import camera_xyaxes
from susie_bench.envs.widowx import furniture, objects, robot, textures
from susie_bench.envs.widowx.furniture import DryingRack, Tabletop, ToySink, ToyStove

SceneName = Literal["A", "B", "C"]
PHYSICS_TIMESTEP = 0.004  # 250 Hz (SimplerEnv: 500 Hz); see "Timing" above
CONTROL_PERIOD = 0.2  # 5 Hz, BridgeData's control rate
SUBSTEPS = round(CONTROL_PERIOD / PHYSICS_TIMESTEP)
CAMERA = "bridge_camera"
CAMERA_RESOLUTION = (640, 480)  # width, height in pixels
CAMERA_FOCAL_PIXELS = 623.588
CAMERA_FOVY_DEG = float(np.degrees(2 * np.arctan(CAMERA_RESOLUTION[1] / 2 / CAMERA_FOCAL_PIXELS)))
ROBOT_LABEL = "robot"


@dataclass(frozen=True)
class Region:
    """Where an object may start: anywhere its footprint (seen from above) lies inside the x, y
    rectangle, resting on a surface at height ``z``, its yaw uniform in ``yaw`` (radians about
    z, from its body x axis to world x)."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: float
    yaw: tuple[float, float] = (-np.pi, np.pi)


@dataclass(frozen=True)
class Spot:
    """A fixed start: the object's centre at (x, y), resting on a surface at height ``z``."""

    x: float
    y: float
    z: float
    yaw: float = 0.0


@dataclass(frozen=True)
class Camera:
    eye: tuple[float, float, float]
    forward: tuple[float, float, float]  # the optical axis (no roll: image up is toward world z)


@dataclass(frozen=True)
class SceneLayout:
    name: SceneName
    description: str
    objects: tuple[str, ...]  # the movable objects, in the order of scene_obs
    spawn: dict[str, Region | Spot]  # where reset(seed=...) puts each object
    camera: Camera
    workspace_low: tuple[float, float, float]  # the commanded end-effector position stays inside
    workspace_high: tuple[float, float, float]
    placement_low: tuple[float, float, float]  # a layout may put object origins inside this box
    placement_high: tuple[float, float, float]
    sink: ToySink | None = None
    rack: DryingRack | None = None
    table: Tabletop | None = None
    stove: ToyStove | None = None
    # Builds the scenery into the spec (furniture, materials, lights); None: scene A, B or C's.
    dress: Callable[[mujoco.MjSpec], None] | None = None
    # Draws a random start, (scene, rng) -> layout; None: placement.sample_layout.
    sample: Callable[..., dict] | None = None


@functools.lru_cache(maxsize=64)
def _camera_basis(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The camera's eye, optical axis, image right and image up (world frame)."""
    eye, forward = np.asarray(camera.eye, float), np.asarray(camera.forward, float)
    forward = forward / np.linalg.norm(forward)
    axes = np.array(camera_xyaxes(eye, eye + forward, (0.0, 0.0, 1.0)))
    for array in (eye, forward, axes):
        array.flags.writeable = False
    return eye, forward, axes[:3], axes[3:]


def project(camera: Camera, points) -> np.ndarray:
    """Pixel coordinates (column, row; (0, 0) the top-left corner of the 640 x 480 image) of
    world ``points`` (N, 3) seen by ``camera``; NaN for points behind it."""
    eye, forward, right, up = _camera_basis(camera)
    d = np.atleast_2d(np.asarray(points, float)) - eye
    depth = d @ forward
    depth = np.where(depth > 1e-6, depth, np.nan)
    width, height = CAMERA_RESOLUTION
    return np.stack([width / 2 + CAMERA_FOCAL_PIXELS * (d @ right) / depth,
                     height / 2 - CAMERA_FOCAL_PIXELS * (d @ up) / depth], axis=1)


# SimplerEnv's calibrated cameras (mani_skill2_real2sim, WidowX configs), relative to the base.
TABLETOP_CAMERA = Camera(eye=(0.0, -0.16, 0.36), forward=(1.0, 0.553, -1.085))
SINK_CAMERA = Camera(eye=(-0.003, -0.21, 0.39), forward=(0.659, 0.296, -0.692))

SINK = ToySink()
RACK = DryingRack()
_BASIN = Region(x=(SINK.basin_x[0] + 0.005, SINK.basin_x[1] - 0.005),
                y=(SINK.basin_y[0] + 0.005, SINK.basin_y[1] - 0.005), z=SINK.floor_z)
POT_IN_RACK = (0.40, 0.205, np.pi / 2)  # x, y, yaw (the handle points left, off the rack)
SCENE_A = SceneLayout(
    name="A",
    description="toy kitchen sink: a steel pot on the drying rack, a plate, an eggplant and a carrot in the sink",
    objects=("pot", "plate", "eggplant", "carrot"),
    spawn={
        "pot": Spot(*POT_IN_RACK[:2], z=RACK.tray_z, yaw=POT_IN_RACK[2]),
        "plate": _BASIN, "eggplant": _BASIN, "carrot": _BASIN,
    },
    camera=SINK_CAMERA,
    workspace_low=(0.08, -0.35, SINK.floor_z - 0.02),
    workspace_high=(0.55, 0.40, 0.40),
    placement_low=(SINK.counter_x[0], SINK.counter_y[0], SINK.floor_z - 0.01),
    placement_high=(SINK.counter_x[1], SINK.counter_y[1], 0.4),
    sink=SINK,
    rack=RACK,
)

_TABLE_B = Tabletop(x=(-0.12, 0.56), y=(-0.5, 0.5))
_WORK_B = Region(x=(0.15, 0.52), y=(-0.25, 0.32), z=0.0)  # clipped further by the camera's view
SCENE_B = SceneLayout(
    name="B",
    description="wooden tabletop before a striped curtain: a bell pepper, an orange pot, a ceramic bowl, distractors",
    objects=("bell_pepper", "orange_pot", "ceramic_bowl", "sponge", "cup", "banana"),
    spawn={
        "bell_pepper": _WORK_B, "orange_pot": _WORK_B, "ceramic_bowl": _WORK_B,
        "sponge": Region(x=(0.44, 0.55), y=(-0.05, 0.2), z=0.0),
        "cup": Region(x=(0.4, 0.55), y=(-0.25, -0.05), z=0.0),
        "banana": Region(x=(0.3, 0.55), y=(0.2, 0.5), z=0.0),
    },
    camera=TABLETOP_CAMERA,
    workspace_low=(0.08, -0.35, -0.01),
    workspace_high=(0.58, 0.40, 0.40),
    placement_low=(_TABLE_B.x[0], _TABLE_B.y[0], -0.01),
    placement_high=(_TABLE_B.x[1], _TABLE_B.y[1], 0.4),
    table=_TABLE_B,
)

_TABLE_C = Tabletop(x=(-0.12, 0.56), y=(-0.5, 0.5))
WOODEN_BOWL_LEFT = (0.31, 0.19)  # where the wooden bowl stays in the put-in tasks
# The three objects lie right of the bowl, each turned up to 45 deg from pointing away from
# the robot (the paper's "rotated up to 45 degrees from vertical", vertical in the image).
_OBJECTS_C = Region(x=(0.15, 0.5), y=(-0.27, 0.08), z=0.0, yaw=(-np.pi / 4, np.pi / 4))
SCENE_C = SceneLayout(
    name="C",
    description="gingham tablecloth: toothpaste, a jumbo crayon, a spoon and a wooden bowl on the left",
    objects=("toothpaste", "crayon", "spoon", "wooden_bowl"),
    spawn={
        "toothpaste": _OBJECTS_C, "crayon": _OBJECTS_C, "spoon": _OBJECTS_C,
        "wooden_bowl": Spot(*WOODEN_BOWL_LEFT, z=0.0),
    },
    camera=TABLETOP_CAMERA,
    workspace_low=(0.08, -0.35, -0.01),
    workspace_high=(0.58, 0.40, 0.40),
    placement_low=(_TABLE_C.x[0], _TABLE_C.y[0], -0.01),
    placement_high=(_TABLE_C.x[1], _TABLE_C.y[1], 0.4),
    table=_TABLE_C,
)
SCENES: dict[str, SceneLayout] = {"A": SCENE_A, "B": SCENE_B, "C": SCENE_C}
# The bowl-to-top task's "top of the table": the far part of the camera's view of the cloth.
TABLE_TOP_LINE_X = 0.40


def prepare_spec(spec: mujoco.MjSpec, name: str) -> None:
    """Name a new spec and give it the scenes' compiler, physics and render options and their lights."""
    spec.modelname = f"widowx_{name}"
    spec.compiler.degree = False
    opt = spec.option
    opt.timestep = PHYSICS_TIMESTEP
    opt.gravity = [0, 0, -9.81]
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Elliptic friction cones with a raised friction impedance keep a pinched object from
    # creeping through the fingers (MuJoCo's pyramidal default lets it slip).
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10
    # Render settings for software rendering (llvmpipe): no shadow map, no multisampling, coarse
    # tessellation of round primitives (CALVIN's env measured the same, benchmarks/render_settings.py).
    vis = spec.visual
    vis.quality.shadowsize = 0
    vis.quality.offsamples = 0
    vis.quality.numslices = 16
    vis.quality.numstacks = 8
    vis.global_.offwidth = 640
    vis.global_.offheight = 640
    vis.headlight.active = 0
    vis.map.znear = 0.01
    spec.stat.extent = 1.5
    w = spec.worldbody
    # Soft indoor light: a key light from above the camera's side, a weaker fill from the left.
    w.add_light(name="key", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, 0, 2], dir=[0.35, 0.3, -1.0],
                ambient=[0.38] * 3, diffuse=[0.55] * 3, specular=[0.15] * 3, castshadow=False)
    w.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, 0, 2], dir=[0.2, -0.6, -0.5],
                ambient=[0.0] * 3, diffuse=[0.18] * 3, specular=[0.0] * 3, castshadow=False)


def add_camera(spec: mujoco.MjSpec, camera: Camera) -> None:
    """The scene camera (BridgeData's intrinsics) at ``camera``'s pose."""
    eye, forward = np.asarray(camera.eye, float), np.asarray(camera.forward, float)
    cam = spec.worldbody.add_camera(name=CAMERA, pos=list(eye),
                                    xyaxes=camera_xyaxes(eye, eye + forward, (0.0, 0.0, 1.0)))
    # Intrinsics in pixel units: the frustum comes from these, whatever the image size.
    cam.sensor_size = [float(CAMERA_RESOLUTION[0]), float(CAMERA_RESOLUTION[1])]
    cam.resolution = list(CAMERA_RESOLUTION)
    cam.focal_pixel = [CAMERA_FOCAL_PIXELS, CAMERA_FOCAL_PIXELS]


def _scene_a(spec: mujoco.MjSpec) -> None:
    counter = textures.add_material(spec, "counter", textures.speckle_texture((0.93, 0.9, 0.83), seed=1),
                                    repeat=(8, 8), uniform=True, specular=0.2)
    basin = textures.add_material(spec, "basin", textures.speckle_texture((0.6, 0.62, 0.66), 0.03, seed=2),
                                  repeat=(8, 8), uniform=True, specular=0.5, shininess=0.6)
    tiles = textures.add_material(spec, "backsplash", textures.tile_texture((0.62, 0.78, 0.86), seed=3))
    furniture.add_toy_sink(spec, SINK, counter, basin)
    furniture.add_drying_rack(spec, RACK)
    furniture.add_backdrop(spec, "backsplash", SINK.counter_x[1], (-0.8, 0.8), (-0.05, 0.6), tiles, repeat=5)
    furniture.add_wall(spec, "kitchen_side", (-0.4, SINK.counter_y[1] + 0.01, -0.4),
                       (SINK.counter_x[1], SINK.counter_y[1] + 0.03, 0.5), rgba=(0.88, 0.86, 0.8, 1))


def _scene_b(spec: mujoco.MjSpec) -> None:
    wood = textures.Wood(mean=(0.74, 0.6, 0.44), along_y=False, contrast=0.12)
    table = textures.add_material(spec, "table_wood", textures.wood_texture(wood, seed=11), repeat=(4, 4),
                                  uniform=True, specular=0.15)
    curtain = textures.add_material(
        spec, "curtain", textures.stripes_texture(
            [(0.85, 0.2, 0.25), (0.95, 0.9, 0.75), (0.15, 0.45, 0.55), (0.95, 0.9, 0.75)], [3, 1, 2, 1], seed=12),
        specular=0.0)
    furniture.add_tabletop(spec, _TABLE_B, table)
    x1 = _TABLE_B.x[1]
    furniture.add_backdrop(spec, "curtain", x1 + 0.03, (-1.0, 1.0), (-0.6, 0.8), curtain, repeat=2.5)
    furniture.add_wall(spec, "side", (-0.5, _TABLE_B.y[1] + 0.05, -0.6), (x1 + 0.03, _TABLE_B.y[1] + 0.07, 0.8),
                       rgba=(0.8, 0.82, 0.78, 1))


def _scene_c(spec: mujoco.MjSpec) -> None:
    cloth = textures.add_material(spec, "gingham", textures.gingham_texture((0.1, 0.3, 0.75), checks=8, seed=21),
                                  repeat=(4, 4), uniform=True, specular=0.05)
    furniture.add_tabletop(spec, _TABLE_C, cloth)
    x1 = _TABLE_C.x[1]
    furniture.add_wall(spec, "back", (x1 + 0.03, -1.0, -0.6), (x1 + 0.05, 1.0, 0.8), rgba=(0.86, 0.85, 0.82, 1))
    furniture.add_wall(spec, "side", (-0.5, _TABLE_C.y[1] + 0.05, -0.6), (x1 + 0.03, _TABLE_C.y[1] + 0.07, 0.8),
                       rgba=(0.8, 0.8, 0.78, 1))


_SCENERY = {"A": _scene_a, "B": _scene_b, "C": _scene_c}


def build_spec(scene: SceneLayout) -> mujoco.MjSpec:
    """The scene's editable spec: scenery, robot at the origin, its objects, the camera. Objects
    start at their spawn regions' centres; ``reset`` places them."""
    spec = mujoco.MjSpec()
    prepare_spec(spec, scene.name)
    # No skybox and no floor: the walls fill the camera's view behind the work surface, and
    # each full-screen layer costs the software renderer about a tenth of a frame.
    (scene.dress or _SCENERY[scene.name])(spec)
    robot.add_widowx(spec)
    for eq in spec.equalities:  # the finger coupling: as stiff as the timestep allows
        eq.solref = [2 * PHYSICS_TIMESTEP, 1.0]
        eq.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
    for offset, name in enumerate(scene.objects):
        # Parked apart and in the air; every reset places them.
        objects.add_object(spec, name, pos=(2.0 + 0.3 * offset, 2.0, 0.5))
    add_camera(spec, scene.camera)
    return spec


class WidowXModel:
    """A compiled scene plus the ids and addresses the env reads every step."""

    def __init__(self, scene: SceneLayout, model: mujoco.MjModel):
        self.scene, self.model = scene, model
        m = model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
        self.arm_dof = np.array([m.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
        self.finger_qpos = np.array([m.joint(j).qposadr[0] for j in robot.FINGER_JOINTS])
        self.finger_dof = np.array([m.joint(j).dofadr[0] for j in robot.FINGER_JOINTS])
        self.arm_actuators = np.array([m.actuator(f"servo_{j}").id for j in robot.ARM_JOINTS])
        self.gripper_actuator = m.actuator("servo_gripper").id
        self.ee_site = m.site(robot.EE_SITE).id
        self.pinch_site = m.site(robot.PINCH_SITE).id
        self.object_body = {name: m.body(name).id for name in scene.objects}
        self.object_qpos = {name: int(m.joint(name).qposadr[0]) for name in scene.objects}
        self.object_dof = {name: int(m.joint(name).dofadr[0]) for name in scene.objects}
        self.pad_geoms = tuple(m.geom(name).id for name in robot.FINGER_PAD_GEOMS)
        labels = []
        for g in range(m.ngeom):
            body = m.body(m.geom_bodyid[g]).name
            if body in self.object_body:
                labels.append(body)
            elif body.startswith(robot.ROBOT_PREFIX):
                labels.append(ROBOT_LABEL)
            else:
                labels.append(furniture.contact_label(m.geom(g).name) or "")
        self.geom_label: list[str] = labels

    @classmethod
    def build(cls, scene: SceneLayout) -> "WidowXModel":
        return cls(scene, build_spec(scene).compile())
