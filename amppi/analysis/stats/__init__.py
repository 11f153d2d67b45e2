"""Figure 3's metric with bootstrap intervals, rank tests and the paper's section 5.4 claims.

One module per job:

- :mod:`~amppi.analysis.stats.curves`: the averaged cumulative reward per seed, grouped
  into (system, method) cells, with each seed's end point and area under the curve.
- :mod:`~amppi.analysis.stats.bootstrap`: percentile bootstrap intervals over seeds (pair
  by pair for matched seeds) and Figure 3's band.
- :mod:`~amppi.analysis.stats.significance`: paired and unpaired rank tests, Holm's
  correction, and the bootstrap probability that one method is ahead of another.
- :mod:`~amppi.analysis.stats.ranking`: per system, every method against the best.
- :mod:`~amppi.analysis.stats.claims`: the paper's pairwise claims and their verdicts,
  Holm-corrected per system, and its "BO homo and hetero perform similarly" (two-sided).
- :mod:`~amppi.analysis.stats.boundary`: how often each method asks at a bound of the
  search space.
- :mod:`~amppi.analysis.stats.final_choices`: the re-evaluated final choices, the best
  against each other method, Holm-corrected per system and choice.
- :mod:`~amppi.analysis.stats.markdown`: the tables and the whole report.

The command line over sweep folders is ``python -m experiments.stats``.

Rewards are maximised: higher is better unless ``higher_is_better=False`` (regrets).
"""

from amppi.analysis.stats.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    bootstrap_interval,
    bootstrap_means,
    cell_rng,
    mean_curve_interval,
    paired_bootstrap_means,
    percentile_interval,
)
from amppi.analysis.stats.boundary import BoundaryShare, boundary_shares
from amppi.analysis.stats.claims import (
    PAPER_BEHIND,
    PAPER_BORE,
    PAPER_GP,
    PAPER_LARGEST_GAP_SYSTEM,
    PAPER_SIMILAR,
    PAPER_SIMILAR_SYSTEM,
    Claim,
    Similarity,
    adjust_family,
    claim,
    difference_interval,
    largest_gap,
    paper_claims,
    similar,
    similar_claims,
)
from amppi.analysis.stats.curves import (
    AGAINST,
    Cell,
    areas,
    averaged_cumulative_reward,
    end_points,
    seed_curves,
)
from amppi.analysis.stats.final_choices import (
    ChoiceComparison,
    final_choice_comparisons,
    final_choice_table,
)
from amppi.analysis.stats.markdown import (
    boundary_table,
    claims_table,
    markdown_table,
    report,
    similarity_table,
)
from amppi.analysis.stats.ranking import CellStats, Summary, compare, matched, rank_against_best
from amppi.analysis.stats.significance import (
    DEFAULT_ALPHA,
    holm_adjust,
    min_attainable_p,
    paired_test_p,
    probability_ahead,
    rank_test_p,
)

__all__ = [
    "AGAINST",
    "DEFAULT_ALPHA",
    "DEFAULT_LEVEL",
    "DEFAULT_RESAMPLES",
    "PAPER_BEHIND",
    "PAPER_BORE",
    "PAPER_GP",
    "PAPER_LARGEST_GAP_SYSTEM",
    "PAPER_SIMILAR",
    "PAPER_SIMILAR_SYSTEM",
    "BoundaryShare",
    "Cell",
    "CellStats",
    "ChoiceComparison",
    "Claim",
    "Similarity",
    "Summary",
    "adjust_family",
    "areas",
    "averaged_cumulative_reward",
    "bootstrap_interval",
    "bootstrap_means",
    "boundary_shares",
    "boundary_table",
    "cell_rng",
    "claim",
    "claims_table",
    "compare",
    "difference_interval",
    "end_points",
    "final_choice_comparisons",
    "final_choice_table",
    "holm_adjust",
    "largest_gap",
    "markdown_table",
    "matched",
    "mean_curve_interval",
    "min_attainable_p",
    "paired_bootstrap_means",
    "paired_test_p",
    "paper_claims",
    "percentile_interval",
    "probability_ahead",
    "rank_against_best",
    "rank_test_p",
    "report",
    "seed_curves",
    "similar",
    "similar_claims",
    "similarity_table",
]
