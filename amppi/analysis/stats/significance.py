"""Significance of one method ahead of another: rank tests over seeds and bootstrap odds.

Two one-sided rank tests, both on ranks only, so a single wild seed does not decide them:

- **paired** (:func:`paired_test_p`): Wilcoxon's signed-rank test of the seed-by-seed
  differences (:func:`scipy.stats.wilcoxon`). A sweep evaluates every method's seed ``s``
  under common random numbers (the same initial design and the same evaluation keys
  per iteration), so seed ``s`` of two methods is a matched pair, and the paired test
  removes the seed's own luck from the comparison. Its smallest p is ``2^-n`` for ``n``
  pairs (:func:`min_attainable_p` with ``paired=True``): 0.125 for 3, 9.8e-4 for 10.
- **unpaired** (:func:`rank_test_p`): Mann-Whitney's U test of the two samples
  (:func:`scipy.stats.mannwhitneyu`), for samples that are not matched. Its smallest p is
  ``1 / C(n + m, n)``: 0.05 for 3 seeds against 3, 5.4e-6 for 10 against 10.

A family of comparisons (the paper's section 5.4 claims on one system) is corrected by
Holm's step-down method (:func:`holm_adjust`), which bounds the family-wise error rate at
``alpha`` under any dependence between the tests.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "DEFAULT_ALPHA",
    "holm_adjust",
    "min_attainable_p",
    "paired_test_p",
    "probability_ahead",
    "rank_test_p",
]

#: The rank tests' level.
DEFAULT_ALPHA = 0.05


def min_attainable_p(n: int, m: int, paired: bool = False, two_sided: bool = False) -> float:
    """The smallest p of an exact rank test of ``n`` values against ``m``.

    One-sided, unpaired (Mann-Whitney U): ``1 / C(n + m, n)``; paired (Wilcoxon
    signed-rank, ``n`` pairs; ``m`` is ignored): ``2^-n``. Two-sided: twice that.
    """
    factor = 2.0 if two_sided else 1.0
    if paired:
        return factor * 0.5**n if n else float("nan")
    return factor / math.comb(n + m, n) if n and m else float("nan")


def rank_test_p(
    ahead: np.ndarray,
    behind: np.ndarray,
    higher_is_better: bool = True,
    two_sided: bool = False,
) -> float:
    """One-sided Mann-Whitney U p-value that ``ahead``'s values tend to beat ``behind``'s.

    Small p is evidence that ``ahead`` is ahead; with ``two_sided=True``, that the two
    differ in either direction (``higher_is_better`` then does not matter). scipy's
    default method is exact for small samples without ties, so with 3 values against 3
    the smallest one-sided p is 0.05
    (:func:`min_attainable_p`): a 3-seed comparison cannot reach p < 0.05.
    Non-finite values (failed seeds) are left out; NaN if either side is empty.
    """
    a = np.asarray(ahead, dtype=float)
    b = np.asarray(behind, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if not (a.size and b.size):
        return float("nan")
    alternative = "two-sided" if two_sided else "greater" if higher_is_better else "less"
    from scipy.stats import mannwhitneyu  # scipy.stats costs about a second: on first use

    return float(mannwhitneyu(a, b, alternative=alternative).pvalue)


def paired_test_p(
    ahead: np.ndarray,
    behind: np.ndarray,
    higher_is_better: bool = True,
    two_sided: bool = False,
) -> float:
    """One-sided Wilcoxon signed-rank p that ``ahead`` beats ``behind`` pair by pair.

    Args:
        ahead, behind: ``(n,)`` matched values: entry ``i`` of both is seed ``i``.
        higher_is_better: rewards (True) or regrets (False).
        two_sided: test that the pairs differ in either direction instead (its smallest
            p is ``2^(1-n)``: 0.25 for 3 pairs, 0.002 for 10).

    Pairs where either value is not finite (a failed seed) are left out, and so are
    zero differences (scipy's ``zero_method="wilcox"``). The exact null distribution is
    used for fewer than 50 pairs without ties. NaN when no pair has a non-zero
    difference.
    """
    a = np.asarray(ahead, dtype=float)
    b = np.asarray(behind, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be two (n,) arrays, got {a.shape} and {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b)
    diff = (a - b)[keep] if higher_is_better else (b - a)[keep]
    if not np.any(diff != 0):
        return float("nan")
    alternative = "two-sided" if two_sided else "greater"
    from scipy.stats import wilcoxon  # on first use, as mannwhitneyu

    return float(wilcoxon(diff, alternative=alternative).pvalue)


def holm_adjust(p_values: np.ndarray) -> np.ndarray:
    """Holm's step-down adjusted p-values of one family of tests.

    With the ``m`` finite p sorted ascending, ``p_(i)`` becomes
    ``max_{j <= i} min(1, (m - j + 1) p_(j))``; rejecting where the adjusted p is below
    ``alpha`` keeps the family-wise error rate at ``alpha`` (Holm 1979). NaN entries stay
    NaN and do not count in ``m``.

    Args:
        p_values: ``(m,)`` raw p-values, in any order.

    Returns:
        ``(m,)`` adjusted p-values, in the input's order.
    """
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    m = order.size
    scaled = (m - np.arange(m)) * p[order]
    out[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return out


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
