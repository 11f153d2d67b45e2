"""Franka Panda reaching a fixed target past one box obstacle (paper section 5.1).

After STORM's reacher (Bhardwaj et al. 2021): a fixed start configuration, a fixed
target and a single axis-aligned box whose size ``theta = (x, y, z)`` (full edge
lengths, metres; true :data:`TRUE_BOX` ``= (0.3, 0.1, 0.6)``) is the uncertain
parameter. The box size enters only the cost: every MPPI rollout plans against its own
sampled box.

**Model** (:mod:`amppi.envs.panda.model`). Kinematic joint-space control, as in STORM:
the state is the joint angles and velocities ``(q, qd)`` (7 + 7), the action the joint
acceleration command ``u in [-4, 4]^7`` rad/s^2, integrated semi-implicitly with
``dt = 0.02`` s (:func:`joint_step`),

    qd' = clip(qd + dt clip(u, -4, 4), -1, 1),    q' = clip(q + dt qd', q_low, q_high),

and a joint that hits its range stops (``qd' = 0``). The 480-step episode lasts 9.6 s;
the T = 150 horizon looks 3 s ahead. Kinematic control keeps K x T rollout steps cheap,
and accelerations rather than velocities let MPPI's white noise make coherent sweeps
(``docs/panda_reach.md`` says why).

**Scene** (world frame, metres). Box centre ``(0.45, 0, 0.3)``: with the true size it
spans ``x in [0.3, 0.6]``, ``y in [-0.05, 0.05]``, ``z in [0, 0.6]``, a wall standing on
the floor across the robot's reach. Start ``q0 = (-0.27, -0.08, -0.30, -1.84, -0.02,
0.20, 0)`` at rest, end effector at about ``(0.45, -0.30, 0.45)``, hand pointing down;
target ``(0.45, 0.30, 0.60)``, past the wall and level with its top. The straight line
between them passes through the box (at ``z ~ 0.52`` where it crosses the wall), so the
hand must rise over the top edge, its lowest sphere clearing ``z = 0.6``.

**Cost** (:mod:`amppi.envs.panda.costs`), ``reward(state, action, theta) = -c``: two
presets, chosen by ``make_task(cost=...)`` / ``envs.make("panda_reach", cost=...)`` (a
name of :data:`COSTS` or a cost dataclass): ``"ours"`` (the default) and ``"storm"``.

MPPI's exploration noise is not tuned for the Panda (Table 1); it is fixed to
``sigma_eps = 1`` rad/s^2, a quarter of the acceleration bound.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi.envs.base import Env, Task
from amppi.envs.panda.costs import (
    COSTS,
    OURS,
    STORM,
    CostTerms,  # noqa: F401 (importable from here as before the split)
    OursCost,
    StormCost,
    box_signed_distance,
    make_cost_terms,
    panda_cost,
    storm_remaining_times,
)
from amppi.envs.panda.kinematics import Chain, Spheres
from amppi.envs.panda.model import NUM_JOINTS, PandaState, geometry, point_map

__all__ = [
    "COSTS",
    "BoxRanges",
    "NUM_JOINTS",
    "OURS",
    "RANGES",
    "TRUE_BOX",
    "STORM",
    "OursCost",
    "PandaReach",
    "PandaReachConfig",
    "PandaState",
    "StormCost",
    "box_signed_distance",
    "make_env",
    "make_reach",
    "make_task",
    "panda_cost",
    "panda_ranges",
    "storm_remaining_times",
]


@dataclass(frozen=True)
class PandaReachConfig:
    """The scene, the kinematic model and the cost weights (see the module docstring).

    Attributes:
        dt: control period, seconds.
        max_joint_speed: joint velocity bound, rad/s.
        max_joint_accel: joint acceleration bound, rad/s^2 (the action bound).
        start_qpos: ``(7,)`` the fixed start configuration, rad.
        target: ``(3,)`` the end-effector target in the world frame, metres.
        box_centre: ``(3,)`` the obstacle's centre, metres.
        cost: the cost's terms and weights, :data:`OURS` or :data:`STORM` (or another
            :class:`OursCost` / :class:`StormCost`); :func:`panda_cost` resolves a name.
    """

    dt: float = 0.02
    max_joint_speed: float = 1.0
    max_joint_accel: float = 4.0
    start_qpos: tuple[float, ...] = (-0.27, -0.08, -0.30, -1.84, -0.02, 0.20, 0.0)
    target: tuple[float, float, float] = (0.45, 0.30, 0.60)
    box_centre: tuple[float, float, float] = (0.45, 0.0, 0.3)
    cost: OursCost | StormCost = OURS

    def __post_init__(self) -> None:
        if len(self.start_qpos) != NUM_JOINTS:
            raise ValueError(
                f"PandaReachConfig.start_qpos needs {NUM_JOINTS} angles, got {self.start_qpos!r}"
            )
        for field in ("target", "box_centre"):
            if len(getattr(self, field)) != 3:
                raise ValueError(
                    f"PandaReachConfig.{field} must be (x, y, z), got {getattr(self, field)!r}"
                )
        if not isinstance(self.cost, OursCost | StormCost):
            raise ValueError(
                f"PandaReachConfig.cost must be an OursCost or a StormCost (see panda_cost), "
                f"got {self.cost!r}"
            )
        for field in ("dt", "max_joint_speed", "max_joint_accel"):
            if not getattr(self, field) > 0:
                raise ValueError(
                    f"PandaReachConfig.{field} must be > 0, got {getattr(self, field)}"
                )


class PandaReach(NamedTuple):
    """The task's :class:`Env` and the geometry its tests and plots need.

    Attributes:
        env: reset / step / reward.
        end_effector: ``end_effector(state) -> (3,)`` world position of the end effector.
        clearance: ``clearance(state, theta) -> (S,)`` signed distance from each
            collision sphere's surface to the box of size ``theta`` (negative inside).
        cost_terms: ``cost_terms(state, action, theta) -> {name: ()}`` the cost's
            terms (``reward = -`` their sum, in order): ``goal``, ``collision``,
            ``joint_limit``, ``velocity``, ``action`` for :class:`OursCost`; ``goal``,
            ``collision``, ``bound``, ``stop`` for :class:`StormCost`.
        chain: the kinematic chain's constants.
        spheres: the collision spheres' constants.
    """

    env: Env
    end_effector: Callable[[PandaState], Float[Array, " 3"]]
    clearance: Callable[[PandaState, Float[Array, " 3"]], Float[Array, " S"]]
    cost_terms: Callable[[PandaState, Float[Array, " 7"], Float[Array, " 3"]], dict[str, Array]]
    chain: Chain
    spheres: Spheres


def joint_step(
    state: PandaState,
    action: Float[Array, " 7"],
    config: PandaReachConfig,
    lower: Float[Array, " 7"],
    upper: Float[Array, " 7"],
) -> PandaState:
    """One step of the joint-space double integrator (semi-implicit Euler, ``config.dt``).

    The action (joint accelerations) is clipped to ``max_joint_accel``, the velocity to
    ``max_joint_speed`` and the position to the joint range ``[lower, upper]``; a joint
    stopped by its limit loses its velocity.
    """
    accel, speed = config.max_joint_accel, config.max_joint_speed
    qvel = jnp.clip(state.qvel + config.dt * jnp.clip(action, -accel, accel), -speed, speed)
    unclipped = state.qpos + config.dt * qvel
    qpos = jnp.clip(unclipped, lower, upper)
    return PandaState(qpos=qpos, qvel=jnp.where(qpos == unclipped, qvel, 0.0))


def make_reach(config: PandaReachConfig = PandaReachConfig()) -> PandaReach:
    """Build the Panda reaching task's pure functions.

    Args:
        config: scene, model and cost settings (``config.cost``: :data:`OURS` or
            :data:`STORM`, see the module docstring).

    Returns:
        A :class:`PandaReach`; its ``env`` has state :class:`PandaState`, action
        ``(7,)`` joint accelerations and theta ``(3,)`` box size.
    """
    chain, spheres = geometry()
    lower, upper = jnp.asarray(chain.lower), jnp.asarray(chain.upper)
    start = np.asarray(config.start_qpos, float)
    if np.any(start < chain.lower) or np.any(start > chain.upper):
        raise ValueError(
            f"PandaReachConfig.start_qpos {config.start_qpos} is outside the joint ranges"
        )
    target = jnp.asarray(config.target)
    box_centre = jnp.asarray(config.box_centre)
    radius = jnp.asarray(spheres.radius)
    points = point_map(chain, spheres)
    terms_of = make_cost_terms(
        config.cost,
        target,
        lower,
        upper,
        config.max_joint_speed,
        config.max_joint_accel,
        chain,
        spheres,
    )

    def gaps(centres: Float[Array, "3 S"], theta: Float[Array, " 3"]) -> Float[Array, " S"]:
        return box_signed_distance(centres, box_centre, theta) - radius

    def end_effector(state: PandaState) -> Float[Array, " 3"]:
        return points(state.qpos)[0]

    def clearance(state: PandaState, theta: Float[Array, " 3"]) -> Float[Array, " S"]:
        return gaps(points(state.qpos)[1], theta)

    def cost_terms(
        state: PandaState, action: Float[Array, " 7"], theta: Float[Array, " 3"]
    ) -> dict[str, Array]:
        ee, centres = points(state.qpos)
        return terms_of(ee, gaps(centres, theta), state, action)

    def reset(key: Array, theta: Float[Array, " 3"]) -> PandaState:
        del key, theta  # the paper's fixed initial robot position
        return PandaState(qpos=jnp.asarray(start), qvel=jnp.zeros(NUM_JOINTS))

    def step(
        state: PandaState, action: Float[Array, " 7"], theta: Float[Array, " 3"]
    ) -> PandaState:
        del theta  # the box does not move the robot
        return joint_step(state, action, config, lower, upper)

    def reward(
        state: PandaState, action: Float[Array, " 7"], theta: Float[Array, " 3"]
    ) -> Float[Array, ""]:
        first, *rest = cost_terms(state, action, theta).values()
        cost = first
        for term in rest:
            cost = cost + term
        return -cost

    return PandaReach(
        env=Env(reset=reset, step=step, reward=reward),
        end_effector=end_effector,
        clearance=clearance,
        cost_terms=cost_terms,
        chain=chain,
        spheres=spheres,
    )


def make_env(config: PandaReachConfig = PandaReachConfig()) -> Env:
    """The Panda reaching :class:`Env` (see :func:`make_reach`)."""
    return make_reach(config).env


class BoxRanges(NamedTuple):
    """The search ranges of the Gamma belief about the box size, ``psi``.

    Attributes:
        mean: ``(3,)`` ranges of the believed box's mean edge lengths ``(x, y, z)``, metres.
        std: ``(3,)`` ranges of their standard deviations, metres.
    """

    mean: tuple[tuple[float, float], ...]
    std: tuple[tuple[float, float], ...]


#: The true box size ``(x, y, z)``, metres (paper section 5.1).
TRUE_BOX = (0.3, 0.1, 0.6)

#: The ``ranges=`` names :func:`panda_ranges` resolves.
#:
#: ``"paper"`` (the default): Table 1's, every mean in ``[true, true + 0.02]``: any point
#: of it puts the believed box within 2 cm of the true one, above it.
#:
#: ``"wide"`` (beyond the paper): every mean in ``[0.5, 2] x`` its true dimension,
#: ``x in [0.15, 0.6]``, ``y in [0.05, 0.2]``, ``z in [0.3, 1.2]``, chosen from the
#: scene's geometry so that both ends of each range are wrong in a way that costs. A
#: believed height of ``0.5 x`` puts the box's top (``0.3 + z / 2``) at 0.45 m, below the
#: 0.52 m at which the straight start-target line crosses the true wall (a collision);
#: ``2 x`` puts it 0.3 m above the target (a detour). A believed width of ``0.5 x`` moves
#: each face 2.5 cm inwards, more than the 1 cm collision margin of ``"ours"`` (a graze);
#: ``2 x`` makes the hand stay high over twice the wall's thickness. The length ``x``
#: matters least (the hand crosses near the box's middle), and a tuner must learn that.
#: The factors are symmetric in log scale, so the true box lies a third of the way up
#: each range, not at a bound. The std ranges stay Table 1's: the setting changes where
#: the belief is, not how unsure it may be, and a Gamma with the smallest mean (0.05)
#: and the largest std of its range (0.01) is still unimodal (shape 25).
#: ``docs/panda_reach.md`` has how each end of the ranges scores.
RANGES: dict[str, BoxRanges] = {
    "paper": BoxRanges(
        mean=((0.3, 0.32), (0.1, 0.12), (0.6, 0.62)),
        std=((0.001, 0.05), (0.001, 0.01), (0.001, 0.03)),
    ),
    "wide": BoxRanges(
        mean=tuple((0.5 * t, 2.0 * t) for t in TRUE_BOX),
        std=((0.001, 0.05), (0.001, 0.01), (0.001, 0.03)),
    ),
}


def panda_ranges(ranges: str | BoxRanges) -> BoxRanges:
    """Resolve a ranges option: a name of :data:`RANGES` or a :class:`BoxRanges` itself.

    Raises:
        ValueError: for an unknown name or another type, naming the value and the valid
            names.
    """
    if isinstance(ranges, BoxRanges):
        return ranges
    if isinstance(ranges, str) and ranges in RANGES:
        return RANGES[ranges]
    raise ValueError(f"unknown Panda ranges {ranges!r}; valid names: {', '.join(RANGES)}")


def make_task(
    cost: str | OursCost | StormCost = "ours", ranges: str | BoxRanges = "paper", **overrides
) -> Task:
    """Panda with Table 1's settings: T = 150, K = 20, n_e = 10, 480 steps, sigma_eps fixed.

    Args:
        cost: the cost, a name of :data:`COSTS` (``"ours"``, ``"storm"``) or a cost
            dataclass (see the module docstring); ``envs.make("panda_reach", cost=...)``
            passes it here.
        ranges: the search ranges of psi, the belief about the box, a name of
            :data:`RANGES` (``"paper"``: Table 1's; ``"wide"``: means over ``[0.5, 2] x``
            each true dimension, beyond the paper) or a :class:`BoxRanges`;
            ``envs.make("panda_reach", ranges=...)`` and ``--system-option
            panda_reach.ranges=wide`` pass it here.
        overrides: :class:`Task` fields to replace.

    Raises:
        ValueError: for an unknown cost or ranges name.
    """
    config = PandaReachConfig(cost=panda_cost(cost))
    box_ranges = panda_ranges(ranges)
    accel = config.max_joint_accel
    task = Task(
        name="panda_reach",
        env=make_env(config),
        action_low=(-accel,) * NUM_JOINTS,
        action_high=(accel,) * NUM_JOINTS,
        theta_names=("box_x", "box_y", "box_z"),
        true_theta=TRUE_BOX,
        temperature_range=(0.01, 2.0),
        noise_std_range=None,
        theta_mean_ranges=box_ranges.mean,
        theta_std_ranges=box_ranges.std,
        horizon=150,
        num_samples=20,
        num_episodes=10,
        episode_length=480,
        noise_std=1.0,
    )
    return dataclasses.replace(task, **overrides)
