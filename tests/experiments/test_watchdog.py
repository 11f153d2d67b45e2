"""The stall watchdog's rule on injected clocks; its CPU source on this process's threads."""

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from amppi.study import watchdog
from amppi.study.watchdog import ComputeCPUTime, StallWatchdog


class Clocks:
    """A wall clock and a CPU clock that a test moves by hand."""

    def __init__(self):
        self.wall, self.cpu = 0.0, 0.0

    def watchdog(self, timeout_s: float, on_stall=lambda idle: None) -> StallWatchdog:
        return StallWatchdog(
            timeout_s, on_stall, clock=lambda: self.wall, cpu_clock=lambda: self.cpu
        )


def test_beats_keep_it_quiet_and_a_stall_is_reported_once():
    clocks, stalls = Clocks(), []
    dog = clocks.watchdog(1.0, stalls.append)
    for _ in range(12):  # beats every 0.05 s
        clocks.wall += 0.05
        dog.beat()
        assert not dog.poll()
    clocks.wall += 0.8  # 0.8 s since the last beat: under the 1 s limit
    assert not dog.poll()
    clocks.wall += 0.4
    assert dog.poll()
    clocks.wall += 10.0
    assert not dog.poll()  # once only
    assert stalls == [pytest.approx(1.2)]


def test_the_limit_grows_with_the_longest_iteration():
    clocks = Clocks()
    dog = clocks.watchdog(5.0)
    assert dog.limit() == 5.0
    for t in (1.0, 2.0, 3.0):
        clocks.wall = t
        dog.beat()
    assert dog.limit() == 10.0  # 10 x the longest gap (1 s) beats the 5 s floor
    clocks.wall = 63.0  # a 60 s iteration: slow systems are not taken for hung ones
    dog.beat()
    assert dog.limit() == 600.0


def test_a_busy_compilation_does_not_lift_the_limit():
    clocks = Clocks()
    dog = clocks.watchdog(5.0)
    clocks.wall, clocks.cpu = 100.0, 100.0  # compilation: busy, 100 s
    assert not dog.poll()
    dog.beat()
    for _ in range(3):  # 1 s iterations
        clocks.wall += 1.0
        dog.beat()
    assert dog.limit() == 10.0  # 10 x the 1 s waits, not 10 x the 100 s compilation
    clocks.wall += 10.5  # then a hang: idle past 10 x the longest iteration
    assert dog.stalled() == pytest.approx(10.5)


@pytest.mark.parametrize("timeout", [0, -1.0, float("nan")])
def test_a_non_positive_timeout_is_rejected(timeout):
    with pytest.raises(ValueError, match="timeout_s must be > 0"):
        StallWatchdog(timeout, lambda idle: None)


def test_a_slow_run_that_computes_is_not_a_stall():
    clocks = Clocks()
    dog = clocks.watchdog(5.0)
    clocks.wall, clocks.cpu = 60.0, 55.0  # a minute without an iteration, computing all along
    assert dog.stalled() is None
    clocks.wall = 120.0  # a minute more asleep: 55 s of CPU in 120 s is still busy
    assert dog.stalled() is None
    dog.beat()
    clocks.wall = 700.0  # then 580 s without an iteration or CPU time: stuck
    assert dog.limit() == 650.0 and dog.stalled() is None  # 10 x the 65 s not computing
    clocks.wall = 800.0
    assert dog.stalled() == 680.0


def test_the_background_thread_calls_on_stall_and_stops():
    clocks, fired = Clocks(), threading.Event()
    dog = clocks.watchdog(0.5, lambda idle: fired.set()).start()
    assert not fired.wait(0.2)  # the injected clock has not moved: no stall
    clocks.wall = 1.0
    assert fired.wait(60.0)  # polled every 0.05 s of real time; 60 s bounds a loaded machine
    dog.stop()
    dog._thread.join(60.0)
    assert not dog._thread.is_alive()


def fake_thread(tasks: Path, tid: int, name: str, utime: int, stime: int) -> None:
    folder = tasks / str(tid)
    folder.mkdir(parents=True)
    (folder / "comm").write_text(name + "\n")
    fields = ["S", *["0"] * 10, str(utime), str(stime), *["0"] * 8]  # proc(5) fields 3..
    (folder / "stat").write_text(f"{tid} ({name}) " + " ".join(fields) + "\n")


def test_the_cpu_time_counts_the_caller_and_xla_pools_only(tmp_path):
    fake_thread(tmp_path, 100, "python", 300, 100)  # the caller
    fake_thread(tmp_path, 101, "tf_XLAEigen", 50, 50)  # an XLA pool thread
    fake_thread(tmp_path, 102, "python", 10_000, 0)  # someone else's busy thread
    fake_thread(tmp_path, 103, "ray::IDLE", 10_000, 0)
    clock = ComputeCPUTime(caller=100, tasks=tmp_path)
    clock.ticks = 100
    assert clock() == pytest.approx(5.0)


def test_without_proc_the_process_time_stands_in(tmp_path):
    clock = ComputeCPUTime(caller=1, tasks=tmp_path / "missing")
    before = time.process_time()
    assert before <= clock() <= time.process_time()


BURNER = """
import threading, time
from amppi.study.watchdog import ComputeCPUTime, StallWatchdog

compute = ComputeCPUTime()
done = threading.Event()

def burn():
    start = time.process_time()
    deadline = time.monotonic() + 60.0  # a bound for a loaded machine
    while time.process_time() - start < 0.5 and time.monotonic() < deadline:
        sum(i * i for i in range(10_000))
    done.set()

wall = [0.0]
dog = StallWatchdog(1.0, lambda idle: None, clock=lambda: wall[0], cpu_clock=compute)
process_before, compute_before = time.process_time(), compute()
burner = threading.Thread(target=burn)
burner.start()
done.wait()  # the caller blocks, spending no CPU, as in the hang
burner.join()
wall[0] = 2.0  # past the 1 s limit
print(time.process_time() - process_before, compute() - compute_before, dog.stalled())
"""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_a_hung_run_is_stalled_while_another_thread_burns_cpu():
    """Production's rule on real threads, in a fresh process (no XLA threads of other tests):
    the caller sleeps, as in a hung XLA call, while another thread spends CPU."""
    out = subprocess.run(
        [sys.executable, "-c", BURNER], capture_output=True, text=True, timeout=120, check=True
    )
    process_s, compute_s, stalled = out.stdout.split()
    # the process spent >= 0.5 s of CPU in 2 s of wall time: busy by the process's clock,
    # which would never call this a stall; the computing thread spent next to none
    assert float(process_s) >= 0.5 > 0.1 * 2.0
    assert float(compute_s) < 0.1
    assert stalled == "2.0"


def test_the_restart_line_names_chunks_and_gives_up_after_the_last_restart(monkeypatch, capsys):
    """The watchdog is fed once a chunk (issue 40): its line says so and how to avoid a
    false alarm; at the limit it gives up with status 75 instead of restarting."""

    class Exited(Exception):
        pass

    def exit_(status):
        raise Exited(status)

    monkeypatch.setenv(watchdog.RESTARTS_ENV, str(watchdog.MAX_RESTARTS))
    monkeypatch.setattr(watchdog.os, "_exit", exit_)
    with pytest.raises(Exited, match="75"):
        watchdog.restart_sweep(["--seeds", "1"], 12.3)
    err = capsys.readouterr().err
    assert "no chunk of iterations finished in 12 s: the compiled run is stuck" in err
    assert "a smaller --chunk-iterations" in err
    assert f"giving up after {watchdog.MAX_RESTARTS} restarts; rerun to resume" in err
