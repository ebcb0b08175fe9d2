"""Speed regression guard: a state-only env step may not get more than 2x slower.

Absolute times mean nothing on a shared machine, so each env's step time is measured as a ratio
against a fixed pure-MuJoCo workload (``mj_step`` of a small model built here: boxes tumbling on
a plane beside a damped three-link pendulum), the two timed alternately in the same process,
and the median of the per-round ratios taken. ``REFERENCE`` holds those ratios as measured on
this project's 2-core machine (AMD EPYC, MuJoCo 4.1.0, after the work of issue 33); the test
fails if a ratio exceeds ``SLOWDOWN`` times its reference, measured twice (a busy spell in the
middle of one measurement does not fail it). A step that got faster passes; if it got much
faster, lower the reference (the test prints the ratios it measured).
"""

from __future__ import annotations

import time

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import susie_bench  # noqa: F401  (registers the envs)

SLOWDOWN = 2.0
ROUNDS = 7
STEPS = 60  # env steps per round
# Per-step time of each case / the time of one reference workload (WORKLOAD_STEPS mj_step calls).
REFERENCE = {
    ("susie_bench/CalvinD-v0", 1.0): 0.19,  # before issue 33's work: 0.26
    ("susie_bench/CalvinD-v0", 0.5): 0.185,  # 0.25
    ("susie_bench/WidowXTabletopB-v0", 0.5): 0.98,  # 1.19
}
WORKLOAD_STEPS = 100

_WORKLOAD_XML = """
<mujoco>
  <option timestep="0.004"/>
  <worldbody>
    <geom type="plane" size="2 2 0.1"/>
    {boxes}
    <body pos="0 0 1.5">
      <joint type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
      <body pos="0.3 0 0">
        <joint type="hinge" axis="0 1 0" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
        <body pos="0.3 0 0">
          <joint type="hinge" axis="0 1 0" damping="0.1"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _workload():
    boxes = "\n".join(
        f'<body pos="{0.25 * (i % 3) - 0.25} {0.25 * (i // 3) - 0.25} {0.1 + 0.12 * i}" euler="0.3 {0.2 * i} 0.1">'
        f'<freejoint/><geom type="box" size="0.05 0.05 0.05"/></body>'
        for i in range(9)
    )
    model = mujoco.MjModel.from_xml_string(_WORKLOAD_XML.format(boxes=boxes))
    data = mujoco.MjData(model)
    start = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_step(model, data, nstep=150)  # let the boxes land: a workload with contacts
    mujoco.mj_getState(model, data, start, mujoco.mjtState.mjSTATE_INTEGRATION)

    def run() -> float:
        mujoco.mj_setState(model, data, start, mujoco.mjtState.mjSTATE_INTEGRATION)
        t = time.perf_counter()
        mujoco.mj_step(model, data, nstep=WORKLOAD_STEPS)
        return time.perf_counter() - t

    return run


def _actions(env: gym.Env, bound: float, n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    if low[6] == 0:  # WidowX: position and rotation steps within bound x half the action box
        a = rng.uniform(low * bound / 1.5, high * bound / 1.5, (n, 7))
        a[:, 6] = np.where(rng.uniform(size=n) < 0.8, high[6], low[6])
    else:
        a = rng.uniform(-bound, bound, (n, 7))
        a[:, 6] = np.where(rng.uniform(-1, 1, n) > 0, 1.0, -1.0)
    return a


def measure_ratio(env_id: str, bound: float) -> float:
    """Median over ROUNDS of (seconds per env step) / (seconds per reference workload),
    the two timed alternately."""
    env = gym.make(env_id, obs_mode="state", max_episode_steps=None)
    workload = _workload()
    actions = _actions(env, bound, STEPS)
    env.reset(seed=0)
    for a in actions[:5]:  # warm-up
        env.step(a)
    workload()
    ratios = []
    for _ in range(ROUNDS):
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        step = (time.perf_counter() - t) / STEPS
        ratios.append(step / min(workload(), workload()))
    env.close()
    return float(np.median(ratios))


@pytest.mark.parametrize("env_id, bound", list(REFERENCE))
def test_state_step_is_not_much_slower(env_id, bound):
    reference = REFERENCE[(env_id, bound)]
    measured = [measure_ratio(env_id, bound)]
    if measured[0] > SLOWDOWN * reference:
        measured.append(measure_ratio(env_id, bound))  # once more: a busy spell is not a regression
    print(f"{env_id} actions in +-{bound}: step / workload = {', '.join(f'{m:.3f}' for m in measured)} "
          f"(reference {reference:.3f}, limit {SLOWDOWN * reference:.3f})")
    assert min(measured) <= SLOWDOWN * reference, (
        f"a state-only step of {env_id} (random actions in +-{bound}) takes {min(measured):.3f} reference "
        f"workloads, more than {SLOWDOWN:g} x the {reference:.3f} recorded: something made it slower"
    )
