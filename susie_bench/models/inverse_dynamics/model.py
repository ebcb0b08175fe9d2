"""UniPi's inverse dynamics model: the action that took frame s_t to frame s_t+1.

A ResNet over both frames stacked on the channels (6 + 2 coordinate channels), an MLP, and a
diagonal Gaussian over the 7-d action; :meth:`predict` is its mean. Training uses the policies'
augmentation, one draw shared by both frames.

The loss (:meth:`InverseDynamicsModel.compute_loss`) trains the mean, and through it the ResNet
and the MLP, by squared error; the log standard deviation is a linear read-out of the features
with their gradient stopped, trained by the Gaussian's negative log-likelihood of the recorded
action around the stopped mean. The plain likelihood scales the mean's gradient by 1 / sigma^2,
and its deviation term shapes the shared features: the model learns to predict its own error
before it learns to read the frames (Seitzer et al. 2022, "On the Pitfalls of Heteroscedastic
Uncertainty Estimation", describe the effect). With the cpu config on the ABC data, 1500 steps
of the plain likelihood left the mean's R^2 at 0.0 on every dimension (0.15 on z after 6300
steps of a full run), and so did 3750 steps with only the mean's gradient stopped in the
likelihood; 1500 steps of squared error alone reached 0.29 / 0.69 on x / z.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from susie_bench.models.checkpoint import load_module, save_model_dir
from susie_bench.models.encoders import ResNetEncoder
from susie_bench.models.inverse_dynamics.config import InverseDynamicsConfig
from susie_bench.models.preprocess import ActionStatistics, Augmentation, uint8_to_float


class InverseDynamicsModel(nn.Module):
    kind = "inverse_dynamics"  # config.json's "kind"

    def __init__(self, config: InverseDynamicsConfig):
        super().__init__()
        self.config = config
        self.encoder = ResNetEncoder(6, config.widths, config.blocks, config.groups)
        layers: list[nn.Module] = []
        width = self.encoder.out_dim
        for _ in range(config.mlp_layers):
            layers += [nn.Linear(width, config.mlp_width), nn.LayerNorm(config.mlp_width), nn.SiLU()]
            width = config.mlp_width
        self.mlp = nn.Sequential(*layers)
        self.head = nn.Linear(width, 2 * config.action_dim)  # mean, pre-squash log std
        low, high = config.log_std_range
        with torch.no_grad():  # start at log std 0 (inside the range), not at its midpoint
            self.head.bias[config.action_dim:] = math.log(-low / high) if low < 0 < high else 0.0
        self.action_statistics = ActionStatistics(config.action_dim, config.action_convention == "bridge")
        self.augmentation = Augmentation()

    def set_action_statistics(self, mean: Any, std: Any) -> None:
        """BridgeData-convention actions' mean and deviation: the Gaussian is over standardised
        actions, :meth:`predict` returns them in the data's units."""
        self.action_statistics.set(mean, std)

    # -- model directories -------------------------------------------------------------------
    def save_pretrained(self, path: str | os.PathLike, meta: dict[str, Any], dtype: torch.dtype | None = None,
                        state_dict: dict[str, torch.Tensor] | None = None) -> Path:
        """Config and weights (or ``state_dict``, e.g. the EMA weights) as a model directory."""
        return save_model_dir(path, self.kind, self.config.to_dict(), state_dict or self.state_dict(), meta, dtype)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: torch.device | str = "cpu") -> InverseDynamicsModel:
        """The model (in eval mode) of a model directory; its ``meta`` attribute holds meta.json."""
        return load_module(path, cls.kind, InverseDynamicsConfig, cls, device, "inverse dynamics")

    # -- the distribution ----------------------------------------------------------------------
    def _check(self, images: torch.Tensor) -> None:
        size = self.config.image_size
        if images.dtype != torch.uint8 or images.ndim != 4 or tuple(images.shape[1:]) != (3, size, size):
            raise ValueError(f"expected uint8 frames (B, 3, {size}, {size}) for this inverse dynamics model, got "
                             f"{images.dtype} {tuple(images.shape)}; resize frames to image_size={size}")

    def distribution(self, now: torch.Tensor, after: torch.Tensor, augment: bool = False,
                     generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log standard deviation (B, action_dim) of the action between the uint8
        frames ``now`` and ``after`` (B, 3, S, S)."""
        self._check(now)
        self._check(after)
        frames = [uint8_to_float(now), uint8_to_float(after)]
        if augment:
            frames, _ = self.augmentation(frames, [], generator)
        features = self.mlp(self.encoder(torch.cat(frames, dim=1)))
        dim = self.config.action_dim
        mean = F.linear(features, self.head.weight[:dim], self.head.bias[:dim])
        # the deviation reads the features without shaping them (see the module docstring)
        raw = F.linear(features.detach(), self.head.weight[dim:], self.head.bias[dim:])
        low, high = self.config.log_std_range
        log_std = low + (high - low) * torch.sigmoid(raw)
        return mean, log_std

    def compute_loss(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                     augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """``0.5 * squared error`` of the mean plus the Gaussian's negative log-likelihood around
        the stopped mean (per dimension, averaged; the module docstring says why). Batches as
        :func:`~susie_bench.data.torch_dataset.transition_pairs` gives them:
        ``rgb_static`` (s_t), ``goal_rgb_static`` (s_t+1), ``actions`` (B, 1, 7) (a_t) and
        ``goal_offset`` (1; 0 at a recording's last frame, which has no successor and is left
        out of the loss)."""
        actions = batch["actions"].float()
        if actions.ndim != 3 or tuple(actions.shape[1:]) != (1, self.config.action_dim):
            raise ValueError(f"expected actions (B, 1, {self.config.action_dim}), got {tuple(actions.shape)}")
        mean, log_std = self.distribution(batch["rgb_static"], batch["goal_rgb_static"], augment, generator)
        target = self.action_statistics.standardise(actions[:, 0])
        squared = (target - mean).square()
        nll = 0.5 * squared.detach() / (2 * log_std).exp() + log_std + 0.5 * math.log(2 * math.pi)
        valid = (torch.as_tensor(batch["goal_offset"], device=mean.device) == 1).to(mean.dtype)
        over_valid = lambda x: (x.mean(1) * valid).sum() / valid.sum().clamp_min(1.0)  # noqa: E731
        mse, nll = over_valid(squared), over_valid(nll)
        loss = 0.5 * mse + nll
        return loss, {"loss": float(loss.detach()), "mse": float(mse.detach()), "nll": float(nll.detach())}

    def forward(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """:meth:`compute_loss`, called through the module so a distributed wrapper sees it."""
        return self.compute_loss(batch, generator, augment)

    @torch.no_grad()
    def predict(self, now: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """The mean action (B, action_dim) between uint8 frames ``now`` and ``after``, in the data's units."""
        return self.action_statistics.in_data_units(self.distribution(now, after)[0])
