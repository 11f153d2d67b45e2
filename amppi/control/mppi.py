"""Model predictive path integral control (MPPI) with per-rollout randomised physics.

Paper section 2.1, Eq. (2), and section 4.1, Eq. (5). At every control step MPPI

1. draws ``K`` noise sequences ``eps_k`` of shape ``(T, A)`` with std ``sigma_eps``
   and perturbs the nominal plan, ``v_k = clip(a* + eps_k, low, high)``; the noise is
   then taken as ``eps_k = v_k - a*`` since the system can only execute bounded
   actions;
2. draws one model parameter vector per rollout, ``theta_k ~ Gamma(psi)`` (Eq. 5);
3. rolls the model out, ``s_{t+i+1} = f(s_{t+i}, v_{k,i}, theta_k)`` for
   ``i = 0..T-1``, and scores the states the steps produce, ``s_{t+1} ... s_{t+T}``
   (Eq. (1), see :func:`rollout_cost`):
   ``C_k = sum_{i=0}^{T-1} c(s_{t+i+1}, v_{k,i}, theta_k) + q(s_{t+T}, theta_k)``;
   the observed state ``s_t`` is never scored (no action changes it) and the last
   planned action is judged by the state it leads to, not by its penalty alone;
4. weights the rollouts by Eq. (2),
   ``w_k ∝ exp(-(1/lambda) (C_k + (lambda/sigma^2) sum_t a*_t · v_{k,t}))``,
   and updates ``a* <- a* + sum_k w_k eps_k``.

The first action of the plan goes to the system; the plan is shifted by one step
(the last action repeated) to warm-start the next call. Rollouts with a non-finite
cost get zero weight; if every rollout is non-finite, the previous plan is kept and
``MPPIInfo.all_nonfinite`` says so.

The controller drives any external system: ``step`` takes the observed true state
and returns the action, so a plain Python loop around a foreign simulator can use it.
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
        rollout_sharding: optional sharding of the ``(K, ...)`` rollout arrays
            (noise, theta, costs) along K, e.g. :func:`amppi.multi_device.shard_rollouts`;
            the Eq. (2) normalisation then reduces across devices. ``None``: no
            constraint (one device, or whatever the caller's jit decides).
        theta_sampler: how each rollout's theta is drawn from ``Gamma(psi)``
            (:func:`~amppi.distributions.sample_theta`): ``"jax"`` (``jax.random.gamma``,
            the default every reported run used) or ``"marsaglia-tsang"`` (the same
            distribution exactly, from other random numbers; cheaper on a CPU).

    Raises:
        ValueError: naming the field, for sizes below 1, bounds of different lengths,
            non-finite or with low above high, or an unknown ``theta_sampler``.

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
    """Traced hyper-parameters phi: temperature lambda > 0 and noise std sigma_eps > 0.

    ``temperature`` is ``()``; ``noise_std`` is ``()`` or ``(A,)`` (one std per action
    dimension). Both are traced, so a new phi never recompiles a jitted ``step``.

    Example:
        >>> params = MPPIParams.create(temperature=1.0, noise_std=[0.5, 2.0])
        >>> params.temperature.shape, params.noise_std.shape
        ((), (2,))
    """

    temperature: Float[Array, ""]
    noise_std: Float[Array, "*A"]

    @classmethod
    def create(cls, temperature: float, noise_std: float | Sequence[float]) -> MPPIParams:
        """Validated constructor from concrete values (Python, before any jit).

        Raises:
            ValueError: naming the field, for a temperature or a noise std that is not
                finite and > 0.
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
    """Diagnostics of one control step.

    Attributes:
        costs: ``(K,)`` rollout costs C_k (may be non-finite).
        weights: ``(K,)`` Eq. (2) weights; zero for non-finite costs; sum to 1
            unless ``all_nonfinite``.
        num_nonfinite: ``()`` number of rollouts whose cost is not finite.
        all_nonfinite: ``()`` True when no rollout was finite and the plan was kept.
    """

    costs: Float[Array, " K"]
    weights: Float[Array, " K"]
    num_nonfinite: Int[Array, ""]
    all_nonfinite: Bool[Array, ""]


class Draws(NamedTuple):
    """The random numbers of one control step (steps 1 and 2 of the module docstring).

    They depend on the key and psi only, not on the observed state or the plan, so a
    real-time loop can draw them before the observation arrives
    (:func:`amppi.control.realtime`, ``predraw=True``).

    Attributes:
        normals: ``(K, T, A)`` standard normals; the noise is ``sigma_eps * normals``.
        thetas: ``(K, P)`` the rollouts' model parameters, ``theta_k ~ Gamma(psi)`` (Eq. 5).
    """

    normals: Float[Array, "K T A"]
    thetas: Float[Array, "K P"]


class Controller(NamedTuple):
    """An MPPI controller, built by :func:`mppi`: pure, jittable functions.

    ``step(key, ...)`` is ``step_with(draw(key, psi), ...)``: the same program, split
    where the random numbers end.

    Attributes:
        init: ``init(key) -> MPPIState``, the first plan ``(T, A)`` (zero action,
            clipped into the bounds).
        step: ``step(key, cstate, state, params, psi) -> (action, cstate, info)``: one
            control step from the observed ``state``, the action ``(A,)``, the shifted
            plan and :class:`MPPIInfo`.
        draw: ``draw(key, psi) -> Draws``, the step's random numbers.
        step_with: ``step_with(draws, cstate, state, params) -> (action, cstate, info)``,
            the step from given :class:`Draws`.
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
    """Eq. (2): ``w_k ∝ exp(-(C_k + (lambda/sigma^2) sum_t a*_t · v_{k,t}) / lambda)``.

    Non-finite costs get zero weight. If no cost is finite, every weight is zero.

    Args:
        costs: ``(K,)`` rollout costs.
        nominal: ``(T, A)`` the plan a* the samples were drawn around.
        perturbed: ``(K, T, A)`` the executed (clipped) sequences v_k.
        params: temperature lambda and noise std sigma_eps (scalar or ``(A,)``).

    Returns:
        ``(K,)`` weights.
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
    """Eq. (1): the cost C of one rollout, scored on the states after each step.

    From ``s_t = state`` the model steps ``s_{t+i+1} = dynamics(s_{t+i}, a_i, theta)``
    for ``i = 0..T-1`` and

    ``C = sum_{i=0}^{T-1} running_cost(s_{t+i+1}, a_i, theta) + terminal_cost(s_{t+T}, theta)``.

    Each running cost pairs the state a step produces with the action that produced
    it, so an action penalty inside ``running_cost`` (gym's ``reward(state, action)``
    convention, which the tasks' ``-reward`` follows) still charges every action,
    the last one included, while the state it reaches is scored too. Eq. (1)'s
    ``sum_{i=1}^{T-1} c(s_{t+i}) + q(s_{t+T})`` is this with ``c`` on ``s_{t+1} ..
    s_{t+T-1}`` and ``q = running_cost(s_{t+T}, a_{T-1}) + terminal_cost(s_{t+T})``;
    ``s_t`` is not scored (Eq. (1)'s sum starts at ``i = 1``; no planned action changes
    it). Without a terminal cost (``None``) q is the running cost alone.

    Args:
        dynamics: ``dynamics(state, action, theta) -> next_state``.
        running_cost: ``running_cost(state, action, theta) -> ()``, here evaluated on
            the state *after* ``action`` was taken.
        state: the start state ``s_t`` (any pytree the dynamics accept).
        actions: ``(T, A)`` the action sequence ``a_0 .. a_{T-1}``.
        theta: ``(P,)`` model parameters of this rollout.
        terminal_cost: optional ``terminal_cost(state, theta) -> ()``, added on ``s_{t+T}``.

    Returns:
        ``()`` the rollout cost; non-finite if any term is.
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
    """Trace the model once on shapes (``jax.eval_shape``): ``dynamics`` must return a
    state of the structure, shapes and dtypes it is given (the rollout's scan carries
    it), the costs a scalar.

    Args:
        state: a state, or its ``jax.ShapeDtypeStruct`` leaves.
        action: ``(A,)`` an action (or its shape and dtype).
        theta: ``(P,)`` a model parameter vector (or its shape and dtype).

    Raises:
        TypeError: naming the function and the shapes, for a function that fails on
            these shapes, a ``dynamics`` that changes the state's shapes, or a cost
            that is not of shape ``()``.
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
    """Build an MPPI controller from a model.

    Args:
        dynamics: ``dynamics(state, action, theta) -> next_state``, the model used
            inside the rollouts; ``theta`` is ``(P,)``, one draw per rollout.
        running_cost: ``running_cost(state, action, theta) -> ()``, the instant
            cost c, evaluated on the state ``action`` leads to (``s_{t+1} .. s_{t+T}``,
            Eq. (1); see :func:`rollout_cost`). A gym-style ``-reward(state, action,
            theta)`` keeps its action penalty on every planned action.
        config: static sizes and action bounds.
        terminal_cost: optional ``terminal_cost(state, theta) -> ()``, Eq. (1)'s q,
            added on the last state ``s_{t+T}``; ``None`` adds nothing.

    Returns:
        A :class:`Controller`. ``step(key, cstate, state, params, psi)`` takes the
        PRNG key, the controller state, the observed true system state, phi as
        :class:`MPPIParams` and psi as :class:`GammaParams`; it returns the action
        ``(A,)`` to apply, the next controller state and :class:`MPPIInfo`.

    :func:`amppi.outer_loop.make_controller` builds the same from a :class:`~amppi.envs.Task`.

    The first trace of ``step`` for a state of new shapes checks the model on those
    shapes (:func:`check_model`): a ``dynamics`` that changes the state's shape, or a
    cost that is not a scalar, raises a ``TypeError`` naming the function and the
    shapes instead of failing deep inside the rollout's scan.

    Example (the pendulum's model, its rod length ``theta = (l,)`` uncertain)::

        import jax, jax.numpy as jnp
        from amppi.control import MPPIConfig, MPPIParams, mppi
        from amppi.distributions import GammaParams
        from amppi.envs import make

        env = make("pendulum").env
        config = MPPIConfig(num_samples=100, horizon=15, action_low=[-2.0], action_high=[2.0])
        ctrl = mppi(env.step, lambda s, a, th: -env.reward(s, a, th), config)
        step = jax.jit(ctrl.step)  # compiled once; new params and psi do not recompile
        cstate = ctrl.init(jax.random.key(0))
        params = MPPIParams.create(temperature=1.0, noise_std=2.0)
        psi = GammaParams.create(mean=[1.0], std=[0.05])  # theta_k ~ Gamma (Eq. 5)
        state = jnp.array([jnp.pi, 0.0])  # observed (th, thdot)
        action, cstate, info = step(jax.random.key(1), cstate, state, params, psi)
        action.shape, cstate.nominal.shape, info.weights.shape  # (1,), (15, 1), (100,)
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
