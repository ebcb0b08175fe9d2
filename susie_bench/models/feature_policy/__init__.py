"""Policy heads on frozen state-encoder features (LCBC, GCBC / SuSIE's low level, Oracle GCBC),
trained on cached features, and the encoder + head pair the agents act with."""

from susie_bench.models.feature_policy.config import ARCHITECTURES, FeaturePolicyConfig, named_config
from susie_bench.models.feature_policy.model import ActorConfig, FeatureActor, FeaturePolicy

__all__ = ["ARCHITECTURES", "ActorConfig", "FeatureActor", "FeaturePolicy", "FeaturePolicyConfig", "named_config"]
