"""Image encoder of the SuSIE policy family: a ResNet with GroupNorm over the observation (and
goal, and mask) channels plus two xy-coordinate channels, with optional FiLM conditioning after
every residual block (LCBC's language input).

GroupNorm rather than BatchNorm because the policy acts one frame at a time and trains with
small per-device batches; the coordinate channels let a global-average-pooled encoder keep
where things are.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def coordinate_channels(batch: int, height: int, width: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """(batch, 2, height, width): x and y, each running from -1 to 1 across the image."""
    ys = torch.linspace(-1.0, 1.0, height, device=device, dtype=dtype)
    xs = torch.linspace(-1.0, 1.0, width, device=device, dtype=dtype)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([grid_x, grid_y]).expand(batch, 2, height, width)


class FiLM(nn.Module):
    """x * (1 + gamma(c)) + beta(c), both projections zero-initialised so that a new FiLM layer
    starts as the identity."""

    def __init__(self, cond_dim: int, channels: int):
        super().__init__()
        self.proj = nn.Linear(cond_dim, 2 * channels)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.proj(cond)[:, :, None, None].chunk(2, dim=1)
        return x * (1 + gamma) + beta


def _norm(channels: int, groups: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(groups, channels), channels)


class ResidualBlock(nn.Module):
    """ResNet's basic block (two 3x3 convolutions), GroupNorm instead of BatchNorm."""

    def __init__(self, in_channels: int, channels: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride, 1, bias=False)
        self.norm1 = _norm(channels, groups)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1, bias=False)
        self.norm2 = _norm(channels, groups)
        self.shortcut = nn.Identity()
        if stride != 1 or in_channels != channels:
            self.shortcut = nn.Sequential(nn.Conv2d(in_channels, channels, 1, stride, bias=False), _norm(channels, groups))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.norm1(self.conv1(x)))
        return torch.relu(self.norm2(self.conv2(y)) + self.shortcut(x))


class ResNetEncoder(nn.Module):
    """(B, in_channels, H, W) images in [-1, 1] -> (B, widths[-1]) features.

    ``blocks`` residual blocks per stage (ResNet-18: 2, 2, 2, 2; ResNet-34: 3, 4, 6, 3), each
    stage after the first halving the resolution; the stem is ResNet's 7x7 stride-2
    convolution and 3x3 max pool. With ``cond_dim`` a FiLM layer follows every block.
    """

    def __init__(self, in_channels: int, widths: Sequence[int], blocks: Sequence[int], groups: int = 8,
                 cond_dim: int | None = None):
        super().__init__()
        if len(widths) != len(blocks) or not widths:
            raise ValueError(f"widths {tuple(widths)} and blocks {tuple(blocks)} must be equally long and non-empty")
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels + 2, widths[0], 7, 2, 3, bias=False), _norm(widths[0], groups), nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),
        )
        self.blocks = nn.ModuleList()
        self.films = nn.ModuleList() if cond_dim else None
        channels = widths[0]
        for stage, (width, count) in enumerate(zip(widths, blocks)):
            for k in range(count):
                self.blocks.append(ResidualBlock(channels, width, 2 if (k == 0 and stage > 0) else 1, groups))
                if self.films is not None:
                    self.films.append(FiLM(cond_dim, width))
                channels = width
        self.out_dim = channels

    def forward(self, images: torch.Tensor, cond: torch.Tensor | None = None) -> torch.Tensor:
        b, _, h, w = images.shape
        x = self.stem(torch.cat([images, coordinate_channels(b, h, w, images.device, images.dtype)], dim=1))
        for k, block in enumerate(self.blocks):
            x = block(x)
            if self.films is not None:
                x = self.films[k](x, cond)
        return x.mean(dim=(2, 3))
