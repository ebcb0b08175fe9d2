"""Visual shapes of the Panda's links, generated in code: convex hulls of a few rings.

Each link of the real arm is a white shell that blends the round housings of the joints at
its two ends (a cylinder around each joint axis, rounded at its edges), and the elbow and
wrist housings carry dark caps on their end faces. Here every such part is the convex hull of
a handful of circles (the compiler builds the hull: a mesh given as vertices only is its
convex hull), with dimensions taken from the public Panda's link extents. A link is one to
three hulls of a few hundred triangles, about what the capsules they replace cost to draw,
so the software rasteriser's frame time stays where it was (``benchmarks/render_settings.py``).

Coordinates are in each link body's frame (joint axis = local z), in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

SEGMENTS = 12  # points per circle (as MuJoCo's coarse tessellation of the scene's primitives)

SHELL = "shell"  # white link shell
CAP = "cap"  # dark joint cap / trim
HAND = "hand"  # the gripper housing (off-white)
FINGER = "finger"  # the fingers (light grey)

_X, _Y, _Z = np.eye(3)


@dataclass(frozen=True)
class Part:
    """One convex visual piece: the hull of ``points`` (N x 3, body frame), drawn in ``material``."""

    name: str
    points: np.ndarray
    material: str


def ring(centre, axis, radius: float, n: int = SEGMENTS) -> np.ndarray:
    """``n`` points on the circle of ``radius`` around ``centre`` in the plane normal to ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = _X if abs(axis[0]) < 0.9 else _Y
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)[:, None]
    return np.asarray(centre, float) + radius * (np.cos(t) * u + np.sin(t) * v)


def housing(centre, axis, radius: float, start: float, end: float, bevel: float = 0.01,
            bevel_start: bool = True, bevel_end: bool = True) -> np.ndarray:
    """A cylinder of ``radius`` along ``axis`` through ``centre`` from ``start`` to ``end``
    (signed distances along the axis), its end edges rounded off by ``bevel``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    centre = np.asarray(centre, float)
    rings = []
    for s, bevelled, inward in ((start, bevel_start, 1.0), (end, bevel_end, -1.0)):
        if bevelled:
            # a chamfered edge: the end face's rim and the start of the full radius
            for dr, ds in ((bevel, 0.0), (0.0, bevel)):
                rings.append(ring(centre + (s + inward * ds) * axis, axis, radius - dr))
        else:
            rings.append(ring(centre + s * axis, axis, radius))
    return np.concatenate(rings)


def disc(centre, axis, radius: float, thickness: float) -> np.ndarray:
    """A flat disc (short cylinder) of ``radius`` whose base lies at ``centre``, extending
    ``thickness`` along ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    centre = np.asarray(centre, float)
    return np.concatenate([ring(centre, axis, radius), ring(centre + thickness * axis, axis, radius)])


def _hull(*clouds) -> np.ndarray:
    return np.concatenate(clouds)


R = 0.055  # the housings of joints 1-5
R_WRIST = 0.045  # joints 6-7


@lru_cache(maxsize=1)
def link_parts() -> dict[str, list[Part]]:
    """Visual parts per body suffix (``link0`` ... ``link7``, ``hand``, ``finger``); cached,
    treat as read-only."""
    parts: dict[str, list[Part]] = {}

    # Base: a flared foot, wider toward the back (-x) where the cable leaves it.
    parts["link0"] = [
        Part("link0", _hull(
            ring((-0.02, 0, 0.0), _Z, 0.095), ring((-0.02, 0, 0.025), _Z, 0.095),
            ring((0, 0, 0.14), _Z, 0.072), ring((-0.075, 0, 0.0), _Z, 0.075),
            ring((-0.075, 0, 0.09), _Z, 0.06),
        ), SHELL),
    ]
    # Each of links 1-4 is one hull of the housings of its two joints: the flat blend between
    # them traces the real links' S-shaped flanks. Link 1: the column up from the base into the
    # shoulder housing (joint 2, along local y, on the -y side).
    parts["link1"] = [
        Part("link1", _hull(
            housing((0, 0, 0), _Z, R, -0.192, -0.03, bevel_start=False, bevel_end=False),
            housing((0, 0, 0), _Y, R, -0.129, 0.0, bevel_end=False),
        ), SHELL),
    ]
    # Link 2: the other half of the shoulder housing (+z) and the upper arm down -y.
    parts["link2"] = [
        Part("link2", _hull(
            housing((0, 0, 0), _Z, R, 0.0, 0.129, bevel_start=False),
            housing((0, 0, 0), _Y, R, -0.194, -0.03, bevel_start=False, bevel_end=False),
        ), SHELL),
    ]
    # Link 3: the upper arm's end (around joint 3, local z) and half the elbow housing
    # (joint 4 at x 0.0825, along local y, on the +y side) with its dark cap ring around the
    # light end face.
    elbow3 = np.array([0.0825, 0.0, 0.0])
    parts["link3"] = [
        Part("link3", _hull(
            housing((0, 0, 0), _Z, R, -0.121, -0.02, bevel_start=False, bevel_end=False),
            housing(elbow3, _Y, R, -0.01, 0.111, bevel=0.009, bevel_start=False),
        ), SHELL),
        Part("link3_cap", housing(elbow3, _Y, R + 0.001, 0.055, 0.101, bevel=0.003), CAP),
    ]
    # Link 4: the other half of the elbow housing (+z) with its cap ring, and the forearm's
    # root toward joint 5 (x -0.0825, along +y).
    parts["link4"] = [
        Part("link4", _hull(
            housing((0, 0, 0), _Z, R, -0.01, 0.111, bevel=0.009, bevel_start=False),
            housing((-0.0825, 0, 0), _Y, R, 0.0, 0.124, bevel_start=False, bevel_end=False),
        ), SHELL),
        Part("link4_cap", housing((0, 0, 0), _Z, R + 0.001, 0.055, 0.101, bevel=0.003), CAP),
    ]
    # Link 5: the forearm, round at the elbow end, narrowing and bending toward +y into the
    # wrist housing (joint 6, along local y) at its top.
    parts["link5"] = [
        Part("link5_root", _hull(
            ring((0, 0, -0.259), _Z, R), ring((0, 0.0, -0.22), _Z, R),
            ring((0, 0.03, -0.17), _Z, 0.042), ring((0, 0.055, -0.13), _Z, 0.034),
        ), SHELL),
        Part("link5_neck", _hull(
            ring((0, 0.055, -0.13), _Z, 0.034), ring((0, 0.07, -0.06), _Z, 0.036),
            ring((0, 0.08, -0.02), _Y, 0.045),
        ), SHELL),
        Part("link5_wrist", housing((0, 0, 0), _Y, 0.05, 0.02, 0.13, bevel=0.012), SHELL),
    ]
    # Link 6: the wrist head: joint 6's housing (local z) with its dark top cap, and half of
    # joint 7's housing (at x 0.088, along +y) with the dark back cap.
    wrist = np.array([0.088, 0.0, 0.0])
    parts["link6"] = [
        Part("link6", _hull(
            housing((0, 0, 0), _Z, 0.048, -0.044, 0.03, bevel=0.008, bevel_end=False),
            housing(wrist, _Y, 0.044, -0.045, 0.062, bevel=0.008, bevel_end=False),
        ), SHELL),
        Part("link6_cap", _hull(
            ring((0, 0, 0.028), _Z, 0.044), ring((0, 0, 0.056), _Z, 0.040),
            ring((0.03, 0, 0.028), _Z, 0.04), ring((0.03, 0, 0.05), _Z, 0.036),
        ), CAP),
        Part("link6_back", housing(wrist, _Y, 0.036, 0.058, 0.082, bevel=0.006), CAP),
    ]
    # Link 7: the flange, a short round body with the pilot housing at 45 deg.
    parts["link7"] = [
        Part("link7", _hull(
            housing((0, 0, 0), _Z, R_WRIST, 0.052, 0.107, bevel=0.006),
            housing((0.035, 0.035, 0), _Z, 0.03, 0.055, 0.103, bevel=0.006),
        ), SHELL),
    ]
    # Hand: a box long along the finger travel (y) with rounded ends, on a round neck.
    parts["hand"] = [
        Part("hand_neck", housing((0, 0, 0), _Z, 0.031, -0.002, 0.012, bevel=0.003), CAP),
        Part("hand", _hull(
            housing((0, -0.072, 0.03), _Y, 0.03, -0.032, 0.0, bevel=0.008, bevel_end=False),
            housing((0, 0.072, 0.03), _Y, 0.03, 0.0, 0.032, bevel=0.008, bevel_start=False),
            # narrower toward the fingers: the gripper camera, 0.1 m off the hand's side,
            # sees past it as CALVIN's does
            np.array([[sx * w, sy * 0.09, z] for sx in (-1, 1) for sy in (-1, 1)
                      for w, z in ((0.031, 0.01), (0.031, 0.035), (0.02, 0.056))]),
        ), HAND),
        Part("hand_strip", np.array([[sx * 0.0315, sy * 0.08, z] for sx in (-1, 1)
                                     for sy in (-1, 1) for z in (0.012, 0.02)]), CAP),
    ]
    # Finger (left; the right one is the same body turned about z): CALVIN's "longer finger"
    # (panda_longer_finger), fitted to its gripper-camera renders (fingers open and closed):
    # a root block on the finger slide, set out from the pad line, and a slim prong that tapers
    # along y to a point 0.0985 below the slide. The prong's inner face sits 1.8 mm outside
    # the pad's (local y 0), so the closed fingers show CALVIN's narrow slit between them; its
    # top face, stepping in from the root, catches the light as CALVIN's does.
    parts["finger"] = [
        Part("finger_root", np.array(
            [[sx * 0.008, y, z] for sx in (-1, 1) for y in (0.0105, 0.0265) for z in (0.0, 0.032)]
        ), FINGER),
        Part("finger", np.array(
            [[-0.001 + sx * 0.006, y, 0.032] for sx in (-1, 1) for y in (0.0018, 0.0187)]
            + [[-0.001 + sx * 0.006, y, 0.0985] for sx in (-1, 1) for y in (0.0018, 0.0033)]
        ), FINGER),
    ]
    return parts
