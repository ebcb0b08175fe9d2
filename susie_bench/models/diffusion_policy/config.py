"""The diffusion policy's configuration, and the named configs ``paper``, ``cpu`` and ``tiny``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from susie_bench.models.config import ACTION_CONVENTIONS, ModelConfig

CONDITIONINGS = ("goal", "language", "language_mask")
ACTION_HEADS = ("diffusion", "regression")


@dataclass(frozen=True)
class DiffusionPolicyConfig(ModelConfig):
    """Architecture and sampling of the SuSIE policy family.

    ``conditioning``: ``"goal"`` stacks the goal image on the observation's channels (SuSIE's
    policy, Oracle GCBC); ``"language"`` injects the 384-d instruction embedding by FiLM after
    every residual block (LCBC); ``"language_mask"`` adds MOO's mask as a 4th image channel.

    ``state_prediction_weight`` > 0 adds a training-only loss: a linear layer regresses the
    robot's state (``state_dim`` values, standardised) of the observation and of the goal image
    from the embedding. It teaches the encoder where the arm is much sooner than the diffusion
    loss does (the ``cpu`` config's comment has the measurements); acting never uses it.

    ``action_head``: ``"diffusion"`` (the paper's: a DDPM over the chunk, sampled or, with no
    noise, deterministic) or ``"regression"`` (an MLP from the embedding to the chunk, trained with
    the L1 error: one chunk per image, nothing to sample).

    ``action_convention``: ``"calvin"`` or ``"bridge"`` (:data:`ACTION_CONVENTIONS`): the data's,
    and so the only env family an agent of the policy can act in.
    """

    LATER_FIELDS = {"action_head": "diffusion", "action_convention": "calvin"}

    conditioning: str
    image_size: int = 96
    widths: tuple[int, ...] = (32, 64, 128, 256)
    blocks: tuple[int, ...] = (1, 1, 1, 1)
    groups: int = 8
    lang_dim: int = 384
    obs_embedding_dim: int = 256
    horizon: int = 4  # actions per predicted chunk
    action_dim: int = 7
    head_width: int = 256
    head_blocks: int = 3
    head_dropout: float = 0.1
    time_dim: int = 32
    diffusion_steps: int = 20
    beta_schedule: str = "squaredcos_cap_v2"  # diffusers' name for the cosine schedule
    clip_sample: float = 2.0
    noise_draws: int = 1  # noisy copies of each chunk per training sample (the head is cheap, the encoder not)
    state_prediction_weight: float = 0.0
    state_dim: int = 15  # CALVIN's robot_obs
    action_head: str = "diffusion"
    action_convention: str = "calvin"

    def __post_init__(self) -> None:
        if self.conditioning not in CONDITIONINGS:
            raise ValueError(f"conditioning must be one of {CONDITIONINGS}, got {self.conditioning!r}")
        if self.action_head not in ACTION_HEADS:
            raise ValueError(f"action_head must be one of {ACTION_HEADS}, got {self.action_head!r}")
        if self.action_convention not in ACTION_CONVENTIONS:
            raise ValueError(f"action_convention must be one of {ACTION_CONVENTIONS}, got {self.action_convention!r}")
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        object.__setattr__(self, "blocks", tuple(int(b) for b in self.blocks))
        if len(self.widths) != len(self.blocks) or not self.widths or min(self.blocks) < 1:
            raise ValueError(f"widths {self.widths} and blocks {self.blocks}: equally long, every stage >= 1 block")
        if self.image_size < 16:
            raise ValueError(f"image_size must be >= 16, got {self.image_size}")
        if self.horizon < 1 or self.diffusion_steps < 1:
            raise ValueError("horizon and diffusion_steps must be >= 1")
        if self.noise_draws < 1:
            raise ValueError(f"noise_draws must be >= 1, got {self.noise_draws}")
        if self.state_prediction_weight < 0 or self.state_dim < 1:
            raise ValueError(f"state_prediction_weight must be >= 0 and state_dim >= 1, got "
                             f"{self.state_prediction_weight}, {self.state_dim}")

    @property
    def uses_goal(self) -> bool:
        return self.conditioning == "goal"

    @property
    def uses_language(self) -> bool:
        return self.conditioning in ("language", "language_mask")

    @property
    def is_diffusion(self) -> bool:
        return self.action_head == "diffusion"

    @property
    def standardises_actions(self) -> bool:
        return self.action_convention == "bridge"

    @property
    def predicts_state(self) -> bool:
        return self.state_prediction_weight > 0

    @property
    def image_channels(self) -> int:
        return {"goal": 6, "language": 3, "language_mask": 4}[self.conditioning]


# Named configs: the architecture; the trainer's matching settings are in training.policy.
ARCHITECTURES: dict[str, dict[str, Any]] = {
    # The spec's: ResNet-34 (3, 4, 6, 3 blocks; 64-512 channels) at CALVIN's 200 px. For a GPU.
    "paper": dict(image_size=200, widths=(64, 128, 256, 512), blocks=(3, 4, 6, 3), obs_embedding_dim=512),
    # For 2 CPU cores. Measured fwd+bwd of the encoder alone, batch 64, 2 threads (torch 2.13):
    #   64 px, stem stride 2, widths 32-256, 2 blocks/stage: 146 samples/s; 1 block: 284
    #   96 px, stem stride 2, 2 blocks: 70; 1 block: 160; widths 16-128, 2 blocks: 227
    #   96 px, ResNet stem (stride 4), widths 32-256, 1 block/stage: 447
    #   128 px, ResNet stem, 1 block/stage: 289
    # 96 px with ResNet's stride-4 stem keeps twice the pixels of the 64 px probe at a higher
    # rate. Whole training steps (augmentation, head, Adam) run at 170 samples/s (LCBC, FiLM)
    # and 200 (goal-conditioned) in benchmarks/policy_throughput.py: 12k steps of 64 in ~70 min.
    #
    # How it learns in 2-3 CPU hours. The spec's loss alone teaches the encoder little: after
    # 12k steps of 64 (the first shipped checkpoints) a goal-conditioned policy's deterministic
    # chunks reached R^2 0.30 / 0.19 / 0.20 on x / y / z of its own training frames, and the
    # embeddings hardly differed between images. Side by side, one thread each, same data (a
    # gcbc policy, goals 0-24 steps ahead; the state regressed: the first 7 of robot_obs), R^2
    # of x / y / z (gripper sign accuracy) on 256 training frames:
    #   plain regression of the chunk (not a diffusion policy), 1000 steps: 0.26 0.23 0.18 (0.75)
    #   the same plus state prediction, 1000 steps:                          0.40 0.31 0.28 (0.80)
    #   epsilon diffusion, 800 steps (1 or 8 noise draws):                  ~0   ~0   ~0
    #   epsilon, 8 noise draws, state prediction, 1500 steps:                0.32 0.21 0.27 (0.60)
    #   the same at lr 1e-3 instead of 3e-4, 1000 steps:                     0.04 0.00 0.09 (0.69)
    # Global average pooling vs flattening vs a spatial softmax made no difference at 1000 steps.
    # So the cpu config adds the state-prediction loss and draws 8 noisy copies per chunk
    # (the head costs little next to the encoder: 0.53 s per step of 64 either way).
    #
    # 64 px, not 96: the recipe study (scripts/recipe_study.py, docs/benchmarks.md) trained LCBC
    # variants for the same 40 minutes on a CALVIN-scale ABC set and ran each on the same 100
    # chains in D. At 64 px it reached average length 0.33 deterministic / 0.36 sampled, at 96 px
    # 0.14 / 0.30 (regressing the chunk: 0.05; 8-action chunks: 0.14 / 0.13). Much of the lead is
    # one task (turn_on_led's held-out phrasing, 10/12 against 3/11); without it the sampled
    # policies tie. So 64 px is at least as good, and costs less to train and to run.
    "cpu": dict(image_size=64, widths=(32, 64, 128, 256), blocks=(1, 1, 1, 1), noise_draws=8,
                state_prediction_weight=1.0),
    # For tests: trains and samples in seconds.
    "tiny": dict(image_size=32, widths=(8, 16), blocks=(1, 1), obs_embedding_dim=32, head_width=64,
                 head_blocks=1, time_dim=16, noise_draws=2, state_prediction_weight=1.0),
}


def named_config(name: str, conditioning: str, **overrides: Any) -> DiffusionPolicyConfig:
    """The named config for ``conditioning``, with ``overrides`` (e.g. ``image_size=64``) on top."""
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown policy config {name!r}; expected one of {sorted(ARCHITECTURES)}")
    return DiffusionPolicyConfig(conditioning=conditioning, **{**ARCHITECTURES[name], **overrides})
