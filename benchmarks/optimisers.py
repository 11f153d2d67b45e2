"""Optimiser benchmark: simple regret and wall time on Branin, Hartmann6, heteroscedastic Branin.

Run from the repository root::

    .venv/bin/python -m benchmarks.optimisers --seeds 10 \\
        --out benchmarks/results/optimisers/optimisers.md

For every registry optimiser (missing modules are skipped) and, when installed, the
peers (``pip install -e ".[bench]"``: Optuna 5 and pycma 4): ``optuna-tpe``, Optuna's
default sampler (``TPESampler()``, multivariate since Optuna 5), ``optuna-gp``, its
``GPSampler()`` (it also needs ``torch``, which the extra leaves out for its size; the CPU
build is enough), and ``pycma``, each at its defaults with the seed. It reports the simple
regret ``f(x*) - f_min`` of the true noise-free function at the best *observed* point
after ``--budget`` noisy evaluations (mean and standard error over seeds) and the wall time
of one run: the registry optimisers run as one jitted ``lax.scan`` per run, timed once
with compilation and then warm. It then times one ``ask`` of BORE-MLP and GP-BO
(``gp-homo``) as the number of observations grows (a bare ``--sizes`` skips this), and
plots it. The machine is printed first; the tables go to stdout and to ``--out``, the
per-seed regrets to the same name with ``.json``, the plot beside them.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
import statistics
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi.optim import NAMES, get, make  # noqa: E402
from amppi.optim.registry import option_value  # noqa: E402
from benchmarks.common import machine  # noqa: E402
from benchmarks.synthetic import (  # noqa: E402
    BRANIN,
    HARTMANN6,
    HETERO_BRANIN,
    Problem,
    make_scan_run,
    objective,
    simple_regret,
)

PROBLEMS = {p.name: p for p in (BRANIN, HARTMANN6, HETERO_BRANIN)}
NOISE = {"branin": "std 1", "hartmann6": "std 0.1", "hetero-branin": "std √10 (0.1 + x̃1)"}


@dataclass(frozen=True)
class Row:
    """One method on one problem: regret per seed, first-run and mean warm seconds per run."""

    method: str
    problem: str
    regrets: tuple[float, ...]
    first_s: float
    warm_s: float


def parse_method(spec: str) -> tuple[str, dict[str, object]]:
    """``"bore-mlp:min_distance=0.02,epochs=200"`` -> ``("bore-mlp", {...})``: a registry
    optimiser with options (values read as Python literals, else kept as strings)."""
    name, _, options = spec.partition(":")
    parsed: dict[str, object] = {}
    for item in filter(None, options.split(",")):
        key, sep, value = item.partition("=")
        if not (sep and key):
            raise ValueError(f"expected NAME:KEY=VALUE[,KEY=VALUE...], got {spec!r}")
        parsed[key] = option_value(value)
    return name, parsed


def bench_registry(
    spec: str, problem: Problem, seeds: int, budget: int, first_seed: int = 0
) -> Row:
    name, options = parse_method(spec)
    opt = make(name, problem.box.ndim, budget, **options)
    run = jax.jit(make_scan_run(opt, objective(problem), budget))
    keys = jax.random.split(jax.random.key(0), first_seed + seeds)[first_seed:]
    regrets, times = [], []
    for key in keys:
        start = time.perf_counter()
        xs, ys = jax.block_until_ready(run(key))
        times.append(time.perf_counter() - start)
        regrets.append(float(simple_regret(problem, xs, ys)))
    return Row(spec, problem.name, tuple(regrets), times[0], statistics.mean(times[1:] or times))


def _numpy_objective(problem: Problem, seed: int) -> Callable[[np.ndarray], float]:
    """The same noisy objective (to minimise, natural noise) for host-side peers."""
    f = jax.jit(lambda u: problem.f(problem.box.decode(u)))
    std = jax.jit(lambda u: problem.noise_std(problem.box.decode(u)))
    rng = np.random.default_rng(seed)

    def value(u: np.ndarray) -> float:
        u = jnp.asarray(u, jnp.float32)
        return float(f(u)) + float(std(u)) * float(rng.standard_normal())

    return value


def _regret(problem: Problem, xs: list[np.ndarray], ys: list[float]) -> float:
    best = xs[int(np.argmin(ys))]
    return float(problem.regret(problem.box.decode(jnp.asarray(best, jnp.float32))))


def _optuna_run(sampler_name: str, problem: Problem, seed: int, budget: int) -> float:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    samplers = {"optuna-tpe": optuna.samplers.TPESampler, "optuna-gp": optuna.samplers.GPSampler}
    study = optuna.create_study(sampler=samplers[sampler_name](seed=seed))
    value = _numpy_objective(problem, seed)
    dim = problem.box.ndim
    xs: list[np.ndarray] = []
    ys: list[float] = []

    def trial_value(trial) -> float:
        u = np.array([trial.suggest_float(f"u{i}", 0.0, 1.0) for i in range(dim)])
        y = value(u)
        xs.append(u)
        ys.append(y)
        return y

    study.optimize(trial_value, n_trials=budget)
    return _regret(problem, xs, ys)


def _cma_run(problem: Problem, seed: int, budget: int) -> float:
    import cma

    value = _numpy_objective(problem, seed)
    dim = problem.box.ndim
    es = cma.CMAEvolutionStrategy(
        np.full(dim, 0.5), 0.3, {"bounds": [0.0, 1.0], "seed": seed + 1, "verbose": -9}
    )
    xs: list[np.ndarray] = []
    ys: list[float] = []
    while len(ys) < budget:
        candidates = es.ask()[: budget - len(ys)]
        values = [value(np.asarray(u)) for u in candidates]
        xs += [np.asarray(u) for u in candidates]
        ys += values
        if len(candidates) == es.popsize:
            es.tell(candidates, values)
    return _regret(problem, xs, ys)


PEERS: dict[str, tuple[str, Callable[[Problem, int, int], float]]] = {
    "optuna-tpe": ("optuna", lambda p, s, b: _optuna_run("optuna-tpe", p, s, b)),
    "optuna-gp": ("torch", lambda p, s, b: _optuna_run("optuna-gp", p, s, b)),
    "pycma": ("cma", _cma_run),
}


def bench_peer(name: str, problem: Problem, seeds: int, budget: int, first_seed: int = 0) -> Row:
    run = PEERS[name][1]
    regrets, times = [], []
    for seed in range(first_seed, first_seed + seeds):
        start = time.perf_counter()
        regrets.append(run(problem, seed, budget))
        times.append(time.perf_counter() - start)
    return Row(name, problem.name, tuple(regrets), times[0], statistics.mean(times[1:] or times))


def ask_time(name: str, n: int, dim: int = 6, repeats: int = 3) -> tuple[float, float]:
    """(compile seconds, median warm seconds) of one ask with ``n`` observations told.

    The first run is compilation plus one ask; asks slower than 5 s are not repeated.
    """
    opt = make(name, dim, n + 1, num_initial=0)
    xs = jax.random.uniform(jax.random.key(1), (n, dim))
    ys = -jnp.sum((xs - 0.3) ** 2, axis=-1)

    def fill(key: jax.Array):
        return jax.lax.scan(lambda s, xy: (opt.tell(s, *xy), None), opt.init(key), (xs, ys))[0]

    state = jax.block_until_ready(jax.jit(fill)(jax.random.key(2)))
    ask = jax.jit(opt.ask)
    start = time.perf_counter()
    jax.block_until_ready(ask(jax.random.key(3), state))
    compile_s = time.perf_counter() - start
    warm = []
    for r in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(ask(jax.random.key(4 + r), state))
        warm.append(time.perf_counter() - start)
        if warm[-1] > 5.0:
            break
    return compile_s, statistics.median(warm)


def available(name: str) -> bool:
    if name in PEERS:
        return importlib.util.find_spec(PEERS[name][0]) is not None
    try:
        get(parse_method(name)[0])
    except ModuleNotFoundError:
        return False
    return True


def standard_error(values: tuple[float, ...]) -> float:
    """Standard error of the mean (``nan`` for one value)."""
    return float(np.std(values, ddof=1) / np.sqrt(len(values))) if len(values) > 1 else math.nan


def regret_table(rows: list[Row], problems: list[str]) -> str:
    methods = list(dict.fromkeys(r.method for r in rows))
    cell = {(r.method, r.problem): r for r in rows}
    head = "| method | " + " | ".join(
        f"{p} ({NOISE[p]}): regret mean ± s.e. | s/run first / warm" for p in problems
    )
    lines = [head + " |", "|---" * (1 + 2 * len(problems)) + "|"]
    for m in methods:
        cells = []
        for p in problems:
            r = cell.get((m, p))
            if r is None:
                cells += ["—", "—"]
                continue
            cells += [
                f"{np.mean(r.regrets):.3f} ± {standard_error(r.regrets):.3f}",
                f"{r.first_s:.2f} / {r.warm_s:.2f}",
            ]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="run seeds first..first+seeds-1 (fresh seeds for a confirmatory run)",
    )
    parser.add_argument("--budget", type=int, default=50)
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    parser.add_argument(
        "--methods",
        nargs="+",
        default=[*NAMES, *PEERS],
        help="registry names or peers; a registry name may carry options, "
        "e.g. bore-mlp:min_distance=0.02",
    )
    parser.add_argument(
        "--sizes",
        nargs="*",
        type=int,
        default=[50, 100, 200, 500, 1000, 2000],
        help="observation counts for the ask-time scaling; none (a bare --sizes) skips it",
    )
    parser.add_argument("--scaling-methods", nargs="*", default=["bore-mlp", "gp-homo"])
    parser.add_argument(
        "--max-ask-s", type=float, default=60.0, help="stop growing n once an ask is slower"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("benchmarks/results/optimisers/optimisers.md")
    )
    return parser.parse_args(argv)


def run_regrets(args: argparse.Namespace) -> tuple[list[Row], list[str]]:
    """Every available (problem, method)'s row, printed as it finishes; and the skipped."""
    rows: list[Row] = []
    skipped = [m for m in args.methods if not available(m)]
    for problem in args.problems:
        for method in args.methods:
            if method in skipped:
                continue
            bench = bench_peer if method in PEERS else bench_registry
            row = bench(method, PROBLEMS[problem], args.seeds, args.budget, args.first_seed)
            rows.append(row)
            print(
                f"{problem:14s} {method:10s} regret {np.mean(row.regrets):.3f}"
                f" ± {standard_error(row.regrets):.3f} (s.e.)"
                f"  first {row.first_s:.2f}s warm {row.warm_s:.2f}s",
                flush=True,
            )
    return rows, skipped


def run_scaling(args: argparse.Namespace) -> dict[str, list[tuple[int, float, float]]]:
    """method -> ``(n, compile s, ask s)`` for growing n, until an ask exceeds the limit."""
    scaling = {m: [] for m in args.scaling_methods if available(m)} if args.sizes else {}
    for method, points in scaling.items():
        for n in args.sizes:
            compile_s, warm_s = ask_time(method, n)
            points.append((n, compile_s, warm_s))
            print(
                f"ask {method:8s} n={n:5d} compile {compile_s:.2f}s ask {warm_s:.4f}s", flush=True
            )
            if warm_s > args.max_ask_s:
                break
    return scaling


def scaling_section(scaling: dict[str, list[tuple[int, float, float]]], plot: Path) -> list[str]:
    """The ask-time table's markdown lines; draws the plot at ``plot``."""
    _plot(scaling, plot)
    return [
        "Time of one `ask` (6-D, median of 3 after compilation, 1 when over 5 s) against "
        "observations told:",
        "",
        "| method | n | ask s | compile s |",
        "|---|---|---|---|",
        *(f"| {m} | {n} | {w:.4f} | {c:.2f} |" for m, pts in scaling.items() for n, c, w in pts),
        "",
        f"Plot: `{plot}`.",
        "",
    ]


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    out: list[str] = ["# Optimiser benchmark", "", machine(), ""]
    print(out[2], flush=True)
    out += [
        f"Simple regret of the noise-free function at the best observed point after "
        f"{args.budget} evaluations, mean ± standard error over {args.seeds} seeds "
        f"(from seed {args.first_seed}); time per run in seconds (first run includes "
        "compilation, warm is the mean of the others).",
        "",
    ]
    rows, skipped = run_regrets(args)
    out += [regret_table(rows, args.problems), ""]
    per_seed = args.out.with_suffix(".json")
    per_seed.parent.mkdir(parents=True, exist_ok=True)
    per_seed.write_text(json.dumps([dataclasses.asdict(row) for row in rows], indent=1) + "\n")
    out += [f"Per-seed regrets and times: `{per_seed}`.", ""]
    if skipped:
        out += [f"Skipped (not installed or not written yet): {', '.join(skipped)}.", ""]
    scaling = run_scaling(args)
    if scaling:
        out += scaling_section(scaling, args.out.with_name("ask_scaling.png"))
    text = "\n".join(out)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")


def _plot(scaling: dict[str, list[tuple[int, float, float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for method, points in scaling.items():
        ax.loglog([p[0] for p in points], [p[2] for p in points], "o-", label=method)
    ax.set_xlabel("observations told")
    ax.set_ylabel("seconds per ask")
    ax.set_title(f"One ask, 6-D ({jax.devices()[0].platform})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
