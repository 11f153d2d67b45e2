"""One writer per run folder: a sweep into a folder another live process holds is
refused at once, in one line naming the holder, and touches nothing there."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study import sweep

ARGS = (
    "--systems pendulum --methods random --seeds 2 --iterations 3 --num-initial 1 "
    "--num-episodes 2 --episode-length 15 --no-progress"
).split()

# a live writer: holds the folder and has a temporary file in flight
HOLDER = """
import sys, time
from pathlib import Path
from amppi.records import lock
with lock.hold(sys.argv[1]):
    (Path(sys.argv[1]) / "cells" / ".tmp-live").write_text("in flight")
    print("held", flush=True)
    time.sleep(120)
"""


def without_time(rows):
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]


def test_a_second_sweep_into_a_held_folder_exits_2_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "run"
    sweep.main([*ARGS, "--out", str(out)])  # the first run, finished
    capsys.readouterr()
    results = (out / "results.csv").read_text()
    before = without_time(result_rows.read_results(out / "results.csv"))
    cells = sorted((out / "cells").rglob("*.csv"))
    stamps = [c.stat().st_mtime_ns for c in cells]

    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        (out / "cells" / "pendulum" / "random" / "seed1.csv").unlink()  # work left to do
        with pytest.raises(SystemExit) as exit_info:
            sweep.main([*ARGS, "--out", str(out)])
        assert exit_info.value.code == sweep.EXIT_USAGE == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith(f"error: --out {out} is being written by pid {holder.pid} on ")
        assert " since " in err[-1] and "-c" in err[-1]  # the holder's start and command
        assert err[-1].endswith("wait for it to finish, or choose another --out")
        assert "Traceback" not in "\n".join(err)
        # nothing was computed, written or cleaned up under the holder's feet
        assert (out / "cells" / ".tmp-live").exists()
        assert not (out / "cells" / "pendulum" / "random" / "seed1.csv").exists()
        assert (out / "results.csv").read_text() == results
        assert cells[0].stat().st_mtime_ns == stamps[0]
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()

    # the holder is dead: the next sweep takes the folder, cleans its temporary file up
    # and recomputes the missing cell with the numbers it had
    sweep.main([*ARGS, "--out", str(out)])
    assert not list(out.rglob(f"{atomic.TEMP_PREFIX}*"))
    assert [c.stat().st_mtime_ns for c in cells][:1] == stamps[:1]
    assert without_time(result_rows.read_results(out / "results.csv")) == before
