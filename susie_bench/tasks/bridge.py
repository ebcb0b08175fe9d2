"""Moved to :mod:`susie_bench.tasks.widowx.bridge`; this name stays importable for one release."""

import sys
import warnings

from susie_bench.tasks.widowx import bridge as _moved

warnings.warn("susie_bench.tasks.bridge moved to susie_bench.tasks.widowx.bridge", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
