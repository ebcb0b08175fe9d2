"""The feature policy's configuration and the named configs ``cpu``, ``paper`` and ``tiny``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from susie_bench.models.config import ModelConfig

CONDITIONINGS = ("language", "goal")
COND_MODES = ("concat", "film")
HEADS = ("regression", "gmm")
PROPRIO_DIM = 18  # robot_obs with sin/cos of the TCP's euler angles (state_encoder.encode_robot)


@dataclass(frozen=True)
class FeaturePolicyConfig(ModelConfig):
    """An MLP from [static feature, gripper feature, standardised proprioception, condition]
    to a chunk of ``horizon`` CALVIN relative actions (6 continuous values and the gripper).

    ``conditioning``: ``"language"`` (the 384-d instruction embedding: LCBC) or ``"goal"`` (the
    goal image's static-camera feature: GCBC, SuSIE's low level, Oracle GCBC).
    ``cond_mode``: the condition concatenated to the input (``"concat"``), or also FiLM after
    every residual block (``"film"``).
    ``head``: ``"regression"`` (deterministic: L1 on the continuous values) or ``"gmm"`` (a
    mixture of ``mixtures`` diagonal Gaussians over the whole chunk, trained by likelihood and
    sampled when acting, so the same frame need not give the same chunk); both predict the
    gripper (open > 0) by a logistic loss.
    ``feature_noise``: the standard deviation of Gaussian noise added to the (LayerNorm-ed)
    input features in training, an augmentation for features cached once per frame.
    """

    conditioning: str
    static_dim: int = 256
    gripper_dim: int = 256
    proprio_dim: int = PROPRIO_DIM
    lang_dim: int = 384
    cond_mode: str = "concat"
    width: int = 512
    blocks: int = 3
    dropout: float = 0.1
    horizon: int = 4
    action_dim: int = 7
    head: str = "regression"
    mixtures: int = 5
    min_std: float = 0.01
    gripper_weight: float = 0.5
    feature_noise: float = 0.0
    # Standardisation of the proprioception (from the training split; None: 0 and 1).
    proprio_mean: tuple[float, ...] | None = None
    proprio_std: tuple[float, ...] | None = None
    # StateEncoder.digest() of the encoder whose features the head learned from ("" unknown).
    encoder_digest: str = ""

    def __post_init__(self) -> None:
        if self.conditioning not in CONDITIONINGS:
            raise ValueError(f"conditioning must be one of {CONDITIONINGS}, got {self.conditioning!r}")
        if self.cond_mode not in COND_MODES:
            raise ValueError(f"cond_mode must be one of {COND_MODES}, got {self.cond_mode!r}")
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {HEADS}, got {self.head!r}")
        if min(self.width, self.horizon, self.mixtures, self.static_dim, self.gripper_dim) < 1 or self.blocks < 0:
            raise ValueError("width, horizon, mixtures and feature sizes must be >= 1, blocks >= 0")
        if self.action_dim != 7:
            raise ValueError(f"action_dim must be 7 (CALVIN's relative actions), got {self.action_dim}")
        if not (0 <= self.dropout < 1 and self.min_std > 0 and self.feature_noise >= 0 and self.gripper_weight >= 0):
            raise ValueError("dropout in [0, 1), min_std > 0, feature_noise and gripper_weight >= 0")
        for name in ("proprio_mean", "proprio_std"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(float(v) for v in value))
                if len(getattr(self, name)) != self.proprio_dim:
                    raise ValueError(f"{name} has {len(value)} values for proprio_dim {self.proprio_dim}")

    @property
    def cond_dim(self) -> int:
        return self.lang_dim if self.conditioning == "language" else self.static_dim

    @property
    def stochastic(self) -> bool:
        return self.head == "gmm"


# Named configs: the architecture; the trainer's settings are in training.feature_policy.
ARCHITECTURES: dict[str, dict[str, Any]] = {
    # 3 residual blocks of 512 (about 6.5M parameters): thousands of samples a second on 2 cores.
    "cpu": dict(),
    "paper": dict(width=1024, blocks=4),
    "tiny": dict(width=32, blocks=1, mixtures=2),
}


def named_config(name: str, conditioning: str, **overrides: Any) -> FeaturePolicyConfig:
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown feature policy config {name!r}; expected one of {sorted(ARCHITECTURES)}")
    return FeaturePolicyConfig(conditioning=conditioning, **{**ARCHITECTURES[name], **overrides})
