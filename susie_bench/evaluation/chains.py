"""Moved to :mod:`susie_bench.evaluation.chain_runner`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.evaluation import chain_runner as _moved

warnings.warn("susie_bench.evaluation.chains moved to susie_bench.evaluation.chain_runner", DeprecationWarning,
              stacklevel=2)
sys.modules[__name__] = _moved
