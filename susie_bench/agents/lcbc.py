"""LCBC: the diffusion policy conditioned on the instruction's sentence embedding (FiLM)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.policy_agent import DiffusionPolicyAgent
from susie_bench.text_encoder import embed


class LCBCAgent(DiffusionPolicyAgent):
    """``--agent lcbc``: image + instruction. Options: ``checkpoint`` (a model directory;
    default the shipped ``lcbc-cpu``), ``device``, ``deterministic`` (default true, as in
    SuSIE's CALVIN evaluation; a regression head has only this), ``threads``, ``ensemble``
    (temporal ensembling of the chunks, default true; false: each step's newest chunk's first
    action)."""

    conditioning = "language"
    default_checkpoint = "lcbc-cpu"

    def reset(self, instruction: str, slot: int = 0) -> None:
        super().reset(instruction, slot)
        self._slot(slot)["lang_emb"] = torch.from_numpy(np.asarray(embed([instruction])[0], dtype=np.float32))

    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        return {"lang_emb": torch.stack([self._slot(s)["lang_emb"] for s in slots])}
