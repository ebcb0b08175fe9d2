"""How far the evaluation phrasings lie from the training ones in the bundled sentence encoder's
space (MiniLM, 384-d, what every language-conditioned agent reads): for each task's evaluation
phrasing, the task of its nearest training phrasing (cosine) and of the nearest task centroid
(the mean of a task's training phrasings).

    python benchmarks/instruction_embeddings.py
    python benchmarks/instruction_embeddings.py --eval my_instructions.json   # a user's phrasings

A phrasing whose nearest neighbour belongs to another task ("swivel the red block to the left"
next to the pushes) is one a language-conditioned policy trained on the training phrasings can
hardly tell apart from that task: the accuracies bound what such a policy can recover from
language alone. CALVIN evaluates on phrasings held out from training in the same way.
"""

from __future__ import annotations

import argparse

import numpy as np

from susie_bench.text_encoder import embed
from susie_bench.tasks.calvin.tasks import TASKS
from susie_bench.tasks.instructions import instruction_sets


def unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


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
    centroids = unit(np.stack([train_emb[labels == k].mean(0) for k in range(len(names))]))
    queries = [(name, s) for name in evaluated for s in evaluated[name]]
    query_emb = unit(embed([s for _, s in queries]))
    nearest = labels[(query_emb @ train_emb.T).argmax(1)]
    nearest_centroid = (query_emb @ centroids.T).argmax(1)
    truth = np.array([names.index(name) for name, _ in queries])

    print(f"{len(queries)} evaluation phrasings ({args.eval}) against {len(pairs)} training phrasings "
          f"({args.train}) of {len(names)} tasks")
    print(f"nearest training phrasing of the right task: {np.mean(nearest == truth):.0%}; "
          f"nearest task centroid right: {np.mean(nearest_centroid == truth):.0%}\n")
    print("| task | evaluation phrasing | nearest phrasing's task | nearest centroid's task |")
    print("|---|---|---|---|")
    for (name, sentence), k, c, t in zip(queries, nearest, nearest_centroid, truth):
        if k != t or c != t:
            show = lambda j: "(right)" if j == t else names[j]  # noqa: E731
            print(f"| {name} | {sentence} | {show(k)} | {show(c)} |")


if __name__ == "__main__":
    main()
