"""What :func:`amppi.tune` returns: the best points, the history and the tuned controller.

A :class:`TuneResult` is kept on disk in a sweep's own files (:meth:`TuneResult.save`,
:meth:`TuneResult.load`, :mod:`amppi.tuning.storage`), so ``python -m experiments.report``
and ``python -m experiments.stats`` read a saved folder as they read a sweep's. The best
point and the tuned controller are :mod:`amppi.tuning.tuned`'s. :meth:`TuneResult.plot`
(Figure 3, the history of g, slices, parallel coordinates) imports matplotlib
(:mod:`amppi.analysis.plots`) on use.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from amppi.checks import check_choice, check_int
from amppi.envs.base import Task
from amppi.outer_loop import (
    EvalConfig,
    RunResult,
    make_controller,
    make_evaluate,
    row_iterations,
)
from amppi.records import atomic
from amppi.tuning import storage
from amppi.tuning.tuned import Rescored, TunedController, TunedPoint, best_point

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "FRESH_SEED",
    "PLOT_KINDS",
    "Rescored",
    "TuneResult",
    "TunedController",
    "TunedPoint",
    "best_point",
    "row_iterations",
]

#: The files :meth:`TuneResult.save` writes into its folder (:mod:`amppi.tuning.storage`).
RESULTS_FILE, MANIFEST_FILE = storage.RESULTS_FILE, storage.MANIFEST_FILE
#: ``manifest.json``'s ``config.source`` for a saved :class:`TuneResult`.
SOURCE = storage.SOURCE
#: The seed of :meth:`TuneResult.evaluate`'s default key, ``jax.random.key(FRESH_SEED)``.
FRESH_SEED = 0x5EED
#: The figures :meth:`TuneResult.plot` draws (its ``kind``).
PLOT_KINDS = ("figure3", "history", "slice", "parallel")


@dataclass(frozen=True, eq=False)
class TuneResult:
    """What :func:`tune` found: the best (phi, psi) per method, the history, the controller.

    Attributes:
        task: the task tuned (its ranges, true theta and Table 1 sizes).
        methods: the ``methods`` names, in the order of the history's first axis.
        seeds: the ``seeds`` seeds, in the order of its second axis.
        config: the evaluation sizes used (K, T, n_e, n_s; none left ``None``).
        history: a :class:`~amppi.outer_loop.RunResult` of NumPy arrays, ``(methods, seeds,
            evaluations, ...)``, one row per evaluation (one per iteration at ``batch``
            1; :attr:`iteration` gives each row's): ``x`` ``(..., d)`` the unit-cube
            candidates, ``g`` and ``g_std`` the objective and the std of its episode
            returns, ``nonfinite_rollouts`` and ``kept_plan_steps`` MPPI's diagnostics.
        best: method name -> its :class:`TunedPoint`.
        compile_s: seconds spent compiling in this call (0 when cached).
        run_s: seconds spent running the compiled chunks.
        batch: the candidates each method asked per iteration after the design.
        design_size: the iterations of the shared initial design (one row each).

    Example::

        result = amppi.tune("pendulum", "random", iterations=10, num_episodes=2)
        result.history.g.shape  # (1, 1, 10): (methods, seeds, iterations)
        dict(result.best["random"].phi)  # {'temperature': ..., 'noise_std': ...}
    """

    task: Task
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    config: EvalConfig
    history: RunResult
    best: Mapping[str, TunedPoint]
    compile_s: float
    run_s: float
    batch: int = 1
    design_size: int = 0

    @property
    def iteration(self) -> np.ndarray:
        """``(evaluations,)`` the iteration of each history row (``arange`` at batch 1)."""
        return row_iterations(self.history.g.shape[-1], self.design_size, self.batch)

    @property
    def best_method(self) -> str:
        """The method whose best g is highest (the first where none is finite)."""
        values = [self.best[m].g for m in self.methods]
        return self.methods[int(np.argmax(np.nan_to_num(values, nan=-np.inf)))]

    def best_so_far(self, against: str = "iteration") -> np.ndarray:
        """The running maximum of finite g; ``-inf`` before the first finite value.

        Args:
            against: ``"iteration"``: ``(methods, seeds, iterations)``, at each
                iteration the best over every evaluation up to and including it;
                ``"evaluation"``: ``(methods, seeds, evaluations)``, after each
                evaluation. The same with one candidate per iteration.
        """
        check_choice("against", against, ("iteration", "evaluation"))
        finite = np.where(np.isfinite(self.history.g), self.history.g, -np.inf)
        best = np.maximum.accumulate(finite, axis=-1)
        if against == "evaluation" or self.batch == 1:
            return best
        last = np.flatnonzero(np.diff(self.iteration, append=np.inf) != 0)
        return best[..., last]

    def controller(
        self,
        method: str | None = None,
        num_samples: int | None = None,
        horizon: int | None = None,
        **options: Any,
    ) -> TunedController:
        """MPPI with ``method``'s best (phi, psi), for :meth:`TunedController.step`.

        Args:
            method: one of :attr:`methods`; ``None`` takes :attr:`best_method`.
            num_samples, horizon: K and T; default those it was tuned with (the tuned
                temperature and noise depend on them).
            **options: further :class:`~amppi.control.MPPIConfig` fields.

        Raises:
            ValueError: an unknown ``method``, or one whose every evaluation failed.

        Example (``result`` from :func:`~amppi.tuning.tune`'s example)::

            tuned = result.controller("bore-mlp")
            tuned.params.temperature.shape, tuned.psi.mean.shape  # (), (P,) = (1,)
        """
        method = self.best_method if method is None else method
        if method not in self.best:
            raise ValueError(f"method {method!r} was not tuned; tuned: {', '.join(self.methods)}")
        point = self.best[method]
        if not math.isfinite(point.g):
            raise ValueError(f"method {method!r}: every evaluation failed, nothing to build")
        params, psi = self.task.decode(jnp.asarray(point.x))
        sizes = EvalConfig(num_samples=num_samples, horizon=horizon).resolve(self.config)
        controller = make_controller(self.task, sizes.num_samples, sizes.horizon, **options)
        return TunedController(controller, params, psi)

    def evaluate(
        self,
        num_episodes: int = 20,
        key: Array | int | None = None,
        *,
        methods: str | Sequence[str] | None = None,
        objective: Callable[[Any, Any], float] | None = None,
    ) -> Mapping[str, Rescored]:
        """Score each method's best point again on ``num_episodes`` fresh episodes.

        The best g a run reports (:attr:`best`) is the maximum over every noisy
        evaluation of the run, so it is optimistic (the winner's curse): its point was
        picked because its episodes went well. Scored again on episodes the run never
        saw, under the run's K, T and episode length, the mean return is an unbiased
        estimate of that point's g. Every method's point is scored under the same
        episodes (common random numbers), in one batched call, compiled per call.

        Fresh episodes: episode ``e`` runs from ``jax.random.split(key, num_episodes)[e]``;
        the run's evaluations ran from ``fold_in(eval_key, t)`` with ``eval_key`` split off
        ``jax.random.key(seed)`` (:class:`~amppi.outer_loop.RunCarry`), a different stream
        for any ``key``.

        Args:
            num_episodes: ``n``, the fresh episodes per point (>= 1).
            key: a typed PRNG key or an int seed of one; ``None``:
                ``jax.random.key(FRESH_SEED)``.
            methods: the methods to score (names of :attr:`methods`); ``None``: all.
            objective: for a :func:`~amppi.tuning.tune_host` result, its
                ``evaluate(phi, psi) -> g``, called ``n`` times per point (``key`` is
                then unused); ``None``: the task's own JAX episodes
                (:func:`amppi.outer_loop.make_evaluate`).

        Returns:
            method -> its :class:`Rescored`: ``g`` the mean of the ``n`` returns,
            ``g_std`` and ``g_sem`` their std and standard error, ``reported_g`` the
            run's value. A method without a finite point gets NaNs and no episodes run.

        Raises:
            ValueError: ``num_episodes`` not an int >= 1, or an unknown method.

        Example (``result`` from :func:`~amppi.tuning.tune`'s example)::

            fresh = result.evaluate(num_episodes=20)
            fresh["bore-mlp"].g, fresh["bore-mlp"].reported_g  # fresh g <= reported, mostly
        """
        check_int("num_episodes", num_episodes, 1)
        names = (
            self.methods
            if methods is None
            else ((methods,) if isinstance(methods, str) else tuple(methods))
        )
        unknown = [m for m in names if m not in self.best]
        if unknown:
            raise ValueError(
                f"methods: {', '.join(map(repr, unknown))} not tuned; tuned: "
                f"{', '.join(self.methods)}"
            )
        scored = [m for m in names if math.isfinite(self.best[m].g)]
        returns: dict[str, np.ndarray] = {m: np.full(0, np.nan) for m in names}
        if scored:
            x = jnp.asarray(np.stack([self.best[m].x for m in scored]))
            params, psi = self.task.decode(x)
            if objective is None:
                if key is None or isinstance(key, int):
                    key = jax.random.key(FRESH_SEED if key is None else key)
                sizes = dataclasses.replace(self.config, num_episodes=num_episodes)
                evaluate = make_evaluate(self.task, sizes)
                batched = jax.jit(jax.vmap(lambda p, q: evaluate(key, p, q)[1].returns))
                values = np.asarray(batched(params, psi), np.float64)
            else:
                values = np.asarray(
                    [
                        [
                            float(objective(*_host_point(params, psi, i)))
                            for _ in range(num_episodes)
                        ]
                        for i in range(len(scored))
                    ]
                )
            returns.update(zip(scored, values, strict=True))
        out = {}
        for m in names:
            r = returns[m]
            n = r.size
            out[m] = Rescored(
                method=m,
                g=float(np.mean(r)) if n else math.nan,
                g_std=float(np.std(r)) if n else math.nan,
                g_sem=float(np.std(r, ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
                num_episodes=num_episodes if n else 0,
                reported_g=self.best[m].g,
                returns=r,
            )
        return types.MappingProxyType(out)

    def rows(self) -> list[dict]:
        """One dict per evaluation, in ``results.csv``'s columns
        (:data:`amppi.records.rows.COLUMNS`), methods then seeds then evaluations.

        ``x`` is the ``(d,)`` unit-cube point as a list, ``phi`` and ``psi`` dicts of its
        decoded values by name; ``elapsed_s`` is NaN: a tuning run times itself as a
        whole (:attr:`run_s`), not per iteration.
        """
        history = self.history
        named = self.task.named_values(jnp.asarray(history.x))
        phi, psi = ({k: np.asarray(v) for k, v in named[c].items()} for c in ("phi", "psi"))
        iteration = self.iteration
        batch_index = np.arange(iteration.size) - np.searchsorted(iteration, iteration)
        out = []
        for m, method in enumerate(self.methods):
            for s, seed in enumerate(self.seeds):
                for r in range(iteration.size):
                    index = (m, s, r)
                    out.append(
                        {
                            "system": self.task.name,
                            "method": method,
                            "seed": int(seed),
                            "iteration": int(iteration[r]),
                            "batch_index": int(batch_index[r]),
                            "g": float(history.g[index]),
                            "g_std": float(history.g_std[index]),
                            "x": [float(v) for v in history.x[index]],
                            "phi": {k: float(v[index]) for k, v in phi.items()},
                            "psi": {k: float(v[index]) for k, v in psi.items()},
                            "nonfinite_rollouts": int(history.nonfinite_rollouts[index]),
                            "kept_plan_steps": int(history.kept_plan_steps[index]),
                            "elapsed_s": float("nan"),
                        }
                    )
        return out

    def to_frame(self):
        """:meth:`rows` as a ``pandas.DataFrame``, ``phi`` and ``psi`` spread into one
        column per name (``temperature``, ``noise_std``, ``<theta>_mean``, ...).

        Raises:
            ImportError: pandas is not installed (``pip install pandas``); :meth:`rows`
                gives the same table as dicts, and :meth:`save` writes it as a CSV.
        """
        try:
            import pandas
        except ImportError as error:
            raise ImportError(
                "TuneResult.to_frame needs pandas (pip install pandas); without it, "
                "TuneResult.rows() gives the same table as a list of dicts, and "
                f"TuneResult.save(folder) writes it as folder/{RESULTS_FILE}"
            ) from error
        flat = [
            {
                **{k: v for k, v in row.items() if k not in ("phi", "psi")},
                **row["phi"],
                **row["psi"],
            }
            for row in self.rows()
        ]
        return pandas.DataFrame(flat)

    def plot(
        self,
        path: str | Path | None = None,
        against: str = "iteration",
        *,
        kind: str = "figure3",
    ) -> Figure:
        """A figure of this run (:mod:`amppi.analysis.plots`; matplotlib imported on use).

        Kinds (:data:`PLOT_KINDS`), the last three as ``optuna.visualization``'s
        ``plot_optimization_history``, ``plot_slice`` and ``plot_parallel_coordinate``:

        - ``"figure3"``: each method's mean over seeds of the averaged cumulative reward,
          with its bootstrap band (:func:`~amppi.analysis.plots.draw_figure3`).
        - ``"history"``: one panel per method, g of every evaluation and each seed's best
          so far (:func:`~amppi.analysis.plots.draw_history`).
        - ``"slice"``: g against each dimension of the search space in its own units, one
          panel per dimension, log axes where the dimension is log-scaled, x limits its
          range (:func:`~amppi.analysis.plots.draw_slice`).
        - ``"parallel"``: parallel coordinates of the evaluated points over the search
          space's dimensions, coloured by g, one panel per method
          (:func:`~amppi.analysis.plots.draw_parallel`).

        Args:
            path: where to write it too, whole or not at all (a PNG unless its suffix
                names another format; ``None``: only returned).
            against: the x axis of ``figure3`` and ``history``, ``"iteration"`` or
                ``"evaluation"``.
            kind: one of :data:`PLOT_KINDS`.

        Returns:
            The matplotlib ``Figure`` (a notebook shows it as the cell's value).

        Raises:
            ValueError: an unknown ``kind`` or ``against``; ``parallel`` where every
                evaluation failed; a suffix of ``path`` matplotlib has no format for.
            OSError: ``path`` cannot be written (a file already there is kept).
        """
        check_choice("kind", kind, PLOT_KINDS)
        from amppi.analysis import plots

        rows = self.rows()
        if kind == "figure3":
            figure = plots.draw_figure3(rows, against)
        elif kind == "history":
            figure = plots.draw_history(rows, against)
        else:
            dims = self.task.space.dims
            space = {
                "parameters": [d.name for d in dims],
                "log": {d.name for d in dims if d.log},
                "bounds": {d.name: (d.low, d.high) for d in dims},
            }
            draw = plots.draw_slice if kind == "slice" else plots.draw_parallel
            figure = draw(rows, **space)
        if path is not None:
            atomic.write_atomic_figure(Path(path), figure, dpi=120)
        return figure

    def save(self, folder: str | Path) -> Path:
        """Write ``folder/results.csv`` (:meth:`rows`) and ``folder/manifest.json``.

        The manifest is the sweep's (:func:`amppi.records.manifest.run_manifest`): the
        settings under ``config`` (``source`` ``"amppi.tune"``, the system, methods,
        seeds, iterations, design and batch, K, T, n_e, n_s), the library versions, the
        devices, the git revision and the amppi sources' fingerprint; ``timings`` holds
        :attr:`compile_s` and :attr:`run_s`, ``task`` the task's ranges and sizes.
        Files are written atomically; an existing save in ``folder`` is replaced.

        Returns:
            The folder.
        """
        return storage.save(self, folder)

    @classmethod
    def load(cls, folder: str | Path, task: Task | None = None) -> TuneResult:
        """The :class:`TuneResult` that :meth:`save` wrote into ``folder``.

        Args:
            folder: a folder :meth:`save` wrote.
            task: the task it tuned; ``None`` rebuilds one of ours by name
                (:func:`amppi.tuning.as_task` with the saved ranges and sizes), so a
                user's own system must be given again.

        Raises:
            ValueError: the folder holds no saved tuning run (a sweep's folder, or
                files missing), a user's system without ``task``, or a ``task`` whose
                ranges do not decode the saved points to the saved phi and psi.
            amppi.records.rows.ResultsError: ``results.csv`` is corrupt.
        """
        return storage.load(cls, folder, task)

    def summary(self) -> str:
        """The run in a few lines: its sizes, each method's best point, a diagnostics
        table and warnings (:mod:`amppi.tuning.diagnostics`).

        - One line of the run's sizes (K, T, n_e and n_s left out for a
          :func:`~amppi.tuning.tune_host` run, whose g they do not describe).
        - Per method, its best g (and the std of its episode returns, where known), where
          it was found, and its phi and psi by name; ``no finite g`` where every
          evaluation failed.
        - A table, one row per method: its asks after the shared initial design, the
          percent of them within 1 % of each dimension's lower / upper bound in
          unit-cube coordinates (``python -m experiments.stats``'s ``Asks at the
          search-space boundary``), and the percent of its evaluations with a
          non-finite g and, where the history counts them, of its MPPI rollouts with a
          non-finite cost.
        - Warning lines, none on a clean run: a best point on a bound (the dimensions,
          which bound), the methods with failed evaluations, and the methods whose
          every evaluation failed with the likely cause.
        """
        from amppi.tuning import diagnostics
        from amppi.tuning.progress import counted

        rows = self.history.g.shape[-1]
        iterations = int(self.iteration[-1]) + 1 if rows else 0
        per = f" ({self.batch} candidates each, {rows} evaluations)" if self.batch > 1 else ""
        host = diagnostics.host_side(self)
        sizes = (
            ", g from a host-side evaluate"
            if host
            else f", K={self.config.num_samples}, T={self.config.horizon}, "
            f"n_e={self.config.num_episodes}, n_s={self.config.episode_length}"
        )
        lines = [
            f"{self.task.name}: {counted(len(self.seeds), 'seed')} x "
            f"{counted(iterations, 'iteration')}{per}{sizes}"
        ]
        for method in self.methods:
            point = self.best[method]
            if not math.isfinite(point.g):
                lines.append(f"  {method:>16}: no finite g (every evaluation failed)")
                continue
            named = ", ".join(f"{k}={v:.4g}" for k, v in {**point.phi, **point.psi}.items())
            std = f"std {point.g_std:.3g}; " if math.isfinite(point.g_std) else ""
            lines.append(
                f"  {method:>16}: best g = {point.g:.4g} ({std}seed {point.seed}, "
                f"iteration {point.iteration}) at {named}"
            )
        lines += diagnostics.lines(self)
        return "\n".join(lines)


def _host_point(params, psi, i: int):
    """Candidate ``i`` of batched ``(params, psi)`` as :func:`~amppi.tuning.tune_host`
    passes it: float phi fields, NumPy ``(P,)`` psi fields."""
    one = lambda tree, cast: type(tree)(*(cast(np.asarray(v)[i]) for v in tree))
    return one(params, float), one(psi, np.asarray)
