"""Throughput of the subgoal model: training samples/s per config (and per candidate
architecture), and generation time per subgoal with 1 image vs a batch of 8.

    python benchmarks/subgoal_throughput.py                         # tiny and cpu, on this machine
    python benchmarks/subgoal_throughput.py --candidates            # also the architectures the cpu config was chosen from
    python benchmarks/subgoal_throughput.py --configs cpu --device cuda
    python benchmarks/subgoal_throughput.py --chains 8              # also SuSIE chains/hour (shipped models)

Training is timed on random batches (the model's full step: augmentation, conditioning
dropout, UNet forward and backward, AdamW); the cpu policy's training step is timed in the same
rounds as a yardstick, since a shared machine's speed varies (its rate on an idle 2-core
machine is in susie_bench/models/diffusion_policy/config.py). Rounds interleave the measures;
each figure is the median over rounds. Generation: DDIM with the config's steps and guidance
(three UNet branches per step), per subgoal. ``--chains N`` times N chains of the ``susie``
agent with its shipped models and defaults in calvin-D (one worker, batched as the agent
batches): chains/hour is then that model's, since a chain that fails its first instruction
ends there.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from susie_bench.models.diffusion_policy import DiffusionPolicy
from susie_bench.models.diffusion_policy import named_config as policy_config
from susie_bench.models.subgoal import SubgoalModel, named_config
from susie_bench.training.subgoal import TRAIN_PRESETS

# Architectures measured when choosing the cpu config (pixel space; see its comment).
CANDIDATES = {
    "4x4 patches, 32-64-128": dict(patch_size=4, block_out_channels=(32, 64, 128), attention_levels=(False, True, True)),
    "4x4 patches, 64-64-128": dict(patch_size=4, block_out_channels=(64, 64, 128), attention_levels=(False, True, True)),
    "4x4 patches, 64-128-256": dict(patch_size=4, block_out_channels=(64, 128, 256), attention_levels=(False, True, True)),
    "2x2 patches, 32-32-64-128 (cpu)": dict(),
    "2x2 patches, 32-64-64-128": dict(block_out_channels=(32, 64, 64, 128)),
}


def fake_tokens(sentences):
    return [np.random.default_rng(len(s)).normal(size=(2 + len(s.split()), 384)).astype(np.float32) for s in sentences]


def random_batch(size: int, n: int, device) -> dict:
    return {"rgb_static": torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, device=device),
            "goal_rgb_static": torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, device=device),
            "instruction": ["open the drawer"] * n}


def train_rate(model, batch_size: int, steps: int, device) -> float:
    model.to(device).train()
    optimizer = torch.optim.AdamW(model.unet.parameters(), lr=1e-4)
    batch = random_batch(model.config.image_size, batch_size, device)
    elapsed = 0.0
    for step in range(steps + 1):  # one warm-up step
        start = time.perf_counter()
        loss, _ = model.compute_loss(batch, torch.Generator(device=device).manual_seed(step))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.unet.parameters(), 1.0)
        optimizer.step()
        optimizer.zero_grad()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if step:
            elapsed += time.perf_counter() - start
    return batch_size * steps / elapsed


def policy_rate(steps: int, device) -> float:
    config = policy_config("cpu", "goal")
    policy = DiffusionPolicy(config).to(device).train()
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-4)
    batch = {k: v for k, v in random_batch(96, 64, device).items() if k != "instruction"}
    batch["actions"] = torch.rand(64, 4, 7, device=device) * 2 - 1
    batch["robot_obs"] = batch["goal_robot_obs"] = torch.randn(64, config.state_dim, device=device)
    elapsed = 0.0
    for step in range(steps + 1):
        start = time.perf_counter()
        loss, _ = policy.compute_loss(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        if step:
            elapsed += time.perf_counter() - start
    return 64 * steps / elapsed


def generation_ms(model, n: int, device) -> float:
    """Milliseconds per subgoal when ``n`` are made in one sampler call."""
    model.to(device).eval()
    batch = random_batch(model.config.image_size, n, device)
    gens = [torch.Generator().manual_seed(k) for k in range(n)]
    start = time.perf_counter()
    model.sample(batch["rgb_static"], batch["instruction"], gens)
    return (time.perf_counter() - start) * 1000 / n


def susie_chains_per_hour(chains: int) -> float:
    from susie_bench.evaluation import evaluate

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        evaluate("susie", "calvin-D", chains, out_dir=Path(tmp) / "run", progress=False)
        return chains / (time.perf_counter() - start) * 3600


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", default=["tiny", "cpu"])
    parser.add_argument("--candidates", action="store_true", help="also time the cpu config's candidate architectures")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=3, help="timed training steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--chains", type=int, default=0, help="also time this many SuSIE chains (shipped models)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(f"device {device}, torch {torch.__version__}, {torch.get_num_threads()} threads, {args.rounds} interleaved rounds")

    models = {name: (SubgoalModel.from_config(named_config(name), embed_tokens=fake_tokens), TRAIN_PRESETS[name]["batch_size"])
              for name in args.configs if not named_config(name).pretrained}
    if args.candidates:
        for name, overrides in CANDIDATES.items():
            config = replace(named_config("cpu"), **overrides)
            models[f"cpu candidate: {name}"] = (SubgoalModel.from_config(config, embed_tokens=fake_tokens),
                                                TRAIN_PRESETS["cpu"]["batch_size"])
    rates = {name: [] for name in [*models, "policy cpu (yardstick)"]}
    gen = {(name, n): [] for name in args.configs if name in models for n in (1, 8)}
    for _ in range(args.rounds):
        for name, (model, batch_size) in models.items():
            rates[name].append(train_rate(model, batch_size, args.steps, device))
        rates["policy cpu (yardstick)"].append(policy_rate(args.steps, device))
        for name, n in gen:
            gen[name, n].append(generation_ms(models[name][0], n, device))

    print("\n| model | batch | params | training samples/s |")
    print("|---|---:|---:|---:|")
    for name, values in rates.items():
        if name in models:
            model, batch_size = models[name]
            params = f"{sum(p.numel() for p in model.unet.parameters()) / 1e6:.1f}M"
        else:
            batch_size, params = 64, "-"
        print(f"| {name} | {batch_size} | {params} | {statistics.median(values):.1f} |")
    print("\n| config | DDIM steps | guidance (text, image) | ms per subgoal, batch 1 | ms per subgoal, batch 8 |")
    print("|---|---:|---|---:|---:|")
    for name in args.configs:
        if (name, 1) in gen:
            c = models[name][0].config
            print(f"| {name} | {c.num_inference_steps} | {c.text_guidance:g}, {c.image_guidance:g} | "
                  f"{statistics.median(gen[name, 1]):.0f} | {statistics.median(gen[name, 8]):.0f} |")
    if args.chains:
        rate = susie_chains_per_hour(args.chains)
        print(f"\nsusie (shipped subgoal-cpu + gcbc-cpu), calvin-D, {args.chains} chains, 1 worker: {rate:.0f} chains/hour")


if __name__ == "__main__":
    main()
