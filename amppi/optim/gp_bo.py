"""GP-BO baselines: homoscedastic and heteroscedastic GPs with UCB (paper Sec. 5.2).

Both maximise ``g`` over ``[0, 1]^d``. Each ask (once ``max(num_initial, 2)`` valid
points are known; uniform points before) does:

1. **fit**: the GP's hyper-parameters (:mod:`amppi.optim.gp_regression`). The paper's
   protocol (``hyperparameters="pretrained"``, the default of ``gp-homo`` and
   ``gp-hetero``) fits them once, before the run, on ``pretrain_points = 400``
   pre-collected evaluations (:mod:`amppi.optim.pretraining`), and holds them fixed:
   Sec. 5.2, "We collected 400 data points [...] over the search spaces shown in
   Table 1. Then, using such data, we optimise BO's hyper-parameters via maximum GP
   marginal likelihood optimisation." The targets of the run's own data are then
   standardised with the pre-collected data's mean and standard deviation, so that the
   fixed signal and noise variances keep the units they were fitted in. With
   ``hyperparameters="online"`` (the ``-map`` variants') they are fitted on the run's
   own data, standardised by its own moments, at every ask (``refit="always"``) or once,
   at the first model ask, and kept (``refit="once"``);
2. **acquisition**: ``UCB(x) = mu(x) + delta sigma(x)`` with the paper's ``delta = 3`` on
   the latent function's posterior (noise excluded) in standardised units, or, as an
   option (``acquisition="logei"``), the log expected improvement over the best
   standardised observation (:func:`log_expected_improvement`, Optuna's acquisition);
3. **maximisation**: ``acq_samples`` points of the cube (uniform, or a randomly shifted
   scrambled Sobol set) are scored; L-BFGS (:func:`amppi.optim.lbfgs.maximise_on_cube`)
   starts from the best observed point and from ``acq_restarts - 1`` of the scored
   points (the best ones, or the best and a roulette draw by ``exp(acq - max acq)``).

The model-ranked final choice (``Optimiser.recommend``) makes step 1 as the next ask
would (the same keys given the same key, the held pretrained fit or ``refit``'s rule,
the same standardisation) and returns the told point with a finite ``g`` whose posterior
mean of ``g`` is largest: the latent function's mean, the prior mean included, not the
acquisition; the best observed point until the ask would use the GP.
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable
from typing import Any, NamedTuple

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
from amppi.optim.gp_regression import (
    HYPER_PRIORS,
    INPUT_WARPS,
    KERNELS,
    PRIOR_MEANS,
    HeteroscedasticFit,
    Kernel,
    Posterior,
    TargetScale,
    fit_heteroscedastic,
    fit_homoscedastic,
    fit_homoscedastic_extended,
    heteroscedastic_noise_var,
    homoscedastic_posterior,
    posterior,
    predict,
    prior_mean_at,
    standardise,
    target_scale,
    warp_inputs,
)
from amppi.optim.lbfgs import maximise_on_cube
from amppi.optim.pretraining import Pretraining

__all__ = [
    "ACQUISITIONS",
    "ACQ_SAMPLERS",
    "ACQ_STARTS",
    "HYPERPARAMETERS",
    "MAP_OPTIONS",
    "PAPER_PRETRAIN_POINTS",
    "REFITS",
    "GPState",
    "make_gp_hetero",
    "make_gp_hetero_map",
    "make_gp_homo",
    "make_gp_homo_map",
    "log_expected_improvement",
    "map_variant",
    "model_keys",
]

#: ``hyperparameters`` options: fitted once on pre-collected points (the paper's), or on the
#: run's own data while it runs (``refit`` then says how often).
HYPERPARAMETERS = ("pretrained", "online")
#: The paper's number of pre-collected points (Sec. 5.2, "BO methods").
PAPER_PRETRAIN_POINTS = 400
#: ``refit`` options (``hyperparameters="online"``): at every ask, or once on the first data.
REFITS = ("always", "once")
#: ``acquisition`` options: the paper's UCB (delta = 3) or log expected improvement.
ACQUISITIONS = ("ucb", "logei")
#: ``acq_sampler`` options: the points scored before L-BFGS, uniform or scrambled Sobol.
ACQ_SAMPLERS = ("uniform", "sobol")
#: ``acq_starts`` options: L-BFGS from the best-scored points, or a roulette draw.
ACQ_STARTS = ("top", "roulette")


class GPState(NamedTuple):
    """State of a GP-BO optimiser.

    Attributes:
        obs: the observation buffer, capacity = budget.
        hyper: ``(d + 2,)`` unconstrained homoscedastic hyper-parameters of the last fit
            (:func:`~amppi.optim.gp_regression.unpack_homoscedastic`), the warm start of the
            next fit.
        fitted: ``()`` whether a fit has been made (``refit="once"`` then keeps it).
        hetero: the heteroscedastic fit of ``gp-hetero`` (``None`` for ``gp-homo``).
        extra: ``(2 d + 2,)`` unconstrained input-warp and prior-mean parameters
            (:func:`~amppi.optim.gp_regression.unpack_extra`), used only with ``input_warp``
            or ``prior_mean`` set.
        pretrained: ``()`` whether the hyper-parameters were fitted on pre-collected
            points (``hyperparameters="pretrained"``), and are now held fixed.
        target: the :class:`~amppi.optim.gp_regression.TargetScale` of those points, the
            standardisation of the run's targets once ``pretrained``.
    """

    obs: Observations
    hyper: Float[Array, " p"]
    fitted: Bool[Array, ""] | bool = False
    hetero: HeteroscedasticFit | None = None
    extra: Float[Array, " q"] | None = None
    pretrained: Bool[Array, ""] | bool = False
    target: TargetScale | None = None


def _check_int(name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value!r}")


def _check_float(name: str, value: object, *, strict: bool) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(value)
        or value < 0
        or (strict and value == 0)
    ):
        bound = "> 0" if strict else ">= 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")


def _check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")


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


def model_keys(key: Array) -> tuple[Array, Array, Array, Array]:
    """The keys of one model ask: ``(fit, svi, candidates, roulette)``.

    The first three are ``jax.random.split(key, 3)``, the split of ``gp.py`` before issue
    16, so that the default options give the same points bit for bit. The roulette's key
    is an extra stream, ``fold_in(key, 3)``: under JAX's partitionable threefry
    ``fold_in(key, i)`` equals ``split(key, n)[i]``, so ``i`` must not be 0, 1 or 2.
    """
    key_fit, key_svi, key_raw = jax.random.split(key, 3)
    return key_fit, key_svi, key_raw, jax.random.fold_in(key, 3)


class _Model(NamedTuple):
    """How a GP variant fits its state and conditions on the data (standardised ``y``).

    ``fit(key_hyper, key_svi, x, y, mask, state)``: ``key_hyper`` seeds the homoscedastic
    fit's random starts, ``key_svi`` the heteroscedastic MAP fit (unused by ``gp-homo``).
    """

    fit: Callable[[Array, Array, Float[Array, "n d"], Array, Array, GPState], GPState]
    condition: Callable[[Float[Array, "n d"], Array, Array, GPState], Posterior]
    # The inputs the posterior sees (``x`` under the fitted warp) and the prior mean.
    warp: Callable[[Float[Array, "*b d"], GPState], Float[Array, "*b d"]] = lambda x, s: x
    mean: Callable[[Float[Array, "*b d"], GPState], Float[Array, "*b"]] | None = None


def _make_gp(
    dim: int,
    budget: int,
    model: _Model,
    kernel: Kernel,
    initial_hetero: HeteroscedasticFit | None,
    *,
    num_initial: int,
    delta: float,
    acquisition: str,
    hyperparameters: str,
    pretrain_points: int,
    refit: str,
    acq_sampler: str,
    acq_samples: int,
    acq_starts: str,
    acq_restarts: int,
    acq_steps: int,
    acq_margin: float = 0.0,
) -> Optimiser:
    """GP-BO over :class:`GPState` with ``model``; options as in :func:`make_gp_homo`."""
    check_sizes(dim, budget, num_initial)
    _check_float("delta", delta, strict=False)
    _check_choice("acquisition", acquisition, ACQUISITIONS)
    _check_choice("hyperparameters", hyperparameters, HYPERPARAMETERS)
    _check_int("pretrain_points", pretrain_points, 2)
    _check_choice("refit", refit, REFITS)
    _check_choice("acq_sampler", acq_sampler, ACQ_SAMPLERS)
    _check_choice("acq_starts", acq_starts, ACQ_STARTS)
    _check_float("acq_margin", acq_margin, strict=False)
    if acq_margin >= 0.5:
        raise ValueError(f"acq_margin must be < 0.5, got {acq_margin!r}")
    for name, value in (
        ("acq_samples", acq_samples),
        ("acq_restarts", acq_restarts),
        ("acq_steps", acq_steps),
    ):
        _check_int(name, value, 1)
    if acq_restarts > acq_samples + 1:
        raise ValueError(
            f"acq_restarts must be <= acq_samples + 1 ({acq_samples + 1}), got {acq_restarts!r}"
        )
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


def _check_fit_options(kernel: str, hyper_prior: str, fit_restarts: int, fit_steps: int) -> None:
    _check_choice("kernel", kernel, tuple(KERNELS))
    _check_choice("hyper_prior", hyper_prior, HYPER_PRIORS)
    _check_int("fit_restarts", fit_restarts, 1)
    _check_int("fit_steps", fit_steps, 1)


def make_gp_homo(
    dim: int,
    budget: int,
    *,
    num_initial: int = 5,
    delta: float = 3.0,
    acquisition: str = "ucb",
    kernel: str = "se",
    hyper_prior: str = "flat",
    hyperparameters: str = "pretrained",
    pretrain_points: int = PAPER_PRETRAIN_POINTS,
    refit: str = "always",
    fit_restarts: int = 5,
    fit_steps: int = 50,
    acq_sampler: str = "uniform",
    acq_samples: int = 1024,
    acq_starts: str = "top",
    acq_restarts: int = 10,
    acq_steps: int = 30,
    input_warp: str = "none",
    prior_mean: str = "zero",
    acq_margin: float = 0.0,
) -> Optimiser:
    """GP-BO with homoscedastic Gaussian noise and UCB (BO_homo of Sec. 5.2).

    The hyper-parameters ``(l, s^2, sigma_n^2)`` are fitted by multi-start L-BFGS (the
    previous fit is one start), then ``mu + delta sigma`` is maximised by L-BFGS (see the
    module docstring). Until ``max(num_initial, 2)`` valid points are known, points are
    uniform.

    Defaults: the paper's model (squared exponential, maximum marginal likelihood, UCB
    with ``delta = 3``) and this baseline's original search budgets, checked on the
    synthetic benchmarks (``benchmarks/optimisers.py``); the alternatives are
    measured one at a time on those benchmarks in ``benchmarks/results/optimisers/gp_search.md``,
    and a default moves only on what that file shows, never on the sweep's Figure 3.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        num_initial: uniform random points before the GP is used.
        delta: the UCB balance factor (the paper's 3).
        acquisition: ``"ucb"`` (the paper's) or ``"logei"`` (log expected improvement,
            :func:`log_expected_improvement`; ``delta`` is then unused). Measured on the
            synthetic benchmarks only (``gp_search.md``): with the ``-map``
            options no better than UCB on Branin or Hartmann6, so not a default.
        kernel: ``"se"`` (the paper's squared exponential) or ``"matern52"``.
        hyper_prior: ``"flat"`` (bounded maximum marginal likelihood) or
            ``"informative"`` (MAP, :func:`~amppi.optim.gp_regression.log_prior`).
        hyperparameters: ``"pretrained"`` (the paper's: fitted once on
            ``pretrain_points`` pre-collected evaluations given before the run through
            ``Optimiser.pretrain``, :func:`amppi.optim.pretraining.pretrain_states`, then
            held fixed; the GP conditions on the run's own points only, whose targets are
            standardised with the pre-collected points' mean and std; the model is used
            from the first valid point, ``max(num_initial, 1)``) or ``"online"`` (fitted
            on the run's own data while it runs, as ``refit`` says). An optimiser that is
            never given its points fits as ``"online"`` with ``refit="always"``, bit for
            bit; its state's ``pretrained`` says which happened.
        pretrain_points: the number of pre-collected points (the paper's 400).
        refit: with ``hyperparameters="online"``: ``"always"`` (every ask) or
            ``"once"`` (at the first model ask, then kept).
        fit_restarts: starts of the hyper-parameter fit.
        fit_steps: L-BFGS iterations per fit start.
        acq_sampler: ``"uniform"`` or ``"sobol"`` (shifted scrambled Sobol) points scored
            to choose the acquisition's starts.
        acq_samples: number of those points.
        acq_starts: ``"top"`` (the best scored points) or ``"roulette"``.
        acq_restarts: L-BFGS starts of the acquisition maximisation, the best observed
            point included.
        acq_steps: L-BFGS iterations per acquisition start.
        input_warp: ``"none"`` (the paper's) or ``"kumaraswamy"``: each input passes
            through a Kumaraswamy CDF whose concentrations are fitted with the kernel's
            hyper-parameters (:func:`~amppi.optim.gp_regression.kumaraswamy_warp`, Snoek et
            al. 2014's input warping). Measured on the synthetic benchmarks only
            (``gp_search.md``): worse on Hartmann6 and
            Branin with the ``-map`` options, so not a default.
        prior_mean: ``"zero"`` (the paper's) or ``"quadratic"``: the prior mean
            ``m0 - c |x - 1/2|^2`` with ``c > 0`` and ``m0`` fitted with the kernel's
            hyper-parameters (:func:`~amppi.optim.gp_regression.prior_mean_at`; DNGO's and
            BOCK's prior against boundary over-exploration). Measured as ``input_warp``:
            with the ``-map`` options it halves the asks on the cube's faces and reaches
            Optuna GP's Hartmann6 regret (paired p 0.027), neutral on Branin (5 of 10
            seeds better); confirmed on fresh seeds, it is ``gp-homo-map``'s default
            (:data:`MAP_OPTIONS`), not ``gp-homo``'s (the paper's zero mean).
        acq_margin: the acquisition is maximised over ``[m, 1 - m]^d`` only (0: the
            whole cube), so no ask lies on a face. Measured as ``input_warp``: the asks
            go to the smaller box's faces instead; not a default.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`GPState`; its ``recommend``
        is the told point of largest posterior mean, fitted as the next ask would fit
        (module docstring).
    """
    _check_fit_options(kernel, hyper_prior, fit_restarts, fit_steps)
    _check_choice("input_warp", input_warp, INPUT_WARPS)
    _check_choice("prior_mean", prior_mean, PRIOR_MEANS)
    kernel_fn = KERNELS[kernel]
    extended = input_warp != "none" or prior_mean != "zero"

    def fit(
        key_hyper: Array, key_svi: Array, x: Array, y: Array, mask: Array, state: GPState
    ) -> GPState:
        del key_svi
        if extended:
            hyper, extra = fit_homoscedastic_extended(
                key_hyper, x, y, mask, state.hyper, state.extra, fit_restarts, fit_steps,
                kernel=kernel_fn, hyper_prior=hyper_prior, input_warp=input_warp,
                prior_mean=prior_mean,
            )  # fmt: skip
            return state._replace(hyper=hyper, extra=extra)
        hyper = fit_homoscedastic(
            key_hyper, x, y, mask, state.hyper, fit_restarts, fit_steps,
            kernel=kernel_fn, hyper_prior=hyper_prior,
        )  # fmt: skip
        return state._replace(hyper=hyper)

    def warp(points: Array, state: GPState) -> Array:
        return warp_inputs(points, state.extra, input_warp)

    def mean(points: Array, state: GPState) -> Array:
        return prior_mean_at(points, state.extra, prior_mean)

    def condition(x: Array, y: Array, mask: Array, state: GPState) -> Posterior:
        if extended:
            y = jnp.where(mask, y - mean(x, state), 0.0)
            x = warp(x, state)
        return homoscedastic_posterior(x, y, mask, state.hyper, kernel_fn)

    return _make_gp(
        dim,
        budget,
        _Model(fit, condition, warp, mean if prior_mean != "zero" else None),
        kernel_fn,
        None,
        num_initial=num_initial,
        delta=delta,
        acquisition=acquisition,
        hyperparameters=hyperparameters,
        pretrain_points=pretrain_points,
        refit=refit,
        acq_sampler=acq_sampler,
        acq_samples=acq_samples,
        acq_starts=acq_starts,
        acq_restarts=acq_restarts,
        acq_steps=acq_steps,
        acq_margin=acq_margin,
    )


def make_gp_hetero(
    dim: int,
    budget: int,
    *,
    num_initial: int = 5,
    delta: float = 3.0,
    acquisition: str = "ucb",
    kernel: str = "se",
    hyper_prior: str = "flat",
    hyperparameters: str = "pretrained",
    pretrain_points: int = PAPER_PRETRAIN_POINTS,
    refit: str = "always",
    fit_restarts: int = 5,
    fit_steps: int = 50,
    svi_steps: int = 300,
    svi_learning_rate: float = 0.05,
    acq_sampler: str = "uniform",
    acq_samples: int = 1024,
    acq_starts: str = "top",
    acq_restarts: int = 10,
    acq_steps: int = 30,
    prior_mean: str = "zero",
) -> Optimiser:
    """GP-BO with log-quadratic input-dependent noise and UCB (BO_hetero of Sec. 5.2).

    The model is :func:`~amppi.optim.gp_regression.heteroscedastic_model` (Guzman et al.
    2020's parametric heteroscedastic noise), fitted by MAP with numpyro SVI from the
    homoscedastic fit of :func:`make_gp_homo`; UCB uses the latent function's posterior,
    without noise. Should the MAP fit diverge, the homoscedastic posterior it started
    from is used.

    Defaults: the paper's model and acquisition (Guzman et al.'s noise model, SE kernel,
    UCB with ``delta = 3``) with :func:`make_gp_homo`'s search budgets; ``svi_steps`` and
    ``svi_learning_rate`` are as first written (commit ``6fba0f2``) and were not tuned;
    none was chosen on the sweep's Figure 3.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        num_initial: uniform random points before the GP is used.
        delta: the UCB balance factor (the paper's 3).
        acquisition: ``"ucb"`` (the paper's) or ``"logei"``, as for :func:`make_gp_homo`.
        kernel: ``"se"`` (the paper's) or ``"matern52"``.
        hyper_prior: ``"flat"`` or ``"informative"``, for both fits.
        hyperparameters: ``"pretrained"`` (the paper's) or ``"online"``, as for
            :func:`make_gp_homo`; pretrained, both fits (the homoscedastic one and the
            MAP fit of the noise model) are made once on the pre-collected points.
        pretrain_points: as for :func:`make_gp_homo` (the paper's 400).
        refit: ``"always"`` or ``"once"``, for both fits, with ``"online"``.
        fit_restarts: starts of the homoscedastic fit that starts the MAP fit.
        fit_steps: L-BFGS iterations per start of that fit.
        svi_steps: Adam steps of the MAP fit.
        svi_learning_rate: Adam's learning rate.
        acq_sampler: as for :func:`make_gp_homo`.
        acq_samples: as for :func:`make_gp_homo`.
        acq_starts: as for :func:`make_gp_homo`.
        acq_restarts: as for :func:`make_gp_homo`.
        acq_steps: as for :func:`make_gp_homo`.
        prior_mean: ``"zero"`` (the paper's) or ``"quadratic"``, as for
            :func:`make_gp_homo`: the mean is fitted with the homoscedastic fit that
            starts the MAP fit, then held fixed while the noise model is fitted to the
            residuals. ``gp-hetero-map``'s default (:data:`MAP_OPTIONS`, chosen
            on the synthetic benchmarks), not ``gp-hetero``'s (the paper's zero mean).

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`GPState`; its ``recommend``
        is the told point of largest posterior mean, fitted as the next ask would fit
        (module docstring).
    """
    _check_fit_options(kernel, hyper_prior, fit_restarts, fit_steps)
    _check_choice("prior_mean", prior_mean, PRIOR_MEANS)
    _check_int("svi_steps", svi_steps, 1)
    _check_float("svi_learning_rate", svi_learning_rate, strict=True)
    kernel_fn = KERNELS[kernel]

    quadratic = prior_mean != "zero"

    def mean(points: Array, state: GPState) -> Array:
        return prior_mean_at(points, state.extra, prior_mean)

    def fit(
        key_hyper: Array, key_svi: Array, x: Array, y: Array, mask: Array, state: GPState
    ) -> GPState:
        if quadratic:  # the mean is fitted here and held fixed in the noise model's fit
            hyper, extra = fit_homoscedastic_extended(
                key_hyper, x, y, mask, state.hyper, state.extra, fit_restarts, fit_steps,
                kernel=kernel_fn, hyper_prior=hyper_prior, prior_mean=prior_mean,
            )  # fmt: skip
            state = state._replace(extra=extra)
            y = jnp.where(mask, y - mean(x, state), 0.0)
        else:
            hyper = fit_homoscedastic(
                key_hyper, x, y, mask, state.hyper, fit_restarts, fit_steps,
                kernel=kernel_fn, hyper_prior=hyper_prior,
            )  # fmt: skip
        hetero = fit_heteroscedastic(
            key_svi, x, y, mask, hyper, svi_steps, svi_learning_rate,
            kernel=kernel_fn, hyper_prior=hyper_prior,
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
    return _make_gp(
        dim,
        budget,
        _Model(fit, condition, mean=mean if quadratic else None),
        kernel_fn,
        initial,
        num_initial=num_initial,
        delta=delta,
        acquisition=acquisition,
        hyperparameters=hyperparameters,
        pretrain_points=pretrain_points,
        refit=refit,
        acq_sampler=acq_sampler,
        acq_samples=acq_samples,
        acq_starts=acq_starts,
        acq_restarts=acq_restarts,
        acq_steps=acq_steps,
    )


MAP_OPTIONS = {
    "hyperparameters": "online",
    "hyper_prior": "informative",
    "acq_sampler": "sobol",
    "acq_samples": 2048,
    "acq_starts": "roulette",
    "prior_mean": "quadratic",
}
"""The options the ``-map`` variants change (see :func:`map_variant`). ``prior_mean`` is
among them since the confirmatory runs of ``benchmarks/results/optimisers/gp_search.md`` (20
fresh paired seeds 10-29, 50 evaluations, a rule written before each run):
``gp-homo-map`` Hartmann6 regret 0.611 -> 0.144 (17 of 20 seeds better, Wilcoxon p 2e-5),
Branin 0.185 -> 0.110 (10 of 20, p 0.70: not worse); ``gp-hetero-map`` Hartmann6 0.867 ->
0.130 (20 of 20, p 1e-6), Branin 0.232 -> 0.135 (10 of 20, p 0.6)."""

_MAP_DOC = """with MAP hyper-parameters, Optuna's acquisition search and a quadratic prior
    mean (ours, beside the paper's).

    What it changes in :func:`{base}`, whose other defaults it keeps:

    - ``hyperparameters = "online"``: the hyper-parameters are refitted at every ask on
      the run's own data, with no pre-collected points (the protocol the options below
      were measured with; the paper's fits once on 400 pre-collected points);
    - ``hyper_prior = "informative"``: the hyper-parameters maximise the marginal
      likelihood times :func:`~amppi.optim.gp_regression.log_prior`'s weak priors (MAP, as
      Optuna's ``GPSampler`` fits) instead of the likelihood alone (the paper's ML-II);
    - ``acq_sampler = "sobol"``, ``acq_samples = 2048``, ``acq_starts = "roulette"``: the
      UCB's L-BFGS starts are drawn from 2048 shifted Sobol points by a roulette on
      ``exp(acq - max)``, as Optuna's GP sampler chooses its starts;
    - ``prior_mean = "quadratic"``: the prior mean ``m0 - c |x - 1/2|^2``, fitted with the
      kernel, so that the cube's unexplored faces are no longer as promising as its
      centre (the paper's GP has a zero mean).

    The kernel and the acquisition (SE kernel, UCB with ``delta = 3``) stay the paper's.

    Where the defaults were chosen: on the synthetic benchmarks only (10 seeds, 50
    evaluations, then fresh seeds for a confirmatory run; :data:`MAP_OPTIONS`,
    ``benchmarks/results/optimisers/gp_search.md``), never on the sweep's Figure 3.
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
