"""Figure 3, Table 2 and their statistics, computed from results rows.

- :mod:`~amppi.analysis.stats`: the averaged cumulative reward per seed, bootstrap
  intervals, rank tests, the paper's section 5.4 claims, bound shares, markdown.
- :mod:`~amppi.analysis.plots`: Figure 3 (a matplotlib ``Figure``) and Table 2.
"""
