"""Optimisers behind one ask/tell interface, a registry of them, and ``minimize``/``maximize``.

Every optimiser maximises ``g`` over ``[0, 1]^d`` (see :mod:`amppi.optim.base`);
:func:`make` builds one by name, and :func:`minimize`/:func:`maximize` run one on a
plain Python function over a box.

Spelling: the project writes British "-ise" (``Optimiser``, ``maximise_on_cube``,
``standardise``); only the names that mirror SciPy's ``scipy.optimize`` API keep SciPy's
spelling (``minimize``, ``maximize``, ``OptimizeResult`` with ``x``, ``fun``, ``success``),
so that code written against SciPy reads the same here.
"""

from amppi.optim.api import OptimizeResult, maximize, minimize
from amppi.optim.base import Observations, Optimiser
from amppi.optim.registry import NAMES, get, make

__all__ = [
    "NAMES",
    "Observations",
    "OptimizeResult",
    "Optimiser",
    "get",
    "make",
    "maximize",
    "minimize",
]
