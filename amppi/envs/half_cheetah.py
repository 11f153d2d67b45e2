"""gymnasium's HalfCheetah-v5 in MJX, with a mass scale kappa_m on all bodies as theta.

The model is gymnasium's own ``half_cheetah.xml``, loaded from the installed package
(9 DoF: root x/z slides, root pitch and six leg hinges; 6 motors; Euler integrator,
``timestep = 0.01``). One control step is ``SUBSTEPS = 5`` MJX steps (gymnasium's
``frame_skip``; dt = 0.05 s) with ``ctrl = clip(action, -1, 1)``, as gymnasium's
``do_simulation`` does (MuJoCo clamps ``ctrl`` to ``ctrlrange = [-1, 1]``).

**Reward** (on the state before the step, the :class:`~amppi.envs.base.Env` convention):

    r = forward_reward_weight * qvel[0] - ctrl_cost_weight * |clip(a, -1, 1)|^2,

weights 1.0 and 0.1. ``qvel[0]`` is the velocity of the root x slide, i.e. the
torso's forward speed. gymnasium v5 uses ``(x_after - x_before) / dt`` of the step
instead, which is the mean of ``qvel[0]`` over that step's substeps (semi-implicit
Euler); scoring the speed of the state an action is taken in keeps the state a
plain ``mjx.Data`` and shifts the forward term of an episode return by about one step.

**Reset**: ``qpos = qpos0 + U(-0.1, 0.1)``, ``qvel = 0.1 * N(0, 1)`` per coordinate
(``reset_noise_scale = 0.1``), then ``mjx.forward``, as gymnasium's ``reset_model``.

**theta** = ``(kappa_m,)``, true 1: every body's mass *and* rotational inertia is
multiplied by kappa_m inside the env's step (a traced edit of the ``mjx.Model``, so a
new theta never recompiles and ``vmap`` over theta works). MuJoCo derives constants
from the inertia at ``qpos0`` (``mj_setConst``); MJX's step reads two of them,
``dof_invweight0`` (joint-limit constraint softness) and ``body_invweight0``
(contact softness). With the armature (0.1 on each leg hinge) not scaled they do
not simply scale by 1/kappa_m (the feet's ``dof_invweight0`` moves by up to 1.9x at
kappa_m = 2 against that guess), so :func:`amppi.envs.mjx_common.scale_mass`
recomputes them exactly from a 9 x 9 inverse per control step; ``body_subtreemass``
is scaled too. Unused by MJX here: ``actuator_acc0`` (muscles only) and ``dof_M0``.

**Implementation** (``impl``, :data:`amppi.envs.mjx_common.IMPLS`): C MuJoCo through a
host callback (``"c"``, :mod:`amppi.envs.c_mujoco`; the default on a CPU), MJX's JAX
pipeline (``"jax"``, the default elsewhere) or MuJoCo Warp (``"warp"``); e.g.
``--system-option half_cheetah.impl=warp``. Under C MuJoCo the state is a
:class:`~amppi.envs.c_mujoco.CState` and theta is set on one model copy per world
(``mj_setConst`` recomputing the constants); under MJX it is an ``mjx.Data``. Every edit
theta makes is to a field Warp batches, so ``vmap`` over theta is one Warp launch per
kernel. Warp's contact buffer is shared by all worlds of a batched step and sized for
``warp_worlds`` of them (:data:`CONTACTS_PER_WORLD` each; C MuJoCo counted at most 4
contacts per world over ten 200-step random-action runs); pass the sweep's batch
(``--system-option half_cheetah.warp_worlds=N``) where it exceeds the default.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float

from amppi.envs import c_mujoco, mjx_common
from amppi.envs.base import Env, Task
from amppi.envs.mjx_common import mjx

__all__ = [
    "CONTACTS_PER_WORLD",
    "SOLVER",
    "SOLVERS",
    "SUBSTEPS",
    "WARP_WORLDS",
    "HalfCheetahConfig",
    "load_model",
    "make_env",
    "make_host_rollout",
    "make_task",
]

#: Physics steps per control step (gymnasium's ``frame_skip``).
SUBSTEPS = 5
ACTION_DIM = 6
#: Room per world in MuJoCo Warp's shared contact buffer (impl="warp").
CONTACTS_PER_WORLD = 16
#: Worlds one batched step may simulate under impl="warp" by default: above the paper
#: sweep's batch on the GPU (11 methods x 10 seeds x 10 episodes x (K + 1) = 12,100).
WARP_WORLDS = 16384
_XML = ("gymnasium", "envs/mujoco/assets/half_cheetah.xml")

SOLVERS = {
    "default": mjx_common.DEFAULT_SOLVER,
    "fast": mjx_common.SolverSettings(iterations=4, ls_iterations=4),
}
"""The solver presets: ``"default"`` is the XML's Newton solver (100 iterations, 50 line-search
steps); ``"fast"`` (:data:`SOLVER`) is the cheapest setting measured to match it.

Chosen by measurement. Cost, one H200, one batched ``mjx.step`` at the sweep's
batch 2310: default 9.46 ms, 4 / 6 1.83 ms, 1 / 4 0.60 ms. C MuJoCo (float64, 30
random-action trajectories from gym resets, median of the largest ``qpos`` difference from
the default after 1 / 5 / 15 / 35 control steps): 1 % more mass 1.2e-3 / 3.4e-3 / 1.6e-2 /
1.4e-1; iterations 3-4 with ls 1-6 at most 1e-10; 2 / 4 0 / 1.1e-5 / 3.1e-2 / 1.9e-1 (a
larger model error over one horizon than 1 % mass); 1 / 4 worse. MJX closed loop (CPU,
float32, common random numbers, K = 32, T = 5, 8-step episodes x 6, phi = (0.1, 0.3),
psi = (1, 0.05)): default mean return 2.678 (episode std 0.801); 4 / 6 and 4 / 4 the same
six returns to 1e-4; 3 / 4 and 3 / 6 mean 2.697, one episode off by 0.11; 2 / 4 mean
2.763, largest difference 0.43. With 20-step episodes (Table 1's K and
T, 2 keys x 10 episodes): 11.777 default against 11.732 at 4 / 6 (episode std 4.95).
So 4 / 4: four iterations are needed (three are not identical in MJX, whatever the line
search), and a 4-step line search matches where MJX always pays every line-search step.
Its GPU cost (the sweep's program, 11 methods x 10 seeds x 10 episodes, batch 12100, one
H200, 2026-12-16, ``benchmarks/mjx_solver.py``): 40 s per 200-step iteration (2.50 ms per
batched physics step) against the default's 145 s (9.09 ms), 3.63x; the same candidates'
mean return 14.948 against 14.935 (episode std 7.1, 30-step episodes).
"""
#: The preset of :data:`SOLVERS` that :func:`make_task` uses by default.
SOLVER = "fast"


@dataclass(frozen=True)
class HalfCheetahConfig:
    """gymnasium HalfCheetah-v5 constructor arguments (its defaults)."""

    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 0.1
    reset_noise_scale: float = 0.1


def load_model(solver: str | mjx_common.SolverSettings = SOLVER) -> mujoco.MjModel:
    """gymnasium's ``half_cheetah.xml`` as the C model MJX runs (margins and gaps are 0 already).

    Args:
        solver: a name in :data:`SOLVERS` or explicit settings, set on ``model.opt``.
    """
    settings = mjx_common.resolve_solver(solver, SOLVERS)
    return settings.apply(mjx_common.load_model(*_XML))


def make_env(
    config: HalfCheetahConfig = HalfCheetahConfig(),
    solver: str | mjx_common.SolverSettings = SOLVER,
    impl: str | None = None,
    warp_worlds: int = WARP_WORLDS,
    threads: int | None = None,
) -> Env:
    """The Half-Cheetah :class:`Env`; the state is an ``mjx.Data``, theta is ``(1,)``.

    ``solver`` (a name in :data:`SOLVERS` or explicit settings) sets the model's
    constraint solver, for MPPI's rollouts and the true system alike. ``impl`` picks
    the physics: MJX's ``"jax"`` or ``"warp"``, or C MuJoCo (``"c"``, a
    :class:`~amppi.envs.c_mujoco.CState` state, ``threads`` rollout threads);
    ``warp_worlds`` sizes Warp's shared contact buffer for that many worlds per batched
    step (module docstring).

    Raises:
        ValueError: for an unknown ``impl``, or ``"warp"`` without warp-lang installed.
    """
    mj_model = load_model(solver)
    impl = mjx_common.resolve_impl(impl)
    if impl == "c":
        return _make_c_env(config, mj_model, threads)
    model = mjx_common.put_model(mj_model, impl)
    basis = mjx_common.mass_basis(mj_model)
    blank = mjx_common.make_data(mj_model, impl, warp_worlds, CONTACTS_PER_WORLD)
    noise = config.reset_noise_scale

    def scaled(theta: Float[Array, " 1"]) -> mjx.Model:
        return mjx_common.scale_mass(model, basis, theta[0])

    def reset(key: Array, theta: Float[Array, " 1"]) -> mjx.Data:
        pos_key, vel_key = jax.random.split(key)
        qpos = model.qpos0 + jax.random.uniform(
            pos_key, (model.nq,), minval=-noise, maxval=noise, dtype=model.qpos0.dtype
        )
        qvel = noise * jax.random.normal(vel_key, (model.nv,), dtype=model.qpos0.dtype)
        return mjx.forward(scaled(theta), blank.replace(qpos=qpos, qvel=qvel))

    def step(state: mjx.Data, action: Float[Array, " 6"], theta: Float[Array, " 1"]) -> mjx.Data:
        ctrl = jnp.clip(action, -1.0, 1.0)
        return mjx_common.substeps(scaled(theta), state.replace(ctrl=ctrl), SUBSTEPS)

    def reward(state: mjx.Data, action: Float[Array, " 6"], theta: Float[Array, " 1"]) -> Array:
        del theta
        forward = config.forward_reward_weight * state.qvel[0]
        return forward - config.ctrl_cost_weight * jnp.sum(jnp.clip(action, -1.0, 1.0) ** 2)

    return Env(reset=reset, step=step, reward=reward)


def make_host_rollout(mj_model: mujoco.MjModel, threads: int | None = None) -> c_mujoco.HostRollout:
    """The cheetah's control step on C MuJoCo: ``SUBSTEPS`` steps under ``ctrl``.

    theta scales every body's mass and inertia, then ``mj_setConst`` recomputes the derived
    constants (the fields MJX reads equal :func:`~amppi.envs.mjx_common.scale_mass`'s).
    """
    nominal_mass, nominal_inertia = mj_model.body_mass.copy(), mj_model.body_inertia.copy()
    scratch = mujoco.MjData(mj_model)

    def set_theta(model: mujoco.MjModel, theta: np.ndarray) -> None:
        model.body_mass[:] = nominal_mass * theta[0]
        model.body_inertia[:] = nominal_inertia * theta[0]
        mujoco.mj_setConst(model, scratch)

    return c_mujoco.HostRollout(
        mj_model, SUBSTEPS, mujoco.mjtState.mjSTATE_CTRL, set_theta, threads=threads
    )


def _make_c_env(config: HalfCheetahConfig, mj_model: mujoco.MjModel, threads: int | None) -> Env:
    """The Half-Cheetah on C MuJoCo: the state is a :class:`~amppi.envs.c_mujoco.CState`."""
    host = make_host_rollout(mj_model, threads)
    nq, nv, noise = mj_model.nq, mj_model.nv, config.reset_noise_scale
    qpos0 = jnp.asarray(mj_model.qpos0)
    # FULLPHYSICS: time, qpos, qvel, then what the cheetah lacks (act, history, plugin).
    tail = host.nstate - 1 - nq - nv

    def reset(key: Array, theta: Float[Array, " 1"]) -> c_mujoco.CState:
        del theta
        pos_key, vel_key = jax.random.split(key)
        dtype = jnp.zeros(()).dtype
        qpos = qpos0.astype(dtype) + jax.random.uniform(
            pos_key, (nq,), minval=-noise, maxval=noise, dtype=dtype
        )
        qvel = noise * jax.random.normal(vel_key, (nv,), dtype=dtype)
        physics = jnp.concatenate([jnp.zeros(1, dtype), qpos, qvel, jnp.zeros(tail, dtype)])
        return c_mujoco.CState(physics, jnp.zeros(0, dtype))

    def step(
        state: c_mujoco.CState, action: Float[Array, " 6"], theta: Float[Array, " 1"]
    ) -> c_mujoco.CState:
        return host.jax_step(state, jnp.clip(action, -1.0, 1.0), theta)

    def reward(
        state: c_mujoco.CState, action: Float[Array, " 6"], theta: Float[Array, " 1"]
    ) -> Array:
        del theta
        forward = config.forward_reward_weight * state.physics[1 + nq]
        return forward - config.ctrl_cost_weight * jnp.sum(jnp.clip(action, -1.0, 1.0) ** 2)

    return Env(reset=reset, step=step, reward=reward)


def make_task(
    solver: str | mjx_common.SolverSettings = SOLVER,
    impl: str | None = None,
    warp_worlds: int = WARP_WORLDS,
    threads: int | None = None,
    **overrides,
) -> Task:
    """Half-Cheetah with Table 1's settings: T = 15, K = 10, n_e = 10 (section 5.4), 200 steps.

    Args:
        solver: the MJX solver setting, a name in :data:`SOLVERS` or explicit settings.
        impl: the physics, ``"jax"`` or ``"warp"`` (MJX) or ``"c"`` (C MuJoCo); ``None``:
            :func:`~amppi.envs.mjx_common.resolve_impl`'s default (C MuJoCo on a CPU).
        warp_worlds: ``impl="warp"`` only: the most worlds one batched step simulates.
        threads: ``impl="c"`` only: rollout threads (``None``: the machine's cores).
        overrides: :class:`~amppi.envs.base.Task` fields to replace.
    """
    task = Task(
        name="half_cheetah",
        env=make_env(solver=solver, impl=impl, warp_worlds=warp_worlds, threads=threads),
        action_low=(-1.0,) * ACTION_DIM,
        action_high=(1.0,) * ACTION_DIM,
        theta_names=("mass_scale",),
        true_theta=(1.0,),
        temperature_range=(0.01, 1.0),
        noise_std_range=(0.05, 2.0),
        theta_mean_ranges=((0.2, 2.0),),
        theta_std_ranges=((0.001, 0.1),),
        horizon=15,
        num_samples=10,
        num_episodes=10,
        episode_length=200,
    )
    return dataclasses.replace(task, **overrides)
