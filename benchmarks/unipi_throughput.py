"""Throughput of UniPi: seconds per plan (one generated clip and its actions) with 1 chain vs a
batch of 8, the chains per hour that allows, and training samples/s of both models.

    python benchmarks/unipi_throughput.py                       # tiny and cpu, on this machine
    python benchmarks/unipi_throughput.py --configs tiny --rounds 1
    python benchmarks/unipi_throughput.py --candidates          # also the architectures the cpu video config was chosen from
    python benchmarks/unipi_throughput.py --configs paper --device cuda

A plan is what ``UniPiAgent`` does when a chain needs one: DDIM over the video model (the
config's steps and text guidance, two UNet branches per step unless the guidance is 1) and the
inverse dynamics model over the H - 1 consecutive frame pairs, all chains due in one call. Both
models are randomly initialised (their speed does not depend on the weights). Chains per hour
count the agent's time alone (no simulation or rendering), for a chain whose first instruction
fails after CALVIN's 360 steps (the common case for a weak agent) and for one that runs all 5
instructions to the limit, ``ceil(360 / (H - 1))`` plans each. Training: the full step (loss,
backward, optimiser) on random batches; the subgoal cpu config's step is timed in the same
rounds as a yardstick, since a shared machine's speed varies. Each figure is the median over
interleaved rounds.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from susie_bench.models.inverse_dynamics import InverseDynamicsModel
from susie_bench.models.inverse_dynamics import named_config as dynamics_config
from susie_bench.models.preprocess import frames_to_batch
from susie_bench.models.subgoal import SubgoalModel
from susie_bench.models.subgoal import named_config as subgoal_config
from susie_bench.models.video import VideoModel, named_config
from susie_bench.training.unipi import TRAIN_PRESETS

EP_LEN, CHAIN_LENGTH = 360, 5  # CALVIN's steps per instruction and instructions per chain
# Architectures measured when choosing the cpu video config (see its comment).
CANDIDATES = {
    "6 frames, 48 px, 32-64-128, attention at 12 and 6 px": dict(
        block_out_channels=(32, 64, 128), attention_levels=(False, True, True)),
    "8 frames, 48 px, 32-64-128, attention at 12 and 6 px": dict(
        frames=8, block_out_channels=(32, 64, 128), attention_levels=(False, True, True)),
    "6 frames, 64 px, 32-64-128, attention at 16 and 8 px": dict(
        image_size=64, block_out_channels=(32, 64, 128), attention_levels=(False, True, True)),
    "6 frames, 48 px, 32-32-64-128, attention at 6 and 3 px": dict(attention_levels=(False, False, True, True)),
    "6 frames, 32 px, 32-64-128, attention at 4 px": dict(
        image_size=32, block_out_channels=(32, 64, 128), attention_levels=(False, False, True)),
    "8 frames, 48 px, 32-32-64-128, attention at 6 and 3 px": dict(frames=8, attention_levels=(False, False, True, True)),
}


def clip_batch(model: VideoModel, n: int, device) -> dict[str, torch.Tensor]:
    size = model.config.image_size
    return {"video": torch.randint(0, 256, (n, model.config.frames, 3, size, size), dtype=torch.uint8, device=device),
            "lang_emb": torch.randn(n, 384, device=device)}


def pair_batch(model: InverseDynamicsModel, n: int, device) -> dict[str, torch.Tensor]:
    size = model.config.image_size
    return {"rgb_static": torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, device=device),
            "goal_rgb_static": torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, device=device),
            "actions": torch.rand(n, 1, 7, device=device) * 2 - 1, "goal_offset": torch.ones(n, device=device)}


def train_rate(model: torch.nn.Module, batch: dict, steps: int, device) -> float:
    model.to(device).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    elapsed = 0.0
    for step in range(steps + 1):  # one warm-up step
        start = time.perf_counter()
        loss, _ = model.compute_loss(batch, torch.Generator(device=device).manual_seed(step))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if step:
            elapsed += time.perf_counter() - start
    return len(next(iter(batch.values()))) * steps / elapsed


def plan_seconds(video: VideoModel, dynamics: InverseDynamicsModel, n: int, device) -> float:
    """Seconds for ``n`` chains' plans made in one call, as UniPiAgent makes them."""
    video.to(device).eval()
    dynamics.to(device).eval()
    now = clip_batch(video, n, device)["video"][:, 0]
    start = time.perf_counter()
    clips = video.sample(now, torch.randn(n, 384), [torch.Generator().manual_seed(k) for k in range(n)])
    frames = clips.permute(0, 1, 3, 4, 2).cpu().numpy()
    size = dynamics.config.image_size
    before = frames_to_batch([f for clip in frames for f in clip[:-1]], size).to(device)
    after = frames_to_batch([f for clip in frames for f in clip[1:]], size).to(device)
    dynamics.predict(before, after)
    if device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", default=["tiny", "cpu"])
    parser.add_argument("--candidates", action="store_true", help="also time the cpu video config's candidates")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=2, help="timed training steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(f"device {device}, torch {torch.__version__}, {torch.get_num_threads()} threads, {args.rounds} interleaved rounds")

    torch.manual_seed(0)
    videos = {name: VideoModel(named_config(name)) for name in args.configs}
    dynamics = {name: InverseDynamicsModel(dynamics_config(name)) for name in args.configs}
    training = {f"video {name}": (model, clip_batch(model, TRAIN_PRESETS["video"][name]["batch_size"], device))
                for name, model in videos.items()}
    for name, model in dynamics.items():
        batch_size = TRAIN_PRESETS["inverse-dynamics"][name]["batch_size"]
        training[f"inverse dynamics {name}"] = (model, pair_batch(model, batch_size, device))
    if args.candidates:
        for name, overrides in CANDIDATES.items():
            model = VideoModel(replace(named_config("cpu"), **overrides))
            training[f"video cpu candidate: {name}"] = (model, clip_batch(model, 8, device))
    yardstick = SubgoalModel.from_config(
        subgoal_config("cpu"), embed_tokens=lambda s: [np.ones((3, 384), np.float32) for _ in s])
    size = yardstick.config.image_size
    training["subgoal cpu, batch 8 (yardstick)"] = (yardstick, {
        "rgb_static": torch.randint(0, 256, (8, 3, size, size), dtype=torch.uint8, device=device),
        "goal_rgb_static": torch.randint(0, 256, (8, 3, size, size), dtype=torch.uint8, device=device),
        "instruction": ["open the drawer"] * 8})

    rates: dict[str, list[float]] = {name: [] for name in training}
    plans: dict[tuple[str, int], list[float]] = {(name, n): [] for name in args.configs for n in (1, 8)}
    for _ in range(args.rounds):
        for name, (model, batch) in training.items():
            rates[name].append(train_rate(model, batch, args.steps, device))
        for name, n in plans:
            plans[name, n].append(plan_seconds(videos[name], dynamics[name], n, device))

    print("\ntraining (samples/s)")
    for name, values in rates.items():
        print(f"  {name:62s} {statistics.median(values):8.1f}")
    print("\nplans (seconds per plan; chains/hour from the agent's time alone)")
    for name in args.configs:
        config = videos[name].config
        per_instruction = math.ceil(EP_LEN / (config.frames - 1))
        print(f"  {name}: {config.frames} frames, {config.num_inference_steps} DDIM steps, text guidance "
              f"{config.text_guidance}; {per_instruction} plans per {EP_LEN}-step instruction")
        for n in (1, 8):
            seconds = statistics.median(plans[name, n]) / n
            best, worst = 3600 / (seconds * per_instruction), 3600 / (seconds * per_instruction * CHAIN_LENGTH)
            print(f"    batch {n}: {seconds:7.3f} s per plan; {best:8.1f} chains/hour (1 instruction), "
                  f"{worst:8.1f} (all {CHAIN_LENGTH})")


if __name__ == "__main__":
    main()
