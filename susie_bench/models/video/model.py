"""UniPi's video model p(s_t .. s_t+H-1 | s_t, instruction), through diffusers.

A ``UNet3DConditionModel`` (a factorised space-time UNet: per-frame 2D convolutions and
attention, temporal convolutions and attention across frames) denoises the H frames, each in
[-1, 1] with ``patch_size`` squares folded into channels; the current frame, folded the same
way, is stacked on the channels of every frame (UniPi's first-frame conditioning), and the
instruction's MiniLM sentence embedding is the cross-attention context (one token). Diffusers'
``DDPMScheduler`` noises for training, ``DDIMScheduler`` (eta 0) samples.

- **Training** (:meth:`VideoModel.compute_loss`): MSE between the UNet's prediction and its
  target (noise, v or the clean clip, per ``VideoConfig.prediction_type``); each sample's
  instruction is replaced by the null text (zeros) with probability ``text_dropout``; the
  policies' augmentation, one draw for every frame of a clip.
- **Sampling** (:meth:`VideoModel.sample`): classifier-free guidance on the text,
  ``eps(img, 0) + w * (eps(img, txt) - eps(img, 0))``, both branches in one UNet batch (only
  the conditioned one at w = 1); the weights sum to 1, so combining v or x0 predictions is the
  same guidance. Each sample's starting noise comes from its own ``torch.Generator``.

Model directories (``save_pretrained`` / ``from_pretrained``) hold diffusers' ``unet/`` and
``scheduler/`` beside our ``config.json`` (kind, format version, the :class:`VideoConfig`) and
``meta.json`` (how it was made).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from susie_bench.files import atomic_path
from susie_bench.models.checkpoint import (CONFIG_FILE, FORMAT_VERSION, META_FILE, CheckpointError, read_meta,
                                          read_model_config, write_json)
from susie_bench.models.diffusion import denoising_loss
from susie_bench.models.preprocess import Augmentation, uint8_to_float
from susie_bench.models.video.config import VideoConfig

KIND = "video_model"


def build_unet(config: VideoConfig):
    """A randomly initialised UNet3DConditionModel of the config's architecture."""
    from diffusers import UNet3DConditionModel

    down = tuple("CrossAttnDownBlock3D" if a else "DownBlock3D" for a in config.attention_levels)
    up = tuple("CrossAttnUpBlock3D" if a else "UpBlock3D" for a in reversed(config.attention_levels))
    channels = config.sample_channels
    return UNet3DConditionModel(
        sample_size=config.image_size // config.patch_size, in_channels=2 * channels, out_channels=channels,
        down_block_types=down, up_block_types=up, block_out_channels=config.block_out_channels,
        layers_per_block=config.layers_per_block, norm_num_groups=config.norm_num_groups,
        cross_attention_dim=config.text_dim,
        attention_head_dim=config.attention_heads,  # diffusers reads it as the number of heads
    )


class VideoModel(nn.Module):
    kind = KIND

    def __init__(self, config: VideoConfig, unet: nn.Module | None = None):
        super().__init__()
        from diffusers import DDIMScheduler, DDPMScheduler

        self.config = config
        self.unet = unet if unet is not None else build_unet(config)
        scheduler_config = dict(num_train_timesteps=config.num_train_timesteps, beta_schedule=config.beta_schedule,
                                prediction_type=config.prediction_type, clip_sample=True, set_alpha_to_one=False,
                                steps_offset=1)
        self.noise_scheduler = DDPMScheduler.from_config(scheduler_config)  # each takes the keys it knows
        self.sampler = DDIMScheduler.from_config(scheduler_config)
        self.augmentation = Augmentation()

    # -- model directories ---------------------------------------------------------------------
    def save_pretrained(self, path: str | os.PathLike, meta: Mapping[str, Any], dtype: torch.dtype | None = None) -> Path:
        """Write the model directory atomically (a temporary sibling renamed into place);
        ``dtype`` (e.g. float16) casts the saved weights."""
        unet = copy.deepcopy(self.unet).to(dtype) if dtype is not None else self.unet
        with atomic_path(path) as tmp:
            tmp.mkdir()
            unet.save_pretrained(tmp / "unet", safe_serialization=True)
            self.sampler.save_pretrained(tmp / "scheduler")
            write_json(tmp / CONFIG_FILE, {"kind": self.kind, "format_version": FORMAT_VERSION,
                                           "config": self.config.to_dict()})
            write_json(tmp / META_FILE, dict(meta))
        return Path(path)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: torch.device | str = "cpu") -> VideoModel:
        """The model (in eval mode, float32) of a model directory; ``meta`` holds meta.json."""
        from diffusers import UNet3DConditionModel

        path = Path(path)
        config_dict = read_model_config(path, cls.kind)
        try:
            config = VideoConfig.from_dict(config_dict)
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"{path / CONFIG_FILE}: bad video config ({e})") from None
        if not (path / "unet" / "config.json").is_file():
            raise CheckpointError(f"{path / 'unet' / 'config.json'}: file not found (the UNet in diffusers' format)")
        try:
            unet = UNet3DConditionModel.from_pretrained(path / "unet", torch_dtype=torch.float32)
        except (OSError, ValueError, RuntimeError, KeyError, TypeError) as e:
            message = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise CheckpointError(f"{path / 'unet'}: cannot load the UNet ({message})") from None
        model = cls(config, unet)
        model.meta = read_meta(path)
        return model.to(device).eval()

    # -- encodings -----------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return next(self.unet.parameters()).device

    def _check(self, images: torch.Tensor, what: str, leading: int) -> None:
        size = self.config.image_size
        if images.dtype != torch.uint8 or images.ndim != leading + 3 or tuple(images.shape[-3:]) != (3, size, size):
            raise ValueError(f"expected uint8 {what} (..., 3, {size}, {size}) with {leading} leading dimension(s) for "
                             f"this video model, got {images.dtype} {tuple(images.shape)}; resize frames to "
                             f"image_size={size}")

    def _fold(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (B, 3, S, S) -> float (B, C, S/p, S/p)."""
        return F.pixel_unshuffle(uint8_to_float(frames), self.config.patch_size)

    def _fold_clip(self, video: torch.Tensor, augment: bool, generator: torch.Generator | None) -> torch.Tensor:
        """uint8 (B, T, 3, S, S) -> float (B, C, T, S/p, S/p), augmented with one draw per clip."""
        frames = [uint8_to_float(video[:, k]) for k in range(video.shape[1])]
        if augment:
            frames, _ = self.augmentation(frames, [], generator)
        return torch.stack([F.pixel_unshuffle(f, self.config.patch_size) for f in frames], dim=2)

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """The UNet's (B, C, T, s, s) -> uint8 (B, T, 3, image_size, image_size)."""
        b, c, t, h, w = x.shape
        frames = F.pixel_shuffle(x.permute(0, 2, 1, 3, 4).reshape(b * t, c, h, w), self.config.patch_size)
        frames = ((frames.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)
        return frames.view(b, t, *frames.shape[1:])

    def predict(self, x: torch.Tensor, t: torch.Tensor, condition: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """The UNet's prediction for noisy clips ``x`` (B, C, T, s, s), the folded current frame
        ``condition`` (B, C, s, s) and sentence embeddings ``text`` (B, text_dim)."""
        stacked = torch.cat([x, condition[:, :, None].expand(-1, -1, x.shape[2], -1, -1)], dim=1)
        return self.unet(stacked, t, encoder_hidden_states=text[:, None].to(x.dtype)).sample

    # -- training ------------------------------------------------------------------------------
    def compute_loss(self, batch: Mapping[str, Any], generator: torch.Generator | None = None,
                     augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """Batches as :class:`~susie_bench.data.torch_dataset.VideoClips` gives them: ``video``
        uint8 (B, frames, 3, S, S) (frame 0 the current one) and ``lang_emb`` (B, 384)."""
        video = batch["video"]
        self._check(video, "clips", 2)
        if video.shape[1] != self.config.frames:
            raise ValueError(f"expected clips of {self.config.frames} frames, got {video.shape[1]}")
        b, device = len(video), video.device
        target = self._fold_clip(video, augment and self.config.augment, generator)  # (B, C, T, s, s)
        condition = target[:, :, 0]  # the current frame, as augmented
        text = batch["lang_emb"].float()
        if self.config.text_dropout > 0:
            keep = torch.rand(b, generator=generator, device=device) >= self.config.text_dropout
            text = text * keep[:, None].to(text.dtype)
        loss = denoising_loss(self.noise_scheduler, self.config.prediction_type, target,
                              lambda noisy, t: self.predict(noisy, t, condition, text), generator)
        return loss, {"loss": float(loss.detach())}

    def forward(self, batch: Mapping[str, Any], generator: torch.Generator | None = None,
                augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """:meth:`compute_loss`, called through the module so a distributed wrapper sees it."""
        return self.compute_loss(batch, generator, augment)

    # -- sampling ------------------------------------------------------------------------------
    def guided(self, x: torch.Tensor, t: torch.Tensor, condition: torch.Tensor, text: torch.Tensor,
               guidance: float) -> torch.Tensor:
        if guidance == 1.0:
            return self.predict(x, t, condition, text)
        t = t.repeat(2) if t.ndim else t
        both = self.predict(torch.cat([x, x]), t, torch.cat([condition, condition]),
                            torch.cat([text, torch.zeros_like(text)]))
        conditioned, unconditioned = both.chunk(2)
        return unconditioned + guidance * (conditioned - unconditioned)

    @torch.no_grad()
    def sample(self, images: torch.Tensor, lang_emb: torch.Tensor, generators: Sequence[torch.Generator] | None = None,
               num_inference_steps: int | None = None, text_guidance: float | None = None) -> torch.Tensor:
        """Clips for the uint8 current frames ``images`` (B, 3, S, S) and sentence embeddings
        ``lang_emb`` (B, 384): uint8 (B, frames, 3, S, S). Sample ``k``'s starting noise is
        drawn from ``generators[k]`` (CPU generators; default seeds 0..B-1), so it does not
        depend on the rest of the batch; DDIM itself adds no noise."""
        config = self.config
        steps = num_inference_steps or config.num_inference_steps
        guidance = config.text_guidance if text_guidance is None else float(text_guidance)
        self._check(images, "images", 1)
        if len(lang_emb) != len(images):
            raise ValueError(f"{len(lang_emb)} instruction embeddings for {len(images)} images")
        if generators is None:
            generators = [torch.Generator().manual_seed(k) for k in range(len(images))]
        if len(generators) != len(images):
            raise ValueError(f"{len(generators)} generators for a batch of {len(images)}")
        device = self.device
        condition = self._fold(images.to(device))
        text = torch.as_tensor(lang_emb, dtype=torch.float32).to(device)
        side = config.image_size // config.patch_size
        shape = (config.sample_channels, config.frames, side, side)
        x = torch.stack([torch.randn(shape, generator=g, device=g.device) for g in generators]).to(device)
        x = x * self.sampler.init_noise_sigma
        self.sampler.set_timesteps(steps, device=device)
        for t in self.sampler.timesteps:
            prediction = self.guided(self.sampler.scale_model_input(x, t), t, condition, text, guidance)
            x = self.sampler.step(prediction, t, x, eta=0.0).prev_sample
        return self.decode(x)
