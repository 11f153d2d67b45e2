"""Stationary kernels on the unit cube: the paper's squared exponential and Matérn 5/2.

Each is ``k(x (n, d), x' (m, d), lengthscale (d,), signal variance ()) -> (n, m)``,
anisotropic, on the scaled distance ``|(x - x') / l|`` (Sec. 5.2 writes ``diag(l)^2``; we
read ``l`` as lengthscales and ``s^2`` as the signal variance).
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["KERNELS", "Kernel", "matern52_kernel", "se_kernel"]

#: ``k(x (n, d), x' (m, d), lengthscale (d,), signal variance ()) -> (n, m)`` covariances.
Kernel = Callable[
    [Float[Array, "n d"], Float[Array, "m d"], Float[Array, " d"], Float[Array, ""]],
    Float[Array, "n m"],
]


def _scaled_sq_dist(
    x1: Float[Array, "n d"], x2: Float[Array, "m d"], lengthscale: Float[Array, " d"]
) -> Float[Array, "n m"]:
    diff = (x1[:, None, :] - x2[None, :, :]) / lengthscale
    return jnp.sum(diff**2, axis=-1)


def se_kernel(
    x1: Float[Array, "n d"],
    x2: Float[Array, "m d"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
) -> Float[Array, "n m"]:
    """Anisotropic squared-exponential kernel ``s^2 exp(-1/2 |(x - x') / l|^2)`` (Sec. 5.2)."""
    return signal_var * jnp.exp(-0.5 * _scaled_sq_dist(x1, x2, lengthscale))


def matern52_kernel(
    x1: Float[Array, "n d"],
    x2: Float[Array, "m d"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
) -> Float[Array, "n m"]:
    """Anisotropic Matérn 5/2 kernel ``s^2 (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r)``.

    ``r = |(x - x') / l|``, floored at 1e-6 inside the square root, so its gradient is
    finite on the diagonal (R&W 2006, Eq. 4.17).
    """
    r2 = _scaled_sq_dist(x1, x2, lengthscale)
    sqrt5r = jnp.sqrt(5.0 * jnp.maximum(r2, 1e-12))
    return signal_var * (1.0 + sqrt5r + (5.0 / 3.0) * r2) * jnp.exp(-sqrt5r)


#: ``kernel`` options by name: the paper's squared exponential, or Matern 5/2.
KERNELS: dict[str, Kernel] = {"se": se_kernel, "matern52": matern52_kernel}
