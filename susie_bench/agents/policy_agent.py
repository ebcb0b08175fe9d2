"""What every agent that acts with a diffusion policy shares: loading the checkpoint, per-chain
slots, one batched forward pass, and SuSIE's temporal ensembling.

Every step each slot's policy predicts a chunk of ``horizon`` actions; the executed action is
the element-wise mean of every stored prediction that covers the current step (up to
``horizon`` of them, made 0 .. horizon-1 steps ago), with the gripper binarised (CALVIN's -1/+1,
or BridgeData's 0/1 for a policy trained on bridge-like data) and the action clipped to the
env's bounds. With ``ensemble=False`` it is the newest chunk's first action alone. An agent's
``action_convention`` is its policy's; the harness refuses an env that takes other actions.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.envs.widowx.env import ACTION_HIGH as BRIDGE_ACTION_HIGH
from susie_bench.envs.widowx.env import ACTION_LOW as BRIDGE_ACTION_LOW
from susie_bench.models.checkpoint import CheckpointError, read_model_config
from susie_bench.models.diffusion_policy import DiffusionPolicy
from susie_bench.models.preprocess import frames_to_batch

SHIPPED_CHECKPOINTS = "checkpoints"  # inside the susie_bench package
# How each shipped checkpoint is made (train, then `susie-bench export RUN/checkpoints/<step>/model
# susie_bench/checkpoints/NAME`), for the error that says one is missing.
TRAINING_COMMANDS = {
    "lcbc-cpu": "susie-bench train lcbc --data data/abc_d --config cpu --out runs/lcbc-cpu",
    "gcbc-cpu": "susie-bench train gcbc --data data/abc_d --config cpu --out runs/gcbc-cpu",
    "oracle-gcbc-cpu": "susie-bench train oracle-gcbc --data data/abc_d --config cpu --out runs/oracle-gcbc-cpu",
    "moo-cpu": "susie-bench train moo --data data/abc_d --config cpu --out runs/moo-cpu",
    "subgoal-cpu": "susie-bench train subgoal --data data/abc_d --config cpu --out runs/subgoal-cpu",
    "video-cpu": "susie-bench train video --data data/abc_d --config cpu --out runs/video-cpu",
    "inverse-dynamics-cpu": ("susie-bench train inverse-dynamics --data data/abc_d --config cpu "
                             "--out runs/inverse-dynamics-cpu"),
}


def shipped_checkpoint(name: str, option: str = "checkpoint") -> Path:
    """The model directory of a checkpoint that ships with susie_bench; a CheckpointError
    saying how to make it (or to pass ``option=PATH``) when this installation lacks it."""
    path = Path(str(resources.files("susie_bench") / SHIPPED_CHECKPOINTS / name))
    if not path.is_dir():
        how = ""
        if name in TRAINING_COMMANDS:
            run = TRAINING_COMMANDS[name].rpartition("--out ")[2]
            how = (f"; train it with `{TRAINING_COMMANDS[name]}` and ship it with "
                   f"`susie-bench export {run}/checkpoints/<step>/model susie_bench/checkpoints/{name}`, or")
        raise CheckpointError(f"{path}: the shipped {name!r} checkpoint is missing from this installation{how or ';'} "
                              f"pass {option}=PATH to a model directory")
    return path


def checkpoint_dir(given: str | os.PathLike | None, shipped_name: str, option: str = "checkpoint") -> Path:
    """The model directory given, else the shipped checkpoint ``shipped_name``."""
    return Path(given) if given is not None else shipped_checkpoint(shipped_name, option)


def resolve_checkpoints(needs: str, **options: tuple[str | os.PathLike | None, str]) -> dict[str, Path]:
    """Each option's model directory: the path given, else the shipped checkpoint named
    (``option=(given, shipped_name)``). Every missing shipped checkpoint is reported in one
    CheckpointError that opens with ``needs``."""
    paths, missing = {}, []
    for option, (given, name) in options.items():
        try:
            paths[option] = checkpoint_dir(given, name, option)
        except CheckpointError as e:
            missing.append(str(e))
    if missing:
        raise CheckpointError(" ".join([needs, *missing]))
    return paths


def described_convention(model_dir: str | os.PathLike, kind: str) -> dict[str, Any]:
    """``{"action_convention": ...}`` of the model directory's config (an agent's ``describe``);
    {} for a missing directory, which the harness's check of the model directories names next."""
    if not Path(model_dir).is_dir():
        return {}
    return {"action_convention": read_model_config(model_dir, kind).get("action_convention", "calvin")}


def env_actions(actions: np.ndarray, convention: str) -> np.ndarray:
    """Predicted actions (..., 7) as the env takes them: the gripper binarised (CALVIN's -1/+1 at
    0; BridgeData's absolute 0/1 command at 0.5) and each value clipped to the env's bounds."""
    actions = np.array(actions, dtype=np.float64)
    if convention == "bridge":
        actions[..., 6] = np.where(actions[..., 6] > 0.5, 1.0, 0.0)
        return np.clip(actions, BRIDGE_ACTION_LOW, BRIDGE_ACTION_HIGH).astype(np.float32)
    actions[..., 6] = np.where(actions[..., 6] > 0, 1.0, -1.0)
    return np.clip(actions, -1.0, 1.0).astype(np.float32)


class TemporalEnsemble:
    """The last ``window`` (default ``horizon``) chunk predictions of one chain; :meth:`add`
    returns the action for the current step (``window=1``: the newest chunk's first action)."""

    def __init__(self, horizon: int, window: int | None = None):
        window = horizon if window is None else window
        if not 1 <= window <= horizon:
            raise ValueError(f"an ensemble window of {window} chunks, for chunks of {horizon}: expected 1 .. {horizon}")
        self.horizon = horizon
        self.chunks: deque[np.ndarray] = deque(maxlen=window)  # newest last

    def clear(self) -> None:
        self.chunks.clear()

    def add(self, chunk: np.ndarray) -> np.ndarray:
        """Store this step's chunk (horizon, action_dim); the mean over stored chunks of the
        element for this step (the chunk made k steps ago contributes its element k)."""
        if chunk.shape[0] != self.horizon:
            raise ValueError(f"expected a chunk of {self.horizon} actions, got {chunk.shape}")
        self.chunks.append(np.asarray(chunk, dtype=np.float64))
        age = len(self.chunks) - 1
        return np.mean([c[age - k] for k, c in enumerate(self.chunks)], axis=0)


class DiffusionPolicyAgent:
    """Base of the policy agents; subclasses say what conditions the policy
    (:meth:`_condition`) and which conditioning their checkpoint must have."""

    obs_mode = "rgb"
    batch_size = 8
    conditioning: str = ""
    default_checkpoint: str = ""
    # how a diffusion head acts when ``deterministic`` is not given (a regression head has one
    # prediction, so it is always deterministic)
    default_deterministic: bool = True

    def __init__(self, checkpoint: str | os.PathLike | None = None, device: str = "cpu",
                 deterministic: bool | None = None, threads: int | None = None, ensemble: bool = True):
        if threads is not None:
            torch.set_num_threads(int(threads))
        path = checkpoint_dir(checkpoint, self.default_checkpoint)
        self.checkpoints = {"checkpoint": str(path)}
        self.device = torch.device(device)
        self.policy = DiffusionPolicy.from_pretrained(path, self.device)
        if self.policy.config.conditioning != self.conditioning:
            raise CheckpointError(f"{path}/config.json: a {self.policy.config.conditioning!r}-conditioned policy, "
                                  f"but {type(self).__name__} needs {self.conditioning!r}")
        if deterministic is None:
            deterministic = self.default_deterministic or not self.policy.config.is_diffusion
        if not deterministic and not self.policy.config.is_diffusion:
            raise CheckpointError(f"{path}: this policy regresses its action chunk, so there is nothing to sample; "
                                  "leave deterministic unset (or true)")
        self.deterministic, self.ensemble = deterministic, ensemble
        self.action_convention = self.policy.config.action_convention
        self._slots: dict[int, dict[str, Any]] = {}

    @classmethod
    def model_dirs(cls, checkpoint: str | os.PathLike | None = None, **_other: Any) -> dict[str, Path]:
        """The model directories the agent made with these keyword arguments loads, by option
        (the harness records their digests before any worker builds the agent)."""
        return {"checkpoint": checkpoint_dir(checkpoint, cls.default_checkpoint)}

    @classmethod
    def describe(cls, **kwargs: Any) -> dict[str, Any]:
        """The actions the agent's policy gives (its config's ``action_convention``), read before
        any worker loads it, so that the harness can refuse an env that takes others."""
        dirs = cls.model_dirs(**kwargs)
        return described_convention(dirs.get("policy") or dirs["checkpoint"], DiffusionPolicy.kind)

    # -- per-chain state ------------------------------------------------------------------------
    def _slot(self, slot: int) -> dict[str, Any]:
        if slot not in self._slots:
            horizon = self.policy.config.horizon
            self._slots[slot] = {"ensemble": TemporalEnsemble(horizon, horizon if self.ensemble else 1),
                                 "generator": torch.Generator().manual_seed(slot), "instruction": None}
        return self._slots[slot]

    def seed(self, seed: int, slot: int = 0) -> None:
        self._slot(slot)["generator"].manual_seed(int(seed))

    def reset(self, instruction: str, slot: int = 0) -> None:
        state = self._slot(slot)
        state["ensemble"].clear()
        state["instruction"] = instruction

    # -- acting ---------------------------------------------------------------------------------
    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        """The batch entries besides the current image (goal image, language, mask)."""
        raise NotImplementedError

    def act_batch(self, observations: Sequence[Observation], slots: Sequence[int]) -> np.ndarray:
        size = self.policy.config.image_size
        batch = {"rgb_static": frames_to_batch([o["rgb_static"] for o in observations], size)}
        batch.update(self._condition(observations, slots))
        batch = {k: v.to(self.device) for k, v in batch.items()}
        generators = None if self.deterministic else [self._slot(s)["generator"] for s in slots]
        chunks = self._sample(batch, generators).cpu().numpy()
        actions = np.stack([self._slot(s)["ensemble"].add(chunk) for s, chunk in zip(slots, chunks)])
        return env_actions(actions, self.action_convention)

    def _sample(self, batch: dict[str, torch.Tensor], generators: list[torch.Generator] | None) -> torch.Tensor:
        """The policy's chunks, computed on a multiple of ``batch_size`` rows (the last one
        repeated). A network call's rounding depends on how many rows it has, not on what the
        other rows hold, so a fixed row count gives every chain the same actions whatever else
        is in the call: with any number of workers or backends, after a resume, and from
        :meth:`act`."""
        n = len(batch["rgb_static"])
        pad = -n % self.batch_size
        if pad:
            batch = {k: torch.cat([v, v[-1:].expand(pad, *v.shape[1:])]) for k, v in batch.items()}
            generators = None if generators is None else [*generators, *(torch.Generator() for _ in range(pad))]
        return self.policy.sample(batch, generators)[:n]

    def act(self, obs: Observation) -> np.ndarray:
        return self.act_batch([obs], [0])[0]

