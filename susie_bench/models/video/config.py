"""The video model's configuration, and the named configs ``paper``, ``cpu`` and ``tiny``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from susie_bench.models.config import ModelConfig

PREDICTION_TYPES = ("epsilon", "v_prediction", "sample")


@dataclass(frozen=True)
class VideoConfig(ModelConfig):
    """Architecture, training noise and sampling defaults of UniPi's video model: a factorised
    space-time UNet (diffusers' ``UNet3DConditionModel``: 2D convolutions and attention over
    each frame, 1D convolutions and attention across frames) that denoises ``frames`` frames,
    the current frame stacked on the input channels of every one of them and the instruction's
    sentence embedding (the bundled MiniLM's, 384-d, a length-1 sequence) as cross-attention
    context.

    Fields:
        frames: H, the frames generated: s_t .. s_t+H-1 (frame 0 reproduces the current one),
            so a plan holds H - 1 actions.
        image_size: the side (px) the model works at; frames are resized to it.
        patch_size: each ``patch_size`` x ``patch_size`` pixel patch is folded into channels
            (``pixel_unshuffle``), so the UNet runs at ``image_size / patch_size``.
        block_out_channels, layers_per_block, attention_levels, attention_heads, norm_num_groups:
            the UNet. ``attention_levels[i]``: whether level ``i`` (resolution halving each
            level) has spatial self- and cross-attention and temporal attention (the middle
            block always has them). ``attention_heads``: heads of every attention layer (one
            count for all levels: ``UNet3DConditionModel`` takes no per-level count).
        augment: the policies' augmentation (random resized crop, colour jitter), one draw
            shared by every frame of a clip.
        text_dim: the sentence embedding's size (the cross-attention context dimension).
        beta_schedule, num_train_timesteps, prediction_type: the noise schedule and what the
            UNet predicts (diffusers' names).
        text_dropout: the probability that training replaces a sample's instruction by the
            null text (zeros), which classifier-free guidance needs.
        num_inference_steps, text_guidance: DDIM sampling defaults; guidance
            ``eps(img, 0) + w * (eps(img, txt) - eps(img, 0))``.
    """

    frames: int = 10
    image_size: int = 128
    patch_size: int = 1
    block_out_channels: tuple[int, ...] = (64, 128, 256, 640)
    layers_per_block: int = 2
    attention_levels: tuple[bool, ...] = (False, True, True, True)
    attention_heads: int = 8
    norm_num_groups: int = 32
    augment: bool = True
    text_dim: int = 384
    beta_schedule: str = "squaredcos_cap_v2"
    num_train_timesteps: int = 1000
    prediction_type: str = "v_prediction"
    text_dropout: float = 0.1
    num_inference_steps: int = 50
    text_guidance: float = 4.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "block_out_channels", tuple(int(c) for c in self.block_out_channels))
        object.__setattr__(self, "attention_levels", tuple(bool(a) for a in self.attention_levels))
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"prediction_type must be one of {PREDICTION_TYPES}, got {self.prediction_type!r}")
        if self.frames < 2:
            raise ValueError(f"frames must be >= 2 (a plan needs two frames per action), got {self.frames}")
        levels = len(self.block_out_channels)
        if levels < 1 or len(self.attention_levels) != levels:
            raise ValueError(f"block_out_channels {self.block_out_channels} and attention_levels "
                             f"{self.attention_levels} must be equally long and non-empty")
        if any(c % self.norm_num_groups or c % self.attention_heads for c in self.block_out_channels):
            raise ValueError(f"every width of {self.block_out_channels} must divide by norm_num_groups "
                             f"({self.norm_num_groups}) and attention_heads ({self.attention_heads})")
        grid = self.image_size // self.patch_size
        if self.image_size % self.patch_size or grid % 2 ** (levels - 1):
            raise ValueError(f"image_size {self.image_size} / patch_size {self.patch_size} = {grid} must be a "
                             f"whole number divisible by 2**{levels - 1} (the UNet halves it per level)")
        if not 0 <= self.text_dropout < 1:
            raise ValueError(f"text_dropout must be in [0, 1), got {self.text_dropout}")
        if self.num_inference_steps < 1:
            raise ValueError(f"num_inference_steps must be >= 1, got {self.num_inference_steps}")

    @property
    def sample_channels(self) -> int:
        """Channels of one frame as the UNet sees it (3 * patch_size**2)."""
        return 3 * self.patch_size ** 2


# Named configs; the trainer's matching settings (steps, batch, learning rate) are in
# training.unipi.TRAIN_PRESETS["video"].
CONFIGS: dict[str, dict[str, Any]] = {
    # The UniPi paper's sizes (Du et al. 2023): H = 10 frames at 128 px in pixel space, a
    # 4-level factorised space-time UNet of widths 64-128-256-640. Ours where the paper gives
    # nothing to copy: v-prediction (Imagen Video's, on which UniPi's model builds), attention
    # below the 128 px level, 8 heads, DDIM 50 steps, guidance 4. For a GPU.
    "paper": dict(),
    # For 2 CPU cores: 6 frames (5 actions per plan) at 48 px, 2x2 patches folded into
    # channels (a 6x24x24x12 clip; 24 channels in with the current frame's), a 4-level UNet of
    # widths 32-32-64-128 (24, 12, 6, 3 px), one layer per level, attention (spatial self- and
    # cross-attention, temporal attention) at 3 px and in the middle block only; the temporal
    # convolutions mix frames at every level. It predicts the clean clip, which the subgoal
    # model's cpu config found a small UNet learns far faster than the noise. Chosen from
    # fwd + bwd + AdamW at batch 8, 1 thread (torch 2.13, diffusers 0.43), on 2 cores loaded by
    # two other training runs, so read the ratios to the yardstick, the subgoal cpu config's
    # training step in the same round (13.0 samples/s there; ~25 on an idle machine):
    #   6 frames, 48 px, 32-64-128, attention at 12 and 6 px:          1.7 samples/s (7.5M params)
    #   8 frames, the same:                                              1.2
    #   6 frames, 64 px, the same:                                       0.7
    #   6 frames, 48 px, 32-32-64-128, attention at 6 and 3 px:          3.5 (7.6M)
    #   6 frames, 48 px, 32-32-64-128, attention at 3 px (this config):  5.1 (7.0M)
    #   6 frames, 32 px, 32-64-128, attention at 4 px:                   6.4 (6.8M)
    #   8 frames, 48 px, 32-32-64-128, attention at 6 and 3 px:          2.5
    # (1 attention head then; with this config's 4 heads and the augmentation, two later rounds
    # gave 4.7 and 4.9 samples/s beside a yardstick at 18.6 and 18.4, and 5.9 at batch 16.)
    # (benchmarks/unipi_throughput.py --candidates reruns them all.) At 32 px a block is ~2 px
    # across. This config runs at 0.26-0.39x the yardstick, which
    # trains at ~25 samples/s on an idle 2-core machine: 6.5-10 clips/s, a little more at batch
    # 16, so 7k steps of 16 were estimated at ~3-4 h. The shipped run, training alone, averaged
    # 2.3 s a step (7 clips/s) on one machine and 3.7 s (4.3 clips/s) on a slower one, so the
    # trainer's cpu preset is 5k steps: 3.2-5.1 h.
    "cpu": dict(frames=6, image_size=48, patch_size=2, block_out_channels=(32, 32, 64, 128), layers_per_block=1,
                attention_levels=(False, False, False, True), attention_heads=4, norm_num_groups=16,
                prediction_type="sample", num_inference_steps=20, text_guidance=2.0),
    # For tests: trains and samples in seconds.
    "tiny": dict(frames=4, image_size=16, patch_size=2, block_out_channels=(16, 32), layers_per_block=1,
                 attention_levels=(False, True), attention_heads=2, norm_num_groups=8, prediction_type="sample",
                 num_inference_steps=3, text_guidance=2.0),
}


def named_config(name: str) -> VideoConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown video config {name!r}; expected one of {sorted(CONFIGS)}")
    return VideoConfig(**CONFIGS[name])
