import threading
import time

import pytest

from experiments.watchdog import StallWatchdog


def test_a_stall_is_reported_once_and_beats_keep_it_quiet():
    stalls = []
    fired = threading.Event()
    dog = StallWatchdog(0.3, lambda idle: (stalls.append(idle), fired.set())).start()
    for _ in range(12):  # 0.6 s of beats every 0.05 s
        time.sleep(0.05)
        dog.beat()
    assert stalls == []
    assert fired.wait(3.0)
    time.sleep(0.4)
    dog.stop()
    assert len(stalls) == 1 and stalls[0] > 0.3


def test_the_limit_grows_with_the_longest_iteration():
    now = [0.0]
    dog = StallWatchdog(5.0, lambda idle: None, clock=lambda: now[0])
    assert dog.limit() == 5.0
    for t in (1.0, 2.0, 3.0):
        now[0] = t
        dog.beat()
    assert dog.limit() == 10.0  # 10 x the longest gap (1 s) beats the 5 s floor
    now[0] = 63.0  # a 60 s iteration: slow systems are not taken for hung ones
    dog.beat()
    assert dog.limit() == 600.0


@pytest.mark.parametrize("timeout", [0, -1.0, float("nan")])
def test_a_non_positive_timeout_is_rejected(timeout):
    with pytest.raises(ValueError, match="timeout_s must be > 0"):
        StallWatchdog(timeout, lambda idle: None)


def test_a_slow_run_that_computes_is_not_a_stall():
    now, cpu = [0.0], [0.0]
    dog = StallWatchdog(5.0, lambda idle: None, clock=lambda: now[0], cpu_clock=lambda: cpu[0])
    now[0], cpu[0] = 60.0, 55.0  # a minute without an iteration, the CPU busy all along
    assert dog.stalled() is None
    now[0] = 120.0  # a minute more, the CPU asleep: 55 s of CPU in 120 s is still busy
    assert dog.stalled() is None
    dog.beat()
    now[0] = 1300.0  # then 1180 s without an iteration or CPU time: stuck
    assert dog.limit() == 1200.0 and dog.stalled() is None
    now[0] = 1400.0
    assert dog.stalled() == 1280.0
