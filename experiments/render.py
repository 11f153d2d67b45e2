"""``python -m experiments.render`` from a checkout: :mod:`amppi.study.render`
(installed: ``amppi-render``). Imported, this name is that module."""

import sys

from amppi.study import render

if __name__ == "__main__":
    render.main()
else:
    sys.modules[__name__] = render
