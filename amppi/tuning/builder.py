"""Deprecated: the old name of :mod:`amppi.outer_loop.builder`,
kept for old imports (imported, this name is that module)."""

import sys
import warnings

from amppi.outer_loop import builder

warnings.warn(
    "amppi.tuning.builder is deprecated: import amppi.outer_loop.builder",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = builder
