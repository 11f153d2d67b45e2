"""amppi's optimisers inside other tools' tuning loops.

- :mod:`amppi.integrations.optuna`: :class:`~amppi.integrations.optuna.AmppiSampler`, any
  registry optimiser (BORE, GP-BO, TPE, CMA-ES, random search) as an Optuna sampler
  (``pip install -e ".[optuna]"``; ``docs/optuna.md``).

Nothing here is imported by ``import amppi``; each integration imports its tool when it is
imported itself.
"""
