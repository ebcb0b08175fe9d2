"""Rotation conventions used throughout the env: extrinsic xyz euler angles (CALVIN's), MuJoCo
wxyz quaternions, world-frame rotation vectors, and camera frames."""

from __future__ import annotations

import math

import mujoco
import numpy as np


def mat_to_euler(mat: np.ndarray) -> np.ndarray:
    """Rotation matrix -> extrinsic xyz euler (roll, pitch, yaw): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    # Scalar math: this runs four times per env step, where numpy's per-call overhead dominates.
    m00, m01, _, m10, m11, _, m20, m21, m22 = mat.ravel().tolist()
    pitch = math.asin(min(1.0, max(-1.0, -m20)))
    if abs(m20) < 1 - 1e-9:
        roll = math.atan2(m21, m22)
        yaw = math.atan2(m10, m00)
    else:  # gimbal lock: put all rotation about z into yaw
        roll = 0.0
        yaw = math.atan2(-m01, m11)
    return np.array([roll, pitch, yaw])


def euler_to_mat(euler: np.ndarray) -> np.ndarray:
    """Extrinsic xyz euler -> 3x3 rotation matrix (inverse of :func:`mat_to_euler`)."""
    r, p, y = euler.tolist() if isinstance(euler, np.ndarray) else euler
    # math's cos and sin: the C library's, as numpy's give for float64 here (a test checks), at a
    # tenth of the cost on scalars
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, euler_to_mat(euler).ravel())
    return quat


def rotvec_to_mat(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, rotvec / angle, angle)
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """World-frame rotation vector that turns ``current`` into ``target`` (3x3 matrices)."""
    qt, qc, err = np.empty(4), np.empty(4), np.empty(3)
    mujoco.mju_mat2Quat(qt, target.ravel())
    mujoco.mju_mat2Quat(qc, current.ravel())
    mujoco.mju_subQuat(err, qt, qc)  # expressed in the current frame
    return current.reshape(3, 3) @ err


def camera_xyaxes(eye, lookat, up) -> list[float]:
    """x and y axes of a camera at ``eye`` looking at ``lookat`` (MuJoCo cameras look down their
    -z axis with +y up in the image)."""
    eye, lookat, up = (np.asarray(v, dtype=float) for v in (eye, lookat, up))
    back = eye - lookat
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    return [*right, *np.cross(back, right)]
