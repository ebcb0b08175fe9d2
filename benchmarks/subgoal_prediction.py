"""How well a subgoal model predicts the future: on held-out windows (the data's ``validation``
split, scene D for the ABC -> D set), the error of its subgoal against the true frame 20 steps
ahead, beside two baselines: copying the current frame, and the mean frame of the held-out set.

    python benchmarks/subgoal_prediction.py runs/subgoal-cpu/checkpoints/0016000/model --data data/abc_d
    python benchmarks/subgoal_prediction.py MODEL --data data/abc_d --pairs 64 \\
        --settings 10,2,1.5 20,2,1.5 20,1,1 20,4,1.5      # DDIM steps, text guidance, image guidance

Errors are RMSE in intensity levels (0-255) at the model's output size (96 px), over every
pixel and over the *changed* region: the pixels whose colour differs between the frame and the
frame 20 steps later by more than ``--changed`` levels (summed over channels), where the robot
and the objects it moved are. Copying the current frame is exact outside that region, so the
changed-region error is the one that says whether a model knows what happens next; the
whole-image error also counts what a model spoils elsewhere. Reported for all pairs and by task
family (CALVIN's task groups). Pairs: frames of the labelled windows whose frame 20 steps
later lies in the same window, spread evenly over the split (``--pairs``), each sampled with
its own seed.

RMSE rewards blur: the mean frame is the best guess of a model that knows nothing, and one sharp
draw of a model that knows where things go still pays for every detail it gets a little wrong.
``--draws N`` (N > 1) adds, per setting, the pixel mean of N draws per pair, the model's own
estimate of the expected frame, which is what RMSE compares fairly against the mean frame.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np
import torch
from tqdm import tqdm

from susie_bench.data.images import labelled_grid, resize_rgb, rmse, write_png
from susie_bench.data.torch_dataset import subgoal_pairs
from susie_bench.models.subgoal import SubgoalModel

K = 20
FAMILIES = (  # (family, predicate on the task name), the first that matches
    ("blocks: rotate", lambda t: t.startswith("rotate_")),
    ("blocks: push", lambda t: t.startswith("push_") and t.endswith(("_left", "_right"))),
    ("blocks: lift", lambda t: t.startswith("lift_")),
    ("blocks: place", lambda t: t.startswith("place_") or t == "push_into_drawer"),
    ("blocks: stack", lambda t: t in ("stack_block", "unstack_block")),
    ("drawer", lambda t: t in ("open_drawer", "close_drawer")),
    ("slider", lambda t: t.startswith("move_slider")),
    ("switch / button (lights)", lambda t: t.startswith("turn_")),
)


def family(task: str) -> str:
    return next((name for name, match in FAMILIES if match(task)), "other")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="a subgoal model directory")
    parser.add_argument("--data", required=True, help="dataset root with a validation split (held-out scene)")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--pairs", type=int, default=96)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--settings", nargs="+", default=None, metavar="STEPS,TEXT,IMAGE",
                        help="sampler settings to compare (default: the model's own)")
    parser.add_argument("--changed", type=float, default=30.0, help="levels (sum over RGB) that make a pixel 'changed'")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--draws", type=int, default=1, help="also score the mean of this many draws per pair")
    parser.add_argument("--png", default=None, help="also draw the first 8 pairs: now | each setting | truth")
    args = parser.parse_args()
    if args.draws < 1:
        parser.error(f"--draws must be >= 1, got {args.draws}")
    if args.threads:
        torch.set_num_threads(args.threads)

    model = SubgoalModel.from_pretrained(args.checkpoint, args.device)
    size = model.config.output_size
    config = model.config
    settings = [tuple(float(v) for v in s.split(",")) for s in args.settings] if args.settings else \
        [(config.num_inference_steps, config.text_guidance, config.image_guidance)]

    dataset = subgoal_pairs(args.data, args.split, (K, K + 1), image_size=config.image_size)
    full = np.flatnonzero(dataset.frame + K <= dataset.clip_end)  # the true frame is 20 steps ahead
    picks = full[np.linspace(0, len(full) - 1, min(args.pairs, len(full))).round().astype(int)]
    samples = [dataset[(int(i), 0)] for i in picks]
    tasks = [dataset.ds.annotations[int(dataset.annotation[i])].task for i in picks]
    hwc = lambda x: resize_rgb(x.permute(1, 2, 0).numpy(), size)  # noqa: E731
    now = np.stack([hwc(s["rgb_static"]) for s in samples])
    truth = np.stack([hwc(s["goal_rgb_static"]) for s in samples])
    # the mean frame of the held-out split (every 10th frame)
    frames = dataset.ds.frame_ids[::10]
    mean_frame = np.mean([resize_rgb(dataset._read(np.array([f]), ("rgb_static",))["rgb_static"][0], size)
                          for f in frames], axis=0)
    changed = np.abs(truth.astype(int) - now.astype(int)).sum(-1) > args.changed  # (n, H, W)
    print(f"{args.checkpoint}: {len(samples)} pairs from {args.data}/{args.split} (k = {K}), {size} px; "
          f"changed pixels: {changed.mean():.1%} of the image on average")

    predictions: dict[str, np.ndarray] = {"copy the current frame": now,
                                          "mean frame of the split": np.broadcast_to(mean_frame, now.shape)}
    timing = {}
    bar = tqdm(total=len(settings) * args.draws * -(-len(samples) // args.batch), desc="subgoals", unit="batch")
    for steps, text_g, image_g in settings:
        name = f"model: {int(steps)} DDIM steps, text {text_g:g}, image {image_g:g}"
        draws, start = [], time.perf_counter()
        for draw in range(args.draws):
            made = []
            for k in range(0, len(samples), args.batch):
                chunk = samples[k:k + args.batch]
                images = torch.stack([s["rgb_static"] for s in chunk])
                # draw 0 is seeded by the pair alone, as with --draws 1
                gens = [torch.Generator().manual_seed(int(i) + 1_000_003 * draw) for i in picks[k:k + args.batch]]
                out = model.sample(images.to(model.device), [s["instruction"] for s in chunk], gens, int(steps), text_g, image_g)
                made += [resize_rgb(x, size) for x in out.permute(0, 2, 3, 1).cpu().numpy()]
                bar.update()
            draws.append(np.stack(made))
        timing[name] = (time.perf_counter() - start) / (len(samples) * args.draws)
        predictions[name] = draws[0]
        if args.draws > 1:
            predictions[f"{name}, mean of {args.draws} draws"] = np.mean(draws, axis=0).round().astype(np.uint8)
    bar.close()

    print("\n| prediction | RMSE, all pixels | RMSE, changed pixels | s / subgoal |")
    print("|---|---:|---:|---:|")
    for name, pred in predictions.items():
        whole = np.mean([rmse(p, t) for p, t in zip(pred, truth)])
        moved = np.nanmean([rmse(p, t, m) for p, t, m in zip(pred, truth, changed)])
        cost = f"{timing[name]:.2f}" if name in timing else "-"
        print(f"| {name} | {whole:.1f} | {moved:.1f} | {cost} |")

    if args.png:
        shown = [n for n in predictions if n.startswith("model") and "draws" not in n]
        rows = [[now[k], *(predictions[n][k] for n in shown), truth[k]] for k in range(min(8, len(samples)))]
        labels = [[tasks[k], *(n.removeprefix("model: ") for n in shown), f"+{K} steps"] for k in range(len(rows))]
        write_png(args.png, labelled_grid(rows, 160, labels, header=args.checkpoint))

    by_family = defaultdict(list)
    for k, task in enumerate(tasks):
        by_family[family(task)].append(k)
    names = list(predictions)
    print("\nRMSE on the changed pixels, by task family (pairs):\n")
    print("| family | pairs | " + " | ".join(names) + " |")
    print("|---|---:|" + "---:|" * len(names))
    for fam, _ in (*FAMILIES, ("other", None)):
        if fam not in by_family:
            continue
        idx = by_family[fam]
        cells = [np.nanmean([rmse(predictions[n][k], truth[k], changed[k]) for k in idx]) for n in names]
        print(f"| {fam} | {len(idx)} | " + " | ".join(f"{c:.1f}" for c in cells) + " |")


if __name__ == "__main__":
    main()
