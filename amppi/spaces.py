"""Box search spaces of named dimensions, mapped to and from the unit cube.

Optimisers work on ``[0, 1]^d``; a :class:`Box` turns a unit-cube point into the
physical values (``decode``) and back (``encode``). A log-scaled dimension is
uniform in ``log(value)`` on the cube, which suits scale parameters such as the
MPPI temperature that span orders of magnitude.

The arithmetic is two pure functions of a :class:`Bounds` pytree, :func:`decode` and
:func:`encode`: ``Box.decode`` is ``decode(box.bounds(), unit)``, and a compiled run that
takes the bounds as an argument (traced) instead of closing over a ``Box`` (constants)
decodes with the same function, so new ranges do not recompile it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["Bounds", "Box", "Dim", "decode", "encode"]


class Bounds(NamedTuple):
    """A box's bounds as arrays (a pytree: traced where passed as an argument).

    Attributes:
        low: ``(d,)`` lower bounds, ``log(low)`` on a log-scaled dimension.
        high: ``(d,)`` upper bounds, ``log(high)`` on a log-scaled dimension.
        log: ``(d,)`` bool, which dimensions are log-scaled.
    """

    low: Float[Array, " d"]
    high: Float[Array, " d"]
    log: Array


def decode(bounds: Bounds, unit: Float[Array, "... d"]) -> Float[Array, "... d"]:
    """Map ``(..., d)`` unit-cube points (clipped to ``[0, 1]``) to ``(..., d)`` values."""
    scaled = bounds.low + jnp.clip(unit, 0.0, 1.0) * (bounds.high - bounds.low)
    return jnp.where(bounds.log, jnp.exp(scaled), scaled)


def encode(bounds: Bounds, values: Float[Array, "... d"]) -> Float[Array, "... d"]:
    """Map ``(..., d)`` values to ``(..., d)`` unit-cube points (:func:`decode`'s inverse).

    Values outside the box map outside ``[0, 1]`` (not clipped).
    """
    scaled = jnp.where(bounds.log, jnp.log(jnp.maximum(values, 1e-300)), values)
    return (scaled - bounds.low) / (bounds.high - bounds.low)


@dataclass(frozen=True)
class Dim:
    """One named dimension with bounds ``low < high`` and an optional log scale.

    Raises:
        ValueError: naming the dimension, for an empty name, bounds that are not finite
            numbers, ``low >= high``, or ``log=True`` with ``low <= 0``.
    """

    name: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"dimension name must be a non-empty string, got {self.name!r}")
        for field in ("low", "high"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(
                    f"dimension {self.name!r}: {field} must be a number, got {value!r}"
                )
            if not math.isfinite(value):
                raise ValueError(f"dimension {self.name!r}: {field} must be finite, got {value!r}")
        if not self.low < self.high:
            raise ValueError(
                f"dimension {self.name!r}: low must be < high, got low={self.low!r}, "
                f"high={self.high!r}"
            )
        if self.log and self.low <= 0:
            raise ValueError(
                f"dimension {self.name!r}: log scale needs low > 0, got low={self.low!r}"
            )


@dataclass(frozen=True)
class Box:
    """A product of named intervals; static (hashable), so it may be closed over by jit.

    Example:
        >>> box = Box((Dim("temperature", 0.01, 100.0, log=True), Dim("noise_std", 1.0, 3.0)))
        >>> box.decode(jnp.array([0.5, 0.5])).tolist()  # (d,) cube -> values
        [1.0, 2.0]
        >>> box.encode(jnp.array([[100.0, 1.0]])).tolist()  # (..., d) values -> cube
        [[1.0, 0.0]]
    """

    dims: tuple[Dim, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.dims, tuple) or not self.dims:
            raise ValueError(f"a Box needs a non-empty tuple of Dim, got {self.dims!r}")
        names = [d.name for d in self.dims]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"dimension names must be unique, repeated: {duplicates}")

    @classmethod
    def from_bounds(
        cls, bounds: Sequence[tuple[float, float]] | Box, names: Iterable[str] | None = None
    ) -> Box:
        """Build a Box from ``[(low, high), ...]`` (names default to ``x0, x1, ...``)."""
        if isinstance(bounds, Box):
            return bounds
        bounds = list(bounds)
        if not bounds:
            raise ValueError("bounds must list at least one (low, high) pair, got []")
        names = list(names) if names is not None else [f"x{i}" for i in range(len(bounds))]
        if len(names) != len(bounds):
            raise ValueError(f"got {len(names)} names for {len(bounds)} bounds")
        dims = []
        for name, pair in zip(names, bounds, strict=True):
            if not isinstance(pair, Sequence) or len(pair) != 2:
                raise ValueError(
                    f"dimension {name!r}: bounds must be a (low, high) pair, got {pair!r}"
                )
            dims.append(Dim(name, pair[0], pair[1]))
        return cls(tuple(dims))

    @property
    def ndim(self) -> int:
        """d, the number of dimensions."""
        return len(self.dims)

    @property
    def names(self) -> tuple[str, ...]:
        """The ``d`` dimension names, in order."""
        return tuple(d.name for d in self.dims)

    def bounds(self) -> Bounds:
        """The bounds as float32 ``(d,)`` arrays (NumPy, so they may be passed to a compiled
        function as traced arguments or closed over as constants)."""
        low = np.array([math.log(d.low) if d.log else d.low for d in self.dims], np.float32)
        high = np.array([math.log(d.high) if d.log else d.high for d in self.dims], np.float32)
        return Bounds(low, high, np.array([d.log for d in self.dims]))

    def decode(self, unit: Float[Array, "... d"]) -> Float[Array, "... d"]:
        """Map ``(..., d)`` unit-cube points (clipped to ``[0, 1]``) to ``(..., d)`` values.

        Raises:
            ValueError: the last axis is not of size ``d``.
        """
        self._check_last_axis(unit)
        return decode(self.bounds(), unit)

    def encode(self, values: Float[Array, "... d"]) -> Float[Array, "... d"]:
        """Map ``(..., d)`` values to ``(..., d)`` unit-cube points (:meth:`decode`'s inverse).

        Values outside the box map outside ``[0, 1]`` (not clipped).
        """
        self._check_last_axis(values)
        return encode(self.bounds(), values)

    def _check_last_axis(self, points: Array) -> None:
        shape = jnp.shape(points)
        if not shape or shape[-1] != self.ndim:
            raise ValueError(
                f"points must have last axis of size {self.ndim} ({', '.join(self.names)}), "
                f"got shape {shape}"
            )
