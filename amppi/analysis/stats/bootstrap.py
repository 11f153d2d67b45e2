"""Percentile bootstrap over seeds: resampled means, intervals and Figure 3's band.

Seeds are drawn with replacement, independently per (system, method), from a
generator seeded by ``(seed, system, method, what)`` (:func:`cell_rng`), so a cell's
interval does not change when other cells are added. A difference between two methods
whose seeds are matched pairs is resampled pair by pair (:func:`paired_bootstrap_means`:
the same seed indices for both), the bootstrap that goes with a paired test. The
percentile bootstrap under-covers with few seeds (with 3 seeds there are only 10
distinct resamples); read its intervals beside the seed count and the rank test
(:mod:`amppi.analysis.stats.significance`).
"""

from __future__ import annotations

import warnings
import zlib

import numpy as np

from amppi.analysis.stats.curves import AGAINST, Cell
from amppi.checks import check_choice

__all__ = [
    "DEFAULT_LEVEL",
    "DEFAULT_RESAMPLES",
    "bootstrap_interval",
    "bootstrap_means",
    "cell_rng",
    "mean_curve_interval",
    "paired_bootstrap_means",
    "percentile_interval",
]

#: Bootstrap resamples of the seeds per interval.
DEFAULT_RESAMPLES = 2000
#: The intervals' coverage.
DEFAULT_LEVEL = 0.95


def cell_rng(seed: int, *names: str) -> np.random.Generator:
    """A generator for one cell and purpose, independent of which other cells exist."""
    return np.random.default_rng([seed, *(zlib.crc32(name.encode()) for name in names)])


def bootstrap_means(
    rng: np.random.Generator, values: np.ndarray, resamples: int = DEFAULT_RESAMPLES
) -> np.ndarray:
    """Means over axis 0 of ``values`` resampled with replacement (NaNs left out).

    Args:
        rng: the generator that draws the resampled indices.
        values: ``(S, ...)`` one entry per seed.
        resamples: how many bootstrap resamples ``R``.

    Returns:
        ``(R, ...)`` the resampled means (empty ``(0, ...)`` input gives NaNs).
    """
    values = np.asarray(values, dtype=float)
    if values.shape[0] == 0:
        return np.full((resamples, *values.shape[1:]), np.nan)
    draws = rng.integers(0, values.shape[0], (resamples, values.shape[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(values[draws], axis=1)


def paired_bootstrap_means(
    rng: np.random.Generator,
    first: np.ndarray,
    second: np.ndarray,
    resamples: int = DEFAULT_RESAMPLES,
) -> tuple[np.ndarray, np.ndarray]:
    """Means of two matched samples resampled with the same indices (pairs kept together).

    Args:
        rng: the generator that draws the resampled indices.
        first, second: ``(n,)`` matched values: entry ``i`` of both is seed ``i``.
        resamples: how many bootstrap resamples ``R``.

    Returns:
        ``(first_means, second_means)``, each ``(R,)``; draw ``r`` of both is over the
        same resampled seeds, so ``first_means - second_means`` is the bootstrap of the
        mean seed-by-seed difference (NaNs for ``n = 0``).

    Raises:
        ValueError: ``first`` and ``second`` are not two ``(n,)`` arrays.
    """
    a = np.asarray(first, dtype=float)
    b = np.asarray(second, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be two (n,) arrays, got {a.shape} and {b.shape}")
    if a.size == 0:
        return np.full(resamples, np.nan), np.full(resamples, np.nan)
    draws = rng.integers(0, a.size, (resamples, a.size))
    return a[draws].mean(axis=1), b[draws].mean(axis=1)


def percentile_interval(draws: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` percentiles of ``draws`` over axis 0 covering ``level`` (NaNs left out)."""
    tail = 50.0 * (1.0 - level)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        low, high = np.nanpercentile(draws, [tail, 100.0 - tail], axis=0)
    return low, high


def bootstrap_interval(
    rng: np.random.Generator,
    values: np.ndarray,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
) -> tuple[np.ndarray, np.ndarray]:
    """The percentile bootstrap interval of the mean over axis 0 of ``values``.

    Args:
        rng: the generator that draws the resampled indices.
        values: ``(S, ...)`` one entry per seed (NaNs left out of each mean).
        resamples: bootstrap resamples.
        level: the interval's coverage (0.95: the 2.5 and 97.5 percentiles).

    Returns:
        ``(low, high)``, each of shape ``values.shape[1:]``.
    """
    return percentile_interval(bootstrap_means(rng, values, resamples), level)


def mean_curve_interval(
    cell: Cell,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    level: float = DEFAULT_LEVEL,
    against: str = "iteration",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Figure 3's line and band: the across-seed mean curve and its bootstrap interval.

    Args:
        cell: one (system, method) (:func:`seed_curves`); its generator is seeded by
            ``(seed, system, method)``.
        resamples: bootstrap resamples over seeds.
        seed: the bootstrap's seed.
        level: the interval's coverage.
        against: ``"iteration"`` (:attr:`Cell.curves`) or ``"evaluation"``
            (:attr:`Cell.evaluation_curves`); the same with one evaluation per iteration.

    Returns:
        ``(mean, low, high)``, each ``(n,)`` (or ``(E,)``): the mean over seeds of the
        curves (NaN seeds left out, as ``np.nanmean``) and its pointwise percentile
        interval.
    """
    check_choice("against", against, AGAINST)
    curves = cell.curves if against == "iteration" else cell.evaluation_curves
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(curves, axis=0)
    rng = cell_rng(seed, cell.system, cell.method, "curve")
    low, high = bootstrap_interval(rng, curves, resamples, level)
    return mean, low, high
