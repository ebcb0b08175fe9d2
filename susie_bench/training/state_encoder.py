"""Train the state encoder (:mod:`susie_bench.models.state_encoder`) on every frame of play data
in CALVIN's layout, labelled or not: both cameras in, the simulator's standardised state out.

    susie-bench train state-encoder --data data/abc_d --config cpu --out runs/state-encoder
    susie-bench train state-encoder --data data/abc_d --config cpu --out runs/state-encoder --resume

The loop is the one every trainer shares (:func:`susie_bench.training.common.train_loop`), with
its habits: batches that are a function of (seed, step) (the random shifts come from the step's
generator), exact ``--resume``, atomic checkpoints every ``--checkpoint-minutes`` under
``OUT/checkpoints/<step>/{model,training_state}``, a refusal to resume with other settings,
``metrics.csv`` (the validation loss of the EMA weights on ``DATA/validation``) and
``loss.png``. At every checkpoint the EMA model's R^2 per state group on the validation frames
(arm xyz, gripper width, door and drawer, block xyz, ...) is printed, appended to ``r2.csv``
and recorded in the checkpoint's ``meta.json`` under ``validation_r2``.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.models.state_encoder import StateEncoder, StateEncoderConfig, named_config, state_targets, target_groups
from susie_bench.provenance import git_revision
from susie_bench.training.common import (
    LATEST_FILE,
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
)
from susie_bench.training.feature_cache import packed_frames, resized
from susie_bench.training.options import STATE_ENCODER_CONFIG_NAMES, StateEncoderOptions, add_arguments, from_namespace

# The trainer's settings per named config (the architecture is in models.state_encoder.config).
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(batch_size=256, steps=100_000, warmup_steps=2000),
    "cpu": dict(batch_size=64, steps=30_000, warmup_steps=500),
    "tiny": dict(batch_size=8, steps=200, warmup_steps=10),
}
LEARNING_RATE = 3e-4
EMA_DECAY = 0.998
R2_FILE = "r2.csv"
VALIDATION_FRAMES = 2048  # at most, evenly spread over the validation split
assert sorted(TRAIN_PRESETS) == sorted(STATE_ENCODER_CONFIG_NAMES)

TrainArgs = StateEncoderOptions


class StateFrames(Dataset):
    """Every frame of a split: ``rgb_static`` and ``rgb_gripper`` (uint8 (3, S, S), at the
    encoder's sizes), ``robot_obs``, ``scene_obs``, read from the packed frames. An index may
    be ``(index, seed)`` (the step sampler's; nothing here is random)."""

    def __init__(self, data: str | os.PathLike, split: str, config: StateEncoderConfig,
                 pack_dir: str | os.PathLike | None = None, progress: bool = False, pack_images: bool = True):
        self.ds = CalvinDataset(data, split)
        self.packed = packed_frames(self.ds, pack_dir, progress=progress, pack_images=pack_images)
        self.ids = self.ds.frame_ids.astype(np.int64)
        self.static_size, self.gripper_size = config.static_size, config.gripper_size

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, Any]:
        index = index[0] if isinstance(index, tuple) else index
        row = self.packed.read(("rgb_static", "rgb_gripper", "robot_obs", "scene_obs"), self.ids[index:index + 1])
        return {"rgb_static": resized(row["rgb_static"], self.static_size)[0],
                "rgb_gripper": resized(row["rgb_gripper"], self.gripper_size)[0],
                "robot_obs": torch.from_numpy(row["robot_obs"][0].astype(np.float32)),
                "scene_obs": torch.from_numpy(row["scene_obs"][0].astype(np.float32)),
                "instruction": ""}

    def target_statistics(self, angles: str) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the targets over every frame of the split."""
        targets = state_targets(self.packed.get("robot_obs", self.ids), self.packed.get("scene_obs", self.ids), angles)
        return targets.mean(0), targets.std(0)


def resolve(args: TrainArgs) -> TrainArgs:
    if args.config not in TRAIN_PRESETS:
        raise TrainingError(f"unknown config {args.config!r}; expected one of {sorted(TRAIN_PRESETS)}")
    return args.with_preset(TRAIN_PRESETS[args.config])


def model_config(args: TrainArgs) -> StateEncoderConfig:
    """The named config with the command line's overrides (the statistics come later)."""
    overrides = {k: v for k, v in (("angles", args.angles), ("trunk", args.trunk), ("static_size", args.static_size))
                 if v is not None}
    try:
        return named_config(args.config, **overrides)
    except ValueError as e:
        raise TrainingError(str(e)) from None


def r_squared(predicted: np.ndarray, truth: np.ndarray, config: StateEncoderConfig) -> dict[str, float]:
    """R^2 per state group against the training split's variance: 1 - the group's squared error
    / (frames x the training split's variance), pooled over the group's columns. (Against
    the validation frames' own variance a group that hardly moves there, such as a drawer
    left shut in a 1000-frame split, would give a meaningless ratio.)"""
    std = np.asarray(config.target_std if config.target_std is not None else np.ones(config.target_dim))
    out = {}
    for name, cols in target_groups(config.angles).items():
        error = float(np.square(predicted[:, cols] - truth[:, cols]).sum())
        spread = float(len(truth) * np.square(std[cols]).sum())  # the training split's variance
        out[name] = 1.0 - error / spread
    return out


def evaluate_state(model: StateEncoder, dataset: StateFrames | None, batch_size: int,
                   device) -> tuple[float | str, dict[str, float]]:
    """The model's loss (no augmentation) and R^2 per state group, from both cameras and (with
    a static-only head: ``static/`` groups) from the static camera alone, on up to
    ``VALIDATION_FRAMES`` frames of ``dataset`` evenly spread; ("", {}) without one."""
    if dataset is None or not len(dataset):
        return "", {}
    rows = np.unique(np.linspace(0, len(dataset) - 1, min(len(dataset), VALIDATION_FRAMES)).astype(int))
    losses, joint, static_only, truth = [], [], [], []
    with torch.no_grad():
        for start in range(0, len(rows), batch_size):
            samples = [dataset[int(i)] for i in rows[start:start + batch_size]]
            batch = {k: torch.stack([s[k] for s in samples]).to(device)
                     for k in ("rgb_static", "rgb_gripper", "robot_obs", "scene_obs")}
            loss, _ = model.compute_loss(batch, augment=False)
            losses.append(float(loss) * len(samples))
            fs, fg = model.features(batch["rgb_static"], batch["rgb_gripper"])
            joint.append(model.predict_state(fs, fg).cpu().numpy())
            if model.static_state_head is not None:
                static_only.append(model.predict_state(fs, fg, static_only=True).cpu().numpy())
            truth.append(state_targets(batch["robot_obs"], batch["scene_obs"], model.config.angles).cpu().numpy())
    truth = np.concatenate(truth)
    r2 = r_squared(np.concatenate(joint), truth, model.config)
    if static_only:
        r2 |= {f"static/{k}": v for k, v in r_squared(np.concatenate(static_only), truth, model.config).items()}
    return float(np.sum(losses) / len(rows)), r2


def append_r2(path: Path, step: int, r2: dict[str, float]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["step", *r2])
        if new:
            writer.writeheader()
        writer.writerow({"step": step, **{k: f"{v:.4f}" for k, v in r2.items()}})


def truncate_r2(path: Path, step: int) -> None:
    if not path.exists():
        return
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, [r for r in reader if int(r["step"]) <= step]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def main(args: TrainArgs) -> Path:
    """Train (or, with ``resume``, continue training) and return the final model directory."""
    args = resolve(args)
    config = model_config(args)
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    accelerator = make_accelerator(args.device, args.mixed_precision)
    device = accelerator.device

    run = {"args": args.identity(), "model_config": config.to_dict()}
    latest = open_run_dir(out, run, args.resume, accelerator)

    # -- data: every frame of the training split; the validation split for the R^2 ----------------
    progress = args.progress and accelerator.is_main_process
    has_validation = (Path(args.data) / "validation").is_dir()
    with accelerator.main_process_first():  # it builds the packed frames; the others then read them
        dataset = StateFrames(args.data, "training", config, args.pack_dir, progress, args.pack_images)
        val_dataset = StateFrames(args.data, "validation", config, args.pack_dir, progress, args.pack_images) \
            if has_validation else None
    mean, std = dataset.target_statistics(config.angles)
    config = replace(config, target_mean=tuple(mean.tolist()), target_std=tuple(np.maximum(std, 1e-6).tolist()))
    source = {"data_fingerprint": dataset.ds.fingerprint(), "git": git_revision()}

    # -- model, EMA, optimiser -----------------------------------------------------------------------
    from diffusers.optimization import get_scheduler
    from diffusers.training_utils import EMAModel

    torch.manual_seed(args.seed)
    model = StateEncoder(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=LEARNING_RATE)
    lr_schedule = get_scheduler("constant_with_warmup", optimizer, num_training_steps=args.steps,
                                num_warmup_steps=TRAIN_PRESETS[args.config]["warmup_steps"])
    ema = EMAModel(model.parameters(), decay=EMA_DECAY)
    start_step = 0
    if latest is not None:
        start_step = load_training_state(checkpoints / latest / "training_state", model, optimizer, lr_schedule, ema)
        truncate_metrics(out / METRICS_FILE, start_step)
        truncate_r2(out / R2_FILE, start_step)
    ema.to(device)
    wrapped, optimizer, loader, lr_schedule = prepare_training(accelerator, model, optimizer, lr_schedule, dataset,
                                                               args, start_step)

    # -- the loop ------------------------------------------------------------------------------------
    measured: dict[str, Any] = {}

    def validate() -> float | str:
        with ema_weights(model, ema):
            loss, measured["r2"] = evaluate_state(model, val_dataset, max(args.batch_size, 64), device)
        return loss

    def checkpoint(step: int) -> None:
        r2 = measured.pop("r2", {})
        if r2:  # before the checkpoint, as its metrics.csv row: a resumed run drops rows past its checkpoint
            from tqdm import tqdm

            append_r2(out / R2_FILE, step, r2)
            tqdm.write(f"step {step} validation R^2: " + ", ".join(f"{k} {v:.3f}" for k, v in r2.items()))
        meta = checkpoint_meta(step, "state-encoder", args, source) | {"validation_r2": r2}
        save_checkpoint(checkpoints, step, model, model, optimizer, lr_schedule, ema, meta)
        plot_loss_curve(out / METRICS_FILE, out / "loss.png", title=f"state encoder ({args.config})")

    log = TrainingLog(out, f"train state-encoder ({args.config})", args.steps, start_step, args.log_every,
                      args.checkpoint_minutes, accelerator, progress, keep_every=args.keep_every)
    return train_loop(loader, log, accelerator=accelerator, wrapped=wrapped, trained=model, optimizer=optimizer,
                      lr_schedule=lr_schedule, ema=ema, seed=args.seed, start_step=start_step, checkpoints=checkpoints,
                      validate=validate, checkpoint=checkpoint)


def encoder_model_dir(path: str | os.PathLike) -> Path:
    """A state encoder's model directory from itself or from its run directory (the newest
    checkpoint's model)."""
    path = Path(path)
    if (path / "config.json").is_file():
        return path
    latest = path / "checkpoints" / LATEST_FILE
    if latest.is_file():
        model = path / "checkpoints" / latest.read_text().strip() / "model"
        if model.is_dir():
            return model
    raise CheckpointError(f"{path}: neither a state encoder's model directory (config.json) nor its run directory "
                          f"(checkpoints/{LATEST_FILE})")


if __name__ == "__main__":  # accelerate launch -m susie_bench.training.state_encoder ...
    parser = argparse.ArgumentParser(prog="python -m susie_bench.training.state_encoder")
    add_arguments(parser, TrainArgs)
    try:
        print(main(from_namespace(TrainArgs, parser.parse_args())))
    except (TrainingError, DatasetError, CheckpointError) as e:
        sys.exit(f"error: {e}")
