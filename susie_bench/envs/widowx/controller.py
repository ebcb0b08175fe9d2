"""Cartesian control of the WidowX: end-effector pose target -> joint set points by damped least
squares inverse kinematics.

Each control step solves, from a starting guess (the env passes the previous set point), for
the joints that put the ``ee`` site at the commanded pose: Gauss-Newton iterations on the 6x6
Jacobian with a small damping
(Levenberg-Marquardt style), which keeps the step bounded near the wrist's singularity (forearm
roll and wrist rotate aligned) and at the edge of the reach, where the target is then met as
closely as the arm can. The position error is weighed in metres and the rotation error in
radians scaled by ``ROTATION_WEIGHT`` (0.1 m per radian, the size of the hand), so neither
dominates. The answer is clipped to the joint limits.
"""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.widowx import robot


class CartesianController:
    DAMPING = 1e-3  # lambda^2 on the weighted 6x6 system (m^2)
    ROTATION_WEIGHT = 0.1  # metres of error per radian
    ITERATIONS = 12
    POSITION_TOLERANCE = 1e-4  # m
    ROTATION_TOLERANCE = 1e-3  # rad
    MAX_STEP = 0.4  # rad: no joint moves further than this in one iteration

    def __init__(self, model: mujoco.MjModel):
        self._model = model
        self._data = mujoco.MjData(model)
        qpos = np.array([model.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
        dofs = np.array([model.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
        for adr in (qpos, dofs):
            if not np.array_equal(adr, np.arange(adr[0], adr[0] + 6)):
                raise AssertionError("the arm's joints must be contiguous")
        self._qpos = slice(int(qpos[0]), int(qpos[0]) + 6)
        self._dofs = slice(int(dofs[0]), int(dofs[0]) + 6)
        self._site = model.site(robot.EE_SITE).id
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._weights = np.array([1, 1, 1, self.ROTATION_WEIGHT, self.ROTATION_WEIGHT, self.ROTATION_WEIGHT])
        # Views made once (each MjData attribute access builds a new array) and constants: the
        # same arithmetic as before, less numpy overhead per iteration.
        d = self._data
        self._arm_q = d.qpos[self._qpos]
        self._site_xpos = d.site_xpos[self._site]
        self._site_xmat = d.site_xmat[self._site]
        self._site_mat = self._site_xmat.reshape(3, 3)
        self._jacp_arm = self._jacp[:, self._dofs]
        self._jacr_arm = self._jacr[:, self._dofs]
        self._column_weights = self._weights[:, None]
        self._damping_eye = self.DAMPING * np.eye(6)
        self._qt, self._qc, self._rot = np.empty(4), np.empty(4), np.empty(3)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position and rotation matrix for arm joints ``q``."""
        self._arm_q[:] = q
        mujoco.mj_kinematics(self._model, self._data)
        return self._site_xpos.copy(), self._site_mat.copy()

    def solve(self, q_start: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        """Joints (within the limits) that put the end effector at ``pos`` / ``mat``, or as near as
        the arm reaches, iterating from ``q_start``."""
        m, d, w = self._model, self._data, self._weights
        lower, upper = robot.JOINT_LOWER, robot.JOINT_UPPER
        mujoco.mju_mat2Quat(self._qt, np.ascontiguousarray(mat).ravel())  # the target's, once
        q = np.minimum(np.maximum(np.asarray(q_start, dtype=float), lower), upper)  # np.clip
        err = np.empty(6)
        jac = np.empty((6, 6))
        for _ in range(self.ITERATIONS):
            self._arm_q[:] = q
            mujoco.mj_kinematics(m, d)
            # err = [pos - ee, rotation_error(mat, ee_mat)], as calvin.transforms computes it
            np.subtract(pos, self._site_xpos, out=err[:3])
            mujoco.mju_mat2Quat(self._qc, self._site_xmat)
            mujoco.mju_subQuat(self._rot, self._qt, self._qc)
            err[3:] = self._site_mat @ self._rot
            e = err.tolist()
            if (max(abs(e[0]), abs(e[1]), abs(e[2])) < self.POSITION_TOLERANCE
                    and max(abs(e[3]), abs(e[4]), abs(e[5])) < self.ROTATION_TOLERANCE):
                break
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site)
            jac[:3] = self._jacp_arm
            jac[3:] = self._jacr_arm
            jw = jac * self._column_weights
            step = jw.T @ _solve(jw @ jw.T + self._damping_eye, err * w)
            biggest = max(map(abs, step.tolist()))
            if biggest > self.MAX_STEP:
                step *= self.MAX_STEP / biggest
            q = np.minimum(np.maximum(q + step, lower), upper)
        return q


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` for a vector ``b`` (the same LAPACK call) without its
    wrapper's overhead; numpy's own call (which raises for a singular matrix) if it fails."""
    if _gesv1 is not None:
        x = _gesv1(a, b, signature="dd->d")
        if np.isfinite(x).all():
            return x
    return np.linalg.solve(a, b)


try:  # numpy's LAPACK gufunc behind np.linalg.solve(a, b) for 1-d b
    from numpy.linalg import _umath_linalg

    _gesv1 = _umath_linalg.solve1
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _gesv1 = None
