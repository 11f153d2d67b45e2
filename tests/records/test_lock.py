"""One writer per run folder: a second process is refused, a killed holder frees it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from amppi.records import lock

HOLDER = """
import sys, time
from amppi.records import lock
with lock.hold(sys.argv[1]):
    print("held", flush=True)
    time.sleep(60)
"""


def start_holder(folder):
    process = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert process.stdout.readline().strip() == "held"
    return process


def test_a_second_writer_is_refused_with_the_holder_named_and_a_killed_holder_frees_it(
    tmp_path,
):
    holder = start_holder(tmp_path / "run")
    try:
        with pytest.raises(lock.FolderLocked, match=f"pid {holder.pid} on .* since .*-c"):
            with lock.hold(tmp_path / "run"):
                pass
    finally:
        os.kill(holder.pid, signal.SIGKILL)  # the OS releases the lock, nothing is left over
        holder.wait()
    for _ in range(50):  # the kernel drops the dead process's lock as it reaps it
        try:
            with lock.hold(tmp_path / "run") as path:
                assert f'"pid": {os.getpid()}' in path.read_text()
            break
        except lock.FolderLocked:
            time.sleep(0.05)
    else:
        pytest.fail("the killed holder's lock was not released")


def test_one_process_may_take_it_again_after_releasing_it(tmp_path):
    with lock.hold(tmp_path):
        pass
    with lock.hold(tmp_path) as path:
        assert path == tmp_path / lock.LOCK_NAME
