"""amppi: adaptive MPPI, its temperature, noise and model distribution tuned by BORE.

Importing it sets the XLA flags the CPU needs (:mod:`amppi.workarounds.xla_flags`), so import amppi
before JAX's first computation.

``amppi.tune(system, methods, ...)`` runs that tuning on one system in one call
(:func:`amppi.tuning.tune`; its result types live in :mod:`amppi.tuning`);
``amppi.tune_host(evaluate, system, methods, ...)`` tunes where g is a Python function
(a simulator JAX cannot trace); ``amppi.TuneResult`` is what both return (and what
``TuneResult.load`` reads back). They are imported on first use (PEP 562), so
``import amppi`` and ``import amppi.<light module>`` do not import JAX.
"""

from amppi.workarounds import xla_flags as _xla_flags

# Before anything imports jax: the CPU's XLA flags (amppi.workarounds.xla_flags;
# AMPPI_XLA_FLAGS=0 skips).
_xla_flags.configure_on_import()

#: The package version (``pyproject.toml``'s).
__version__ = "0.1.0"
__all__ = ["TuneResult", "__version__", "tune", "tune_host"]


def __getattr__(name: str):
    # each lazy name is imported here by name, so tests/test_public_api.py finds its source
    if name == "tune":
        from amppi.tuning import tune

        return tune
    if name == "tune_host":
        from amppi.tuning import tune_host

        return tune_host
    if name == "TuneResult":
        from amppi.tuning import TuneResult

        return TuneResult
    raise AttributeError(f"module 'amppi' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
