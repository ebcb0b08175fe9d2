"""Moved to :mod:`susie_bench.envs.widowx.training_scenes`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.envs.widowx import training_scenes as _moved

warnings.warn("susie_bench.envs.widowx.training moved to susie_bench.envs.widowx.training_scenes", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
