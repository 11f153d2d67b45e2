"""BORE's labels: the decaying quantile level gamma_t, the threshold tau and z = [g >= tau].

Paper Sec. 2.3 and Algorithm 3: ``gamma_t = gamma_1 - (t - 1) / (n - 1) (gamma_1 -
gamma_n)``, ``t`` the 1-based index of the point asked counting the initial points;
``tau`` the ``gamma_t``-quantile of the valid observations (``gamma_t = P(g >= tau)``) and
``z_k = [g_k >= tau]`` (Eq. (separation)). Failed (non-finite) observations never enter
the quantile or the labels.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

__all__ = ["gamma_schedule", "labels", "upper_quantile"]


def gamma_schedule(
    t: Array | int, budget: int, gamma_start: float, gamma_end: float
) -> Float[Array, ""]:
    """Linear decay ``gamma_t = gamma_1 - (t - 1) / (n - 1) (gamma_1 - gamma_n)`` (Alg. 3).

    Args:
        t: 1-based iteration index, clipped to ``[1, budget]``.
        budget: the number of iterations ``n``; with ``n = 1``, ``gamma_1``.
        gamma_start: ``gamma_1``.
        gamma_end: ``gamma_n``.

    Returns:
        ``()`` the proportion of observations labelled positive at iteration ``t``.
    """
    t = jnp.clip(jnp.asarray(t, jnp.float32), 1, budget)
    fraction = (t - 1) / max(budget - 1, 1)
    return gamma_start - fraction * (gamma_start - gamma_end)


def upper_quantile(
    g: Float[Array, " n"], mask: Bool[Array, " n"], gamma: Float[Array, ""] | float
) -> Float[Array, ""]:
    """The threshold ``tau`` with ``gamma = P(g >= tau)`` over the masked values.

    With ``m`` masked values, ``tau`` is the ``k``-th largest of them for
    ``k = clip(ceil(gamma m), 1, m)``: at least one point is positive, and at most a
    ``gamma`` share of them unless ties at ``tau`` (which are all positive) add more.
    Rows outside the mask, and non-finite values, are ignored.

    Args:
        g: ``(n,)`` objective values (to maximise).
        mask: ``(n,)`` rows to consider.
        gamma: target share of positives, in ``(0, 1)``.

    Returns:
        ``()`` ``tau``; ``+inf`` when no row is valid (then every label is 0).
    """
    valid = mask & jnp.isfinite(g)
    m = jnp.sum(valid)
    # 1e-6 keeps float rounding (0.3 * 10 = 3.0000001) from adding a positive.
    k = jnp.clip(jnp.ceil(gamma * m - 1e-6), 1, jnp.maximum(m, 1)).astype(jnp.int32)
    descending = -jnp.sort(-jnp.where(valid, g, -jnp.inf))
    return jnp.where(m > 0, descending[k - 1], jnp.inf)


def labels(
    g: Float[Array, " n"], mask: Bool[Array, " n"], tau: Float[Array, ""]
) -> Bool[Array, " n"]:
    """BORE's labels ``z = [g >= tau]`` (Eq. (separation)); masked-out rows are ``False``.

    ``g`` and ``mask`` are ``(n,)``, ``tau`` ``()``; returns ``(n,)`` booleans (a
    non-finite ``g`` is never positive).
    """
    return mask & jnp.isfinite(g) & (g >= tau)
