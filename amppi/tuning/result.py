"""What :func:`amppi.tune` returns: the best points, the history and the tuned controller.

A :class:`TuneResult` is kept on disk in a sweep's own files (:meth:`TuneResult.save`,
:meth:`TuneResult.load`): ``results.csv`` in :data:`amppi.records.rows.COLUMNS` and
``manifest.json`` (:func:`amppi.records.manifest.run_manifest`) with the settings, the
library versions and the code revision, so ``python -m experiments.report`` and
``python -m experiments.stats`` read a saved folder as they read a sweep's.
:meth:`TuneResult.plot` imports matplotlib (:mod:`amppi.analysis.plots`) on use.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from amppi.control import (
    Controller,
    MPPIInfo,
    MPPIParams,
    MPPIState,
    RealtimeCarry,
    RealtimeController,
    realtime,
)
from amppi.distributions import GammaParams
from amppi.envs.base import Task
from amppi.loop import (
    EvalConfig,
    RunResult,
    make_controller,
)
from amppi.records import provenance
from amppi.records.atomic import write_atomic
from amppi.records.manifest import run_manifest, write_manifest
from amppi.records.rows import read_results, to_csv

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["TuneResult", "TunedController", "TunedPoint", "best_point", "row_iterations"]

#: The files :meth:`TuneResult.save` writes into its folder.
RESULTS_FILE, MANIFEST_FILE = "results.csv", "manifest.json"
#: ``manifest.json``'s ``config.source`` for a saved :class:`TuneResult`.
SOURCE = "amppi.tune"


def row_iterations(rows: int, design: int = 0, batch: int = 1) -> np.ndarray:
    """``(rows,)`` the iteration of each history row: the ``design`` rows one per
    iteration, then ``batch`` rows per iteration (:func:`amppi.loop.make_chunked_run`)."""
    r = np.arange(rows)
    if batch == 1:
        return r
    return np.where(r < design, r, design + (r - design) // batch)


class TunedController(NamedTuple):
    """MPPI for a task with the tuned phi and psi, ready to drive the system.

    Attributes:
        controller: :func:`amppi.loop.make_controller`'s MPPI for the task
            (``init(key)``, ``step(key, cstate, state, params, psi)``).
        params: phi, the tuned ``MPPIParams``: ``()`` temperature and noise std.
        psi: the tuned ``GammaParams``: ``(P,)`` mean and std of theta's Gamma.

    Example (``result`` from :func:`~amppi.tuning.tune`'s example)::

        tuned = result.controller()
        step = jax.jit(tuned.step)  # (key, cstate, observed state)
        cstate = tuned.init(jax.random.key(0))
        state = jnp.array([jnp.pi, 0.0])  # the pendulum's (th, thdot), from any simulator
        action, cstate, info = step(jax.random.key(1), cstate, state)  # action: (A,) = (1,)
    """

    controller: Controller
    params: MPPIParams
    psi: GammaParams

    def init(self, key: Array) -> MPPIState:
        """The controller's first state: a ``(T, A)`` plan of zero actions (clipped)."""
        return self.controller.init(key)

    def step(
        self, key: Array, cstate: MPPIState, state: Any
    ) -> tuple[Float[Array, " A"], MPPIState, MPPIInfo]:
        """One control step from the observed ``state``: ``(action (A,), cstate, info)``."""
        return self.controller.step(key, cstate, state, self.params, self.psi)

    def realtime(
        self, key: Array, example_observation: Any, *, predraw: bool = True
    ) -> tuple[RealtimeController, RealtimeCarry]:
        """The tuned step compiled for host-synced use, and its first carry.

        :func:`amppi.control.realtime` for this controller at the tuned phi and psi:
        NumPy observation in, NumPy ``(A,)`` action out, one transfer each way;
        each step's random numbers are drawn before its observation arrives unless
        ``predraw=False``.

        Args:
            key: the PRNG key of the episode (its plan and every step's draws).
            example_observation: a state of the shapes and dtypes the loop will pass.
            predraw: see :func:`amppi.control.realtime`.

        Returns:
            ``(rt, carry)``: drive the system with ``action, carry = rt.step(carry,
            observation)``; ``rt.retune(carry, params, psi)`` swaps phi and psi.
        """
        rt = realtime(self.controller, example_observation, self.params, self.psi, predraw=predraw)
        return rt, rt.init(key, self.params, self.psi)


@dataclass(frozen=True)
class TunedPoint:
    """The best candidate one method found, over all its seeds and iterations.

    Attributes:
        method: the method's name.
        g: its objective value, the mean over ``n_e`` episodes of the cumulative
            reward (NaN when every evaluation failed).
        g_std: the std of those episode returns.
        seed, iteration: where it was found.
        evaluation: its row in the history, ``history.x[m, s, evaluation]`` (the
            iteration itself with one candidate per iteration).
        x: ``(d,)`` the point in the unit cube.
        phi: ``{"temperature", "noise_std"}`` as floats.
        psi: ``{"<theta>_mean", "<theta>_std", ...}`` per uncertain parameter, as floats.

    Example (``result`` from :func:`~amppi.tuning.tune`'s example)::

        best = result.best["bore-mlp"]
        best.g, best.phi["temperature"], best.psi["length_mean"]  # floats
        result.history.x[result.methods.index("bore-mlp"), best.seed, best.evaluation]  # best.x
    """

    method: str
    g: float
    g_std: float
    seed: int
    iteration: int
    x: np.ndarray
    phi: Mapping[str, float]
    psi: Mapping[str, float]
    evaluation: int = 0


@dataclass(frozen=True, eq=False)
class TuneResult:
    """What :func:`tune` found: the best (phi, psi) per method, the history, the controller.

    Attributes:
        task: the task tuned (its ranges, true theta and Table 1 sizes).
        methods: the ``methods`` names, in the order of the history's first axis.
        seeds: the ``seeds`` seeds, in the order of its second axis.
        config: the evaluation sizes used (K, T, n_e, n_s; none left ``None``).
        history: a :class:`~amppi.loop.RunResult` of NumPy arrays, ``(methods, seeds,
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
        if against not in ("iteration", "evaluation"):
            raise ValueError(f"against must be 'iteration' or 'evaluation', got {against!r}")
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

    def plot(self, path: str | Path | None = None, against: str = "iteration") -> Figure:
        """Figure 3 of this run: each method's mean over seeds of the averaged cumulative
        reward, with its bootstrap band (:func:`amppi.analysis.plots.draw_figure3`).

        Args:
            path: where to write it as a PNG too (``None``: only returned).
            against: the x axis, ``"iteration"`` or ``"evaluation"``.

        Returns:
            The matplotlib ``Figure`` (a notebook shows it as the cell's value).
        """
        from amppi.analysis import plots

        figure = plots.draw_figure3(self.rows(), against)
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            figure.savefig(path, dpi=120)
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
        folder = Path(folder)
        rows = self.rows()
        iterations = int(self.iteration[-1]) + 1 if self.iteration.size else 0
        config = {
            "source": SOURCE,
            "systems": [self.task.name],
            "methods": list(self.methods),
            "seeds": [int(s) for s in self.seeds],
            "iterations": iterations,
            "num_initial": self.design_size,
            "design_size": self.design_size,
            "batch": self.batch,
            **provenance.jsonable(self.config),
        }
        timings = {"compile_s": self.compile_s, "run_s": self.run_s}
        manifest = run_manifest(config, timings)
        task = {f.name: getattr(self.task, f.name) for f in dataclasses.fields(self.task)}
        manifest["task"] = provenance.jsonable({k: v for k, v in task.items() if k != "env"})
        write_atomic(folder / RESULTS_FILE, to_csv(rows))
        write_manifest(folder / MANIFEST_FILE, manifest)
        return folder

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
        from amppi import envs

        folder = Path(folder)
        try:
            manifest = json.loads((folder / MANIFEST_FILE).read_text())
        except (OSError, ValueError) as error:
            raise ValueError(f"{folder}: no saved tuning run ({MANIFEST_FILE}: {error})") from None
        config = manifest.get("config", {})
        if config.get("source") != SOURCE or "task" not in manifest:
            raise ValueError(
                f"{folder}: {MANIFEST_FILE} is not a saved TuneResult's (a sweep's folder? "
                "python -m experiments.report and experiments.stats read those)"
            )
        name = config["systems"][0]
        if task is None:
            if name not in envs.NAMES:
                raise ValueError(
                    f"{folder}: system {name!r} is not one of ours ({', '.join(envs.NAMES)}); "
                    "pass its Task: TuneResult.load(folder, task=...)"
                )
            from amppi.tuning.user_task import as_task

            fields = {k: v for k, v in manifest["task"].items() if k != "name"}
            task = as_task(name, **fields)
        rows = read_results(folder / RESULTS_FILE)
        methods, seeds = tuple(config["methods"]), tuple(config["seeds"])
        shape = (len(methods), len(seeds))
        if not rows or len(rows) % (shape[0] * shape[1]):
            raise ValueError(
                f"{folder}: {len(rows)} rows do not fill {shape[0]} methods x {shape[1]} seeds"
            )
        evaluations = len(rows) // (shape[0] * shape[1])
        column = lambda key, dtype: np.asarray([r[key] for r in rows], dtype).reshape(
            *shape, evaluations, *np.shape(rows[0][key])
        )
        history = RunResult(
            x=column("x", np.float32),
            g=column("g", np.float32),
            g_std=column("g_std", np.float32),
            nonfinite_rollouts=column("nonfinite_rollouts", np.int32),
            kept_plan_steps=column("kept_plan_steps", np.int32),
        )
        if [r["method"] for r in rows[:: shape[1] * evaluations]] != list(methods):
            raise ValueError(f"{folder}: {RESULTS_FILE}'s rows are not in the manifest's order")
        named = task.named_values(jnp.asarray(history.x))
        for part in ("phi", "psi"):
            for key, values in named[part].items():
                saved = np.asarray([r[part].get(key, np.nan) for r in rows]).reshape(values.shape)
                if not np.allclose(np.asarray(values), saved, rtol=1e-4, equal_nan=True):
                    raise ValueError(
                        f"{folder}: the task's ranges do not decode the saved x to the saved "
                        f"{part} {key!r}: pass the Task that was tuned"
                    )
        sizes = EvalConfig(**{f.name: config[f.name] for f in dataclasses.fields(EvalConfig)})
        batch, design = int(config["batch"]), int(config["design_size"])
        iteration = row_iterations(evaluations, design, batch)
        best = {
            method: best_point(task, method, history, seeds, m, iteration)
            for m, method in enumerate(methods)
        }
        timings = manifest.get("timings", {})
        return cls(
            task=task,
            methods=methods,
            seeds=seeds,
            config=sizes,
            history=history,
            best=types.MappingProxyType(best),
            compile_s=float(timings.get("compile_s", 0.0)),
            run_s=float(timings.get("run_s", 0.0)),
            batch=batch,
            design_size=design,
        )

    def summary(self) -> str:
        """One line per method: its best g (and episode std), phi and psi by name."""
        rows = self.history.g.shape[-1]
        iterations = int(self.iteration[-1]) + 1 if rows else 0
        per = f" ({self.batch} candidates each, {rows} evaluations)" if self.batch > 1 else ""
        lines = [
            f"{self.task.name}: {len(self.seeds)} seed(s) x {iterations} "
            f"iterations{per}, K={self.config.num_samples}, T={self.config.horizon}, "
            f"n_e={self.config.num_episodes}, n_s={self.config.episode_length}"
        ]
        for method in self.methods:
            point = self.best[method]
            named = ", ".join(f"{k}={v:.4g}" for k, v in {**point.phi, **point.psi}.items())
            lines.append(
                f"  {method:>16}: best g = {point.g:.4g} (std {point.g_std:.3g}; seed "
                f"{point.seed}, iteration {point.iteration}) at {named}"
            )
        return "\n".join(lines)


def best_point(
    task: Task,
    name: str,
    history: RunResult,
    seeds: tuple[int, ...],
    m: int,
    iteration: np.ndarray | None = None,
) -> TunedPoint:
    """The best finite g of method ``m`` over its seeds and evaluations, decoded by name;
    ``iteration``: ``(evaluations,)`` each row's iteration (``None``: row ``t`` is
    iteration ``t``)."""
    g = history.g[m]
    finite = np.isfinite(g)
    if not finite.any():
        nan = float("nan")
        x = np.full(history.x.shape[-1], nan)
        return TunedPoint(name, nan, nan, seeds[0], 0, x, {}, {})
    s, t = np.unravel_index(np.argmax(np.where(finite, g, -np.inf)), g.shape)
    x = np.asarray(history.x[m, s, t])
    named = task.named_values(jnp.asarray(x))
    phi, psi = ({k: float(v) for k, v in named[c].items()} for c in ("phi", "psi"))
    return TunedPoint(
        method=name,
        g=float(g[s, t]),
        g_std=float(history.g_std[m, s, t]),
        seed=seeds[int(s)],
        iteration=int(t if iteration is None else iteration[t]),
        x=x,
        phi=types.MappingProxyType(phi),
        psi=types.MappingProxyType(psi),
        evaluation=int(t),
    )
