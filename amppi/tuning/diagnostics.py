"""What :meth:`TuneResult.summary <amppi.tuning.result.TuneResult.summary>` warns about:
each method's failed evaluations and its asks at the bounds of the search space.

Per method of a :class:`~amppi.tuning.result.TuneResult`, :func:`diagnose` counts the
evaluations whose g is non-finite, the MPPI rollouts with a non-finite cost (where the
history holds their counts; a :func:`~amppi.tuning.tune_host` history holds ``-1``), and
the share of its asks at each bound of each dimension, as the ``Asks at the search-space
boundary`` table of ``python -m experiments.stats`` counts them
(:func:`amppi.analysis.stats.boundary.boundary_shares`: unit-cube coordinates within
1 % of 0 or 1, the shared initial design left out). :func:`lines` writes them as one
table and a few warning lines.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from amppi.tuning.progress import failures

if TYPE_CHECKING:
    from amppi.analysis.stats.boundary import BoundaryShare

#: A :class:`~amppi.tuning.result.TuneResult` (not imported: the result imports this module).
TuneResult = Any

__all__ = ["TOLERANCE", "MethodHealth", "diagnose", "host_side", "lines"]

#: How near a bound, in unit-cube coordinates, an ask or a best point counts as at it
#: (the stats table's, :data:`amppi.analysis.stats.boundary.DEFAULT_TOLERANCE`).
TOLERANCE = 0.01


@dataclass(frozen=True)
class MethodHealth:
    """One method of a run: its failed evaluations and its asks at the bounds.

    Attributes:
        method: the method's name.
        evaluations: its evaluations of g, every seed and row (the initial design's
            included).
        failed: those whose g is non-finite.
        rollouts: the MPPI rollouts behind the evaluations whose rollout counts the
            history holds (K x n_e x n_s each); ``None`` where it holds none.
        failed_rollouts: those with a non-finite cost; ``None`` with ``rollouts``.
        boundary: its :class:`~amppi.analysis.stats.boundary.BoundaryShare` (``(d,)``
            shares of its asks at the lower and upper bound); ``None``: it asked
            nothing after the initial design.
        best_on_bound: ``(dimension, "lower" | "upper")`` per dimension on which its
            best point lies within :data:`TOLERANCE` of a bound; empty where it has no
            finite best point.
    """

    method: str
    evaluations: int
    failed: int
    rollouts: int | None
    failed_rollouts: int | None
    boundary: BoundaryShare | None
    best_on_bound: tuple[tuple[str, str], ...]

    @property
    def all_failed(self) -> bool:
        """Every evaluation gave a non-finite g."""
        return self.evaluations > 0 and self.failed == self.evaluations


def host_side(result: TuneResult) -> bool:
    """The history holds no rollout counts (``-1`` everywhere): a host-side g's run."""
    counts = np.asarray(result.history.nonfinite_rollouts)
    return counts.size > 0 and bool(np.all(counts < 0))


def diagnose(result: TuneResult) -> tuple[MethodHealth, ...]:
    """Each method's :class:`MethodHealth`, in the order of ``result.methods``.

    Args:
        result: a run; its history ``(methods, seeds, evaluations, ...)``.
    """
    from amppi.analysis.stats.boundary import boundary_shares

    history = result.history
    g = np.asarray(history.g)
    counts = np.asarray(history.nonfinite_rollouts)
    sizes = result.config
    per_evaluation = sizes.num_samples * sizes.num_episodes * sizes.episode_length
    rows = result.rows() if g.size else []
    shares = {s.method: s for s in boundary_shares(rows, result.design_size, TOLERANCE)}
    names = tuple(d.name for d in result.task.space.dims)
    out = []
    for m, method in enumerate(result.methods):
        count = failures(g[m], counts[m])
        share = shares.get(method)
        dims = share.dimensions if share is not None else names
        point = result.best[method]
        on_bound: tuple[tuple[str, str], ...] = ()
        if math.isfinite(point.g):
            x = np.asarray(point.x, dtype=float)
            on_bound = tuple(
                (dims[k] if k < len(dims) else f"x{k}", "lower" if v <= TOLERANCE else "upper")
                for k, v in enumerate(x)
                if v <= TOLERANCE or v >= 1.0 - TOLERANCE
            )
        out.append(
            MethodHealth(
                method=method,
                evaluations=count.evaluations,
                failed=count.failed,
                rollouts=count.counted * per_evaluation if count.counted else None,
                failed_rollouts=count.rollouts if count.counted else None,
                boundary=share,
                best_on_bound=on_bound,
            )
        )
    return tuple(out)


def _percent(part: float, whole: float) -> str:
    """``part / whole`` in whole percent; ``"<1"`` / ``">99"`` rather than a rounded 0 / 100."""
    if whole <= 0:
        return "-"
    share = 100.0 * part / whole
    if 0 < share < 1:
        return "<1"
    if 99 < share < 100:
        return ">99"
    return f"{share:.0f}"


def _cause(failed: Sequence[MethodHealth], host: bool) -> str:
    """The likely cause of every evaluation of the ``failed`` methods failing."""
    if host:
        return (
            "evaluate(phi, psi) returned NaN or inf at every point; check the simulator "
            "and the g it computes"
        )
    rollouts = sum(h.rollouts or 0 for h in failed)
    bad = sum(h.failed_rollouts or 0 for h in failed)
    if rollouts and bad == rollouts:
        return (
            "every MPPI rollout's cost was non-finite too: the system's dynamics or cost give "
            "NaN or inf for every candidate; check them and the theta ranges"
        )
    if bad:
        return (
            f"the simulation diverges (NaN or inf in its states or rewards) for every "
            f"candidate, {_percent(bad, rollouts)} % of MPPI's rollouts with it; check the "
            "system's dynamics and its ranges"
        )
    return (
        "MPPI's rollouts stayed finite, so the true system's step or reward gives NaN or "
        "inf; check the environment's step and reward"
    )


def lines(result: TuneResult, health: Sequence[MethodHealth] | None = None) -> list[str]:
    """The table of :func:`diagnose` and its warning lines, for ``result.summary()``.

    The table: per method, its asks after the initial design, the percent of them at
    the lower / upper bound of each dimension, and the percent of its evaluations (and,
    where the history holds them, of its rollouts) that were non-finite. The warnings,
    none on a clean run: one line per method whose best point lies on a bound (naming
    the dimensions and bounds), one line for the methods with some failed evaluations,
    and one naming the methods whose every evaluation failed, with the likely cause.

    Args:
        result: the run.
        health: its :func:`diagnose` (``None``: computed here).
    """
    health = diagnose(result) if health is None else health
    host = host_side(result)
    dims = next(
        (h.boundary.dimensions for h in health if h.boundary is not None),
        tuple(d.name for d in result.task.space.dims),
    )
    rollouts = any(h.rollouts is not None for h in health)
    head = ["method", "asks", *dims, "failed g"] + (["failed rollouts"] if rollouts else [])
    body = []
    for h in health:
        share = h.boundary
        cells = (
            [
                f"{_percent(lo, 1)}/{_percent(hi, 1)}"
                for lo, hi in zip(share.low, share.high, strict=True)
            ]
            if share is not None
            else ["-"] * len(dims)
        )
        row = [h.method, str(share.asks if share is not None else 0), *cells]
        row.append(f"{_percent(h.failed, h.evaluations)} %")
        if rollouts:
            row.append(
                "-" if h.rollouts is None else f"{_percent(h.failed_rollouts, h.rollouts)} %"
            )
        body.append(row)
    widths = [max(len(r[c]) for r in (head, *body)) for c in range(len(head))]
    out = [
        f"  % of asks at each dimension's lower/upper bound (within {100 * TOLERANCE:.0f} %, "
        f"initial design left out); % of g{' and rollouts' if rollouts else ''} non-finite:"
    ]
    for row in (head, *body):
        cells = [row[0].rjust(max(widths[0], 16))]
        cells += [cell.rjust(width) for cell, width in zip(row[1:], widths[1:], strict=True)]
        out.append("  " + "  ".join(cells))
    for h in health:
        if h.best_on_bound:
            where = ", ".join(f"{name} ({bound})" for name, bound in h.best_on_bound)
            out.append(f"  warning: {h.method}'s best point lies on a bound: {where}")
    some = [h for h in health if h.failed and not h.all_failed]
    if some:
        out.append(
            "  warning: evaluations failed (non-finite g): "
            + ", ".join(f"{h.method} {h.failed} of {h.evaluations}" for h in some)
        )
    failed = [h for h in health if h.all_failed]
    if failed:
        out.append(
            f"  warning: every evaluation of {', '.join(h.method for h in failed)} failed: "
            f"{_cause(failed, host)}"
        )
    return out
