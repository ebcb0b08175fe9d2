"""Train UniPi's two models on play data in CALVIN's layout: the video model (on the
language-labelled windows) and the inverse dynamics model (on every frame, labelled or not).

    susie-bench train video --data data/abc_d --config cpu --out runs/video-cpu
    susie-bench train inverse-dynamics --data data/abc_d --config cpu --out runs/inverse-dynamics-cpu
    accelerate launch -m susie_bench.training.unipi video --data ... --config paper --out ...

One run, top to bottom, in :func:`main`, with the habits of :mod:`susie_bench.training.policy`:
batches that are a function of (seed, step) alone, so ``--resume`` from the last checkpoint ends
with the weights of an uninterrupted run; atomic checkpoints ``OUT/checkpoints/<step>/{model,
training_state}`` every ``--checkpoint-minutes`` and at the end, and ``LATEST``; a refusal to
resume with other settings; ``metrics.csv`` and ``loss.png`` with the EMA model's validation
loss; Accelerate for one CPU, one GPU (bf16 autocast) or several processes. Each video-model
checkpoint also draws ``OUT/samples.png`` (unless ``--no-samples``): fixed validation clips,
true above generated.

Optimisers: the video model as the subgoal model (AdamW, weight decay 0.01, gradient clipping
at 1.0, EMA decay 0.999), the inverse dynamics model as the policies (Adam 3e-4, EMA 0.998);
constant learning rate after a linear warmup. The EMA weights are saved as the model.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from susie_bench.data.calvin_dataset import DatasetError
from susie_bench.data.images import labelled_grid, write_png
from susie_bench.data.bridge_dataset import action_convention, is_widowx_data
from susie_bench.data.torch_dataset import CalvinTrainingDataset, VideoClips, transition_pairs
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.models.inverse_dynamics import InverseDynamicsModel
from susie_bench.models.inverse_dynamics import named_config as inverse_dynamics_config
from susie_bench.models.video import VideoModel
from susie_bench.models.video import named_config as video_config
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
    truncate_metrics,
    validation_loss,
)
from susie_bench.training.options import UNIPI_CONFIG_NAMES, UNIPI_KINDS, UniPiOptions, add_arguments, from_namespace

# The trainer's settings per model and named config (the architectures are in
# models.video.config and models.inverse_dynamics.config). The spec gives no UniPi training
# recipe; paper: the subgoal model's (video) and the policies' (inverse dynamics) at GPU scale.
# cpu, video: batch 16, 5k steps (80k clips, about 0.7 passes over the ABC set's labelled
# frames): the shipped run's mean 2.3 s a step on one machine and 3.7 s on a slower one make it
# 3.2-5.1 h on 2 cores, about the 4 h aim (7k was planned from an estimated 1.3-2 s a step). cpu, inverse
# dynamics: 20k steps of 64 (1.3M pairs, ~4 passes over the ABC set's 300k frames); its full
# step ran at 460 samples/s on 1 thread of the 2 loaded cores (benchmarks/unipi_throughput.py),
# so ~45 min.
TRAIN_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "video": {
        "paper": dict(batch_size=64, steps=100_000, warmup_steps=1000, learning_rate=1e-4),
        "cpu": dict(batch_size=16, steps=5_000, warmup_steps=500, learning_rate=2e-4),
        "tiny": dict(batch_size=2, steps=20, warmup_steps=2, learning_rate=1e-3),
    },
    "inverse-dynamics": {
        "paper": dict(batch_size=256, steps=100_000, warmup_steps=2000, learning_rate=3e-4),
        "cpu": dict(batch_size=64, steps=20_000, warmup_steps=500, learning_rate=3e-4),
        "tiny": dict(batch_size=8, steps=20, warmup_steps=2, learning_rate=1e-3),
    },
}
OPTIMISERS = {"video": dict(weight_decay=0.01, grad_clip=1.0, ema_decay=0.999),
              "inverse-dynamics": dict(weight_decay=0.0, grad_clip=None, ema_decay=0.998)}
SAMPLE_PICTURE, SAMPLE_CLIPS = "samples.png", 3
assert sorted(TRAIN_PRESETS) == sorted(UNIPI_KINDS) == sorted(OPTIMISERS)
assert all(sorted(presets) == sorted(UNIPI_CONFIG_NAMES) for presets in TRAIN_PRESETS.values())


# The trainer's settings, which are its command line (``--batch-size`` is ``batch_size``).
TrainArgs = UniPiOptions


def resolve(args: TrainArgs) -> TrainArgs:
    """``args`` checked, with the config's steps and batch size where they are not given."""
    if args.kind not in TRAIN_PRESETS:
        raise TrainingError(f"unknown UniPi model {args.kind!r}; expected one of {sorted(TRAIN_PRESETS)}")
    if args.config not in TRAIN_PRESETS[args.kind]:
        raise TrainingError(f"unknown config {args.config!r}; expected one of {sorted(TRAIN_PRESETS[args.kind])}")
    return args.with_preset(TRAIN_PRESETS[args.kind][args.config])


def make_model(kind: str, config_name: str, data: str) -> VideoModel | InverseDynamicsModel:
    """The model for ``kind``; the inverse dynamics model takes the data's action convention
    (bridge-like data: BridgeData's actions; video clips have none and are refused)."""
    if kind == "video":
        return VideoModel(video_config(config_name))
    return InverseDynamicsModel(inverse_dynamics_config(config_name, action_convention=action_convention(data)))


def make_dataset(kind: str, data: str, split: str, model: VideoModel | InverseDynamicsModel,
                 progress: bool = False, pack_images: bool = True) -> CalvinTrainingDataset:
    """The samples: clips of labelled windows (video) or consecutive frames with their action
    (inverse dynamics); on WidowX data each trajectory is a window, its actions BridgeData's."""
    options = dict(image_size=model.config.image_size, progress=progress, pack_images=pack_images)
    if is_widowx_data(data, split):  # the video model needs no actions or states: clips serve too
        options |= dict(action_key=None, state_key=None) if kind == "video" else dict(action_key="actions")
    if kind == "video":
        return VideoClips(data, split, frames=model.config.frames, **options)
    return transition_pairs(data, split, **options)


def main(args: TrainArgs) -> Path:
    """Train (or, with ``resume``, continue training) and return the final model directory."""
    args = resolve(args)
    preset, optimiser = TRAIN_PRESETS[args.kind][args.config], OPTIMISERS[args.kind]
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    accelerator = make_accelerator(args.device, args.mixed_precision)
    device = accelerator.device

    torch.manual_seed(args.seed)
    model = make_model(args.kind, args.config, args.data)  # the module itself: EMA, checkpoints and validation use it

    # -- the run directory: new, or resumed with the same settings --------------------------------
    run = {"args": args.identity(), "model_config": model.config.to_dict()}
    latest = open_run_dir(out, run, args.resume, accelerator)

    # -- data ----------------------------------------------------------------------------------------
    progress = args.progress and accelerator.is_main_process
    has_validation = (Path(args.data) / "validation").is_dir()
    with accelerator.main_process_first():  # it builds the packed caches; the others then read them
        dataset = make_dataset(args.kind, args.data, "training", model, progress, args.pack_images)
        val_dataset = (make_dataset(args.kind, args.data, "validation", model, progress, args.pack_images)
                       if has_validation else None)
    if not len(dataset):
        raise DatasetError(f"{dataset.ds.dir}: no frames to train on")
    # What the checkpoints came from: this process's data and code (a resumed run records its own).
    source = {"data_fingerprint": dataset.ds.fingerprint(), "git": git_revision()}
    if getattr(model.config, "action_convention", "calvin") == "bridge" and latest is None:
        model.set_action_statistics(*dataset.action_statistics())  # a resumed run loads them with its weights

    # -- optimiser, EMA ------------------------------------------------------------------------------
    from diffusers.optimization import get_scheduler
    from diffusers.training_utils import EMAModel

    optimizer = torch.optim.AdamW(model.parameters(), lr=preset["learning_rate"], weight_decay=optimiser["weight_decay"])
    lr_schedule = get_scheduler("constant_with_warmup", optimizer, num_warmup_steps=preset["warmup_steps"])
    ema = EMAModel(model.parameters(), decay=optimiser["ema_decay"])
    start_step = 0
    if latest is not None:
        start_step = load_training_state(checkpoints / latest / "training_state", model, optimizer, lr_schedule, ema)
        truncate_metrics(out / METRICS_FILE, start_step)
    model.to(device)
    ema.to(device)

    # The training call goes through `wrapped`: compiled and, with several processes, DDP-wrapped.
    wrapped, optimizer, loader, lr_schedule = prepare_training(accelerator, model, optimizer, lr_schedule, dataset,
                                                               args, start_step)

    # -- the loop ------------------------------------------------------------------------------------
    def checkpoint(step: int) -> None:
        meta = checkpoint_meta(step, args.kind, args, source)
        save_checkpoint(checkpoints, step, model, model, optimizer, lr_schedule, ema, meta)
        plot_loss_curve(out / METRICS_FILE, out / "loss.png", title=f"{args.kind} ({args.config})")
        if args.kind == "video" and args.samples:
            _sample_picture(model, ema, val_dataset or dataset, out / SAMPLE_PICTURE, step)

    log = TrainingLog(out, f"train {args.kind} ({args.config})", args.steps, start_step, args.log_every,
                      args.checkpoint_minutes, accelerator, progress, keep_every=args.keep_every)
    return train_loop(loader, log, accelerator=accelerator, wrapped=wrapped, trained=model, optimizer=optimizer,
                      lr_schedule=lr_schedule, ema=ema, seed=args.seed, start_step=start_step, checkpoints=checkpoints,
                      validate=lambda: validation_loss(model, ema, val_dataset, args.batch_size, args.seed,
                                                       args.val_batches, device),
                      checkpoint=checkpoint, grad_clip=optimiser["grad_clip"])


@torch.no_grad()
def _sample_picture(model: VideoModel, ema, dataset: VideoClips, path: Path, step: int) -> None:
    """Fixed clips spread over ``dataset``, each as two rows: the true frames, then the EMA
    model's clip generated from the first of them."""
    picks = np.linspace(0, len(dataset) - 1, SAMPLE_CLIPS).round().astype(int)
    samples = [dataset[(int(i), 0)] for i in picks]
    now = torch.stack([s["video"][0] for s in samples]).to(model.device)
    lang_emb = torch.stack([s["lang_emb"] for s in samples])
    with ema_weights(model, ema):
        generated = model.sample(now, lang_emb, [torch.Generator().manual_seed(k) for k in range(len(samples))]).cpu()
    hwc = lambda clip: [frame.permute(1, 2, 0).numpy() for frame in clip]  # noqa: E731
    rows, labels = [], []
    for sample, clip in zip(samples, generated):
        rows += [hwc(sample["video"]), hwc(clip)]
        labels += [[sample["instruction"]] + [f"true t+{k}" for k in range(1, len(clip))],
                   ["generated"] + [f"t+{k}" for k in range(1, len(clip))]]
    write_png(path, labelled_grid(rows, 96, labels, header=f"step {step}: true | generated, per clip"))


if __name__ == "__main__":  # accelerate launch -m susie_bench.training.unipi KIND ...
    parser = argparse.ArgumentParser(prog="python -m susie_bench.training.unipi")
    add_arguments(parser, TrainArgs)
    try:
        print(main(from_namespace(TrainArgs, parser.parse_args())))
    except (TrainingError, DatasetError, CheckpointError) as e:
        sys.exit(f"error: {e}")
