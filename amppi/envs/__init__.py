"""The paper's systems, by name. Modules load lazily so that the pendulum needs no MuJoCo."""

from __future__ import annotations

import importlib
from types import ModuleType

from amppi.envs.base import Env, Task

__all__ = [
    "MJX_SYSTEMS",
    "NAMES",
    "Env",
    "Task",
    "make",
    "physics",
    "solver_settings",
    "system_module",
]

# name -> module under amppi.envs that defines ``make_task(**overrides) -> Task``
_MODULES = {
    "pendulum": "pendulum",
    "half_cheetah": "half_cheetah",
    "fetch_reach": "fetch_reach",
    "panda_reach": "panda",
}
#: The systems :func:`make` builds, by name (the pendulum needs no MuJoCo).
NAMES = tuple(_MODULES)
#: The systems stepped by MJX's constraint solver: their ``make_task`` takes ``solver=``.
MJX_SYSTEMS = ("half_cheetah", "fetch_reach")


def system_module(name: str) -> ModuleType:
    """The module (or package) under ``amppi.envs`` that defines system ``name``: its
    ``make_task(**overrides) -> Task`` and, for a MuJoCo system, ``load_model`` and
    ``SUBSTEPS``."""
    if name not in _MODULES:
        raise ValueError(f"unknown system {name!r}; valid names: {', '.join(NAMES)}")
    return importlib.import_module(f"amppi.envs.{_MODULES[name]}")


def make(name: str, solver: object = None, **overrides) -> Task:
    """The task ``name`` with Table 1's settings; ``overrides`` replace Task fields.

    Args:
        name: one of :data:`NAMES`.
        solver: for an MJX system (:data:`MJX_SYSTEMS`), a preset name of its module's
            ``SOLVERS`` (``"default"``: the model's own solver; ``"fast"``: the chosen
            cheaper setting) or a :class:`~amppi.envs.mjx_common.SolverSettings`;
            ``None`` takes the module's ``SOLVER``. Other systems accept only ``None``.
        overrides: :class:`Task` fields to replace.

    Raises:
        ValueError: for an unknown system, a solver for a system without MJX, or an
            unknown solver name.

    Example:
        >>> task = make("pendulum", num_episodes=2)  # Table 1's, two episodes per g
        >>> task.theta_names, task.true_theta, task.space.ndim  # theta (P,) = (l,)
        (('length',), (1.0,), 4)
    """
    module = system_module(name)
    if solver is None:
        return module.make_task(**overrides)
    if name not in MJX_SYSTEMS:
        raise ValueError(
            f"system {name!r} has no MJX solver; solver= applies to {', '.join(MJX_SYSTEMS)}"
        )
    return module.make_task(solver=solver, **overrides)


def solver_settings(name: str, solver: object = None) -> dict | None:
    """The resolved solver options of system ``name`` under ``solver`` (as :func:`make`).

    For manifests: ``{"preset", "solver", "iterations", "ls_iterations", "tolerance"}``,
    or ``None`` for a system without MJX (which accepts only ``solver=None``).
    """
    module = system_module(name)
    if name not in MJX_SYSTEMS:
        if solver is not None:
            raise ValueError(f"system {name!r} has no MJX solver")
        return None
    from amppi.envs import mjx_common

    choice = module.SOLVER if solver is None else solver
    settings = mjx_common.resolve_solver(choice, module.SOLVERS)
    preset = choice if isinstance(choice, str) else None
    return {"preset": preset, **mjx_common.solver_options(module.load_model(settings))}


def physics(name: str, impl: str | None = None) -> str | None:
    """The physics system ``name`` runs on under ``impl`` (as :func:`make` resolves it).

    For manifests and settings records: ``"c"``, ``"jax"`` or ``"warp"`` for a MuJoCo
    system (:data:`MJX_SYSTEMS`; ``None`` resolves by where JAX runs), ``None`` for the
    others (which take no ``impl``).

    Raises:
        ValueError: for an unknown system or implementation, or an ``impl`` for a system
            without one.
    """
    system_module(name)
    if name not in MJX_SYSTEMS:
        if impl is not None:
            raise ValueError(f"system {name!r} has one physics; impl= applies to {MJX_SYSTEMS}")
        return None
    from amppi.envs import mjx_common

    return mjx_common.resolve_impl(impl)
