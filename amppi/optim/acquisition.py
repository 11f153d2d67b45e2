"""Maximising an acquisition function over the unit cube, under jit.

Two fixed-cost strategies for ``argmax_{x in [0, 1]^d} h(x)`` (paper Eq. (max_acquisition)):

- :func:`maximise_by_gradient` for smooth scores (an MLP's logit): screen random
  points (optionally Gaussian perturbations of given incumbents, the best observed
  points, ahead of uniform ones), then run projected Adam ascent from the best of
  them and from the incumbents, and return the best end point. The score may be
  capped (``saturation``): every point above the cap is a maximiser, and the first
  screened one wins, so a plateau of certain positives yields a random point of the
  plateau (near an incumbent when a perturbation reaches it) rather than the
  extreme of an extrapolating score.
- :func:`maximise_by_evolution` for piecewise-constant scores (a random forest):
  random search, then a few rounds of Gaussian perturbation of the elites with a
  shrinking step; the score may be capped in the same way.

Incumbents seed the search. Random points (perturbations included) come before them
in every ranking, so an incumbent comes back unchanged (a re-evaluation of an
observed point) only when it beats every random start's end point; the evolutionary
search only perturbs them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float

from amppi.optim.base import check_at_most, check_int, check_positive

__all__ = ["EvolutionConfig", "GradientConfig", "maximise_by_evolution", "maximise_by_gradient"]


@dataclass(frozen=True)
class GradientConfig:
    """Static settings of multi-start projected gradient ascent.

    Attributes:
        num_candidates: uniform random points screened before the ascent.
        num_starts: best screened points the ascent starts from (besides incumbents).
        num_steps: Adam steps per start.
        learning_rate: Adam step size, in unit-cube units.
        saturation: the score is capped at this value (``inf``: no cap); every point at
            the cap counts as a maximiser, and the earliest screened one is returned.
        num_local: Gaussian perturbations of the incumbents (cycling through them)
            screened ahead of the ``num_candidates`` uniform points, so that at the
            cap a point near an incumbent wins; 0 screens uniform points only.
        local_scale: standard deviation of the perturbations, in unit-cube units.
    """

    num_candidates: int = 2048
    num_starts: int = 8
    num_steps: int = 50
    learning_rate: float = 0.05
    saturation: float = math.inf
    num_local: int = 0
    local_scale: float = 0.1

    def __post_init__(self) -> None:
        for name in ("num_candidates", "num_starts", "num_steps"):
            check_int(name, getattr(self, name), 1)
        check_positive("learning_rate", self.learning_rate)
        check_int("num_local", self.num_local, 0)
        check_positive("local_scale", self.local_scale)
        check_at_most("num_starts", self.num_starts, "num_candidates", self.num_candidates)


@dataclass(frozen=True)
class EvolutionConfig:
    """Static settings of random search followed by elitist Gaussian perturbation.

    Attributes:
        num_candidates: uniform random points of the first round.
        num_elites: points kept (and perturbed) after each round.
        num_children: perturbed points per elite and round.
        num_rounds: perturbation rounds.
        scale: standard deviation of the first round's perturbation; it halves each round.
        saturation: the score is capped at this value (``inf``: no cap), as in
            :class:`GradientConfig`.
    """

    num_candidates: int = 1024
    num_elites: int = 16
    num_children: int = 8
    num_rounds: int = 4
    scale: float = 0.1
    saturation: float = math.inf

    def __post_init__(self) -> None:
        for name in ("num_candidates", "num_elites", "num_children", "num_rounds"):
            check_int(name, getattr(self, name), 1)
        check_positive("scale", self.scale)
        check_at_most("num_elites", self.num_elites, "num_candidates", self.num_candidates)


def maximise_by_gradient(
    key: Array,
    config: GradientConfig,
    score: Callable[[Float[Array, " d"]], Float[Array, ""]],
    incumbents: Float[Array, "k d"],
) -> Float[Array, " d"]:
    """Multi-start projected Adam ascent of ``min(score, saturation)`` over ``[0, 1]^d``.

    ``num_local`` Gaussian perturbations of the incumbents (clipped to the cube) and
    then ``num_candidates`` uniform points are screened; the ascent starts from the
    best ``num_starts`` of them (ties: perturbations first, each group in random
    order) and from the incumbents, and each step is clipped back into the cube.
    Points at the cap have zero gradient and stay.

    Args:
        key: PRNG key for the screened random points.
        config: static search settings.
        score: differentiable scalar function of one point ``(d,)``.
        incumbents: ``(k, d)`` extra start points in the unit cube (e.g. the best
            observed points); ``k`` may be 0.

    Returns:
        ``(d,)`` the best end point of the ascent (the first of ties), in the unit cube.
    """

    def capped(x: Array) -> Array:
        return jnp.minimum(score(x), config.saturation)

    dim = incumbents.shape[-1]
    batch_score = jax.vmap(capped)
    candidates = jax.random.uniform(key, (config.num_candidates, dim), incumbents.dtype)
    k = incumbents.shape[0]
    if config.num_local and k:
        local_key = jax.random.fold_in(key, 1)
        centres = incumbents[jnp.arange(config.num_local) % k]
        noise = jax.random.normal(local_key, centres.shape, incumbents.dtype)
        local = jnp.clip(centres + config.local_scale * noise, 0.0, 1.0)
        candidates = jnp.concatenate([local, candidates])
    _, best = jax.lax.top_k(batch_score(candidates), config.num_starts)
    starts = jnp.concatenate([candidates[best], incumbents])
    tx = optax.adam(config.learning_rate)
    ascent = jax.vmap(jax.grad(lambda x: -capped(x)))

    def step(_: Array, carry: tuple[Array, optax.OptState]) -> tuple[Array, optax.OptState]:
        x, opt_state = carry
        updates, opt_state = tx.update(ascent(x), opt_state, x)
        return jnp.clip(optax.apply_updates(x, updates), 0.0, 1.0), opt_state

    ends, _ = jax.lax.fori_loop(0, config.num_steps, step, (starts, tx.init(starts)))
    return ends[jnp.argmax(batch_score(ends))]


def maximise_by_evolution(
    key: Array,
    config: EvolutionConfig,
    batch_score: Callable[[Float[Array, "m d"]], Float[Array, " m"]],
    incumbents: Float[Array, "k d"],
) -> Float[Array, " d"]:
    """Random search, then elitist Gaussian perturbation, of ``min(score, saturation)``.

    Round 0 scores ``num_candidates`` uniform points and keeps the best ``num_elites``;
    each round then perturbs the elites and the incumbents with clipped Gaussian steps
    (standard deviation ``scale``, halving every round) and keeps the best
    ``num_elites`` of elites and children. Ties keep the earlier point, and random
    points come before children, so a flat score (a forest's plateau) yields a random
    point of the plateau.

    Args:
        key: PRNG key.
        config: static search settings.
        batch_score: score of a batch of points ``(m, d) -> (m,)``; needs no gradient.
        incumbents: ``(k, d)`` points whose neighbourhoods are searched (e.g. the best
            observed points); ``k`` may be 0.

    Returns:
        ``(d,)`` the best point found, in the unit cube.
    """

    def capped(x: Array) -> Array:
        return jnp.minimum(batch_score(x), config.saturation)

    k, dim = incumbents.shape
    parents = config.num_elites + k
    uniform_key, normal_key = jax.random.split(key)
    pool = jax.random.uniform(uniform_key, (config.num_candidates, dim), incumbents.dtype)
    shape = (config.num_rounds, config.num_children * parents, dim)
    # Drawn 2-D and reshaped: threefry compiles far slower for higher-rank shapes.
    noise = jax.random.normal(normal_key, (shape[0], shape[1] * dim), incumbents.dtype)
    noise = noise.reshape(shape)
    values, best = jax.lax.top_k(capped(pool), config.num_elites)
    scales = config.scale * 0.5 ** jnp.arange(config.num_rounds, dtype=incumbents.dtype)

    def round_(
        carry: tuple[Array, Array], inputs: tuple[Array, Array]
    ) -> tuple[tuple[Array, Array], None]:
        elites, values = carry
        scale, eps = inputs
        centres = jnp.tile(jnp.concatenate([elites, incumbents]), (config.num_children, 1))
        children = jnp.clip(centres + scale * eps, 0.0, 1.0)
        pool = jnp.concatenate([elites, children])
        values, best = jax.lax.top_k(jnp.concatenate([values, capped(children)]), config.num_elites)
        return (pool[best], values), None

    (elites, _), _ = jax.lax.scan(round_, (pool[best], values), (scales, noise))
    return elites[0]
