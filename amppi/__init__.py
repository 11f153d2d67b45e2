"""amppi: adaptive MPPI, its temperature, noise and model distribution tuned by BORE.

``amppi.tune(system, methods, ...)`` runs that tuning on one system in one call
(:func:`amppi.tuning.tune`; its result types live in :mod:`amppi.tuning`). It is
imported on first use, so ``import amppi`` stays cheap.
"""

#: The package version (``pyproject.toml``'s).
__version__ = "0.1.0"
__all__ = ["__version__", "tune"]


def __getattr__(name: str):
    if name == "tune":
        from amppi.tuning import tune

        return tune
    raise AttributeError(f"module 'amppi' has no attribute {name!r}")
