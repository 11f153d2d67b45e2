"""The paper's section 5.4 claims: "``ahead`` is ahead of ``behind``", and "these two perform
similarly" (a two-sided test)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from amppi.analysis.stats.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    cell_rng,
    paired_bootstrap_means,
    percentile_interval,
)
from amppi.analysis.stats.ranking import CellStats, Summary, compare, matched
from amppi.analysis.stats.significance import DEFAULT_ALPHA, holm_adjust

__all__ = [
    "PAPER_BEHIND",
    "PAPER_BORE",
    "PAPER_GP",
    "PAPER_LARGEST_GAP_SYSTEM",
    "PAPER_SIMILAR",
    "PAPER_SIMILAR_SYSTEM",
    "Claim",
    "Similarity",
    "adjust_family",
    "claim",
    "difference_interval",
    "largest_gap",
    "paper_claims",
    "similar",
    "similar_claims",
]

#: The paper's BORE methods (section 5.4: ahead of GP-BO).
PAPER_BORE = ("bore-mlp", "bore-rf")
#: The paper's GP-BO methods.
PAPER_GP = ("gp-homo", "gp-hetero")
#: The methods the paper finds behind the model-based ones.
PAPER_BEHIND = ("tpe", "cmaes")
#: The system where the paper reports BORE's largest gap over GP-BO.
PAPER_LARGEST_GAP_SYSTEM = "panda_reach"
#: "BO homo and BO hetero perform similarly" (section 5.4, on the pendulum): the paper's
#: pair first, then the same pair of this project's MAP variants.
PAPER_SIMILAR = (("gp-homo", "gp-hetero"), ("gp-homo-map", "gp-hetero-map"))
#: The system the paper says it of.
PAPER_SIMILAR_SYSTEM = "pendulum"


@dataclass(frozen=True)
class Claim:
    """ "``ahead`` is ahead of ``behind`` on ``system``", tested on one metric.

    Attributes:
        difference, low, high: mean(ahead) - mean(behind) (for regrets: behind - ahead,
            so positive always means ``ahead`` is ahead) with its bootstrap interval.
            Paired: the mean seed-by-seed difference over the seeds both hold, its
            interval from resampling those seeds (the same indices for both methods,
            :func:`~amppi.analysis.stats.bootstrap.paired_bootstrap_means`); unpaired:
            the difference of the two means, from independent resamples of each.
        relative, rel_low, rel_high: the difference over ``|mean(behind)|`` (over the
            same seeds and resamples), to set systems of different reward scales side
            by side.
        paired: whether the rank test paired the seeds (Wilcoxon signed-rank) or not
            (Mann-Whitney U); see :func:`~amppi.analysis.stats.ranking.compare`.
        p: one-sided rank-test p that ``ahead`` is ahead; ``p_reversed`` the other way.
        p_adjusted, p_reversed_adjusted: the same after Holm's correction over the
            claim's family (:func:`adjust_family`); equal to the raw p for a claim
            tested alone.
        verdict: ``"holds"`` when the interval lies above 0 and ``p_adjusted < alpha``,
            ``"reversed"`` when it lies below 0 and ``p_reversed_adjusted < alpha``, else
            ``"not shown"`` (with 3 paired seeds it can never hold: p >= 0.125).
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
    paired: bool
    p: float
    p_reversed: float
    p_adjusted: float
    p_reversed_adjusted: float
    verdict: str

    @property
    def other_leads(self) -> bool:
        """Whether the evidence points the other way: ``behind`` is ahead.

        True for a ``"reversed"`` verdict, and for a claim not shown whose difference
        is below 0; such a claim is read by its reversed test (``p_reversed``,
        ``p_reversed_adjusted``).
        """
        return self.verdict == "reversed" or (self.verdict != "holds" and self.difference < 0)


def difference_interval(
    a: Summary,
    b: Summary,
    rng: np.random.Generator,
    higher_is_better: bool = True,
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
) -> tuple[bool, tuple[float, float, float], tuple[float, float, float]]:
    """The difference ``a - b`` of two summaries' means, with its bootstrap interval.

    Where the two share seeds (a sweep's matched pairs), the difference is the mean of
    the seed-by-seed differences over those seeds, resampled pair by pair from ``rng``
    (:func:`~amppi.analysis.stats.bootstrap.paired_bootstrap_means`), the interval
    that goes with the paired rank test; else the difference of the two means, from
    their own independent draws (:attr:`Summary.draws`), and ``rng`` is not used.

    Args:
        a, b: one metric of two methods (:class:`~amppi.analysis.stats.ranking.Summary`).
        rng: the generator of the paired resamples.
        higher_is_better: rewards (True); for regrets the sign is flipped (``b - a``),
            so positive always means ``a`` is ahead.
        resamples: paired bootstrap resamples.
        level: the interval's coverage.

    Returns:
        ``(paired, (difference, low, high), (relative, rel_low, rel_high))``: the
        relative one is over ``|mean(b)|`` of the same seeds (and resamples).
    """
    sign = 1.0 if higher_is_better else -1.0
    first, second = matched(a, b)
    paired = bool(first.size)
    if paired:
        draws_a, draws_b = paired_bootstrap_means(rng, first, second, resamples)
        mean_a, mean_b = float(first.mean()), float(second.mean())
    else:
        draws_a, draws_b = a.draws, b.draws
        mean_a, mean_b = a.mean, b.mean
    diff_draws = sign * (draws_a - draws_b)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel_draws = diff_draws / np.abs(draws_b)
    low, high = percentile_interval(diff_draws, level)
    rel_low, rel_high = percentile_interval(rel_draws, level)
    difference = sign * (mean_a - mean_b)
    relative = difference / abs(mean_b) if mean_b else float("nan")
    return (
        paired,
        (difference, float(low), float(high)),
        (relative, float(rel_low), float(rel_high)),
    )


def _verdict(low: float, high: float, p: float, p_reversed: float, alpha: float) -> str:
    if low > 0 and p < alpha:
        return "holds"
    if high < 0 and p_reversed < alpha:
        return "reversed"
    return "not shown"


def adjust_family(claims: Sequence[Claim], alpha: float = DEFAULT_ALPHA) -> list[Claim]:
    """Holm-adjust one family's p-values and redo the verdicts on the adjusted values.

    The "ahead" p-values are adjusted as one family and the "reversed" ones as another
    (each direction is its own set of one-sided hypotheses).
    """
    p = holm_adjust(np.array([c.p for c in claims]))
    p_rev = holm_adjust(np.array([c.p_reversed for c in claims]))
    return [
        replace(
            c,
            p_adjusted=float(pa),
            p_reversed_adjusted=float(pr),
            verdict=_verdict(c.low, c.high, float(pa), float(pr), alpha),
        )
        for c, pa, pr in zip(claims, p, p_rev, strict=True)
    ]


def claim(
    stats: dict[str, list[CellStats]],
    system: str,
    ahead: str,
    behind: str,
    metric: str = "end",
    higher_is_better: bool = True,
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> Claim:
    """Check "``ahead`` is ahead of ``behind`` on ``system``" on ``metric`` (end | auc).

    Args:
        stats: :func:`rank_against_best`'s output.
        system, ahead, behind: names as in the results.
        metric: ``"end"`` (Figure 3's end point) or ``"auc"`` (area under its curve).
        higher_is_better: rewards (True) or regrets (False).
        alpha: the rank test's level for the verdict.
        level: the interval's coverage.
        resamples, seed: the paired bootstrap of the difference
            (:func:`difference_interval`), its generator seeded by ``(seed, system,
            ahead, behind, metric)``; an unpaired claim reuses the table's draws.

    Raises:
        KeyError: ``system``, ``ahead`` or ``behind`` is not in ``stats``.
        ValueError: ``metric`` is neither ``"end"`` nor ``"auc"``.
    """
    if metric not in ("end", "auc"):
        raise ValueError(f"metric must be 'end' or 'auc', got {metric!r}")
    by_method = {s.method: getattr(s, metric) for s in stats[system]}
    a, b = by_method[ahead], by_method[behind]
    rng = cell_rng(seed, system, ahead, behind, metric, "paired")
    _, (difference, low, high), (relative, rel_low, rel_high) = difference_interval(
        a, b, rng, higher_is_better, resamples, level
    )
    p, paired = compare(a, b, higher_is_better)
    p_reversed, _ = compare(b, a, higher_is_better)
    return Claim(
        system=system,
        ahead=ahead,
        behind=behind,
        metric=metric,
        n_ahead=a.n,
        n_behind=b.n,
        difference=difference,
        low=low,
        high=high,
        relative=relative,
        rel_low=rel_low,
        rel_high=rel_high,
        paired=paired,
        p=p,
        p_reversed=p_reversed,
        p_adjusted=p,
        p_reversed_adjusted=p_reversed,
        verdict=_verdict(low, high, p, p_reversed, alpha),
    )


def paper_claims(
    stats: dict[str, list[CellStats]],
    metrics: Sequence[str] = ("end", "auc"),
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> list[Claim]:
    """The pairwise claims of the paper's section 5.4, on every system holding both methods.

    "Both BO versions are being outperformed by BORE-MLP and BORE-RF": each of
    ``bore-mlp``, ``bore-rf`` ahead of each of ``gp-homo``, ``gp-hetero``; and TPE and
    CMA-ES behind both BORE variants (a reading of Figure 3; the text says only
    that TPE gets stuck): each BORE ahead of ``tpe`` and ``cmaes``. The end point is
    Table 2's comparison, the area under the curve the paper's "converges quite faster".

    Each system's claims are one family (2 x 4 pairs x 2 metrics = 16 with every method
    present), Holm-corrected (:func:`adjust_family`); the verdicts use the adjusted p.
    ``resamples`` and ``seed``: each claim's paired bootstrap (:func:`claim`).
    """
    out = []
    for system, rows in stats.items():
        present = {s.method for s in rows}
        family = [
            claim(
                stats,
                system,
                ahead,
                behind,
                m,
                alpha=alpha,
                level=level,
                resamples=resamples,
                seed=seed,
            )
            for ahead in PAPER_BORE
            for behind in (*PAPER_GP, *PAPER_BEHIND)
            if {ahead, behind} <= present
            for m in metrics
        ]
        out.extend(adjust_family(family, alpha))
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


@dataclass(frozen=True)
class Similarity:
    """ "``first`` and ``second`` perform similarly on ``system``", tested two-sided on one metric.

    A rank test cannot show that two methods are alike; it can show that they differ.
    The claim is contradicted (``"differ: <method> ahead"``) when the two-sided p after
    Holm's correction is below ``alpha`` and the difference's interval excludes 0, and
    otherwise stands as ``"no difference shown"`` (consistent with the claim, not proof
    of it: read the interval's width).

    Attributes:
        difference, low, high: mean(first) - mean(second) (for regrets the other way
            round, so positive means ``first`` is ahead) with its interval, paired where
            the seeds are (:func:`difference_interval`).
        paired: Wilcoxon signed-rank over the seeds both hold, or Mann-Whitney U.
        p: the two-sided rank-test p; ``p_adjusted`` after Holm over the claim's family
            (:func:`similar_claims`).
    """

    system: str
    first: str
    second: str
    metric: str
    n_first: int
    n_second: int
    difference: float
    low: float
    high: float
    paired: bool
    p: float
    p_adjusted: float
    verdict: str


def _similar_verdict(s: Similarity, p: float, alpha: float) -> str:
    if p < alpha and (s.low > 0 or s.high < 0):
        return f"differ: {s.first if s.difference > 0 else s.second} ahead"
    return "no difference shown"


def similar(
    stats: dict[str, list[CellStats]],
    system: str,
    first: str,
    second: str,
    metric: str = "end",
    higher_is_better: bool = True,
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> Similarity:
    """Test "``first`` and ``second`` perform similarly on ``system``" on ``metric``, alone.

    Args:
        stats: :func:`rank_against_best`'s output.
        system, first, second: names as in the results.
        metric: ``"end"`` or ``"auc"``.
        higher_is_better: rewards (True) or regrets (False).
        alpha: the test's level for the verdict.
        level, resamples, seed: the difference's interval (:func:`difference_interval`),
            its generator seeded by ``(seed, system, first, second, metric)``.

    Raises:
        KeyError: ``system``, ``first`` or ``second`` is not in ``stats``.
        ValueError: ``metric`` is neither ``"end"`` nor ``"auc"``.
    """
    if metric not in ("end", "auc"):
        raise ValueError(f"metric must be 'end' or 'auc', got {metric!r}")
    by_method = {s.method: getattr(s, metric) for s in stats[system]}
    a, b = by_method[first], by_method[second]
    rng = cell_rng(seed, system, first, second, metric, "paired")
    _, (difference, low, high), _ = difference_interval(
        a, b, rng, higher_is_better, resamples, level
    )
    p, paired = compare(a, b, higher_is_better, two_sided=True)
    out = Similarity(
        system=system,
        first=first,
        second=second,
        metric=metric,
        n_first=a.n,
        n_second=b.n,
        difference=difference,
        low=low,
        high=high,
        paired=paired,
        p=p,
        p_adjusted=p,
        verdict="",
    )
    return replace(out, verdict=_similar_verdict(out, p, alpha))


def similar_claims(
    stats: dict[str, list[CellStats]],
    pairs: Sequence[tuple[str, str]] = PAPER_SIMILAR,
    metrics: Sequence[str] = ("end", "auc"),
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> list[Similarity]:
    """ "BO homo and BO hetero perform similarly", on every system holding both of a pair.

    The paper says it of the pendulum (:data:`PAPER_SIMILAR_SYSTEM`); it is tested
    wherever both methods ran. Each (system, pair) is one claim read on every metric:
    one family, Holm-corrected over its metrics (two with end and AUC); the verdicts use
    the adjusted p. Pairs are in ``pairs``' order (the paper's first), then by metric.
    """
    out = []
    for system, rows in stats.items():
        present = {s.method for s in rows}
        for first, second in pairs:
            if not {first, second} <= present:
                continue
            family = [
                similar(
                    stats,
                    system,
                    first,
                    second,
                    m,
                    alpha=alpha,
                    level=level,
                    resamples=resamples,
                    seed=seed,
                )
                for m in metrics
            ]
            adjusted = holm_adjust(np.array([c.p for c in family]))
            out.extend(
                replace(c, p_adjusted=float(pa), verdict=_similar_verdict(c, float(pa), alpha))
                for c, pa in zip(family, adjusted, strict=True)
            )
    return out
