"""Deprecated: the old name of :mod:`amppi.workarounds` (the XLA flags and LAPACK
workarounds); :mod:`amppi.runtime.xla_flags` and :mod:`amppi.runtime.linalg` stay
importable, each the module of :mod:`amppi.workarounds` it was."""
