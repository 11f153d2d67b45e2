"""``amppi.tune`` (:func:`tune`): Algorithm 3 on one system in one call, and its controller.

    import amppi

    result = amppi.tune("pendulum", ["random", "bore-mlp"], iterations=20, seeds=2)
    print(result.summary())                   # best (phi, psi) per method, by name
    tuned = result.controller("bore-mlp")      # MPPI + the best (phi, psi)
    cstate = tuned.init(key)
    action, cstate, info = tuned.step(key, cstate, observed_state)

A system whose step cannot be traced by JAX (gymnasium, another simulator, a robot) is
tuned with :func:`tune_host`: the same methods, seeds, progress and :class:`TuneResult`,
the optimisers' ask and tell compiled, the user's ``evaluate(phi, psi) -> g`` called
from Python per candidate. Both are built by :class:`amppi.tuning.builder.RunPlan`, as
the sweep is.

A system is one of ours by name (:func:`amppi.envs.make`), a :class:`~amppi.envs.Task`,
or a user's own :class:`~amppi.envs.Env` given with its action bounds, true theta and
search ranges (:func:`as_task`). The run is the sweep's: :func:`amppi.loop.make_chunked_run`
with the methods in lock-step (their candidates evaluated in one batched call, common
random numbers), the seeds vmapped, the same method ids and seed keys as
``python -m experiments.sweep``, so the same settings give the same history.

Nothing recompiles when only the search ranges or the true theta change. In
:class:`~amppi.spaces.Box` and :class:`~amppi.envs.Task` the ranges are static Python
floats, baked into the compiled run as constants; here they are traced instead: the run
is compiled against a copy of the task whose search space decodes with the
:class:`~amppi.spaces.Bounds` pytree passed as an argument (:func:`amppi.spaces.decode`,
the function ``Box.decode`` calls), and the compiled
executables are cached per static part (the env's functions, action bounds, sizes,
methods and options). A user's ``Env`` is cached by its functions' identity: build it
once and pass the same object to reuse the compilation.
"""

from __future__ import annotations

import functools
import numbers
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from amppi.envs.base import Env, Task
from amppi.loop import ChunkedRun, EvalConfig, RunResult
from amppi.loop.run import worst_index
from amppi.tuning.builder import (
    DEFAULT_NUM_INITIAL,
    OptimiserFactory,
    OptionError,
    RunPlan,
    resolve_methods,
)
from amppi.tuning.progress import Progress, run_label
from amppi.tuning.result import (
    TunedController,
    TunedPoint,
    TuneResult,
    best_point,
    row_iterations,
)
from amppi.tuning.user_task import (
    _static_part,
    _TracedTask,
    _Values,
    _values,
    as_task,
)

__all__ = ["TuneResult", "TunedController", "TunedPoint", "as_task", "tune", "tune_host"]

Method = str | tuple[str, OptimiserFactory]


@dataclass(frozen=True)
class _RunSpec:
    """The static part of a tuning run: what a compilation is cached by."""

    task: Task  # placeholders where values are traced (_static_part)
    plan: RunPlan
    config: EvalConfig


class _Compiled:
    """The jitted ``init`` and ``advance`` of one :class:`_RunSpec`, compiled per shape."""

    def __init__(self, spec: _RunSpec):
        self.spec = spec
        self.progress: Progress | None = None
        self.executables: dict[tuple, Any] = {}
        self.init = jax.jit(self._init)
        self.advance = jax.jit(self._advance, static_argnames="n")

    def _on_iteration(self, t, g) -> None:
        if self.progress is not None:
            self.progress(t, g)

    def chunks(self, values: _Values) -> ChunkedRun:
        spec = self.spec
        fields = {f: getattr(spec.task, f) for f in Task.__dataclass_fields__}
        task = _TracedTask(**fields | {"true_theta": values.true_theta}, values=values)
        return spec.plan.chunked_run(task, spec.config, self._on_iteration)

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


def _seeds(seeds: int | Sequence[int]) -> tuple[int, ...]:
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1 or a sequence of seeds, got {seeds!r}")
        return tuple(range(int(seeds)))
    seed_list = tuple(int(s) for s in seeds)
    if not seed_list or len(set(seed_list)) != len(seed_list):
        raise ValueError(f"seeds must be distinct and at least one, got {seeds!r}")
    return seed_list


def _plan(
    task: Task,
    methods: Method | Sequence[Method],
    options: Mapping[str, Mapping[str, Any]] | None,
    iterations: int,
    num_initial: int | None,
    initial_design: str,
    batch: int,
) -> RunPlan:
    """The run's :class:`RunPlan`, its optimisers built once to check their options."""
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be an int >= 1, got {batch!r}")
    num_initial = DEFAULT_NUM_INITIAL if num_initial is None else num_initial
    plan = RunPlan(
        resolve_methods(methods, options), iterations, num_initial, initial_design, batch
    )
    try:
        plan.optimisers(task.space.ndim)
    except OptionError as error:
        raise ValueError(f"options[{error.method!r}]: {error}") from None
    return plan


def _result(task, plan, seed_list, config, history, progress) -> TuneResult:
    """The :class:`TuneResult` of a ``(methods, seeds, evaluations, ...)`` history."""
    row_iteration = row_iterations(history.g.shape[-1], plan.design_size, plan.batch)
    best = {
        name: best_point(task, name, history, seed_list, m, row_iteration)
        for m, name in enumerate(plan.names)
    }
    return TuneResult(
        task=task,
        methods=plan.names,
        seeds=seed_list,
        config=config,
        history=history,
        best=types.MappingProxyType(best),
        compile_s=progress.compile_s,
        run_s=progress.now(),
        batch=plan.batch,
        design_size=plan.design_size,
    )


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
            (:func:`amppi.loop.make_chunked_run`); ``None``: the sweep's 5
            (:data:`~amppi.tuning.builder.DEFAULT_NUM_INITIAL`); ``0``: none, each
            method starts with its own (its factory's ``num_initial``, which
            ``options`` may then set). The design is part of the ``iterations`` and
            must fit in them (:func:`~amppi.tuning.builder.check_design`, the sweep's
            rule too): ``tune(iterations=3)`` needs ``num_initial <= 3``.
        initial_design: ``"uniform"`` or ``"worst"`` (the paper's Figure 3 start).
        chunk_iterations: iterations per compiled chunk; ``None``: one chunk. Chunks
            bound the time between host returns (two compiled shapes at most).
        batch: ``q``, the candidates each method asks per iteration after the
            initial design (beyond the paper; :mod:`amppi.optim.batch`), all
            ``methods x q`` evaluated in one batched call; the history then has one
            row per evaluation (:attr:`TuneResult.iteration` gives each row's
            iteration). ``1``: Algorithm 3, one candidate per iteration.
        progress: report on stderr (:class:`~amppi.tuning.progress.Progress`): a line
            while compiling, a bar of iterations with the best g, one final line.
        **task_fields: :class:`~amppi.envs.Task` fields (see :func:`as_task`).

    Returns:
        A :class:`TuneResult`: ``best[method]`` the best (phi, psi) by name,
        ``history`` ``(methods, seeds, evaluations, ...)`` arrays (evaluations =
        iterations with ``batch=1``; :func:`amppi.loop.evaluations`) and
        ``controller(method)`` the tuned MPPI.

    Raises:
        ValueError: naming the field, for a search range with low above high, a theta
            of the wrong length, an ``Env`` whose ``step`` changes the state's shape,
            an unknown method or option, sizes out of range, or an initial design
            longer than the run.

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
    seed_list = _seeds(seeds)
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
    if chunk_iterations is not None and (
        isinstance(chunk_iterations, bool)
        or not isinstance(chunk_iterations, int)
        or chunk_iterations < 1
    ):
        raise ValueError(f"chunk_iterations must be an int >= 1 or None, got {chunk_iterations!r}")
    plan = _plan(task, methods, options, iterations, num_initial, initial_design, batch)
    compiled = _compiled(_RunSpec(task=_static_part(task), plan=plan, config=config))
    values = _values(task)
    keys = jnp.stack([jax.random.key(s) for s in seed_list])
    remaining = iterations - plan.design_size
    step = remaining if chunk_iterations is None else chunk_iterations
    chunk_sizes = [step] * (remaining // step) + [remaining % step] if remaining else []
    chunk_sizes = [n for n in chunk_sizes if n > 0]

    label = "tune " + run_label(task.name, len(plan.methods), len(seed_list), batch)
    compiled.progress = progress = Progress(iterations, label, progress)
    try:
        with progress.compiling():
            init = compiled.executable("init", None, values, keys)
        progress.run_clock()
        carry, design_history = init(values, keys)
        parts = [jax.device_get(design_history)]
        progress(np.arange(plan.design_size), parts[0].g)
        with progress.compiling():
            advances = {n: compiled.executable("advance", n, values, carry) for n in chunk_sizes}
        progress.start()
        for n in chunk_sizes:
            carry, chunk = advances[n](values, carry)
            parts.append(jax.device_get(chunk))
    finally:
        progress.close()
        compiled.progress = None
    # (seeds, methods, iterations, ...) -> (methods, seeds, iterations, ...)
    history = RunResult(
        *(np.swapaxes(np.concatenate(leaves, axis=2), 0, 1) for leaves in zip(*parts, strict=True))
    )
    return _result(task, plan, seed_list, config, history, progress)


def _host_g(evaluate: Callable, params, psi) -> float:
    """``evaluate(phi, psi)`` as a float; a value that is not a number is refused."""
    value = evaluate(params, psi)
    try:
        return float(np.asarray(value, dtype=float).reshape(()))
    except (TypeError, ValueError):
        raise ValueError(
            f"evaluate(phi, psi) must return a number g (the value to maximise), got {value!r}"
        ) from None


def tune_host(
    evaluate: Callable[[Any, Any], float],
    system: str | Task | Env,
    methods: Method | Sequence[Method] = "bore-mlp",
    *,
    iterations: int = 20,
    seeds: int | Sequence[int] = 1,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    num_initial: int | None = None,
    initial_design: str = "uniform",
    batch: int = 1,
    progress: bool = True,
    **task_fields: Any,
) -> TuneResult:
    """Tune phi and psi where g is a Python function: a simulator JAX cannot trace, a robot.

    :func:`tune`'s Algorithm 3 with the same methods, seeds, options, initial design,
    progress, errors and :class:`TuneResult`; only g differs. The optimisers' ask and
    tell are compiled (:meth:`amppi.tuning.builder.RunPlan.steps`, the seeds vmapped,
    the methods in lock-step) and the loop runs in Python, calling
    ``evaluate(phi, psi)`` once per candidate: ``seeds x methods x batch`` calls per
    iteration, the initial design's ``num_initial`` per seed (shared by its methods).
    The asks use the same keys as :func:`tune`'s (a method whose asks ignore g, such
    as ``random``, asks the same points).

    A sibling of :func:`tune` rather than an option of it: g is not compiled, so
    :func:`tune`'s evaluation sizes (``num_samples``, ``horizon``, ``num_episodes``,
    ``episode_length``) and ``chunk_iterations`` mean nothing here; ``evaluate`` owns
    its episodes, its random numbers and its time.

    Args:
        evaluate: ``evaluate(phi, psi) -> g``, ``phi`` an
            :class:`~amppi.control.MPPIParams` of Python floats (temperature, noise
            std), ``psi`` a :class:`~amppi.distributions.GammaParams` of ``(P,)`` NumPy
            arrays (Gamma mean and std per uncertain parameter); ``g`` a number to
            maximise (non-finite: a failed evaluation, recorded as such).
        system: the search space and the model for :meth:`TuneResult.controller`, as
            in :func:`tune` (a name, a ``Task``, or an ``Env`` with ``task_fields``).
        methods, iterations, seeds, options, num_initial, initial_design, batch,
        progress, task_fields: as in :func:`tune`.

    Returns:
        A :class:`TuneResult`; its history's ``g_std`` is NaN and its rollout counts
        are ``-1`` (not known to a host-side g).

    Raises:
        ValueError: as :func:`tune` does, and when ``evaluate`` returns something that
            is not a number.

    Example (``examples/gym_pendulum_host.py`` tunes MPPI on gymnasium's Pendulum-v1)::

        def evaluate(phi, psi):  # one episode of a simulator JAX cannot trace
            return run_episode(phi.temperature, phi.noise_std, psi.mean, psi.std)

        result = amppi.tune_host(evaluate, "pendulum", "bore-mlp", iterations=20)
    """
    task = as_task(system, **task_fields)
    seed_list = _seeds(seeds)
    if not callable(evaluate):
        raise ValueError(f"evaluate must be callable as evaluate(phi, psi), got {evaluate!r}")
    config = EvalConfig().resolve(task)
    plan = _plan(task, methods, options, iterations, num_initial, initial_design, batch)
    steps = plan.steps(task.space.ndim)
    keys = jnp.stack([jax.random.key(s) for s in seed_list])
    label = "tune_host " + run_label(task.name, len(plan.methods), len(seed_list), batch)
    report = Progress(iterations, label, progress)
    num_seeds, num_methods, design = len(seed_list), len(plan.methods), plan.design_size
    decode = jax.jit(task.decode)

    def scores(x: np.ndarray) -> np.ndarray:
        """``evaluate`` of every ``(..., d)`` point, ``(...)``."""
        flat = x.reshape(-1, x.shape[-1])
        params, psi = jax.device_get(decode(jnp.asarray(flat)))
        g = [
            _host_g(
                evaluate,
                type(params)(*(float(v[i]) for v in params)),
                type(psi)(*(np.asarray(v[i]) for v in psi)),
            )
            for i in range(flat.shape[0])
        ]
        return np.asarray(g, np.float32).reshape(x.shape[:-1])

    def rows(x: np.ndarray, g: np.ndarray) -> RunResult:
        return RunResult(
            x,
            g,
            np.full(g.shape, np.nan, np.float32),
            np.full(g.shape, -1, np.int32),
            np.full(g.shape, -1, np.int32),
        )

    try:
        with report.compiling():
            start = jax.jit(jax.vmap(steps.start)).lower(keys).compile()
            carry = start(keys)
            ask = jax.jit(jax.vmap(steps.ask)).lower(carry).compile()
            asked_x, asked = jax.eval_shape(jax.vmap(steps.ask), carry)
            g_shape = jax.ShapeDtypeStruct(asked_x.shape[:-1], jnp.float32)
            tell = jax.jit(jax.vmap(steps.tell)).lower(asked, asked_x, g_shape).compile()
        report.run_clock()
        parts = []  # (seeds, methods, rows, ...) pieces
        if design:
            points = np.asarray(jax.jit(jax.vmap(steps.design_points))(keys))  # (S, n, d)
            g = scores(points)
            if plan.initial_design == "worst":
                worst = np.asarray(jax.vmap(worst_index)(jnp.asarray(g)))
                points = points[np.arange(num_seeds), worst][:, None]
                g = g[np.arange(num_seeds), worst][:, None]
            carry = jax.jit(jax.vmap(steps.tell_design))(carry, jnp.asarray(points), g)
            told = rows(points, g)
            parts.append(
                RunResult(
                    *(
                        np.broadcast_to(a[:, None], (a.shape[0], num_methods, *a.shape[1:]))
                        for a in told
                    )
                )
            )
            report(np.arange(design), g)
        report.start()
        for t in range(design, iterations):
            x, carry = ask(carry)
            x = np.asarray(x)  # (S, M, q, d)
            g = scores(x)
            carry = tell(carry, jnp.asarray(x), g)
            parts.append(
                RunResult(
                    *(a.reshape(num_seeds, num_methods, -1, *a.shape[3:]) for a in rows(x, g))
                )
            )
            report(t, g)
    finally:
        report.close()
    history = RunResult(
        *(np.swapaxes(np.concatenate(leaves, axis=2), 0, 1) for leaves in zip(*parts, strict=True))
    )
    return _result(task, plan, seed_list, config, history, report)
