"""Moved to :mod:`susie_bench.data.calvin_format`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.data import calvin_format as _moved

warnings.warn("susie_bench.data.layout moved to susie_bench.data.calvin_format", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
