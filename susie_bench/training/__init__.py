"""Trainers: each a ``main(args) -> Path`` that reads top to bottom, run as ``susie-bench train``.

This module stays torch-free: the command line is built from it without importing a trainer.
"""

from __future__ import annotations

import argparse

POLICY_KINDS = ("gcbc", "lcbc", "moo", "oracle-gcbc")
CONFIG_NAMES = ("cpu", "paper", "tiny")


def add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=POLICY_KINDS,
                        help="lcbc (language), gcbc (goal images 0-24 steps ahead, SuSIE's low level), "
                             "oracle-gcbc (goals up to 70 steps ahead), moo (language + object mask)")
    parser.add_argument("--data", required=True, help="dataset root in CALVIN's layout (DATA/training, DATA/validation)")
    parser.add_argument("--out", required=True, help="run directory (new, or the run to --resume)")
    parser.add_argument("--config", default="cpu", choices=CONFIG_NAMES,
                        help="named config: cpu (2 cores, ~70 min, default), paper (the spec's, for a GPU), tiny (tests)")
    parser.add_argument("--steps", type=int, default=None, help="optimiser steps (default: the config's)")
    parser.add_argument("--batch-size", type=int, default=None, help="samples per step (default: the config's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--num-workers", type=int, default=1, help="DataLoader worker processes (default 1)")
    parser.add_argument("--checkpoint-minutes", type=float, default=5.0, help="minutes between checkpoints (default 5)")
    parser.add_argument("--mixed-precision", default="auto", choices=("auto", "no", "bf16", "fp16"),
                        help="auto: bf16 autocast on a GPU, none on the CPU")
    parser.add_argument("--compile", default="auto", choices=("auto", "yes", "no"), help="torch.compile (auto: on a GPU)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
