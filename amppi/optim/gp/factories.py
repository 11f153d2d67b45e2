"""The GP-BO factories of the registry: ``gp-homo``, ``gp-hetero`` and their ``-map`` variants.

Each factory takes ``(dim, budget)`` and its options dataclass's fields as keywords
(:class:`~amppi.optim.gp.options.GPHomoOptions`,
:class:`~amppi.optim.gp.options.GPHeteroOptions`), validated there, and builds
:func:`~amppi.optim.gp.bo.make_gp` with its model: the fit of the hyper-parameters and
the posterior the acquisition reads.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array

from amppi.optim.base import Optimiser, forwards_options
from amppi.optim.gp.bo import GPModel, GPState, make_gp
from amppi.optim.gp.heteroscedastic import (
    HeteroscedasticFit,
    fit_heteroscedastic,
    heteroscedastic_noise_var,
)
from amppi.optim.gp.hyperparameters import prior_mean_at, warp_inputs
from amppi.optim.gp.kernels import KERNELS
from amppi.optim.gp.options import MAP_OPTIONS, GPHeteroOptions, GPHomoOptions
from amppi.optim.gp.regression import (
    Posterior,
    fit_homoscedastic,
    homoscedastic_posterior,
    posterior,
)

__all__ = [
    "make_gp_hetero",
    "make_gp_hetero_map",
    "make_gp_homo",
    "make_gp_homo_map",
    "map_variant",
]


@forwards_options(GPHomoOptions)
def make_gp_homo(dim: int, budget: int, **options: Any) -> Optimiser:
    """GP-BO with homoscedastic Gaussian noise and UCB (BO_homo of Sec. 5.2).

    The hyper-parameters ``(l, s^2, sigma_n^2)`` are fitted by multi-start L-BFGS (the
    previous fit is one start), then ``mu + delta sigma`` is maximised by L-BFGS
    (:mod:`amppi.optim.gp.bo`). Until ``max(num_initial, 2)`` valid points are known,
    points are uniform.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        **options: :class:`~amppi.optim.gp.options.GPHomoOptions` fields.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`~amppi.optim.gp.bo.GPState`;
        its ``recommend`` is the told point of largest posterior mean.

    Raises:
        ValueError: naming the option, for sizes or options out of range.
    """
    opts = GPHomoOptions(**options)
    kernel_fn = KERNELS[opts.kernel]
    input_warp, prior_mean = opts.input_warp, opts.prior_mean
    extended = input_warp != "none" or prior_mean != "zero"

    def fit(
        key_hyper: Array, key_svi: Array, x: Array, y: Array, mask: Array, state: GPState
    ) -> GPState:
        del key_svi
        fitted = fit_homoscedastic(
            key_hyper, x, y, mask, state.hyper, opts.fit_restarts, opts.fit_steps,
            kernel=kernel_fn, hyper_prior=opts.hyper_prior, input_warp=input_warp,
            prior_mean=prior_mean, extra_init=state.extra if extended else None,
        )  # fmt: skip
        if extended:
            hyper, extra = fitted
            return state._replace(hyper=hyper, extra=extra)
        return state._replace(hyper=fitted)

    def warp(points: Array, state: GPState) -> Array:
        return warp_inputs(points, state.extra, input_warp)

    def mean(points: Array, state: GPState) -> Array:
        return prior_mean_at(points, state.extra, prior_mean)

    def condition(x: Array, y: Array, mask: Array, state: GPState) -> Posterior:
        if extended:
            y = jnp.where(mask, y - mean(x, state), 0.0)
            x = warp(x, state)
        return homoscedastic_posterior(x, y, mask, state.hyper, kernel_fn)

    model = GPModel(fit, condition, warp, mean if prior_mean != "zero" else None)
    return make_gp(dim, budget, model, kernel_fn, None, opts, acq_margin=opts.acq_margin)


@forwards_options(GPHeteroOptions)
def make_gp_hetero(dim: int, budget: int, **options: Any) -> Optimiser:
    """GP-BO with log-quadratic input-dependent noise and UCB (BO_hetero of Sec. 5.2).

    The model is :func:`~amppi.optim.gp.heteroscedastic.heteroscedastic_model` (Guzman et
    al. 2020's parametric heteroscedastic noise), fitted by MAP with numpyro SVI from the
    homoscedastic fit of :func:`make_gp_homo` (which also fits a quadratic prior mean,
    then held fixed); UCB uses the latent function's posterior, without noise. Should the
    MAP fit diverge, the homoscedastic posterior it started from is used.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        **options: :class:`~amppi.optim.gp.options.GPHeteroOptions` fields.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`~amppi.optim.gp.bo.GPState`;
        its ``recommend`` is the told point of largest posterior mean.

    Raises:
        ValueError: naming the option, for sizes or options out of range.
    """
    opts = GPHeteroOptions(**options)
    kernel_fn = KERNELS[opts.kernel]
    prior_mean = opts.prior_mean
    quadratic = prior_mean != "zero"

    def mean(points: Array, state: GPState) -> Array:
        return prior_mean_at(points, state.extra, prior_mean)

    def fit(
        key_hyper: Array, key_svi: Array, x: Array, y: Array, mask: Array, state: GPState
    ) -> GPState:
        fitted = fit_homoscedastic(
            key_hyper, x, y, mask, state.hyper, opts.fit_restarts, opts.fit_steps,
            kernel=kernel_fn, hyper_prior=opts.hyper_prior, prior_mean=prior_mean,
            extra_init=state.extra if quadratic else None,
        )  # fmt: skip
        if quadratic:  # the mean is fitted here and held fixed in the noise model's fit
            hyper, extra = fitted
            state = state._replace(extra=extra)
            y = jnp.where(mask, y - mean(x, state), 0.0)
        else:
            hyper = fitted
        hetero = fit_heteroscedastic(
            key_svi, x, y, mask, hyper, opts.svi_steps, opts.svi_learning_rate,
            kernel=kernel_fn, hyper_prior=opts.hyper_prior,
        )  # fmt: skip
        return state._replace(hyper=hyper, hetero=hetero)

    def condition(x: Array, y: Array, mask: Array, state: GPState) -> Posterior:
        if quadratic:
            y = jnp.where(mask, y - mean(x, state), 0.0)
        fit = state.hetero
        noise_var = heteroscedastic_noise_var(fit.noise_coef, x)
        hetero = posterior(x, y, mask, fit.lengthscale, fit.signal_var, noise_var, kernel_fn)
        homo = homoscedastic_posterior(x, y, mask, state.hyper, kernel_fn)
        finite = jnp.all(jnp.isfinite(hetero.chol)) & jnp.all(jnp.isfinite(hetero.alpha))
        return jax.tree.map(lambda a, b: jnp.where(finite, a, b), hetero, homo)

    initial = HeteroscedasticFit(
        lengthscale=jnp.ones(dim), signal_var=jnp.ones(()), noise_coef=jnp.zeros(1 + 2 * dim)
    )
    model = GPModel(fit, condition, mean=mean if quadratic else None)
    return make_gp(dim, budget, model, kernel_fn, initial, opts)


_MAP_DOC = """with MAP hyper-parameters, Optuna's acquisition search and a quadratic prior
    mean (ours, beside the paper's).

    What it changes in :func:`{base}`, whose other defaults it keeps:

    - ``hyperparameters = "online"``: the hyper-parameters are refitted at every ask on
      the run's own data, with no pre-collected points (the protocol the options below
      were chosen under; the paper's fits once on 400 pre-collected points);
    - ``hyper_prior = "informative"``: the hyper-parameters maximise the marginal
      likelihood times :func:`~amppi.optim.gp.hyperparameters.log_prior`'s weak priors (MAP, as
      Optuna's ``GPSampler`` fits) instead of the likelihood alone (the paper's ML-II);
    - ``acq_sampler = "sobol"``, ``acq_samples = 2048``, ``acq_starts = "roulette"``: the
      UCB's L-BFGS starts are drawn from 2048 shifted Sobol points by a roulette on
      ``exp(acq - max)``, as Optuna's GP sampler chooses its starts;
    - ``prior_mean = "quadratic"``: the prior mean ``m0 - c |x - 1/2|^2``, fitted with the
      kernel, so that the cube's unexplored faces are no longer as promising as its
      centre (the paper's GP has a zero mean).

    The kernel and the acquisition (SE kernel, UCB with ``delta = 3``) stay the paper's.

    The defaults were chosen on the synthetic benchmarks only, never on the sweep's
    Figure 3 (:data:`~amppi.optim.gp.options.MAP_OPTIONS`, ``docs/provenance.md``).
    """


def map_variant(base: Callable[..., Optimiser], doc: str) -> Callable[..., Optimiser]:
    """``base`` (:func:`make_gp_homo` or :func:`make_gp_hetero`) with :data:`MAP_OPTIONS` as
    its defaults; every option is forwarded, and the signature is ``base``'s with those
    defaults."""

    def factory(dim: int, budget: int, **options: Any) -> Optimiser:
        return base(dim, budget, **(MAP_OPTIONS | options))

    signature = inspect.signature(base)
    factory.__signature__ = signature.replace(
        parameters=[
            p.replace(default=MAP_OPTIONS[p.name]) if p.name in MAP_OPTIONS else p
            for p in signature.parameters.values()
        ]
    )
    factory.__name__ = factory.__qualname__ = f"{base.__name__}_map"
    factory.__doc__ = doc + _MAP_DOC.format(base=base.__name__)
    return factory


#: ``gp-homo-map``: :func:`make_gp_homo` with MAP hyper-parameters, Optuna's acquisition
#: search and the quadratic prior mean (:func:`map_variant`).
make_gp_homo_map = map_variant(make_gp_homo, "GP-BO_homo ")
#: ``gp-hetero-map``: :func:`make_gp_hetero` with the same options (:func:`map_variant`).
make_gp_hetero_map = map_variant(make_gp_hetero, "GP-BO_hetero ")
