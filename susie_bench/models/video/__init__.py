"""UniPi's video model: a text-conditioned video diffusion model (a factorised space-time UNet
through diffusers) that turns the current frame and the instruction into the next frames."""

from susie_bench.models.video.config import CONFIGS, VideoConfig, named_config
from susie_bench.models.video.model import VideoModel

__all__ = ["CONFIGS", "VideoConfig", "VideoModel", "named_config"]
