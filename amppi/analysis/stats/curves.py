"""Figure 3's metric, the *averaged cumulative reward* (section 5.4), per seed and cell.

Per seed, ``avg_t' = (1/t') sum_{i <= t'} g_i`` for ``t' = 1..n``. Per (system, method)
a :class:`Cell` holds the seeds' objective values ``(S, E)`` and gives the per-seed
curves ``(S, n)``, with two scalars per seed (Table 2): the *end point* ``avg_n`` and the
*area under the curve*, the mean of ``avg_t'`` over ``t'`` (on the reward's scale; it
rewards converging early, the paper's "converges quite faster").

With several candidates per iteration (``--batch q``, one row per evaluation) the
curve at iteration ``t'`` is the running mean over *every evaluation* up to and
including iteration ``t'`` (:attr:`Cell.curves`); :attr:`Cell.evaluation_curves` is the
same running mean at every evaluation. With one candidate per iteration the two are
the same curve, the paper's.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["AGAINST", "Cell", "areas", "averaged_cumulative_reward", "end_points", "seed_curves"]

#: Figure 3's x axis: iterations or evaluations.
AGAINST = ("iteration", "evaluation")


def averaged_cumulative_reward(g: np.ndarray) -> np.ndarray:
    """``(1/t') sum_{i <= t'} g_i`` for ``t' = 1..n`` along the last axis (section 5.4).

    Failed (non-finite) evaluations are left out of both the sum and the count, as
    :func:`amppi.analysis.plots.averaged_cumulative_reward` does; the curve is NaN until
    the first finite ``g``.

    Args:
        g: ``(..., n)`` objective values in iteration order.

    Returns:
        ``(..., n)`` running means.
    """
    finite = np.isfinite(g)
    total = np.cumsum(np.where(finite, g, 0.0), axis=-1)
    count = np.cumsum(finite, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


@dataclass(frozen=True)
class Cell:
    """One (system, method): its seeds' objective values in evaluation order.

    Attributes:
        system, method: the names in the results rows.
        seeds: ``(S,)`` the seed numbers, ascending.
        g: ``(S, E)`` the objective per seed and evaluation (NaN where it failed); one
            evaluation per iteration unless ``iteration`` says otherwise.
        iteration: ``(E,)`` the iteration of each evaluation, non-decreasing; ``None``:
            evaluation ``i`` is iteration ``i``.
    """

    system: str
    method: str
    seeds: np.ndarray
    g: np.ndarray
    iteration: np.ndarray | None = None

    @property
    def evaluation_curves(self) -> np.ndarray:
        """``(S, E)`` the averaged cumulative reward per seed after each evaluation."""
        return averaged_cumulative_reward(self.g)

    @property
    def curves(self) -> np.ndarray:
        """``(S, n)`` the averaged cumulative reward per seed and iteration: the running
        mean over every evaluation up to and including that iteration."""
        curves = self.evaluation_curves
        if self.iteration is None:
            return curves
        last = np.flatnonzero(np.diff(self.iteration, append=np.inf) != 0)
        return curves[:, last]

    @property
    def batch(self) -> int:
        """The most evaluations one iteration holds (1: Algorithm 3's one per iteration)."""
        if self.iteration is None or self.iteration.size == 0:
            return 1
        return int(np.max(np.unique(self.iteration, return_counts=True)[1]))


def _expected_index(keys: set[tuple[int, int]]) -> list[tuple[int, int]]:
    """Iterations ``0..n-1`` and, in each, batch indices ``0..q_t-1``, as ``keys`` reach."""
    n = 1 + max(t for t, _ in keys)
    width = defaultdict(lambda: 1)
    for t, j in keys:
        width[t] = max(width[t], j + 1)
    return [(t, j) for t in range(n) for j in range(width[t])]


def seed_curves(rows: Iterable[dict]) -> dict[tuple[str, str], Cell]:
    """Group results rows (:func:`amppi.records.rows.read_results`) into cells.

    A row is one evaluation, ``(iteration, batch_index)`` (``batch_index`` 0 where
    absent: one per iteration).

    Returns:
        ``(system, method) -> Cell``, sorted by key.

    Raises:
        ValueError: a (system, method, seed, iteration, batch_index) appears twice, or a
            cell's seeds do not all hold the evaluations of iterations ``0..n-1`` (a
            missing row is not a failed one).
    """
    cells: dict[tuple[str, str], dict[int, dict[tuple[int, int], float]]] = defaultdict(
        lambda: defaultdict(dict)
    )
    for r in rows:
        its = cells[(r["system"], r["method"])][int(r["seed"])]
        index = (int(r["iteration"]), int(r.get("batch_index", 0)))
        if index in its:
            where = f" batch_index {index[1]}" if index[1] else ""
            raise ValueError(
                f"{r['system']}/{r['method']} seed {r['seed']} iteration {r['iteration']}"
                f"{where} appears twice"
            )
        its[index] = float(r["g"])
    out = {}
    for (system, method), by_seed in sorted(cells.items()):
        seeds = sorted(by_seed)
        expected = _expected_index(set().union(*by_seed.values()))
        n = expected[-1][0] + 1
        for s in seeds:
            if sorted(by_seed[s]) != expected:
                what = (
                    f"{len(by_seed[s])} of iterations 0..{n - 1}"
                    if len(expected) == n
                    else f"{len(by_seed[s])} of the {len(expected)} evaluations of iterations "
                    f"0..{n - 1}"
                )
                raise ValueError(
                    f"{system}/{method} seed {s} has {what}; every seed of a cell must hold "
                    "the same iterations"
                )
        g = np.array([[by_seed[s][k] for k in expected] for s in seeds], dtype=float)
        iteration = None if len(expected) == n else np.array([t for t, _ in expected])
        out[(system, method)] = Cell(system, method, np.array(seeds), g, iteration)
    return out


def end_points(curves: np.ndarray) -> np.ndarray:
    """``(S,)`` each seed's final averaged cumulative reward ``avg_n`` (Table 2)."""
    return curves[:, -1]


def areas(curves: np.ndarray) -> np.ndarray:
    """``(S,)`` each seed's area under its curve: the mean of ``avg_t'`` over ``t'``.

    Iterations before a seed's first finite ``g`` (where the curve is undefined) are
    left out; a seed whose every ``g`` failed gets NaN.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(curves, axis=-1)
