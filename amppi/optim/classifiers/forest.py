"""A random-forest classifier written in JAX: fixed-depth trees stored as dense arrays.

BORE-RF's classifier (paper Sections 4.3 and 5.2: a random forest of 50 trees).

Why JAX and not scikit-learn through ``jax.pure_callback``: a host callback cannot run
inside a GPU-resident ``lax.scan`` without a device round trip per ask, does not batch
under ``vmap`` over seeds, and would add a dependency that this environment lacks. Trees
of a fixed depth ``D`` grown level by level fit static shapes exactly: every level has
``2**l`` nodes, a sample's node is an index, and split statistics are segment sums.

Each tree is grown on a bootstrap sample (``m`` draws with replacement from the ``m``
valid rows) and weights each row by its number of draws. At every node it draws
``num_candidates`` random (feature, threshold) pairs, thresholds uniform between the
node's smallest and largest value of that feature (as extremely randomised trees do),
and keeps the pair with the lowest weighted Gini impurity. Nodes that fall empty, or
pure, simply pass their parent's class frequency down, so growing to depth ``D``
always is equivalent to stopping early. Levels run under ``lax.scan`` with every level
padded to the widest one (``2**(D - 1)`` nodes). A leaf stores ``P(z = 1)`` of its
samples; the forest's ``pi(x)`` is the mean over trees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from amppi.optim.base import check_int

__all__ = ["Forest", "ForestConfig", "fit_forest", "forest_probability"]


@dataclass(frozen=True)
class ForestConfig:
    """Static forest settings.

    Attributes:
        num_trees: trees in the forest (paper: 50).
        depth: levels of splits per tree; a tree has ``2**depth`` leaves.
        num_candidates: random (feature, threshold) pairs tried at each node.
    """

    num_trees: int = 50
    depth: int = 8
    num_candidates: int = 16

    def __post_init__(self) -> None:
        for name in ("num_trees", "depth", "num_candidates"):
            check_int(name, getattr(self, name), 1)


class Forest(NamedTuple):
    """Trees of fixed depth ``D``, stored level by level in arrays of the widest level.

    Level ``l`` uses the first ``2**l`` of ``W = 2**(D - 1)`` node slots; a point at
    node ``i`` of level ``l`` goes to node ``2 i + [x[f] > t]`` of level ``l + 1``.

    Attributes:
        feature: ``(num_trees, D, W)`` int32 split feature per node.
        threshold: ``(num_trees, D, W)`` split threshold per node.
        leaf: ``(num_trees, 2 W)`` probability of the positive class per leaf.
    """

    feature: Int[Array, "trees depth width"]
    threshold: Float[Array, "trees depth width"]
    leaf: Float[Array, "trees leaves"]


def _safe_ratio(num: Array, den: Array) -> Array:
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)


def _fit_tree(
    config: ForestConfig,
    x: Float[Array, "n d"],
    z: Float[Array, " n"],
    mask: Bool[Array, " n"],
    boot: Float[Array, " n"],
    splits: Float[Array, "depth 2 width candidates"],
) -> tuple[Array, Array, Array]:
    """One tree from pre-drawn uniforms: ``boot`` (bootstrap), ``splits`` (split candidates)."""
    n, dim = x.shape
    width = 2 ** (config.depth - 1)
    # Bootstrap: m draws with replacement from the m valid rows (valid rows sorted first).
    m = jnp.sum(mask)
    valid_first = jnp.argsort(~mask, stable=True)
    draws = valid_first[jnp.floor(boot * m).astype(jnp.int32)]
    w = jnp.sum((draws[:, None] == jnp.arange(n)) & (jnp.arange(n) < m)[:, None], axis=0)
    w = w.astype(x.dtype)
    # A tree whose bootstrap drew nothing falls back on the labels' overall frequency.
    root = jnp.where(
        jnp.sum(w) > 0,
        _safe_ratio(jnp.sum(w * z), jnp.sum(w)),
        _safe_ratio(jnp.sum(mask * z), jnp.sum(mask)),
    )

    def level(
        carry: tuple[Array, Array], uniforms: Array
    ) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        node, p = carry  # (n,) node of each sample; (2 W,) class frequency per node
        present = (w > 0)[:, None]
        low = jax.ops.segment_min(jnp.where(present, x, jnp.inf), node, width)  # (W, d)
        high = jax.ops.segment_max(jnp.where(present, x, -jnp.inf), node, width)
        feat = jnp.minimum(jnp.floor(uniforms[0] * dim).astype(jnp.int32), dim - 1)
        lo = jnp.take_along_axis(low, feat, axis=1)  # (W, candidates)
        hi = jnp.take_along_axis(high, feat, axis=1)
        thr = jnp.where(lo <= hi, lo + uniforms[1] * (hi - lo), 0.5)
        right = (jnp.take_along_axis(x, feat[node], axis=1) > thr[node]).astype(x.dtype)
        right_w = jax.ops.segment_sum(w[:, None] * right, node, width)  # (W, candidates)
        right_p = jax.ops.segment_sum((w * z)[:, None] * right, node, width)
        left_w = jax.ops.segment_sum(w, node, width)[:, None] - right_w
        left_p = jax.ops.segment_sum(w * z, node, width)[:, None] - right_p
        # Weighted Gini impurity of the two children: 2 p (w - p) / w on each side.
        impurity = _safe_ratio(left_p * (left_w - left_p), left_w) + _safe_ratio(
            right_p * (right_w - right_p), right_w
        )
        best = jnp.argmin(impurity, axis=1)[:, None]
        f = jnp.take_along_axis(feat, best, axis=1)[:, 0]
        t = jnp.take_along_axis(thr, best, axis=1)[:, 0]
        go_right = jnp.take_along_axis(x, f[node][:, None], axis=1)[:, 0] > t[node]
        child = 2 * node + go_right
        child_w = jax.ops.segment_sum(w, child, 2 * width)
        child_p = jax.ops.segment_sum(w * z, child, 2 * width)
        p = jnp.where(child_w > 0, _safe_ratio(child_p, child_w), jnp.repeat(p[:width], 2))
        return (child, p), (f, t)

    carry = (jnp.zeros((n,), jnp.int32), jnp.full((2 * width,), root))
    (_, leaf), (feature, threshold) = jax.lax.scan(level, carry, splits)
    return feature, threshold, leaf


def fit_forest(
    key: Array,
    config: ForestConfig,
    x: Float[Array, "n d"],
    z: Float[Array, " n"],
    mask: Bool[Array, " n"],
) -> Forest:
    """Grow ``config.num_trees`` trees on the rows of ``(x, z)`` where ``mask`` holds.

    The random numbers of all trees are drawn in two calls outside the ``vmap`` over
    trees (a ``vmap`` of random draws over keys compiles several times slower on the CPU,
    as do draws of high-rank shapes).

    Args:
        key: PRNG key for the bootstraps and the split candidates.
        config: static forest settings.
        x: ``(n, d)`` inputs.
        z: ``(n,)`` labels in ``{0, 1}``.
        mask: ``(n,)`` rows that take part.

    Returns:
        The :class:`Forest`.
    """
    n = x.shape[0]
    trees, depth, width = config.num_trees, config.depth, 2 ** (config.depth - 1)
    boot_key, split_key = jax.random.split(key)
    boot = jax.random.uniform(boot_key, (trees, n), x.dtype)
    # Drawn flat: threefry on a rank-5 shape compiles far slower on the CPU than flat.
    shape = (trees, depth, 2, width, config.num_candidates)
    splits = jax.random.uniform(split_key, (math.prod(shape),), x.dtype).reshape(shape)
    feature, threshold, leaf = jax.vmap(lambda b, s: _fit_tree(config, x, z, mask, b, s))(
        boot, splits
    )
    return Forest(feature, threshold, leaf)


def forest_probability(forest: Forest, x: Float[Array, "m d"]) -> Float[Array, " m"]:
    """The forest's class posterior ``pi(x) = p(z = 1 | x)``: the mean of the trees' leaves."""

    def tree(feature: Array, threshold: Array, leaf: Array) -> Array:
        def descend(node: Array, split: tuple[Array, Array]) -> tuple[Array, None]:
            f, t = split
            value = jnp.take_along_axis(x, f[node][:, None], axis=1)[:, 0]
            return 2 * node + (value > t[node]), None

        node, _ = jax.lax.scan(descend, jnp.zeros((x.shape[0],), jnp.int32), (feature, threshold))
        return leaf[node]

    return jnp.mean(jax.vmap(tree)(forest.feature, forest.threshold, forest.leaf), axis=0)
