"""Per system, every method's end point and area under the curve, ranked against the best.

Rewards are maximised: higher is better unless ``higher_is_better=False`` (regrets).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field, replace

import numpy as np

from amppi.analysis.stats.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    bootstrap_means,
    cell_rng,
    percentile_interval,
)
from amppi.analysis.stats.curves import Cell, areas, end_points
from amppi.analysis.stats.significance import paired_test_p, probability_ahead, rank_test_p

__all__ = ["CellStats", "Summary", "compare", "matched", "rank_against_best"]


@dataclass(frozen=True)
class Summary:
    """Mean, sample std (ddof 1) and bootstrap interval of one metric over seeds.

    Attributes:
        values: ``(n,)`` the finite per-seed values the summary is of.
        seeds: ``(n,)`` the seed number of each value (to pair methods seed by seed).
        failed: seeds whose value is not finite (every ``g`` failed); left out.
        draws: ``(R,)`` the bootstrap means (for comparisons).
    """

    values: np.ndarray
    seeds: np.ndarray
    failed: int
    mean: float
    std: float
    low: float
    high: float
    draws: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        """The number of seeds summarised."""
        return int(self.values.size)


def matched(first: Summary, second: Summary) -> tuple[np.ndarray, np.ndarray]:
    """The two summaries' values on the seeds both hold, seed by seed (``(n,)`` each)."""
    _, i1, i2 = np.intersect1d(first.seeds, second.seeds, return_indices=True)
    return first.values[i1], second.values[i2]


def compare(
    ahead: Summary, behind: Summary, higher_is_better: bool = True, two_sided: bool = False
) -> tuple[float, bool]:
    """One-sided p that ``ahead``'s seeds beat ``behind``'s, and whether it was paired.

    Paired (:func:`~amppi.analysis.stats.significance.paired_test_p`) on the seeds both
    hold when they share at least one seed, as a sweep's methods do (common random
    numbers); else unpaired (:func:`~amppi.analysis.stats.significance.rank_test_p`).
    ``two_sided``: the p that they differ in either direction instead.
    """
    a, b = matched(ahead, behind)
    if a.size:
        return paired_test_p(a, b, higher_is_better, two_sided), True
    return rank_test_p(ahead.values, behind.values, higher_is_better, two_sided), False


def _summarise(
    rng: np.random.Generator, values: np.ndarray, seeds: np.ndarray, resamples: int, level: float
) -> Summary:
    keep = np.isfinite(values)
    finite = values[keep]
    draws = bootstrap_means(rng, finite, resamples)
    low, high = percentile_interval(draws, level)
    n = finite.size
    return Summary(
        values=finite,
        seeds=np.asarray(seeds)[keep],
        failed=int(values.size - n),
        mean=float(finite.mean()) if n else float("nan"),
        std=float(finite.std(ddof=1)) if n > 1 else float("nan"),
        low=float(low),
        high=float(high),
        draws=draws,
    )


@dataclass(frozen=True)
class CellStats:
    """A cell's end point and area under the curve, and how it compares to the best.

    ``p_end`` / ``p_auc``: one-sided rank-test p that the best method's seeds are ahead
    of this method's (:func:`compare`: paired seed by seed; NaN for the best itself);
    ``p_beats_best``: the bootstrap probability that this method's mean end point beats
    the best's.
    """

    system: str
    method: str
    seeds: int
    end: Summary
    auc: Summary
    best: bool = False
    p_end: float = float("nan")
    p_auc: float = float("nan")
    p_beats_best: float = float("nan")


def _cell_stats(cell: Cell, resamples: int, seed: int, level: float) -> CellStats:
    curves = cell.curves
    return CellStats(
        system=cell.system,
        method=cell.method,
        seeds=int(cell.seeds.size),
        end=_summarise(
            cell_rng(seed, cell.system, cell.method, "end"),
            end_points(curves),
            cell.seeds,
            resamples,
            level,
        ),
        auc=_summarise(
            cell_rng(seed, cell.system, cell.method, "auc"),
            areas(curves),
            cell.seeds,
            resamples,
            level,
        ),
    )


def _sort_key(higher_is_better: bool):
    sign = -1.0 if higher_is_better else 1.0
    return lambda s: (math.isnan(s.end.mean), sign * s.end.mean, s.method)


def rank_against_best(
    cells: dict[tuple[str, str], Cell],
    higher_is_better: bool = True,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    level: float = DEFAULT_LEVEL,
) -> dict[str, list[CellStats]]:
    """Per system, every method's statistics, best end point first, against the best.

    The best method is the one with the best mean end point (highest for rewards).
    Each other method gets the one-sided rank-test p that the best is ahead of it, on
    end points and on areas (:func:`compare`; not corrected for multiplicity: a
    descriptive column), and the bootstrap probability that its mean end point
    beats the best's (resamples independent per method).

    Returns:
        ``system -> [CellStats]``, sorted by mean end point, the best marked.
    """
    by_system: dict[str, list[CellStats]] = defaultdict(list)
    for cell in cells.values():
        by_system[cell.system].append(_cell_stats(cell, resamples, seed, level))
    out = {}
    for system in sorted(by_system):
        ranked = sorted(by_system[system], key=_sort_key(higher_is_better))
        best = ranked[0]
        rows = [replace(best, best=True)]
        for s in ranked[1:]:
            rows.append(
                replace(
                    s,
                    p_end=compare(best.end, s.end, higher_is_better)[0],
                    p_auc=compare(best.auc, s.auc, higher_is_better)[0],
                    p_beats_best=probability_ahead(s.end.draws, best.end.draws, higher_is_better),
                )
            )
        out[system] = rows
    return out
