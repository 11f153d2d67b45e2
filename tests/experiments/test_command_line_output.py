"""What the command lines write and show: file permissions, stats.md's sections,
Table 2's legend and ``--help``'s defaults."""

import os

import pytest

from amppi.analysis import plots, stats
from amppi.records import atomic
from amppi.study import arguments, report
from tests.experiments.test_plots import make_rows


@pytest.fixture
def umask_027():
    previous = os.umask(0o027)
    yield 0o027
    os.umask(previous)


def test_atomic_writes_get_the_permissions_of_the_umask(tmp_path, umask_027):
    atomic.write_atomic(tmp_path / "a.txt", "text\n")
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o640
    os.umask(0o002)
    atomic.write_atomic(tmp_path / "a.txt", "again\n")
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o664


def test_every_report_output_follows_the_umask(tmp_path, umask_027):
    report.write_outputs(make_rows(), tmp_path)
    for name in report.OUTPUTS:
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o640, name


def test_stats_of_one_system_leave_out_the_sections_it_cannot_fill():
    text = stats.report(make_rows(), resamples=50)
    assert "## The largest gap" not in text and "needs panda_reach" not in text
    assert "(no system holds both sides of a claim)" not in text
    assert "| pendulum |" in text  # the rank table is still there


def test_table2_says_what_r_max_and_r_sigma_are():
    table = plots.table2(make_rows())
    heading, legend = table.splitlines()[0], table.splitlines()[2]
    assert heading == "### pendulum" and legend == plots.TABLE2_LEGEND
    assert "R_max: the best g" in legend and "R_sigma: the std" in legend


def _help_entries(parse, capsys) -> tuple[str, dict[str, str]]:
    """``--help``'s text, and each option's entry (its lines joined) by flag."""
    with pytest.raises(SystemExit) as exit_:
        parse(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    entries: dict[str, str] = {}
    flag = None
    for line in text.split("options:")[1].splitlines():
        if line.startswith("  -"):
            flag = line.split()[0].rstrip(",")
            entries[flag] = line
        elif flag is not None:
            entries[flag] += " " + line.strip()
    return text, entries


def test_the_sweep_s_help_shows_every_default(capsys):
    _, entries = _help_entries(arguments.parse_args, capsys)
    assert "(default: 10)" in entries["--num-episodes"]
    defaults = arguments._defaults()
    for flag, keywords in arguments.FLAGS:
        dest = keywords.get("dest", flag[2:].replace("-", "_"))
        if defaults[dest] not in (None, ()) and keywords.get("action") is None:
            assert "default" in entries[flag], flag


def test_render_s_help_names_the_module_and_explains_every_option(capsys):
    from amppi.study import render

    text, entries = _help_entries(render.parse_args, capsys)
    assert text.startswith("usage: python -m experiments.render ")
    flags = ("--system", "--method", "--steps", "--size", "--fps", "--every", "--seed", "--out")
    for flag in flags:
        explained = entries[flag].split(flag[2:].upper(), 1)[1].strip()
        assert len(explained) > 10, flag
    assert "(default: bore-mlp)" in entries["--method"] and "(default: 20)" in entries["--fps"]
