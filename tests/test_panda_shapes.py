"""The Panda's generated visual shapes: they compile to closed convex meshes of the expected
size, are drawn, and change nothing the physics sees (no contacts, no mass)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from susie_bench.envs.calvin import panda_shapes, robot
from susie_bench.envs.calvin.geometry import SCENES
from susie_bench.envs.calvin.scene import build_spec

# Each body's visual extent (body frame, metres): the public Panda's link extents plus a margin.
EXTENTS = {
    "link0": ((-0.16, -0.1, 0.0), (0.08, 0.1, 0.15)),
    "link1": ((-0.056, -0.13, -0.193), (0.056, 0.056, 0.056)),
    "link2": ((-0.056, -0.195, -0.056), (0.056, 0.056, 0.13)),
    "link3": ((-0.056, -0.056, -0.122), (0.139, 0.112, 0.057)),
    "link4": ((-0.139, -0.057, -0.057), (0.057, 0.125, 0.112)),
    "link5": ((-0.056, -0.056, -0.26), (0.056, 0.131, 0.053)),
    "link6": ((-0.049, -0.052, -0.045), (0.133, 0.083, 0.057)),
    "link7": ((-0.046, -0.046, 0.05), (0.082, 0.082, 0.108)),
    "hand": ((-0.033, -0.105, -0.003), (0.033, 0.105, 0.067)),
    "finger": ((-0.012, 0.0, 0.0), (0.012, 0.027, 0.1)),
}


@pytest.fixture(scope="module")
def spec_and_model():
    spec = build_spec(SCENES["D"])
    return spec, spec.compile()


def test_every_body_has_parts_within_the_panda_link_extents():
    parts = panda_shapes.link_parts()
    assert set(parts) == set(EXTENTS)
    for body, body_parts in parts.items():
        lo, hi = (np.array(v) for v in EXTENTS[body])
        for part in body_parts:
            assert part.material in robot._MATERIAL_RGBA
            assert np.all(part.points.min(0) >= lo - 1e-9), (part.name, part.points.min(0), lo)
            assert np.all(part.points.max(0) <= hi + 1e-9), (part.name, part.points.max(0), hi)


def test_meshes_compile_to_closed_convex_hulls(spec_and_model):
    _, model = spec_and_model
    names = [p.name for ps in panda_shapes.link_parts().values() for p in ps]
    for name in names:
        mesh = model.mesh(f"panda_{name}")
        v0, nv = model.mesh_vertadr[mesh.id], model.mesh_vertnum[mesh.id]
        f0, nf = model.mesh_faceadr[mesh.id], model.mesh_facenum[mesh.id]
        verts = model.mesh_vert[v0:v0 + nv]
        faces = model.mesh_face[f0:f0 + nf]
        assert nf >= 4 and nf <= 400, (name, nf)  # cheap to draw
        # closed: every edge is shared by exactly two faces, in opposite directions
        edges = {}
        for a, b, c in faces:
            for e in ((a, b), (b, c), (c, a)):
                edges[e] = edges.get(e, 0) + 1
        assert all(n == 1 and edges.get((b, a)) == 1 for (a, b), n in edges.items()), name
        # convex: no vertex lies outside any face's plane
        tri = verts[faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(normal, axis=1)
        keep = area > 1e-12
        normal = normal[keep] / area[keep, None]
        offset = np.einsum("ij,ij->i", normal, tri[keep, 0])
        assert np.max(verts @ normal.T - offset) < 1e-6, name


def test_visual_geoms_are_drawn_and_touch_no_physics(spec_and_model):
    _, model = spec_and_model
    drawn = hidden = 0
    for g in range(model.ngeom):
        body = model.body(model.geom_bodyid[g]).name
        if not body.startswith(robot.ROBOT_BODY_PREFIX):
            continue
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            assert model.geom_group[g] == robot.VISUAL_GROUP
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
            drawn += 1
        elif model.geom_group[g] == robot.HIDDEN_GROUP:
            hidden += 1
        else:  # only the finger pads are drawn primitives
            assert model.geom(g).name.endswith("_pad"), model.geom(g).name
    parts = panda_shapes.link_parts()
    assert drawn == sum(len(p) for p in parts.values()) + len(parts["finger"])  # 2 finger bodies
    assert hidden > 0
    # MuJoCo's default render option draws the visual group and not the hidden one.
    opt = mujoco.MjvOption()
    assert opt.geomgroup[robot.VISUAL_GROUP] and not opt.geomgroup[robot.HIDDEN_GROUP]


def test_visual_geoms_carry_no_mass(spec_and_model):
    spec, model = spec_and_model
    bare = spec.copy()
    for geom in list(bare.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH and geom.meshname.startswith("panda_"):
            bare.delete(geom)
    bare_model = bare.compile()
    np.testing.assert_array_equal(bare_model.body_mass, model.body_mass)
    np.testing.assert_array_equal(bare_model.body_inertia, model.body_inertia)
    np.testing.assert_array_equal(bare_model.body_ipos, model.body_ipos)
