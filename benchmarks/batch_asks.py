"""q candidates per iteration on the synthetic problems: regret by round and evaluation.

Run from the repository root::

    .venv/bin/python -m benchmarks.batch_asks --seeds 5 --iterations 16 --batches 1,4 \\
        --out benchmarks/results/batch_asks/batch_asks.md

Every method runs ``--iterations`` rounds of ``q`` asks (``amppi.optim.batch.ask_batch``:
independent draws for random search, TPE and CMA-ES, the constant liar for BORE and
GP-BO), each round's ``q`` points evaluated together, as one jitted ``lax.scan`` per seed
(``benchmarks.synthetic.make_scan_run``). The peer ``optuna-tpe`` (the ``bench`` extra:
Optuna 5) is Optuna's batch rule for TPE: ``TPESampler(constant_liar=True)``, ``q``
``study.ask()`` calls a round, then ``q`` tells (its seeds are NumPy's, so its draws are
not ours). For each ``q`` it reports the simple regret
``f(x*) - f_min`` at the best observed point (mean and standard error over seeds):

- at equal iterations: after all ``--iterations`` rounds (``iterations x q`` evaluations),
  what a batched GPU evaluation buys when a round costs about as much as one evaluation;
- at equal evaluations: after ``--iterations`` evaluations (``iterations / q`` rounds), what
  the batch rule costs against asking one point at a time.

The machine is printed first; the table goes to stdout and to ``--out``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402

from amppi.optim import make  # noqa: E402
from benchmarks.common import emit_table, machine  # noqa: E402
from benchmarks.optimisers import _numpy_objective, _regret, parse_method  # noqa: E402
from benchmarks.synthetic import (  # noqa: E402
    BRANIN,
    HARTMANN6,
    Problem,
    make_scan_run,
    objective,
    simple_regret,
)

PROBLEMS = {p.name: p for p in (BRANIN, HARTMANN6)}


def regrets(method: str, problem: Problem, q: int, iterations: int, seeds: int):
    """Per seed: regret after ``iterations`` rounds and after ``iterations`` evaluations.

    Returns:
        ``(at equal iterations, at equal evaluations, seconds of the first run)``.
    """
    budget = iterations * q
    if method == "optuna-tpe":
        return _optuna_regrets(problem, q, iterations, seeds)
    name, options = parse_method(method)
    opt = make(name, problem.box.ndim, budget, **options)
    run = jax.jit(make_scan_run(opt, objective(problem), budget, batch=q))
    by_rounds, by_evaluations, first_s = [], [], math.nan
    for key in jax.random.split(jax.random.key(0), seeds):
        start = time.perf_counter()
        xs, ys = jax.block_until_ready(run(key))
        first_s = time.perf_counter() - start if math.isnan(first_s) else first_s
        by_rounds.append(float(simple_regret(problem, xs, ys)))
        by_evaluations.append(float(simple_regret(problem, xs[:iterations], ys[:iterations])))
    return by_rounds, by_evaluations, first_s


def _optuna_regrets(problem: Problem, q: int, iterations: int, seeds: int):
    """:func:`regrets` for Optuna's constant-liar TPE (ask ``q`` trials, then tell them)."""
    import warnings

    import numpy as np
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    by_rounds, by_evaluations, first_s = [], [], math.nan
    for seed in range(seeds):
        start = time.perf_counter()
        sampler = optuna.samplers.TPESampler(seed=seed, constant_liar=q > 1)
        study = optuna.create_study(sampler=sampler)
        value = _numpy_objective(problem, seed)
        dim = problem.box.ndim
        xs, ys = [], []
        for _ in range(iterations):
            trials = [study.ask() for _ in range(q)]
            for trial in trials:
                u = np.array([trial.suggest_float(f"u{i}", 0.0, 1.0) for i in range(dim)])
                xs.append(u)
                ys.append(value(u))
            for trial, y in zip(trials, ys[-q:], strict=True):
                study.tell(trial, y)
        first_s = time.perf_counter() - start if math.isnan(first_s) else first_s
        by_rounds.append(_regret(problem, xs, ys))
        by_evaluations.append(_regret(problem, xs[:iterations], ys[:iterations]))
    return by_rounds, by_evaluations, first_s


def _methods(text: str) -> list[str]:
    return text.split(";") if ";" in text or ":" in text else text.split(",")


def _mean_se(values: list[float]) -> str:
    se = statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else math.nan
    return f"{statistics.mean(values):.3f} ± {se:.3f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--methods",
        default="random,bore-mlp,bore-rf,gp-homo,tpe,cmaes",
        help="registry names, each with options as NAME:KEY=VALUE[,KEY=VALUE...] "
        "(e.g. bore-mlp:batch_rule=independent), or the peer optuna-tpe; separate methods "
        "with ';' when options are given",
    )
    parser.add_argument("--problems", default="branin,hartmann6")
    parser.add_argument("--batches", default="1,4,16", help="the q values, comma-separated")
    parser.add_argument("--iterations", type=int, default=16)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    batches = [int(q) for q in args.batches.split(",")]
    if any(q < 1 or args.iterations % q for q in batches):
        parser.error(f"each q of --batches must be >= 1 and divide --iterations {args.iterations}")
    print(machine(), flush=True)
    lines = [
        f"{args.seeds} seeds, {args.iterations} iterations; regret mean ± standard error",
        "",
        "| problem | method | q | at equal iterations (evaluations) | "
        "at equal evaluations (iterations) | first run s |",
        "|---|---|---|---|---|---|",
    ]
    for problem in (PROBLEMS[p] for p in args.problems.split(",")):
        for method in _methods(args.methods):
            for q in batches:
                lines.append(_row(problem, method, q, args.iterations, args.seeds))
                print(lines[-1], flush=True)
    emit_table(lines, args.out)


def _row(problem: Problem, method: str, q: int, iterations: int, seeds: int) -> str:
    rounds, evaluations, first_s = regrets(method, problem, q, iterations, seeds)
    return (
        f"| {problem.name} | {method} | {q} | {_mean_se(rounds)} ({iterations * q}) | "
        f"{_mean_se(evaluations)} ({iterations // q}) | {first_s:.1f} |"
    )


if __name__ == "__main__":
    main()
