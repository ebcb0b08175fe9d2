"""What susie_bench's robot envs share besides their models: rendering through a lazily made
offscreen renderer, the action check, the physics blow-up check and the image-size option.

A subclass sets ``model``, ``data``, ``obs_mode``, ``render_mode`` and ``_views`` (the
:class:`~susie_bench.envs.rendering.MultiCameraRenderer` views, ``"render"`` among them when
``render_mode`` is set) in its ``__init__``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from susie_bench.envs.physics import PhysicsError, instability_stats
from susie_bench.envs.rendering import MultiCameraRenderer


class MujocoRobotEnv(gym.Env):
    _renderer: MultiCameraRenderer | None = None  # made on first use, see _render
    _bad_physics_count = 0  # MuJoCo's instability warnings seen so far
    _draw_last_group: int | None = None  # a geom group the renderer draws after the others

    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() called without render_mode; create the env with render_mode="rgb_array"')
            return None
        return self._render(("render",))["render"][0]

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _render(self, views):
        # The GL context is made on first use, not in __init__: gymnasium's AsyncVectorEnv
        # builds a throwaway env in the parent before forking its workers, and a GL context
        # alive across fork() deadlocks Mesa in the children.
        if self._renderer is None:
            self._renderer = MultiCameraRenderer(self.model, self._views, depth=self.obs_mode == "rgbd",
                                                 draw_last_group=self._draw_last_group)
        return self._renderer.render(self.data, views)

    @staticmethod
    def _check_action(action) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"action contains NaN or inf: {action}")
        return action

    def _check_physics(self) -> None:
        # A rising count of MuJoCo's instability warnings is the blow-up signal (MuJoCo resets
        # the data and carries on otherwise; see susie_bench.envs.physics).
        watch = self.__dict__.get("_instability")
        if watch is None or watch[0] is not self.data:
            watch = self._instability = (self.data, instability_stats(self.data))
        bad = sum(stat.number for stat in watch[1])
        if bad > self._bad_physics_count:
            self._bad_physics_count = bad
            raise PhysicsError(
                f"simulation became unstable at t={self.data.time:.3f}s (MuJoCo found non-finite "
                "or exploding positions, velocities or accelerations); reset the env"
            )


def image_size_hw(size: int | tuple[int, int]) -> tuple[int, int]:
    """An image-size option (an int, or (height, width)) as (height, width)."""
    hw = (size, size) if isinstance(size, int) else tuple(size)
    if len(hw) != 2 or not all(isinstance(v, int) and v > 0 for v in hw):
        raise ValueError(f"image size must be a positive int or (height, width), got {size!r}")
    return hw
