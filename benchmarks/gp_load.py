"""``minimize`` under load: seconds per run of each method, quiet and beside one busy process.

Run from the repository root::

    .venv/bin/python -m benchmarks.gp_load --out benchmarks/results/gp_load/gp_load.md

For each method (the GP ones, with BORE-MLP and TPE as controls), in one process:
``amppi.optim.minimize`` on noisy Hartmann6 (``--budget`` evaluations, noise std 0.1, the
objective in NumPy so that only the optimiser runs in XLA) once untimed (the compile),
``--runs`` times quiet, then ``--runs`` times beside a busy loop the benchmark starts and
stops itself: one single-threaded Python/NumPy process (the load of one other process).
Every run has the same seed, so every run of a method must return the same rows; *rows*
is a digest of its ``xs`` and ``ys`` (compare it between two invocations, before and after
a change, to check that the results stayed bit-identical).

Columns: *first s*: the first run (compile and run); *quiet s* and *loaded s*: the median
seconds of a run after the first (min-max in brackets); *loaded / quiet*: the ratio of
the medians; *CPU s quiet / loaded*: the median CPU seconds this process spent in a run
(every thread: what spinning thread pools burn shows here); *cores quiet / loaded*: the
cores it used on average (CPU over wall seconds, summed over the runs); *busy cores*: the
CPU the busy loop got while the method ran beside it (1.0: a whole core). A method slows by no more
than the share of the CPU it lost when its CPU seconds per run stay the same under load:
its loaded / quiet ratio is then its quiet cores over its loaded cores. More CPU seconds
loaded than quiet is work the load made (threads spinning while they wait for each other).

The first line is the machine; the second the thread settings (``OPENBLAS_THREAD_TIMEOUT``,
``OPENBLAS_NUM_THREADS``, ``PJRT_NPROC``, as this process had them) and the load average
before the first method and after the last, since other processes on the machine take
part of it too. The table goes to stdout and to ``--out``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from amppi.workarounds import xla_flags

xla_flags.configure()

import numpy as np  # noqa: E402

from benchmarks.synthetic import _H6_A, _H6_ALPHA, _H6_P  # noqa: E402

#: The methods timed by default: the four GP-BO variants, then two controls.
METHODS = ("gp-homo", "gp-hetero", "gp-homo-map", "gp-hetero-map", "bore-mlp", "tpe")
#: The thread settings printed under the machine line.
THREAD_SETTINGS = ("OPENBLAS_THREAD_TIMEOUT", "OPENBLAS_NUM_THREADS", "PJRT_NPROC")
#: The other process: one thread, Python and small NumPy arrays (no BLAS call).
BUSY_LOOP = "import numpy as np\nx = np.ones(64)\nwhile True:\n    x = x * 1.0000001 + 1e-9\n"
#: Hartmann6's observation noise (benchmarks.optimisers' "std 0.1").
NOISE_STD = 0.1


def hartmann6_noisy(seed: int = 0) -> Callable[[np.ndarray], float]:
    """Noisy Hartmann6 on ``[0, 1]^6`` in NumPy: ``f(x) + 0.1 e``, ``e`` from ``seed``'s stream."""
    a, p, alpha = np.array(_H6_A), np.array(_H6_P), np.array(_H6_ALPHA)
    rng = np.random.default_rng(seed)

    def value(x: np.ndarray) -> float:
        inner = np.sum(a * (x - p) ** 2, axis=-1)
        return float(-np.sum(alpha * np.exp(-inner)) + NOISE_STD * rng.standard_normal())

    return value


@dataclass(frozen=True)
class Timing:
    """One method: the first run, then wall and CPU seconds of each run, quiet and loaded."""

    method: str
    first_s: float
    quiet_s: tuple[float, ...]
    loaded_s: tuple[float, ...]
    quiet_cpu_s: tuple[float, ...]
    loaded_cpu_s: tuple[float, ...]
    busy_cores: float
    rows: str  # digest of xs and ys
    same_rows: bool  # every run returned the first run's rows


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _process_cpu_s(pid: int) -> float:
    """CPU seconds of process ``pid`` so far (``/proc/PID/stat``: utime + stime)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_busy_loop() -> subprocess.Popen:
    """Start :data:`BUSY_LOOP` in a new interpreter (one thread; its BLAS at one thread)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen([sys.executable, "-c", BUSY_LOOP], env=env)
    time.sleep(0.5)  # past its start
    return process


def stop_busy_loop(process: subprocess.Popen) -> None:
    process.kill()
    process.wait()


def time_method(method: str, runs: int, budget: int, seed: int = 0) -> Timing:
    """The first run, ``runs`` quiet, then ``runs`` beside :func:`start_busy_loop`'s process."""
    from amppi.optim import minimize

    def one():
        return minimize(hartmann6_noisy(seed), [(0.0, 1.0)] * 6, method, budget=budget, seed=seed)

    start = time.perf_counter()
    first = one()
    first_s = time.perf_counter() - start
    expected = (first.xs.tobytes(), first.ys.tobytes())
    same = True
    walls: dict[str, list[float]] = {"quiet": [], "loaded": []}
    cpus: dict[str, list[float]] = {"quiet": [], "loaded": []}
    busy_cores = float("nan")
    for load in ("quiet", "loaded"):
        busy = start_busy_loop() if load == "loaded" else None
        busy_cpu, busy_start = (_process_cpu_s(busy.pid), time.perf_counter()) if busy else (0, 0)
        try:
            for _ in range(runs):
                cpu, start = _cpu_s(), time.perf_counter()
                result = one()
                walls[load].append(time.perf_counter() - start)
                cpus[load].append(_cpu_s() - cpu)
                same &= (result.xs.tobytes(), result.ys.tobytes()) == expected
            if busy:
                busy_cores = (_process_cpu_s(busy.pid) - busy_cpu) / (
                    time.perf_counter() - busy_start
                )
        finally:
            if busy:
                stop_busy_loop(busy)
    return Timing(
        method,
        first_s,
        tuple(walls["quiet"]),
        tuple(walls["loaded"]),
        tuple(cpus["quiet"]),
        tuple(cpus["loaded"]),
        busy_cores,
        hashlib.sha1(b"".join(expected)).hexdigest()[:10],
        same,
    )


def _spread(values: tuple[float, ...]) -> str:
    return f"{statistics.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"


def _cores(cpu_s: tuple[float, ...], wall_s: tuple[float, ...]) -> float:
    """The cores a method used on average: its CPU seconds over its wall seconds."""
    return sum(cpu_s) / sum(wall_s)


def table(timings: list[Timing]) -> list[str]:
    """The markdown table of :class:`Timing` rows (the module docstring's columns)."""
    lines = [
        "| method | first s | quiet s | loaded s | loaded / quiet | CPU s quiet / loaded "
        "| cores quiet / loaded | busy cores | rows |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t in timings:
        ratio = statistics.median(t.loaded_s) / statistics.median(t.quiet_s)
        cpu = f"{statistics.median(t.quiet_cpu_s):.2f} / {statistics.median(t.loaded_cpu_s):.2f}"
        cores = f"{_cores(t.quiet_cpu_s, t.quiet_s):.2f} / {_cores(t.loaded_cpu_s, t.loaded_s):.2f}"
        rows = t.rows if t.same_rows else f"{t.rows} (runs differ)"
        lines.append(
            f"| {t.method} | {t.first_s:.1f} | {_spread(t.quiet_s)} | {_spread(t.loaded_s)} "
            f"| {ratio:.2f} | {cpu} | {cores} | {t.busy_cores:.2f} | {rows} |"
        )
    return lines


def thread_settings() -> str:
    """The thread settings this process has (``unset`` where the variable is not set)."""
    return ", ".join(f"{name}={os.environ.get(name, 'unset')}" for name in THREAD_SETTINGS)


def _load_average() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "unknown"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated")
    parser.add_argument("--runs", type=int, default=3, help="timed runs per load, after the first")
    parser.add_argument("--budget", type=int, default=50, help="evaluations per run")
    parser.add_argument("--out", help="also append the table to this file")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be at least 1")

    from benchmarks.common import emit_table, machine

    methods = [m for m in args.methods.split(",") if m]
    heading = machine(f"gp_load --methods {','.join(methods)} --runs {args.runs}")
    before = _load_average()
    timings = []
    for method in methods:
        timings.append(time_method(method, args.runs, args.budget))
        print(f"{method}: done", file=sys.stderr, flush=True)
    settings = f"{thread_settings()}; load average {before} before, {_load_average()} after"
    emit_table([heading, settings, "", *table(timings)], args.out)


if __name__ == "__main__":
    main()
