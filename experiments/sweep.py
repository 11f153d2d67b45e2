"""``python -m experiments.sweep``: adaptive MPPI tuned by each optimiser on the paper's systems.

For each system, the unfinished (method, seed) cells run as one jitted run: the
outer loop of Algorithm 3 is a ``lax.scan`` over iterations, the methods run in
lock-step (their candidates evaluated in one batched call) and the seeds are a
``vmap``. The run advances in compiled chunks of ``--chunk-iterations``; after each,
its carry and history are checkpointed atomically to ``OUT/checkpoints/``, so a
killed sweep loses at most the chunk in flight and a rerun into the same folder
resumes bit-identically. ``--time-budget SECONDS`` stops between chunks, before the
one that would cross the budget, with exit status 3 (:data:`EXIT_TIME_BUDGET`):
rerun the same command to go on. Each finished cell is written atomically to
``OUT/cells/`` with a record of its settings; a rerun skips finished cells, and
refuses (naming the fields) a cell or checkpoint made under other settings
(:mod:`experiments.provenance`). At the end ``results.csv``, ``manifest.json``,
``figure3.png`` and ``table2.md`` are (re)written from every finished cell.

Every method of a seed starts from the same initial design (``--num-initial`` points,
``--initial-design uniform`` or ``worst``; see :func:`amppi.loop.make_chunked_run`), so
the first iterations of Figure 3 coincide across methods.

Example: ``python -m experiments.sweep --systems pendulum --methods random,bore-mlp``.

Executors (``--executor``, see :mod:`experiments.executors`): ``local`` (default) runs
the groups here, one after another, each sharded over this host's devices (the seeds
split across them); ``ray --address ADDR`` sends every (system, method, seed) cell as
a task to a running Ray cluster (``pip install 'amppi[ray]'``; ADDR as ``ray.init``
takes it: ``HOST:PORT``, ``ray://HOST:10001``, ``auto``, or ``local`` to start a
private instance on this machine), writing into ``--out`` on a shared file system.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path

from amppi import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi import envs, sharding  # noqa: E402
from amppi.envs.base import Task  # noqa: E402
from amppi.loop import (  # noqa: E402
    INITIAL_DESIGNS,
    EvalConfig,
    RunResult,
    decode,
    design_size,
    make_chunked_run,
)
from amppi.optim import registry as optim  # noqa: E402
from experiments import (  # noqa: E402
    checkpoint,
    executors,
    plots,
    provenance,
    results,
    watchdog,
)

__all__ = [
    "EXIT_TIME_BUDGET",
    "SweepConfig",
    "TimeBudgetReached",
    "main",
    "parse_args",
    "run_sweep",
    "settings",
]

DEFAULT_METHODS = ("random", "bore-mlp")
EXIT_TIME_BUDGET = 3  # the exit status of a sweep stopped by --time-budget (rerun to resume)


class TimeBudgetReached(Exception):
    """The sweep stopped between chunks: the next one would have crossed ``--time-budget``."""


@functools.cache
def _task(system: str) -> Task:
    """The system's task, built once per process (an MJX system loads its model)."""
    return envs.make(system)


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs; every field has a command-line flag of the same name."""

    systems: tuple[str, ...] = ("pendulum",)
    methods: tuple[str, ...] = DEFAULT_METHODS
    seeds: int = 2
    iterations: int = 10
    num_episodes: int = 10
    num_samples: int | None = None
    horizon: int | None = None
    episode_length: int | None = None
    out: str = "runs/default"
    options: tuple[tuple[str, str, object], ...] = field(default_factory=tuple)
    progress: bool = True
    executor: str = "local"
    address: str | None = None
    stall_timeout: float = 900.0
    chunk_iterations: int = 5
    time_budget: float | None = None
    num_initial: int = 5
    initial_design: str = "uniform"

    def __post_init__(self) -> None:
        for name, valid in (("systems", envs.NAMES), ("methods", optim.NAMES)):
            chosen = getattr(self, name)
            if not chosen:
                raise ValueError(f"--{name} must name at least one of: {', '.join(valid)}")
            unknown = [c for c in chosen if c not in valid]
            if unknown:
                raise ValueError(
                    f"unknown {name[:-1]} {', '.join(map(repr, unknown))}; "
                    f"valid names: {', '.join(valid)}"
                )
            if len(set(chosen)) != len(chosen):
                raise ValueError(f"--{name} lists a name twice: {', '.join(chosen)}")
        for name in ("seeds", "iterations", "num_episodes", "chunk_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(
                    f"--{name.replace('_', '-')} must be an integer >= 1, got {value!r}"
                )
        for name in ("num_samples", "horizon", "episode_length"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(
                    f"--{name.replace('_', '-')} must be an integer >= 1, got {value!r}"
                )
        if not (isinstance(self.stall_timeout, int | float) and self.stall_timeout >= 0):
            raise ValueError(f"--stall-timeout must be >= 0 seconds, got {self.stall_timeout!r}")
        if self.time_budget is not None:
            if not (isinstance(self.time_budget, int | float) and self.time_budget > 0):
                raise ValueError(f"--time-budget must be > 0 seconds, got {self.time_budget!r}")
            if self.executor != "local":
                raise ValueError("--time-budget applies to --executor local only")
        if ".." in Path(self.out).parts:
            raise ValueError(f"--out must not contain '..' components, got {self.out!r}")
        if self.executor not in executors.NAMES:
            raise ValueError(
                f"unknown executor {self.executor!r}; valid names: {', '.join(executors.NAMES)}"
            )
        if self.executor == "ray" and not self.address:
            raise ValueError(
                "--executor ray needs --address: HOST:PORT or ray://HOST:10001 of a running "
                "cluster, 'auto' for the one this machine belongs to, or 'local' to start one"
            )
        for method, key, _ in self.options:
            if method not in self.methods:
                raise ValueError(
                    f"--set {method}.{key}: {method!r} is not among --methods "
                    f"({', '.join(self.methods)})"
                )
            if key == "num_initial" and self.num_initial > 0:
                raise ValueError(
                    f"--set {method}.num_initial: the initial design is shared by every "
                    "method; set its size with --num-initial (0: each method its own)"
                )
        if self.initial_design not in INITIAL_DESIGNS:
            raise ValueError(
                f"--initial-design must be one of {', '.join(INITIAL_DESIGNS)}, "
                f"got {self.initial_design!r}"
            )
        if isinstance(self.num_initial, bool) or not isinstance(self.num_initial, int):
            raise ValueError(f"--num-initial must be an integer >= 0, got {self.num_initial!r}")
        if self.num_initial < 0 or self.design_size() > self.iterations:
            raise ValueError(
                f"--num-initial must be between 0 and --iterations ({self.iterations}), "
                f"got {self.num_initial}"
            )
        self._check_optimisers()

    def design_size(self) -> int:
        """The iterations of the shared initial design (see :func:`amppi.loop.design_size`)."""
        return design_size(max(self.num_initial, 0), self.initial_design)

    def factory_options(self, method: str) -> dict:
        """The method's ``--set`` options, and ``num_initial`` of the shared initial design."""
        shared = {"num_initial": self.design_size()} if self.num_initial > 0 else {}
        return {**self.method_options(method), **shared}

    def _check_optimisers(self) -> None:
        """Build every method for every system now, so a bad option fails before any compute."""
        for method in self.methods:
            options = self.method_options(method)
            for system in self.systems:
                try:
                    dim = _task(system).space.ndim
                    optim.make(method, dim, self.iterations, **self.factory_options(method))
                except (TypeError, ValueError) as error:
                    given = " ".join(f"--set {method}.{k}={v!r}" for k, v in options.items())
                    raise ValueError(f"{method}{f' ({given})' if given else ''}: {error}") from None

    def method_options(self, method: str) -> dict:
        return {key: value for m, key, value in self.options if m == method}

    def eval_config(self) -> EvalConfig:
        return EvalConfig(
            num_samples=self.num_samples,
            horizon=self.horizon,
            num_episodes=self.num_episodes,
            episode_length=self.episode_length,
        )


def _names(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _option(text: str) -> tuple[str, str, object]:
    head, sep, value = text.partition("=")
    method, dot, key = head.partition(".")
    if not (sep and dot and method and key):
        raise argparse.ArgumentTypeError(f"expected METHOD.KEY=VALUE, got {text!r}")
    return method, key, optim.option_value(value)


def parse_args(argv: list[str] | None = None) -> SweepConfig:
    """Parse the command line into a validated :class:`SweepConfig` (exit 2 on bad input)."""
    parser = argparse.ArgumentParser(
        prog="python -m experiments.sweep",
        description="Tune MPPI's temperature, noise and Gamma model distribution with each "
        "optimiser on the paper's systems (Algorithm 3), and write results, Figure 3 and Table 2.",
    )
    defaults = SweepConfig()
    parser.add_argument(
        "--systems",
        type=_names,
        default=defaults.systems,
        help=f"comma-separated systems, from: {', '.join(envs.NAMES)} (default: pendulum)",
    )
    parser.add_argument(
        "--methods",
        type=_names,
        default=defaults.methods,
        help=f"comma-separated optimisers, from: {', '.join(optim.NAMES)} "
        f"(default: {','.join(DEFAULT_METHODS)}); 'all' selects every one",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=defaults.seeds,
        help="number of seeds, run as seeds 0..N-1 (default: %(default)s)",
    )
    parser.add_argument(
        "--iterations",
        type=int,
        default=defaults.iterations,
        help="evaluations per run, n in Algorithm 3 (paper: 50; default: %(default)s)",
    )
    parser.add_argument(
        "--num-episodes",
        type=int,
        default=defaults.num_episodes,
        help="episodes n_e averaged per evaluation of g (paper section 5.4: 10)",
    )
    parser.add_argument(
        "--num-samples",
        type=int,
        default=None,
        help="MPPI rollouts K per control step (default: Table 1's M per system)",
    )
    parser.add_argument(
        "--horizon", type=int, default=None, help="MPPI horizon T (default: Table 1's per system)"
    )
    parser.add_argument(
        "--episode-length",
        type=int,
        default=None,
        help="control steps per episode (default: 200; Panda 480)",
    )
    parser.add_argument(
        "--out",
        default=defaults.out,
        help="output folder; a rerun into it skips finished cells (default: %(default)s)",
    )
    parser.add_argument(
        "--set",
        dest="options",
        type=_option,
        action="append",
        default=[],
        metavar="METHOD.KEY=VALUE",
        help="an optimiser option, e.g. --set bore-mlp.epochs=200 (repeatable)",
    )
    parser.add_argument(
        "--no-progress", dest="progress", action="store_false", help="do not show progress bars"
    )
    parser.add_argument(
        "--executor",
        choices=executors.NAMES,
        default=defaults.executor,
        help="local: run here, sharded over this host's devices; ray: one task per cell on a "
        "Ray cluster (default: %(default)s)",
    )
    parser.add_argument(
        "--stall-timeout",
        type=float,
        default=defaults.stall_timeout,
        metavar="SECONDS",
        help="restart the sweep (it resumes) when no iteration has finished for this long (or "
        "10x the longest iteration so far) while the process sat idle: jaxlib's CPU runtime "
        "can hang in a long scan; 0 never restarts (default: %(default)s)",
    )
    parser.add_argument(
        "--num-initial",
        type=int,
        default=defaults.num_initial,
        metavar="N",
        help="initial design: N uniform points per seed, the same for every method, evaluated "
        "once and told to each before its first ask; 0: each method draws its own "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--initial-design",
        choices=INITIAL_DESIGNS,
        default=defaults.initial_design,
        help="uniform: the N points are the first N iterations; worst: of the N points only "
        "the one with the lowest g is told, as iteration 0, so every method starts at the "
        "same worst point (the paper's Figure 3) (default: %(default)s)",
    )
    parser.add_argument(
        "--chunk-iterations",
        type=int,
        default=defaults.chunk_iterations,
        metavar="N",
        help="iterations per compiled chunk; the run's carry is checkpointed after each, so a "
        "killed or stopped sweep resumes from its last chunk (default: %(default)s)",
    )
    parser.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop cleanly after the last chunk that fits in this many seconds (estimated "
        f"from the chunks so far), with exit status {EXIT_TIME_BUDGET}; rerun the same command "
        "to resume",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="the Ray cluster for --executor ray: HOST:PORT, ray://HOST:10001, 'auto' (the "
        "cluster this machine belongs to) or 'local' (start a private one for this run)",
    )
    args = parser.parse_args(argv)
    if args.methods == ("all",):
        args.methods = optim.NAMES
    try:
        return SweepConfig(**{**vars(args), "options": tuple(args.options)})
    except ValueError as error:
        parser.error(str(error))


def _device_description() -> dict:
    devices = jax.devices()
    return {
        "backend": jax.default_backend(),
        "devices": [d.device_kind for d in devices],
        "host": platform.node(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
    }


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def _git_revision() -> dict:
    """HEAD, and whether tracked files differ from it (a copied tree can carry a stale .git)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"commit": _git("rev-parse", "HEAD"), "dirty": None if status is None else bool(status)}


def _versions() -> dict:
    names = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "numpyro", "chex", "numpy")
    found = {}
    for name in names:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


class _Progress:
    """A tqdm bar (with its ETA) fed by the scan's per-iteration host callback.

    ``finished[t]`` is the run time, in seconds, at which iteration ``t`` finished:
    time spent running chunks, summed over every process that worked on the run
    (compilation and checkpoint writes excluded).
    """

    def __init__(self, total: int, label: str, enabled: bool):
        from tqdm import tqdm

        self.finished = np.full(total, np.nan)
        self.bar = tqdm(total=total, desc=label, disable=not enabled, file=sys.stderr)
        self.offset = 0.0
        self.start = time.perf_counter()

    guard: watchdog.StallWatchdog | None = None  # beaten on every finished iteration

    def resume(self, elapsed: np.ndarray) -> None:
        """Take over the finish times of the iterations already done; start the clock."""
        done = len(elapsed)
        self.finished[:done] = elapsed
        self.bar.n = self.bar.last_print_n = done
        self.bar.refresh()
        self.restart(float(elapsed[-1]) if done else 0.0)

    def restart(self, offset: float) -> None:
        """Start the clock at ``offset`` run seconds (after compilation); the ETA afresh."""
        self.offset = offset
        self.bar.reset(total=self.bar.total)
        self.bar.update(int(np.sum(np.isfinite(self.finished))))
        self.start = time.perf_counter()

    def now(self) -> float:
        return self.offset + time.perf_counter() - self.start

    def __call__(self, t) -> None:
        if self.guard is not None:
            self.guard.beat()
        now = self.now()
        for index in np.atleast_1d(np.asarray(t)):
            if np.isnan(self.finished[index]):
                self.finished[index] = now
                self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


class _Budget:
    """``--time-budget``: whether the next chunk may start, from the chunk times so far.

    Every process runs at least one chunk (so that rerunning always makes progress);
    after that, a chunk starts only if the seconds since the sweep started plus its
    estimate (its iterations at the slowest rate per iteration measured so far in this
    group) stay within the budget. Without an estimate (a new group), it starts while
    the budget is not spent.
    """

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self.start = time.perf_counter()
        self.ran_a_chunk = False

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def allows(self, estimate_s: float | None) -> bool:
        if self.seconds is None or not self.ran_a_chunk:
            return True
        if estimate_s is None:
            return self.elapsed() < self.seconds
        return self.elapsed() + estimate_s <= self.seconds


def _cell_rows(
    task, system, method, seed, result: RunResult, m: int, s: int, elapsed
) -> list[dict]:
    """The rows of one (method, seed) cell out of a batched run's result."""
    x = np.asarray(result.x[s, m])
    params, psi = jax.vmap(lambda point: decode(task, point))(jnp.asarray(x))
    rows = []
    for t in range(x.shape[0]):
        phi = {"temperature": float(params.temperature[t]), "noise_std": float(params.noise_std[t])}
        named_psi = {}
        for p, name in enumerate(task.theta_names):
            named_psi[f"{name}_mean"] = float(psi.mean[t, p])
            named_psi[f"{name}_std"] = float(psi.std[t, p])
        rows.append(
            {
                "system": system,
                "method": method,
                "seed": seed,
                "iteration": t,
                "g": float(result.g[s, m, t]),
                "g_std": float(result.g_std[s, m, t]),
                "x": json.dumps([float(v) for v in x[t]]),
                "phi": json.dumps(phi),
                "psi": json.dumps(named_psi),
                "nonfinite_rollouts": int(result.nonfinite_rollouts[s, m, t]),
                "kept_plan_steps": int(result.kept_plan_steps[s, m, t]),
                "elapsed_s": float(elapsed[t]),
            }
        )
    return rows


@dataclass(frozen=True)
class Group:
    """Cells computed by one compiled run: ``methods`` in lock-step x vmapped ``seeds``.

    ``cells`` are the (method, seed) pairs to write; the product may hold more, whose
    results are identical to their finished files and are not rewritten. ``name``
    places the group's checkpoint (``OUT/checkpoints/<name>.npz``): the system, or the
    system and method, or the cell, as the grouping decided.
    """

    system: str
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    cells: tuple[tuple[str, int], ...]
    name: str = ""


def plan_groups(config: SweepConfig, out_dir: Path, grouping: str = "system") -> list[Group]:
    """The unfinished cells, grouped: ``system`` (all of a system's cells in one call),
    ``method`` (one call per system and method) or ``cell`` (one call per cell)."""
    groups = []
    for system in config.systems:
        missing = [
            (method, seed)
            for method in config.methods
            for seed in range(config.seeds)
            if not results.cell_path(out_dir, system, method, seed).exists()
        ]
        if grouping == "cell":
            parts = [([cell], f"{system}/{cell[0]}/seed{cell[1]}") for cell in missing]
        elif grouping == "method":
            parts = [([c for c in missing if c[0] == m], f"{system}/{m}") for m in config.methods]
        elif grouping == "system":
            parts = [(missing, system)]
        else:
            raise ValueError(f"grouping must be 'system', 'method' or 'cell', got {grouping!r}")
        for part, name in parts:
            if part:
                methods = tuple(m for m in config.methods if any(c[0] == m for c in part))
                seeds = tuple(sorted({seed for _, seed in part}))
                groups.append(Group(system, methods, seeds, tuple(part), name))
    return groups


def settings(config: SweepConfig, system: str, methods: Sequence[str]) -> dict:
    """The settings record of a run of ``methods`` on ``system``: all that shapes its numbers.

    The system's Task fields (Table 1 ranges, true theta, default sizes), the
    evaluation sizes in effect, the iterations, and each method's random stream and
    ``--set`` options (:mod:`experiments.provenance` compares records on resume).
    Chunking, progress, executors and the watchdog do not change a number and are
    not part of it.
    """
    task = _task(system)
    evaluation = config.eval_config()
    return provenance.jsonable(
        {
            "system": {
                f.name: getattr(task, f.name) for f in dataclasses.fields(task) if f.name != "env"
            },
            "evaluation": {
                "num_samples": evaluation.num_samples or task.num_samples,
                "horizon": evaluation.horizon or task.horizon,
                "num_episodes": evaluation.num_episodes or task.num_episodes,
                "episode_length": evaluation.episode_length or task.episode_length,
            },
            "iterations": config.iterations,
            "initial_design": {"num_initial": config.num_initial, "kind": config.initial_design},
            "methods": {
                m: {"id": optim.NAMES.index(m), "options": config.method_options(m)}
                for m in methods
            },
        }
    )


def _code() -> dict:
    return {"amppi_sha256": provenance.code_fingerprint(), "git": _git_revision()}


def cell_record(config: SweepConfig, system: str, method: str, seed: int) -> dict:
    """What a finished cell's JSON holds: its settings (compared on resume) and provenance."""
    return {
        "cell": {"system": system, "method": method, "seed": seed},
        "settings": settings(config, system, (method,)),
        "code": _code(),
        "versions": _versions(),
        "device": _device_description(),
    }


def check_finished_cells(config: SweepConfig, out_dir: Path) -> None:
    """Validate every finished cell of the sweep before any compute.

    Raises:
        ResultsError: a cell is corrupt, has no settings record, or was computed
            under settings other than ``config``'s (the differing fields named).
    """
    other_code = []
    for system in config.systems:
        for method in config.methods:
            expected = settings(config, system, (method,))
            for seed in range(config.seeds):
                path = results.cell_path(out_dir, system, method, seed)
                if not path.exists():
                    continue
                results.read_cell(path, system, method, seed, config.iterations)
                record = results.read_settings(path)
                found = provenance.differences(record.get("settings", {}), expected)
                if found:
                    raise results.ResultsError(
                        f"{path}: computed under other settings than this run's: "
                        f"{'; '.join(found)}. Rerun with the settings it was made with, "
                        "use another --out, or delete the cell to recompute it"
                    )
                if record.get("code", {}).get("amppi_sha256") != provenance.code_fingerprint():
                    other_code.append(path)
    if other_code:
        print(
            f"warning: {len(other_code)} finished cell(s) were computed by other amppi code "
            f"(e.g. {other_code[0]}); they are kept, and each cell's JSON names its code",
            file=sys.stderr,
        )


def checkpoint_path(out_dir: Path, group: Group) -> Path:
    return out_dir / "checkpoints" / f"{group.name or group.system}.npz"


def _cells_finished(out_dir: Path, system: str, methods, seeds) -> bool:
    return all(results.cell_path(out_dir, system, m, s).exists() for m in methods for s in seeds)


def _resume_from(config: SweepConfig, group: Group, out_dir: Path) -> dict | None:
    """The manifest of the group's checkpoint if the run can go on from it, else ``None``.

    A checkpoint of this group's methods and seeds, made by this code under these
    settings, is resumed. A finished one (every iteration done, killed while its cells
    were written) serves any group whose cells it holds. A finished one whose cells are
    all written is stale and deleted. Anything else is refused.

    Raises:
        CheckpointError: unreadable, or made under other settings, code, methods or
            seeds (every difference named).
    """
    path = checkpoint_path(out_dir, group)
    if not path.exists():
        return None
    manifest = checkpoint.read_manifest(path)
    methods, seeds = tuple(manifest["methods"]), tuple(manifest["seeds"])
    shared = [m for m in methods if m in group.methods]
    recorded = dict(manifest["settings"])
    recorded["methods"] = {m: v for m, v in recorded["methods"].items() if m in shared}
    found = provenance.differences(recorded, settings(config, group.system, shared))
    if manifest["code"]["amppi_sha256"] != provenance.code_fingerprint():
        found.append(
            f"code: amppi sources {manifest['code']['amppi_sha256'][:12]} there, "
            f"{provenance.code_fingerprint()[:12]} now (git {manifest['code']['git']} there)"
        )
    complete = manifest["iteration"] == config.iterations
    holds = set(group.methods) <= set(methods) and set(group.seeds) <= set(seeds)
    if not found and ((methods, seeds) == (group.methods, group.seeds) or (complete and holds)):
        return manifest
    if not found and complete and _cells_finished(out_dir, group.system, methods, seeds):
        _remove_checkpoint(out_dir, path)
        return None
    if (methods, seeds) != (group.methods, group.seeds):
        found.append(
            f"methods {list(methods)} x seeds {list(seeds)} there, "
            f"{list(group.methods)} x {list(group.seeds)} now (the unfinished cells)"
        )
    raise checkpoint.CheckpointError(
        f"{path}: checkpoint of another run, at iteration {manifest['iteration']} of "
        f"{manifest['iterations']}: {'; '.join(found)}. Rerun with the settings it was made "
        "with to finish it, or delete it to start this group from iteration 0"
    )


def _remove_checkpoint(out_dir: Path, path: Path) -> None:
    """Delete a finished group's checkpoint and the folders it leaves empty."""
    path.unlink()
    folder, root = path.parent, out_dir / "checkpoints"
    while folder.is_relative_to(root) and not any(folder.iterdir()):
        folder.rmdir()
        if folder == root:
            break
        folder = folder.parent


def _chunk_sizes(remaining: int, chunk: int) -> list[int]:
    """Full chunks, then the remainder: at most two compiled shapes."""
    return [chunk] * (remaining // chunk) + ([remaining % chunk] if remaining % chunk else [])


def _host(tree, count: int):
    """The first ``count`` batch entries of a (padded, sharded) pytree, on the host."""
    return jax.device_get(jax.tree.map(lambda leaf: leaf[:count], tree))


def run_group(
    config: SweepConfig,
    group: Group,
    out_dir: Path,
    on_stall: Callable[[float], None] | None = None,
    budget: _Budget | None = None,
) -> dict:
    """Compute one group chunk by chunk, checkpointing after each, and write its cells.

    Resumes from the group's checkpoint where there is one (see :func:`_resume_from`).
    With ``on_stall``, a :class:`~experiments.watchdog.StallWatchdog` calls it when no
    iteration finishes for ``config.stall_timeout`` seconds (or 10x the longest).

    Returns:
        The group's timing for the manifest.

    Raises:
        TimeBudgetReached: ``budget`` does not allow the next chunk; the checkpoint
            holds every chunk done.
        CheckpointError: the checkpoint cannot be resumed.
    """
    budget = _Budget(None) if budget is None else budget
    path = checkpoint_path(out_dir, group)
    if not budget.allows(None):
        raise TimeBudgetReached(f"{group.system} not started")
    manifest = _resume_from(config, group, out_dir)
    methods, seeds = (
        (group.methods, group.seeds)
        if manifest is None
        else (tuple(manifest["methods"]), tuple(manifest["seeds"]))
    )
    task = _task(group.system)
    optimisers = [
        optim.make(m, task.space.ndim, config.iterations, **config.factory_options(m))
        for m in methods
    ]
    method_ids = [optim.NAMES.index(m) for m in methods]
    label = f"{group.system} ({len(methods)} methods x {len(seeds)} seeds)"
    progress = _Progress(config.iterations, label, config.progress)
    chunks = make_chunked_run(
        task,
        optimisers,
        method_ids,
        config.iterations,
        config.eval_config(),
        progress,
        config.num_initial,
        config.initial_design,
    )
    mesh = sharding.local_mesh()
    seed_keys = jnp.stack([jax.random.key(s) for s in seeds])
    keys = sharding.shard_batch(seed_keys, mesh)
    record = {
        "settings": settings(config, group.system, methods),
        "methods": list(methods),
        "seeds": list(seeds),
        "code": _code(),
        "iterations": config.iterations,
        "devices": [d.device_kind for d in jax.devices()],
    }

    def save(carry, history, elapsed) -> None:
        done = history.g.shape[2]
        checkpoint.save(
            path, _host(carry, len(seeds)), history, elapsed, record | {"iteration": done}
        )

    start = time.perf_counter()
    if manifest is None:
        init = jax.jit(sharding.sharded_vmap(chunks.init, mesh)).lower(keys).compile()
        compile_s, resumed_at = time.perf_counter() - start, 0.0
        progress.restart(0.0)
        carry, design = init(keys)
        history = _host(design, len(seeds))
        progress.finished[: chunks.design_size] = progress.now()
        elapsed = progress.finished[: chunks.design_size].copy()
        save(carry, history, elapsed)
        pause = time.perf_counter()
        budget.ran_a_chunk |= chunks.design_size > 0
    else:
        template, _ = jax.eval_shape(jax.vmap(chunks.init), seed_keys)
        host_carry, history, elapsed, _ = checkpoint.load(path, template)
        carry = sharding.shard_batch(host_carry, mesh)
        compile_s, pause = 0.0, time.perf_counter()
        resumed_at = float(elapsed[-1]) if len(elapsed) else 0.0
    done = history.g.shape[2]
    sizes = _chunk_sizes(config.iterations - done, config.chunk_iterations)
    compiled = {
        n: jax.jit(sharding.sharded_vmap(functools.partial(chunks.advance, n=n), mesh))
        .lower(carry)
        .compile()
        for n in sorted(set(sizes))
    }
    compile_s += time.perf_counter() - pause
    progress.resume(elapsed)
    if on_stall is not None and config.stall_timeout > 0:
        progress.guard = watchdog.StallWatchdog(config.stall_timeout, on_stall).start()
    rate = None  # the slowest seconds per iteration of this group's chunks so far
    try:
        for n in sizes:
            if not budget.allows(None if rate is None else rate * n):
                raise TimeBudgetReached(
                    f"{group.system} stopped after iteration {done} of {config.iterations}; "
                    f"its checkpoint is {path}"
                )
            chunk_start = time.perf_counter()
            carry, chunk = compiled[n](carry)
            chunk = _host(chunk, len(seeds))
            rate = max(rate or 0.0, (time.perf_counter() - chunk_start) / n)
            budget.ran_a_chunk = True
            history = RunResult(
                *(np.concatenate(parts, axis=2) for parts in zip(history, chunk, strict=True))
            )
            done += n
            elapsed = progress.finished[:done].copy()
            save(carry, history, elapsed)
    finally:
        if progress.guard is not None:
            progress.guard.stop()
        progress.close()
    run_s = progress.now() - resumed_at
    for m, method in enumerate(methods):
        for s, seed in enumerate(seeds):
            if (method, seed) in group.cells:
                rows = _cell_rows(task, group.system, method, seed, history, m, s, elapsed)
                results.write_cell(
                    results.cell_path(out_dir, group.system, method, seed),
                    rows,
                    cell_record(config, group.system, method, seed),
                )
    _remove_checkpoint(out_dir, path)
    return {
        "system": group.system,
        "methods": list(methods),
        "seeds": list(seeds),
        "compile_s": compile_s,
        "run_s": run_s,
    }


def run_sweep(config: SweepConfig, on_stall: Callable[[float], None] | None = None) -> list[dict]:
    """Run (or resume) the sweep and write results, manifest, Figure 3 and Table 2.

    ``on_stall(idle_seconds)`` is called if a local group's run stops making progress
    (``python -m experiments.sweep`` restarts itself; see :mod:`experiments.watchdog`).

    Raises:
        ResultsError: a finished cell or a checkpoint is corrupt or belongs to other
            settings (nothing is computed then).
        TimeBudgetReached: ``config.time_budget`` stopped the sweep between chunks.
    """
    budget = _Budget(config.time_budget)
    out_dir = Path(config.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    results.remove_stale_temporaries(out_dir)
    manifest_path = out_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    timings = manifest.get("timings", {})
    cells = [(s, m, k) for s in config.systems for m in config.methods for k in range(config.seeds)]
    check_finished_cells(config, out_dir)  # before spending compute
    groups = plan_groups(config, out_dir, executors.GROUPING[config.executor])
    # tqdm bars in Ray workers would interleave in the driver's log: it shows one bar of cells
    worker_config = (
        config if config.executor == "local" else dataclasses.replace(config, progress=False)
    )
    work = functools.partial(
        run_group,
        worker_config,
        out_dir=out_dir.resolve(),
        on_stall=on_stall if config.executor == "local" else None,
        budget=budget if config.executor == "local" else None,
    )
    for timing in executors.run(config.executor, work, groups, config.address, config.progress):
        timings.setdefault(timing["system"], []).append(timing)
    rows = results.merge_cells(out_dir, cells, config.iterations)
    manifest = {
        "config": asdict(config),
        "versions": _versions(),
        "device": _device_description(),
        "git_revision": _git_revision(),
        "code": _code(),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "timings": timings,
    }
    results.write_atomic(manifest_path, json.dumps(manifest, indent=2, default=str) + "\n")
    plots.figure3(rows, out_dir / "figure3.png")
    results.write_atomic(out_dir / "table2.md", plots.table2(rows))
    return rows


def main(argv: list[str] | None = None) -> None:
    """The command line; exit status 0 done, 1 error, 2 bad arguments, 3 time budget."""
    argv = sys.argv[1:] if argv is None else list(argv)
    config = parse_args(argv)
    jax.config.update("jax_compilation_cache_dir", os.environ.get("JAX_CACHE_DIR", ".jax_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    print(
        f"device: {jax.default_backend()} {[d.device_kind for d in jax.devices()]}", file=sys.stderr
    )
    try:
        run_sweep(config, on_stall=functools.partial(watchdog.restart_sweep, argv))
    except results.ResultsError as error:
        sys.exit(f"error: {error}")
    except TimeBudgetReached as stop:
        print(
            f"\ntime budget of {config.time_budget:g} s reached: {stop}. Rerun the same command "
            f"to resume:\n  python -m experiments.sweep {shlex.join(argv)}",
            file=sys.stderr,
        )
        sys.exit(EXIT_TIME_BUDGET)
    print(f"results, figure3.png and table2.md in {config.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
