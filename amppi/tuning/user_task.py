"""The task a tuning run uses: a system by name, a Task, or a user's Env with its fields,
checked before anything compiles, and its search space as traced arrays.

In :class:`~amppi.spaces.Box` and :class:`~amppi.envs.Task` the ranges are static Python
floats; :class:`_TracedTask` decodes with the :class:`~amppi.spaces.Bounds` pytree passed
as an argument (``Box.decode`` is :func:`amppi.spaces.decode` of the box's own bounds, the
same function), so a new range does not recompile.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi import envs
from amppi.envs.base import Env, Task
from amppi.spaces import Bounds, Box

__all__ = ["as_task"]

# Task fields an Env needs, and the defaults of those it may leave out.
_REQUIRED_FOR_ENV = (
    "action_low",
    "action_high",
    "true_theta",
    "temperature_range",
    "noise_std_range",
    "theta_mean_ranges",
    "theta_std_ranges",
)
_ENV_DEFAULTS = {
    "name": "own",
    "horizon": 15,
    "num_samples": 100,
    "num_episodes": 4,
    "episode_length": 100,
}


def _floats(field: str, value: object) -> tuple[float, ...]:
    """A number or a sequence of numbers as a tuple of floats (hashable, for the cache)."""
    try:
        array = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{field} must be a number or a sequence of numbers, got {value!r}"
        ) from error
    if array.ndim != 1:
        raise ValueError(f"{field} must be one-dimensional, got shape {array.shape}")
    return tuple(float(v) for v in array)


def _pair(field: str, value: object) -> tuple[float, float] | tuple[float, float, bool]:
    """A search range: ``(low, high)``, or ``(low, high, log)`` with ``log`` a bool (``True``:
    the dimension is searched on a log scale, :class:`amppi.spaces.Dim`)."""
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) not in (2, 3):
        raise ValueError(f"{field} must be a (low, high) or (low, high, log) range, got {value!r}")
    for part in value[:2]:
        if isinstance(part, bool) or not isinstance(part, numbers.Real):
            raise ValueError(f"{field} must be a (low, high) pair of numbers, got {value!r}")
    if len(value) == 2:
        return float(value[0]), float(value[1])
    if not isinstance(value[2], bool):
        raise ValueError(f"{field}: the third entry (log scale) must be a bool, got {value!r}")
    if value[2] and not value[0] > 0:
        raise ValueError(f"{field}: a log-scale range needs low > 0, got {value!r}")
    return float(value[0]), float(value[1]), value[2]


def _normalised(fields: dict[str, Any]) -> dict[str, Any]:
    """Task fields as the hashable tuples :class:`Task` holds (lists and arrays accepted)."""
    out = dict(fields)
    for field in ("action_low", "action_high", "true_theta"):
        if field in out:
            out[field] = _floats(field, out[field])
    for field in ("temperature_range", "noise_std_range"):
        if out.get(field) is not None:
            out[field] = _pair(field, out[field])
    for field in ("theta_mean_ranges", "theta_std_ranges"):
        if field in out:
            value = out[field]
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise ValueError(f"{field} must be a sequence of (low, high) pairs, got {value!r}")
            out[field] = tuple(_pair(f"{field}[{i}]", pair) for i, pair in enumerate(value))
    if "theta_names" in out:
        out["theta_names"] = tuple(out["theta_names"])
    return out


def _check_ranges(task: Task) -> None:
    """Every search range is a finite pair with ``0 < low < high``; the error names the field."""
    ranges = [("temperature_range", "temperature", task.temperature_range)]
    if task.noise_std_range is not None:
        ranges.append(("noise_std_range", "noise_std", task.noise_std_range))
    for i, name in enumerate(task.theta_names):
        ranges.append((f"theta_mean_ranges[{i}]", f"{name}_mean", task.theta_mean_ranges[i]))
    for i, name in enumerate(task.theta_names):
        ranges.append((f"theta_std_ranges[{i}]", f"{name}_std", task.theta_std_ranges[i]))
    for field, dim, pair in ranges:
        low, high = _pair(field, pair)[:2]
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"{field} ({dim}): bounds must be finite, got {pair!r}")
        if not low < high:
            raise ValueError(
                f"{field} ({dim}): low must be below high, got low={low!r} above high={high!r}"
                if low > high
                else f"{field} ({dim}): low must be below high, got low = high = {low!r}"
            )
        if low <= 0:
            raise ValueError(
                f"{field} ({dim}): low must be > 0 (temperatures, noise stds and Gamma means "
                f"and stds are positive), got {low!r}"
            )


def _check_env(task: Task) -> None:
    """Trace the env once on shapes: theta fits it, step keeps the state, reward is scalar.

    A theta the env cannot take raises while tracing (``mass, length = theta`` on a
    ``(1,)`` theta, a matrix product of the wrong size) and is reported here. A plain
    index past the end (``theta[1]`` of a ``(1,)`` theta) is not: JAX clamps static
    indices (it reads ``theta[0]``), so no trace can tell.
    """
    env = task.env
    theta = jax.ShapeDtypeStruct((len(task.true_theta),), jnp.float32)
    action = jax.ShapeDtypeStruct((len(task.action_low),), jnp.float32)
    where = (
        f"for a theta of shape {theta.shape} (true_theta has {len(task.true_theta)} entries, "
        f"theta_names {task.theta_names}) and an action of shape {action.shape} (action_low)"
    )

    def traced(name: str, function: Callable, *args):
        try:
            return jax.eval_shape(function, *args)
        except Exception as error:
            raise ValueError(
                f"env.{name} failed {where}: {type(error).__name__}: {error}"
            ) from error

    state = traced("reset", env.reset, jax.random.key(0), theta)
    next_state = traced("step", env.step, state, action, theta)
    shapes = jax.tree.map(lambda leaf: (leaf.shape, leaf.dtype), state)
    next_shapes = jax.tree.map(lambda leaf: (leaf.shape, leaf.dtype), next_state)
    if jax.tree.structure(state) != jax.tree.structure(next_state) or jax.tree.leaves(
        shapes
    ) != jax.tree.leaves(next_shapes):
        raise ValueError(
            "env.step must return a state of the shape it is given (MPPI and the episode scan "
            f"carry it): reset gives {shapes}, step returns {next_shapes}"
        )
    reward = traced("reward", env.reward, state, action, theta)
    if not isinstance(reward, jax.ShapeDtypeStruct) or reward.shape != ():
        shape = getattr(reward, "shape", reward)
        raise ValueError(f"env.reward must return a scalar (shape ()), got {shape}")


@functools.lru_cache(maxsize=16)
def _named_task(name: str, solver: Any) -> Task:
    """One of our systems, built once per process: the same env functions each time (so
    the compiled run is reused) and an MJX model loaded once."""
    return envs.make(name, solver)


def as_task(system: str | Task | Env, **fields: Any) -> Task:
    """The :class:`~amppi.envs.Task` that :func:`tune` runs, with its inputs checked.

    Args:
        system: a name of :data:`amppi.envs.NAMES` (``fields`` are
            :func:`amppi.envs.make`'s overrides, ``solver=`` included), a ``Task``
            (``fields`` replace its fields), or an ``Env``; then ``fields`` must give
            ``action_low``, ``action_high`` (``(A,)``), ``true_theta`` (``(P,)``),
            ``temperature_range``, ``noise_std_range`` (a pair, or ``None`` with a
            fixed ``noise_std``), ``theta_mean_ranges`` and ``theta_std_ranges``
            (``P`` pairs); any range may be ``(low, high, True)`` to search it on a log
            scale (a wide lambda range, say), and may give ``theta_names`` (default
            ``theta0, ...``), ``name`` (``"own"``), ``horizon`` (15), ``num_samples`` (100),
            ``num_episodes`` (4), ``episode_length`` (100) and ``noise_std``.
            Numbers, lists and arrays are accepted where the Task holds tuples.
        **fields: as above.

    Returns:
        The task. For a given ``Task`` or ``Env``, its functions were traced once on
        shapes (``jax.eval_shape``) to check them.

    Raises:
        ValueError: naming the field, for a search range with low above high (or not
            positive, or not a pair), a ``true_theta`` whose length does not fit
            ``theta_names``, the ranges or the env, an env whose ``step`` changes the
            state's shape or whose ``reward`` is not a scalar, a missing or unknown field.

    Example:
        >>> task = as_task("pendulum", theta_mean_ranges=[(0.8, 1.2)])
        >>> task.space.names
        ('temperature', 'noise_std', 'length_mean', 'length_std')
    """
    fields = _normalised(fields)
    if isinstance(system, str):
        solver = fields.pop("solver", None)
        try:
            base = _named_task(system, solver)
        except TypeError:  # an unhashable solver setting: built afresh
            base = envs.make(system, solver)
    if isinstance(system, str | Task):
        base = system if isinstance(system, Task) else base
        valid = {f.name for f in dataclasses.fields(Task)}
        unknown = sorted(set(fields) - valid)
        if unknown:
            raise ValueError(
                f"unknown Task field {unknown[0]!r}; valid: {', '.join(sorted(valid))}"
            )
        task = dataclasses.replace(base, **fields)
    elif isinstance(system, Env):
        missing = [f for f in _REQUIRED_FOR_ENV if f not in fields]
        if missing:
            raise ValueError(
                f"a user's Env needs the Task field(s) {', '.join(missing)} "
                "(see amppi.tuning.as_task)"
            )
        valid = {f.name for f in dataclasses.fields(Task)} - {"env"}
        unknown = sorted(set(fields) - valid)
        if unknown:
            raise ValueError(
                f"unknown Task field {unknown[0]!r}; valid: {', '.join(sorted(valid))}"
            )
        names = fields.pop("theta_names", None)
        if names is None:
            names = tuple(f"theta{i}" for i in range(len(fields["theta_mean_ranges"])))
        task = Task(env=system, theta_names=names, **{**_ENV_DEFAULTS, **fields})
    else:
        raise ValueError(
            f"system must be a system name ({', '.join(envs.NAMES)}), a Task or an Env, "
            f"got {type(system).__name__}"
        )
    _check_ranges(task)
    if not isinstance(system, str):
        _check_env(task)
    return task


@dataclass(frozen=True, eq=False)
class _GivenBounds(Box):
    """A box's dimensions (names, order) decoded with ``given`` bounds instead of its own."""

    given: Bounds | None = None

    def bounds(self) -> Bounds:
        return self.given


class _Values(NamedTuple):
    """What :func:`tune` passes to the compiled run as arguments instead of constants."""

    bounds: Bounds  # (d,) arrays
    true_theta: Float[Array, " P"]


@dataclass(frozen=True, eq=False)
class _TracedTask(Task):
    """A task whose search bounds and true theta are traced arrays (built inside a trace)."""

    values: _Values | None = None

    @property
    def space(self) -> Box:
        return _GivenBounds(super().space.dims, self.values.bounds)


def _values(task: Task) -> _Values:
    """The traced part of ``task``: its space's bounds and its true theta."""
    return _Values(task.space.bounds(), np.asarray(task.true_theta, np.float32))


def _static_part(task: Task) -> Task:
    """``task`` with its ranges and true theta replaced by placeholders: the cache key."""
    p = len(task.theta_names)
    unit = (0.0, 1.0)
    return dataclasses.replace(
        task,
        true_theta=(0.0,) * p,
        temperature_range=unit,
        noise_std_range=None if task.noise_std_range is None else unit,
        theta_mean_ranges=(unit,) * p,
        theta_std_ranges=(unit,) * p,
    )
