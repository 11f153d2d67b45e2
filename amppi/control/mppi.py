"""MPPI with per-rollout randomised physics (paper section 2.1, Eqs. 1-2; section 4.1, Eq. 5).

One control step from the observed state ``s_t`` and the plan ``a*`` ``(T, A)``:

1. ``v_k = clip(a* + eps_k, low, high)``, ``eps_k ~ N(0, sigma_eps^2)`` ``(T, A)``,
   ``k = 1..K``; the executed noise is ``v_k - a*``;
2. ``theta_k ~ Gamma(psi)``, one model per rollout (Eq. 5);
3. ``C_k`` by Eq. (1) on the rollout ``s_{t+i+1} = f(s_{t+i}, v_{k,i}, theta_k)``
   (:func:`rollout_cost`);
4. ``w_k`` by Eq. (2) (:func:`mppi_weights`), ``a* <- a* + sum_k w_k (v_k - a*)``.

The plan's first action is applied; the plan is shifted by one step, its last action
repeated. Non-finite rollouts get zero weight; if none is finite the plan is kept
(``MPPIInfo.all_nonfinite``). ``step`` takes the observed true state, so any external
system can be driven by it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from amppi.checks import check_choice, check_int
from amppi.distributions import THETA_SAMPLERS, GammaParams, sample_theta

__all__ = [
    "Controller",
    "Draws",
    "MPPIConfig",
    "MPPIInfo",
    "MPPIParams",
    "MPPIState",
    "check_model",
    "mppi",
    "mppi_weights",
    "rollout_cost",
]

State = Any
Dynamics = Callable[[State, Array, Array], State]
RunningCost = Callable[[State, Array, Array], Array]
TerminalCost = Callable[[State, Array], Array]


@dataclass(frozen=True)
class MPPIConfig:
    """Static settings that fix shapes: closed over at build time, never traced.

    Attributes:
        num_samples: K, rollouts per control step.
        horizon: T, steps per rollout.
        action_low, action_high: ``(A,)`` action bounds, ``low <= high``.
        rollout_sharding: optional sharding of the ``(K, ...)`` rollout arrays along
            K (:func:`amppi.multi_device.shard_rollouts`); ``None``: no constraint.
        theta_sampler: how theta is drawn from ``Gamma(psi)``
            (:func:`~amppi.distributions.sample_theta`): ``"jax"`` or
            ``"marsaglia-tsang"``.

    Raises:
        ValueError: naming the field, for sizes below 1, bounds of different lengths,
            non-finite or with low > high, an unknown ``theta_sampler``.

    Example:
        >>> config = MPPIConfig(100, 15, action_low=[-2.0], action_high=[2.0])  # K, T
        >>> config.action_dim, config.action_low
        (1, (-2.0,))
    """

    num_samples: int
    horizon: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    rollout_sharding: jax.sharding.Sharding | None = None
    theta_sampler: str = "jax"

    def __post_init__(self) -> None:
        for field in ("num_samples", "horizon"):
            check_int(f"MPPIConfig.{field}", getattr(self, field), 1)
        low, high = tuple(self.action_low), tuple(self.action_high)
        if not low or len(low) != len(high):
            raise ValueError(
                f"MPPIConfig.action_low and action_high must be non-empty and of equal length, "
                f"got {low!r} and {high!r}"
            )
        for i, (lo, hi) in enumerate(zip(low, high, strict=True)):
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"MPPIConfig action bounds[{i}] must be finite, got ({lo}, {hi})")
            if lo > hi:
                raise ValueError(
                    f"MPPIConfig.action_low[{i}] = {lo} is greater than action_high[{i}] = {hi}"
                )
        if self.rollout_sharding is not None and not isinstance(
            self.rollout_sharding, jax.sharding.Sharding
        ):
            raise ValueError(
                f"MPPIConfig.rollout_sharding must be a jax.sharding.Sharding or None, "
                f"got {self.rollout_sharding!r}"
            )
        check_choice("MPPIConfig.theta_sampler", self.theta_sampler, THETA_SAMPLERS)
        object.__setattr__(self, "action_low", tuple(float(v) for v in low))
        object.__setattr__(self, "action_high", tuple(float(v) for v in high))

    @property
    def action_dim(self) -> int:
        """A, the number of action dimensions."""
        return len(self.action_low)


class MPPIParams(NamedTuple):
    """Traced hyper-parameters phi: temperature lambda ``()`` and noise std sigma_eps
    ``()`` or ``(A,)``, both > 0; a new phi never recompiles a jitted ``step``.

    Example:
        >>> params = MPPIParams.create(temperature=1.0, noise_std=[0.5, 2.0])
        >>> params.temperature.shape, params.noise_std.shape
        ((), (2,))
    """

    temperature: Float[Array, ""]
    noise_std: Float[Array, "*A"]

    @classmethod
    def create(cls, temperature: float, noise_std: float | Sequence[float]) -> MPPIParams:
        """Validated constructor from concrete values.

        Raises:
            ValueError: naming the field, for a value that is not finite and > 0.
        """
        t = float(temperature)
        if not (math.isfinite(t) and t > 0):
            raise ValueError(f"MPPIParams.temperature must be finite and > 0, got {temperature!r}")
        stds = [float(v) for v in jnp.atleast_1d(jnp.asarray(noise_std, float))]
        for i, s in enumerate(stds):
            if not (math.isfinite(s) and s > 0):
                raise ValueError(f"MPPIParams.noise_std[{i}] must be finite and > 0, got {s!r}")
        return cls(jnp.asarray(t), jnp.asarray(noise_std, float))


class MPPIState(NamedTuple):
    """The nominal plan a*, ``(T, A)``, carried between control steps."""

    nominal: Float[Array, "T A"]


class MPPIInfo(NamedTuple):
    """Diagnostics of one control step: ``costs`` ``(K,)`` C_k (may be non-finite),
    ``weights`` ``(K,)`` (Eq. 2; sum to 1 unless ``all_nonfinite``), ``num_nonfinite``
    ``()`` and ``all_nonfinite`` ``()`` (no finite rollout: the plan was kept)."""

    costs: Float[Array, " K"]
    weights: Float[Array, " K"]
    num_nonfinite: Int[Array, ""]
    all_nonfinite: Bool[Array, ""]


class Draws(NamedTuple):
    """One step's random numbers (steps 1-2 above), a function of the key and psi only:
    ``normals`` ``(K, T, A)`` (the noise is ``sigma_eps * normals``) and ``thetas``
    ``(K, P)``, ``theta_k ~ Gamma(psi)`` (Eq. 5)."""

    normals: Float[Array, "K T A"]
    thetas: Float[Array, "K P"]


class Controller(NamedTuple):
    """An MPPI controller (:func:`mppi`): pure, jittable functions.

    Attributes:
        init: ``init(key) -> MPPIState``, the plan of zero actions clipped into bounds.
        step: ``step(key, cstate, state, params, psi) -> (action (A,), cstate, info)``,
            one control step from the observed ``state``;
            ``= step_with(draw(key, psi), cstate, state, params)``.
        draw: ``draw(key, psi) -> Draws``.
        step_with: ``step_with(draws, cstate, state, params)``, the step from given draws.
    """

    init: Callable[[Array], MPPIState]
    step: Callable[
        [Array, MPPIState, State, MPPIParams, GammaParams],
        tuple[Float[Array, " A"], MPPIState, MPPIInfo],
    ]
    draw: Callable[[Array, GammaParams], Draws]
    step_with: Callable[
        [Draws, MPPIState, State, MPPIParams],
        tuple[Float[Array, " A"], MPPIState, MPPIInfo],
    ]


def mppi_weights(
    costs: Float[Array, " K"],
    nominal: Float[Array, "T A"],
    perturbed: Float[Array, "K T A"],
    params: MPPIParams,
) -> Float[Array, " K"]:
    """Eq. (2): ``w_k ∝ exp(-(C_k + lambda sum_t a*_t · v_{k,t} / sigma^2) / lambda)``.

    Args:
        costs: ``(K,)`` rollout costs C_k.
        nominal: ``(T, A)`` the plan a*.
        perturbed: ``(K, T, A)`` the executed (clipped) sequences v_k.
        params: lambda and sigma_eps (``()`` or ``(A,)``).

    Returns:
        ``(K,)`` weights summing to 1; zero for non-finite costs, all zero if none is.
    """
    inverse_variance = jnp.broadcast_to(1.0 / params.noise_std**2, nominal.shape[-1:])
    action_term = jnp.einsum("ta,kta->k", nominal * inverse_variance, perturbed)
    score = costs + params.temperature * action_term
    finite = jnp.isfinite(score)
    score = jnp.where(finite, score, jnp.inf)
    shifted = jnp.where(finite, score - jnp.min(score), jnp.inf)
    unnormalised = jnp.where(finite, jnp.exp(-shifted / params.temperature), 0.0)
    total = jnp.sum(unnormalised)
    return jnp.where(total > 0, unnormalised / jnp.where(total > 0, total, 1.0), 0.0)


def rollout_cost(
    dynamics: Dynamics,
    running_cost: RunningCost,
    state: State,
    actions: Float[Array, "T A"],
    theta: Array,
    terminal_cost: TerminalCost | None = None,
) -> Float[Array, ""]:
    """Eq. (1): one rollout's cost, each action scored with the state it leads to.

    With ``s_{t+i+1} = dynamics(s_{t+i}, a_i, theta)``,
    ``C = sum_{i=0}^{T-1} running_cost(s_{t+i+1}, a_i, theta) + terminal_cost(s_{t+T}, theta)``:
    Eq. (1)'s ``c`` on ``s_{t+1} .. s_{t+T-1}`` and its ``q`` the running plus the
    terminal cost on ``s_{t+T}``; ``s_t`` is not scored. An action penalty in
    ``running_cost`` (gym's ``-reward(state, action)``) thus charges every action.

    Args:
        dynamics: ``dynamics(state, action, theta) -> next_state``.
        running_cost: ``running_cost(state, action, theta) -> ()``.
        state: the start state ``s_t`` (any pytree the dynamics accept).
        actions: ``(T, A)`` the actions ``a_0 .. a_{T-1}``.
        theta: ``(P,)`` this rollout's model parameters.
        terminal_cost: optional ``terminal_cost(state, theta) -> ()``; ``None`` adds 0.

    Returns:
        ``()`` the cost; non-finite if any term is.
    """

    def one_step(s, a):
        next_state = dynamics(s, a, theta)
        return next_state, running_cost(next_state, a, theta)

    final, costs = jax.lax.scan(one_step, state, actions)
    total = jnp.sum(costs)
    if terminal_cost is not None:
        total = total + terminal_cost(final, theta)
    return total


def _name(function: Callable) -> str:
    return getattr(function, "__qualname__", None) or repr(function)


def _shapes(tree: Any) -> Any:
    """Each leaf's ``(shape, dtype)``, for messages and for comparing states."""
    return jax.tree.map(
        lambda leaf: (tuple(jnp.shape(leaf)), str(getattr(leaf, "dtype", type(leaf).__name__))),
        tree,
    )


def check_model(
    dynamics: Dynamics,
    running_cost: RunningCost,
    terminal_cost: TerminalCost | None,
    state: State,
    action: Any,
    theta: Any,
) -> None:
    """Check the model on shapes (``jax.eval_shape``): ``dynamics`` keeps the state's
    structure, shapes and dtypes; each cost is a scalar.

    Args:
        state, action, theta: a state, an ``(A,)`` action and a ``(P,)`` theta, or their
            ``jax.ShapeDtypeStruct`` leaves.

    Raises:
        TypeError: naming the function and the shapes, for a function that fails on them,
            a ``dynamics`` that changes the state's shapes or a cost not of shape ``()``.
    """
    where = f"state {_shapes(state)}, action {_shapes(action)}, theta {_shapes(theta)}"

    def traced(role: str, function: Callable, *args: Any) -> Any:
        try:
            return jax.eval_shape(function, *args)
        except Exception as error:
            raise TypeError(
                f"mppi: {role} {_name(function)} fails on {where}: {type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else ''}"
            ) from error

    next_state = traced("dynamics", dynamics, state, action, theta)
    given, returned = _shapes(state), _shapes(next_state)
    if jax.tree.structure(state) != jax.tree.structure(next_state) or jax.tree.leaves(
        given
    ) != jax.tree.leaves(returned):
        raise TypeError(
            f"mppi: dynamics {_name(dynamics)} must return a state of the shapes and dtypes "
            f"it is given (the rollout carries it): given {given}, returned {returned}"
        )
    costs = [("running_cost", running_cost, (next_state, action, theta))]
    if terminal_cost is not None:
        costs.append(("terminal_cost", terminal_cost, (next_state, theta)))
    for role, function, args in costs:
        cost = traced(role, function, *args)
        if not isinstance(cost, jax.ShapeDtypeStruct) or cost.shape != ():
            raise TypeError(
                f"mppi: {role} {_name(function)} must return a scalar (shape ()), got "
                f"{_shapes(cost)} on {where}"
            )


def mppi(
    dynamics: Dynamics,
    running_cost: RunningCost,
    config: MPPIConfig,
    terminal_cost: TerminalCost | None = None,
) -> Controller:
    """Build an MPPI controller from a model (module docstring; Eqs. 1, 2 and 5).

    Args:
        dynamics: ``dynamics(state, action, theta) -> next_state``, the rollouts'
            model, ``theta`` ``(P,)`` one draw per rollout.
        running_cost: ``running_cost(state, action, theta) -> ()``, Eq. (1)'s c on the
            state the action leads to (:func:`rollout_cost`).
        config: static sizes and action bounds.
        terminal_cost: optional ``terminal_cost(state, theta) -> ()``, added to Eq. (1)'s
            q on ``s_{t+T}``.

    Returns:
        A :class:`Controller`: ``step(key, cstate, state, params, psi)`` with phi as
        :class:`MPPIParams` and psi as :class:`GammaParams` returns the action ``(A,)``,
        the next controller state and :class:`MPPIInfo`. The first trace of a state's
        shapes runs :func:`check_model` (a ``TypeError`` for a malformed model).
        :func:`amppi.outer_loop.make_controller` builds one from a Task.

    Example (the pendulum, its rod length ``theta = (l,)`` uncertain)::

        from amppi.control import MPPIConfig, MPPIParams, mppi
        from amppi.distributions import GammaParams
        from amppi.envs import make

        env = make("pendulum").env
        config = MPPIConfig(num_samples=100, horizon=15, action_low=[-2.0], action_high=[2.0])
        ctrl = mppi(env.step, lambda s, a, th: -env.reward(s, a, th), config)
        step = jax.jit(ctrl.step)  # new params and psi do not recompile
        params = MPPIParams.create(temperature=1.0, noise_std=2.0)
        psi = GammaParams.create(mean=[1.0], std=[0.05])
        action, cstate, info = step(
            jax.random.key(1), ctrl.init(jax.random.key(0)), jnp.array([jnp.pi, 0.0]), params, psi
        )  # (1,), plan (15, 1), weights (100,)
    """
    low = jnp.asarray(config.action_low)
    high = jnp.asarray(config.action_high)
    num_samples, horizon, action_dim = config.num_samples, config.horizon, config.action_dim

    def cost_of(state: State, actions: Float[Array, "T A"], theta: Array) -> Array:
        return rollout_cost(dynamics, running_cost, state, actions, theta, terminal_cost)

    def split_rollouts(x: Array) -> Array:
        if config.rollout_sharding is None:
            return x
        return jax.lax.with_sharding_constraint(x, config.rollout_sharding)

    def init(key: Array) -> MPPIState:
        del key  # the initial plan is deterministic: zero torque, clipped into bounds
        nominal = jnp.broadcast_to(jnp.clip(0.0, low, high), (horizon, action_dim))
        return MPPIState(nominal=nominal)

    def draw(key: Array, psi: GammaParams) -> Draws:
        noise_key, theta_key = jax.random.split(key)
        normals = jax.random.normal(noise_key, (num_samples, horizon, action_dim), low.dtype)
        thetas = sample_theta(theta_key, psi, num_samples, config.theta_sampler)
        return Draws(normals=normals, thetas=thetas)

    checked: set = set()  # the state structures and shapes already checked

    def check(state: State, action: Array, theta: Array) -> None:
        signature = (jax.tree.structure(state), str(jax.tree.leaves(_shapes(state))))
        if signature not in checked:
            check_model(dynamics, running_cost, terminal_cost, state, action, theta)
            checked.add(signature)

    def step_with(
        draws: Draws, cstate: MPPIState, state: State, params: MPPIParams
    ) -> tuple[Float[Array, " A"], MPPIState, MPPIInfo]:
        nominal = cstate.nominal
        check(state, nominal[0], draws.thetas[0])
        noise = params.noise_std * split_rollouts(draws.normals.astype(nominal.dtype))
        perturbed = jnp.clip(nominal + noise, low, high)
        thetas = split_rollouts(draws.thetas)
        costs = split_rollouts(jax.vmap(cost_of, in_axes=(None, 0, 0))(state, perturbed, thetas))
        weights = mppi_weights(costs, nominal, perturbed, params)
        all_nonfinite = ~jnp.any(weights > 0)
        update = jnp.einsum("k,kta->ta", weights, perturbed - nominal)
        plan = jnp.where(all_nonfinite, nominal, nominal + update)
        action = plan[0]
        shifted = jnp.concatenate([plan[1:], plan[-1:]], axis=0)
        info = MPPIInfo(
            costs=costs,
            weights=weights,
            num_nonfinite=jnp.sum(~jnp.isfinite(costs)).astype(jnp.int32),
            all_nonfinite=all_nonfinite,
        )
        return action, MPPIState(nominal=shifted), info

    def step(
        key: Array, cstate: MPPIState, state: State, params: MPPIParams, psi: GammaParams
    ) -> tuple[Float[Array, " A"], MPPIState, MPPIInfo]:
        return step_with(draw(key, psi), cstate, state, params)

    return Controller(init=init, step=step, draw=draw, step_with=step_with)
