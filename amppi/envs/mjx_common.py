"""Helpers shared by the MJX systems: model loading, solver settings, substeps, mass scaling.

The C-side helpers (:func:`load_model`, :func:`disable_contacts`, :class:`SolverSettings`,
:func:`mass_basis`, :func:`put_model`, :func:`make_data`, :func:`put_data`) run once in
Python when a task is built; the JAX-side ones (:func:`substeps`, :func:`scale_mass`) are
pure and run under ``jit``/``vmap`` with a traced scale, so a new ``theta`` never recompiles.

**Implementations** (:data:`IMPLS`). ``"jax"`` is MJX's pure-JAX pipeline. ``"warp"`` is
MuJoCo Warp behind MJX's FFI (``mjx.put_model(..., impl="warp")``, needs ``warp-lang``:
``pip install 'amppi[warp]'``): the same ``mjx.Model``/``mjx.Data`` pytrees and
``mjx.step``, float32 only, with the model fields theta edits (``body_mass``,
``body_inertia``, ``body_subtreemass``, ``body_invweight0``, ``dof_invweight0``,
``dof_damping``) batchable under ``vmap``. Two things differ for a batched step:

* Warp's contact buffer is one array **shared by all the worlds of a batched call**
  (``naconmax`` entries, fixed when the ``mjx.Data`` is made), not one per world. Sized
  for one world, a batch overflows it: Warp prints "broadphase overflow" and drops
  contacts (a 64-world cheetah batch then ends 1.6 away from MJX-JAX in ``qpos``). So
  :func:`make_data` / :func:`put_data` size it as ``worlds x contacts_per_world``, with
  ``worlds`` the most worlds one batched step will simulate (the product of every
  ``vmap`` around the step). It costs on the CPU: a cheetah step at 8 worlds took 38 ms
  with 128 entries, 213 ms with 786,432.
* Warp prints a line from inside the kernel whenever a world's constraint solver stops
  at ``opt.iterations`` (or its line search at ``opt.ls_iterations``). MJX-JAX and C
  MuJoCo stop there silently. The ``"fast"`` presets cap the iterations on purpose, so
  :func:`put_model` switches those two warnings off; the buffer-overflow ones stay on.

Importing this module imports ``mujoco.mjx`` (as :data:`mjx`) without the two lines
MJX prints where warp-lang is not installed ("Failed to import warp: No module named
'warp'" and the same for its vendored ``mujoco_warp``); anything else it prints passes
through.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float, Scalar

from amppi.workarounds import linalg

__all__ = [
    "DEFAULT_SOLVER",
    "IMPLS",
    "SOLVER_TYPES",
    "MassBasis",
    "SolverSettings",
    "check_impl",
    "disable_contacts",
    "installed_file",
    "load_model",
    "make_data",
    "mass_basis",
    "mjx",
    "put_data",
    "put_model",
    "resolve_impl",
    "resolve_solver",
    "scale_mass",
    "solver_options",
    "substeps",
]

#: What ``mujoco.mjx`` prints on import where warp-lang is absent (and nothing else is wrong).
_ABSENT_WARP_LINES = frozenset(
    {
        "Failed to import warp: No module named 'warp'",
        "Failed to import mujoco_warp: No module named 'warp'",
    }
)


def _import_mjx() -> ModuleType:
    """``mujoco.mjx``, without the lines it prints because warp-lang is not installed."""
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        from mujoco import mjx as module  # noqa: PLC0415 (here to catch what it prints)
    for line in printed.getvalue().splitlines():
        if line not in _ABSENT_WARP_LINES:
            print(line)
    return module


#: ``mujoco.mjx``, imported once here without the absent-warp lines (the systems use this).
mjx = _import_mjx()

#: The physics a MuJoCo system may run on: MJX's JAX pipeline, MuJoCo Warp, or C MuJoCo
#: through a host callback (:mod:`amppi.envs.c_mujoco`).
IMPLS = ("jax", "warp", "c")


def _warp_installed() -> bool:
    try:
        import warp  # noqa: F401, PLC0415
    except ImportError:
        return False
    return True


def check_impl(impl: str) -> str:
    """``impl`` itself, if it is one of :data:`IMPLS` and can run here.

    Raises:
        ValueError: for an unknown name, or ``"warp"`` where warp-lang is not installed.
    """
    if impl not in IMPLS:
        raise ValueError(f"impl must be one of {', '.join(IMPLS)}, got {impl!r}")
    if impl == "warp" and not _warp_installed():
        raise ValueError(
            "impl='warp' runs MJX on MuJoCo Warp, which needs the warp-lang package: "
            "pip install 'amppi[warp]'"
        )
    return impl


def resolve_impl(impl: str | None) -> str:
    """``impl`` itself (checked by :func:`check_impl`), or for ``None`` the default of where
    JAX runs: ``"c"`` (C MuJoCo, tens of times cheaper than MJX there) when JAX's default
    backend is the CPU, else ``"jax"``.

    Raises:
        ValueError: as :func:`check_impl`.
    """
    if impl is None:
        return "c" if jax.default_backend() == "cpu" else "jax"
    return check_impl(impl)


def installed_file(package: str, relative_path: str) -> pathlib.Path:
    """The path of a file shipped inside an installed Python package.

    Raises:
        ValueError: if the package is not installed or has no such file.
    """
    spec = importlib.util.find_spec(package)
    if spec is None or spec.origin is None:
        raise ValueError(f"package {package!r} is not installed")
    path = pathlib.Path(spec.origin).parent / relative_path
    if not path.is_file():
        raise ValueError(f"package {package!r} has no file {relative_path!r}")
    return path


def load_model(package: str, relative_path: str) -> mujoco.MjModel:
    """Compile an MJCF file shipped inside an installed Python package.

    ``geom_margin`` and ``geom_gap`` are set to zero: MJX mishandles non-zero
    margins on some geom pairs (found when the MJX systems were written, 2026-12-13).

    Args:
        package: an importable package name, e.g. ``"gymnasium"``.
        relative_path: the XML path inside the package directory.

    Returns:
        A fresh ``mujoco.MjModel`` the caller may modify.
    """
    spec = mujoco.MjSpec.from_file(str(installed_file(package, relative_path)))
    # <compiler settotalmass> is deprecated (MuJoCo warns on every compile); the call it
    # names instead gives the same model (every array equal, checked for the cheetah).
    total_mass = spec.compiler.settotalmass
    spec.compiler.settotalmass = -1.0
    model = spec.compile()
    if total_mass > 0:
        mujoco.mj_setTotalmass(model, total_mass)
        mujoco.mj_setConst(model, mujoco.MjData(model))
    model.geom_margin[:] = 0.0
    model.geom_gap[:] = 0.0
    return model


def disable_contacts(model: mujoco.MjModel) -> None:
    """Switch off collision detection in place.

    Sets ``opt.disableflags |= contact`` (MJX then skips its collision driver) and
    zeroes every ``geom_contype``/``geom_conaffinity``, so that ``mjx.put_model``
    finds no colliding geom pair and skips building convex hulls of mesh geoms
    (seconds of work and a warning per mesh for a model such as the Fetch).
    """
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    model.geom_contype[:] = 0
    model.geom_conaffinity[:] = 0


#: ``SolverSettings.solver`` names and the MuJoCo solvers they select.
SOLVER_TYPES = {"cg": mujoco.mjtSolver.mjSOL_CG, "newton": mujoco.mjtSolver.mjSOL_NEWTON}


@dataclass(frozen=True)
class SolverSettings:
    """The constraint solver's options (``mjOption``) a system sets on its ``MjModel``.

    MJX's solver runs ``while solver_niter < iterations`` (and the cost or gradient
    improves by more than ``tolerance``) a Newton or conjugate-gradient step whose line
    search is a ``lax.scan`` of exactly ``ls_iterations`` steps (finished ones become
    no-ops, so under ``vmap`` every line-search step is paid); a batched while loop
    runs until its slowest element stops. The cost of a batched ``mjx.step`` is about
    ``iterations x ls_iterations`` unless every element converges earlier, which in
    float32 with MuJoCo's ``tolerance = 1e-8`` it rarely does.

    Every field left ``None`` keeps the model's own value, so :data:`DEFAULT_SOLVER`
    is the model as its XML defines it. Set on the C model before ``mjx.put_model``
    (:meth:`apply`), the same options drive C MuJoCo's ``mj_step``, which the parity
    tests compare against.

    Attributes:
        solver: ``"newton"`` or ``"cg"`` (MJX has no PGS).
        iterations: ``opt.iterations``, the most solver iterations per physics step.
        ls_iterations: ``opt.ls_iterations``, line-search steps per solver iteration.
        tolerance: ``opt.tolerance``, the early-exit threshold on improvement and gradient.
    """

    solver: str | None = None
    iterations: int | None = None
    ls_iterations: int | None = None
    tolerance: float | None = None

    def __post_init__(self) -> None:
        if self.solver is not None and self.solver not in SOLVER_TYPES:
            raise ValueError(
                f"solver must be one of {', '.join(SOLVER_TYPES)} or None, got {self.solver!r}"
            )
        for name in ("iterations", "ls_iterations"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be an int >= 1 or None, got {value!r}")
        if self.tolerance is not None and not self.tolerance >= 0:
            raise ValueError(f"tolerance must be >= 0 or None, got {self.tolerance!r}")

    def apply(self, model: mujoco.MjModel) -> mujoco.MjModel:
        """Set the fields that are not ``None`` on ``model.opt`` in place; returns ``model``."""
        if self.solver is not None:
            model.opt.solver = SOLVER_TYPES[self.solver]
        if self.iterations is not None:
            model.opt.iterations = self.iterations
        if self.ls_iterations is not None:
            model.opt.ls_iterations = self.ls_iterations
        if self.tolerance is not None:
            model.opt.tolerance = self.tolerance
        return model


#: No field set: the model's own solver options (its XML's).
DEFAULT_SOLVER = SolverSettings()
"""The model's own solver options (for gymnasium's cheetah and Fetch: Newton, 100 / 50)."""


def solver_options(model: mujoco.MjModel) -> dict:
    """The solver options :class:`SolverSettings` sets, as ``model`` has them (for manifests)."""
    names = {int(v): k for k, v in SOLVER_TYPES.items()}
    opt = model.opt
    return {
        "solver": names.get(int(opt.solver), str(int(opt.solver))),
        "iterations": int(opt.iterations),
        "ls_iterations": int(opt.ls_iterations),
        "tolerance": float(opt.tolerance),
    }


def resolve_solver(
    solver: str | SolverSettings, presets: Mapping[str, SolverSettings]
) -> SolverSettings:
    """``solver`` itself, or the preset it names (e.g. ``"default"``, ``"fast"``).

    Raises:
        ValueError: for a name that is not among ``presets``.
    """
    if isinstance(solver, SolverSettings):
        return solver
    if solver not in presets:
        raise ValueError(
            f"unknown solver setting {solver!r}; valid names: {', '.join(presets)} "
            "(or pass a SolverSettings)"
        )
    return presets[solver]


def put_model(model: mujoco.MjModel, impl: str = "jax") -> mjx.Model:
    """``mjx.put_model`` under ``impl`` (:data:`IMPLS`).

    For ``"warp"``, the solver's iteration-limit warnings are switched off (module
    docstring); the buffer-overflow warnings stay on.
    """
    device_model = mjx.put_model(model, impl=check_impl(impl))
    if impl == "warp":
        from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType  # noqa: PLC0415

        quiet = ~(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS) & OverflowType.ALL
        option = device_model.opt
        warn = int(option._impl.warn_overflow) & int(quiet)
        device_model = device_model.replace(
            opt=option.replace(_impl=option._impl.replace(warn_overflow=warn))
        )
    return device_model


def _warp_sizes(model: mujoco.MjModel, worlds: int, contacts_per_world: int) -> dict:
    """``naconmax`` for a batch of ``worlds`` (none where contacts are disabled)."""
    if not isinstance(worlds, int) or worlds < 1:
        raise ValueError(f"worlds must be an int >= 1, got {worlds!r}")
    contacts_off = model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return {"naconmax": 0 if contacts_off else worlds * contacts_per_world}


def make_data(
    model: mujoco.MjModel, impl: str = "jax", worlds: int = 1, contacts_per_world: int = 16
) -> mjx.Data:
    """``mjx.make_data`` under ``impl``; for ``"warp"``, with room for a batch of ``worlds``.

    Args:
        model: the C model (MuJoCo Warp builds its data from it, not from an ``mjx.Model``).
        impl: one of :data:`IMPLS`.
        worlds: ``"warp"`` only: the most worlds one batched step will simulate; the
            shared contact buffer holds ``worlds * contacts_per_world`` contacts.
        contacts_per_world: ``"warp"`` only: contacts (and broad-phase pairs) per world.
    """
    if check_impl(impl) == "jax":
        return mjx.make_data(mjx.put_model(model, impl="jax"))
    return mjx.make_data(model, impl="warp", **_warp_sizes(model, worlds, contacts_per_world))


def put_data(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    impl: str = "jax",
    worlds: int = 1,
    contacts_per_world: int = 16,
) -> mjx.Data:
    """``mjx.put_data`` under ``impl``, its arrays as ``mjx.step`` returns them.

    For ``"jax"``, integer arrays are cast to JAX's default integer type: C MuJoCo
    stores contact geom ids as int32; with x64 enabled ``mjx.step`` returns them as
    int64, which a ``lax.scan`` carry would reject. For ``"warp"`` (float32 always),
    ``worlds`` and ``contacts_per_world`` size the contact buffer as in :func:`make_data`.
    """
    if check_impl(impl) == "warp":
        sizes = _warp_sizes(model, worlds, contacts_per_world)
        return mjx.put_data(model, data, impl="warp", **sizes)
    device_data = mjx.put_data(model, data, impl="jax")
    integer = jnp.asarray(0).dtype
    return jax.tree.map(
        lambda x: x.astype(integer) if jnp.issubdtype(x.dtype, jnp.integer) else x, device_data
    )


def substeps(model: mjx.Model, data: mjx.Data, num: int) -> mjx.Data:
    """``num`` physics steps of ``model.opt.timestep`` each (a control step's frame skip)."""
    return jax.lax.fori_loop(0, num, lambda _, d: mjx.step(model, d), data)


class MassBasis(NamedTuple):
    """What the inertia-derived constants of a model are computed from, at ``qpos0``.

    ``mj_setConst`` computes ``dof_invweight0`` and ``body_invweight0`` from the
    joint-space inertia ``M`` at ``qpos0``. When every body's mass and inertia is
    scaled by ``k``, ``M(k) = k * rigid + diag(armature)`` and the body Jacobians
    (at the body centres of mass, which mass scaling does not move) stay fixed, so
    the constants are recomputed exactly from an ``(nv, nv)`` inverse.

    Attributes:
        rigid: ``(nv, nv)`` the bodies' contribution to ``M`` at ``qpos0`` (armature removed).
        armature: ``(nv,)`` joint armature, which mass scaling leaves alone.
        jac: ``(nbody, 6, nv)`` translational and rotational Jacobians of every
            body's centre of mass at ``qpos0``; zero for the world and static bodies.
    """

    rigid: Float[Array, "nv nv"]
    armature: Float[Array, " nv"]
    jac: Float[Array, "nbody 6 nv"]


def mass_basis(model: mujoco.MjModel) -> MassBasis:
    """The :class:`MassBasis` of a model whose joints are all hinges or slides.

    Raises:
        ValueError: if the model has free or ball joints, "simple" bodies (for
            which ``mj_setConst`` uses ``1 / mass`` instead of ``M``) or tendons.
    """
    hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if not np.isin(model.jnt_type, hinge_slide).all():
        raise ValueError(f"mass scaling supports hinge and slide joints only, got {model.jnt_type}")
    moving = model.body_weldid != 0
    if (model.body_simple[moving] == 2).any():
        raise ValueError("mass scaling does not support simple (rotation-free) bodies")
    if model.ntendon:
        raise ValueError(f"mass scaling does not support tendons, got ntendon={model.ntendon}")
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    mujoco.mj_forward(model, data)
    jac = np.zeros((model.nbody, 6, model.nv))
    rigid = np.zeros((model.nv, model.nv))
    for body in np.flatnonzero(moving):
        jacp, jacr = jac[body, :3], jac[body, 3:]
        mujoco.mj_jacBodyCom(model, data, jacp, jacr, body)
        # M = sum_b Jp' m_b Jp + Jr' R I_b R' Jr, with R the body's inertial frame.
        frame = data.ximat[body].reshape(3, 3)
        inertia = frame @ np.diag(model.body_inertia[body]) @ frame.T
        rigid += model.body_mass[body] * jacp.T @ jacp + jacr.T @ inertia @ jacr
    return MassBasis(
        rigid=jnp.asarray(rigid),
        armature=jnp.asarray(model.dof_armature),
        jac=jnp.asarray(jac),
    )


def scale_mass(model: mjx.Model, basis: MassBasis, scale: Scalar) -> mjx.Model:
    """Scale the mass and inertia of every body by ``scale``, with consistent constants.

    Besides ``body_mass`` and ``body_inertia``, this rescales ``body_subtreemass``
    and recomputes what MJX reads from ``mj_setConst`` at step time:
    ``dof_invweight0`` (joint-limit and friction-loss regularisation) and
    ``body_invweight0`` (contact and weld regularisation), exactly as
    ``mj_setConst`` would. ``actuator_acc0`` and ``dof_M0`` are left alone: MJX
    reads the former only for muscle actuators and never the latter.

    Args:
        model: the nominal model (scale 1), whose ``basis`` this is.
        basis: :func:`mass_basis` of the same model.
        scale: ``()`` the mass scale ``k > 0``; may be traced and batched.

    Returns:
        The scaled model.
    """
    inv_mass = linalg.inv(scale * basis.rigid + jnp.diag(basis.armature))
    dof_invweight0 = jnp.diagonal(inv_mass)
    # diagonal of J M^-1 J' per body: 3 translational then 3 rotational entries
    diag = jnp.einsum("bin,nm,bim->bi", basis.jac, inv_mass, basis.jac)
    tran, rot = diag[:, :3].mean(-1), diag[:, 3:].mean(-1)
    # mj_setConst: where one part is zero, the other stands in for it.
    tran_small, rot_small = tran < mujoco.mjMINVAL, rot < mujoco.mjMINVAL
    tran, rot = (
        jnp.where(tran_small & ~rot_small, rot, tran),
        jnp.where(rot_small & ~tran_small, tran, rot),
    )
    return model.replace(
        body_mass=model.body_mass * scale,
        body_inertia=model.body_inertia * scale,
        body_subtreemass=model.body_subtreemass * scale,
        body_invweight0=jnp.stack([tran, rot], axis=-1),
        dof_invweight0=dof_invweight0,
    )
