"""The trainers' settings: one dataclass per trainer that *is* its command line.

Each field is a flag, ``batch_size`` -> ``--batch-size``, whose help, choices and default are the
field's (:func:`option`); :func:`add_arguments` builds a parser from a class and
:func:`from_namespace` the instance from what it parsed. The flags come in field order, the
positional ``kind`` first and the loop's settings (``group="loop"``) last, after the trainer's
own. A switch that is on by default is turned off by ``--no-NAME`` (``progress`` ->
``--no-progress``; its help describes that flag). A field with ``cli=False`` (``log_every``,
``val_batches``, ``command``) has no flag: Python callers (the tests) set it.

:class:`TrainOptions` holds what every trainer shares; :class:`PolicyOptions`,
:class:`SubgoalOptions` and :class:`UniPiOptions` are the trainers' (their modules call them
``TrainArgs``). This module is torch-free: ``susie-bench`` builds its parser from it without
importing a trainer.
"""

from __future__ import annotations

import argparse
import sys
import typing
from collections.abc import Collection, Mapping, Sequence
from dataclasses import MISSING, Field, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, TypeVar

POLICY_KINDS = ("gcbc", "lcbc", "moo", "oracle-gcbc")
CONFIG_NAMES = ("cpu", "paper", "tiny")
LR_SCHEDULE_NAMES = ("constant", "cosine")
ACTION_HEADS = ("diffusion", "regression")
SUBGOAL_CONFIG_NAMES = ("cpu", "ip2p", "tiny")
UNIPI_KINDS = ("video", "inverse-dynamics")
UNIPI_CONFIG_NAMES = ("cpu", "paper", "tiny")
STATE_ENCODER_CONFIG_NAMES = ("cpu", "paper", "tiny")
FEATURE_POLICY_KINDS = ("gcbc", "lcbc", "oracle-gcbc")
FEATURE_POLICY_CONFIG_NAMES = ("cpu", "paper", "tiny")
FEATURE_HEADS = ("regression", "gmm")
FEATURE_COND_MODES = ("concat", "film")

Options = TypeVar("Options", bound="TrainOptions")


def option(default: Any = MISSING, *, help: str | None = None, choices: Sequence[str] | None = None,
           metavar: str | None = None, group: str = "run", positional: bool = False, cli: bool = True,
           default_factory: Any = MISSING) -> Any:
    """A dataclass field that is also a command-line argument (see the module's docstring);
    ``help`` may name the default as ``%(default)g`` (argparse fills it in)."""
    metadata = {"help": help, "choices": choices, "metavar": metavar, "group": group, "positional": positional,
                "cli": cli}
    return field(default=default, default_factory=default_factory, metadata=metadata)


def _checkpoint_minutes(default: float) -> Any:
    return option(default, group="loop", help="minutes between checkpoints (default %(default)g)")


def _pack_images() -> Any:
    return option(True, group="loop",
                  help="pack only the small arrays (actions, states) and read the images from the frame files, "
                       "about 1 ms of a core per image: for a collection whose images do not fit the disk twice "
                       "(the samples, and so the numbers, are the same)")


@dataclass(kw_only=True)
class TrainOptions:
    """What every trainer takes: the data, the run directory, the named config and the loop's settings."""

    data: str = option(help="dataset root in CALVIN's layout")
    out: str = option(help="run directory (new, or the run to --resume)")
    config: str = option("cpu", help="named config")
    steps: int | None = option(None, help="optimiser steps (default: the config's)")
    batch_size: int | None = option(None, help="samples per step (default: the config's)")
    seed: int = option(0, group="loop")
    device: str = option("auto", choices=("auto", "cpu", "cuda"), group="loop")
    resume: bool = option(False, group="loop", help="continue the run in --out from its last checkpoint")
    num_workers: int = option(1, group="loop", help="DataLoader worker processes (default 1)")
    checkpoint_minutes: float = _checkpoint_minutes(10.0)
    keep_every: int | None = option(None, group="loop", metavar="STEPS",
                                    help="also checkpoint at every multiple of STEPS steps and keep those checkpoints "
                                         "(a learning curve's points); a multiple of 50")
    log_every: int = option(50, cli=False, help="steps per metrics.csv row (a checkpoint falls on a row)")
    val_batches: int = option(4, cli=False, help="validation batches per checkpoint")
    mixed_precision: str = option("auto", choices=("auto", "no", "bf16", "fp16"), group="loop",
                                  help="auto: bf16 autocast on a GPU, none on the CPU")
    compile: str = option("auto", choices=("auto", "yes", "no"), group="loop", help="torch.compile (auto: on a GPU)")
    progress: bool = option(True, group="loop", help="no progress bar")
    command: list[str] = option(default_factory=lambda: list(sys.argv), cli=False,
                                help="the command that ran the training, recorded in its checkpoints")

    def with_preset(self: Options, preset: Mapping[str, Any]) -> Options:
        """These settings with the named config's ``preset`` steps and batch size where they are not given."""
        return replace(self, steps=self.steps or preset["steps"],
                       batch_size=self.batch_size or preset["batch_size"])

    def _identity(self, keep: Collection[str]) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name in keep} | {
            "data": str(Path(self.data).resolve())}


@dataclass(kw_only=True)
class PolicyOptions(TrainOptions):
    """``susie-bench train {gcbc,lcbc,moo,oracle-gcbc}``: a diffusion policy (:mod:`susie_bench.training.policy`)."""

    kind: str = option(positional=True, choices=POLICY_KINDS,
                       help="lcbc (language), gcbc (goal images 0-24 steps ahead, SuSIE's low level), "
                            "oracle-gcbc (goals up to 70 steps ahead), moo (language + object mask)")
    data: str = option(help="dataset root in CALVIN's layout (DATA/training, DATA/validation)")
    config: str = option("cpu", choices=CONFIG_NAMES,
                         help="named config: cpu (2 cores, about 2 hours, default), paper (the spec's, for a GPU), "
                              "tiny (tests)")
    checkpoint_minutes: float = _checkpoint_minutes(5.0)
    paraphrases: bool = option(False, help="lcbc, moo: draw each sample's instruction among every sentence the data "
                                           "has for its task, not only its window's own")
    init_from: str | None = option(None, metavar="DIR",
                                   help="start from this trained policy's weights (a model directory of the same "
                                        "config), e.g. a shipped checkpoint, to fine-tune it")
    lr_schedule: str = option("constant", choices=LR_SCHEDULE_NAMES,
                              help="learning rate after the warmup: constant (default) or cosine decay to zero at "
                                   "--steps")
    action_head: str | None = option(None, choices=ACTION_HEADS,
                                     help="diffusion (the paper's, the configs' default) or regression (an MLP "
                                          "regressing the chunk, L1 loss)")
    image_size: int | None = option(None, help="the static camera's side in pixels (default: the config's)")
    horizon: int | None = option(None, help="actions per predicted chunk (default: the config's)")
    pack_images: bool = _pack_images()

    def config_overrides(self) -> dict[str, Any]:
        """The architecture settings given on the command line, over the named config's."""
        given = {"action_head": self.action_head, "image_size": self.image_size, "horizon": self.horizon}
        return {k: v for k, v in given.items() if v is not None}

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the original (all that change numbers; the
        architecture overrides are in the run's model config)."""
        identity = self._identity(("kind", "config", "steps", "batch_size", "seed"))
        # The options added later join only when set, so runs started before them still resume.
        optional = {"paraphrases": self.paraphrases, "lr_schedule": self.lr_schedule != "constant" and self.lr_schedule,
                    "init_from": self.init_from and str(Path(self.init_from).resolve())}
        return identity | {k: v for k, v in optional.items() if v}


@dataclass(kw_only=True)
class SubgoalOptions(TrainOptions):
    """``susie-bench train subgoal``: SuSIE's image-editing subgoal model (:mod:`susie_bench.training.subgoal`)."""

    data: str = option(help="dataset root in CALVIN's layout, with language annotations")
    config: str = option("cpu", choices=SUBGOAL_CONFIG_NAMES,
                         help="cpu (from scratch, pixel space, 96 px, 2 cores; default), ip2p (finetune an "
                              "InstructPix2Pix model from --init at 256 px, for a GPU), tiny (tests)")
    init: str | None = option(None, metavar="DIR",
                              help="with --config ip2p: an InstructPix2Pix model in diffusers' format (unet/, vae/, "
                                   "text_encoder/, tokenizer/, scheduler/, as the pipeline's save_pretrained writes "
                                   "it)")
    k_min: int | None = option(None, help="the target frame is k steps ahead, k >= K_MIN (default: 20 on CALVIN "
                                          "data, 11 on WidowX data and clips)")
    k_max: int | None = option(None, help="... and k < K_MAX (default: 21 on CALVIN data, CALVIN's k = 20; 14 on "
                                          "WidowX data and clips, SuSIE's k in [11, 14))")
    clips: str | None = option(None, metavar="DIR",
                               help="video clips (susie-bench collect --env video) to co-train on, beside --data "
                                    "(the paper's human-video half, Table 4)")
    clip_share: float = option(0.6, help="with --clips: the share of each batch drawn from the clips (default 0.6, "
                                         "the paper's 60%% video / 40%% robot)")
    samples: bool = option(True, help="no samples.png at the checkpoints (drawing it runs the sampler: minutes on a "
                                      "CPU with --config ip2p)")
    pack_images: bool = _pack_images()

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the original (all that change numbers)."""
        clips = {"clips": str(Path(self.clips).resolve()), "clip_share": self.clip_share} if self.clips else {}
        return self._identity(("config", "steps", "batch_size", "seed", "k_min", "k_max")) | {
            "init": str(Path(self.init).resolve()) if self.init else None} | clips


@dataclass(kw_only=True)
class UniPiOptions(TrainOptions):
    """``susie-bench train {video,inverse-dynamics}``: UniPi's two models (:mod:`susie_bench.training.unipi`)."""

    kind: str = option(positional=True, choices=UNIPI_KINDS, help="video (the video model) or inverse-dynamics")
    data: str = option(help="dataset root in CALVIN's layout (the video model needs language annotations)")
    config: str = option("cpu", choices=UNIPI_CONFIG_NAMES,
                         help="cpu (2 cores, default), paper (the UniPi paper's sizes, for a GPU), tiny (tests)")
    samples: bool = option(True, help="video: no samples.png at the checkpoints")
    pack_images: bool = _pack_images()

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the original (all that change numbers)."""
        return self._identity(("kind", "config", "steps", "batch_size", "seed"))


@dataclass(kw_only=True)
class StateEncoderOptions(TrainOptions):
    """``susie-bench train state-encoder``: the frozen encoder of the feature policies
    (:mod:`susie_bench.training.state_encoder`)."""

    data: str = option(help="dataset root in CALVIN's layout (DATA/training; DATA/validation for the R^2)")
    config: str = option("cpu", choices=STATE_ENCODER_CONFIG_NAMES,
                         help="cpu (2 cores, default), paper (larger, for a GPU), tiny (tests)")
    angles: str | None = option(None, choices=("sincos", "raw"),
                                help="euler angles regressed as sin/cos (the configs' default) or as they are")
    trunk: str | None = option(None, choices=("separate", "shared"),
                               help="a network per camera (the configs' default) or one for both")
    static_size: int | None = option(None, help="the static camera's side in pixels (default: the config's)")
    pack_dir: str | None = option(None, metavar="DIR",
                                  help="where the packed frames go: DIR/training, DIR/validation (default "
                                       "DATA/SPLIT/.packed-state)")
    pack_images: bool = _pack_images()
    checkpoint_minutes: float = _checkpoint_minutes(5.0)

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the original (all that change numbers)."""
        return self._identity(("config", "steps", "batch_size", "seed", "angles", "trunk", "static_size"))


@dataclass(kw_only=True)
class FeaturePolicyOptions(TrainOptions):
    """``susie-bench train feature-policy KIND``: a policy head on cached state-encoder
    features (:mod:`susie_bench.training.feature_policy`). The kind is ``policy_kind``: ``kind``
    is the ``train`` subcommand's own name (``feature-policy``)."""

    policy_kind: str = option(positional=True, choices=FEATURE_POLICY_KINDS,
                       help="lcbc (language), gcbc (goal images 0-24 steps ahead, SuSIE's low level), "
                            "oracle-gcbc (goals up to 70 steps ahead)")
    encoder: str = option(metavar="RUN_OR_MODEL_DIR",
                          help="the trained state encoder: its model directory, or its run directory (the last "
                               "checkpoint's model)")
    data: str = option(help="dataset root in CALVIN's layout (DATA/training, DATA/validation)")
    config: str = option("cpu", choices=FEATURE_POLICY_CONFIG_NAMES, help="named config: cpu (default), paper, tiny")
    head: str | None = option(None, choices=FEATURE_HEADS,
                              help="regression (deterministic, the configs' default) or gmm (a Gaussian mixture, "
                                   "sampled when acting)")
    cond_mode: str | None = option(None, choices=FEATURE_COND_MODES,
                                   help="the condition concatenated to the input (default) or also by FiLM")
    paraphrases: bool = option(False, help="lcbc: draw each sample's instruction among every sentence the data has "
                                           "for its task, not only its window's own")
    feature_cache: str | None = option(None, metavar="DIR",
                                       help="where feature caches go (default $SUSIE_BENCH_CACHE/features, else "
                                            "~/.cache/susie_bench/features)")
    pack_dir: str | None = option(None, metavar="DIR",
                                  help="where the packed frames that a cache is built from go (default "
                                       "DATA/SPLIT/.packed-state)")
    pack_images: bool = _pack_images()
    num_workers: int = option(0, group="loop", help="DataLoader worker processes (default 0: the features are "
                                                    "in memory)")
    checkpoint_minutes: float = _checkpoint_minutes(2.0)

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the original (all that change numbers)."""
        return self._identity(("policy_kind", "config", "steps", "batch_size", "seed", "head", "cond_mode",
                               "paraphrases")) | {"encoder": str(Path(self.encoder).resolve())}


# -- the command line ------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser, options: type[TrainOptions], skip: Collection[str] = ()) -> None:
    """One argument of ``parser`` per field of ``options`` (but those in ``skip`` and those
    with ``cli=False``): the positional ones first, the loop's settings last."""
    types = typing.get_type_hints(options)
    chosen = [f for f in fields(options) if f.metadata["cli"] and f.name not in skip]
    for f in sorted(chosen, key=lambda f: (not f.metadata["positional"], f.metadata["group"] == "loop")):
        flags, kwargs = _argument(f, types[f.name])
        parser.add_argument(*flags, **{k: v for k, v in kwargs.items() if v is not None})


def _argument(f: Field, annotation: Any) -> tuple[list[str], dict[str, Any]]:
    """The names and keyword arguments of ``f``'s ``add_argument``."""
    help_, choices, metavar = f.metadata["help"], f.metadata["choices"], f.metadata["metavar"]
    if f.metadata["positional"]:
        return [f.name], dict(choices=choices, help=help_)
    flag = "--" + f.name.replace("_", "-")
    kind = next((t for t in typing.get_args(annotation) if t is not type(None)), annotation)  # X | None -> X
    if kind is bool:  # a switch: --name turns it on, or --no-name off
        return ([flag], dict(action="store_true", help=help_)) if not f.default else (
            ["--no-" + flag[2:]], dict(action="store_false", dest=f.name, help=help_))
    required = f.default is MISSING and f.default_factory is MISSING
    return [flag], dict(required=required or None, default=None if required else f.default,
                        type=kind if kind in (int, float) else None, choices=choices, metavar=metavar, help=help_)


def from_namespace(options: type[Options], namespace: argparse.Namespace) -> Options:
    """``options`` from what a parser built by :func:`add_arguments` parsed (the fields without
    a flag keep their defaults; ``kind`` may come from the subcommand's name)."""
    return options(**{f.name: getattr(namespace, f.name) for f in fields(options) if f.metadata["cli"]})
