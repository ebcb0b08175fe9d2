"""Agents for the serving tests, importable by a server started in a subprocess (``served_agents:...``)."""

from __future__ import annotations

import os

from susie_bench.experts.calvin import ScriptedAgent


class DyingScriptedAgent(ScriptedAgent):
    """The scripted expert, in a server process that dies (as a killed server would) at its
    N-th action, N from the environment variable ``DIE_AFTER_ACTS`` (unset: never). Not an
    argument: the served agent's arguments are part of a run's identity, which --resume checks."""

    acts = 0  # per process: every connection's agents count together

    def act(self, obs):
        DyingScriptedAgent.acts += 1
        limit = int(os.environ.get("DIE_AFTER_ACTS") or 0)
        if limit and DyingScriptedAgent.acts >= limit:
            os._exit(9)
        return super().act(obs)


class TinyLeRobotPolicy:
    """A policy with LeRobot's interface, as ACT has it: ``config.input_features``, ``reset()``,
    and ``select_action(batch)`` that computes a chunk of 4 actions from the image and state
    tensors and hands them out one call at a time. It records the batches it got."""

    CHUNK = 4

    def __init__(self) -> None:
        import torch

        class Feature:
            def __init__(self, shape):
                self.shape = shape

        self.config = type("Config", (), {"input_features": {
            "observation.images.static": Feature((3, 32, 32)), "observation.state": Feature((15,))}})()
        generator = torch.Generator().manual_seed(0)
        self.weights = torch.randn(3 * 32 * 32 + 15, self.CHUNK * 7, generator=generator) * 0.01
        self.batches: list[dict] = []
        self._queue: list = []

    def reset(self) -> None:
        self._queue = []

    def select_action(self, batch):
        import torch

        self.batches.append(batch)
        if not self._queue:
            x = torch.cat([batch["observation.images.static"].flatten(1), batch["observation.state"]], dim=1)
            self._queue = list(torch.tanh(x @ self.weights).reshape(1, self.CHUNK, 7).unbind(1))
        return self._queue.pop(0)
