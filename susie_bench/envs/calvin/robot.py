"""Franka Emika Panda with a parallel two-finger gripper, built from primitives with MjSpec.

Kinematics are the public Panda ones (the flange chain of the spec); link bodies, joint axes and
limits follow them exactly. Physics sees capsules, cylinders and boxes (mass and contacts; not
drawn, geom group ``HIDDEN_GROUP``); the cameras see convex shapes generated in
:mod:`panda_shapes` that trace the real links (white shells, dark joint caps, the hand and its
fingers), massless and contact-free in ``VISUAL_GROUP``. The hand is rotated -45 deg about the flange axis and
carries two prismatic fingers (0 to 0.04 m each) and the gripper camera. The tool centre point
(TCP) site sits 0.14 m beyond the flange along the gripper axis, between the finger pads.

Link masses come from the geoms (density of water: a few kg a link). Every arm body is
gravity compensated, so joint position servos track their targets without
sag and Cartesian control stays accurate under load.
"""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.calvin import panda_shapes
from susie_bench.envs.calvin.transforms import camera_xyaxes

NEUTRAL_JOINTS = np.array([-1.21779, 1.03988, 2.11978, -2.34205, -0.87016, 1.64119, 0.55345])
JOINT_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
JOINT_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
FINGER_TRAVEL = 0.04  # per finger; the gripper opening width is the sum of both
TCP_OFFSET = 0.14  # beyond the flange, along the gripper axis

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_left", "finger_right")
TCP_SITE = "tcp"
HAND_BODY = "hand"
GRIPPER_CAMERA = "gripper_camera"
ROBOT_BODY_PREFIX = "panda/"  # every robot body's name starts with this (used for contacts)

_SQRT_HALF = np.sqrt(0.5)
# (position in parent frame, orientation wxyz in parent frame) for link1..link7: the public
# Panda chain (joint axes are each link's local z).
_LINK_FRAMES = (
    ((0.0, 0.0, 0.333), (1.0, 0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (_SQRT_HALF, -_SQRT_HALF, 0.0, 0.0)),
    ((0.0, -0.316, 0.0), (_SQRT_HALF, _SQRT_HALF, 0.0, 0.0)),
    ((0.0825, 0.0, 0.0), (_SQRT_HALF, _SQRT_HALF, 0.0, 0.0)),
    ((-0.0825, 0.384, 0.0), (_SQRT_HALF, -_SQRT_HALF, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (_SQRT_HALF, _SQRT_HALF, 0.0, 0.0)),
    ((0.088, 0.0, 0.0), (_SQRT_HALF, _SQRT_HALF, 0.0, 0.0)),
)
_FLANGE = 0.107
# Overdamped servos (damping well above the link inertias) act as a first-order lag,
# joint velocity ~ (KP / KV) * error: with the set-point filter below that reproduces
# PyBullet's position control as calvin_env uses it (10 % of the error per 1/240 s step,
# ~0.04 s), fitted to CALVIN's recorded TCP paths. Torque limits as the real Panda's.
_KV = (300, 300, 200, 200, 60, 60, 60)
_KP = tuple(45 * kv for kv in _KV)
_TORQUE = (87, 87, 87, 87, 12, 12, 12)
ARM_TARGET_TAU = 0.02  # s; the control step is 1/30 s
# calvin_env drives the arm with PyBullet POSITION_CONTROL (force 200, max velocity 2 rad/s):
# each 1/240 s physics step a joint moves PYBULLET_GAIN of its remaining error.
PYBULLET_GAIN = 0.1
PYBULLET_STEP = 1 / 240
ARM_MAX_VELOCITY = 2.0
FINGER_KP = 2400.0
FINGER_CLOSE_FORCE, FINGER_OPEN_FORCE = 100.0, 2.0

# In the hand frame (z toward the fingertips, fingers sliding along y): calvin_env's gripper
# camera link (xyz (-0.1, 0, 0), rpy (1.3, 0, -1.57) on panda_hand, looking along its +y).
GRIPPER_CAMERA_POS = np.array([-0.1, 0.0, 0.0])
GRIPPER_CAMERA_FORWARD = np.array([0.2675, 0.0002, 0.9636])
GRIPPER_CAMERA_UP = np.array([0.9636, 0.0008, -0.2675])

WHITE = (0.93, 0.93, 0.92, 1.0)
DARK = (0.18, 0.18, 0.2, 1.0)
_MATERIAL_RGBA = {
    panda_shapes.SHELL: WHITE,
    panda_shapes.CAP: (0.24, 0.24, 0.26, 1.0),
    panda_shapes.HAND: (0.9, 0.91, 0.92, 1.0),
    panda_shapes.FINGER: WHITE,  # CALVIN's long fingers are white
}
# Geom groups: what the cameras draw (MuJoCo's default render option draws groups 0-2) and the
# robot's mass- and contact-carrying primitives, which are not drawn.
VISUAL_GROUP = 1
HIDDEN_GROUP = 3

# Collision bits shared with the furniture module: the robot collides with the world, blocks
# and moving furniture, never with itself.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1 | 4 | 8


def _collision(collides: bool) -> dict:
    return dict(contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY) if collides else dict(contype=0, conaffinity=0)


def _capsule(body: mujoco.MjsBody, a, b, radius: float, collides: bool) -> None:
    """A link capsule: it gives the link its mass (and, where ``collides``, its contacts) but is
    not drawn; the link's look comes from its :mod:`panda_shapes` parts."""
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*a, *b], size=[radius, 0, 0],
                  rgba=WHITE, group=HIDDEN_GROUP, **_collision(collides))


def _hub(body: mujoco.MjsBody, radius: float, half_length: float) -> None:
    """A cylinder along the body's local z around the joint: mass only (not drawn, no contacts)."""
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[radius, half_length, 0], rgba=DARK,
                  group=HIDDEN_GROUP, **_collision(False))


def _add_visuals(spec: mujoco.MjSpec, body: mujoco.MjsBody, shape: str) -> None:
    """Draw ``body`` with the convex parts of ``panda_shapes`` for ``shape`` (massless,
    contact-free geoms in the visual group; each mesh is built once per spec)."""
    for part in panda_shapes.link_parts()[shape]:
        mesh = f"panda_{part.name}"
        if spec.mesh(mesh) is None:
            spec.add_mesh(name=mesh, uservert=part.points.ravel().tolist())
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh, density=0,
                      rgba=_MATERIAL_RGBA[part.material], group=VISUAL_GROUP, **_collision(False))


def add_panda(spec: mujoco.MjSpec, base_pos=(-0.34, -0.46, 0.24)) -> None:
    """Add the Panda, its servos and the TCP site to ``spec`` with its base at ``base_pos``."""
    world = spec.worldbody
    base = world.add_body(name=ROBOT_BODY_PREFIX + "link0", pos=list(base_pos))
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.09, 0.05, 0], pos=[0, 0, 0.05],
                  rgba=WHITE, group=HIDDEN_GROUP, **_collision(False))
    _capsule(base, (0, 0, 0.08), (0, 0, 0.2), 0.07, collides=False)
    _add_visuals(spec, base, "link0")

    parent = base
    for i, (pos, quat) in enumerate(_LINK_FRAMES):
        link = parent.add_body(
            name=f"{ROBOT_BODY_PREFIX}link{i + 1}", pos=list(pos), quat=list(quat), gravcomp=1.0,
        )
        link.add_joint(
            name=ARM_JOINTS[i], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
            range=[JOINT_LOWER[i], JOINT_UPPER[i]], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=0.1, damping=1.0,
        )
        _hub(link, 0.062 if i < 4 else 0.05, 0.065 if i < 4 else 0.05)
        _add_visuals(spec, link, f"link{i + 1}")
        # Shell from this joint to the next one (axis-aligned segments trace the real links'
        # offsets: the 0.0825 m elbow, the 0.088 m wrist).
        # The base and shoulder (links 0-2) stay well above the desk and cabinet in every
        # reachable pose, so they are visual only: a third less collision work per step.
        if i + 1 < len(_LINK_FRAMES):
            nx, ny, nz = _LINK_FRAMES[i + 1][0]
            radius, collides = (0.06 if i < 4 else 0.045), i >= 2
            if abs(nx) > 0 and abs(ny) > 0:
                _capsule(link, (0, 0, 0), (nx, 0, 0), radius, collides)
                _capsule(link, (nx, 0, 0), (nx, ny, nz), radius, collides)
            elif np.linalg.norm([nx, ny, nz]) > 0:
                _capsule(link, (0, 0, 0), (nx, ny, nz), radius, collides)
        parent = link
    _add_hand(spec, parent)

    for i, joint in enumerate(ARM_JOINTS):
        # The joint target passes through a first-order filter (time constant ARM_TARGET_TAU):
        # a new target arrives once per 30 Hz control step, and stepping the servos' set point
        # jerks the hand hard enough to shake a held block loose.
        spec.add_actuator(
            name=f"servo_{joint}", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT,
            dyntype=mujoco.mjtDyn.mjDYN_FILTEREXACT, dynprm=[ARM_TARGET_TAU] + [0] * 9,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[_KP[i]] + [0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, -_KP[i], -_KV[i]] + [0] * 7,
            ctrlrange=[JOINT_LOWER[i], JOINT_UPPER[i]], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-_TORQUE[i], _TORQUE[i]], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
    for joint in FINGER_JOINTS:
        # As calvin_env's PyBullet fingers: an overdamped position servo (the same ~0.04 s lag
        # as the arm: 0.080 -> 0.034 -> 0.015 m of opening over the first 30 Hz steps) that
        # closes with up to 100 N and opens with only 2 N (calvin_env: gripper_force / 100),
        # so opening is force-limited at first. Closed on a 4 cm block it squeezes with ~50 N,
        # enough to hold a 1 kg block through friction with a wide margin.
        spec.add_actuator(
            name=f"servo_{joint}", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[FINGER_KP] + [0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, -FINGER_KP, -FINGER_KP / 24] + [0] * 7,
            ctrlrange=[0, FINGER_TRAVEL], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-FINGER_CLOSE_FORCE, FINGER_OPEN_FORCE], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
    # The fingers are geared together, as on the real hand. Two independent force-saturated
    # servos squeeze a block with equal forces at any offset, so the pair (and a held block)
    # is free to drift off-centre.
    spec.add_equality(
        type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGER_JOINTS[1], name2=FINGER_JOINTS[0],
        data=[0, 1, 0, 0, 0] + [0] * 7,
    )


def _add_hand(spec: mujoco.MjSpec, link7: mujoco.MjsBody) -> None:
    # -45 deg about the flange axis, as on the real robot.
    c, s = np.cos(-np.pi / 8), np.sin(-np.pi / 8)
    hand = link7.add_body(
        name=ROBOT_BODY_PREFIX + HAND_BODY, pos=[0, 0, _FLANGE], quat=[c, 0, 0, s],
        gravcomp=1.0,
    )
    _hub(hand, 0.045, 0.012)
    hand.add_geom(  # the hand housing, long along the finger travel (local y)
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.028, 0.1, 0.028], pos=[0, 0, 0.035],
        rgba=WHITE, group=HIDDEN_GROUP, **_collision(True),
    )
    _add_visuals(spec, hand, "hand")
    hand.add_site(name=TCP_SITE, pos=[0, 0, TCP_OFFSET], size=[0.005, 0, 0], rgba=[1, 0, 0, 0])
    # CALVIN's gripper camera: a link 0.1 m to the hand's -x side, looking along the gripper
    # axis tilted 15.5 deg toward it, image-up toward the fingers (so the fingertips show at
    # the top of its image).
    hand.add_camera(
        name=GRIPPER_CAMERA, pos=list(GRIPPER_CAMERA_POS), fovy=75,
        xyaxes=camera_xyaxes(GRIPPER_CAMERA_POS, GRIPPER_CAMERA_POS + GRIPPER_CAMERA_FORWARD, GRIPPER_CAMERA_UP),
    )
    for name, quat in ((FINGER_JOINTS[0], [1, 0, 0, 0]), (FINGER_JOINTS[1], [0, 0, 0, 1])):
        finger = hand.add_body(
            name=ROBOT_BODY_PREFIX + name, pos=[0, 0, 0.0584], quat=quat, gravcomp=1.0,
            explicitinertial=True, mass=0.1, inertia=[5e-5, 5e-5, 2e-5],
        )
        finger.add_joint(
            name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0],
            range=[0, FINGER_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=0.01, damping=0.1,  # light: the servo's damping sets the finger speed
        )
        finger.add_geom(  # the finger body, set back from the pad
            type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.008, 0.03], pos=[0, 0.016, 0.03],
            rgba=WHITE, group=HIDDEN_GROUP, **_collision(True),
        )
        _add_visuals(spec, finger, "finger")
        # The pad's inner face lies at local y = 0, so the opening width is exactly the sum of
        # both finger joints. Torsional friction (condim 4) stops a held block from spinning.
        # Stiffer than MuJoCo's default contact (time constant 0.02 s): at 40 N the soft default
        # sinks ~1 mm, so a block gripped a few hundredths of a radian askew bears on two
        # diagonal pad corners and pivots out of the hand while it is turned.
        finger.add_geom(
            name=f"{name}_pad", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.011, 0.007, 0.022],
            pos=[0, 0.007, 0.075], rgba=WHITE, friction=[1.5, 0.02, 0.001], condim=4,
            solref=[0.01, 1.0], group=HIDDEN_GROUP, **_collision(True),
        )
