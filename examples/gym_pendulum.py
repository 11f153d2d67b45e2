"""Drive gymnasium's own ``Pendulum-v1`` with MPPI tuned by amppi.

amppi's pendulum (:mod:`amppi.envs.pendulum`) is gymnasium's dynamics written in JAX,
with the rod length as the uncertain parameter. This script tunes MPPI on it with
:func:`amppi.tune`, then drives a system amppi did not write, ``gymnasium.make(
"Pendulum-v1")``, in a plain Python loop: gym's observation ``(cos th, sin th, thdot)``
becomes our state ``(th, thdot)`` with ``th = atan2(sin, cos)``, and our ``(1,)`` torque
is gym's action. The controller is the tuned step compiled for such a loop
(:meth:`~amppi.tuning.TunedController.realtime`: NumPy state in, NumPy action out, each
step's random numbers drawn while gym steps). The untuned controller, at the centre of
the search ranges, drives the same episode for comparison through the same compiled
step (``rt.retune``), and every step checks that our model predicts gym's next state and
reward.

    python examples/gym_pendulum.py                 # well under a minute on 2 CPU cores
    python examples/gym_pendulum.py --method bore-mlp --iterations 30
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

import amppi
from amppi.envs import pendulum


def to_state(observation: np.ndarray) -> np.ndarray:
    """gym's ``(3,) = (cos th, sin th, thdot)`` as our ``(2,) = (th, thdot)``."""
    cos, sin, thdot = (float(v) for v in observation)
    return np.array([np.arctan2(sin, cos), thdot], np.float32)


def drive(rt, carry, seed: int, steps: int, task) -> dict:
    """One gym episode under ``rt.step(carry, state) -> (action, carry)``.

    Returns:
        ``{"return": sum of gym's rewards, "model_error": the largest gap between our
        model's predicted next state (angle wrapped) and gym's, "reward_error": the
        largest gap between our reward and gym's}``.
    """
    env = gym.make("Pendulum-v1")
    observation, _ = env.reset(seed=seed)
    true_theta = jnp.asarray(task.true_theta)
    total, model_error, reward_error = 0.0, 0.0, 0.0
    for _ in range(steps):
        state = to_state(observation)
        action, carry = rt.step(carry, state)
        observation, gym_reward, terminated, truncated, _ = env.step(action)
        predicted = task.env.step(state, action, true_theta)
        gap = np.array(predicted - to_state(observation))
        gap[0] = float(pendulum.angle_normalize(gap[0]))
        model_error = max(model_error, float(np.max(np.abs(gap))))
        ours = float(task.env.reward(state, action, true_theta))
        reward_error = max(reward_error, abs(ours - float(gym_reward)))
        total += float(gym_reward)
        if terminated or truncated:
            break
    env.close()
    return {"return": total, "model_error": model_error, "reward_error": reward_error}


def main(argv: list[str] | None = None) -> dict:
    """Tune on our pendulum, then drive gym's with the tuned and the untuned controller.

    Returns:
        ``{"tuned": drive(...), "untuned": drive(...), "result": the TuneResult}``.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="bore-mlp-local", help="an optimiser name")
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--num-initial", type=int, default=5)
    parser.add_argument("--num-samples", type=int, default=100, help="K, rollouts per step")
    parser.add_argument("--horizon", type=int, default=15, help="T, planning steps")
    parser.add_argument(
        "--episode-length", type=int, default=200, help="tuning episodes (gym: 200)"
    )
    parser.add_argument("--num-episodes", type=int, default=4, help="episodes per evaluation")
    parser.add_argument("--epochs", type=int, default=200, help="BORE-MLP's training epochs")
    parser.add_argument("--gym-steps", type=int, default=200, help="steps of gym's episode")
    parser.add_argument("--gym-seed", type=int, default=0)
    args = parser.parse_args(argv)

    options = {"epochs": args.epochs} if args.method.startswith("bore-mlp") else {}
    result = amppi.tune(
        "pendulum",
        args.method,
        iterations=args.iterations,
        num_initial=args.num_initial,
        options={args.method: options},
        num_samples=args.num_samples,
        horizon=args.horizon,
        episode_length=args.episode_length,
        num_episodes=args.num_episodes,
    )
    print(result.summary())
    tuned = result.controller(args.method)
    # one compiled step for both controllers: phi and psi live in its carry
    rt, carry = tuned.realtime(jax.random.key(0), np.zeros(2, np.float32))
    rt.warmup(carry, np.zeros(2, np.float32))
    # the untuned controller: the centre of every search range
    untuned = rt.retune(carry, *result.task.decode(jnp.full((result.task.space.ndim,), 0.5)))
    outcome = {"result": result}
    for name, start in (("tuned", carry), ("untuned", untuned)):
        outcome[name] = drive(rt, start, args.gym_seed, args.gym_steps, result.task)
    for name in ("tuned", "untuned"):
        run = outcome[name]
        print(
            f"gym Pendulum-v1, {name:>7} MPPI: return {run['return']:.1f} over {args.gym_steps} "
            f"steps (our model's largest state error {run['model_error']:.1e}, "
            f"reward error {run['reward_error']:.1e})"
        )
    return outcome


if __name__ == "__main__":
    main()
