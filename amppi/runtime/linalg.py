"""Deprecated: the old name of :mod:`amppi.workarounds.linalg`,
kept for old imports (imported, this name is that module)."""

import sys
import warnings

from amppi.workarounds import linalg

warnings.warn(
    "amppi.runtime.linalg is deprecated: import amppi.workarounds.linalg",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = linalg
