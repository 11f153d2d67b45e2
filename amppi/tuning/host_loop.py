"""``amppi.tune_host``: Algorithm 3 where g is a Python function (:func:`tune_host`).

The optimisers' ask and tell are compiled (:meth:`amppi.outer_loop.builder.RunPlan.steps`,
the seeds vmapped, the methods in lock-step); the loop runs in Python and calls the
user's ``evaluate(phi, psi) -> g`` once per candidate.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from amppi.envs.base import Env, Task
from amppi.outer_loop import EvalConfig, RunResult
from amppi.outer_loop.run import worst_index
from amppi.tuning.common import Method, failure_warning, make_plan, make_result, seeds_tuple
from amppi.tuning.progress import Progress, run_label
from amppi.tuning.result import TuneResult
from amppi.tuning.user_task import as_task

__all__ = ["tune_host"]


#: The largest finite g a history holds (its values are float32).
_G_MAX = float(np.finfo(np.float32).max)


def _host_g(evaluate: Callable, params, psi) -> float:
    """``evaluate(phi, psi)`` as a float: a real number, or a 0-d/1-element numeric array.

    ``None`` (a forgotten ``return``), strings, booleans and finite values beyond float32's
    range are refused; NaN and infinities are failed evaluations, kept as NaN/inf.

    Raises:
        ValueError: for any other value, naming it.
    """
    value = evaluate(params, psi)
    array = np.asarray(value) if not isinstance(value, (str, bytes, bool)) else None
    if array is None or array.size != 1 or array.dtype.kind not in "iuf":
        hint = " (did evaluate forget to return?)" if value is None else ""
        raise ValueError(
            f"evaluate(phi, psi) must return a number g (the value to maximise), "
            f"got {value!r}{hint}"
        )
    g = float(array.reshape(()))
    if np.isfinite(g) and abs(g) > _G_MAX:
        raise ValueError(
            f"evaluate(phi, psi) returned g = {g!r}, beyond float32's range (+-{_G_MAX:.3g}) "
            "in which the optimisers work: rescale g"
        )
    return g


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
    tell are compiled (:meth:`amppi.outer_loop.builder.RunPlan.steps`, the seeds vmapped,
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
            is not a number (``None``, a string, a boolean, a finite value beyond
            float32's range).
        Exception: whatever ``evaluate`` raises (or a ``KeyboardInterrupt``) propagates
            with the iterations finished before it kept: its ``partial_result``
            attribute is their :class:`TuneResult` (``None`` if none finished).

    Warns:
        UserWarning: when some evaluations returned a non-finite g, with their count
            per method.

    Example (``examples/gym_pendulum_host.py`` tunes MPPI on gymnasium's Pendulum-v1)::

        def evaluate(phi, psi):  # a Python g: here a stand-in for a simulator's episode
            return -abs(phi.temperature - 1.0) - float(np.sum(psi.std))

        result = amppi.tune_host(evaluate, "pendulum", "bore-mlp", iterations=20)
    """
    task = as_task(system, **task_fields)
    seed_list = seeds_tuple(seeds)
    if not callable(evaluate):
        raise ValueError(f"evaluate must be callable as evaluate(phi, psi), got {evaluate!r}")
    config = EvalConfig().resolve(task)
    plan = make_plan(task, methods, options, iterations, num_initial, initial_design, batch)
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

    parts = []  # (seeds, methods, rows, ...) pieces, one per finished iteration
    try:
        with report.compiling():
            start = jax.jit(jax.vmap(steps.start)).lower(keys).compile()
            carry = start(keys)
            ask = jax.jit(jax.vmap(steps.ask)).lower(carry).compile()
            asked_x, asked = jax.eval_shape(jax.vmap(steps.ask), carry)
            g_shape = jax.ShapeDtypeStruct(asked_x.shape[:-1], jnp.float32)
            tell = jax.jit(jax.vmap(steps.tell)).lower(asked, asked_x, g_shape).compile()
        report.run_clock()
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
    except BaseException as error:  # the user's simulator, or Ctrl-C: keep what finished
        report.close()
        error.partial_result = _result(task, plan, seed_list, config, parts, report)
        done = 0 if error.partial_result is None else error.partial_result.history.g.shape[-1]
        error.add_note(
            f"amppi.tune_host: the {done} finished evaluation rows per method and seed are "
            "in this exception's partial_result"
        )
        raise
    report.close()
    result = _result(task, plan, seed_list, config, parts, report)
    line = failure_warning(plan.names, result.history.g)
    if line is not None:
        warnings.warn(f"tune_host: {line}", stacklevel=2)
    return result


def _result(task, plan, seed_list, config, parts, report) -> TuneResult | None:
    """The :class:`TuneResult` of the finished iterations' ``parts`` (``None``: none)."""
    if not parts:
        return None
    history = RunResult(
        *(np.swapaxes(np.concatenate(leaves, axis=2), 0, 1) for leaves in zip(*parts, strict=True))
    )
    return make_result(task, plan, seed_list, config, history, report)
