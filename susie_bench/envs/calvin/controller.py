"""Cartesian control of the Panda: TCP pose target -> joint position targets by damped
least-squares inverse kinematics, with a null-space pull toward the neutral pose."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from susie_bench.envs.calvin import robot
from susie_bench.envs.calvin.scene import CalvinModel


def mat_to_euler(mat: np.ndarray) -> np.ndarray:
    """Rotation matrix -> extrinsic xyz euler (roll, pitch, yaw): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    # Scalar math: this runs four times per env step, where numpy's per-call overhead dominates.
    m00, m01, _, m10, m11, _, m20, m21, m22 = (float(v) for v in mat.ravel())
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
    r, p, y = euler
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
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


class CartesianController:
    """Solves for arm joint targets that put the TCP at a target pose.

    IK runs on a private MjData (the simulation state is never touched), warm-started from the
    previous solution so one or two damped Gauss-Newton iterations suffice per 30 Hz step.
    """

    def __init__(self, cm: CalvinModel, damping: float = 1e-3, null_gain: float = 0.05,
                 max_iterations: int = 2):
        self._cm = cm
        self._data = mujoco.MjData(cm.model)
        self._damping_eye = damping * np.eye(6)
        self._null_gain = null_gain
        self._max_iterations = max_iterations
        self._jacp = np.zeros((3, cm.model.nv))
        self._jacr = np.zeros((3, cm.model.nv))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix for arm joints ``q``."""
        d = self._data
        d.qpos[self._cm.arm_qpos] = q
        mujoco.mj_kinematics(self._cm.model, d)
        return d.site_xpos[self._cm.tcp_site].copy(), d.site_xmat[self._cm.tcp_site].reshape(3, 3).copy()

    def solve(self, q_seed: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        cm, d = self._cm, self._data
        q = q_seed.copy()
        for _ in range(self._max_iterations):
            d.qpos[cm.arm_qpos] = q
            mujoco.mj_kinematics(cm.model, d)
            mujoco.mj_comPos(cm.model, d)
            err = np.concatenate([
                pos - d.site_xpos[cm.tcp_site],
                rotation_error(mat, d.site_xmat[cm.tcp_site]),
            ])
            if np.abs(err[:3]).max() < 1e-4 and np.abs(err[3:]).max() < 1e-3:
                break
            mujoco.mj_jacSite(cm.model, d, self._jacp, self._jacr, cm.tcp_site)
            jac = np.vstack([self._jacp[:, cm.arm_dof], self._jacr[:, cm.arm_dof]])
            # Damped pseudo-inverse J^T (J J^T + lambda I)^-1, plus a pull toward the neutral
            # pose projected into the null space (I - J+ J) so it never moves the TCP.
            pinv = np.linalg.solve(jac @ jac.T + self._damping_eye, jac).T
            pull = self._null_gain * (robot.NEUTRAL_JOINTS - q)
            dq = pinv @ err + pull - pinv @ (jac @ pull)
            q = np.clip(q + dq, robot.JOINT_LOWER, robot.JOINT_UPPER)
        return q
