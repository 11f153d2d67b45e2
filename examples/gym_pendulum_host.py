"""Tune MPPI's temperature, noise and model belief on gymnasium's own ``Pendulum-v1``.

g is a Python function here: each evaluation plays gym's ``Pendulum-v1`` (a simulator
JAX cannot trace) with MPPI planning on amppi's pendulum model, theta_k ~ Gamma(psi),
and returns gym's summed reward. :func:`amppi.tune_host` runs Algorithm 3 around it:
the optimisers' ask and tell are compiled, the episodes run in Python, one call of
``evaluate(phi, psi)`` per candidate. The same code tunes against any simulator or a
robot: replace :func:`play`.

    python examples/gym_pendulum_host.py                      # about a minute on 2 CPU cores
    python examples/gym_pendulum_host.py --method bore-mlp --iterations 30
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

import amppi
from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import make
from amppi.outer_loop import make_controller


def to_state(observation: np.ndarray) -> np.ndarray:
    """gym's ``(3,) = (cos th, sin th, thdot)`` as our ``(2,) = (th, thdot)``."""
    cos, sin, thdot = (float(v) for v in observation)
    return np.array([np.arctan2(sin, cos), thdot], np.float32)


def make_play(num_samples: int, horizon: int, steps: int, episodes: int):
    """``play(phi, psi) -> g``: the mean over ``episodes`` gym episodes (seeds 0, 1, ...)
    of ``steps`` steps' summed reward, MPPI planning on amppi's pendulum model."""
    task = make("pendulum")
    controller = make_controller(task, num_samples, horizon)
    step = jax.jit(controller.step)

    def play(phi: MPPIParams, psi: GammaParams) -> float:
        params = MPPIParams(jnp.float32(phi.temperature), jnp.float32(phi.noise_std))
        belief = GammaParams(jnp.asarray(psi.mean), jnp.asarray(psi.std))
        returns = []
        for episode in range(episodes):
            env = gym.make("Pendulum-v1", max_episode_steps=steps)
            observation, _ = env.reset(seed=episode)
            key = jax.random.key(episode)
            cstate = controller.init(key)
            total = 0.0
            for k in range(steps):
                state = jnp.asarray(to_state(observation))
                action, cstate, _ = step(jax.random.fold_in(key, k), cstate, state, params, belief)
                observation, reward, terminated, truncated, _ = env.step(np.asarray(action))
                total += float(reward)
                if terminated or truncated:
                    break
            env.close()
            returns.append(total)
        return float(np.mean(returns))

    return play


def main(argv: list[str] | None = None) -> amppi.tuning.TuneResult:
    """Tune on gym's pendulum through :func:`amppi.tune_host`; print and return the result."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="bore-mlp", help="an optimiser name")
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--num-initial", type=int, default=5)
    parser.add_argument("--num-samples", type=int, default=100, help="K, rollouts per step")
    parser.add_argument("--horizon", type=int, default=15, help="T, planning steps")
    parser.add_argument("--episode-length", type=int, default=100, help="gym steps per episode")
    parser.add_argument("--num-episodes", type=int, default=1, help="episodes per evaluation")
    parser.add_argument("--epochs", type=int, default=100, help="BORE-MLP's training epochs")
    args = parser.parse_args(argv)

    play = make_play(args.num_samples, args.horizon, args.episode_length, args.num_episodes)
    options = {"epochs": args.epochs} if args.method.startswith("bore-mlp") else {}
    result = amppi.tune_host(
        play,
        "pendulum",  # the search ranges (Table 1) and the model of result.controller()
        args.method,
        iterations=args.iterations,
        num_initial=args.num_initial,
        options={args.method: options},
        num_samples=args.num_samples,
        horizon=args.horizon,
    )
    print(result.summary())
    return result


if __name__ == "__main__":
    main()
