"""A host-facing MPPI step for real-time use: host arrays in, host action out.

A controller that drives a real robot or a foreign simulator calls one control step
at a time and waits for the action. :func:`realtime` wraps a :class:`Controller`
(Eq. (2) of section 2.1, see :mod:`amppi.control.mppi`) so that each call

- takes the observed state as a host (NumPy) array: one host-to-device transfer;
- runs one compiled program: the PRNG key is split, the step drawn, the plan shifted
  and the key, plan, phi and psi kept on the device between calls (no other transfer);
- returns the action ``(A,)`` as a NumPy array: one device-to-host transfer.

The program is compiled ahead of time when :func:`realtime` is called (for the shapes
and dtypes of ``example_observation``), so the first real step never compiles. The
first few executions of a compiled program still pay one-time costs (buffer
allocation, thread-pool start-up, caches), so call :meth:`RealtimeController.warmup`
before the first real step; it runs the step on a copy of the state and discards the
result, so the plan and key the real loop starts from are untouched::

    rt = realtime(make_controller(task), observation, params, psi)   # compiles here
    carry = rt.init(jax.random.key(0), params, psi)
    rt.warmup(carry, observation)                  # before the robot moves
    while running:
        action, carry = rt.step(carry, read_sensors())   # NumPy in, NumPy out
        apply(action)

phi and psi live in the carry as traced values: :meth:`RealtimeController.retune`
changes them without recompiling.

**Drawing ahead** (``predraw``, the default). A step's random numbers, the
``(K, T, A)`` normals and the ``(K, P)`` theta draws (:class:`~amppi.control.Draws`),
depend on the key and psi only, not on the observation. With ``predraw`` the carry
holds the next step's draws: :meth:`RealtimeController.step` runs the step from them,
fetches the action, and only then dispatches a second compiled program that draws for
the step after. JAX dispatches it asynchronously, so it runs while the caller applies the
action and waits for the next observation, and the time from observation to action no
longer contains the draws. It pays off where the loop leaves time between steps (the
caller applying the action or stepping a simulator, a fixed control rate); called back
to back, the next step waits for the draws (the timings are in ``benchmarks/``). The
keys are split as without it, so both give the same actions; ``predraw=False`` compiles
the one program that draws inside the step.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool

from amppi.control.mppi import Controller, Draws, MPPIParams, MPPIState
from amppi.distributions import GammaParams

__all__ = ["RealtimeCarry", "RealtimeController", "realtime"]


class RealtimeCarry(NamedTuple):
    """What stays on the device between real-time control steps.

    Attributes:
        key: the PRNG key the next step splits (its second half draws the step).
        plan: the controller state (the ``(T, A)`` nominal plan).
        params: phi, the MPPI temperature and noise std (traced).
        psi: the Gamma mean and std of theta, ``(P,)`` each (traced).
        all_nonfinite: ``()`` True when the last step found no finite rollout and kept
            its plan (:class:`~amppi.control.MPPIInfo`); read it only when needed, as
            reading it is a transfer.
        draws: with ``predraw``, the next step's random numbers, drawn from ``key``
            and ``psi``; ``None`` without it.
    """

    key: Array
    plan: MPPIState
    params: MPPIParams
    psi: GammaParams
    all_nonfinite: Bool[Array, ""]
    draws: Draws | None = None


@dataclasses.dataclass(frozen=True)
class RealtimeController:
    """One ahead-of-time compiled control step, called with host arrays.

    Build it with :func:`realtime`. ``compiled`` maps ``(carry, observation)`` to
    ``(action, carry)`` on the device (the carry's draws spent: ``None``); it is compiled
    for threefry keys (the default ``jax.random.key``), so :meth:`init` takes one.
    ``compiled_draw`` (with ``predraw``, else ``None``) maps the carry's key and psi to
    the draws of the step that key starts.
    """

    controller: Controller
    compiled: Any
    compiled_draw: Any = None

    def init(self, key: Array, params: MPPIParams, psi: GammaParams) -> RealtimeCarry:
        """The carry of a new episode: the controller's initial plan, on the device."""
        plan_key, step_key = jax.random.split(key)
        carry = RealtimeCarry(
            key=step_key,
            plan=self.controller.init(plan_key),
            params=MPPIParams(jnp.asarray(params.temperature), jnp.asarray(params.noise_std)),
            psi=GammaParams(jnp.asarray(psi.mean), jnp.asarray(psi.std)),
            all_nonfinite=jnp.asarray(False),
        )
        return self._draw(jax.device_put(carry))

    def _draw(self, carry: RealtimeCarry) -> RealtimeCarry:
        """With ``predraw``, the carry holding the draws of the step its key starts."""
        if self.compiled_draw is None:
            return carry
        return carry._replace(draws=self.compiled_draw(carry.key, carry.psi))

    def step(self, carry: RealtimeCarry, observation: Any) -> tuple[np.ndarray, RealtimeCarry]:
        """One control step: the host observation in, the ``(A,)`` host action out.

        Args:
            carry: the device-resident carry (:meth:`init` or the previous step's).
            observation: the observed true state, a host array (or pytree of them) of
                the example's shapes and dtypes.

        Returns:
            The action to apply as a NumPy ``(A,)`` array, and the next carry (on the
            device; nothing of it is transferred). With ``predraw`` the next step's
            draws are dispatched after the action is fetched and may still be running.
        """
        action, carry = self.compiled(carry, observation)
        action = np.asarray(action)
        return action, self._draw(carry)

    def warmup(self, carry: RealtimeCarry, observation: Any, calls: int = 3) -> None:
        """Run ``calls`` steps from ``carry`` and discard them (one-time run-time costs).

        The carry passed in is not changed (steps are pure), so the real loop starts
        from it as if the warm-up had not happened.
        """
        for _ in range(calls):
            _, carry = self.step(carry, observation)

    def retune(self, carry: RealtimeCarry, params: MPPIParams, psi: GammaParams) -> RealtimeCarry:
        """The carry with new phi and psi (same shapes: no recompilation).

        With ``predraw`` the next step's theta draws are redrawn under the new psi,
        from the same key.
        """
        tuned = MPPIParams(jnp.asarray(params.temperature), jnp.asarray(params.noise_std))
        carry = carry._replace(
            params=jax.device_put(tuned),
            psi=jax.device_put(GammaParams(jnp.asarray(psi.mean), jnp.asarray(psi.std))),
        )
        return self._draw(carry)


def realtime(
    controller: Controller,
    example_observation: Any,
    example_params: MPPIParams,
    example_psi: GammaParams,
    *,
    predraw: bool = True,
) -> RealtimeController:
    """Compile ``controller.step`` for host-synced real-time use (ahead of time).

    Args:
        controller: an MPPI controller (:func:`amppi.control.mppi` or
            :func:`amppi.outer_loop.make_controller`).
        example_observation: a state of the shapes and dtypes the real loop will pass
            (host or device arrays); its values are not used.
        example_params, example_psi: phi and psi of the shapes the real loop will use
            (e.g. scalar temperature and noise std, ``(P,)`` psi).
        predraw: draw each step's random numbers after the previous step's action is
            out, off the path from observation to action (module docstring; the
            default); the actions are the same. ``False``: one program that draws
            inside the step.

    Returns:
        A :class:`RealtimeController` whose programs are already compiled.

    Example (the pendulum; any simulator's NumPy state works the same)::

        import jax, numpy as np
        from amppi.control import MPPIParams, realtime
        from amppi.distributions import GammaParams
        from amppi.envs import make
        from amppi.outer_loop import make_controller

        task = make("pendulum")
        params = MPPIParams.create(temperature=1.0, noise_std=3.0)
        psi = GammaParams.create(mean=[1.0], std=[0.05])
        observation = np.array([np.pi, 0.0], np.float32)  # (th, thdot)
        rt = realtime(make_controller(task, 100, 15), observation, params, psi)  # compiles
        carry = rt.init(jax.random.key(0), params, psi)
        rt.warmup(carry, observation)
        action, carry = rt.step(carry, observation)  # NumPy (A,) = (1,)
    """

    def draw_next(key: Array, psi: GammaParams) -> Draws:
        _, step_key = jax.random.split(key)
        return controller.draw(step_key, psi)

    def step_from_draws(carry: RealtimeCarry, observation: Any):
        key, _ = jax.random.split(carry.key)  # the second half drew carry.draws
        action, plan, info = controller.step_with(
            carry.draws, carry.plan, observation, carry.params
        )
        spent = carry._replace(key=key, plan=plan, all_nonfinite=info.all_nonfinite, draws=None)
        return action, spent

    def one_step(carry: RealtimeCarry, observation: Any):
        drawn = carry._replace(draws=draw_next(carry.key, carry.psi))
        return step_from_draws(drawn, observation)

    shell = RealtimeController(controller=controller, compiled=None)
    example_carry = shell.init(jax.random.key(0), example_params, example_psi)
    observation = jax.tree.map(jnp.asarray, example_observation)
    if not predraw:
        compiled = jax.jit(one_step).lower(example_carry, observation).compile()
        return dataclasses.replace(shell, compiled=compiled)
    compiled_draw = jax.jit(draw_next).lower(example_carry.key, example_carry.psi).compile()
    shell = dataclasses.replace(shell, compiled_draw=compiled_draw)
    example_carry = shell.init(jax.random.key(0), example_params, example_psi)
    compiled = jax.jit(step_from_draws).lower(example_carry, observation).compile()
    return dataclasses.replace(shell, compiled=compiled)
