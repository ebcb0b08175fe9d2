"""Moved to :mod:`susie_bench.envs.calvin.geometry`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.envs.calvin import geometry as _moved

warnings.warn("susie_bench.envs.calvin.layout moved to susie_bench.envs.calvin.geometry", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
