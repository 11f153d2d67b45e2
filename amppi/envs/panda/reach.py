"""Franka Panda reaching a fixed target past one box obstacle (paper section 5.1).

After STORM's reacher (Bhardwaj et al. 2021): a fixed start configuration, a fixed
target and a single axis-aligned box whose size ``theta = (x, y, z)`` (full edge
lengths, metres; true ``(0.3, 0.1, 0.6)``) is the uncertain parameter. The box size
enters only the cost: every MPPI rollout plans against its own sampled box.

**Model.** Kinematic joint-space control, as in STORM: the state is the joint
angles and velocities ``(q, qd)`` (7 + 7), the action the joint acceleration
command ``u in [-4, 4]^7`` rad/s^2, integrated semi-implicitly with ``dt = 0.02`` s,

    qd' = clip(qd + dt clip(u, -4, 4), -1, 1),    q' = clip(q + dt qd', q_low, q_high),

and a joint that hits its range stops (``qd' = 0``). The 480-step episode lasts
9.6 s; the T = 150 horizon looks 3 s ahead. The end effector and the collision
spheres come from the JAX forward kinematics of :mod:`amppi.envs.panda.kinematics`
(the gymnasium-robotics Franka, base at the origin). Why kinematic: full MJX
dynamics costs >= 2 ms per batched step on a GPU, far too slow for
K x T x 480 x 10 rollout steps per evaluation and for a >= 125 Hz control rate at
K = 500, T = 30, and a Panda's own controller tracks joint motion, so the robot
is commanded in joint space anyway. Why accelerations rather than velocities:
MPPI's noise is white in time, and white velocity noise averages out within a few
steps, so a velocity-controlled arm barely explores (measured: with T = 30 it
stayed pressed against the box); integrated once more, the same noise makes
coherent sweeps.

**Scene** (world frame, metres). Box centre ``(0.45, 0, 0.3)``: with the true size
it spans ``x in [0.3, 0.6]``, ``y in [-0.05, 0.05]``, ``z in [0, 0.6]``, a wall
standing on the floor across the robot's reach. Start ``q0 = (-0.27, -0.08,
-0.30, -1.84, -0.02, 0.20, 0)`` at rest, end effector at about
``(0.45, -0.30, 0.45)``, hand pointing down; target ``(0.45, 0.30, 0.60)``, past
the wall and level with its top. The straight line between them passes through
the box (at ``z ~ 0.52`` where it crosses the wall), so the hand must rise over
the top edge, its lowest sphere clearing ``z = 0.6``.

**Cost** (``reward(state, action, theta) = -c``). Two presets, chosen
by ``make_task(cost=...)`` / ``envs.make("panda_reach", cost=...)`` (a name of
:data:`COSTS` or a cost dataclass); both are functions of the state, the clipped
action and ``theta``, and ``theta`` enters only through the box of the collision
term. ``g_s = d_s(theta) - r_s`` is the gap between collision sphere ``s`` (radius
``r_s``) and the box of size ``theta`` (``d_s`` the exact signed distance of the
centre, negative inside).

``"ours"`` (:class:`OursCost`, the default; our own weights):

    c = w_goal |p_ee - p_target|
      + w_coll sum_s relu(m - g_s(theta)) / m
      + w_lim sum_j relu(q_low,j + m_q - q_j) + relu(q_j - q_high,j + m_q)
      + w_v |qd|^2 + w_u |u|^2,

margin ``m = 1 cm`` (a sphere touching the box costs ``w_coll`` per
step, each further ``m`` of depth another ``w_coll``), joint-limit margin
``m_q = 0.05`` rad; ``w_goal = 100`` per metre, ``w_coll = 100``, ``w_lim = 1000``
per rad, ``w_v = 1``, ``w_u = 0.01``. Scale: the start is 0.62 m from the target,
so the first steps cost about 62 each. MPPI with K = 128, T = 30 and the true box
comes within 5 cm in about 1 s and scores about -2300 over 250 steps. Table 1's
K = 20, T = 150 (lambda in {0.1, 1}, psi inside Table 1's ranges) scores about
-6000 to -9500 over 480 steps without touching the box (it arrives but hovers 3 to
12 cm off); an underestimated box (mean (0.25, 0.05, 0.5), outside the ranges)
touches the true box for 14 to 38 steps and scores -7900 to -19600; an arm that
stays pressed against the box costs about 55 per step. (The paper's best Panda
episodes sum to about -21000 over 480 steps, with its own weights.)

``"storm"`` (:class:`StormCost`): the terms and weights of STORM's reacher as first
released (NVlabs/storm, commit 183ecac, ``content/configs/mpc/franka_reacher.yml``;
the later commit cf05651 moved the collision threshold to 5 cm, the bound cost to
weight 1000 with a 5 % band and the stop deceleration to 1.5), every Gaussian
projection the identity (``c = 0``) as there:

    c = w_goal |p_ee - p_target|                                   (pose_cost.py)
      + w_coll sum_l min(relu(m - min_{s in l} g_s(theta)), cap) / scale
                                                   (primitive_collision_cost.py)
      + w_bound |relu(x_low' - x) + relu(x - x_high')|_2            (bound_cost.py)
      + w_stop mean_t sum_j relu(|qd_j| - a_stop R_t)^2             (stop_cost.py),

- goal: position weight ``w_goal = 100`` per metre; STORM's orientation term (weight
  10) is left out, our target being a position only.
- collision: per link ``l`` of links 2-7 (STORM's ``panda_link2`` ... ``panda_hand``;
  our link 7 carries the hand and fingers) the deepest of its spheres: the link
  costs from ``m = 6 cm`` before contact, ``w_coll = 5000`` per 25 cm
  (``scale``), so 1200 per link at contact, saturating at ``cap = 20 cm``
  (4000 per link, 14 cm deep). STORM looks the box's SDF up in a 5 cm voxel grid;
  we take the exact SDF.
- bound: the state ``x = (q, qd, u)`` (STORM's position, velocity, acceleration;
  ours the joint angles, velocities and clipped command, where 183ecac stored
  ``u dt``, which cf05651 fixed) inside the band of 10 % of each half-range at the
  joint ranges, ``+-max_joint_speed`` and ``+-max_joint_accel``:
  ``x_low' = x_low + 0.1 (x_high - x_low) / 2`` and likewise ``x_high'``;
  ``w_bound = 100`` per unit of the Euclidean norm of the violations. At 183ecac
  the cost was zeroed only when every element was inside its band and otherwise
  also summed each inside element's squared distance to its nearer band edge (a
  jump of order 1000 at the first violation); we charge the violations alone, as
  ``bound_cost.py`` does since cf05651.
- stop: STORM charges, at step ``t`` of its 30-state rollout, the velocity beyond
  what a deceleration of ``a_stop = 0.5`` rad/s^2 removes in the rollout time left,
  ``R_t = sum_{i >= t} dt_i`` (its ``dt_traj_params``: 15 steps of 30 ms, then 15
  rising linearly to 0.2 s; ``R_t`` from 2.175 s down to 0.2 s), ``w_stop = 100``.
  Our reward does not know a state's place in a rollout (and scores the episode's
  true states as well), so it charges the mean of STORM's cost over its 30
  places, a fixed function of the velocity: zero up to 0.1 rad/s, 1.08 per joint
  at 0.5 rad/s and 12.2 at our 1 rad/s speed limit.
- STORM's other active terms are left out: null-space posture (weight 0.1),
  manipulability (100), self-collision (5000) and the stop cost on accelerations
  (10). It has no velocity or action penalty (``w_v = w_u = 0``); MPPI's own
  action term remains.

Scale under ``"storm"``: the start is 4.1 cm from the box, so it costs 372 per step
(61 goal, 311 collision) until the arm moves off. On the CPU, 2026-12-16 (K = 20,
T = 150, lambda = 0.1, 480 steps, 3 episodes on shared keys): the true box with the
smallest std scores -29200 +- 800 (ours: -7600 +- 80), the largest std of Table 1's
ranges -37700 +- 5900, every episode worse (ours: -7400 +- 900, no separation), and
the underestimated box mean (0.25, 0.05, 0.5) -55900 +- 3400 (ours: -18200 +- 5300).

MPPI's exploration noise is not tuned for the Panda (Table 1); it is fixed to
``sigma_eps = 1`` rad/s^2, a quarter of the acceleration bound: at K = 128,
T = 30 it reached the target in every seed tried for lambda in {0.1, 1}, where
0.5 failed at lambda = 1.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi.envs.base import Env, Task
from amppi.envs.panda.kinematics import (
    Chain,
    Spheres,
    attached_points,
    attachment_matrix,
    chain_from_model,
    franka_model,
    link_poses,
    spheres_for_chain,
)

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

#: The Panda's arm joints: the state's ``qpos`` and ``qvel`` are ``(7,)``, the action ``(7,)``.
NUM_JOINTS = 7


def storm_remaining_times(
    horizon: int = 30, base_dt: float = 0.03, base_ratio: float = 0.5, max_dt: float = 0.2
) -> tuple[float, ...]:
    """Rollout time left at each state of a STORM rollout, ``R_t = sum_{i >= t} dt_i``.

    The defaults are ``franka_reacher.yml``'s at commit 183ecac (``mppi.horizon``,
    ``model.dt_traj_params``); ``storm_kit/mpc/model/urdf_kinematic_model.py`` builds
    ``base_ratio * horizon`` steps of ``base_dt``, then ``linspace(base_dt, max_dt)``
    over the rest; its stop cost (``stop_cost.py``) allows ``a_stop R_t`` of speed.

    Returns:
        ``horizon`` times in seconds, decreasing to the last step's ``dt``.
    """
    flat = int(base_ratio * horizon)
    steps = np.concatenate([np.full(flat, base_dt), np.linspace(base_dt, max_dt, horizon - flat)])
    return tuple(float(t) for t in np.cumsum(steps[::-1])[::-1])


@dataclass(frozen=True)
class OursCost:
    """Our own Panda cost (the module docstring's ``"ours"``).

    Attributes:
        goal_weight: cost per metre of end-effector distance to the target.
        collision_weight: cost per collision margin of sphere penetration.
        collision_margin: distance before contact at which the collision cost starts.
        joint_limit_weight: cost per radian inside the joint-limit margin.
        joint_limit_margin: margin inside each joint range, rad.
        velocity_weight: cost per (rad/s)^2 of joint velocity.
        action_weight: cost per (rad/s^2)^2 of joint acceleration command.
    """

    goal_weight: float = 100.0
    collision_weight: float = 100.0
    collision_margin: float = 0.01
    joint_limit_weight: float = 1000.0
    joint_limit_margin: float = 0.05
    velocity_weight: float = 1.0
    action_weight: float = 0.01

    def __post_init__(self) -> None:
        if not self.collision_margin > 0:
            raise ValueError(f"OursCost.collision_margin must be > 0, got {self.collision_margin}")


@dataclass(frozen=True)
class StormCost:
    """STORM's reacher cost in our kinematic model (the module docstring's ``"storm"``).

    Defaults from NVlabs/storm at commit 183ecac, ``content/configs/mpc/franka_reacher.yml``.

    Attributes:
        goal_weight: ``goal_pose.weight[1]``, cost per metre of end-effector distance.
        collision_weight: ``primitive_collision.weight``.
        collision_threshold: ``primitive_collision.distance_threshold``, metres before
            contact at which a link starts to cost.
        collision_cap: penetration plus threshold at which a link's cost saturates
            (0.2 m in ``primitive_collision_cost.py``).
        collision_scale: the divisor of a link's clipped depth (0.25 m, same file).
        collision_links: the links whose deepest sphere is charged (STORM's
            ``link_objs``; our ``panda0_link7`` carries the hand).
        bound_weight: ``state_bound.weight``, per unit norm of the band violations.
        bound_fraction: ``state_bound.bound_thresh``, the band as a fraction of each
            state element's half-range.
        stop_weight: ``stop_cost.weight``.
        stop_deceleration: ``stop_cost.max_nlimit``, rad/s^2.
        stop_times: STORM's rollout time left at each of its rollout states, seconds
            (:func:`storm_remaining_times`); the stop cost is the mean over them.
    """

    goal_weight: float = 100.0
    collision_weight: float = 5000.0
    collision_threshold: float = 0.06
    collision_cap: float = 0.2
    collision_scale: float = 0.25
    collision_links: tuple[str, ...] = tuple(f"panda0_link{i}" for i in range(2, 8))
    bound_weight: float = 100.0
    bound_fraction: float = 0.1
    stop_weight: float = 100.0
    stop_deceleration: float = 0.5
    stop_times: tuple[float, ...] = storm_remaining_times()

    def __post_init__(self) -> None:
        for field in ("collision_threshold", "collision_cap", "collision_scale"):
            if not getattr(self, field) > 0:
                raise ValueError(f"StormCost.{field} must be > 0, got {getattr(self, field)}")
        if not 0 <= self.bound_fraction < 1:
            raise ValueError(
                f"StormCost.bound_fraction must be in [0, 1), got {self.bound_fraction}"
            )
        if not self.collision_links or not self.stop_times:
            raise ValueError("StormCost.collision_links and stop_times must not be empty")


#: Our cost with its default weights (``cost="ours"``, the default).
OURS = OursCost()
#: STORM's reacher cost with its default weights (``cost="storm"``).
STORM = StormCost()
#: The ``cost=`` names :func:`panda_cost` resolves.
COSTS: dict[str, OursCost | StormCost] = {"ours": OURS, "storm": STORM}


def panda_cost(cost: str | OursCost | StormCost) -> OursCost | StormCost:
    """Resolve a cost option: a name of :data:`COSTS` or a cost dataclass itself.

    Raises:
        ValueError: for an unknown name or another type, naming the value.
    """
    if isinstance(cost, OursCost | StormCost):
        return cost
    if isinstance(cost, str) and cost in COSTS:
        return COSTS[cost]
    raise ValueError(f"unknown Panda cost {cost!r}; valid names: {', '.join(COSTS)}")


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


class PandaState(NamedTuple):
    """The kinematic state: ``qpos`` ``(7,)`` joint angles (rad), ``qvel`` ``(7,)`` (rad/s)."""

    qpos: Float[Array, " 7"]
    qvel: Float[Array, " 7"]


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


def box_signed_distance(
    points: Float[Array, " 3 *B"], centre: Float[Array, " 3"], size: Float[Array, " 3"]
) -> Float[Array, " *B"]:
    """Exact signed distance from points to an axis-aligned box (negative inside).

    Coordinate-first and written per coordinate: under ``vmap`` on a CPU this runs
    about twice as fast as reductions over a trailing axis of length 3.

    Args:
        points: ``(3, ...)`` query points, one coordinate per row.
        centre: ``(3,)`` the box centre.
        size: ``(3,)`` the box's full edge lengths.

    Returns:
        ``(...)`` signed distances.
    """
    x, y, z = (jnp.abs(points[i] - centre[i]) - 0.5 * size[i] for i in range(3))
    outside = jnp.sqrt(
        jnp.maximum(x, 0.0) ** 2 + jnp.maximum(y, 0.0) ** 2 + jnp.maximum(z, 0.0) ** 2
    )
    inside = jnp.minimum(jnp.maximum(jnp.maximum(x, y), z), 0.0)
    return outside + inside


@functools.cache
def _geometry() -> tuple[Chain, Spheres]:
    chain = chain_from_model(franka_model())
    if len(chain.body_names) != NUM_JOINTS:
        raise ValueError(f"expected a {NUM_JOINTS}-joint Panda chain, got {chain.body_names}")
    return chain, spheres_for_chain(chain)


CostTerms = Callable[
    [Float[Array, " 3"], Float[Array, " S"], PandaState, Float[Array, " 7"]], dict[str, Array]
]


def _ours_terms(
    cost: OursCost, target: Array, lower: Array, upper: Array, accel: float
) -> CostTerms:
    """:class:`OursCost`'s terms from the end effector, the sphere gaps, state and action."""

    def terms(ee, gap, state, action):
        margin = cost.joint_limit_margin
        beyond = jnp.maximum(lower + margin - state.qpos, 0.0) + jnp.maximum(
            state.qpos - upper + margin, 0.0
        )
        return {
            "goal": cost.goal_weight * jnp.linalg.norm(ee - target),
            "collision": cost.collision_weight
            * jnp.sum(jnp.maximum(cost.collision_margin - gap, 0.0))
            / cost.collision_margin,
            "joint_limit": cost.joint_limit_weight * jnp.sum(beyond),
            "velocity": cost.velocity_weight * jnp.sum(state.qvel**2),
            "action": cost.action_weight * jnp.sum(jnp.clip(action, -accel, accel) ** 2),
        }

    return terms


def _storm_terms(
    cost: StormCost,
    target: Array,
    lower: Array,
    upper: Array,
    config: PandaReachConfig,
    chain: Chain,
    spheres: Spheres,
) -> CostTerms:
    """:class:`StormCost`'s terms (the module docstring's ``"storm"``)."""
    unknown = [name for name in cost.collision_links if name not in chain.body_names]
    if unknown:
        raise ValueError(
            f"StormCost.collision_links: {unknown} are not links of the chain {chain.body_names}"
        )
    links = [chain.body_names.index(name) for name in cost.collision_links]
    # (L, S): which spheres belong to each charged link
    member = jnp.asarray(np.asarray(spheres.link)[None, :] == np.asarray(links)[:, None])
    speed, accel = config.max_joint_speed, config.max_joint_accel
    low = jnp.concatenate([lower, jnp.full(NUM_JOINTS, -speed), jnp.full(NUM_JOINTS, -accel)])
    high = jnp.concatenate([upper, jnp.full(NUM_JOINTS, speed), jnp.full(NUM_JOINTS, accel)])
    band = cost.bound_fraction * (high - low) / 2.0
    low, high = low + band, high - band
    allowed = cost.stop_deceleration * jnp.asarray(cost.stop_times)  # (R,) rad/s

    def terms(ee, gap, state, action):
        link_gap = jnp.min(jnp.where(member, gap[None, :], jnp.inf), axis=1)  # (L,)
        depth = jnp.clip(cost.collision_threshold - link_gap, 0.0, cost.collision_cap)
        x = jnp.concatenate([state.qpos, state.qvel, jnp.clip(action, -accel, accel)])
        violation = jnp.maximum(low - x, 0.0) + jnp.maximum(x - high, 0.0)
        excess = jnp.maximum(jnp.abs(state.qvel)[:, None] - allowed[None, :], 0.0)  # (7, R)
        return {
            "goal": cost.goal_weight * jnp.linalg.norm(ee - target),
            "collision": cost.collision_weight * jnp.sum(depth) / cost.collision_scale,
            "bound": cost.bound_weight * jnp.sqrt(jnp.sum(violation**2)),
            "stop": cost.stop_weight * jnp.sum(excess**2) / allowed.shape[0],
        }

    return terms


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


def _attached_points(
    chain: Chain, spheres: Spheres
) -> Callable[[Float[Array, " 7"]], tuple[Float[Array, " 3"], Float[Array, "3 S"]]]:
    """``points(qpos) -> (end effector (3,), sphere centres (3, S))`` by forward kinematics."""
    last = len(chain.body_names) - 1
    # The sphere centres, then the end-effector site, as one attachment matrix.
    attachment = attachment_matrix(
        last + 1,
        np.append(spheres.link, last),
        np.concatenate([spheres.centre, chain.site_pos[None]]),
    )

    def points(qpos: Float[Array, " 7"]) -> tuple[Float[Array, " 3"], Float[Array, "3 S"]]:
        world = attached_points(attachment, *link_poses(chain, qpos))
        return world[:, -1], world[:, :-1]

    return points


def make_reach(config: PandaReachConfig = PandaReachConfig()) -> PandaReach:
    """Build the Panda reaching task's pure functions.

    Args:
        config: scene, model and cost settings (``config.cost``: :data:`OURS` or
            :data:`STORM`, see the module docstring).

    Returns:
        A :class:`PandaReach`; its ``env`` has state :class:`PandaState`, action
        ``(7,)`` joint accelerations and theta ``(3,)`` box size.
    """
    chain, spheres = _geometry()
    lower, upper = jnp.asarray(chain.lower), jnp.asarray(chain.upper)
    start = np.asarray(config.start_qpos, float)
    if np.any(start < chain.lower) or np.any(start > chain.upper):
        raise ValueError(
            f"PandaReachConfig.start_qpos {config.start_qpos} is outside the joint ranges"
        )
    target = jnp.asarray(config.target)
    box_centre = jnp.asarray(config.box_centre)
    radius = jnp.asarray(spheres.radius)
    accel = config.max_joint_accel
    points = _attached_points(chain, spheres)
    if isinstance(config.cost, OursCost):
        terms_of = _ours_terms(config.cost, target, lower, upper, accel)
    else:
        terms_of = _storm_terms(config.cost, target, lower, upper, config, chain, spheres)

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
#: ``"paper"`` (the default): Table 1's, every mean in ``[true, true + 0.02]``. Any point
#: of it puts the believed box within 2 cm of the true one, above it, so tuning psi moves
#: g little (about 80 against an evaluation std of about 250 at Table 1's settings).
#:
#: ``"wide"`` (beyond the paper): every mean in ``[0.5, 2] x`` its true dimension,
#: ``x in [0.15, 0.6]``, ``y in [0.05, 0.2]``, ``z in [0.3, 1.2]``, chosen from the
#: scene's geometry so that both ends of each range are wrong in a way that costs. The
#: box is centred at ``(0.45, 0, 0.3)``, so a believed height ``z`` puts its top at
#: ``0.3 + z / 2``: at ``0.5 x`` that is 0.45 m, the start's hand height and below the
#: 0.52 m at which the straight start-target line crosses the true wall, so the plan
#: goes straight through the true box (a collision); at ``2 x`` it is 0.9 m, 0.3 m above
#: the target, a long climb and descent (a detour, or an arm that stays on the start
#: side). A believed width ``y`` at ``0.5 x`` moves each face 2.5 cm inwards, more than
#: the 1 cm collision margin of ``"ours"``, so a hand that clears the believed box can
#: graze the true one; at ``2 x`` the faces stand at ``y = +-0.1``, the hand must stay
#: high over twice the wall's thickness and the target (``y = 0.3``) lies 0.2 m from the
#: believed face. The length ``x`` matters least (the hand crosses near the box's
#: middle, ``x = 0.45``), and its range is scaled the same way, so a tuner must also
#: learn that it matters little. The factors are symmetric in log scale (half / twice),
#: so the true box lies at the same place of each range, a third of the way up; it is
#: not a bound. The std ranges stay Table 1's (5 to 17 % of each true dimension at
#: most): the setting changes where the belief is, not how unsure it may be, and a
#: Gamma with the smallest mean (0.05) and the largest std of its range (0.01) is still
#: unimodal (shape 25). Measured on the CPU, 2026-12-20 (K = 20, T = 30, 240 steps,
#: 6 episodes on shared keys, lambda = 0.1, every std its smallest;
#: ``results/panda_wide/sanity_check.md``): the true box scores g = -2800; a believed
#: height of 0.5 x -15600 (20 steps touching the true box), of 2 x -11300; a width of
#: 0.5 x -4000 (12 steps touching), of 2 x -3100; a length of 0.5 x or 2 x -2900 and
#: -2800. One g of 3 episodes has a std of 70 to 1150 there: the height's ends lie
#: about 10 such stds below the true box.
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
