"""The SuSIE policy family (config, model, loss, sampling) shared by every image-based agent."""

from susie_bench.models.diffusion_policy.config import ACTION_CONVENTIONS, ACTION_HEADS, ARCHITECTURES, DiffusionPolicyConfig, named_config
from susie_bench.models.diffusion_policy.model import DiffusionPolicy

__all__ = ["ACTION_CONVENTIONS", "ACTION_HEADS", "ARCHITECTURES", "DiffusionPolicy", "DiffusionPolicyConfig", "named_config"]
