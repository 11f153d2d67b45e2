"""``minimize`` / ``maximize``: any registry optimiser on a plain Python function.

    from amppi.optim import minimize
    res = minimize(fun, [(-5, 10), (0, 15)], method="bore-mlp-local", budget=50, seed=0)
    res.x, res.fun, res.xs, res.ys

``fun`` takes a 1-D NumPy array in the user's units and returns a real number. The
loop runs in Python around jitted ``ask``/``tell``; the jitted pair is cached per
(method, dimension, budget, options), so repeated calls do not recompile. NaN and
infinite returns are recorded as failed evaluations: they are kept in ``ys`` but never
chosen as the best and never enter the optimiser's model.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from amppi.optim import registry
from amppi.spaces import Box

__all__ = ["OptimizeResult", "maximize", "minimize"]


@dataclass(frozen=True)
class OptimizeResult:
    """The outcome of :func:`minimize` or :func:`maximize`, in the user's units and sign.

    Attributes:
        x: ``(d,)`` the best observed point (NaN when every evaluation failed).
        fun: the objective at ``x`` (NaN when every evaluation failed).
        xs: ``(budget, d)`` every evaluated point, in order.
        ys: ``(budget,)`` every returned value, in order (non-finite ones included).
        success: whether at least one evaluation returned a finite value.
        method: the registry name of the optimiser.
    """

    x: np.ndarray
    fun: float
    xs: np.ndarray
    ys: np.ndarray
    success: bool
    method: str


@functools.lru_cache(maxsize=32)
def _compiled(
    method: str, dim: int, budget: int, options: tuple[tuple[str, Any], ...]
) -> tuple[Callable, Callable, Callable]:
    """Jitted ``(init, ask, tell)``, cached so that repeated calls reuse the compilation."""
    opt = registry.make(method, dim, budget, **dict(options))
    return jax.jit(opt.init), jax.jit(opt.ask), jax.jit(opt.tell)


def _as_value(value: object, call: int, x: np.ndarray) -> float:
    where = f"fun call {call} (1-based; x = {x.tolist()})"
    if isinstance(value, bool | np.bool_) or value is None or isinstance(value, str | bytes):
        raise TypeError(f"{where} must return a real number, got {value!r}")
    if isinstance(value, numbers.Real):
        return float(value)
    try:
        array = np.asarray(value)
    except Exception as error:
        raise TypeError(f"{where} must return a real number, got {value!r}") from error
    if array.dtype.kind not in "iuf":
        raise TypeError(f"{where} must return a real number, got {value!r} ({array.dtype})")
    if array.shape != ():
        raise ValueError(f"{where} must return a scalar, got an array of shape {array.shape}")
    return float(array)


def _optimise(
    fun: Callable[[np.ndarray], Any],
    bounds: Sequence[tuple[float, float]] | Box,
    sign: float,
    method: str,
    budget: int,
    seed: int,
    options: dict[str, Any],
) -> OptimizeResult:
    box = Box.from_bounds(bounds)
    init, ask, tell = _compiled(method, box.ndim, budget, tuple(sorted(options.items())))
    key = jax.random.key(seed)
    init_key, key = jax.random.split(key)
    state = init(init_key)
    xs = np.empty((budget, box.ndim))
    ys = np.empty((budget,))
    for call in range(budget):
        key, ask_key = jax.random.split(key)
        unit, state = ask(ask_key, state)
        x = np.asarray(box.decode(unit), dtype=float)
        y = _as_value(fun(x.copy()), call + 1, x)
        state = tell(state, unit, jnp.asarray(sign * y, jnp.float32))
        xs[call], ys[call] = x, y
    finite = np.isfinite(ys)
    if not finite.any():
        return OptimizeResult(np.full(box.ndim, math.nan), math.nan, xs, ys, False, method)
    best = int(np.argmax(np.where(finite, sign * ys, -np.inf)))
    return OptimizeResult(xs[best].copy(), float(ys[best]), xs, ys, True, method)


def minimize(
    fun: Callable[[np.ndarray], Any],
    bounds: Sequence[tuple[float, float]] | Box,
    method: str = "bore-mlp-local",
    budget: int = 50,
    seed: int = 0,
    **options: Any,
) -> OptimizeResult:
    """Minimise ``fun`` over a box with ``budget`` evaluations of a registry optimiser.

    Args:
        fun: ``fun(x) -> float`` for a ``(d,)`` NumPy array ``x`` in the box; NaN and
            infinities count as failed evaluations.
        bounds: ``[(low, high), ...]`` per dimension, or a :class:`~amppi.spaces.Box`
            (which may have log-scaled dimensions).
        method: a name of :data:`amppi.optim.registry.NAMES`; the default is
            ``bore-mlp-local``, our BORE-MLP variant (``docs/provenance.md``).
        budget: number of evaluations.
        seed: seed of the optimiser's random stream.
        **options: the optimiser factory's keyword options (hashable values).

    Returns:
        The :class:`OptimizeResult`; ``res.fun`` is the smallest finite return.

    Raises:
        ValueError: unknown ``method``, invalid bounds or options, or ``fun`` returned
            a non-scalar array.
        TypeError: ``fun`` returned something that is not a real number.

    Example (jits the optimiser's ``ask`` and ``tell`` once per method and size)::

        from amppi.optim import minimize

        res = minimize(lambda x: (x[0] - 1.0) ** 2 + x[1] ** 2, [(-2, 2), (-2, 2)],
                       method="random", budget=20, seed=0)
        res.x.shape, res.xs.shape, res.ys.shape, res.success  # (2,), (20, 2), (20,), True
        res.fun == res.ys.min()  # True
    """
    return _optimise(fun, bounds, -1.0, method, budget, seed, options)


def maximize(
    fun: Callable[[np.ndarray], Any],
    bounds: Sequence[tuple[float, float]] | Box,
    method: str = "bore-mlp-local",
    budget: int = 50,
    seed: int = 0,
    **options: Any,
) -> OptimizeResult:
    """Maximise ``fun``; as :func:`minimize` otherwise, and ``res.fun`` is the largest return."""
    return _optimise(fun, bounds, 1.0, method, budget, seed, options)
