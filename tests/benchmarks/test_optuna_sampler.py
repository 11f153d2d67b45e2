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
    assert optuna_sampler.parse_sampler("optuna:cmaes").name == "cmaes"
    syne = optuna_sampler.parse_sampler("syne:bore")
    assert (syne.family, syne.name) == ("syne", "bore")
    for bad, match in [
        ("optuna:nosuch", "unknown Optuna sampler"),
        ("syne:nosuch", "unknown Syne Tune searcher"),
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


def test_a_missing_package_skips_its_sampler(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(optuna_sampler.OPTUNA_SAMPLERS, "gp", "no_such_package_here")
    monkeypatch.setitem(optuna_sampler.SYNE_SAMPLERS, "bore", ("optuna", "no_syne_here"))
    assert optuna_sampler.parse_sampler("optuna:gp").missing() == "no_such_package_here"
    assert optuna_sampler.parse_sampler("syne:bore").missing() == "no_syne_here"
    assert optuna_sampler.parse_sampler("optuna:random").missing() is None
    assert optuna_sampler.parse_sampler("amppi:random").missing() is None
    out = tmp_path / "optuna.md"
    argv = ["--problems", "branin", "--samplers", "optuna:random", "optuna:gp", "syne:bore"]
    lines = optuna_sampler.main(
        [*argv, "--seeds", "1", "--trials", "2", "--startup", "1", "--out", str(out)]
    )
    printed = capsys.readouterr().out
    assert "skipped optuna:gp: no_such_package_here is not installed (pip install" in printed
    assert "skipped syne:bore: no_syne_here is not installed (pip install" in printed
    assert [line.split(" | ")[1] for line in lines if line.startswith("| branin")] == [
        "optuna:random"
    ]
    assert "Skipped: optuna:gp (no_such_package_here not installed), syne:bore" in out.read_text()


def test_syne_bore_runs_ask_tell_in_a_study_seeded_after_random_start_up() -> None:
    pytest.importorskip("syne_tune")
    pytest.importorskip("xgboost")
    import optuna

    def params(spec: str) -> list[tuple[float, float]]:
        sampler = optuna_sampler.make_sampler(optuna_sampler.parse_sampler(spec), 3, 8, 4)
        study = optuna.create_study(direction="minimize", sampler=sampler)
        study.optimize(
            lambda t: (
                (t.suggest_float("x", -5.0, 10.0) - 2.0) ** 2
                + t.suggest_float("y", 0.1, 10.0, log=True)
            ),
            n_trials=8,
        )
        return [(t.params["x"], t.params["y"]) for t in study.trials]

    bore, again, random = params("syne:bore"), params("syne:bore"), params("optuna:random")
    assert bore == again  # seeded: Bore's own candidates come from its RandomState
    assert bore[:4] == random[:4]  # the start-up trials are RandomSampler(seed)'s
    assert bore[4:] != random[4:]
    assert all(-5.0 <= x <= 10.0 and 0.1 <= y <= 10.0 for x, y in bore)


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
