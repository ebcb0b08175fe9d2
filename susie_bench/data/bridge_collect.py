"""Moved to :mod:`susie_bench.collection.bridge`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.collection import bridge as _moved

warnings.warn("susie_bench.data.bridge_collect moved to susie_bench.collection.bridge", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
