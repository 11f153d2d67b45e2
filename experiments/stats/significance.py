"""Significance of one method ahead of another: rank tests over seeds and bootstrap odds.

Rank tests are one-sided Mann-Whitney U tests (:func:`scipy.stats.mannwhitneyu`) of the
seeds' values: they use ranks only, so a single wild seed does not decide them. The
smallest one-sided p-value they can give is ``1 / C(n + m, n)`` (:func:`min_attainable_p`):
0.05 for 3 seeds against 3, so **no 3-seed comparison can reach p < 0.05**, however
far apart the methods are; with 10 seeds against 10 it is 5.4e-6.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import mannwhitneyu

__all__ = ["DEFAULT_ALPHA", "min_attainable_p", "probability_ahead", "rank_test_p"]

DEFAULT_ALPHA = 0.05


def min_attainable_p(n: int, m: int) -> float:
    """The smallest one-sided p of an exact Mann-Whitney U test of ``n`` against ``m``."""
    return 1.0 / math.comb(n + m, n) if n and m else float("nan")


def rank_test_p(ahead: np.ndarray, behind: np.ndarray, higher_is_better: bool = True) -> float:
    """One-sided Mann-Whitney U p-value that ``ahead``'s values tend to beat ``behind``'s.

    Small p is evidence that ``ahead`` is ahead. scipy's default method is exact for
    small samples without ties, so with 3 values against 3 the smallest p is 0.05
    (:func:`min_attainable_p`): a 3-seed comparison cannot reach p < 0.05.
    Non-finite values (failed seeds) are left out; NaN if either side is empty.
    """
    a = np.asarray(ahead, dtype=float)
    b = np.asarray(behind, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if not (a.size and b.size):
        return float("nan")
    alternative = "greater" if higher_is_better else "less"
    return float(mannwhitneyu(a, b, alternative=alternative).pvalue)


def probability_ahead(
    draws_a: np.ndarray, draws_b: np.ndarray, higher_is_better: bool = True
) -> float:
    """Share of bootstrap draws in which ``a``'s mean beats ``b``'s (ties count 1/2).

    Args:
        draws_a, draws_b: ``(R,)`` bootstrap means of two methods, resampled
            independently (:func:`bootstrap_means`), compared draw by draw.
    """
    a, b = (draws_a, draws_b) if higher_is_better else (draws_b, draws_a)
    return float(np.mean(a > b) + 0.5 * np.mean(a == b))
