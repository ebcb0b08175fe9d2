"""Cartesian control of the Panda: TCP pose target -> joint position targets by calvin_env's
inverse kinematics (PyBullet's damped least squares, reproduced)."""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.calvin import robot
from susie_bench.envs.calvin.transforms import rotation_error
from susie_bench.envs.calvin.scene import CalvinModel


class CartesianController:
    """Solves for arm joint targets that put the TCP at a target pose, the way calvin_env does.

    calvin_env (github mees/calvin_env, robot/robot.py and robot/mixed_ik.py) makes one PyBullet
    ``calculateInverseKinematics`` call per control step for the ``tcp`` link, from the arm's
    *measured* joints, with null-space arguments (rest pose = the neutral joints) and PyBullet's
    defaults. That call runs up to 20 damped least-squares iterations with damping 0.6 (strong
    for a 1 m arm: each iteration covers only part of the error, and least in badly conditioned
    directions), a weak pull toward the rest pose through the damped "null-space" projector,
    and each step's largest joint change capped at 45 deg; it stops once the position residual
    before a step is under 0.1 mm. The answer is clipped to the joint limits. Both the lag and
    the drift of CALVIN's TCP off its target follow from this, so we reproduce it (checked
    against PyBullet 3.2.7 to ~1e-3 rad).

    Running 20 Gauss-Newton iterations per step is slow in Python, so a target within
    LINEAR_POS / LINEAR_ROT of the TCP (every relative action) is solved in closed form on one
    Jacobian: in its singular basis the iteration is a 2x2 linear recurrence per direction. A
    larger jump (absolute actions, a runaway target) runs the iterations.
    """

    DAMPING_SQ = 0.36  # PyBullet's BussIK default damping lambda = 0.6
    NULL_GAIN = 1e-3  # fitted to PyBullet: its rest-pose pull per iteration
    ITERATIONS = 20  # PyBullet's default maxNumIterations
    RESIDUAL = 1e-4  # PyBullet's default residualThreshold (m)
    MAX_STEP = np.pi / 4  # BussIK's MaxAngleDLS
    # Targets closer than this are solved in closed form (the linearisation error is ~0.1 mm).
    LINEAR_POS = 0.04
    LINEAR_ROT = 0.12
    CHUNK = 10

    def __init__(self, cm: CalvinModel):
        self._cm = cm
        self._data = mujoco.MjData(cm.model)
        start = int(cm.arm_dof[0])
        if not np.array_equal(cm.arm_dof, np.arange(start, start + 7)):
            raise AssertionError("the arm's degrees of freedom must be contiguous")
        self._arm_dofs = slice(start, start + 7)
        self._jacp = np.zeros((3, cm.model.nv))
        self._jacr = np.zeros((3, cm.model.nv))
        self._steps = np.arange(self.ITERATIONS)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix for arm joints ``q``."""
        d = self._data
        d.qpos[self._cm.arm_qpos] = q
        mujoco.mj_kinematics(self._cm.model, d)
        return d.site_xpos[self._cm.tcp_site].copy(), d.site_xmat[self._cm.tcp_site].reshape(3, 3).copy()

    def _linearise(self, q: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose error (position, world rotation vector) and the 6x7 Jacobian at ``q``."""
        cm, d = self._cm, self._data
        d.qpos[cm.arm_qpos] = q
        mujoco.mj_kinematics(cm.model, d)
        err = np.concatenate([pos - d.site_xpos[cm.tcp_site], rotation_error(mat, d.site_xmat[cm.tcp_site])])
        mujoco.mj_comPos(cm.model, d)
        mujoco.mj_jacSite(cm.model, d, self._jacp, self._jacr, cm.tcp_site)
        return err, np.vstack([self._jacp[:, self._arm_dofs], self._jacr[:, self._arm_dofs]])

    def solve(self, q_measured: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        q, left = q_measured.copy(), self.ITERATIONS
        while left:
            err, jac = self._linearise(q, pos, mat)
            if np.abs(err[:3]).max() > self.LINEAR_POS or np.abs(err[3:]).max() > self.LINEAR_ROT:
                q = self._solve_iterative(q, pos, mat, err, jac, left)
                break
            # Closed form over a few iterations at a time, re-linearised in between: the error
            # of a fixed Jacobian grows with the square of the distance covered.
            q, done, stopped = self._solve_linear(q, err, jac, min(left, self.CHUNK))
            left = 0 if stopped else left - done
        return np.clip(q, robot.JOINT_LOWER, robot.JOINT_UPPER)

    def _solve_iterative(self, q, pos, mat, err, jac, iterations: int) -> np.ndarray:
        q = q.copy()
        for i in range(iterations):
            if i:
                err, jac = self._linearise(q, pos, mat)
            u = jac @ jac.T + self.DAMPING_SQ * np.eye(6)
            x = np.linalg.solve(u, np.column_stack([err, jac]))
            pull = self.NULL_GAIN * (robot.NEUTRAL_JOINTS - q)
            step = jac.T @ x[:, 0] + pull - jac.T @ (x[:, 1:] @ pull)
            biggest = np.abs(step).max()
            if biggest > self.MAX_STEP:
                step *= self.MAX_STEP / biggest
            q += step
            if np.linalg.norm(err[:3]) < self.RESIDUAL:
                break
        return q

    def _solve_linear(self, q, err, jac, iterations: int) -> tuple[np.ndarray, int, bool]:
        """``iterations`` DLS iterations on a fixed Jacobian: (joints, iterations done, whether
        the residual test stopped them)."""
        # J = U diag(s) V^T. Per singular direction, the task error e and the joint offset a from
        # the rest pose evolve by one DLS step as [e, a] <- M [e, a] with
        # M = [[r, g r s], [c, 1 - g r]], r = lam^2 / (s^2 + lam^2), c = s / (s^2 + lam^2);
        # its eigenvalues are 1 and mu = r (1 - g), so M^k = ((M - mu) - mu^k (M - 1)) / (1 - mu).
        # The joint direction J cannot move only feels the pull: b <- (1 - g) b.
        u, s, vt = np.linalg.svd(jac)
        v, null = vt[:6].T, vt[6]
        g = self.NULL_GAIN
        r = self.DAMPING_SQ / (s * s + self.DAMPING_SQ)
        c = s / (s * s + self.DAMPING_SQ)
        mu = r * (1 - g)
        offset = q - robot.NEUTRAL_JOINTS
        e0, a0 = u.T @ err, v.T @ offset
        # M - mu and M - 1 applied to [e0, a0], per direction
        fixed_e, fixed_a = (r - mu) * e0 + g * r * s * a0, c * e0 + (1 - g * r - mu) * a0
        moving_e, moving_a = (r - 1) * e0 + g * r * s * a0, c * e0 - g * r * a0
        powers = mu[None, :] ** self._steps[:iterations, None]  # mu^k, k = 0 .. iterations - 1
        # Position residual before each iteration: stop after the first one under RESIDUAL.
        e_k = (fixed_e - powers * moving_e) / (1 - mu)
        residual = np.linalg.norm(e_k @ u[:3].T, axis=1)
        below = np.flatnonzero(residual < self.RESIDUAL)
        n = int(below[0]) + 1 if below.size else iterations
        a_n = (fixed_a - mu ** n * moving_a) / (1 - mu)
        b = null @ offset
        return q + v @ (a_n - a0) + null * (b * ((1 - g) ** n - 1)), n, bool(below.size)
