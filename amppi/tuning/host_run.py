"""The state of one :func:`~amppi.tuning.host_loop.tune_host` run, resumable.

Given ``out``, the run is checkpointed after every evaluation in :func:`amppi.tune`'s
format (``out/checkpoint.npz``, :mod:`amppi.outer_loop.checkpoint`, its settings from
:func:`amppi.tuning.storage.settings_record`):

- ``carry``: the vmapped :class:`~amppi.outer_loop.run.RunCarry` after the last tell,
  or, while an iteration is being evaluated, after its ask (after ``start`` during the
  initial design);
- ``history``: ``(seeds, methods, rows, ...)``, the rows told so far; ``elapsed``: the
  run seconds at which each finished iteration finished;
- the manifest's ``pending``: ``None``, or the iteration under evaluation: its
  ``stage`` (``"design"`` or ``"iteration"``), its candidates ``x`` (the design's
  ``(seeds, num_initial, d)``, an iteration's ``(seeds, methods, batch, d)``) and the
  values ``g`` returned so far, in call order; ``evaluations``: the calls of
  ``evaluate`` the checkpoint holds.

A later call loads the carry and goes on with the first candidate not evaluated, so no
evaluation is repeated and the history equals an uninterrupted run's.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from amppi.outer_loop import RunResult, checkpoint
from amppi.outer_loop.builder import RunPlan
from amppi.outer_loop.run import worst_index
from amppi.tuning import storage
from amppi.tuning.progress import Progress, counted

__all__ = ["HostRun"]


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


def _strong(carry):
    """``carry`` with no weak-typed leaf, so that a carry read back from a checkpoint (NumPy
    arrays, never weak) has the signature of one computed, and the compiled steps serve both."""
    return jax.tree.map(
        lambda leaf: (
            leaf
            if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)
            else jax.lax.convert_element_type(leaf, leaf.dtype)
        ),
        carry,
    )


class _Steps:
    """A plan's :class:`~amppi.outer_loop.run.RunSteps`, vmapped over seeds, their carries
    strong-typed (:func:`_strong`), compiled once per argument signature."""

    def __init__(self, plan: RunPlan, dim: int):
        steps = plan.steps(dim)

        def carried(name: str, function: Callable) -> Callable:
            if name in ("start", "tell_design", "tell"):
                return lambda *args: _strong(function(*args))
            if name == "ask":
                return lambda *args: (lambda x, carry: (x, _strong(carry)))(*function(*args))
            return function  # design_points

        self.functions = {
            name: jax.jit(carried(name, jax.vmap(getattr(steps, name)))) for name in steps._fields
        }
        self.executables: dict[tuple, Any] = {}

    @staticmethod
    def _signature(name: str, args) -> tuple:
        leaves = jax.tree.leaves(args)
        shapes = tuple(
            (tuple(a.shape), str(a.dtype), bool(getattr(a, "weak_type", False))) for a in leaves
        )
        return name, jax.tree.structure(args), shapes

    def compile(self, name: str, *args) -> None:
        """Compile step ``name`` for ``args`` (arrays or ``jax.ShapeDtypeStruct``)."""
        key = self._signature(name, args)
        if key not in self.executables:
            self.executables[key] = self.functions[name].lower(*args).compile()

    def shapes(self, name: str, *args):
        """The ``jax.ShapeDtypeStruct`` tree step ``name`` returns for ``args``."""
        return jax.eval_shape(self.functions[name], *args)

    def __call__(self, report: Progress, name: str, *args):
        """Step ``name`` of ``args``, compiled first (on ``report``'s clock) if new."""
        key = self._signature(name, args)
        if key not in self.executables:
            with report.compiling(f"the optimisers' {name.replace('_', ' ')}"):
                self.compile(name, *args)
        return self.executables[key](*args)


@functools.lru_cache(maxsize=8)
def _steps(plan: RunPlan, dim: int) -> _Steps:
    return _Steps(plan, dim)


def _rows(x: np.ndarray, g: np.ndarray) -> RunResult:
    """History rows of candidates ``x`` ``(..., d)`` and host values ``g`` ``(...)``."""
    return RunResult(
        np.asarray(x, np.float32),
        np.asarray(g, np.float32),
        np.full(g.shape, np.nan, np.float32),
        np.full(g.shape, -1, np.int32),
        np.full(g.shape, -1, np.int32),
    )


class HostRun:
    """One :func:`tune_host` run: its carry, the rows told, the iteration under evaluation
    (:attr:`pending`) and, with a ``path``, its checkpoint."""

    def __init__(self, evaluate, task, plan, seed_list, report, path, stamp):
        self.evaluate, self.task, self.plan, self.report = evaluate, task, plan, report
        self.path, self.stamp = path, stamp
        self.num_seeds, self.num_methods = len(seed_list), len(plan.methods)
        self.steps = _steps(plan, task.space.ndim)
        self.keys = jnp.stack([jax.random.key(s) for s in seed_list])
        self.decode = jax.jit(task.decode)
        self.carry = None
        self.parts: list[RunResult] = []  # (seeds, methods, rows, ...) pieces
        #: ``None``, or ``{"stage", "x", "g"}``: the iteration under evaluation, its
        #: candidates and the values returned so far in call order.
        self.pending: dict | None = None
        self.evaluations = 0  # calls of evaluate this run holds (earlier calls' included)
        self.saved = 0  # ... of which the checkpoint on disk holds

    # -- the checkpoint ------------------------------------------------------------

    def history(self) -> RunResult:
        """The rows told, ``(seeds, methods, rows, ...)`` (no rows: empty arrays)."""
        if self.parts:
            return RunResult(*(np.concatenate(p, axis=2) for p in zip(*self.parts, strict=True)))
        shape = (self.num_seeds, self.num_methods, 0)
        return _rows(np.zeros((*shape, self.task.space.ndim)), np.zeros(shape))

    def save(self) -> None:
        """Write the checkpoint (with a ``path``): carry, rows told, pending values."""
        if self.path is None:
            return
        pending = self.pending and {
            "stage": self.pending["stage"],
            "x": np.asarray(self.pending["x"]).tolist(),
            "g": list(self.pending["g"]),
        }
        done = self.report.done
        extra = {"iteration": done, "evaluations": self.evaluations, "pending": pending}
        elapsed = self.report.finished[:done].copy()
        checkpoint.save(self.path, self.carry, self.history(), elapsed, self.stamp | extra)
        self.saved = self.evaluations

    def resume(self, folder: Path, record: dict) -> None:
        """Take over ``folder``'s checkpoint, if it has one this run may go on from.

        Raises:
            amppi.outer_loop.checkpoint.CheckpointError: as
                :func:`amppi.tuning.storage.resumable` says, or the file is unreadable.
        """
        if storage.resumable(folder, record) is None:
            return
        template = self.steps.shapes("start", self.keys)
        carry, history, elapsed, manifest = checkpoint.load(self.path, template)
        self.carry = carry
        self.parts = [history] if history.g.shape[2] else []
        pending = manifest.get("pending")
        if pending:
            self.pending = {
                "stage": pending["stage"],
                "x": np.asarray(pending["x"], np.float32),
                "g": [float(v) for v in pending["g"]],
            }
        self.evaluations = self.saved = int(manifest.get("evaluations", 0))
        self.report.resume(np.asarray(elapsed, float))
        # the best g and failures of the rows told; the pending values are counted with
        # their iteration
        self.report(np.zeros(0, int), history.g)

    # -- the run -------------------------------------------------------------------

    def _iteration(self) -> int:
        """The iteration the carry is at (the next to tell)."""
        return int(np.asarray(self.carry.iteration).reshape(-1)[0])

    def _compile(self) -> None:
        """Compile (and run ``start``, on a fresh run) what the rest of the run calls."""
        keys, plan = self.keys, self.plan
        carry = self.steps.shapes("start", keys)
        told = 0 if self.carry is None else self._iteration()
        design_left = plan.design_size > 0 and told == 0
        asks_left = told < plan.iterations and plan.iterations > plan.design_size
        if self.carry is not None and not design_left and not asks_left:
            return  # complete: nothing to compile
        with self.report.compiling("the optimisers' ask and tell"):
            if self.carry is None:
                self.steps.compile("start", keys)
                self.carry = self.steps(self.report, "start", keys)
            if design_left:
                self.steps.compile("design_points", keys)
                x = jax.ShapeDtypeStruct(
                    (self.num_seeds, plan.design_size, self.task.space.ndim), jnp.float32
                )
                g = jax.ShapeDtypeStruct(x.shape[:-1], jnp.float32)
                self.steps.compile("tell_design", carry, x, g)
            if asks_left:
                self.steps.compile("ask", carry)
                asked_x, asked = self.steps.shapes("ask", carry)
                g = jax.ShapeDtypeStruct(asked_x.shape[:-1], jnp.float32)
                self.steps.compile("tell", asked, asked_x, g)

    def _values(self, stage: str, x: np.ndarray) -> np.ndarray:
        """``evaluate`` of every candidate of ``x``, those :attr:`pending` holds taken
        from it, checkpointed after each call (but the last, which a tell follows).

        Args:
            stage: ``"design"``: ``x`` ``(seeds, num_initial, d)``, called point by point,
                each for every seed (so that design iteration ``i`` finishes with its
                ``seeds``-th call); ``"iteration"``: ``x`` ``(seeds, methods, batch, d)``,
                called in that order.

        Returns:
            g, ``x``'s leading shape, float32.
        """
        order = np.swapaxes(x, 0, 1) if stage == "design" else x
        flat = order.reshape(-1, x.shape[-1])
        params, psi = jax.device_get(self.decode(jnp.asarray(flat)))
        done = self.pending["g"] if self.pending is not None else []
        self.pending = {"stage": stage, "x": x, "g": list(done)}
        values = self.pending["g"]
        per_point = self.plan.initial_design == "uniform" and stage == "design"
        for i in range(len(values), flat.shape[0]):
            phi_i = type(params)(*(float(v[i]) for v in params))
            psi_i = type(psi)(*(np.asarray(v[i]) for v in psi))
            values.append(_host_g(self.evaluate, phi_i, psi_i))
            self.evaluations += 1
            if per_point and (i + 1) % self.num_seeds == 0:  # design iteration i // S done
                point = values[i + 1 - self.num_seeds : i + 1]
                self.report(i // self.num_seeds, point, shared=True)
            if i + 1 < flat.shape[0]:
                self.save()
        g = np.asarray(values, np.float32).reshape(order.shape[:-1])
        return np.swapaxes(g, 0, 1) if stage == "design" else g

    def run(self) -> None:
        """The run from its start or its checkpoint to the last iteration."""
        plan, report = self.plan, self.report
        self._compile()
        report.run_clock()
        told, design = self._iteration(), plan.design_size
        if told >= plan.iterations and self.pending is None:
            return
        if design and told == 0 and report.enabled:
            print(
                f"{report.label}: evaluating the initial design, {plan.num_initial} points x "
                f"{counted(self.num_seeds, 'seed')}",
                file=report.stream,
                flush=True,
            )
        report.start()
        if design and told == 0:
            if self.pending is None:
                x = np.asarray(self.steps(report, "design_points", self.keys))  # (S, n, d)
            else:
                x = self.pending["x"]
            # a uniform design's points are counted as they finish (_values), but the
            # first ``before``, taken over from the checkpoint; "worst": its told rows
            before = len(self.pending["g"]) // self.num_seeds if self.pending else 0
            g = self._values("design", x)
            if plan.initial_design == "worst":
                worst = np.asarray(jax.vmap(worst_index)(jnp.asarray(g)))
                x = x[np.arange(self.num_seeds), worst][:, None]
                g = g[np.arange(self.num_seeds), worst][:, None]
            uncounted = g[:, :before] if plan.initial_design == "uniform" else g
            self.carry = self.steps(report, "tell_design", self.carry, x, g)
            told_rows = _rows(x, g)
            self.parts.append(
                RunResult(
                    *(
                        np.broadcast_to(a[:, None], (a.shape[0], self.num_methods, *a.shape[1:]))
                        for a in told_rows
                    )
                )
            )
            self.pending = None
            report(np.arange(design), uncounted, shared=True)
            self.save()
            told = design
        for t in range(told, plan.iterations):
            if self.pending is None:
                x, self.carry = self.steps(report, "ask", self.carry)
                x = np.asarray(x)  # (S, M, q, d)
            else:
                x = self.pending["x"]
            g = self._values("iteration", x)
            self.carry = self.steps(report, "tell", self.carry, x, g)
            self.parts.append(
                RunResult(
                    *(
                        a.reshape(self.num_seeds, self.num_methods, -1, *a.shape[3:])
                        for a in _rows(x, g)
                    )
                )
            )
            self.pending = None
            report(t, g)
            self.save()
