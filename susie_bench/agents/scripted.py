"""Moved to :mod:`susie_bench.experts.calvin.expert`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.experts.calvin import expert as _moved

warnings.warn("susie_bench.agents.scripted moved to susie_bench.experts.calvin.expert", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
