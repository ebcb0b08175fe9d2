"""How a language-conditioned agent turns an instruction into its model's condition.

* ``"raw"`` (the paper's; every agent's default): the instruction as it is.
* ``"nearest-task"``: the task whose training sentences' mean embedding is nearest the
  instruction's (cosine, in the sentence encoder's space), then that task's training sentence
  nearest the instruction. A phrasing never seen in training is mapped onto the ones the model
  learned, as far as the encoder places it near them (``benchmarks/instruction_embeddings.py``
  measures how far that is for CALVIN's held-out phrasings). It needs a model that records its
  training sentences per task in ``meta.json`` (``"instructions"``, as this version's trainers
  write them) and a task set that names what to do, CALVIN's 34 tasks: a bridge-like
  collection's windows are labelled by family only ("put_in"), whose sentences name other
  objects, so it is refused there.

LCBC conditions on the chosen sentence's embedding, SuSIE's subgoal model on its text.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from susie_bench.models.checkpoint import CheckpointError
from susie_bench.text_encoder import embed

GROUNDINGS = ("raw", "nearest-task")
BRIDGE_FAMILIES = ("put_on", "put_in", "move")  # a bridge-like collection's window labels


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a @ b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b) + 1e-12)


class InstructionGrounding:
    """The sentence (:meth:`sentence`) or its 384-d embedding (:meth:`embedding`) a model is
    conditioned on for an instruction, in ``mode`` (:data:`GROUNDINGS`), from the model's
    ``meta`` (its meta.json; ``where`` names it in errors)."""

    def __init__(self, mode: str, meta: Mapping[str, Any], where: str):
        if mode not in GROUNDINGS:
            raise ValueError(f"grounding must be one of {GROUNDINGS}, got {mode!r}")
        self.mode = mode
        if mode == "raw":
            return
        trained = meta.get("instructions")
        if not trained:
            raise CheckpointError(f"{where}/meta.json: no training sentences ('instructions'); "
                                  "grounding='nearest-task' needs a model that records them (trained at this "
                                  "version or later)")
        if set(trained) <= set(BRIDGE_FAMILIES):
            raise ValueError(f"{where}: trained on windows labelled by task family ({sorted(trained)}), whose "
                             "sentences name other objects; grounding='nearest-task' needs a fixed task set "
                             "(CALVIN's)")
        self._tasks = [(list(sentences), np.asarray(embed(list(sentences)), dtype=np.float64))
                       for _, sentences in sorted(trained.items())]

    def _nearest(self, instruction: str) -> tuple[str, np.ndarray]:
        query = np.asarray(embed([instruction])[0], dtype=np.float64)
        centroid_scores = [float(_cosine(vectors.mean(0), query)) for _, vectors in self._tasks]
        sentences, vectors = self._tasks[int(np.argmax(centroid_scores))]
        k = int(np.argmax(_cosine(vectors, query)))
        return sentences[k], vectors[k]

    def sentence(self, instruction: str) -> str:
        return instruction if self.mode == "raw" else self._nearest(instruction)[0]

    def embedding(self, instruction: str) -> np.ndarray:
        if self.mode == "raw":
            return np.asarray(embed([instruction])[0], dtype=np.float32)
        return self._nearest(instruction)[1].astype(np.float32)
