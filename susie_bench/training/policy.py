"""Train a diffusion policy (LCBC, GCBC, Oracle GCBC or MOO) on play data in CALVIN's layout.

    susie-bench train lcbc --data data/abc_d --config cpu --out runs/lcbc
    accelerate launch --multi_gpu --num_processes 8 -m susie_bench.training.policy lcbc --data ... --config paper
    torchrun --nproc_per_node 2 -m susie_bench.training.policy lcbc ...   # several CPU processes (gloo)

One run, top to bottom, in :func:`main`; its optimiser loop is the one every trainer shares
(:func:`susie_bench.training.common.train_loop`). What makes it trustworthy:

- **Exact resume.** Every batch is a function of (seed, step) alone: the sampler draws step
  ``s``'s indices and goal offsets from ``SeedSequence([seed, s])``, and augmentation, diffusion
  noise and dropout come from generators seeded the same way. A killed run continued with
  ``--resume`` from its last checkpoint ends with the same weights as one never interrupted.
- **Atomic checkpoints** every ``--checkpoint-minutes`` and at the end:
  ``OUT/checkpoints/<step>/model/`` (EMA weights, config.json, meta.json with the data's
  fingerprint, step, git revision and command) and ``.../training_state/`` (raw weights, EMA,
  optimiser, scheduler); ``OUT/checkpoints/LATEST`` names the newest. A changed setting refuses
  to resume.
- **Metrics** in ``OUT/metrics.csv`` (step, loss, learning rate, samples/s) and a loss curve in
  ``OUT/loss.png``, with the validation loss (the EMA model on fixed validation batches, from
  the data's ``validation`` split when it has one).
- **Scale-out** through Accelerate: the same code runs on one CPU, one GPU (bf16 autocast) or,
  started with ``accelerate launch`` (``torchrun`` on CPUs), several GPUs or nodes, each
  process taking its share of every step's batch (DDP averages the gradients).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from susie_bench.data.bridge_dataset import action_convention, bridge_dataset
from susie_bench.data.calvin_dataset import DatasetError
from susie_bench.data.moo import MooTrainingDataset
from susie_bench.data.torch_dataset import CalvinTrainingDataset
from susie_bench.envs.widowx.env import ROBOT_OBS_SIZE as WIDOWX_ROBOT_OBS_SIZE
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.models import diffusion_policy
from susie_bench.models.diffusion_policy import DiffusionPolicy, DiffusionPolicyConfig, named_config
from susie_bench.provenance import git_revision
from susie_bench.training.common import (
    KEEP_CHECKPOINTS,
    LATEST_FILE,
    METRICS_FILE,
    RUN_FILE,
    StepBatchSampler,
    TrainingError,
    TrainingLog,
    checkpoint_meta,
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
from susie_bench.training.options import (
    ACTION_HEADS,
    CONFIG_NAMES,
    LR_SCHEDULE_NAMES,
    POLICY_KINDS,
    PolicyOptions,
    add_arguments,
    from_namespace,
)


@dataclass(frozen=True)
class PolicyKind:
    """What a kind of policy conditions on, and the samples it learns from (the spec's
    relabelling: goals [0, 24] steps ahead for the policy SuSIE drives, up to 70 for Oracle
    GCBC, as in SuSIE's CALVIN code; labelled windows only for the language-conditioned ones).
    On bridge-like data the goals are drawn from ``bridge_goal_range``: [0, k_max + 4) with
    Bridge's k_max 14 (CALVIN's 21 gives the 25 above), and Oracle GCBC's up to the
    trajectory's end (the WidowX trials' 120 steps bound every trajectory)."""

    conditioning: str
    labelled_only: bool
    goal_range: tuple[int, int] = (0, 25)
    bridge_goal_range: tuple[int, int] = (0, 18)


KINDS = {
    "lcbc": PolicyKind("language", labelled_only=True),
    "gcbc": PolicyKind("goal", labelled_only=False, goal_range=(0, 25), bridge_goal_range=(0, 18)),
    "oracle-gcbc": PolicyKind("goal", labelled_only=False, goal_range=(0, 71), bridge_goal_range=(0, 121)),
    "moo": PolicyKind("language_mask", labelled_only=True),
}

# The trainer's settings per named config (the architecture is in models.diffusion_policy.config).
# paper: the spec's batch 256, Adam 3e-4, 2000 warmup steps. cpu: batch 64 and 500 warmup
# steps; measured on 2 cores (benchmarks/policy_throughput.py, torch 2.13): 170 samples/s for
# LCBC, 200 for the goal-conditioned policies, so 20k steps (1.3M samples, ~11 passes over the
# ABC set's labelled frames) take about 2 hours (3 with two runs side by side, a core each).
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(batch_size=256, steps=100_000, warmup_steps=2000),
    "cpu": dict(batch_size=64, steps=20_000, warmup_steps=500),
    "tiny": dict(batch_size=8, steps=200, warmup_steps=10),
}
LEARNING_RATE = 3e-4
# --lr-schedule -> diffusers' get_scheduler name (both with the config's warmup).
LR_SCHEDULES = {"constant": "constant_with_warmup", "cosine": "cosine"}
EMA_DECAY = 0.998  # the spec's Polyak step 0.002
assert sorted(KINDS) == sorted(POLICY_KINDS) and sorted(TRAIN_PRESETS) == sorted(CONFIG_NAMES)
assert sorted(LR_SCHEDULES) == sorted(LR_SCHEDULE_NAMES) and ACTION_HEADS == diffusion_policy.ACTION_HEADS
__all__ = ["KEEP_CHECKPOINTS", "LATEST_FILE", "METRICS_FILE", "RUN_FILE", "StepBatchSampler", "TrainArgs",
           "TrainingError", "main", "resolve"]


# The trainer's settings, which are its command line (``--batch-size`` is ``batch_size``).
TrainArgs = PolicyOptions


def resolve(args: TrainArgs) -> TrainArgs:
    """``args`` checked, with the config's steps and batch size where they are not given."""
    if args.kind not in KINDS:
        raise TrainingError(f"unknown policy kind {args.kind!r}; expected one of {sorted(KINDS)}")
    if args.config not in TRAIN_PRESETS:
        raise TrainingError(f"unknown config {args.config!r}; expected one of {sorted(TRAIN_PRESETS)}")
    if args.lr_schedule not in LR_SCHEDULES:
        raise TrainingError(f"unknown learning-rate schedule {args.lr_schedule!r}; "
                            f"expected one of {sorted(LR_SCHEDULES)}")
    config = policy_config(args)
    if args.paraphrases and not config.uses_language:
        raise TrainingError("--paraphrases draws instructions: only the language-conditioned policies (lcbc, moo) "
                            "read them")
    return args.with_preset(TRAIN_PRESETS[args.config])


def policy_config(args: TrainArgs) -> DiffusionPolicyConfig:
    """The named config for the kind, with the command line's architecture options, and the
    data's action convention: bridge-like data selects BridgeData's actions and the WidowX state."""
    kind = KINDS[args.kind]
    overrides = args.config_overrides()
    if action_convention(args.data) == "bridge":
        overrides = {"action_convention": "bridge", "state_dim": WIDOWX_ROBOT_OBS_SIZE, **overrides}
    try:
        return named_config(args.config, kind.conditioning, **overrides)
    except ValueError as e:
        raise TrainingError(str(e)) from None


def make_dataset(data: str | os.PathLike, split: str, kind: PolicyKind, config: DiffusionPolicyConfig,
                 paraphrases: bool = False, progress: bool = False,
                 pack_images: bool = True) -> CalvinTrainingDataset | MooTrainingDataset:
    options = dict(action_chunk=config.horizon, labelled_only=kind.labelled_only, image_keys=("rgb_static",),
                   goal_keys=("rgb_static",) if config.uses_goal else (), image_size=config.image_size,
                   paraphrases=paraphrases, progress=progress, pack_images=pack_images)
    if config.action_convention == "bridge":  # BridgeData's "actions", the WidowX robot_obs
        dataset = bridge_dataset(data, split, goal_range=kind.bridge_goal_range, **options)
    else:
        dataset = CalvinTrainingDataset(data, split, goal_range=kind.goal_range, **options)
    if config.conditioning != "language_mask":
        return dataset
    from susie_bench.text_encoder import embed

    if config.action_convention == "bridge":  # a trajectory's objects in its first frame
        from susie_bench.data.widowx_boxes import build_trajectory_boxes
        boxes = build_trajectory_boxes(dataset.ds, progress=progress)
    else:  # every window's entities in every frame, from CALVIN's segmentation
        from susie_bench.data.boxes import build_boxes
        boxes = build_boxes(dataset.ds, progress=progress)
    return MooTrainingDataset(dataset, boxes, config.image_size, embed)


def main(args: TrainArgs) -> Path:
    """Train (or, with ``resume``, continue training) and return the final model directory."""
    args = resolve(args)
    kind = KINDS[args.kind]
    config = policy_config(args)
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    accelerator = make_accelerator(args.device, args.mixed_precision)
    device = accelerator.device
    # The policy to start from, checked before the run directory is made.
    init = load_init(args.init_from, config) if args.init_from else None

    # -- the run directory: new, or resumed with the same settings --------------------------------
    run = {"args": args.identity(), "model_config": config.to_dict()}
    latest = open_run_dir(out, run, args.resume, accelerator)

    # -- data ----------------------------------------------------------------------------------------
    progress = args.progress and accelerator.is_main_process
    has_validation = (Path(args.data) / "validation").is_dir()
    with accelerator.main_process_first():  # it builds the packed caches; the others then read them
        dataset = make_dataset(args.data, "training", kind, config, args.paraphrases, progress, args.pack_images)
        val_dataset = (make_dataset(args.data, "validation", kind, config, args.paraphrases, progress,
                                    args.pack_images) if has_validation else None)
    # What the checkpoints came from: this process's data and code (a resumed run records its own);
    # a language policy also records its training sentences per task, which the agents' grounding
    # option maps new phrasings onto.
    source = {"data_fingerprint": dataset.ds.fingerprint(), "git": git_revision()}
    if config.uses_language:
        source["instructions"] = training_sentences(dataset.ds)

    # -- model, EMA, optimiser -----------------------------------------------------------------------
    from diffusers.optimization import get_scheduler
    from diffusers.training_utils import EMAModel

    torch.manual_seed(args.seed)
    policy = DiffusionPolicy(config)  # the module itself: EMA, checkpoints and validation use it
    if init is not None:  # its weights, state statistics included (the weights learned them)
        weights, source["init_from"] = init
        policy.load_state_dict(weights)
    else:  # a resumed run loads the same statistics with its weights
        if config.predicts_state:
            policy.set_state_statistics(*dataset.state_statistics())
        if config.standardises_actions:
            policy.set_action_statistics(*dataset.action_statistics())
    optimizer = torch.optim.Adam(policy.parameters(), lr=LEARNING_RATE)
    lr_schedule = get_scheduler(LR_SCHEDULES[args.lr_schedule], optimizer, num_training_steps=args.steps,
                                num_warmup_steps=TRAIN_PRESETS[args.config]["warmup_steps"])
    ema = EMAModel(policy.parameters(), decay=EMA_DECAY)
    start_step = 0
    if latest is not None:
        start_step = load_training_state(checkpoints / latest / "training_state", policy, optimizer, lr_schedule, ema)
        truncate_metrics(out / METRICS_FILE, start_step)
    ema.to(device)

    # The training call goes through `wrapped`: compiled and, with several processes, DDP-wrapped.
    wrapped, optimizer, loader, lr_schedule = prepare_training(accelerator, policy, optimizer, lr_schedule, dataset,
                                                               args, start_step)

    # -- the loop ------------------------------------------------------------------------------------
    def checkpoint(step: int) -> None:
        meta = checkpoint_meta(step, args.kind, args, source)
        save_checkpoint(checkpoints, step, policy, policy, optimizer, lr_schedule, ema, meta)
        plot_loss_curve(out / METRICS_FILE, out / "loss.png", title=f"{args.kind} ({args.config})")

    log = TrainingLog(out, f"train {args.kind} ({args.config})", args.steps, start_step, args.log_every,
                      args.checkpoint_minutes, accelerator, progress, keep_every=args.keep_every)
    return train_loop(loader, log, accelerator=accelerator, wrapped=wrapped, trained=policy, optimizer=optimizer,
                      lr_schedule=lr_schedule, ema=ema, seed=args.seed, start_step=start_step, checkpoints=checkpoints,
                      validate=lambda: validation_loss(policy, ema, val_dataset, args.batch_size, args.seed,
                                                       args.val_batches, device),
                      checkpoint=checkpoint)


def load_init(path: str | os.PathLike,
              config: DiffusionPolicyConfig) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The weights of the model directory ``path``, which must hold a policy of ``config``, and
    what the new checkpoints record of it: its path, step, data fingerprint, git revision and
    command."""
    trained = DiffusionPolicy.from_pretrained(path)
    if trained.config != config:
        ours, theirs = config.to_dict(), trained.config.to_dict()
        differ = ", ".join(f"{k} {theirs[k]!r} (this run: {ours[k]!r})" for k in ours if ours[k] != theirs[k])
        raise TrainingError(f"{Path(path) / 'config.json'}: --init-from needs a policy of this run's config; "
                            f"this one differs in {differ}")
    keep = ("step", "data_fingerprint", "git", "command")
    record = {"path": str(Path(path).resolve())} | {k: trained.meta[k] for k in keep if k in trained.meta}
    return trained.state_dict(), record


if __name__ == "__main__":  # accelerate launch -m susie_bench.training.policy ...
    parser = argparse.ArgumentParser(prog="python -m susie_bench.training.policy")
    add_arguments(parser, TrainArgs)
    try:
        print(main(from_namespace(TrainArgs, parser.parse_args())))
    except (TrainingError, DatasetError, CheckpointError) as e:
        sys.exit(f"error: {e}")
