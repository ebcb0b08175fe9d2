"""The WidowX scenes' fixed scenery as composable MjSpec parts: a tabletop, a toy kitchen
counter with its sink and faucet, a drying rack, walls behind the table, the floor.

World frame (every scene): the robot's base at the origin on the work surface (z = 0), x away
from the robot, y to its left, z up. Geoms are named ``"<label>/<part>"``; the label
(:func:`contact_label`) is what ``info["contacts"]`` reports an object touching.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from susie_bench.envs.widowx import shapes

# Collision bits (see robot.py): scenery is 1 and touches the robot (2) and objects (4).
SCENERY = dict(contype=1, conaffinity=2 | 4)
DRAWN = dict(contype=0, conaffinity=0, group=1)
_BOX, _CYLINDER, _CAPSULE = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE
_FRICTION = [0.6, 0.005, 0.0001]

TABLE, COUNTER, SINK, RACK, FAUCET, WALL, STOVE = "table", "counter", "sink", "rack", "faucet", "wall", "stove"
SCENERY_LABELS = (TABLE, COUNTER, SINK, RACK, FAUCET, WALL, STOVE)


def contact_label(geom_name: str) -> str | None:
    """The scenery label of a geom name (``"sink/floor"`` -> ``"sink"``), None if it has none."""
    label = geom_name.partition("/")[0]
    return label if label in SCENERY_LABELS and "/" in geom_name else None


def box(body: mujoco.MjsBody, lo, hi, name: str = "", rgba=(0.5, 0.5, 0.5, 1), material: str = "",
        collides: bool = True, **kw) -> None:
    """An axis-aligned box between two corners, in the body frame."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    look = dict(material=material) if material else dict(rgba=list(rgba))
    body.add_geom(name=name, type=_BOX, pos=list((lo + hi) / 2), size=list((hi - lo) / 2), friction=_FRICTION,
                  **(SCENERY if collides else DRAWN), **look, **kw)


@dataclass(frozen=True)
class Tabletop:
    x: tuple[float, float]
    y: tuple[float, float]
    thickness: float = 0.03


def add_tabletop(spec: mujoco.MjSpec, top: Tabletop, material: str) -> None:
    """A table whose top surface is z = 0 (the robot is mounted on it)."""
    (x0, x1), (y0, y1) = top.x, top.y
    box(spec.worldbody, (x0, y0, -top.thickness), (x1, y1, 0.0), name=f"{TABLE}/top", material=material)


def add_wall(spec: mujoco.MjSpec, name: str, lo, hi, material: str = "", rgba=(0.8, 0.8, 0.8, 1)) -> None:
    """A backdrop: drawn only (the arm cannot reach it)."""
    box(spec.worldbody, lo, hi, name=f"{WALL}/{name}", material=material, rgba=rgba, collides=False)


def add_backdrop(spec: mujoco.MjSpec, name: str, x: float, y: tuple[float, float], z: tuple[float, float],
                 material: str, repeat: float) -> None:
    """A textured wall across the far side at ``x``, facing the robot, the texture repeated
    ``repeat`` times per metre both ways (image columns along y, rows along z). A mesh quad
    with its own texture coordinates: MuJoCo's uniform box mapping would stretch the texture
    along the box's thin side on this face."""
    (y0, y1), (z0, z1) = y, z
    verts = np.array([[x, y1, z0], [x, y0, z0], [x, y0, z1], [x, y1, z1]], float)
    uvs = np.array([[0.0, 0.0], [y1 - y0, 0.0], [y1 - y0, z1 - z0], [0.0, z1 - z0]]) * repeat
    faces = np.array([[0, 1, 2], [0, 2, 3]])  # facing -x, toward the robot
    shapes.draw_mesh(spec, spec.worldbody, f"{WALL}_{name}", verts, faces, uvs, material=material)


# -- the toy kitchen of scene A ---------------------------------------------------------------
@dataclass(frozen=True)
class ToySink:
    """A toy kitchen counter (top at z = 0) with a rectangular basin sunk into it."""

    counter_x: tuple[float, float] = (-0.12, 0.52)
    counter_y: tuple[float, float] = (-0.42, 0.42)
    basin_x: tuple[float, float] = (0.16, 0.46)  # inner faces of the basin walls
    basin_y: tuple[float, float] = (-0.22, 0.1)
    floor_z: float = -0.07  # the basin floor's top
    counter_thickness: float = 0.02
    faucet_xy: tuple[float, float] = (0.49, -0.065)


def add_toy_sink(spec: mujoco.MjSpec, sink: ToySink, counter_material: str, basin_material: str,
                 faucet_rgba=(0.75, 0.76, 0.78, 1)) -> None:
    """The counter around the basin opening, the basin (floor and four walls) and a faucet
    behind it."""
    w = spec.worldbody
    (cx0, cx1), (cy0, cy1) = sink.counter_x, sink.counter_y
    (bx0, bx1), (by0, by1) = sink.basin_x, sink.basin_y
    t, z0, wall = sink.counter_thickness, sink.floor_z, 0.01
    counter = {
        "near": ((cx0, cy0), (bx0, cy1)), "far": ((bx1, cy0), (cx1, cy1)),
        "right": ((bx0, cy0), (bx1, by0)), "left": ((bx0, by1), (bx1, cy1)),
    }
    for part, ((xa, ya), (xb, yb)) in counter.items():
        box(w, (xa, ya, -t), (xb, yb, 0.0), name=f"{COUNTER}/{part}", material=counter_material)
    # the counter's front panel under the top, seen below the near edge
    box(w, (cx0, cy0, -0.4), (cx0 + 0.01, cy1, -t), name=f"{COUNTER}/front", material=counter_material,
        collides=False)
    box(w, (bx0, by0, z0 - wall), (bx1, by1, z0), name=f"{SINK}/floor", material=basin_material)
    walls = {
        "near": ((bx0 - wall, by0, z0), (bx0, by1, -t)), "far": ((bx1, by0, z0), (bx1 + wall, by1, -t)),
        "right": ((bx0, by0 - wall, z0), (bx1, by0, -t)), "left": ((bx0, by1, z0), (bx1, by1 + wall, -t)),
    }
    for part, (lo, hi) in walls.items():
        box(w, lo, hi, name=f"{SINK}/{part}_wall", material=basin_material)
    fx, fy = sink.faucet_xy
    w.add_geom(name=f"{FAUCET}/base", type=_CYLINDER, pos=[fx, fy, 0.012], size=[0.022, 0.012, 0],
               rgba=list(faucet_rgba), friction=_FRICTION, **SCENERY)
    w.add_geom(name=f"{FAUCET}/riser", type=_CAPSULE, fromto=[fx, fy, 0.02, fx, fy, 0.15], size=[0.011, 0, 0],
               rgba=list(faucet_rgba), friction=_FRICTION, **SCENERY)
    w.add_geom(name=f"{FAUCET}/spout", type=_CAPSULE, fromto=[fx, fy, 0.15, fx - 0.07, fy, 0.15],
               size=[0.009, 0, 0], rgba=list(faucet_rgba), friction=_FRICTION, **SCENERY)
    for side in (-1, 1):  # the hot and cold taps either side of the riser
        w.add_geom(name=f"{FAUCET}/tap_{'lr'[side > 0]}", type=_CYLINDER, pos=[fx, fy + side * 0.045, 0.008],
                   size=[0.012, 0.008, 0], rgba=[0.35, 0.55, 0.85, 1] if side > 0 else [0.85, 0.3, 0.3, 1],
                   **DRAWN)


@dataclass(frozen=True)
class DryingRack:
    """A plastic dish rack standing on the counter: a tray (top at ``tray_z``), low side rails
    and upright slats along the far side."""

    x: tuple[float, float] = (0.30, 0.50)
    y: tuple[float, float] = (0.115, 0.31)
    tray_z: float = 0.012


def add_drying_rack(spec: mujoco.MjSpec, rack: DryingRack, rgba=(0.92, 0.93, 0.95, 1)) -> None:
    w = spec.worldbody
    (x0, x1), (y0, y1), z = rack.x, rack.y, rack.tray_z
    box(w, (x0, y0, 0.0), (x1, y1, z), name=f"{RACK}/tray", rgba=rgba)
    rail, height = 0.008, 0.035
    box(w, (x0, y0, z), (x1, y0 + rail, height), name=f"{RACK}/rail_right", rgba=rgba)
    box(w, (x0, y1 - rail, z), (x1, y1, height), name=f"{RACK}/rail_left", rgba=rgba)
    box(w, (x0, y0, z), (x0 + rail, y1, height), name=f"{RACK}/rail_near", rgba=rgba)
    # upright slats along the far end, for plates to stand in
    for k, y in enumerate(np.linspace(y0 + 0.02, y1 - 0.02, 7)):
        box(w, (x1 - 0.012, y - 0.003, z), (x1, y + 0.003, 0.11), name=f"{RACK}/slat_{k}", rgba=rgba)
    box(w, (x1 - 0.012, y0, 0.1), (x1, y1, 0.11), name=f"{RACK}/slat_bar", rgba=rgba)


# -- a toy stove (the bridge-like training kitchens) -------------------------------------------
@dataclass(frozen=True)
class ToyStove:
    """A low toy stove top standing on the counter: a box (top at ``height``) with two burner
    rings and a row of knobs along its near edge."""

    x: tuple[float, float] = (0.28, 0.48)
    y: tuple[float, float] = (0.05, 0.3)
    height: float = 0.012

    def burners(self) -> list[tuple[float, float]]:
        (x0, x1), (y0, y1) = self.x, self.y
        xm = 0.5 * (x0 + x1) + 0.01
        return [(xm, y0 + 0.28 * (y1 - y0)), (xm, y0 + 0.72 * (y1 - y0))]


def add_toy_stove(spec: mujoco.MjSpec, stove: ToyStove, top_rgba=(0.12, 0.12, 0.13, 1),
                  ring_rgba=(0.55, 0.55, 0.57, 1), knob_rgba=(0.85, 0.1, 0.1, 1)) -> None:
    w = spec.worldbody
    (x0, x1), (y0, y1), h = stove.x, stove.y, stove.height
    box(w, (x0, y0, 0.0), (x1, y1, h), name=f"{STOVE}/top", rgba=top_rgba)
    for k, (bx, by) in enumerate(stove.burners()):
        for radius, thickness in ((0.05, 0.004), (0.03, 0.003)):
            w.add_geom(name=f"{STOVE}/burner_{k}_{int(radius * 1000)}", type=_CYLINDER, pos=[bx, by, h + 0.0005],
                       size=[radius, 0.0006, 0], rgba=list(ring_rgba), **DRAWN)
            w.add_geom(type=_CYLINDER, pos=[bx, by, h + 0.0008], size=[radius - thickness, 0.0006, 0],
                       rgba=list(top_rgba), **DRAWN)
    for k, y in enumerate(np.linspace(y0 + 0.03, y1 - 0.03, 4)):
        w.add_geom(name=f"{STOVE}/knob_{k}", type=_CYLINDER, pos=[x0 + 0.018, y, h + 0.006], size=[0.009, 0.006, 0],
                   rgba=list(knob_rgba), **DRAWN)
