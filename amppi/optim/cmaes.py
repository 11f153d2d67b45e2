"""CMA-ES (Hansen 2016, "The CMA Evolution Strategy: A Tutorial") on the unit cube.

Ask/tell one point at a time. Each ask samples a step ``y ~ N(0, C)`` and the candidate
``m + sigma y`` (tutorial Eqs. 38-40), keeps ``y`` as the pending step and returns the
candidate mirrored into ``[0, 1]^d``. Each tell stores the step and ``g`` in the current
generation's buffer; after ``popsize`` tells the generation is ranked by ``g`` (maximised)
and the mean, the evolution paths, the covariance and the step size are updated as in
the tutorial (Eqs. 41-47, with its default negative weights for the worse half, i.e.
active CMA; Table 1 of the tutorial gives every constant).

Failed points: a non-finite ``g`` ranks last and gets zero weight, so it moves neither
the mean nor the covariance; a generation with fewer than ``mu = popsize // 2`` finite
values leaves the distribution unchanged.

Bounds: candidates are sampled in R^d and mirrored into the cube (``x -> -x`` below 0,
``x -> 2 - x`` above 1, repeated), a genotype-phenotype map like pycma's boundary
transformation. The update uses the unmirrored step of the pending candidate, so the faces
do not shrink the step size. The mirror map is invariant under ``x -> -x`` and
``x -> x + 2``, so after each update the mean is folded back into the cube and the axes
reflected an odd number of times are flipped in ``C`` and the paths: the distribution of
asked points is unchanged and the mean stays in ``[0, 1]^d``. A told ``x`` that is not the
pending candidate (e.g. a point the caller chose) enters as the step ``(x - m) / sigma``.

Step size: the paper sets ``sigma_0 = 10`` in physical units (Sec. 5.2), on ranges of
very different widths (Table 1). On the unit cube that is ``10 / range width``: with the
mean widths 15.0 (Pendulum), 1.2 (Half-Cheetah), 12.5 (Fetchreach) and 0.31 (Panda) it is
0.67, 8.3, 0.8 and 32 cube widths, more than half the box on every task. We cap it at
``sigma0 = 1/2`` (half the cube, which from a mean at its centre reaches both faces at
one standard deviation): a wider step only makes the mirrored samples more uniform. So
``sigma0 = min(10 / width, 1/2) = 1/2`` on every task is the default; it is an option.

Initial design: with ``num_initial = N`` the first ``N`` points told (the uniform points
it asks for, or points the caller tells before any ask) are a design, not a generation:
they enter no ranking, and the mean moves to the best of them with a finite ``g`` (it
stays at the centre while none is finite). Sampling starts from there with ``sigma0``.
With ``N = 0`` (the default) the first generation is sampled around the centre.

The model-ranked final choice (``Optimiser.recommend``) is the distribution mean,
clipped to ``[0, 1]^d``: CMA-ES keeps no history, and its mean is its estimate of the
optimum. It is not necessarily a told point: after a generation's update it is the
weighted recombination of the steps; before the first update it is the centre (``N =
0``) or the best finite design point told so far (the best observed point, as the other
methods fall back to before their model is ready), the centre while none is finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from amppi.optim.base import Optimiser, check_int, check_positive, check_sizes, uniform
from amppi.workarounds import linalg

__all__ = [
    "CMAESState",
    "StrategyParameters",
    "initial_state",
    "make_cmaes",
    "mirror",
    "recommend_mean",
    "sample",
    "strategy_parameters",
    "tell_design",
    "tell_generation",
    "update",
]

# A told point within this distance (per coordinate) of the pending candidate is that one.
_MATCH_TOLERANCE = 1e-6


class CMAESState(NamedTuple):
    """State of CMA-ES.

    Attributes:
        mean: ``(d,)`` distribution mean ``m``, in the cube.
        sigma: ``()`` step size.
        cov: ``(d, d)`` covariance ``C``.
        path_sigma: ``(d,)`` conjugate evolution path ``p_sigma``.
        path_c: ``(d,)`` evolution path ``p_c``.
        generation: ``()`` int32, completed generations.
        pending: ``(d,)`` the step ``y`` of the last asked candidate.
        steps: ``(popsize, d)`` steps of the current generation's told points.
        fitness: ``(popsize,)`` their ``g``, ``-inf`` where failed or not yet told.
        told: ``()`` int32, points told in the current generation.
        design_told: ``()`` int32, initial-design points told (at most ``num_initial``).
        design_best: ``()`` the best finite ``g`` of the design, ``-inf`` while none.
    """

    mean: Float[Array, " d"]
    sigma: Float[Array, ""]
    cov: Float[Array, "d d"]
    path_sigma: Float[Array, " d"]
    path_c: Float[Array, " d"]
    generation: Int[Array, ""]
    pending: Float[Array, " d"]
    steps: Float[Array, "p d"]
    fitness: Float[Array, " p"]
    told: Int[Array, ""]
    design_told: Int[Array, ""]
    design_best: Float[Array, ""]


@dataclass(frozen=True)
class StrategyParameters:
    """The tutorial's default strategy parameters (its Table 1, ``alpha_cov = 2``).

    Attributes:
        popsize: ``lambda``, points per generation.
        mu: ``lambda // 2``, the parents.
        weights: ``(lambda,)`` recombination weights, negative for the worse half.
        mu_eff: variance-effective selection mass of the positive weights.
        c_sigma, d_sigma: step-size cumulation and damping.
        c_c, c_1, c_mu: covariance cumulation, rank-one and rank-mu learning rates.
        chi_n: ``E||N(0, I)||``.
    """

    popsize: int
    mu: int
    weights: tuple[float, ...]
    mu_eff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float


def strategy_parameters(dim: int, popsize: int) -> StrategyParameters:
    """Table 1 of Hansen's tutorial for dimension ``n = dim`` and ``lambda = popsize``."""
    n = dim
    mu = popsize // 2
    raw = [math.log((popsize + 1) / 2) - math.log(i + 1) for i in range(popsize)]
    positive, negative = raw[:mu], [w for w in raw[mu:] if w < 0]
    mu_eff = sum(positive) ** 2 / sum(w**2 for w in positive)
    c_sigma = (mu_eff + 2) / (n + mu_eff + 5)
    d_sigma = 1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n)
    c_1 = 2 / ((n + 1.3) ** 2 + mu_eff)
    c_mu = min(1 - c_1, 2 * (0.25 + mu_eff + 1 / mu_eff - 2) / ((n + 2) ** 2 + mu_eff))
    if negative:
        mu_eff_minus = sum(negative) ** 2 / sum(w**2 for w in negative)
        negative_scale = min(
            1 + c_1 / c_mu, 1 + 2 * mu_eff_minus / (mu_eff + 2), (1 - c_1 - c_mu) / (n * c_mu)
        )
    else:
        negative_scale = 0.0
    weights = tuple(
        w / sum(positive) if w >= 0 else negative_scale * w / -sum(negative) for w in raw
    )
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))
    return StrategyParameters(popsize, mu, weights, mu_eff, c_sigma, d_sigma, c_c, c_1, c_mu, chi_n)


def mirror(x: Float[Array, " d"]) -> Float[Array, " d"]:
    """Reflect ``(d,)`` ``x`` into ``[0, 1]`` at both faces (periodically, for any distance)."""
    t = jnp.mod(x, 2.0)
    return jnp.where(t > 1.0, 2.0 - t, t)


def initial_state(dim: int, popsize: int, sigma0: float) -> CMAESState:
    """Mean at the cube's centre, step ``sigma0``, ``C = I``, paths zero, nothing told."""
    return CMAESState(
        mean=jnp.full((dim,), 0.5),
        sigma=jnp.asarray(sigma0, jnp.float32),
        cov=jnp.eye(dim),
        path_sigma=jnp.zeros(dim),
        path_c=jnp.zeros(dim),
        generation=jnp.zeros((), jnp.int32),
        pending=jnp.zeros(dim),
        steps=jnp.zeros((popsize, dim)),
        fitness=jnp.full((popsize,), -jnp.inf),
        told=jnp.zeros((), jnp.int32),
        design_told=jnp.zeros((), jnp.int32),
        design_best=jnp.asarray(-jnp.inf, jnp.float32),
    )


def _eigen(cov: Float[Array, "d d"]) -> tuple[Float[Array, "d d"], Float[Array, " d"]]:
    """``C = B diag(D^2) B^T``: eigenvectors ``B`` and standard deviations ``D``."""
    eigvals, basis = linalg.eigh(cov)
    return basis, jnp.sqrt(jnp.maximum(eigvals, 1e-20))


def sample(key: Array, state: CMAESState) -> tuple[Float[Array, " d"], CMAESState]:
    """A ``(d,)`` candidate ``mirror(m + sigma y)``, ``y ~ N(0, C)``, kept as the pending step."""
    basis, scale = _eigen(state.cov)
    y = basis @ (scale * jax.random.normal(key, state.mean.shape))  # Eqs. (38)-(39)
    return mirror(state.mean + state.sigma * y), state._replace(pending=y)


def update(params: StrategyParameters, state: CMAESState) -> CMAESState:
    """One generation's update of mean, paths, covariance and step (Eqs. 41-47)."""
    n = state.mean.shape[0]
    c_sigma, c_c, mu_eff = params.c_sigma, params.c_c, params.mu_eff
    order = jnp.argsort(-state.fitness, stable=True)
    ranked = state.steps[order]  # (popsize, d), best first
    # Failed points rank last; they get no weight, positive or negative.
    w = jnp.where(jnp.isfinite(state.fitness[order]), jnp.array(params.weights), 0.0)
    y_w = jnp.maximum(w, 0.0) @ ranked  # Eq. (41)
    basis, scale = _eigen(state.cov)
    whitened = (ranked @ basis) / scale  # rows: D^-1 B^T y_i
    inv_sqrt_cov_y = basis @ ((basis.T @ y_w) / scale)
    path_sigma = (1 - c_sigma) * state.path_sigma + math.sqrt(
        c_sigma * (2 - c_sigma) * mu_eff
    ) * inv_sqrt_cov_y  # Eq. (43)
    norm = jnp.linalg.norm(path_sigma)
    correction = jnp.sqrt(1 - (1 - c_sigma) ** (2 * (state.generation + 1)))
    h_sigma = (norm / correction < (1.4 + 2 / (n + 1)) * params.chi_n).astype(y_w.dtype)
    path_c = (1 - c_c) * state.path_c + h_sigma * math.sqrt(
        c_c * (2 - c_c) * mu_eff
    ) * y_w  # Eq. (45)
    delta_h = (1 - h_sigma) * c_c * (2 - c_c)
    # Eq. (46): negative weights are rescaled by n / |C^-1/2 y_i|^2.
    w_cov = jnp.where(w >= 0, w, w * n / jnp.maximum(jnp.sum(whitened**2, axis=1), 1e-20))
    rank_mu = jnp.einsum("i,ij,ik->jk", w_cov, ranked, ranked)
    cov = (
        (1 + params.c_1 * delta_h - params.c_1 - params.c_mu * jnp.sum(w)) * state.cov
        + params.c_1 * jnp.outer(path_c, path_c)
        + params.c_mu * rank_mu
    )  # Eq. (47)
    sigma = state.sigma * jnp.exp(c_sigma / params.d_sigma * (norm / params.chi_n - 1))  # (44)
    mean = state.mean + state.sigma * y_w  # Eq. (42), c_m = 1
    # Fold the mean into the cube; an odd number of reflections flips that axis.
    flip = jnp.where(jnp.mod(mean, 2.0) > 1.0, -1.0, 1.0)
    return state._replace(
        mean=mirror(mean),
        sigma=sigma,
        cov=flip[:, None] * (0.5 * (cov + cov.T)) * flip[None, :],
        path_sigma=flip * path_sigma,
        path_c=flip * path_c,
        generation=state.generation + 1,
    )


def recommend_mean(key: Array, state: CMAESState) -> Float[Array, " d"]:
    """``Optimiser.recommend``: the ``(d,)`` distribution mean clipped to the cube (the
    key is unused; module docstring)."""
    del key
    return jnp.clip(state.mean, 0.0, 1.0)


def tell_generation(
    params: StrategyParameters, state: CMAESState, x: Float[Array, " d"], g: Float[Array, ""]
) -> CMAESState:
    """Store ``(step, g)`` in the generation; after ``popsize`` of them, update and reset.

    A generation with fewer than ``mu`` finite values leaves the distribution unchanged.
    """
    candidate = mirror(state.mean + state.sigma * state.pending)
    is_pending = jnp.all(jnp.abs(candidate - x) <= _MATCH_TOLERANCE)
    step = jnp.where(is_pending, state.pending, (x - state.mean) / state.sigma)
    slot = state.told
    state = state._replace(
        steps=state.steps.at[slot].set(step),
        fitness=state.fitness.at[slot].set(jnp.where(jnp.isfinite(g), g, -jnp.inf)),
        told=slot + 1,
    )

    def end_generation(state: CMAESState) -> CMAESState:
        enough = jnp.sum(jnp.isfinite(state.fitness)) >= params.mu
        state = jax.lax.cond(enough, lambda s: update(params, s), lambda s: s, state)
        return state._replace(
            fitness=jnp.full((params.popsize,), -jnp.inf), told=jnp.zeros((), jnp.int32)
        )

    return jax.lax.cond(state.told == params.popsize, end_generation, lambda s: s, state)


def tell_design(state: CMAESState, x: Float[Array, " d"], g: Float[Array, ""]) -> CMAESState:
    """Record an initial-design point ``x`` ``(d,)`` with value ``g`` ``()``: the mean
    becomes the best finite one so far."""
    better = jnp.isfinite(g) & (g > state.design_best)
    return state._replace(
        mean=jnp.where(better, jnp.asarray(x, state.mean.dtype), state.mean),
        design_best=jnp.where(better, jnp.asarray(g, state.design_best.dtype), state.design_best),
        design_told=state.design_told + 1,
    )


def make_cmaes(
    dim: int,
    budget: int,
    *,
    num_initial: int = 0,
    popsize: int = 2,
    sigma0: float = 0.5,
) -> Optimiser:
    """CMA-ES as the paper's baseline (Sec. 5.2: ``sigma_0 = 10``, population size 2).

    Where each default comes from: ``popsize = 2`` is the paper's; ``sigma0 = 1/2`` is
    the paper's ``sigma_0 = 10`` mapped to the unit cube (module docstring); the
    strategy constants are Hansen's tutorial defaults (:func:`strategy_parameters`);
    ``num_initial = 0`` keeps pycma's start, the mean at the centre of the box
    (the loop's shared initial design passes its own ``N``).

    Args:
        dim: search-space dimension ``n``.
        budget: number of evaluations; CMA-ES keeps no history, so it is only validated.
        num_initial: initial design size: the first ``num_initial`` points told (asked
            as uniform points, or told by the caller before any ask) enter no
            generation, and the mean starts at the best of them.
        popsize: ``lambda``, points per generation, ``>= 2``.
        sigma0: initial step size on the unit cube, ``> 0``.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` over :class:`CMAESState`; its
        ``recommend`` is :func:`recommend_mean`, the distribution mean, which is not
        necessarily a told point.
    """
    check_sizes(dim, budget, num_initial)
    check_int("popsize", popsize, 2)
    check_positive("sigma0", sigma0)
    params = strategy_parameters(dim, popsize)

    def init(key: Array) -> CMAESState:
        del key
        return initial_state(dim, popsize, sigma0)

    def tell(state: CMAESState, x: Float[Array, " d"], g: Float[Array, ""]) -> CMAESState:
        return tell_generation(params, state, x, g)

    if num_initial == 0:
        return Optimiser(init, sample, tell, recommend=recommend_mean)

    def in_design(state: CMAESState) -> Array:
        return state.design_told < num_initial

    def ask_with_design(key: Array, state: CMAESState) -> tuple[Float[Array, " d"], CMAESState]:
        return jax.lax.cond(
            in_design(state), lambda: (uniform(key, dim), state), lambda: sample(key, state)
        )

    def tell_with_design(
        state: CMAESState, x: Float[Array, " d"], g: Float[Array, ""]
    ) -> CMAESState:
        return jax.lax.cond(
            in_design(state), lambda: tell_design(state, x, g), lambda: tell(state, x, g)
        )

    return Optimiser(init, ask_with_design, tell_with_design, recommend=recommend_mean)
