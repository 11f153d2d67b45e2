"""``python -m experiments.final_choice`` from a checkout: :mod:`amppi.study.final_choice`
(installed: ``amppi-final-choice``). Imported, this name is that module."""

import sys

from amppi.study import final_choice

if __name__ == "__main__":
    final_choice.main()
else:
    sys.modules[__name__] = final_choice
