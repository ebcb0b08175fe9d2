"""The controllers' fast paths give the same numbers, bit for bit, as the plain numpy code they
replaced (issue 33): the IK runs on a model of the arm alone, calls numpy's LAPACK gufuncs
directly, reuses buffers and products, and euler_to_mat uses math's cos and sin. A change there
that moves a last bit would change every trajectory (and the leaderboard's chain records), so
the plain versions are kept here as the reference."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from susie_bench.envs.calvin import controller as calvin_ik
from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.calvin import robot as panda
from susie_bench.envs.calvin.scene import CalvinModel
from susie_bench.envs.calvin.transforms import euler_to_mat, rotation_error
from susie_bench.envs.widowx import robot as wx
from susie_bench.envs.widowx.controller import CartesianController as WidowXController
from susie_bench.envs.widowx.env import get_scene
from susie_bench.envs.widowx.scene import WidowXModel


def _euler_to_mat_numpy(euler):
    r, p, y = euler
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


class _PlainCalvinIK:
    """calvin.controller.CartesianController as it was written before issue 33."""

    C = calvin_ik.CartesianController

    def __init__(self, cm: CalvinModel):
        self._cm, self._data = cm, mujoco.MjData(cm.model)
        start = int(cm.arm_dof[0])
        self._arm_dofs = slice(start, start + 7)
        self._jacp, self._jacr = np.zeros((3, cm.model.nv)), np.zeros((3, cm.model.nv))
        self._steps = np.arange(self.C.ITERATIONS)

    def _linearise(self, q, pos, mat):
        cm, d = self._cm, self._data
        d.qpos[cm.arm_qpos] = q
        mujoco.mj_kinematics(cm.model, d)
        err = np.concatenate([pos - d.site_xpos[cm.tcp_site], rotation_error(mat, d.site_xmat[cm.tcp_site])])
        mujoco.mj_comPos(cm.model, d)
        mujoco.mj_jacSite(cm.model, d, self._jacp, self._jacr, cm.tcp_site)
        return err, np.vstack([self._jacp[:, self._arm_dofs], self._jacr[:, self._arm_dofs]])

    def solve(self, q_measured, pos, mat):
        C = self.C
        q, left = q_measured.copy(), C.ITERATIONS
        while left:
            err, jac = self._linearise(q, pos, mat)
            if np.abs(err[:3]).max() > C.LINEAR_POS or np.abs(err[3:]).max() > C.LINEAR_ROT:
                q = self._solve_iterative(q, pos, mat, err, jac, left)
                break
            q, done, stopped = self._solve_linear(q, err, jac, min(left, C.CHUNK))
            left = 0 if stopped else left - done
        return np.clip(q, panda.JOINT_LOWER, panda.JOINT_UPPER)

    def _solve_iterative(self, q, pos, mat, err, jac, iterations):
        C, q = self.C, q.copy()
        for i in range(iterations):
            if i:
                err, jac = self._linearise(q, pos, mat)
            u = jac @ jac.T + C.DAMPING_SQ * np.eye(6)
            x = np.linalg.solve(u, np.column_stack([err, jac]))
            pull = C.NULL_GAIN * (panda.NEUTRAL_JOINTS - q)
            step = jac.T @ x[:, 0] + pull - jac.T @ (x[:, 1:] @ pull)
            biggest = np.abs(step).max()
            if biggest > C.MAX_STEP:
                step *= C.MAX_STEP / biggest
            q += step
            if np.linalg.norm(err[:3]) < C.RESIDUAL:
                break
        return q

    def _solve_linear(self, q, err, jac, iterations):
        C = self.C
        u, s, vt = np.linalg.svd(jac)
        v, null = vt[:6].T, vt[6]
        g = C.NULL_GAIN
        r = C.DAMPING_SQ / (s * s + C.DAMPING_SQ)
        c = s / (s * s + C.DAMPING_SQ)
        mu = r * (1 - g)
        offset = q - panda.NEUTRAL_JOINTS
        e0, a0 = u.T @ err, v.T @ offset
        fixed_e, fixed_a = (r - mu) * e0 + g * r * s * a0, c * e0 + (1 - g * r - mu) * a0
        moving_e, moving_a = (r - 1) * e0 + g * r * s * a0, c * e0 - g * r * a0
        powers = mu[None, :] ** self._steps[:iterations, None]
        e_k = (fixed_e - powers * moving_e) / (1 - mu)
        residual = np.linalg.norm(e_k @ u[:3].T, axis=1)
        below = np.flatnonzero(residual < C.RESIDUAL)
        n = int(below[0]) + 1 if below.size else iterations
        a_n = (fixed_a - mu ** n * moving_a) / (1 - mu)
        b = null @ offset
        return q + v @ (a_n - a0) + null * (b * ((1 - g) ** n - 1)), n, bool(below.size)


def _plain_widowx_solve(ctrl: WidowXController, model, data, q_start, pos, mat):
    """widowx.controller.CartesianController.solve as it was written before issue 33."""
    qadr = np.array([model.joint(j).qposadr[0] for j in wx.ARM_JOINTS])
    dofs = slice(int(model.joint(wx.ARM_JOINTS[0]).dofadr[0]), int(model.joint(wx.ARM_JOINTS[0]).dofadr[0]) + 6)
    site = model.site(wx.EE_SITE).id
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    w = np.array([1, 1, 1, ctrl.ROTATION_WEIGHT, ctrl.ROTATION_WEIGHT, ctrl.ROTATION_WEIGHT])
    q = np.clip(np.asarray(q_start, dtype=float), wx.JOINT_LOWER, wx.JOINT_UPPER)
    for _ in range(ctrl.ITERATIONS):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        err = np.concatenate([pos - data.site_xpos[site], rotation_error(mat, data.site_xmat[site])])
        if np.abs(err[:3]).max() < ctrl.POSITION_TOLERANCE and np.abs(err[3:]).max() < ctrl.ROTATION_TOLERANCE:
            break
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        jac = np.vstack([jacp[:, dofs], jacr[:, dofs]]) * w[:, None]
        step = jac.T @ np.linalg.solve(jac @ jac.T + ctrl.DAMPING * np.eye(6), err * w)
        biggest = np.abs(step).max()
        if biggest > ctrl.MAX_STEP:
            step *= ctrl.MAX_STEP / biggest
        q = np.clip(q + step, wx.JOINT_LOWER, wx.JOINT_UPPER)
    return q


def test_euler_to_mat_matches_numpys_trigonometry():
    rng = np.random.default_rng(0)
    for euler in rng.uniform(-7, 7, (2000, 3)):
        assert np.array_equal(euler_to_mat(euler), _euler_to_mat_numpy(euler))
    assert math.cos(1.0) == np.cos(1.0)


@pytest.fixture(scope="module")
def calvin_model():
    return CalvinModel.build(L.SCENES["D"])


def test_calvin_ik_runs_on_the_arm_model(calvin_model):
    fast = calvin_ik.CartesianController(calvin_model)
    assert fast._model is not calvin_model.model and fast._model.ngeom < calvin_model.model.ngeom // 3


@pytest.mark.parametrize("reach", [0.003, 0.02, 0.06, 0.3])  # closed form, chunks, the iterative path
def test_calvin_ik_is_bit_identical_to_the_plain_code(calvin_model, reach):
    fast, plain = calvin_ik.CartesianController(calvin_model), _PlainCalvinIK(calvin_model)
    rng = np.random.default_rng(int(reach * 1000))
    for _ in range(150):
        q = np.clip(panda.NEUTRAL_JOINTS + rng.normal(0, 0.5, 7), panda.JOINT_LOWER, panda.JOINT_UPPER)
        pos0, mat0 = fast.forward(q)
        pos = pos0 + rng.normal(0, reach, 3)
        mat = euler_to_mat(rng.normal(0, 3 * reach, 3)) @ mat0
        assert np.array_equal(fast.solve(q, pos, mat), plain.solve(q, pos, mat))


def test_widowx_ik_is_bit_identical_to_the_plain_code():
    wm = WidowXModel.build(get_scene("A"))
    fast = WidowXController(wm.model)
    data = mujoco.MjData(wm.model)
    rng = np.random.default_rng(1)
    for _ in range(300):
        q = np.clip(wx.HOME_JOINTS + rng.normal(0, 0.3, 6), wx.JOINT_LOWER, wx.JOINT_UPPER)
        pos0, mat0 = fast.forward(q)
        pos = pos0 + rng.normal(0, 0.03, 3)
        mat = euler_to_mat(rng.normal(0, 0.2, 3)) @ mat0
        start = np.clip(q + rng.normal(0, 0.05, 6), wx.JOINT_LOWER, wx.JOINT_UPPER)
        assert np.array_equal(fast.solve(start, pos, mat), _plain_widowx_solve(fast, wm.model, data, start, pos, mat))
