"""Pre-collected evaluations that fit an optimiser's model once, before its run.

The paper's GP-BO baselines (Sec. 5.2, "BO methods") fit their hyper-parameters on data
collected before the optimisation: "We collected 400 data points for the control and
robotic tasks over the search spaces shown in Table 1. Then, using such data, we optimise
BO's hyper-parameters via maximum GP marginal likelihood optimisation." An optimiser that
wants such data carries a :class:`Pretraining` (``Optimiser.pretrain``): how many points,
and the pure function that fits its state on them.

A loop gives them with :func:`pretrain_states`, once per seed, after ``init`` and before
the first ask or told design point:

- the points are ``n`` uniform points of ``[0, 1]^d`` (the search space of Table 1 in the
  cube's coordinates), point ``i`` drawn from ``fold_in(points_key, i)``;
- each is evaluated with the objective ``g`` under its own key ``fold_in(eval_key, i)``,
  all in one batched call; ``(points_key, eval_key, fit_key)`` split the stream
  ``fold_in(run key, PRETRAIN_STREAM)``, which nothing else in a run uses;
- ``n`` is the largest ``num_points`` among the optimisers; one that asks for fewer gets
  the first rows (the same ones it would get alone, since row ``i`` depends only on ``i``),
  so every pretrained method of a seed fits on the same evaluations (common random numbers)
  and they are paid for once;
- optimiser ``m`` fits with ``fold_in(fit_key, method_ids[m])``.

These evaluations are not iterations of the run: they are not told, not in its history
and not counted in its ``n`` iterations (as in the paper, whose 50 iterations follow the
400 points). A report of the run's cost adds them (:class:`PretrainSample` holds them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = [
    "PRETRAIN_STREAM",
    "Pretraining",
    "PretrainSample",
    "pretrain_keys",
    "pretrain_points",
    "pretrain_rows",
    "pretrain_size",
    "pretrain_states",
]

#: ``fold_in(run key, PRETRAIN_STREAM)`` is the pre-collection's stream (the initial
#: design's is ``0x7FFFFFFF``, :data:`amppi.outer_loop.run.DESIGN_STREAM`).
PRETRAIN_STREAM = 0x7FFFFFFE


class Pretraining(NamedTuple):
    """What an optimiser needs before its run: ``num_points`` evaluated points.

    Attributes:
        num_points: static number ``n`` of pre-collected points.
        fit: ``fit(key, state, x, g) -> state``: the optimiser's state after fitting on
            ``x`` ``(n, d)`` uniform points of the cube and ``g`` ``(n,)`` their objective
            values (non-finite: failed, ignored). Pure and jittable.
    """

    num_points: int
    fit: Callable[[Array, Any, Float[Array, "n d"], Float[Array, " n"]], Any]


class PretrainSample(NamedTuple):
    """The pre-collected evaluations of one seed.

    Attributes:
        x: ``(n, d)`` the points, in the unit cube.
        g: ``(n,)`` their objective values.
    """

    x: Float[Array, "n d"]
    g: Float[Array, " n"]


def pretrain_size(optimisers: Sequence[Any]) -> int:
    """The points a run's pre-collection needs: the largest ``num_points`` (0: none)."""
    sizes = [opt.pretrain.num_points for opt in optimisers if opt.pretrain is not None]
    return max(sizes, default=0)


def pretrain_keys(key: Array) -> tuple[Array, Array, Array]:
    """``(points_key, eval_key, fit_key)`` of the pre-collection, from the run ``key``."""
    points_key, eval_key, fit_key = jax.random.split(jax.random.fold_in(key, PRETRAIN_STREAM), 3)
    return points_key, eval_key, fit_key


def pretrain_rows(
    key: Array, dim: int, start: Array | int, count: int
) -> tuple[Float[Array, "count d"], Array]:
    """Rows ``start, ..., start + count - 1`` of the run ``key``'s pre-collection.

    Row ``i`` is the uniform point ``fold_in(points_key, i)`` of ``[0, 1]^dim`` and its
    evaluation key ``fold_in(eval_key, i)``, so a pre-collection evaluated in chunks of
    rows is the one evaluated at once. ``start`` may be traced (one compiled program
    serves every chunk); ``count`` is static.

    Returns:
        ``(x, keys)``: ``(count, dim)`` points and ``(count,)`` typed evaluation keys.
    """
    points_key, eval_key, _ = pretrain_keys(key)
    rows = jnp.arange(count) + start
    x = jax.vmap(lambda i: jax.random.uniform(jax.random.fold_in(points_key, i), (dim,)))(rows)
    return x, jax.vmap(lambda i: jax.random.fold_in(eval_key, i))(rows)


def pretrain_points(key: Array, dim: int, n: int) -> Float[Array, "n d"]:
    """``n`` uniform points of ``[0, 1]^dim`` from the run ``key``'s pre-collection stream.

    Row ``i`` depends only on ``key`` and ``i`` (``fold_in(points_key, i)``), so the first
    rows of a larger draw are a smaller draw.
    """
    return pretrain_rows(key, dim, 0, n)[0]


def pretrain_states(
    key: Array,
    optimisers: Sequence[Any],
    method_ids: Sequence[int],
    states: Sequence[Any],
    evaluate: Callable[[Array, Float[Array, "n d"]], Float[Array, " n"]],
    dim: int,
    g: Float[Array, " n"] | None = None,
) -> tuple[tuple[Any, ...], PretrainSample]:
    """Pre-collect, evaluate once, and fit every optimiser that asks for it.

    Args:
        key: the run's key (one seed); its stream ``PRETRAIN_STREAM`` is used.
        optimisers: the run's optimisers (``Optimiser.pretrain`` ``None``: left alone).
        method_ids: their stable integers, one per optimiser (the fit key of each).
        states: their states after ``init``.
        evaluate: ``evaluate(keys, x) -> g``: ``(n,)`` typed keys, ``(n, d)`` points of
            the cube, ``(n,)`` objective values; one batched call of ``g``.
        dim: the search-space dimension ``d``.
        g: ``(n,)`` the pre-collection's values, already evaluated (in chunks of
            :func:`pretrain_rows`, say); ``None``: ``evaluate`` computes them here.

    Returns:
        ``(states, sample)``: the states, fitted where asked, and the ``(n, ...)``
        :class:`PretrainSample` (``n = pretrain_size(optimisers)``, 0 rows when none
        asks, and then ``evaluate`` is not called).

    Raises:
        ValueError: optimisers, ids and states differ in number, or ``g`` is not ``(n,)``.
    """
    if not len(optimisers) == len(method_ids) == len(states):
        raise ValueError(
            f"need one method id and one state per optimiser, got {len(optimisers)} "
            f"optimisers, {len(method_ids)} ids and {len(states)} states"
        )
    n = pretrain_size(optimisers)
    if n == 0:
        return tuple(states), PretrainSample(jnp.zeros((0, dim)), jnp.zeros((0,)))
    _, _, fit_key = pretrain_keys(key)
    x, keys = pretrain_rows(key, dim, 0, n)
    if g is None:
        g = evaluate(keys, x)
    elif g.shape != (n,):
        raise ValueError(f"the pre-collection has {n} rows, got g of shape {g.shape}")
    fitted = []
    for opt, method_id, state in zip(optimisers, method_ids, states, strict=True):
        if opt.pretrain is None:
            fitted.append(state)
            continue
        m = opt.pretrain.num_points
        method_key = jax.random.fold_in(fit_key, int(method_id))
        fitted.append(opt.pretrain.fit(method_key, state, x[:m], g[:m]))
    return tuple(fitted), PretrainSample(x, g)
