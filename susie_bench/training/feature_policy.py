"""Train a policy head (:mod:`susie_bench.models.feature_policy`) on the cached features of a
frozen state encoder: LCBC, GCBC (SuSIE's low level) or Oracle GCBC.

    susie-bench train state-encoder --data data/abc_d --out runs/state-encoder
    susie-bench train feature-policy lcbc --encoder runs/state-encoder --data data/abc_d --out runs/feature-lcbc
    susie-bench train feature-policy gcbc --encoder runs/state-encoder --data data/abc_d --head gmm --out runs/feature-gcbc

The first run builds the feature caches of ``DATA/training`` and ``DATA/validation``
(:mod:`susie_bench.training.feature_cache`: every frame through the encoder once); every step
after reads features, proprioception and actions from memory, no image. The samples are the
diffusion policies' (:data:`susie_bench.training.policy.KINDS`): LCBC on the frames of the
language-labelled windows with their instruction's embedding, GCBC and Oracle GCBC on every
frame with a goal 0-24 / 0-70 steps ahead in its recording (the goal's static-camera feature).
The loop and its habits are the shared ones (:func:`susie_bench.training.common.train_loop`):
(seed, step) batches, exact ``--resume``, atomic checkpoints, ``metrics.csv`` with the EMA
weights' validation loss and ``loss.png``; each checkpoint's ``meta.json`` also records the
deterministic chunks' validation L1 and gripper accuracy (``validation_actions``) and the
encoder it read (``encoder``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.data.calvin_format import LANG_DIR, LANG_FILE
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.models.feature_policy import FeaturePolicy, FeaturePolicyConfig, named_config
from susie_bench.models.state_encoder import StateEncoder, encode_robot
from susie_bench.provenance import git_revision, model_dir_sha256
from susie_bench.training.common import (
    METRICS_FILE,
    StepBatchSampler,
    TrainingError,
    TrainingLog,
    checkpoint_meta,
    collate,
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
from susie_bench.training.feature_cache import FeatureCache, feature_cache
from susie_bench.training.options import (
    FEATURE_POLICY_CONFIG_NAMES,
    FEATURE_POLICY_KINDS,
    FeaturePolicyOptions,
    add_arguments,
    from_namespace,
)
from susie_bench.training.policy import KINDS, PolicyKind
from susie_bench.training.state_encoder import encoder_model_dir

# The trainer's settings per named config (the architecture is in models.feature_policy.config).
# cpu: batch 256; a step of the cpu head is ~0.1 s on 2 cores, so 20k steps (5M samples) take
# about an hour.
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(batch_size=1024, steps=100_000, warmup_steps=1000),
    "cpu": dict(batch_size=256, steps=20_000, warmup_steps=500),
    "tiny": dict(batch_size=8, steps=200, warmup_steps=10),
}
LEARNING_RATE = 3e-4
WEIGHT_DECAY = 1e-4
EMA_DECAY = 0.999
assert sorted(TRAIN_PRESETS) == sorted(FEATURE_POLICY_CONFIG_NAMES)
assert set(FEATURE_POLICY_KINDS) <= set(KINDS)

TrainArgs = FeaturePolicyOptions


class FeatureSamples(Dataset):
    """A policy's training samples over a feature cache: ``static``, ``gripper`` (features),
    ``robot_obs`` (raw), ``actions`` ((horizon, 7) rel_actions from the frame on, the
    recording's last repeated past its end) and ``cond`` (the instruction's embedding, or the
    goal frame's static feature). An index may be ``(index, seed)``: the goal offset (and a
    paraphrase) are then drawn from that seed, so a batch is a function of its indices."""

    def __init__(self, cache: FeatureCache, ds: CalvinDataset, kind: PolicyKind, horizon: int,
                 paraphrases: bool = False):
        if not np.array_equal(cache.frame_ids, ds.frame_ids):
            raise DatasetError(f"{cache.path}: its frames are not those of {ds.dir}")
        self.kind, self.horizon = kind, horizon
        self.static, self.gripper = torch.from_numpy(cache.static), torch.from_numpy(cache.gripper)
        self.robot_obs, self.actions = torch.from_numpy(cache.robot_obs), torch.from_numpy(cache.rel_actions)
        self.annotations = ds.annotations
        episode_end = np.empty(len(ds), dtype=np.int64)
        pos = 0
        for start, end in ds.episodes:
            episode_end[pos:pos + end - start + 1] = pos + end - start
            pos += end - start + 1
        self.episode_end = episode_end
        row_of = {int(f): k for k, f in enumerate(ds.frame_ids)}
        if kind.labelled_only:
            if not ds.annotations:
                raise DatasetError(f"{ds.dir / LANG_DIR / LANG_FILE}: no language annotations, and this policy "
                                   "needs language-labelled windows")
            rows, clip_end, ann = [], [], []
            for a, window in enumerate(ds.annotations):
                span = [row_of[f] for f in range(window.start, window.end + 1)]
                rows += span
                clip_end += [row_of[window.end]] * len(span)
                ann += [a] * len(span)
            self.rows, self.clip_end, self.annotation = (np.asarray(v, dtype=np.int64) for v in (rows, clip_end, ann))
        else:
            self.rows = np.arange(len(ds), dtype=np.int64)
            self.clip_end = episode_end
            self.annotation = np.full(len(ds), -1, dtype=np.int64)
        self.sentences: dict[str, list[int]] | None = None
        if paraphrases:
            first: dict[tuple[str, str], int] = {}
            for a, window in enumerate(ds.annotations):
                first.setdefault((window.task, window.instruction), a)
            self.sentences = {}
            for (task, _), a in first.items():
                self.sentences.setdefault(task, []).append(a)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, Any]:
        index, seed = index if isinstance(index, tuple) else (index, None)
        rng = np.random.default_rng(seed)
        r = int(self.rows[index])
        chunk = torch.from_numpy(np.minimum(np.arange(r, r + self.horizon), self.episode_end[r]))
        sample = {"static": self.static[r].float(), "gripper": self.gripper[r].float(), "robot_obs": self.robot_obs[r],
                  "actions": self.actions[chunk], "instruction": ""}
        if self.kind.conditioning == "language":
            a = int(self.annotation[index])
            if self.sentences is not None:
                choices = self.sentences[self.annotations[a].task]
                a = choices[int(rng.integers(len(choices)))]
            sample["cond"] = torch.from_numpy(self.annotations[a].embedding.copy())
            sample["instruction"] = self.annotations[a].instruction
        else:
            low, high = self.kind.goal_range
            goal = min(r + int(rng.integers(low, high)), int(self.clip_end[index]))
            sample["cond"] = self.static[goal].float()
        return sample


def resolve(args: TrainArgs) -> TrainArgs:
    if args.policy_kind not in FEATURE_POLICY_KINDS:
        raise TrainingError(f"unknown feature policy kind {args.policy_kind!r}; expected one of {list(FEATURE_POLICY_KINDS)}")
    if args.config not in TRAIN_PRESETS:
        raise TrainingError(f"unknown config {args.config!r}; expected one of {sorted(TRAIN_PRESETS)}")
    if args.paraphrases and KINDS[args.policy_kind].conditioning != "language":
        raise TrainingError("--paraphrases draws instructions: only the language-conditioned policy (lcbc) reads them")
    return args.with_preset(TRAIN_PRESETS[args.config])


def model_config(args: TrainArgs, encoder: StateEncoder) -> FeaturePolicyConfig:
    overrides = {k: v for k, v in (("head", args.head), ("cond_mode", args.cond_mode)) if v is not None}
    return named_config(args.config, KINDS[args.policy_kind].conditioning, static_dim=encoder.config.feature_dim,
                        gripper_dim=encoder.config.feature_dim, encoder_digest=encoder.digest(), **overrides)


def validation_actions(model: FeaturePolicy, dataset: FeatureSamples | None, batch_size: int, seed: int,
                       batches: int, device) -> dict[str, float]:
    """The deterministic chunks' mean absolute error on the 6 continuous values and gripper
    accuracy, on the validation loss's fixed batches ({} without validation data)."""
    if dataset is None or not len(dataset) or batches < 1:
        return {}
    errors, correct = [], []
    with torch.no_grad():
        for indices in StepBatchSampler(len(dataset), batch_size, seed + 1, 0, batches):
            batch = collate([dataset[i] for i in indices])
            batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            chunks, actions = model.sample(batch), batch["actions"]
            errors.append(float((chunks[..., :6] - actions[..., :6]).abs().mean()))
            correct.append(float(((chunks[..., 6] > 0) == (actions[..., 6] > 0)).float().mean()))
    return {"l1": float(np.mean(errors)), "gripper_accuracy": float(np.mean(correct))}


def main(args: TrainArgs) -> Path:
    """Train (or, with ``resume``, continue training) and return the final model directory."""
    args = resolve(args)
    kind = KINDS[args.policy_kind]
    accelerator = make_accelerator(args.device, args.mixed_precision)
    device = accelerator.device
    encoder_dir = encoder_model_dir(args.encoder)
    encoder = StateEncoder.from_pretrained(encoder_dir)
    config = model_config(args, encoder)
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    run = {"args": args.identity(), "model_config": config.to_dict()}
    latest = open_run_dir(out, run, args.resume, accelerator)

    # -- data: the feature caches (built on first use), then samples in memory ---------------------
    progress = args.progress and accelerator.is_main_process
    has_validation = (Path(args.data) / "validation").is_dir()
    caches = {}
    with accelerator.main_process_first():  # it builds the caches; the others then read them
        for split in ("training", "validation") if has_validation else ("training",):
            caches[split] = feature_cache(encoder_dir, args.data, split, cache_root=args.feature_cache,
                                          pack_dir=args.pack_dir, device=device, progress=progress,
                                          pack_images=args.pack_images)
    del encoder
    dataset = FeatureSamples(caches["training"], CalvinDataset(args.data, "training"), kind, config.horizon,
                             args.paraphrases)
    val_dataset = None
    if has_validation:
        val_ds = CalvinDataset(args.data, "validation")
        if val_ds.annotations or not kind.labelled_only:
            val_dataset = FeatureSamples(caches["validation"], val_ds, kind, config.horizon, args.paraphrases)
    proprio = encode_robot(caches["training"].robot_obs)
    config = replace(config, proprio_mean=tuple(proprio.mean(0).tolist()),
                     proprio_std=tuple(np.maximum(proprio.std(0), 1e-6).tolist()))
    source = {"data_fingerprint": CalvinDataset(args.data, "training").fingerprint(), "git": git_revision(),
              "encoder": {"path": str(encoder_dir.resolve()), "sha256": model_dir_sha256(encoder_dir),
                          "digest": config.encoder_digest}}

    # -- model, EMA, optimiser -----------------------------------------------------------------------
    from diffusers.optimization import get_scheduler
    from diffusers.training_utils import EMAModel

    torch.manual_seed(args.seed)
    policy = FeaturePolicy(config)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=LEARNING_RATE, weight_decay=WEIGHT_DECAY)
    lr_schedule = get_scheduler("constant_with_warmup", optimizer, num_training_steps=args.steps,
                                num_warmup_steps=TRAIN_PRESETS[args.config]["warmup_steps"])
    ema = EMAModel(policy.parameters(), decay=EMA_DECAY)
    start_step = 0
    if latest is not None:
        start_step = load_training_state(checkpoints / latest / "training_state", policy, optimizer, lr_schedule, ema)
        truncate_metrics(out / METRICS_FILE, start_step)
    ema.to(device)
    wrapped, optimizer, loader, lr_schedule = prepare_training(accelerator, policy, optimizer, lr_schedule, dataset,
                                                               args, start_step)

    # -- the loop ------------------------------------------------------------------------------------
    measured: dict[str, Any] = {}

    def validate() -> float | str:
        from susie_bench.training.common import ema_weights

        loss = validation_loss(policy, ema, val_dataset, args.batch_size, args.seed, args.val_batches, device)
        with ema_weights(policy, ema):
            measured["actions"] = validation_actions(policy, val_dataset, args.batch_size, args.seed,
                                                     args.val_batches, device)
        return loss

    def checkpoint(step: int) -> None:
        actions = measured.pop("actions", {})
        meta = checkpoint_meta(step, f"feature-{args.policy_kind}", args, source) | {"validation_actions": actions}
        save_checkpoint(checkpoints, step, policy, policy, optimizer, lr_schedule, ema, meta)
        plot_loss_curve(out / METRICS_FILE, out / "loss.png", title=f"feature {args.policy_kind} ({args.config}, {config.head})")
        if actions:
            from tqdm import tqdm

            tqdm.write(f"step {step} validation: L1 {actions['l1']:.4f}, gripper accuracy "
                       f"{actions['gripper_accuracy']:.3f}")

    log = TrainingLog(out, f"train feature-policy {args.policy_kind} ({args.config}, {config.head})", args.steps, start_step,
                      args.log_every, args.checkpoint_minutes, accelerator, progress, keep_every=args.keep_every)
    return train_loop(loader, log, accelerator=accelerator, wrapped=wrapped, trained=policy, optimizer=optimizer,
                      lr_schedule=lr_schedule, ema=ema, seed=args.seed, start_step=start_step, checkpoints=checkpoints,
                      validate=validate, checkpoint=checkpoint)


if __name__ == "__main__":  # accelerate launch -m susie_bench.training.feature_policy ...
    parser = argparse.ArgumentParser(prog="python -m susie_bench.training.feature_policy")
    add_arguments(parser, TrainArgs)
    try:
        print(main(from_namespace(TrainArgs, parser.parse_args())))
    except (TrainingError, DatasetError, CheckpointError) as e:
        sys.exit(f"error: {e}")
