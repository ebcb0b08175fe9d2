"""Bridge-like training scenes: a seeded family of toy kitchens and tabletops for the robot data.

BridgeData V2 was recorded in many toy kitchens and on many tabletops; the SuSIE paper's scene
A is one of that kind, scenes B and C are not. :func:`training_scene` ``(k)`` builds scene
``bridge-<k>`` (``WidowXEnv("bridge-3")``), drawn from a generator seeded with ``k`` alone:

* a **kind**, in turn: a toy sink in a counter (with a drying rack half the time), a counter
  with a toy stove, a plain counter before a backsplash, a wooden table before a wall;
* **looks**: counter plastics, table woods, backsplash tiles, brick or panelled walls, each
  colour drawn from its palette, the lights' strength and direction, the camera's pose within a
  few centimetres and degrees of the BridgeData calibration the paper's scenes use;
* **objects**: two or three containers and two to four things to move, from
  :data:`TRAINING_OBJECTS`: scene A's kind (eggplant, carrot, plate, steel pot), the objects the
  paper calls seen in the robot data (bell pepper, orange pot, spoon) and new ones (corn,
  lemon, a toy block, a tin, a plastic bowl, a frying pan), placed anew at every reset.

What they never hold: scene B's and C's novel objects (:data:`HELD_OUT_OBJECTS`: the ceramic
bowl, the toothpaste, the crayon, the wooden bowl, and B's distractors: sponge, cup, banana),
their table cloths and backgrounds (scene B's light wood and striped curtain, scene C's
gingham; :data:`HELD_OUT_TEXTURES`: no striped or checked texture is made here, and every table
wood keeps clear of scene B's colour). ``tests/test_widowx_data.py`` checks this for every
training scene.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from susie_bench.envs.widowx import furniture, placement, textures
from susie_bench.envs.widowx.furniture import DryingRack, Tabletop, ToySink, ToyStove
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.envs.widowx.scene import SINK_CAMERA, TABLETOP_CAMERA, Camera, Region, SceneLayout, Spot

KINDS = ("sink", "stove", "counter", "table")
SCENE_COUNT = 16  # bridge-0 .. bridge-15: the collector's default family (every kind four times)
CONTAINERS = ("plate", "pot", "orange_pot", "plastic_bowl", "pan")
GRASPABLE = ("eggplant", "carrot", "bell_pepper", "spoon", "corn", "lemon", "block", "tin")
TRAINING_OBJECTS = CONTAINERS + GRASPABLE
HELD_OUT_OBJECTS = ("ceramic_bowl", "toothpaste", "crayon", "wooden_bowl", "sponge", "cup", "banana")
# The texture kinds made here (each scene's ``looks`` lists its textures as (kind, colour)).
TEXTURE_KINDS = ("speckle", "wood", "tiles", "bricks", "panels")
# Scene B's table wood and curtain, scene C's cloth: kinds never used, colours kept away from.
HELD_OUT_TEXTURES = {"B table": ("wood", (0.74, 0.6, 0.44)), "B curtain": ("stripes", None),
                     "C cloth": ("gingham", (0.1, 0.3, 0.75))}
MIN_COLOUR_DISTANCE = 0.12  # RGB in [0, 1] between a training table's wood and scene B's

_COUNTERS = [(0.93, 0.9, 0.83), (0.95, 0.95, 0.93), (0.82, 0.84, 0.86), (0.86, 0.92, 0.96), (0.93, 0.88, 0.78),
             (0.78, 0.8, 0.74)]
_BASINS = [(0.6, 0.62, 0.66), (0.72, 0.73, 0.75), (0.5, 0.52, 0.55)]
_WOODS = [(0.55, 0.38, 0.24), (0.45, 0.3, 0.2), (0.62, 0.45, 0.32), (0.52, 0.5, 0.46), (0.38, 0.26, 0.17),
          (0.66, 0.48, 0.36)]
_TILES = [(0.62, 0.78, 0.86), (0.9, 0.9, 0.88), (0.72, 0.85, 0.72), (0.93, 0.86, 0.7), (0.55, 0.62, 0.78)]
_BRICKS = [(0.62, 0.32, 0.24), (0.75, 0.7, 0.62), (0.55, 0.4, 0.35)]
_PAINTS = [(0.75, 0.82, 0.72), (0.9, 0.82, 0.7), (0.7, 0.76, 0.86), (0.92, 0.92, 0.9)]


@dataclass(frozen=True)
class Looks:
    """What a training scene looks like: its textures as (role, kind, mean colour), its light."""

    textures: tuple[tuple[str, str, tuple[float, float, float]], ...]
    key_light: float  # diffuse strength
    ambient: float
    light_dir: tuple[float, float, float]


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _jitter_camera(rng: np.random.Generator, base: Camera, yaw_range=(-0.05, 0.05)) -> Camera:
    """``base`` moved by up to 2 cm and turned by up to 3 degrees (the yaw within ``yaw_range``)."""
    eye = np.asarray(base.eye) + rng.uniform(-0.02, 0.02, 3)
    forward = np.asarray(base.forward, float)
    forward = forward / np.linalg.norm(forward)
    yaw, pitch = rng.uniform(*yaw_range), rng.uniform(-0.05, 0.05)
    c, s = np.cos(yaw), np.sin(yaw)
    forward = np.array([c * forward[0] - s * forward[1], s * forward[0] + c * forward[1], forward[2] + pitch])
    return Camera(eye=tuple(float(v) for v in eye), forward=tuple(float(v) for v in forward))


def _objects(rng: np.random.Generator, kind: str) -> tuple[str, ...]:
    """The plate, one more container (beside a sink: the steel pot or the plastic bowl) and two
    or three things to move (two in a sink)."""
    others = ("pot", "plastic_bowl") if kind == "sink" else tuple(c for c in CONTAINERS if c != "plate")
    containers = ["plate", _pick(rng, others)]
    # a 30 cm basin holds the plate and two things (not the 20 cm spoon)
    pool = [name for name in GRASPABLE if kind != "sink" or name != "spoon"]
    things = list(rng.choice(pool, size=2 if kind == "sink" else int(rng.integers(2, 4)), replace=False))
    return tuple(str(name) for name in containers + things)


# Body-frame boxes (x0, x1, y0, y1) round the containers' handles, which their bounding boxes
# (OBJECTS[...].half_extents) leave out: the training scenes' sampler keeps these apart.
HANDLE_BOXES = {
    "pot": (-0.08, 0.178, -0.08, 0.08),
    "orange_pot": (-0.08, 0.08, -0.098, 0.098),
    "pan": (-0.085, 0.175, -0.085, 0.085),
}


def placement_footprint(name: str, x: float, y: float, yaw: float) -> np.ndarray:
    """(4, 2) corners of what ``name`` covers seen from above, its handles included."""
    if name not in HANDLE_BOXES:
        return placement.footprint(name, x, y, yaw)
    x0, x1, y0, y1 = HANDLE_BOXES[name]
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[x1, y1], [x0, y1], [x0, y0], [x1, y0]])
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


_GRID_STEP = 0.015  # m between the spots tried for an object
_YAW_STEP = np.pi / 4


_SPOTS: dict[tuple[int, str], tuple[SceneLayout, np.ndarray]] = {}


def _valid_spots(scene: SceneLayout, name: str) -> np.ndarray:
    """(n, 3) x, y, yaw on a grid over ``name``'s spawn region where its body lies inside the
    region and wholly in the camera's view (computed once per scene and object)."""
    cached = _SPOTS.get((id(scene), name))
    if cached is not None and cached[0] is scene:
        return cached[1]
    region = scene.spawn[name]
    step = _GRID_STEP / 2 if region.yaw[1] <= region.yaw[0] else _GRID_STEP  # finer for a fixed yaw
    xs = np.arange(region.x[0], region.x[1] + 1e-9, step)
    ys = np.arange(region.y[0], region.y[1] + 1e-9, step)
    lo, hi = region.yaw
    hx, hy, _ = OBJECTS[name].half_extents
    if hi <= lo or hx == hy:  # a fixed yaw, or a round object: its view does not depend on it
        yaws = np.array([lo if hi <= lo else 0.0])
    else:  # a box's footprint is the same turned half a turn
        yaws = np.arange(lo, min(hi, lo + np.pi), _YAW_STEP)
    spots = [(x, y, yaw) for x in xs for y in ys for yaw in yaws
             if placement.inside(name, placement.resting(name, x, y, yaw, region.z), region)
             and placement.in_view(scene, name, placement.resting(name, x, y, yaw, region.z))]
    _SPOTS[(id(scene), name)] = (scene, np.array(spots, float).reshape(-1, 3))
    return _SPOTS[(id(scene), name)][1]


def sample_training_layout(scene: SceneLayout, rng: np.random.Generator, attempts: int = 200) -> placement.Layout:
    """A random start of a training scene: each object uniform in its spawn region (its yaw in
    the region's range), wholly in the camera's view, its footprint (handles included) inside
    the region, 1 cm from the others and clear of the stove and the faucet unless it stands on
    them. Raises RuntimeError if the objects do not fit (the regions leave room)."""
    keep_out = []
    if scene.stove is not None:
        (x0, x1), (y0, y1) = scene.stove.x, scene.stove.y
        keep_out.append((scene.stove.height, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])))
    if scene.sink is not None:
        fx, fy = scene.sink.faucet_xy
        keep_out.append((0.0, np.array([[fx - 0.03, fy - 0.03], [fx + 0.03, fy - 0.03], [fx + 0.03, fy + 0.03],
                                        [fx - 0.03, fy + 0.03]])))
    # the objects with the fewest spots first, while there is room for them
    order = sorted(scene.objects, key=lambda name: (len(_valid_spots(scene, name)), name))
    for _ in range(attempts):
        layout: placement.Layout = {}
        covers: dict[str, np.ndarray] = {}
        for name in order:
            region = scene.spawn[name]
            spots = _valid_spots(scene, name)
            if not len(spots):
                raise RuntimeError(f"training scene {scene.name}: {name} fits nowhere in its region {region}")
            for _ in range(200):
                x, y, yaw = spots[int(rng.integers(len(spots)))]
                # anywhere in a cell of the grid of spots known to fit (and the spot itself if not)
                if region.yaw[0] < region.yaw[1]:  # any yaw in the range: a half turn more or less
                    yaw = float(np.clip(yaw + rng.uniform(-0.5, 0.5) * _YAW_STEP + np.pi * rng.integers(2),
                                        *region.yaw))
                half = _GRID_STEP / 2
                candidate = placement.resting(name, x + rng.uniform(-half, half), y + rng.uniform(-half, half), yaw,
                                              region.z)
                if not (placement.inside(name, candidate, region) and placement.in_view(scene, name, candidate)):
                    candidate = placement.resting(name, x, y, yaw, region.z)
                corners = placement_footprint(name, candidate[0], candidate[1], candidate[3])
                if any(not placement.footprints_apart(corners, area, placement.MIN_GAP)
                       for z, area in keep_out if abs(z - region.z) > 1e-9):
                    continue
                if all(placement.footprints_apart(corners, other, placement.MIN_GAP) for other in covers.values()):
                    layout[name], covers[name] = candidate, corners
                    break
            else:
                break
        else:
            return {name: layout[name] for name in scene.objects}
    raise RuntimeError(f"could not place training scene {scene.name}'s objects apart in {attempts} attempts")


def training_scene(index: int) -> SceneLayout:
    """Training scene ``bridge-<index>`` (any index >= 0; :data:`SCENE_COUNT` are the default family)."""
    return _recipe(index)[0]


@functools.lru_cache(maxsize=None)
def _recipe(index: int) -> tuple[SceneLayout, Looks]:
    if not isinstance(index, (int, np.integer)) or isinstance(index, bool) or index < 0:
        raise ValueError(f"a training scene's index must be an integer >= 0, got {index!r}")
    rng = np.random.default_rng(np.random.SeedSequence([7117, int(index)]))
    kind = KINDS[index % len(KINDS)]
    objects = _objects(rng, kind)
    light = (float(rng.uniform(0.45, 0.65)), float(rng.uniform(0.3, 0.45)),
             (float(rng.uniform(0.1, 0.5)), float(rng.uniform(-0.2, 0.5)), -1.0))
    looks, layout = _BUILD[kind](int(index), rng, objects, light)
    return layout, looks


def _light(spec: mujoco.MjSpec, looks: Looks) -> None:
    key = spec.light("key")
    key.diffuse = [looks.key_light] * 3
    key.ambient = [looks.ambient] * 3
    key.dir = list(looks.light_dir)


def _material(spec: mujoco.MjSpec, name: str, role: str, kind: str, colour, seed: int, **kw) -> str:
    image = {
        "speckle": lambda: textures.speckle_texture(colour, 0.04, seed=seed),
        "wood": lambda: textures.wood_texture(textures.Wood(mean=tuple(colour), along_y=False, contrast=0.2), seed=seed),
        "tiles": lambda: textures.tile_texture(colour, seed=seed),
        "bricks": lambda: textures.brick_texture(colour, seed=seed),
        "panels": lambda: textures.wood_texture(textures.Wood(mean=tuple(colour), along_y=True, contrast=0.35),
                                                seed=seed),
    }[kind]()
    return textures.add_material(spec, name, image, **kw)


def _region_objects(objects, regions_for) -> dict[str, Region | Spot]:
    return {name: regions_for(name) for name in objects}


def _sink_scene(index: int, rng: np.random.Generator, objects, light) -> tuple[Looks, SceneLayout]:
    bx0, bx1 = float(rng.uniform(0.15, 0.18)), float(rng.uniform(0.43, 0.455))  # the faucet stands at x 0.49
    by0 = float(rng.uniform(-0.23, -0.21))  # the camera sees a pot left of the basin only up to y ~0.2
    by1 = by0 + float(rng.uniform(0.3, 0.31))
    sink = ToySink(basin_x=(bx0, bx1), basin_y=(by0, by1), faucet_xy=(0.49, by0 + float(rng.uniform(0.1, 0.2))))
    rack = DryingRack(x=(0.3, 0.5), y=(by1 + 0.015, by1 + 0.21)) if rng.random() < 0.5 else None
    counter, basin = _pick(rng, _COUNTERS), _pick(rng, _BASINS)
    wall_kind = _pick(rng, ("tiles", "bricks"))
    wall = _pick(rng, _TILES if wall_kind == "tiles" else _BRICKS)
    looks = Looks((("counter", "speckle", counter), ("basin", "speckle", basin), ("backsplash", wall_kind, wall)),
                  *light)
    seed = 100 * index

    def dress(spec: mujoco.MjSpec) -> None:
        c = _material(spec, "counter", "counter", "speckle", counter, seed + 1, repeat=(8, 8), uniform=True,
                      specular=0.2)
        b = _material(spec, "basin", "basin", "speckle", basin, seed + 2, repeat=(8, 8), uniform=True, specular=0.5,
                      shininess=0.6)
        w = _material(spec, "backsplash", "backsplash", wall_kind, wall, seed + 3)
        furniture.add_toy_sink(spec, sink, c, b)
        if rack is not None:
            furniture.add_drying_rack(spec, rack)
        furniture.add_backdrop(spec, "backsplash", sink.counter_x[1], (-0.8, 0.8), (-0.05, 0.6), w, repeat=5)
        furniture.add_wall(spec, "kitchen_side", (-0.4, sink.counter_y[1] + 0.01, -0.4),
                           (sink.counter_x[1], sink.counter_y[1] + 0.03, 0.5), rgba=(*counter, 1))
        _light(spec, looks)

    inset = 0.015  # keep things a little off the basin's walls
    basin_region = Region(x=(sink.basin_x[0] + inset, sink.basin_x[1] - inset),
                          y=(sink.basin_y[0] + inset, sink.basin_y[1] - inset), z=sink.floor_z)
    # a pot or bowl stands left of the basin, on the rack if there is one (the camera sees
    # that far left only at the back, as in scene A)
    rail = 0.011  # the rack's rails, and a little more
    left = (Region(x=(rack.x[0] + rail, rack.x[1] - 0.015), y=(rack.y[0] + rail, rack.y[1] - rail), z=rack.tray_z)
            if rack else Region(x=(0.28, 0.52), y=(by1 + 0.012, by1 + 0.21), z=0.0))
    big = [name for name in objects if name in CONTAINERS and name != "plate"]

    def where(name: str) -> Region:
        if name == "pot":  # its handle points left, off the rack, as in scene A
            return Region(x=left.x, y=left.y, z=left.z, yaw=(np.pi / 2, np.pi / 2))
        return left if name in big else basin_region

    return looks, SceneLayout(
        name=f"bridge-{index}", description=f"toy sink in a counter{' with a drying rack' if rack else ''}",
        objects=_ordered(objects), spawn=_region_objects(objects, where),
        # turned a little left, never right: the container left of the basin stays in view
        camera=_jitter_camera(rng, SINK_CAMERA, (0.0, 0.06)),
        workspace_low=(0.08, -0.35, sink.floor_z - 0.02), workspace_high=(0.55, 0.4, 0.4),
        placement_low=(sink.counter_x[0], sink.counter_y[0], sink.floor_z - 0.01),
        placement_high=(sink.counter_x[1], sink.counter_y[1], 0.4), sink=sink, rack=rack, dress=dress,
        sample=sample_training_layout,
    )


def _flat_scene(index: int, rng: np.random.Generator, objects, light, kind: str) -> tuple[Looks, SceneLayout]:
    top = Tabletop(x=(-0.12, 0.56), y=(-0.5, 0.5))
    stove = None
    if kind == "stove":
        y0 = float(rng.uniform(0.0, 0.05)) if rng.random() < 0.5 else float(rng.uniform(-0.22, -0.18))
        stove = ToyStove(x=(0.3, 0.5), y=(y0, y0 + 0.25))
    if kind == "table":
        surface = _pick(rng, _WOODS)
        surface_kind = "wood"
        wall_kind = _pick(rng, ("bricks", "panels", "tiles"))
        wall = _pick(rng, {"bricks": _BRICKS, "panels": _WOODS, "tiles": _TILES}[wall_kind])
    else:
        surface, surface_kind = _pick(rng, _COUNTERS), "speckle"
        wall_kind = "tiles"
        wall = _pick(rng, _TILES)
    side = _pick(rng, _PAINTS)
    looks = Looks((("surface", surface_kind, surface), ("wall", wall_kind, wall)), *light)
    seed = 100 * index

    def dress(spec: mujoco.MjSpec) -> None:
        m = _material(spec, "surface", "surface", surface_kind, surface, seed + 1, repeat=(4, 4), uniform=True,
                      specular=0.15)
        w = _material(spec, "wall", "wall", wall_kind, wall, seed + 3)
        furniture.add_tabletop(spec, top, m)
        if stove is not None:
            furniture.add_toy_stove(spec, stove)
        furniture.add_backdrop(spec, "wall", top.x[1] + 0.03, (-1.0, 1.0), (-0.6, 0.8), w, repeat=3)
        furniture.add_wall(spec, "side", (-0.5, top.y[1] + 0.05, -0.6), (top.x[1] + 0.03, top.y[1] + 0.07, 0.8),
                           rgba=(*side, 1))
        _light(spec, looks)

    work = Region(x=(0.16, 0.5), y=(-0.26, 0.3), z=0.0)
    on_stove = Region(x=(stove.x[0] + 0.005, stove.x[1] - 0.005), y=(stove.y[0] + 0.005, stove.y[1] - 0.005),
                      z=stove.height) if stove else None
    pots = [name for name in objects if name in ("pot", "orange_pot", "pan")]

    def where(name: str) -> Region:
        if stove is not None and pots and name == pots[0]:
            return on_stove
        return work

    description = {"stove": "counter with a toy stove", "counter": "counter before a tiled backsplash",
                   "table": "wooden table before a wall"}[kind]
    return looks, SceneLayout(
        name=f"bridge-{index}", description=description, objects=_ordered(objects),
        spawn=_region_objects(objects, where), camera=_jitter_camera(rng, TABLETOP_CAMERA),
        workspace_low=(0.08, -0.35, -0.01), workspace_high=(0.58, 0.4, 0.4),
        placement_low=(top.x[0], top.y[0], -0.01), placement_high=(top.x[1], top.y[1], 0.4), table=top,
        stove=stove, dress=dress, sample=sample_training_layout,
    )


def _ordered(objects) -> tuple[str, ...]:
    """Big things first (they are placed first, while there is room), in a fixed order."""
    return tuple(sorted(objects, key=lambda name: (-OBJECTS[name].footprint, name)))


_BUILD = {
    "sink": _sink_scene,
    "stove": lambda i, rng, objs, light: _flat_scene(i, rng, objs, light, "stove"),
    "counter": lambda i, rng, objs, light: _flat_scene(i, rng, objs, light, "counter"),
    "table": lambda i, rng, objs, light: _flat_scene(i, rng, objs, light, "table"),
}


def scene_looks(index: int) -> Looks:
    """The textures (role, kind, mean colour) and light of training scene ``index``."""
    return _recipe(index)[1]
