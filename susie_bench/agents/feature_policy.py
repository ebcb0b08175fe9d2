"""Agents that act with a policy head on a frozen state encoder's features
(:class:`~susie_bench.models.feature_policy.FeatureActor`): ``feature-lcbc``,
``feature-oracle-gcbc`` and ``feature-susie`` (SuSIE's subgoal model driving a goal-conditioned
feature policy).

They are the diffusion-policy agents with the network swapped: each subclasses its
counterpart (:class:`~susie_bench.agents.lcbc.LCBCAgent`,
:class:`~susie_bench.agents.oracle_gcbc.OracleGCBCAgent`, :class:`~susie_bench.agents.susie.SusieAgent`)
and :class:`FeaturePolicyAgent`, so the instruction handling (embeddings, oracle goals,
subgoals), the per-chain slots, the fixed-row batching and SuSIE's temporal ensembling are the
same code (:class:`~susie_bench.agents.policy_agent.DiffusionPolicyAgent`). Every step the
encoder turns the current static and gripper frames (and the goal image) into features and the
head predicts a chunk of actions, from the features and the robot's proprioception
(``robot_obs``).

Options (``--agent-kwarg``): ``policy`` (the head's model directory; required: none ships
yet), ``encoder`` (the state encoder's model directory; default the one the head's meta.json
names, and either way it must be the encoder the head learned from), ``deterministic``
(default: a regression head is deterministic anyway, a GMM head samples: false),
``temperature`` (a GMM head's sampling: its deviations times this, default 1; 0 samples only
the component), ``threads``, ``device``.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.lcbc import LCBCAgent
from susie_bench.agents.oracle_gcbc import OracleGCBCAgent
from susie_bench.agents.policy_agent import DiffusionPolicyAgent, env_actions, resolve_checkpoints
from susie_bench.agents.susie import SusieAgent
from susie_bench.models.checkpoint import CheckpointError, read_meta
from susie_bench.models.feature_policy import FeatureActor
from susie_bench.models.preprocess import frames_to_batch

__all__ = ["FeatureLCBCAgent", "FeatureOracleGCBCAgent", "FeaturePolicyAgent", "FeatureSusieAgent",
           "feature_model_dirs"]


def _truthy(value: Any) -> bool:
    if isinstance(value, str):
        if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError(f"expected true or false, got {value!r}")
        return value.lower() in ("true", "1", "yes")
    return bool(value)


def feature_model_dirs(policy: str | os.PathLike | None, encoder: str | os.PathLike | None,
                       needs: str = "this agent") -> dict[str, Path]:
    """The head's and the encoder's model directories: ``policy`` must be given; ``encoder``
    defaults to the one the head's meta.json records (its training run's)."""
    if policy is None:
        raise CheckpointError(f"{needs} needs policy=DIR, a feature policy's model directory (`susie-bench train "
                              "feature-policy ...` writes one; none ships with susie_bench yet)")
    policy = Path(policy)
    if not policy.is_dir():
        raise CheckpointError(f"{policy}: no such model directory")
    if encoder is None:
        recorded = read_meta(policy).get("encoder", {}).get("path")
        if recorded is None:
            raise CheckpointError(f"{policy}: its meta.json names no state encoder; pass encoder=DIR")
        if not Path(recorded).is_dir():
            raise CheckpointError(f"{policy}: the state encoder it was trained with, {recorded}, is missing; pass "
                                  "encoder=DIR (a copy of it, e.g. its fp16 export)")
        encoder = recorded
    return {"policy": policy, "encoder": Path(encoder)}


class FeaturePolicyAgent(DiffusionPolicyAgent):
    """Base of the feature-policy agents: loads the encoder and head, and builds each step's
    batch from the static and gripper frames and ``robot_obs`` beside the subclass's
    condition (:meth:`_condition`)."""

    default_checkpoint = ""

    def __init__(self, policy: str | os.PathLike | None = None, encoder: str | os.PathLike | None = None,
                 device: str = "cpu", deterministic: bool | str | None = None, threads: int | None = None,
                 temperature: float = 1.0, checkpoint: str | os.PathLike | None = None, ensemble: bool = True):
        if threads is not None:
            torch.set_num_threads(int(threads))
        encoder = encoder if encoder is not None else getattr(self, "_encoder_option", None)
        paths = feature_model_dirs(policy if policy is not None else checkpoint, encoder, type(self).__name__)
        self.checkpoints = {option: str(path) for option, path in paths.items()}
        self.device = torch.device(device)
        self.policy = FeatureActor.from_pretrained(paths["encoder"], paths["policy"], self.device)
        if self.policy.config.conditioning != self.conditioning:
            raise CheckpointError(f"{paths['policy']}/config.json: a {self.policy.config.conditioning!r}-conditioned "
                                  f"feature policy, but {type(self).__name__} needs {self.conditioning!r}")
        self.deterministic = (not self.policy.config.stochastic) if deterministic is None else _truthy(deterministic)
        if float(temperature) < 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        self.policy.temperature = float(temperature)
        self.ensemble, self.action_convention = ensemble, "calvin"
        self._slots: dict[int, dict[str, Any]] = {}

    @classmethod
    def describe(cls, **kwargs: Any) -> dict[str, Any]:
        return {"action_convention": "calvin"}  # the feature policies learn from CALVIN's state and actions

    @classmethod
    def model_dirs(cls, policy: str | os.PathLike | None = None, encoder: str | os.PathLike | None = None,
                   checkpoint: str | os.PathLike | None = None, **_other: Any) -> dict[str, Path]:
        return feature_model_dirs(policy if policy is not None else checkpoint, encoder, cls.__name__)

    def act_batch(self, observations: Sequence[Observation], slots: Sequence[int]) -> np.ndarray:
        config = self.policy.config
        batch = {"rgb_static": frames_to_batch([o["rgb_static"] for o in observations], config.image_size),
                 "rgb_gripper": frames_to_batch([o["rgb_gripper"] for o in observations], config.gripper_size),
                 "robot_obs": torch.from_numpy(np.stack([o["robot_obs"] for o in observations]).astype(np.float32))}
        batch.update(self._condition(observations, slots))
        batch = {k: v.to(self.device) for k, v in batch.items()}
        generators = None if self.deterministic else [self._slot(s)["generator"] for s in slots]
        chunks = self._sample(batch, generators).cpu().numpy()  # a fixed row count (DiffusionPolicyAgent)
        actions = np.stack([self._slot(s)["ensemble"].add(chunk) for s, chunk in zip(slots, chunks)])
        return env_actions(actions, self.action_convention)


class FeatureLCBCAgent(LCBCAgent, FeaturePolicyAgent):
    """``--agent feature-lcbc``: frames + proprioception + the instruction's embedding."""

    conditioning = "language"
    default_checkpoint = ""


class FeatureOracleGCBCAgent(OracleGCBCAgent, FeaturePolicyAgent):
    """``--agent feature-oracle-gcbc``: the goal-conditioned feature policy (``gcbc`` or
    ``oracle-gcbc`` head) given the oracle's goal image, as ``oracle-gcbc`` is."""

    conditioning = "goal"
    default_checkpoint = ""


class FeatureSusieAgent(SusieAgent, FeaturePolicyAgent):
    """``--agent feature-susie``: SuSIE with a goal-conditioned feature policy (a ``gcbc``
    head) as its low level. Options: ``subgoal`` and the subgoal sampling options as
    ``susie``'s, ``policy`` and ``encoder`` as the other feature agents'."""

    conditioning = "goal"
    default_checkpoint = ""

    @classmethod
    def model_dirs(cls, subgoal: str | os.PathLike | None = None, policy: str | os.PathLike | None = None,
                   encoder: str | os.PathLike | None = None, **_other: Any) -> dict[str, Path]:
        dirs = feature_model_dirs(policy, encoder, "feature-susie")
        return resolve_checkpoints("feature-susie needs a subgoal model.", subgoal=(subgoal, cls.default_subgoal)) | dirs

    def __init__(self, subgoal: str | os.PathLike | None = None, policy: str | os.PathLike | None = None,
                 encoder: str | os.PathLike | None = None, deterministic: bool | str | None = None,
                 temperature: float = 1.0, **kwargs: Any):
        # SusieAgent's __init__ resolves its model directories with self.model_dirs(subgoal=,
        # policy=) and hands the policy on to FeaturePolicyAgent's: both also get the encoder.
        self._encoder_option = encoder
        self.model_dirs = functools.partial(type(self).model_dirs, encoder=encoder)
        try:
            super().__init__(subgoal=subgoal, policy=policy, deterministic=deterministic, **kwargs)
        finally:
            del self.model_dirs
        if float(temperature) < 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        self.policy.temperature = float(temperature)
