"""Deprecated: the old name of :mod:`amppi.outer_loop` (Algorithm 3: g, the scan over
iterations, and the run's builder). Its names stay importable from here; import them
from :mod:`amppi.outer_loop`."""

import warnings

from amppi.outer_loop import *  # noqa: F403
from amppi.outer_loop import __all__  # noqa: F401

warnings.warn("amppi.loop is deprecated: import amppi.outer_loop", DeprecationWarning, stacklevel=2)
