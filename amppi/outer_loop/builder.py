"""The one builder of Algorithm 3's run, shared by :func:`amppi.tune`, :func:`amppi.tune_host`
and ``python -m experiments.sweep``.

A :class:`RunPlan` is the static part of a run (methods with their options, iterations,
the shared initial design, the batch size), validated once when built: the one place
that resolves method names, checks the initial design against the iterations and
constructs the optimisers. Its :meth:`RunPlan.chunked_run` is the compiled run of a JAX
task (:func:`amppi.outer_loop.make_chunked_run`); its :meth:`RunPlan.steps` the optimisers'
ask and tell for a host loop (:func:`amppi.outer_loop.make_steps`).

    plan = RunPlan(resolve_methods(["random", "bore-mlp"]), iterations=20)
    chunks = plan.chunked_run(task, EvalConfig(num_episodes=4), on_iteration=progress)
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from amppi.checks import check_int
from amppi.defaults import NUM_INITIAL
from amppi.envs.base import Task
from amppi.optim import registry
from amppi.optim.base import Optimiser
from amppi.outer_loop import ChunkedRun, EvalConfig, design_size, evaluations, make_chunked_run
from amppi.outer_loop.run import RunSteps, make_steps

__all__ = [
    "DEFAULT_NUM_INITIAL",
    "Method",
    "OptionError",
    "RunPlan",
    "check_design",
    "resolve_methods",
]

OptimiserFactory = Callable[..., Optimiser]
#: The size of the initial design every method shares unless told otherwise
#: (:data:`amppi.defaults.NUM_INITIAL`).
DEFAULT_NUM_INITIAL = NUM_INITIAL


class OptionError(ValueError):
    """A method's factory rejected its options; ``method`` names it (callers word the flag)."""

    def __init__(self, method: str, message: str):
        super().__init__(message)
        self.method = method


@dataclass(frozen=True)
class Method:
    """One optimiser of a run.

    Attributes:
        name: a registry name (:data:`amppi.optim.registry.NAMES`) or the user's own.
        factory: ``factory(dim, budget, *, num_initial=..., **options) -> Optimiser``.
        stream: the integer naming its random stream (a registry name's index, so the
            sweep and ``tune`` give a method the same keys).
        options: its factory's keyword options as sorted ``(name, value)`` pairs.
    """

    name: str
    factory: OptimiserFactory
    stream: int
    options: tuple[tuple[str, Any], ...] = ()


def resolve_methods(
    methods: str | tuple[str, OptimiserFactory] | Sequence[Any],
    options: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[Method, ...]:
    """Registry names or ``(name, factory)`` pairs, with their options, as :class:`Method` s.

    Raises:
        ValueError: no method, an unknown or repeated name, a user's factory under a
            registry name or not callable, options for a name not among the methods, or
            option values that are not hashable.
    """
    if isinstance(methods, str) or (isinstance(methods, tuple) and callable(methods[-1])):
        methods = [methods]
    methods = list(methods)
    if not methods:
        raise ValueError("methods must name at least one optimiser, got none")
    resolved = []
    for item in methods:
        if isinstance(item, str):
            if item not in registry.NAMES:
                raise ValueError(
                    f"methods: unknown optimiser {item!r}; valid names: {', '.join(registry.NAMES)}"
                    " (or a (name, factory) pair for an optimiser of your own)"
                )
            resolved.append((item, registry.get(item), registry.NAMES.index(item)))
        elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            name, factory = item
            if not callable(factory):
                raise ValueError(f"methods: the factory of {name!r} is not callable: {factory!r}")
            if name in registry.NAMES:
                raise ValueError(f"methods: {name!r} is a registry name; name your own otherwise")
            resolved.append((name, factory, zlib.crc32(name.encode()) | 0x40000000))
        else:
            raise ValueError(
                f"methods: each must be a registry name or a (name, factory) pair, got {item!r}"
            )
    names = [name for name, _, _ in resolved]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"methods: repeated {', '.join(repeated)}")
    options = dict(options or {})
    stray = sorted(set(options) - set(names))
    if stray:
        raise ValueError(f"options: {stray[0]!r} is not one of the methods ({', '.join(names)})")
    out = []
    for name, factory, stream in resolved:
        given = dict(options.get(name, {}))
        pairs = tuple(sorted(given.items()))
        try:
            hash(pairs)
        except TypeError:
            raise ValueError(
                f"options[{name!r}]: values must be hashable (tuples, not lists), got {given!r}"
            ) from None
        out.append(Method(name, factory, stream, pairs))
    return tuple(out)


def check_design(num_initial: int, initial_design: str, iterations: int) -> int:
    """The one rule of the initial design's size; returns the iterations it takes.

    A run's ``iterations`` include its initial design: ``num_initial`` iterations
    (``uniform``), or 1 (``worst``, any ``num_initial >= 1``), must not exceed them. A
    default is not shrunk to fit: ask for fewer points, or none (``num_initial=0``).

    Raises:
        ValueError: stating the rule, for a design longer than the run, a negative or
            non-integer ``num_initial``, or an unknown ``initial_design``.
    """
    design = design_size(num_initial, initial_design)
    if design > iterations:
        raise ValueError(
            f"the initial design of num_initial={num_initial} points takes {design} "
            f"iterations, more than iterations={iterations}; a run's iterations include its "
            f"initial design (num_initial <= iterations, or initial_design='worst', which "
            f"takes 1): give num_initial <= {iterations}, or 0 for none"
        )
    return design


@dataclass(frozen=True)
class RunPlan:
    """The static part of a run of Algorithm 3, validated when built (hashable).

    Attributes:
        methods: the optimisers, in lock-step (:func:`resolve_methods`).
        iterations: n, per method and seed, the initial design's included.
        num_initial: points of the initial design every method of a seed shares
            (:func:`amppi.outer_loop.make_chunked_run`); ``0``: none, each method its own
            (its factory's ``num_initial``, which its options may then set).
        initial_design: ``"uniform"`` or ``"worst"``.
        batch: ``q``, candidates per method per iteration after the design.

    Raises:
        ValueError: a bad size (naming it), a design longer than the run
            (:func:`check_design`), or ``num_initial`` among a method's options while
            the design is shared.
    """

    methods: tuple[Method, ...]
    iterations: int
    num_initial: int = DEFAULT_NUM_INITIAL
    initial_design: str = "uniform"
    batch: int = 1

    def __post_init__(self) -> None:
        if not self.methods:
            raise ValueError("methods must name at least one optimiser, got none")
        check_int("iterations", self.iterations, 1)
        check_int("batch", self.batch, 1)
        check_design(self.num_initial, self.initial_design, self.iterations)
        for method in self.methods:
            if self.num_initial > 0 and "num_initial" in dict(method.options):
                raise ValueError(
                    f"options[{method.name!r}]: num_initial is set by the run's num_initial "
                    "(the initial design every method shares); pass num_initial=0 to give "
                    "methods their own"
                )

    @property
    def names(self) -> tuple[str, ...]:
        """The methods' names, in order."""
        return tuple(m.name for m in self.methods)

    @property
    def design_size(self) -> int:
        """The iterations the shared initial design takes."""
        return design_size(self.num_initial, self.initial_design)

    @property
    def evaluations(self) -> int:
        """Evaluations per method and seed: the optimisers' budget and a history's rows."""
        return evaluations(self.iterations, self.design_size, self.batch)

    def optimisers(self, dim: int) -> list[Optimiser]:
        """Every method's optimiser over ``[0, 1]^dim``: the one place they are built.

        Raises:
            OptionError: a factory rejected its options (``.method`` names it).
        """
        shared = {"num_initial": self.design_size} if self.num_initial > 0 else {}
        built = []
        for method in self.methods:
            options = {**dict(method.options), **shared}
            try:
                if method.name in registry.NAMES:
                    built.append(registry.make(method.name, dim, self.evaluations, **options))
                else:
                    built.append(method.factory(dim, self.evaluations, **options))
            except (TypeError, ValueError) as error:
                raise OptionError(method.name, str(error)) from None
        return built

    def chunked_run(
        self,
        task: Task,
        config: EvalConfig,
        on_iteration: Callable[[Any, Any], None] | None = None,
    ) -> ChunkedRun:
        """The compiled run on ``task`` (:func:`amppi.outer_loop.make_chunked_run`)."""
        return make_chunked_run(
            task,
            self.optimisers(task.space.ndim),
            [m.stream for m in self.methods],
            self.iterations,
            config,
            on_iteration,
            self.num_initial,
            self.initial_design,
            self.batch,
        )

    def steps(self, dim: int) -> RunSteps:
        """The optimisers' ask and tell over ``[0, 1]^dim`` for a host loop."""
        return make_steps(
            self.optimisers(dim),
            [m.stream for m in self.methods],
            dim,
            self.num_initial,
            self.initial_design,
            self.batch,
        )
