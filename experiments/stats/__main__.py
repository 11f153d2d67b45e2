"""``python -m experiments.stats`` from a checkout: :mod:`amppi.study.stats_command`
(installed: ``amppi-stats``)."""

from amppi.study.stats_command import main

if __name__ == "__main__":
    main()
