"""The sweep table's file: a quoted header whose cells carry their units, the metrics in the units
the terminal prints (mm, s, %), values read back in SI, and tables of the earlier version (SI, no
units) resumed and rewritten rather than refused or misread."""

import csv
import textwrap

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.sweep import design as designs
from orchestrator.sweep import runner

SPEC = textwrap.dedent(
    """
    [experiment]
    stop_time = "auto"

    [metrics]
    window = 0.3
    extra_tolerances = [10]

    [parameters]
    "trajectory.distance" = 0.05
    "trajectory.max_velocity" = 0.5
    "trajectory.max_acceleration" = 2.5
    "trajectory.max_jerk" = 500.0

    [factors."trajectory.smoother_time_constant"]
    values = [0.0, 0.02]

    [factors.friction]
    set = ["plant.coulomb_friction", "plant.static_friction"]
    relative = true
    values = [1.0]
    """
)


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC)
    return designs.load_sweep(path)


def raw(path) -> tuple[list[str], list[dict]]:
    """The file as written: its header line, and its rows as text keyed by header cell."""
    text = path.read_text()
    header_line = text.splitlines()[0]
    rows = list(csv.DictReader(text.splitlines()))
    return header_line, rows


@pytest.mark.fmu
def test_the_header_carries_the_units_and_the_cells_are_in_them(build_dir, tmp_path, spec):
    table = tmp_path / "table.csv"
    rows = runner.run_sweep(spec, table, workers=0)
    header_line, cells = raw(table)
    assert header_line.startswith(
        '"index","point_id","trajectory.smoother_time_constant [s]","friction [relative]","status","error",'
        '"motion_time [s]","motion_time_increase [%]","unshaped_motion_time [s]","residual_vibration [mm]",'
    ), header_line
    assert header_line.endswith('"stop_time [s]","wall_time [s]","worker"'), header_line
    assert '"residual_vibration_tol10 [mm]"' in header_line and '"final_error [mm]"' in header_line
    for row, text in zip(rows, cells, strict=True):
        # the file holds the metrics in mm (x 1e3) and in % (x 100); test_sweep checks that the
        # cells are exactly the text of the double computed, in those units
        np.testing.assert_allclose(
            float(text["residual_vibration [mm]"]) / 1e3, row["residual_vibration"], rtol=1e-15
        )
        np.testing.assert_allclose(float(text["final_error [mm]"]) / 1e3, row["final_error"], rtol=1e-15)
        np.testing.assert_allclose(
            float(text["motion_time_increase [%]"]) / 100, row["motion_time_increase"], rtol=1e-15
        )
        assert text["motion_time [s]"] == repr(row["motion_time"])
    assert rows[1]["motion_time_increase"] > 0.01, "a fraction in the API: +1 % and more, tau = 20 ms"
    np.testing.assert_array_equal(
        [r["residual_vibration"] for r in runner.read_table(table)],
        [r["residual_vibration"] for r in rows],
        err_msg="read back in SI: the values the sweep returned",
    )
    assert runner.read_header(table)[:4] == [
        "index",
        "point_id",
        "trajectory.smoother_time_constant",
        "friction",
    ]


@pytest.mark.fmu
def test_rewriting_a_table_changes_no_cell(build_dir, tmp_path, spec):
    table = tmp_path / "table.csv"
    runner.run_sweep(spec, table, workers=0)
    before = table.read_text()
    runner.run_sweep(spec, table, workers=0)  # resumed: read and rewritten, nothing computed
    assert table.read_text() == before, "no value drifts through mm and back"


@pytest.mark.fmu
def test_a_table_of_the_earlier_version_is_resumed_and_rewritten_with_units(
    build_dir, tmp_path, spec, monkeypatch
):
    table = tmp_path / "table.csv"
    rows = runner.run_sweep(spec, table, workers=0)
    columns = runner.table_columns([f.name for f in spec.factors], spec.extra_tolerances)
    # the earlier layout: the bare names, unquoted, every value in SI
    with table.open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([runner._format(row.get(c)) for c in columns])
    calls = []
    monkeypatch.setattr(runner, "evaluate", lambda task: calls.append(task) or {})
    resumed = runner.run_sweep(spec, table, workers=0)
    assert calls == [], "its points are this sweep's points: nothing computed"
    for old, new in zip(rows, resumed, strict=True):
        for column in columns:
            if isinstance(old[column], float):
                np.testing.assert_allclose(new[column], old[column], rtol=1e-15, err_msg=column)
            else:
                assert new[column] == old[column], column
    assert table.read_text().startswith('"index","point_id","trajectory.smoother_time_constant [s]"')


@pytest.mark.fmu
def test_the_sweep_summary_says_what_it_computed_and_prints_values_with_their_units(
    build_dir, tmp_path, capsys, monkeypatch
):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC.replace("values = [0.0, 0.02]", "values = [0.0, 0.020000000000000004]"))
    out = tmp_path / "t.csv"
    assert main(["sweep", str(path), "--workers", "0", "--out", str(out)]) == 0
    first = capsys.readouterr().out
    assert "2 computed in " in first and "s on this process, no Dask" in first
    assert f"table: {out} (new; each column's unit in its header)" in first
    assert main(["sweep", str(path), "--workers", "0", "--out", str(out)]) == 0
    second = capsys.readouterr().out
    assert "2 ok, 0 failed; nothing to compute: every point read from the table (" in second
    assert f"s); to compute every point again, delete {out} or give another --out\n" in second
    assert f"table: {out} (resumed;" in second
    least = next(line for line in second.splitlines() if line.startswith("least residual vibration"))
    assert "friction = 1 x its base value" in least, least
    assert (
        "trajectory.smoother_time_constant = 0.02 s" in least
        or "trajectory.smoother_time_constant = 0 s" in least
    )
    assert "0.020000000000000004" not in second, "six significant digits, not the full double"


@pytest.mark.fmu
def test_a_finished_table_with_a_failed_point_says_how_to_compute_them_again(build_dir, tmp_path, capsys):
    """Issue 33, item 8: a sweep that computes nothing says how to compute its points again."""
    path = tmp_path / "spec.toml"
    path.write_text(SPEC.replace("values = [0.0, 0.02]", "values = [0.0, -1.0]"))  # tau < 0: refused
    out = tmp_path / "t.csv"
    argv = ["sweep", str(path), "--workers", "0", "--out", str(out)]
    assert main(argv) == 0
    assert "2 points (grid design over trajectory.smoother_time_constant, friction), 1 ok, 1 failed" in (
        capsys.readouterr().out
    )
    assert main(argv) == 0
    second = capsys.readouterr().out
    assert "1 ok, 1 failed; nothing to compute: every point read from the table (" in second
    assert (
        f"s); --retry-failed computes its failed points again; to compute every point again, delete {out} or "
        "give another --out\n"
    ) in second
