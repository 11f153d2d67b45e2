"""Moved to :mod:`amppi.analysis.stats`; this name stays for scripts that import it.
``python -m experiments.stats`` is :mod:`amppi.study.stats_command`."""

from amppi.analysis.stats import *  # noqa: F403
from amppi.analysis.stats import __all__ as _names
from amppi.study.stats_command import main

__all__ = [*_names, "main"]
