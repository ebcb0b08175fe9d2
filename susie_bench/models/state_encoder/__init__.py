"""The state encoder: camera frames -> features, pretrained to regress the simulator's state,
frozen under the policy heads of :mod:`susie_bench.models.feature_policy`."""

from susie_bench.models.state_encoder.config import (
    ARCHITECTURES,
    StateEncoderConfig,
    encode_robot,
    named_config,
    state_targets,
    target_groups,
)
from susie_bench.models.state_encoder.model import StateEncoder, random_shift

__all__ = ["ARCHITECTURES", "StateEncoder", "StateEncoderConfig", "encode_robot", "named_config", "random_shift",
           "state_targets", "target_groups"]
