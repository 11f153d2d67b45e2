"""``amppi.tune``: Algorithm 3 on one system, the whole run compiled (:func:`tune`).

The run is the sweep's (:meth:`amppi.outer_loop.builder.RunPlan.chunked_run`): the
methods in lock-step, the seeds vmapped, the same method ids and seed keys as the sweep,
so the same settings give the same history. Nothing recompiles when only the search
ranges or the true theta change: they are traced (a copy of the task whose search space
decodes with the :class:`~amppi.spaces.Bounds` pytree passed as an argument), and the
compiled executables are cached per static part (the env's functions, action bounds,
sizes, methods and options). A user's ``Env`` is cached by its functions' identity.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from amppi.checks import check_int
from amppi.envs.base import Env, Task
from amppi.outer_loop import ChunkedRun, EvalConfig, RunResult
from amppi.outer_loop.builder import RunPlan
from amppi.tuning.common import Method, make_plan, make_result, seeds_tuple
from amppi.tuning.progress import Progress, run_label
from amppi.tuning.result import TuneResult
from amppi.tuning.user_task import _static_part, _TracedTask, _Values, _values, as_task

__all__ = ["tune"]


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
    ``lax.scan``, the seeds vmapped (:func:`amppi.outer_loop.make_chunked_run`).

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
            (:func:`amppi.outer_loop.make_chunked_run`); ``None``: the sweep's 5
            (:data:`~amppi.outer_loop.builder.DEFAULT_NUM_INITIAL`); ``0``: none, each
            method starts with its own (its factory's ``num_initial``, which
            ``options`` may then set). The design is part of the ``iterations`` and
            must fit in them (:func:`~amppi.outer_loop.builder.check_design`, the sweep's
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
        iterations with ``batch=1``; :func:`amppi.outer_loop.evaluations`) and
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
    seed_list = seeds_tuple(seeds)
    sizes = {
        "num_samples": num_samples,
        "horizon": horizon,
        "num_episodes": num_episodes,
        "episode_length": episode_length,
    }
    for field, value in sizes.items():
        check_int(field, value, 1, optional=True)
    config = EvalConfig(**sizes).resolve(task)
    check_int("chunk_iterations", chunk_iterations, 1, optional=True)
    plan = make_plan(task, methods, options, iterations, num_initial, initial_design, batch)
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
    return make_result(task, plan, seed_list, config, history, progress)
