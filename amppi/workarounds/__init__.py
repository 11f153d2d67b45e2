"""Workarounds for the runtime under amppi, apart from the domain modules.

- :mod:`~amppi.workarounds.xla_flags`: the XLA flags the CPU needs, applied on ``import amppi``.
- :mod:`~amppi.workarounds.linalg`: Cholesky solves that keep amppi's own LAPACK calls off
  XLA's CPU thread pool, where batched LAPACK can deadlock jaxlib 0.10.
"""
