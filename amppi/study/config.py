"""A sweep's settings, :class:`SweepConfig`, validated when built.

Every field has a command-line flag of the same name (``num_episodes`` is
``--num-episodes``, :mod:`amppi.study.arguments`). A config that does not validate
raises ``ValueError`` naming the flag and the value; validation builds every optimiser
for every system, so a bad option fails before any compute.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from amppi import envs
from amppi.checks import check_choice, check_int
from amppi.defaults import NUM_INITIAL
from amppi.envs.base import Task
from amppi.optim import registry as optim
from amppi.outer_loop import INITIAL_DESIGNS, EvalConfig, design_size, evaluations
from amppi.outer_loop.builder import check_design
from amppi.study import cell_groups, executors

__all__ = ["DEFAULT_METHODS", "EXIT_FAILED", "EXIT_TIME_BUDGET", "EXIT_USAGE", "SweepConfig"]

#: ``--methods`` when not given.
DEFAULT_METHODS = ("random", "bore-mlp")
#: The exit status of bad arguments, or of an ``--out`` another live sweep writes into.
EXIT_USAGE = 2
#: The exit status of a sweep stopped by ``--time-budget`` (rerun to resume).
EXIT_TIME_BUDGET = 3
#: The exit status of a finished sweep in which some cell has no finite g (every
#: evaluation failed); its outputs are written.
EXIT_FAILED = 4


def _flag(name: str) -> str:
    return f"--{name.replace('_', '-')}"


def _check_names(config: SweepConfig) -> None:
    for name, valid in (("systems", envs.NAMES), ("methods", optim.NAMES)):
        chosen = getattr(config, name)
        if not chosen:
            raise ValueError(f"--{name} must name at least one of: {', '.join(valid)}")
        unknown = [c for c in chosen if c not in valid]
        if unknown:
            raise ValueError(
                f"unknown {name[:-1]} {', '.join(map(repr, unknown))}; "
                f"valid names: {', '.join(valid)}"
            )
        if len(set(chosen)) != len(chosen):
            raise ValueError(f"--{name} lists a name twice: {', '.join(chosen)}")


def _check_sizes(config: SweepConfig) -> None:
    required = ("seeds", "iterations", "num_episodes", "chunk_iterations", "batch")
    optional = ("num_samples", "horizon", "episode_length")
    for name in (*required, *optional):
        value = getattr(config, name)
        if value is not None or name not in optional:  # an optional flag may be left out
            check_int(_flag(name), value, 1)


def _check_run(config: SweepConfig) -> None:
    """The watchdog, the time budget, the output folder and the executor."""
    if not (isinstance(config.stall_timeout, int | float) and config.stall_timeout >= 0):
        raise ValueError(f"--stall-timeout must be >= 0 seconds, got {config.stall_timeout!r}")
    if config.time_budget is not None:
        if not (isinstance(config.time_budget, int | float) and config.time_budget > 0):
            raise ValueError(f"--time-budget must be > 0 seconds, got {config.time_budget!r}")
        if config.executor != "local":
            raise ValueError("--time-budget applies to --executor local only")
    if not isinstance(config.fast_compile, bool):
        raise ValueError(f"--fast-compile must be a bool, got {config.fast_compile!r}")
    if config.fast_compile and config.executor != "local":
        raise ValueError(
            "--fast-compile applies to --executor local only (a Ray worker sets its own "
            "XLA flags when it starts)"
        )
    if ".." in Path(config.out).parts:
        raise ValueError(f"--out must not contain '..' components, got {config.out!r}")
    if config.executor not in executors.NAMES:
        raise ValueError(
            f"unknown executor {config.executor!r}; valid names: {', '.join(executors.NAMES)}"
        )
    if config.executor == "ray" and not config.address:
        raise ValueError(
            "--executor ray needs --address: HOST:PORT or ray://HOST:10001 of a running "
            "cluster, 'auto' for the one this machine belongs to, or 'local' to start one"
        )


def _check_chosen(flag: str, entries, chosen: tuple[str, ...], among: str) -> None:
    """Every ``flag NAME.KEY=VALUE`` entry names one of the ``chosen`` (``among``) names."""
    for name, key, _ in entries:
        if name not in chosen:
            raise ValueError(
                f"{flag} {name}.{key}: {name!r} is not among {among} ({', '.join(chosen)})"
            )


def _check_system_options(config: SweepConfig) -> None:
    """Every ``--system-option`` names a chosen system and builds (e.g. a known solver)."""
    _check_chosen("--system-option", config.system_options, config.systems, "--systems")
    for system in config.systems:
        options = config.system_options_for(system)
        if options:
            try:
                cell_groups.task(system, options)
            except (TypeError, ValueError) as error:
                given = " ".join(f"--system-option {system}.{k}={v!r}" for k, v in options)
                raise ValueError(f"{system} ({given}): {error}") from None


def _check_design(config: SweepConfig) -> None:
    """The ``--set`` options' methods, and the shared initial design."""
    _check_chosen("--set", config.options, config.methods, "--methods")
    for method, key, _ in config.options:
        if key == "num_initial" and config.num_initial > 0:
            raise ValueError(
                f"--set {method}.num_initial: the initial design is shared by every "
                "method; set its size with --num-initial (0: each method its own)"
            )
    check_choice("--initial-design", config.initial_design, INITIAL_DESIGNS)
    check_int("--num-initial", config.num_initial, 0)
    try:  # the rule amppi.tune follows too
        check_design(config.num_initial, config.initial_design, config.iterations)
    except ValueError as error:
        raise ValueError(
            f"--num-initial {config.num_initial} with --iterations {config.iterations}: {error}"
        ) from None


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs; every field has a command-line flag of the same name."""

    systems: tuple[str, ...] = ("pendulum",)
    methods: tuple[str, ...] = DEFAULT_METHODS
    seeds: int = 2
    iterations: int = 10
    num_episodes: int = 10
    num_samples: int | None = None
    horizon: int | None = None
    episode_length: int | None = None
    out: str = "runs/default"
    options: tuple[tuple[str, str, object], ...] = field(default_factory=tuple)
    system_options: tuple[tuple[str, str, object], ...] = field(default_factory=tuple)
    progress: bool = True
    executor: str = "local"
    address: str | None = None
    stall_timeout: float = 900.0
    chunk_iterations: int = 1
    time_budget: float | None = None
    num_initial: int = NUM_INITIAL
    initial_design: str = "uniform"
    batch: int = 1
    #: Compiled at LLVM's level 1 (:mod:`amppi.workarounds.xla_flags`): other rounding, so
    #: part of the settings record. It says what the process's XLA flags are (the command
    #: line turns them on before JAX starts); it does not set them.
    fast_compile: bool = False

    def __post_init__(self) -> None:
        for check in (_check_names, _check_sizes, _check_run, _check_system_options, _check_design):
            check(self)
        self._check_optimisers()

    def design_size(self) -> int:
        """The iterations of the shared initial design (:func:`amppi.outer_loop.design_size`)."""
        return design_size(max(self.num_initial, 0), self.initial_design)

    def evaluations(self) -> int:
        """Evaluations per method and seed: the design's, then ``batch`` per iteration
        (:func:`amppi.outer_loop.evaluations`; the optimisers' budget and a cell's rows)."""
        return evaluations(self.iterations, self.design_size(), self.batch)

    def factory_options(self, method: str) -> dict:
        """The method's ``--set`` options, and ``num_initial`` of the shared initial design."""
        shared = {"num_initial": self.design_size()} if self.num_initial > 0 else {}
        return {**self.method_options(method), **shared}

    def _check_optimisers(self) -> None:
        """Build every method for every system now, so a bad option fails before any compute."""
        for method in self.methods:
            options = self.method_options(method)
            for system in self.systems:
                try:
                    dim = self.task(system).space.ndim
                    optim.make(method, dim, self.evaluations(), **self.factory_options(method))
                except (TypeError, ValueError) as error:
                    given = " ".join(f"--set {method}.{k}={v!r}" for k, v in options.items())
                    raise ValueError(f"{method}{f' ({given})' if given else ''}: {error}") from None

    def task(self, system: str) -> Task:
        """The system's task under its ``--system-option`` values (built once per process)."""
        return cell_groups.task(system, self.system_options_for(system))

    def system_options_for(self, system: str) -> tuple[tuple[str, object], ...]:
        """The system's ``--system-option`` pairs, sorted: the key of :func:`cell_groups.task`."""
        return tuple(sorted((k, v) for s, k, v in self.system_options if s == system))

    def method_options(self, method: str) -> dict:
        """The ``--set`` options of ``method``, by key."""
        """The ``--set`` options of ``method``, by key."""
        return {key: value for m, key, value in self.options if m == method}

    def eval_config(self) -> EvalConfig:
        """The evaluation's sizes (K, T, n_e, n_s); ``None`` where the task's apply."""
        return EvalConfig(
            num_samples=self.num_samples,
            horizon=self.horizon,
            num_episodes=self.num_episodes,
            episode_length=self.episode_length,
        )
