"""``python -m experiments.report`` from a checkout: :mod:`amppi.study.report`
(installed: ``amppi-report``). Imported, this name is that module."""

import sys

from amppi.study import report

if __name__ == "__main__":
    report.main()
else:
    sys.modules[__name__] = report
