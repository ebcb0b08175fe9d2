"""What every trainer shares: step-seeded batches, the Accelerate setup, the run directory
(resume checks, atomic checkpoints, LATEST), metrics.csv and the loss-curve picture, and the
training loop itself (:func:`prepare_training`, :func:`train_loop`).

The habits they implement (see :mod:`susie_bench.training.policy`): a batch is a function of
(seed, step) alone, so a resumed run ends where an uninterrupted one does; checkpoints are
written to a temporary directory and renamed into place; a resumed run must have the settings
it started with.
"""

from __future__ import annotations

import csv
import json
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.files import atomic_path, write_text_atomic

METRICS_FILE, RUN_FILE, LATEST_FILE = "metrics.csv", "run.json", "LATEST"
METRIC_FIELDS = ("step", "loss", "lr", "samples_per_s", "val_loss", "elapsed_s")
KEEP_CHECKPOINTS = 2


class TrainingError(RuntimeError):
    """The run cannot start or continue as asked (a clear message, no traceback needed)."""


# -- batches -------------------------------------------------------------------------------------
try:
    from torch.utils.data import Sampler as _Sampler
except ImportError:  # pragma: no cover - the trainers need torch anyway
    _Sampler = object


class StepBatchSampler(_Sampler):
    """Batches of ``(dataset index, goal seed)`` for steps ``start .. steps - 1``, each drawn
    from ``SeedSequence([seed, step])``: a batch depends on its step alone."""

    def __init__(self, size: int, batch_size: int, seed: int, start: int, steps: int):
        self.size, self.batch_size, self.seed, self.start, self.steps = size, batch_size, seed, start, steps

    def __len__(self) -> int:
        return self.steps - self.start

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for step in range(self.start, self.steps):
            rng = np.random.default_rng([self.seed, step])
            indices = rng.integers(0, self.size, self.batch_size)
            seeds = rng.integers(0, 2**63 - 1, self.batch_size)
            yield [(int(i), int(s)) for i, s in zip(indices, seeds)]


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """torch's default collation, with the instructions kept as a list of strings."""
    import torch

    batch = torch.utils.data.default_collate([{k: v for k, v in s.items() if k != "instruction"} for s in samples])
    batch["instruction"] = [s["instruction"] for s in samples]
    return batch


def step_generator(seed: int, step: int, rank: int, device):
    """The torch.Generator of one process's share of a step (augmentation, noise, dropout)."""
    import torch

    generator = torch.Generator(device=device)
    generator.manual_seed(int(np.random.SeedSequence([seed, step, rank, 1]).generate_state(1, np.uint64)[0] >> 1))
    return generator


def make_accelerator(device: str, mixed_precision: str):
    """Accelerate on one CPU, one GPU (bf16 autocast by default) or, under ``accelerate launch``
    / ``torchrun``, several processes, each taking its share of every step's batch."""
    import torch
    from accelerate import Accelerator, DataLoaderConfiguration

    if device not in ("auto", "cpu", "cuda"):
        raise TrainingError(f"--device must be auto, cpu or cuda, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise TrainingError("--device cuda: no CUDA device is available")
    on_gpu = device != "cpu" and torch.cuda.is_available()
    precision = ("bf16" if on_gpu else "no") if mixed_precision == "auto" else mixed_precision
    # split_batches: each step's batch (drawn by StepBatchSampler) is shared out among the
    # processes, so the step count and the global batch do not depend on how many there are.
    return Accelerator(cpu=not on_gpu, mixed_precision=precision,
                       dataloader_config=DataLoaderConfiguration(split_batches=True))


# -- the loop ------------------------------------------------------------------------------------
def prepare_training(accelerator, module, optimizer, lr_schedule, dataset, args, start_step: int):
    """The loader of steps ``start_step .. args.steps - 1`` (:class:`StepBatchSampler`'s batches)
    and what the training call goes through: ``module``, compiled as ``args.compile`` says and,
    with several processes, DDP-wrapped. Returns ``(wrapped, optimizer, loader, lr_schedule)``
    as ``accelerator.prepare`` gives them back."""
    import torch
    from torch.utils.data import DataLoader

    sampler = StepBatchSampler(len(dataset), args.batch_size, args.seed, start_step, args.steps)
    loader = DataLoader(dataset, batch_sampler=sampler, num_workers=args.num_workers, collate_fn=collate,
                        persistent_workers=args.num_workers > 0)
    use_compile = args.compile == "yes" or (args.compile == "auto" and accelerator.device.type == "cuda")
    return accelerator.prepare(torch.compile(module) if use_compile else module, optimizer, loader, lr_schedule)


def train_loop(loader: Iterable[dict[str, Any]], log: TrainingLog, *, accelerator, wrapped, trained, optimizer,
               lr_schedule, ema, seed: int, start_step: int, checkpoints: Path, validate: Callable[[], float | str],
               checkpoint: Callable[[int], None], grad_clip: float | None = None) -> Path:
    """Train on ``loader``'s batches (steps ``start_step`` on) and return the final model directory.

    The trainer's pieces: ``wrapped(batch, generator) -> (loss, info)``, the training call (from
    :func:`prepare_training`); ``trained``, the module that learns (gradient clipping at
    ``grad_clip`` and the EMA follow its parameters); ``validate()``, the EMA model's
    validation loss; ``checkpoint(step)``, which the main process calls to write the checkpoint
    of (1-based) ``step`` and what goes with it (the loss curve, a sample picture).
    """
    import torch

    trained.train()
    step = start_step
    for step, batch in enumerate(loader, start=start_step):
        rank = accelerator.process_index
        torch.manual_seed(seed * 1_000_003 + step + 1_000_000_007 * rank)  # dropout: a function of the step too
        generator = step_generator(seed, step, rank, accelerator.device)
        with accelerator.autocast():
            loss, _ = wrapped(batch, generator)  # through the wrapper: DDP averages the gradients
        accelerator.backward(loss)
        if grad_clip is not None:
            accelerator.clip_grad_norm_(trained.parameters(), grad_clip)
        optimizer.step()
        lr_schedule.step()
        optimizer.zero_grad(set_to_none=True)
        ema.step(trained.parameters())

        row = log.record(step + 1, float(loss.detach()), len(batch["instruction"]) * accelerator.num_processes,
                         lr_schedule.get_last_lr()[0])
        if row is None:
            continue
        if log.checkpoint_due(step + 1):
            row["val_loss"] = validate()
            log.write(row)  # before the checkpoint: a resumed run drops rows past its checkpoint
            if accelerator.is_main_process:
                checkpoint(step + 1)
            log.checkpointed()
        else:
            log.write(row)
    return log.final_model(checkpoints, step)


# -- the run directory ---------------------------------------------------------------------------
def open_run_dir(out: Path, run: Mapping[str, Any], resume: bool, accelerator) -> str | None:
    """Check that ``out`` is new (or, with ``resume``, a run of the same ``run`` settings),
    write its run.json, and return the name of its newest checkpoint (None: none yet)."""
    checkpoints = out / "checkpoints"
    latest = (checkpoints / LATEST_FILE).read_text().strip() if (checkpoints / LATEST_FILE).exists() else None
    if resume:
        if not (out / RUN_FILE).exists():
            raise TrainingError(f"--resume: {out / RUN_FILE} not found; start the run without --resume")
        stored = json.loads((out / RUN_FILE).read_text())
        if stored != json.loads(json.dumps(run)):
            changed = sorted(k for k in run["args"] if stored.get("args", {}).get(k) != run["args"][k])
            raise TrainingError(f"--resume: {out} was trained with other settings ({changed or 'model config'}); "
                                "use the original settings or a new --out")
    elif out.exists() and any(out.iterdir()):
        raise TrainingError(f"{out} is not empty; pass --resume to continue its run, or choose a new --out")
    accelerator.wait_for_everyone()  # every process has checked the directory before any writes to it
    if accelerator.is_main_process:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / RUN_FILE, json.dumps(run, indent=1, sort_keys=True) + "\n")
    return latest if resume else None


def write_checkpoint(checkpoints: Path, step: int, write: Callable[[Path], None]) -> Path:
    """``checkpoints/<step>/``: ``write(tmp)`` fills a temporary directory, which is renamed into
    place; then LATEST names it."""
    name = f"{step:07d}"
    final = checkpoints / name
    with atomic_path(final) as tmp:
        tmp.mkdir()
        write(tmp)
    write_text_atomic(checkpoints / LATEST_FILE, name + "\n")
    return final


def prune_checkpoints(checkpoints: Path, keep_every: int | None = None) -> None:
    """Remove the oldest checkpoints beyond KEEP_CHECKPOINTS, except those at multiples of
    ``keep_every`` steps (a learning curve's points)."""
    if not checkpoints.is_dir():
        return
    steps = sorted(p for p in checkpoints.iterdir() if p.is_dir() and p.name.isdigit())
    for old in steps[:-KEEP_CHECKPOINTS]:
        if not (keep_every and int(old.name) % keep_every == 0):
            shutil.rmtree(old)


def save_training_state(state: Path, module, optimizer, lr_schedule, ema, step: int) -> None:
    """What exact resume needs, in ``state/``: the raw weights of ``module``, the optimiser,
    the learning-rate schedule, the EMA and the step."""
    import torch
    from safetensors.torch import save_file

    state.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}, state / "model.safetensors")
    torch.save({"optimizer": optimizer.state_dict(), "lr_schedule": lr_schedule.state_dict(), "ema": ema.state_dict()},
               state / "optimizer.pt")
    (state / "state.json").write_text(json.dumps({"step": step}) + "\n")


def save_checkpoint(checkpoints: Path, step: int, model, trained, optimizer, lr_schedule, ema,
                    meta: Mapping[str, Any]) -> None:
    """``checkpoints/<step>/model`` (``model.save_pretrained`` with the EMA weights of its
    ``trained`` part swapped in, and ``meta``) and ``training_state``, written atomically."""

    def write(tmp: Path) -> None:
        with ema_weights(trained, ema):
            model.save_pretrained(tmp / "model", meta)
        save_training_state(tmp / "training_state", trained, optimizer, lr_schedule, ema, step)

    write_checkpoint(checkpoints, step, write)


def checkpoint_meta(step: int, kind: str, args, source: Mapping[str, Any]) -> dict[str, Any]:
    """What a checkpoint's JSON records beside its config: the step, ``source`` (data fingerprint
    and git revision), the data, the trainer's arguments and the command that ran it."""
    import shlex
    from dataclasses import asdict

    import torch

    return {"step": step, **source, "data": str(Path(args.data).resolve()), "kind": kind,
            "config_name": args.config, "train_args": {k: v for k, v in asdict(args).items() if k != "command"},
            "command": shlex.join(args.command), "torch": torch.__version__}


def load_training_state(state: Path, module, optimizer, lr_schedule, ema) -> int:
    """Restore what :func:`save_training_state` wrote; returns its step."""
    import torch
    from safetensors.torch import load_file

    from susie_bench.models.checkpoint import CheckpointError

    try:
        module.load_state_dict(load_file(state / "model.safetensors"))
        saved = torch.load(state / "optimizer.pt", weights_only=False)
        step = json.loads((state / "state.json").read_text())["step"]
    except (OSError, ValueError, RuntimeError, KeyError) as e:
        raise CheckpointError(f"{state}: cannot resume from this training state ({e})") from None
    optimizer.load_state_dict(saved["optimizer"])
    lr_schedule.load_state_dict(saved["lr_schedule"])
    ema.load_state_dict(saved["ema"])
    return int(step)


# -- metrics -------------------------------------------------------------------------------------
class TrainingLog:
    """The loop's bookkeeping: the progress bar (loss, samples/s), one metrics.csv row per
    ``log_every`` steps, and when a checkpoint is due (every ``checkpoint_minutes`` and at the
    last step, and at every multiple of ``keep_every`` steps, which are kept when older ones go).
    ``progress``: show the bar in this process (the trainers pass it for the main process only)."""

    def __init__(self, out: Path, desc: str, steps: int, start_step: int, log_every: int,
                 checkpoint_minutes: float, accelerator, progress: bool, keep_every: int | None = None):
        from tqdm import tqdm

        if keep_every is not None and (keep_every < 1 or keep_every % log_every):
            raise TrainingError(f"--keep-every {keep_every}: expected a positive multiple of the {log_every} steps "
                                "per metrics row")
        self.path, self.steps, self.log_every, self.keep_every = out / METRICS_FILE, steps, log_every, keep_every
        self.checkpoint_seconds, self.accelerator = 60 * checkpoint_minutes, accelerator
        self.bar = tqdm(total=steps, initial=start_step, unit="step", desc=desc, dynamic_ncols=True,
                        disable=not progress)
        self.began = self.window_start = self.last_checkpoint = time.monotonic()
        self.losses: list[float] = []
        self.window_samples = 0

    def record(self, step: int, loss: float, samples: int, lr: float) -> dict[str, Any] | None:
        """Note step ``step``'s (1-based) loss and batch size; the metrics row when a logging
        window closes there, else None."""
        self.bar.update(1)
        self.losses.append(loss)
        self.window_samples += samples
        if step % self.log_every and step != self.steps:
            return None
        now = time.monotonic()
        rate = self.window_samples / max(now - self.window_start, 1e-9)
        row = {"step": step, "loss": float(np.mean(self.losses)), "lr": lr, "samples_per_s": rate,
               "val_loss": "", "elapsed_s": now - self.began}
        self.bar.set_postfix(loss=f"{row['loss']:.4f}", samples_s=f"{rate:.1f}")
        self.losses, self.window_samples, self.window_start = [], 0, now
        return row

    def checkpoint_due(self, step: int) -> bool:
        return (step == self.steps or time.monotonic() - self.last_checkpoint >= self.checkpoint_seconds
                or bool(self.keep_every and step % self.keep_every == 0))

    def write(self, row: Mapping[str, Any]) -> None:
        if not self.accelerator.is_main_process:
            return
        new = not self.path.exists()
        with open(self.path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(METRIC_FIELDS))
            if new:
                writer.writeheader()
            writer.writerow(row)

    def checkpointed(self) -> None:
        """A checkpoint was just saved: the older ones go, and the next is due
        ``checkpoint_minutes`` from now."""
        if self.accelerator.is_main_process:
            prune_checkpoints(self.path.parent / "checkpoints", self.keep_every)
        self.last_checkpoint = time.monotonic()

    def final_model(self, checkpoints: Path, step: int) -> Path:
        """Close the bar; the last checkpoint's model directory, or TrainingError if the run
        ended (at 0-based ``step``) without writing it."""
        self.bar.close()
        self.accelerator.wait_for_everyone()
        final = checkpoints / f"{self.steps:07d}" / "model"
        if not final.is_dir():
            raise TrainingError(f"training ended at step {step + 1} without its final checkpoint {final}")
        return final


def truncate_metrics(path: Path, step: int) -> None:
    """Drop the rows logged after the checkpoint a run resumes from (they will be logged again)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) <= step]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(METRIC_FIELDS))
        writer.writeheader()
        writer.writerows(rows)


def plot_loss_curve(metrics_csv: Path, png: Path, title: str) -> None:
    """Training loss (and validation loss where logged) against step, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(metrics_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    steps = [int(r["step"]) for r in rows]
    losses = [float(r["loss"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.plot(steps, losses, label="training loss", lw=1)
    val = [(int(r["step"]), float(r["val_loss"])) for r in rows if r.get("val_loss")]
    if val:
        ax.plot(*zip(*val), "o-", label="validation loss (EMA)", ms=3)
    # a log axis for losses that stay positive; a likelihood's loss can go below 0
    if min(losses + [v for _, v in val]) > 0:
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(png, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


# -- EMA and validation --------------------------------------------------------------------------
class ema_weights:
    """``with ema_weights(module, ema):`` ``module`` holds the EMA weights, in eval mode; its
    training weights (and mode) come back on exit."""

    def __init__(self, module, ema):
        self.module, self.ema = module, ema

    def __enter__(self):
        self.ema.store(self.module.parameters())
        self.ema.copy_to(self.module.parameters())
        self.module.eval()
        return self.module

    def __exit__(self, *exc) -> None:
        self.module.train()
        self.ema.restore(self.module.parameters())


def validation_loss(model, ema, dataset, batch_size: int, seed: int, batches: int, device,
                    ema_module=None) -> float | str:
    """The EMA model's ``compute_loss`` on ``batches`` fixed batches of ``dataset`` (no
    augmentation, fixed noise); "" (no value for metrics.csv) without validation data.
    ``ema_module``: the part of ``model`` the EMA follows (default: all of it)."""
    import torch

    if dataset is None or batches < 1 or not len(dataset):
        return ""
    losses = []
    with torch.no_grad(), ema_weights(ema_module or model, ema):
        for step, indices in enumerate(StepBatchSampler(len(dataset), batch_size, seed + 1, 0, batches)):
            batch = collate([dataset[i] for i in indices])
            batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
            loss, _ = model.compute_loss(batch, step_generator(seed, step, 0, device), augment=False)
            losses.append(float(loss))
    return float(np.mean(losses))


def training_sentences(ds) -> dict[str, list[str]]:
    """Task -> the distinct sentences its windows are labelled with, sorted (recorded in a
    language model's meta.json for the agents' ``grounding`` option)."""
    sentences: dict[str, set[str]] = {}
    for ann in ds.annotations:
        sentences.setdefault(ann.task, set()).add(ann.instruction)
    return {task: sorted(found) for task, found in sorted(sentences.items())}
