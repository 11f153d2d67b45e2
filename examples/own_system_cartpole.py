"""Tune MPPI on a system of your own: a cart-pole whose pole mass is uncertain.

The cart-pole is the textbook one (Barto, Sutton and Anderson 1983, with Florian's
corrected equations, as in gymnasium's ``CartPole-v1``) with a continuous force in
``[-10, 10]`` N, written as an :class:`amppi.envs.Env`: three pure JAX functions of the
state ``(4,) = (x, x_dot, angle, angle_dot)``, the action ``(1,)`` and theta ``(1,) =
(pole mass,)``. MPPI balances the pole from a random tilt while it plans with pole masses
drawn from Gamma(psi); BORE (``bore-mlp``) tunes the temperature, the noise and psi
through :func:`amppi.tune`, on a true system whose pole is 0.3 kg.

    python examples/own_system_cartpole.py                  # about a minute on 2 CPU cores
    python examples/own_system_cartpole.py --iterations 30 --seeds 3
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

import amppi
from amppi.envs import Env

GRAVITY, CART_MASS, HALF_LENGTH, DT, MAX_FORCE = 9.8, 1.0, 0.5, 0.02, 10.0
TRUE_POLE_MASS = 0.3


def reset(key: jax.Array, theta: jax.Array) -> jax.Array:
    """A random start near upright: ``(4,)``, the angle within 0.3 rad."""
    del theta
    return jax.random.uniform(key, (4,), minval=-0.3, maxval=0.3) * jnp.array([1.0, 0.5, 1, 0.5])


def step(state: jax.Array, action: jax.Array, theta: jax.Array) -> jax.Array:
    """One explicit-Euler step of 0.02 s: ``(4,), (1,), (1,) -> (4,)``."""
    x, x_dot, angle, angle_dot = state
    pole_mass = theta[0]
    force = jnp.clip(action[0], -MAX_FORCE, MAX_FORCE)
    total_mass = CART_MASS + pole_mass
    sin, cos = jnp.sin(angle), jnp.cos(angle)
    temp = (force + pole_mass * HALF_LENGTH * angle_dot**2 * sin) / total_mass
    angle_acc = (GRAVITY * sin - cos * temp) / (
        HALF_LENGTH * (4.0 / 3.0 - pole_mass * cos**2 / total_mass)
    )
    x_acc = temp - pole_mass * HALF_LENGTH * angle_acc * cos / total_mass
    return state + DT * jnp.stack([x_dot, x_acc, angle_dot, angle_acc])


def reward(state: jax.Array, action: jax.Array, theta: jax.Array) -> jax.Array:
    """Upright, centred and still: ``-(angle^2 + 0.1 x^2 + 0.01 (velocities^2) + 1e-4 u^2)``."""
    del theta
    x, x_dot, angle, angle_dot = state
    u = jnp.clip(action[0], -MAX_FORCE, MAX_FORCE)
    return -(angle**2 + 0.1 * x**2 + 0.01 * (x_dot**2 + angle_dot**2) + 1e-4 * u**2)


CARTPOLE = Env(reset=reset, step=step, reward=reward)  # one object: its compilation is reused


def main(argv: list[str] | None = None) -> amppi.tuning.TuneResult:
    """Tune MPPI on the cart-pole with BORE and print the best (phi, psi) found.

    Returns:
        The :class:`amppi.tuning.TuneResult` (``history.g``: ``(1, seeds, iterations)``).
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="bore-mlp", help="an amppi.optim.registry name")
    parser.add_argument("--iterations", type=int, default=25)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--num-initial", type=int, default=5)
    parser.add_argument("--num-samples", type=int, default=64, help="K, rollouts per step")
    parser.add_argument("--horizon", type=int, default=20, help="T, planning steps")
    parser.add_argument("--episode-length", type=int, default=100, help="control steps (2 s)")
    parser.add_argument("--num-episodes", type=int, default=8, help="episodes per evaluation")
    parser.add_argument("--epochs", type=int, default=200, help="BORE-MLP's training epochs")
    args = parser.parse_args(argv)

    options = {"epochs": args.epochs} if args.method.startswith("bore-mlp") else {}
    result = amppi.tune(
        CARTPOLE,
        args.method,
        iterations=args.iterations,
        seeds=args.seeds,
        num_initial=args.num_initial,
        options={args.method: options},
        name="cartpole",
        action_low=[-MAX_FORCE],
        action_high=[MAX_FORCE],
        theta_names=["pole_mass"],
        true_theta=[TRUE_POLE_MASS],
        temperature_range=(0.01, 10.0),
        noise_std_range=(0.5, 10.0),
        theta_mean_ranges=[(0.05, 1.5)],
        theta_std_ranges=[(0.01, 0.2)],
        num_samples=args.num_samples,
        horizon=args.horizon,
        episode_length=args.episode_length,
        num_episodes=args.num_episodes,
    )
    print(result.summary())
    best = result.best[args.method]
    print(
        f"tuned pole mass: Gamma mean {best.psi['pole_mass_mean']:.3f} kg, std "
        f"{best.psi['pole_mass_std']:.3f} (the true pole is {TRUE_POLE_MASS} kg); "
        f"compiled in {result.compile_s:.1f} s, ran in {result.run_s:.1f} s"
    )
    return result


if __name__ == "__main__":
    main()
