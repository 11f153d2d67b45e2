"""BORE's optimiser (Algorithm 3): a classifier of z = [g >= tau] as the acquisition.

:func:`make_bore` builds it over any :class:`Classifier` (a fit, a search for its argmax,
a score): at every ask past the initial design, the labels of
:mod:`amppi.optim.bore.labels` train the classifier from scratch on the valid
observations and the point it rates most likely positive is asked (Eq.
(max_acquisition)). While the valid observations lack a positive or a negative label,
the ask is a uniform point. ``Optimiser.recommend`` is the told point the classifier
fitted as the next ask would fit it scores highest.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from amppi.defaults import NUM_INITIAL
from amppi.optim.base import (
    Observations,
    Optimiser,
    check_int,
    check_non_negative,
    check_probability,
    check_sizes,
    observing,
    ranked_or_best,
    uniform,
    valid_mask,
)
from amppi.optim.batch import with_batch_rule
from amppi.optim.bore.labels import gamma_schedule, labels, upper_quantile

__all__ = ["Classifier", "make_bore"]


class Classifier(NamedTuple):
    """How BORE learns ``pi(x) = p(z = 1 | x)`` and maximises it.

    Attributes:
        fit: ``fit(key, x (n, d), z (n,), mask (n,)) -> params``, trained from scratch
            on the masked rows.
        propose: ``propose(key, params, incumbents (k, d)) -> x (d,)``, an approximate
            ``argmax_x pi(x)`` over the unit cube, searched near the incumbents too.
        score: optional ``score(params, x (m, d)) -> (m,)``, increasing in ``pi(x)``
            (uncapped), by which ``Optimiser.recommend`` ranks the told points
            (``None``: the optimiser has no ``recommend``).
    """

    fit: Callable[[Array, Array, Array, Array], Any]
    propose: Callable[[Array, Any, Array], Array]
    score: Callable[[Any, Array], Array] | None = None


def _check_bore_options(
    gamma_start: float,
    gamma_end: float,
    gamma: float | None,
    num_incumbents: int,
    min_distance: float,
    random_rate: float,
) -> None:
    check_probability("gamma_start", gamma_start)
    check_probability("gamma_end", gamma_end)
    if gamma is not None:
        check_probability("gamma", gamma)
    check_int("num_incumbents", num_incumbents, 0)
    check_non_negative("min_distance", min_distance)
    check_probability("random_rate", random_rate, zero=True)


def _incumbents(
    key: Array, obs: Observations, mask: Bool[Array, " n"], num: int
) -> Float[Array, "num d"]:
    """The ``num`` best valid observed points; uniform points stand in for missing ones."""
    best_g, best = jax.lax.top_k(jnp.where(mask, obs.g, -jnp.inf), num)
    fill = jax.random.uniform(key, (num, obs.x.shape[1]), obs.x.dtype)
    return jnp.where(jnp.isfinite(best_g)[:, None], obs.x[best], fill)


def _near_duplicate(
    obs: Observations, x: Float[Array, " d"], min_distance: float
) -> Bool[Array, ""]:
    """Whether ``x`` lies within ``min_distance`` (Euclidean) of a told point."""
    told = jnp.arange(obs.g.shape[0]) < obs.count
    distance = jnp.min(jnp.where(told, jnp.linalg.norm(obs.x - x, axis=-1), jnp.inf))
    return distance < min_distance


def make_bore(
    dim: int,
    budget: int,
    classifier: Classifier,
    *,
    num_initial: int = NUM_INITIAL,
    gamma_start: float = 0.5,
    gamma_end: float = 0.05,
    gamma: float | None = None,
    num_incumbents: int = 4,
    min_distance: float = 0.0,
    random_rate: float = 0.0,
    batch_rule: str = "liar",
) -> Optimiser:
    """BORE over ``[0, 1]^dim`` with a given classifier (Algorithm 3).

    Where each default comes from: ``gamma_start = 0.5`` and ``gamma_end = 0.05`` are
    the paper's (Sec. 5.2); ``min_distance = 0`` and ``random_rate = 0`` are Algorithm 3
    (the reference implementation's options, off); ``num_initial = 5`` is the initial
    design every model-based method here shares, not tuned; ``num_incumbents = 4``
    best observed points among the acquisition search's starts is ours, not tuned
    (the paper only asks for the argmax).

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations ``n``, the capacity of the observation buffer.
        classifier: how ``pi`` is trained and maximised.
        num_initial: initial design size (uniform points) before the classifier is used.
        gamma_start: ``gamma_1`` of the linear schedule, in ``(0, 1)``.
        gamma_end: ``gamma_n`` of the linear schedule, in ``(0, 1)``.
        gamma: a fixed ``gamma`` instead of the schedule, if given.
        num_incumbents: best valid observations handed to the acquisition search.
        min_distance: an argmax closer than this (Euclidean, in the unit cube) to a
            told point is replaced by a uniform random point, as the BORE authors'
            reference implementation replaces duplicates; ``0`` is Algorithm 3. It
            guards against a collapse in which the positives, the argmax and the next
            asks sit in one cluster; with a noisy ``g`` a near-duplicate is also a
            re-evaluation of a good point, which the mean of the evaluations rewards.
        random_rate: probability, in ``[0, 1)``, that an ask after the initial points
            is a uniform random point instead of the argmax (epsilon-greedy; the
            reference implementation's default is 0.1).
        batch_rule: how ``q > 1`` points are asked at once (beyond the paper,
            :mod:`amppi.optim.batch`): ``"liar"`` (each pending point labelled negative
            and the classifier refitted: :func:`~amppi.optim.batch.constant_liar`) or
            ``"independent"`` (``q`` argmaxes from independent keys, one fit each, no
            information shared). ``q = 1`` never uses it.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` whose state is the
        :class:`~amppi.optim.base.Observations` buffer; its ``recommend`` (when the
        classifier has a ``score``) is the told point the classifier, fitted with the
        key ``ask`` would fit it with, scores highest (module docstring).
    """
    check_sizes(dim, budget, num_initial)
    _check_bore_options(gamma_start, gamma_end, gamma, num_incumbents, min_distance, random_rate)
    num_incumbents = min(num_incumbents, budget)

    def current_labels(state: Observations) -> tuple[Bool[Array, " n"], Bool[Array, " n"]]:
        """(valid rows, labels z) at the point being asked (steps 1 and 2)."""
        mask = valid_mask(state)
        if gamma is None:
            gamma_t = gamma_schedule(state.count + 1, budget, gamma_start, gamma_end)
        else:
            gamma_t = jnp.asarray(gamma, jnp.float32)
        return mask, labels(state.g, mask, upper_quantile(state.g, mask, gamma_t))

    def model_ready(state: Observations, mask: Array, z: Array) -> Bool[Array, ""]:
        """Past the initial design, with a positive and a negative label."""
        return (state.count >= num_initial) & jnp.any(z) & jnp.any(mask & ~z)

    def ask(key: Array, state: Observations) -> tuple[Float[Array, " d"], Observations]:
        random_key, fit_key, propose_key, fill_key, explore_key = jax.random.split(key, 5)
        mask, z = current_labels(state)
        use_model = model_ready(state, mask, z)
        if random_rate > 0:
            use_model &= ~jax.random.bernoulli(explore_key, random_rate)
        random_point = uniform(random_key, dim)

        def model_point() -> Array:  # step 3
            params = classifier.fit(fit_key, state.x, z.astype(state.x.dtype), mask)
            incumbents = _incumbents(fill_key, state, mask, num_incumbents)
            return classifier.propose(propose_key, params, incumbents)

        x = jax.lax.cond(use_model, model_point, lambda: random_point)
        if min_distance > 0:
            x = jnp.where(use_model & _near_duplicate(state, x, min_distance), random_point, x)
        return x, state

    def ready(state: Observations) -> Bool[Array, ""]:
        return model_ready(state, *current_labels(state))

    def score(key: Array, state: Observations) -> Float[Array, " n"]:
        """The classifier ``ask(key, state)`` fits, scoring every told point."""
        _, fit_key, _, _, _ = jax.random.split(key, 5)
        mask, z = current_labels(state)
        params = classifier.fit(fit_key, state.x, z.astype(state.x.dtype), mask)
        return classifier.score(params, state.x)

    recommend = None if classifier.score is None else ranked_or_best(ready, score)
    # the liar: pending points labelled negative
    return with_batch_rule(observing(dim, budget, ask, recommend=recommend), batch_rule)
