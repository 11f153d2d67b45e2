"""The heteroscedastic GP of the ``gp-hetero`` baseline: a log-quadratic noise variance.

After Guzman et al. (2020), who tune stochastic MPC by heteroscedastic BO with
parametric noise models fitted with the GP's hyper-parameters. Ours is

    log sigma_n^2(x) = c + w^T (x - 1/2) + v^T (x - 1/2)^2,            (elementwise square)

fitted jointly with the kernel hyper-parameters by MAP estimation in numpyro
(:func:`heteroscedastic_model`; SVI with an ``AutoDelta`` guide and Adam, a fixed number
of steps under ``lax.scan``), starting from the homoscedastic fit.
"""

from __future__ import annotations

import functools
import math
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

from amppi.optim.gp.hyperparameters import (
    LENGTHSCALE_BOUNDS,
    NOISE_VAR_BOUNDS,
    SIGNAL_VAR_BOUNDS,
    log_prior,
    unpack_homoscedastic,
)
from amppi.optim.gp.kernels import Kernel, se_kernel
from amppi.optim.gp.regression import log_marginal_likelihood, posterior

__all__ = [
    "HeteroscedasticFit",
    "fit_heteroscedastic",
    "heteroscedastic_model",
    "heteroscedastic_noise_var",
]

#: Scale of the Normal prior on the noise model's slopes ``w`` and curvatures ``v``.
NOISE_COEF_SCALE = 3.0
# Fits never start on a bound, where the interval transform is infinite.
_BOUND_MARGIN = 1e-3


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
    # are jax.scipy's, which can deadlock jaxlib 0.10 on the CPU (amppi.workarounds.linalg)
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
