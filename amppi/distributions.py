"""The Gamma distribution over uncertain physics, parameterised by mean and std.

Paper section 5.2: a parameter theta > 0 with mean mu and std sigma follows
``Gamma(alpha, beta)`` with ``alpha = mu^2 / sigma^2`` and ``beta = mu / sigma^2``
(shape and rate). psi = (mu, sigma) per uncertain parameter is what the outer loop
tunes; it is a traced pytree, so a new psi never recompiles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from amppi.checks import check_choice

__all__ = [
    "THETA_SAMPLERS",
    "GammaParams",
    "gamma_shape_rate",
    "sample_theta",
    "standard_gamma_mt",
    "validate_gamma",
]


class GammaParams(NamedTuple):
    """psi: the mean and std of each of the ``P`` uncertain parameters, both ``(P,)``.

    Eq. (5): MPPI draws one ``theta_k ~ Gamma(psi)`` per rollout. A traced pytree: a
    new psi never recompiles. Leading batch axes, ``(..., P)``, are allowed where a
    function vmaps over candidates (:meth:`amppi.envs.Task.decode`).

    Example:
        >>> psi = GammaParams.create(mean=[1.0, 0.3], std=[0.1, 0.05])  # P = 2
        >>> psi.mean.shape
        (2,)
        >>> alpha, beta = gamma_shape_rate(psi)  # sample_theta(key, psi, K): (K, P)
        >>> [round(a, 3) for a in alpha.tolist()]  # (mu / sigma)^2
        [100.0, 36.0]
    """

    mean: Float[Array, " P"]
    std: Float[Array, " P"]

    @classmethod
    def create(cls, mean: Sequence[float] | Array, std: Sequence[float] | Array) -> GammaParams:
        """Validated constructor from concrete values (Python, before any jit).

        Raises:
            ValueError: as :func:`validate_gamma`.
        """
        validate_gamma(mean, std)
        return cls(
            jnp.atleast_1d(jnp.asarray(mean, float)), jnp.atleast_1d(jnp.asarray(std, float))
        )


def validate_gamma(mean: Sequence[float] | Array, std: Sequence[float] | Array) -> None:
    """Raise ``ValueError`` naming the entry unless every mean and std is finite and > 0.

    ``mean`` and ``std`` are ``(P,)`` (or scalars) of equal length, else ``ValueError``.
    """
    means = [float(v) for v in jnp.atleast_1d(jnp.asarray(mean, float))]
    stds = [float(v) for v in jnp.atleast_1d(jnp.asarray(std, float))]
    if len(means) != len(stds):
        raise ValueError(f"Gamma mean has {len(means)} entries but std has {len(stds)}")
    for field, values in (("mean", means), ("std", stds)):
        for i, v in enumerate(values):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Gamma {field}[{i}] must be finite and > 0, got {v!r}")


def gamma_shape_rate(psi: GammaParams) -> tuple[Float[Array, " P"], Float[Array, " P"]]:
    """``(alpha, beta) = (mu^2 / sigma^2, mu / sigma^2)`` (paper section 5.2), each ``(P,)``.

    Shape and rate of the Gamma with mean ``psi.mean`` and std ``psi.std``: its mean is
    ``alpha / beta = mu`` and its variance ``alpha / beta^2 = sigma^2``.
    """
    variance = psi.std**2
    return psi.mean**2 / variance, psi.mean / variance


#: The ``sampler`` names :func:`sample_theta` (and ``MPPIConfig.theta_sampler``) accept.
THETA_SAMPLERS = ("jax", "marsaglia-tsang")


def standard_gamma_mt(
    key: Array, alpha: Float[Array, " P"], shape: tuple[int, int], proposals: int = 4
) -> Float[Array, "num P"]:
    """Exact ``Gamma(alpha, 1)`` draws of ``shape = (num, P)`` by Marsaglia and Tsang (2000).

    For ``a = alpha + 1`` (the boost ``Gamma(alpha) = Gamma(alpha + 1) U^(1 / alpha)``
    makes every shape valid), ``d = a - 1/3``, ``c = 1 / sqrt(9 d)``: ``x ~ N(0, 1)``,
    ``v = (1 + c x)^3`` is accepted when ``v > 0`` and ``log u < x^2 / 2 + d - d v + d log
    v``, and ``d v`` is then an exact ``Gamma(a)`` draw. ``proposals`` candidates per draw
    are made in one batch and the first accepted is kept (acceptance is above 95 % for
    every ``a >= 1``); the rare draws with none accepted are redrawn in a
    ``lax.while_loop`` until they are, so the result is exact whatever ``proposals``.

    Not reparameterised (the accepted proposal's index is discrete): for gradients with
    respect to psi use :func:`sample_theta`'s default, ``jax.random.gamma``.
    """
    num, dim = shape
    boosted = alpha + 1.0
    d = boosted - 1.0 / 3.0
    c = 1.0 / jnp.sqrt(9.0 * d)

    def propose(key: Array) -> tuple[Array, Array]:
        normal_key, uniform_key = jax.random.split(key)
        x = jax.random.normal(normal_key, (proposals, num, dim), alpha.dtype)
        log_u = jnp.log(jax.random.uniform(uniform_key, (proposals, num, dim), alpha.dtype))
        v = (1.0 + c * x) ** 3
        safe_v = jnp.where(v > 0, v, 1.0)
        accepted = (v > 0) & (log_u < 0.5 * x**2 + d - d * safe_v + d * jnp.log(safe_v))
        first = jnp.argmax(accepted, axis=0)
        value = jnp.take_along_axis(d * safe_v, first[None], axis=0)[0]
        return value, jnp.any(accepted, axis=0)

    boost_key, first_key, retry_key = jax.random.split(key, 3)
    value, done = propose(first_key)

    def retry(carry):
        key, value, done = carry
        key, draw_key = jax.random.split(key)
        new_value, new_done = propose(draw_key)
        return key, jnp.where(done, value, new_value), done | new_done

    _, value, _ = jax.lax.while_loop(
        lambda carry: ~jnp.all(carry[2]), retry, (retry_key, value, done)
    )
    uniform = jax.random.uniform(boost_key, shape, alpha.dtype, minval=jnp.finfo(alpha.dtype).tiny)
    return value * uniform ** (1.0 / alpha)


def sample_theta(
    key: Array, psi: GammaParams, num: int, sampler: str = "jax"
) -> Float[Array, "num P"]:
    """Draw ``num`` independent theta vectors, ``theta[k, p] ~ Gamma(alpha_p, beta_p)``.

    ``sampler = "jax"`` (the default): ``jax.random.gamma``, reparameterised (implicit
    reparameterisation; the rate enters as a scale, ``x / beta``).
    ``"marsaglia-tsang"``: :func:`standard_gamma_mt`, the same distribution exactly from
    other random numbers, cheaper on a CPU (the timings are in ``benchmarks/``), not
    reparameterised.

    Args:
        key: PRNG key.
        psi: ``(P,)`` mean and std.
        num: K, the number of draws.
        sampler: one of :data:`THETA_SAMPLERS`.

    Returns:
        ``(num, P)`` positive draws, row ``k`` the theta of rollout ``k``.

    Raises:
        ValueError: an unknown ``sampler``.
    """
    check_choice("sampler", sampler, THETA_SAMPLERS)
    alpha, beta = gamma_shape_rate(psi)
    shape = (num, alpha.shape[0])
    if sampler == "jax":
        standard = jax.random.gamma(key, alpha, shape=shape, dtype=alpha.dtype)
    else:  # "marsaglia-tsang"
        standard = standard_gamma_mt(key, alpha, shape)
    return standard / beta
