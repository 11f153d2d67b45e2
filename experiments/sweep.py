"""``python -m experiments.sweep`` from a checkout: :func:`amppi.study.entry.main`,
which answers ``--help`` and bad arguments before JAX is imported and then runs
:mod:`amppi.study.sweep` (installed: ``amppi-sweep``). Imported, this name is
:mod:`amppi.study.sweep`."""

import sys

if __name__ == "__main__":
    from amppi.study import entry

    entry.main()
else:
    from amppi.study import sweep

    sys.modules[__name__] = sweep
