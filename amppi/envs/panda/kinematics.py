"""Forward kinematics of the Franka Panda arm in JAX, read from gymnasium-robotics' MJCF.

The model is the Franka of gymnasium-robotics' kitchen task
(``envs/assets/kitchen_franka/franka_assets/chain.xml``), loaded with
``mujoco.MjModel`` at build time; nothing is downloaded. Its base (``panda0_link0``)
stands at the world origin. :func:`chain_from_model` extracts the seven hinge joints
on the path from the world to the ``end_effector`` site (between the fingertips) as
constant arrays; :func:`link_poses` recomputes MuJoCo's ``mj_kinematics`` for that
path in JAX: for link ``i`` with parent frame ``(p, R)``,

    R_i = R B_i J_i(q_i),    p_i = p + R b_i,

with ``(b_i, B_i)`` the body's offset from its parent and ``J_i`` the rotation by
``q_i - q0_i`` about the joint axis (Rodrigues, ``J = c I + s [a]x + (1 - c) a a^T``).
The fingers stay closed (their slide joints at 0) and are treated as part of link 7.
The chain has seven links, so the loop over it is unrolled at trace time (faster than
a ``lax.scan`` over the links under ``vmap``; ``docs/panda_reach.md``).

Points fixed on the links (the end-effector site, collision-sphere centres) are
mapped to the world by one matrix product with a constant attachment matrix
(:func:`attachment_matrix`, :func:`attached_points`); under ``vmap`` on a CPU that
is several times faster than gathering each point's link pose.

:data:`COLLISION_SPHERES` approximate each link's collision mesh (and the fingers)
by 23 spheres in the link frames, STORM style (Bhardwaj et al. 2021). They were
fitted by k-means on the mesh vertices, each radius the largest distance from its
centre to the vertices assigned to it, rounded up to 5 mm, so they are
conservative (radii 5 to 9.5 cm); a test checks that every collision-mesh vertex
lies inside a sphere of its link.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float

__all__ = [
    "COLLISION_SPHERES",
    "Chain",
    "Spheres",
    "attached_points",
    "attachment_matrix",
    "chain_from_model",
    "franka_model",
    "link_poses",
    "spheres_for_chain",
]

END_EFFECTOR_SITE = "end_effector"

#: Per link: the collision spheres ``(x, y, z, radius)`` in the link frame, metres.
COLLISION_SPHERES: dict[str, tuple[tuple[float, float, float, float], ...]] = {
    "panda0_link1": (
        (-0.002, 0.021, -0.165, 0.085),
        (0.000, -0.114, 0.013, 0.065),
        (0.002, -0.048, 0.035, 0.080),
    ),
    "panda0_link2": (
        (-0.002, 0.035, 0.001, 0.065),
        (-0.001, -0.168, -0.017, 0.080),
        (0.000, 0.019, 0.105, 0.075),
    ),
    "panda0_link3": (
        (0.097, 0.074, 0.015, 0.095),
        (-0.032, -0.017, -0.046, 0.055),
        (-0.016, -0.016, -0.107, 0.080),
    ),
    "panda0_link4": (
        (0.015, -0.015, 0.075, 0.095),
        (-0.098, 0.112, -0.014, 0.080),
        (-0.116, 0.050, -0.015, 0.060),
    ),
    "panda0_link5": (
        (0.000, 0.074, -0.211, 0.080),
        (-0.003, -0.036, -0.243, 0.080),
        (0.001, 0.115, 0.020, 0.060),
        (0.000, 0.016, 0.028, 0.055),
    ),
    "panda0_link6": (
        (-0.023, -0.002, 0.027, 0.075),
        (0.099, 0.066, -0.002, 0.050),
        (0.108, -0.020, -0.002, 0.075),
    ),
    "panda0_link7": (
        (0.062, 0.061, 0.111, 0.065),
        (-0.067, -0.066, 0.132, 0.055),
        (0.000, 0.000, 0.224, 0.050),
        (-0.010, -0.010, 0.082, 0.070),
    ),
}


def franka_model() -> mujoco.MjModel:
    """The gymnasium-robotics Franka (arm, hand and fingers, no scene), base at the origin."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("the Panda model ships with gymnasium-robotics, which is not installed")
    assets = (
        Path(spec.submodule_search_locations[0]) / "envs" / "assets" / "kitchen_franka"
    ) / "franka_assets"
    xml = f"""
    <mujoco model="panda">
      <include file="{assets / "assets.xml"}"/>
      <compiler angle="radian" meshdir="{assets / "meshes"}"/>
      <worldbody><include file="{assets / "chain.xml"}"/></worldbody>
    </mujoco>
    """
    return mujoco.MjModel.from_xml_string(xml)


class Chain(NamedTuple):
    """Constant arrays of a serial chain of ``N`` hinge joints (NumPy, closed over).

    Attributes:
        body_names: names of the ``N`` moving bodies, root first.
        joint_names: names of their hinge joints.
        qpos_index: ``(N,)`` the joints' addresses in the model's ``qpos``.
        offset_pos: ``(N, 3)`` body position in its parent's frame (fixed bodies
            between two joints folded in).
        offset_rot: ``(N, 3, 3)`` body orientation in its parent's frame.
        axis: ``(N, 3)`` joint axis in the body frame (unit).
        qpos0: ``(N,)`` joint reference angles (the rotation is by ``q - qpos0``).
        lower, upper: ``(N,)`` joint ranges.
        site_pos: ``(3,)`` the end-effector site in the last body's frame.
    """

    body_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    qpos_index: np.ndarray
    offset_pos: np.ndarray
    offset_rot: np.ndarray
    axis: np.ndarray
    qpos0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    site_pos: np.ndarray


class Spheres(NamedTuple):
    """``S`` collision spheres attached to chain links (NumPy, closed over).

    Attributes:
        link: ``(S,)`` index into the chain's bodies.
        centre: ``(S, 3)`` centre in the link frame.
        radius: ``(S,)`` radius.
    """

    link: np.ndarray
    centre: np.ndarray
    radius: np.ndarray


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float))
    return mat.reshape(3, 3)


def chain_from_model(model: mujoco.MjModel, site: str = END_EFFECTOR_SITE) -> Chain:
    """Extract the hinge chain from the world to ``site``.

    Bodies without joints on the path are folded into the next body's offset;
    a body with any other joint (or several), or a hinge off the body origin, is
    rejected.

    Args:
        model: a compiled MuJoCo model.
        site: the end-effector site's name.

    Returns:
        The :class:`Chain`.

    Raises:
        ValueError: if a body on the path has a joint other than one hinge at its origin.
    """
    site_id = model.site(site).id
    path = []
    body = int(model.site_bodyid[site_id])
    while body != 0:
        path.append(body)
        body = int(model.body_parentid[body])
    path.reverse()

    names, joints, qadr, pos, rot, axis, qpos0, lower, upper = ([] for _ in range(9))
    fixed_pos, fixed_rot = np.zeros(3), np.eye(3)
    for body in path:
        body_pos = fixed_pos + fixed_rot @ model.body_pos[body]
        body_rot = fixed_rot @ _quat_to_mat(model.body_quat[body])
        num_joints = int(model.body_jntnum[body])
        if num_joints == 0:
            fixed_pos, fixed_rot = body_pos, body_rot
            continue
        joint = int(model.body_jntadr[body])
        if (
            num_joints != 1
            or model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_HINGE
            or np.any(model.jnt_pos[joint])
        ):
            raise ValueError(
                f"body {model.body(body).name!r} must have exactly one hinge joint at its origin"
            )
        fixed_pos, fixed_rot = np.zeros(3), np.eye(3)
        names.append(model.body(body).name)
        joints.append(model.joint(joint).name)
        qadr.append(int(model.jnt_qposadr[joint]))
        pos.append(body_pos)
        rot.append(body_rot)
        axis.append(model.jnt_axis[joint] / np.linalg.norm(model.jnt_axis[joint]))
        qpos0.append(model.qpos0[model.jnt_qposadr[joint]])
        lower.append(model.jnt_range[joint, 0])
        upper.append(model.jnt_range[joint, 1])
    return Chain(
        body_names=tuple(names),
        joint_names=tuple(joints),
        qpos_index=np.array(qadr),
        offset_pos=np.array(pos),
        offset_rot=np.array(rot),
        axis=np.array(axis),
        qpos0=np.array(qpos0),
        lower=np.array(lower),
        upper=np.array(upper),
        site_pos=fixed_pos + fixed_rot @ model.site_pos[site_id],
    )


def spheres_for_chain(
    chain: Chain,
    table: dict[str, tuple[tuple[float, float, float, float], ...]] = COLLISION_SPHERES,
) -> Spheres:
    """Collect a per-link sphere table into :class:`Spheres` indexed by chain link."""
    link, centre, radius = [], [], []
    for name, spheres in table.items():
        index = chain.body_names.index(name)
        for x, y, z, r in spheres:
            link.append(index)
            centre.append((x, y, z))
            radius.append(r)
    return Spheres(link=np.array(link), centre=np.array(centre), radius=np.array(radius))


def link_poses(
    chain: Chain, qpos: Float[Array, " N"]
) -> tuple[Float[Array, "N 3"], Float[Array, "N 3 3"]]:
    """World positions and orientations of the chain's bodies (MuJoCo's ``xpos``, ``xmat``).

    Args:
        chain: the chain's constants.
        qpos: ``(N,)`` joint angles.

    Returns:
        ``(N, 3)`` body origins and ``(N, 3, 3)`` rotation matrices (body to world).
    """
    x, y, z = chain.axis.T
    zero = np.zeros_like(x)
    skew = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(-1, 3, 3)
    outer = chain.axis[:, :, None] * chain.axis[:, None, :]
    # R B (c I + s K + (1 - c) A) = c (R B) + s (R B K) + (1 - c) (R B A), constants folded.
    rot_k = chain.offset_rot @ skew
    rot_a = chain.offset_rot @ outer
    angle = qpos - jnp.asarray(chain.qpos0, qpos.dtype)
    cos, sin = jnp.cos(angle), jnp.sin(angle)
    pos, rot = jnp.zeros(3, qpos.dtype), jnp.eye(3, dtype=qpos.dtype)
    positions, rotations = [], []
    for i in range(len(chain.body_names)):
        local = cos[i] * (chain.offset_rot[i] - rot_a[i]) + sin[i] * rot_k[i] + rot_a[i]
        pos = pos + rot @ chain.offset_pos[i]
        rot = rot @ local
        positions.append(pos)
        rotations.append(rot)
    return jnp.stack(positions), jnp.stack(rotations)


def attachment_matrix(
    num_links: int, link: np.ndarray, local: np.ndarray
) -> Float[np.ndarray, "4*N P"]:
    """The constant matrix that maps link poses to points fixed on the links.

    Point ``k`` sits at ``local[k]`` in the frame of link ``link[k]``; column ``k``
    holds ``(local[k], 1)`` in the four rows of that link, so that
    :func:`attached_points` is a single matrix product for all points.

    Args:
        num_links: N, the chain's number of links.
        link: ``(P,)`` link index of each point.
        local: ``(P, 3)`` point positions in their link frames.

    Returns:
        ``(4 N, P)`` attachment matrix.
    """
    matrix = np.zeros((num_links, 4, len(link)))
    columns = np.arange(len(link))
    matrix[link, :3, columns] = local
    matrix[link, 3, columns] = 1.0
    return matrix.reshape(4 * num_links, len(link))


def attached_points(
    attachment: Float[np.ndarray, "4*N P"],
    positions: Float[Array, "N 3"],
    rotations: Float[Array, "N 3 3"],
) -> Float[Array, "3 P"]:
    """World positions of points fixed on the links, from :func:`link_poses`.

    One product of the ``(3, 4 N)`` stacked link transforms ``[R_i | p_i]`` with
    the :func:`attachment_matrix`: cheaper under ``vmap`` on a CPU than a gather of
    each point's link pose. The result is coordinate-first, ``(3, P)``, so that
    per-coordinate arithmetic on it needs no transpose.

    Args:
        attachment: ``(4 N, P)`` from :func:`attachment_matrix`.
        positions: ``(N, 3)`` link origins.
        rotations: ``(N, 3, 3)`` link orientations.

    Returns:
        ``(3, P)`` world positions, one column per point.
    """
    transforms = jnp.concatenate([rotations, positions[:, :, None]], axis=-1)  # (N, 3, 4)
    stacked = jnp.transpose(transforms, (1, 0, 2)).reshape(3, -1)
    return stacked @ attachment
