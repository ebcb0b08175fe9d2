"""How far the evaluation phrasings lie from the training ones in the bundled sentence encoder's
space (MiniLM, 384-d, what every language-conditioned agent reads), and how well each way of
finding an instruction's task (the agents' ``grounding``) finds it: the task of the nearest
training phrasing (cosine), of the nearest task centroid (the mean of a task's training
phrasings: ``nearest-task``) and of the linear discriminant fitted on the training phrasings
(``discriminant``, :class:`susie_bench.agents.grounding.TaskDiscriminant`).

    python benchmarks/instruction_embeddings.py
    python benchmarks/instruction_embeddings.py --eval my_instructions.json   # a user's phrasings

Two measures, because a new phrasing can be new in two ways: CALVIN's held-out phrasings (new
verbs: "swivel", "douse", "glide"), and each training phrasing left out in turn and found among
the others (phrasings in the training set's own style, which differ from another task's in a
colour or a direction). A phrasing whose nearest neighbour belongs to another task ("swivel the
red block to the left" next to the pushes) is one a language-conditioned policy trained on the
training phrasings can hardly tell apart from that task: the accuracies bound what such a
policy can recover from language alone.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from susie_bench.agents.grounding import TaskDiscriminant
from susie_bench.text_encoder import embed
from susie_bench.tasks.calvin.tasks import TASKS
from susie_bench.tasks.instructions import instruction_sets


def unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def nearest_phrasing(vectors: np.ndarray, labels: np.ndarray, tasks: int) -> Callable[[np.ndarray], int]:
    return lambda query: int(labels[(vectors @ query).argmax()])


def nearest_centroid(vectors: np.ndarray, labels: np.ndarray, tasks: int) -> Callable[[np.ndarray], int]:
    centroids = unit(np.stack([vectors[labels == k].mean(0) for k in range(tasks)]))
    return lambda query: int((centroids @ query).argmax())


def discriminant(vectors: np.ndarray, labels: np.ndarray, tasks: int) -> Callable[[np.ndarray], int]:
    return TaskDiscriminant([vectors[labels == k] for k in range(tasks)]).predict


WAYS = {"nearest phrasing": nearest_phrasing, "nearest centroid (nearest-task)": nearest_centroid,
        "discriminant": discriminant}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", default="train", metavar="train|FILE", help="the phrasings trained on")
    parser.add_argument("--eval", default="eval", metavar="eval|FILE", help="the phrasings evaluated")
    args = parser.parse_args()

    train, evaluated = instruction_sets(TASKS, args.train), instruction_sets(TASKS, args.eval)
    names = list(train)
    pairs = [(k, s) for k, name in enumerate(names) for s in train[name]]
    labels = np.array([k for k, _ in pairs])
    train_emb = unit(embed([s for _, s in pairs]))
    queries = [(name, s) for name in evaluated for s in evaluated[name]]
    query_emb = unit(embed([s for _, s in queries]))
    truth = np.array([names.index(name) for name, _ in queries])

    print(f"{len(queries)} evaluation phrasings ({args.eval}) against {len(pairs)} training phrasings "
          f"({args.train}) of {len(names)} tasks\n")
    print("| task found by | evaluation phrasings | training phrasings, each left out |")
    print("|---|---:|---:|")
    found = {}
    for way, fit in WAYS.items():
        predict = fit(train_emb, labels, len(names))
        found[way] = np.array([predict(q) for q in query_emb])
        left_out = []
        for i in range(len(pairs)):
            keep = np.arange(len(pairs)) != i
            left_out.append(fit(train_emb[keep], labels[keep], len(names))(train_emb[i]) == labels[i])
        print(f"| {way} | {np.mean(found[way] == truth):.0%} | {np.mean(left_out):.0%} |")

    print("\nEvaluation phrasings that some way puts in another task:\n")
    print("| task | evaluation phrasing | " + " | ".join(WAYS) + " |")
    print("|---|---|" + "---|" * len(WAYS))
    for j, ((name, sentence), t) in enumerate(zip(queries, truth)):
        if any(found[way][j] != t for way in WAYS):
            cells = ["(right)" if found[way][j] == t else names[found[way][j]] for way in WAYS]
            print(f"| {name} | {sentence} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
