"""Gaussian-process regression on a masked buffer: targets, posterior, prediction, fit.

The model of Sec. 5.2 of the paper, on inputs in ``[0, 1]^d`` and targets standardised
over the valid (told, finite) observations. Rows of the observation buffer that are
unused or failed (non-finite ``g``) are decoupled from the rest: their kernel rows and
columns are zero, their diagonal one and their standardised target zero, so they add
nothing to the marginal likelihood and the posterior ignores them exactly. Cholesky
solves go through :mod:`amppi.workarounds.linalg`.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from amppi.optim.base import Observations, valid_mask
from amppi.optim.gp.hyperparameters import (
    log_extra_prior,
    log_prior,
    prior_mean_at,
    unpack_homoscedastic,
    warp_inputs,
)
from amppi.optim.gp.kernels import Kernel, se_kernel
from amppi.optim.lbfgs import multistart_minimise
from amppi.workarounds import linalg

__all__ = [
    "JITTER",
    "Posterior",
    "TargetScale",
    "fit_homoscedastic",
    "fit_homoscedastic_extended",
    "homoscedastic_posterior",
    "log_marginal_likelihood",
    "posterior",
    "predict",
    "standardise",
    "target_scale",
]

#: Added to the diagonal of every valid row, for float32 Cholesky factorisations.
JITTER = 1e-6


class Posterior(NamedTuple):
    """A GP conditioned on a masked buffer, ready for :func:`predict`.

    Attributes:
        x: ``(n, d)`` inputs.
        mask: ``(n,)`` rows that take part.
        chol: ``(n, n)`` lower Cholesky factor of the masked ``K + diag(noise)``
            (Rasmussen & Williams 2006, Alg. 2.1).
        alpha: ``(n,)`` ``K^-1 y``.
        lengthscale: ``(d,)`` kernel lengthscales ``l``.
        signal_var: ``()`` kernel variance ``s^2``.
    """

    x: Float[Array, "n d"]
    mask: Bool[Array, " n"]
    chol: Float[Array, "n n"]
    alpha: Float[Array, " n"]
    lengthscale: Float[Array, " d"]
    signal_var: Float[Array, ""]


class TargetScale(NamedTuple):
    """The affine map from objective values to the GP's targets, ``y = (g - shift) / scale``.

    Attributes:
        shift: ``()`` the mean of the valid ``g`` it was computed from.
        scale: ``()`` their standard deviation (one for a constant target).
    """

    shift: Float[Array, ""]
    scale: Float[Array, ""]


def target_scale(g: Float[Array, " n"], mask: Bool[Array, " n"]) -> TargetScale:
    """The mean and standard deviation of ``g`` over the ``(n,)`` valid rows ``mask``.

    A constant (or empty) target keeps unit scale.
    """
    count = jnp.maximum(jnp.sum(mask), 1)
    g = jnp.where(mask, g, 0.0)
    mean = jnp.sum(g) / count
    std = jnp.sqrt(jnp.sum(jnp.where(mask, (g - mean) ** 2, 0.0)) / count)
    return TargetScale(mean, jnp.where(std > 1e-12, std, 1.0))


def standardise(
    obs: Observations, scale: TargetScale | None = None
) -> tuple[Float[Array, " n"], Bool[Array, " n"]]:
    """Targets ``(g - shift) / scale`` over the valid rows of ``obs``.

    Args:
        obs: the observation buffer.
        scale: the map to apply; ``None``: the buffer's own :func:`target_scale` (zero
            mean and unit variance over its valid rows).

    Returns:
        ``(y, mask)``: ``(n,)`` standardised targets (zero on invalid rows) and ``(n,)``
        the valid mask.
    """
    mask = valid_mask(obs)
    if scale is None:
        scale = target_scale(obs.g, mask)
    return jnp.where(mask, (obs.g - scale.shift) / scale.scale, 0.0), mask


def _covariance(
    x: Float[Array, "n d"],
    mask: Bool[Array, " n"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
    noise_var: Float[Array, " n"],
    kernel: Kernel,
) -> Float[Array, "n n"]:
    """``K + diag(noise)`` on valid rows; identity rows and columns elsewhere."""
    both = mask[:, None] & mask[None, :]
    cov = jnp.where(both, kernel(x, x, lengthscale, signal_var), 0.0)
    return cov + jnp.diag(jnp.where(mask, noise_var + JITTER, 1.0))


def posterior(
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
    noise_var: Float[Array, " n"],
    kernel: Kernel = se_kernel,
) -> Posterior:
    """Condition the GP on the valid rows of ``(x, y)`` with per-row noise variances.

    Args:
        x: ``(n, d)`` inputs.
        y: ``(n,)`` targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        lengthscale: ``(d,)`` kernel lengthscales.
        signal_var: ``()`` kernel variance.
        noise_var: ``(n,)`` observation-noise variances (ignored on invalid rows).
        kernel: one of :data:`KERNELS`' values.
    """
    cov = _covariance(x, mask, lengthscale, signal_var, noise_var, kernel)
    chol = linalg.cholesky(cov)
    alpha = linalg.cho_solve(chol, y)
    return Posterior(x, mask, chol, alpha, lengthscale, signal_var)


def homoscedastic_posterior(
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    hyper: Float[Array, " h"],
    kernel: Kernel = se_kernel,
) -> Posterior:
    """:func:`posterior` under packed homoscedastic hyper-parameters (one noise variance).

    Args:
        x, y, mask: as :func:`posterior`'s, ``(n, d)``, ``(n,)``, ``(n,)``.
        hyper: ``(d + 2,)`` packed ``(log l, log s^2, log sigma_n^2)``
            (:func:`unpack_homoscedastic`).
        kernel: one of :data:`KERNELS`' values.
    """
    lengthscale, signal_var, noise_var = unpack_homoscedastic(hyper)
    return posterior(x, y, mask, lengthscale, signal_var, jnp.full(y.shape, noise_var), kernel)


def log_marginal_likelihood(post: Posterior, y: Float[Array, " n"]) -> Float[Array, ""]:
    """``log p(y | X)`` over the valid rows (Rasmussen & Williams 2006, Eq. 2.30)."""
    count = jnp.sum(post.mask)
    return (
        -0.5 * jnp.dot(y, post.alpha)
        - jnp.sum(jnp.log(jnp.diag(post.chol)))
        - 0.5 * count * math.log(2.0 * math.pi)
    )


def predict(
    post: Posterior, x_star: Float[Array, "m d"], kernel: Kernel = se_kernel
) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
    """Mean and variance of the latent function at ``x_star`` (R&W 2006, Eqs. 2.25-2.26).

    ``kernel`` must be the one ``post`` was conditioned with.

    Returns:
        ``(mean, var)``, each ``(m,)``; the variance excludes observation noise.
    """
    k_star = jnp.where(
        post.mask[None, :], kernel(x_star, post.x, post.lengthscale, post.signal_var), 0.0
    )
    mean = k_star @ post.alpha
    v = linalg.solve_triangular(post.chol, k_star.T)
    var = post.signal_var - jnp.sum(v**2, axis=0)
    return mean, jnp.maximum(var, 1e-12)


def fit_homoscedastic(
    key: Array,
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    init: Float[Array, " p"],
    num_restarts: int,
    num_steps: int,
    *,
    kernel: Kernel = se_kernel,
    hyper_prior: str = "flat",
    input_warp: str = "none",
    prior_mean: str = "zero",
    extra_init: Float[Array, " q"] | None = None,
) -> Float[Array, " p"] | tuple[Float[Array, " p"], Float[Array, " q"]]:
    """Maximum marginal likelihood (or MAP) of the homoscedastic GP by multi-start L-BFGS.

    With ``extra_init``, the ``(2 d + 2,)`` extra parameters (:func:`unpack_extra`: the
    input warp and the quadratic prior mean, those the options leave unused having no
    effect) are fitted jointly with the kernel's.

    Args:
        key: PRNG key for the random starts.
        x: ``(n, d)`` inputs.
        y: ``(n,)`` standardised targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        init: ``(d + 2,)`` unconstrained warm start, the first start (with
            ``extra_init`` appended).
        num_restarts: number of starts; the others are ``N(0, I)`` in unconstrained space.
        num_steps: L-BFGS iterations per start.
        kernel: one of :data:`KERNELS`' values.
        hyper_prior: one of :data:`HYPER_PRIORS` (:func:`log_prior`).
        input_warp: one of :data:`INPUT_WARPS` (needs ``extra_init`` unless ``"none"``).
        prior_mean: one of :data:`PRIOR_MEANS` (needs ``extra_init`` unless ``"zero"``).
        extra_init: ``(2 d + 2,)`` unconstrained extra parameters to fit, or ``None``.

    Returns:
        ``(d + 2,)`` the best unconstrained hyper-parameters found; with ``extra_init``,
        ``(hyper, extra)``.

    Raises:
        ValueError: ``input_warp`` or ``prior_mean`` set without ``extra_init``.
    """
    if extra_init is None and (input_warp != "none" or prior_mean != "zero"):
        raise ValueError(
            f"input_warp={input_warp!r} and prior_mean={prior_mean!r} fit extra parameters: "
            "pass extra_init"
        )
    size = init.shape[0]

    def negative_log_posterior(theta):
        hyper = theta if extra_init is None else theta[:size]
        lengthscale, signal_var, noise_var = unpack_homoscedastic(hyper)
        noise = jnp.full(y.shape, noise_var)
        prior = log_prior(lengthscale, signal_var, noise_var, hyper_prior)
        if extra_init is None:
            post = posterior(x, y, mask, lengthscale, signal_var, noise, kernel)
            return -log_marginal_likelihood(post, y) - prior
        extra = theta[size:]
        resid = jnp.where(mask, y - prior_mean_at(x, extra, prior_mean), 0.0)
        post = posterior(
            warp_inputs(x, extra, input_warp), resid, mask, lengthscale, signal_var, noise, kernel
        )
        prior = prior + log_extra_prior(extra, hyper_prior, input_warp)
        return -log_marginal_likelihood(post, resid) - prior

    start = init if extra_init is None else jnp.concatenate([init, extra_init])
    starts = jax.random.normal(key, (num_restarts, start.shape[0])).at[0].set(start)
    best, _ = multistart_minimise(negative_log_posterior, starts, num_steps)
    return best if extra_init is None else (best[:size], best[size:])


def fit_homoscedastic_extended(
    key: Array,
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    init: Float[Array, " p"],
    extra_init: Float[Array, " q"],
    num_restarts: int,
    num_steps: int,
    **options: Any,
) -> tuple[Float[Array, " p"], Float[Array, " q"]]:
    """Deprecated: :func:`fit_homoscedastic` with ``extra_init`` (the same fit).

    Returns:
        ``(hyper, extra)``, unconstrained.
    """
    warnings.warn(
        "fit_homoscedastic_extended is deprecated: fit_homoscedastic(..., extra_init=...)",
        DeprecationWarning,
        stacklevel=2,
    )
    return fit_homoscedastic(
        key, x, y, mask, init, num_restarts, num_steps, extra_init=extra_init, **options
    )
