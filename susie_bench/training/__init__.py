"""Trainers: each a ``main(args) -> Path`` that reads top to bottom, run as ``susie-bench train``.

This module stays torch-free: the command line is built from it without importing a trainer.
"""

from __future__ import annotations

import argparse

POLICY_KINDS = ("gcbc", "lcbc", "moo", "oracle-gcbc")
CONFIG_NAMES = ("cpu", "paper", "tiny")
LR_SCHEDULE_NAMES = ("constant", "cosine")
POLICY_HELP = {"lcbc": "language-conditioned policy", "gcbc": "goal-conditioned policy (goals 0-24 steps ahead, "
               "SuSIE's low level)", "oracle-gcbc": "goal-conditioned policy (goals up to 70 steps ahead)",
               "moo": "language + object-mask policy"}
SUBGOAL_CONFIG_NAMES = ("cpu", "ip2p", "tiny")
UNIPI_KINDS = ("video", "inverse-dynamics")
UNIPI_CONFIG_NAMES = ("cpu", "paper", "tiny")
UNIPI_HELP = {"video": "UniPi's text-conditioned video model (language-labelled windows)",
              "inverse-dynamics": "UniPi's inverse dynamics model (every frame, labelled or not)"}


def add_train_commands(train: argparse.ArgumentParser) -> None:
    """``train KIND ...``: one subcommand per policy kind, ``train subgoal``, and UniPi's
    ``train video`` and ``train inverse-dynamics``."""
    names = (*POLICY_KINDS, "subgoal", *UNIPI_KINDS)
    kinds = train.add_subparsers(dest="kind", required=True, metavar="{" + ",".join(names) + "}")
    for kind in POLICY_KINDS:
        add_policy_arguments(kinds.add_parser(kind, help=POLICY_HELP[kind]), with_kind=False)
    add_subgoal_arguments(kinds.add_parser("subgoal", help="SuSIE's image-editing subgoal model"))
    for kind in UNIPI_KINDS:
        add_unipi_arguments(kinds.add_parser(kind, help=UNIPI_HELP[kind]), with_kind=False)


def _add_run_arguments(parser: argparse.ArgumentParser, data_help: str, configs: tuple[str, ...],
                       config_help: str) -> None:
    """The arguments every trainer shares, before its own."""
    parser.add_argument("--data", required=True, help=data_help)
    parser.add_argument("--out", required=True, help="run directory (new, or the run to --resume)")
    parser.add_argument("--config", default="cpu", choices=configs, help=config_help)
    parser.add_argument("--steps", type=int, default=None, help="optimiser steps (default: the config's)")
    parser.add_argument("--batch-size", type=int, default=None, help="samples per step (default: the config's)")


def _add_loop_arguments(parser: argparse.ArgumentParser, checkpoint_minutes: float) -> None:
    """The arguments every training loop shares, after the trainer's own."""
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--num-workers", type=int, default=1, help="DataLoader worker processes (default 1)")
    parser.add_argument("--checkpoint-minutes", type=float, default=checkpoint_minutes,
                        help=f"minutes between checkpoints (default {checkpoint_minutes:g})")
    parser.add_argument("--mixed-precision", default="auto", choices=("auto", "no", "bf16", "fp16"),
                        help="auto: bf16 autocast on a GPU, none on the CPU")
    parser.add_argument("--compile", default="auto", choices=("auto", "yes", "no"), help="torch.compile (auto: on a GPU)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_policy_arguments(parser: argparse.ArgumentParser, with_kind: bool = True) -> None:
    if with_kind:
        parser.add_argument("kind", choices=POLICY_KINDS,
                            help="lcbc (language), gcbc (goal images 0-24 steps ahead, SuSIE's low level), "
                                 "oracle-gcbc (goals up to 70 steps ahead), moo (language + object mask)")
    _add_run_arguments(parser, "dataset root in CALVIN's layout (DATA/training, DATA/validation)", CONFIG_NAMES,
                       "named config: cpu (2 cores, about 2 hours, default), paper (the spec's, for a GPU), tiny (tests)")
    parser.add_argument("--paraphrases", action="store_true",
                        help="lcbc, moo: draw each sample's instruction among every sentence the data has for its "
                             "task, not only its window's own")
    parser.add_argument("--init-from", default=None, metavar="DIR",
                        help="start from this trained policy's weights (a model directory of the same config), "
                             "e.g. a shipped checkpoint, to fine-tune it")
    parser.add_argument("--lr-schedule", default="constant", choices=LR_SCHEDULE_NAMES,
                        help="learning rate after the warmup: constant (default) or cosine decay to zero at --steps")
    _add_loop_arguments(parser, checkpoint_minutes=5.0)


def add_subgoal_arguments(parser: argparse.ArgumentParser) -> None:
    _add_run_arguments(parser, "dataset root in CALVIN's layout, with language annotations", SUBGOAL_CONFIG_NAMES,
                       "cpu (from scratch, pixel space, 96 px, 2 cores; default), ip2p (finetune an "
                       "InstructPix2Pix model from --init at 256 px, for a GPU), tiny (tests)")
    parser.add_argument("--init", default=None, metavar="DIR",
                        help="with --config ip2p: an InstructPix2Pix model in diffusers' format (unet/, vae/, "
                             "text_encoder/, tokenizer/, scheduler/, as the pipeline's save_pretrained writes it)")
    parser.add_argument("--k-min", type=int, default=20, help="the target frame is k steps ahead, k >= K_MIN (default 20)")
    parser.add_argument("--k-max", type=int, default=21, help="... and k < K_MAX (default 21: CALVIN's k = 20)")
    _add_loop_arguments(parser, checkpoint_minutes=10.0)


def add_unipi_arguments(parser: argparse.ArgumentParser, with_kind: bool = True) -> None:
    if with_kind:
        parser.add_argument("kind", choices=UNIPI_KINDS, help="video (the video model) or inverse-dynamics")
    _add_run_arguments(parser, "dataset root in CALVIN's layout (the video model needs language annotations)",
                       UNIPI_CONFIG_NAMES, "cpu (2 cores, default), paper (the UniPi paper's sizes, for a GPU), tiny (tests)")
    _add_loop_arguments(parser, checkpoint_minutes=10.0)
