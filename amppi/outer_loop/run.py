"""The outer loop of Algorithm 3: optimisers in lock-step ask, g is evaluated, they are told.

:func:`make_run` is one ``lax.scan`` over the iterations; :func:`make_chunked_run` is the
same run as ``init`` and resumable ``advance`` chunks (bit for bit the same history), with
an optional initial design shared by every method and ``q`` candidates per iteration.
The objective g is :func:`amppi.outer_loop.objective.make_evaluate`'s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from amppi.checks import check_choice, check_int
from amppi.envs.base import Task
from amppi.optim.base import Optimiser
from amppi.optim.batch import ask_batch, tell_batch
from amppi.optim.pretraining import pretrain_rows, pretrain_size, pretrain_states
from amppi.outer_loop.objective import TASK_SIZES, EvalConfig, make_evaluate

__all__ = [
    "ChunkedRun",
    "INITIAL_DESIGNS",
    "RunCarry",
    "RunResult",
    "RunSteps",
    "concatenate",
    "design_size",
    "evaluations",
    "row_iterations",
    "make_chunked_run",
    "make_run",
    "make_steps",
    "worst_index",
]


class RunResult(NamedTuple):
    """The history of one adaptive run (Algorithm 3) of ``methods`` optimisers in lock-step.

    Attributes:
        x: ``(methods, n, d)`` the candidates asked, in the unit cube.
        g: ``(methods, n)`` their objective values (non-finite: failed).
        g_std: ``(methods, n)`` the std of the episode returns behind each g.
        nonfinite_rollouts: ``(methods, n)`` rollouts with a non-finite cost per evaluation.
        kept_plan_steps: ``(methods, n)`` control steps where MPPI kept its plan.
    """

    x: Float[Array, "methods n d"]
    g: Float[Array, "methods n"]
    g_std: Float[Array, "methods n"]
    nonfinite_rollouts: Int[Array, "methods n"]
    kept_plan_steps: Int[Array, "methods n"]


class RunCarry(NamedTuple):
    """Everything a run needs to go on from iteration ``iteration`` (a pytree of arrays).

    Attributes:
        states: the optimisers' states, in the order of ``optimisers``.
        ask_keys: ``(methods,)`` typed keys; optimiser ``m`` asks with ``fold_in(ask_keys[m], t)``.
        eval_key: ``()`` typed key; iteration ``t`` evaluates with ``fold_in(eval_key, t)``.
        iteration: ``()`` int32, the iterations done (the next one's index).
    """

    states: tuple[Any, ...]
    ask_keys: Array
    eval_key: Array
    iteration: Int[Array, ""]


class ChunkedRun(NamedTuple):
    """A run of Algorithm 3 in resumable chunks (pure functions; vmap them over seeds).

    Attributes:
        init: ``init(key, pretrain_g=None) -> (carry, history)``: the optimisers' initial
            states (fitted on the pre-collection where an optimiser asks for one) and,
            where there is an initial design, its ``design_size`` evaluations told to
            every optimiser; ``history`` holds those iterations, ``(methods, design_size, ...)``.
            ``pretrain_g`` ``(pretrain_size,)``: the pre-collection's values from
            ``collect``; ``None``: evaluated inside ``init``, in one batched call.
        advance: ``advance(carry, n) -> (carry, history)``: the next ``n`` (static)
            lock-step iterations as one ``lax.scan``; ``history`` is ``(methods, n q,
            ...)``, one row per evaluation (``q`` = the run's ``batch``).
        design_size: the iterations ``init`` covers (the same rows for every method).
        iterations: the run's total, ``design_size`` + the iterations left to ``advance``.
        pretrain_size: the pre-collected evaluations ``init`` needs (0: none).
        collect: ``collect(key, start, count) -> g``: ``(count,)`` the values of the
            pre-collection's rows ``start, ..., start + count - 1``
            (:func:`amppi.optim.pretraining.pretrain_rows`; ``start`` may be traced,
            ``count`` is static), so that a long pre-collection can be checkpointed.
    """

    init: Callable[..., tuple[RunCarry, RunResult]]
    advance: Callable[[RunCarry, int], tuple[RunCarry, RunResult]]
    design_size: int
    iterations: int
    pretrain_size: int = 0
    collect: Callable[[Array, Array | int, int], Array] | None = None


#: The ``initial_design`` rules of :func:`make_chunked_run`: ``uniform`` or ``worst``.
INITIAL_DESIGNS = ("uniform", "worst")
DESIGN_STREAM = 0x7FFFFFFF  # fold_in(run key, this) draws the initial design


def design_size(num_initial: int, initial_design: str = "uniform") -> int:
    """The iterations an initial design takes: ``num_initial`` points, or 1 for ``worst``.

    Raises:
        ValueError: ``num_initial`` is not an int >= 0, or ``initial_design`` is not one of
            :data:`INITIAL_DESIGNS`.
    """
    check_int("num_initial", num_initial, 0)
    check_choice("initial_design", initial_design, INITIAL_DESIGNS)
    return min(num_initial, 1) if initial_design == "worst" else num_initial


def row_iterations(rows: int, design: int = 0, batch: int = 1) -> np.ndarray:
    """``(rows,)`` the iteration of each history row: the ``design`` rows one per
    iteration, then ``batch`` rows per iteration (:func:`make_chunked_run`)."""
    r = np.arange(rows)
    if batch == 1:
        return r
    return np.where(r < design, r, design + (r - design) // batch)


def evaluations(iterations: int, design: int, batch: int = 1) -> int:
    """Evaluations per method of a run: the ``design`` rows, then ``batch`` per iteration.

    The optimisers' ``budget`` (their buffers' capacity) for :func:`make_chunked_run`.
    """
    return design + (iterations - design) * batch


def concatenate(histories: Sequence[RunResult], axis: int = 1) -> RunResult:
    """Join the histories of consecutive chunks along the iteration ``axis``."""
    return jax.tree.map(lambda *parts: jnp.concatenate(parts, axis=axis), *histories)


class RunSteps(NamedTuple):
    """The optimisers' side of Algorithm 3 as pure functions, without g (jit each; vmap
    them over seeds). :func:`make_chunked_run` composes them with g inside one scan; a
    host loop (:func:`amppi.tune_host`) calls them around a Python evaluation.

    Attributes:
        start: ``start(key) -> carry``: the optimisers' initial states, no design told.
        design_points: ``design_points(key) -> (num_initial, d)``: the seed's initial
            design, drawn from ``fold_in(key, DESIGN_STREAM)``.
        tell_design: ``tell_design(carry, x (told, d), g (told,)) -> carry``: the told
            design points given to every optimiser; the carry is then at iteration ``told``.
        ask: ``ask(carry) -> (x (methods, q, d), carry)``: every method's candidates of
            iteration ``carry.iteration``; the carry holds the states after asking.
        tell: ``tell(carry, x (methods, q, d), g (methods, q)) -> carry``: their values
            told; the carry is at the next iteration.
    """

    start: Callable[[Array], RunCarry]
    design_points: Callable[[Array], Float[Array, "num_initial d"]]
    tell_design: Callable[[RunCarry, Array, Array], RunCarry]
    ask: Callable[[RunCarry], tuple[Float[Array, "methods q d"], RunCarry]]
    tell: Callable[[RunCarry, Array, Array], RunCarry]


def worst_index(g: Float[Array, " n"]) -> Int[Array, ""]:
    """The index of the lowest finite g (the first if none is finite): the ``worst`` design."""
    return jnp.argmin(jnp.where(jnp.isfinite(g), g, jnp.inf))


def make_steps(
    optimisers: Sequence[Optimiser],
    method_ids: Sequence[int],
    dim: int,
    num_initial: int = 0,
    initial_design: str = "uniform",
    batch: int = 1,
) -> RunSteps:
    """The :class:`RunSteps` of ``optimisers`` in lock-step (see :func:`make_chunked_run`
    for the keys, the initial design and ``batch``)."""
    ids = tuple(int(i) for i in method_ids)
    told_count = design_size(num_initial, initial_design)

    def tell_all(opt: Optimiser, state, x, g):
        return jax.lax.scan(lambda s, xg: (opt.tell(s, *xg), None), state, (x, g))[0]

    def start(key: Array) -> RunCarry:
        eval_key, methods_key = jax.random.split(key)
        init_keys, ask_keys = zip(
            *(jax.random.split(jax.random.fold_in(methods_key, i)) for i in ids), strict=True
        )
        states = tuple(opt.init(k) for opt, k in zip(optimisers, init_keys, strict=True))
        return RunCarry(states, jnp.stack(ask_keys), eval_key, jnp.zeros((), jnp.int32))

    def design_points(key: Array) -> Array:
        return jax.random.uniform(jax.random.fold_in(key, DESIGN_STREAM), (num_initial, dim))

    def tell_design(carry: RunCarry, x: Array, g: Array) -> RunCarry:
        states = tuple(tell_all(o, s, x, g) for o, s in zip(optimisers, carry.states, strict=True))
        return carry._replace(states=states, iteration=jnp.asarray(told_count, jnp.int32))

    def ask(carry: RunCarry) -> tuple[Array, RunCarry]:
        t = carry.iteration
        asked = [
            ask_batch(opt, jax.random.fold_in(carry.ask_keys[m], t), s, batch)
            for m, (opt, s) in enumerate(zip(optimisers, carry.states, strict=True))
        ]
        xs = jnp.stack([x for x, _ in asked])
        return xs, carry._replace(states=tuple(s for _, s in asked))

    def tell(carry: RunCarry, xs: Array, g: Array) -> RunCarry:
        states = tuple(
            tell_batch(opt, s, x, gm)
            for opt, s, x, gm in zip(optimisers, carry.states, xs, g, strict=True)
        )
        return carry._replace(states=states, iteration=carry.iteration + 1)

    return RunSteps(start, design_points, tell_design, ask, tell)


def make_chunked_run(
    task: Task,
    optimisers: Sequence[Optimiser],
    method_ids: Sequence[int],
    iterations: int,
    config: EvalConfig = TASK_SIZES,
    on_iteration: Callable[[Array, Array], None] | None = None,
    num_initial: int = 0,
    initial_design: str = "uniform",
    batch: int = 1,
) -> ChunkedRun:
    """Build the outer loop of Algorithm 3 as ``init`` and ``advance`` (see :func:`make_run`).

    A run split into chunks, ``init`` then ``advance(·, n_1)``, ``advance(·, n_2)``, ...
    with ``sum(n_i) = iterations - design_size``, gives bit for bit the history of
    :func:`make_run`'s ``run``: iteration ``t``'s keys depend only on ``t`` and the carry.

    Optimisers that fit their model once on pre-collected points (``Optimiser.pretrain``:
    the paper's GP-BO, Sec. 5.2) get them in ``init``, before the initial design:
    :func:`amppi.optim.pretraining.pretrain_states` draws and evaluates them in one batched
    call from a stream of the run key nothing else uses; they are not iterations of the
    run and not in its history.

    The initial design (``num_initial > 0``) is one per seed, the same for every method:
    ``num_initial`` uniform points of ``[0, 1]^d`` drawn from ``fold_in(key,
    DESIGN_STREAM)`` (so independent of which methods run), evaluated once in one
    batched call and told to every optimiser before its first ask; build each optimiser
    with ``num_initial=design_size(num_initial, initial_design)`` so that its own uniform
    phase is not repeated.

    - ``uniform``: point ``t`` is iteration ``t``, evaluated with iteration ``t``'s key
      ``fold_in(eval_key, t)`` (what any method asking it at ``t`` would get under
      common random numbers); the asks start at iteration ``num_initial``.
    - ``worst``: the paper's Figure 3 ("each method started at a point with minimum
      expected cumulative reward"), read as: the same ``num_initial`` points are
      evaluated under iteration 0's key, and only the one with the lowest finite g (the
      first if none is finite) is told, as iteration 0; every method starts from that
      single worst point and asks from iteration 1. The other points' evaluations are
      spent only to find it and are not part of the history.

    Args:
        task: the system and its Table 1 settings.
        optimisers: the ``methods`` optimisers over ``[0, 1]^d``, ``d = task.space.ndim``.
        method_ids: ``methods`` stable integers naming each optimiser's random stream.
        iterations: n, the iterations of the run, the design's included (with
            ``batch`` 1, the evaluations per optimiser).
        config: evaluation sizes (defaults: the task's).
        on_iteration: optional host callback ``on_iteration(t, g)`` given the iteration
            index ``()`` and its values ``(methods, q)`` after each iteration (batched
            under vmap: ``(seeds,)`` and ``(seeds, methods, q)``), e.g. a
            :class:`amppi.tuning.progress.Progress`; it is a ``jax.debug.callback``
            with g as an operand, so that XLA, which orders side effects only by data,
            calls it once g is computed.
            The initial design's iterations do not call it.
        num_initial, initial_design: one initial design per seed for every method
            (above); ``0``: none, each optimiser starts alone.
        batch: ``q``, the candidates each method asks per iteration after the design
            (:func:`amppi.optim.batch.ask_batch`), all ``methods x q`` evaluated in one
            batched call; candidate ``j`` of iteration ``t`` is evaluated with
            ``fold_in(fold_in(eval_key, t), j)``, the same for every method. ``1`` is
            Algorithm 3, bit for bit. A history row is one evaluation, so ``advance(·,
            n)`` returns ``n q`` rows; build the optimisers with :func:`evaluations`
            as their budget.

    Returns:
        The :class:`ChunkedRun`: ``init(key) -> (carry, design history)`` and
        ``advance(carry, n) -> (carry, history of n iterations)``, histories
        ``(methods, rows, ...)``, one row per evaluation.

    Raises:
        ValueError: optimisers and ids differ in number, a bad ``iterations``, or an
            initial design longer than the run.
    """
    if len(optimisers) != len(method_ids) or not optimisers:
        raise ValueError(
            f"need one method id per optimiser, got {len(optimisers)} optimisers and "
            f"{len(method_ids)} ids"
        )
    check_int("iterations", iterations, 0)
    check_int("batch", batch, 1)
    told_count = design_size(num_initial, initial_design)
    if told_count > iterations:
        raise ValueError(
            f"the initial design takes {told_count} iterations, more than iterations={iterations}"
        )
    evaluate = make_evaluate(task, config.resolve(task))
    steps = make_steps(optimisers, method_ids, task.space.ndim, num_initial, initial_design, batch)
    dim = task.space.ndim

    def evaluate_unit(key: Array, x: Float[Array, " d"]):
        g, metrics = evaluate(key, *task.decode(x))
        return RunResult(
            x, g, jnp.std(metrics.returns), metrics.nonfinite_rollouts, metrics.kept_plan_steps
        )

    def evaluate_design(key: Array, eval_key: Array) -> RunResult:
        """The told design points and their values, ``(told_count, ...)``."""
        points = steps.design_points(key)
        if initial_design == "uniform":
            keys = jax.vmap(lambda t: jax.random.fold_in(eval_key, t))(jnp.arange(num_initial))
            return jax.vmap(evaluate_unit)(keys, points)
        evaluated = jax.vmap(evaluate_unit, in_axes=(None, 0))(
            jax.random.fold_in(eval_key, 0), points
        )
        return jax.tree.map(lambda a: a[worst_index(evaluated.g)][None], evaluated)

    def collect(key: Array, start: Array | int, count: int) -> Array:
        x, keys = pretrain_rows(key, dim, start, count)
        return jax.vmap(evaluate_unit)(keys, x).g

    def init(key: Array, pretrain_g: Array | None = None) -> tuple[RunCarry, RunResult]:
        carry = steps.start(key)
        # The pre-collected points of optimisers that fit their model once (the paper's
        # GP-BO): not iterations of the run.
        states, _ = pretrain_states(
            key,
            optimisers,
            method_ids,
            carry.states,
            lambda keys, x: jax.vmap(evaluate_unit)(keys, x).g,
            dim,
            pretrain_g,
        )
        carry = carry._replace(states=states)
        m = len(optimisers)
        if told_count == 0:
            no_rows = RunResult(
                jnp.zeros((m, 0, dim)),
                jnp.zeros((m, 0)),
                jnp.zeros((m, 0)),
                jnp.zeros((m, 0), jnp.int32),
                jnp.zeros((m, 0), jnp.int32),
            )
            return carry, no_rows
        told = evaluate_design(key, carry.eval_key)
        carry = steps.tell_design(carry, told.x, told.g)
        return carry, jax.tree.map(lambda a: jnp.broadcast_to(a, (m, *a.shape)), told)

    def advance(carry: RunCarry, n: int) -> tuple[RunCarry, RunResult]:
        def iteration(carry: RunCarry, _):
            t = carry.iteration
            xs, asked = steps.ask(carry)  # (methods, q, d)
            round_key = jax.random.fold_in(carry.eval_key, t)
            if batch == 1:
                evaluated = jax.vmap(evaluate_unit, in_axes=(None, 0))(round_key, xs[:, 0])
                evaluated = jax.tree.map(lambda a: a[:, None], evaluated)
            else:
                keys = jax.vmap(lambda j: jax.random.fold_in(round_key, j))(jnp.arange(batch))
                per_method = jax.vmap(evaluate_unit)  # over the q candidates and their keys
                evaluated = jax.vmap(per_method, in_axes=(None, 0))(keys, xs)
            carry = steps.tell(asked, xs, evaluated.g)
            if on_iteration is not None:  # g as an operand: XLA may not call it before g
                jax.debug.callback(on_iteration, t, evaluated.g)
            return carry, evaluated

        carry, history = jax.lax.scan(iteration, carry, None, length=n)  # (n, methods, q)
        rows = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), history)  # (methods, n, q)
        return carry, jax.tree.map(lambda a: a.reshape(a.shape[0], n * batch, *a.shape[3:]), rows)

    return ChunkedRun(init, advance, told_count, iterations, pretrain_size(optimisers), collect)


def make_run(*args, **kwargs) -> Callable[[Array], RunResult]:
    """Build ``run(key) -> RunResult``: the outer loop of Algorithm 3 as one ``lax.scan``.

    Each iteration, every optimiser asks for a candidate, the ``methods`` candidates are
    decoded to (phi, psi) and evaluated in one batched (vmapped) call, and each
    optimiser is told its value. Each optimiser's stream is ``fold_in(key,
    method_ids[m])`` and the evaluation key of iteration ``t`` is shared by all
    optimisers (common random numbers), so a method's results do not depend on
    which other methods run beside it. vmap ``run`` over keys for seeds.
    ``run`` is :func:`make_chunked_run`'s ``init`` and one ``advance`` over every
    iteration; a long run goes chunk by chunk through that pair instead.

    Takes :func:`make_chunked_run`'s arguments. :func:`amppi.tune` wraps this loop
    (names, seeds, progress, decoded results); use it directly for custom pipelines.

    Example (random search and BORE-MLP, 10 iterations, two seeds)::

        import jax
        from amppi.envs import make
        from amppi.outer_loop import EvalConfig, make_run
        from amppi.optim import NAMES, make as make_optimiser

        task = make("pendulum")
        methods = ["random", "bore-mlp"]
        optimisers = [make_optimiser(m, task.space.ndim, 10) for m in methods]
        run = make_run(task, optimisers, [NAMES.index(m) for m in methods], 10,
                       EvalConfig(num_episodes=2))
        history = jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(0), 2))
        history.g.shape, history.x.shape  # (2, 2, 10), (2, 2, 10, 4): (seeds, methods, n, d)
    """
    chunks = make_chunked_run(*args, **kwargs)

    def run(key: Array) -> RunResult:
        carry, design = chunks.init(key)
        _, history = chunks.advance(carry, chunks.iterations - chunks.design_size)
        return concatenate([design, history])

    return run
