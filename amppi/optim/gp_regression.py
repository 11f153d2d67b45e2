"""Gaussian-process regression for the GP-BO baselines: kernels, priors, posterior and fits.

The model of Sec. 5.2 of the paper, on inputs in ``[0, 1]^d`` and targets standardised
over the valid (told, finite) observations, with zero prior mean:

* an anisotropic stationary kernel, the paper's squared exponential
  ``k(x, x') = s^2 exp(-1/2 (x - x')^T diag(l)^-2 (x - x'))`` (Sec. 5.2 writes
  ``diag(l)^2``; we read ``l`` as lengthscales, ``s^2`` as the signal variance) or
  Matérn 5/2 on the same scaled distance;
* hyper-parameters ``(l, s^2, sigma_n^2)`` by maximum marginal likelihood within the
  bounds below (the paper's ML-II, ``hyper_prior="flat"``) or by MAP under weakly
  informative priors (``"informative"``, :func:`log_prior`), by multi-start L-BFGS
  (:mod:`amppi.optim.lbfgs`).

Rows of the observation buffer that are unused or failed (non-finite ``g``) are
decoupled from the rest: their kernel rows and columns are zero, their diagonal one and
their standardised target zero, so they add nothing to the marginal likelihood and the
posterior ignores them exactly.

The heteroscedastic model replaces the constant noise variance by a parametric
input-dependent one, after Guzman et al. (2020), who tune stochastic MPC by
heteroscedastic BO with parametric noise models fitted with the GP's hyper-parameters.
Ours is log-quadratic,

    log sigma_n^2(x) = c + w^T (x - 1/2) + v^T (x - 1/2)^2,            (elementwise square)

fitted jointly with the kernel hyper-parameters by MAP estimation in numpyro
(:func:`heteroscedastic_model`; SVI with an ``AutoDelta`` guide and Adam, a fixed number
of steps under ``lax.scan``), starting from the homoscedastic fit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist
import optax
from jaxtyping import Array, Bool, Float
from numpyro.infer import SVI, Trace_ELBO
from numpyro.infer.autoguide import AutoDelta
from numpyro.infer.initialization import init_to_value
from numpyro.optim import optax_to_numpyro

from amppi.optim.base import Observations, valid_mask
from amppi.optim.lbfgs import multistart_minimise
from amppi.runtime import linalg

__all__ = [
    "HYPER_PRIORS",
    "INPUT_WARPS",
    "JITTER",
    "PRIOR_MEANS",
    "KERNELS",
    "HeteroscedasticFit",
    "Kernel",
    "Posterior",
    "TargetScale",
    "fit_heteroscedastic",
    "fit_homoscedastic",
    "fit_homoscedastic_extended",
    "kumaraswamy_warp",
    "heteroscedastic_model",
    "heteroscedastic_noise_var",
    "log_marginal_likelihood",
    "log_prior",
    "matern52_kernel",
    "homoscedastic_posterior",
    "posterior",
    "predict",
    "prior_mean_at",
    "se_kernel",
    "standardise",
    "target_scale",
    "unpack_extra",
    "unpack_homoscedastic",
    "warp_inputs",
]

# Bounds of the hyper-parameters, for targets standardised to unit variance on [0, 1]^d.
LENGTHSCALE_BOUNDS = (1e-2, 1e1)
SIGNAL_VAR_BOUNDS = (1e-2, 1e2)
NOISE_VAR_BOUNDS = (1e-4, 2.0)
#: Added to the diagonal of every valid row, for float32 Cholesky factorisations.
JITTER = 1e-6
# Scale of the Normal prior on the heteroscedastic noise model's slopes w and curvatures v.
NOISE_COEF_SCALE = 3.0
# Bounds of the Kumaraswamy warp's concentrations a, b (Snoek et al. 2014; 1 = no warp).
WARP_BOUNDS = (0.25, 4.0)
# Variance of the LogNormal(0, .) prior on a and b under hyper_prior="informative"
# (BoTorch's ``Warp`` input transform's default concentration prior).
WARP_LOG_VAR = 0.75
# The warp is evaluated on [eps, 1 - eps] and rescaled, so its gradients stay finite.
_WARP_EPS = 1e-6
# Bounds of the quadratic prior mean's curvature c (standardised targets).
MEAN_CURVATURE_BOUNDS = (1e-3, 1e1)
# Fits never start on a bound, where the interval transform is infinite.
_BOUND_MARGIN = 1e-3

#: ``k(x (n, d), x' (m, d), lengthscale (d,), signal variance ()) -> (n, m)`` covariances.
Kernel = Callable[
    [Float[Array, "n d"], Float[Array, "m d"], Float[Array, " d"], Float[Array, ""]],
    Float[Array, "n m"],
]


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


class HeteroscedasticFit(NamedTuple):
    """MAP hyper-parameters of the heteroscedastic GP.

    Attributes:
        lengthscale: ``(d,)`` kernel lengthscales.
        signal_var: ``()`` kernel variance.
        noise_coef: ``(1 + 2 d,)`` ``(c, w, v)`` of the log-quadratic noise model.
    """

    lengthscale: Float[Array, " d"]
    signal_var: Float[Array, ""]
    noise_coef: Float[Array, " q"]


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
#: ``hyper_prior`` options: bounded maximum likelihood, or MAP under Optuna-like priors.
HYPER_PRIORS = ("flat", "informative")
#: ``input_warp`` options: none, or a fitted Kumaraswamy CDF per input (Snoek et al. 2014).
INPUT_WARPS = ("none", "kumaraswamy")
#: ``prior_mean`` options: zero, or a fitted quadratic ``m0 - c |x - 1/2|^2``.
PRIOR_MEANS = ("zero", "quadratic")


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


def _log_extra_prior(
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
) -> Float[Array, " p"]:
    """Maximum marginal likelihood (or MAP) of the homoscedastic GP by multi-start L-BFGS.

    Args:
        key: PRNG key for the random starts.
        x: ``(n, d)`` inputs.
        y: ``(n,)`` standardised targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        init: ``(d + 2,)`` unconstrained warm start, the first start.
        num_restarts: number of starts; the others are ``N(0, I)`` in unconstrained space.
        num_steps: L-BFGS iterations per start.
        kernel: one of :data:`KERNELS`' values.
        hyper_prior: one of :data:`HYPER_PRIORS` (:func:`log_prior`).

    Returns:
        ``(d + 2,)`` the best unconstrained hyper-parameters found.
    """

    def negative_log_posterior(hyper):
        lengthscale, signal_var, noise_var = unpack_homoscedastic(hyper)
        noise = jnp.full(y.shape, noise_var)
        post = posterior(x, y, mask, lengthscale, signal_var, noise, kernel)
        prior = log_prior(lengthscale, signal_var, noise_var, hyper_prior)
        return -log_marginal_likelihood(post, y) - prior

    starts = jax.random.normal(key, (num_restarts, init.shape[0])).at[0].set(init)
    best, _ = multistart_minimise(negative_log_posterior, starts, num_steps)
    return best


def fit_homoscedastic_extended(
    key: Array,
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    init: Float[Array, " p"],
    extra_init: Float[Array, " q"],
    num_restarts: int,
    num_steps: int,
    *,
    kernel: Kernel = se_kernel,
    hyper_prior: str = "flat",
    input_warp: str = "none",
    prior_mean: str = "zero",
) -> tuple[Float[Array, " p"], Float[Array, " q"]]:
    """:func:`fit_homoscedastic` with an input warp and / or a quadratic prior mean.

    The kernel's hyper-parameters and the ``(2 d + 2,)`` extra parameters
    (:func:`unpack_extra`; those an option leaves unused have no effect) are fitted
    jointly, from ``(init, extra_init)`` and ``num_restarts - 1`` ``N(0, I)`` starts.

    Returns:
        ``(hyper, extra)``, unconstrained.
    """
    size = init.shape[0]

    def negative_log_posterior(theta):
        hyper, extra = theta[:size], theta[size:]
        lengthscale, signal_var, noise_var = unpack_homoscedastic(hyper)
        resid = jnp.where(mask, y - prior_mean_at(x, extra, prior_mean), 0.0)
        noise = jnp.full(y.shape, noise_var)
        post = posterior(
            warp_inputs(x, extra, input_warp), resid, mask, lengthscale, signal_var, noise, kernel
        )
        prior = log_prior(lengthscale, signal_var, noise_var, hyper_prior)
        prior = prior + _log_extra_prior(extra, hyper_prior, input_warp)
        return -log_marginal_likelihood(post, resid) - prior

    start = jnp.concatenate([init, extra_init])
    starts = jax.random.normal(key, (num_restarts, start.shape[0])).at[0].set(start)
    best, _ = multistart_minimise(negative_log_posterior, starts, num_steps)
    return best[:size], best[size:]


def heteroscedastic_noise_var(
    noise_coef: Float[Array, " q"], x: Float[Array, "n d"]
) -> Float[Array, " n"]:
    """Noise variance ``floor + exp(c + w^T (x - 1/2) + v^T (x - 1/2)^2)`` (Guzman et al. 2020).

    Args:
        noise_coef: ``(1 + 2 d,)`` coefficients ``(c, w, v)``.
        x: ``(n, d)`` inputs.

    Returns:
        ``(n,)`` noise variances in standardised units, floored at ``NOISE_VAR_BOUNDS[0]``.
    """
    dim = x.shape[-1]
    centred = x - 0.5
    c, w, v = noise_coef[0], noise_coef[1 : 1 + dim], noise_coef[1 + dim :]
    return NOISE_VAR_BOUNDS[0] + jnp.exp(c + centred @ w + centred**2 @ v)


def heteroscedastic_model(
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    kernel: Kernel = se_kernel,
    hyper_prior: str = "flat",
) -> None:
    """numpyro model of the heteroscedastic GP with a log-quadratic noise variance.

    Priors: ``log l_j`` and ``log s^2`` uniform within ``LENGTHSCALE_BOUNDS`` and
    ``SIGNAL_VAR_BOUNDS`` (so MAP is bounded maximum marginal likelihood as for the
    homoscedastic GP); ``c`` uniform in ``log NOISE_VAR_BOUNDS``; ``w, v ~ N(0, 3^2)``;
    with ``hyper_prior="informative"`` also :func:`log_prior` as a factor, its noise
    term on the noise variance at the cube's centre, ``floor + exp(c)``.
    Likelihood: ``y ~ N(0, K + diag(sigma_n^2(x)))`` over the valid rows, with
    ``sigma_n^2`` from :func:`heteroscedastic_noise_var`; invalid rows are decoupled
    unit-variance rows with target zero, a constant. It enters as a ``numpyro.factor``,
    :func:`log_marginal_likelihood` (which leaves that constant out).

    Args:
        x: ``(n, d)`` inputs.
        y: ``(n,)`` standardised targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        kernel: one of :data:`KERNELS`' values.
        hyper_prior: one of :data:`HYPER_PRIORS`.
    """
    dim = x.shape[-1]
    log_bounds = {
        name: (math.log(low), math.log(high))
        for name, (low, high) in (
            ("lengthscale", LENGTHSCALE_BOUNDS),
            ("signal_var", SIGNAL_VAR_BOUNDS),
            ("noise_var", NOISE_VAR_BOUNDS),
        )
    }
    log_lengthscale = numpyro.sample(
        "log_lengthscale", dist.Uniform(*log_bounds["lengthscale"]).expand([dim]).to_event(1)
    )
    log_signal_var = numpyro.sample("log_signal_var", dist.Uniform(*log_bounds["signal_var"]))
    noise_bias = numpyro.sample("noise_bias", dist.Uniform(*log_bounds["noise_var"]))
    noise_shape = numpyro.sample(
        "noise_shape", dist.Normal(0.0, NOISE_COEF_SCALE).expand([2 * dim]).to_event(1)
    )
    lengthscale, signal_var = jnp.exp(log_lengthscale), jnp.exp(log_signal_var)
    if hyper_prior != "flat":
        centre_noise = NOISE_VAR_BOUNDS[0] + jnp.exp(noise_bias)
        numpyro.factor("hyper_prior", log_prior(lengthscale, signal_var, centre_noise, hyper_prior))
    noise_var = heteroscedastic_noise_var(jnp.concatenate([noise_bias[None], noise_shape]), x)
    # the Gaussian likelihood as a factor, not numpyro's MultivariateNormal: its solves
    # are jax.scipy's, which can deadlock jaxlib 0.10 on the CPU (amppi.runtime.linalg)
    post = posterior(x, y, mask, lengthscale, signal_var, noise_var, kernel)
    numpyro.factor("y", log_marginal_likelihood(post, y))


def fit_heteroscedastic(
    key: Array,
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    init: Float[Array, " p"],
    num_steps: int,
    learning_rate: float,
    *,
    kernel: Kernel = se_kernel,
    hyper_prior: str = "flat",
) -> HeteroscedasticFit:
    """MAP fit of :func:`heteroscedastic_model` by numpyro SVI (``AutoDelta``, Adam).

    Args:
        key: PRNG key for SVI.
        x: ``(n, d)`` inputs.
        y: ``(n,)`` standardised targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        init: ``(d + 2,)`` unconstrained homoscedastic hyper-parameters, the start (its
            constant noise is the start of ``c``; ``w = v = 0``).
        num_steps: SVI steps, run under ``lax.scan``.
        learning_rate: Adam's learning rate in the guide's unconstrained space.
        kernel: one of :data:`KERNELS`' values.
        hyper_prior: one of :data:`HYPER_PRIORS`.

    Returns:
        The MAP :class:`HeteroscedasticFit`.
    """
    dim = x.shape[-1]
    lengthscale, signal_var, noise_var = unpack_homoscedastic(init)

    def inside(value, bounds):
        low, high = math.log(bounds[0]), math.log(bounds[1])
        margin = _BOUND_MARGIN * (high - low)
        return jnp.clip(jnp.log(value), low + margin, high - margin)

    start = {
        "log_lengthscale": inside(lengthscale, LENGTHSCALE_BOUNDS),
        "log_signal_var": inside(signal_var, SIGNAL_VAR_BOUNDS),
        "noise_bias": inside(noise_var, NOISE_VAR_BOUNDS),
        "noise_shape": jnp.zeros(2 * dim),
    }
    model = functools.partial(heteroscedastic_model, kernel=kernel, hyper_prior=hyper_prior)
    guide = AutoDelta(model, init_loc_fn=init_to_value(values=start))
    svi = SVI(model, guide, optax_to_numpyro(optax.adam(learning_rate)), Trace_ELBO())
    state = svi.init(key, x, y, mask)
    state, _ = jax.lax.scan(lambda s, _: svi.update(s, x, y, mask), state, None, length=num_steps)
    fit = guide.median(svi.get_params(state))
    return HeteroscedasticFit(
        lengthscale=jnp.exp(fit["log_lengthscale"]),
        signal_var=jnp.exp(fit["log_signal_var"]),
        noise_coef=jnp.concatenate([fit["noise_bias"][None], fit["noise_shape"]]),
    )
