"""Policy heads on state-encoder features: an MLP (residual blocks, LayerNorm, dropout; the
condition concatenated or by FiLM) from [static feature, gripper feature, proprioception,
condition] to a chunk of ``horizon`` actions.

Training (:meth:`FeaturePolicy.compute_loss`) reads features from a cache
(:mod:`susie_bench.training.feature_cache`), never images. ``head="regression"``: L1 on the
position / rotation values and a logistic loss on the gripper. ``head="gmm"``: the chunk's
continuous values under a mixture of diagonal Gaussians (negative log-likelihood per value),
the gripper as before; acting samples a component and then the chunk from each chain's own
generator (``deterministic``: the mean of the most probable component).

:class:`FeatureActor` joins a head with its frozen encoder for acting: camera frames (and a
goal image) in, chunks out, with the interface the policy agents use (``config.image_size``,
``config.horizon``, ``sample(batch, generators)``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from susie_bench.models.checkpoint import CheckpointError, load_module, save_model_dir
from susie_bench.models.encoders import FiLM
from susie_bench.models.feature_policy.config import FeaturePolicyConfig
from susie_bench.models.state_encoder import StateEncoder, encode_robot

CONTINUOUS = 6  # of the 7 action values; the 7th is the gripper


class ResidualMLPBlock(nn.Module):
    """x + MLP(LayerNorm(x)) with dropout, optionally followed by FiLM from the condition."""

    def __init__(self, width: int, dropout: float, cond_dim: int | None):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, 4 * width), nn.SiLU(), nn.Dropout(dropout),
                                 nn.Linear(4 * width, width))
        self.film = _VectorFiLM(cond_dim, width) if cond_dim else None

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        x = x + self.net(x)
        return self.film(x, cond) if self.film is not None else x


class _VectorFiLM(FiLM):
    """:class:`~susie_bench.models.encoders.FiLM` on (B, width) vectors."""

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.proj(cond).chunk(2, dim=1)
        return x * (1 + gamma) + beta


class FeaturePolicy(nn.Module):
    kind = "feature_policy"  # config.json's "kind"

    def __init__(self, config: FeaturePolicyConfig):
        super().__init__()
        self.config = c = config
        in_dim = c.static_dim + c.gripper_dim + c.proprio_dim + c.cond_dim
        self.inp = nn.Linear(in_dim, c.width)
        film = c.cond_dim if c.cond_mode == "film" else None
        self.blocks = nn.ModuleList([ResidualMLPBlock(c.width, c.dropout, film) for _ in range(c.blocks)])
        h = c.horizon
        out = h * CONTINUOUS + h if c.head == "regression" else c.mixtures * (2 * h * CONTINUOUS + 1) + h
        self.out = nn.Sequential(nn.LayerNorm(c.width), nn.SiLU(), nn.Linear(c.width, out))
        mean = torch.tensor(c.proprio_mean) if c.proprio_mean is not None else torch.zeros(c.proprio_dim)
        std = torch.tensor(c.proprio_std) if c.proprio_std is not None else torch.ones(c.proprio_dim)
        self.register_buffer("proprio_mean", mean.float(), persistent=False)  # the config holds them
        self.register_buffer("proprio_std", std.float().clamp_min(1e-6), persistent=False)

    # -- model directories ---------------------------------------------------------------------------
    def save_pretrained(self, path: str | os.PathLike, meta: dict[str, Any], dtype: torch.dtype | None = None,
                        state_dict: dict[str, torch.Tensor] | None = None) -> Path:
        return save_model_dir(path, self.kind, self.config.to_dict(), state_dict or self.state_dict(), meta, dtype)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: torch.device | str = "cpu") -> FeaturePolicy:
        return load_module(path, cls.kind, FeaturePolicyConfig, cls, device, "feature policy")

    # -- the network -------------------------------------------------------------------------------
    def proprio(self, robot_obs: torch.Tensor) -> torch.Tensor:
        """Raw robot_obs (B, 15) -> standardised proprioception (B, proprio_dim)."""
        return (encode_robot(robot_obs.float()) - self.proprio_mean) / self.proprio_std

    def _outputs(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None) -> torch.Tensor:
        c = self.config
        static, gripper, cond = (batch[k].float() for k in ("static", "gripper", "cond"))
        for name, value, dim in (("static", static, c.static_dim), ("gripper", gripper, c.gripper_dim),
                                 ("cond", cond, c.cond_dim)):
            if value.shape[-1] != dim:
                raise ValueError(f"expected {name} inputs of {dim} values for this policy, got {tuple(value.shape)}")
        if self.training and c.feature_noise > 0:
            noise = [torch.randn(v.shape, generator=generator, device=v.device) for v in (static, gripper)]
            static, gripper = static + c.feature_noise * noise[0], gripper + c.feature_noise * noise[1]
        x = self.inp(torch.cat([static, gripper, self.proprio(batch["robot_obs"]), cond], dim=1))
        for block in self.blocks:
            x = block(x, cond)
        return self.out(x)

    def _split(self, out: torch.Tensor) -> dict[str, torch.Tensor]:
        c, b, h = self.config, len(out), self.config.horizon
        gripper = out[:, -h:]
        if c.head == "regression":
            return {"mean": out[:, :h * CONTINUOUS].view(b, h, CONTINUOUS), "gripper": gripper}
        k, n = c.mixtures, h * CONTINUOUS
        means = out[:, :k * n].view(b, k, n)
        stds = F.softplus(out[:, k * n:2 * k * n].view(b, k, n)) + c.min_std
        logits = out[:, 2 * k * n:2 * k * n + k]
        return {"means": means, "stds": stds, "logits": logits, "gripper": gripper}

    # -- training ----------------------------------------------------------------------------------
    def compute_loss(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                     augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """``batch``: ``static``, ``gripper``, ``cond`` features, raw ``robot_obs`` and ``actions``
        (B, horizon, 7). ``augment`` is the feature noise's switch (validation: off)."""
        c = self.config
        actions = batch["actions"].float()
        if tuple(actions.shape[1:]) != (c.horizon, 7):
            raise ValueError(f"expected action chunks (B, {c.horizon}, 7), got {tuple(actions.shape)}")
        was_training = self.training
        if not augment:
            self.train(False)
        try:
            parts = self._split(self._outputs(batch, generator))
        finally:
            self.train(was_training)
        target, opened = actions[..., :CONTINUOUS], (actions[..., 6] > 0).float()
        gripper_loss = F.binary_cross_entropy_with_logits(parts["gripper"], opened)
        if c.head == "regression":
            action_loss = (parts["mean"] - target).abs().mean()
        else:
            flat = target.reshape(len(target), 1, -1)
            z = (flat - parts["means"]) / parts["stds"]
            log_prob = (-0.5 * z.square() - parts["stds"].log() - 0.5 * math.log(2 * math.pi)).sum(-1)
            log_prob = torch.logsumexp(log_prob + parts["logits"].log_softmax(-1), dim=-1)
            action_loss = -log_prob.mean() / flat.shape[-1]  # per value, as the L1 is
        loss = action_loss + c.gripper_weight * gripper_loss
        return loss, {"loss": float(loss.detach()), "action_loss": float(action_loss.detach()),
                      "gripper_loss": float(gripper_loss.detach())}

    def forward(self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
                augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        return self.compute_loss(batch, generator, augment)

    # -- acting ------------------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, batch: Mapping[str, torch.Tensor], generators: Sequence[torch.Generator] | None = None,
               temperature: float = 1.0) -> torch.Tensor:
        """(B, horizon, 7) chunks, the gripper as 2 p(open) - 1; ``generators`` (one per sample)
        draw a GMM head's chunks (a component by its weight, then the chunk from its Gaussian
        with the deviations times ``temperature``: 0 gives the component's mean), None (or a
        regression head) gives the deterministic ones."""
        parts = self._split(self._outputs(batch))
        b, h = len(parts["gripper"]), self.config.horizon
        gripper = 2 * torch.sigmoid(parts["gripper"]) - 1
        if self.config.head == "regression":
            continuous = parts["mean"]
        elif generators is None:
            best = parts["logits"].argmax(-1)
            continuous = parts["means"][torch.arange(b), best].view(b, h, CONTINUOUS)
        else:
            if len(generators) != b:
                raise ValueError(f"{len(generators)} generators for a batch of {b}")
            probs = parts["logits"].softmax(-1)
            chunks = []
            for k, g in enumerate(generators):  # each sample from its own generator
                component = int(torch.multinomial(probs[k].cpu(), 1, generator=g))
                eps = torch.randn(parts["means"].shape[-1], generator=g).to(probs.device)
                chunks.append(parts["means"][k, component] + temperature * parts["stds"][k, component] * eps)
            continuous = torch.stack(chunks).view(b, h, CONTINUOUS)
        return torch.cat([continuous, gripper[..., None]], dim=-1)


@dataclass(frozen=True)
class ActorConfig:
    """What the policy agents read of their policy: its conditioning, the image sizes it
    takes, its chunk length, and whether it samples by default."""

    conditioning: str
    image_size: int  # the static camera's (and a goal image's) side
    gripper_size: int
    horizon: int
    stochastic: bool


class FeatureActor(nn.Module):
    """A frozen state encoder and a feature policy head, for acting."""

    def __init__(self, encoder: StateEncoder, head: FeaturePolicy):
        super().__init__()
        self.encoder, self.head = encoder, head
        e, p = encoder.config, head.config
        if (e.feature_dim, e.feature_dim) != (p.static_dim, p.gripper_dim):
            raise CheckpointError(f"the policy reads features of {p.static_dim} + {p.gripper_dim} values, the "
                                  f"encoder makes {e.feature_dim} + {e.feature_dim}")
        self.config = ActorConfig(p.conditioning, e.static_size, e.gripper_size, p.horizon, p.stochastic)
        self.temperature = 1.0  # a GMM head's sampling temperature (FeaturePolicy.sample)

    @classmethod
    def from_pretrained(cls, encoder: str | os.PathLike, policy: str | os.PathLike,
                        device: torch.device | str = "cpu") -> FeatureActor:
        """The encoder and policy model directories, checked to belong together: the policy's
        ``encoder_digest`` must be the encoder's :meth:`~StateEncoder.digest`."""
        enc, head = StateEncoder.from_pretrained(encoder, device), FeaturePolicy.from_pretrained(policy, device)
        digest = enc.digest()
        if head.config.encoder_digest and head.config.encoder_digest != digest:
            raise CheckpointError(f"{policy}: this policy learned from the features of another encoder (digest "
                                  f"{head.config.encoder_digest[:12]}), not of {encoder} ({digest[:12]}); pass the "
                                  "encoder it was trained with")
        return cls(enc, head).eval()

    @torch.no_grad()
    def sample(self, batch: Mapping[str, torch.Tensor],
               generators: Sequence[torch.Generator] | None = None) -> torch.Tensor:
        """``batch``: uint8 ``rgb_static`` and ``rgb_gripper`` at the encoder's sizes, raw
        ``robot_obs``, and ``lang_emb`` or a uint8 ``goal_rgb_static``."""
        static, gripper = self.encoder.features(batch["rgb_static"], batch["rgb_gripper"])
        if self.config.conditioning == "language":
            cond = batch["lang_emb"].float()
        else:
            cond = self.encoder.static_features(batch["goal_rgb_static"])
        inputs = {"static": static, "gripper": gripper, "robot_obs": batch["robot_obs"], "cond": cond}
        return self.head.sample(inputs, generators, self.temperature)
