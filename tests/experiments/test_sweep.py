"""A tiny sweep end to end: rows, plots, resume and CLI errors."""

import dataclasses
import json

import pytest

from amppi.optim import registry
from amppi.records import rows as result_rows
from amppi.study import arguments
from amppi.study.sweep import SweepConfig, parse_args, run_sweep

TINY = dict(
    systems=("pendulum",),
    methods=("random",),
    seeds=2,
    iterations=3,
    num_initial=1,
    num_episodes=2,
    episode_length=15,
    progress=False,
)


def without_time(rows):
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]


def test_tiny_sweep_writes_rows_plots_and_resumes(tmp_path):
    config = SweepConfig(**TINY, out=str(tmp_path))
    rows = run_sweep(config)
    assert len(rows) == 2 * 3
    assert {(r["seed"], r["iteration"]) for r in rows} == {(s, t) for s in (0, 1) for t in range(3)}
    for name in ("results.csv", "manifest.json", "figure3.png", "table2.md", "stats.md"):
        assert (tmp_path / name).stat().st_size > 0
    table = (tmp_path / "table2.md").read_text()
    assert "| random |" in table and "Fig. 3 at n (mean [95 % CI])" in table
    stats_md = (tmp_path / "stats.md").read_text()
    assert "| pendulum | **random** (best) | 2 |" in stats_md
    assert "## Asks at the search-space boundary" in stats_md
    revision = json.loads((tmp_path / "manifest.json").read_text())["git_revision"]
    assert revision.keys() == {"commit", "dirty"}  # None for both outside a git checkout
    assert revision["commit"] is None or len(revision["commit"]) == 40
    assert rows[0]["phi"].keys() == {"temperature", "noise_std"}
    assert rows[0]["psi"].keys() == {"length_mean", "length_std"}

    cell0 = result_rows.cell_path(tmp_path, "pendulum", "random", 0)
    cell1 = result_rows.cell_path(tmp_path, "pendulum", "random", 1)
    before = (cell0.stat().st_mtime_ns,)
    assert run_sweep(config) == rows  # everything finished: nothing reruns
    assert cell0.stat().st_mtime_ns == before[0]

    cell1.unlink()  # one cell gone: only it reruns, with the same numbers
    assert without_time(run_sweep(config)) == without_time(rows)
    assert cell0.stat().st_mtime_ns == before[0]
    assert without_time(result_rows.read_rows(cell1)) == without_time(rows[3:])


def test_corrupt_cell_is_reported_not_dropped(tmp_path):
    config = SweepConfig(**TINY, out=str(tmp_path))
    run_sweep(config)
    cell = result_rows.cell_path(tmp_path, "pendulum", "random", 0)
    cell.write_text(cell.read_text()[:-40])
    with pytest.raises(result_rows.ResultsError, match="seed0.csv: truncated"):
        run_sweep(config)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--systems", "pendulm"], "unknown system 'pendulm'; valid names: pendulum, half_cheetah"),
        (["--methods", "bore"], "unknown method 'bore'; valid names: random, bore-mlp"),
        (["--seeds", "0"], "--seeds must be an int >= 1"),
        (["--iterations", "-3"], "--iterations must be an int >= 1"),
        (["--out", "runs/../../etc"], "must not contain '..'"),
        (["--set", "bore-mlp"], "expected METHOD.KEY=VALUE"),
        (["--methods", "random,random"], "lists a name twice"),
        (["--executor", "ray"], "--executor ray needs --address"),
        (["--executor", "dask"], "invalid choice: 'dask'"),
        (
            ["--methods", "bore-mlp", "--set", "bore-mlp.epochs=abc"],
            "error: bore-mlp (--set bore-mlp.epochs='abc'): epochs must be an int >= 1",
        ),
        (["--methods", "cmaes", "--set", "cmaes.sigma=1"], "unknown option 'sigma'"),
        (["--chunk-iterations", "0"], "--chunk-iterations must be an int >= 1"),
        (["--batch", "0"], "--batch must be an int >= 1, got 0"),
        (["--batch", "2.5"], "argument --batch: invalid int value: '2.5'"),
        (["--time-budget", "-1"], "--time-budget must be > 0 seconds"),
        (
            ["--iterations", "4"],
            "--num-initial 5 with --iterations 4: the initial design of num_initial=5 points "
            "takes 5 iterations, more than iterations=4",
        ),
        (["--num-initial", "-1"], "--num-initial must be an int >= 0"),
        (["--set", "random.num_initial=2"], "set its size with --num-initial"),
        (["--initial-design", "best"], "invalid choice: 'best'"),
        (
            ["--system-option", "panda_reach.cost=storm"],
            "--system-option panda_reach.cost: 'panda_reach' is not among --systems (pendulum)",
        ),
        (["--system-option", "pendulum.solver=default"], "system 'pendulum' has no MJX solver"),
        (
            ["--systems", "panda_reach", "--system-option", "panda_reach.cost=stom"],
            "panda_reach (--system-option panda_reach.cost='stom'): unknown Panda cost 'stom'",
        ),
    ],
)
def test_cli_errors_name_the_problem(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("python -m")


def test_every_config_field_has_one_flag_and_the_flags_default_to_the_config():
    dests = [keywords.get("dest", flag[2:].replace("-", "_")) for flag, keywords in arguments.FLAGS]
    assert sorted(dests) == sorted(f.name for f in dataclasses.fields(SweepConfig))
    assert parse_args([]) == SweepConfig()
    config = parse_args(
        ["--num-episodes", "3", "--set", "random.num_initial=0", "--num-initial", "0"]
    )
    assert (config.num_episodes, config.options) == (3, (("random", "num_initial", 0),))
    assert parse_args(["--methods", "all", "--no-progress"]).methods == registry.NAMES


def test_a_system_option_builds_its_task_and_enters_the_settings_record():
    from amppi.study import resume

    ours = parse_args(["--systems", "panda_reach", "--iterations", "6"])
    storm = parse_args(
        [
            "--systems",
            "panda_reach",
            "--iterations",
            "6",
            "--system-option",
            "panda_reach.cost=storm",
        ]
    )
    assert storm.system_options == (("panda_reach", "cost", "storm"),)
    assert storm.task("panda_reach") is not ours.task("panda_reach")
    records = [resume.settings(c, "panda_reach", ("random",)) for c in (ours, storm)]
    assert records[0]["system_options"] == {} and records[1]["system_options"] == {"cost": "storm"}
    assert records[0]["solver"] is None  # the Panda is kinematic: no MJX solver


def test_the_closing_summary_names_the_folder_and_each_method_s_best_g():
    from amppi.study.sweep import summary

    rows = [
        {"system": "pendulum", "method": m, "seed": s, "g": g}
        for m, s, g in [
            ("random", 0, -5.0),
            ("random", 0, -3.0),
            ("random", 1, -4.0),
            ("bore-mlp", 0, float("nan")),
        ]
    ]
    text = summary(rows, "runs/x").splitlines()
    assert text[0].startswith("results in runs/x: results.csv, ")
    assert text[1] == "  pendulum random: best g -3 (mean of each seed's best -3.5 over 2 seeds)"
    assert text[2] == "  pendulum bore-mlp: no finite g"


def test_a_recomputed_cell_equals_its_original_bit_for_bit(tmp_path):
    """Deleting a cell (as the errors advise) recomputes it at the sweep's full width, so
    a model-based method's rows do not change with which cells are left."""
    config = SweepConfig(**{**TINY, "methods": ("random", "bore-mlp")}, out=str(tmp_path))
    rows = run_sweep(config)
    for method, seed in (("bore-mlp", 1), ("random", 1)):
        result_rows.cell_path(tmp_path, "pendulum", method, seed).unlink()
    assert without_time(run_sweep(config)) == without_time(rows)
