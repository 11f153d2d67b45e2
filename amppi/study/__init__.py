"""The paper's study: the sweep of every method on every system, and what reads it.

- :mod:`~amppi.study.sweep`: the sweep (``amppi-sweep``, ``python -m experiments.sweep``
  from a checkout): each system's unfinished cells as one compiled, checkpointed run.
- :mod:`~amppi.study.config` and :mod:`~amppi.study.arguments`: its settings and its
  command line; :mod:`~amppi.study.cell_groups`: what is left to run, and how grouped.
- :mod:`~amppi.study.resume`, :mod:`~amppi.study.checkpoint`: what a rerun may reuse.
- :mod:`~amppi.study.executors` (here, or Ray), :mod:`~amppi.study.watchdog` (restarts
  a stalled run).
- :mod:`~amppi.study.report` and :mod:`~amppi.study.stats_command`: Figure 3, Table 2
  and the statistics of sweep folders (``amppi-report``, ``amppi-stats``).
- :mod:`~amppi.study.final_choice`: the best points re-evaluated on fresh episodes.
- :mod:`~amppi.study.render`: a tuned controller's episode as a video.
"""
