"""Workarounds for the runtime under amppi, apart from the domain modules.

- :mod:`~amppi.runtime.xla_flags`: the XLA flags the CPU needs, applied on ``import amppi``.
- :mod:`~amppi.runtime.linalg`: Cholesky solves that keep amppi's own LAPACK calls off
  XLA's CPU thread pool, where batched LAPACK can deadlock jaxlib 0.10.
"""
