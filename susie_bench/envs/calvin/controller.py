"""Cartesian control of the Panda: TCP pose target -> joint position targets by calvin_env's
inverse kinematics (PyBullet's damped least squares, reproduced)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.calvin import robot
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

    The arithmetic is numpy's, operation for operation as first written (that plain version is
    kept in tests/test_ik_exactness.py, which checks the two agree to the last bit): the speed
    comes from the arm-only kinematic model, numpy's LAPACK gufuncs called directly, buffers and
    views made once, and products computed once where the formulas repeat them.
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
        start = int(cm.arm_dof[0])
        if not np.array_equal(cm.arm_dof, np.arange(start, start + 7)):
            raise AssertionError("the arm's degrees of freedom must be contiguous")
        # The IK's forward kinematics and Jacobians run on a model of the arm alone (the same
        # bodies, joints and masses, none of the scene's 70-odd other geoms), which gives the
        # same numbers bit for bit at a third less cost per call; checked here, else the scene's.
        self._model = _arm_model(cm)
        self._data = mujoco.MjData(self._model)
        self._qpos, self._dofs, self._site = _arm_addresses(self._model)
        self._jacp = np.zeros((3, self._model.nv))
        self._jacr = np.zeros((3, self._model.nv))
        # Views into the IK's MjData, made once (each attribute access builds a new array).
        d = self._data
        self._site_xpos = d.site_xpos[self._site]
        self._site_xmat = d.site_xmat[self._site]
        self._site_mat = self._site_xmat.reshape(3, 3)
        self._arm_q = d.qpos[self._qpos]
        self._jacp_arm = self._jacp[:, self._dofs]
        self._jacr_arm = self._jacr[:, self._dofs]
        self._steps = np.arange(self.ITERATIONS)
        self._damping_eye = self.DAMPING_SQ * np.eye(6)
        self._qt = np.empty(4)
        self._qc = np.empty(4)
        self._rot = np.empty(3)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix for arm joints ``q``."""
        self._arm_q[:] = q
        mujoco.mj_kinematics(self._model, self._data)
        return self._site_xpos.copy(), self._site_mat.copy()

    def _linearise(self, q: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose error (position, world rotation vector toward the target quaternion ``_qt``)
        and the 6x7 Jacobian at ``q``. (The same operations as ``rotation_error`` and
        ``np.vstack`` of the Jacobian's rows, into fresh arrays: the results are identical.)"""
        m, d = self._model, self._data
        self._arm_q[:] = q
        mujoco.mj_kinematics(m, d)
        err = np.empty(6)
        np.subtract(pos, self._site_xpos, out=err[:3])
        mujoco.mju_mat2Quat(self._qc, self._site_xmat)
        mujoco.mju_subQuat(self._rot, self._qt, self._qc)  # expressed in the current frame
        err[3:] = self._site_mat @ self._rot
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site)
        jac = np.empty((6, 7))
        jac[:3] = self._jacp_arm
        jac[3:] = self._jacr_arm
        return err, jac

    def solve(self, q_measured: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        mujoco.mju_mat2Quat(self._qt, np.ascontiguousarray(mat).ravel())
        q, left = q_measured.copy(), self.ITERATIONS
        while left:
            err, jac = self._linearise(q, pos)
            if _absmax(err[:3]) > self.LINEAR_POS or _absmax(err[3:]) > self.LINEAR_ROT:
                q = self._solve_iterative(q, pos, err, jac, left)
                break
            # Closed form over a few iterations at a time, re-linearised in between: the error
            # of a fixed Jacobian grows with the square of the distance covered.
            q, done, stopped = self._solve_linear(q, err, jac, min(left, self.CHUNK))
            left = 0 if stopped else left - done
        return np.minimum(np.maximum(q, robot.JOINT_LOWER), robot.JOINT_UPPER)

    def _solve_iterative(self, q, pos, err, jac, iterations: int) -> np.ndarray:
        q = q.copy()
        rhs = np.empty((6, 8))
        for i in range(iterations):
            if i:
                err, jac = self._linearise(q, pos)
            u = jac @ jac.T + self._damping_eye
            rhs[:, 0] = err
            rhs[:, 1:] = jac
            x = _solve(u, rhs)
            pull = self.NULL_GAIN * (robot.NEUTRAL_JOINTS - q)
            step = jac.T @ x[:, 0] + pull - jac.T @ (x[:, 1:] @ pull)
            biggest = _absmax(step)
            if biggest > self.MAX_STEP:
                step *= self.MAX_STEP / biggest
            q += step
            e = err[:3]
            if math.sqrt(e.dot(e)) < self.RESIDUAL:  # np.linalg.norm's own arithmetic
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
        # (Each product below is computed once and reused where the formula repeats it.)
        u, s, vt = _svd(jac)
        v, null = vt[:6].T, vt[6]
        g = self.NULL_GAIN
        s2 = s * s + self.DAMPING_SQ
        r = self.DAMPING_SQ / s2
        c = s / s2
        mu = r * (1 - g)
        one_minus_mu = 1 - mu
        offset = q - robot.NEUTRAL_JOINTS
        e0, a0 = u.T @ err, v.T @ offset
        gr = g * r
        pull = gr * s * a0
        ce0 = c * e0
        # M - mu and M - 1 applied to [e0, a0], per direction
        fixed_e, fixed_a = (r - mu) * e0 + pull, ce0 + (1 - gr - mu) * a0
        moving_e, moving_a = (r - 1) * e0 + pull, ce0 - gr * a0
        powers = mu[None, :] ** self._steps[:iterations, None]  # mu^k, k = 0 .. iterations - 1
        # Position residual before each iteration: stop after the first one under RESIDUAL.
        e_k = (fixed_e - powers * moving_e) / one_minus_mu
        p = e_k @ u[:3].T
        residual = np.sqrt(np.add.reduce(p * p, axis=1))  # np.linalg.norm(p, axis=1)'s arithmetic
        below = residual < self.RESIDUAL
        stopped = bool(below.any())
        n = int(below.argmax()) + 1 if stopped else iterations
        a_n = (fixed_a - mu ** n * moving_a) / one_minus_mu
        b = null @ offset
        return q + v @ (a_n - a0) + null * (b * ((1 - g) ** n - 1)), n, stopped


def _absmax(x: np.ndarray) -> float:
    """``np.abs(x).max()`` of a short vector, without numpy's per-call overhead."""
    return max(map(abs, x.tolist()))


def _arm_addresses(model: mujoco.MjModel) -> tuple[slice, slice, int]:
    qpos = np.array([model.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
    dofs = np.array([model.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
    for adr in (qpos, dofs):
        if not np.array_equal(adr, np.arange(adr[0], adr[0] + 7)):
            raise AssertionError("the arm's joints must be contiguous")
    return (slice(int(qpos[0]), int(qpos[0]) + 7), slice(int(dofs[0]), int(dofs[0]) + 7),
            model.site(robot.TCP_SITE).id)


def _arm_model(cm: CalvinModel) -> mujoco.MjModel:
    """The Panda alone (no visual meshes), as ``build_spec`` places it; the scene's own model
    if its kinematics and Jacobians differ in any bit at a few test poses (they do not)."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    robot.add_panda(spec, base_pos=L.ROBOT_BASE)
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    arm = spec.compile()
    models = (cm.model, arm)
    datas = [mujoco.MjData(m) for m in models]
    rng = np.random.default_rng(0)
    for q in (robot.NEUTRAL_JOINTS, *rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER, (4, 7))):
        out = []
        for m, d in zip(models, datas):
            qpos, dofs, site = _arm_addresses(m)
            d.qpos[qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jacp, jacr, site)
            out.append(np.concatenate([d.site_xpos[site], d.site_xmat[site], jacp[:, dofs].ravel(),
                                       jacr[:, dofs].ravel()]))
        if not np.array_equal(out[0], out[1]):
            return cm.model
    return arm


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` (the same LAPACK call) without its wrapper's overhead; numpy's
    own call (which raises LinAlgError for a singular matrix) if that fails."""
    if _gesv is not None:
        x = _gesv(a, b, signature="dd->d")
        if np.isfinite(x).all():
            return x
    return np.linalg.solve(a, b)


def _svd(a: np.ndarray):
    """``np.linalg.svd(a)`` (the same LAPACK call, full matrices) without its wrapper's overhead;
    numpy's own call (which raises LinAlgError if it does not converge) if that fails."""
    if _gesdd is not None:
        u, s, vt = _gesdd(a, signature="d->ddd")
        if np.isfinite(s).all():
            return u, s, vt
    return np.linalg.svd(a)


try:  # numpy's own LAPACK gufuncs, which np.linalg.svd and np.linalg.solve call
    from numpy.linalg import _umath_linalg

    _gesdd, _gesv = _umath_linalg.svd_f, _umath_linalg.solve
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _gesdd = _gesv = None
