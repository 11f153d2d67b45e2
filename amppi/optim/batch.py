"""q candidates per ask, to be evaluated in one batched call (beyond the paper).

Algorithm 3 asks one candidate per iteration, but on a GPU an iteration's cost is set by
the episodes' sequential depth, not by how many run side by side, so ``q`` candidates cost
little more than one. Two rules make ``q`` points of any optimiser:

- :func:`independent`: ``q`` asks from the same state with the keys
  ``jax.random.split(key, q)`` (random search: ``q`` uniform points; TPE: ``q`` draws;
  CMA-ES: ``q`` members of one population);
- :func:`constant_liar`: ask, tell the point a lie (the worst finite ``g`` told so far, the
  pessimistic liar of Ginsbourger, Le Riche and Carraro 2010), ask again from that
  fantasised state, ``q`` times; the lies are discarded. A model-based method then sees
  its pending points as poor and looks elsewhere: BORE's classifier labels them negative,
  GP-BO's posterior is pulled down around them. It costs ``q`` model fits per ask.

Every optimiser has one (``Optimiser.ask_batch``; ``None`` means :func:`independent`);
:func:`ask_batch` and :func:`tell_batch` are what a loop calls. ``q = 1`` is exactly
``ask`` and ``tell``, bit for bit. A batch of ``q`` points needs room for ``q`` told points
in the optimiser's buffers: build it with ``budget`` = the number of evaluations.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from amppi.checks import check_choice
from amppi.optim.base import Observations, Optimiser, OptState, check_int, valid_mask

__all__ = [
    "BATCH_RULES",
    "BatchAsk",
    "ask_batch",
    "constant_liar",
    "independent",
    "tell_batch",
    "with_batch_rule",
]

#: The type of a batch rule: ``ask(key, state, q) -> ((q, d) points, state)``.
BatchAsk = Callable[[Array, OptState, int], tuple[Float[Array, "q d"], OptState]]


def independent(opt: Optimiser) -> BatchAsk:
    """``q`` asks of the same state with independent keys; the state of the first ask."""

    def ask(key: Array, state: OptState, q: int) -> tuple[Float[Array, "q d"], OptState]:
        xs, states = jax.vmap(opt.ask, in_axes=(0, None))(jax.random.split(key, q), state)
        return xs, jax.tree.map(lambda leaf: leaf[0], states)

    return ask


def worst_finite(obs: Observations) -> Float[Array, ""]:
    """The lowest finite ``g`` told, ``0`` while none is."""
    mask = valid_mask(obs)
    return jnp.where(jnp.any(mask), jnp.min(jnp.where(mask, obs.g, jnp.inf)), 0.0)


def constant_liar(
    opt: Optimiser, observations: Callable[[OptState], Observations] = lambda state: state
) -> BatchAsk:
    """Ask, tell a lie, ask again: ``q`` points, the lies discarded (module docstring).

    Args:
        opt: the optimiser.
        observations: where its state keeps the told points (the lie is their worst
            finite ``g``).

    Returns:
        ``ask(key, state, q) -> ((q, d) points, the state of the first ask)``; the first
        point is ``opt.ask(keys[0], state)``'s, ``keys = jax.random.split(key, q)``.
    """

    def ask(key: Array, state: OptState, q: int) -> tuple[Float[Array, "q d"], OptState]:
        keys = jax.random.split(key, q)
        first, asked = opt.ask(keys[0], state)
        lie = worst_finite(observations(state))

        def fantasise(fantasy: OptState, k: Array) -> tuple[OptState, Array]:
            x, fantasy = opt.ask(k, fantasy)
            return opt.tell(fantasy, x, lie), x

        fantasy = opt.tell(asked, first, lie)
        _, rest = jax.lax.scan(fantasise, fantasy, keys[1:])
        return jnp.concatenate([first[None], rest]), asked

    return ask


#: The rules :func:`with_batch_rule` accepts: :func:`constant_liar`, :func:`independent`.
BATCH_RULES = ("liar", "independent")


def with_batch_rule(
    opt: Optimiser,
    rule: str,
    observations: Callable[[OptState], Observations] = lambda state: state,
) -> Optimiser:
    """``opt`` asking ``q > 1`` points by ``rule``: ``"liar"`` or ``"independent"``.

    Raises:
        ValueError: naming ``batch_rule`` for another value.
    """
    check_choice("batch_rule", rule, BATCH_RULES)
    if rule == "independent":
        return opt._replace(ask_batch=None)
    return opt._replace(ask_batch=constant_liar(opt, observations))


def ask_batch(
    opt: Optimiser, key: Array, state: OptState, q: int
) -> tuple[Float[Array, "q d"], OptState]:
    """``q`` points to evaluate together: ``opt.ask`` itself at ``q = 1``, else its rule.

    Args:
        opt: the optimiser (its ``ask_batch`` rule; ``None``: :func:`independent`).
        key: the ask's key (at ``q = 1`` passed to ``opt.ask`` unchanged).
        state: the optimiser's state.
        q: static number of points, ``>= 1``.

    Returns:
        ``(q, d)`` points and the state to tell them to (with :func:`tell_batch`).

    Raises:
        ValueError: ``q`` is not an int ``>= 1``.

    Example (four candidates per round, told together; BORE and GP-BO would ask them by
    the constant liar, random search by independent draws):
        >>> import jax
        >>> from amppi.optim import make
        >>> opt = make("random", dim=2, budget=8)
        >>> state = opt.init(jax.random.key(0))
        >>> xs, state = ask_batch(opt, jax.random.key(1), state, q=4)
        >>> xs.shape  # evaluate them (gs: (4,)), then tell_batch(opt, state, xs, gs)
        (4, 2)
    """
    check_int("q", q, 1)
    if q == 1:
        x, state = opt.ask(key, state)
        return x[None], state
    rule = opt.ask_batch if opt.ask_batch is not None else independent(opt)
    return rule(key, state, q)


def tell_batch(
    opt: Optimiser, state: OptState, xs: Float[Array, "q d"], gs: Float[Array, " q"]
) -> OptState:
    """Tell ``q`` evaluated points in order (``opt.tell`` itself at ``q = 1``).

    ``xs`` is ``(q, d)`` (from :func:`ask_batch`), ``gs`` ``(q,)`` their objective values.
    """
    if xs.shape[0] == 1:
        return opt.tell(state, xs[0], gs[0])
    return jax.lax.scan(lambda s, xg: (opt.tell(s, *xg), None), state, (xs, gs))[0]
