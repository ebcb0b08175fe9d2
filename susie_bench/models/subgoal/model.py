"""SuSIE's subgoal model p(s_{t+k} | s_t, instruction): InstructPix2Pix through diffusers.

A ``UNet2DConditionModel`` denoises the encoding of the future frame with the encoding of the
current frame stacked on its input channels (InstructPix2Pix: 4 noisy latents + 4 image
latents = 8 channels) and the instruction's token embeddings as cross-attention context;
diffusers' ``DDPMScheduler`` noise for training and ``DDIMScheduler`` (deterministic, eta 0)
for sampling. The UNet predicts the noise (epsilon, InstructPix2Pix's choice and the ``ip2p``
config's) or, per ``SubgoalConfig.prediction_type``, v or the clean encoding (the ``cpu``
config's: a small UNet trained from scratch learns that far faster; see its config).

- **Encodings.** ``space="latent"``: the init's VAE; the future frame's latents are sampled and
  scaled by the VAE's scaling factor, the current frame's are the distribution's mode, unscaled
  (InstructPix2Pix's convention). ``space="pixel"``: the frame in [-1, 1] with each
  ``patch_size`` square folded into channels (``pixel_unshuffle``), exact and free.
- **Training** (:meth:`SubgoalModel.compute_loss`): MSE between the UNet's prediction and
  its target (the noise, v or the clean encoding), with InstructPix2Pix's conditioning dropout (one uniform draw per sample: below p
  the text is dropped, p..2p both, 2p..3p the image only; null text = the empty prompt's
  embedding, null image = zeros) and the policy's augmentation, one draw for both frames.
- **Sampling** (:meth:`SubgoalModel.sample`): classifier-free guidance on image and text
  separately, the three branches (text + image, image only, neither) in one UNet batch,
  ``eps = eps(0, 0) + s_T * (eps(img, txt) - eps(img, 0)) + s_I * (eps(img, 0) - eps(0, 0))``
  (:func:`guide`; its weights sum to 1, so combining v or x0 predictions instead is the same
  guidance); with both weights 1 that is the fully conditioned branch alone, which is then
  all that runs. Each sample's starting noise comes from its own ``torch.Generator``.

Model directories (``save_pretrained`` / ``from_pretrained``) hold diffusers' own component
directories, ``unet/`` (and ``vae/``, ``text_encoder/``, ``tokenizer/`` for latent CLIP
models), ``scheduler/``, beside our ``config.json`` (kind, format version, the
:class:`SubgoalConfig`) and ``meta.json`` (how it was made).
"""

from __future__ import annotations

import copy
import json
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
from susie_bench.models.subgoal.config import SubgoalConfig
from susie_bench.models.subgoal.text import ClipText, TextEncoder, TokenEmbedder, TokenText

KIND = "subgoal_model"
# What an InstructPix2Pix directory in diffusers' format (StableDiffusionInstructPix2PixPipeline
# .save_pretrained) must hold for --init.
INIT_PARTS = ("unet", "vae", "text_encoder", "tokenizer", "scheduler")


def guide(eps_text: torch.Tensor, eps_image: torch.Tensor, eps_uncond: torch.Tensor, text_guidance: float,
          image_guidance: float) -> torch.Tensor:
    """InstructPix2Pix's guidance: ``eps_text`` conditions on image and text, ``eps_image`` on
    the image only, ``eps_uncond`` on neither."""
    return eps_uncond + text_guidance * (eps_text - eps_image) + image_guidance * (eps_image - eps_uncond)


def scratch_unet(config: SubgoalConfig):
    """A randomly initialised UNet2DConditionModel of the config's architecture."""
    from diffusers import UNet2DConditionModel

    down = tuple("CrossAttnDownBlock2D" if a else "DownBlock2D" for a in config.attention_levels)
    up = tuple("CrossAttnUpBlock2D" if a else "UpBlock2D" for a in reversed(config.attention_levels))
    channels = config.sample_channels
    return UNet2DConditionModel(
        sample_size=config.image_size // config.patch_size, in_channels=2 * channels, out_channels=channels,
        down_block_types=down, up_block_types=up, block_out_channels=config.block_out_channels,
        layers_per_block=config.layers_per_block, norm_num_groups=config.norm_num_groups,
        cross_attention_dim=config.cross_attention_dim, encoder_hid_dim=config.text_dim,
        # diffusers reads attention_head_dim as the number of heads per level
        attention_head_dim=tuple(c // config.head_dim for c in config.block_out_channels),
    )


def widen_conv_in(unet, in_channels: int = 8) -> None:
    """InstructPix2Pix's surgery on a text-to-image UNet: ``conv_in`` takes ``in_channels``
    (4 noisy latents + 4 image latents); the new input channels start at zero weight, so the
    widened UNet first computes what the original did."""
    old = unet.conv_in
    if old.in_channels == in_channels:
        return
    new = nn.Conv2d(in_channels, old.out_channels, old.kernel_size, old.stride, old.padding)
    with torch.no_grad():
        new.weight.zero_()
        new.weight[:, :old.in_channels].copy_(old.weight)
        new.bias.copy_(old.bias)
    unet.conv_in = new
    unet.register_to_config(in_channels=in_channels)


def check_init_dir(init: str | os.PathLike) -> Path:
    """``init`` if it holds every component :data:`INIT_PARTS` names, else a CheckpointError
    saying which are missing."""
    init = Path(init)
    if not init.is_dir():
        raise CheckpointError(f"--init {init}: no such directory (an InstructPix2Pix model in diffusers' format, "
                              "as StableDiffusionInstructPix2PixPipeline.save_pretrained writes it)")
    missing = [f"{part}/" for part in INIT_PARTS if not (init / part).is_dir()]
    for part in ("unet", "vae", "text_encoder"):
        if (init / part).is_dir() and not (init / part / "config.json").is_file():
            missing.append(f"{part}/config.json")
    if (init / "scheduler").is_dir() and not (init / "scheduler" / "scheduler_config.json").is_file():
        missing.append("scheduler/scheduler_config.json")
    if missing:
        raise CheckpointError(f"--init {init}: not an InstructPix2Pix directory in diffusers' format; missing "
                              f"{', '.join(missing)} (expected {', '.join(p + '/' for p in INIT_PARTS)} as "
                              "StableDiffusionInstructPix2PixPipeline.save_pretrained writes them)")
    return init


def _load_part(cls, path: Path, what: str, **kwargs):
    try:
        return cls.from_pretrained(path, **kwargs)
    except (OSError, ValueError, RuntimeError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: cannot load the {what} ({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None


class SubgoalModel(nn.Module):
    kind = KIND

    def __init__(self, config: SubgoalConfig, unet: nn.Module, vae: nn.Module | None = None,
                 text: TextEncoder | None = None, scheduler_config: Mapping[str, Any] | None = None):
        super().__init__()
        from diffusers import DDIMScheduler, DDPMScheduler

        if (config.space == "latent") != (vae is not None):
            raise ValueError(f"space={config.space!r} {'needs' if config.space == 'latent' else 'takes no'} VAE")
        self.config = config
        self.unet = unet
        self.vae = vae.eval().requires_grad_(False) if vae is not None else None
        if text is None:
            if config.text_encoder == "clip":
                raise ValueError("text_encoder='clip' needs the CLIP text encoder (a ClipText)")
            text = TokenText(config.max_text_tokens, config.text_dim)
        self.text = text  # a plain attribute: frozen, memoised, not part of the state dict
        expected = (unet.config.cross_attention_dim if unet.config.encoder_hid_dim is None else unet.config.encoder_hid_dim)
        if text.dim != expected:
            raise ValueError(f"the text encoder gives {text.dim}-d tokens, the UNet takes {expected}")
        if scheduler_config is None:
            scheduler_config = dict(num_train_timesteps=config.num_train_timesteps, beta_schedule=config.beta_schedule,
                                    prediction_type="epsilon", clip_sample=config.space == "pixel",
                                    set_alpha_to_one=False, steps_offset=1)
        keep = {k: v for k, v in dict(scheduler_config).items() if not k.startswith("_")}
        keep["prediction_type"] = config.prediction_type
        self.noise_scheduler = DDPMScheduler.from_config(keep)
        self.sampler = DDIMScheduler.from_config(keep)
        self.augmentation = Augmentation()
        self._null: tuple[torch.Tensor, torch.Tensor] | None = None

    # -- building and model directories ------------------------------------------------------
    @classmethod
    def from_config(cls, config: SubgoalConfig, init: str | os.PathLike | None = None,
                    embed_tokens: TokenEmbedder | None = None) -> SubgoalModel:
        """A new model: from scratch, or (``config.pretrained``) from the InstructPix2Pix
        directory ``init``, its UNet widened to 8 input channels if it has 4."""
        if not config.pretrained:
            if init is not None:
                raise CheckpointError(f"--init {init}: this config trains from scratch and takes no --init")
            return cls(config, scratch_unet(config), text=TokenText(config.max_text_tokens, config.text_dim, embed_tokens))
        if init is None:
            raise CheckpointError("this config starts from InstructPix2Pix: pass --init DIR (the model in diffusers' "
                                  "format, as StableDiffusionInstructPix2PixPipeline.save_pretrained writes it)")
        init = check_init_dir(init)
        from diffusers import UNet2DConditionModel

        unet = _load_part(UNet2DConditionModel, init / "unet", "UNet")
        if unet.config.in_channels not in (4, 8):
            raise CheckpointError(f"{init / 'unet'}: in_channels {unet.config.in_channels}; InstructPix2Pix's has 8 "
                                  "(or a text-to-image UNet's 4, widened here)")
        widen_conv_in(unet, 8)
        return cls._with_parts(config, unet, init, embed_tokens)

    @classmethod
    def _with_parts(cls, config: SubgoalConfig, unet, root: Path, embed_tokens: TokenEmbedder | None) -> SubgoalModel:
        """The model with ``unet`` and the other components read from the model directory (or
        init) ``root``."""
        from diffusers import AutoencoderKL

        vae = _load_part(AutoencoderKL, root / "vae", "VAE") if config.space == "latent" else None
        if config.text_encoder == "clip":
            from transformers import CLIPTextModel, CLIPTokenizer

            text = ClipText(_load_part(CLIPTokenizer, root / "tokenizer", "tokenizer"),
                            _load_part(CLIPTextModel, root / "text_encoder", "text encoder"))
        else:
            text = TokenText(config.max_text_tokens, config.text_dim, embed_tokens)
        scheduler_file = root / "scheduler" / "scheduler_config.json"
        scheduler_config = json.loads(scheduler_file.read_text()) if scheduler_file.is_file() else None
        return cls(config, unet, vae, text, scheduler_config)

    def save_pretrained(self, path: str | os.PathLike, meta: Mapping[str, Any], dtype: torch.dtype | None = None) -> Path:
        """Write the model directory atomically (a temporary sibling renamed into place);
        ``dtype`` (e.g. float16) casts the saved weights."""
        with atomic_path(path) as tmp:
            tmp.mkdir()

            def save(module: nn.Module, name: str) -> None:
                module = copy.deepcopy(module).to(dtype) if dtype is not None else module
                module.save_pretrained(tmp / name, safe_serialization=True)

            save(self.unet, "unet")
            if self.vae is not None:
                save(self.vae, "vae")
            if isinstance(self.text, ClipText):
                save(self.text.text_model, "text_encoder")
                self.text.tokenizer.save_pretrained(tmp / "tokenizer")
            self.sampler.save_pretrained(tmp / "scheduler")
            write_json(tmp / CONFIG_FILE, {"kind": self.kind, "format_version": FORMAT_VERSION,
                                           "config": self.config.to_dict()})
            write_json(tmp / META_FILE, dict(meta))
        return Path(path)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: torch.device | str = "cpu",
                        embed_tokens: TokenEmbedder | None = None) -> SubgoalModel:
        """The model (in eval mode, float32) of a model directory; ``meta`` holds meta.json."""
        from diffusers import UNet2DConditionModel

        path = Path(path)
        config_dict = read_model_config(path, cls.kind)
        try:
            config = SubgoalConfig.from_dict(config_dict)
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"{path / CONFIG_FILE}: bad subgoal config ({e})") from None
        if not (path / "unet" / "config.json").is_file():
            raise CheckpointError(f"{path / 'unet'}: missing (the UNet in diffusers' format)")
        unet = _load_part(UNet2DConditionModel, path / "unet", "UNet", torch_dtype=torch.float32)
        model = cls._with_parts(config, unet, path, embed_tokens)
        model.meta = read_meta(path)
        return model.to(device).eval()

    # -- encodings -------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return next(self.unet.parameters()).device

    def _check_images(self, images: torch.Tensor) -> None:
        size = self.config.image_size
        if images.dtype != torch.uint8 or images.ndim != 4 or tuple(images.shape[1:]) != (3, size, size):
            raise ValueError(f"expected uint8 images (B, 3, {size}, {size}) for this subgoal model, got "
                             f"{images.dtype} {tuple(images.shape)}; resize frames to image_size={size}")

    def _encode(self, images: torch.Tensor, sample: bool, generator: torch.Generator | None = None) -> torch.Tensor:
        """Float images in [-1, 1] -> what the UNet sees: scaled latent samples (``sample``,
        the target) or unscaled latent modes (the condition), or folded pixels."""
        if self.vae is None:
            return F.pixel_unshuffle(images, self.config.patch_size)
        with torch.no_grad():
            dist = self.vae.encode(images.to(self.vae.dtype)).latent_dist
            if sample:
                return dist.sample(generator).float() * self.vae.config.scaling_factor
            return dist.mode().float()

    @torch.no_grad()
    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """The UNet's space -> uint8 (B, 3, image_size, image_size)."""
        if self.vae is None:
            images = F.pixel_shuffle(x, self.config.patch_size)
        else:
            images = self.vae.decode((x / self.vae.config.scaling_factor).to(self.vae.dtype)).sample.float()
        return ((images.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)

    def encode_text(self, instructions: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        embedding, mask = self.text(instructions)
        return embedding.to(self.device), mask.to(self.device)

    def null_text(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self._null is None:
            self._null = self.text.null()
        embedding, mask = self._null
        return embedding.to(self.device), mask.to(self.device)

    def _sample_shape(self) -> tuple[int, int, int]:
        if self.vae is None:
            side = self.config.image_size // self.config.patch_size
            return self.config.sample_channels, side, side
        side = self.config.image_size // 2 ** (len(self.vae.config.block_out_channels) - 1)
        return self.vae.config.latent_channels, side, side

    def predict_noise(self, x: torch.Tensor, t: torch.Tensor, condition: torch.Tensor, text: torch.Tensor,
                      mask: torch.Tensor | None) -> torch.Tensor:
        mask = None if mask is None or bool(mask.all()) else mask
        return self.unet(torch.cat([x, condition], dim=1), t, encoder_hidden_states=text,
                         encoder_attention_mask=mask).sample

    # -- training ----------------------------------------------------------------------------
    def compute_loss(self, batch: Mapping[str, Any], generator: torch.Generator | None = None,
                     augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """Batches as :class:`~susie_bench.data.torch_dataset.CalvinTrainingDataset` gives
        them: ``rgb_static`` (now) and ``goal_rgb_static`` (k steps later), uint8 (B, 3, S, S),
        and ``instruction`` (B strings)."""
        now, future = batch["rgb_static"], batch["goal_rgb_static"]
        self._check_images(now)
        self._check_images(future)
        now, future = uint8_to_float(now), uint8_to_float(future)
        if augment and self.config.augment:
            (now, future), _ = self.augmentation([now, future], [], generator)
        b, device = len(now), now.device
        condition = self._encode(now, sample=False)
        target = self._encode(future, sample=True, generator=generator)
        text, mask = self.encode_text(batch["instruction"])

        p = self.config.conditioning_dropout
        if p > 0:  # InstructPix2Pix: < p text only, p..2p both, 2p..3p image only
            u = torch.rand(b, generator=generator, device=device)
            drop_text, drop_image = u < 2 * p, (u >= p) & (u < 3 * p)
            null, null_mask = self.null_text()
            text = torch.where(drop_text[:, None, None], null[None], text)
            mask = torch.where(drop_text[:, None], null_mask[None], mask)
            condition = condition * (~drop_image).to(condition.dtype)[:, None, None, None]

        loss = denoising_loss(self.noise_scheduler, self.config.prediction_type, target,
                              lambda noisy, t: self.predict_noise(noisy, t, condition, text, mask), generator)
        return loss, {"loss": float(loss.detach())}

    def forward(self, batch: Mapping[str, Any], generator: torch.Generator | None = None,
                augment: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
        """:meth:`compute_loss`, called through the module so a distributed wrapper sees it."""
        return self.compute_loss(batch, generator, augment)

    # -- sampling ----------------------------------------------------------------------------
    def guided_noise(self, x: torch.Tensor, t: torch.Tensor, condition: torch.Tensor, text: torch.Tensor,
                     mask: torch.Tensor, text_guidance: float, image_guidance: float) -> torch.Tensor:
        """The guided prediction; the branches run as one UNet batch. :func:`guide` weighs
        them ``s_T`` (text + image), ``s_I - s_T`` (image only) and ``1 - s_I`` (neither), so a
        branch of weight 0 is left out: both weights 1 run the fully conditioned branch alone,
        an image weight of 1 skips the unconditional one."""
        weights = {"text": text_guidance, "image": image_guidance - text_guidance, "uncond": 1.0 - image_guidance}
        branches = [name for name, w in weights.items() if w != 0]  # never empty: the weights sum to 1
        b = len(x)
        null, null_mask = self.null_text()
        null, null_mask = null[None].expand(b, *null.shape), null_mask[None].expand(b, *null_mask.shape)
        inputs = {"text": (condition, text, mask), "image": (condition, null, null_mask),
                  "uncond": (torch.zeros_like(condition), null, null_mask)}
        n = len(branches)
        out = self.predict_noise(torch.cat([x] * n), t.repeat(n) if t.ndim else t,
                                 torch.cat([inputs[k][0] for k in branches]), torch.cat([inputs[k][1] for k in branches]),
                                 torch.cat([inputs[k][2] for k in branches]))
        return sum(weights[k] * chunk for k, chunk in zip(branches, out.chunk(n)))

    @torch.no_grad()
    def sample(self, images: torch.Tensor, instructions: Sequence[str], generators: Sequence[torch.Generator] | None = None,
               num_inference_steps: int | None = None, text_guidance: float | None = None,
               image_guidance: float | None = None) -> torch.Tensor:
        """Subgoals for uint8 ``images`` (B, 3, image_size, image_size) and their
        ``instructions``: uint8 (B, 3, image_size, image_size). Sample ``k``'s starting noise
        is drawn from ``generators[k]`` (CPU generators; default seeds 0..B-1), so it does not
        depend on the rest of the batch; DDIM itself adds no noise."""
        config = self.config
        steps = num_inference_steps or config.num_inference_steps
        s_text = config.text_guidance if text_guidance is None else float(text_guidance)
        s_image = config.image_guidance if image_guidance is None else float(image_guidance)
        self._check_images(images)
        if len(instructions) != len(images):
            raise ValueError(f"{len(instructions)} instructions for {len(images)} images")
        if generators is None:
            generators = [torch.Generator().manual_seed(k) for k in range(len(images))]
        if len(generators) != len(images):
            raise ValueError(f"{len(generators)} generators for a batch of {len(images)}")
        device = self.device
        condition = self._encode(uint8_to_float(images.to(device)), sample=False)
        text, mask = self.encode_text(instructions)
        shape = self._sample_shape()
        x = torch.stack([torch.randn(shape, generator=g, device=g.device) for g in generators]).to(device)
        x = x * self.sampler.init_noise_sigma
        self.sampler.set_timesteps(steps, device=device)
        for t in self.sampler.timesteps:
            eps = self.guided_noise(self.sampler.scale_model_input(x, t), t, condition, text, mask,
                                    s_text, s_image)
            x = self.sampler.step(eps, t, x, eta=0.0).prev_sample
        return self.decode(x)
