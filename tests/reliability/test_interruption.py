"""SIGKILL a sweep at four moments; the rerun loses no cell, duplicates none, leaves no temp files.

A run that stalls restarts itself through the watchdog and ends with the same rows; a
run stopped by ``--time-budget`` exits with its status and resumes from its checkpoint;
a run sent SIGINT or SIGTERM stops at its next checkpoint, says how to resume and exits
130 / 143.

Faults are injected from outside the package: a driver process patches a function so
that it kills its own process with SIGKILL at a chosen moment, then runs the sweep.
"""

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study import checkpoint, sweep

ARGS = (
    "--systems pendulum --methods random --seeds 4 --iterations 3 --num-initial 1 --num-episodes 2 "
    "--episode-length 15 --no-progress"
).split()
REPO = Path(__file__).resolve().parents[2]

DRIVER = textwrap.dedent(
    """
    import os, signal, sys
    from amppi.study import sweep

    moment, argv = sys.argv[1], sys.argv[2:]
    calls = {"replace": 0}

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    if moment == "before-any-write":
        original_group = sweep.run_group
        def run_group(*args, **kwargs):
            die()
        sweep.run_group = run_group
    elif moment in ("mid-cell-write", "mid-merge"):
        target = 3 if moment == "mid-cell-write" else 5  # 4 cells, then results.csv
        real_replace = os.replace
        def replace(src, dst):
            calls["replace"] += str(dst).endswith(".csv")
            if calls["replace"] == target:
                die()  # the temporary file is written and fsynced, the rename never happens
            real_replace(src, dst)
        os.replace = replace
    elif moment == "mid-chunk":  # inside the chunk of iteration 2, after its first iteration
        import numpy as np
        progress = sweep._Progress.__call__
        def killed(self, t, *rest):
            if 2 in np.atleast_1d(np.asarray(t)):
                die()
            progress(self, t, *rest)
        sweep._Progress.__call__ = killed
    elif moment == "slow":  # every iteration after the initial design takes a second more
        import time
        import numpy as np
        progress = sweep._Progress.__call__
        def slow(self, t, *rest):
            if np.any(np.atleast_1d(np.asarray(t)) >= 1):
                time.sleep(1.0)
            progress(self, t, *rest)
        sweep._Progress.__call__ = slow
    elif moment == "stall":  # the compiled run hangs in iteration 1, as jaxlib's CPU runtime can
        import time
        import numpy as np
        progress = sweep._Progress.__call__
        def stuck(self, t, *rest):
            if 1 in np.atleast_1d(np.asarray(t)):
                time.sleep(600)
            progress(self, t, *rest)
        sweep._Progress.__call__ = stuck
    sweep.main(argv)
    """
)


def run_driver(moment: str, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", DRIVER, moment, *ARGS, *extra, "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )


def rows_without_time(out: Path) -> list[dict]:
    rows = result_rows.read_results(out / "results.csv")
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("uninterrupted")
    done = run_driver("none", out)
    assert done.returncode == 0, done.stderr
    return rows_without_time(out)


@pytest.mark.xdist_group("interruption_reference")  # one worker runs the reference
@pytest.mark.parametrize("moment", ["before-any-write", "mid-cell-write", "mid-merge"])
def test_sigkill_then_resume_loses_and_duplicates_nothing(moment, tmp_path, reference):
    killed = run_driver(moment, tmp_path)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    cells = sorted((tmp_path / "cells").rglob("*.csv")) if (tmp_path / "cells").exists() else []
    if moment == "mid-cell-write":
        assert len(cells) == 2  # two cells landed whole before the kill
        assert list(tmp_path.rglob(f"{atomic.TEMP_PREFIX}*"))  # the half-done write is a temp
    for cell in cells:  # whatever landed is complete
        assert len(result_rows.read_rows(cell)) == 3

    resumed = run_driver("none", tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert rows_without_time(tmp_path) == reference
    assert not list(tmp_path.rglob(f"{atomic.TEMP_PREFIX}*"))
    keys = [(r["method"], r["seed"], r["iteration"]) for r in rows_without_time(tmp_path)]
    assert len(keys) == len(set(keys)) == 4 * 3
    assert json.loads((tmp_path / "manifest.json").read_text())["config"]["seeds"] == 4


@pytest.mark.xdist_group("interruption_reference")  # one worker runs the reference
def test_a_time_budget_stop_and_a_kill_mid_chunk_lose_no_finished_chunk(tmp_path, reference):
    """Chunks of one iteration: the budget stops after the initial design, iteration 0
    (status 3); a kill inside iteration 2's chunk leaves the checkpoint of iterations 0-1;
    the same command finishes."""
    budgeted = ["--chunk-iterations", "1", "--time-budget", "1e-9"]
    stopped = run_driver("none", tmp_path, *budgeted)
    assert stopped.returncode == sweep.EXIT_TIME_BUDGET, stopped.stderr
    assert "stopped after iteration 1 of 3" in stopped.stderr
    assert "Rerun the same command to resume" in stopped.stderr
    assert "--time-budget 1e-9" in stopped.stderr.splitlines()[-1]
    path = tmp_path / "checkpoints" / "pendulum.npz"
    assert checkpoint.read_manifest(path)["iteration"] == 1

    killed = run_driver("mid-chunk", tmp_path, "--chunk-iterations", "1")
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert checkpoint.read_manifest(path)["iteration"] == 2
    with np.load(path) as saved:  # the two finished chunks, seeds x methods x iterations
        g = saved["history.g"]
    assert g.shape == (4, 1, 2)
    expected = [[r["g"] for r in reference if r["seed"] == s][:2] for s in range(4)]
    np.testing.assert_array_equal(g[:, 0], expected)
    assert not (tmp_path / "cells").exists()

    finished = run_driver("none", tmp_path, *budgeted)  # the command that stopped, again
    assert finished.returncode == 0, finished.stderr
    assert rows_without_time(tmp_path) == reference
    assert not path.exists()


@pytest.mark.xdist_group("interruption_reference")  # one worker runs the reference
def test_a_stalled_run_restarts_itself_and_resumes(tmp_path, reference):
    """The watchdog replaces the stuck process by a fresh sweep (no patch there: it runs)."""
    done = run_driver("stall", tmp_path, "--stall-timeout", "3")
    assert done.returncode == 0, done.stderr
    assert "the compiled run is stuck" in done.stderr
    assert "restarting the sweep (1 of 3)" in done.stderr
    assert rows_without_time(tmp_path) == reference


@pytest.mark.xdist_group("interruption_reference")  # one worker runs the reference
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_at_a_checkpoint_says_how_to_resume_and_exits_128_plus_it(
    signum, tmp_path, reference
):
    """Chunks of one iteration, each a second slow: the signal goes as soon as the
    first checkpoint (the initial design's) is on disk; the run stops at its next safe
    point with its checkpoint whole, and the command it prints finishes the run."""
    path = tmp_path / "checkpoints" / "pendulum.npz"
    command = [sys.executable, "-c", DRIVER, "slow", *ARGS, "--chunk-iterations", "1"]
    process = subprocess.Popen(
        [*command, "--out", str(tmp_path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    while not path.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert path.exists(), process.communicate()[1] if process.poll() is not None else "no file"
    process.send_signal(signum)
    _, err = process.communicate(timeout=240)
    assert process.returncode == 128 + signum, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    name = signal.Signals(signum).name
    assert last.startswith(f"{name}: pendulum stopped after iteration "), last
    assert last.endswith(
        f"Resume with: python -m experiments.sweep {' '.join(ARGS)} "
        f"--chunk-iterations 1 --out {tmp_path}"
    ), last
    done = checkpoint.read_manifest(path)["iteration"]  # whole, at the last safe point
    assert 1 <= done < 3 and f"after iteration {done} of 3" in last
    assert not (tmp_path / "cells").exists()
    assert not list(tmp_path.rglob(f"{atomic.TEMP_PREFIX}*"))

    resumed = run_driver("none", tmp_path, "--chunk-iterations", "1")
    assert resumed.returncode == 0, resumed.stderr
    assert rows_without_time(tmp_path) == reference
    assert not path.exists()
