"""BORE as an Optuna sampler: ``amppi.integrations.optuna.AmppiSampler`` in a plain study.

Optuna is where most researchers tune; ``AmppiSampler`` puts any optimiser of
:mod:`amppi.optim` (BORE, GP-BO, TPE, CMA-ES, random search) behind Optuna's sampler
interface, so an existing ``objective(trial)`` runs unchanged. The objective here is a
stand-in for a controller's tuning, over a mixed search space: a temperature searched on
a log scale, a noise level, a number of samples (an int, log-scaled) and a noise schedule
(a categorical, one-hot encoded for the model). Its minimum, 0, is at temperature 1, noise
0.8, 256 samples and the ``"cosine"`` schedule, so the best value is the regret. Optuna's
``TPESampler`` runs beside it at the same budget.

Needs the ``optuna`` extra: ``pip install -c constraints.txt -e ".[optuna]"``.

    python examples/optuna_bore.py                        # bore-mlp-local, 40 trials
    python examples/optuna_bore.py --method bore-rf --trials 60
"""

from __future__ import annotations

import argparse
import math

import optuna

from amppi.integrations.optuna import AmppiSampler

SCHEDULE_COST = {"none": 1.0, "linear": 0.5, "cosine": 0.0}


def objective(trial: optuna.Trial) -> float:
    """A toy tuning cost of four hyper-parameters, 0 at its minimum."""
    temperature = trial.suggest_float("temperature", 0.01, 50.0, log=True)
    noise = trial.suggest_float("noise", 0.1, 2.0)
    samples = trial.suggest_int("samples", 16, 4096, log=True)
    schedule = trial.suggest_categorical("schedule", list(SCHEDULE_COST))
    return (
        math.log10(temperature) ** 2
        + (noise - 0.8) ** 2
        + 0.1 * (math.log2(samples) - 8.0) ** 2
        + SCHEDULE_COST[schedule]
    )


def main(argv: list[str] | None = None) -> dict[str, optuna.Study]:
    """Run the study with ``AmppiSampler`` and with ``TPESampler``; print each best.

    Returns:
        The two studies, by sampler: ``{"amppi": ..., "tpe": ...}``.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="bore-mlp-local", help="an amppi.optim name")
    parser.add_argument("--trials", type=int, default=40, help="trials of each study")
    parser.add_argument("--startup", type=int, default=10, help="n_startup_trials")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    samplers = {
        # budget: the study's length (the buffers' capacity; BORE's gamma schedule spans it)
        "amppi": AmppiSampler(
            args.method, budget=args.trials, seed=args.seed, n_startup_trials=args.startup
        ),
        "tpe": optuna.samplers.TPESampler(seed=args.seed, n_startup_trials=args.startup),
    }
    studies = {}
    for name, sampler in samplers.items():
        study = optuna.create_study(sampler=sampler, direction="minimize")
        study.optimize(objective, n_trials=args.trials)
        studies[name] = study
        best = ", ".join(
            f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in study.best_params.items()
        )
        print(f"{sampler}: best {study.best_value:.4f} after {args.trials} trials ({best})")
    return studies


if __name__ == "__main__":
    main()
