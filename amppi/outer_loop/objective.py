"""The objective g(phi, psi) of Algorithm 3: closed-loop episodes of MPPI on a task.

``evaluate(key, params, psi)`` runs ``n_e`` episodes (vmapped), each a ``lax.scan``
over ``n_s`` control steps: MPPI plans with theta_k ~ Gamma(psi) inside its model
(one draw per rollout), and its first action goes to the *true* system (theta*).
g is the mean over episodes of the cumulative reward ``R = sum_i r_i``.
phi = :class:`MPPIParams` and psi = :class:`GammaParams` are traced, so a new
candidate never recompiles.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from amppi.control import Controller, MPPIConfig, MPPIParams, mppi
from amppi.distributions import GammaParams
from amppi.envs.base import Task

__all__ = [
    "TASK_SIZES",
    "EvalConfig",
    "EvalMetrics",
    "Trajectory",
    "make_controller",
    "make_evaluate",
    "make_trajectory",
]


class EvalMetrics(NamedTuple):
    """What one evaluation of g saw.

    Attributes:
        returns: ``(n_e,)`` cumulative reward of each episode.
        nonfinite_rollouts: ``()`` rollouts with a non-finite cost, summed over
            every control step of every episode.
        kept_plan_steps: ``()`` control steps where every rollout was non-finite
            and MPPI kept its previous plan.
    """

    returns: Float[Array, " n_e"]
    nonfinite_rollouts: Int[Array, ""]
    kept_plan_steps: Int[Array, ""]


@dataclass(frozen=True)
class EvalConfig:
    """Static sizes of an evaluation; ``None`` takes the task's Table 1 value.

    Attributes:
        num_samples: K, MPPI rollouts per control step.
        horizon: T, planning steps.
        num_episodes: n_e, episodes averaged per evaluation of g.
        episode_length: n_s, control steps per episode.
    """

    num_samples: int | None = None
    horizon: int | None = None
    num_episodes: int | None = None
    episode_length: int | None = None

    def resolve(self, defaults: Task | EvalConfig) -> EvalConfig:
        """This config with every ``None`` field taken from ``defaults``.

        Args:
            defaults: anything with the four fields as ints: a :class:`~amppi.envs.Task`
                (its Table 1 sizes) or an already resolved :class:`EvalConfig`.

        Returns:
            An :class:`EvalConfig` without ``None`` fields; resolving it again gives it back.
        """
        return EvalConfig(
            **{
                name: getattr(defaults, name) if value is None else value
                for name, value in dataclasses.asdict(self).items()
            }
        )


#: Every size left to the task: its Table 1 values (the default of every builder).
TASK_SIZES = EvalConfig()


def make_controller(
    task: Task, num_samples: int | None = None, horizon: int | None = None, **options: Any
) -> Controller:
    """MPPI for ``task``: its dynamics, cost ``-reward`` and action bounds.

    ``num_samples`` (K) and ``horizon`` (T) default to Table 1's; ``options`` are further
    :class:`~amppi.control.MPPIConfig` fields (``rollout_sharding``). The returned
    :class:`~amppi.control.Controller`'s ``step(key, cstate, state, params, psi)`` gives
    an ``(A,)`` action; see :func:`amppi.control.mppi` for a full example.
    """
    sizes = EvalConfig(num_samples=num_samples, horizon=horizon).resolve(task)
    config = MPPIConfig(
        sizes.num_samples,
        sizes.horizon,
        task.action_low,
        task.action_high,
        **options,
    )
    env = task.env
    return mppi(env.step, lambda s, a, theta: -env.reward(s, a, theta), config)


class Trajectory(NamedTuple):
    """One closed-loop episode under the true system, step by step.

    Attributes:
        states: the states ``s_0 .. s_{L-1}`` the controller saw (a pytree of ``(L, ...)``).
        actions: ``(L, A)`` the actions it applied.
        rewards: ``(L,)`` the reward of each step.
    """

    states: Any
    actions: Float[Array, "L a"]
    rewards: Float[Array, " L"]


def _make_episode(task: Task, sizes: EvalConfig, record: bool) -> Callable:
    """``episode(key, params, psi)``: ``(rewards, non-finite rollouts, kept plans)`` per
    step, plus ``(states, actions)`` when ``record``; MPPI against the true theta.

    ``sizes`` is resolved (:meth:`EvalConfig.resolve`): no ``None`` field."""
    env = task.env
    true_theta = jnp.asarray(task.true_theta)
    controller = make_controller(task, sizes.num_samples, sizes.horizon)
    episode_length = sizes.episode_length

    def episode(key: Array, params: MPPIParams, psi: GammaParams):
        reset_key, plan_key, steps_key = jax.random.split(key, 3)
        state = env.reset(reset_key, true_theta)

        def control_step(carry, step_key):
            state, cstate = carry
            action, cstate, info = controller.step(step_key, cstate, state, params, psi)
            reward = env.reward(state, action, true_theta)
            out = (reward, info.num_nonfinite, info.all_nonfinite)
            out += (state, action) if record else ()
            return (env.step(state, action, true_theta), cstate), out

        carry = (state, controller.init(plan_key))
        _, per_step = jax.lax.scan(control_step, carry, jax.random.split(steps_key, episode_length))
        return per_step

    return episode


def make_trajectory(
    task: Task, config: EvalConfig = TASK_SIZES
) -> Callable[[Array, MPPIParams, GammaParams], Trajectory]:
    """Build ``trajectory(key, params, psi) -> Trajectory``: one episode of
    :func:`make_evaluate`'s, recorded (the same key gives that episode's states).

    For pictures and analysis of a tuned controller (:mod:`amppi.study.render`); the
    evaluation itself does not record states.
    """
    episode = _make_episode(task, config.resolve(task), record=True)

    def trajectory(key: Array, params: MPPIParams, psi: GammaParams) -> Trajectory:
        rewards, _, _, states, actions = episode(key, params, psi)
        return Trajectory(states, actions, rewards)

    return trajectory


def make_evaluate(
    task: Task, config: EvalConfig = TASK_SIZES
) -> Callable[[Array, MPPIParams, GammaParams], tuple[Float[Array, ""], EvalMetrics]]:
    """Build ``evaluate(key, params, psi) -> (g, metrics)`` for ``task`` (pure, jittable).

    ``g = (1 / n_e) sum_e sum_i r_i``, the objective of Algorithm 3, is ``()``; the
    :class:`EvalMetrics` hold the ``(n_e,)`` episode returns. ``params`` and ``psi`` may
    be those of one candidate (``()`` and ``(P,)``); vmap ``evaluate`` over candidates.
    A diverging episode makes g non-finite; the optimisers record it as failed.

    Example (one candidate, scored on the true pendulum)::

        import jax
        from amppi.envs import make
        from amppi.outer_loop import EvalConfig, make_evaluate

        task = make("pendulum")
        evaluate = jax.jit(make_evaluate(task, EvalConfig(num_episodes=2)))
        params, psi = task.decode(jax.numpy.full(task.space.ndim, 0.5))  # x: (d,)
        g, metrics = evaluate(jax.random.key(0), params, psi)  # (), returns (2,)
    """
    sizes = config.resolve(task)
    num_episodes = sizes.num_episodes
    step_outputs = _make_episode(task, sizes, record=False)

    def episode(key: Array, params: MPPIParams, psi: GammaParams):
        rewards, nonfinite, kept = step_outputs(key, params, psi)
        return jnp.sum(rewards), jnp.sum(nonfinite), jnp.sum(kept)

    def evaluate(key: Array, params: MPPIParams, psi: GammaParams):
        keys = jax.random.split(key, num_episodes)
        returns, nonfinite, kept = jax.vmap(episode, in_axes=(0, None, None))(keys, params, psi)
        metrics = EvalMetrics(
            returns=returns,
            nonfinite_rollouts=jnp.sum(nonfinite).astype(jnp.int32),
            kept_plan_steps=jnp.sum(kept).astype(jnp.int32),
        )
        return jnp.mean(returns), metrics

    return evaluate
