"""gymnasium-robotics' FetchReach in MJX, with a scale kappa_d on every joint damping as theta.

The model is gymnasium-robotics' ``fetch/reach.xml`` (15 DoF: three base slides, the
torso lift, head pan/tilt, seven arm hinges, two gripper fingers; no actuators),
loaded from the installed package. As in gymnasium-robotics, the arm is driven
through the mocap body ``robot0:mocap``, welded to ``robot0:gripper_link``: each
control step

1. clips the action to ``[-1, 1]^3`` and moves the mocap to the gripper link's current
   position plus ``0.05 * action`` with orientation ``xquat(gripper_link) + (1, 0, 1, 0)``
   (``_set_action`` / ``mocap_set_action``; MuJoCo normalises the sum);
2. runs ``SUBSTEPS = 20`` physics steps of 2 ms (dt = 0.04 s);
3. pins both fingers at 0 (``block_gripper``) and refreshes the kinematics
   (``_step_callback``'s ``mj_forward``; only positions are read from it).

gymnasium-robotics' fourth action (the gripper) is ignored by FetchReach, so the
action here is the 3-D displacement only.

**Start** (fixed): gymnasium-robotics' ``_env_setup`` and ``_reset_sim``, replicated
with C MuJoCo once in :func:`initial_data`: base slides at (0.4049, 0.48, 0), the
mocap weld's relative pose reset, the mocap sent to the grip site plus
(-0.498, 0.005, -0.231), 10 control steps of 20 substeps, then ``mj_resetData`` with
that ``qpos``/``qvel``/``time`` and ``mj_forward``. The grip site starts at about
(1.3418, 0.7491, 0.5348), within 0.1 mm of the same setup with the XML's contacts.
(gymnasium-robotics 1.4.2 itself cannot build FetchReach with MuJoCo 4: its
``set_joint_qpos`` tests ``jnt_type in (mjtJoint.mjJNT_HINGE, ...)``, which MuJoCo 4's
enums fail.)

**Goal** (fixed): the start grip position plus ``goal_offset``, by default
(0.10, -0.10, 0.10) m, 17 cm away and inside gymnasium-robotics' goal box
(``target_range = 0.15`` per axis about the start).

**Reward** (dense, on the state before the step): ``-|grip - goal|``, the grip site's
distance to the goal in metres.

**theta** = ``(kappa_d,)``, true 1: ``dof_damping`` of every joint (arm 50 with the
forearm roll at 3.5, head tilt and fingers 1000, torso 1e7, base slides 1e11 N s/m)
is multiplied by kappa_d inside the step; MuJoCo derives no constant from damping,
so the edit is exact.

**Contacts are disabled** (:func:`amppi.envs.mjx_common.disable_contacts`). The only
contacts in the task are the base mesh on the floor (4 points); the base rests on
slides damped at 1e11, so they move the grip site by under 0.2 mm over 60 random
steps, while they would make MJX collide a 2362-vertex mesh every substep.

**Against C MuJoCo.** C MuJoCo adds a ``Jdot * qvel`` term to the reference
acceleration of weld constraints; MJX 3.17 does not. With that term removed from
the C pipeline, this system matches ``mj_step`` to float32 round-off (grip site
within 1e-4 m over 50 random steps); with it, the grip sites drift apart by about
1-2 cm over 50 random full-scale steps.

**Implementation** (``impl``, :data:`amppi.envs.mjx_common.IMPLS`): C MuJoCo through a
host callback (``"c"``, :mod:`amppi.envs.c_mujoco`; the default on a CPU), MJX's JAX
pipeline (``"jax"``, the default elsewhere) or MuJoCo Warp (``"warp"``); e.g.
``--system-option fetch_reach.impl=warp``. Under C MuJoCo the state is a
:class:`~amppi.envs.c_mujoco.CState` whose readout holds the gripper link's pose and the
grip site, and the control sets the mocap's pose. C MuJoCo and MuJoCo Warp add the weld's
``Jdot * qvel`` term, so both match ``mj_step`` (C exactly; Warp to 1.1e-4 in qpos over 5
random control steps on the CPU) and differ from MJX-JAX by that term (8.6e-3 in qpos at
damping scale 1; ``benchmarks/RESULTS.md``). ``dof_damping`` is a field Warp batches, and
with contacts disabled Warp needs no contact buffer; the ``fast`` preset's cap of 2 solver
iterations is where C MuJoCo converges anyway, so :func:`amppi.envs.mjx_common.put_model`
switches Warp's iteration-limit warning off.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float

from amppi.envs import c_mujoco, mjx_common
from amppi.envs.base import Env, Task
from amppi.envs.mjx_common import mjx

__all__ = [
    "SOLVER",
    "SOLVERS",
    "SUBSTEPS",
    "FetchReachConfig",
    "initial_data",
    "load_model",
    "make_env",
    "make_host_rollout",
    "make_task",
]

#: Physics steps per control step (gymnasium-robotics' ``n_substeps``).
SUBSTEPS = 20
ACTION_DIM = 3
MAX_DISPLACEMENT = 0.05
GRIPPER_ROTATION = (1.0, 0.0, 1.0, 0.0)
INITIAL_QPOS = {"robot0:slide0": 0.4049, "robot0:slide1": 0.48, "robot0:slide2": 0.0}
GRIPPER_EXTRA_HEIGHT = 0.2
SETUP_STEPS = 10
FINGERS = ("robot0:r_gripper_finger_joint", "robot0:l_gripper_finger_joint")
_XML = ("gymnasium_robotics", "envs/assets/fetch/reach.xml")

SOLVERS = {
    "default": mjx_common.DEFAULT_SOLVER,
    "fast": mjx_common.SolverSettings(iterations=2, ls_iterations=4),
}
"""The solver presets: ``"default"`` is the XML's Newton solver (100 iterations, 50 line-search
steps); ``"fast"`` (:data:`SOLVER`) is the cheapest setting measured to match it.

Chosen by measurement. Cost, the sweep's program (9 methods x 10 seeds x 10
episodes, K = 3, T = 12, batch 3600), one H100, 2026-12-16 (``benchmarks/mjx_solver.py``,
``benchmarks/RESULTS.md``): default 184 s per 200-step iteration (3.54 ms per batched
physics step), 4 / 6 72 s (2.54x), 2 / 4 58 s (3.18x). Closed loop on that run (the same
90 candidates per solver, common random numbers, 30-step episodes): the candidates' mean
returns differ from the default's by 0.0015 on average and 0.019 at most under 2 / 4
(0.0017 / 0.024 under 4 / 6), against an episode std of 0.64. C MuJoCo (float64, random
mocap actions from the fixed start, median of the largest grip-site difference from the
default after 1 / 5 / 15 / 35 control steps): 1 % more damping 1.7e-6 / 4.0e-6 / 8.5e-6 /
2.0e-5 m; 4 / 6 and 2 / 4 exactly 0; 1 / 4 1.1e-6 / 1.2e-3 / 2.0e-3 / 3.8e-3 m and 1 / 2 up
to 6.3e-4 m (a model error over one horizon 100x that of 1 % damping), so 2 / 4 is the
cheapest setting that matches.
"""
#: The preset of :data:`SOLVERS` that :func:`make_task` uses by default.
SOLVER = "fast"


@dataclass(frozen=True)
class FetchReachConfig:
    """Static task settings.

    Attributes:
        goal_offset: the goal minus the start grip position, metres.
    """

    goal_offset: tuple[float, float, float] = (0.10, -0.10, 0.10)


def load_model(solver: str | mjx_common.SolverSettings = SOLVER) -> mujoco.MjModel:
    """``reach.xml`` as MJX runs it: contacts disabled and the mocap weld's pose reset.

    Args:
        solver: a name in :data:`SOLVERS` or explicit settings, set on ``model.opt``.
    """
    model = mjx_common.resolve_solver(solver, SOLVERS).apply(mjx_common.load_model(*_XML))
    mjx_common.disable_contacts(model)
    # gymnasium-robotics' reset_mocap_welds: zero anchor and relative position, quat[0] = 1.
    for eq in np.flatnonzero(model.eq_type == int(mujoco.mjtEq.mjEQ_WELD)):
        model.eq_data[eq, :7] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    return model


def initial_data(model: mujoco.MjModel) -> mujoco.MjData:
    """The fixed start state: gymnasium-robotics' ``_env_setup`` then ``_reset_sim`` (C MuJoCo).

    As there, ``mj_resetData`` leaves the mocap at the origin; every step first moves
    it to the hand.
    """
    data = mujoco.MjData(model)
    for name, value in INITIAL_QPOS.items():
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    offset = np.array([-0.498, 0.005, -0.431 + GRIPPER_EXTRA_HEIGHT])
    data.mocap_pos[0] = data.site_xpos[model.site("robot0:grip").id] + offset
    data.mocap_quat[0] = GRIPPER_ROTATION
    for _ in range(SETUP_STEPS):
        mujoco.mj_step(model, data, nstep=SUBSTEPS)
    time, qpos, qvel = data.time, data.qpos.copy(), data.qvel.copy()
    mujoco.mj_resetData(model, data)
    data.time, data.qpos[:], data.qvel[:] = time, qpos, qvel
    mujoco.mj_forward(model, data)
    return data


def make_env(
    config: FetchReachConfig = FetchReachConfig(),
    solver: str | mjx_common.SolverSettings = SOLVER,
    impl: str | None = None,
    threads: int | None = None,
) -> Env:
    """The FetchReach :class:`Env`; the state is an ``mjx.Data``, theta is ``(1,)``.

    ``solver`` (a name in :data:`SOLVERS` or explicit settings) sets the model's
    constraint solver for every substep; the fixed start state
    (:func:`initial_data`) is computed by C MuJoCo under the same settings. ``impl``
    picks the physics: MJX's ``"jax"`` or ``"warp"`` (module docstring), or C MuJoCo
    (``"c"``, a :class:`~amppi.envs.c_mujoco.CState` state, ``threads`` rollout threads).

    Raises:
        ValueError: for an unknown ``impl``, or ``"warp"`` without warp-lang installed.
    """
    mj_model = load_model(solver)
    mj_data = initial_data(mj_model)
    grip = mj_model.site("robot0:grip").id
    gripper = mj_model.body("robot0:gripper_link").id
    fingers = np.array([mj_model.joint(name).qposadr[0] for name in FINGERS])
    goal = jnp.asarray(mj_data.site_xpos[grip] + np.asarray(config.goal_offset))
    impl = mjx_common.resolve_impl(impl)
    if impl == "c":
        return _make_c_env(mj_model, mj_data, goal, threads)
    model = mjx_common.put_model(mj_model, impl)
    start = mjx_common.put_data(mj_model, mj_data, impl)
    rotation = jnp.asarray(GRIPPER_ROTATION)

    def reset(key: Array, theta: Float[Array, " 1"]) -> mjx.Data:
        del key, theta
        return start

    def step(state: mjx.Data, action: Float[Array, " 3"], theta: Float[Array, " 1"]) -> mjx.Data:
        scaled = model.replace(dof_damping=model.dof_damping * theta[0])
        displacement = MAX_DISPLACEMENT * jnp.clip(action, -1.0, 1.0)
        data = state.replace(
            mocap_pos=(state.xpos[gripper] + displacement)[None],
            mocap_quat=(state.xquat[gripper] + rotation)[None],
        )
        data = mjx_common.substeps(scaled, data, SUBSTEPS)
        data = data.replace(qpos=data.qpos.at[fingers].set(0.0))
        return mjx.kinematics(scaled, data)

    def reward(state: mjx.Data, action: Float[Array, " 3"], theta: Float[Array, " 1"]) -> Array:
        del action, theta
        return -jnp.linalg.norm(state.site_xpos[grip] - goal)

    return Env(reset=reset, step=step, reward=reward)


def _readout(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """``(10,)`` what a step reads: the gripper link's position and orientation, the grip site."""
    gripper = model.body("robot0:gripper_link").id
    grip = model.site("robot0:grip").id
    return np.concatenate([data.xpos[gripper], data.xquat[gripper], data.site_xpos[grip]])


def make_host_rollout(mj_model: mujoco.MjModel, threads: int | None = None) -> c_mujoco.HostRollout:
    """FetchReach's control step on C MuJoCo: ``SUBSTEPS`` steps with the mocap's pose as
    the control, then the fingers pinned and the kinematics read (:func:`_readout`).

    theta scales every joint's damping.
    """
    nominal_damping = mj_model.dof_damping.copy()
    fingers = 1 + np.array([mj_model.joint(name).qposadr[0] for name in FINGERS])
    scratch = mujoco.MjData(mj_model)

    def set_theta(model: mujoco.MjModel, theta: np.ndarray) -> None:
        model.dof_damping[:] = nominal_damping * theta[0]

    def finish(physics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # _step_callback: pin both fingers, then refresh the kinematics that are read
        physics[:, fingers] = 0.0
        readout = np.empty((len(physics), 10))
        for i, row in enumerate(physics):
            mujoco.mj_setState(mj_model, scratch, row, c_mujoco.FULL_PHYSICS)
            mujoco.mj_kinematics(mj_model, scratch)
            readout[i] = _readout(mj_model, scratch)
        return physics, readout

    mocap = mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
    return c_mujoco.HostRollout(mj_model, SUBSTEPS, mocap, set_theta, finish, threads)


def _make_c_env(
    mj_model: mujoco.MjModel, mj_data: mujoco.MjData, goal: Array, threads: int | None
) -> Env:
    """FetchReach on C MuJoCo: the state is a :class:`~amppi.envs.c_mujoco.CState` whose
    readout is :func:`_readout`'s ``(10,)``; the control sets the mocap's pose."""
    host = make_host_rollout(mj_model, threads)
    start_physics = c_mujoco.state_vector(mj_model, mj_data)
    start_readout = _readout(mj_model, mj_data)
    rotation = jnp.asarray(GRIPPER_ROTATION)

    def reset(key: Array, theta: Float[Array, " 1"]) -> c_mujoco.CState:
        del key, theta
        dtype = jnp.zeros(()).dtype
        return c_mujoco.CState(jnp.asarray(start_physics, dtype), jnp.asarray(start_readout, dtype))

    def step(
        state: c_mujoco.CState, action: Float[Array, " 3"], theta: Float[Array, " 1"]
    ) -> c_mujoco.CState:
        displacement = MAX_DISPLACEMENT * jnp.clip(action, -1.0, 1.0)
        pose = jnp.concatenate([state.readout[:3] + displacement, state.readout[3:7] + rotation])
        return host.jax_step(state, pose, theta)

    def reward(
        state: c_mujoco.CState, action: Float[Array, " 3"], theta: Float[Array, " 1"]
    ) -> Array:
        del action, theta
        return -jnp.linalg.norm(state.readout[7:] - goal)

    return Env(reset=reset, step=step, reward=reward)


def make_task(
    solver: str | mjx_common.SolverSettings = SOLVER,
    impl: str | None = None,
    threads: int | None = None,
    **overrides,
) -> Task:
    """FetchReach with Table 1's settings: T = 12, K = 3, n_e = 10 (section 5.4), 200 steps.

    Args:
        solver: the MJX solver setting, a name in :data:`SOLVERS` or explicit settings.
        impl: the physics, ``"jax"`` or ``"warp"`` (MJX) or ``"c"`` (C MuJoCo); ``None``:
            :func:`~amppi.envs.mjx_common.resolve_impl`'s default (C MuJoCo on a CPU).
        threads: ``impl="c"`` only: rollout threads (``None``: the machine's cores).
        overrides: :class:`~amppi.envs.base.Task` fields to replace.
    """
    task = Task(
        name="fetch_reach",
        env=make_env(solver=solver, impl=impl, threads=threads),
        action_low=(-1.0,) * ACTION_DIM,
        action_high=(1.0,) * ACTION_DIM,
        theta_names=("damping_scale",),
        true_theta=(1.0,),
        temperature_range=(0.01, 0.03),
        noise_std_range=(0.001, 0.5),
        theta_mean_ranges=((1.0, 50.0),),
        theta_std_ranges=((0.001, 0.6),),
        horizon=12,
        num_samples=3,
        num_episodes=10,
        episode_length=200,
    )
    return dataclasses.replace(task, **overrides)
