"""Deprecated: the old name of :mod:`amppi.outer_loop.objective`,
kept for old imports (imported, this name is that module)."""

import sys
import warnings

from amppi.outer_loop import objective

warnings.warn(
    "amppi.loop.objective is deprecated: import amppi.outer_loop.objective",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = objective
