"""Shared fixtures and a tiny Cartesian driver for moving the robot in tests."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable

import numpy as np
import pytest

from susie_bench.envs.calvin import geometry as L


def kill_when(process: subprocess.Popen, ready: Callable[[], bool], what: str, timeout: float = 60) -> None:
    """SIGKILL ``process`` as soon as ``ready()`` holds; fail if it finished before that."""
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and process.poll() is None:
            if ready():
                break
            time.sleep(0.01)
        assert process.poll() is None, f"the {what} ended before it could be killed: {process.stderr.read()}"
    finally:
        process.kill()
        process.wait()


@pytest.fixture
def train_killed_after_checkpoint(monkeypatch):
    """``run(trainer, args, step)``: ``trainer.main(args)`` dies (KeyboardInterrupt) right after
    writing the checkpoint of ``step``, as a run killed between two checkpoints would."""

    def run(trainer, args, step: int) -> None:
        save = trainer.save_checkpoint

        def save_then_die(checkpoints, at, *rest, **kwargs):
            save(checkpoints, at, *rest, **kwargs)
            if at == step:
                raise KeyboardInterrupt

        with monkeypatch.context() as patch, pytest.raises(KeyboardInterrupt):
            patch.setattr(trainer, "save_checkpoint", save_then_die)
            trainer.main(args)

    return run


def drive_to(env, obs, target, gripper: float, max_steps: int = 90, tol: float = 0.004, gain: float = 0.4):
    """Move the TCP toward ``target`` with relative actions (a proportional controller on the
    measured TCP). Returns the last (obs, info)."""
    info = None
    for _ in range(max_steps):
        err = np.asarray(target) - obs["robot_obs"][:3]
        action = np.zeros(7)
        action[:3] = np.clip(gain * err / 0.02, -1, 1)
        action[6] = gripper
        obs, _, _, _, info = env.step(action)
        if np.abs(err).max() < tol:
            break
    return obs, info


def hold(env, gripper: float, steps: int):
    obs = info = None
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, gripper], dtype=float))
    return obs, info


def scene_obs(red=(0.10, -0.10), blue=(0.25, -0.05), pink=(-0.25, 0.09), pink_on_slider=True,
              slider=0.0, drawer=0.0, button=0.0, switch=0.0, led=0) -> np.ndarray:
    """A scene_obs vector with blocks at the given (x, y), resting, yaw 0."""
    obs = np.zeros(24)
    obs[:6] = [slider, drawer, button, switch, float(switch > 0.044), led]
    for i, xy in enumerate((red, blue, pink)):
        z = L.BLOCK_REST_Z + (0.001 if (i == 2 and pink_on_slider) else 0.0)
        obs[6 + 6 * i: 9 + 6 * i] = [*xy, z]
    return obs


@pytest.fixture
def state_env():
    import gymnasium as gym

    import susie_bench  # noqa: F401

    env = gym.make("susie_bench/CalvinD-v0", obs_mode="state").unwrapped
    yield env
    env.close()
