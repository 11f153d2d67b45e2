"""Algorithm 3 on a task: the objective g (:mod:`~amppi.outer_loop.objective`) and the run of
optimisers that tune it (:mod:`~amppi.outer_loop.run`).

- :mod:`amppi.outer_loop.objective`: :class:`EvalConfig` (the evaluation's sizes, resolved
  once against the task), MPPI for a task (:func:`make_controller`) and
  ``g(phi, psi)`` (:func:`make_evaluate`), with one recorded episode
  (:func:`make_trajectory`).
- :mod:`amppi.outer_loop.run`: the outer loop, :func:`make_run` and its resumable chunks
  :func:`make_chunked_run`, and their histories (:class:`RunResult`).
"""

from amppi.outer_loop.objective import (
    TASK_SIZES,
    EvalConfig,
    EvalMetrics,
    Trajectory,
    make_controller,
    make_evaluate,
    make_trajectory,
)
from amppi.outer_loop.run import (
    INITIAL_DESIGNS,
    ChunkedRun,
    RunCarry,
    RunResult,
    concatenate,
    design_size,
    evaluations,
    make_chunked_run,
    make_run,
    row_iterations,
)

__all__ = [
    "INITIAL_DESIGNS",
    "TASK_SIZES",
    "ChunkedRun",
    "EvalConfig",
    "EvalMetrics",
    "RunCarry",
    "RunResult",
    "Trajectory",
    "concatenate",
    "design_size",
    "evaluations",
    "make_chunked_run",
    "make_controller",
    "make_evaluate",
    "make_run",
    "make_trajectory",
    "row_iterations",
]
