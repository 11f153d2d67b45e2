"""AmppiSampler inside Optuna: simple regret and seconds per trial beside Optuna's samplers.

Run from the repository root (about 5 minutes at its defaults on the 2-core VM, loaded)::

    .venv/bin/python -m benchmarks.optuna_sampler \\
        --out benchmarks/results/optuna_sampler/optuna_sampler.md

Every (problem, sampler, seed) is a real ``optuna.create_study(direction="minimize")``
study of ``--trials`` trials, whose objective suggests each dimension of the problem's box
(:mod:`benchmarks.synthetic`: Branin, Hartmann6, the heteroscedastic Branin) in its natural
units with ``trial.suggest_float`` and returns the noisy value ``f(x) + noise`` (NumPy
noise, seeded by the study's seed, so every sampler of one seed sees the same noise
sequence in trial order). The samplers:

- ``amppi:NAME``: :class:`amppi.integrations.optuna.AmppiSampler` with the registry
  optimiser ``NAME`` (``budget=--trials``, ``seed``, ``n_startup_trials=--startup``);
  ``amppi:NAME:KEY=VALUE,...`` passes the optimiser's options;
- ``optuna:random``, ``optuna:tpe``, ``optuna:gp`` (needs ``torch``),
  ``optuna:cmaes`` (needs ``cmaes``): Optuna's ``RandomSampler(seed)``, and
  ``TPESampler``, ``GPSampler``, ``CmaEsSampler`` with ``seed`` and
  ``n_startup_trials=--startup``, at their other defaults. A sampler whose package is
  missing is skipped, and the output says so.

The start-up trials of every model-based sampler come from ``RandomSampler(seed)``, so the
samplers of one seed share their first ``--startup`` points.

Reported per (problem, sampler): the median and interquartile range over seeds of the
simple regret ``f(x*) - f_min`` (:meth:`~benchmarks.synthetic.Problem.regret`: the
noise-free function at the best *observed* trial ``x*``, ``study.best_trial``), and
seconds per trial, wall clock between the ends of consecutive trials (the sampler's
relative and independent samples, the objective and Optuna's bookkeeping): the *first
model trial* (trial ``--startup`` of the first seed: the sampler's first relative sample,
with AmppiSampler's jit compilation, which later studies of the same size reuse), apart
from the *steady* median over every other model-based trial of every seed, and the median
wall time of a whole study. The machine and the load average (``os.getloadavg()``, at the
start and at the end) are printed first; the table goes to stdout and to ``--out``, the
per-seed regrets and trial times to the same name with ``.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from amppi.optim import registry  # importing amppi sets the CPU's XLA flags
from benchmarks.common import machine
from benchmarks.synthetic import BRANIN, HARTMANN6, HETERO_BRANIN, Problem

PROBLEMS: dict[str, Problem] = {p.name: p for p in (BRANIN, HARTMANN6, HETERO_BRANIN)}
NOISE = {"branin": "std 1", "hartmann6": "std 0.1", "hetero-branin": "std √10 (0.1 + x̃1)"}
DEFAULT_PROBLEMS = ("branin", "hartmann6")

#: Optuna's samplers by short name, and the package each needs beyond Optuna.
OPTUNA_SAMPLERS: dict[str, str | None] = {
    "random": None,
    "tpe": None,
    "gp": "torch",
    "cmaes": "cmaes",
}
DEFAULT_SAMPLERS = (
    "amppi:bore-mlp-local",
    "amppi:bore-mlp",
    "amppi:gp-homo-map",
    "amppi:tpe",
    "optuna:tpe",
    "optuna:gp",
    "optuna:cmaes",
    "optuna:random",
)


@dataclass(frozen=True)
class Spec:
    """A sampler of the command line: ``amppi:NAME[:OPTIONS]`` or ``optuna:NAME``."""

    text: str
    family: str
    name: str
    options: tuple[tuple[str, object], ...] = ()

    def missing(self) -> str | None:
        """The package this sampler needs that is not installed, else ``None``."""
        if self.family == "optuna":
            package = OPTUNA_SAMPLERS[self.name]
            if package is not None and importlib.util.find_spec(package) is None:
                return package
        return None


def parse_sampler(text: str) -> Spec:
    """``"amppi:bore-mlp:epochs=200"``, ``"optuna:tpe"``, ... as a :class:`Spec`.

    Raises:
        ValueError: an unknown family, sampler, optimiser or option, or a malformed one.
    """
    family, _, rest = text.partition(":")
    if family == "optuna":
        if rest not in OPTUNA_SAMPLERS:
            raise ValueError(
                f"unknown Optuna sampler {rest!r} in {text!r}; valid: "
                + ", ".join(f"optuna:{n}" for n in OPTUNA_SAMPLERS)
            )
        return Spec(text, family, rest)
    if family != "amppi":
        raise ValueError(f"expected amppi:NAME[:KEY=VALUE,...] or optuna:NAME, got {text!r}")
    name, _, option_text = rest.partition(":")
    if name not in registry.NAMES:
        raise ValueError(
            f"unknown optimiser {name!r} in {text!r}; valid: {', '.join(registry.NAMES)}"
        )
    options: list[tuple[str, object]] = []
    for item in filter(None, option_text.split(",")):
        key, sep, value = item.partition("=")
        if not (sep and key):
            raise ValueError(f"expected amppi:NAME:KEY=VALUE[,KEY=VALUE...], got {text!r}")
        options.append((key, registry.option_value(value)))
    # option_names imports the factory's module: only when there are options to check
    unknown = sorted({k for k, _ in options} - set(registry.option_names(name))) if options else ()
    if unknown:
        raise ValueError(
            f"unknown option(s) {', '.join(unknown)} of {name!r}; valid: "
            + ", ".join(registry.option_names(name))
        )
    return Spec(text, family, name, tuple(options))


def make_sampler(spec: Spec, seed: int, trials: int, startup: int):
    """The Optuna sampler of ``spec`` for one study."""
    import optuna

    if spec.family == "amppi":
        from amppi.integrations.optuna import AmppiSampler

        return AmppiSampler(
            spec.name, budget=trials, seed=seed, n_startup_trials=startup, **dict(spec.options)
        )
    samplers = optuna.samplers
    if spec.name == "random":
        return samplers.RandomSampler(seed=seed)
    cls = {"tpe": samplers.TPESampler, "gp": samplers.GPSampler, "cmaes": samplers.CmaEsSampler}
    return cls[spec.name](seed=seed, n_startup_trials=startup)


@dataclass(frozen=True)
class Study:
    """One study's outcome: its regret, the seconds of each trial, and its best trial."""

    problem: str
    sampler: str
    seed: int
    regret: float
    best_value: float
    best_number: int
    trial_s: tuple[float, ...]


def _problem_functions(problem: Problem) -> tuple[Callable, Callable]:
    """The jitted ``f`` and ``noise_std``, compiled here (on the box's centre), not in a trial."""
    f = jax.jit(problem.f)
    std = jax.jit(problem.noise_std)
    centre = jnp.asarray([(d.low + d.high) / 2 for d in problem.box.dims], jnp.float32)
    jax.block_until_ready((f(centre), std(centre)))
    return f, std


def run_study(
    problem: Problem,
    spec: Spec,
    seed: int,
    trials: int,
    startup: int,
    functions: tuple[Callable, Callable] | None = None,
) -> Study:
    """One ``optuna.create_study(direction="minimize")`` study of ``trials`` trials."""
    import optuna

    f, std = functions or _problem_functions(problem)
    rng = np.random.default_rng(seed)
    dims = problem.box.dims

    def objective(trial: optuna.Trial) -> float:
        x = [trial.suggest_float(d.name, d.low, d.high, log=d.log) for d in dims]
        point = jnp.asarray(x, jnp.float32)
        fx = float(f(point))
        trial.set_user_attr("f", fx)
        return fx + float(std(point)) * float(rng.standard_normal())

    ends: list[float] = []
    study = optuna.create_study(
        direction="minimize", sampler=make_sampler(spec, seed, trials, startup)
    )
    start = time.perf_counter()
    study.optimize(
        objective, n_trials=trials, callbacks=[lambda *_: ends.append(time.perf_counter())]
    )
    trial_s = np.diff([start, *ends])
    best = study.best_trial
    return Study(
        problem.name,
        spec.text,
        seed,
        float(best.user_attrs["f"]) - problem.f_min,
        float(best.value),
        best.number,
        tuple(float(s) for s in trial_s),
    )


@dataclass(frozen=True)
class Row:
    """One (problem, sampler) over seeds."""

    problem: str
    sampler: str
    regrets: tuple[float, ...]
    first_model_s: float
    steady_s: float
    study_s: float


def summarise(studies: Sequence[Study], startup: int) -> Row:
    """The row of one (problem, sampler)'s studies, in seed order."""
    first = studies[0].trial_s
    model_trials = [s for st in studies for s in st.trial_s[startup:]]
    # the first seed's first model trial is reported apart (it compiles)
    steady = model_trials[1:] if len(first) > startup else model_trials
    return Row(
        studies[0].problem,
        studies[0].sampler,
        tuple(st.regret for st in studies),
        first[startup] if len(first) > startup else float("nan"),
        statistics.median(steady) if steady else float("nan"),
        statistics.median(sum(st.trial_s) for st in studies),
    )


def _seconds(value: float) -> str:
    if value != value:  # nan
        return "—"
    return f"{value:.3f}" if value < 10 else f"{value:.1f}"


def table(rows: Sequence[Row]) -> list[str]:
    """The markdown table: a row per (problem, sampler)."""
    lines = [
        "| problem | sampler | regret median | IQR (q25–q75) | first model trial s "
        "(compile) | steady s/trial (median) | s/study (median) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        q25, q50, q75 = np.percentile(r.regrets, [25, 50, 75])
        lines.append(
            f"| {r.problem} ({NOISE[r.problem]}) | {r.sampler} | {q50:.3f} | "
            f"{q25:.3f}–{q75:.3f} | {_seconds(r.first_model_s)} | {_seconds(r.steady_s)} | "
            f"{_seconds(r.study_s)} |"
        )
    return lines


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def _sampler(text: str) -> Spec:
    try:
        return parse_sampler(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.optuna_sampler", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--problems", nargs="+", default=list(DEFAULT_PROBLEMS), choices=PROBLEMS)
    parser.add_argument(
        "--samplers",
        nargs="+",
        type=_sampler,
        default=[parse_sampler(s) for s in DEFAULT_SAMPLERS],
        help="amppi:NAME[:KEY=VALUE,...] (a registry optimiser and its options) or "
        f"optuna:{{{','.join(OPTUNA_SAMPLERS)}}}; default: {' '.join(DEFAULT_SAMPLERS)}",
    )
    parser.add_argument("--seeds", type=_positive, default=5, help="seeds 0..seeds-1")
    parser.add_argument("--trials", type=_positive, default=40, help="trials per study (N)")
    parser.add_argument(
        "--startup",
        type=_non_negative,
        default=10,
        help="n_startup_trials of every model-based sampler (random start-up trials)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("benchmarks/results/optuna_sampler/optuna_sampler.md"),
        help="the markdown file to write (overwritten); per-seed figures beside it (.json)",
    )
    args = parser.parse_args(argv)
    if args.startup >= args.trials:
        parser.error(
            f"--startup ({args.startup}) must be < --trials ({args.trials}): "
            "no trial would be the sampler's"
        )
    if len({s.text for s in args.samplers}) != len(args.samplers):
        parser.error("--samplers names a sampler twice")
    return args


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: Sequence[str] | None = None) -> list[str]:
    """Run every study, print and write the table; returns the written lines."""
    import optuna

    args = parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    versions = [f"optuna {optuna.__version__}"]
    if importlib.util.find_spec("torch") is not None:
        import torch

        versions.append(f"torch {torch.__version__}")
    head = machine(*versions)
    load_start = _load()
    print(head, flush=True)
    print(f"load average (1, 5, 15 min) at start: {load_start}", flush=True)
    skipped = [(s, s.missing()) for s in args.samplers if s.missing()]
    for spec, package in skipped:
        print(f"skipped {spec.text}: {package} is not installed", flush=True)
    specs = [s for s in args.samplers if not s.missing()]

    started = time.perf_counter()
    results: dict[tuple[str, str], list[Study]] = {}
    for problem_name in args.problems:
        problem = PROBLEMS[problem_name]
        functions = _problem_functions(problem)
        # seeds outside, samplers inside: a drift in the machine's load spreads over all
        for seed in range(args.seeds):
            for spec in specs:
                study = run_study(problem, spec, seed, args.trials, args.startup, functions)
                results.setdefault((problem_name, spec.text), []).append(study)
                print(
                    f"{problem_name:13s} {spec.text:22s} seed {seed}: regret "
                    f"{study.regret:.4f}, {sum(study.trial_s):.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
    elapsed = time.perf_counter() - started
    rows = [summarise(studies, args.startup) for studies in results.values()]
    load_end = _load()

    per_seed = args.out.with_suffix(".json")
    lines = [
        "# AmppiSampler inside Optuna",
        "",
        head,
        "",
        f"Load average (1, 5, 15 min): {load_start} at start, {load_end} at the end "
        f"({os.cpu_count()} logical cores); all studies took {elapsed:.0f} s.",
        "",
        f"Each cell: {args.seeds} seeds (0-{args.seeds - 1}), {args.trials} trials per "
        f'`optuna.create_study(direction="minimize")` study, the first {args.startup} from '
        "`RandomSampler(seed)` for every model-based sampler. Regret: the noise-free "
        "`f(x*) - f_min` at the best observed trial, median and IQR over seeds. Seconds per "
        "trial: wall clock between the ends of consecutive trials; the first model trial is "
        f"trial {args.startup} of seed 0 (AmppiSampler compiles there, once per process and "
        "size), apart from the steady median over every other model-based trial.",
        "",
        *table(rows),
        "",
        f"Per-seed regrets and trial seconds: `{per_seed}`.",
        "",
    ]
    if skipped:
        missing = ", ".join(f"{s.text} ({package} not installed)" for s, package in skipped)
        lines += [f"Skipped: {missing}.", ""]
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    record = {
        "machine": head,
        "load_start": load_start,
        "load_end": load_end,
        "settings": {
            "problems": args.problems,
            "samplers": [s.text for s in specs],
            "skipped": [s.text for s, _ in skipped],
            "seeds": args.seeds,
            "trials": args.trials,
            "startup": args.startup,
        },
        "rows": [asdict(r) for r in rows],
        "studies": [asdict(st) for studies in results.values() for st in studies],
    }
    per_seed.write_text(json.dumps(record, indent=1) + "\n")
    return lines


if __name__ == "__main__":
    main()
