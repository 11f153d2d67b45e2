"""The control-latency benchmark: its quick mode runs amppi and writes its tables."""

from __future__ import annotations

import json

import pytest

from benchmarks import control_latency


def test_quick_run_writes_latency_returns_and_profile(tmp_path):
    out = tmp_path / "latency"
    argv = ["--quick", "--peers", "amppi", "--period-ms", "2", "--out", str(out)]
    rows = control_latency.main(argv)
    assert [r.controller for r in rows] == [
        "amppi realtime",
        "amppi realtime predraw",
        "amppi jit(step)",
        "amppi in-scan",
    ]
    for r in rows:
        assert r.timed_steps == 6 and len(r.returns) == 2  # 6 steps = 2 episodes of 3
        assert 0 < r.median_ms <= r.p90_ms
    assert rows[1].returns == pytest.approx(rows[0].returns)  # predraw: the same actions
    table = (tmp_path / "latency.md").read_text()
    assert table.startswith("device: ") and "load average" in table
    assert "a step every 2 ms" in table
    assert table.count("| amppi realtime | ") == 1 and "| rollouts: K x T" in table
    payload = json.loads((tmp_path / "latency.json").read_text())
    assert payload["setting"]["num_samples"] == 16
    assert set(payload["versions"]) == {"amppi", "pytorch_mppi", "jax_mppi"}
    assert payload["profile_ms"]["whole step on device (jit(ctrl.step))"] > 0


def test_a_peer_that_did_not_install_is_a_row_without_numbers():
    setting = control_latency.Setting(4, 2, 1.0, 1.0, 0.01, 3, 1, 0, 0)
    missing = control_latency.Row("jax_mppi", None, note="not measured: No module named 'x'")
    line = control_latency.markdown([missing], [], "device: test", setting).splitlines()[6]
    assert line.startswith("| jax_mppi | — | not measured: No module named 'x' |")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--peers", "amppi,acados"], "--peers: ['acados'] not among"),
        (["--num-samples", "0"], "--num-samples must be >= 1"),
        (["--noise-std", "-1"], "--noise-std must be > 0"),
        (["--period-ms", "-1"], "--period-ms must be >= 0"),
    ],
)
def test_bad_arguments_are_one_line_errors(argv, message, capsys):
    with pytest.raises(SystemExit):
        control_latency.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1]
