"""LCBC: the diffusion policy conditioned on the instruction's sentence embedding (FiLM)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.grounding import InstructionGrounding
from susie_bench.agents.policy_agent import DiffusionPolicyAgent


class LCBCAgent(DiffusionPolicyAgent):
    """``--agent lcbc``: image + instruction. Options: ``checkpoint`` (a model directory;
    default the shipped ``lcbc-cpu``), ``device``, ``deterministic`` (default true, as in
    SuSIE's CALVIN evaluation; a regression head has only this), ``threads``, ``ensemble``
    (temporal ensembling of the chunks, default true; false: each step's newest chunk's first
    action), ``grounding``: how the instruction becomes the policy's condition, ``"raw"`` (its
    own sentence embedding, the paper's; default), ``"nearest-task"`` or ``"discriminant"`` (a
    training sentence's, of the task found by the centroid's cosine or by a linear discriminant,
    :mod:`susie_bench.agents.grounding`)."""

    conditioning = "language"
    default_checkpoint = "lcbc-cpu"

    def __init__(self, *args: Any, grounding: str = "raw", **kwargs: Any):
        super().__init__(*args, **kwargs)
        where = self.checkpoints.get("checkpoint") or self.checkpoints.get("policy")
        self.grounding = InstructionGrounding(grounding, getattr(self.policy, "meta", {}), str(where))

    def condition_embedding(self, instruction: str) -> np.ndarray:
        """The 384-d vector the policy is conditioned on for ``instruction`` (see ``grounding``)."""
        return self.grounding.embedding(instruction)

    def reset(self, instruction: str, slot: int = 0) -> None:
        super().reset(instruction, slot)
        self._slot(slot)["lang_emb"] = torch.from_numpy(self.condition_embedding(instruction))

    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        return {"lang_emb": torch.stack([self._slot(s)["lang_emb"] for s in slots])}
