"""``amppi.tune`` (:func:`tune`): Algorithm 3 on one system in one call, and its controller.

    import amppi

    result = amppi.tune("pendulum", ["random", "bore-mlp"], iterations=20, seeds=2)
    print(result.summary())                   # best (phi, psi) per method, by name
    fresh = result.evaluate(num_episodes=20)  # the best points on fresh episodes
    result.plot("history.png", kind="history")  # also figure3, slice, parallel
    tuned = result.controller("bore-mlp")      # MPPI + the best (phi, psi)
    cstate = tuned.init(key)
    action, cstate, info = tuned.step(key, cstate, observed_state)

A system whose step cannot be traced by JAX (gymnasium, another simulator, a robot) is
tuned with :func:`tune_host`: the same methods, seeds, progress and :class:`TuneResult`,
the optimisers' ask and tell compiled, the user's ``evaluate(phi, psi) -> g`` called
from Python per candidate. Both are built by :class:`amppi.outer_loop.builder.RunPlan`, as
the sweep is.

A system is one of ours by name (:func:`amppi.envs.make`), a :class:`~amppi.envs.Task`,
or a user's own :class:`~amppi.envs.Env` given with its action bounds, true theta and
search ranges (:func:`as_task`). The run is the sweep's: :func:`amppi.outer_loop.make_chunked_run`
with the methods in lock-step (their candidates evaluated in one batched call, common
random numbers), the seeds vmapped, the same method ids and seed keys as
``python -m experiments.sweep``, so the same settings give the same history. Given
``out=folder``, :func:`tune` checkpoints after every chunk and a later call goes on from
there.

Modules: :mod:`~amppi.tuning.compiled` (``tune``), :mod:`~amppi.tuning.host_loop`
(``tune_host``), :mod:`~amppi.tuning.result` (``TuneResult``),
:mod:`~amppi.tuning.user_task` (``as_task``), :mod:`~amppi.tuning.progress`,
:mod:`~amppi.tuning.stored` (which runs' compiled programs are kept across processes).
"""

from amppi.tuning.compiled import tune
from amppi.tuning.host_loop import tune_host
from amppi.tuning.result import Rescored, TunedController, TunedPoint, TuneResult
from amppi.tuning.user_task import as_task

__all__ = [
    "Rescored",
    "TuneResult",
    "TunedController",
    "TunedPoint",
    "as_task",
    "tune",
    "tune_host",
]
