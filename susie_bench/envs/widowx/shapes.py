"""Procedural meshes for the WidowX scenes' drawn shapes, and the geoms that carry them.

Objects collide as MuJoCo primitives (fast, robust contacts) and are *drawn* with meshes made
here: surfaces of revolution (bowls, pots, plates, the pepper, the eggplant, the carrot) from a
side profile, and extruded polygons (the crayon's hexagon). A profile that starts and ends on
the axis gives a closed surface, so containers have an inside and an outside wall. Drawn
geoms are massless and contact-free (``DRAWN``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

DRAWN = dict(contype=0, conaffinity=0, density=0, group=1)


def lathe(profile: Sequence[tuple[float, float]], segments: int = 24,
          radius_scale: Callable[[np.ndarray], np.ndarray] | None = None, textured: bool = False,
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Vertices, triangles and (if ``textured``) texture coordinates of the surface swept by the
    (r, z) ``profile`` about the z axis.

    Profile points with r = 0 become single pole vertices. ``radius_scale(theta)`` (optional)
    scales the radius by angle, for lobed shapes like a bell pepper. A textured surface repeats
    each ring's first vertex at 2 pi, so the texture (u around, v along the profile, one unit
    per 0.1 m) has no seam; an untextured one does not, as the renderer would show the split
    normals there as a line.
    """
    ring = segments + 1 if textured else segments
    theta = np.linspace(0, 2 * np.pi, segments + 1)[:ring]
    scale = np.ones(ring) if radius_scale is None else np.asarray(radius_scale(theta), float)
    pts = np.asarray(profile, float)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]) / 0.1
    verts, uvs, rings = [], [], []
    for (r, z), v in zip(pts, along):
        if r <= 1e-9:
            rings.append([len(verts)])
            verts.append((0.0, 0.0, z))
            uvs.append((0.5, v))
        else:
            start = len(verts)
            verts.extend(zip(r * scale * np.cos(theta), r * scale * np.sin(theta), np.full(ring, z)))
            uvs.extend(zip(theta * r / 0.1, np.full(ring, v)))
            rings.append(list(range(start, start + ring)))
    faces = []
    for a, b in zip(rings[:-1], rings[1:]):
        for i in range(segments):
            j = (i + 1) % ring
            # Winding: the normal is (direction of increasing angle) x (direction along the
            # profile), outward for a profile that runs up the outside and down the inside.
            if len(a) == 1 and len(b) == 1:
                continue
            if len(a) == 1:
                faces.append((a[0], b[j], b[i]))
            elif len(b) == 1:
                faces.append((a[i], a[j], b[0]))
            else:
                faces.append((a[i], a[j], b[j]))
                faces.append((a[i], b[j], b[i]))
    return np.asarray(verts, float), np.asarray(faces, int), np.asarray(uvs, float) if textured else None


def prism(polygon: Sequence[tuple[float, float]], length: float) -> tuple[np.ndarray, np.ndarray]:
    """A convex polygon in the (y, z) plane extruded along x over [-length/2, length/2]."""
    poly = np.asarray(polygon, float)
    n = len(poly)
    verts = [(x, y, z) for x in (-length / 2, length / 2) for y, z in poly]
    faces = []
    for i in range(1, n - 1):
        faces.append((0, i + 1, i))
        faces.append((n, n + i, n + i + 1))
    for i in range(n):
        j = (i + 1) % n
        faces.append((i, j, n + j))
        faces.append((i, n + j, n + i))
    return np.asarray(verts, float), np.asarray(faces, int)


def add_mesh(spec: mujoco.MjSpec, name: str, verts: np.ndarray, faces: np.ndarray,
             uvs: np.ndarray | None = None) -> str:
    """Add a mesh asset (once per spec) and return its name."""
    if spec.mesh(name) is None:
        mesh = spec.add_mesh(name=name)
        mesh.uservert = np.asarray(verts, float).ravel().tolist()
        mesh.userface = np.asarray(faces, int).ravel().tolist()
        if uvs is not None:
            mesh.usertexcoord = np.asarray(uvs, float).ravel().tolist()
            mesh.userfacetexcoord = mesh.userface
        # Drawn meshes carry no mass; the shell rule accepts open and non-convex surfaces.
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    return name


def draw_mesh(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, verts, faces, uvs=None, rgba=None,
              material: str = "", pos=(0, 0, 0), quat=(1, 0, 0, 0)) -> None:
    """A drawn-only mesh geom on ``body`` (``uvs`` for a textured ``material``)."""
    mesh = add_mesh(spec, name, verts, faces, uvs)
    kw = dict(material=material) if material else dict(rgba=list(rgba))
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh, pos=list(pos), quat=list(quat), **DRAWN, **kw)


def container_profile(rim_radius: float, height: float, wall: float, base_radius: float,
                      floor: float) -> list[tuple[float, float]]:
    """(r, z) profile of an open container standing on z = 0, its wall running straight from the
    base's edge to the rim: up the outside from the axis, over the rim, down the inside to the
    floor at ``floor`` and back to the axis (a closed surface)."""
    return [(0.0, 0.0), (base_radius, 0.0), (rim_radius, height), (rim_radius - wall, height),
            (base_radius - wall, floor), (0.0, floor)]
