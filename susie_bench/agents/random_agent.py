"""The random agent: uniform actions in [-1, 1]^7, a floor for every table and a smoke test."""

from __future__ import annotations

import numpy as np

from susie_bench.agents.base import Observation


class RandomAgent:
    """Ignores instruction and observation; draws each action uniformly from the action box.

    Needs no images, so the harness makes its env with ``obs_mode="state"``.
    """

    obs_mode = "state"

    def __init__(self, seed: int | None = None, action_dim: int = 7) -> None:
        self.action_dim = action_dim
        self._rng = np.random.default_rng(seed)

    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, instruction: str) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, size=self.action_dim).astype(np.float32)
