"""Throughput of the diffusion policy family: training samples/s per config, inference ms per
action (8 chains batched vs one at a time), and evaluation chains/hour for an LCBC agent.

    python benchmarks/policy_throughput.py                      # cpu and tiny configs, on this machine
    python benchmarks/policy_throughput.py --configs paper --device cuda --mixed-precision bf16
    python benchmarks/policy_throughput.py --data data/abc_d    # also time the data loader path
    python benchmarks/policy_throughput.py --checkpoint PATH --chains 8   # chains/hour of a trained LCBC

Training is timed on random batches (the model's cost alone) and, with ``--data``, through the
trainer's own DataLoader (data reads and resizing included). Rounds interleave the measures so
that a slow spell of this noisy machine hits all of them alike; each figure is the median over
rounds. Untrained policies fail every instruction, so their chains run the full 360 steps each:
chains/hour then is the lower bound of a run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from susie_bench.models.diffusion_policy import DiffusionPolicy, named_config
from susie_bench.training.common import StepBatchSampler, collate
from susie_bench.training.policy import KINDS, TRAIN_PRESETS, make_dataset


def random_batch(config, batch_size: int, device) -> dict[str, torch.Tensor]:
    s = config.image_size
    return {"rgb_static": torch.randint(0, 256, (batch_size, 3, s, s), dtype=torch.uint8, device=device),
            "goal_rgb_static": torch.randint(0, 256, (batch_size, 3, s, s), dtype=torch.uint8, device=device),
            "lang_emb": torch.randn(batch_size, 384, device=device),
            "mask": torch.zeros(batch_size, 1, s, s, device=device),
            "robot_obs": torch.randn(batch_size, config.state_dim, device=device),  # the state-prediction loss's
            "goal_robot_obs": torch.randn(batch_size, config.state_dim, device=device),
            "actions": torch.rand(batch_size, config.horizon, 7, device=device) * 2 - 1}


def time_training_steps(config, batch_size: int, steps: int, device, precision: str) -> float:
    """Samples per second of full training steps (augmentation, forward, backward, Adam)."""
    model = DiffusionPolicy(config).to(device).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-4)
    batch = random_batch(config, batch_size, device)
    dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(precision)
    elapsed = 0.0
    for step in range(steps + 2):  # two warm-up steps
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        with torch.autocast(device.type, dtype=dtype, enabled=dtype is not None):
            loss, _ = model.compute_loss(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if step >= 2:
            elapsed += time.perf_counter() - start
    return batch_size * steps / elapsed


def time_loader(data: str, config_name: str, kind: str, batches: int) -> float:
    config = named_config(config_name, KINDS[kind].conditioning)
    dataset = make_dataset(data, "training", KINDS[kind], config)
    batch_size = TRAIN_PRESETS[config_name]["batch_size"]
    sampler = StepBatchSampler(len(dataset), batch_size, 0, 0, batches)
    start = time.perf_counter()
    for indices in sampler:
        collate([dataset[i] for i in indices])
    return batch_size * batches / (time.perf_counter() - start)


def time_inference(config, device, n_chains: int = 8, repeats: int = 10) -> tuple[float, float]:
    """(ms per action batched over n_chains, ms per action one chain at a time)."""
    model = DiffusionPolicy(config).to(device).eval()
    batch = random_batch(config, n_chains, device)
    model.sample(batch)  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        model.sample(batch)
    batched = (time.perf_counter() - start) / (repeats * n_chains) * 1000
    start = time.perf_counter()
    for _ in range(repeats):
        for k in range(n_chains):
            model.sample({key: v[k:k + 1] for key, v in batch.items()})
    single = (time.perf_counter() - start) / (repeats * n_chains) * 1000
    return batched, single


def chains_per_hour(checkpoint: str | None, chains: int) -> float:
    from susie_bench.evaluation import evaluate

    with tempfile.TemporaryDirectory() as tmp:
        if checkpoint is None:
            checkpoint = str(DiffusionPolicy(named_config("cpu", "language")).save_pretrained(Path(tmp) / "lcbc", {}))
        start = time.perf_counter()
        evaluate("lcbc", "calvin-D", chains, agent_kwargs={"checkpoint": checkpoint}, out_dir=Path(tmp) / "run",
                 progress=False)
        return chains / (time.perf_counter() - start) * 3600


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", default=["tiny", "cpu"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--mixed-precision", default="no", choices=("no", "bf16", "fp16"))
    parser.add_argument("--steps", type=int, default=5, help="timed training steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--data", default=None, help="a dataset root: also time the trainer's data path")
    parser.add_argument("--checkpoint", default=None, help="an LCBC model directory for chains/hour (default: untrained)")
    parser.add_argument("--chains", type=int, default=8, help="chains for chains/hour (0: skip)")
    args = parser.parse_args()
    device = torch.device(args.device)
    print(f"device {device}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"precision {args.mixed_precision}, {args.rounds} interleaved rounds")

    train = {name: [] for name in args.configs}
    loader = {name: [] for name in args.configs}
    for _ in range(args.rounds):
        for name in args.configs:
            config = named_config(name, "goal")
            train[name].append(time_training_steps(config, TRAIN_PRESETS[name]["batch_size"], args.steps, device,
                                                   args.mixed_precision))
            if args.data:
                loader[name].append(time_loader(args.data, name, "gcbc", 4))
    print("\n| config | batch | params | training samples/s (goal-conditioned) | data loader samples/s (1 process) |")
    print("|---|---:|---:|---:|---:|")
    for name in args.configs:
        params = sum(p.numel() for p in DiffusionPolicy(named_config(name, "goal")).parameters()) / 1e6
        data_rate = f"{statistics.median(loader[name]):.0f}" if loader[name] else "-"
        print(f"| {name} | {TRAIN_PRESETS[name]['batch_size']} | {params:.2f}M | {statistics.median(train[name]):.0f} | {data_rate} |")

    print("\n| config | ms/action, 8 chains batched | ms/action, one at a time | speed-up |")
    print("|---|---:|---:|---:|")
    for name in args.configs:
        batched, single = zip(*[time_inference(named_config(name, "language"), device) for _ in range(args.rounds)])
        b, s = statistics.median(batched), statistics.median(single)
        print(f"| {name} | {b:.2f} | {s:.2f} | {s / b:.1f}x |")

    if args.chains:
        rate = chains_per_hour(args.checkpoint, args.chains)
        what = "trained" if args.checkpoint else "untrained (every instruction runs 360 steps)"
        print(f"\nlcbc ({what}), calvin-D, {args.chains} chains, 1 worker, batch 8: {rate:.0f} chains/hour")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
