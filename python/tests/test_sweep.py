"""fulcrum.sweep: a grid of runs as one table, on this machine and on a local Ray instance."""

import pytest

import fulcrum

GRID = {"scenario": ["suturing", "knot-tying"], "duration": [0.3], "seed": [1, 2]}


def without_wall_clock(rows):
    out = []
    for r in rows:
        s = dict(r["summary"])
        s.pop("realtime_factor")
        out.append({**r, "summary": s})
    return out


def test_a_grid_runs_in_order_and_each_row_is_that_run():
    rows = fulcrum.sweep(grid=GRID)
    assert [(r["scenario"], r["seed"]) for r in rows] == [
        ("suturing", 1),
        ("suturing", 2),
        ("knot-tying", 1),
        ("knot-tying", 2),
    ]
    for r in without_wall_clock(rows):
        alone = fulcrum.run(r["scenario"], duration=0.3, seed=r["seed"])
        alone.pop("realtime_factor")
        assert r["summary"] == alone
    assert rows[0]["summary"]["joints"] != rows[1]["summary"]["joints"], "the seed changes the noise"


def test_bad_grids_are_refused_naming_the_key():
    with pytest.raises(ValueError, match="unknown key 'sed'"):
        fulcrum.sweep(runs=[{"sed": 1}])
    with pytest.raises(ValueError, match="one of them"):
        fulcrum.sweep()
    with pytest.raises(ValueError, match=r"grid\['seed'\]"):
        fulcrum.sweep(grid={"seed": 3})
    with pytest.raises(fulcrum.FulcrumError):
        fulcrum.sweep(runs=[{"scenario": "no-such-scenario", "duration": 0.1}])


def test_on_a_local_ray_instance_the_table_equals_the_local_one():
    pytest.importorskip("ray")
    local = fulcrum.sweep(grid=GRID)
    on_ray = fulcrum.sweep(grid=GRID, address="local")
    assert without_wall_clock(on_ray) == without_wall_clock(local)


SWEEP_FILE = """
duration = 1.0
seeds = [1, 2]
metrics = ["joints.l0.rms_error", "joints.theta1.rms_error"]
[grid]
"control.servo.linear.kp" = [1.0e4, 3.0e4]
"""


def test_a_sweep_file_runs_in_the_core_as_the_command_line_runs_it(tmp_path, cli):
    path = tmp_path / "gain.toml"
    path.write_text(SWEEP_FILE)
    doc = fulcrum.sweep_file(path, jobs=2)
    assert [r["values"]["control.servo.linear.kp"] for r in doc["runs"]] == [1.0e4, 1.0e4, 3.0e4, 3.0e4]
    assert [r["seed"] for r in doc["runs"]] == [1, 2, 1, 2]
    (ran,) = cli("sweep", str(path), "--json", "--out", str(tmp_path / "out"))
    assert [r["metrics"] for r in doc["runs"]] == [r["metrics"] for r in ran["runs"]]
    # The gain reaches the robot: a stiffer servo tracks l0 better.
    assert doc["runs"][2]["metrics"]["joints.l0.rms_error"] < doc["runs"][0]["metrics"]["joints.l0.rms_error"]
    path.write_text(SWEEP_FILE.replace("linear.kp", "linear.kq"))
    with pytest.raises(ValueError, match=r"control\.servo\.linear\.kq.*no such key"):
        fulcrum.sweep_file(path)
