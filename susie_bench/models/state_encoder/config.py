"""The state encoder's configuration, the simulator-state targets it regresses, and the named
configs ``cpu``, ``paper`` and ``tiny``.

The targets (:func:`state_targets`) are CALVIN's ``robot_obs`` (15: TCP xyz, TCP euler, gripper
width, 7 joints, gripper action) and ``scene_obs`` (24: sliding door, drawer, button, switch,
lightbulb, LED, then three blocks, each xyz + euler). The TCP's roll sits at +-pi (it wraps:
its standard deviation over the play data is 3.1 rad) and the blocks' euler angles wrap too, so
with ``angles="sincos"`` every euler angle becomes its sine and cosine (15 -> 18 and 24 -> 33
values); ``angles="raw"`` regresses them as they are. Each target is standardised by the mean
and standard deviation of the training split, which the trainer stores in the config.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from susie_bench.models.config import ModelConfig

ANGLE_MODES = ("sincos", "raw")
TRUNKS = ("separate", "shared")
LOSSES = ("mse", "smooth_l1")
ROBOT_DIM, SCENE_DIM = 15, 24
# Euler angles (start, end) in robot_obs and scene_obs.
ROBOT_ANGLES = ((3, 6),)
SCENE_ANGLES = ((9, 12), (15, 18), (21, 24))


def _encode(x: Any, angles: tuple[tuple[int, int], ...], mode: str) -> Any:
    """``x`` (..., n) with the ``angles`` slices replaced by (sin, cos) pairs (mode sincos);
    numpy arrays or torch tensors."""
    if mode == "raw":
        return x
    if mode not in ANGLE_MODES:
        raise ValueError(f"angles must be one of {ANGLE_MODES}, got {mode!r}")
    is_numpy = isinstance(x, np.ndarray)
    cat = (lambda parts: np.concatenate(parts, axis=-1)) if is_numpy else (
        lambda parts: __import__("torch").cat(parts, dim=-1))
    sin, cos = (np.sin, np.cos) if is_numpy else (lambda v: v.sin(), lambda v: v.cos())
    parts, pos = [], 0
    for start, end in angles:
        parts += [x[..., pos:start], sin(x[..., start:end]), cos(x[..., start:end])]
        pos = end
    parts.append(x[..., pos:])
    return cat(parts)


def encode_robot(robot_obs: Any, angles: str = "sincos") -> Any:
    """robot_obs (..., 15) -> (..., 18) with sin/cos of the TCP's euler angles (or as is)."""
    return _encode(robot_obs, ROBOT_ANGLES, angles)


def encode_scene(scene_obs: Any, angles: str = "sincos") -> Any:
    """scene_obs (..., 24) -> (..., 33) with sin/cos of the blocks' euler angles (or as is)."""
    return _encode(scene_obs, SCENE_ANGLES, angles)


def state_targets(robot_obs: Any, scene_obs: Any, angles: str = "sincos") -> Any:
    """The encoder's (unstandardised) regression targets: robot then scene, angles encoded."""
    robot, scene = encode_robot(robot_obs, angles), encode_scene(scene_obs, angles)
    if isinstance(robot, np.ndarray):
        return np.concatenate([robot, scene], axis=-1)
    import torch

    return torch.cat([robot, scene], dim=-1)


def target_groups(angles: str = "sincos") -> dict[str, list[int]]:
    """The columns of :func:`state_targets` per state group (what the trainer reports R^2 of)."""
    per = 2 if angles == "sincos" else 1
    robot = {"arm xyz": [0, 1, 2], "arm rotation": list(range(3, 3 + 3 * per))}
    pos = 3 + 3 * per
    robot |= {"gripper width": [pos], "arm joints": list(range(pos + 1, pos + 8)), "gripper action": [pos + 8]}
    scene_at = pos + 9
    scene = {"sliding door": [0], "drawer": [1], "button, switch": [2, 3], "lightbulb, led": [4, 5]}
    block_xyz, block_rot, col = [], [], 6
    for _ in range(3):
        block_xyz += [col, col + 1, col + 2]
        block_rot += list(range(col + 3, col + 3 + 3 * per))
        col += 3 + 3 * per
    scene |= {"block xyz": block_xyz, "block rotation": block_rot}
    return robot | {name: [scene_at + c for c in cols] for name, cols in scene.items()}


@dataclass(frozen=True)
class StateEncoderConfig(ModelConfig):
    """Two cameras, each through a ResNet (:class:`~susie_bench.models.encoders.ResNetEncoder`)
    to a ``feature_dim`` vector (a linear projection and LayerNorm): the features a policy head
    reads. ``trunk="separate"``: a network per camera (``gripper_widths`` / ``gripper_blocks``
    for the gripper camera's, default the static camera's); ``"shared"``: one network for both,
    told the camera by FiLM from a learned camera embedding, with a projection per camera.

    Training only: a linear head regresses the standardised state from both features, and
    (``static_head_weight`` > 0) a second one from the static camera's feature alone, so that
    a goal image (SuSIE's subgoals show the static camera only) is described by its feature
    too. Random-shift augmentation (DrQ: pad ``shift`` pixels by replication, crop back).
    """

    static_size: int = 96
    gripper_size: int = 64
    widths: tuple[int, ...] = (32, 64, 128, 256)
    blocks: tuple[int, ...] = (1, 1, 1, 1)
    gripper_widths: tuple[int, ...] | None = None
    gripper_blocks: tuple[int, ...] | None = None
    groups: int = 8
    trunk: str = "separate"
    camera_dim: int = 16
    feature_dim: int = 256
    angles: str = "sincos"
    loss: str = "mse"
    static_head_weight: float = 0.5
    shift: int = 4
    # Standardisation of the targets (from the training split; None: 0 and 1).
    target_mean: tuple[float, ...] | None = None
    target_std: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("widths", "blocks", "gripper_widths", "gripper_blocks"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(int(v) for v in value))
        for name in ("target_mean", "target_std"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(float(v) for v in value))
        if len(self.widths) != len(self.blocks) or not self.widths or min(self.blocks) < 1:
            raise ValueError(f"widths {self.widths} and blocks {self.blocks}: equally long, every stage >= 1 block")
        if len(self.camera_widths) != len(self.camera_blocks) or min(self.camera_blocks) < 1:
            raise ValueError("gripper_widths and gripper_blocks: equally long, every stage >= 1 block")
        if self.trunk not in TRUNKS:
            raise ValueError(f"trunk must be one of {TRUNKS}, got {self.trunk!r}")
        if self.trunk == "shared" and (self.gripper_widths or self.gripper_blocks):
            raise ValueError("a shared trunk has one set of widths: leave gripper_widths/gripper_blocks unset")
        if self.angles not in ANGLE_MODES:
            raise ValueError(f"angles must be one of {ANGLE_MODES}, got {self.angles!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if min(self.static_size, self.gripper_size) < 16 or self.feature_dim < 1 or self.shift < 0:
            raise ValueError("image sizes must be >= 16, feature_dim >= 1 and shift >= 0")
        if self.static_head_weight < 0:
            raise ValueError(f"static_head_weight must be >= 0, got {self.static_head_weight}")
        for name in ("target_mean", "target_std"):
            value = getattr(self, name)
            if value is not None and len(value) != self.target_dim:
                raise ValueError(f"{name} has {len(value)} values, the targets {self.target_dim}")

    @property
    def camera_widths(self) -> tuple[int, ...]:
        """The gripper camera's network widths."""
        return self.gripper_widths or self.widths

    @property
    def camera_blocks(self) -> tuple[int, ...]:
        return self.gripper_blocks or self.blocks

    @property
    def target_dim(self) -> int:
        return len(state_targets(np.zeros(ROBOT_DIM), np.zeros(SCENE_DIM), self.angles))


# Named configs: the architecture; the trainer's settings are in training.state_encoder.
ARCHITECTURES: dict[str, dict[str, Any]] = {
    # For 2 CPU cores: the cpu diffusion policy's encoder (one block per stage, 32-256) for each
    # camera, static at 96 px, gripper at 64. The measurements that chose it are in
    # docs/training.md (state encoder).
    "cpu": dict(),
    # For a GPU: ResNet-18's stages at 128 px (static) and 84 (the gripper camera's own size).
    "paper": dict(static_size=128, gripper_size=84, widths=(64, 128, 256, 512), blocks=(2, 2, 2, 2), feature_dim=512),
    # For tests.
    "tiny": dict(static_size=32, gripper_size=16, widths=(8, 16), blocks=(1, 1), feature_dim=16, camera_dim=4),
}


def named_config(name: str, **overrides: Any) -> StateEncoderConfig:
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown state encoder config {name!r}; expected one of {sorted(ARCHITECTURES)}")
    return StateEncoderConfig(**{**ARCHITECTURES[name], **overrides})
