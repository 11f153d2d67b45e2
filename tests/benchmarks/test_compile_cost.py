"""benchmarks/compile_cost.py at its smallest size: the tables' structure, not the times."""

from benchmarks import compile_cost


def test_smoke_run_names_each_program_cold_warm_and_on_a_second_call(tmp_path, capsys):
    out = tmp_path / "compile_cost.md"
    compile_cost.main(["--size", "smoke", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "cpu" in printed.lower().splitlines()[0]  # the machine, first
    lines = out.read_text().splitlines()
    assert lines[0].startswith("compile_cost --size smoke")
    tables = [line for line in lines if line.startswith("| ")]
    summary = [t.split(" | ") for t in tables if t.count(" | ") == 6]
    programs = [t.split(" | ") for t in tables if t.count(" | ") == 8]
    assert summary[0][0] == "| workload" and programs[0][0] == "| workload"
    workloads = [row[0][2:] for row in summary[1:]]
    assert workloads == ["tune pendulum random", "minimize random"]
    for row in summary[1:]:  # programs, trace s and compile s cold / warm, 2nd call's
        assert int(row[1]) > 0 and int(row[4]) == 0
        assert all(float(v) >= 0 for v in [*row[2].split(" / "), *row[3].split(" / ")])
    rows = programs[1:]
    assert {row[0][2:] for row in rows} == set(workloads)
    named = {row[1] for row in rows}
    assert {"`jit(_init)`", "`jit(_advance)`"} <= named  # tune's two compiled programs
    for row in rows:
        assert row[6] == "-" or row[6].startswith(("hit", "miss"))
        assert row[8].rstrip(" |") == "0"  # the same call again compiles nothing
