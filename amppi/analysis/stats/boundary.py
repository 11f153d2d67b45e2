"""How often a method asks at the edge of the search space.

An optimiser searches the unit cube ``[0, 1]^d`` that the search space decodes into
``(phi, psi)`` (:class:`amppi.spaces.Box`; a log-scaled dimension is uniform in log
space there). Where the best value of a dimension lies on a bound of its range, a
method whose acquisition maximiser runs to the corners of the cube wins for a reason
that says little about its model. The *boundary share* of a dimension is the fraction
of a method's asks (the iterations after the shared initial design) whose unit
coordinate lies within ``tolerance`` of 0 or 1: within 1 % of the range, by default.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_TOLERANCE", "BoundaryShare", "boundary_shares", "dimension_names"]

#: How near a bound of the unit cube an ask counts as at it.
DEFAULT_TOLERANCE = 0.01


@dataclass(frozen=True)
class BoundaryShare:
    """One (system, method): per dimension, the share of asks at each bound.

    Attributes:
        system, method: the names in the results rows.
        dimensions: ``(d,)`` the dimension names, ``phi``'s then ``psi``'s (``x``'s order).
        asks: the number of asks counted (every seed, every asking iteration).
        low, high: ``(d,)`` shares of those asks within ``tolerance`` of 0 (of 1).
    """

    system: str
    method: str
    dimensions: tuple[str, ...]
    asks: int
    low: np.ndarray
    high: np.ndarray

    @property
    def either(self) -> np.ndarray:
        """``(d,)`` the share within ``tolerance`` of either bound."""
        return self.low + self.high


def dimension_names(rows: Sequence[dict]) -> tuple[str, ...]:
    """The names of ``x``'s entries in one system's rows, in the search space's order.

    That order is :func:`amppi.envs.task_space`'s: ``phi``'s keys, then every
    ``<theta>_mean`` of ``psi``, then every ``<theta>_std`` (a row's ``psi`` lists them
    per theta, mean and std side by side).

    A value the space holds fixed (the Panda's ``noise_std``) is in ``phi`` but not in
    ``x``: where ``phi`` and ``psi`` name more values than ``x`` has, the ones that take a
    single value over all ``rows`` are the fixed ones and are dropped. Where the count
    still differs, the entries are named ``x0``, ``x1``, ...
    """
    first = rows[0]
    psi = list(first["psi"])
    means = [n for n in psi if n.endswith("_mean")]
    stds = [n for n in psi if n.endswith("_std")]
    others = [n for n in psi if n not in means and n not in stds]
    names = (*first["phi"], *means, *stds, *others)
    d = len(first["x"])
    if len(names) != d:
        values = {n: {r["phi"].get(n, r["psi"].get(n)) for r in rows} for n in names}
        names = tuple(n for n in names if len(values[n]) > 1)
    return names if len(names) == d else tuple(f"x{k}" for k in range(d))


def boundary_shares(
    rows: Iterable[dict], first_ask: int, tolerance: float = DEFAULT_TOLERANCE
) -> list[BoundaryShare]:
    """Per (system, method), the share of asks within ``tolerance`` of each bound.

    Args:
        rows: results rows (:func:`amppi.records.rows.read_results`), ``x`` in
            ``[0, 1]^d``.
        first_ask: the first iteration a method chose its point (the initial design's
            size); earlier rows are the design every method shares, left out.
        tolerance: the distance to a bound, in unit coordinates, that counts as at it.

    Returns:
        One :class:`BoundaryShare` per (system, method) with an ask, sorted by key.
    """
    if not 0.0 < tolerance < 0.5:
        raise ValueError(f"tolerance must be in (0, 0.5), got {tolerance!r}")
    rows = list(rows)
    by_system: dict[str, list[dict]] = defaultdict(list)
    points: dict[tuple[str, str], list[Sequence[float]]] = defaultdict(list)
    for r in rows:
        by_system[r["system"]].append(r)
        if int(r["iteration"]) >= first_ask:
            points[(r["system"], r["method"])].append(r["x"])
    names = {system: dimension_names(system_rows) for system, system_rows in by_system.items()}
    out = []
    for key in sorted(points):
        x = np.asarray(points[key], dtype=float)  # (asks, d)
        out.append(
            BoundaryShare(
                system=key[0],
                method=key[1],
                dimensions=names[key[0]],
                asks=int(x.shape[0]),
                low=np.mean(x <= tolerance, axis=0),
                high=np.mean(x >= 1.0 - tolerance, axis=0),
            )
        )
    return out
