"""The Panda reacher's kinematic state and the geometry of its arm (paper section 5.1).

The state is the joint angles and velocities ``(q, qd)``, ``(7,)`` each
(:class:`PandaState`). The end effector and the collision spheres come from the JAX
forward kinematics of :mod:`amppi.envs.panda.kinematics` (the gymnasium-robotics
Franka, base at the origin); :func:`geometry` reads the chain once and
:func:`point_map` maps a configuration to the world points the cost needs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from jaxtyping import Array, Float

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

__all__ = ["NUM_JOINTS", "PandaState", "geometry", "point_map"]

#: The Panda's arm joints: the state's ``qpos`` and ``qvel`` are ``(7,)``, the action ``(7,)``.
NUM_JOINTS = 7


class PandaState(NamedTuple):
    """The kinematic state: ``qpos`` ``(7,)`` joint angles (rad), ``qvel`` ``(7,)`` (rad/s)."""

    qpos: Float[Array, " 7"]
    qvel: Float[Array, " 7"]


@functools.cache
def geometry() -> tuple[Chain, Spheres]:
    """The Franka's kinematic chain and its collision spheres, read once from the MJCF.

    Raises:
        ValueError: if the chain does not have :data:`NUM_JOINTS` joints.
    """
    chain = chain_from_model(franka_model())
    if len(chain.body_names) != NUM_JOINTS:
        raise ValueError(f"expected a {NUM_JOINTS}-joint Panda chain, got {chain.body_names}")
    return chain, spheres_for_chain(chain)


def point_map(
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
