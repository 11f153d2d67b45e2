"""GP-BO's acquisition functions beyond the paper's UCB: log expected improvement."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["log_expected_improvement"]

# log EI's asymptotic branch below this z (Ament et al. 2023, Eq. 9, as a series).
_LOGEI_SERIES_BELOW = -8.0


def log_expected_improvement(
    mean: Float[Array, "*b"], var: Float[Array, "*b"], best: Float[Array, ""]
) -> Float[Array, "*b"]:
    """``log E[max(f - best, 0)]`` for ``f ~ N(mean, var)``: log EI, finite far below ``best``.

    ``EI = sigma h(z)`` with ``z = (mean - best) / sigma`` and ``h(z) = phi(z) + z Phi(z)``
    (Jones et al. 1998). ``log h`` is computed directly for ``z >= -8`` and for lower ``z``
    from the asymptotic series ``h(z) = phi(z) z^-2 (1 - 3 z^-2 + 15 z^-4 - 105 z^-6 +
    945 z^-8 ...)`` (relative error about 1e-5 at ``z = -8``, less below), so that, as in
    Ament et al. 2023's logEI (Optuna's ``GPSampler``), it neither underflows in float32
    nor loses its gradient where EI is tiny.
    """
    sd = jnp.sqrt(var)
    z = (mean - best) / sd
    # Each branch sees only its own side of the switch, so neither makes a NaN gradient.
    z_direct = jnp.maximum(z, _LOGEI_SERIES_BELOW)
    direct = jnp.log(
        jnp.exp(-0.5 * z_direct**2) / math.sqrt(2.0 * math.pi)
        + z_direct * jax.scipy.special.ndtr(z_direct)
    )
    z_tail = jnp.minimum(z, _LOGEI_SERIES_BELOW)
    inv2 = z_tail**-2
    series = 1.0 + inv2 * (-3.0 + inv2 * (15.0 + inv2 * (-105.0 + 945.0 * inv2)))
    tail = -0.5 * z_tail**2 - 0.5 * math.log(2.0 * math.pi) + jnp.log(inv2 * series)
    return jnp.log(sd) + jnp.where(z >= _LOGEI_SERIES_BELOW, direct, tail)
