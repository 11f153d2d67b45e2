"""The system interface MPPI plans with, and the paper's task metadata (Table 1).

An :class:`Env` is a set of pure functions over an opaque state pytree. ``theta`` is
a ``(P,)`` array of the uncertain physical parameters (rod length, mass scale,
damping scale, obstacle size); it is always a traced argument, so a new ``theta``
never recompiles. The same functions serve as MPPI's internal model (with a
sampled ``theta_k`` per rollout) and as the "true" system (with ``Task.true_theta``).

A :class:`Task` owns its search space x = (phi, psi) of Algorithm 3 and the map between
the optimisers' unit cube and the controller's values: :meth:`Task.decode` gives
``(MPPIParams, GammaParams)``, :meth:`Task.encode` inverts it, and
:meth:`Task.named_values` names the decoded values for the results' rows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float

from amppi.control.mppi import MPPIParams
from amppi.distributions import GammaParams
from amppi.spaces import Box, Dim

__all__ = ["Env", "Task", "task_space"]

State = Any
Theta = Float[Array, " P"]
Action = Float[Array, " A"]


class Env(NamedTuple):
    """Pure functions of one system.

    Attributes:
        reset: ``reset(key, theta) -> state``, the start of an episode.
        step: ``step(state, action, theta) -> state``, one control step (the
            action is clipped to the task's bounds by the system itself).
        reward: ``reward(state, action, theta) -> ()``, the instant reward of
            taking ``action`` in ``state`` (gym convention: on the state before
            the step). ``theta`` enters only where the cost depends on it (the
            Panda's obstacle size).

    All three must be pure and jittable, and ``step`` must keep the state's shapes
    and dtypes (MPPI scans it over the horizon); ``theta`` is ``(P,)``, the action
    ``(A,)``. Build it once and reuse the object: :func:`amppi.tune` caches its
    compilation on these functions. A full cart-pole: ``examples/own_system_cartpole.py``.

    Example (a mass pushed along a line, ``theta = (mass,)``):
        >>> import jax, jax.numpy as jnp
        >>> def step(state, action, theta):  # (2,), (1,), (1,) -> (2,)
        ...     position, velocity = state
        ...     velocity = velocity + 0.05 * jnp.clip(action[0], -1, 1) / theta[0]
        ...     return jnp.stack([position + 0.05 * velocity, velocity])
        >>> env = Env(
        ...     reset=lambda key, theta: jax.random.uniform(key, (2,), minval=-1, maxval=1),
        ...     step=step,
        ...     reward=lambda state, action, theta: -(state[0] ** 2 + 0.1 * state[1] ** 2),
        ... )
        >>> state = jnp.zeros(2)  # or env.reset(key, theta)
        >>> env.step(state, jnp.array([1.0]), jnp.array([2.0])).shape  # state, action, theta
        (2,)
    """

    reset: Callable[[Array, Theta], State]
    step: Callable[[State, Action, Theta], State]
    reward: Callable[[State, Action, Theta], Array]


@dataclass(frozen=True)
class Task:
    """One of the paper's systems with its Table 1 settings.

    Attributes:
        name: registry name (``pendulum``, ``half_cheetah``, ...).
        env: the system.
        action_low, action_high: ``(A,)`` action bounds.
        theta_names: names of the ``P`` uncertain parameters.
        true_theta: ``(P,)`` the true parameters of the system MPPI controls.
        temperature_range: Table 1's range of the MPPI temperature lambda.
        noise_std_range: Table 1's range of sigma_eps, or ``None`` where the
            paper does not tune it (the Panda); then ``noise_std`` is used.
        theta_mean_ranges, theta_std_ranges: ``P`` ranges of the Gamma mean and
            std of each uncertain parameter (psi).
        horizon: T, MPPI planning horizon.
        num_samples: K, MPPI rollouts per control step (Table 1's column M).
        num_episodes: n_e, episodes averaged per evaluation of g.
        episode_length: n_s, control steps per episode.
        noise_std: sigma_eps when it is not tuned.

    Build one of ours with :func:`amppi.envs.make`, or a task around your own
    :class:`Env` with :func:`amppi.tuning.as_task` (which checks the ranges and traces
    the env on shapes); :func:`amppi.tune` accepts either.

    Raises:
        ValueError: naming the field, for a ``true_theta`` or range list whose length
            differs from ``theta_names``, action bounds of different lengths, or a size
            below 1.

    Example:
        >>> import jax.numpy as jnp
        >>> from amppi.envs import make
        >>> task = make("pendulum")
        >>> task.space.names  # x = (phi, psi), d = 4
        ('temperature', 'noise_std', 'length_mean', 'length_std')
        >>> params, psi = task.decode(jnp.full((3, 4), 0.5))  # three candidates
        >>> params.temperature.shape, psi.mean.shape
        ((3,), (3, 1))
    """

    name: str
    env: Env
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    theta_names: tuple[str, ...]
    true_theta: tuple[float, ...]
    temperature_range: tuple[float, float]
    noise_std_range: tuple[float, float] | None
    theta_mean_ranges: tuple[tuple[float, float], ...]
    theta_std_ranges: tuple[tuple[float, float], ...]
    horizon: int
    num_samples: int
    num_episodes: int = 10
    episode_length: int = 200
    noise_std: float = 1.0

    def __post_init__(self) -> None:
        p = len(self.theta_names)
        for field in ("true_theta", "theta_mean_ranges", "theta_std_ranges"):
            if len(getattr(self, field)) != p:
                raise ValueError(
                    f"task {self.name!r}: {field} has {len(getattr(self, field))} entries "
                    f"for {p} theta_names"
                )
        if len(self.action_low) != len(self.action_high):
            raise ValueError(f"task {self.name!r}: action_low and action_high differ in length")
        for field in ("horizon", "num_samples", "num_episodes", "episode_length"):
            value = getattr(self, field)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"task {self.name!r}: {field} must be an int >= 1, got {value!r}")

    @property
    def space(self) -> Box:
        """The search space x = (phi, psi) (:func:`task_space`), ``d`` dimensions."""
        return task_space(self)

    def decode(self, x: Float[Array, "... d"]) -> tuple[MPPIParams, GammaParams]:
        """Map unit-cube points to phi = (lambda, sigma_eps) and psi = (mean, std) of theta.

        Where the task does not tune sigma_eps (the Panda), ``noise_std`` is used.

        Args:
            x: ``(..., d)`` points of ``[0, 1]^d`` (clipped to it), in :func:`task_space`'s
                layout.

        Returns:
            ``MPPIParams`` with ``(...)`` temperature and noise std, and ``GammaParams``
            with ``(..., P)`` mean and std (Gamma of section 5.2, one per uncertain parameter).
        """
        values = self.space.decode(x)
        p = len(self.theta_names)
        temperature = values[..., 0]
        if self.noise_std_range is None:
            noise_std = jnp.broadcast_to(
                jnp.asarray(self.noise_std, values.dtype), values.shape[:-1]
            )
            first = 1
        else:
            noise_std = values[..., 1]
            first = 2
        mean = values[..., first : first + p]
        std = values[..., first + p : first + 2 * p]
        return MPPIParams(temperature, noise_std), GammaParams(mean, std)

    def encode(self, params: MPPIParams, psi: GammaParams) -> Float[Array, "... d"]:
        """The unit-cube points of (phi, psi): the inverse of :meth:`decode` on the space.

        Args:
            params: ``(...)`` temperature and noise std (ignored where not tuned).
            psi: ``(..., P)`` Gamma mean and std.

        Returns:
            ``(..., d)`` points in :func:`task_space`'s layout (outside ``[0, 1]`` where a
            value lies outside its range).
        """
        temperature = jnp.asarray(params.temperature)
        phi = [temperature[..., None]]
        if self.noise_std_range is not None:
            phi.append(jnp.broadcast_to(params.noise_std, temperature.shape)[..., None])
        return self.space.encode(jnp.concatenate([*phi, psi.mean, psi.std], axis=-1))

    def named_values(self, x: Float[Array, "... d"]) -> dict[str, dict[str, Array]]:
        """The decoded values of ``x`` by name, as the results' ``phi`` and ``psi`` columns.

        Returns:
            ``{"phi": {"temperature", "noise_std"}, "psi": {"<theta>_mean", "<theta>_std",
            ...}}`` (per uncertain parameter, its mean then its std), each ``(...)``.
        """
        params, psi = self.decode(x)
        named_psi = {}
        for i, name in enumerate(self.theta_names):
            named_psi[f"{name}_mean"] = psi.mean[..., i]
            named_psi[f"{name}_std"] = psi.std[..., i]
        phi = {"temperature": params.temperature, "noise_std": params.noise_std}
        return {"phi": phi, "psi": named_psi}


def task_space(task: Task) -> Box:
    """The search space x = (phi, psi): temperature, [noise_std], then mean/std per theta.

    ``d = 1 + [noise_std tuned] + 2 P`` linear dimensions from the task's ranges:
    ``temperature``, ``noise_std`` (absent where ``noise_std_range`` is ``None``), then
    ``<theta>_mean`` for every theta, then ``<theta>_std`` for every theta.
    """
    dims = [Dim("temperature", *task.temperature_range)]
    if task.noise_std_range is not None:
        dims.append(Dim("noise_std", *task.noise_std_range))
    for name, rng in zip(task.theta_names, task.theta_mean_ranges, strict=True):
        dims.append(Dim(f"{name}_mean", *rng))
    for name, rng in zip(task.theta_names, task.theta_std_ranges, strict=True):
        dims.append(Dim(f"{name}_std", *rng))
    return Box(tuple(dims))
