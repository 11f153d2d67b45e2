"""Deprecated: the old name of :mod:`amppi.workarounds.xla_flags`,
kept for old imports (imported, this name is that module)."""

import sys
import warnings

from amppi.workarounds import xla_flags

warnings.warn(
    "amppi.runtime.xla_flags is deprecated: import amppi.workarounds.xla_flags",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = xla_flags
