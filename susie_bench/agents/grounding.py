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
* ``"discriminant"``: as ``"nearest-task"``, but the task is the one a linear discriminant
  fitted on those training sentences assigns the instruction to (Fisher's LDA: the tasks' mean
  embeddings and their pooled within-task covariance, shrunk halfway to a multiple of the
  identity, equal priors). The centroid's cosine weighs every direction of the encoder's space
  alike, so sentences that differ in one word (a colour, left or right) sit closer than two
  phrasings of one task; the discriminant weighs the directions along which the training
  sentences of different tasks differ. ``benchmarks/instruction_embeddings.py`` measures both:
  on CALVIN's sentences, each training phrasing left out in turn is put in its task 79% of the
  time by the discriminant and 51% by the centroid, and CALVIN's held-out phrasings 85% by
  either.

LCBC conditions on the chosen sentence's embedding, SuSIE's subgoal model on its text.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from susie_bench.models.checkpoint import CheckpointError
from susie_bench.text_encoder import embed

GROUNDINGS = ("raw", "nearest-task", "discriminant")
DISCRIMINANT_SHRINKAGE = 0.5  # how far the covariance is shrunk (benchmarks/instruction_embeddings.py)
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
                                  f"grounding={mode!r} needs a model that records them (trained at this "
                                  "version or later)")
        if set(trained) <= set(BRIDGE_FAMILIES):
            raise ValueError(f"{where}: trained on windows labelled by task family ({sorted(trained)}), whose "
                             f"sentences name other objects; grounding={mode!r} needs a fixed task set "
                             "(CALVIN's)")
        self._tasks = [(list(sentences), np.asarray(embed(list(sentences)), dtype=np.float64))
                       for _, sentences in sorted(trained.items())]
        if mode == "discriminant":
            self._discriminant = TaskDiscriminant([vectors for _, vectors in self._tasks])

    def _nearest(self, instruction: str) -> tuple[str, np.ndarray]:
        query = np.asarray(embed([instruction])[0], dtype=np.float64)
        if self.mode == "discriminant":
            task = self._discriminant.predict(query)
        else:
            task = int(np.argmax([float(_cosine(vectors.mean(0), query)) for _, vectors in self._tasks]))
        sentences, vectors = self._tasks[task]
        k = int(np.argmax(_cosine(vectors, query)))
        return sentences[k], vectors[k]

    def sentence(self, instruction: str) -> str:
        return instruction if self.mode == "raw" else self._nearest(instruction)[0]

    def embedding(self, instruction: str) -> np.ndarray:
        if self.mode == "raw":
            return np.asarray(embed([instruction])[0], dtype=np.float32)
        return self._nearest(instruction)[1].astype(np.float32)


class TaskDiscriminant:
    """Fisher's linear discriminant over sentence embeddings: ``predict`` gives the index of the
    task (one array of its sentences' embeddings each, in ``tasks``) a new embedding belongs to.
    Embeddings are scaled to unit length, as the cosine does. The pooled within-task covariance
    is shrunk toward ``trace / d`` times the identity by ``shrinkage``; with one sentence per task
    (no within-task spread) that leaves the identity: the nearest task mean."""

    def __init__(self, tasks: list[np.ndarray], shrinkage: float = DISCRIMINANT_SHRINKAGE):
        vectors = [_unit(np.asarray(v, dtype=np.float64)) for v in tasks]
        means = np.stack([v.mean(0) for v in vectors])
        spread = np.concatenate([v - m for v, m in zip(vectors, means)])
        dim = means.shape[1]
        covariance = spread.T @ spread / len(spread)
        scale = float(np.trace(covariance)) / dim or 1.0
        shrunk = (1 - shrinkage) * covariance + shrinkage * scale * np.eye(dim)
        self._weights = np.linalg.solve(shrunk, means.T).T  # one row per task: precision @ mean
        self._bias = -0.5 * np.einsum("kd,kd->k", self._weights, means)

    def predict(self, embedding: np.ndarray) -> int:
        return int(np.argmax(self._weights @ _unit(np.asarray(embedding, dtype=np.float64)) + self._bias))


def _unit(x: np.ndarray) -> np.ndarray:
    return x / (np.linalg.norm(x, axis=-1, keepdims=True) + 1e-12)
