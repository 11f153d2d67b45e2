"""BORE: Bayesian optimisation by density-ratio estimation with a probabilistic classifier.

Paper Sections 2.3 and 4.2, Algorithm 3. At every ask after ``num_initial`` initial
points (uniform points it asks for, or a design told before the first ask):

1. ``gamma_t = gamma_1 - (t - 1) / (n - 1) (gamma_1 - gamma_n)`` (linear decay), where
   ``t`` is the 1-based index of the point being asked *counting the initial points*
   (``t = count + 1``, so the schedule spans the whole budget ``n``), or a fixed
   ``gamma``;
2. ``tau`` is the ``gamma_t``-quantile of the valid observations, ``gamma_t = P(g >= tau)``,
   and ``z_k = [g_k >= tau]`` (Eq. (separation));
3. a classifier ``pi(x) ~ p(z = 1 | x)`` is trained from scratch (fresh weights from the
   key) on every valid observation, and ``x_t = argmax pi(x)`` over the unit cube
   (Eq. (max_acquisition)), found by a multi-start search; ``pi ~ gamma r_gamma`` is the
   gamma-relative density ratio (Eq. (relativeratio)).

The model-ranked final choice (``Optimiser.recommend``): the classifier fitted as the
next ask would fit it (the gamma of the point being asked, ``t = count + 1``), and the
told point with a finite ``g`` it scores highest (the MLP's logit, the forest's ``pi``;
ties to the larger ``g``); the best observed point until the ask would use the model
(past the initial design, with a positive and a negative label; ``random_rate``'s coin is
an exploration choice of the ask, not part of that rule).

Failed (non-finite) observations never enter the quantile or the labels. While the
valid observations do not hold both a positive and a negative label (for instance all
evaluations failed), ``ask`` falls back to a uniform random point.

The paper's methods, under the paper's names:

- ``bore-mlp`` (:func:`make_bore_mlp`): the MLP of Sec. 5.2, its logit (same argmax as
  ``pi``) maximised by multi-start projected gradient ascent from the best of a uniform
  screen and from the best observed points;
- ``bore-rf`` (:func:`make_bore_rf`): a random forest of 50 trees, ``pi`` maximised by
  random search then elitist perturbation.

Our variants beside them, each a registry name of its own:

- ``bore-mlp-local`` (:func:`make_bore_mlp_local`): the logit capped (a random
  near-certain positive is asked, not the extreme of an extrapolating score), and a
  local screen around the best observed point ahead of the uniform one;
- ``bore-rf-cap`` (:func:`make_bore_rf_cap`): the forest's ``pi`` capped, and a
  near-duplicate filter.

Two options of the BORE authors' reference implementation, off in the paper's methods:
an argmax within ``min_distance`` of a told point (a near-duplicate) is replaced by a
uniform random point, and with probability ``random_rate`` so is any ask
(epsilon-greedy). Measured regrets of every variant and option: ``benchmarks/RESULTS.md``
(optimisers) and ``benchmarks/results/optimisers/bore_mlp_hartmann6_search.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from amppi.optim.acquisition import (
    EvolutionConfig,
    GradientConfig,
    maximise_by_evolution,
    maximise_by_gradient,
)
from amppi.optim.base import (
    Observations,
    Optimiser,
    check_int,
    check_non_negative,
    check_probability,
    check_sizes,
    forwards_options,
    observing,
    ranked_or_best,
    uniform,
    valid_mask,
)
from amppi.optim.batch import with_batch_rule
from amppi.optim.classifiers.forest import ForestConfig, fit_forest, forest_probability
from amppi.optim.classifiers.mlp import MLPConfig, fit_mlp, mlp_logit

__all__ = [
    "Classifier",
    "gamma_schedule",
    "labels",
    "make_bore",
    "make_bore_mlp",
    "make_bore_mlp_local",
    "make_bore_rf",
    "make_bore_rf_cap",
    "upper_quantile",
]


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


def gamma_schedule(
    t: Array | int, budget: int, gamma_start: float, gamma_end: float
) -> Float[Array, ""]:
    """Linear decay ``gamma_t = gamma_1 - (t - 1) / (n - 1) (gamma_1 - gamma_n)`` (Alg. 3).

    Args:
        t: 1-based iteration index, clipped to ``[1, budget]``.
        budget: the number of iterations ``n``; with ``n = 1``, ``gamma_1``.
        gamma_start: ``gamma_1``.
        gamma_end: ``gamma_n``.

    Returns:
        ``()`` the proportion of observations labelled positive at iteration ``t``.
    """
    t = jnp.clip(jnp.asarray(t, jnp.float32), 1, budget)
    fraction = (t - 1) / max(budget - 1, 1)
    return gamma_start - fraction * (gamma_start - gamma_end)


def upper_quantile(
    g: Float[Array, " n"], mask: Bool[Array, " n"], gamma: Float[Array, ""] | float
) -> Float[Array, ""]:
    """The threshold ``tau`` with ``gamma = P(g >= tau)`` over the masked values.

    With ``m`` masked values, ``tau`` is the ``k``-th largest of them for
    ``k = clip(ceil(gamma m), 1, m)``: at least one point is positive, and at most a
    ``gamma`` share of them unless ties at ``tau`` (which are all positive) add more.
    Rows outside the mask, and non-finite values, are ignored.

    Args:
        g: ``(n,)`` objective values (to maximise).
        mask: ``(n,)`` rows to consider.
        gamma: target share of positives, in ``(0, 1)``.

    Returns:
        ``()`` ``tau``; ``+inf`` when no row is valid (then every label is 0).
    """
    valid = mask & jnp.isfinite(g)
    m = jnp.sum(valid)
    # 1e-6 keeps float rounding (0.3 * 10 = 3.0000001) from adding a positive.
    k = jnp.clip(jnp.ceil(gamma * m - 1e-6), 1, jnp.maximum(m, 1)).astype(jnp.int32)
    descending = -jnp.sort(-jnp.where(valid, g, -jnp.inf))
    return jnp.where(m > 0, descending[k - 1], jnp.inf)


def labels(
    g: Float[Array, " n"], mask: Bool[Array, " n"], tau: Float[Array, ""]
) -> Bool[Array, " n"]:
    """BORE's labels ``z = [g >= tau]`` (Eq. (separation)); masked-out rows are ``False``.

    ``g`` and ``mask`` are ``(n,)``, ``tau`` ``()``; returns ``(n,)`` booleans (a
    non-finite ``g`` is never positive).
    """
    return mask & jnp.isfinite(g) & (g >= tau)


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
    num_initial: int = 5,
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


def _mlp_classifier(net: MLPConfig, search: GradientConfig) -> Classifier:
    """The MLP trained by :func:`fit_mlp`, its logit maximised by gradient ascent."""
    return Classifier(
        fit=lambda key, x, z, mask: fit_mlp(key, net, x, z, mask),
        propose=lambda key, params, incumbents: maximise_by_gradient(
            key, search, lambda x: mlp_logit(net, params, x), incumbents
        ),
        score=lambda params, x: mlp_logit(net, params, x),
    )


def _forest_classifier(forest: ForestConfig, search: EvolutionConfig) -> Classifier:
    """The forest grown by :func:`fit_forest`, its ``pi`` maximised by evolution."""
    return Classifier(
        fit=lambda key, x, z, mask: fit_forest(key, forest, x, z, mask),
        propose=lambda key, params, incumbents: maximise_by_evolution(
            key, search, lambda x: forest_probability(params, x), incumbents
        ),
        score=forest_probability,
    )


@forwards_options(make_bore)
def make_bore_mlp(
    dim: int,
    budget: int,
    *,
    hidden: tuple[int, ...] = (32, 32),
    epochs: int = 1000,
    batch_size: int = 32,
    learning_rate: float = 1e-3,
    num_candidates: int = 2048,
    num_starts: int = 8,
    ascent_steps: int = 50,
    ascent_learning_rate: float = 0.05,
    saturation: float = math.inf,
    num_local: int = 0,
    local_scale: float = 0.1,
    **bore_options: Any,
) -> Optimiser:
    """BORE-MLP as the paper describes it (Algorithm 3, Sec. 5.2).

    The classifier: 2 hidden layers of 32 ReLU units, a sigmoid output, binary
    cross-entropy, Adam, batch size 32, 1000 epochs (Sec. 5.2); Adam's step
    ``learning_rate = 1e-3``, which the paper does not give, is Adam's and Keras's
    default. ``argmax pi(x)`` is searched as the argmax of the logit (the same point:
    the sigmoid is increasing, and the logit's gradient does not vanish where ``pi``
    saturates) by multi-start projected Adam ascent: ``num_candidates = 2048`` uniform
    points are screened and the ascent (``ascent_steps = 50`` steps of
    ``ascent_learning_rate = 0.05``) starts from the best ``num_starts = 8`` of them
    and from the ``num_incumbents`` best observed points; the best end point is asked.
    The paper asks for the argmax by a global search and gives no search settings;
    these are ours (a screen and restarts like the reference implementation's
    multi-start), not tuned on the paper's tasks. A ReLU network's logit grows without
    bound away from the data, so this argmax often lies on the cube's boundary; the
    capped variant is :func:`make_bore_mlp_local`.

    Args:
        dim, budget: as in :func:`make_bore`.
        hidden, epochs, batch_size, learning_rate: the MLP and its Adam training
            (:class:`~amppi.optim.classifiers.mlp.MLPConfig`).
        num_candidates, num_starts, ascent_steps, ascent_learning_rate, saturation,
            num_local, local_scale: the screen and the multi-start ascent
            (:class:`~amppi.optim.acquisition.GradientConfig`); ``saturation = inf``
            and ``num_local = 0`` (no cap, no local screen) are the paper's plain argmax.
        **bore_options: the keyword options of :func:`make_bore`, with its defaults.
    """
    net = MLPConfig(tuple(hidden), epochs, batch_size, learning_rate)
    search = GradientConfig(
        num_candidates,
        num_starts,
        ascent_steps,
        ascent_learning_rate,
        saturation,
        num_local,
        local_scale,
    )
    return make_bore(dim, budget, _mlp_classifier(net, search), **bore_options)


@forwards_options(make_bore_mlp)
def make_bore_mlp_local(
    dim: int,
    budget: int,
    *,
    num_incumbents: int = 1,
    saturation: float = 5.0,
    num_local: int = 256,
    local_scale: float = 0.1,
    **options: Any,
) -> Optimiser:
    """BORE-MLP with a capped logit and a local screen (ours, beside the paper's).

    What it adds to :func:`make_bore_mlp`, whose other defaults it keeps:

    - the score maximised is ``min(logit(x), saturation)`` with ``saturation = 5``
      (``pi >= 0.993``): every near-certain positive is a maximiser and the first
      screened one is asked, instead of the extreme of an extrapolating logit on the
      cube's faces; with far fewer epochs than 1000 the logits stay below the cap and
      the argmax returns to the boundary;
    - ``num_local = 256`` Gaussian perturbations (std ``local_scale = 0.1``) of the
      ``num_incumbents = 1`` best observed point are screened ahead of the uniform
      points, so that when one reaches the cap the ask refines the best point inside
      the positive region rather than a uniform point of a region that is mostly
      extrapolation.

    Where the defaults were chosen: on the synthetic benchmarks (noisy Hartmann6, 20
    seeds for each hypothesis and 20 fresh seeds to confirm; Branin and the
    heteroscedastic Branin checked), ``benchmarks/results/optimisers/bore_mlp_hartmann6_search.md``;
    regrets in ``benchmarks/RESULTS.md``. Until this variant got its name these were
    ``bore-mlp``'s defaults: it gives that optimiser's points bit for bit.

    Args:
        dim, budget: as in :func:`make_bore`.
        num_incumbents, saturation, num_local, local_scale: as in :func:`make_bore_mlp`.
        **options: the other options of :func:`make_bore_mlp` and :func:`make_bore`.
    """
    return make_bore_mlp(
        dim,
        budget,
        num_incumbents=num_incumbents,
        saturation=saturation,
        num_local=num_local,
        local_scale=local_scale,
        **options,
    )


@forwards_options(make_bore)
def make_bore_rf(
    dim: int,
    budget: int,
    *,
    num_trees: int = 50,
    depth: int = 8,
    num_split_candidates: int = 16,
    num_candidates: int = 1024,
    num_elites: int = 16,
    num_children: int = 8,
    num_rounds: int = 4,
    scale: float = 0.1,
    saturation: float = math.inf,
    **bore_options: Any,
) -> Optimiser:
    """BORE-RF as the paper describes it (Algorithm 3, Sec. 5.2: 50 trees).

    The classifier is a random forest of ``num_trees = 50`` (the paper's); the paper
    gives no tree settings, and ``depth = 8`` with ``num_split_candidates = 16``
    random splits per node (extremely randomised trees) are ours, not tuned.
    ``argmax pi(x)`` is searched by random search over ``num_candidates = 1024``
    uniform points, then ``num_rounds = 4`` rounds of Gaussian perturbation (std
    ``scale = 0.1``, halving each round) of the ``num_elites = 16`` best points and of
    the ``num_incumbents`` best observed points, ``num_children = 8`` each; these
    search settings are ours, not tuned. The forest's exact maximum is the small box
    where most trees vote positive, next to the best observations; the capped variant
    is :func:`make_bore_rf_cap`.

    Args:
        dim, budget: as in :func:`make_bore`.
        num_trees, depth, num_split_candidates: the forest
            (:class:`~amppi.optim.classifiers.forest.ForestConfig`).
        num_candidates, num_elites, num_children, num_rounds, scale, saturation: the
            random and evolutionary search
            (:class:`~amppi.optim.acquisition.EvolutionConfig`); ``saturation = inf``
            is the paper's plain argmax.
        **bore_options: the keyword options of :func:`make_bore`, with its defaults.
    """
    forest = ForestConfig(num_trees, depth, num_split_candidates)
    search = EvolutionConfig(
        num_candidates, num_elites, num_children, num_rounds, scale, saturation
    )
    return make_bore(dim, budget, _forest_classifier(forest, search), **bore_options)


@forwards_options(make_bore_rf)
def make_bore_rf_cap(
    dim: int,
    budget: int,
    *,
    saturation: float = 0.8,
    min_distance: float = 0.02,
    **options: Any,
) -> Optimiser:
    """BORE-RF with a capped ``pi`` and a near-duplicate filter (ours, beside the paper's).

    What it adds to :func:`make_bore_rf`, whose other defaults it keeps:

    - the score maximised is ``min(pi(x), saturation)`` with ``saturation = 0.8``:
      every point that 80 % of the trees call positive is a maximiser and a random one
      is asked, where the plain argmax makes BORE-RF a slow local search that crawls
      from the first good point;
    - ``min_distance = 0.02``: an argmax within 0.02 of a told point is replaced by a
      uniform point (the reference implementation's duplicate check), which mends the
      runs in which the positives and the asks collapse into one cluster.

    Where the defaults were chosen: on the synthetic benchmarks (Branin, noisy
    Hartmann6, the heteroscedastic Branin; the cap on 10 seeds, the filter on 10, 40
    and 100 seeds of the heteroscedastic Branin), ``benchmarks/RESULTS.md``. With
    ``min_distance = 0`` it gives the points of ``bore-rf`` before the paper's version
    took that name, bit for bit.

    Args:
        dim, budget: as in :func:`make_bore`.
        saturation: as in :func:`make_bore_rf`.
        min_distance: as in :func:`make_bore`.
        **options: the other options of :func:`make_bore_rf` and :func:`make_bore`.
    """
    return make_bore_rf(dim, budget, saturation=saturation, min_distance=min_distance, **options)
