"""Planning a sweep: its cells, and the unfinished ones grouped as each executor wants them."""

import pytest

from amppi.records import rows as result_rows
from amppi.study import cell_groups
from amppi.study.cell_groups import Group, plan_groups
from amppi.study.sweep import SweepConfig
from tests.experiments.test_sweep import TINY


@pytest.fixture
def config(tmp_path):
    return SweepConfig(**{**TINY, "methods": ("random", "cmaes"), "seeds": 3}, out=str(tmp_path))


def finish(out, system, method, seed):
    result_rows.write_cell(result_rows.cell_path(out, system, method, seed), [], {})


def test_cells_are_every_system_method_and_seed_in_results_order(config):
    assert cell_groups.cells(config) == [
        ("pendulum", method, seed) for method in ("random", "cmaes") for seed in range(3)
    ]


def test_groups_write_only_the_unfinished_cells_at_their_grouping_s_full_width(config, tmp_path):
    finish(tmp_path, "pendulum", "random", 1)
    finish(tmp_path, "pendulum", "cmaes", 0)
    finish(tmp_path, "pendulum", "cmaes", 1)
    missing = (("random", 0), ("random", 2), ("cmaes", 2))
    assert plan_groups(config, tmp_path) == [
        Group("pendulum", ("random", "cmaes"), (0, 1, 2), missing, "pendulum")
    ]
    assert plan_groups(config, tmp_path, "method") == [
        Group("pendulum", ("random",), (0, 1, 2), missing[:2], "pendulum/random"),
        Group("pendulum", ("cmaes",), (0, 1, 2), missing[2:], "pendulum/cmaes"),
    ]
    by_cell = plan_groups(config, tmp_path, "cell")
    assert [(g.methods, g.seeds, g.name) for g in by_cell] == [
        (("random",), (0,), "pendulum/random/seed0"),
        (("random",), (2,), "pendulum/random/seed2"),
        (("cmaes",), (2,), "pendulum/cmaes/seed2"),
    ]


def test_a_finished_sweep_plans_nothing_and_a_bad_grouping_is_named(config, tmp_path):
    for _, method, seed in cell_groups.cells(config):
        finish(tmp_path, "pendulum", method, seed)
    assert plan_groups(config, tmp_path) == []
    with pytest.raises(
        ValueError, match="grouping must be 'system', 'method' or 'cell', got 'seed'"
    ):
        plan_groups(config, tmp_path, "seed")


def test_the_task_is_built_once_per_system():
    assert cell_groups.task("pendulum") is cell_groups.task("pendulum")
