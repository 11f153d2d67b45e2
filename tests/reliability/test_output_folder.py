"""Fail early: an ``--out`` that cannot be made or written, or a full disk, is one
line of error before anything is compiled."""

import os
import shutil
from collections import namedtuple

import pytest

from amppi.study import sweep

ARGS = (
    "--systems pendulum --methods random --seeds 1 --iterations 2 --num-initial 1 "
    "--num-episodes 1 --episode-length 5 --no-progress"
).split()


@pytest.fixture
def no_compute(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a group ran before the output folder was checked")

    monkeypatch.setattr(sweep, "run_group", refuse)


def refused(out) -> str:
    with pytest.raises(SystemExit) as exit_info:
        sweep.main([*ARGS, "--out", str(out)])
    message = exit_info.value.code  # sys.exit(message): status 1, the message on stderr
    assert isinstance(message, str) and "\n" not in message
    return message


def test_an_out_under_a_file_is_one_line_before_any_compute(tmp_path, no_compute):
    (tmp_path / "file").write_text("not a folder")
    message = refused(tmp_path / "file" / "run")
    assert message.startswith(f"error: --out {tmp_path / 'file' / 'run'}: cannot be created ")
    assert message.endswith("choose a folder you can write to")
    assert "Not a directory" in message
    assert refused(tmp_path / "file").startswith(f"error: --out {tmp_path / 'file'}: cannot")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_out_is_one_line_before_any_compute(tmp_path, no_compute):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        message = refused(folder / "run")
        assert "Permission denied" in message
        assert refused(folder).startswith(f"error: --out {folder}: cannot be created or written")
    finally:
        folder.chmod(0o755)


def test_a_full_file_system_is_one_line_before_any_compute(tmp_path, no_compute, monkeypatch):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(2**30, 2**30 - 2**20, 2**20))
    message = refused(tmp_path / "run")
    assert message.startswith(f"error: --out {tmp_path / 'run'}: only 1.0 MiB free")
    assert os.listdir(tmp_path / "run") == []  # the probe leaves nothing behind
