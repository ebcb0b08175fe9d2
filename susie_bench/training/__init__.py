"""Trainers: each a ``main(args) -> Path`` that reads top to bottom, run as ``susie-bench train``.

Each trainer's settings are one dataclass that is also its command line
(:mod:`susie_bench.training.options`). This module stays torch-free: the command line is built
from it without importing a trainer.
"""

from __future__ import annotations

import argparse

from susie_bench.training.options import (
    CONFIG_NAMES,
    FEATURE_POLICY_CONFIG_NAMES,
    FEATURE_POLICY_KINDS,
    LR_SCHEDULE_NAMES,
    POLICY_KINDS,
    STATE_ENCODER_CONFIG_NAMES,
    SUBGOAL_CONFIG_NAMES,
    UNIPI_CONFIG_NAMES,
    UNIPI_KINDS,
    FeaturePolicyOptions,
    PolicyOptions,
    StateEncoderOptions,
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
    "state-encoder": ("the feature policies' frozen encoder: both cameras -> features, pretrained to regress the "
                      "simulator's state on every frame", StateEncoderOptions),
    "feature-policy": ("a policy head (lcbc, gcbc, oracle-gcbc) on a state encoder's cached features",
                       FeaturePolicyOptions),
}
# The module whose main(args) trains each kind (`susie-bench train` imports it when asked).
TRAINER_MODULES: dict[str, str] = {
    **{kind: "susie_bench.training.policy" for kind in POLICY_KINDS},
    "subgoal": "susie_bench.training.subgoal",
    **{kind: "susie_bench.training.unipi" for kind in UNIPI_KINDS},
    "state-encoder": "susie_bench.training.state_encoder",
    "feature-policy": "susie_bench.training.feature_policy",
}
assert sorted(TRAINER_MODULES) == sorted(TRAIN_COMMANDS)
__all__ = ["CONFIG_NAMES", "FEATURE_POLICY_CONFIG_NAMES", "FEATURE_POLICY_KINDS", "LR_SCHEDULE_NAMES", "POLICY_KINDS",
           "STATE_ENCODER_CONFIG_NAMES", "SUBGOAL_CONFIG_NAMES", "TRAINER_MODULES", "TRAIN_COMMANDS",
           "UNIPI_CONFIG_NAMES", "UNIPI_KINDS", "FeaturePolicyOptions", "PolicyOptions", "StateEncoderOptions",
           "SubgoalOptions", "TrainOptions", "UniPiOptions", "add_arguments", "add_train_commands", "from_namespace",
           "options_from_namespace"]


def add_train_commands(train: argparse.ArgumentParser) -> None:
    """``train KIND ...``: one subcommand per policy kind, ``train subgoal``, UniPi's
    ``train video`` and ``train inverse-dynamics``, and the feature policies' ``train
    state-encoder`` and ``train feature-policy``, each with its options' flags."""
    kinds = train.add_subparsers(dest="kind", required=True, metavar="{" + ",".join(TRAIN_COMMANDS) + "}")
    for kind, (help_, options) in TRAIN_COMMANDS.items():
        add_arguments(kinds.add_parser(kind, help=help_), options, skip=("kind",))  # the subcommand names it


def options_from_namespace(namespace: argparse.Namespace) -> TrainOptions:
    """The settings of the trainer ``train KIND`` parsed (the trainer's ``TrainArgs``)."""
    return from_namespace(TRAIN_COMMANDS[namespace.kind][1], namespace)
