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

from susie_bench.envs.calvin.transforms import rotation_error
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
        self._qpos = np.array([model.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
        dofs = np.array([model.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
        if not np.array_equal(dofs, np.arange(dofs[0], dofs[0] + 6)):
            raise AssertionError("the arm's degrees of freedom must be contiguous")
        self._dofs = slice(int(dofs[0]), int(dofs[0]) + 6)
        self._site = model.site(robot.EE_SITE).id
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._weights = np.array([1, 1, 1, self.ROTATION_WEIGHT, self.ROTATION_WEIGHT, self.ROTATION_WEIGHT])

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position and rotation matrix for arm joints ``q``."""
        d = self._data
        d.qpos[self._qpos] = q
        mujoco.mj_kinematics(self._model, d)
        return d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy()

    def solve(self, q_start: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        """Joints (within the limits) that put the end effector at ``pos`` / ``mat``, or as near as
        the arm reaches, iterating from ``q_start``."""
        m, d, w = self._model, self._data, self._weights
        q = np.clip(np.asarray(q_start, dtype=float), robot.JOINT_LOWER, robot.JOINT_UPPER)
        for _ in range(self.ITERATIONS):
            d.qpos[self._qpos] = q
            mujoco.mj_kinematics(m, d)
            err = np.concatenate([pos - d.site_xpos[self._site], rotation_error(mat, d.site_xmat[self._site])])
            if (np.abs(err[:3]).max() < self.POSITION_TOLERANCE
                    and np.abs(err[3:]).max() < self.ROTATION_TOLERANCE):
                break
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site)
            jac = np.vstack([self._jacp[:, self._dofs], self._jacr[:, self._dofs]]) * w[:, None]
            step = jac.T @ np.linalg.solve(jac @ jac.T + self.DAMPING * np.eye(6), err * w)
            biggest = np.abs(step).max()
            if biggest > self.MAX_STEP:
                step *= self.MAX_STEP / biggest
            q = np.clip(q + step, robot.JOINT_LOWER, robot.JOINT_UPPER)
        return q
