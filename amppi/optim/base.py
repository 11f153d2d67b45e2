"""The ask/tell interface every optimiser implements, and its fixed-capacity data buffer.

An optimiser is a NamedTuple of three pure functions (optax style), maximising an
objective ``g`` over the unit cube ``[0, 1]^d``:

    state = opt.init(key)
    x, state = opt.ask(key, state)      # x: (d,) in [0, 1]^d
    state = opt.tell(state, x, g)       # g: () float; non-finite g is recorded as failed

All three are jittable and run inside ``lax.scan``: the state has a fixed shape for
a given budget (``capacity``), so nothing grows while the loop runs.

Shared pieces, composed by the factories so that each file keeps only what is its own:

- :func:`observing`: an optimiser whose state is the :class:`Observations` buffer
  (``init`` empties it, ``tell`` records), around an ``ask`` of its own;
- :func:`model_or_uniform`: the ask "the model's point once ``ready(state)``, a uniform
  point before", for any state; :func:`enough_valid` is the usual ``ready``;
- :func:`ranked_or_best`: the recommendation "the told point the model scores highest
  once ``ready(state)``, the best observed point before" (:func:`best_ranked`,
  :func:`best_observed`);
- :func:`forwards_options`: a factory that passes ``**options`` on to another shows
  that one's keyword options in its signature, so ``inspect.signature`` (and
  :func:`amppi.optim.registry.make`) sees every option a name accepts;
- :func:`check_sizes`: a factory's static sizes; the other ``check_*`` are
  :mod:`amppi.checks`', re-exported here.

Initial design: a factory built with ``num_initial = N`` treats the first ``N`` points
it is told as its initial design, whether it asked for them (uniform points) or the
caller chose and told them before any ask; nothing assumes that a told point was asked.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from amppi.checks import (
    check_at_most,
    check_int,
    check_non_negative,
    check_positive,
    check_probability,
)

if TYPE_CHECKING:
    from amppi.optim.pretraining import Pretraining

__all__ = [
    "Observations",
    "Optimiser",
    "best_observed",
    "best_ranked",
    "check_at_most",
    "check_int",
    "check_non_negative",
    "check_positive",
    "check_probability",
    "check_sizes",
    "empty_observations",
    "enough_valid",
    "forwards_options",
    "model_or_uniform",
    "observing",
    "ranked_or_best",
    "record",
    "uniform",
    "valid_mask",
]

OptState = Any

#: The type of ``Optimiser.recommend``: ``recommend(key, state) -> (d,) point``.
Recommend = Callable[[Array, OptState], Float[Array, " d"]]


class Optimiser(NamedTuple):
    """Pure functions ``init(key)``, ``ask(key, state)`` and ``tell(state, x, g)``.

    Attributes:
        init: ``init(key) -> state``, a pytree of fixed shapes.
        ask: ``ask(key, state) -> (x, state)``, ``x`` ``(d,)`` in ``[0, 1]^d``.
        tell: ``tell(state, x, g) -> state`` for ``x`` ``(d,)`` and ``g`` ``()``, the
            objective to maximise; a non-finite ``g`` is recorded as a failed point.
        ask_batch: optional ``ask_batch(key, state, q) -> ((q, d) points, state)``, how
            the optimiser proposes ``q`` points at once (:mod:`amppi.optim.batch`;
            ``None``: ``q`` independent asks); call it through
            :func:`amppi.optim.batch.ask_batch`.
        pretrain: optional :class:`~amppi.optim.pretraining.Pretraining`: the number of
            pre-collected evaluations the optimiser fits on once, before its first ask,
            and that fit (``None``: none); a loop gives them with
            :func:`amppi.optim.pretraining.pretrain_states`.
        recommend: optional ``recommend(key, state) -> x`` ``(d,)``: the model-ranked
            final choice, beside the best observed point. Among the points told so far
            with a finite ``g``, the one the optimiser's own model ranks best, the model
            fitted on everything told exactly as its next ask would fit it (the same
            options, the same gamma or quantile at the current count, the same
            hyper-parameter handling, a held pretrained fit included; given the key of
            an ask, the very fit that ask makes). Until the model is ready (the ask's own
            rule) it is the best observed finite point; with no finite point told, NaN.
            Pure and jittable; the state is not changed. Each factory documents what its
            model ranks by (CMA-ES's is its distribution mean, not necessarily a told
            point). ``None``: the optimiser has no model (random search).

    Build one by name with :func:`amppi.optim.make`, or write your own around
    :func:`observing` (``examples/own_optimiser.py``).

    Example (a random search of one's own, its state the :class:`Observations`):
        >>> import jax
        >>> opt = observing(3, 8, lambda key, obs: (uniform(key, 3), obs))  # d, budget, ask
        >>> state = opt.init(jax.random.key(0))
        >>> x, state = opt.ask(jax.random.key(1), state)
        >>> state = opt.tell(state, x, 1.5)
        >>> x.shape, int(state.count)
        ((3,), 1)
    """

    init: Callable[[Array], OptState]
    ask: Callable[[Array, OptState], tuple[Float[Array, " d"], OptState]]
    tell: Callable[[OptState, Float[Array, " d"], Float[Array, ""]], OptState]
    ask_batch: Callable[[Array, OptState, int], tuple[Float[Array, "q d"], OptState]] | None = None
    pretrain: Pretraining | None = None
    recommend: Callable[[Array, OptState], Float[Array, " d"]] | None = None


class Observations(NamedTuple):
    """Every point told so far, in order, in buffers of fixed ``capacity``.

    Attributes:
        x: ``(capacity, d)`` points in the unit cube; rows ``>= count`` are zero.
        g: ``(capacity,)`` objective values; ``-inf`` in unused rows, and the
            raw (possibly non-finite) value in used rows.
        count: ``()`` int32, the number of points told.
    """

    x: Float[Array, "capacity d"]
    g: Float[Array, " capacity"]
    count: Int[Array, ""]


def empty_observations(capacity: int, dim: int) -> Observations:
    """An empty buffer for ``capacity`` observations of dimension ``dim``."""
    return Observations(
        x=jnp.zeros((capacity, dim)),
        g=jnp.full((capacity,), -jnp.inf),
        count=jnp.zeros((), jnp.int32),
    )


def record(obs: Observations, x: Float[Array, " d"], g: Float[Array, ""]) -> Observations:
    """Append ``(x, g)``; past capacity the last row is overwritten (never out of bounds)."""
    index = jnp.minimum(obs.count, obs.g.shape[0] - 1)
    return Observations(
        x=obs.x.at[index].set(jnp.asarray(x, obs.x.dtype)),
        g=obs.g.at[index].set(jnp.asarray(g, obs.g.dtype)),
        count=obs.count + 1,
    )


def valid_mask(obs: Observations) -> Bool[Array, " capacity"]:
    """Rows that hold a told point with a finite objective (failed points are excluded)."""
    used = jnp.arange(obs.g.shape[0]) < obs.count
    return used & jnp.isfinite(obs.g)


def uniform(key: Array, dim: int) -> Float[Array, " d"]:
    """A uniform random point of the unit cube, ``(dim,)``."""
    return jax.random.uniform(key, (dim,))


def check_sizes(dim: int, budget: int, num_initial: int) -> None:
    """Validate a factory's static sizes; raise ``ValueError`` naming the field and value.

    Args:
        dim: the search-space dimension, ``>= 1``.
        budget: the number of evaluations (the buffers' capacity), ``>= 1``.
        num_initial: the initial design's size (uniform points asked, or points told
            before the first ask), ``0 <= num_initial <= budget``.
    """
    check_int("dim", dim, 1)
    check_int("budget", budget, 1)
    check_int("num_initial", num_initial, 0)
    check_at_most("num_initial", num_initial, "budget", budget)


def observing(
    dim: int,
    budget: int,
    ask: Callable[[Array, Observations], tuple[Float[Array, " d"], Observations]],
    *,
    recommend: Recommend | None = None,
) -> Optimiser:
    """An optimiser whose state is the :class:`Observations` buffer, around its own ``ask``.

    ``init`` returns an empty buffer of capacity ``budget`` (the key is unused) and
    ``tell`` records ``(x, g)``; ``ask(key, obs) -> (x, obs)`` is the factory's, ``x``
    ``(dim,)`` in ``[0, 1]^dim`` (an example: :class:`Optimiser`'s); so is the optional
    ``recommend(key, obs) -> x`` (``Optimiser.recommend``; :func:`ranked_or_best`).
    """

    def init(key: Array) -> Observations:
        del key
        return empty_observations(budget, dim)

    return Optimiser(init, ask, record, recommend=recommend)


def model_or_uniform(
    dim: int,
    ready: Callable[[OptState], Bool[Array, ""]],
    model: Callable[[Array, OptState], tuple[Float[Array, " d"], OptState]],
) -> Callable[[Array, OptState], tuple[Float[Array, " d"], OptState]]:
    """The ask "``model(key, state)`` once ``ready(state)``, else a uniform point".

    The key is split into ``(uniform key, model key)``; the uniform branch leaves the
    state unchanged. Works for any state (an :class:`Observations` buffer or a state
    holding one).
    """

    def ask(key: Array, state: OptState) -> tuple[Float[Array, " d"], OptState]:
        key_random, key_model = jax.random.split(key)
        return jax.lax.cond(
            ready(state),
            lambda: model(key_model, state),
            lambda: (uniform(key_random, dim), state),
        )

    return ask


def best_ranked(obs: Observations, score: Float[Array, " capacity"]) -> Float[Array, " d"]:
    """The told point with a finite ``g`` whose ``score`` is largest.

    Ties in ``score`` (and rows whose score is NaN, which rank as ``-inf``) go to the
    larger ``g``, then to the earlier row; so a score that is ``-inf`` or NaN on every
    valid row gives :func:`best_observed`.

    Args:
        obs: the buffer.
        score: ``(capacity,)`` a model's score of each row (larger is better); only the
            valid rows (:func:`valid_mask`) are read.

    Returns:
        ``(d,)`` that row's point; NaN while no told point has a finite ``g``.
    """
    valid = valid_mask(obs)
    score = jnp.where(valid & ~jnp.isnan(score), score, -jnp.inf)
    top = valid & (score == jnp.max(jnp.where(valid, score, -jnp.inf)))
    row = jnp.argmax(jnp.where(top, obs.g, -jnp.inf))
    return jnp.where(jnp.any(valid), obs.x[row], jnp.nan)


def best_observed(obs: Observations) -> Float[Array, " d"]:
    """The told point with the largest finite ``g`` (the earliest on ties), ``(d,)``; NaN
    while none is finite."""
    return best_ranked(obs, jnp.zeros_like(obs.g))


def ranked_or_best(
    ready: Callable[[OptState], Bool[Array, ""]],
    score: Callable[[Array, OptState], Float[Array, " capacity"]],
    observations: Callable[[OptState], Observations] = lambda state: state,
) -> Recommend:
    """The recommendation "the told point ``score`` ranks best once ``ready(state)``, else
    the best observed point" (``Optimiser.recommend``).

    Args:
        ready: the ask's own rule for using its model.
        score: ``score(key, state) -> (capacity,)`` the model's score of every row of the
            buffer (larger is better), fitted as the ask fits it; called only when ready
            (outside ``vmap``).
        observations: where the state keeps its :class:`Observations`.

    Returns:
        ``recommend(key, state) -> (d,)`` (:func:`best_ranked`, :func:`best_observed`).
    """

    def recommend(key: Array, state: OptState) -> Float[Array, " d"]:
        obs = observations(state)
        return jax.lax.cond(
            ready(state),
            lambda: best_ranked(obs, score(key, state)),
            lambda: best_observed(obs),
        )

    return recommend


def enough_valid(min_valid: int) -> Callable[[Observations], Bool[Array, ""]]:
    """``ready(obs)``: at least ``min_valid`` told points have a finite objective."""

    def ready(obs: Observations) -> Bool[Array, ""]:
        return jnp.sum(valid_mask(obs)) >= min_valid

    return ready


def forwards_options(target: Callable[..., Any]) -> Callable[[Callable], Callable]:
    """Decorate a factory whose ``**options`` go to ``target``: its signature lists them.

    The decorated factory's ``__signature__`` is its own parameters without ``**options``,
    followed by ``target``'s keyword-only parameters it does not name itself (and
    ``target``'s own ``**kwargs``, if it has one). The factory's behaviour is unchanged.
    """

    def decorate(factory: Callable) -> Callable:
        own = inspect.signature(factory)
        kept = [p for p in own.parameters.values() if p.kind is not p.VAR_KEYWORD]
        names = {p.name for p in kept}
        forwarded = [
            p
            for p in inspect.signature(target).parameters.values()
            if p.kind in (p.KEYWORD_ONLY, p.VAR_KEYWORD) and p.name not in names
        ]
        factory.__signature__ = own.replace(parameters=kept + forwarded)
        return factory

    return decorate
