"""Markdown of the statistics: the rank table, the claims table and the whole report."""

from __future__ import annotations

import math
from collections.abc import Sequence

from amppi.analysis.stats.bootstrap import DEFAULT_LEVEL, DEFAULT_RESAMPLES
from amppi.analysis.stats.boundary import DEFAULT_TOLERANCE, BoundaryShare, boundary_shares
from amppi.analysis.stats.claims import (
    PAPER_LARGEST_GAP_SYSTEM,
    PAPER_SIMILAR,
    PAPER_SIMILAR_SYSTEM,
    Claim,
    Similarity,
    largest_gap,
    paper_claims,
    similar_claims,
)
from amppi.analysis.stats.curves import seed_curves
from amppi.analysis.stats.final_choices import final_choice_comparisons, final_choice_table
from amppi.analysis.stats.ranking import CellStats, Summary, rank_against_best
from amppi.analysis.stats.significance import DEFAULT_ALPHA, min_attainable_p

__all__ = ["boundary_table", "claims_table", "markdown_table", "report", "similarity_table"]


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


def claims_table(
    claims: Sequence[Claim], level: float = DEFAULT_LEVEL, alpha: float = DEFAULT_ALPHA
) -> str:
    """A markdown table of claims: difference and relative difference with intervals.

    Both p-values are shown: the raw one-sided rank test's and the Holm-adjusted one the
    verdict uses. Where the other method leads (:attr:`Claim.other_leads`: a reversed
    verdict, or a claim not shown with a difference below 0), they are the reversed
    test's (``p_reversed``, ``p_reversed_adjusted``) and the test column says so
    (``paired, reversed: <behind> ahead``). A claim not shown where the seed counts
    cannot reach ``p < alpha`` says so.
    """
    pct = f"{100 * level:g} %"
    header = [
        "system",
        "claim",
        "metric",
        "seeds",
        f"difference [{pct} CI]",
        f"relative [{pct} CI]",
        "test",
        "p",
        "Holm p",
        "verdict",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in claims:
        verdict = c.verdict
        n = min(c.n_ahead, c.n_behind) if c.paired else c.n_ahead  # pairs, or one side
        floor = min_attainable_p(n, c.n_behind, paired=c.paired)
        if verdict == "not shown" and floor >= alpha:
            verdict += f" (p < {alpha:g} is out of reach of {c.n_ahead} vs {c.n_behind} seeds)"
        test = "paired" if c.paired else "unpaired"
        p, p_adjusted = c.p, c.p_adjusted
        if c.other_leads:
            test += f", reversed: {c.behind} ahead"
            p, p_adjusted = c.p_reversed, c.p_reversed_adjusted
        lines.append(
            f"| {c.system} | {c.ahead} ahead of {c.behind} | {c.metric} | "
            f"{c.n_ahead} vs {c.n_behind} | "
            f"{_fmt(c.difference)} [{_fmt(c.low)}, {_fmt(c.high)}] | "
            f"{c.relative:+.1%} [{c.rel_low:+.1%}, {c.rel_high:+.1%}] | "
            f"{test} | {_fmt_p(p)} | {_fmt_p(p_adjusted)} | {verdict} |"
        )
    return "\n".join(lines)


def similarity_table(
    rows: Sequence[Similarity], level: float = DEFAULT_LEVEL, alpha: float = DEFAULT_ALPHA
) -> str:
    """A markdown table of "these two perform similarly" claims, tested two-sided.

    The claim column names the pair and whose claim it is: the paper's
    (:data:`~amppi.analysis.stats.claims.PAPER_SIMILAR`'s first pair on
    :data:`~amppi.analysis.stats.claims.PAPER_SIMILAR_SYSTEM`), the paper's pair on
    another system, or this project's variants. Columns: the difference first - second
    with its interval, the test, the raw two-sided p, the Holm-adjusted one the verdict
    uses, and the verdict (a claim not contradicted where the seeds cannot reach
    ``p < alpha`` says so).
    """
    pct = f"{100 * level:g} %"
    header = [
        "system",
        "claim",
        "metric",
        "seeds",
        f"difference first - second [{pct} CI]",
        "test",
        "two-sided p",
        "Holm p",
        "verdict",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in rows:
        if (c.first, c.second) == PAPER_SIMILAR[0]:
            whose = "the paper's" if c.system == PAPER_SIMILAR_SYSTEM else "the paper's pair"
        else:
            whose = "variants"
        verdict = c.verdict
        n = min(c.n_first, c.n_second) if c.paired else c.n_first
        floor = min_attainable_p(n, c.n_second, paired=c.paired, two_sided=True)
        if verdict == "no difference shown" and floor >= alpha:
            verdict += f" (p < {alpha:g} is out of reach of {c.n_first} vs {c.n_second} seeds)"
        lines.append(
            f"| {c.system} | {c.first} and {c.second} perform similarly ({whose}) | "
            f"{c.metric} | {c.n_first} vs {c.n_second} | "
            f"{_fmt(c.difference)} [{_fmt(c.low)}, {_fmt(c.high)}] | "
            f"{'paired' if c.paired else 'unpaired'}, two-sided | "
            f"{_fmt_p(c.p)} | {_fmt_p(c.p_adjusted)} | {verdict} |"
        )
    return "\n".join(lines)


def boundary_table(shares: Sequence[BoundaryShare]) -> str:
    """Markdown tables of :func:`~amppi.analysis.stats.boundary.boundary_shares`, one per system.

    A cell reads ``low % / high %``: the share of the method's asks at the lower and at
    the upper bound of that dimension.
    """
    blocks = []
    for system in sorted({s.system for s in shares}):
        rows = [s for s in shares if s.system == system]
        dims = rows[0].dimensions
        lines = [
            f"| {system}: method | asks | " + " | ".join(dims) + " |",
            "|" + "---|" * (len(dims) + 2),
        ]
        for s in rows:
            cells = [
                f"{100 * lo:.0f} % / {100 * hi:.0f} %" for lo, hi in zip(s.low, s.high, strict=True)
            ]
            lines.append(f"| {s.method} | {s.asks} | " + " | ".join(cells) + " |")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def report(
    rows: Sequence[dict],
    sources: Sequence[str] = (),
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
    level: float = DEFAULT_LEVEL,
    alpha: float = DEFAULT_ALPHA,
    first_ask: int | None = None,
    final_choices: Sequence[dict] = (),
    final_sources: Sequence[str] = (),
) -> str:
    """The whole markdown report: the rank table, the claims and what they rest on.

    The claims, similarity and largest-gap sections appear only where the rows hold
    what they compare (a one-system run has none). ``first_ask``: the initial design's
    size (the manifest's ``num_initial``), for the boundary section; ``None`` leaves that
    section out. ``final_choices``: ``final_choice.csv`` rows (named by
    ``final_sources``), for the final-choice section
    (:func:`~amppi.analysis.stats.final_choices.final_choice_comparisons`); empty leaves
    it out.
    """
    cells = seed_curves(rows)
    stats = rank_against_best(cells, resamples=resamples, seed=seed, level=level)
    claims = paper_claims(stats, alpha=alpha, level=level, resamples=resamples, seed=seed)
    batches = sorted({c.batch for c in cells.values()} - {1})
    gaps = largest_gap(claims)
    similarities = similar_claims(stats, alpha=alpha, level=level, resamples=resamples, seed=seed)
    seed_counts = sorted({s.end.n for rows_ in stats.values() for s in rows_})
    floors = ", ".join(f"{n} seeds: {min_attainable_p(n, n, paired=True):.2g}" for n in seed_counts)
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
        "- p vs best: one-sided rank-test p that the best method's seeds are ahead, "
        "uncorrected (descriptive). Rank tests pair the methods seed by seed (Wilcoxon "
        "signed-rank), since a sweep evaluates every method's seed s under common random "
        "numbers; methods with no seed in common fall back to Mann-Whitney U. The smallest "
        f"paired p a comparison can reach: {floors}.",
        "",
        markdown_table(stats, level),
    ]
    if claims:  # a section only where some system holds both sides of a claim
        lines += [
            "",
            "## The paper's section 5.4 claims",
            "",
            "Each system's claims are one family, corrected by Holm's step-down method "
            f"(family-wise error rate {alpha:g}). A claim holds when the difference's interval "
            f"lies above 0 and its Holm-adjusted p < {alpha:g}; reversed when it lies below 0 "
            f"and the opposite test's adjusted p < {alpha:g}; otherwise it is not shown by "
            "these seeds. The difference's interval resamples the seeds both methods hold "
            "pair by pair (the same seeds for both), as the paired test pairs them. Where "
            "the other method leads (a reversed verdict, or a difference below 0), p and "
            "Holm p are the reversed one-sided test's, and the test column names the "
            "method ahead.",
            "",
            claims_table(claims, level, alpha),
        ]
    if similarities:  # needs both methods of a PAPER_SIMILAR pair
        lines += [
            "",
            '## "BO homo and BO hetero perform similarly"',
            "",
            f"The paper says it of the {PAPER_SIMILAR_SYSTEM} (section 5.4); tested wherever "
            "both ran, and for this project's MAP variants. Two-sided paired Wilcoxon "
            "signed-rank over the seeds both hold; each pair on one system is one claim, "
            "its end point and AUC one Holm family. The claim is contradicted (differ) "
            f"when the Holm-adjusted p < {alpha:g} and the paired difference's interval "
            "excludes 0; otherwise no difference is shown, which does not show them alike "
            "(read the interval).",
            "",
            similarity_table(similarities, level, alpha),
        ]
    if gaps:  # needs PAPER_LARGEST_GAP_SYSTEM and another system with both sides
        lines += [
            "",
            f"## The largest gap on {PAPER_LARGEST_GAP_SYSTEM}",
            "",
            "BORE's relative difference over GP-BO on the Panda against every other system's "
            "(holds: BORE's lead on the Panda holds and its interval lies above all others').",
            "",
            "| claim | metric | verdict |",
            "|---|---|---|",
        ]
        lines += [f"| {a} ahead of {b} | {m} | {v} |" for a, b, m, v in gaps]
    if first_ask is not None:
        lines += [
            "",
            "## Asks at the search-space boundary",
            "",
            f"Per method and dimension, the share of its asks (iterations {first_ask} on, "
            "after the shared initial design) whose unit-cube coordinate lies within "
            f"{100 * DEFAULT_TOLERANCE:g} % of the range's lower / upper bound. Where the "
            "best value lies on a bound, a method that asks at the corners wins there "
            "for a reason that says little about its model.",
            "",
            boundary_table(boundary_shares(rows, first_ask)),
        ]
    if final_choices:
        lines += [
            "",
            "## Final choices",
            "",
            *(f"- source: {s}" for s in final_sources),
            "",
            "Each method's chosen point per seed re-evaluated on fresh episodes "
            "(`experiments.final_choice`). Per system and choice, the method with the best "
            "mean is the best; each other method is tested as behind it by a one-sided "
            "paired Wilcoxon signed-rank test over the seeds both hold, with the paired "
            "bootstrap interval of best - method; the comparisons of one system and choice "
            f"are one Holm family. Behind the best: Holm p < {alpha:g} and the interval "
            "above 0.",
            "",
            final_choice_table(
                final_choice_comparisons(final_choices, resamples, seed, level, alpha), level
            ),
        ]
    return "\n".join(lines) + "\n"
