"""Fast compile (``--fast-compile``, ``AMPPI_FAST_COMPILE=1``) against the default: the
README's default sweep cold, ``amppi.optim.minimize``'s first call, and how the rows differ.

Run from the repository root::

    .venv/bin/python -m benchmarks.fast_compile --rounds 2 \\
        --out benchmarks/results/fast_compile/fast_compile.md

*Sweep*: ``python -m experiments.sweep`` (pendulum, random and BORE-MLP, 2 seeds, 10
iterations), each run a fresh process on a fresh ``JAX_CACHE_DIR`` (cold: nothing read
from any cache), ``XLA_FLAGS`` and ``AMPPI_FAST_COMPILE`` unset, so that the mode is the
one ``--fast-compile`` gives or not; the rounds alternate which mode goes first. Wall s is
the process's, from outside; compile s and run s the sweep's closing line (run s: the
iterations' time after the programs were built). Each fast run's
results.csv is compared with the default run's of its round: the rows whose g differs
(and the largest relative difference, ``|g_fast - g| / |g|``) and the rows whose x (the
candidate asked) differs; the default runs are compared with each other, and the fast runs
too (each mode must repeat itself).

*minimize*: ``amppi.optim.minimize`` of a 3-d quadratic, 20 evaluations, per method
(``--methods``, default ``gp-homo`` and ``bore-mlp``), twice in one fresh process on a
fresh cache per mode (the Python API's way in: ``AMPPI_FAST_COMPILE=1`` in the
environment before JAX starts); *1st s* is the first call (its compile included), *2nd s*
the same call again, and the best value found in each mode is printed.

The machine and the load average are printed first; the tables go to stdout and, when
``--out`` is given, are appended there.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODES = ("default", "fast")
#: The variables a child must not inherit: the mode is only what the run asks for.
_UNSET = ("XLA_FLAGS", "AMPPI_FAST_COMPILE", "AMPPI_XLA_FLAGS", "JAX_CACHE_DIR")

MINIMIZE = (
    "import json, sys, time\n"
    "import numpy as np\n"
    "import amppi\n"
    "from amppi.optim import minimize\n"
    "def bowl(x):\n"
    "    return float(np.sum((np.asarray(x) - 0.3) ** 2))\n"
    "found = {}\n"
    "for method in sys.argv[1].split(','):\n"
    "    calls = []\n"
    "    for _ in range(2):\n"
    "        start = time.perf_counter()\n"
    "        result = minimize(bowl, [(0.0, 1.0)] * 3, method, budget=20)\n"
    "        calls.append(time.perf_counter() - start)\n"
    "    found[method] = {'first_s': calls[0], 'second_s': calls[1], 'best': result.fun}\n"
    "print(json.dumps(found))\n"
)


def _environment(cache: Path, fast: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in _UNSET}
    env["JAX_CACHE_DIR"] = str(cache)
    if fast:
        env["AMPPI_FAST_COMPILE"] = "1"
    return env


def timed_sweep(fast: bool, folder: Path) -> tuple[float, float, float, float]:
    """``(wall s, compile s, run s, load average at start)`` of the default sweep, cold."""
    load = os.getloadavg()[0]
    argv = [sys.executable, "-m", "experiments.sweep", "--out", str(folder / "out")]
    argv += ["--fast-compile"] if fast else []
    env = _environment(folder / "cache", fast=False)  # the flag alone sets the mode
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"the sweep failed:\n{done.stderr[-2000:]}")
    found = re.findall(r"run ([0-9.]+) s, compile ([0-9.]+) s", done.stderr)
    run_s, compile_s = map(float, found[-1]) if found else (float("nan"),) * 2
    return wall, compile_s, run_s, load


def rows(folder: Path) -> list[dict]:
    with open(folder / "out" / "results.csv", newline="") as file:
        return list(csv.DictReader(file))


def differences(base: list[dict], other: list[dict]) -> tuple[int, int, float, int]:
    """``(rows, rows whose g differs, largest relative difference of g, rows whose x
    differs)`` of two runs' results.csv rows, matched by position (the same cells)."""
    if len(base) != len(other):
        raise ValueError(f"{len(base)} rows against {len(other)}")
    keys = ("system", "method", "seed", "iteration", "batch_index")
    g_differ, x_differ, largest = 0, 0, 0.0
    for a, b in zip(base, other, strict=True):
        if [a[k] for k in keys] != [b[k] for k in keys]:
            raise ValueError(f"rows out of step: {a} against {b}")
        ga, gb = float(a["g"]), float(b["g"])
        if a["g"] != b["g"]:
            g_differ += 1
            largest = max(largest, abs(gb - ga) / max(abs(ga), 1e-12))
        x_differ += a["x"] != b["x"]
    return len(base), g_differ, largest, x_differ


def timed_minimize(fast: bool, methods: str, cache: Path) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", MINIMIZE, methods],
        cwd=ROOT,
        env=_environment(cache, fast),
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise RuntimeError(f"minimize failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--methods", default="gp-homo,bore-mlp", help="minimize's methods")
    parser.add_argument("--out", help="also append the tables to this file")
    args = parser.parse_args(argv)

    from amppi.records import host

    lines = [
        f"Machine: {host.line()}",
        f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())}",
        "",
        "| round | mode | wall s | compile s | run s | load avg |",
        "|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    made: dict[str, list[list[dict]]] = {mode: [] for mode in MODES}
    walls: dict[str, list[float]] = {mode: [] for mode in MODES}
    with tempfile.TemporaryDirectory(prefix="fast_compile_") as scratch:
        for round_ in range(args.rounds):
            order = MODES if round_ % 2 == 0 else MODES[::-1]
            for mode in order:
                folder = Path(scratch) / f"{mode}{round_}"
                wall, compile_s, run_s, load = timed_sweep(mode == "fast", folder)
                made[mode].append(rows(folder))
                walls[mode].append(wall)
                line = (
                    f"| {round_ + 1} | {mode} | {wall:.1f} | {compile_s:.1f} | {run_s:.1f} "
                    f"| {load:.2f} |"
                )
                lines.append(line)
                print(line, flush=True)
        ratios = [f / d for f, d in zip(walls["fast"], walls["default"], strict=True)]
        lines += ["", f"fast / default wall, per round: {', '.join(f'{r:.2f}' for r in ratios)}"]
        lines += ["", "| compared | rows | g differs | largest relative difference | x differs |"]
        lines += ["|---|---|---|---|---|"]
        pairs = [
            (f"fast {r + 1} vs default {r + 1}", made["default"][r], made["fast"][r])
            for r in range(args.rounds)
        ]
        for mode in MODES:
            pairs += [
                (f"{mode} {r + 1} vs {mode} 1", made[mode][0], made[mode][r])
                for r in range(1, args.rounds)
            ]
        for label, base, other in pairs:
            n, g, largest, x = differences(base, other)
            lines.append(f"| {label} | {n} | {g} | {largest:.2%} | {x} |")
        print("\n".join(lines[-len(pairs) - 4 :]), flush=True)

        lines += ["", "| minimize | mode | 1st s | 2nd s | best f |", "|---|---|---|---|---|"]
        for mode in MODES:
            found = timed_minimize(mode == "fast", args.methods, Path(scratch) / f"min_{mode}")
            for method, record in found.items():
                lines.append(
                    f"| {method} | {mode} | {record['first_s']:.2f} | {record['second_s']:.2f} "
                    f"| {record['best']:.6g} |"
                )
                print(lines[-1], flush=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "a") as file:
            file.write("\n".join(lines) + "\n\n")


if __name__ == "__main__":
    main()
