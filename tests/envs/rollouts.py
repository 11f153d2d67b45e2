"""A jitted batch of env rollouts for the MJX system tests: per-rollout actions and theta."""

from __future__ import annotations

from collections.abc import Callable

import jax

from amppi.envs.base import Env


def batched_rollouts(env: Env, record: Callable) -> Callable:
    """``run(state, actions (B, N, A), thetas (B, P))``: ``record(before, after)`` per step.

    Each of the ``B`` rollouts starts from ``state`` and steps ``env.step`` under
    ``lax.scan`` with its own actions and theta (vmap), so a new theta never recompiles.
    """

    @jax.jit
    def run(state, actions, thetas):
        def one(actions, theta):
            def body(s, a):
                after = env.step(s, a, theta)
                return after, record(s, after)

            return jax.lax.scan(body, state, actions)[1]

        return jax.vmap(one)(actions, thetas)

    return run
