"""Cartesian control of the Panda: TCP pose target -> joint position targets by damped
least-squares inverse kinematics, with a null-space pull toward the neutral pose."""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.calvin import robot
from susie_bench.envs.calvin.transforms import rotation_error
from susie_bench.envs.calvin.scene import CalvinModel


class CartesianController:
    """Solves for arm joint targets that put the TCP at a target pose.

    IK runs on a private MjData (the simulation state is never touched), warm-started from the
    previous solution. A relative action moves the target by at most 2 cm, where one damped
    Gauss-Newton step is already accurate to a fraction of a millimetre, so further iterations
    run only for larger jumps (absolute actions).
    """

    # Within this distance of the target, one linearised step lands close enough that another
    # forward-kinematics pass would cost more than it corrects.
    LINEAR_POS = 0.021
    LINEAR_ROT = 0.06

    def __init__(self, cm: CalvinModel, damping: float = 1e-3, null_gain: float = 0.05,
                 max_iterations: int = 4):
        self._cm = cm
        self._data = mujoco.MjData(cm.model)
        self._damping_eye = damping * np.eye(6)
        self._null_gain = null_gain
        self._max_iterations = max_iterations
        start = int(cm.arm_dof[0])
        if not np.array_equal(cm.arm_dof, np.arange(start, start + 7)):
            raise AssertionError("the arm's degrees of freedom must be contiguous")
        self._arm_dofs = slice(start, start + 7)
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
            tcp = d.site_xpos[cm.tcp_site]
            err = np.concatenate([pos - tcp, rotation_error(mat, d.site_xmat[cm.tcp_site])])
            if np.abs(err[:3]).max() < 1e-4 and np.abs(err[3:]).max() < 1e-3:
                break
            mujoco.mj_comPos(cm.model, d)
            mujoco.mj_jacSite(cm.model, d, self._jacp, self._jacr, cm.tcp_site)
            jac = np.vstack([self._jacp[:, self._arm_dofs], self._jacr[:, self._arm_dofs]])
            # Damped least squares dq = J^T (J J^T + lambda I)^-1 err, plus a pull toward the
            # neutral pose projected into the null space (I - J^+ J) so it never moves the TCP;
            # one solve serves both right-hand sides.
            pull = self._null_gain * (robot.NEUTRAL_JOINTS - q)
            x = np.linalg.solve(jac @ jac.T + self._damping_eye, np.stack([err, jac @ pull], axis=1))
            q = np.clip(q + pull + jac.T @ (x[:, 0] - x[:, 1]), robot.JOINT_LOWER, robot.JOINT_UPPER)
            if np.abs(err[:3]).max() < self.LINEAR_POS and np.abs(err[3:]).max() < self.LINEAR_ROT:
                break
        return q
