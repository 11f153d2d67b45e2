"""GP-BO baselines: homoscedastic and heteroscedastic Gaussian processes with UCB (Sec. 5.2).

Both maximise ``g`` over ``[0, 1]^d`` with the paper's configuration:

* anisotropic squared-exponential kernel
  ``k(x, x') = s^2 exp(-1/2 (x - x')^T diag(l)^-2 (x - x'))`` (Sec. 5.2, which writes
  ``diag(l)^2``; we read ``l`` as lengthscales, ``s^2`` as the signal variance);
* targets standardised over the valid (told, finite) observations, zero prior mean;
* hyper-parameters by maximum marginal likelihood, multi-start L-BFGS
  (:mod:`amppi.optim.lbfgs`), within the bounds below;
* the acquisition ``UCB(x) = mu(x) + delta sigma(x)`` with ``delta = 3`` on the latent
  function's posterior (noise excluded), maximised by multi-start L-BFGS on the cube.

The observation buffer has a fixed capacity (the budget). Rows that are unused or failed
(non-finite ``g``) are decoupled from the rest: their kernel rows and columns are zero,
their diagonal is one and their standardised target zero, so they add nothing to the
marginal likelihood and the posterior ignores them exactly.

``gp-hetero`` replaces the constant noise variance by a parametric input-dependent one,
after Guzman et al. (2020), who tune stochastic MPC by heteroscedastic BO with parametric
noise models fitted with the GP's hyper-parameters. Ours is log-quadratic:

    log sigma_n^2(x) = c + w^T (x - 1/2) + v^T (x - 1/2)^2,            (elementwise square)

a GP with this noise model, fitted jointly with the kernel hyper-parameters by MAP
estimation in numpyro (:func:`heteroscedastic_model`; SVI with an ``AutoDelta`` guide and
Adam, a fixed number of steps under ``lax.scan``), starting from the homoscedastic fit.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any, NamedTuple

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

from amppi.optim.base import (
    Observations,
    Optimiser,
    check_sizes,
    empty_observations,
    forwards_options,
    record,
    uniform,
    valid_mask,
)
from amppi.optim.lbfgs import maximise_on_cube, multistart_minimise

__all__ = [
    "GPState",
    "HeteroscedasticFit",
    "Posterior",
    "fit_heteroscedastic",
    "fit_homoscedastic",
    "heteroscedastic_model",
    "heteroscedastic_noise_var",
    "log_marginal_likelihood",
    "make_gp_hetero",
    "make_gp_homo",
    "posterior",
    "predict",
    "se_kernel",
    "standardise",
    "unpack_homoscedastic",
]

# Bounds of the hyper-parameters, for targets standardised to unit variance on [0, 1]^d.
LENGTHSCALE_BOUNDS = (1e-2, 1e1)
SIGNAL_VAR_BOUNDS = (1e-2, 1e2)
NOISE_VAR_BOUNDS = (1e-4, 2.0)
# Added to the diagonal of every valid row, for float32 Cholesky factorisations.
JITTER = 1e-6
# Scale of the Normal prior on the heteroscedastic noise model's slopes w and curvatures v.
NOISE_COEF_SCALE = 3.0
# Fits never start on a bound, where the interval transform is infinite.
_BOUND_MARGIN = 1e-3


class GPState(NamedTuple):
    """State of a GP-BO optimiser.

    Attributes:
        obs: the observation buffer, capacity = budget.
        hyper: ``(d + 2,)`` unconstrained homoscedastic hyper-parameters of the last fit
            (see :func:`unpack_homoscedastic`), the warm start of the next fit.
    """

    obs: Observations
    hyper: Float[Array, " p"]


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


def se_kernel(
    x1: Float[Array, "n d"],
    x2: Float[Array, "m d"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
) -> Float[Array, "n m"]:
    """Anisotropic squared-exponential kernel ``s^2 exp(-1/2 |(x - x') / l|^2)`` (Sec. 5.2)."""
    diff = (x1[:, None, :] - x2[None, :, :]) / lengthscale
    return signal_var * jnp.exp(-0.5 * jnp.sum(diff**2, axis=-1))


def standardise(obs: Observations) -> tuple[Float[Array, " n"], Bool[Array, " n"]]:
    """Targets standardised to zero mean and unit variance over the valid rows.

    Returns:
        ``(y, mask)``: ``(n,)`` standardised targets (zero on invalid rows) and ``(n,)``
        the valid mask. A constant target keeps unit scale.
    """
    mask = valid_mask(obs)
    count = jnp.maximum(jnp.sum(mask), 1)
    g = jnp.where(mask, obs.g, 0.0)
    mean = jnp.sum(g) / count
    std = jnp.sqrt(jnp.sum(jnp.where(mask, (g - mean) ** 2, 0.0)) / count)
    std = jnp.where(std > 1e-12, std, 1.0)
    return jnp.where(mask, (g - mean) / std, 0.0), mask


def _covariance(
    x: Float[Array, "n d"],
    mask: Bool[Array, " n"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
    noise_var: Float[Array, " n"],
) -> Float[Array, "n n"]:
    """``K + diag(noise)`` on valid rows; identity rows and columns elsewhere."""
    both = mask[:, None] & mask[None, :]
    kernel = jnp.where(both, se_kernel(x, x, lengthscale, signal_var), 0.0)
    return kernel + jnp.diag(jnp.where(mask, noise_var + JITTER, 1.0))


def posterior(
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    lengthscale: Float[Array, " d"],
    signal_var: Float[Array, ""],
    noise_var: Float[Array, " n"],
) -> Posterior:
    """Condition the GP on the valid rows of ``(x, y)`` with per-row noise variances.

    Args:
        x: ``(n, d)`` inputs.
        y: ``(n,)`` targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        lengthscale: ``(d,)`` kernel lengthscales.
        signal_var: ``()`` kernel variance.
        noise_var: ``(n,)`` observation-noise variances (ignored on invalid rows).
    """
    chol = jnp.linalg.cholesky(_covariance(x, mask, lengthscale, signal_var, noise_var))
    alpha = jax.scipy.linalg.cho_solve((chol, True), y)
    return Posterior(x, mask, chol, alpha, lengthscale, signal_var)


def log_marginal_likelihood(post: Posterior, y: Float[Array, " n"]) -> Float[Array, ""]:
    """``log p(y | X)`` over the valid rows (Rasmussen & Williams 2006, Eq. 2.30)."""
    count = jnp.sum(post.mask)
    return (
        -0.5 * jnp.dot(y, post.alpha)
        - jnp.sum(jnp.log(jnp.diag(post.chol)))
        - 0.5 * count * math.log(2.0 * math.pi)
    )


def predict(
    post: Posterior, x_star: Float[Array, "m d"]
) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
    """Mean and variance of the latent function at ``x_star`` (R&W 2006, Eqs. 2.25-2.26).

    Returns:
        ``(mean, var)``, each ``(m,)``; the variance excludes observation noise.
    """
    k_star = jnp.where(
        post.mask[None, :], se_kernel(x_star, post.x, post.lengthscale, post.signal_var), 0.0
    )
    mean = k_star @ post.alpha
    v = jax.scipy.linalg.solve_triangular(post.chol, k_star.T, lower=True)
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
) -> Float[Array, " p"]:
    """Maximum marginal likelihood of the homoscedastic GP by multi-start L-BFGS.

    Args:
        key: PRNG key for the random starts.
        x: ``(n, d)`` inputs.
        y: ``(n,)`` standardised targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
        init: ``(d + 2,)`` unconstrained warm start, the first start.
        num_restarts: number of starts; the others are ``N(0, I)`` in unconstrained space.
        num_steps: L-BFGS iterations per start.

    Returns:
        ``(d + 2,)`` the best unconstrained hyper-parameters found.
    """

    def negative_lml(hyper):
        lengthscale, signal_var, noise_var = unpack_homoscedastic(hyper)
        post = posterior(x, y, mask, lengthscale, signal_var, jnp.full(y.shape, noise_var))
        return -log_marginal_likelihood(post, y)

    starts = jax.random.normal(key, (num_restarts, init.shape[0])).at[0].set(init)
    best, _ = multistart_minimise(negative_lml, starts, num_steps)
    return best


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
    x: Float[Array, "n d"], y: Float[Array, " n"], mask: Bool[Array, " n"]
) -> None:
    """numpyro model of the heteroscedastic GP with a log-quadratic noise variance.

    Priors: ``log l_j`` and ``log s^2`` uniform within ``LENGTHSCALE_BOUNDS`` and
    ``SIGNAL_VAR_BOUNDS`` (so MAP is bounded maximum marginal likelihood as for the
    homoscedastic GP); ``c`` uniform in ``log NOISE_VAR_BOUNDS``; ``w, v ~ N(0, 3^2)``.
    Likelihood: ``y ~ N(0, K + diag(sigma_n^2(x)))`` over the valid rows, with
    ``sigma_n^2`` from :func:`heteroscedastic_noise_var`; invalid rows are decoupled
    unit-variance rows with target zero, a constant.

    Args:
        x: ``(n, d)`` inputs.
        y: ``(n,)`` standardised targets, zero on invalid rows.
        mask: ``(n,)`` valid rows.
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
    noise_var = heteroscedastic_noise_var(jnp.concatenate([noise_bias[None], noise_shape]), x)
    cov = _covariance(x, mask, jnp.exp(log_lengthscale), jnp.exp(log_signal_var), noise_var)
    numpyro.sample(
        "y", dist.MultivariateNormal(jnp.zeros_like(y), scale_tril=jnp.linalg.cholesky(cov)), obs=y
    )


def fit_heteroscedastic(
    key: Array,
    x: Float[Array, "n d"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    init: Float[Array, " p"],
    num_steps: int,
    learning_rate: float,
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
    guide = AutoDelta(heteroscedastic_model, init_loc_fn=init_to_value(values=start))
    svi = SVI(
        heteroscedastic_model, guide, optax_to_numpyro(optax.adam(learning_rate)), Trace_ELBO()
    )
    state = svi.init(key, x, y, mask)
    state, _ = jax.lax.scan(lambda s, _: svi.update(s, x, y, mask), state, None, length=num_steps)
    fit = guide.median(svi.get_params(state))
    return HeteroscedasticFit(
        lengthscale=jnp.exp(fit["log_lengthscale"]),
        signal_var=jnp.exp(fit["log_signal_var"]),
        noise_coef=jnp.concatenate([fit["noise_bias"][None], fit["noise_shape"]]),
    )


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


def _make_gp(
    dim: int,
    budget: int,
    condition: Callable[[Array, Observations, Float[Array, " p"]], Posterior],
    *,
    num_initial: int = 5,
    delta: float = 3.0,
    fit_restarts: int = 5,
    fit_steps: int = 50,
    acq_samples: int = 1024,
    acq_restarts: int = 10,
    acq_steps: int = 30,
) -> Optimiser:
    """GP-BO over :class:`GPState`; ``condition(key, obs, hyper)`` gives the posterior.

    The keyword options are those of :func:`make_gp_homo`, with their defaults.
    """
    check_sizes(dim, budget, num_initial)
    _check_float("delta", delta, strict=False)
    for name, value in (
        ("fit_restarts", fit_restarts),
        ("fit_steps", fit_steps),
        ("acq_samples", acq_samples),
        ("acq_restarts", acq_restarts),
        ("acq_steps", acq_steps),
    ):
        _check_int(name, value, 1)
    if acq_restarts > acq_samples + 1:
        raise ValueError(
            f"acq_restarts must be <= acq_samples + 1 ({acq_samples + 1}), got {acq_restarts!r}"
        )
    # A GP needs two valid points to standardise its targets.
    min_valid = max(num_initial, 2)

    def init(key: Array) -> GPState:
        del key
        return GPState(obs=empty_observations(budget, dim), hyper=jnp.zeros(dim + 2))

    def model_ask(key: Array, state: GPState) -> tuple[Float[Array, " d"], GPState]:
        key_fit, key_condition, key_raw = jax.random.split(key, 3)
        y, mask = standardise(state.obs)
        x = state.obs.x
        hyper = fit_homoscedastic(key_fit, x, y, mask, state.hyper, fit_restarts, fit_steps)
        post = condition(key_condition, state.obs, hyper)

        def ucb(points):
            mean, var = predict(post, points)
            return mean + delta * jnp.sqrt(var)

        raw = jax.random.uniform(key_raw, (acq_samples, dim))
        _, top = jax.lax.top_k(ucb(raw), acq_restarts - 1)
        best_observed = x[jnp.argmax(jnp.where(mask, y, -jnp.inf))]
        starts = jnp.concatenate([best_observed[None], raw[top]])
        point, _ = maximise_on_cube(lambda p: ucb(p[None])[0], starts, acq_steps)
        return point, state._replace(hyper=hyper)

    def ask(key: Array, state: GPState) -> tuple[Float[Array, " d"], GPState]:
        key_random, key_model = jax.random.split(key)
        return jax.lax.cond(
            jnp.sum(valid_mask(state.obs)) >= min_valid,
            lambda: model_ask(key_model, state),
            lambda: (uniform(key_random, dim), state),
        )

    def tell(state: GPState, x: Float[Array, " d"], g: Float[Array, ""]) -> GPState:
        return state._replace(obs=record(state.obs, x, g))

    return Optimiser(init, ask, tell)


@forwards_options(_make_gp)
def make_gp_homo(dim: int, budget: int, **options: Any) -> Optimiser:
    """GP-BO with homoscedastic Gaussian noise and UCB (BO_homo of Sec. 5.2).

    Each ask refits the hyper-parameters ``(l, s^2, sigma_n^2)`` by multi-start L-BFGS on
    the marginal likelihood (the previous fit is one start), then maximises
    ``mu + delta sigma`` by L-BFGS from the best observed point and the best of
    ``acq_samples`` uniform points. Until ``max(num_initial, 2)`` valid points are known,
    points are uniform.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        **options: keyword options, defaults in brackets:
            ``num_initial`` uniform random points before the GP is used [5];
            ``delta`` the UCB balance factor [3, the paper's];
            ``fit_restarts`` starts of the marginal-likelihood fit [5];
            ``fit_steps`` L-BFGS iterations per fit start [50];
            ``acq_samples`` uniform points scored to choose acquisition starts [1024];
            ``acq_restarts`` L-BFGS starts of the acquisition maximisation [10];
            ``acq_steps`` L-BFGS iterations per acquisition start [30].

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`GPState`.
    """

    def condition(key: Array, obs: Observations, hyper: Float[Array, " p"]) -> Posterior:
        del key
        y, mask = standardise(obs)
        lengthscale, signal_var, noise_var = unpack_homoscedastic(hyper)
        return posterior(obs.x, y, mask, lengthscale, signal_var, jnp.full(y.shape, noise_var))

    return _make_gp(dim, budget, condition, **options)


@forwards_options(_make_gp)
def make_gp_hetero(
    dim: int,
    budget: int,
    *,
    svi_steps: int = 300,
    svi_learning_rate: float = 0.05,
    **options: Any,
) -> Optimiser:
    """GP-BO with log-quadratic input-dependent noise and UCB (BO_hetero of Sec. 5.2).

    The model is :func:`heteroscedastic_model` (Guzman et al. 2020's parametric
    heteroscedastic noise), fitted by MAP with numpyro SVI from the homoscedastic fit of
    :func:`make_gp_homo`; UCB uses the latent function's posterior, without noise.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        svi_steps: Adam steps of the MAP fit.
        svi_learning_rate: Adam's learning rate.
        **options: the options of :func:`make_gp_homo` (``fit_*`` fit the
            homoscedastic start).

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`GPState`.
    """
    _check_int("svi_steps", svi_steps, 1)
    _check_float("svi_learning_rate", svi_learning_rate, strict=True)

    def condition(key: Array, obs: Observations, hyper: Float[Array, " p"]) -> Posterior:
        y, mask = standardise(obs)
        fit = fit_heteroscedastic(key, obs.x, y, mask, hyper, svi_steps, svi_learning_rate)
        noise_var = heteroscedastic_noise_var(fit.noise_coef, obs.x)
        hetero = posterior(obs.x, y, mask, fit.lengthscale, fit.signal_var, noise_var)
        # Should the MAP fit diverge, the homoscedastic posterior it started from is used.
        lengthscale, signal_var, homo_noise_var = unpack_homoscedastic(hyper)
        homo = posterior(obs.x, y, mask, lengthscale, signal_var, jnp.full(y.shape, homo_noise_var))
        finite = jnp.all(jnp.isfinite(hetero.chol)) & jnp.all(jnp.isfinite(hetero.alpha))
        return jax.tree.map(lambda a, b: jnp.where(finite, a, b), hetero, homo)

    return _make_gp(dim, budget, condition, **options)
