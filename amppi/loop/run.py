"""Deprecated: the old name of :mod:`amppi.outer_loop.run`,
kept for old imports (imported, this name is that module)."""

import sys
import warnings

from amppi.outer_loop import run

warnings.warn(
    "amppi.loop.run is deprecated: import amppi.outer_loop.run", DeprecationWarning, stacklevel=2
)
sys.modules[__name__] = run
