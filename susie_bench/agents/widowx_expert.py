"""Moved to :mod:`susie_bench.experts.widowx.expert`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.experts.widowx import expert as _moved

warnings.warn("susie_bench.agents.widowx_expert moved to susie_bench.experts.widowx.expert", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
