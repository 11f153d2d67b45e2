"""What :func:`~amppi.tuning.tune` and :func:`~amppi.tuning.tune_host` share: the seeds,
the run's plan (its options checked once) and the :class:`~amppi.tuning.result.TuneResult`
of a history."""

from __future__ import annotations

import types
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from amppi.checks import check_int, is_int
from amppi.envs.base import Task
from amppi.outer_loop.builder import (
    DEFAULT_NUM_INITIAL,
    OptimiserFactory,
    OptionError,
    RunPlan,
    resolve_methods,
)
from amppi.tuning.progress import failures
from amppi.tuning.result import TuneResult, best_point, row_iterations

__all__ = ["Method"]

#: A method of a run: a registry name, or ``(name, factory)`` for an optimiser of one's own.
Method = str | tuple[str, OptimiserFactory]


def seeds_tuple(seeds: int | Sequence[int]) -> tuple[int, ...]:
    """The run's seeds as a tuple of Python ints.

    Args:
        seeds: a count ``n >= 1`` (the seeds ``0..n-1``), or a sequence (a list, a tuple,
            a range, a 1-D NumPy array) of distinct ints ``>= 0``. NumPy ints count as
            ints; bools, floats and strings do not.

    Raises:
        TypeError: ``seeds`` is neither an int nor a sequence of ints, e.g.
            ``"seeds must be an int >= 1 or a sequence of distinct ints >= 0, got 2.7"``.
        ValueError: a count below 1, an empty sequence, a negative or repeated seed (the
            same wording).
    """
    message = f"seeds must be an int >= 1 or a sequence of distinct ints >= 0, got {seeds!r}"
    if is_int(seeds):
        if seeds < 1:
            raise ValueError(message)
        return tuple(range(int(seeds)))
    if isinstance(seeds, np.ndarray):
        if seeds.ndim != 1:
            raise TypeError(message)
        seeds_seq: Sequence[object] = list(seeds)
    elif isinstance(seeds, Sequence) and not isinstance(seeds, str | bytes):
        seeds_seq = seeds
    else:
        raise TypeError(message)
    if not all(is_int(s) for s in seeds_seq):
        raise TypeError(message)
    seed_list = tuple(int(s) for s in seeds_seq)
    if not seed_list or min(seed_list) < 0 or len(set(seed_list)) != len(seed_list):
        raise ValueError(message)
    return seed_list


def make_plan(
    task: Task,
    methods: Method | Sequence[Method],
    options: Mapping[str, Mapping[str, Any]] | None,
    iterations: int,
    num_initial: int | None,
    initial_design: str,
    batch: int,
) -> RunPlan:
    """The run's :class:`RunPlan`, its optimisers built once to check their options."""
    check_int("iterations", iterations, 1)
    check_int("batch", batch, 1)
    num_initial = DEFAULT_NUM_INITIAL if num_initial is None else num_initial
    plan = RunPlan(
        resolve_methods(methods, options), iterations, num_initial, initial_design, batch
    )
    try:
        plan.optimisers(task.space.ndim)
    except OptionError as error:
        raise ValueError(f"options[{error.method!r}]: {error}") from None
    return plan


def make_result(task, plan, seed_list, config, history, progress) -> TuneResult:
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


def failure_warning(names: Sequence[str], g: np.ndarray) -> str | None:
    """One line on the non-finite values of ``g`` ``(methods, seeds, rows)``, or ``None``."""
    total, counts = failures(g), [failures(g[m]) for m in range(len(names))]
    if not total.failed:
        return None
    per_method = ", ".join(
        f"{name} {c.failed}/{c.evaluations}"
        for name, c in zip(names, counts, strict=True)
        if c.failed
    )
    line = f"{total.failed} of {total.evaluations} evaluations failed (non-finite g): {per_method}"
    if any(c.failed == c.evaluations for c in counts):
        line += "; a method whose every evaluation failed has no best point"
    return line
