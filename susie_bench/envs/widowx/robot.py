"""The Trossen/Interbotix WidowX 250s (6 DoF arm, parallel gripper), built with MjSpec.

Kinematics follow the public Interbotix ``wx250s`` description: each joint's offset from the
previous joint's frame, its axis and its range (:data:`CHAIN`); the end effector sits a fixed
0.043 m (to the gripper bar) plus 0.0055 m beyond the wrist-rotate joint along its x axis. In
the zero pose every link frame is aligned with the base frame: x forward, y left, z up.

The links are drawn and collide as a few boxes and capsules in the real arm's black and dark
grey (no meshes are loaded). Masses are light (the real arm moves a 250 g payload) and every
link is gravity compensated, so the joint servos track their set points without sag.

The gripper's two fingers slide along the gripper's y axis, geared together; a finger's joint
value is the distance of its pad's inner face from the gripper's centre line, 0.015 m (closed)
to 0.037 m (open), as SimplerEnv calibrates the real gripper, so the pads open 3.0 to 7.4 cm
apart. The pads are 4.5 cm long along the approach axis and high-friction rubber with
torsional friction, so a held object neither slides out nor spins.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

ROBOT_PREFIX = "widowx/"  # every robot body's name starts with this (contact labels)


@dataclass(frozen=True)
class Joint:
    name: str
    offset: tuple[float, float, float]  # from the previous joint's frame (the base for the first)
    axis: tuple[float, float, float]
    range: tuple[float, float]


# The Interbotix wx250s chain (metres, radians).
CHAIN: tuple[Joint, ...] = (
    Joint("waist", (0.0, 0.0, 0.072), (0, 0, 1), (-np.pi, np.pi)),
    Joint("shoulder", (0.0, 0.0, 0.03865), (0, 1, 0), (-1.885, 1.990)),
    Joint("elbow", (0.04975, 0.0, 0.25), (0, 1, 0), (-2.147, 1.606)),
    Joint("forearm_roll", (0.175, 0.0, 0.0), (1, 0, 0), (-np.pi, np.pi)),
    Joint("wrist_angle", (0.075, 0.0, 0.0), (0, 1, 0), (-1.745, 2.147)),
    Joint("wrist_rotate", (0.065, 0.0, 0.0), (1, 0, 0), (-np.pi, np.pi)),
)
ARM_JOINTS = tuple(joint.name for joint in CHAIN)
JOINT_LOWER = np.array([joint.range[0] for joint in CHAIN])
JOINT_UPPER = np.array([joint.range[1] for joint in CHAIN])
GRIPPER_BAR_X = 0.043  # from the wrist-rotate joint to the gripper bar
EE_OFFSET = GRIPPER_BAR_X + 0.0055  # the end effector, beyond the wrist-rotate joint along x
# SimplerEnv's calibrated home pose of the Bridge WidowX (waist .. wrist_rotate), gripper open.
HOME_JOINTS = np.array([-0.0184, 0.0399, 0.2224, -0.0046, 1.3652, 0.0015])

FINGER_JOINTS = ("left_finger", "right_finger")
FINGER_CLOSED, FINGER_OPEN = 0.015, 0.037  # pad face to centre line, each finger
# The finger servo's set point runs past both ends of the travel (the joint limits stop the
# fingers): closed on an object it still squeezes (up to FINGER_FORCE), and "open" is held
# firmly against the stop. Gripper command g in [0, 1] -> set point lerp(g, CLOSE, OPEN).
FINGER_TARGET_CLOSE, FINGER_TARGET_OPEN = 0.003, 0.039
FINGER_FORCE = 15.0  # N per finger, the servo's force limit (the real gripper squeezes ~10-20 N)
PAD_LENGTH = 0.045  # along the approach axis, from the gripper bar's front face
PAD_HALF_HEIGHT = 0.011
PAD_THICKNESS = 0.008
PAD_START = EE_OFFSET  # the pads begin at the bar's front face, where the end effector is
# The point midway between the pads' centres: where an object is held.
PINCH_OFFSET = PAD_START + PAD_LENGTH / 2

EE_SITE = "ee"
PINCH_SITE = "pinch"
GRIPPER_BODY = ROBOT_PREFIX + "gripper_link"
FINGER_PAD_GEOMS = tuple(f"{name}_pad" for name in FINGER_JOINTS)

# Servos: overdamped (damping far above the link inertias), so a joint moves as a first-order
# lag toward its set point with time constant KV / KP = 0.04 s, and the set point itself is
# filtered (ARM_TARGET_TAU) so that a new target every 0.2 s does not jerk a held object loose.
# Implicit integration of the damping keeps this stable at the coarse physics step.
_KP = (300.0, 400.0, 300.0, 120.0, 120.0, 80.0)
_KV = tuple(0.04 * kp for kp in _KP)
_TORQUE = (10.0, 20.0, 15.0, 6.0, 6.0, 4.0)  # N m, the Dynamixel servos' class (XM540 / XM430)
ARM_TARGET_TAU = 0.03  # s
_ARMATURE = (0.02, 0.02, 0.02, 0.005, 0.005, 0.003)  # the servos' reflected rotor inertia
FINGER_KP, FINGER_KV = 2000.0, 60.0

BLACK = (0.08, 0.08, 0.09, 1.0)
DARK_GREY = (0.22, 0.22, 0.24, 1.0)
ALUMINIUM = (0.55, 0.56, 0.58, 1.0)
PAD_RUBBER = (0.12, 0.12, 0.12, 1.0)

# Collision bits (shared with the scene parts): 1 fixed scenery, 2 robot, 4 objects. The robot
# touches scenery and objects, never itself.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1 | 4
_COLLIDES = dict(contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)
_DRAWN_ONLY = dict(contype=0, conaffinity=0, density=0)
_BOX, _CAPSULE, _CYLINDER = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER


def _box(body: mujoco.MjsBody, lo, hi, rgba, collides: bool, **kw) -> mujoco.MjsGeom:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return body.add_geom(type=_BOX, pos=list((lo + hi) / 2), size=list((hi - lo) / 2), rgba=list(rgba),
                         **(_COLLIDES if collides else _DRAWN_ONLY), **kw)


def _capsule(body: mujoco.MjsBody, a, b, radius: float, rgba, collides: bool) -> None:
    body.add_geom(type=_CAPSULE, fromto=[*a, *b], size=[radius, 0, 0], rgba=list(rgba),
                  **(_COLLIDES if collides else _DRAWN_ONLY))


def _servo_can(body: mujoco.MjsBody, pos, axis: str, rgba=DARK_GREY) -> None:
    """A Dynamixel servo's round end cap at a joint, drawn only."""
    quat = {"x": [0.5**0.5, 0, 0.5**0.5, 0], "y": [0.5**0.5, 0.5**0.5, 0, 0], "z": [1, 0, 0, 0]}[axis]
    body.add_geom(type=_CYLINDER, pos=list(pos), quat=quat, size=[0.022, 0.026, 0], rgba=list(rgba),
                  **_DRAWN_ONLY)


def _link(parent: mujoco.MjsBody, joint: Joint, mass: float, inertia) -> mujoco.MjsBody:
    body = parent.add_body(name=ROBOT_PREFIX + joint.name + "_link", pos=list(joint.offset), gravcomp=1.0,
                           explicitinertial=True, mass=mass, inertia=list(inertia))
    index = ARM_JOINTS.index(joint.name)
    body.add_joint(name=joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(joint.axis),
                   range=list(joint.range), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                   armature=_ARMATURE[index], damping=0.1)
    return body


def add_widowx(spec: mujoco.MjSpec, base_pos=(0.0, 0.0, 0.0)) -> None:
    """Add the arm, its servos and the ``ee`` / ``pinch`` sites to ``spec``, base at ``base_pos``."""
    base = spec.worldbody.add_body(name=ROBOT_PREFIX + "base_link", pos=list(base_pos))
    # The base: a low plate and the waist servo's housing (drawn; the arm never reaches them).
    _box(base, (-0.07, -0.06, 0.0), (0.05, 0.06, 0.012), BLACK, collides=False)
    _box(base, (-0.035, -0.035, 0.012), (0.035, 0.035, 0.062), DARK_GREY, collides=False)

    shoulder = _link(base, CHAIN[0], 0.45, (8e-4, 8e-4, 6e-4))
    # the shoulder bracket up to the shoulder axis
    _box(shoulder, (-0.03, -0.035, -0.01), (0.03, 0.035, 0.03), BLACK, collides=False)
    _servo_can(shoulder, (0, 0, 0.03865), "y")

    upper_arm = _link(shoulder, CHAIN[1], 0.35, (4e-3, 4e-3, 4e-4))
    ex, _, ez = CHAIN[2].offset
    # The upper arm is a straight tube to the elbow's offset corner (the real link's L shape).
    _capsule(upper_arm, (0, 0, 0.02), (ex, 0, ez - 0.02), 0.02, BLACK, collides=True)
    _servo_can(upper_arm, (ex, 0, ez), "y")

    upper_forearm = _link(upper_arm, CHAIN[2], 0.25, (5e-4, 1.5e-3, 1.5e-3))
    _capsule(upper_forearm, (0.025, 0, 0), (CHAIN[3].offset[0], 0, 0), 0.018, BLACK, collides=True)

    lower_forearm = _link(upper_forearm, CHAIN[3], 0.2, (2e-4, 4e-4, 4e-4))
    _capsule(lower_forearm, (0.0, 0, 0), (CHAIN[4].offset[0] - 0.02, 0, 0), 0.017, BLACK, collides=True)
    _servo_can(lower_forearm, (CHAIN[4].offset[0], 0, 0), "y")

    wrist = _link(lower_forearm, CHAIN[4], 0.12, (8e-5, 1e-4, 1e-4))
    _box(wrist, (0.012, -0.02, -0.018), (CHAIN[5].offset[0], 0.02, 0.018), DARK_GREY, collides=True)

    gripper = _link(wrist, CHAIN[5], 0.25, (2e-4, 3e-4, 3e-4))
    gripper.name = GRIPPER_BODY
    # The gripper servo, then the bar that carries the fingers.
    _box(gripper, (0.0, -0.02, -0.02), (GRIPPER_BAR_X - 0.008, 0.02, 0.02), BLACK, collides=True)
    _box(gripper, (GRIPPER_BAR_X - 0.008, -0.045, -0.012), (EE_OFFSET, 0.045, 0.012), ALUMINIUM,
         collides=True)
    gripper.add_site(name=EE_SITE, pos=[EE_OFFSET, 0, 0], size=[0.004, 0, 0], rgba=[1, 0, 0, 0])
    gripper.add_site(name=PINCH_SITE, pos=[PINCH_OFFSET, 0, 0], size=[0.004, 0, 0], rgba=[0, 1, 0, 0])

    for name, side in zip(FINGER_JOINTS, (1.0, -1.0)):
        # The finger body's origin lies on its pad's inner face, FINGER_OPEN from the centre at
        # the joint's reference value, so the joint value *is* that face's distance.
        finger = gripper.add_body(name=ROBOT_PREFIX + name, pos=[0, side * FINGER_OPEN, 0], gravcomp=1.0,
                                  explicitinertial=True, mass=0.03, inertia=[1e-5, 1e-5, 1e-5])
        finger.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, side, 0], ref=FINGER_OPEN,
                         range=[FINGER_CLOSED, FINGER_OPEN], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                         armature=0.02, damping=1.0)
        # The finger's carriage on the bar (drawn) and its pad (collides).
        _box(finger, (GRIPPER_BAR_X - 0.006, 0.0, -0.014) if side > 0 else (GRIPPER_BAR_X - 0.006, -0.012, -0.014),
             (PAD_START, 0.012, 0.014) if side > 0 else (PAD_START, 0.0, 0.014), DARK_GREY, collides=False)
        y0, y1 = (0.0, PAD_THICKNESS) if side > 0 else (-PAD_THICKNESS, 0.0)
        # Friction 1.0 and torsional friction (condim 4) like the real rubber pads; contacts a
        # little stiffer than MuJoCo's default so a squeezed object sinks < 1 mm into the pad.
        _box(finger, (PAD_START, y0, -PAD_HALF_HEIGHT), (PAD_START + PAD_LENGTH, y1, PAD_HALF_HEIGHT),
             PAD_RUBBER, collides=True, name=f"{name}_pad", friction=[1.0, 0.02, 0.0005], condim=4,
             solref=[0.01, 1.0], priority=1)

    for index, joint in enumerate(CHAIN):
        spec.add_actuator(
            name=f"servo_{joint.name}", target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
            dyntype=mujoco.mjtDyn.mjDYN_FILTEREXACT, dynprm=[ARM_TARGET_TAU] + [0] * 9,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[_KP[index]] + [0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, -_KP[index], -_KV[index]] + [0] * 7,
            ctrlrange=list(joint.range), ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-_TORQUE[index], _TORQUE[index]], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
    # One servo drives the left finger; the right one is geared to it (the real gripper's
    # single motor and linkage), so a held object stays centred.
    spec.add_actuator(
        name="servo_gripper", target=FINGER_JOINTS[0], trntype=mujoco.mjtTrn.mjTRN_JOINT,
        gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[FINGER_KP] + [0] * 9,
        biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, -FINGER_KP, -FINGER_KV] + [0] * 7,
        ctrlrange=[FINGER_TARGET_CLOSE, FINGER_TARGET_OPEN], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        forcerange=[-FINGER_FORCE, FINGER_FORCE], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )
    spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGER_JOINTS[1], name2=FINGER_JOINTS[0],
                      data=[0, 1, 0, 0, 0] + [0] * 7)


def finger_target(gripper_command: float) -> float:
    """The finger servo's set point for an absolute gripper command in [0, 1] (1 = open)."""
    return FINGER_TARGET_CLOSE + float(gripper_command) * (FINGER_TARGET_OPEN - FINGER_TARGET_CLOSE)
