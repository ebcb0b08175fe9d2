"""Moved to :mod:`susie_bench.collection.calvin`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.collection import calvin as _moved

warnings.warn("susie_bench.data.collect moved to susie_bench.collection.calvin", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
