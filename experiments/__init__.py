"""The paper's study from a checkout: ``python -m experiments.sweep`` (``.report``,
``.stats``, ``.final_choice``, ``.render``).

Each module here is a thin entry to :mod:`amppi.study`, where the sweep's machinery
lives; an installed amppi has the same commands as console scripts (``amppi-sweep``,
``amppi-report``, ``amppi-stats``, ``amppi-final-choice``, ``amppi-render``). This
folder is not installed. ``experiments.result_rows``, ``experiments.host`` and
``experiments.stats`` stay as names for scripts that import them
(:mod:`amppi.records`, :mod:`amppi.analysis.stats`).
"""
