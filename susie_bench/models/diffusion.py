"""The denoising loss that the image-space diffusion models (the subgoal model, UniPi's video
model) train with, for any of diffusers' prediction types."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F


def denoising_loss(scheduler, prediction_type: str, target: torch.Tensor,
                   predict: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """Mean squared error of ``predict(noisy, t)`` against what ``prediction_type`` asks of it
    (the noise for "epsilon", ``target`` for "sample", the velocity for "v_prediction"), with
    ``target`` noised by ``scheduler`` at timesteps drawn uniformly per sample (first the
    timesteps, then the noise, from ``generator``)."""
    b, device = len(target), target.device
    t = torch.randint(0, scheduler.config.num_train_timesteps, (b,), generator=generator, device=device)
    noise = torch.randn(target.shape, generator=generator, device=device)
    predicted = predict(scheduler.add_noise(target, noise, t), t)
    if prediction_type == "epsilon":
        goal = noise
    elif prediction_type == "sample":
        goal = target
    elif prediction_type == "v_prediction":
        goal = scheduler.get_velocity(target, noise, t)
    else:
        raise ValueError(f"unknown prediction type {prediction_type!r}; expected epsilon, sample or v_prediction")
    return F.mse_loss(predicted.float(), goal)
