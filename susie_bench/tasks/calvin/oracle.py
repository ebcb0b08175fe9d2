"""Moved to :mod:`susie_bench.experts.calvin.oracle`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.experts.calvin import oracle as _moved

warnings.warn("susie_bench.tasks.calvin.oracle moved to susie_bench.experts.calvin.oracle", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
