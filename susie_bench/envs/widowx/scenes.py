"""Moved to :mod:`susie_bench.envs.widowx.scene`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.envs.widowx import scene as _moved

warnings.warn("susie_bench.envs.widowx.scenes moved to susie_bench.envs.widowx.scene", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
