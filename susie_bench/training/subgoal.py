"""Train SuSIE's subgoal model on the language-labelled windows of play data in CALVIN's layout.

    susie-bench train subgoal --data data/abc_d --config cpu --out runs/subgoal-cpu
    susie-bench train subgoal --data data/calvin --config ip2p --init models/instruct-pix2pix --out runs/subgoal-ip2p
    accelerate launch --multi_gpu --num_processes 8 -m susie_bench.training.subgoal --data ... --config ip2p --init ...

Pairs: frame ``t`` of a labelled window and its instruction -> the frame ``t + k`` (``k`` in
``[--k-min, --k-max)``, CALVIN's 20 by default, clipped to the window's end), augmented with
one draw for both frames (:func:`susie_bench.data.torch_dataset.subgoal_pairs`). WidowX data
(a bridge-like collection, or video clips) gives its trajectories' pairs with SuSIE's Bridge
``k`` in [11, 14) by default; ``--clips DIR`` adds a clip collection, each batch drawing
``--clip-share`` (0.6, the paper's) of its pairs from the clips (:class:`Mixture`). The loop has
the policy trainer's habits (:mod:`susie_bench.training.policy`, helpers in
:mod:`susie_bench.training.common`): batches that are a function of (seed, step), so a killed
run continued with ``--resume`` ends with the same weights; atomic checkpoints
``OUT/checkpoints/<step>/{model,training_state}`` every ``--checkpoint-minutes`` and at the end,
``LATEST``, a refusal to resume with other settings; ``metrics.csv`` and ``loss.png`` (with the
EMA model's validation loss); Accelerate for one CPU, one GPU (bf16 autocast) or several.
Each checkpoint also draws ``OUT/samples.png`` (unless ``--no-samples``): fixed validation
frames, the EMA model's subgoals for them and the true frames k steps later.

Optimiser (the paper's finetuning recipe, SuSIE's code): AdamW, weight decay 0.01, gradient
clipping at 1.0, constant learning rate after a linear warmup, EMA of the UNet with decay 0.999
(diffusers' ``EMAModel``), whose weights are saved as the model. Only the UNet trains; a VAE and
CLIP text encoder (``ip2p``) stay frozen.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from susie_bench.data.bridge_dataset import SUBGOAL_K_RANGE as BRIDGE_K_RANGE
from susie_bench.data.bridge_dataset import bridge_dataset, is_widowx_data, split_kind
from susie_bench.data.calvin_dataset import DatasetError
from susie_bench.data.images import labelled_grid, write_png
from susie_bench.data.torch_dataset import SUBGOAL_K_RANGE, CalvinTrainingDataset, subgoal_pairs
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.models.subgoal import SubgoalModel, named_config
from susie_bench.provenance import git_revision
from susie_bench.training.common import (
    METRICS_FILE,
    TrainingError,
    TrainingLog,
    checkpoint_meta,
    ema_weights,
    load_training_state,
    make_accelerator,
    open_run_dir,
    plot_loss_curve,
    prepare_training,
    save_checkpoint,
    train_loop,
    training_sentences,
    truncate_metrics,
    validation_loss,
)
from susie_bench.training.options import SUBGOAL_CONFIG_NAMES, SubgoalOptions, add_arguments, from_namespace

# The trainer's settings per named config (the architecture is in models.subgoal.config).
# ip2p: the spec's (SuSIE's CALVIN config: batch 128, 40k steps; AdamW 1e-4, 800 warmup steps).
# cpu: batch 32 and a higher learning rate for a small UNet trained from scratch; 10k steps
# (320k pairs, ~3 passes over the ABC set's 105k labelled frames) take ~3 hours on an idle
# 2-core machine (the shipped run, alone with 2 threads: 1.1 s a step, 29-36 samples/s; the
# measurements that chose the config are in models/subgoal/config.py).
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "ip2p": dict(batch_size=128, steps=40_000, warmup_steps=800, learning_rate=1e-4),
    "cpu": dict(batch_size=32, steps=10_000, warmup_steps=500, learning_rate=2e-4),
    "tiny": dict(batch_size=4, steps=20, warmup_steps=2, learning_rate=1e-3),
}
WEIGHT_DECAY = 0.01
GRAD_CLIP = 1.0
EMA_DECAY = 0.999
SAMPLE_PICTURE, SAMPLE_PAIRS = "samples.png", 6
assert sorted(TRAIN_PRESETS) == sorted(SUBGOAL_CONFIG_NAMES)


# The trainer's settings, which are its command line (``--k-min`` is ``k_min``).
TrainArgs = SubgoalOptions


def resolve(args: TrainArgs) -> TrainArgs:
    """``args`` checked, with the config's steps and batch size and the data's k range where
    they are not given."""
    if args.config not in TRAIN_PRESETS:
        raise TrainingError(f"unknown subgoal config {args.config!r}; expected one of {sorted(TRAIN_PRESETS)}")
    widowx = is_widowx_data(args.data)
    if args.clips is not None and not (is_widowx_data(args.clips) and split_kind(args.clips) == "video"):
        raise TrainingError(f"--clips {args.clips}: not a video clip collection (susie-bench collect --env video)")
    if args.clips is not None and not widowx:
        raise TrainingError("--clips co-trains with WidowX data; --data is CALVIN data")
    if not 0 < args.clip_share < 1:
        raise TrainingError(f"--clip-share {args.clip_share}: expected a share strictly between 0 and 1")
    k_min, k_max = BRIDGE_K_RANGE if widowx else SUBGOAL_K_RANGE
    args = replace(args, k_min=k_min if args.k_min is None else args.k_min,
                   k_max=k_max if args.k_max is None else args.k_max)
    if not 0 <= args.k_min < args.k_max:
        raise TrainingError(f"--k-min {args.k_min} / --k-max {args.k_max}: need 0 <= k_min < k_max")
    return args.with_preset(TRAIN_PRESETS[args.config])


def make_pairs(data: str | os.PathLike, split: str, k_range: tuple[int, int], image_size: int, progress: bool,
               pack_images: bool):
    """The subgoal pairs of one split: CALVIN's labelled windows, or a WidowX collection's trajectories."""
    if is_widowx_data(data):
        return bridge_dataset(data, split, actions=False, goal_range=k_range, image_size=image_size,
                              progress=progress, pack_images=pack_images)
    return subgoal_pairs(data, split, k_range, image_size=image_size, progress=progress, pack_images=pack_images)


class Mixture(torch.utils.data.Dataset):
    """Robot pairs and clip pairs in one dataset: each ``(index, seed)`` draws its source from
    ``seed`` (the clips with probability ``clip_share``) and its pair uniformly within it, so a
    batch stays a function of (seed, step) alone."""

    def __init__(self, robot, clips, clip_share: float):
        self.robot, self.clips, self.clip_share = robot, clips, clip_share
        self.ds = robot.ds  # what the checkpoints' data fingerprint and the text encoder read

    def __len__(self) -> int:
        return len(self.robot) + len(self.clips)

    def __getitem__(self, index: int | tuple[int, int]):
        _, seed = index if isinstance(index, tuple) else (index, int(torch.randint(2**62, ())))
        rng = np.random.default_rng([seed, 11])
        part = self.clips if rng.random() < self.clip_share else self.robot
        return part[(int(rng.integers(len(part))), seed)]


def main(args: TrainArgs) -> Path:
    """Train (or, with ``resume``, continue training) and return the final model directory."""
    args = resolve(args)
    config = named_config(args.config)
    preset = TRAIN_PRESETS[args.config]
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    accelerator = make_accelerator(args.device, args.mixed_precision)
    device = accelerator.device

    # -- the model first: a bad --init fails before the run directory is touched ---------------
    torch.manual_seed(args.seed)
    model = SubgoalModel.from_config(config, init=args.init)
    model.null_text()  # the empty prompt's embedding, encoded once up front

    # -- the run directory: new, or resumed with the same settings --------------------------------
    run = {"args": args.identity(), "model_config": config.to_dict()}
    latest = open_run_dir(out, run, args.resume, accelerator)

    # -- data ----------------------------------------------------------------------------------------
    k_range = (args.k_min, args.k_max)
    progress = args.progress and accelerator.is_main_process
    has_validation = (Path(args.data) / "validation").is_dir()
    with accelerator.main_process_first():  # it builds the packed caches; the others then read them
        pairs = lambda data, split: make_pairs(data, split, k_range, config.image_size, progress,  # noqa: E731
                                               args.pack_images)
        dataset = pairs(args.data, "training")
        val_dataset = pairs(args.data, "validation") if has_validation else None
        clips = pairs(args.clips, "training") if args.clips else None
    # What the checkpoints came from: this process's data and code (a resumed run records its own),
    # and the training sentences per task, which the susie agent's grounding option maps new
    # phrasings onto.
    source = {"data_fingerprint": dataset.ds.fingerprint(), "git": git_revision(),
              "instructions": training_sentences(dataset.ds)}
    for part in (dataset, clips):
        if part is not None and not len(part):
            raise DatasetError(f"{part.ds.dir}: no language-labelled frames to train on")
    instructions = {ann.instruction for part in (dataset, clips) if part is not None for ann in part.ds.annotations}
    model.text(sorted(instructions))  # every instruction encoded once
    if clips is not None:
        source["clips_fingerprint"] = clips.ds.fingerprint()
        dataset = Mixture(dataset, clips, args.clip_share)

    # -- optimiser, EMA ------------------------------------------------------------------------------
    from diffusers.optimization import get_scheduler
    from diffusers.training_utils import EMAModel

    unet = model.unet
    optimizer = torch.optim.AdamW(unet.parameters(), lr=preset["learning_rate"], weight_decay=WEIGHT_DECAY)
    lr_schedule = get_scheduler("constant_with_warmup", optimizer, num_warmup_steps=preset["warmup_steps"])
    ema = EMAModel(unet.parameters(), decay=EMA_DECAY)
    start_step = 0
    if latest is not None:
        start_step = load_training_state(checkpoints / latest / "training_state", unet, optimizer, lr_schedule, ema)
        truncate_metrics(out / METRICS_FILE, start_step)
    model.to(device)
    ema.to(device)

    # The training call goes through `wrapped`: compiled and, with several processes, DDP-wrapped.
    wrapped, optimizer, loader, lr_schedule = prepare_training(accelerator, model, optimizer, lr_schedule, dataset,
                                                               args, start_step)

    # -- the loop (only the UNet trains) -------------------------------------------------------------
    def checkpoint(step: int) -> None:
        meta = checkpoint_meta(step, "subgoal", args, source)
        save_checkpoint(checkpoints, step, model, unet, optimizer, lr_schedule, ema, meta)
        plot_loss_curve(out / METRICS_FILE, out / "loss.png", title=f"subgoal model ({args.config})")
        if args.samples:
            _sample_picture(model, ema, val_dataset or getattr(dataset, "robot", dataset), out / SAMPLE_PICTURE, step)

    log = TrainingLog(out, f"train subgoal ({args.config})", args.steps, start_step, args.log_every,
                      args.checkpoint_minutes, accelerator, progress, keep_every=args.keep_every)
    return train_loop(loader, log, accelerator=accelerator, wrapped=wrapped, trained=unet, optimizer=optimizer,
                      lr_schedule=lr_schedule, ema=ema, seed=args.seed, start_step=start_step, checkpoints=checkpoints,
                      validate=lambda: validation_loss(model, ema, val_dataset, args.batch_size, args.seed,
                                                       args.val_batches, device, ema_module=unet),
                      checkpoint=checkpoint, grad_clip=GRAD_CLIP)


@torch.no_grad()
def _sample_picture(model: SubgoalModel, ema, dataset: CalvinTrainingDataset, path: Path, step: int) -> None:
    """Fixed pairs spread over ``dataset``: (now | the EMA model's subgoal | k steps later)."""
    picks = np.linspace(0, len(dataset) - 1, SAMPLE_PAIRS).round().astype(int)
    samples = [dataset[(int(i), 0)] for i in picks]
    now = torch.stack([s["rgb_static"] for s in samples])
    with ema_weights(model.unet, ema):
        generated = model.sample(now, [s["instruction"] for s in samples],
                                 [torch.Generator().manual_seed(k) for k in range(len(samples))]).cpu()
    hwc = lambda x: x.permute(1, 2, 0).numpy()  # noqa: E731
    rows = [[hwc(s["rgb_static"]), hwc(g), hwc(s["goal_rgb_static"])] for s, g in zip(samples, generated)]
    labels = [[s["instruction"], "subgoal", f"+{int(s['goal_offset'])} steps"] for s in samples]
    write_png(path, labelled_grid(rows, 160, labels, header=f"step {step}: now | generated | true"))


if __name__ == "__main__":  # accelerate launch -m susie_bench.training.subgoal ...
    parser = argparse.ArgumentParser(prog="python -m susie_bench.training.subgoal")
    add_arguments(parser, TrainArgs)
    try:
        print(main(from_namespace(TrainArgs, parser.parse_args())))
    except (TrainingError, DatasetError, CheckpointError) as e:
        sys.exit(f"error: {e}")
