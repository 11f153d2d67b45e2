"""Moved to :mod:`amppi.analysis.stats`; this name stays for scripts that import it, and
``python -m experiments.stats`` (:mod:`experiments.stats.command`) is the command line."""

from amppi.analysis.stats import *  # noqa: F403
from amppi.analysis.stats import __all__ as _names
from experiments.stats.command import main

__all__ = [*_names, "main"]
