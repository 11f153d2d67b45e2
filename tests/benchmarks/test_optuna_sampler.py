"""The Optuna sampler benchmark (benchmarks/optuna_sampler.py): its flags and a tiny run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("optuna")

from benchmarks import optuna_sampler  # noqa: E402


def test_sampler_specs_are_parsed_and_checked() -> None:
    spec = optuna_sampler.parse_sampler("amppi:bore-mlp:epochs=200,gamma=0.25")
    assert (spec.family, spec.name, spec.options) == (
        "amppi",
        "bore-mlp",
        (("epochs", 200), ("gamma", 0.25)),
    )
    assert optuna_sampler.parse_sampler("optuna:tpe").name == "tpe"
    for bad, match in [
        ("optuna:nosuch", "unknown Optuna sampler"),
        ("amppi:nosuch", "unknown optimiser"),
        ("amppi:bore-mlp:nosuch=1", "unknown option"),
        ("amppi:bore-mlp:epochs", "KEY=VALUE"),
        ("tpe", "expected amppi:NAME"),
    ]:
        with pytest.raises(ValueError, match=match):
            optuna_sampler.parse_sampler(bad)


def test_flags_are_checked() -> None:
    args = optuna_sampler.parse_args(["--seeds", "2", "--trials", "6", "--startup", "2"])
    assert (args.seeds, args.trials, args.startup) == (2, 6, 2)
    assert args.problems == ["branin", "hartmann6"]
    assert [s.text for s in args.samplers] == list(optuna_sampler.DEFAULT_SAMPLERS)
    for bad in (
        ["--seeds", "0"],
        ["--trials", "0"],
        ["--startup", "-1"],
        ["--trials", "5", "--startup", "5"],
        ["--problems", "ackley"],
        ["--samplers", "optuna:nosuch"],
        ["--samplers", "optuna:tpe", "optuna:tpe"],
    ):
        with pytest.raises(SystemExit):
            optuna_sampler.parse_args(bad)


def test_a_missing_package_skips_its_sampler(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(optuna_sampler.OPTUNA_SAMPLERS, "gp", "no_such_package_here")
    assert optuna_sampler.parse_sampler("optuna:gp").missing() == "no_such_package_here"
    assert optuna_sampler.parse_sampler("optuna:random").missing() is None


def test_a_tiny_run_writes_the_machine_line_the_load_and_a_row_per_sampler(
    tmp_path: Path,
) -> None:
    out = tmp_path / "optuna.md"
    argv = ["--problems", "branin", "--samplers", "optuna:random", "amppi:random"]
    lines = optuna_sampler.main(
        [*argv, "--seeds", "1", "--trials", "2", "--startup", "1", "--out", str(out)]
    )
    text = out.read_text()
    assert text.startswith("# AmppiSampler inside Optuna\n\ndevice: ")
    assert "Load average (1, 5, 15 min): " in text
    rows = [line for line in lines if line.startswith("| branin")]
    assert [row.split(" | ")[1] for row in rows] == ["optuna:random", "amppi:random"]
    record = json.loads(out.with_suffix(".json").read_text())
    assert [len(study["trial_s"]) for study in record["studies"]] == [2, 2]
    assert all(study["regret"] >= 0.0 for study in record["studies"])
    # the first model trial (trial 1) is reported apart; no other model trial is left
    assert all(row["first_model_s"] > 0.0 for row in record["rows"])
