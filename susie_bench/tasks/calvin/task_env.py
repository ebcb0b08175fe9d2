"""``CalvinTaskEnv``: one CALVIN task as a reinforcement-learning environment.

Registered as ``susie_bench/CalvinTask-v0`` (one id; the scene and the task are options)::

    env = gym.make("susie_bench/CalvinTask-v0", scene="D", task="open_drawer", obs_mode="state")

* **Start states.** Each ``reset`` draws one of CALVIN's 192 symbolic start states from which
  the task applies directly (:func:`~susie_bench.tasks.calvin.applicable`), turned into a
  physical state by :func:`~susie_bench.tasks.calvin.initial_obs` (robot at neutral, blocks
  at the scene's slots with random yaw). Tasks that need other tasks done first
  (``place_in_slider``, ``place_in_drawer``, ``stack_block``, ``unstack_block``,
  ``lift_*_block_drawer``) are not offered: :data:`TASK_ENV_TASKS` lists the 27 that are.
  ``reset(options={"start_state": {...}})`` picks the symbolic start;
  ``options={"robot_obs": ..., "scene_obs": ...}`` sets an exact physical start instead.
* **Reward.** Sparse: 1.0 on the step the task's success test first holds, judged against the
  ``info`` at ``reset`` as CALVIN's evaluation judges a subtask; ``terminated`` is True then.
  0.0 otherwise.
* **Truncation.** The registered id adds gymnasium's ``TimeLimit`` at
  :data:`TASK_MAX_EPISODE_STEPS` = 360 steps (CALVIN's budget per subtask); change it with
  ``gym.make(..., max_episode_steps=N)``. The class itself never truncates.
* **Info.** The plain env's ``info`` plus ``task``, ``instruction`` (CALVIN's evaluation
  phrasing), ``success`` (bool) and, with ``embed_instruction=True``,
  ``instruction_embedding`` (384-d float32 MiniLM vector). The embedding needs torch; it is
  imported only when that option is used.
* **Observations.** As the plain env's (``obs_mode`` "state", "rgb" or "rgbd"), with finite
  bounds (:func:`state_bounds`): ``robot_obs`` and ``scene_obs`` are clipped into a generous
  physical box (positions within a world box of the table, angles in [-pi, pi], joints within
  their travel), which only a block knocked far off the table ever reaches. Depth images are
  ``(H, W, 1)`` float32 metres in ``[0, far clip]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from susie_bench.envs.calvin import geometry as L, robot
from susie_bench.envs.calvin.env import CalvinEnv
from susie_bench.tasks.calvin.chains import initial_states
from susie_bench.tasks.calvin.start import initial_obs, scene_layout
from susie_bench.tasks.calvin.symbolic import check_state
from susie_bench.tasks.calvin.tasks import TASKS, applicable, get_task

TASK_MAX_EPISODE_STEPS = 360  # CALVIN's step budget for one subtask
# Positions (TCP, blocks) stay inside this world box: the robot base is at (-0.34, -0.46, 0.24)
# with ~0.86 m reach plus the hand, the table top at z ~0.46, the floor at z = 0.
WORLD_LOW = np.array([-2.0, -2.0, -0.5])
WORLD_HIGH = np.array([2.0, 2.0, 2.5])
_JOINT_SLACK = 0.01  # joints may overshoot their limits by a hair under contact
RESET_OPTIONS = frozenset({"start_state", "robot_obs", "scene_obs"})


def _starts(task_name: str) -> list[dict[str, Any]]:
    return [dict(s) for s in initial_states() if applicable(task_name, s)]


TASK_ENV_TASKS: tuple[str, ...] = tuple(task.name for task in TASKS if _starts(task.name))


def state_bounds(scene: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{"robot_obs": (low, high), "scene_obs": (low, high)}``: the task env's finite bounds."""
    layout = scene_layout(scene)
    pi3 = np.full(3, np.pi)
    robot_low = np.concatenate([WORLD_LOW, -pi3, [0.0], robot.JOINT_LOWER - _JOINT_SLACK, [-1.0]])
    robot_high = np.concatenate([WORLD_HIGH, pi3, [2 * robot.FINGER_TRAVEL + _JOINT_SLACK],
                                 robot.JOINT_UPPER + _JOINT_SLACK, [1.0]])
    travel = np.array([layout.slider_travel, L.DRAWER_TRAVEL, L.BUTTON_TRAVEL, L.SWITCH_TRAVEL])
    block_low, block_high = np.concatenate([WORLD_LOW, -pi3]), np.concatenate([WORLD_HIGH, pi3])
    scene_low = np.concatenate([-np.full(4, _JOINT_SLACK), [0.0, 0.0], *[block_low] * 3])
    scene_high = np.concatenate([travel + _JOINT_SLACK, [1.0, 1.0], *[block_high] * 3])
    return {"robot_obs": (robot_low, robot_high), "scene_obs": (scene_low, scene_high)}


class CalvinTaskEnv(gym.Env):
    """One CALVIN task in one scene, with sparse success reward (see the module docstring)."""

    metadata = CalvinEnv.metadata

    def __init__(
        self,
        task: str = "open_drawer",
        scene: str = "D",
        obs_mode: str = "state",
        embed_instruction: bool = False,
        **env_kwargs: Any,
    ):
        self.task = get_task(task)
        if self.task.name not in TASK_ENV_TASKS:
            raise ValueError(
                f"{task!r} applies to none of CALVIN's start states (it needs other tasks done "
                f"first); task envs exist for {list(TASK_ENV_TASKS)}"
            )
        self.calvin = CalvinEnv(scene=scene, obs_mode=obs_mode, **env_kwargs)
        self.obs_mode = obs_mode
        self.render_mode = self.calvin.render_mode
        self.action_space = self.calvin.action_space
        self._starts = _starts(self.task.name)
        self._layout = scene_layout(scene)
        self._bounds = state_bounds(scene)
        obs_spaces: dict[str, spaces.Space] = {
            key: spaces.Box(low, high, dtype=np.float64) for key, (low, high) in self._bounds.items()
        }
        far = float(self.calvin.model.vis.map.zfar * self.calvin.model.stat.extent)
        self._depth_far = far
        for key, space in self.calvin.observation_space.spaces.items():
            if key.startswith("depth_"):
                obs_spaces[key] = spaces.Box(0.0, far, (*space.shape[:2], 1), np.float32)
            elif key not in obs_spaces:
                obs_spaces[key] = space
        self.observation_space = spaces.Dict(obs_spaces)
        self.instruction = self.task.instruction_eval
        self.instruction_embedding: np.ndarray | None = None
        if embed_instruction:
            from susie_bench.text_encoder import embed  # imports torch on first use

            self.instruction_embedding = embed([self.instruction])[0]
        self._start_info: dict[str, Any] | None = None
        self._succeeded = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - RESET_OPTIONS
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected {sorted(RESET_OPTIONS)}")
        physical = {k: options[k] for k in ("robot_obs", "scene_obs") if k in options}
        if physical and "start_state" in options:
            raise ValueError("give either start_state or robot_obs/scene_obs, not both")
        if not physical:
            if "start_state" in options:
                state = dict(options["start_state"])
                check_state(state)
                if not applicable(self.task.name, state):
                    raise ValueError(f"{self.task.name} does not apply to start_state {state}")
            else:
                state = self._starts[int(self.np_random.integers(len(self._starts)))]
            physical = initial_obs(state, self._layout, self.np_random)
        # The inner env's own sampler is never used (a full physical state is always given),
        # so its seed only needs to be set once for reproducibility of anything it draws.
        obs, info = self.calvin.reset(seed=seed, options=physical)
        self._start_info = info
        self._succeeded = False
        return self._observation(obs), self._task_info(info, False)

    def step(self, action):
        if self._start_info is None:
            raise RuntimeError("call reset() before step()")
        obs, _, _, _, info = self.calvin.step(action)
        success = bool(self.task.success(self._start_info, info))
        reward = 1.0 if success and not self._succeeded else 0.0
        self._succeeded = self._succeeded or success
        return self._observation(obs), reward, success, False, self._task_info(info, success)

    def render(self):
        return self.calvin.render()

    def close(self):
        self.calvin.close()

    def current_info(self) -> dict[str, Any]:
        return self.calvin.current_info()

    def _observation(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for key, value in obs.items():
            if key in self._bounds:
                low, high = self._bounds[key]
                value = np.clip(value, low, high)
            elif key.startswith("depth_"):
                value = np.clip(value, 0.0, self._depth_far).astype(np.float32, copy=False)[..., None]
            out[key] = value
        return out

    def _task_info(self, info: dict[str, Any], success: bool) -> dict[str, Any]:
        info = dict(info, task=self.task.name, instruction=self.instruction, success=success)
        if self.instruction_embedding is not None:
            info["instruction_embedding"] = self.instruction_embedding.copy()
        return info
