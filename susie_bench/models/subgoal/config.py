"""The subgoal model's configuration, and the named configs ``ip2p``, ``cpu`` and ``tiny``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from susie_bench.models.config import ModelConfig

SPACES = ("pixel", "latent")
PREDICTION_TYPES = ("epsilon", "v_prediction", "sample")
TEXT_ENCODERS = ("minilm", "clip")


@dataclass(frozen=True)
class SubgoalConfig(ModelConfig):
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
        prediction_type: what the UNet predicts (diffusers' names): ``"epsilon"`` (the noise,
            InstructPix2Pix's), ``"v_prediction"`` or ``"sample"`` (the clean encoding).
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
    prediction_type: str = "epsilon"
    conditioning_dropout: float = 0.05
    augment: bool = True
    num_inference_steps: int = 20
    text_guidance: float = 2.0
    image_guidance: float = 1.0
    output_size: int = 96

    def __post_init__(self) -> None:
        if self.space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}, got {self.space!r}")
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"prediction_type must be one of {PREDICTION_TYPES}, got {self.prediction_type!r}")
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


# Named configs; the trainer's matching settings (steps, batch, learning rate) are in
# training.subgoal.TRAIN_PRESETS.
CONFIGS: dict[str, dict[str, Any]] = {
    # InstructPix2Pix finetuned as in the paper: UNet, VAE and CLIP text encoder from --init,
    # 256 px, no conditioning dropout (the init learned guidance already). For a GPU. The
    # paper's sampler (DDIM 50 steps, image guidance 2.5, text guidance 7.5).
    "ip2p": dict(image_size=256, space="latent", text_encoder="clip", pretrained=True, conditioning_dropout=0.0,
                 beta_schedule="scaled_linear", num_inference_steps=50, text_guidance=7.5, image_guidance=2.5),
    # From scratch on 2 CPU cores, in pixel space at 96 px (the policies' goal size until
    # the recipe study moved them to 64; their goals are resized) with 2x2
    # patches folded into channels (a 48x48x12 sample; 24 channels in with the current
    # frame's), a 4-level UNet of widths 32-32-64-128 (48, 24, 12, 6 px), one ResNet layer per
    # level, self- and cross-attention (MiniLM tokens, 384-d, projected to 128) at 12 and 6 px
    # only. Chosen from these measurements, all on 2 cores shared with other training runs, so
    # read the ratios (benchmarks/subgoal_throughput.py, torch 2.13, diffusers 0.43, 1 thread,
    # batch 32, fwd + bwd + AdamW; the cpu policy's training step as a yardstick in the same
    # rounds: 73.5 samples/s there, 200 on an idle machine with 2 threads):
    #   2x2 patches, 32-32-64-128 (this config):   9.1 samples/s (4.4M params)
    #   2x2 patches, 32-64-64-128:                 7.2
    #   4x4 patches (24x24x48), 32-64-128:         14.0 (4.3M)
    #   4x4 patches, 64-64-128:                    11.0
    #   4x4 patches, 64-128-256:                   5.8 (16.6M)
    # and, in an earlier probe on the same machine: a latent model (a 4x-downsampling
    # AutoencoderKL, 32-64-128, 4 channels) whose VAE encoder alone ran at 30 images/s (two per
    # sample: more than its UNet's cost), so no latent space and no autoencoder stage here;
    # bf16 autocast (AMX) made training 2.5x slower; diffusers' default attention_head_dim
    # (read as the number of heads: width-1 to -4 heads) made attention a third of the step.
    # 4x4 patches are faster per step but learn far slower: overfitting 16 held-out pairs for
    # 80 steps (AdamW 1e-3) took the loss from 1.12 to 0.70 (32-64-128), 0.54 (64-64-128) and
    # 0.25 (2x2, 32-32-64-128); on the ABC training set the 4x4 model was at 0.90 after 300
    # steps where this one was at 0.56. The UNet's 32-wide top level cannot carry a 48-channel
    # sample plus its 48-channel condition; 2x2 patches (12 + 12 channels) fit it.
    # It predicts the clean sample (x0), not the noise: overfitting 16 held-out pairs for 150
    # steps (AdamW 1e-3, no dropout) and sampling them (DDIM 20, no guidance) gave an RMSE
    # against the true frames of 67.9 levels predicting epsilon (pure noise still), 44.5
    # predicting v and 16.2 predicting x0 (copying the current frame: 30.4). A small UNet
    # learns to carry the white noise of epsilon through to its output very slowly (its
    # epsilon loss sat at 0.14 at every noise level past t = 300 after 1000 steps on the ABC
    # set, where "the future is the present" alone gives 0.001 at t = 900, and its x0 error
    # there was 116 levels); predicting x0 only asks it to carry the (smooth) frame.
    # Speed: the whole training step ran at 0.12-0.13x the cpu policy's in the same rounds
    # (9.1 vs 73.5 samples/s on a crowded machine, 20.4 vs 160 on a quieter one), so about 25
    # samples/s on an idle 2-core machine: the 10k steps of 32 of
    # training.subgoal.TRAIN_PRESETS["cpu"] take ~3 h (the trainer itself, 1 thread, shared
    # machine: 19-22 samples/s; 2 threads alone: 29-36). Sampling defaults, from
    # benchmarks/subgoal_prediction.py on a 1200-step probe of this config (64 held-out D
    # pairs; RMSE on the pixels that change in 20 steps, copying the current frame: 72.3, the
    # mean frame: 54.2): DDIM 20 steps with
    # text / image guidance 1/1: 62.0, 2/1: 61.7, 2/1.5: 62.9, 4/1.5: 63.2; 10 steps 60.5,
    # 50 steps 62.5 (fewer steps blur more, which RMSE rewards). Guidance did not help that
    # early model; text 2, image 1 (two branches: the unconditional one has weight 0) is kept
    # so that the instruction is amplified, at 0.65 s per subgoal in a batch of 8 (0.95 s
    # alone) on 1 shared core. Rerun on the shipped model (10k steps, the same 64 pairs, one
    # draw / the mean of 4 draws): 20 steps 2/1: 58.6 / 52.3; 1/1: 58.6 / 52.4; 4/1.5: 60.4 /
    # 53.9; 10 steps 2/1: 58.9 / 53.0. Guidance still does not move RMSE, which cannot tell a
    # frame that follows the instruction from a likely-looking one; 2/1 stays the default.
    "cpu": dict(prediction_type="sample"),
    # For tests: trains and samples in seconds.
    "tiny": dict(image_size=32, patch_size=2, prediction_type="sample", block_out_channels=(16, 32), attention_levels=(False, True), head_dim=16,
                 cross_attention_dim=32, norm_num_groups=8, max_text_tokens=8, num_inference_steps=4,
                 output_size=32),
}


def named_config(name: str) -> SubgoalConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown subgoal config {name!r}; expected one of {sorted(CONFIGS)}")
    return SubgoalConfig(**CONFIGS[name])
