"""Play-data throughput: (a) collection frames/s with both cameras, one and two workers;
(b) training samples/s read from the per-frame npz files vs the packed memory-mapped cache.

    python benchmarks/data_throughput.py [--frames 600] [--env calvin-D] [--batch-size 64] [--batches 20]

Collection runs the scripted expert (``--expert`` another module with its interface) and
writes CALVIN's layout into a temporary directory; the two-worker run records the same
episodes, so the ratio is a like-for-like speed-up. Each worker count records ``--frames`` and
then twice as many: besides the whole run's rate, the rate of the extra frames (``N / (t(2N) -
t(N))``) leaves out what a collection pays once (starting the workers, building the envs,
writing the index files), which is what a long collection runs at. Reading draws shuffled batches of what the
SuSIE policy trains on (both images, a 4-action chunk, a goal image) through a DataLoader in
the main process.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from susie_bench.collection.calvin import (
    DEFAULT_EXPERT,
    CollectConfig,
    collect_split,
    parse_scene,
)
from susie_bench.tasks.calvin import instructions
from susie_bench.text_encoder import embed


def collection_seconds(root: Path, config: CollectConfig, workers: int) -> float:
    start = time.perf_counter()
    collect_split(root, config, workers=workers, progress=False)
    return time.perf_counter() - start


def read_rate(root: Path, cache: bool, batch_size: int, batches: int) -> float:
    import torch
    from torch.utils.data import DataLoader

    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    dataset = CalvinTrainingDataset(root, cache=cache)  # builds the packed cache outside the timing
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=True, generator=torch.Generator().manual_seed(0))
    samples, start = 0, time.perf_counter()
    for k, batch in enumerate(loader):
        samples += len(batch["actions"])
        if k + 1 == batches:
            break
    return samples / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--env", default="calvin-D")
    parser.add_argument("--episode-len", type=int, default=150, help="short, so two workers share the work")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--expert", default=DEFAULT_EXPERT)
    args = parser.parse_args()

    scene = parse_scene(args.env)
    configs = [CollectConfig(split="training", parts=((scene, frames),), episode_len=args.episode_len,
                             expert=args.expert) for frames in (args.frames, 2 * args.frames)]
    tmp = Path(tempfile.mkdtemp(prefix="susie-data-bench-"))
    try:
        # Embed every training paraphrase first (cached on disk) so that neither timing
        # includes loading the sentence encoder.
        embed([s for sentences in instructions("train").values() for s in sentences])
        seconds = {(workers, k): collection_seconds(tmp / f"w{workers}-{k}", config, workers)
                   for k, config in enumerate(configs) for workers in (1, 2)}
        npz = read_rate(tmp / "w1-0", cache=False, batch_size=args.batch_size, batches=args.batches)
        packed = read_rate(tmp / "w1-0", cache=True, batch_size=args.batch_size, batches=args.batches)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    whole = {w: args.frames / seconds[(w, 0)] for w in (1, 2)}
    extra = {w: args.frames / (seconds[(w, 1)] - seconds[(w, 0)]) for w in (1, 2)}
    print(f"collection, {args.env}, both cameras, episodes of {args.episode_len} frames:")
    print(f"  {args.frames} frames, whole run : 1 worker {whole[1]:7.1f} frames/s, 2 workers {whole[2]:7.1f} "
          f"({whole[2] / whole[1]:.2f}x)")
    print(f"  the next {args.frames} frames : 1 worker {extra[1]:7.1f} frames/s, 2 workers {extra[2]:7.1f} "
          f"({extra[2] / extra[1]:.2f}x)")
    print(f"training samples (2 images + goal + 4 actions), batch {args.batch_size}:")
    print(f"  per-frame npz : {npz:8.1f} samples/s")
    print(f"  packed cache  : {packed:8.1f} samples/s  ({packed / npz:.1f}x)")


if __name__ == "__main__":
    main()
