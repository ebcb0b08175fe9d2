"""Object placements: where each movable object starts, as ``(x, y, z, yaw)`` of its body origin
(world frame, metres and radians about z), and the geometry that keeps placements apart.

A *layout* maps every movable object of a scene to its placement; ``WidowXEnv.reset(options=
{"layout": ...})`` puts the objects there and lets them settle. Sampled placements keep two
objects apart in the xy plane (each covers the rectangle of its bounding box turned by its
yaw, and two rectangles must be at least ``margin`` apart: a separating-axis test) and inside
the camera's view, so a policy that sees only the image sees every object.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.envs.widowx.scene import CAMERA_RESOLUTION, Region, SceneLayout, Spot, project

Placement = tuple[float, float, float, float]
Layout = dict[str, Placement]
MIN_GAP = 0.01  # m between the footprints of two objects placed side by side
VIEW_MARGIN = 12  # pixels (of 640 x 480) between a placed object's footprint and the image's edge


def footprint(name: str, x: float, y: float, yaw: float) -> np.ndarray:
    """(4, 2) corners of the object's bounding box seen from above, turned by ``yaw``."""
    hx, hy, _ = OBJECTS[name].half_extents
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def footprints_apart(a: np.ndarray, b: np.ndarray, margin: float) -> bool:
    """Whether two convex footprints (corner arrays) are at least ``margin`` apart along some
    edge normal (for rectangles: whether they are separated by that gap)."""
    edges = np.concatenate([np.roll(a, -1, axis=0) - a, np.roll(b, -1, axis=0) - b])
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pa, pb = a @ normals.T, b @ normals.T  # (corners, normals) projections
    gaps = np.maximum(pa.min(axis=0) - pb.max(axis=0), pb.min(axis=0) - pa.max(axis=0))
    return bool(gaps.max() >= margin)


def _radius(name: str) -> float:
    hx, hy, _ = OBJECTS[name].half_extents
    return float(np.hypot(hx, hy))


def is_clear(name: str, placement: Placement, placed: Mapping[str, Placement], margin: float = MIN_GAP) -> bool:
    """Whether ``name`` at ``placement`` keeps ``margin`` from every object in ``placed``."""
    x, y, _, yaw = placement
    mine = None
    for other, (px, py, _, pyaw) in placed.items():
        if np.hypot(px - x, py - y) >= _radius(name) + _radius(other) + margin:
            continue  # the discs round the two footprints are apart already
        if mine is None:
            mine = footprint(name, x, y, yaw)
        if not footprints_apart(mine, footprint(other, px, py, pyaw), margin):
            return False
    return True


def resting(name: str, x: float, y: float, yaw: float, surface_z: float, clearance: float = 0.002) -> Placement:
    """The placement of ``name`` lying on a surface at height ``surface_z`` (dropped from
    ``clearance`` above it, so it settles without starting in contact)."""
    return (float(x), float(y), float(surface_z + OBJECTS[name].rest_height + clearance), float(yaw))


def inside(name: str, placement: Placement, region: Region) -> bool:
    """Whether the footprint of ``name`` at ``placement`` lies inside ``region``'s rectangle."""
    x, y, _, yaw = placement
    corners = footprint(name, x, y, yaw)
    return bool(np.all(corners[:, 0] >= region.x[0]) and np.all(corners[:, 0] <= region.x[1])
                and np.all(corners[:, 1] >= region.y[0]) and np.all(corners[:, 1] <= region.y[1]))


def outline(name: str, x: float, y: float, yaw: float) -> np.ndarray:
    """Points round the object seen from above: its footprint's corners, or for a round object
    (equal half extents in x and y: pots, bowls, the plate, the pepper) 12 points on its rim."""
    hx, hy, _ = OBJECTS[name].half_extents
    if hx != hy:
        return footprint(name, x, y, yaw)
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    return np.column_stack([x + hx * np.cos(angles), y + hx * np.sin(angles)])


def in_view(scene: SceneLayout, name: str, placement: Placement, margin: float = VIEW_MARGIN) -> bool:
    """Whether the camera sees all of ``name`` at ``placement`` (its outline at the object's
    centre height), ``margin`` pixels inside the image's edges."""
    x, y, z, yaw = placement
    points = outline(name, x, y, yaw)
    pixels = project(scene.camera, np.column_stack([points, np.full(len(points), z)]))
    width, height = CAMERA_RESOLUTION
    return bool(np.all(np.isfinite(pixels)) and np.all(pixels >= margin)
                and np.all(pixels[:, 0] <= width - margin) and np.all(pixels[:, 1] <= height - margin))


def sample_in_region(rng: np.random.Generator, scene: SceneLayout, name: str, region: Region,
                     placed: Mapping[str, Placement], tries: int = 200, margin: float = MIN_GAP) -> Placement | None:
    """A placement of ``name`` with its footprint in ``region`` and in the camera's view, clear
    of ``placed``: the centre uniform over the region, the yaw uniform over its range
    (rejection sampling), or None after ``tries``."""
    for _ in range(tries):
        candidate = resting(name, rng.uniform(*region.x), rng.uniform(*region.y), rng.uniform(*region.yaw),
                            region.z)
        if (inside(name, candidate, region) and in_view(scene, name, candidate)
                and is_clear(name, candidate, placed, margin)):
            return candidate
    return None


def spot_placement(name: str, spot: Spot) -> Placement:
    return resting(name, spot.x, spot.y, spot.yaw, spot.z)


def sample_layout(scene: SceneLayout, rng: np.random.Generator, attempts: int = 100) -> Layout:
    """A random start of ``scene``: each object uniform in its spawn region, none overlapping
    (objects are placed in the scene's order; a whole layout is redrawn if one does not fit)."""
    for _ in range(attempts):
        layout: Layout = {}
        for name in scene.objects:
            where = scene.spawn[name]
            spot = (spot_placement(name, where) if isinstance(where, Spot)
                    else sample_in_region(rng, scene, name, where, layout))
            if spot is None:
                break
            layout[name] = spot
        else:
            return layout
    raise RuntimeError(f"could not place scene {scene.name}'s objects apart in {attempts} attempts")


def check_layout(scene: SceneLayout, layout: Mapping[str, Sequence[float]]) -> Layout:
    """The layout as floats, or a ValueError naming what is wrong: every movable object of the
    scene exactly once, each a finite (x, y, z, yaw) inside the scene's reach box."""
    if not isinstance(layout, Mapping):
        raise ValueError(f"layout must map object names to (x, y, z, yaw), got {type(layout).__name__}")
    unknown = sorted(set(layout) - set(scene.objects))
    missing = [name for name in scene.objects if name not in layout]
    if unknown or missing:
        parts = ([f"unknown object(s) {unknown}"] if unknown else []) + ([f"missing {missing}"] if missing else [])
        raise ValueError(f"layout for scene {scene.name}: {'; '.join(parts)}; it needs exactly {list(scene.objects)}")
    low, high = np.array(scene.placement_low), np.array(scene.placement_high)
    checked: Layout = {}
    for name in scene.objects:
        value = np.asarray(layout[name], dtype=float)
        if value.shape != (4,) or not np.all(np.isfinite(value)):
            raise ValueError(f"layout[{name!r}] must be 4 finite numbers (x, y, z, yaw), got {layout[name]!r}")
        if np.any(value[:3] < low) or np.any(value[:3] > high):
            raise ValueError(
                f"layout[{name!r}] position {value[:3].round(4).tolist()} is outside scene {scene.name}'s box "
                f"x in [{low[0]}, {high[0]}], y in [{low[1]}, {high[1]}], z in [{low[2]}, {high[2]}]")
        checked[name] = tuple(float(v) for v in value)
    return checked
