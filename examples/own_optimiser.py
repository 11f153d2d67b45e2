"""Your own optimiser through amppi's ask/tell interface, run beside BORE.

An optimiser is three pure functions over the unit cube ``[0, 1]^d``
(:mod:`amppi.optim.base`): ``init(key) -> state``, ``ask(key, state) -> (x, state)``
and ``tell(state, x, g) -> state``, with ``g`` to maximise and a state of fixed shape,
so that it runs inside the compiled ``lax.scan`` of Algorithm 3. This one is a local
random search: after its initial design it asks a uniform point within ``step`` (per
coordinate) of the best point told so far. :func:`amppi.optim.base.observing` gives it the
shared observation buffer, so only ``ask`` is its own. It runs on the pendulum in
lock-step with ``bore-mlp`` through :func:`amppi.tune` as a ``(name, factory)`` pair.

    python examples/own_optimiser.py                 # well under a minute on 2 CPU cores
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

import amppi
from amppi.optim.base import (
    Observations,
    Optimiser,
    check_sizes,
    model_or_uniform,
    observing,
    valid_mask,
)


def make_local_search(
    dim: int, budget: int, *, num_initial: int = 3, step: float = 0.1
) -> Optimiser:
    """Local random search: a uniform point in the ``step``-box around the best so far.

    Args:
        dim, budget: the unit cube's dimension and the evaluations (buffer capacity).
        num_initial: uniform asks before it searches locally (or design points told).
        step: half-width of the box around the best observed point, in unit-cube units.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` whose state is the ``Observations`` buffer.
    """
    check_sizes(dim, budget, num_initial)

    def local(key: jax.Array, obs: Observations) -> tuple[jax.Array, Observations]:
        valid = valid_mask(obs)
        best = obs.x[jnp.argmax(jnp.where(valid, obs.g, -jnp.inf))]
        offset = jax.random.uniform(key, (dim,), minval=-step, maxval=step)
        return jnp.clip(best + offset, 0.0, 1.0), obs

    def ready(obs: Observations) -> jax.Array:
        return (obs.count >= num_initial) & jnp.any(valid_mask(obs))

    return observing(dim, budget, model_or_uniform(dim, ready, local))


def main(argv: list[str] | None = None) -> amppi.tuning.TuneResult:
    """Tune the pendulum's MPPI with the local search beside BORE; print both.

    Returns:
        The :class:`amppi.tuning.TuneResult`; its methods are ``("local-search", BORE)``.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", default="bore-mlp", help="a registry optimiser to compare")
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--num-initial", type=int, default=5)
    parser.add_argument("--step", type=float, default=0.1, help="the local search's half-width")
    parser.add_argument("--num-samples", type=int, default=100)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--episode-length", type=int, default=100)
    parser.add_argument("--num-episodes", type=int, default=4)
    parser.add_argument("--epochs", type=int, default=200, help="BORE-MLP's training epochs")
    args = parser.parse_args(argv)

    bore = {"epochs": args.epochs} if args.against.startswith("bore-mlp") else {}
    result = amppi.tune(
        "pendulum",
        [("local-search", make_local_search), args.against],
        iterations=args.iterations,
        seeds=args.seeds,
        num_initial=args.num_initial,
        options={"local-search": {"step": args.step}, args.against: bore},
        num_samples=args.num_samples,
        horizon=args.horizon,
        episode_length=args.episode_length,
        num_episodes=args.num_episodes,
    )
    print(result.summary())
    final = result.best_so_far()[:, :, -1].mean(axis=1)
    for method, value in zip(result.methods, final, strict=True):
        print(
            f"{method:>16}: best g after {args.iterations} iterations, mean over seeds {value:.2f}"
        )
    return result


if __name__ == "__main__":
    main()
