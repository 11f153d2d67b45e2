"""gymnasium's Pendulum-v1, exactly, with the rod length l as the uncertain parameter.

Dynamics (gymnasium 1.x ``PendulumEnv.step``), with g = 10, m = 1, dt = 0.05:

    u        = clip(u, -2, 2)
    thdot'   = clip(thdot + (3 g / (2 l) sin(th) + 3 / (m l^2) u) dt, -8, 8)
    th'      = th + thdot' dt
    reward   = -(angle_normalize(th)^2 + 0.1 thdot^2 + 0.001 u^2)   (state before the step)

The state is ``(2,) = (th, thdot)``; theta is ``(1,) = (l,)``, true l = 1.
Reset draws th ~ U(-pi, pi), thdot ~ U(-1, 1) as gymnasium does.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from amppi.envs.base import Env, Task

__all__ = ["GRAVITY", "MASS", "DT", "MAX_TORQUE", "MAX_SPEED", "make_env", "make_task"]

#: g (m/s^2), gymnasium's default.
GRAVITY = 10.0
#: m (kg), the bob's mass.
MASS = 1.0
#: The control step (s).
DT = 0.05
#: The torque bound: actions are clipped to ``[-2, 2]``.
MAX_TORQUE = 2.0
#: The angular speed bound (rad/s).
MAX_SPEED = 8.0


def angle_normalize(angle: Array) -> Array:
    """Wrap an angle to ``[-pi, pi)``."""
    return ((angle + jnp.pi) % (2 * jnp.pi)) - jnp.pi


def reset(key: Array, theta: Float[Array, " 1"]) -> Float[Array, " 2"]:
    del theta
    return jax.random.uniform(
        key, (2,), minval=jnp.array([-jnp.pi, -1.0]), maxval=jnp.array([jnp.pi, 1.0])
    )


def step(state: Float[Array, " 2"], action: Float[Array, " 1"], theta: Float[Array, " 1"]) -> Array:
    th, thdot = state[0], state[1]
    length = theta[0]
    u = jnp.clip(action[0], -MAX_TORQUE, MAX_TORQUE)
    accel = 3 * GRAVITY / (2 * length) * jnp.sin(th) + 3.0 / (MASS * length**2) * u
    new_thdot = jnp.clip(thdot + accel * DT, -MAX_SPEED, MAX_SPEED)
    return jnp.stack([th + new_thdot * DT, new_thdot])


def reward(
    state: Float[Array, " 2"], action: Float[Array, " 1"], theta: Float[Array, " 1"]
) -> Array:
    del theta
    th, thdot = state[0], state[1]
    u = jnp.clip(action[0], -MAX_TORQUE, MAX_TORQUE)
    return -(angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * u**2)


def make_env() -> Env:
    """The pendulum :class:`Env`: state ``(2,) = (th, thdot)``, action ``(1,)``, theta ``(1,)``."""
    return Env(reset=reset, step=step, reward=reward)


def make_task(**overrides) -> Task:
    """Pendulum with Table 1's settings: T = 10, K = 10, n_e = 10 (section 5.4), 200 steps."""
    task = Task(
        name="pendulum",
        env=make_env(),
        action_low=(-MAX_TORQUE,),
        action_high=(MAX_TORQUE,),
        theta_names=("length",),
        true_theta=(1.0,),
        temperature_range=(0.01, 50.0),
        noise_std_range=(1.0, 10.0),
        theta_mean_ranges=((0.5, 1.6),),
        theta_std_ranges=((0.001, 0.1),),
        horizon=10,
        num_samples=10,
        num_episodes=10,
        episode_length=200,
    )
    return dataclasses.replace(task, **overrides)
