"""The inverse dynamics model's configuration, and the named configs ``paper``, ``cpu`` and ``tiny``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from susie_bench.models.config import ACTION_CONVENTIONS, ModelConfig


@dataclass(frozen=True)
class InverseDynamicsConfig(ModelConfig):
    """UniPi's inverse dynamics pi(a_t | s_t, s_t+1): a ResNet (GroupNorm,
    :class:`~susie_bench.models.encoders.ResNetEncoder`) over the two frames stacked on the
    channels, an MLP of ``mlp_layers`` x ``mlp_width``, and a Gaussian head (mean and log standard
    deviation per action dimension: the mean trained by squared error, the deviation by the
    negative log-likelihood; acting takes the mean).

    Fields:
        image_size: the side (px) of both frames; frames are resized to it.
        widths, blocks, groups: the ResNet's stages (basic blocks).
        mlp_width, mlp_layers: the MLP after the ResNet's pooled features.
        action_dim: 7 (CALVIN's relative actions, or BridgeData's).
        action_convention: ``"calvin"`` (the actions as they are) or ``"bridge"`` (standardised
            with the training data's statistics, saved with the weights; see
            :data:`susie_bench.models.config.ACTION_CONVENTIONS`).
        log_std_range: the predicted log standard deviation is squashed into this range, so the
            likelihood cannot blow up on a perfectly predicted dimension (the gripper).
    """

    image_size: int = 128
    widths: tuple[int, ...] = (64, 128, 256, 512)
    blocks: tuple[int, ...] = (3, 4, 6, 3)
    groups: int = 8
    mlp_width: int = 256
    mlp_layers: int = 3
    action_dim: int = 7
    log_std_range: tuple[float, float] = (-5.0, 1.0)
    action_convention: str = "calvin"

    LATER_FIELDS = {"action_convention": "calvin"}

    def __post_init__(self) -> None:
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        object.__setattr__(self, "blocks", tuple(int(b) for b in self.blocks))
        object.__setattr__(self, "log_std_range", tuple(float(v) for v in self.log_std_range))
        if len(self.widths) != len(self.blocks) or not self.widths or min(self.blocks) < 1:
            raise ValueError(f"widths {self.widths} and blocks {self.blocks}: equally long, every stage >= 1 block")
        if self.image_size < 16 or self.mlp_layers < 1 or self.mlp_width < 1:
            raise ValueError("image_size >= 16, mlp_layers >= 1 and mlp_width >= 1 are needed")
        if self.action_convention not in ACTION_CONVENTIONS:
            raise ValueError(f"action_convention must be one of {ACTION_CONVENTIONS}, got {self.action_convention!r}")
        low, high = self.log_std_range
        if not low < high:
            raise ValueError(f"log_std_range must be (low, high) with low < high, got {self.log_std_range}")


# Named configs; the trainer's matching settings are in training.unipi.TRAIN_PRESETS["inverse-dynamics"].
CONFIGS: dict[str, dict[str, Any]] = {
    # The UniPi paper's ResNet-50 + 3 x 256 MLP, at the video model's 128 px: ResNet-50's stage
    # depths (3, 4, 6, 3) and widths, in basic blocks (the encoder has no bottleneck block:
    # ResNet-34). For a GPU.
    "paper": dict(),
    # For 2 CPU cores: the cpu policies' encoder (one basic block per stage, 32-256; 160-200
    # samples/s for their whole training step, models/diffusion_policy/config.py) at the cpu
    # video model's 48 px, so the generated frames need no resizing.
    "cpu": dict(image_size=48, widths=(32, 64, 128, 256), blocks=(1, 1, 1, 1)),
    # For tests: trains in seconds.
    "tiny": dict(image_size=16, widths=(8, 16), blocks=(1, 1), mlp_width=32, mlp_layers=1),
}


def named_config(name: str, **overrides: Any) -> InverseDynamicsConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown inverse dynamics config {name!r}; expected one of {sorted(CONFIGS)}")
    return InverseDynamicsConfig(**{**CONFIGS[name], **overrides})
