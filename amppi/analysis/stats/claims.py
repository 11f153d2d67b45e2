"""The paper's section 5.4 claims, each tested as "``ahead`` is ahead of ``behind``"."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from amppi.analysis.stats.bootstrap import DEFAULT_LEVEL, percentile_interval
from amppi.analysis.stats.ranking import CellStats, compare
from amppi.analysis.stats.significance import DEFAULT_ALPHA, holm_adjust

__all__ = [
    "PAPER_BEHIND",
    "PAPER_BORE",
    "PAPER_GP",
    "PAPER_LARGEST_GAP_SYSTEM",
    "Claim",
    "adjust_family",
    "claim",
    "largest_gap",
    "paper_claims",
]

#: The paper's BORE methods (section 5.4: ahead of GP-BO).
PAPER_BORE = ("bore-mlp", "bore-rf")
#: The paper's GP-BO methods.
PAPER_GP = ("gp-homo", "gp-hetero")
#: The methods the paper finds behind the model-based ones.
PAPER_BEHIND = ("tpe", "cmaes")
#: The system where the paper reports BORE's largest gap over GP-BO.
PAPER_LARGEST_GAP_SYSTEM = "panda_reach"


@dataclass(frozen=True)
class Claim:
    """ "``ahead`` is ahead of ``behind`` on ``system``", tested on one metric.

    Attributes:
        difference, low, high: mean(ahead) - mean(behind) (for regrets: behind - ahead,
            so positive always means ``ahead`` is ahead) with its bootstrap interval.
        relative, rel_low, rel_high: the difference over ``|mean(behind)|``, to set
            systems of different reward scales side by side.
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
    low, high = percentile_interval(diff_draws, level)
    rel_low, rel_high = percentile_interval(rel_draws, level)
    difference = sign * (a.mean - b.mean)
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
        low=float(low),
        high=float(high),
        relative=difference / abs(b.mean) if b.mean else float("nan"),
        rel_low=float(rel_low),
        rel_high=float(rel_high),
        paired=paired,
        p=p,
        p_reversed=p_reversed,
        p_adjusted=p,
        p_reversed_adjusted=p_reversed,
        verdict=_verdict(float(low), float(high), p, p_reversed, alpha),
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
    CMA-ES behind both BORE variants (a reading of Figure 3; the text says only
    that TPE gets stuck): each BORE ahead of ``tpe`` and ``cmaes``. The end point is
    Table 2's comparison, the area under the curve the paper's "converges quite faster".

    Each system's claims are one family (2 x 4 pairs x 2 metrics = 16 with every method
    present), Holm-corrected (:func:`adjust_family`); the verdicts use the adjusted p.
    """
    out = []
    for system, rows in stats.items():
        present = {s.method for s in rows}
        family = [
            claim(stats, system, ahead, behind, m, alpha=alpha, level=level)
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
