"""The CALVIN play table as composable MjSpec parts: desk, drawer, cabinet with sliding door,
button + LED, switch + lightbulb, and the three blocks.

Each ``add_*`` function adds one part for a :class:`~susie_bench.envs.calvin.layout.SceneLayout`.
Geoms whose contacts the tasks ask about carry fixed names (``SURFACE_GEOMS``); everything else
fixed is "furniture".
"""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.calvin import layout as L
from susie_bench.envs.calvin.layout import SceneLayout, Wood

# Collision bits: 1 fixed world, 2 robot, 4 blocks, 8 moving furniture. Moving furniture slides
# inside fixed furniture without colliding with it; blocks collide with everything.
STATIC = dict(contype=1, conaffinity=2 | 4)
MOVING = dict(contype=8, conaffinity=2 | 4)
BLOCK = dict(contype=4, conaffinity=1 | 2 | 4 | 8)
VISUAL = dict(contype=0, conaffinity=0)

# Named surfaces that success tests refer to (geom name -> contact label).
SURFACE_GEOMS = {"table_top": "table", "slider_surface": "slider", "drawer_bottom": "drawer"}

# Joint names of the articulated furniture, as reported in ``info["joints"]``.
FURNITURE_JOINTS = {"slider": "sliding_door", "drawer": "drawer", "button": "button", "switch": "switch"}
LED_GEOM, LIGHTBULB_GEOM = "led", "lightbulb"
LIGHT_OFF = (1.0, 1.0, 1.0, 1.0)
LED_ON = (0.0, 1.0, 0.0, 1.0)
LIGHTBULB_ON = (1.0, 1.0, 0.0, 1.0)

_BOX = mujoco.mjtGeom.mjGEOM_BOX
CONTACT_TOLERANCE = 0.0005
_FURNITURE_FRICTION = [0.7, 0.005, 0.0001]
METAL = (0.55, 0.56, 0.58, 1.0)
WHITE_PLASTIC = (0.92, 0.92, 0.9, 1.0)


def _box(body, lo, hi, name: str = "", material: str = "", rgba=(0.5, 0.5, 0.5, 1), **kw) -> None:
    """Axis-aligned box given by two opposite corners, in the body frame."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    body.add_geom(
        name=name, type=_BOX, pos=list((lo + hi) / 2), size=list((hi - lo) / 2),
        material=material, rgba=list(rgba), friction=_FURNITURE_FRICTION, **kw,
    )


def _smooth_noise(rng: np.random.Generator, n: int, width: float) -> np.ndarray:
    """1-D noise with unit standard deviation, smooth over about ``width`` samples (periodic)."""
    kernel = np.exp(-0.5 * (np.arange(-3 * width, 3 * width + 1) / width) ** 2)
    noise = rng.normal(size=n)
    smooth = np.real(np.fft.ifft(np.fft.fft(noise) * np.fft.fft(kernel, n)))
    return (smooth - smooth.mean()) / smooth.std()


def wood_texture(wood: Wood, size: int = 256, seed: int = 0) -> np.ndarray:
    """Procedural wood: grain lines of the grain colour, gently meandering, with fine streaks.

    Returns a (size, size, 3) uint8 image whose grain lines run along the image's rows when
    ``wood.vertical`` is False and along its columns when True.
    """
    rng = np.random.default_rng(seed)
    across = np.linspace(0, 1, size, endpoint=False)[:, None]  # the coordinate the lines cross
    meander = 0.012 * _smooth_noise(rng, size, size / 10)[None, :]
    spacing = 0.004 * _smooth_noise(rng, size, size / 30)[:, None]  # uneven line spacing
    rings = 0.5 + 0.5 * np.cos(2 * np.pi * 26 * (across + spacing + meander))
    streaks = 0.12 * _smooth_noise(rng, size, 1.5)[:, None] + 0.04 * rng.normal(size=(size, size))
    t = np.clip(rings**4 + streaks, 0, 1)[..., None]
    colour = (1 - t) * np.asarray(wood.base) + t * np.asarray(wood.grain)
    image = np.clip(colour * 255, 0, 255).astype(np.uint8)
    return image.transpose(1, 0, 2).copy() if wood.vertical else image


def add_wood_material(spec: mujoco.MjSpec, name: str, wood: Wood, seed: int) -> str:
    image = wood_texture(wood, seed=seed)
    texture = spec.add_texture(
        name=f"{name}_texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1], height=image.shape[0], nchannel=3,
    )
    texture.data = image.tobytes()
    material = spec.add_material(name=name, texrepeat=[1, 1], texuniform=False, specular=0.1)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    return name


def add_desk(spec: mujoco.MjSpec, scene: SceneLayout, wood: str) -> None:
    world = spec.worldbody
    (x0, x1), (y0, y1), top = L.DESK_X, L.DESK_Y, L.TABLE_TOP_Z
    _box(world, (x0, y0, top - 0.04), (x1, y1, top), name="table_top", material=wood, **STATIC)
    for x in (x0 + 0.03, x1 - 0.03):
        for y in (y0 + 0.03, y1 - 0.03):
            _box(world, (x - 0.025, y - 0.025, 0), (x + 0.025, y + 0.025, top - 0.04),
                 material=wood, **VISUAL)
    # Housing under the desk top that the drawer slides in (visual frame; blocks never reach it).
    dx = scene.drawer_x
    for side in (-1, 1):
        xs = dx + side * 0.155
        _box(world, (xs - 0.006, -0.27, 0.21), (xs + 0.006, 0.18, top - 0.04), material=wood, **VISUAL)
    _box(world, (dx - 0.161, -0.27, 0.20), (dx + 0.161, 0.18, 0.21), material=wood, **VISUAL)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                   rgba=[0.42, 0.42, 0.44, 1], **STATIC)


def add_drawer(spec: mujoco.MjSpec, scene: SceneLayout, wood: str) -> None:
    """Drawer under the desk top, opening toward the robot (-y) by up to 0.22 m."""
    drawer = spec.worldbody.add_body(name="drawer", pos=[scene.drawer_x, L.DRAWER_Y, L.DRAWER_Z])
    drawer.add_joint(
        name=FURNITURE_JOINTS["drawer"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, -1, 0],
        range=[0, L.DRAWER_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=3.0, damping=20.0, armature=0.5,
    )
    _box(drawer, (-0.13, -0.25, -0.06), (0.13, 0.15, -0.05), name="drawer_bottom",
         material=wood, **MOVING)
    for x in (-0.14, 0.13):
        _box(drawer, (x, -0.25, -0.06), (x + 0.01, 0.15, 0.05), material=wood, **MOVING)
    _box(drawer, (-0.14, 0.15, -0.06), (0.14, 0.16, 0.05), material=wood, **MOVING)
    _box(drawer, (-0.15, -0.27, -0.09), (0.15, -0.25, 0.07), name="drawer_front",
         material=wood, **MOVING)
    # Handle: a bar low on the front on two 7.5 cm standoffs, so closed fingers can dip behind
    # it (at y ~ -0.32) and pull while the hand stays clear of the desk's front edge above.
    _box(drawer, (-0.07, -0.36, -0.072), (0.07, -0.345, -0.048), name="drawer_handle",
         rgba=METAL, **MOVING)
    for x in (-0.06, 0.06):
        _box(drawer, (x - 0.006, -0.345, -0.066), (x + 0.006, -0.27, -0.054), rgba=METAL, **MOVING)


def add_cabinet(spec: mujoco.MjSpec, scene: SceneLayout, wood: str, door_wood: str) -> None:
    """Cabinet at the back of the desk: shelf (the "slider" surface) behind a sliding door,
    a solid section carrying the switch, and a top plate carrying the LED and lightbulb."""
    world = spec.worldbody
    (cx0, cx1), (cy0, cy1) = scene.cabinet_x, L.CABINET_Y
    (sx0, sx1), top, base = scene.slider_x, L.CABINET_TOP_Z, L.TABLE_TOP_Z
    _box(world, (sx0, L.SLIDER_Y[0], base - 0.01), (sx1, L.SLIDER_Y[1], L.SLIDER_SURFACE_Z),
         name="slider_surface", material=wood, **STATIC)
    _box(world, (cx0, cy1 - 0.02, base), (cx1, cy1, top), material=wood, **STATIC)  # back
    _box(world, (cx0, cy0, top), (cx1, cy1, top + 0.01), material=wood, **STATIC)  # top plate
    _box(world, (cx0, cy0, base), (cx0 + 0.02, cy1, top), material=wood, **STATIC)  # sides
    _box(world, (cx1 - 0.02, cy0, base), (cx1, cy1, top), material=wood, **STATIC)
    # Solid section on the switch side, between the shelf and the side wall.
    lo, hi = (sx1, cx1 - 0.02) if scene.switch_x > sx1 else (cx0 + 0.02, sx0)
    _box(world, (lo, cy0, base), (hi, cy1 - 0.02, top), material=wood, **STATIC)

    door = world.add_body(name="sliding_door", pos=[scene.door_origin_x, L.DOOR_Y, 0.535])
    door.add_joint(
        name=FURNITURE_JOINTS["slider"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-1, 0, 0],
        range=[0, scene.slider_travel], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=2.0, damping=10.0, armature=0.3,
    )
    half = scene.slider_travel / 2
    _box(door, (-0.005, -0.005, -0.085), (2 * half + 0.005, 0.005, 0.085), name="door_panel",
         material=door_wood, **MOVING)
    _box(door, (half - 0.012, -0.035, -0.03), (half + 0.012, -0.005, 0.03), name="door_handle",
         rgba=METAL, **MOVING)


def add_button(spec: mujoco.MjSpec, scene: SceneLayout) -> None:
    """Spring-loaded push button on the desk; its LED sits on top of the cabinet."""
    world = spec.worldbody
    x, y, top = scene.button_x, L.BUTTON_Y, L.TABLE_TOP_Z
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, y, top + 0.005],
                   size=[0.035, 0.005, 0], rgba=[0.2, 0.2, 0.22, 1], **STATIC)
    button = world.add_body(name="button", pos=[x, y, top + 0.02], gravcomp=1.0)
    button.add_joint(
        name=FURNITURE_JOINTS["button"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, -1],
        range=[0, L.BUTTON_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        stiffness=[400.0, 0.0, 0.0], springref=0.0, damping=5.0, armature=0.05,
    )
    button.add_geom(name="button_cap", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.026, 0.01, 0],
                    rgba=[0.1, 0.55, 0.15, 1], mass=0.05, friction=_FURNITURE_FRICTION, **MOVING)
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, L.LED_Y, L.LIGHT_Z - 0.01],
                   size=[0.028, 0.004, 0], rgba=[0.15, 0.15, 0.15, 1], **VISUAL)
    world.add_geom(name=LED_GEOM, type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, pos=[x, L.LED_Y, L.LIGHT_Z - 0.006],
                   size=[0.024, 0.024, 0.012], rgba=list(LIGHT_OFF), **VISUAL)


def add_switch(spec: mujoco.MjSpec, scene: SceneLayout) -> None:
    """Vertical slide switch on the cabinet front; its lightbulb sits on top of the cabinet."""
    world = spec.worldbody
    x, y_face = scene.switch_x, L.CABINET_Y[0]
    z0 = 0.47
    _box(world, (x - 0.007, y_face - 0.002, z0 - 0.015), (x + 0.007, y_face, z0 + L.SWITCH_TRAVEL + 0.015),
         rgba=(0.1, 0.1, 0.1, 1), **VISUAL)
    switch = world.add_body(name="switch", pos=[x, y_face, z0], gravcomp=1.0)
    switch.add_joint(
        name=FURNITURE_JOINTS["switch"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
        range=[0, L.SWITCH_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=2.0, damping=10.0, armature=0.1,
    )
    # The knob stands 5 cm proud of the cabinet face so the hand can pinch it without touching
    # the face, then slide it up.
    _box(switch, (-0.025, -0.05, -0.012), (0.025, -0.002, 0.012), name="switch_knob",
         rgba=WHITE_PLASTIC, mass=0.05, **MOVING)
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, L.LIGHTBULB_Y, L.LIGHT_Z - 0.012],
                   size=[0.012, 0.006, 0], rgba=METAL, **VISUAL)
    world.add_geom(name=LIGHTBULB_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                   pos=[x, L.LIGHTBULB_Y, L.LIGHT_Z + 0.012], size=[0.02, 0, 0],
                   rgba=list(LIGHT_OFF), **VISUAL)


def add_blocks(spec: mujoco.MjSpec, scene: SceneLayout) -> None:
    """The red, blue and pink blocks: free 1 kg boxes (CALVIN's mass) with friction 0.7."""
    for i, name in enumerate(L.BLOCK_NAMES):
        block = spec.worldbody.add_body(name=name, pos=[0.1 * i, -0.1, L.BLOCK_REST_Z])
        block.add_freejoint(name=name)
        block.add_geom(
            name=name, type=_BOX, size=list(scene.block_extent(name) / 2), mass=1.0,
            rgba=[*L.BLOCK_COLORS[name], 1.0], friction=[0.7, 0.005, 0.0001], **BLOCK,
            # Report contacts from 0.5 mm apart without pushing (margin = gap makes them
            # inactive until they penetrate): a block set down exactly on a surface "touches"
            # it from the first step, not only once it has sunk in under gravity.
            margin=CONTACT_TOLERANCE, gap=CONTACT_TOLERANCE,
        )
