"""``LeRobotPolicyAgent``: a policy with LeRobot's interface as a susie_bench agent.

LeRobot's policies (ACT, Diffusion Policy, pi0, SmolVLA, ...) have ``reset()`` and
``select_action(batch) -> (1, action_dim)`` tensor: one action per call, the chunk queued
inside. The batch is a dict of torch tensors named by the features of the LeRobotDataset the
policy was trained on. ``susie-bench export-data --format lerobot`` names ours so that a policy
trained on the export reads the env's observations as they are:

=================================== ================================================
LeRobot feature                      from
=================================== ================================================
``observation.images.static``        ``rgb_static``: float32 ``(1, 3, H, W)`` in [0, 1]
``observation.images.gripper``       ``rgb_gripper`` (CALVIN only)
``observation.state``                ``robot_obs``: float32 ``(1, D)``
``observation.environment_state``    ``scene_obs``
``task``                             the instruction, a list of one string
=================================== ================================================

A policy whose ``config.input_features`` names its inputs gets only those, images resized to
the shape it declares (area averaging, as the data collectors store smaller images).

lerobot cannot share this environment (its releases pin ``torch<2.11`` and ``diffusers<0.36``),
so the usual way is to serve the policy from lerobot's own virtual environment and evaluate it
here through ``--agent remote`` (see the docs page "Bring your own policy")::

    # in lerobot's venv: the env core and the server, no torch of ours
    pip install "/path/to/susie_bench[serve]"   # this checkout
    susie-bench serve --agent lerobot --agent-kwarg policy=my_policies:load_act \\
        --agent-kwarg path=outputs/train/act/checkpoints/last/pretrained_model --port 8000
"""

from __future__ import annotations

from typing import Any

import numpy as np

from susie_bench.agents.base import Observation
from susie_bench.agents.registry import load_object
from susie_bench.data.images import resize_rgb

# our observation key -> the LeRobot feature it becomes (the names export-data writes)
FEATURES = {
    "rgb_static": "observation.images.static",
    "rgb_gripper": "observation.images.gripper",
    "robot_obs": "observation.state",
    "scene_obs": "observation.environment_state",
}


class LeRobotPolicyAgent:
    """``policy``: ``"module:attribute"``, a class with ``from_pretrained(path)`` (LeRobot's
    policy classes) or a function ``f(path)`` / ``f()`` that returns an object with ``reset()``
    and ``select_action(batch)``. ``device``: where the batch goes (``"cpu"``, ``"cuda"``).

    ``seed`` seeds torch's global generator at each chain start, which is the one LeRobot's
    sampling policies draw from: runs repeat exactly when one process serves one chain at a time;
    a deterministic policy (ACT) repeats exactly in any case.
    """

    obs_mode = "rgb"

    def __init__(self, policy: str, path: str | None = None, device: str = "cpu") -> None:
        import torch  # lerobot's own, when served from its venv

        self._torch = torch
        factory = load_object(policy)
        if path is not None:
            loader = getattr(factory, "from_pretrained", factory)
            self.policy = loader(path)
        else:
            self.policy = factory()
        for method in ("reset", "select_action"):
            if not callable(getattr(self.policy, method, None)):
                raise TypeError(f"policy={policy!r} gave a {type(self.policy).__name__}, which has no {method}() "
                                "(LeRobot's policy interface: reset() and select_action(batch))")
        self.device = device
        if hasattr(self.policy, "to"):
            self.policy.to(device)
        if hasattr(self.policy, "eval"):
            self.policy.eval()
        config = getattr(self.policy, "config", None)
        self.input_features: dict[str, Any] | None = getattr(config, "input_features", None)
        self._instruction = ""

    def seed(self, seed: int) -> None:
        self._torch.manual_seed(seed)

    def reset(self, instruction: str) -> None:
        self._instruction = instruction
        self.policy.reset()

    def batch(self, obs: Observation) -> dict[str, Any]:
        """The ``select_action`` input for one observation."""
        torch, batch = self._torch, {"task": [self._instruction]}
        for key, feature in FEATURES.items():
            if key not in obs or (self.input_features is not None and feature not in self.input_features):
                continue
            value = np.asarray(obs[key])
            if key.startswith("rgb_"):
                wanted = self._declared_shape(feature)
                if wanted is not None and wanted[-1] != value.shape[1]:
                    value = resize_rgb(value, wanted[-1])
                tensor = torch.from_numpy(np.ascontiguousarray(value.transpose(2, 0, 1))).float().div_(255)
            else:
                tensor = torch.from_numpy(value.astype(np.float32))
            batch[feature] = tensor.unsqueeze(0).to(self.device)
        return batch

    def _declared_shape(self, feature: str) -> tuple[int, ...] | None:
        if self.input_features is None:
            return None
        declared = self.input_features[feature]
        shape = getattr(declared, "shape", None) or (declared.get("shape") if isinstance(declared, dict) else None)
        return tuple(shape) if shape else None

    def act(self, obs: Observation) -> np.ndarray:
        with self._torch.inference_mode():
            action = self.policy.select_action(self.batch(obs))
        return np.asarray(action.detach().cpu().numpy() if hasattr(action, "detach") else action).reshape(-1)
