"""SuSIE's subgoal model: an image-editing diffusion model (InstructPix2Pix's architecture,
through diffusers) that turns the current frame into the frame k steps later, given the
instruction (config, model, text encoders)."""

from susie_bench.models.subgoal.config import CONFIGS, SubgoalConfig, named_config
from susie_bench.models.subgoal.model import SubgoalModel, guide

__all__ = ["CONFIGS", "SubgoalConfig", "SubgoalModel", "guide", "named_config"]
