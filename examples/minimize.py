"""``amppi.optim.minimize``: any of amppi's optimisers on a plain Python function.

No MPPI here: the optimisers of :mod:`amppi.optim` (BORE, GP-BO, TPE, CMA-ES, random
search) also minimise an ordinary function of a NumPy array over a box. This script
minimises the Branin function, whose minimum 0.397887 is reached at three points
(-pi, 12.275), (pi, 2.275) and (9.42478, 2.475), and reports the regret.

    python examples/minimize.py                       # BORE (bore-mlp-local), 40 evaluations
    python examples/minimize.py --method random       # the same budget, uniform points
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from amppi.optim import OptimizeResult, minimize

BRANIN_MINIMUM = 0.397887
BRANIN_BOUNDS = [(-5.0, 10.0), (0.0, 15.0)]


def branin(x: np.ndarray) -> float:
    """The Branin function of ``x = (x1, x2)``, ``(2,)``: a plain NumPy function."""
    x1, x2 = x
    b, c, t = 5.1 / (4 * math.pi**2), 5 / math.pi, 1 / (8 * math.pi)
    return float((x2 - b * x1**2 + c * x1 - 6) ** 2 + 10 * (1 - t) * math.cos(x1) + 10)


def main(argv: list[str] | None = None) -> OptimizeResult:
    """Minimise Branin and print the best point and its regret.

    Returns:
        The :class:`~amppi.optim.OptimizeResult` (``x`` ``(2,)``, ``fun``, ``xs``
        ``(budget, 2)``, ``ys`` ``(budget,)``).
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="bore-mlp-local", help="an amppi.optim name")
    parser.add_argument("--budget", type=int, default=40, help="evaluations of branin")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    result = minimize(branin, BRANIN_BOUNDS, method=args.method, budget=args.budget, seed=args.seed)
    print(
        f"{args.method}: branin({result.x[0]:.4f}, {result.x[1]:.4f}) = {result.fun:.4f} after "
        f"{args.budget} evaluations; regret {result.fun - BRANIN_MINIMUM:.4f}"
    )
    return result


if __name__ == "__main__":
    main()
