"""``amppi.tune`` (:func:`tune`): Algorithm 3 on one system in one call, and its controller.

    import amppi

    result = amppi.tune("pendulum", ["random", "bore-mlp"], iterations=20, seeds=2)
    print(result.summary())                   # best (phi, psi) per method, by name
    tuned = result.controller("bore-mlp")      # MPPI + the best (phi, psi)
    cstate = tuned.init(key)
    action, cstate, info = tuned.step(key, cstate, observed_state)

A system is one of ours by name (:func:`amppi.envs.make`), a :class:`~amppi.envs.Task`,
or a user's own :class:`~amppi.envs.Env` given with its action bounds, true theta and
search ranges (:func:`as_task`). The run is the sweep's: :func:`amppi.loop.make_chunked_run`
with the methods in lock-step (their candidates evaluated in one batched call, common
random numbers), the seeds vmapped, the same method ids and seed keys as
``python -m experiments.sweep``, so the same settings give the same history.

Nothing recompiles when only the search ranges or the true theta change. In
:class:`~amppi.spaces.Box` and :class:`~amppi.envs.Task` the ranges are static Python
floats, baked into the compiled run as constants; here they are traced instead: the run
is compiled against a copy of the task whose search space decodes with ``(d,)`` bound
arrays passed as arguments (the same arithmetic as ``Box.decode``), and the compiled
executables are cached per static part (the env's functions, action bounds, sizes,
methods and options). A user's ``Env`` is cached by its functions' identity: build it
once and pass the same object to reuse the compilation.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import sys
import time
import types
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi import envs
from amppi.control import Controller, MPPIInfo, MPPIParams, MPPIState
from amppi.distributions import GammaParams
from amppi.envs.base import Env, Task
from amppi.loop import (
    ChunkedRun,
    EvalConfig,
    RunResult,
    design_size,
    make_chunked_run,
    make_controller,
)
from amppi.optim import registry
from amppi.optim.base import Optimiser

__all__ = ["TuneResult", "TunedController", "TunedPoint", "as_task", "tune"]

OptimiserFactory = Callable[..., Optimiser]
Method = str | tuple[str, OptimiserFactory]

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
_DEFAULT_NUM_INITIAL = 5  # the sweep's --num-initial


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


def _pair(field: str, value: object) -> tuple[float, float]:
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
        raise ValueError(f"{field} must be a (low, high) pair, got {value!r}")
    for part in value:
        if isinstance(part, bool) or not isinstance(part, numbers.Real):
            raise ValueError(f"{field} must be a (low, high) pair of numbers, got {value!r}")
    return float(value[0]), float(value[1])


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
        low, high = _pair(field, pair)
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
            (``P`` pairs), and may give ``theta_names`` (default ``theta0, ...``),
            ``name`` (``"own"``), ``horizon`` (15), ``num_samples`` (100),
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


class _TracedBox(NamedTuple):
    """The search space with its bounds as arrays: ``Box.decode``'s arithmetic, traced."""

    low: Float[Array, " d"]  # log(low) on a log-scaled dimension, as Box scales it
    high: Float[Array, " d"]
    log: tuple[bool, ...]

    @property
    def ndim(self) -> int:
        return len(self.log)

    def decode(self, unit: Float[Array, "... d"]) -> Float[Array, "... d"]:
        scaled = self.low + jnp.clip(unit, 0.0, 1.0) * (self.high - self.low)
        return jnp.where(jnp.array(self.log), jnp.exp(scaled), scaled)


class _Values(NamedTuple):
    """What :func:`tune` passes to the compiled run as arguments instead of constants."""

    low: Float[Array, " d"]
    high: Float[Array, " d"]
    true_theta: Float[Array, " P"]


@dataclass(frozen=True, eq=False)
class _TracedTask(Task):
    """A task whose search space and true theta are traced arrays (built inside a trace)."""

    values: _Values | None = None
    log: tuple[bool, ...] = ()

    @property
    def space(self) -> _TracedBox:  # type: ignore[override]
        return _TracedBox(self.values.low, self.values.high, self.log)


def _values(task: Task) -> _Values:
    """The traced part of ``task``: its space's (scaled) bounds and its true theta."""
    dims = task.space.dims
    scaled = [(math.log(d.low), math.log(d.high)) if d.log else (d.low, d.high) for d in dims]
    low, high = (np.array(column, np.float32) for column in zip(*scaled, strict=True))
    return _Values(low, high, np.asarray(task.true_theta, np.float32))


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


@dataclass(frozen=True)
class _RunSpec:
    """The static part of a tuning run: what a compilation is cached by."""

    task: Task  # placeholders where values are traced (_static_part)
    log: tuple[bool, ...]
    methods: tuple[tuple[str, OptimiserFactory, int], ...]  # name, factory, stream id
    options: tuple[tuple[tuple[str, Any], ...], ...]
    iterations: int
    config: EvalConfig
    num_initial: int
    initial_design: str


class _Progress:
    """A tqdm bar over iterations, fed by the scan's host callback (batched over seeds)."""

    def __init__(self, total: int, label: str, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=label, disable=not enabled, file=sys.stderr)
        self.seen: set[int] = set()

    def __call__(self, t) -> None:
        for index in np.atleast_1d(np.asarray(t)).ravel().tolist():
            if index not in self.seen:
                self.seen.add(index)
                self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


class _Compiled:
    """The jitted ``init`` and ``advance`` of one :class:`_RunSpec`, compiled per shape."""

    def __init__(self, spec: _RunSpec):
        self.spec = spec
        dim = len(spec.log)
        design = design_size(spec.num_initial, spec.initial_design)
        shared = {"num_initial": design} if spec.num_initial > 0 else {}
        self.optimisers = [
            factory(dim, spec.iterations, **{**dict(options), **shared})
            for (_, factory, _), options in zip(spec.methods, spec.options, strict=True)
        ]
        self.design_size = design
        self.progress: _Progress | None = None
        self.executables: dict[tuple, Any] = {}
        self.init = jax.jit(self._init)
        self.advance = jax.jit(self._advance, static_argnames="n")

    def _on_iteration(self, t) -> None:
        if self.progress is not None:
            self.progress(t)

    def chunks(self, values: _Values) -> ChunkedRun:
        spec = self.spec
        task = _TracedTask(
            **{f.name: getattr(spec.task, f.name) for f in dataclasses.fields(Task)}
            | {"true_theta": values.true_theta},
            values=values,
            log=spec.log,
        )
        return make_chunked_run(
            task,
            self.optimisers,
            [i for _, _, i in spec.methods],
            spec.iterations,
            spec.config,
            self._on_iteration,
            spec.num_initial,
            spec.initial_design,
        )

    def _init(self, values: _Values, keys: Array):
        return jax.vmap(self.chunks(values).init)(keys)

    def _advance(self, values: _Values, carry, n: int):
        chunks = self.chunks(values)
        return jax.vmap(lambda c: chunks.advance(c, n))(carry)

    def executable(self, name: str, n: int | None, *args):
        """The compiled ``init`` or ``advance(·, n)`` for these argument shapes (cached)."""
        shapes = [
            (a.shape, str(a.dtype), getattr(a, "weak_type", False)) for a in jax.tree.leaves(args)
        ]
        key = (name, n, jax.tree.structure(args), tuple(shapes))
        if key not in self.executables:
            lowered = self.init.lower(*args) if name == "init" else self.advance.lower(*args, n=n)
            self.executables[key] = lowered.compile()
        return self.executables[key]


@functools.lru_cache(maxsize=16)
def _compiled(spec: _RunSpec) -> _Compiled:
    return _Compiled(spec)


class TunedController(NamedTuple):
    """MPPI for a task with the tuned phi and psi, ready to drive the system.

    Attributes:
        controller: :func:`amppi.loop.make_controller`'s MPPI for the task
            (``init(key)``, ``step(key, cstate, state, params, psi)``).
        params: phi, the tuned ``MPPIParams``: ``()`` temperature and noise std.
        psi: the tuned ``GammaParams``: ``(P,)`` mean and std of theta's Gamma.

    Example:
        >>> tuned = result.controller()
        >>> step = jax.jit(tuned.step)
        >>> cstate = tuned.init(jax.random.key(0))
        >>> action, cstate, info = step(jax.random.key(1), cstate, state)  # action: (A,)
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


@dataclass(frozen=True)
class TunedPoint:
    """The best candidate one method found, over all its seeds and iterations.

    Attributes:
        method: the method's name.
        g: its objective value, the mean over ``n_e`` episodes of the cumulative
            reward (NaN when every evaluation failed).
        g_std: the std of those episode returns.
        seed, iteration: where it was found.
        x: ``(d,)`` the point in the unit cube.
        phi: ``{"temperature", "noise_std"}`` as floats.
        psi: ``{"<theta>_mean", "<theta>_std", ...}`` per uncertain parameter, as floats.

    Example:
        >>> best = result.best["bore-mlp"]
        >>> best.phi["temperature"], best.psi["length_mean"]
    """

    method: str
    g: float
    g_std: float
    seed: int
    iteration: int
    x: np.ndarray
    phi: Mapping[str, float]
    psi: Mapping[str, float]


@dataclass(frozen=True, eq=False)
class TuneResult:
    """What :func:`tune` found: the best (phi, psi) per method, the history, the controller.

    Attributes:
        task: the task tuned (its ranges, true theta and Table 1 sizes).
        methods: the ``methods`` names, in the order of the history's first axis.
        seeds: the ``seeds`` seeds, in the order of its second axis.
        config: the evaluation sizes used (K, T, n_e, n_s; none left ``None``).
        history: a :class:`~amppi.loop.RunResult` of NumPy arrays, ``(methods, seeds,
            iterations, ...)``: ``x`` ``(..., d)`` the unit-cube candidates, ``g`` and
            ``g_std`` the objective and the std of its episode returns,
            ``nonfinite_rollouts`` and ``kept_plan_steps`` MPPI's diagnostics.
        best: method name -> its :class:`TunedPoint`.
        compile_s: seconds spent compiling in this call (0 when cached).
        run_s: seconds spent running the compiled chunks.

    Example:
        >>> result = amppi.tune("pendulum", "random", iterations=10)
        >>> result.history.g.shape   # (methods, seeds, iterations)
        (1, 1, 10)
        >>> dict(result.best["random"].phi)
        {'temperature': ..., 'noise_std': ...}
    """

    task: Task
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    config: EvalConfig
    history: RunResult
    best: Mapping[str, TunedPoint]
    compile_s: float
    run_s: float

    @property
    def best_method(self) -> str:
        """The method whose best g is highest (the first where none is finite)."""
        values = [self.best[m].g for m in self.methods]
        return self.methods[int(np.argmax(np.nan_to_num(values, nan=-np.inf)))]

    def best_so_far(self) -> np.ndarray:
        """``(methods, seeds, iterations)`` the running maximum of finite g (Figure 3's curve);
        ``-inf`` before the first finite value."""
        finite = np.where(np.isfinite(self.history.g), self.history.g, -np.inf)
        return np.maximum.accumulate(finite, axis=-1)

    def controller(
        self,
        method: str | None = None,
        num_samples: int | None = None,
        horizon: int | None = None,
        **options: Any,
    ) -> TunedController:
        """MPPI with ``method``'s best (phi, psi), for :meth:`TunedController.step`.

        Args:
            method: one of :attr:`methods`; ``None`` takes :attr:`best_method`.
            num_samples, horizon: K and T; default those it was tuned with (the tuned
                temperature and noise depend on them).
            **options: further :class:`~amppi.control.MPPIConfig` fields.

        Raises:
            ValueError: an unknown ``method``, or one whose every evaluation failed.

        Example:
            >>> tuned = result.controller("bore-mlp")
            >>> tuned.params.temperature, tuned.psi.mean  # (), (P,)
        """
        method = self.best_method if method is None else method
        if method not in self.best:
            raise ValueError(f"method {method!r} was not tuned; tuned: {', '.join(self.methods)}")
        point = self.best[method]
        if not math.isfinite(point.g):
            raise ValueError(f"method {method!r}: every evaluation failed, nothing to build")
        params, psi = self.task.decode(jnp.asarray(point.x))
        controller = make_controller(
            self.task,
            num_samples or self.config.num_samples,
            horizon or self.config.horizon,
            **options,
        )
        return TunedController(controller, params, psi)

    def summary(self) -> str:
        """One line per method: its best g (and episode std), phi and psi by name."""
        lines = [
            f"{self.task.name}: {len(self.seeds)} seed(s) x {self.history.g.shape[-1]} "
            f"iterations, K={self.config.num_samples}, T={self.config.horizon}, "
            f"n_e={self.config.num_episodes}, n_s={self.config.episode_length}"
        ]
        for method in self.methods:
            point = self.best[method]
            named = ", ".join(f"{k}={v:.4g}" for k, v in {**point.phi, **point.psi}.items())
            lines.append(
                f"  {method:>16}: best g = {point.g:.4g} (std {point.g_std:.3g}; seed "
                f"{point.seed}, iteration {point.iteration}) at {named}"
            )
        return "\n".join(lines)


def _methods(methods: Method | Sequence[Method]) -> tuple[tuple[str, OptimiserFactory, int], ...]:
    """``(name, factory, stream id)`` per method; registry names keep the sweep's ids."""
    if isinstance(methods, str) or (isinstance(methods, tuple) and callable(methods[-1])):
        methods = [methods]
    methods = list(methods)
    if not methods:
        raise ValueError("methods must name at least one optimiser, got none")
    out = []
    for item in methods:
        if isinstance(item, str):
            if item not in registry.NAMES:
                raise ValueError(
                    f"methods: unknown optimiser {item!r}; valid names: {', '.join(registry.NAMES)}"
                    " (or a (name, factory) pair for an optimiser of your own)"
                )
            out.append((item, registry.get(item), registry.NAMES.index(item)))
        elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            name, factory = item
            if not callable(factory):
                raise ValueError(f"methods: the factory of {name!r} is not callable: {factory!r}")
            if name in registry.NAMES:
                raise ValueError(f"methods: {name!r} is a registry name; name your own otherwise")
            out.append((name, factory, zlib.crc32(name.encode()) | 0x40000000))
        else:
            raise ValueError(
                f"methods: each must be a registry name or a (name, factory) pair, got {item!r}"
            )
    names = [name for name, _, _ in out]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"methods: repeated {', '.join(repeated)}")
    return tuple(out)


def _options(
    methods: tuple[tuple[str, OptimiserFactory, int], ...],
    options: Mapping[str, Mapping[str, Any]] | None,
    dim: int,
    iterations: int,
    shared: dict[str, int],
) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """Each method's options as sorted pairs, checked by building it once."""
    options = dict(options or {})
    names = [name for name, _, _ in methods]
    stray = sorted(set(options) - set(names))
    if stray:
        raise ValueError(f"options: {stray[0]!r} is not one of the methods ({', '.join(names)})")
    out = []
    for name, factory, _ in methods:
        given = dict(options.get(name, {}))
        if "num_initial" in given and shared:
            raise ValueError(
                f"options[{name!r}]: num_initial is set by tune's num_initial (the initial "
                "design every method shares); pass num_initial=0 to give methods their own"
            )
        pairs = tuple(sorted(given.items()))
        try:
            hash(pairs)
        except TypeError:
            raise ValueError(
                f"options[{name!r}]: values must be hashable (tuples, not lists), got {given!r}"
            ) from None
        try:
            if name in registry.NAMES:
                registry.make(name, dim, iterations, **given, **shared)
            else:
                factory(dim, iterations, **given, **shared)
        except (TypeError, ValueError) as error:
            raise ValueError(f"options[{name!r}]: {error}") from None
        out.append(pairs)
    return tuple(out)


def tune(
    system: str | Task | Env,
    methods: Method | Sequence[Method] = "bore-mlp",
    *,
    iterations: int = 20,
    seeds: int | Sequence[int] = 1,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    num_samples: int | None = None,
    horizon: int | None = None,
    num_episodes: int | None = None,
    episode_length: int | None = None,
    num_initial: int | None = None,
    initial_design: str = "uniform",
    chunk_iterations: int | None = None,
    progress: bool = True,
    **task_fields: Any,
) -> TuneResult:
    """Tune MPPI's phi = (temperature, noise std) and psi = Gamma(mean, std) of theta.

    Algorithm 3 of the paper: each iteration every method asks a candidate x in
    ``[0, 1]^d``, it is decoded to (phi, psi) and scored by ``g``, the mean over
    ``num_episodes`` closed-loop episodes of ``episode_length`` steps of the cumulative
    reward, MPPI planning with theta_k ~ Gamma(psi) (Eq. 5) and acting on the true
    system; the method is told ``g``. All methods run in lock-step in one compiled
    ``lax.scan``, the seeds vmapped (:func:`amppi.loop.make_chunked_run`).

    Args:
        system: a system name (:data:`amppi.envs.NAMES`), a ``Task``, or a user's
            ``Env`` (then ``task_fields`` give its action bounds, true theta and search
            ranges; see :func:`as_task`).
        methods: a name of :data:`amppi.optim.registry.NAMES`, or several; an entry
            may be a ``(name, factory)`` pair for an optimiser of your own, where
            ``factory(dim, budget, *, num_initial=..., **options) -> Optimiser``
            (:mod:`amppi.optim.base`).
        iterations: n, evaluations per method and seed (the initial design included).
        seeds: a count (seeds ``0 .. seeds-1``) or the seeds themselves; seed ``s``
            runs from ``jax.random.key(s)`` as in the sweep.
        options: method name -> its factory's keyword options
            (:func:`amppi.optim.registry.option_names`), e.g.
            ``{"bore-mlp": {"epochs": 100}}``; values must be hashable.
        num_samples, horizon, num_episodes, episode_length: K, T, n_e and n_s of the
            evaluation; ``None`` takes the task's (Table 1 for ours).
        num_initial: points of the initial design every method of a seed shares
            (:func:`amppi.loop.make_chunked_run`); ``None``: the sweep's 5, or
            ``iterations`` if fewer; ``0``: none, each method starts with its own
            (its factory's ``num_initial``, which ``options`` may then set).
        initial_design: ``"uniform"`` or ``"worst"`` (the paper's Figure 3 start).
        chunk_iterations: iterations per compiled chunk; ``None``: one chunk. Chunks
            bound the time between host returns (two compiled shapes at most).
        progress: show a tqdm bar of iterations on stderr.
        **task_fields: :class:`~amppi.envs.Task` fields (see :func:`as_task`).

    Returns:
        A :class:`TuneResult`: ``best[method]`` the best (phi, psi) by name,
        ``history`` ``(methods, seeds, iterations, ...)`` arrays and
        ``controller(method)`` the tuned MPPI.

    Raises:
        ValueError: naming the field, for a search range with low above high, a theta
            of the wrong length, an ``Env`` whose ``step`` changes the state's shape,
            an unknown method or option, or sizes out of range.

    Example:
        >>> import amppi
        >>> result = amppi.tune(
        ...     "pendulum", ["random", "bore-mlp"], iterations=10, seeds=2,
        ...     num_episodes=2, theta_mean_ranges=[(0.5, 1.6)],
        ... )
        >>> result.history.g.shape
        (2, 2, 10)
        >>> result.best["bore-mlp"].psi["length_mean"]   # the tuned Gamma mean of l
    """
    task = as_task(system, **task_fields)
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1 or a sequence of seeds, got {seeds!r}")
        seed_list = tuple(range(int(seeds)))
    else:
        seed_list = tuple(int(s) for s in seeds)
        if not seed_list or len(set(seed_list)) != len(seed_list):
            raise ValueError(f"seeds must be distinct and at least one, got {seeds!r}")
    sizes = {
        "num_samples": num_samples,
        "horizon": horizon,
        "num_episodes": num_episodes,
        "episode_length": episode_length,
    }
    for field, value in sizes.items():
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 1
        ):
            raise ValueError(f"{field} must be an int >= 1 or None, got {value!r}")
    config = EvalConfig(**{k: getattr(task, k) if v is None else v for k, v in sizes.items()})
    if num_initial is None:
        num_initial = min(_DEFAULT_NUM_INITIAL, iterations)
    design = design_size(num_initial, initial_design)
    if design > iterations:
        raise ValueError(
            f"num_initial: the initial design takes {design} iterations, more than "
            f"iterations={iterations}"
        )
    if chunk_iterations is not None and (
        isinstance(chunk_iterations, bool)
        or not isinstance(chunk_iterations, int)
        or chunk_iterations < 1
    ):
        raise ValueError(f"chunk_iterations must be an int >= 1 or None, got {chunk_iterations!r}")
    chosen = _methods(methods)
    shared = {"num_initial": design} if num_initial > 0 else {}
    log = tuple(d.log for d in task.space.dims)
    spec = _RunSpec(
        task=_static_part(task),
        log=log,
        methods=chosen,
        options=_options(chosen, options, len(log), iterations, shared),
        iterations=iterations,
        config=config,
        num_initial=num_initial,
        initial_design=initial_design,
    )
    compiled = _compiled(spec)
    values = _values(task)
    keys = jnp.stack([jax.random.key(s) for s in seed_list])
    remaining = iterations - compiled.design_size
    step = remaining if chunk_iterations is None else chunk_iterations
    chunk_sizes = [step] * (remaining // step) + [remaining % step] if remaining else []
    chunk_sizes = [n for n in chunk_sizes if n > 0]

    names = tuple(name for name, _, _ in chosen)
    label = f"tune {task.name} ({len(names)} methods x {len(seed_list)} seeds)"
    compiled.progress = _Progress(iterations, label, progress)
    clock = {"compile": 0.0, "run": 0.0}

    def timed(what: str, function: Callable, *args):
        start = time.perf_counter()
        if what == "compile":
            compiled.progress.bar.set_postfix_str("compiling")
        out = function(*args)
        if what == "compile":
            compiled.progress.bar.set_postfix_str("")
        clock[what] += time.perf_counter() - start
        return out

    try:
        init = timed("compile", compiled.executable, "init", None, values, keys)
        carry, design_history = timed("run", init, values, keys)
        parts = [timed("run", jax.device_get, design_history)]
        compiled.progress(np.arange(compiled.design_size))
        for n in chunk_sizes:
            advance = timed("compile", compiled.executable, "advance", n, values, carry)
            carry, chunk = timed("run", advance, values, carry)
            parts.append(timed("run", jax.device_get, chunk))
    finally:
        compiled.progress.close()
        compiled.progress = None
    # (seeds, methods, iterations, ...) -> (methods, seeds, iterations, ...)
    history = RunResult(
        *(np.swapaxes(np.concatenate(leaves, axis=2), 0, 1) for leaves in zip(*parts, strict=True))
    )
    best = {name: _best(task, name, history, seed_list, m) for m, name in enumerate(names)}
    return TuneResult(
        task=task,
        methods=names,
        seeds=seed_list,
        config=config,
        history=history,
        best=types.MappingProxyType(best),
        compile_s=clock["compile"],
        run_s=clock["run"],
    )


def _best(task: Task, name: str, history: RunResult, seeds: tuple[int, ...], m: int) -> TunedPoint:
    """The best finite g of method ``m`` over its seeds and iterations, decoded by name."""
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
        iteration=int(t),
        x=x,
        phi=types.MappingProxyType(phi),
        psi=types.MappingProxyType(psi),
    )
