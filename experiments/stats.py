"""Figure 3's metric with bootstrap intervals, rank tests and the paper's section 5.4 claims.

The metric is the paper's *averaged cumulative reward* (section 5.4): per seed,
``avg_t' = (1/t') sum_{i <= t'} g_i`` for ``t' = 1..n``. Per (system, method) this
module gives the per-seed curves ``(seeds, iterations)``, a bootstrap band of the
across-seed mean curve (Figure 3), and two scalars per seed (Table 2): the *end point*
``avg_n`` and the *area under the curve*, the mean of ``avg_t'`` over ``t'`` (so it is on
the reward's scale; it rewards converging early, the paper's "converges quite faster").

Intervals are percentile bootstraps over seeds: seeds are drawn with replacement,
independently per (system, method), from a generator seeded by ``(seed, system,
method, what)``, so a cell's interval does not change when other cells are added.
The percentile bootstrap under-covers with few seeds (with 3 seeds there are only 10
distinct resamples); read its intervals beside the seed count and the rank test.

Rank tests are one-sided Mann-Whitney U tests (:func:`scipy.stats.mannwhitneyu`) of the
seeds' values: they use ranks only, so a single wild seed does not decide them. The
smallest one-sided p-value they can give is ``1 / C(n + m, n)`` (:func:`min_attainable_p`):
0.05 for 3 seeds against 3, so **no 3-seed comparison can reach p < 0.05**, however
far apart the methods are; with 10 seeds against 10 it is 5.4e-6.

With several candidates per iteration (``--batch q``, one row per evaluation) the
curve at iteration ``t'`` is the running mean over *every evaluation* up to and
including iteration ``t'`` (:attr:`Cell.curves`); :attr:`Cell.evaluation_curves` is the
same running mean at every evaluation. With one candidate per iteration the two are
the same curve, the paper's.

Rewards are maximised: higher is better unless ``higher_is_better=False`` (regrets).

    python -m experiments.stats results/pendulum results/panda_reach --out results/stats.md
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
import warnings
import zlib
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu

__all__ = [
    "AGAINST",
    "Cell",
    "CellStats",
    "Claim",
    "Summary",
    "areas",
    "averaged_cumulative_reward",
    "bootstrap_interval",
    "bootstrap_means",
    "claim",
    "claims_table",
    "end_points",
    "largest_gap",
    "markdown_table",
    "mean_curve_interval",
    "min_attainable_p",
    "paper_claims",
    "probability_ahead",
    "rank_against_best",
    "rank_test_p",
    "report",
    "seed_curves",
]

DEFAULT_RESAMPLES = 2000
DEFAULT_LEVEL = 0.95
DEFAULT_ALPHA = 0.05
PAPER_BORE = ("bore-mlp", "bore-rf")
PAPER_GP = ("gp-homo", "gp-hetero")
PAPER_BEHIND = ("tpe", "cmaes")
PAPER_LARGEST_GAP_SYSTEM = "panda_reach"
AGAINST = ("iteration", "evaluation")  # Figure 3's x axis


def averaged_cumulative_reward(g: np.ndarray) -> np.ndarray:
    """``(1/t') sum_{i <= t'} g_i`` for ``t' = 1..n`` along the last axis (section 5.4).

    Failed (non-finite) evaluations are left out of both the sum and the count, as
    :func:`experiments.plots.averaged_cumulative_reward` does; the curve is NaN until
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
    """Group results rows (:func:`experiments.results.read_results`) into cells.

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


def _rng(seed: int, *names: str) -> np.random.Generator:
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


def _interval(draws: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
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
    return _interval(bootstrap_means(rng, values, resamples), level)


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
    if against not in AGAINST:
        raise ValueError(f"against must be one of {', '.join(AGAINST)}, got {against!r}")
    curves = cell.curves if against == "iteration" else cell.evaluation_curves
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(curves, axis=0)
    rng = _rng(seed, cell.system, cell.method, "curve")
    low, high = bootstrap_interval(rng, curves, resamples, level)
    return mean, low, high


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


@dataclass(frozen=True)
class Summary:
    """Mean, sample std (ddof 1) and bootstrap interval of one metric over seeds.

    Attributes:
        values: ``(n,)`` the finite per-seed values the summary is of.
        failed: seeds whose value is not finite (every ``g`` failed); left out.
        draws: ``(R,)`` the bootstrap means (for comparisons).
    """

    values: np.ndarray
    failed: int
    mean: float
    std: float
    low: float
    high: float
    draws: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        return int(self.values.size)


def _summarise(
    rng: np.random.Generator, values: np.ndarray, resamples: int, level: float
) -> Summary:
    finite = values[np.isfinite(values)]
    draws = bootstrap_means(rng, finite, resamples)
    low, high = _interval(draws, level)
    n = finite.size
    return Summary(
        values=finite,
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
    of this method's (NaN for the best itself); ``p_beats_best``: the bootstrap
    probability that this method's mean end point beats the best's.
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
            _rng(seed, cell.system, cell.method, "end"), end_points(curves), resamples, level
        ),
        auc=_summarise(
            _rng(seed, cell.system, cell.method, "auc"), areas(curves), resamples, level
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
    end points and on areas, and the bootstrap probability that its mean end point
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
                    p_end=rank_test_p(best.end.values, s.end.values, higher_is_better),
                    p_auc=rank_test_p(best.auc.values, s.auc.values, higher_is_better),
                    p_beats_best=probability_ahead(s.end.draws, best.end.draws, higher_is_better),
                )
            )
        out[system] = rows
    return out


def _fmt(x: float) -> str:
    """Four significant digits, never in scientific notation (``-7152``, ``-3.443``)."""
    if not math.isfinite(x):
        return "nan"
    digits = 0 if x == 0 else max(0, 3 - math.floor(math.log10(abs(x))))
    return f"{x:.{digits}f}"


def _fmt_p(p: float) -> str:
    return "—" if math.isnan(p) else f"{p:.2g}"


def _with_interval(s: Summary) -> str:
    return f"{_fmt(s.mean)} [{_fmt(s.low)}, {_fmt(s.high)}]"


def markdown_table(ranked: dict[str, list[CellStats]], level: float = DEFAULT_LEVEL) -> str:
    """The rank table: one row per (system, method), by system, best end point first.

    Columns: system, method (the best in bold), seeds (and failed ones), end point
    mean [interval], AUC mean [interval], p vs best (end), p vs best (AUC), P(beats best).
    """
    pct = f"{100 * level:g} %"
    header = [
        "system",
        "method",
        "seeds",
        f"end point mean [{pct} CI]",
        f"AUC mean [{pct} CI]",
        "p vs best (end)",
        "p vs best (AUC)",
        "P(beats best)",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for system, rows in ranked.items():
        for s in rows:
            seeds = f"{s.seeds}" + (f" ({s.end.failed} failed)" if s.end.failed else "")
            beats = "—" if s.best or math.isnan(s.p_beats_best) else f"{s.p_beats_best:.2f}"
            lines.append(
                "| "
                + " | ".join(
                    [
                        system,
                        f"**{s.method}** (best)" if s.best else s.method,
                        seeds,
                        _with_interval(s.end),
                        _with_interval(s.auc),
                        _fmt_p(s.p_end),
                        _fmt_p(s.p_auc),
                        beats,
                    ]
                )
                + " |"
            )
    return "\n".join(lines)


@dataclass(frozen=True)
class Claim:
    """ "``ahead`` is ahead of ``behind`` on ``system``", tested on one metric.

    Attributes:
        difference, low, high: mean(ahead) - mean(behind) (for regrets: behind - ahead,
            so positive always means ``ahead`` is ahead) with its bootstrap interval.
        relative, rel_low, rel_high: the difference over ``|mean(behind)|``, to set
            systems of different reward scales side by side.
        p: one-sided rank-test p that ``ahead`` is ahead; ``p_reversed`` the other way.
        verdict: ``"holds"`` when the interval lies above 0 and ``p < alpha``,
            ``"reversed"`` when it lies below 0 and ``p_reversed < alpha``, else
            ``"not shown"`` (with 3 seeds a side it can never hold: p >= 0.05).
    """

    system: str
    ahead: str
    behind: str
    metric: str
    n_ahead: int
    n_behind: int
    difference: float
    low: float
    high: float
    relative: float
    rel_low: float
    rel_high: float
    p: float
    p_reversed: float
    verdict: str


def claim(
    stats: dict[str, list[CellStats]],
    system: str,
    ahead: str,
    behind: str,
    metric: str = "end",
    higher_is_better: bool = True,
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
) -> Claim:
    """Check "``ahead`` is ahead of ``behind`` on ``system``" on ``metric`` (end | auc).

    Args:
        stats: :func:`rank_against_best`'s output (its bootstrap draws are reused, so the
            difference's interval is consistent with the table's).
        system, ahead, behind: names as in the results.
        metric: ``"end"`` (Figure 3's end point) or ``"auc"`` (area under its curve).
        higher_is_better: rewards (True) or regrets (False).
        alpha: the rank test's level for the verdict.
        level: the interval's coverage.

    Raises:
        KeyError: ``system``, ``ahead`` or ``behind`` is not in ``stats``.
    """
    if metric not in ("end", "auc"):
        raise ValueError(f"metric must be 'end' or 'auc', got {metric!r}")
    by_method = {s.method: getattr(s, metric) for s in stats[system]}
    a, b = by_method[ahead], by_method[behind]
    sign = 1.0 if higher_is_better else -1.0
    diff_draws = sign * (a.draws - b.draws)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel_draws = diff_draws / np.abs(b.draws)
    low, high = _interval(diff_draws, level)
    rel_low, rel_high = _interval(rel_draws, level)
    difference = sign * (a.mean - b.mean)
    p = rank_test_p(a.values, b.values, higher_is_better)
    p_reversed = rank_test_p(b.values, a.values, higher_is_better)
    if low > 0 and p < alpha:
        verdict = "holds"
    elif high < 0 and p_reversed < alpha:
        verdict = "reversed"
    else:
        verdict = "not shown"
    return Claim(
        system=system,
        ahead=ahead,
        behind=behind,
        metric=metric,
        n_ahead=a.n,
        n_behind=b.n,
        difference=difference,
        low=float(low),
        high=float(high),
        relative=difference / abs(b.mean) if b.mean else float("nan"),
        rel_low=float(rel_low),
        rel_high=float(rel_high),
        p=p,
        p_reversed=p_reversed,
        verdict=verdict,
    )


def paper_claims(
    stats: dict[str, list[CellStats]],
    metrics: Sequence[str] = ("end", "auc"),
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
) -> list[Claim]:
    """The pairwise claims of the paper's section 5.4, on every system holding both methods.

    "Both BO versions are being outperformed by BORE-MLP and BORE-RF": each of
    ``bore-mlp``, ``bore-rf`` ahead of each of ``gp-homo``, ``gp-hetero``; and TPE and
    CMA-ES behind both BORE variants (issue 16's reading of Figure 3; the text says only
    that TPE gets stuck): each BORE ahead of ``tpe`` and ``cmaes``. The end point is
    Table 2's comparison, the area under the curve the paper's "converges quite faster".
    """
    out = []
    for system, rows in stats.items():
        present = {s.method for s in rows}
        for ahead in PAPER_BORE:
            for behind in (*PAPER_GP, *PAPER_BEHIND):
                if {ahead, behind} <= present:
                    out.extend(
                        claim(stats, system, ahead, behind, m, alpha=alpha, level=level)
                        for m in metrics
                    )
    return out


def largest_gap(
    claims: Sequence[Claim], system: str = PAPER_LARGEST_GAP_SYSTEM
) -> list[tuple[str, str, str, str]]:
    """ "In the PANDA environment, the difference is higher": BORE's gap over GP-BO.

    The gap is compared as the *relative* difference (over ``|mean(behind)|``), since the
    systems' rewards have different scales. Per (ahead, behind, metric) among the
    BORE-over-GP claims: ``"holds"`` when BORE's lead on ``system`` holds (:func:`claim`)
    and its interval lies above every other system's, ``"reversed: larger on <systems>"``
    when it lies below those systems', else ``"not shown"``.

    Returns:
        ``(ahead, behind, metric, verdict)`` for every pair ``system`` and at least one
        other system hold.
    """
    out = []
    for c in claims:
        if c.system != system or c.ahead not in PAPER_BORE or c.behind not in PAPER_GP:
            continue
        others = [
            o
            for o in claims
            if o.system != system and (o.ahead, o.behind, o.metric) == (c.ahead, c.behind, c.metric)
        ]
        if not others:
            continue
        larger = sorted(o.system for o in others if c.rel_high < o.rel_low)
        if c.verdict == "holds" and all(c.rel_low > o.rel_high for o in others):
            verdict = "holds"
        elif larger:
            verdict = f"reversed: larger on {', '.join(larger)}"
        else:
            verdict = "not shown"
        out.append((c.ahead, c.behind, c.metric, verdict))
    return out


def claims_table(
    claims: Sequence[Claim], level: float = DEFAULT_LEVEL, alpha: float = DEFAULT_ALPHA
) -> str:
    """A markdown table of claims: difference and relative difference with intervals.

    A claim not shown where the seed counts cannot reach ``p < alpha`` says so.
    """
    pct = f"{100 * level:g} %"
    header = [
        "system",
        "claim",
        "metric",
        "seeds",
        f"difference [{pct} CI]",
        f"relative [{pct} CI]",
        "rank test p",
        "verdict",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in claims:
        verdict = c.verdict
        if verdict == "not shown" and min_attainable_p(c.n_ahead, c.n_behind) >= alpha:
            verdict += f" (p < {alpha:g} is out of reach of {c.n_ahead} vs {c.n_behind} seeds)"
        lines.append(
            f"| {c.system} | {c.ahead} ahead of {c.behind} | {c.metric} | "
            f"{c.n_ahead} vs {c.n_behind} | "
            f"{_fmt(c.difference)} [{_fmt(c.low)}, {_fmt(c.high)}] | "
            f"{c.relative:+.1%} [{c.rel_low:+.1%}, {c.rel_high:+.1%}] | "
            f"{_fmt_p(c.p)} | {verdict} |"
        )
    return "\n".join(lines)


def report(
    rows: Sequence[dict],
    sources: Sequence[str] = (),
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    level: float = DEFAULT_LEVEL,
    alpha: float = DEFAULT_ALPHA,
) -> str:
    """The whole markdown report: the rank table, the claims and what they rest on."""
    cells = seed_curves(rows)
    stats = rank_against_best(cells, resamples=resamples, seed=seed, level=level)
    claims = paper_claims(stats, alpha=alpha, level=level)
    batches = sorted({c.batch for c in cells.values()} - {1})
    gaps = largest_gap(claims)
    seed_counts = sorted({s.end.n for rows_ in stats.values() for s in rows_})
    floors = ", ".join(f"{n} vs {n} seeds: {min_attainable_p(n, n):.2g}" for n in seed_counts)
    lines = [
        "# Figure 3's end point and area under the curve, with intervals and rank tests",
        "",
        *(f"- source: {s}" for s in sources),
        f"- {len(rows)} rows; percentile bootstrap over seeds, {resamples} resamples, "
        f"seed {seed}; {100 * level:g} % intervals; higher reward is better.",
        "- End point: the averaged cumulative reward `(1/n) sum_i g_i` at the last "
        "iteration; AUC: its mean over iterations (section 5.4). Failed g are left out "
        "of the running mean.",
        *(
            [
                f"- Several candidates per iteration (q = {', '.join(map(str, batches))}): "
                "the running mean at an iteration is over every evaluation up to and "
                "including it."
            ]
            if batches
            else []
        ),
        "- p vs best: one-sided Mann-Whitney U p that the best method's seeds are ahead. "
        f"The smallest p a comparison can reach: {floors}; "
        "3 seeds against 3 cannot reach p < 0.05.",
        "",
        markdown_table(stats, level),
        "",
        "## The paper's section 5.4 claims",
        "",
        f"A claim holds when the difference's interval lies above 0 and p < {alpha:g}; "
        "reversed when it lies below 0 and the opposite test has p < "
        f"{alpha:g}; otherwise it is not shown by these seeds.",
        "",
        claims_table(claims, level, alpha) if claims else "(no system holds both sides of a claim)",
        "",
        f"## The largest gap on {PAPER_LARGEST_GAP_SYSTEM}",
        "",
        "BORE's relative difference over GP-BO on the Panda against every other system's "
        "(holds: BORE's lead on the Panda holds and its interval lies above all others').",
        "",
    ]
    if gaps:
        lines += ["| claim | metric | verdict |", "|---|---|---|"]
        lines += [f"| {a} ahead of {b} | {m} | {v} |" for a, b, m, v in gaps]
    else:
        lines.append(f"(needs {PAPER_LARGEST_GAP_SYSTEM} and another system with both sides)")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    from experiments import results

    parser = argparse.ArgumentParser(
        prog="python -m experiments.stats", description=__doc__.split("\n")[0]
    )
    parser.add_argument("sweeps", nargs="+", type=Path, help="sweep folders with results.csv")
    parser.add_argument("--out", type=Path, required=True, help="the markdown file to write")
    parser.add_argument("--resamples", type=int, default=DEFAULT_RESAMPLES)
    parser.add_argument("--seed", type=int, default=0, help="the bootstrap's seed")
    parser.add_argument("--level", type=float, default=DEFAULT_LEVEL, help="interval coverage")
    parser.add_argument("--alpha", type=float, default=DEFAULT_ALPHA, help="rank test level")
    args = parser.parse_args(argv)
    rows, sources = [], []
    try:
        for folder in args.sweeps:
            path = folder / "results.csv"
            part = results.read_results(path)
            digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
            sources.append(f"`{path}` ({len(part)} rows, sha256 {digest})")
            rows.extend(part)
        text = report(rows, sources, args.resamples, args.seed, args.level, args.alpha)
    except (results.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    results.write_atomic(args.out, text)
    print(f"{len(rows)} rows; statistics in {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
