"""The subgoal model's configuration, and the named configs ``ip2p``, ``cpu`` and ``tiny``."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

SPACES = ("pixel", "latent")
TEXT_ENCODERS = ("minilm", "clip")


@dataclass(frozen=True)
class SubgoalConfig:
    """Architecture, training noise and sampling defaults of SuSIE's image-editing model
    (InstructPix2Pix's: a ``UNet2DConditionModel`` denoising the future frame with the current
    frame's encoding stacked on its input channels and the instruction through cross-attention).

    Fields:
        image_size: the side (px) the model works at; frames are resized to it.
        space: ``"latent"`` (a VAE's latents, InstructPix2Pix's) or ``"pixel"`` (the image in
            [-1, 1] with each ``patch_size`` x ``patch_size`` patch folded into channels,
            ``pixel_unshuffle``: nothing to train or run besides the UNet).
        patch_size: pixel space only.
        text_encoder: ``"clip"`` (the init's CLIP text encoder and tokenizer, frozen) or
            ``"minilm"`` (the bundled MiniLM sentence encoder's token embeddings, 384-d,
            frozen, projected by the UNet's ``encoder_hid_dim``).
        max_text_tokens: MiniLM token sequences are padded (with an attention mask) or cut to
            this length; CLIP's tokenizer pads to its own 77.
        pretrained: the UNet (and VAE, text encoder) come from an InstructPix2Pix directory
            (``--init``); the architecture fields below are then unused.
        block_out_channels, layers_per_block, attention_levels, head_dim, cross_attention_dim,
            norm_num_groups: a from-scratch UNet. ``attention_levels[i]``: whether level ``i``
            (resolution halving each level) has self- and cross-attention (the middle block
            always has both). ``head_dim``: channels per attention head.
        beta_schedule, num_train_timesteps: the noise schedule (diffusers' names).
        conditioning_dropout: InstructPix2Pix's p: per sample, one uniform draw u; u < p drops
            the text, p <= u < 2p both, 2p <= u < 3p the image only.
        augment: the policy's augmentation (random resized crop and colour jitter), one draw
            shared by the current and the future frame.
        num_inference_steps, text_guidance, image_guidance: DDIM sampling defaults.
        output_size: the side of the subgoal images handed to the policy.
    """

    image_size: int = 96
    space: str = "pixel"
    patch_size: int = 2
    text_encoder: str = "minilm"
    max_text_tokens: int = 24
    pretrained: bool = False
    block_out_channels: tuple[int, ...] = (32, 32, 64, 128)
    layers_per_block: int = 1
    attention_levels: tuple[bool, ...] = (False, False, True, True)
    head_dim: int = 32
    cross_attention_dim: int = 128
    norm_num_groups: int = 16
    text_dim: int = 384
    beta_schedule: str = "squaredcos_cap_v2"
    num_train_timesteps: int = 1000
    conditioning_dropout: float = 0.05
    augment: bool = True
    num_inference_steps: int = 20
    text_guidance: float = 2.0
    image_guidance: float = 1.5
    output_size: int = 96

    def __post_init__(self) -> None:
        if self.space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}, got {self.space!r}")
        if self.text_encoder not in TEXT_ENCODERS:
            raise ValueError(f"text_encoder must be one of {TEXT_ENCODERS}, got {self.text_encoder!r}")
        object.__setattr__(self, "block_out_channels", tuple(int(c) for c in self.block_out_channels))
        object.__setattr__(self, "attention_levels", tuple(bool(a) for a in self.attention_levels))
        if self.space == "latent" and not self.pretrained:
            raise ValueError("space='latent' needs a pretrained VAE (pretrained=True, from --init)")
        if self.text_encoder == "clip" and not self.pretrained:
            raise ValueError("text_encoder='clip' needs the init's CLIP text encoder (pretrained=True)")
        if not self.pretrained:
            levels = len(self.block_out_channels)
            if levels < 1 or len(self.attention_levels) != levels:
                raise ValueError(f"block_out_channels {self.block_out_channels} and attention_levels "
                                 f"{self.attention_levels} must be equally long and non-empty")
            if any(c % self.norm_num_groups or c % self.head_dim for c in self.block_out_channels):
                raise ValueError(f"every width of {self.block_out_channels} must divide by norm_num_groups "
                                 f"({self.norm_num_groups}) and head_dim ({self.head_dim})")
        if self.space == "pixel":
            grid = self.image_size // self.patch_size
            levels = 1 if self.pretrained else len(self.block_out_channels)
            if self.image_size % self.patch_size or grid % 2 ** (levels - 1):
                raise ValueError(f"image_size {self.image_size} / patch_size {self.patch_size} = {grid} must be a "
                                 f"whole number divisible by 2**{levels - 1} (the UNet halves it per level)")
        if not 0 <= self.conditioning_dropout <= 1 / 3:
            raise ValueError(f"conditioning_dropout must be in [0, 1/3], got {self.conditioning_dropout}")
        if self.num_inference_steps < 1 or self.max_text_tokens < 2 or self.output_size < 8:
            raise ValueError("num_inference_steps >= 1, max_text_tokens >= 2 and output_size >= 8 are needed")

    @property
    def sample_channels(self) -> int:
        """Channels of what the UNet denoises (pixel space: 3 * patch_size**2)."""
        return 3 * self.patch_size ** 2 if self.space == "pixel" else 4

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SubgoalConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown SubgoalConfig fields {unknown}")
        return cls(**data)


# Named configs; the trainer's matching settings (steps, batch, learning rate) are in
# training.subgoal.TRAIN_PRESETS.
CONFIGS: dict[str, dict[str, Any]] = {
    # InstructPix2Pix finetuned as in the paper: UNet, VAE and CLIP text encoder from --init,
    # 256 px, no conditioning dropout (the init learned guidance already). For a GPU. The
    # paper's sampler (DDIM 50 steps, image guidance 2.5, text guidance 7.5).
    "ip2p": dict(image_size=256, space="latent", text_encoder="clip", pretrained=True, conditioning_dropout=0.0,
                 beta_schedule="scaled_linear", num_inference_steps=50, text_guidance=7.5, image_guidance=2.5),
    # From scratch on 2 CPU cores, in pixel space at 96 px (the policy's goal size) with 4x4
    # patches as channels (a 24x24x48 sample, 96 channels in with the current frame's), widths
    # 32-64-128, one ResNet layer per level, self- and cross-attention at 12x12 and 6x6 only.
    # Measured on 2 cores shared with a policy training run (1 thread, torch 2.13, diffusers
    # 0.43, batch 32, fwd + bwd + AdamW, UNet alone; the cpu policy's step as a yardstick ran at
    # 165 samples/s in the same run, 200 on an idle machine with 2 threads):
    #   pixel, 4x4 patches, 32-64-128:   36 samples/s (4.3M params); UNet forward 258 ms at batch 24
    #   pixel, 4x4 patches, 48-96-192:   19 samples/s (9.5M)
    #   pixel, 4x4 patches, 64-128-256:  12 samples/s (16.6M); 2 layers per level: 8
    #   pixel, 2x2 patches (48x48), 32-64-128-256: 9 samples/s (16.3M)
    #   latent (a 4x-downsampling AutoencoderKL, 32-64-128) with a 64-128-256 UNet: 12 samples/s
    #     for the UNet, and the VAE encoder alone manages 30 images/s (two per sample), so a
    #     latent model pays more for encoding than for denoising; pixel space needs no
    #     autoencoder stage at all
    #   bf16 autocast (AMX) slowed training (36 -> 14); attention with diffusers' default of
    #     attention_head_dim=32 heads (head width 1-4) cost a third of the step: head_dim 32 here
    # So 32-64-128 in pixel space. The trainer's full step (data, augmentation, EMA) reaches
    # the rate given in training.subgoal.TRAIN_PRESETS["cpu"]. Guidance and step defaults:
    # benchmarks/subgoal_prediction.py (see the README).
    "cpu": dict(),
    # For tests: trains and samples in seconds.
    "tiny": dict(image_size=32, patch_size=2, block_out_channels=(16, 32), attention_levels=(False, True), head_dim=16,
                 cross_attention_dim=32, norm_num_groups=8, max_text_tokens=8, num_inference_steps=4,
                 output_size=32),
}


def named_config(name: str) -> SubgoalConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown subgoal config {name!r}; expected one of {sorted(CONFIGS)}")
    return SubgoalConfig(**CONFIGS[name])
