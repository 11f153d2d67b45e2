"""Final choices (``experiments.final_choice``'s re-evaluated points): the best against each.

Per (system, choice) of the rows (``best_observed``, ``model_ranked``, ...), the method
with the highest mean re-evaluated return ``g_fresh`` over its seeds is the best; every
other method is one comparison "the best is ahead of it": a one-sided paired Wilcoxon
signed-rank test over the seeds both hold (a seed's choices of two methods are re-evaluated
on the same fresh episodes), the difference's paired-bootstrap interval, and Holm's
correction over the (system, choice)'s comparisons, one family.
"""

from __future__ import annotations

import math
from collections import defaultdict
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
from amppi.analysis.stats.significance import DEFAULT_ALPHA, holm_adjust, paired_test_p

__all__ = ["ChoiceComparison", "final_choice_comparisons", "final_choice_table"]


@dataclass(frozen=True)
class ChoiceComparison:
    """One method's final choices against the best method's, on one (system, choice).

    Attributes:
        mean: the method's mean ``g_fresh`` over its seeds (the best's own row has
            ``best == method`` and NaN for the rest).
        seeds: how many seeds the method holds; ``pairs`` how many it shares with the best.
        difference, low, high: mean over the shared seeds of best - method, with its
            paired-bootstrap interval (positive: the best is ahead).
        p: one-sided paired p that the best is ahead; ``p_adjusted`` after Holm over the
            (system, choice)'s comparisons.
        verdict: ``"behind the best"`` when ``p_adjusted < alpha`` and ``low > 0``, else
            ``"not shown"`` (``""`` for the best itself).
    """

    system: str
    choice: str
    best: str
    method: str
    mean: float
    seeds: int
    pairs: int
    difference: float
    low: float
    high: float
    p: float
    p_adjusted: float
    verdict: str


def final_choice_comparisons(
    rows: Sequence[dict],
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    level: float = DEFAULT_LEVEL,
    alpha: float = DEFAULT_ALPHA,
) -> list[ChoiceComparison]:
    """Every (system, choice)'s best method against each other, Holm-corrected per family.

    Args:
        rows: ``final_choice.csv`` rows: ``system``, ``method``, ``seed``, ``g_fresh``
            and ``choice`` (missing or empty: ``"best_observed"``); higher is better.
        resamples, seed: the paired bootstrap, its generator seeded by ``(seed, system,
            choice, best, method)``.
        level: the interval's coverage.
        alpha: the level of the Holm-adjusted test for the verdict.

    Returns:
        Per (system, choice), sorted by system then choice, the best first, then the
        others by mean ``g_fresh``, best first (ties by name).

    Raises:
        ValueError: a (system, choice, method, seed) appears twice.
    """
    cells: dict[tuple[str, str, str], dict[int, float]] = defaultdict(dict)
    for r in rows:
        key = (r["system"], r.get("choice") or "best_observed", r["method"])
        s = int(r["seed"])
        if s in cells[key]:
            raise ValueError(f"final choice {key} seed {s} appears twice")
        cells[key][s] = float(r["g_fresh"])
    out = []
    for system, choice in sorted({(s, c) for s, c, _ in cells}):
        family = {m: cells[(s, c, m)] for s, c, m in cells if (s, c) == (system, choice)}
        means = {m: float(np.mean(list(v.values()))) for m, v in family.items()}
        order = sorted(family, key=lambda m: (-means[m], m))
        best = family[order[0]]
        nan = float("nan")
        found = [
            ChoiceComparison(
                system=system,
                choice=choice,
                best=order[0],
                method=order[0],
                mean=means[order[0]],
                seeds=len(best),
                pairs=len(best),
                difference=nan,
                low=nan,
                high=nan,
                p=nan,
                p_adjusted=nan,
                verdict="",
            )
        ]
        for m in order[1:]:
            common = sorted(set(best) & set(family[m]))
            a = np.array([best[s] for s in common])
            b = np.array([family[m][s] for s in common])
            rng = cell_rng(seed, system, choice, order[0], m, "final-paired")
            draws_a, draws_b = paired_bootstrap_means(rng, a, b, resamples)
            low, high = percentile_interval(draws_a - draws_b, level)
            found.append(
                ChoiceComparison(
                    system=system,
                    choice=choice,
                    best=order[0],
                    method=m,
                    mean=means[m],
                    seeds=len(family[m]),
                    pairs=len(common),
                    difference=float((a - b).mean()) if common else nan,
                    low=float(low),
                    high=float(high),
                    p=paired_test_p(a, b) if common else nan,
                    p_adjusted=nan,
                    verdict="",
                )
            )
        adjusted = holm_adjust(np.array([c.p for c in found[1:]]))
        out.append(found[0])
        for c, pa in zip(found[1:], adjusted, strict=True):
            verdict = "behind the best" if pa < alpha and c.low > 0 else "not shown"
            out.append(replace(c, p_adjusted=float(pa), verdict=verdict))
    return out


def _fmt(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:.1f}"


def _fmt_p(p: float) -> str:
    return "—" if not math.isfinite(p) else f"{p:.2g}"


def final_choice_table(
    comparisons: Sequence[ChoiceComparison], level: float = DEFAULT_LEVEL
) -> str:
    """A markdown table of :func:`final_choice_comparisons`, one row per method.

    Columns: system, choice, method (the best in bold), seeds, mean ``g_fresh``, best -
    method over the shared seeds [interval], the raw one-sided paired p, the Holm p, the
    verdict.
    """
    pct = f"{100 * level:g} %"
    header = [
        "system",
        "choice",
        "method",
        "seeds",
        "re-evaluated mean",
        f"best - method [{pct} CI]",
        "p best ahead (paired)",
        "Holm p",
        "verdict",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in comparisons:
        is_best = c.method == c.best
        name = f"**{c.method}** (best)" if is_best else c.method
        seeds = f"{c.seeds}" if c.pairs == c.seeds else f"{c.seeds} ({c.pairs} paired)"
        interval = "—" if is_best else f"{_fmt(c.difference)} [{_fmt(c.low)}, {_fmt(c.high)}]"
        lines.append(
            f"| {c.system} | {c.choice} | {name} | {seeds} | {_fmt(c.mean)} | {interval} | "
            f"{_fmt_p(c.p)} | {_fmt_p(c.p_adjusted)} | {c.verdict or '—'} |"
        )
    return "\n".join(lines)
