"""Video-only clips of another embodiment: a free-floating hand moving things on a table.

The stand-in for Something-Something V2's human videos in SuSIE's subgoal-model training: a
still camera watches a hand (a forearm, a palm, a thumb and an index finger, in one of several
skin tones and sleeve colours) reach into view, pick an object up between thumb and finger,
and put it into or onto another, carry it from left to right or back, slide it along the table,
or lift it up, then withdraw. Every object of the package may appear, scene B's and C's novel
ones (the ceramic bowl, the toothpaste, the crayon, the wooden bowl, the sponge, the cup, the
banana) among them, on tables and walls of many looks, striped and checked cloths included.

The hand is kinematic (MuJoCo mocap bodies, no collisions): it follows a scripted path of
waypoints at a speed drawn per clip, and a held object follows it rigidly; put down or let go,
the object is simulated again and falls, tips or settles by itself. Each clip is built and
filmed from a generator seeded by the collector (:mod:`susie_bench.collection.bridge`) alone.
Frames are taken at 5 Hz like the robot data; a clip records no actions, only its caption,
phrased as Something-Something's labels are ("putting carrot into bowl", "moving crayon from
left to right"), with several phrasings per family.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from susie_bench.envs.rendering import MultiCameraRenderer
from susie_bench.envs.widowx import furniture, objects, placement, textures
from susie_bench.envs.widowx.furniture import Tabletop
from susie_bench.envs.widowx.objects import OBJECTS, half_height, rotation
from susie_bench.envs.widowx.scene import (CAMERA, CONTROL_PERIOD, PHYSICS_TIMESTEP, Camera, Region, SceneLayout, add_camera,
                                            prepare_spec)
from susie_bench.envs.widowx.training_scenes import sample_training_layout

FAMILIES = ("put_in", "put_on", "move_right", "move_left", "slide_right", "slide_left", "lift")
NAMES: dict[str, tuple[str, ...]] = {
    "eggplant": ("eggplant", "an eggplant"), "carrot": ("carrot", "a carrot"), "plate": ("plate", "a pink plate"),
    "pot": ("pot", "a metal pot"), "bell_pepper": ("pepper", "a yellow pepper"), "orange_pot": ("orange pot", "a pot"),
    "ceramic_bowl": ("ceramic bowl", "a white bowl"), "sponge": ("sponge", "a sponge"), "cup": ("cup", "a red cup"),
    "banana": ("banana", "a banana"), "toothpaste": ("toothpaste", "a tube of toothpaste"),
    "crayon": ("crayon", "an orange crayon"), "spoon": ("spoon", "a spoon"),
    "wooden_bowl": ("wooden bowl", "a wooden bowl"), "corn": ("corn", "an ear of corn"), "lemon": ("lemon", "a lemon"),
    "block": ("block", "a red block"), "tin": ("can", "a tin can"), "plastic_bowl": ("blue bowl", "a plastic bowl"),
    "pan": ("pan", "a frying pan"),
}
CAPTIONS: dict[str, tuple[str, ...]] = {
    "put_in": ("putting {x} into {y}", "put {x} in {y}", "placing {x} into {y}", "dropping {x} into {y}"),
    "put_on": ("putting {x} onto {y}", "put {x} on {y}", "placing {x} on top of {y}"),
    "move_right": ("moving {x} from left to right", "carrying {x} to the right", "move {x} to the right"),
    "move_left": ("moving {x} from right to left", "carrying {x} to the left", "move {x} to the left"),
    "slide_right": ("pushing {x} from left to right", "sliding {x} to the right", "pushing {x} to the right"),
    "slide_left": ("pushing {x} from right to left", "sliding {x} to the left", "pushing {x} to the left"),
    "lift": ("lifting {x} up", "picking {x} up", "raising {x} off the table"),
}
HELD = tuple(name for name, model in OBJECTS.items() if model.receptacle is None)  # what the hand picks up
CONTAINERS = tuple(name for name, model in OBJECTS.items() if model.receptacle is not None)
SKIN = [(0.94, 0.76, 0.63), (0.83, 0.62, 0.48), (0.62, 0.43, 0.31), (0.42, 0.28, 0.2), (0.97, 0.84, 0.74)]
SLEEVES = [(0.15, 0.2, 0.45), (0.55, 0.1, 0.12), (0.2, 0.2, 0.22), (0.85, 0.85, 0.82), (0.25, 0.45, 0.3)]
TABLE_LOOKS = ("wood", "speckle", "tiles", "gingham", "stripes")
FINGER_RADIUS, FINGER_LENGTH = 0.009, 0.07
PALM = (0.045, 0.04, 0.014)  # half sizes: along the fingers' axis, across, thick


def caption(family: str, held: str, other: str | None, rng: np.random.Generator) -> str:
    templates = CAPTIONS[family]
    template = templates[int(rng.integers(len(templates)))]
    x = NAMES[held][int(rng.integers(len(NAMES[held])))]
    y = NAMES[other][int(rng.integers(len(NAMES[other])))] if other else ""
    return template.format(x=x, y=y)


@dataclass
class _Hand:
    """Mocap ids of the hand's parts."""

    palm: int
    thumb: int
    finger: int
    forearm: int


def _colour(rng: np.random.Generator, lo: float = 0.2, hi: float = 0.95) -> tuple[float, float, float]:
    return tuple(float(v) for v in rng.uniform(lo, hi, 3))


def _table_material(spec: mujoco.MjSpec, rng: np.random.Generator) -> str:
    look = TABLE_LOOKS[int(rng.integers(len(TABLE_LOOKS)))]
    seed = int(rng.integers(1 << 16))
    if look == "wood":
        image = textures.wood_texture(textures.Wood(mean=_colour(rng, 0.3, 0.8), along_y=bool(rng.integers(2)),
                                                    contrast=0.2), seed=seed)
    elif look == "speckle":
        image = textures.speckle_texture(_colour(rng, 0.5, 0.95), seed=seed)
    elif look == "tiles":
        image = textures.tile_texture(_colour(rng, 0.4, 0.95), seed=seed)
    elif look == "gingham":
        image = textures.gingham_texture(_colour(rng, 0.1, 0.8), checks=int(rng.integers(6, 12)), seed=seed)
    else:
        image = textures.stripes_texture([_colour(rng), _colour(rng, 0.7, 0.95)], [2, 1], seed=seed)
    return textures.add_material(spec, "video_table", image, repeat=(4, 4), uniform=True, specular=0.1)


def build_clip_scene(rng: np.random.Generator, names: tuple[str, ...]) -> tuple[mujoco.MjSpec, SceneLayout]:
    """The spec of a clip's scene (a table, a wall, ``names`` parked away, the camera, the
    hand) and a layout that places the objects on the table."""
    spec = mujoco.MjSpec()
    prepare_spec(spec, "video")
    key = spec.light("key")
    key.diffuse = [float(rng.uniform(0.45, 0.65))] * 3
    key.ambient = [float(rng.uniform(0.3, 0.45))] * 3
    key.dir = [float(rng.uniform(0.0, 0.6)), float(rng.uniform(-0.4, 0.5)), -1.0]
    top = Tabletop(x=(-0.3, 0.6), y=(-0.6, 0.6))
    furniture.add_tabletop(spec, top, _table_material(spec, rng))
    wall = textures.add_material(spec, "video_wall", textures.speckle_texture(_colour(rng, 0.4, 0.95), 0.02,
                                                                              seed=int(rng.integers(1 << 16))))
    furniture.add_backdrop(spec, "back", top.x[1] + 0.03, (-1.2, 1.2), (-0.6, 0.9), wall, repeat=2)
    for k, name in enumerate(names):
        objects.add_object(spec, name, pos=(2.0 + 0.3 * k, 2.0, 0.5))
    skin, sleeve = SKIN[int(rng.integers(len(SKIN)))], SLEEVES[int(rng.integers(len(SLEEVES)))]
    drawn = dict(contype=0, conaffinity=0, group=1, density=0)
    for part, shape, size, rgba in (
            ("palm", mujoco.mjtGeom.mjGEOM_ELLIPSOID, list(PALM), skin),
            ("thumb", mujoco.mjtGeom.mjGEOM_CAPSULE, [FINGER_RADIUS * 1.1, FINGER_LENGTH * 0.4, 0], skin),
            ("finger", mujoco.mjtGeom.mjGEOM_CAPSULE, [FINGER_RADIUS, FINGER_LENGTH / 2, 0], skin),
            ("forearm", mujoco.mjtGeom.mjGEOM_CAPSULE, [0.03, 0.15, 0], sleeve)):
        body = spec.worldbody.add_body(name=f"hand_{part}", mocap=True, pos=[0, 0, 1.5])
        body.add_geom(type=shape, size=size, rgba=[*rgba, 1], **drawn)
    # a still camera in front of the table and above it, looking at the middle of the table
    eye = np.array([-0.22, 0.0, 0.5]) + rng.uniform([-0.06, -0.12, -0.06], [0.06, 0.12, 0.08])
    look_at = np.array([0.33, 0.02, 0.04]) + rng.uniform(-0.04, 0.04, 3)
    forward = look_at - eye
    camera = Camera(eye=tuple(float(v) for v in eye), forward=tuple(float(v) for v in forward))
    add_camera(spec, camera)
    work = Region(x=(0.12, 0.52), y=(-0.3, 0.3), z=0.0)
    layout = SceneLayout(name="video", description="a hand at a table", objects=names, spawn={n: work for n in names},
                         camera=camera, workspace_low=(0.0, -0.5, -0.01), workspace_high=(0.6, 0.5, 0.5),
                         placement_low=(top.x[0], top.y[0], -0.01), placement_high=(top.x[1], top.y[1], 0.5),
                         table=top)
    return spec, layout


class _Film:
    """A clip being filmed: the model, its state, the hand and the camera."""

    def __init__(self, spec: mujoco.MjSpec, scene: SceneLayout, image_size: int, rng: np.random.Generator):
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.scene = scene
        self.rng = rng
        m = self.model
        self.hand = _Hand(*(m.body_mocapid[m.body(f"hand_{p}").id] for p in ("palm", "thumb", "finger", "forearm")))
        self.qpos = {n: int(m.joint(n).qposadr[0]) for n in scene.objects}
        self.dof = {n: int(m.joint(n).dofadr[0]) for n in scene.objects}
        self.renderer = MultiCameraRenderer(m, {"static": (CAMERA, image_size, image_size)})
        self.frames: list[np.ndarray] = []
        self.pose = (np.array([0.05, -0.25, 0.35]), 0.0)  # pinch point between the fingertips, fingers' yaw
        self.gap = 0.08
        self.held: str | None = None
        self.held_offset: tuple[np.ndarray, np.ndarray] | None = None  # object pose in the hand frame
        # the forearm reaches in from one side of the table, rising toward the shoulder
        arm = np.array([-0.3, 0.8 * (1 if rng.random() < 0.5 else -1), 0.5]) + rng.uniform(-0.15, 0.15, 3)
        self.arm_dir = arm / np.linalg.norm(arm)

    def close(self) -> None:
        self.renderer.close()

    def place(self, layout: placement.Layout) -> None:
        d = self.data
        for name, (x, y, z, yaw) in layout.items():
            adr = self.qpos[name]
            d.qpos[adr:adr + 3] = (x, y, z)
            d.qpos[adr + 3:adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        self._set_hand()
        mujoco.mj_forward(self.model, d)
        mujoco.mj_step(self.model, d, nstep=round(0.4 / PHYSICS_TIMESTEP))

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        adr = self.qpos[name]
        return self.data.qpos[adr:adr + 3].copy(), self.data.qpos[adr + 3:adr + 7].copy()

    # the hand ------------------------------------------------------------------------------
    def _hand_frame(self, pinch: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (x: fingers' axis, z: up out of the palm) and position of the hand frame."""
        c, s = np.cos(yaw), np.sin(yaw)
        return pinch, np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 1.0]])

    def _set_hand(self) -> None:
        d, h = self.data, self.hand
        pinch, yaw = self.pose
        _, mat = self._hand_frame(pinch, yaw)
        along = mat[:, 0]
        half = self.gap / 2 + FINGER_RADIUS
        palm_pos = pinch + np.array([0, 0, FINGER_LENGTH * 0.85])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, mat.ravel())
        d.mocap_pos[h.palm], d.mocap_quat[h.palm] = palm_pos, quat
        up = np.array([1.0, 0.0, 0.0, 0.0])  # a capsule's axis is its z: upright fingers
        d.mocap_pos[h.finger] = pinch + along * half + np.array([0, 0, FINGER_LENGTH / 2])
        d.mocap_pos[h.thumb] = pinch - along * half + np.array([0, 0, FINGER_LENGTH * 0.4])
        d.mocap_quat[h.finger] = d.mocap_quat[h.thumb] = up
        arm_quat = np.empty(4)
        mujoco.mju_quatZ2Vec(arm_quat, self.arm_dir)
        d.mocap_pos[h.forearm] = palm_pos + self.arm_dir * 0.17
        d.mocap_quat[h.forearm] = arm_quat

    def _carry(self) -> None:
        """Put the held object where the hand holds it, still."""
        if self.held is None:
            return
        pinch, yaw = self.pose
        _, mat = self._hand_frame(pinch, yaw)
        rel_pos, rel_mat = self.held_offset
        adr, dof = self.qpos[self.held], self.dof[self.held]
        self.data.qpos[adr:adr + 3] = pinch + mat @ rel_pos
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, (mat @ rel_mat).ravel())
        self.data.qpos[adr + 3:adr + 7] = quat
        self.data.qvel[dof:dof + 6] = 0.0

    def grab(self, name: str) -> None:
        pinch, yaw = self.pose
        _, mat = self._hand_frame(pinch, yaw)
        pos, quat = self.object_pose(name)
        self.held = name
        self.held_offset = (mat.T @ (pos - pinch), mat.T @ rotation(quat))

    def release(self) -> None:
        self.held, self.held_offset = None, None

    def frame(self) -> None:
        self.frames.append(self.renderer.render(self.data, ("static",))["static"][0])

    def move(self, pinch, yaw: float | None = None, speed: float = 0.03, gap: float | None = None) -> None:
        """Move the hand (in steps of ``speed`` metres per frame) to ``pinch``, turning to ``yaw``
        and opening to ``gap``, filming a frame per step."""
        start, start_yaw = self.pose
        pinch = np.asarray(pinch, float)
        yaw = start_yaw if yaw is None else yaw
        turn = (yaw - start_yaw + np.pi) % (2 * np.pi) - np.pi
        start_gap, gap = self.gap, self.gap if gap is None else gap
        steps = max(1, int(np.ceil(max(np.linalg.norm(pinch - start) / speed, abs(turn) / 0.3))))
        substeps = round(CONTROL_PERIOD / PHYSICS_TIMESTEP)
        for k in range(steps):
            for j in range(substeps):
                t = (k + (j + 1) / substeps) / steps
                self.pose = (start + t * (pinch - start), start_yaw + t * turn)
                self.gap = start_gap + t * (gap - start_gap)
                self._set_hand()
                self._carry()
                mujoco.mj_step(self.model, self.data)
            self.frame()

    def hold(self, frames: int) -> None:
        substeps = round(CONTROL_PERIOD / PHYSICS_TIMESTEP)
        for _ in range(frames):
            for _ in range(substeps):
                self._set_hand()
                self._carry()
                mujoco.mj_step(self.model, self.data)
            self.frame()


def _grasp_point(film: _Film, name: str) -> tuple[np.ndarray, float, float]:
    """Where the fingertips close on ``name`` (its middle, near the table), the fingers' yaw
    (across its width) and the gap it needs."""
    pos, quat = film.object_pose(name)
    mat = rotation(quat)
    hx, hy, hz = OBJECTS[name].half_extents
    yaw = float(np.arctan2(mat[1, 0], mat[0, 0]))  # fingers across the body y axis
    return pos, yaw, 2 * hy


def record_clip(config: Any, index: int, attempt: int, seed_seq: np.random.SeedSequence
                ) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
    """Film clip ``index`` (attempt ``attempt``): its frames ({"rgb_static": ...}) and record."""
    rng = np.random.default_rng(seed_seq)
    family = FAMILIES[int(rng.integers(len(FAMILIES)))]
    held = HELD[int(rng.integers(len(HELD)))]
    needs_container = family in ("put_in", "put_on")
    pool = [c for c in CONTAINERS if (OBJECTS[c].receptacle.deep == (family == "put_in")) and
            2 * max(OBJECTS[held].half_extents[:2]) <= 2 * OBJECTS[c].receptacle.half_extents[0] + 0.04]
    if needs_container and not pool:
        raise RuntimeError(f"no container takes the {held}")
    other = pool[int(rng.integers(len(pool)))] if needs_container else None
    extras = [n for n in OBJECTS if n not in (held, other)]
    names = tuple([held] + ([other] if other else []) + list(rng.choice(extras, size=int(rng.integers(0, 3)),
                                                                        replace=False)))
    spec, scene = build_clip_scene(rng, names)
    start = sample_training_layout(scene, rng)
    film = _Film(spec, scene, config.image_size, rng)
    try:
        film.place(start)
        _act(film, family, held, other, rng, config.max_steps)
    finally:
        film.close()
    if len(film.frames) < 2:
        raise RuntimeError("the clip has too few frames")
    frames = [{"rgb_static": image} for image in film.frames[:config.max_steps + 1]]
    record = {"family": family, "instruction": caption(family, held, other, rng), "objects": list(names),
              "held": held, "target": other, "layout": {n: [float(v) for v in p] for n, p in start.items()},
              "attempt": attempt, "steps": len(frames) - 1}
    return frames, record


def _act(film: _Film, family: str, held: str, other: str | None, rng: np.random.Generator, max_steps: int) -> None:
    speed = float(rng.uniform(0.025, 0.045))
    pos, yaw, width = _grasp_point(film, held)
    bottom = pos[2] - half_height(held, film.object_pose(held)[1])
    grip_z = bottom + 0.004 + min(0.6 * (pos[2] - bottom), 0.02)
    film.frame()
    film.move((pos[0], pos[1], pos[2] + 0.12), yaw, speed, gap=width + 0.04)
    if family.startswith("slide"):  # the fingertips come down behind the object and push it along
        side = 1.0 if family == "slide_left" else -1.0  # left is +y
        film.move((pos[0], pos[1] - side * (width / 2 + 0.03), bottom + 0.012), yaw + np.pi / 2, speed, gap=0.0)
        film.grab(held)
        distance = float(rng.uniform(0.1, 0.18))
        here = film.pose[0]
        film.move((here[0], here[1] + side * distance, here[2]), speed=speed * 0.6)
        film.release()
        film.move(film.pose[0] + np.array([0.0, 0.0, 0.12]), speed=speed)
    else:
        film.move((pos[0], pos[1], grip_z), yaw, speed * 0.6)
        film.move((pos[0], pos[1], grip_z), gap=max(width - 0.004, 0.0))
        film.grab(held)
        lift = float(rng.uniform(0.08, 0.13))
        film.move((pos[0], pos[1], pos[2] + lift), speed=speed * 0.7)
        if family == "lift":
            film.hold(int(rng.integers(2, 5)))
        elif family in ("put_in", "put_on"):
            tpos, _ = film.object_pose(other)
            floor = tpos[2] + OBJECTS[other].receptacle.floor
            offset = film.object_pose(held)[0] - film.pose[0]
            over = np.array([tpos[0] - offset[0], tpos[1] - offset[1], film.pose[0][2]])
            film.move(over, speed=speed)
            hpos, hquat = film.object_pose(held)
            bottom_now = hpos[2] - half_height(held, hquat)
            rim = tpos[2] + OBJECTS[other].half_extents[2]
            let_go = max(floor + 0.02, rim + 0.01) if OBJECTS[other].receptacle.deep else floor + 0.015
            film.move((over[0], over[1], film.pose[0][2] - (bottom_now - let_go)), speed=speed * 0.6)
            film.release()
            film.move(film.pose[0], gap=width + 0.04)
        else:
            side = 1.0 if family == "move_left" else -1.0
            here = film.pose[0]
            film.move((here[0], here[1] + side * float(rng.uniform(0.12, 0.2)), here[2]), speed=speed)
            here = film.pose[0]
            film.move((here[0], here[1], grip_z + 0.002), speed=speed * 0.6)
            film.release()
            film.move(film.pose[0], gap=width + 0.04)
        film.move(film.pose[0] + np.array([0.0, 0.0, 0.1]), speed=speed)
    if len(film.frames) < max_steps + 1:  # withdraw toward where the arm comes from, while frames remain
        home = film.pose[0] + film.arm_dir * 0.3
        film.move(home, speed=speed * 1.5)
