"""A sweep's settings, :class:`SweepConfig`, validated when built.

Every field has a command-line flag of the same name (``num_episodes`` is
``--num-episodes``, :mod:`experiments.sweep_arguments`). A config that does not validate
raises ``ValueError`` naming the flag and the value; validation builds every optimiser
for every system, so a bad option fails before any compute.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from amppi import envs
from amppi.envs.base import Task
from amppi.loop import INITIAL_DESIGNS, EvalConfig, design_size, evaluations
from amppi.optim import registry as optim
from amppi.tuning.builder import check_design
from experiments import cell_groups, executors

__all__ = ["DEFAULT_METHODS", "EXIT_TIME_BUDGET", "SweepConfig"]

DEFAULT_METHODS = ("random", "bore-mlp")
EXIT_TIME_BUDGET = 3  # the exit status of a sweep stopped by --time-budget (rerun to resume)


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
        if name in optional and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{_flag(name)} must be an integer >= 1, got {value!r}")


def _check_run(config: SweepConfig) -> None:
    """The watchdog, the time budget, the output folder and the executor."""
    if not (isinstance(config.stall_timeout, int | float) and config.stall_timeout >= 0):
        raise ValueError(f"--stall-timeout must be >= 0 seconds, got {config.stall_timeout!r}")
    if config.time_budget is not None:
        if not (isinstance(config.time_budget, int | float) and config.time_budget > 0):
            raise ValueError(f"--time-budget must be > 0 seconds, got {config.time_budget!r}")
        if config.executor != "local":
            raise ValueError("--time-budget applies to --executor local only")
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
    if config.initial_design not in INITIAL_DESIGNS:
        raise ValueError(
            f"--initial-design must be one of {', '.join(INITIAL_DESIGNS)}, "
            f"got {config.initial_design!r}"
        )
    if isinstance(config.num_initial, bool) or not isinstance(config.num_initial, int):
        raise ValueError(f"--num-initial must be an integer >= 0, got {config.num_initial!r}")
    if config.num_initial < 0:
        raise ValueError(f"--num-initial must be an integer >= 0, got {config.num_initial!r}")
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
    chunk_iterations: int = 5
    time_budget: float | None = None
    num_initial: int = 5
    initial_design: str = "uniform"
    batch: int = 1

    def __post_init__(self) -> None:
        for check in (_check_names, _check_sizes, _check_run, _check_system_options, _check_design):
            check(self)
        self._check_optimisers()

    def design_size(self) -> int:
        """The iterations of the shared initial design (see :func:`amppi.loop.design_size`)."""
        return design_size(max(self.num_initial, 0), self.initial_design)

    def evaluations(self) -> int:
        """Evaluations per method and seed: the design's, then ``batch`` per iteration
        (:func:`amppi.loop.evaluations`; the optimisers' budget and a cell's rows)."""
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
        return {key: value for m, key, value in self.options if m == method}

    def eval_config(self) -> EvalConfig:
        return EvalConfig(
            num_samples=self.num_samples,
            horizon=self.horizon,
            num_episodes=self.num_episodes,
            episode_length=self.episode_length,
        )
