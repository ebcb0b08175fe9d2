"""The movable objects of the WidowX scenes, modelled from primitives and procedural meshes.

Each object is one free body whose origin is the centre of its collision bounding box, with its
resting pose at identity orientation: long objects lie along their body x axis, containers
stand upright. It collides as a few primitives (not drawn, geom group 3) and is drawn with
meshes from :mod:`shapes` in the colours of the paper's objects. Sizes and masses are those of
the toy and household objects the scenes use; every graspable part is between 3.0 and 7.4 cm
wide, the WidowX gripper's range.

Contacts: objects carry their own friction and a stiff contact (``priority`` over the robot
and the scenery, so those parameters apply to every contact an object makes). Light objects
squeezed by the gripper would otherwise sink millimetres into the pads under MuJoCo's default
soft contact, which scales with the object's mass. The bell pepper is smooth (friction 0.35);
the rubber pads grip the others at 0.6-0.8.

:data:`OBJECTS` describes each object (:class:`ObjectModel`: bounding box, mass, footprint,
and for containers the :class:`Receptacle` success tests use); :func:`add_object` builds one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from susie_bench.envs.widowx import shapes, textures
from susie_bench.envs.widowx.shapes import DRAWN

OBJECT_CONTYPE = 4
OBJECT_CONAFFINITY = 1 | 2 | 4  # scenery, robot, other objects
HIDDEN_GROUP = 3
OBJECT_SOLREF = (0.008, 1.0)  # as stiff as the 4 ms physics step allows (2 steps)
OBJECT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
_BOX, _CAPSULE, _CYLINDER, _ELLIPSOID = (
    mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER,
    mujoco.mjtGeom.mjGEOM_ELLIPSOID,
)
_ALONG_X = [0.5**0.5, 0.0, 0.5**0.5, 0.0]  # turns a shape's z axis onto x


@dataclass(frozen=True)
class Receptacle:
    """Where a container holds things, in its body frame: a box centred on the body's origin
    in x and y (``half_extents``), and the height of the surface that objects rest on."""

    half_extents: tuple[float, float]
    floor: float
    deep: bool  # a pot or a bowl (things sit down inside it), not a plate


@dataclass(frozen=True)
class ObjectModel:
    name: str
    half_extents: tuple[float, float, float]  # collision bounding box in the body frame
    mass: float  # kg
    friction: float
    footprint: float  # radius of the disc that covers the object seen from above
    receptacle: Receptacle | None = None
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)  # centre of mass in the body frame

    @property
    def rest_height(self) -> float:
        """Height of the body origin above the surface it rests on."""
        return self.half_extents[2]


def _collide(body: mujoco.MjsBody, model: ObjectModel, geom_type, **kw) -> None:
    body.add_geom(type=geom_type, contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY, group=HIDDEN_GROUP,
                  friction=[model.friction, 0.01, 0.0005], condim=6, priority=2, solref=list(OBJECT_SOLREF),
                  solimp=list(OBJECT_SOLIMP), density=0, rgba=[1, 0, 1, 0.3], **kw)


def _draw(body: mujoco.MjsBody, geom_type, rgba, **kw) -> None:
    body.add_geom(type=geom_type, rgba=list(rgba), **DRAWN, **kw)


def _ring_walls(body: mujoco.MjsBody, model: ObjectModel, base_radius: float, rim_radius: float, z0: float,
                z1: float, thickness: float, count: int = 12) -> None:
    """A container's wall as ``count`` boxes round the axis, leaning out from the base's edge
    (radius ``base_radius`` at ``z0``) to the rim (``rim_radius`` at ``z1``); inner faces on the
    line between the two."""
    lean = np.arctan2(rim_radius - base_radius, z1 - z0)
    half_length = 0.5 * np.hypot(rim_radius - base_radius, z1 - z0)
    mid = 0.5 * (base_radius + rim_radius)
    half_chord = 1.08 * mid * np.tan(np.pi / count)  # a little overlap, no gaps between boxes
    for k in range(count):
        phi = 2 * np.pi * k / count
        qz = np.array([np.cos(phi / 2), 0, 0, np.sin(phi / 2)])
        qy = np.array([np.cos(lean / 2), 0, np.sin(lean / 2), 0])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, qz, qy)
        # the box's inner face passes through the wall line; its centre sits half a thickness out
        radial = mid + 0.5 * thickness * np.cos(lean)
        z = 0.5 * (z0 + z1) - 0.5 * thickness * np.sin(lean)
        _collide(body, model, _BOX, pos=[radial * np.cos(phi), radial * np.sin(phi), z], quat=list(quat),
                 size=[thickness / 2, half_chord, half_length])


# -- scene A -----------------------------------------------------------------------------------
EGGPLANT = ObjectModel("eggplant", (0.073, 0.024, 0.024), mass=0.06, friction=0.7, footprint=0.075)
CARROT = ObjectModel("carrot", (0.0625, 0.0175, 0.0175), mass=0.04, friction=0.7, footprint=0.07,
                     com=(-0.02, 0.0, -0.003))
PLATE = ObjectModel("plate", (0.085, 0.085, 0.006), mass=0.08, friction=0.5, footprint=0.087,
                    receptacle=Receptacle((0.085, 0.085), floor=0.006, deep=False))
POT = ObjectModel("pot", (0.08, 0.08, 0.0375), mass=0.3, friction=0.4, footprint=0.085,
                  receptacle=Receptacle((0.075, 0.075), floor=-0.0325, deep=True), com=(0.0, 0.0, -0.01))
# -- scene B -----------------------------------------------------------------------------------
BELL_PEPPER = ObjectModel("bell_pepper", (0.033, 0.033, 0.032), mass=0.02, friction=0.35, footprint=0.036)
ORANGE_POT = ObjectModel("orange_pot", (0.08, 0.08, 0.04), mass=0.35, friction=0.4, footprint=0.095,
                         receptacle=Receptacle((0.075, 0.075), floor=-0.034, deep=True), com=(0.0, 0.0, -0.01))
CERAMIC_BOWL = ObjectModel("ceramic_bowl", (0.075, 0.075, 0.03), mass=0.3, friction=0.4, footprint=0.077,
                           receptacle=Receptacle((0.07, 0.07), floor=-0.023, deep=True), com=(0.0, 0.0, -0.012))
SPONGE = ObjectModel("sponge", (0.045, 0.03, 0.015), mass=0.02, friction=0.9, footprint=0.055)
CUP = ObjectModel("cup", (0.04, 0.04, 0.045), mass=0.1, friction=0.5, footprint=0.055)
BANANA = ObjectModel("banana", (0.092, 0.028, 0.017), mass=0.1, friction=0.6, footprint=0.095)
# -- scene C -----------------------------------------------------------------------------------
TOOTHPASTE = ObjectModel("toothpaste", (0.085, 0.024, 0.016), mass=0.1, friction=0.6, footprint=0.088)
CRAYON = ObjectModel("crayon", (0.0725, 0.0175, 0.016), mass=0.03, friction=0.6, footprint=0.075)
SPOON = ObjectModel("spoon", (0.1, 0.022, 0.008), mass=0.05, friction=0.35, footprint=0.1, com=(0.03, 0.0, 0.0))
WOODEN_BOWL = ObjectModel("wooden_bowl", (0.085, 0.085, 0.0325), mass=0.15, friction=0.45, footprint=0.087,
                          receptacle=Receptacle((0.08, 0.08), floor=-0.0245, deep=True), com=(0.0, 0.0, -0.012))


def _eggplant(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    _collide(body, m, _CAPSULE, fromto=[-0.049, 0, 0, 0.049, 0, 0], size=[0.024, 0, 0])
    # A bulb tapering to the neck, lying along x with the stalk end at +x.
    profile = [(0.0, -0.073), (0.014, -0.070), (0.022, -0.060), (0.0255, -0.040), (0.025, -0.01),
               (0.022, 0.02), (0.017, 0.045), (0.012, 0.062), (0.0, 0.067)]
    shapes.draw_mesh(spec, body, "eggplant_body", *shapes.lathe(profile, 20), rgba=(0.28, 0.09, 0.32, 1),
                     quat=_ALONG_X)
    calyx = shapes.lathe([(0.0, 0.0), (0.014, 0.0), (0.009, 0.008), (0.0035, 0.009), (0.003, 0.02), (0.0, 0.02)], 10)
    shapes.draw_mesh(spec, body, "eggplant_calyx", *calyx, rgba=(0.25, 0.42, 0.14, 1), pos=(0.058, 0, 0),
                     quat=_ALONG_X)


def _carrot(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    # Thick end at -x; the thin part's capsule is lowered so both rest on the table.
    _collide(body, m, _CAPSULE, fromto=[-0.045, 0, 0, -0.005, 0, 0], size=[0.0175, 0, 0])
    _collide(body, m, _CAPSULE, fromto=[0.0, 0, -0.0075, 0.0525, 0, -0.0075], size=[0.01, 0, 0])
    # A tapered root whose underside is level: its axis tilts up toward the thick end.
    profile = [(0.0, -0.0625), (0.014, -0.061), (0.0175, -0.05), (0.0155, -0.01), (0.0115, 0.03),
               (0.006, 0.058), (0.0, 0.0625)]
    tilt = np.arctan2(0.0175 - 0.008, 0.12)
    q_tilt = np.array([np.cos(tilt / 2), 0, np.sin(tilt / 2), 0])
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, q_tilt, np.array(_ALONG_X))
    shapes.draw_mesh(spec, body, "carrot_root", *shapes.lathe(profile, 16), rgba=(0.95, 0.42, 0.06, 1),
                     pos=(0, 0, -0.0035), quat=quat)
    for k, angle in enumerate((-0.5, 0.0, 0.5)):
        _draw(body, _ELLIPSOID, (0.22, 0.55, 0.14, 1), size=[0.022, 0.004, 0.0025],
              pos=[-0.075, 0.012 * np.sin(angle), 0.004], quat=[np.cos(angle / 2), 0, 0, np.sin(angle / 2)])


def _plate(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    _collide(body, m, _CYLINDER, size=[0.085, 0.006, 0])
    profile = [(0.0, -0.006), (0.06, -0.006), (0.085, 0.004), (0.081, 0.0065), (0.065, 0.006), (0.0, 0.006)]
    shapes.draw_mesh(spec, body, "plate", *shapes.lathe(profile, 32), rgba=(0.93, 0.72, 0.78, 1))


def _pot(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel, name: str, rgba, handles: str) -> None:
    """A cooking pot standing on its floor: straight walls, open top, ``handles`` "long" (one
    saucepan handle along +x) or "two" (loops either side along y)."""
    hx, _, hz = m.half_extents
    floor_top = m.receptacle.floor
    _collide(body, m, _CYLINDER, size=[hx - 0.003, (floor_top + hz) / 2, 0], pos=[0, 0, (floor_top - hz) / 2])
    # the walls stop short of the bottom: only the floor touches what the pot stands on
    _ring_walls(body, m, hx - 0.005, hx - 0.005, -hz + 0.004, hz, 0.005, count=10)
    profile = shapes.container_profile(hx, 2 * hz, 0.005, hx - 0.002, floor_top + hz)
    shapes.draw_mesh(spec, body, name, *shapes.lathe(profile, 32), rgba=rgba, pos=(0, 0, -hz))
    if handles == "long":
        _collide(body, m, _BOX, size=[0.05, 0.011, 0.005], pos=[hx + 0.048, 0, hz - 0.01])
        _draw(body, _BOX, (0.1, 0.1, 0.1, 1), size=[0.05, 0.011, 0.005], pos=[hx + 0.048, 0, hz - 0.01])
    else:
        dark = tuple(0.7 * c for c in rgba[:3]) + (1.0,)
        for side in (1, -1):
            _collide(body, m, _BOX, size=[0.022, 0.009, 0.004], pos=[0, side * (hx + 0.009), hz - 0.008])
            # a loop handle: a bar out from the wall on two short arms
            y_out, z = side * (hx + 0.016), hz - 0.008
            _draw(body, _CAPSULE, dark, fromto=[-0.02, y_out, z, 0.02, y_out, z], size=[0.004, 0, 0])
            for x in (-0.02, 0.02):
                _draw(body, _CAPSULE, dark, fromto=[x, side * (hx - 0.002), z, x, y_out, z], size=[0.004, 0, 0])


def _bowl(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel, name: str, base_radius: float,
          rgba=None, material: str = "", band=None) -> None:
    rim, _, hz = m.half_extents
    floor_top = m.receptacle.floor
    _collide(body, m, _CYLINDER, size=[base_radius, (floor_top + hz) / 2, 0], pos=[0, 0, (floor_top - hz) / 2])
    _ring_walls(body, m, base_radius, rim - 0.002, floor_top, hz, 0.006)
    profile = shapes.container_profile(rim, 2 * hz, 0.006, base_radius, floor_top + hz)
    shapes.draw_mesh(spec, body, name, *shapes.lathe(profile, 32, textured=bool(material)), rgba=rgba,
                     material=material, pos=(0, 0, -hz))
    if band is not None:  # a glazed stripe just under the rim, outside and inside
        t0, t1 = 0.8, 0.92
        r0, r1 = (base_radius + t * (rim - base_radius) for t in (t0, t1))
        z0, z1 = (t * 2 * hz for t in (t0, t1))
        wall = 0.006
        outer = [(r0 + 0.0006, z0), (r1 + 0.0006, z1), (r1 - 0.0004, z1), (r0 - 0.0004, z0)]
        inner = [(r1 - wall - 0.0006, z1), (r0 - wall - 0.0006, z0), (r0 - wall + 0.0004, z0),
                 (r1 - wall + 0.0004, z1)]
        for part, ring in (("outer", outer), ("inner", inner)):
            verts, faces, _ = shapes.lathe(ring, 32)
            shapes.draw_mesh(spec, body, f"{name}_band_{part}", verts, faces, rgba=band, pos=(0, 0, -hz))


def _orange_pot(spec, body, m):
    _pot(spec, body, m, "orange_pot", (0.93, 0.4, 0.07, 1), handles="two")


def _steel_pot(spec, body, m):
    _pot(spec, body, m, "pot", (0.7, 0.71, 0.73, 1), handles="long")


def _ceramic_bowl(spec, body, m):
    _bowl(spec, body, m, "ceramic_bowl", 0.042, rgba=(0.93, 0.92, 0.87, 1), band=(0.2, 0.33, 0.66, 1))


WOODEN_BOWL_WOOD = textures.Wood(mean=(0.55, 0.36, 0.2), along_y=False, contrast=0.3)


def _wooden_bowl(spec, body, m):
    if spec.material("wooden_bowl_wood") is None:
        textures.add_material(spec, "wooden_bowl_wood", textures.wood_texture(WOODEN_BOWL_WOOD, size=128, seed=5),
                              specular=0.15)
    _bowl(spec, body, m, "wooden_bowl", 0.055, material="wooden_bowl_wood")


def _bell_pepper(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    _collide(body, m, _CYLINDER, size=[0.033, 0.032, 0])
    profile = [(0.0, -0.032), (0.02, -0.032), (0.03, -0.027), (0.033, -0.012), (0.033, 0.012), (0.030, 0.025),
               (0.02, 0.032), (0.006, 0.03), (0.0, 0.028)]
    lobes = lambda theta: 1.0 - 0.07 * (1 - np.cos(4 * theta)) / 2  # noqa: E731 - four lobes
    shapes.draw_mesh(spec, body, "bell_pepper", *shapes.lathe(profile, 32, lobes), rgba=(0.98, 0.8, 0.04, 1))
    _draw(body, _CYLINDER, (0.2, 0.45, 0.12, 1), size=[0.0045, 0.008, 0], pos=[0, 0, 0.034])


def _sponge(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    hx, hy, hz = m.half_extents
    _collide(body, m, _BOX, size=[hx, hy, hz])
    _draw(body, _BOX, (0.95, 0.82, 0.25, 1), size=[hx, hy, hz * 0.65], pos=[0, 0, -hz * 0.35])
    _draw(body, _BOX, (0.15, 0.55, 0.25, 1), size=[hx, hy, hz * 0.35], pos=[0, 0, hz * 0.65])


def _cup(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    r, _, hz = m.half_extents
    _collide(body, m, _CYLINDER, size=[r, hz, 0])
    profile = shapes.container_profile(r, 2 * hz, 0.004, r - 0.006, 0.006)
    shapes.draw_mesh(spec, body, "cup", *shapes.lathe(profile, 24), rgba=(0.78, 0.1, 0.12, 1), pos=(0, 0, -hz))


def _banana(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    # Two straight halves meeting at an angle: a curved fruit, which does not roll.
    _collide(body, m, _CAPSULE, fromto=[-0.075, -0.011, 0, 0.0, 0.011, 0], size=[0.017, 0, 0])
    _collide(body, m, _CAPSULE, fromto=[0.0, 0.011, 0, 0.075, -0.011, 0], size=[0.017, 0, 0])
    # drawn as three capsules along a gentle curve, its ends toward -y
    points = [(-0.075, -0.011), (-0.03, 0.008), (0.03, 0.008), (0.075, -0.011)]
    for (xa, ya), (xb, yb) in zip(points[:-1], points[1:]):
        _draw(body, _CAPSULE, (0.95, 0.85, 0.25, 1), fromto=[xa, ya, 0, xb, yb, 0], size=[0.017, 0, 0])
    _draw(body, _CAPSULE, (0.35, 0.27, 0.1, 1), fromto=[0.075, -0.011, 0, 0.087, -0.018, 0.002], size=[0.005, 0, 0])


def _toothpaste(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    # The tube (a flattened box) from -x, its cap at +x.
    _collide(body, m, _BOX, size=[0.075, 0.024, 0.016], pos=[-0.01, 0, 0])
    _collide(body, m, _CYLINDER, size=[0.012, 0.01, 0], pos=[0.075, 0, -0.004], quat=_ALONG_X)
    # A tube of elliptical section (4.8 x 3.2 cm) with rounded shoulders, a crimped seal at -x.
    # (the lathe's local x turns to vertical: 1.6 cm half height there, 2.4 cm half width along y)
    aspect = 0.016 / 0.024

    def ellipse(theta):
        return aspect / np.sqrt((aspect * np.sin(theta)) ** 2 + np.cos(theta) ** 2)

    tube = [(0.0, -0.082), (0.6, -0.082), (0.95, -0.075), (1.0, -0.06), (1.0, 0.052), (0.8, 0.062), (0.5, 0.065),
            (0.0, 0.065)]
    verts, faces, uvs = shapes.lathe([(0.024 * r, z) for r, z in tube], 24, ellipse)
    shapes.draw_mesh(spec, body, "toothpaste_tube", verts, faces, rgba=(0.96, 0.96, 0.95, 1), quat=_ALONG_X,
                     pos=(-0.01, 0, 0))
    verts, faces, _ = shapes.lathe([(0.0, -0.03), (0.0243, -0.03), (0.0243, 0.02), (0.0, 0.02)], 24, ellipse)
    shapes.draw_mesh(spec, body, "toothpaste_band", verts, faces, rgba=(0.82, 0.08, 0.1, 1), quat=_ALONG_X,
                     pos=(-0.01, 0, 0))
    _draw(body, _BOX, (0.93, 0.93, 0.92, 1), size=[0.005, 0.026, 0.0025], pos=[-0.095, 0, 0])  # the crimp
    _draw(body, _CYLINDER, (0.15, 0.3, 0.75, 1), size=[0.012, 0.01, 0], pos=[0.075, 0, -0.004], quat=_ALONG_X)


def _crayon(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    # A jumbo hexagonal crayon lying on a flat face; the tip at +x.
    _collide(body, m, _BOX, size=[0.06, 0.0175, 0.016], pos=[-0.0125, 0, 0])
    # corners on the y axis and flats top and bottom: 3.7 cm across corners, 3.2 cm across flats
    hexagon = [(0.0185 * np.cos(a), 0.0185 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    shapes.draw_mesh(spec, body, "crayon_body", *shapes.prism(hexagon, 0.12), rgba=(1.0, 0.5, 0.05, 1),
                     pos=(-0.0125, 0, 0))
    wrapper = [(y * 1.03, z * 1.03) for y, z in hexagon]
    shapes.draw_mesh(spec, body, "crayon_wrapper", *shapes.prism(wrapper, 0.07), rgba=(0.85, 0.35, 0.03, 1),
                     pos=(-0.02, 0, 0))
    for x in (-0.05, 0.01):
        band = [(y * 1.04, z * 1.04) for y, z in hexagon]
        shapes.draw_mesh(spec, body, "crayon_band", *shapes.prism(band, 0.004), rgba=(0.08, 0.08, 0.08, 1),
                         pos=(x, 0, 0))
    tip = shapes.lathe([(0.0, 0.0), (0.0165, 0.0), (0.006, 0.02), (0.0, 0.022)], 12)
    shapes.draw_mesh(spec, body, "crayon_tip", *tip, rgba=(1.0, 0.5, 0.05, 1), pos=(0.0475, 0, 0), quat=_ALONG_X)


def _spoon(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    # The bowl at +x rests on the table; the handle rises slightly to its end at -x.
    _collide(body, m, _BOX, size=[0.035, 0.022, 0.008], pos=[0.065, 0, 0])
    _collide(body, m, _CAPSULE, fromto=[-0.094, 0, -0.002, 0.03, 0, 0.0], size=[0.006, 0, 0])
    steel = (0.74, 0.75, 0.78, 1)
    _draw(body, _ELLIPSOID, steel, size=[0.036, 0.022, 0.008], pos=[0.064, 0, 0])
    _draw(body, _BOX, steel, size=[0.062, 0.0055, 0.0025], pos=[-0.032, 0, -0.001])
    _draw(body, _ELLIPSOID, steel, size=[0.014, 0.008, 0.0026], pos=[-0.088, 0, -0.002])


# -- objects of the bridge-like training scenes only (susie_bench.envs.widowx.training_scenes) ------------
CORN = ObjectModel("corn", (0.07, 0.021, 0.021), mass=0.08, friction=0.7, footprint=0.073)
LEMON = ObjectModel("lemon", (0.034, 0.026, 0.026), mass=0.06, friction=0.6, footprint=0.043)
BLOCK = ObjectModel("block", (0.02, 0.02, 0.02), mass=0.03, friction=0.6, footprint=0.029)
TIN = ObjectModel("tin", (0.028, 0.028, 0.035), mass=0.09, friction=0.5, footprint=0.03)
PLASTIC_BOWL = ObjectModel("plastic_bowl", (0.07, 0.07, 0.03), mass=0.08, friction=0.45, footprint=0.072,
                           receptacle=Receptacle((0.065, 0.065), floor=-0.025, deep=True), com=(0.0, 0.0, -0.012))
PAN = ObjectModel("pan", (0.085, 0.085, 0.02), mass=0.25, friction=0.4, footprint=0.09,
                  receptacle=Receptacle((0.08, 0.08), floor=-0.016, deep=True), com=(0.0, 0.0, -0.01))


def _corn(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    _collide(body, m, _CAPSULE, fromto=[-0.049, 0, 0, 0.049, 0, 0], size=[0.021, 0, 0])
    profile = [(0.0, -0.07), (0.012, -0.066), (0.019, -0.05), (0.021, -0.01), (0.018, 0.04), (0.011, 0.064),
               (0.0, 0.07)]
    kernels = lambda theta: 1.0 + 0.05 * np.cos(12 * theta)  # noqa: E731 - rows of kernels
    shapes.draw_mesh(spec, body, "corn_cob", *shapes.lathe(profile, 24, kernels)[:2], rgba=(0.96, 0.8, 0.2, 1),
                     quat=_ALONG_X)
    for k, angle in enumerate((-0.9, 0.9)):  # two husk leaves at the thick end
        _draw(body, _ELLIPSOID, (0.45, 0.62, 0.22, 1), size=[0.03, 0.012, 0.003],
              pos=[-0.05, 0.008 * np.sign(angle), 0.008], quat=[np.cos(angle / 4), 0, 0, np.sin(angle / 4)])


def _lemon(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    _collide(body, m, _ELLIPSOID, size=[0.034, 0.026, 0.026])
    profile = [(0.0, -0.034), (0.006, -0.031), (0.02, -0.022), (0.026, -0.005), (0.025, 0.012), (0.018, 0.026),
               (0.006, 0.032), (0.0, 0.034)]
    shapes.draw_mesh(spec, body, "lemon", *shapes.lathe(profile, 20)[:2], rgba=(0.98, 0.88, 0.15, 1), quat=_ALONG_X)


def _block(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    h = m.half_extents[0]
    _collide(body, m, _BOX, size=[h, h, h])
    _draw(body, _BOX, (0.85, 0.12, 0.12, 1), size=[h, h, h])


def _tin(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    r, _, hz = m.half_extents
    _collide(body, m, _CYLINDER, size=[r, hz, 0])
    _draw(body, _CYLINDER, (0.72, 0.73, 0.75, 1), size=[r, hz, 0])
    _draw(body, _CYLINDER, (0.15, 0.45, 0.2, 1), size=[r + 0.0005, hz * 0.6, 0])  # the label


def _plastic_bowl(spec, body, m):
    _bowl(spec, body, m, "plastic_bowl", 0.045, rgba=(0.2, 0.45, 0.85, 1))


def _pan(spec: mujoco.MjSpec, body: mujoco.MjsBody, m: ObjectModel) -> None:
    """A frying pan: a low round container with a long handle along +x."""
    hx, _, hz = m.half_extents
    floor_top = m.receptacle.floor
    _collide(body, m, _CYLINDER, size=[hx - 0.004, (floor_top + hz) / 2, 0], pos=[0, 0, (floor_top - hz) / 2])
    _ring_walls(body, m, hx - 0.01, hx - 0.003, floor_top, hz, 0.004, count=12)
    profile = shapes.container_profile(hx, 2 * hz, 0.004, hx - 0.008, floor_top + hz)
    shapes.draw_mesh(spec, body, "pan", *shapes.lathe(profile, 32)[:2], rgba=(0.16, 0.16, 0.18, 1), pos=(0, 0, -hz))
    _collide(body, m, _BOX, size=[0.045, 0.01, 0.005], pos=[hx + 0.043, 0, hz - 0.006])
    _draw(body, _BOX, (0.35, 0.22, 0.1, 1), size=[0.045, 0.01, 0.005], pos=[hx + 0.043, 0, hz - 0.006])


_BUILDERS: dict[str, tuple[ObjectModel, Callable]] = {
    model.name: (model, build) for model, build in (
        (EGGPLANT, _eggplant), (CARROT, _carrot), (PLATE, _plate), (POT, _steel_pot),
        (BELL_PEPPER, _bell_pepper), (ORANGE_POT, _orange_pot), (CERAMIC_BOWL, _ceramic_bowl),
        (SPONGE, _sponge), (CUP, _cup), (BANANA, _banana),
        (TOOTHPASTE, _toothpaste), (CRAYON, _crayon), (SPOON, _spoon), (WOODEN_BOWL, _wooden_bowl),
        (CORN, _corn), (LEMON, _lemon), (BLOCK, _block), (TIN, _tin), (PLASTIC_BOWL, _plastic_bowl), (PAN, _pan),
    )
}
OBJECTS: dict[str, ObjectModel] = {name: model for name, (model, _) in _BUILDERS.items()}


def _inertia(model: ObjectModel) -> list[float]:
    """Principal moments of a solid box of the object's bounding box and mass."""
    a, b, c = (2 * h for h in model.half_extents)
    return [model.mass / 12 * (b * b + c * c), model.mass / 12 * (a * a + c * c), model.mass / 12 * (a * a + b * b)]


def add_object(spec: mujoco.MjSpec, name: str, pos=(0.0, 0.0, 0.0)) -> mujoco.MjsBody:
    """Add the movable object ``name`` (a key of :data:`OBJECTS`) as a free body at ``pos``."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown object {name!r}; expected one of {sorted(_BUILDERS)}")
    model, build = _BUILDERS[name]
    body = spec.worldbody.add_body(name=name, pos=list(pos), explicitinertial=True, mass=model.mass,
                                   ipos=list(model.com), inertia=_inertia(model))
    body.add_freejoint(name=name)
    build(spec, body, model)
    return body


def rotation(quat) -> np.ndarray:
    """The 3x3 rotation matrix of a MuJoCo quaternion (w, x, y, z)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def half_height(name: str, quat) -> float:
    """Half the world-vertical extent of ``name``'s bounding box in the orientation ``quat``."""
    return float(np.abs(rotation(quat)[2]) @ np.asarray(OBJECTS[name].half_extents))
