"""``python -m experiments.stats``: see :mod:`experiments.stats.command`."""

from experiments.stats.command import main

if __name__ == "__main__":
    main()
