"""The objective g(phi, psi) of Algorithm 3: closed-loop episodes of MPPI on a task.

``evaluate(key, params, psi)`` runs ``n_e`` episodes (vmapped), each a ``lax.scan``
over ``n_s`` control steps: MPPI plans with theta_k ~ Gamma(psi) inside its model
(one draw per rollout), and its first action goes to the *true* system (theta*).
g is the mean over episodes of the cumulative reward ``R = sum_i r_i``.
phi = :class:`MPPIParams` and psi = :class:`GammaParams` are traced, so a new
candidate never recompiles.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from amppi.control import Controller, MPPIConfig, MPPIParams, mppi
from amppi.distributions import GammaParams
from amppi.envs.base import Task
from amppi.optim.base import Optimiser

__all__ = [
    "EvalConfig",
    "EvalMetrics",
    "RunResult",
    "decode",
    "make_controller",
    "make_evaluate",
    "make_run",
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
    """Static sizes of an evaluation; ``None`` takes the task's Table 1 value."""

    num_samples: int | None = None
    horizon: int | None = None
    num_episodes: int | None = None
    episode_length: int | None = None


def decode(task: Task, x: Float[Array, " d"]) -> tuple[MPPIParams, GammaParams]:
    """Map a unit-cube point to phi = (lambda, sigma_eps) and psi = (mean, std) of theta.

    The layout is :func:`amppi.envs.base.task_space`'s; where the task does not
    tune sigma_eps (the Panda), ``task.noise_std`` is used.
    """
    values = task.space.decode(x)
    names = task.space.names
    temperature = values[names.index("temperature")]
    if "noise_std" in names:
        noise_std = values[names.index("noise_std")]
    else:
        noise_std = jnp.asarray(task.noise_std, values.dtype)
    mean = jnp.stack([values[names.index(f"{n}_mean")] for n in task.theta_names])
    std = jnp.stack([values[names.index(f"{n}_std")] for n in task.theta_names])
    return MPPIParams(temperature, noise_std), GammaParams(mean, std)


def make_controller(
    task: Task, num_samples: int | None = None, horizon: int | None = None, **options: Any
) -> Controller:
    """MPPI for ``task``: its dynamics, cost ``-reward`` and action bounds.

    ``num_samples`` (K) and ``horizon`` (T) default to Table 1's; ``options`` are further
    :class:`~amppi.control.MPPIConfig` fields (``rollout_sharding``).
    """
    config = MPPIConfig(
        num_samples or task.num_samples,
        horizon or task.horizon,
        task.action_low,
        task.action_high,
        **options,
    )
    env = task.env
    return mppi(env.step, lambda s, a, theta: -env.reward(s, a, theta), config)


def make_evaluate(
    task: Task, config: EvalConfig = EvalConfig()
) -> Callable[[Array, MPPIParams, GammaParams], tuple[Float[Array, ""], EvalMetrics]]:
    """Build ``evaluate(key, params, psi) -> (g, metrics)`` for ``task`` (pure, jittable).

    A diverging episode makes g non-finite; the optimisers record it as failed.
    """
    num_samples = config.num_samples or task.num_samples
    horizon = config.horizon or task.horizon
    num_episodes = config.num_episodes or task.num_episodes
    episode_length = config.episode_length or task.episode_length
    env = task.env
    true_theta = jnp.asarray(task.true_theta)
    controller = make_controller(task, num_samples, horizon)

    def episode(key: Array, params: MPPIParams, psi: GammaParams):
        reset_key, plan_key, steps_key = jax.random.split(key, 3)
        state = env.reset(reset_key, true_theta)

        def control_step(carry, step_key):
            state, cstate = carry
            action, cstate, info = controller.step(step_key, cstate, state, params, psi)
            reward = env.reward(state, action, true_theta)
            return (env.step(state, action, true_theta), cstate), (
                reward,
                info.num_nonfinite,
                info.all_nonfinite,
            )

        carry = (state, controller.init(plan_key))
        _, (rewards, nonfinite, kept) = jax.lax.scan(
            control_step, carry, jax.random.split(steps_key, episode_length)
        )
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


class RunResult(NamedTuple):
    """The history of one adaptive run (Algorithm 3), for ``M`` optimisers in lock-step.

    Attributes:
        x: ``(M, n, d)`` the candidates asked, in the unit cube.
        g: ``(M, n)`` their objective values (non-finite: failed).
        g_std: ``(M, n)`` the std of the episode returns behind each g.
        nonfinite_rollouts: ``(M, n)`` rollouts with a non-finite cost per evaluation.
        kept_plan_steps: ``(M, n)`` control steps where MPPI kept its plan.
    """

    x: Float[Array, "M n d"]
    g: Float[Array, "M n"]
    g_std: Float[Array, "M n"]
    nonfinite_rollouts: Int[Array, "M n"]
    kept_plan_steps: Int[Array, "M n"]


def make_run(
    task: Task,
    optimisers: Sequence[Optimiser],
    method_ids: Sequence[int],
    iterations: int,
    config: EvalConfig = EvalConfig(),
    on_iteration: Callable[[Array], None] | None = None,
) -> Callable[[Array], RunResult]:
    """Build ``run(key) -> RunResult``: the outer loop of Algorithm 3 as one ``lax.scan``.

    Each iteration, every optimiser asks for a candidate, the ``M`` candidates are
    decoded to (phi, psi) and evaluated in one batched (vmapped) call, and each
    optimiser is told its value. Each optimiser's stream is ``fold_in(key,
    method_ids[m])`` and the evaluation key of iteration ``t`` is shared by all
    optimisers (common random numbers), so a method's results do not depend on
    which other methods run beside it. vmap ``run`` over keys for seeds.

    Args:
        task: the system and its Table 1 settings.
        optimisers: ``M`` optimisers over ``[0, 1]^d``, ``d = task.space.ndim``.
        method_ids: ``M`` stable integers naming each optimiser's random stream.
        iterations: n, the number of evaluations per optimiser.
        config: evaluation sizes (defaults: the task's).
        on_iteration: optional host callback given the iteration index after each
            iteration (progress bars, timestamps); it is a ``jax.debug.callback``.
    """
    if len(optimisers) != len(method_ids) or not optimisers:
        raise ValueError(
            f"need one method id per optimiser, got {len(optimisers)} optimisers and "
            f"{len(method_ids)} ids"
        )
    evaluate = make_evaluate(task, config)
    ids = tuple(int(i) for i in method_ids)

    def evaluate_unit(key: Array, x: Float[Array, " d"]):
        g, metrics = evaluate(key, *decode(task, x))
        return g, jnp.std(metrics.returns), metrics.nonfinite_rollouts, metrics.kept_plan_steps

    def run(key: Array) -> RunResult:
        eval_key, methods_key = jax.random.split(key)
        init_keys, ask_keys = zip(
            *(jax.random.split(jax.random.fold_in(methods_key, i)) for i in ids), strict=True
        )
        states = tuple(opt.init(k) for opt, k in zip(optimisers, init_keys, strict=True))

        def iteration(states, t):
            asked = [
                opt.ask(jax.random.fold_in(k, t), s)
                for opt, k, s in zip(optimisers, ask_keys, states, strict=True)
            ]
            xs = jnp.stack([x for x, _ in asked])
            g, g_std, nonfinite, kept = jax.vmap(evaluate_unit, in_axes=(None, 0))(
                jax.random.fold_in(eval_key, t), xs
            )
            states = tuple(
                opt.tell(s, x, gm) for opt, (x, s), gm in zip(optimisers, asked, g, strict=True)
            )
            if on_iteration is not None:
                jax.debug.callback(on_iteration, t)
            return states, RunResult(xs, g, g_std, nonfinite, kept)

        _, history = jax.lax.scan(iteration, states, jnp.arange(iterations))
        return jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), history)  # (n, M) -> (M, n)

    return run
