"""Observation images <-> model tensors, and the training augmentation.

Batches hold images as uint8 (B, 3, S, S); the models turn them into floats in [-1, 1]
(:func:`uint8_to_float`). Frames are first resized to
the model's side S with :func:`susie_bench.data.images.resize_rgb`, the resize the collector
uses to store small frames, so training and acting see the same pixels.

The augmentation (SuSIE's policy recipe): a random resized crop (area 0.8-1, aspect 0.9-1.1,
back to the same size) and colour jitter (brightness 0.2, contrast, saturation 0.8-1.2, hue
0.1), one draw per sample shared by every image of that sample (observation, goal, mask) so
that the goal still matches the observation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from susie_bench.data.images import resize_rgb


def frames_to_batch(frames: Sequence[np.ndarray] | np.ndarray, size: int) -> torch.Tensor:
    """uint8 (H, W, 3) frames -> uint8 (B, 3, size, size), as the models' batches hold images."""
    stacked = np.stack([resize_rgb(np.asarray(frame), size) for frame in frames])
    return torch.from_numpy(stacked).permute(0, 3, 1, 2).contiguous()


def set_statistics(mean_buffer: torch.Tensor, std_buffer: torch.Tensor, mean, std, what: str) -> None:
    """Copy a mean and standard deviation (the data's, for standardising ``what``) into a model's
    buffers, the deviation floored at 1e-6; ValueError on a wrong length."""
    mean, std = (torch.as_tensor(v, dtype=torch.float32).reshape(-1) for v in (mean, std))
    size = len(mean_buffer)
    if len(mean) != size or len(std) != size:
        raise ValueError(f"{what} statistics of {len(mean)}/{len(std)} values for {size}-d {what}")
    mean_buffer.copy_(mean)
    std_buffer.copy_(std.clamp_min(1e-6))


class ActionStatistics(nn.Module):
    """The actions' mean and standard deviation, for models that learn standardised actions
    (BridgeData's convention): set from the training data, saved with the weights. Built with
    ``standardises=False`` (CALVIN's convention: actions used as they are) it holds nothing and
    passes actions through."""

    def __init__(self, action_dim: int, standardises: bool):
        super().__init__()
        self.standardises = standardises
        if standardises:
            self.register_buffer("mean", torch.zeros(action_dim))
            self.register_buffer("std", torch.ones(action_dim))

    def set(self, mean, std) -> None:
        if not self.standardises:
            raise ValueError("this model uses its actions as they are (CALVIN's convention); "
                             "only a BridgeData-convention model takes action statistics")
        set_statistics(self.mean, self.std, mean, std, "action")

    def standardise(self, actions: torch.Tensor) -> torch.Tensor:
        return (actions - self.mean) / self.std if self.standardises else actions

    def in_data_units(self, actions: torch.Tensor) -> torch.Tensor:
        return actions * self.std + self.mean if self.standardises else actions


def uint8_to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 (B, C, H, W) -> float in [-1, 1]."""
    return images.float().div(127.5).sub(1.0)


@dataclass(frozen=True)
class Augmentation:
    crop_scale: tuple[float, float] = (0.8, 1.0)
    crop_ratio: tuple[float, float] = (0.9, 1.1)
    brightness: float = 0.2
    contrast: tuple[float, float] = (0.8, 1.2)
    saturation: tuple[float, float] = (0.8, 1.2)
    hue: float = 0.1

    def __call__(self, rgb: Sequence[torch.Tensor], other: Sequence[torch.Tensor] = (),
                 generator: torch.Generator | None = None) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Crop every tensor (B, C, H, W) of ``rgb`` and ``other`` with the same per-sample
        draw, and colour-jitter those of ``rgb`` (images in [-1, 1]) with the same draw."""
        batch = rgb[0].shape[0]
        device = rgb[0].device

        def uniform(low: float, high: float) -> torch.Tensor:
            return low + (high - low) * torch.rand(batch, generator=generator, device=device)

        # Random resized crop as an affine sampling grid: the crop's size and centre, in the
        # [-1, 1] coordinates that affine_grid uses.
        area = uniform(*self.crop_scale)
        aspect = torch.exp(uniform(math.log(self.crop_ratio[0]), math.log(self.crop_ratio[1])))
        width, height = (area * aspect).sqrt().clamp(max=1.0), (area / aspect).sqrt().clamp(max=1.0)
        cx, cy = (2 * torch.rand(batch, generator=generator, device=device) - 1) * (1 - width), \
                 (2 * torch.rand(batch, generator=generator, device=device) - 1) * (1 - height)
        theta = torch.zeros(batch, 2, 3, device=device)
        theta[:, 0, 0], theta[:, 0, 2], theta[:, 1, 1], theta[:, 1, 2] = width, cx, height, cy

        def crop(x: torch.Tensor) -> torch.Tensor:
            grid = F.affine_grid(theta.to(x.dtype), list(x.shape), align_corners=False)
            return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)

        factors = (uniform(1 - self.brightness, 1 + self.brightness), uniform(*self.contrast),
                   uniform(*self.saturation), uniform(-self.hue, self.hue))
        return [jitter(crop(x), *factors).contiguous() for x in rgb], [crop(x) for x in other]


# RGB <-> YIQ: hue is the angle in the IQ plane, so a hue shift is a rotation there.
_RGB_TO_YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ_TO_RGB = torch.linalg.inv(_RGB_TO_YIQ)


def jitter(images: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor, saturation: torch.Tensor,
           hue: torch.Tensor) -> torch.Tensor:
    """Colour jitter of (B, 3, H, W) images in [-1, 1] by per-sample factors (brightness,
    contrast and saturation multiply; hue is a fraction of a full turn)."""
    x = (images + 1) / 2
    x = (x * brightness[:, None, None, None]).clamp(0, 1)
    gray_weights = _RGB_TO_YIQ[0].to(x)[None, :, None, None]
    mean = (x * gray_weights).sum(1, keepdim=True).mean(dim=(2, 3), keepdim=True)
    x = ((x - mean) * contrast[:, None, None, None] + mean).clamp(0, 1)
    gray = (x * gray_weights).sum(1, keepdim=True)
    x = ((x - gray) * saturation[:, None, None, None] + gray).clamp(0, 1)
    angle = 2 * math.pi * hue
    cos, sin = angle.cos(), angle.sin()
    rotation = torch.zeros(len(hue), 3, 3, device=x.device, dtype=x.dtype)
    rotation[:, 0, 0] = 1
    rotation[:, 1, 1], rotation[:, 1, 2], rotation[:, 2, 1], rotation[:, 2, 2] = cos, -sin, sin, cos
    transform = _YIQ_TO_RGB.to(x) @ rotation @ _RGB_TO_YIQ.to(x)  # (B, 3, 3)
    x = torch.einsum("bij,bjhw->bihw", transform, x).clamp(0, 1)
    return x * 2 - 1
