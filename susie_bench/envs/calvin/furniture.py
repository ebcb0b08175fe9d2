"""The CALVIN play table as composable MjSpec parts: desk with drawer, cabinet with shelf and
sliding door, button + LED, switch + lightbulb, the three blocks, the floor.

Each ``add_*`` function adds one part for a :class:`~susie_bench.envs.calvin.geometry.SceneLayout`.
Geoms are named so that contacts get CALVIN's labels (:func:`contact_label`): the desk and the
cabinet around the shelf are one "table" (CALVIN's base link), the shelf plank is the "slider",
every part of the drawer is the "drawer"; any other furniture is "furniture".
"""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.calvin.geometry import SceneLayout, Wood

# Collision bits: 1 fixed world, 2 robot, 4 blocks, 8 moving furniture. Moving furniture slides
# inside fixed furniture without colliding with it; blocks collide with everything.
STATIC = dict(contype=1, conaffinity=2 | 4)
MOVING = dict(contype=8, conaffinity=2 | 4)
BLOCK = dict(contype=4, conaffinity=1 | 2 | 4 | 8)
VISUAL = dict(contype=0, conaffinity=0)
FLOOR_GROUP = 2  # the floor's geom group: drawn last (the other drawn geoms are in groups 0 and 1)

# Geom name prefixes -> contact labels that success tests refer to.
TABLE_PREFIX, DRAWER_PREFIX, SLIDER_GEOM = "table/", "drawer/", "slider_surface"

# Joint names of the articulated furniture, as reported in ``info["joints"]``.
FURNITURE_JOINTS = {"slider": "sliding_door", "drawer": "drawer", "button": "button", "switch": "switch"}
LED_GEOM, LIGHTBULB_GEOM = "led", "lightbulb"
LIGHT_OFF = (1.0, 1.0, 1.0, 1.0)
LED_ON = (0.0, 1.0, 0.0, 1.0)
LIGHTBULB_ON = (1.0, 1.0, 0.0, 1.0)

_BOX = mujoco.mjtGeom.mjGEOM_BOX
CONTACT_TOLERANCE = 0.0005
_FURNITURE_FRICTION = [0.5, 0.005, 0.0001]  # CALVIN's table links: lateral friction 0.5
# CALVIN's colours: grey handles (their rendered grey over the faces' shading), a mid-grey
# switch, a black button.
HANDLE_GREY = (0.29, 0.29, 0.29, 1.0)
SWITCH_GREY = (0.4, 0.4, 0.4, 1.0)
BUTTON_BLACK = (0.0, 0.0, 0.0, 1.0)
# Floor: CALVIN's checker of 0.5 m squares, texels 222 and 255.
FLOOR_DARK, FLOOR_LIGHT = (222 / 255,) * 3, (1.0, 1.0, 1.0)
FLOOR_SQUARE = 0.5

# The slanted front's frame: local x = world x, local y up the slope, local z out of it.
_SLOPE_QUAT = [float(np.cos(L.SLOPE_ANGLE / 2)), float(np.sin(L.SLOPE_ANGLE / 2)), 0.0, 0.0]
# The switch frame: local y out of the slope, local z down it (150 deg about x).
_SWITCH_ANGLE = np.pi / 2 + L.SLOPE_ANGLE
_SWITCH_QUAT = [float(np.cos(_SWITCH_ANGLE / 2)), float(np.sin(_SWITCH_ANGLE / 2)), 0.0, 0.0]


def contact_label(geom_name: str) -> str | None:
    """CALVIN's name for what a furniture geom is part of, or None for other furniture."""
    if geom_name.startswith(TABLE_PREFIX):
        return "table"
    if geom_name.startswith(DRAWER_PREFIX):
        return "drawer"
    if geom_name == SLIDER_GEOM:
        return "slider"
    return None


def _box(body, lo, hi, name: str = "", material: str = "", rgba=(0.5, 0.5, 0.5, 1), **kw) -> None:
    """Axis-aligned box given by two opposite corners, in the body frame."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    body.add_geom(
        name=name, type=_BOX, pos=list((lo + hi) / 2), size=list((hi - lo) / 2),
        material=material, rgba=list(rgba), friction=_FURNITURE_FRICTION, **kw,
    )


def _prism(spec: mujoco.MjSpec, body, name: str, x: tuple[float, float], polygon_yz, material: str,
           **kw) -> None:
    """A convex polygon in the (y, z) plane extruded over ``x``: a textured mesh geom (one set
    of vertices per face, so each face gets its own planar texture coordinates)."""
    poly = np.asarray(polygon_yz, float)
    (ay, az), (by, bz) = poly[1] - poly[0], poly[2] - poly[1]
    if ay * bz - az * by < 0:  # the 2-d cross product (numpy 2 deprecates np.cross on 2-d)
        poly = poly[::-1]  # counter-clockwise seen from +x
    n = len(poly)
    verts, faces, uvs = [], [], []

    def face(points, uv):
        start = len(verts)
        verts.extend(points)
        uvs.extend(uv)
        faces.extend([start, start + i, start + i + 1] for i in range(1, len(points) - 1))

    x0, x1 = x
    face([(x1, y, z) for y, z in poly], [(y, z) for y, z in poly])  # +x end, ccw from +x
    face([(x0, y, z) for y, z in poly[::-1]], [(y, z) for y, z in poly[::-1]])
    for i in range(n):  # the sides, outward by the polygon's winding
        (ya, za), (yb, zb) = poly[i], poly[(i + 1) % n]
        along = float(np.hypot(yb - ya, zb - za))
        face([(x0, ya, za), (x0, yb, zb), (x1, yb, zb), (x1, ya, za)],
             [(x0, 0.0), (x0, along), (x1, along), (x1, 0.0)])
    mesh = spec.add_mesh(name=f"{name}_mesh")
    mesh.uservert = np.asarray(verts, float).ravel().tolist()
    mesh.userface = np.asarray(faces, int).ravel().tolist()
    mesh.usertexcoord = (np.asarray(uvs, float) / 0.5).ravel().tolist()  # one texture per 0.5 m
    mesh.userfacetexcoord = mesh.userface
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, material=material,
                  friction=_FURNITURE_FRICTION, **kw)


def _smooth_noise(rng: np.random.Generator, n: int, width: float) -> np.ndarray:
    """1-D noise with unit standard deviation, smooth over about ``width`` samples (periodic)."""
    kernel = np.exp(-0.5 * (np.arange(-3 * width, 3 * width + 1) / width) ** 2)
    noise = rng.normal(size=n)
    smooth = np.real(np.fft.ifft(np.fft.fft(noise) * np.fft.fft(kernel, n)))
    return (smooth - smooth.mean()) / smooth.std()


def wood_texture(wood: Wood, size: int = 256, seed: int = 0) -> np.ndarray:
    """Procedural wood: grain lines of the grain colour, gently meandering, with fine streaks.

    Returns a (size, size, 3) uint8 image whose grain lines run along the image's rows when
    ``wood.along_y`` is False and along its columns when True (MuJoCo maps a box face's
    texture rows along world x on horizontal faces). About 27% of it is grain, which
    :attr:`Wood.base` allows for so the mean colour is ``wood.mean``.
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
    return image.transpose(1, 0, 2).copy() if wood.along_y else image


def add_wood_material(spec: mujoco.MjSpec, name: str, wood: Wood, seed: int) -> str:
    image = wood_texture(wood, seed=seed)
    texture = spec.add_texture(
        name=f"{name}_texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1], height=image.shape[0], nchannel=3,
    )
    texture.data = image.tobytes()
    material = spec.add_material(name=name, texrepeat=[1, 1], texuniform=False, specular=0.05)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    return name


def add_floor(spec: mujoco.MjSpec) -> None:
    texture = spec.add_texture(
        name="floor_texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64, height=64,  # sharp edges when magnified
        rgb1=list(FLOOR_LIGHT), rgb2=list(FLOOR_DARK),
    )
    # One texture tile holds 2 x 2 squares; uniform mapping repeats it per metre.
    material = spec.add_material(name="floor", texrepeat=[1 / (2 * FLOOR_SQUARE)] * 2, texuniform=True,
                                 specular=0.0)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    # A plane's third size is its grid spacing for rendering: one quad per checker square
    # (400 in all; 0.1 drew 10,000, the dearest thing in a frame) gives the same pixels (a
    # coarser grid moves a pixel by one level now and then). In FLOOR_GROUP so that the
    # renderers draw it after everything else and skip its hidden parts (see
    # rendering.MultiCameraRenderer's draw_last_group). Neither changes the physics.
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, FLOOR_SQUARE],
                            material="floor", group=FLOOR_GROUP, **STATIC)


def add_desk(spec: mujoco.MjSpec, scene: SceneLayout, wood: str) -> None:
    """The desk: a 4 cm slab on four legs, over a body that holds the drawer's cavity."""
    world = spec.worldbody
    (x0, x1), (y0, y1), top = L.DESK_X, L.DESK_Y, L.TABLE_TOP_Z
    slab, body_z = L.DESK_SLAB_Z, L.DESK_BODY_Z
    # The slab, with the recess at the back that the shelf plank fills (so a block on the plank
    # touches the plank, not the desk under it).
    (sx0, sx1), (py0, py1), recess = scene.slider_x, L.SLIDER_Y, L.SLIDER_RECESS_Z
    slab_parts = {
        "top": ((x0, y0, recess), (x1, py0, top)),
        "top_back": ((x0, py1, recess), (x1, y1, top)),
        "top_left": ((x0, py0, recess), (sx0, py1, top)),
        "top_right": ((sx1, py0, recess), (x1, py1, top)),
        "slab": ((x0, y0, slab), (x1, y1, recess)),
    }
    for name, (lo, hi) in slab_parts.items():
        _box(world, lo, hi, name=TABLE_PREFIX + name, material=wood, **STATIC)
    lx, ly = L.LEG_SIZE
    for xa, xb in ((x0, x0 + lx), (x1 - lx, x1)):
        for ya, yb in ((y0, y0 + ly), (y1 - ly, y1)):
            _box(world, (xa, ya, 0), (xb, yb, slab), material=wood, **VISUAL)
    # The body between the legs, inset 2 cm front and back, solid except the drawer's cavity.
    by0, by1 = y0 + L.DESK_BODY_INSET, y1 - L.DESK_BODY_INSET
    cx0, cx1 = scene.drawer_x - L.DRAWER_HALF_WIDTH + 0.02, scene.drawer_x + L.DRAWER_HALF_WIDTH - 0.02
    parts = {
        "body_left": ((x0 + lx, by0, body_z), (cx0, by1, slab)),
        "body_right": ((cx1, by0, body_z), (x1 - lx, by1, slab)),
        "body_under_drawer": ((cx0, by0, body_z), (cx1, by1, L.DRAWER_Z)),
        "body_behind_drawer": ((cx0, L.DRAWER_BACK_Y, L.DRAWER_Z), (cx1, by1, slab)),
    }
    for name, (lo, hi) in parts.items():
        _box(world, lo, hi, name=TABLE_PREFIX + name, material=wood, **STATIC)


def add_drawer(spec: mujoco.MjSpec, scene: SceneLayout, wood: str) -> None:
    """Drawer in the desk body, its front flush with the desk's, opening toward the robot (-y)
    by up to 0.22 m; a U-shaped handle stands 8 cm proud of the front."""
    drawer = spec.worldbody.add_body(name="drawer", pos=[scene.drawer_x, L.DRAWER_Y, L.DRAWER_Z])
    drawer.add_joint(
        name=FURNITURE_JOINTS["drawer"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, -1, 0],
        range=[0, L.DRAWER_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=3.0, damping=20.0, armature=0.5,
    )
    w, front, back = L.DRAWER_HALF_WIDTH, L.DESK_Y[0], L.DRAWER_BACK_Y
    inner_front, height = front + 0.02, L.TABLE_TOP_Z - 0.04 - L.DRAWER_Z  # up to the slab
    floor = L.DRAWER_FLOOR_Z - L.DRAWER_Z
    parts = {
        "front": ((-w, front, -0.02), (w, inner_front, height)),
        "bottom": ((-w + 0.02, inner_front, 0), (w - 0.02, back, floor)),
        "left": ((-w + 0.02, inner_front, 0), (-w + 0.04, back, height)),
        "right": ((w - 0.04, inner_front, 0), (w - 0.02, back, height)),
        "back": ((-w + 0.04, back - 0.02, 0), (w - 0.04, back, height)),
    }
    for name, (lo, hi) in parts.items():
        _box(drawer, lo, hi, name=DRAWER_PREFIX + name, material=wood, **MOVING)
    (hx0, hx1), (hy0, hy1), (hz0, hz1) = L.DRAWER_HANDLE
    hz0, hz1, t = hz0 - L.DRAWER_Z, hz1 - L.DRAWER_Z, L.DRAWER_HANDLE_BAR
    handle = {
        "handle_bar": ((hx0, hy0, hz0), (hx1, hy0 + t, hz1)),
        "handle_left": ((hx0, hy0 + t, hz0), (hx0 + t, hy1, hz1)),
        "handle_right": ((hx1 - t, hy0 + t, hz0), (hx1, hy1, hz1)),
    }
    for name, (lo, hi) in handle.items():
        _box(drawer, lo, hi, name=DRAWER_PREFIX + name, rgba=HANDLE_GREY, **MOVING)


def _solid_section_profile() -> list[tuple[float, float]]:
    """(y, z) side profile of the cabinet's solid sections: slanted front, flat top, back."""
    (fy, by), base, top = L.CABINET_Y, L.TABLE_TOP_Z, L.CABINET_TOP_Z
    return [(fy, base), (by, base), (by, top), (fy + (top - base) / np.tan(L.SLOPE_ANGLE), top)]


def add_cabinet(spec: mujoco.MjSpec, scene: SceneLayout, wood: str, door_wood: str) -> None:
    """Cabinet across the back of the desk: solid sections with a 60 deg slanted front either
    side of the shelf opening (one carries the switch), a back wall and a top plate over the
    shelf (the "slider" surface), the sliding door on the slope."""
    world = spec.worldbody
    (sx0, sx1), (dx0, dx1) = scene.slider_x, L.DESK_X
    base, top = L.TABLE_TOP_Z, L.CABINET_TOP_Z
    _box(world, (sx0, L.SLIDER_Y[0], L.SLIDER_RECESS_Z), (sx1, L.SLIDER_Y[1], L.SLIDER_SURFACE_Z),
         name=SLIDER_GEOM, material=wood, **STATIC)
    for i, x in enumerate(((dx0, sx0), (sx1, dx1))):
        _prism(spec, world, f"{TABLE_PREFIX}solid_section_{i}", x, _solid_section_profile(), wood, **STATIC)
    _box(world, (sx0, L.BACK_WALL_Y, base), (sx1, L.CABINET_Y[1], top), name=TABLE_PREFIX + "back_wall",
         material=wood, **STATIC)
    # The top plate's front edge continues the slope.
    plate_front = L.TOP_PLATE_Y + (top - L.TOP_PLATE_Z) / np.tan(L.SLOPE_ANGLE)
    _prism(spec, world, TABLE_PREFIX + "top_plate", (sx0, sx1),
           [(L.TOP_PLATE_Y, L.TOP_PLATE_Z), (L.BACK_WALL_Y, L.TOP_PLATE_Z), (L.BACK_WALL_Y, top),
            (plate_front, top)], wood, **STATIC)

    door = world.add_body(name="sliding_door", pos=[scene.door_origin_x, *L.DOOR_ORIGIN_YZ], quat=_SLOPE_QUAT)
    door.add_joint(
        name=FURNITURE_JOINTS["slider"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-1, 0, 0],
        range=[0, scene.slider_travel], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=2.0, damping=10.0, armature=0.3,
    )
    width, along, thick = L.DOOR_SIZE
    _box(door, (0, -along / 2, 0), (width, along / 2, thick), name="door_panel", material=door_wood, **MOVING)
    (hx0, hx1), (hy0, hy1), (hz0, hz1), t = L.DOOR_HANDLE_X, L.DOOR_HANDLE_Y, L.DOOR_HANDLE_Z, L.DOOR_HANDLE_BAR
    loop = {  # a rectangular loop standing out of the panel
        "door_handle": ((hx0, hy0, hz1 - t), (hx1, hy1, hz1)),
        "door_handle_low": ((hx0, hy0, hz0), (hx1, hy0 + t, hz1 - t)),
        "door_handle_high": ((hx0, hy1 - t, hz0), (hx1, hy1, hz1 - t)),
    }
    for name, (lo, hi) in loop.items():
        _box(door, lo, hi, name=name, rgba=HANDLE_GREY, **MOVING)


def add_button(spec: mujoco.MjSpec, scene: SceneLayout) -> None:
    """Spring-loaded black push button in a wooden collar on the desk; its LED is a bar on the
    cabinet top above it."""
    world = spec.worldbody
    x, y, top = scene.button_x, L.BUTTON_Y, L.TABLE_TOP_Z
    inner, outer, height = L.BUTTON_COLLAR
    # The collar as 12 ring segments (MuJoCo collides with convex hulls, so no single mesh).
    angles = np.linspace(0, 2 * np.pi, 13)
    for k, (a, b) in enumerate(zip(angles[:-1], angles[1:])):
        corners = [(r * np.cos(t), r * np.sin(t)) for r in (inner, outer) for t in (a, b)]
        segment = spec.add_mesh(name=f"button_collar_{k}")
        segment.uservert = [c for z in (0.0, height) for px, py in corners for c in (px, py, z)]
        world.add_geom(name=f"{TABLE_PREFIX}button_collar_{k}", type=mujoco.mjtGeom.mjGEOM_MESH,
                       meshname=segment.name, pos=[x, y, top], rgba=[*scene.desk_wood.mean, 1],
                       friction=_FURNITURE_FRICTION, **STATIC)
    button = world.add_body(name="button", pos=[x, y, top + height], gravcomp=1.0)
    button.add_joint(
        name=FURNITURE_JOINTS["button"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, -1],
        range=[0, L.BUTTON_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        stiffness=[400.0, 0.0, 0.0], springref=0.0, damping=5.0, armature=0.05,
    )
    button.add_geom(name="button_cap", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, L.BUTTON_HEIGHT / 2],
                    size=[L.BUTTON_RADIUS, L.BUTTON_HEIGHT / 2, 0], rgba=list(BUTTON_BLACK), mass=0.05,
                    friction=_FURNITURE_FRICTION, **MOVING)
    lx, ly, lz = L.LED_SIZE
    world.add_geom(name=LED_GEOM, type=_BOX, pos=[x, L.LED_Y, L.LIGHT_Z + lz / 2],
                   size=[lx / 2, ly / 2, lz / 2], rgba=list(LIGHT_OFF), **VISUAL)


def add_switch(spec: mujoco.MjSpec, scene: SceneLayout) -> None:
    """The switch: a 12 cm grey bar on two posts, sliding up the cabinet's slanted front by
    0.088 m; its lightbulb is a dome on the cabinet top above it."""
    world = spec.worldbody
    switch = world.add_body(name="switch", pos=[scene.switch_x, *L.SWITCH_ORIGIN_YZ], quat=_SWITCH_QUAT,
                            gravcomp=1.0)
    switch.add_joint(
        name=FURNITURE_JOINTS["switch"], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, -1],
        range=[0, L.SWITCH_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        frictionloss=2.0, damping=10.0, armature=0.1,
    )
    half, (out0, out1), (z0, z1), post = L.SWITCH_BAR_X, L.SWITCH_BAR_OUT, L.SWITCH_BAR_ALONG, L.SWITCH_POST_WIDTH
    _box(switch, (-half, out0, z0), (half, out1, z1), name="switch_bar", rgba=SWITCH_GREY, mass=0.05, **MOVING)
    for name, (xa, xb) in (("switch_post_left", (-half, -half + post)), ("switch_post_right", (half - post, half))):
        _box(switch, (xa, 0, z0), (xb, out0, z1), name=name, rgba=SWITCH_GREY, mass=0.02, **MOVING)
    rx, ry, rz = L.LIGHTBULB_RADII
    world.add_geom(name=LIGHTBULB_GEOM, type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                   pos=[scene.switch_x, L.LIGHTBULB_Y, L.LIGHT_Z + rz], size=[rx, ry, rz],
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
