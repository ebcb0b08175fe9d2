"""UniPi's inverse dynamics model pi(a_t | s_t, s_t+1), which turns a generated video into actions."""

from susie_bench.models.inverse_dynamics.config import CONFIGS, InverseDynamicsConfig, named_config
from susie_bench.models.inverse_dynamics.model import InverseDynamicsModel

__all__ = ["CONFIGS", "InverseDynamicsConfig", "InverseDynamicsModel", "named_config"]
