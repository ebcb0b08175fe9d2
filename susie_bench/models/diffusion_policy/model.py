"""The diffusion policy: a ResNet encoder of the observation (with the goal image stacked on its
channels, or the instruction by FiLM) and a DDPM head over chunks of future actions (or, with
``config.action_head == "regression"``, an MLP that regresses the chunk: the recipe study's
alternative, trained with the L1 error and acting on its one prediction).

Training (:meth:`DiffusionPolicy.compute_loss`): noise a chunk of ``horizon`` recorded actions
at a random step of diffusers' ``DDPMScheduler`` (cosine schedule, ``diffusion_steps`` steps;
``noise_draws`` independent draws per sample, all on the sample's one embedding) and regress
the noise (epsilon prediction), the squared error summed over action dimensions.
With ``config.state_prediction_weight`` > 0 the loss adds that weight times the mean squared
error of a linear prediction of the standardised robot state (observation, and goal) from the
embedding: training-only, a direct signal for the encoder.

Sampling (:meth:`DiffusionPolicy.sample`): ``diffusion_steps`` reverse steps from Gaussian noise,
each sample drawn from its own ``torch.Generator`` (so a chain's actions do not depend on
which other chains share its batch), or deterministically (``generators=None``: start at zero
and add no noise, every step the posterior mean), as SuSIE's CALVIN evaluation does.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from diffusers import DDPMScheduler
from torch import nn

from susie_bench.models.checkpoint import load_module, save_model_dir
from susie_bench.models.diffusion_policy.config import DiffusionPolicyConfig
from susie_bench.models.encoders import ResNetEncoder
from susie_bench.models.preprocess import ActionStatistics, Augmentation, set_statistics, uint8_to_float


class ZeroNoiseDDPMScheduler(DDPMScheduler):
    """DDPM whose reverse steps add no noise: each step returns the posterior mean."""

    def _get_variance(self, t, predicted_variance=None, variance_type=None):  # noqa: ANN001 - diffusers' signature
        return torch.zeros(())


class FourierTimeEmbedding(nn.Module):
    """Learned Fourier features of the diffusion step, then an MLP."""

    def __init__(self, dim: int):
        super().__init__()
        self.frequencies = nn.Parameter(torch.randn(dim // 2) * 0.2)
        self.mlp = nn.Sequential(nn.Linear(2 * (dim // 2), 2 * dim), nn.SiLU(), nn.Linear(2 * dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        angles = 2 * math.pi * t.float()[:, None] * self.frequencies[None]
        return self.mlp(torch.cat([angles.cos(), angles.sin()], dim=1))


class MLPResidualBlock(nn.Module):
    def __init__(self, width: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Dropout(dropout), nn.LayerNorm(width), nn.Linear(width, 4 * width), nn.SiLU(),
                                 nn.Linear(4 * width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


class DenoisingHead(nn.Module):
    """(noisy chunk, step, observation embedding) -> predicted noise, an MLP with residual blocks."""

    def __init__(self, config: DiffusionPolicyConfig):
        super().__init__()
        chunk = config.horizon * config.action_dim
        self.time = FourierTimeEmbedding(config.time_dim)
        self.inp = nn.Linear(chunk + config.time_dim + config.obs_embedding_dim, config.head_width)
        self.blocks = nn.Sequential(*[MLPResidualBlock(config.head_width, config.head_dropout)
                                      for _ in range(config.head_blocks)])
        self.out = nn.Sequential(nn.SiLU(), nn.Linear(config.head_width, chunk))

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, obs_embedding: torch.Tensor) -> torch.Tensor:
        x = torch.cat([noisy.flatten(1), self.time(t), obs_embedding], dim=1)
        return self.out(self.blocks(self.inp(x))).view_as(noisy)


class ChunkRegressionHead(nn.Module):
    """Observation embedding -> the action chunk itself, the denoising head's MLP without its
    noisy-chunk and step inputs."""

    def __init__(self, config: DiffusionPolicyConfig):
        super().__init__()
        self.shape = (config.horizon, config.action_dim)
        self.inp = nn.Linear(config.obs_embedding_dim, config.head_width)
        self.blocks = nn.Sequential(*[MLPResidualBlock(config.head_width, config.head_dropout)
                                      for _ in range(config.head_blocks)])
        self.out = nn.Sequential(nn.SiLU(), nn.Linear(config.head_width, config.horizon * config.action_dim))

    def forward(self, obs_embedding: torch.Tensor) -> torch.Tensor:
        return self.out(self.blocks(self.inp(obs_embedding))).view(len(obs_embedding), *self.shape)


class DiffusionPolicy(nn.Module):
    kind = "diffusion_policy"  # config.json's "kind"

    def __init__(self, config: DiffusionPolicyConfig):
        super().__init__()
        self.config = config
        self.encoder = ResNetEncoder(config.image_channels, config.widths, config.blocks, config.groups,
                                     cond_dim=config.lang_dim if config.uses_language else None)
        self.project = nn.Sequential(nn.Linear(self.encoder.out_dim, config.obs_embedding_dim), nn.LayerNorm(config.obs_embedding_dim))
        self.head = DenoisingHead(config) if config.is_diffusion else ChunkRegressionHead(config)
        if config.predicts_state:
            images = 2 if config.uses_goal else 1
            self.state_head = nn.Linear(config.obs_embedding_dim, images * config.state_dim)
            # Set from the training data (set_state_statistics); saved with the weights.
            self.register_buffer("state_mean", torch.zeros(config.state_dim))
            self.register_buffer("state_std", torch.ones(config.state_dim))
        self.action_statistics = ActionStatistics(config.action_dim, config.standardises_actions)
        scheduler_config = dict(num_train_timesteps=config.diffusion_steps, beta_schedule=config.beta_schedule,
                                prediction_type="epsilon", clip_sample=True, clip_sample_range=config.clip_sample)
        self.scheduler = DDPMScheduler(**scheduler_config)
        self.deterministic_scheduler = ZeroNoiseDDPMScheduler(**scheduler_config)
        self.augmentation = Augmentation()

    # -- model directories ---------------------------------------------------------------------------
    def save_pretrained(self, path: str | os.PathLike, meta: dict[str, Any], dtype: torch.dtype | None = None,
                        state_dict: dict[str, torch.Tensor] | None = None) -> Path:
        """Config and weights (or ``state_dict``, e.g. the EMA weights) as a model directory."""
        return save_model_dir(path, self.kind, self.config.to_dict(), state_dict or self.state_dict(), meta, dtype)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: torch.device | str = "cpu") -> DiffusionPolicy:
        """The policy (in eval mode) of a model directory; its ``meta`` attribute holds meta.json."""
        return load_module(path, cls.kind, DiffusionPolicyConfig, cls, device, "policy")

    def set_state_statistics(self, mean: Any, std: Any) -> None:
        """The robot state's mean and standard deviation, which standardise the state targets."""
        set_statistics(self.state_mean, self.state_std, mean, std, "state")

    def set_action_statistics(self, mean: Any, std: Any) -> None:
        """The actions' mean and standard deviation (a BridgeData-convention policy's): the head
        learns and samples standardised actions, :meth:`sample` returns them in the data's units."""
        self.action_statistics.set(mean, std)

    # -- inputs ------------------------------------------------------------------------------------
    def image_input(self, batch: Mapping[str, torch.Tensor]) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """The batch's colour images (float, [-1, 1]) and other image channels (MOO's mask)."""
        size = self.config.image_size
        rgb = [batch["rgb_static"]] + ([batch["goal_rgb_static"]] if self.config.uses_goal else [])
        for image in rgb:
            if image.dtype != torch.uint8 or tuple(image.shape[-3:]) != (3, size, size):
                raise ValueError(f"expected uint8 images (B, 3, {size}, {size}) for this policy, got "
                                 f"{image.dtype} {tuple(image.shape)}; read the data with image_size={size}")
        other = [batch["mask"].float()] if self.config.conditioning == "language_mask" else []
        return [uint8_to_float(image) for image in rgb], other

    def embed_observation(self, rgb: Sequence[torch.Tensor], other: Sequence[torch.Tensor],
                          lang_emb: torch.Tensor | None) -> torch.Tensor:
        cond = lang_emb.float() if self.config.uses_language else None
        return self.project(self.encoder(torch.cat([*rgb, *other], dim=1), cond))

    # -- training ----------------------------------------------------------------------------------
    def compute_loss(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                     augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        rgb, other = self.image_input(batch)
        if augment:
            rgb, other = self.augmentation(rgb, other, generator)
        embedding = self.embed_observation(rgb, other, batch.get("lang_emb"))
        actions = batch["actions"].float()
        if tuple(actions.shape[1:]) != (self.config.horizon, self.config.action_dim):
            raise ValueError(f"expected action chunks (B, {self.config.horizon}, {self.config.action_dim}), "
                             f"got {tuple(actions.shape)}")
        actions = self.action_statistics.standardise(actions)
        if self.config.is_diffusion:
            draws = self.config.noise_draws  # every draw of a sample shares its one encoder pass
            chunks, conditions = actions.repeat_interleave(draws, 0), embedding.repeat_interleave(draws, 0)
            t = torch.randint(0, self.config.diffusion_steps, (len(chunks),), generator=generator,
                              device=actions.device)
            noise = torch.randn(chunks.shape, generator=generator, device=actions.device)
            noisy = self.scheduler.add_noise(chunks, noise, t)
            action_loss = (self.head(noisy, t, conditions) - noise).square().sum(-1).mean()
        else:
            action_loss = (self.head(embedding) - actions).abs().sum(-1).mean()
        if not self.config.predicts_state:
            return action_loss, {"loss": float(action_loss.detach())}
        keys = ("robot_obs", "goal_robot_obs") if self.config.uses_goal else ("robot_obs",)
        missing = [k for k in keys if k not in batch]
        if missing:
            raise ValueError(f"this policy's state-prediction loss needs {missing} in the batch")
        target = torch.cat([(batch[k].float() - self.state_mean) / self.state_std for k in keys], dim=1)
        state_loss = (self.state_head(embedding) - target).square().mean()
        loss = action_loss + self.config.state_prediction_weight * state_loss
        return loss, {"loss": float(loss.detach()), "action_loss": float(action_loss.detach()),
                      "state_loss": float(state_loss.detach())}

    def forward(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """:meth:`compute_loss`: a training step calls the module (so that a distributed
        wrapper sees the call)."""
        return self.compute_loss(batch, generator, augment)

    # -- acting ------------------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, batch: Mapping[str, torch.Tensor], generators: Sequence[torch.Generator] | None = None) -> torch.Tensor:
        """(B, horizon, action_dim) action chunks; ``generators`` (one per sample) or None for
        deterministic sampling (a regression head's only kind)."""
        if generators is not None and not self.config.is_diffusion:
            raise ValueError("this policy regresses its chunk: there is nothing to sample (pass generators=None)")
        rgb, other = self.image_input(batch)
        embedding = self.embed_observation(rgb, other, batch.get("lang_emb"))
        if not self.config.is_diffusion:
            return self.action_statistics.in_data_units(self.head(embedding))
        shape = (self.config.horizon, self.config.action_dim)
        device = embedding.device
        if generators is None:
            scheduler, x = self.deterministic_scheduler, torch.zeros(len(embedding), *shape, device=device)
        else:
            if len(generators) != len(embedding):
                raise ValueError(f"{len(generators)} generators for a batch of {len(embedding)}")
            scheduler = self.scheduler
            x = torch.stack([torch.randn(shape, generator=g, device=device) for g in generators])
        scheduler.set_timesteps(self.config.diffusion_steps, device=device)
        for t in scheduler.timesteps:
            eps = self.head(x, t.expand(len(x)), embedding)
            if generators is None:
                x = scheduler.step(eps, t, x).prev_sample
            else:  # each sample's noise from its own generator
                x = torch.cat([scheduler.step(eps[k:k + 1], t, x[k:k + 1], generator=g).prev_sample
                               for k, g in enumerate(generators)])
        return self.action_statistics.in_data_units(x)

