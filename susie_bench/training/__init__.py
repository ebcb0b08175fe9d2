"""Trainers: each a ``main(args) -> Path`` that reads top to bottom, run as ``susie-bench train``.

Each trainer's settings are one dataclass that is also its command line
(:mod:`susie_bench.training.options`). This module stays torch-free: the command line is built
from it without importing a trainer.
"""

from __future__ import annotations

import argparse

from susie_bench.training.options import (
    CONFIG_NAMES,
    LR_SCHEDULE_NAMES,
    POLICY_KINDS,
    SUBGOAL_CONFIG_NAMES,
    UNIPI_CONFIG_NAMES,
    UNIPI_KINDS,
    PolicyOptions,
    SubgoalOptions,
    TrainOptions,
    UniPiOptions,
    add_arguments,
    from_namespace,
)

POLICY_HELP = {"lcbc": "language-conditioned policy", "gcbc": "goal-conditioned policy (goals 0-24 steps ahead, "
               "SuSIE's low level)", "oracle-gcbc": "goal-conditioned policy (goals up to 70 steps ahead)",
               "moo": "language + object-mask policy"}
UNIPI_HELP = {"video": "UniPi's text-conditioned video model (language-labelled windows)",
              "inverse-dynamics": "UniPi's inverse dynamics model (every frame, labelled or not)"}
# `train KIND`: its help line and its settings (the trainer's TrainArgs).
TRAIN_COMMANDS: dict[str, tuple[str, type[TrainOptions]]] = {
    **{kind: (POLICY_HELP[kind], PolicyOptions) for kind in POLICY_KINDS},
    "subgoal": ("SuSIE's image-editing subgoal model", SubgoalOptions),
    **{kind: (UNIPI_HELP[kind], UniPiOptions) for kind in UNIPI_KINDS},
}
__all__ = ["CONFIG_NAMES", "LR_SCHEDULE_NAMES", "POLICY_KINDS", "SUBGOAL_CONFIG_NAMES", "TRAIN_COMMANDS",
           "UNIPI_CONFIG_NAMES", "UNIPI_KINDS", "PolicyOptions", "SubgoalOptions", "TrainOptions", "UniPiOptions",
           "add_arguments", "add_train_commands", "from_namespace", "options_from_namespace"]


def add_train_commands(train: argparse.ArgumentParser) -> None:
    """``train KIND ...``: one subcommand per policy kind, ``train subgoal``, and UniPi's
    ``train video`` and ``train inverse-dynamics``, each with its options' flags."""
    kinds = train.add_subparsers(dest="kind", required=True, metavar="{" + ",".join(TRAIN_COMMANDS) + "}")
    for kind, (help_, options) in TRAIN_COMMANDS.items():
        add_arguments(kinds.add_parser(kind, help=help_), options, skip=("kind",))  # the subcommand names it


def options_from_namespace(namespace: argparse.Namespace) -> TrainOptions:
    """The settings of the trainer ``train KIND`` parsed (the trainer's ``TrainArgs``)."""
    return from_namespace(TRAIN_COMMANDS[namespace.kind][1], namespace)
