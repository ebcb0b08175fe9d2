"""How the agents find an instruction's task (susie_bench.agents.grounding), on CALVIN's own
phrasings and the bundled sentence encoder."""

from __future__ import annotations

import numpy as np
import pytest

from susie_bench.agents.grounding import InstructionGrounding, TaskDiscriminant
from susie_bench.tasks.calvin.tasks import TASKS
from susie_bench.tasks.instructions import instruction_sets
from susie_bench.text_encoder import embed

BLOCK_PUSHES = [f"push_{colour}_block_{side}" for colour in ("red", "blue", "pink") for side in ("left", "right")]


def unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_the_discriminant_tells_apart_sentences_that_differ_in_one_word_where_the_centroid_does_not():
    # Each training phrasing of the six block pushes left out in turn and found among the rest:
    # they differ from each other in a colour or a direction only.
    train = instruction_sets(TASKS, "train")
    sentences = [(k, s) for k, task in enumerate(BLOCK_PUSHES) for s in train[task]]
    labels = np.array([k for k, _ in sentences])
    vectors = unit(np.asarray(embed([s for _, s in sentences]), dtype=np.float64))
    found = {"discriminant": 0, "centroid": 0}
    for i in range(len(sentences)):
        keep = np.arange(len(sentences)) != i
        tasks = [vectors[keep & (labels == k)] for k in range(len(BLOCK_PUSHES))]
        found["discriminant"] += TaskDiscriminant(tasks).predict(vectors[i]) == labels[i]
        centroids = unit(np.stack([t.mean(0) for t in tasks]))
        found["centroid"] += int((centroids @ vectors[i]).argmax()) == labels[i]
    assert found["discriminant"] >= 0.9 * len(sentences) and found["centroid"] < 0.5 * len(sentences), found


def test_with_one_sentence_per_task_the_discriminant_is_the_nearest_mean():
    tasks = [np.eye(4)[[0]], np.eye(4)[[1]], np.eye(4)[[2]]]
    discriminant = TaskDiscriminant(tasks)
    assert [discriminant.predict(v) for v in (np.array([0.9, 0.3, 0, 0]), np.array([0, 0.2, 0.1, 0.5]),
                                             np.array([0.1, 0, 1, 1]))] == [0, 1, 2]


def test_discriminant_grounding_gives_a_trained_sentence_of_the_task_it_finds():
    meta = {"instructions": {task: list(instruction_sets(TASKS, "train")[task]) for task in BLOCK_PUSHES}}
    grounding = InstructionGrounding("discriminant", meta, "model")
    sentence = grounding.sentence("nudge the pink block toward the left")
    assert sentence in meta["instructions"]["push_pink_block_left"]
    np.testing.assert_array_equal(grounding.embedding("nudge the pink block toward the left"),
                                  np.asarray(embed([sentence])[0], dtype=np.float32))
    with pytest.raises(ValueError, match="grounding must be one of"):
        InstructionGrounding("lda", meta, "model")
