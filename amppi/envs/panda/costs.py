"""The Panda reacher's two costs (paper section 5.1): ``"ours"`` and STORM's.

Both are functions of the state, the clipped action and ``theta``, the box size, which
enters only the collision term. ``g_s = d_s(theta) - r_s`` is the gap between collision
sphere ``s`` (radius ``r_s``, :mod:`amppi.envs.panda.kinematics`) and the box of size
``theta`` (``d_s`` the exact signed distance of the centre, :func:`box_signed_distance`,
negative inside). ``reward(state, action, theta) = -c``.

``"ours"`` (:class:`OursCost`, the default; our own weights)::

    c = w_goal |p_ee - p_target|
      + w_coll sum_s relu(m - g_s(theta)) / m
      + w_lim sum_j relu(q_low,j + m_q - q_j) + relu(q_j - q_high,j + m_q)
      + w_v |qd|^2 + w_u |u|^2,

margin ``m = 1 cm`` (a sphere touching the box costs ``w_coll`` per step, each further
``m`` of depth another ``w_coll``), joint-limit margin ``m_q = 0.05`` rad;
``w_goal = 100`` per metre, ``w_coll = 100``, ``w_lim = 1000`` per rad, ``w_v = 1``,
``w_u = 0.01``.

``"storm"`` (:class:`StormCost`): the terms and weights of STORM's reacher as first
released (Bhardwaj et al. 2021; NVlabs/storm, ``content/configs/mpc/franka_reacher.yml``;
``docs/panda_reach.md`` names the version), every Gaussian projection the identity::

    c = w_goal |p_ee - p_target|                                   (pose_cost.py)
      + w_coll sum_l min(relu(m - min_{s in l} g_s(theta)), cap) / scale
                                                   (primitive_collision_cost.py)
      + w_bound |relu(x_low' - x) + relu(x - x_high')|_2            (bound_cost.py)
      + w_stop mean_t sum_j relu(|qd_j| - a_stop R_t)^2             (stop_cost.py),

- goal: ``w_goal = 100`` per metre; STORM's orientation term is left out, our target
  being a position only.
- collision: per link ``l`` of links 2-7 (STORM's ``panda_link2`` ... ``panda_hand``;
  our link 7 carries the hand and fingers) the deepest of its spheres: the link costs
  from ``m = 6 cm`` before contact, ``w_coll = 5000`` per 25 cm (``scale``), saturating
  at ``cap = 20 cm``. STORM looks the box's SDF up in a voxel grid; we take the exact SDF.
- bound: the state ``x = (q, qd, u)`` (joint angles, velocities and clipped command)
  inside the band of 10 % of each half-range at the joint ranges, ``+-max_joint_speed``
  and ``+-max_joint_accel``: ``x_low' = x_low + 0.1 (x_high - x_low) / 2`` and likewise
  ``x_high'``; ``w_bound = 100`` per unit of the Euclidean norm of the violations.
- stop: STORM charges, at step ``t`` of its 30-state rollout, the velocity beyond what a
  deceleration ``a_stop`` of 0.5 rad/s^2 removes in the rollout time left, ``R_t``
  (:func:`storm_remaining_times`), ``w_stop = 100``. Our reward does not know a state's
  place in a rollout, so it charges the mean of STORM's cost over its 30 places, a fixed
  function of the velocity.
- STORM's other active terms are left out: null-space posture, manipulability,
  self-collision and the stop cost on accelerations. It has no velocity or action
  penalty; MPPI's own action term remains.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi.envs.panda.kinematics import Chain, Spheres
from amppi.envs.panda.model import NUM_JOINTS, PandaState

__all__ = [
    "COSTS",
    "OURS",
    "STORM",
    "OursCost",
    "StormCost",
    "box_signed_distance",
    "make_cost_terms",
    "panda_cost",
    "storm_remaining_times",
]


def storm_remaining_times(
    horizon: int = 30, base_dt: float = 0.03, base_ratio: float = 0.5, max_dt: float = 0.2
) -> tuple[float, ...]:
    """Rollout time left at each state of a STORM rollout, ``R_t = sum_{i >= t} dt_i``.

    The defaults are STORM's reacher's (``mppi.horizon``, ``model.dt_traj_params``);
    ``storm_kit/mpc/model/urdf_kinematic_model.py`` builds ``base_ratio * horizon`` steps
    of ``base_dt``, then ``linspace(base_dt, max_dt)`` over the rest; its stop cost
    (``stop_cost.py``) allows ``a_stop R_t`` of speed.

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

    Defaults from STORM's ``content/configs/mpc/franka_reacher.yml`` as first released.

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


def box_signed_distance(
    points: Float[Array, " 3 *B"], centre: Float[Array, " 3"], size: Float[Array, " 3"]
) -> Float[Array, " *B"]:
    """Exact signed distance from points to an axis-aligned box (negative inside).

    Coordinate-first and written per coordinate, which is faster under ``vmap`` on a
    CPU than reductions over a trailing axis of length 3 (``docs/panda_reach.md``).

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


#: ``terms(end_effector (3,), sphere gaps (S,), state, action (7,)) -> {name: ()}``.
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
    max_joint_speed: float,
    max_joint_accel: float,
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
    speed, accel = max_joint_speed, max_joint_accel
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


def make_cost_terms(
    cost: OursCost | StormCost,
    target: Array,
    lower: Array,
    upper: Array,
    max_joint_speed: float,
    max_joint_accel: float,
    chain: Chain,
    spheres: Spheres,
) -> CostTerms:
    """The cost's terms as one function of the end effector, sphere gaps, state and action.

    Args:
        cost: :class:`OursCost` or :class:`StormCost`.
        target: ``(3,)`` the end-effector target, metres.
        lower, upper: ``(7,)`` the joint ranges, rad.
        max_joint_speed, max_joint_accel: the velocity and action bounds.
        chain, spheres: the kinematic chain and its collision spheres.

    Returns:
        A :data:`CostTerms`: ``goal``, ``collision``, ``joint_limit``, ``velocity``,
        ``action`` for :class:`OursCost`; ``goal``, ``collision``, ``bound``, ``stop``
        for :class:`StormCost`.

    Raises:
        ValueError: for a :class:`StormCost` whose ``collision_links`` are not links of
            ``chain``.
    """
    if isinstance(cost, OursCost):
        return _ours_terms(cost, target, lower, upper, max_joint_accel)
    return _storm_terms(
        cost, target, lower, upper, max_joint_speed, max_joint_accel, chain, spheres
    )
