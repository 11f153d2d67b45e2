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
import numpy as np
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


#: 2 pi in float32, and its split into a high part of 12 significant bits and the rest
#: (exact: ``_TWO_PI_HI + _TWO_PI_LO == _TWO_PI``), for :func:`remainder_two_pi`.
_TWO_PI = np.float32(2 * np.pi)
_TWO_PI_HI = (_TWO_PI.view(np.uint32) & np.uint32(0xFFFFF000)).view(np.float32)
_TWO_PI_LO = np.float32(_TWO_PI - _TWO_PI_HI)


def remainder_two_pi(value: Array) -> Array:
    """``value % (2 pi)`` (``jnp.remainder``: the result in ``[0, 2 pi)``), bit for bit.

    XLA's CPU backend computes a float remainder with a scalar ``fmodf`` call per element;
    on the pendulum's rollouts (K = 1000, T = 15) that was 0.18 of their 0.43 ms
    (``benchmarks/RESULTS.md``, "An exact remainder"). For float32 this takes the
    quotient ``n = trunc(value / 2 pi)``, corrects it by one where the division rounded
    across an integer, and subtracts ``n * 2 pi`` in two exact parts: with 2 pi split
    into 12 + 12 significant bits, both products are exact for ``|n| < 2^12`` and the
    first difference is exact by Sterbenz's lemma, so the one rounding left gives the
    exactly representable ``fmod``. Then ``jnp.remainder``'s own sign fix-up. The result
    is the same bits as ``value % (2 pi)`` for ``|value| < 4096 * 2 pi`` (about 25,700
    rad; ``tests/envs/test_pendulum.py`` checks it there, at every multiple of 2 pi and
    its neighbours, and on samples up to 1e6, where it also agreed; a NaN may come out
    with another sign bit). Other dtypes (x64) use ``jnp.remainder``.
    """
    if value.dtype != jnp.float32:
        return value % (2 * jnp.pi)

    def reduced(quotient: Array) -> Array:
        return (value - quotient * _TWO_PI_HI) - quotient * _TWO_PI_LO

    quotient = jnp.trunc(value / _TWO_PI)
    first = reduced(quotient)
    sign = jnp.sign(value)
    overshot = jnp.where(first * sign < 0, sign, 0)  # the division rounded up to n
    undershot = jnp.where(jnp.abs(first) >= _TWO_PI, sign, 0)  # rounded down
    quotient = quotient + undershot - overshot
    truncated = jnp.copysign(reduced(quotient), value)  # fmod: the sign of value
    # below one turn fmod is value itself; kept as is, subnormals too (XLA flushes
    # them to zero in arithmetic, fmod does not)
    truncated = jnp.where(jnp.abs(value) < _TWO_PI, value, truncated)
    return jnp.where((truncated != 0) & (truncated < 0), truncated + _TWO_PI, truncated)


def angle_normalize(angle: Array) -> Array:
    """Wrap an angle to ``[-pi, pi)``: gymnasium's ``((angle + pi) % (2 pi)) - pi``."""
    return remainder_two_pi(jnp.asarray(angle) + jnp.pi) - jnp.pi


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
