"""How good UniPi's plans are, offline: on held-out clips (the data's ``validation`` split,
scene D for the ABC -> D set), the actions the inverse dynamics model reads off the video
model's generated clip, against the actions the expert recorded over the same frames.

    python benchmarks/unipi_plans.py --data data/abc_d             # the shipped models
    python benchmarks/unipi_plans.py --data data/abc_d --video runs/video-cpu/checkpoints/0005000/model \\
        --inverse-dynamics runs/inverse-dynamics-cpu/checkpoints/0020000/model --clips 64

Three readings of the same clips (frames ``t .. t + H - 1`` of a labelled window that lie wholly
inside it, spread evenly over the split, each generated with its own seed):

- *inverse dynamics on the true frames*: the ceiling, what the inverse dynamics model gets from
  perfect video;
- *inverse dynamics on the generated clip*: what the agent runs open loop (the same path as
  ``UniPiAgent``: generated frame k -> k + 1, the mean action, gripper binarised);
- *no motion*: the all-zero action with the clip's first recorded gripper command held, what a
  plan that says nothing would give. R^2 below 0 is worse than each dimension's mean.

Per action dimension: R^2 against the recorded actions (pooled over every step of every clip)
and, for the gripper, the share of steps whose open/close sign matches. Then the video model's
RMSE per generated frame (intensity levels, 0-255, at its own resolution), on every pixel and on
the pixels that change from frame 0 by more than ``--changed`` levels, beside copying the
current frame: a clip whose error grows fast with the frame index drifts from the truth, which
open-loop execution then follows.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from tqdm import tqdm

from susie_bench.agents.policy_agent import resolve_checkpoints
from susie_bench.agents.unipi import UniPiAgent, clip_actions
from susie_bench.data.images import rmse
from susie_bench.data.torch_dataset import VideoClips
from susie_bench.models.inverse_dynamics import InverseDynamicsModel
from susie_bench.models.video import VideoModel

DIMS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")


def r2(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return 1.0 - ((pred - truth) ** 2).mean(0) / truth.var(0).clip(1e-12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="dataset root with a validation split (held-out scene)")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--video", default=None, help="video model directory (default: the shipped one)")
    parser.add_argument("--inverse-dynamics", default=None, help="inverse dynamics model directory (default: shipped)")
    parser.add_argument("--clips", type=int, default=64)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=None, help="DDIM steps (default: the video model's)")
    parser.add_argument("--text-guidance", type=float, default=None, help="(default: the video model's)")
    parser.add_argument("--changed", type=float, default=30.0, help="levels (sum over RGB) that make a pixel 'changed'")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.clips < 1 or args.batch < 1:
        parser.error("--clips and --batch must be >= 1")
    if args.threads:
        torch.set_num_threads(args.threads)

    paths = resolve_checkpoints("unipi_plans needs a video model and an inverse dynamics model.",
                                video=(args.video, UniPiAgent.default_video),
                                inverse_dynamics=(args.inverse_dynamics, UniPiAgent.default_inverse_dynamics))
    video = VideoModel.from_pretrained(paths["video"])
    dynamics = InverseDynamicsModel.from_pretrained(paths["inverse_dynamics"])
    frames, size = video.config.frames, video.config.image_size
    dataset = VideoClips(args.data, args.split, frames=frames, image_size=size)
    whole = np.flatnonzero(dataset.frame + frames - 1 <= dataset.clip_end)  # no padded frames
    picks = whole[np.linspace(0, len(whole) - 1, min(args.clips, len(whole))).round().astype(int)]
    samples = [dataset[(int(i), 0)] for i in picks]
    recorded = np.stack([dataset._read(np.arange(int(dataset.frame[i]), int(dataset.frame[i]) + frames - 1),
                                       (dataset.action_key,))[dataset.action_key] for i in picks]).astype(np.float64)
    truth = np.stack([s["video"].permute(0, 2, 3, 1).numpy() for s in samples])  # (n, H, S, S, 3)
    print(f"{len(samples)} clips of {frames} frames at {size} px from {args.data}/{args.split}; "
          f"video {paths['video']}, inverse dynamics {paths['inverse_dynamics']}")

    generated, start = [], time.perf_counter()
    for k in tqdm(range(0, len(samples), args.batch), desc="clips", unit="batch"):
        chunk = samples[k:k + args.batch]
        images = torch.stack([s["video"][0] for s in chunk])
        gens = [torch.Generator().manual_seed(int(i)) for i in picks[k:k + args.batch]]
        clips = video.sample(images, torch.stack([s["lang_emb"] for s in chunk]), gens, args.steps, args.text_guidance)
        generated.append(clips.permute(0, 1, 3, 4, 2).numpy())
    generated = np.concatenate(generated)
    seconds = (time.perf_counter() - start) / len(samples)

    flat = recorded.reshape(-1, 7)
    readings = {"inverse dynamics on the true frames": clip_actions(dynamics, truth, frames - 1),
                "inverse dynamics on the generated clip": clip_actions(dynamics, generated, frames - 1),
                "no motion, first gripper command held": np.concatenate(
                    [np.zeros_like(recorded[..., :6]), recorded[:, :1, 6:].repeat(frames - 1, 1)], -1)}
    print(f"\n{seconds:.2f} s per generated clip\n\nR^2 against the recorded actions ({len(flat)} steps):\n")
    print("| actions from | " + " | ".join(DIMS) + " | gripper sign |")
    print("|---|" + "---:|" * (len(DIMS) + 1))
    for name, pred in readings.items():
        pred = pred.reshape(-1, 7)
        sign = np.mean(np.sign(pred[:, 6]) == np.sign(flat[:, 6]))
        print(f"| {name} | " + " | ".join(f"{v:.2f}" for v in r2(pred, flat)) + f" | {sign:.0%} |")

    changed = np.abs(truth.astype(int) - truth[:, :1].astype(int)).sum(-1) > args.changed  # (n, H, S, S)
    print("\nRMSE per frame (frame 0 is the model's copy of the current frame):\n")
    print("| frame | changed pixels | copy, all | generated, all | copy, changed | generated, changed |")
    print("|---:|---:|---:|---:|---:|---:|")
    for f in range(frames):
        now, true, gen, mask = truth[:, 0], truth[:, f], generated[:, f], changed[:, f]
        cells = [np.mean([rmse(a, b) for a, b in zip(now, true)]), np.mean([rmse(a, b) for a, b in zip(gen, true)])]
        if mask.any():  # frame 0 has no changed pixels
            cells += [np.nanmean([rmse(a, b, m) for a, b, m in zip(source, true, mask)]) for source in (now, gen)]
        print(f"| {f} | {mask.mean():.1%} | " + " | ".join(f"{c:.1f}" for c in cells) + " | -" * (4 - len(cells)) + " |")


if __name__ == "__main__":
    main()
