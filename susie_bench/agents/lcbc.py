"""LCBC: the diffusion policy conditioned on the instruction's sentence embedding (FiLM)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.policy_agent import DiffusionPolicyAgent
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.text_encoder import embed


GROUNDINGS = ("raw", "nearest-task")


class LCBCAgent(DiffusionPolicyAgent):
    """``--agent lcbc``: image + instruction. Options: ``checkpoint`` (a model directory;
    default the shipped ``lcbc-cpu``), ``device``, ``deterministic`` (default true, as in
    SuSIE's CALVIN evaluation; a regression head has only this), ``threads``, ``ensemble``
    (temporal ensembling of the chunks, default true; false: each step's newest chunk's first
    action), ``grounding``: how the instruction becomes the policy's condition, ``"raw"`` (its
    own sentence embedding, the paper's; default) or ``"nearest-task"`` (the task whose
    training sentences' mean embedding is nearest in cosine, then that task's training sentence
    nearest to the instruction: a phrasing never seen in training is mapped onto the ones the
    policy learned, as far as the sentence encoder places it near them; needs a checkpoint that
    records its training sentences, as the trainer's do)."""

    conditioning = "language"
    default_checkpoint = "lcbc-cpu"

    def __init__(self, *args: Any, grounding: str = "raw", **kwargs: Any):
        super().__init__(*args, **kwargs)
        if grounding not in GROUNDINGS:
            raise ValueError(f"grounding must be one of {GROUNDINGS}, got {grounding!r}")
        self.grounding = grounding
        if grounding == "nearest-task":
            trained = getattr(self.policy, "meta", {}).get("instructions")
            if not trained:
                where = self.checkpoints.get("checkpoint") or self.checkpoints.get("policy")
                raise CheckpointError(f"{where}/meta.json: no training sentences "
                                      "('instructions'); grounding='nearest-task' needs a checkpoint that records "
                                      "them (trained at this version or later)")
            self._sentences = {task: np.asarray(embed(list(sentences)), dtype=np.float64)
                               for task, sentences in trained.items()}

    def condition_embedding(self, instruction: str) -> np.ndarray:
        """The 384-d vector the policy is conditioned on for ``instruction`` (see ``grounding``)."""
        query = np.asarray(embed([instruction])[0], dtype=np.float64)
        if self.grounding == "raw":
            return query.astype(np.float32)

        def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return (a @ b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b) + 1e-12)

        tasks = list(self._sentences)
        centroid_scores = [float(cosine(self._sentences[t].mean(0), query)) for t in tasks]
        sentences = self._sentences[tasks[int(np.argmax(centroid_scores))]]
        return sentences[int(np.argmax(cosine(sentences, query)))].astype(np.float32)

    def reset(self, instruction: str, slot: int = 0) -> None:
        super().reset(instruction, slot)
        self._slot(slot)["lang_emb"] = torch.from_numpy(self.condition_embedding(instruction))

    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        return {"lang_emb": torch.stack([self._slot(s)["lang_emb"] for s in slots])}
