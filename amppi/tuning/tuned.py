"""The best point a method found, and MPPI with it: what a :class:`~amppi.tuning.TuneResult`
hands out (:attr:`~amppi.tuning.TuneResult.best`, :meth:`~amppi.tuning.TuneResult.controller`)."""

from __future__ import annotations

import types
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi.control import (
    Controller,
    MPPIInfo,
    MPPIParams,
    MPPIState,
    RealtimeCarry,
    RealtimeController,
    realtime,
)
from amppi.distributions import GammaParams
from amppi.envs.base import Task
from amppi.outer_loop import RunResult

__all__ = ["Rescored", "TunedController", "TunedPoint", "best_point"]


class TunedController(NamedTuple):
    """MPPI for a task with the tuned phi and psi, ready to drive the system.

    Attributes:
        controller: :func:`amppi.outer_loop.make_controller`'s MPPI for the task
            (``init(key)``, ``step(key, cstate, state, params, psi)``).
        params: phi, the tuned ``MPPIParams``: ``()`` temperature and noise std.
        psi: the tuned ``GammaParams``: ``(P,)`` mean and std of theta's Gamma.

    Example (``result`` from :func:`~amppi.tuning.tune`'s example)::

        tuned = result.controller()
        step = jax.jit(tuned.step)  # (key, cstate, observed state)
        cstate = tuned.init(jax.random.key(0))
        state = jnp.array([jnp.pi, 0.0])  # the pendulum's (th, thdot), from any simulator
        action, cstate, info = step(jax.random.key(1), cstate, state)  # action: (A,) = (1,)
    """

    controller: Controller
    params: MPPIParams
    psi: GammaParams

    def init(self, key: Array) -> MPPIState:
        """The controller's first state: a ``(T, A)`` plan of zero actions (clipped)."""
        return self.controller.init(key)

    def step(
        self, key: Array, cstate: MPPIState, state: Any
    ) -> tuple[Float[Array, " A"], MPPIState, MPPIInfo]:
        """One control step from the observed ``state``: ``(action (A,), cstate, info)``."""
        return self.controller.step(key, cstate, state, self.params, self.psi)

    def realtime(
        self, key: Array, example_observation: Any, *, predraw: bool = True
    ) -> tuple[RealtimeController, RealtimeCarry]:
        """The tuned step compiled for host-synced use, and its first carry.

        :func:`amppi.control.realtime` for this controller at the tuned phi and psi:
        NumPy observation in, NumPy ``(A,)`` action out, one transfer each way;
        each step's random numbers are drawn before its observation arrives unless
        ``predraw=False``.

        Args:
            key: the PRNG key of the episode (its plan and every step's draws).
            example_observation: a state of the shapes and dtypes the loop will pass.
            predraw: see :func:`amppi.control.realtime`.

        Returns:
            ``(rt, carry)``: drive the system with ``action, carry = rt.step(carry,
            observation)``; ``rt.retune(carry, params, psi)`` swaps phi and psi.
        """
        rt = realtime(self.controller, example_observation, self.params, self.psi, predraw=predraw)
        return rt, rt.init(key, self.params, self.psi)


@dataclass(frozen=True)
class TunedPoint:
    """The best candidate one method found, over all its seeds and iterations.

    Attributes:
        method: the method's name.
        g: its objective value, the mean over ``n_e`` episodes of the cumulative
            reward (NaN when every evaluation failed).
        g_std: the std of those episode returns.
        seed, iteration: where it was found.
        evaluation: its row in the history, ``history.x[m, s, evaluation]`` (the
            iteration itself with one candidate per iteration).
        x: ``(d,)`` the point in the unit cube.
        phi: ``{"temperature", "noise_std"}`` as floats.
        psi: ``{"<theta>_mean", "<theta>_std", ...}`` per uncertain parameter, as floats.

    Example (``result`` from :func:`~amppi.tuning.tune`'s example)::

        best = result.best["bore-mlp"]
        best.g, best.phi["temperature"], best.psi["length_mean"]  # floats
        result.history.x[result.methods.index("bore-mlp"), best.seed, best.evaluation]  # best.x
    """

    method: str
    g: float
    g_std: float
    seed: int
    iteration: int
    x: np.ndarray
    phi: Mapping[str, float]
    psi: Mapping[str, float]
    evaluation: int = 0


@dataclass(frozen=True, eq=False)
class Rescored:
    """A method's best point scored again on fresh episodes
    (:meth:`~amppi.tuning.TuneResult.evaluate`).

    Attributes:
        method: the method's name.
        g: the mean of the fresh episodes' returns (NaN where the method has no finite
            point, or an episode diverged).
        g_std: the std of those returns (``ddof=0``, as the history's ``g_std``).
        g_sem: the standard error of ``g``, ``std(returns, ddof=1) / sqrt(n)`` (NaN for
            one episode).
        num_episodes: ``n``, the fresh episodes.
        reported_g: the run's best g of that point (:attr:`TunedPoint.g`): the maximum
            over every noisy evaluation of the run, so biased upward; ``g`` is not.
        returns: ``(n,)`` the fresh episodes' returns.
    """

    method: str
    g: float
    g_std: float
    g_sem: float
    num_episodes: int
    reported_g: float
    returns: np.ndarray

    def __str__(self) -> str:
        return (
            f"{self.method}: g = {self.g:.4g} +- {self.g_sem:.2g} (s.e.; episode std "
            f"{self.g_std:.3g}) on {self.num_episodes} fresh episodes; the run reported "
            f"{self.reported_g:.4g}"
        )


def best_point(
    task: Task,
    name: str,
    history: RunResult,
    seeds: tuple[int, ...],
    m: int,
    iteration: np.ndarray | None = None,
) -> TunedPoint:
    """The best finite g of method ``m`` over its seeds and evaluations, decoded by name;
    ``iteration``: ``(evaluations,)`` each row's iteration (``None``: row ``t`` is
    iteration ``t``)."""
    g = history.g[m]
    finite = np.isfinite(g)
    if not finite.any():
        nan = float("nan")
        x = np.full(history.x.shape[-1], nan)
        return TunedPoint(name, nan, nan, seeds[0], 0, x, {}, {})
    s, t = np.unravel_index(np.argmax(np.where(finite, g, -np.inf)), g.shape)
    x = np.asarray(history.x[m, s, t])
    named = task.named_values(jnp.asarray(x))
    phi, psi = ({k: float(v) for k, v in named[c].items()} for c in ("phi", "psi"))
    return TunedPoint(
        method=name,
        g=float(g[s, t]),
        g_std=float(history.g_std[m, s, t]),
        seed=seeds[int(s)],
        iteration=int(t if iteration is None else iteration[t]),
        x=x,
        phi=types.MappingProxyType(phi),
        psi=types.MappingProxyType(psi),
        evaluation=int(t),
    )
