"""The paper's section 5.4 claims, each tested as "``ahead`` is ahead of ``behind``"."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from experiments.stats.bootstrap import DEFAULT_LEVEL, percentile_interval
from experiments.stats.ranking import CellStats
from experiments.stats.significance import DEFAULT_ALPHA, rank_test_p

__all__ = [
    "PAPER_BEHIND",
    "PAPER_BORE",
    "PAPER_GP",
    "PAPER_LARGEST_GAP_SYSTEM",
    "Claim",
    "claim",
    "largest_gap",
    "paper_claims",
]

PAPER_BORE = ("bore-mlp", "bore-rf")
PAPER_GP = ("gp-homo", "gp-hetero")
PAPER_BEHIND = ("tpe", "cmaes")
PAPER_LARGEST_GAP_SYSTEM = "panda_reach"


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
    low, high = percentile_interval(diff_draws, level)
    rel_low, rel_high = percentile_interval(rel_draws, level)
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
    CMA-ES behind both BORE variants (a reading of Figure 3; the text says only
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
