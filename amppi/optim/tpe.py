"""Tree-structured Parzen estimator (Bergstra et al. 2011) on the unit cube.

The valid observations are split at the ``gamma``-quantile of ``g`` into the good group
(the best ``ceil(gamma n)``) and the bad group (the rest). Each group gives a Parzen
density over ``[0, 1]^d``: a mixture with one product kernel per observation, each a
product of Gaussians truncated to ``[0, 1]`` per dimension, plus a prior component
(truncated ``N(1/2, 1)`` per dimension, weight ``prior_weight``), every kernel weighted
equally:

    a(x) = (prior_weight p0(x) + sum_{i good} k_i(x)) / (prior_weight + n_good)
    b(x) = (prior_weight p0(x) + sum_{i bad}  k_i(x)) / (prior_weight + n_bad)

The kernels of a group share the per-dimension bandwidth ``0.2 m^(-1/(d + 4))`` for a
group of ``m`` points (the Scott-like rule of Optuna's multivariate TPE; Falkner et al.
2018 and Watanabe 2023 study this multivariate variant). ``num_candidates`` points are
drawn from ``a`` and the one maximising the density ratio ``r_0(x) = a(x) / b(x)`` of the
paper's Eq. (ratio) is asked; expected improvement grows with it (Bergstra et al. 2011).

The model-ranked final choice (``Optimiser.recommend``) is the told point with a finite
``g`` whose ratio ``a(x) / b(x)``, from the groups the next ask would split, is largest
(ties to the larger ``g``); the best observed point until the ask would use the
estimators. It draws nothing, so its key is unused.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.scipy.special import log_ndtr, logsumexp
from jaxtyping import Array, Bool, Float

from amppi.defaults import NUM_INITIAL
from amppi.optim.base import (
    Observations,
    Optimiser,
    check_int,
    check_positive,
    check_probability,
    check_sizes,
    enough_valid,
    model_or_uniform,
    observing,
    ranked_or_best,
    valid_mask,
)
from amppi.optim.batch import with_batch_rule

__all__ = [
    "bandwidth",
    "make_tpe",
    "parzen_log_pdf",
    "sample_parzen",
    "split",
    "truncated_normal_log_pdf",
]

# The prior component of every Parzen estimator: N(PRIOR_MEAN, PRIOR_STD^2) on [0, 1].
PRIOR_MEAN = 0.5
PRIOR_STD = 1.0


def truncated_normal_log_pdf(
    x: Float[Array, "*b"], mean: Float[Array, "*b"], std: Float[Array, "*b"]
) -> Float[Array, "*b"]:
    """Log density of ``N(mean, std^2)`` truncated to ``[0, 1]``, evaluated at ``x`` in it.

    ``x``, ``mean`` and ``std`` broadcast together; the result has their shape.
    """
    z = (x - mean) / std
    upper, lower = (1.0 - mean) / std, -mean / std
    # log(Phi(upper) - Phi(lower)), computed in the lower tail (by symmetry) to stay stable.
    upper, lower = jnp.where(lower > 0, -lower, upper), jnp.where(lower > 0, -upper, lower)
    log_mass = log_ndtr(upper) + jnp.log1p(-jnp.exp(log_ndtr(lower) - log_ndtr(upper)))
    return -0.5 * z**2 - 0.5 * math.log(2.0 * math.pi) - jnp.log(std) - log_mass


def bandwidth(count: Float[Array, ""], dim: int) -> Float[Array, ""]:
    """Per-dimension kernel width ``0.2 max(count, 1)^(-1/(d + 4))`` of a group of points."""
    return 0.2 * jnp.maximum(count, 1.0) ** (-1.0 / (dim + 4))


def _components(
    centres: Float[Array, "n d"], members: Bool[Array, " n"], prior_weight: float
) -> tuple[Float[Array, "k d"], Float[Array, "k d"], Float[Array, " k"]]:
    """Means, widths and log weights of a group's ``n + 1`` mixture components (prior last)."""
    dim = centres.shape[-1]
    width = bandwidth(jnp.sum(members), dim)
    means = jnp.concatenate([centres, jnp.full((1, dim), PRIOR_MEAN)])
    stds = jnp.concatenate([jnp.full_like(centres, width), jnp.full((1, dim), PRIOR_STD)])
    log_weights = jnp.concatenate(
        [jnp.where(members, 0.0, -jnp.inf), jnp.array([math.log(prior_weight)])]
    )
    return means, stds, log_weights - logsumexp(log_weights)


def parzen_log_pdf(
    x: Float[Array, "m d"],
    centres: Float[Array, "n d"],
    members: Bool[Array, " n"],
    prior_weight: float,
) -> Float[Array, " m"]:
    """Log density of a group's Parzen estimator at ``x``.

    Args:
        x: ``(m, d)`` points of the unit cube.
        centres: ``(n, d)`` observed points (the buffer).
        members: ``(n,)`` the rows that belong to the group.
        prior_weight: weight of the prior component relative to one observation's.

    Returns:
        ``(m,)`` log densities.
    """
    means, stds, log_weights = _components(centres, members, prior_weight)
    per_dim = truncated_normal_log_pdf(x[:, None, :], means[None], stds[None])
    return logsumexp(log_weights[None] + jnp.sum(per_dim, axis=-1), axis=-1)


def sample_parzen(
    key: Array,
    num: int,
    centres: Float[Array, "n d"],
    members: Bool[Array, " n"],
    prior_weight: float,
) -> Float[Array, "num d"]:
    """Draw ``num`` points from a group's Parzen estimator (component, then kernel).

    ``centres`` ``(n, d)`` are the told points, ``members`` ``(n,)`` the group's mask;
    returns ``(num, d)`` points of ``[0, 1]^d``.
    """
    key_component, key_point = jax.random.split(key)
    means, stds, log_weights = _components(centres, members, prior_weight)
    which = jax.random.categorical(key_component, log_weights, shape=(num,))
    mean, std = means[which], stds[which]
    z = jax.random.truncated_normal(key_point, -mean / std, (1.0 - mean) / std)
    return jnp.clip(mean + std * z, 0.0, 1.0)


def split(obs: Observations, gamma: float) -> tuple[Bool[Array, " n"], Bool[Array, " n"]]:
    """Good and bad masks: the best ``ceil(gamma n)`` valid rows (at least one) and the rest.

    Ties are broken by order of arrival. Failed and unused rows are in neither group.
    Both masks are ``(capacity,)``.
    """
    mask = valid_mask(obs)
    count = jnp.sum(mask)
    num_good = jnp.maximum(jnp.ceil(gamma * count), 1.0)
    order = jnp.argsort(-jnp.where(mask, obs.g, -jnp.inf), stable=True)
    rank = jnp.zeros_like(order).at[order].set(jnp.arange(order.shape[0]))
    good = mask & (rank < num_good)
    return good, mask & ~good


def make_tpe(
    dim: int,
    budget: int,
    *,
    num_initial: int = NUM_INITIAL,
    gamma: float = 0.5,
    num_candidates: int = 24,
    prior_weight: float = 1.0,
    batch_rule: str = "independent",
) -> Optimiser:
    """TPE over ``[0, 1]^dim`` with the paper's quantile ``gamma = 0.5`` (Sec. 5.2).

    Until ``max(num_initial, 2)`` valid points are known (asked as uniform points, or
    told as an initial design before the first ask), points are uniform.

    Where each default comes from: ``gamma = 0.5`` is the paper's (Sec. 5.2, "Other
    methods"); ``num_candidates = 24`` and ``prior_weight = 1`` are Optuna's
    ``TPESampler`` defaults (``n_ei_candidates``, ``prior_weight``), like the bandwidth
    rule (module docstring); ``num_initial = 5`` is the initial design every model-based
    method here shares, not tuned; ``batch_rule = "independent"`` is Optuna's default
    (``constant_liar=False``). None was tuned on any benchmark.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        num_initial: initial design size (uniform points) before the estimators are used.
        gamma: quantile of the good group, in ``(0, 1)``.
        num_candidates: points drawn from ``a(x)`` per ask.
        prior_weight: weight of each estimator's prior component, ``> 0``.
        batch_rule: how ``q > 1`` points are asked at once (beyond the paper,
            :mod:`amppi.optim.batch`): ``"independent"`` (``q`` draws from one density
            ratio) or ``"liar"`` (each pending point told the worst ``g``, so it joins
            the bad group: Optuna's ``constant_liar=True``). ``q = 1`` never uses it.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` whose state is the
        :class:`~amppi.optim.base.Observations` buffer; its ``recommend`` is the told
        point of largest density ratio (module docstring).
    """
    check_sizes(dim, budget, num_initial)
    check_probability("gamma", gamma)
    check_int("num_candidates", num_candidates, 1)
    check_positive("prior_weight", prior_weight)

    def log_ratio(
        points: Float[Array, "m d"], obs: Observations, good: Array, bad: Array
    ) -> Float[Array, " m"]:
        """``log a(x) - log b(x)`` at ``(m, d)`` points, for the groups ``good``, ``bad``."""
        return parzen_log_pdf(points, obs.x, good, prior_weight) - parzen_log_pdf(
            points, obs.x, bad, prior_weight
        )

    def model_ask(key: Array, obs: Observations) -> tuple[Float[Array, " d"], Observations]:
        good, bad = split(obs, gamma)
        candidates = sample_parzen(key, num_candidates, obs.x, good, prior_weight)
        score = log_ratio(candidates, obs, good, bad)
        return candidates[jnp.argmax(score)], obs

    def told_log_ratio(key: Array, obs: Observations) -> Float[Array, " n"]:
        """The next ask's ``log a(x) - log b(x)`` at every told point."""
        del key
        return log_ratio(obs.x, obs, *split(obs, gamma))

    ready = enough_valid(max(num_initial, 2))
    ask = model_or_uniform(dim, ready, model_ask)
    recommend = ranked_or_best(ready, told_log_ratio)
    return with_batch_rule(observing(dim, budget, ask, recommend=recommend), batch_rule)
