"""Figure 3's metric with bootstrap intervals, rank tests and the paper's section 5.4 claims.

One module per job:

- :mod:`~experiments.stats.curves`: the averaged cumulative reward per seed, grouped
  into (system, method) cells, with each seed's end point and area under the curve.
- :mod:`~experiments.stats.bootstrap`: percentile bootstrap intervals over seeds and
  Figure 3's band.
- :mod:`~experiments.stats.significance`: paired and unpaired rank tests, Holm's
  correction, and the bootstrap probability that one method is ahead of another.
- :mod:`~experiments.stats.ranking`: per system, every method against the best.
- :mod:`~experiments.stats.claims`: the paper's pairwise claims and their verdicts,
  Holm-corrected per system.
- :mod:`~experiments.stats.boundary`: how often each method asks at a bound of the
  search space.
- :mod:`~experiments.stats.markdown`: the tables and the whole report.
- :mod:`~experiments.stats.command`: the command line,

      python -m experiments.stats results/pendulum results/panda_reach --out results/stats.md

Rewards are maximised: higher is better unless ``higher_is_better=False`` (regrets).
"""

from experiments.stats.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    bootstrap_interval,
    bootstrap_means,
    cell_rng,
    mean_curve_interval,
    percentile_interval,
)
from experiments.stats.boundary import BoundaryShare, boundary_shares
from experiments.stats.claims import (
    PAPER_BEHIND,
    PAPER_BORE,
    PAPER_GP,
    PAPER_LARGEST_GAP_SYSTEM,
    Claim,
    adjust_family,
    claim,
    largest_gap,
    paper_claims,
)
from experiments.stats.command import main
from experiments.stats.curves import (
    AGAINST,
    Cell,
    areas,
    averaged_cumulative_reward,
    end_points,
    seed_curves,
)
from experiments.stats.markdown import boundary_table, claims_table, markdown_table, report
from experiments.stats.ranking import CellStats, Summary, compare, rank_against_best
from experiments.stats.significance import (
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
    "BoundaryShare",
    "Cell",
    "CellStats",
    "Claim",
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
    "end_points",
    "holm_adjust",
    "largest_gap",
    "main",
    "markdown_table",
    "mean_curve_interval",
    "min_attainable_p",
    "paired_test_p",
    "paper_claims",
    "percentile_interval",
    "probability_ahead",
    "rank_against_best",
    "rank_test_p",
    "report",
    "seed_curves",
]
