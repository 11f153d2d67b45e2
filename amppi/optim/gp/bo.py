"""The GP-BO optimiser (paper Sec. 5.2): a GP fitted to the told points, maximised by UCB.

Each ask, once ``max(num_initial, 2)`` valid points are known (uniform points before):

1. **fit** the GP's hyper-parameters: once, before the run, on pre-collected points,
   then held fixed (``hyperparameters="pretrained"``, the paper's: "We collected 400 data
   points [...] Then, using such data, we optimise BO's hyper-parameters via maximum GP
   marginal likelihood optimisation"), the run's targets standardised with those points'
   mean and std; or on the run's own data (``"online"``), at every ask or once;
2. **acquisition**: ``UCB(x) = mu(x) + delta sigma(x)`` (the paper's ``delta = 3``) on the
   latent function's posterior in standardised units, or log expected improvement;
3. **maximisation**: ``acq_samples`` scored points (uniform or shifted scrambled Sobol),
   then L-BFGS (:func:`amppi.optim.lbfgs.maximise_on_cube`) from the best observed point
   and ``acq_restarts - 1`` of the scored points.

``Optimiser.recommend`` fits as the next ask would and returns the told point of
largest posterior mean (the best observed point until the GP is used).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float
from scipy.stats import qmc

from amppi.optim.base import (
    Observations,
    Optimiser,
    check_sizes,
    empty_observations,
    ranked_or_best,
    record,
    uniform,
    valid_mask,
)
from amppi.optim.batch import constant_liar
from amppi.optim.gp.acquisition import log_expected_improvement
from amppi.optim.gp.heteroscedastic import HeteroscedasticFit
from amppi.optim.gp.kernels import Kernel
from amppi.optim.gp.options import GPOptions
from amppi.optim.gp.regression import (
    Posterior,
    TargetScale,
    predict,
    standardise,
    target_scale,
)
from amppi.optim.lbfgs import maximise_on_cube
from amppi.optim.pretraining import Pretraining

__all__ = ["GPModel", "GPState", "make_gp", "model_keys"]


class GPState(NamedTuple):
    """State of a GP-BO optimiser.

    Attributes:
        obs: the observation buffer, capacity = budget.
        hyper: ``(d + 2,)`` unconstrained homoscedastic hyper-parameters of the last fit
            (:func:`~amppi.optim.gp.hyperparameters.unpack_homoscedastic`), the warm start of the
            next fit.
        fitted: ``()`` whether a fit has been made (``refit="once"`` then keeps it).
        hetero: the heteroscedastic fit of ``gp-hetero`` (``None`` for ``gp-homo``).
        extra: ``(2 d + 2,)`` unconstrained input-warp and prior-mean parameters
            (:func:`~amppi.optim.gp.hyperparameters.unpack_extra`), used only with ``input_warp``
            or ``prior_mean`` set.
        pretrained: ``()`` whether the hyper-parameters were fitted on pre-collected
            points (``hyperparameters="pretrained"``), and are now held fixed.
        target: the :class:`~amppi.optim.gp.regression.TargetScale` of those points, the
            standardisation of the run's targets once ``pretrained``.
    """

    obs: Observations
    hyper: Float[Array, " p"]
    fitted: Bool[Array, ""] | bool = False
    hetero: HeteroscedasticFit | None = None
    extra: Float[Array, " q"] | None = None
    pretrained: Bool[Array, ""] | bool = False
    target: TargetScale | None = None


def model_keys(key: Array) -> tuple[Array, Array, Array, Array]:
    """The keys of one model ask: ``(fit, svi, candidates, roulette)``.

    The first three are ``jax.random.split(key, 3)`` (``docs/provenance.md``). The
    roulette's key is an extra stream, ``fold_in(key, 3)``: under JAX's partitionable threefry
    ``fold_in(key, i)`` equals ``split(key, n)[i]``, so ``i`` must not be 0, 1 or 2.
    """
    key_fit, key_svi, key_raw = jax.random.split(key, 3)
    return key_fit, key_svi, key_raw, jax.random.fold_in(key, 3)


class GPModel(NamedTuple):
    """How a GP variant fits its state and conditions on the data (standardised ``y``).

    ``fit(key_hyper, key_svi, x, y, mask, state)``: ``key_hyper`` seeds the homoscedastic
    fit's random starts, ``key_svi`` the heteroscedastic MAP fit (unused by ``gp-homo``).
    """

    fit: Callable[[Array, Array, Float[Array, "n d"], Array, Array, GPState], GPState]
    condition: Callable[[Float[Array, "n d"], Array, Array, GPState], Posterior]
    # The inputs the posterior sees (``x`` under the fitted warp) and the prior mean.
    warp: Callable[[Float[Array, "*b d"], GPState], Float[Array, "*b d"]] = lambda x, s: x
    mean: Callable[[Float[Array, "*b d"], GPState], Float[Array, "*b"]] | None = None


def make_gp(
    dim: int,
    budget: int,
    model: GPModel,
    kernel: Kernel,
    initial_hetero: HeteroscedasticFit | None,
    options: GPOptions,
    acq_margin: float = 0.0,
) -> Optimiser:
    """GP-BO over :class:`GPState`: ``model``'s fit and posterior, ``options``' search.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        model: how the GP variant fits its state and conditions on the data.
        kernel: the kernel the posterior predicts with.
        initial_hetero: the heteroscedastic fit's start (``None`` for ``gp-homo``).
        options: the validated options (:class:`~amppi.optim.gp.options.GPOptions`).
        acq_margin: the acquisition is maximised over ``[m, 1 - m]^d`` (0: the cube).

    Raises:
        ValueError: ``dim``, ``budget`` or ``options.num_initial`` out of range.
    """
    check_sizes(dim, budget, options.num_initial)
    num_initial, delta, acquisition = options.num_initial, options.delta, options.acquisition
    hyperparameters, pretrain_points, refit = (
        options.hyperparameters,
        options.pretrain_points,
        options.refit,
    )
    acq_sampler, acq_samples, acq_starts = (
        options.acq_sampler,
        options.acq_samples,
        options.acq_starts,
    )
    acq_restarts, acq_steps = options.acq_restarts, options.acq_steps
    # A GP needs two valid points to standardise its targets by their own moments; one,
    # once the pre-collected points have given it fixed ones.
    min_valid = max(num_initial, 2)
    min_valid_pretrained = max(num_initial, 1)
    pretrained_mode = hyperparameters == "pretrained"
    if acq_sampler == "sobol":
        sobol = qmc.Sobol(dim, scramble=True, rng=np.random.default_rng(0))
        base_points = jnp.asarray(sobol.random(acq_samples), jnp.float32)

    def candidates(key: Array) -> Float[Array, "m d"]:
        if acq_sampler == "uniform":
            return jax.random.uniform(key, (acq_samples, dim))
        # Cranley-Patterson rotation: a fresh random shift of one scrambled Sobol set.
        return (base_points + jax.random.uniform(key, (dim,))) % 1.0

    def choose_starts(key: Array, scores: Float[Array, " m"]) -> Array:
        if acq_starts == "top":
            return jax.lax.top_k(scores, acq_restarts - 1)[1]
        # The best point, then a roulette draw without replacement by exp(acq - max acq)
        # (Optuna's optim_mixed.optimize_acqf_mixed).
        best = jnp.argmax(scores)
        logits = jnp.where(jnp.arange(acq_samples) == best, -jnp.inf, scores)
        gumbel = jax.random.gumbel(key, scores.shape)
        drawn = jax.lax.top_k(logits + gumbel, acq_restarts - 2)[1] if acq_restarts > 2 else None
        return best[None] if drawn is None else jnp.concatenate([best[None], drawn])

    def init(key: Array) -> GPState:
        del key
        return GPState(
            obs=empty_observations(budget, dim),
            hyper=jnp.zeros(dim + 2),
            fitted=jnp.asarray(False),
            hetero=initial_hetero,
            extra=jnp.zeros(2 * dim + 2),
            pretrained=jnp.asarray(False),
            target=TargetScale(jnp.zeros(()), jnp.ones(())),
        )

    def pretrain(key: Array, state: GPState, x: Array, g: Array) -> GPState:
        """Fit on ``(n, d)`` pre-collected points and ``(n,)`` values; hold the fit."""
        mask = jnp.isfinite(g)
        target = target_scale(g, mask)
        y = jnp.where(mask, (g - target.shift) / target.scale, 0.0)
        key_fit, key_svi = jax.random.split(key)
        fitted = model.fit(key_fit, key_svi, x, y, mask, state)
        return fitted._replace(
            fitted=jnp.asarray(True), pretrained=jnp.asarray(True), target=target
        )

    def fit_and_condition(
        key_fit: Array, key_svi: Array, state: GPState
    ) -> tuple[GPState, Posterior, Float[Array, " n"], Bool[Array, " n"]]:
        """Step 1 of a model ask: ``(state after the fit, posterior, y (n,), mask (n,))``.

        The hyper-parameters are held (pretrained), refitted or kept as the options say;
        ``y`` are the standardised targets of the told points, ``mask`` the valid rows.
        """
        x = state.obs.x
        if pretrained_mode and state.target is not None:  # the pre-collected moments, if any
            own = target_scale(state.obs.g, valid_mask(state.obs))
            pretrained = jnp.asarray(state.pretrained)
            scale = jax.tree.map(lambda a, b: jnp.where(pretrained, a, b), state.target, own)
            y, mask = standardise(state.obs, scale)
        else:
            y, mask = standardise(state.obs)

        def fit() -> GPState:
            fitted = model.fit(key_fit, key_svi, x, y, mask, state)
            return fitted._replace(fitted=jnp.asarray(True))

        if pretrained_mode:  # held fixed; never pretrained: fitted at every ask, as online
            state = jax.lax.cond(jnp.asarray(state.pretrained), lambda: state, fit)
        elif refit == "always":
            state = fit()
        else:
            state = jax.lax.cond(jnp.asarray(state.fitted), lambda: state, fit)
        return state, model.condition(x, y, mask, state), y, mask

    def latent(
        post: Posterior, state: GPState, points: Float[Array, "m d"]
    ) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
        """Posterior mean (the prior mean included) and variance of the latent function
        at ``(m, d)`` points, in standardised units."""
        mean, var = predict(post, model.warp(points, state), kernel)
        if model.mean is not None:
            mean = mean + model.mean(points, state)
        return mean, var

    def model_ask(key: Array, state: GPState) -> tuple[Float[Array, " d"], GPState]:
        key_fit, key_svi, key_raw, key_starts = model_keys(key)
        x = state.obs.x
        state, post, y, mask = fit_and_condition(key_fit, key_svi, state)

        best = jnp.argmax(jnp.where(mask, y, -jnp.inf))

        def acq(points):
            mean, var = latent(post, state, points)
            if acquisition == "logei":
                return log_expected_improvement(mean, var, y[best])
            return mean + delta * jnp.sqrt(var)

        if acq_margin > 0:  # search [m, 1 - m]^d: u in the unit cube is m + (1 - 2 m) u
            inner = acq

            def acq(points):
                return inner(acq_margin + (1.0 - 2.0 * acq_margin) * points)

        raw = candidates(key_raw)
        chosen = choose_starts(key_starts, acq(raw))
        best_u = jnp.clip((x[best] - acq_margin) / (1.0 - 2.0 * acq_margin), 0.0, 1.0)
        starts = jnp.concatenate([best_u[None] if acq_margin > 0 else x[best][None], raw[chosen]])
        point, _ = maximise_on_cube(lambda p: acq(p[None])[0], starts, acq_steps)
        if acq_margin > 0:
            point = acq_margin + (1.0 - 2.0 * acq_margin) * point
        return point, state

    def ready(state: GPState) -> Bool[Array, ""]:
        """``max(num_initial, 2)`` valid points, or ``max(num_initial, 1)`` once pretrained."""
        needed = min_valid
        if pretrained_mode:
            needed = jnp.where(state.pretrained, min_valid_pretrained, min_valid)
        return jnp.sum(valid_mask(state.obs)) >= needed

    def ask(key: Array, state: GPState) -> tuple[Float[Array, " d"], GPState]:
        key_random, key_model = jax.random.split(key)
        return jax.lax.cond(
            ready(state),
            lambda: model_ask(key_model, state),
            lambda: (uniform(key_random, dim), state),
        )

    def posterior_mean(key: Array, state: GPState) -> Float[Array, " n"]:
        """The posterior mean at every told point, fitted as ``ask(key, state)`` fits."""
        _, key_model = jax.random.split(key)
        key_fit, key_svi, _, _ = model_keys(key_model)
        state, post, _, _ = fit_and_condition(key_fit, key_svi, state)
        return latent(post, state, state.obs.x)[0]

    def tell(state: GPState, x: Float[Array, " d"], g: Float[Array, ""]) -> GPState:
        return state._replace(obs=record(state.obs, x, g))

    pretraining = Pretraining(pretrain_points, pretrain) if pretrained_mode else None
    recommend = ranked_or_best(ready, posterior_mean, lambda state: state.obs)
    opt = Optimiser(init, ask, tell, pretrain=pretraining, recommend=recommend)
    # a batch: the constant liar
    return opt._replace(ask_batch=constant_liar(opt, lambda state: state.obs))
