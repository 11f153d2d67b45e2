"""C MuJoCo physics behind a pure JAX step: ``jax.pure_callback`` into ``mujoco.rollout``.

The third implementation of the MuJoCo systems (``impl="c"``, beside MJX's ``"jax"`` and
``"warp"``). A system's state is a :class:`CState` of plain arrays, its ``step`` a pure,
jittable function; under ``vmap`` every batched axis (rollouts, episodes, seeds,
methods) reaches the host as one batch (``vmap_method="broadcast_all"``), where
:class:`HostRollout` steps all of it in one multithreaded ``mujoco.rollout`` call.

Each world carries its own theta: the host keeps one ``MjModel`` copy per world (at
most ``max_pool_bytes`` of them; a larger batch is stepped in chunks that reuse the
copies), writes theta into a copy only where it changed since that copy's last use,
and steps each world with its own copy.

**State.** ``CState.physics`` is MuJoCo's ``mjSTATE_FULLPHYSICS`` vector (time, qpos,
qvel, act, history, plugin state: what ``mj_getState`` returns), in JAX's float dtype;
``CState.readout`` holds what a system reads of the kinematics after a step (site
positions, say), ``(0,)`` where it reads nothing. The constraint solver's warm start
is not part of the state: each control step starts it from zero. With the systems'
solver presets this moves a 30-step Half-Cheetah trajectory by 1.4e-9 in the state
against ``mj_step`` carrying its warm start (float64).

**Divergence.** Where C MuJoCo finds a bad position, velocity or acceleration in a world
(NaN, or above ``mjMAXVAL``), it resets that world and warns; the host turns such a world's
state into NaN instead, as MJX would leave it, so that MPPI gives the rollout zero weight and
counts it (``MPPIInfo.num_nonfinite``).

Float32 (JAX's default) rounds the state between control steps, as any float32 state
would; the physics itself always runs in float64. Parity with ``mj_step`` is exact in
float64 (``tests/envs/test_c_mujoco.py``).
"""

from __future__ import annotations

import copy
import os
import threading
from collections.abc import Callable
from typing import NamedTuple

import jax
import mujoco
import numpy as np
from jaxtyping import Array, Float
from mujoco import rollout

__all__ = [
    "FULL_PHYSICS",
    "CState",
    "HostRollout",
    "default_threads",
    "state_vector",
]

#: The state layout of :attr:`CState.physics` (``mjSTATE_FULLPHYSICS``).
FULL_PHYSICS = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)


class CState(NamedTuple):
    """The state of a system stepped by C MuJoCo.

    Attributes:
        physics: ``(nstate,)`` the ``mjSTATE_FULLPHYSICS`` vector.
        readout: ``(nreadout,)`` the kinematic quantities the system reads after a step.
    """

    physics: Float[Array, " nstate"]
    readout: Float[Array, " nreadout"]


def default_threads() -> int:
    """The threads a rollout uses by default: the CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def state_vector(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """``(nstate,)`` the ``mjSTATE_FULLPHYSICS`` vector of ``data``."""
    state = np.empty(mujoco.mj_stateSize(model, FULL_PHYSICS))
    mujoco.mj_getState(model, data, state, FULL_PHYSICS)
    return state


SetTheta = Callable[[mujoco.MjModel, np.ndarray], None]
"""``set_theta(model, theta)`` writes ``(P,)`` theta into a model copy, in place; it must
set every field it edits from the nominal values, whatever the copy held before."""

Finish = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``finish(physics) -> (physics, readout)`` on the batch after the substeps:
``(n, nstate) -> (n, nstate), (n, nreadout)``."""


class HostRollout:
    """Batched C MuJoCo steps of one model, one model copy per world for its theta.

    Args:
        model: the nominal model (theta at its true value); it is not modified.
        substeps: physics steps per control step.
        control_spec: the ``mjtState`` bits a step's control vector sets (``mjSTATE_CTRL``,
            or ``mjSTATE_MOCAP_POS | mjSTATE_MOCAP_QUAT``, ...), held over the substeps.
        set_theta: writes theta into a model copy (:data:`SetTheta`).
        finish: optional post-processing of the stepped batch (:data:`Finish`); without
            it the readout is empty.
        threads: rollout threads; ``None`` takes :func:`default_threads`.
        max_pool_bytes: the most memory the model copies may take (at least one copy
            per thread is kept).

    Raises:
        ValueError: for ``substeps`` or ``threads`` below 1.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        substeps: int,
        control_spec: int,
        set_theta: SetTheta,
        finish: Finish | None = None,
        threads: int | None = None,
        max_pool_bytes: int = 2 * 1024**3,
    ) -> None:
        threads = default_threads() if threads is None else threads
        for name, value in (("substeps", substeps), ("threads", threads)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        self.model = model
        self.substeps = substeps
        self.control_spec = int(control_spec)
        self.set_theta = set_theta
        self.finish = finish
        self.threads = threads
        self.nstate = mujoco.mj_stateSize(model, FULL_PHYSICS)
        self.ncontrol = mujoco.mj_stateSize(model, self.control_spec)
        self.max_pool = max(threads, int(max_pool_bytes // max(model.nbuffer, 1)))
        self._pool: list[mujoco.MjModel] = []
        self._pool_theta = np.empty((0, 0))  # (copies, P), NaN where a copy holds none yet
        self._data = [mujoco.MjData(model) for _ in range(threads)]
        self._runner = rollout.Rollout(nthread=threads)
        self._lock = threading.Lock()

    def _models(self, theta: np.ndarray) -> list[mujoco.MjModel]:
        """Model copies holding ``(n, P)`` theta, one per row (``n <= max_pool``)."""
        n = len(theta)
        if len(self._pool) < n or self._pool_theta.shape[1] != theta.shape[1]:
            self._pool += [copy.copy(self.model) for _ in range(n - len(self._pool))]
            held = np.full((len(self._pool), theta.shape[1]), np.nan)
            self._pool_theta = held
        changed = ~(self._pool_theta[:n] == theta).all(axis=1)  # NaN theta: set every time
        for i in np.flatnonzero(changed):
            self.set_theta(self._pool[i], theta[i])
        self._pool_theta[:n] = theta
        return self._pool[:n]

    def step(
        self, physics: np.ndarray, control: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control step of a batch of worlds.

        Args:
            physics: ``(n, nstate)`` states.
            control: ``(n, ncontrol)`` controls, held over the substeps.
            theta: ``(n, P)`` each world's parameters.

        Returns:
            ``(n, nstate)`` the next states and ``(n, nreadout)`` their readout.
        """
        physics = np.ascontiguousarray(physics, dtype=np.float64)
        held = np.repeat(np.asarray(control, dtype=np.float64)[:, None, :], self.substeps, 1)
        theta = np.asarray(theta, dtype=np.float64)
        out = np.empty_like(physics)
        with self._lock:
            for start in range(0, len(physics), self.max_pool):
                part = slice(start, start + self.max_pool)
                size = len(physics[part])
                states = np.empty((size, self.substeps, self.nstate))
                # the shapes are built here, so rollout's per-model checks are skipped
                self._runner.rollout(
                    self._models(theta[part]),
                    self._data,
                    physics[part],
                    held[part],
                    control_spec=self.control_spec,
                    nstep=self.substeps,
                    skip_checks=True,
                    state=states,
                    sensordata=np.empty((size, self.substeps, self.model.nsensordata)),
                )
                out[part] = states[:, -1]
        # C MuJoCo resets a diverging world (mj_resetData on a bad qpos, qvel or qacc) and
        # warns; its clock then disagrees with the steps taken. Such a world is NaN here,
        # as MJX leaves it, so that MPPI gives it zero weight.
        elapsed = physics[:, 0] + self.substeps * self.model.opt.timestep
        diverged = ~(np.abs(out[:, 0] - elapsed) <= 1e-6 * np.maximum(1.0, np.abs(elapsed)))
        out[diverged] = np.nan
        if self.finish is None:
            return out, np.zeros((len(out), 0))
        out, readout = self.finish(out)
        readout[diverged] = np.nan
        return out, readout

    def jax_step(
        self, state: CState, control: Float[Array, " ncontrol"], theta: Float[Array, " P"]
    ) -> CState:
        """:meth:`step` as a pure JAX function of one world; batched axes reach the host
        as one batch. Shapes and dtypes of ``state`` are kept."""

        def host(physics, control, theta):
            batch = physics.shape[:-1]
            stepped, readout = self.step(
                physics.reshape(-1, physics.shape[-1]),
                control.reshape(-1, control.shape[-1]),
                theta.reshape(-1, theta.shape[-1]),
            )
            return (
                stepped.reshape(*batch, -1).astype(physics.dtype),
                readout.reshape(*batch, -1).astype(physics.dtype),
            )

        shapes = (
            jax.ShapeDtypeStruct(state.physics.shape, state.physics.dtype),
            jax.ShapeDtypeStruct(state.readout.shape, state.physics.dtype),
        )
        physics, readout = jax.pure_callback(
            host,
            shapes,
            state.physics,
            control.astype(state.physics.dtype),
            theta.astype(state.physics.dtype),
            vmap_method="broadcast_all",
        )
        return CState(physics, readout)
