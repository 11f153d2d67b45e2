"""The GP's hyper-parameters: bounds, unconstrained packing, priors, input warp, prior mean.

Hyper-parameters ``(l, s^2, sigma_n^2)`` are fitted unconstrained and mapped into their
bounds (for targets standardised to unit variance on ``[0, 1]^d``) by a sigmoid in log
space (:func:`unpack_homoscedastic`). ``hyper_prior="flat"`` is the paper's bounded
maximum marginal likelihood (ML-II); ``"informative"`` adds weakly informative priors
(:func:`log_prior`). The ``(2 d + 2,)`` extra parameters (:func:`unpack_extra`) are the
optional Kumaraswamy input warp (Snoek et al. 2014) and quadratic prior mean.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = [
    "HYPER_PRIORS",
    "INPUT_WARPS",
    "LENGTHSCALE_BOUNDS",
    "MEAN_CURVATURE_BOUNDS",
    "NOISE_VAR_BOUNDS",
    "PRIOR_MEANS",
    "SIGNAL_VAR_BOUNDS",
    "WARP_BOUNDS",
    "kumaraswamy_warp",
    "log_extra_prior",
    "log_prior",
    "prior_mean_at",
    "unpack_extra",
    "unpack_homoscedastic",
    "warp_inputs",
]

#: Bounds of the lengthscales (standardised targets on ``[0, 1]^d``).
LENGTHSCALE_BOUNDS = (1e-2, 1e1)
#: Bounds of the signal variance.
SIGNAL_VAR_BOUNDS = (1e-2, 1e2)
#: Bounds of the (constant) noise variance; its low end floors the heteroscedastic noise.
NOISE_VAR_BOUNDS = (1e-4, 2.0)
#: Bounds of the Kumaraswamy warp's concentrations ``a, b`` (1: no warp).
WARP_BOUNDS = (0.25, 4.0)
#: Variance of the LogNormal(0, .) prior on ``a, b`` under ``hyper_prior="informative"``
#: (BoTorch's ``Warp`` input transform's default concentration prior).
WARP_LOG_VAR = 0.75
# The warp is evaluated on [eps, 1 - eps] and rescaled, so its gradients stay finite.
_WARP_EPS = 1e-6
#: Bounds of the quadratic prior mean's curvature ``c``.
MEAN_CURVATURE_BOUNDS = (1e-3, 1e1)
#: ``hyper_prior`` options: bounded maximum likelihood, or MAP under Optuna-like priors.
HYPER_PRIORS = ("flat", "informative")
#: ``input_warp`` options: none, or a fitted Kumaraswamy CDF per input (Snoek et al. 2014).
INPUT_WARPS = ("none", "kumaraswamy")
#: ``prior_mean`` options: zero, or a fitted quadratic ``m0 - c |x - 1/2|^2``.
PRIOR_MEANS = ("zero", "quadratic")


def _from_unit(u: Float[Array, "*b"], bounds: tuple[float, float]) -> Float[Array, "*b"]:
    """Map ``u`` in R to ``[low, high]`` uniformly in log space (``u = 0`` at the centre)."""
    low, high = math.log(bounds[0]), math.log(bounds[1])
    return jnp.exp(low + (high - low) * jax.nn.sigmoid(u))


def unpack_homoscedastic(
    hyper: Float[Array, " p"],
) -> tuple[Float[Array, " d"], Float[Array, ""], Float[Array, ""]]:
    """Unconstrained ``(d + 2,)`` vector to ``(lengthscale (d,), signal_var, noise_var)``.

    Each is mapped into its bounds (``LENGTHSCALE_BOUNDS``, ``SIGNAL_VAR_BOUNDS``,
    ``NOISE_VAR_BOUNDS``) by a sigmoid in log space, so the fit is unconstrained.
    """
    return (
        _from_unit(hyper[:-2], LENGTHSCALE_BOUNDS),
        _from_unit(hyper[-2], SIGNAL_VAR_BOUNDS),
        _from_unit(hyper[-1], NOISE_VAR_BOUNDS),
    )


def kumaraswamy_warp(
    x: Float[Array, "*b d"], a: Float[Array, " d"], b: Float[Array, " d"]
) -> Float[Array, "*b d"]:
    """Kumaraswamy CDF ``1 - (1 - x^a)^b`` of each input (Snoek et al. 2014's input warping).

    Monotone increasing for ``a, b > 0``; ``a = b = 1`` is the identity. It is evaluated
    at ``eps + (1 - 2 eps) x`` (``eps = 1e-6``, as BoTorch's ``Warp`` does, so that its
    gradients stay finite at the faces) and rescaled so that 0 maps to 0 and 1 to 1
    exactly: ``[0, 1]`` onto ``[0, 1]``.
    """

    def cdf(u):
        return 1.0 - (1.0 - u**a) ** b

    low, high = cdf(_WARP_EPS), cdf(1.0 - _WARP_EPS)
    return (cdf(_WARP_EPS + (1.0 - 2.0 * _WARP_EPS) * x) - low) / (high - low)


def unpack_extra(
    extra: Float[Array, " q"],
) -> tuple[Float[Array, " d"], Float[Array, " d"], Float[Array, ""], Float[Array, ""]]:
    """Unconstrained ``(2 d + 2,)`` extra parameters to ``(a, b, m0, c)``.

    ``a, b`` (``(d,)`` each): the Kumaraswamy warp's concentrations within ``WARP_BOUNDS``
    (zero maps to 1, no warp); ``m0``: the quadratic prior mean's constant (unbounded);
    ``c``: its curvature within ``MEAN_CURVATURE_BOUNDS``.
    """
    dim = (extra.shape[0] - 2) // 2
    return (
        _from_unit(extra[:dim], WARP_BOUNDS),
        _from_unit(extra[dim : 2 * dim], WARP_BOUNDS),
        extra[-2],
        _from_unit(extra[-1], MEAN_CURVATURE_BOUNDS),
    )


def warp_inputs(
    x: Float[Array, "*b d"], extra: Float[Array, " q"] | None, input_warp: str
) -> Float[Array, "*b d"]:
    """``x`` under ``input_warp`` (one of :data:`INPUT_WARPS`) with ``extra``'s parameters."""
    if input_warp == "none":
        return x
    a, b, _, _ = unpack_extra(extra)
    return kumaraswamy_warp(x, a, b)


def prior_mean_at(
    x: Float[Array, "*b d"], extra: Float[Array, " q"] | None, prior_mean: str
) -> Float[Array, "*b"]:
    """The GP's prior mean at ``x``: zero, or ``m0 - c |x - 1/2|^2`` (``"quadratic"``).

    The quadratic mean (``c > 0``) is highest at the cube's centre and lowest at its
    corners, the prior DNGO (Snoek et al. 2015) and BOCK (Oh et al. 2018) use against the
    over-exploration of the search box's boundary: far from the data the posterior mean
    returns to it, so an unexplored corner is no longer as promising as the centre.
    """
    if prior_mean == "zero":
        return jnp.zeros(x.shape[:-1])
    _, _, m0, c = unpack_extra(extra)
    return m0 - c * jnp.sum((x - 0.5) ** 2, axis=-1)


def log_extra_prior(
    extra: Float[Array, " q"], hyper_prior: str, input_warp: str
) -> Float[Array, ""]:
    """LogNormal(0, 0.75) log density (up to a constant) of the warp's ``a, b`` under
    ``"informative"``; zero otherwise (the quadratic mean has no prior beyond its bound)."""
    if hyper_prior == "flat" or input_warp == "none":
        return jnp.zeros(())
    a, b, _, _ = unpack_extra(extra)
    return -jnp.sum(jnp.log(a) ** 2 + jnp.log(b) ** 2) / (2.0 * WARP_LOG_VAR)


def log_prior(
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
    noise_var: Float[Array, ""],
    hyper_prior: str,
) -> Float[Array, ""]:
    """Log density (up to a constant) of the hyper-parameters' prior.

    ``"flat"``: zero, so the fit is the paper's bounded maximum marginal likelihood.
    ``"informative"``: the weakly informative priors of Optuna's GP sampler
    (``optuna/_gp/prior.py``), written here for our parameters: with ``r = l^-2`` each
    inverse squared lengthscale contributes ``-(0.1 / r + 0.1 r)`` (a mode at ``l = 1``,
    the cube's width, penalising both ``l -> 0`` and ``l -> inf``),
    ``s^2 ~ Gamma(2, 1)`` and ``sigma_n^2 ~ Gamma(1.1, 30)`` (shape, rate), for
    standardised targets.

    Args:
        lengthscale: ``(d,)`` kernel lengthscales.
        signal_var: ``()`` kernel variance.
        noise_var: ``()`` (constant) observation-noise variance.
        hyper_prior: one of :data:`HYPER_PRIORS`.
    """
    if hyper_prior == "flat":
        return jnp.zeros(())
    inverse_sq = lengthscale**-2

    def gamma(value, shape, rate):
        return (shape - 1.0) * jnp.log(value) - rate * value

    return (
        -jnp.sum(0.1 / inverse_sq + 0.1 * inverse_sq)
        + gamma(signal_var, 2.0, 1.0)
        + gamma(noise_var, 1.1, 30.0)
    )
