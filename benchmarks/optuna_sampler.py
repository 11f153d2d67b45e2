"""AmppiSampler inside Optuna: regret and seconds per trial beside Optuna's and Syne Tune's.

Run from the repository root (about 7 minutes at its defaults on the 2-core VM, lightly
loaded, with every sampler's package installed; Syne Tune's BORE and the GP samplers take
most of it)::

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
- ``optuna:random``, ``optuna:tpe``, ``optuna:gp`` (needs ``torch`` and ``scipy``),
  ``optuna:cmaes`` (needs ``cmaes``): Optuna's ``RandomSampler(seed)``, and
  ``TPESampler``, ``GPSampler``, ``CmaEsSampler`` with ``seed`` and
  ``n_startup_trials=--startup``, at their other defaults;
- ``syne:bore`` (needs ``syne-tune``, which brings ``xgboost`` and ``scikit-learn``):
  Syne Tune's BORE searcher (``syne_tune.optimizer.schedulers.searchers.bore.Bore``, at
  its defaults: an XGBoost classifier, ``gamma=0.25``, the acquisition maximised over 500
  random candidates) driven ask/tell inside the study by :class:`SyneBoreSampler`:
  every completed trial is told (``on_trial_complete``) before it is asked
  (``suggest``), with ``random_seed=seed``.

A sampler whose package is missing is skipped with one line saying which package and
which extra brings it: ``pip install -e ".[bench]"`` (Optuna, pycma, ``cmaes``) and
``".[bench-peers]"`` (``torch``, ``syne-tune``; PyPI's Linux torch wheel brings about 3 GB
of CUDA libraries: install the 190 MB CPU wheel first, ``torch==2.13.0+cpu``).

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
import importlib.metadata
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
import optuna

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
#: Syne Tune's searchers by short name, and the modules each imports.
SYNE_SAMPLERS: dict[str, tuple[str, ...]] = {"bore": ("syne_tune", "xgboost", "sklearn")}
#: The extra of pyproject.toml that installs each package.
EXTRAS = {
    "cmaes": "bench",
    "torch": "bench-peers",
    "syne_tune": "bench-peers",
    "xgboost": "bench-peers",
    "sklearn": "bench-peers",
}
DEFAULT_SAMPLERS = (
    "amppi:bore-mlp-local",
    "amppi:bore-mlp",
    "amppi:gp-homo-map",
    "amppi:tpe",
    "optuna:tpe",
    "optuna:gp",
    "optuna:cmaes",
    "syne:bore",
    "optuna:random",
)


@dataclass(frozen=True)
class Spec:
    """A sampler of the command line: ``amppi:NAME[:OPTIONS]``, ``optuna:NAME``, ``syne:NAME``."""

    text: str
    family: str
    name: str
    options: tuple[tuple[str, object], ...] = ()

    def missing(self) -> str | None:
        """The package this sampler needs that is not installed, else ``None``."""
        if self.family == "optuna":
            packages: tuple[str | None, ...] = (OPTUNA_SAMPLERS[self.name],)
        elif self.family == "syne":
            packages = SYNE_SAMPLERS[self.name]
        else:
            return None
        for package in packages:
            if package is not None and importlib.util.find_spec(package) is None:
                return package
        return None


def parse_sampler(text: str) -> Spec:
    """``"amppi:bore-mlp:epochs=200"``, ``"optuna:tpe"``, ... as a :class:`Spec`.

    Raises:
        ValueError: an unknown family, sampler, optimiser or option, or a malformed one.
    """
    family, _, rest = text.partition(":")
    peers = {
        "optuna": ("Optuna sampler", OPTUNA_SAMPLERS),
        "syne": ("Syne Tune searcher", SYNE_SAMPLERS),
    }
    if family in peers:
        kind, names = peers[family]
        if rest not in names:
            raise ValueError(
                f"unknown {kind} {rest!r} in {text!r}; valid: "
                + ", ".join(f"{family}:{n}" for n in names)
            )
        return Spec(text, family, rest)
    if family != "amppi":
        raise ValueError(
            f"expected amppi:NAME[:KEY=VALUE,...], optuna:NAME or syne:NAME, got {text!r}"
        )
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
    if spec.family == "syne":
        return SyneBoreSampler(seed=seed, n_startup_trials=startup)
    samplers = optuna.samplers
    if spec.name == "random":
        return samplers.RandomSampler(seed=seed)
    cls = {"tpe": samplers.TPESampler, "gp": samplers.GPSampler, "cmaes": samplers.CmaEsSampler}
    return cls[spec.name](seed=seed, n_startup_trials=startup)


def _syne_domain(name: str, distribution: object):
    """The Syne Tune domain of one of Optuna's float distributions."""
    from optuna.distributions import FloatDistribution
    from syne_tune.config_space import loguniform, uniform

    if not isinstance(distribution, FloatDistribution) or distribution.step is not None:
        raise ValueError(
            f"SyneBoreSampler takes continuous floats only; {name!r} is {distribution}"
        )
    domain = loguniform if distribution.log else uniform
    return domain(distribution.low, distribution.high)


class SyneBoreSampler(optuna.samplers.BaseSampler):
    """Syne Tune's BORE searcher as an Optuna sampler, driven ask/tell.

    The first ``n_startup_trials`` trials (and the very first, before a search space is
    known) come from ``RandomSampler(seed)``, as for every other model-based sampler here.
    Later, each relative sample first tells the searcher every completed trial it has not
    seen (``on_trial_complete(number, params, value)``), then asks it (``suggest()``).
    The searcher minimises; it is built once, on the first relative search space, with
    ``random_seed=seed`` and its other defaults. Its random configurations (the acquisition's
    500 candidates) are drawn from the searcher's own seeded ``RandomState``: Syne Tune
    0.16's ``Bore._get_random_config`` calls ``domain.sample()`` without one, i.e. NumPy's
    global generator, which would leave the study unseeded.
    """

    def __init__(self, seed: int, n_startup_trials: int = 10) -> None:
        self._seed = seed
        self._n_startup_trials = n_startup_trials
        self._independent_sampler = optuna.samplers.RandomSampler(seed=seed)
        self._search_space = optuna.search_space.IntersectionSearchSpace()
        self._searcher = None
        self._names: tuple[str, ...] = ()
        self._told: set[int] = set()

    def reseed_rng(self) -> None:
        self._independent_sampler.reseed_rng()

    def infer_relative_search_space(self, study, trial) -> dict:
        space = self._search_space.calculate(study)
        return {n: d for n, d in space.items() if not d.single()}

    def _make_searcher(self, search_space: dict) -> object:
        from syne_tune.optimizer.schedulers.searchers.bore import Bore

        class SeededBore(Bore):
            def _get_random_config(self):
                return {
                    k: v.sample(random_state=self.random_state) if hasattr(v, "sample") else v
                    for k, v in self.config_space.items()
                }

        config_space = {n: _syne_domain(n, d) for n, d in search_space.items()}
        return SeededBore(config_space, random_seed=self._seed, init_random=self._n_startup_trials)

    def sample_relative(self, study, trial, search_space: dict) -> dict:
        from optuna.study import StudyDirection
        from optuna.trial import TrialState

        if not search_space:
            return {}
        if study.direction != StudyDirection.MINIMIZE:
            raise ValueError("SyneBoreSampler minimises; create the study with 'minimize'")
        complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if len(complete) < self._n_startup_trials:
            return {}
        if self._searcher is None:
            self._searcher = self._make_searcher(search_space)
            self._names = tuple(search_space)
        elif tuple(search_space) != self._names:
            raise ValueError(
                f"the search space changed from {self._names} to {tuple(search_space)}"
            )
        for t in complete:
            if t.number not in self._told:
                config = {n: t.params[n] for n in self._names}
                self._searcher.on_trial_complete(t.number, config, float(t.value))
                self._told.add(t.number)
        config = self._searcher.suggest()
        return {n: float(config[n]) for n in self._names}

    def sample_independent(self, study, trial, param_name, param_distribution):
        return self._independent_sampler.sample_independent(
            study, trial, param_name, param_distribution
        )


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
        help="amppi:NAME[:KEY=VALUE,...] (a registry optimiser and its options), "
        f"optuna:{{{','.join(OPTUNA_SAMPLERS)}}} or syne:{{{','.join(SYNE_SAMPLERS)}}}; "
        f"default: {' '.join(DEFAULT_SAMPLERS)}",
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
    for distribution in ("torch", "scipy", "cmaes", "syne-tune", "xgboost", "scikit-learn"):
        try:
            versions.append(f"{distribution} {importlib.metadata.version(distribution)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    head = machine(*versions)
    load_start = _load()
    print(head, flush=True)
    print(f"load average (1, 5, 15 min) at start: {load_start}", flush=True)
    skipped = [(s, s.missing()) for s in args.samplers if s.missing()]
    for spec, package in skipped:
        extra = EXTRAS.get(package or "", "bench")
        print(
            f"skipped {spec.text}: {package} is not installed "
            f'(pip install -c constraints.txt -e ".[{extra}]")',
            flush=True,
        )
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
