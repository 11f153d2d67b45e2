"""``python -m experiments.sweep`` from a checkout: :mod:`amppi.study.sweep`
(installed: ``amppi-sweep``). Imported, this name is that module."""

import sys

from amppi.study import sweep

if __name__ == "__main__":
    sweep.main()
else:
    sys.modules[__name__] = sweep
