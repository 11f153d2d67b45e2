"""The settings record names the physics a MuJoCo system runs on: a run made on one
physics never resumes as one made on another; a record from before the field is read
as the physics its ``impl`` option names, else MJX's ``"jax"``."""

import json

import pytest

from amppi import envs
from amppi.records import provenance
from amppi.records import rows as result_rows
from amppi.study import resume
from amppi.study.sweep import SweepConfig

SMALL = dict(methods=("random",), seeds=1, iterations=2, num_initial=1, num_episodes=1)


def cheetah(impl=None):
    options = () if impl is None else (("half_cheetah", "impl", impl),)
    return SweepConfig(systems=("half_cheetah",), system_options=options, **SMALL)


def record(config):
    return resume.settings(config, "half_cheetah", ("random",))


def test_the_record_holds_the_resolved_physics_of_mujoco_systems_only():
    assert record(cheetah("c"))["physics"] == "c"
    assert record(cheetah("jax"))["physics"] == "jax"
    here = envs.physics("half_cheetah")  # impl=None: "c" on a CPU, "jax" elsewhere
    assert record(cheetah())["physics"] == here
    pendulum = SweepConfig(systems=("pendulum",), **SMALL)
    assert "physics" not in resume.settings(pendulum, "pendulum", ("random",))


def test_a_cell_made_on_other_physics_is_refused_naming_it(tmp_path):
    config = cheetah()
    here = envs.physics("half_cheetah")
    other = "jax" if here == "c" else "c"
    cell = result_rows.cell_path(tmp_path, "half_cheetah", "random", 0)
    made = resume.cell_record(config, "half_cheetah", "random", 0)
    made["settings"]["physics"] = other  # the same command, run where impl=None meant other
    result_rows.write_cell(cell, [], made)
    with pytest.raises(result_rows.ResultsError, match=f"physics: .{other}. there, .{here}. now"):
        resume.check_finished_cells(config, tmp_path)


def old_record(impl):
    """The record of an ``impl`` run as a cell made before ``physics`` existed holds it."""
    made = record(cheetah(impl))
    del made["physics"]
    return json.loads(json.dumps(made))


def fields(found):
    return sorted(f.split(":")[0] for f in found)


def test_a_record_without_physics_means_its_impl_option_else_jax():
    for impl, meant in ((None, "jax"), ("jax", "jax"), ("c", "c")):
        assert resume.recorded_settings(old_record(impl), "half_cheetah")["physics"] == meant
    for impl in ("jax", "c"):  # old runs of an explicit impl stay resumable
        recorded = resume.recorded_settings(old_record(impl), "half_cheetah")
        assert provenance.differences(recorded, record(cheetah(impl))) == []
    # an old impl=None run was MJX: resumable where impl=None means MJX, refused where C
    recorded = resume.recorded_settings(old_record(None), "half_cheetah")
    here = envs.physics("half_cheetah")
    found = provenance.differences(recorded, record(cheetah()))
    assert fields(found) == ([] if here == "jax" else ["physics"])
    # an impl="c" run never resumes as an impl="jax" one, with or without the field
    for made in (old_record("c"), record(cheetah("c"))):
        recorded = resume.recorded_settings(json.loads(json.dumps(made)), "half_cheetah")
        found = provenance.differences(recorded, record(cheetah("jax")))
        assert fields(found) == ["physics", "system_options.impl"]
    assert resume.recorded_settings({}, "half_cheetah") == {}
