"""Synthetic benchmark problems (Branin, Hartmann6, a heteroscedastic Branin) and scanned runs.

Each :class:`Problem` is to be *minimised* in its natural units (``f`` is noise-free);
``noise_std(x)`` is the standard deviation of the Gaussian observation noise, and
:func:`objective` turns a problem into the noisy unit-cube objective ``g`` that
:class:`~amppi.optim.base.Optimiser` maximises. Simple regret is ``f(x_best) - f_min``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from amppi.optim.base import Optimiser, OptState
from amppi.optim.batch import ask_batch, tell_batch
from amppi.spaces import Box

__all__ = [
    "BRANIN",
    "HARTMANN6",
    "HETERO_BRANIN",
    "Problem",
    "branin",
    "hartmann6",
    "make_scan_run",
    "objective",
    "simple_regret",
]


def branin(x: Float[Array, "*batch 2"]) -> Float[Array, "*batch"]:
    """Branin-Hoo on ``[-5, 10] x [0, 15]``; global minimum 0.397887 at three points.

    ``(..., 2)`` points in natural units to ``(...)`` values.
    """
    x1, x2 = x[..., 0], x[..., 1]
    b = 5.1 / (4.0 * math.pi**2)
    c = 5.0 / math.pi
    t = 1.0 / (8.0 * math.pi)
    return (x2 - b * x1**2 + c * x1 - 6.0) ** 2 + 10.0 * (1.0 - t) * jnp.cos(x1) + 10.0


_H6_ALPHA = (1.0, 1.2, 3.0, 3.2)
_H6_A = (
    (10.0, 3.0, 17.0, 3.5, 1.7, 8.0),
    (0.05, 10.0, 17.0, 0.1, 8.0, 14.0),
    (3.0, 3.5, 1.7, 10.0, 17.0, 8.0),
    (17.0, 8.0, 0.05, 10.0, 0.1, 14.0),
)
_H6_P = (
    (0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886),
    (0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991),
    (0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650),
    (0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381),
)


def hartmann6(x: Float[Array, "*batch 6"]) -> Float[Array, "*batch"]:
    """Hartmann 6-D on ``[0, 1]^6`` (minimisation form); global minimum -3.32237.

    ``(..., 6)`` points to ``(...)`` values.
    """
    a, p, alpha = jnp.array(_H6_A), jnp.array(_H6_P), jnp.array(_H6_ALPHA)
    inner = jnp.sum(a * (x[..., None, :] - p) ** 2, axis=-1)
    return -jnp.sum(alpha * jnp.exp(-inner), axis=-1)


@dataclass(frozen=True)
class Problem:
    """A minimisation problem with Gaussian observation noise.

    Attributes:
        name: label for tables.
        f: noise-free function of ``(..., d)`` points in natural units.
        box: the search space.
        f_min: the global minimum of ``f``.
        noise_std: standard deviation of the noise at ``(..., d)`` natural-unit points.
    """

    name: str
    f: Callable[[Array], Array]
    box: Box
    f_min: float
    noise_std: Callable[[Array], Array]

    def regret(self, x: Float[Array, "*batch d"]) -> Float[Array, "*batch"]:
        """Simple regret ``f(x) - f_min`` at natural-unit points."""
        return self.f(x) - self.f_min


_BRANIN_BOX = Box.from_bounds([(-5.0, 10.0), (0.0, 15.0)])

#: Branin with unit-variance Gaussian noise.
BRANIN = Problem("branin", branin, _BRANIN_BOX, 0.397887, lambda x: jnp.ones(x.shape[:-1]))
#: Hartmann6 with noise std 0.1.
HARTMANN6 = Problem(
    "hartmann6",
    hartmann6,
    Box.from_bounds([(0.0, 1.0)] * 6),
    -3.32237,
    lambda x: jnp.full(x.shape[:-1], 0.1),
)
#: Branin with heteroscedastic noise growing with x1: std from 0.32 (x1 = -5) to 3.48 (x1 = 10).
HETERO_BRANIN = Problem(
    "hetero-branin",
    branin,
    _BRANIN_BOX,
    0.397887,
    lambda x: math.sqrt(10.0) * (0.1 + (x[..., 0] + 5.0) / 15.0),
)


def objective(problem: Problem) -> Callable[[Array, Float[Array, " d"]], Float[Array, ""]]:
    """The noisy objective to maximise on the unit cube: ``g(key, u) = -(f(x) + noise)``.

    Args:
        problem: the problem; ``x = problem.box.decode(u)``.

    Returns:
        ``g(key, u)`` for a unit-cube point ``u`` of shape ``(d,)``.
    """

    def g(key: Array, u: Float[Array, " d"]) -> Float[Array, ""]:
        x = problem.box.decode(u)
        return -(problem.f(x) + problem.noise_std(x) * jax.random.normal(key, ()))

    return g


def make_scan_run(
    opt: Optimiser,
    g: Callable[[Array, Float[Array, " d"]], Float[Array, ""]],
    budget: int,
    batch: int = 1,
) -> Callable[[Array], tuple[Float[Array, "budget d"], Float[Array, " budget"]]]:
    """A whole optimisation run as one ``lax.scan`` of ask, evaluate, tell.

    Args:
        opt: the optimiser (maximising ``g``), built with this ``budget``.
        g: objective ``g(key, x)`` of a unit-cube point, e.g. from :func:`objective`.
        budget: number of evaluations, a multiple of ``batch``.
        batch: ``q`` points per iteration (:func:`amppi.optim.batch.ask_batch`), each
            evaluated with its own key; ``1``: one ask per evaluation, as before.

    Returns:
        ``run(key) -> (xs, ys)``: the ``(budget, d)`` asked points and ``(budget,)``
        observed values, in order; jit it, and ``vmap`` it over keys for several seeds.
    """
    if budget % batch:
        raise ValueError(f"budget ({budget}) must be a multiple of batch ({batch})")

    def run(key: Array) -> tuple[Array, Array]:
        init_key, key = jax.random.split(key)

        def body(state: OptState, key: Array) -> tuple[OptState, tuple[Array, Array]]:
            ask_key, g_key = jax.random.split(key)
            if batch == 1:
                x, state = opt.ask(ask_key, state)
                y = g(g_key, x)
                return opt.tell(state, x, y), (x, y)
            xs, state = ask_batch(opt, ask_key, state, batch)
            ys = jax.vmap(g)(jax.random.split(g_key, batch), xs)
            return tell_batch(opt, state, xs, ys), (xs, ys)

        rounds = jax.random.split(key, budget // batch)
        _, (xs, ys) = jax.lax.scan(body, opt.init(init_key), rounds)
        return xs.reshape(budget, -1), ys.reshape(budget)

    return run


def simple_regret(
    problem: Problem, xs: Float[Array, "*batch n d"], ys: Float[Array, "*batch n"]
) -> Float[Array, "*batch"]:
    """Noise-free regret ``f(x*) - f_min`` at the best *observed* point ``x* = xs[argmax ys]``.

    Args:
        problem: the problem whose :func:`objective` produced ``ys``.
        xs: unit-cube points of one or several runs.
        ys: their observed (noisy, maximised) values; non-finite ones are never best.
    """
    best = jnp.argmax(jnp.where(jnp.isfinite(ys), ys, -jnp.inf), axis=-1)
    x_best = jnp.take_along_axis(xs, best[..., None, None], axis=-2)[..., 0, :]
    return problem.regret(problem.box.decode(x_best))
