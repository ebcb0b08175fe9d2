"""The state encoder: static and gripper camera frames -> one feature vector per camera, trained
to regress the simulator's standardised state (:mod:`.config` has the targets).

A policy head that reads these features (:mod:`susie_bench.models.feature_policy`) trains on
features computed once per frame and cached, so it sees its data many times in the CPU time
an end-to-end policy sees it once; the state targets give the frozen encoder what a policy needs
to know (where the arm, the blocks, the door and the drawer are) from every frame of the play
data, labelled or not.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from susie_bench.models.checkpoint import load_module, save_model_dir
from susie_bench.models.encoders import ResNetEncoder
from susie_bench.models.preprocess import uint8_to_float
from susie_bench.models.state_encoder.config import StateEncoderConfig, state_targets

CAMERAS = ("rgb_static", "rgb_gripper")


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """DrQ's augmentation: each image of (B, C, H, W) padded by ``pad`` pixels (replicating the
    border) and cropped back to (H, W) at a random integer offset drawn from ``generator``."""
    if pad == 0:
        return images
    b, _, h, w = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    offsets = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator, device=images.device).tolist()
    return torch.stack([padded[k, :, dy:dy + h, dx:dx + w] for k, (dy, dx) in enumerate(offsets)])


class StateEncoder(nn.Module):
    kind = "state_encoder"  # config.json's "kind"

    def __init__(self, config: StateEncoderConfig):
        super().__init__()
        self.config = config
        c = config
        if c.trunk == "separate":
            self.static_net = ResNetEncoder(3, c.widths, c.blocks, c.groups)
            self.gripper_net = ResNetEncoder(3, c.camera_widths, c.camera_blocks, c.groups)
            static_out, gripper_out = self.static_net.out_dim, self.gripper_net.out_dim
        else:
            self.trunk = ResNetEncoder(3, c.widths, c.blocks, c.groups, cond_dim=c.camera_dim)
            self.camera = nn.Embedding(2, c.camera_dim)
            static_out = gripper_out = self.trunk.out_dim
        self.static_proj = nn.Sequential(nn.Linear(static_out, c.feature_dim), nn.LayerNorm(c.feature_dim))
        self.gripper_proj = nn.Sequential(nn.Linear(gripper_out, c.feature_dim), nn.LayerNorm(c.feature_dim))
        self.state_head = nn.Linear(2 * c.feature_dim, c.target_dim)
        self.static_state_head = nn.Linear(c.feature_dim, c.target_dim) if c.static_head_weight > 0 else None
        mean = torch.tensor(c.target_mean) if c.target_mean is not None else torch.zeros(c.target_dim)
        std = torch.tensor(c.target_std) if c.target_std is not None else torch.ones(c.target_dim)
        self.register_buffer("target_mean", mean.float(), persistent=False)  # the config holds them
        self.register_buffer("target_std", std.float().clamp_min(1e-6), persistent=False)

    # -- model directories ---------------------------------------------------------------------------
    def save_pretrained(self, path: str | os.PathLike, meta: dict[str, Any], dtype: torch.dtype | None = None,
                        state_dict: dict[str, torch.Tensor] | None = None) -> Path:
        return save_model_dir(path, self.kind, self.config.to_dict(), state_dict or self.state_dict(), meta, dtype)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: torch.device | str = "cpu") -> StateEncoder:
        """The encoder (eval mode) of a model directory; its ``meta`` attribute holds meta.json."""
        return load_module(path, cls.kind, StateEncoderConfig, cls, device, "state encoder")

    def digest(self) -> str:
        """sha256 of the config and of the weights rounded to float16: the same for a model and
        its fp16 export, different for other weights. A policy head records the digest of the
        encoder whose features it learned from."""
        h = hashlib.sha256(json.dumps(self.config.to_dict(), sort_keys=True).encode())
        for key, value in sorted(self.state_dict().items()):
            h.update(key.encode())
            h.update(value.detach().to("cpu", torch.float16).contiguous().numpy().tobytes())
        return h.hexdigest()

    # -- features ----------------------------------------------------------------------------------
    def _check(self, images: torch.Tensor, size: int, key: str) -> None:
        if images.dtype != torch.uint8 or tuple(images.shape[-3:]) != (3, size, size):
            raise ValueError(f"expected uint8 {key} images (B, 3, {size}, {size}) for this encoder, got "
                             f"{images.dtype} {tuple(images.shape)}")

    def _embed(self, images: torch.Tensor, camera: int) -> torch.Tensor:
        """Float images in [-1, 1] of one camera (0 static, 1 gripper) -> (B, feature_dim)."""
        if self.config.trunk == "separate":
            net, proj = (self.static_net, self.static_proj) if camera == 0 else (self.gripper_net, self.gripper_proj)
            return proj(net(images))
        cond = self.camera.weight[camera].expand(len(images), -1)
        proj = self.static_proj if camera == 0 else self.gripper_proj
        return proj(self.trunk(images, cond))

    def static_features(self, rgb_static: torch.Tensor) -> torch.Tensor:
        """uint8 (B, 3, S, S) static camera frames (or goal images) -> (B, feature_dim)."""
        self._check(rgb_static, self.config.static_size, "rgb_static")
        return self._embed(uint8_to_float(rgb_static), 0)

    def gripper_features(self, rgb_gripper: torch.Tensor) -> torch.Tensor:
        self._check(rgb_gripper, self.config.gripper_size, "rgb_gripper")
        return self._embed(uint8_to_float(rgb_gripper), 1)

    def features(self, rgb_static: torch.Tensor, rgb_gripper: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(static feature, gripper feature) of a batch of frames, no augmentation."""
        return self.static_features(rgb_static), self.gripper_features(rgb_gripper)

    # -- the state ---------------------------------------------------------------------------------
    def standardised_targets(self, robot_obs: torch.Tensor, scene_obs: torch.Tensor) -> torch.Tensor:
        targets = state_targets(robot_obs.float(), scene_obs.float(), self.config.angles)
        return (targets - self.target_mean) / self.target_std

    def predict_state(self, static: torch.Tensor, gripper: torch.Tensor, static_only: bool = False) -> torch.Tensor:
        """The targets (unstandardised, :func:`state_targets`' layout) predicted from features."""
        if static_only:
            if self.static_state_head is None:
                raise ValueError("this encoder has no static-only state head (static_head_weight 0)")
            z = self.static_state_head(static)
        else:
            z = self.state_head(torch.cat([static, gripper], dim=1))
        return z * self.target_std + self.target_mean

    def compute_loss(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                     augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        c = self.config
        self._check(batch["rgb_static"], c.static_size, "rgb_static")
        self._check(batch["rgb_gripper"], c.gripper_size, "rgb_gripper")
        static, gripper = uint8_to_float(batch["rgb_static"]), uint8_to_float(batch["rgb_gripper"])
        if augment:
            static, gripper = random_shift(static, c.shift, generator), random_shift(gripper, c.shift, generator)
        fs, fg = self._embed(static, 0), self._embed(gripper, 1)
        target = self.standardised_targets(batch["robot_obs"], batch["scene_obs"])
        error = F.mse_loss if c.loss == "mse" else F.smooth_l1_loss
        state_loss = error(self.state_head(torch.cat([fs, fg], dim=1)), target)
        info = {"state_loss": float(state_loss.detach())}
        loss = state_loss
        if self.static_state_head is not None:
            static_loss = error(self.static_state_head(fs), target)
            loss = loss + c.static_head_weight * static_loss
            info["static_state_loss"] = float(static_loss.detach())
        info["loss"] = float(loss.detach())
        return loss, info

    def forward(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """:meth:`compute_loss` (a training step calls the module, so that DDP sees the call)."""
        return self.compute_loss(batch, generator, augment)
