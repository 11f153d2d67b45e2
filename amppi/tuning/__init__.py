"""``amppi.tune`` (:func:`tune`): Algorithm 3 on one system in one call, and its controller.

    import amppi

    result = amppi.tune("pendulum", ["random", "bore-mlp"], iterations=20, seeds=2)
    print(result.summary())                   # best (phi, psi) per method, by name
    tuned = result.controller("bore-mlp")      # MPPI + the best (phi, psi)
    cstate = tuned.init(key)
    action, cstate, info = tuned.step(key, cstate, observed_state)

A system is one of ours by name (:func:`amppi.envs.make`), a :class:`~amppi.envs.Task`,
or a user's own :class:`~amppi.envs.Env` given with its action bounds, true theta and
search ranges (:func:`as_task`). The run is the sweep's: :func:`amppi.loop.make_chunked_run`
with the methods in lock-step (their candidates evaluated in one batched call, common
random numbers), the seeds vmapped, the same method ids and seed keys as
``python -m experiments.sweep``, so the same settings give the same history.

Nothing recompiles when only the search ranges or the true theta change. In
:class:`~amppi.spaces.Box` and :class:`~amppi.envs.Task` the ranges are static Python
floats, baked into the compiled run as constants; here they are traced instead: the run
is compiled against a copy of the task whose search space decodes with ``(d,)`` bound
arrays passed as arguments (the same arithmetic as ``Box.decode``), and the compiled
executables are cached per static part (the env's functions, action bounds, sizes,
methods and options). A user's ``Env`` is cached by its functions' identity: build it
once and pass the same object to reuse the compilation.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import sys
import time
import types
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from amppi.envs.base import Env, Task
from amppi.loop import (
    ChunkedRun,
    EvalConfig,
    RunResult,
    design_size,
    evaluations,
    make_chunked_run,
)
from amppi.optim import registry
from amppi.optim.base import Optimiser
from amppi.tuning.result import (
    TunedController,
    TunedPoint,
    TuneResult,
    best_point,
    row_iterations,
)
from amppi.tuning.user_task import (
    _DEFAULT_NUM_INITIAL,
    _static_part,
    _TracedTask,
    _Values,
    _values,
    as_task,
)

__all__ = ["TuneResult", "TunedController", "TunedPoint", "as_task", "tune"]

OptimiserFactory = Callable[..., Optimiser]
Method = str | tuple[str, OptimiserFactory]


@dataclass(frozen=True)
class _RunSpec:
    """The static part of a tuning run: what a compilation is cached by."""

    task: Task  # placeholders where values are traced (_static_part)
    log: tuple[bool, ...]
    methods: tuple[tuple[str, OptimiserFactory, int], ...]  # name, factory, stream id
    options: tuple[tuple[tuple[str, Any], ...], ...]
    iterations: int
    config: EvalConfig
    num_initial: int
    initial_design: str
    batch: int = 1


class _Progress:
    """A tqdm bar over iterations, fed by the scan's host callback (batched over seeds)."""

    def __init__(self, total: int, label: str, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=label, disable=not enabled, file=sys.stderr)
        self.seen: set[int] = set()

    def __call__(self, t) -> None:
        for index in np.atleast_1d(np.asarray(t)).ravel().tolist():
            if index not in self.seen:
                self.seen.add(index)
                self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


class _Compiled:
    """The jitted ``init`` and ``advance`` of one :class:`_RunSpec`, compiled per shape."""

    def __init__(self, spec: _RunSpec):
        self.spec = spec
        dim = len(spec.log)
        design = design_size(spec.num_initial, spec.initial_design)
        shared = {"num_initial": design} if spec.num_initial > 0 else {}
        budget = evaluations(spec.iterations, design, spec.batch)
        self.optimisers = [
            factory(dim, budget, **{**dict(options), **shared})
            for (_, factory, _), options in zip(spec.methods, spec.options, strict=True)
        ]
        self.design_size = design
        self.progress: _Progress | None = None
        self.executables: dict[tuple, Any] = {}
        self.init = jax.jit(self._init)
        self.advance = jax.jit(self._advance, static_argnames="n")

    def _on_iteration(self, t) -> None:
        if self.progress is not None:
            self.progress(t)

    def chunks(self, values: _Values) -> ChunkedRun:
        spec = self.spec
        task = _TracedTask(
            **{f.name: getattr(spec.task, f.name) for f in dataclasses.fields(Task)}
            | {"true_theta": values.true_theta},
            values=values,
            log=spec.log,
        )
        return make_chunked_run(
            task,
            self.optimisers,
            [i for _, _, i in spec.methods],
            spec.iterations,
            spec.config,
            self._on_iteration,
            spec.num_initial,
            spec.initial_design,
            spec.batch,
        )

    def _init(self, values: _Values, keys: Array):
        return jax.vmap(self.chunks(values).init)(keys)

    def _advance(self, values: _Values, carry, n: int):
        chunks = self.chunks(values)
        return jax.vmap(lambda c: chunks.advance(c, n))(carry)

    def executable(self, name: str, n: int | None, *args):
        """The compiled ``init`` or ``advance(·, n)`` for these argument shapes (cached)."""
        shapes = [
            (a.shape, str(a.dtype), getattr(a, "weak_type", False)) for a in jax.tree.leaves(args)
        ]
        key = (name, n, jax.tree.structure(args), tuple(shapes))
        if key not in self.executables:
            lowered = self.init.lower(*args) if name == "init" else self.advance.lower(*args, n=n)
            self.executables[key] = lowered.compile()
        return self.executables[key]


@functools.lru_cache(maxsize=16)
def _compiled(spec: _RunSpec) -> _Compiled:
    return _Compiled(spec)


def _methods(methods: Method | Sequence[Method]) -> tuple[tuple[str, OptimiserFactory, int], ...]:
    """``(name, factory, stream id)`` per method; registry names keep the sweep's ids."""
    if isinstance(methods, str) or (isinstance(methods, tuple) and callable(methods[-1])):
        methods = [methods]
    methods = list(methods)
    if not methods:
        raise ValueError("methods must name at least one optimiser, got none")
    out = []
    for item in methods:
        if isinstance(item, str):
            if item not in registry.NAMES:
                raise ValueError(
                    f"methods: unknown optimiser {item!r}; valid names: {', '.join(registry.NAMES)}"
                    " (or a (name, factory) pair for an optimiser of your own)"
                )
            out.append((item, registry.get(item), registry.NAMES.index(item)))
        elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            name, factory = item
            if not callable(factory):
                raise ValueError(f"methods: the factory of {name!r} is not callable: {factory!r}")
            if name in registry.NAMES:
                raise ValueError(f"methods: {name!r} is a registry name; name your own otherwise")
            out.append((name, factory, zlib.crc32(name.encode()) | 0x40000000))
        else:
            raise ValueError(
                f"methods: each must be a registry name or a (name, factory) pair, got {item!r}"
            )
    names = [name for name, _, _ in out]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"methods: repeated {', '.join(repeated)}")
    return tuple(out)


def _options(
    methods: tuple[tuple[str, OptimiserFactory, int], ...],
    options: Mapping[str, Mapping[str, Any]] | None,
    dim: int,
    budget: int,
    shared: dict[str, int],
) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """Each method's options as sorted pairs, checked by building it once (with
    ``budget`` evaluations)."""
    options = dict(options or {})
    names = [name for name, _, _ in methods]
    stray = sorted(set(options) - set(names))
    if stray:
        raise ValueError(f"options: {stray[0]!r} is not one of the methods ({', '.join(names)})")
    out = []
    for name, factory, _ in methods:
        given = dict(options.get(name, {}))
        if "num_initial" in given and shared:
            raise ValueError(
                f"options[{name!r}]: num_initial is set by tune's num_initial (the initial "
                "design every method shares); pass num_initial=0 to give methods their own"
            )
        pairs = tuple(sorted(given.items()))
        try:
            hash(pairs)
        except TypeError:
            raise ValueError(
                f"options[{name!r}]: values must be hashable (tuples, not lists), got {given!r}"
            ) from None
        try:
            if name in registry.NAMES:
                registry.make(name, dim, budget, **given, **shared)
            else:
                factory(dim, budget, **given, **shared)
        except (TypeError, ValueError) as error:
            raise ValueError(f"options[{name!r}]: {error}") from None
        out.append(pairs)
    return tuple(out)


def tune(
    system: str | Task | Env,
    methods: Method | Sequence[Method] = "bore-mlp",
    *,
    iterations: int = 20,
    seeds: int | Sequence[int] = 1,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    num_samples: int | None = None,
    horizon: int | None = None,
    num_episodes: int | None = None,
    episode_length: int | None = None,
    num_initial: int | None = None,
    initial_design: str = "uniform",
    chunk_iterations: int | None = None,
    batch: int = 1,
    progress: bool = True,
    **task_fields: Any,
) -> TuneResult:
    """Tune MPPI's phi = (temperature, noise std) and psi = Gamma(mean, std) of theta.

    Algorithm 3 of the paper: each iteration every method asks a candidate x in
    ``[0, 1]^d``, it is decoded to (phi, psi) and scored by ``g``, the mean over
    ``num_episodes`` closed-loop episodes of ``episode_length`` steps of the cumulative
    reward, MPPI planning with theta_k ~ Gamma(psi) (Eq. 5) and acting on the true
    system; the method is told ``g``. All methods run in lock-step in one compiled
    ``lax.scan``, the seeds vmapped (:func:`amppi.loop.make_chunked_run`).

    Args:
        system: a system name (:data:`amppi.envs.NAMES`), a ``Task``, or a user's
            ``Env`` (then ``task_fields`` give its action bounds, true theta and search
            ranges; see :func:`as_task`).
        methods: a name of :data:`amppi.optim.registry.NAMES`, or several; an entry
            may be a ``(name, factory)`` pair for an optimiser of your own, where
            ``factory(dim, budget, *, num_initial=..., **options) -> Optimiser``
            (:mod:`amppi.optim.base`).
        iterations: n, iterations per method and seed (the initial design included);
            with ``batch=1``, its evaluations.
        seeds: a count (seeds ``0 .. seeds-1``) or the seeds themselves; seed ``s``
            runs from ``jax.random.key(s)`` as in the sweep.
        options: method name -> its factory's keyword options
            (:func:`amppi.optim.registry.option_names`), e.g.
            ``{"bore-mlp": {"epochs": 100}}``; values must be hashable.
        num_samples, horizon, num_episodes, episode_length: K, T, n_e and n_s of the
            evaluation; ``None`` takes the task's (Table 1 for ours).
        num_initial: points of the initial design every method of a seed shares
            (:func:`amppi.loop.make_chunked_run`); ``None``: the sweep's 5, or
            ``iterations`` if fewer; ``0``: none, each method starts with its own
            (its factory's ``num_initial``, which ``options`` may then set).
        initial_design: ``"uniform"`` or ``"worst"`` (the paper's Figure 3 start).
        chunk_iterations: iterations per compiled chunk; ``None``: one chunk. Chunks
            bound the time between host returns (two compiled shapes at most).
        batch: ``q``, the candidates each method asks per iteration after the
            initial design (beyond the paper; :mod:`amppi.optim.batch`), all
            ``methods x q`` evaluated in one batched call; the history then has one
            row per evaluation (:attr:`TuneResult.iteration` gives each row's
            iteration). ``1``: Algorithm 3, one candidate per iteration.
        progress: show a tqdm bar of iterations on stderr.
        **task_fields: :class:`~amppi.envs.Task` fields (see :func:`as_task`).

    Returns:
        A :class:`TuneResult`: ``best[method]`` the best (phi, psi) by name,
        ``history`` ``(methods, seeds, evaluations, ...)`` arrays (evaluations =
        iterations with ``batch=1``; :func:`amppi.loop.evaluations`) and
        ``controller(method)`` the tuned MPPI.

    Raises:
        ValueError: naming the field, for a search range with low above high, a theta
            of the wrong length, an ``Env`` whose ``step`` changes the state's shape,
            an unknown method or option, or sizes out of range.

    Example (compiles the run once: about a minute on 2 CPU cores)::

        import amppi

        result = amppi.tune(
            "pendulum", ["random", "bore-mlp"], iterations=10, seeds=2,
            num_episodes=2, theta_mean_ranges=[(0.5, 1.6)],  # overrides Table 1's
        )
        print(result.summary())  # best g and (phi, psi) by name, per method
        result.history.g.shape  # (2, 2, 10): (methods, seeds, iterations)
        result.best["bore-mlp"].psi["length_mean"]  # the tuned Gamma mean of l
        tuned = result.controller()  # the best method's MPPI (TunedController)

    Your own system: pass an :class:`~amppi.envs.Env` with its ``action_low``,
    ``action_high``, ``true_theta`` and ranges (``examples/README.md``,
    ``examples/own_system_cartpole.py``).
    """
    task = as_task(system, **task_fields)
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1 or a sequence of seeds, got {seeds!r}")
        seed_list = tuple(range(int(seeds)))
    else:
        seed_list = tuple(int(s) for s in seeds)
        if not seed_list or len(set(seed_list)) != len(seed_list):
            raise ValueError(f"seeds must be distinct and at least one, got {seeds!r}")
    sizes = {
        "num_samples": num_samples,
        "horizon": horizon,
        "num_episodes": num_episodes,
        "episode_length": episode_length,
    }
    for field, value in sizes.items():
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 1
        ):
            raise ValueError(f"{field} must be an int >= 1 or None, got {value!r}")
    config = EvalConfig(**sizes).resolve(task)
    if num_initial is None:
        num_initial = min(_DEFAULT_NUM_INITIAL, iterations)
    design = design_size(num_initial, initial_design)
    if design > iterations:
        raise ValueError(
            f"num_initial: the initial design takes {design} iterations, more than "
            f"iterations={iterations}"
        )
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be an int >= 1, got {batch!r}")
    if chunk_iterations is not None and (
        isinstance(chunk_iterations, bool)
        or not isinstance(chunk_iterations, int)
        or chunk_iterations < 1
    ):
        raise ValueError(f"chunk_iterations must be an int >= 1 or None, got {chunk_iterations!r}")
    chosen = _methods(methods)
    shared = {"num_initial": design} if num_initial > 0 else {}
    log = tuple(d.log for d in task.space.dims)
    spec = _RunSpec(
        task=_static_part(task),
        log=log,
        methods=chosen,
        options=_options(chosen, options, len(log), evaluations(iterations, design, batch), shared),
        iterations=iterations,
        config=config,
        num_initial=num_initial,
        initial_design=initial_design,
        batch=batch,
    )
    compiled = _compiled(spec)
    values = _values(task)
    keys = jnp.stack([jax.random.key(s) for s in seed_list])
    remaining = iterations - compiled.design_size
    step = remaining if chunk_iterations is None else chunk_iterations
    chunk_sizes = [step] * (remaining // step) + [remaining % step] if remaining else []
    chunk_sizes = [n for n in chunk_sizes if n > 0]

    names = tuple(name for name, _, _ in chosen)
    per = f", {batch} candidates per iteration" if batch > 1 else ""
    label = f"tune {task.name} ({len(names)} methods x {len(seed_list)} seeds{per})"
    compiled.progress = _Progress(iterations, label, progress)
    clock = {"compile": 0.0, "run": 0.0}

    def timed(what: str, function: Callable, *args):
        start = time.perf_counter()
        if what == "compile":
            compiled.progress.bar.set_postfix_str("compiling")
        out = function(*args)
        if what == "compile":
            compiled.progress.bar.set_postfix_str("")
        clock[what] += time.perf_counter() - start
        return out

    try:
        init = timed("compile", compiled.executable, "init", None, values, keys)
        carry, design_history = timed("run", init, values, keys)
        parts = [timed("run", jax.device_get, design_history)]
        compiled.progress(np.arange(compiled.design_size))
        for n in chunk_sizes:
            advance = timed("compile", compiled.executable, "advance", n, values, carry)
            carry, chunk = timed("run", advance, values, carry)
            parts.append(timed("run", jax.device_get, chunk))
    finally:
        compiled.progress.close()
        compiled.progress = None
    # (seeds, methods, iterations, ...) -> (methods, seeds, iterations, ...)
    history = RunResult(
        *(np.swapaxes(np.concatenate(leaves, axis=2), 0, 1) for leaves in zip(*parts, strict=True))
    )
    row_iteration = row_iterations(history.g.shape[-1], design, batch)
    best = {
        name: best_point(task, name, history, seed_list, m, row_iteration)
        for m, name in enumerate(names)
    }
    return TuneResult(
        task=task,
        methods=names,
        seeds=seed_list,
        config=config,
        history=history,
        best=types.MappingProxyType(best),
        compile_s=clock["compile"],
        run_s=clock["run"],
        batch=batch,
        design_size=design,
    )
