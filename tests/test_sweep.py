"""Sweeps (orchestrator.studies): the design of experiments, the table, resume, failures, Dask.

The reference for every number in a sweep table is the same point run one by one with
``simulate`` and ``result_metrics`` (and, for the extra completion tolerance, a completion
computed here from the recorded command): the co-simulation is deterministic, so the table
must hold exactly the same doubles, whichever process ran the point.
"""

import csv
import math
import os
import textwrap
from dataclasses import replace

import numpy as np
import psutil
import pytest

from orchestrator import Experiment, ScenarioError, default_system, errors, simulate
from orchestrator.builder.build import build_fmu
from orchestrator.cli import main
from orchestrator.measure import metrics
from orchestrator.measure.metrics import move_metrics, residual_vibration, result_metrics
from orchestrator.paper import experiments
from orchestrator.sweep import design as designs
from orchestrator.sweep import optimize as optimizer
from orchestrator.sweep import runner, shaping
from orchestrator.sweep.shaping import Candidate

# A short move (0.31 s) and a short window keep each co-simulation near 0.1 s.
SHORT = textwrap.dedent(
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
    "trajectory.smoother_time_constant" = 0.02
    """
)
METRIC_NAMES = ("motion_time", "residual_vibration", "settling_time", "final_error", "completion_time")


def write_spec(folder, factors: str, extra: str = "") -> object:
    path = folder / "spec.toml"
    path.write_text(extra + SHORT + textwrap.dedent(factors))
    return path


def one_by_one(spec, row) -> dict:
    """The point of ``row`` run on its own: simulate + result_metrics, and the 10-count metrics."""
    overrides = dict(spec.parameters)
    for factor in spec.factors:
        overrides.update(dict.fromkeys(factor.targets, row[factor.name]))
    result = simulate(default_system().with_parameters(overrides), Experiment(stop_time=row["stop_time"]))
    metrics = result_metrics(result, window=0.3)
    got = {name: getattr(metrics, name) for name in METRIC_NAMES}
    got["residual_vibration_plant"] = residual_vibration(
        result.time, result["plant.position"], metrics.completion_time, 0.3
    )
    # 10 encoder counts: the first sample from which the command stays within 10 counts
    travel = result.parameters["servo"]["travel_per_count"]
    target = 0.05
    outside = np.flatnonzero(np.abs(result["trajectory.position"] - target) > 10 * travel)
    done = np.arange(len(result.time)) > outside[-1]
    measured = result["servo.encoder_counts"] * travel
    loose = move_metrics(result.time, done, measured, target, window=0.3)
    got |= {f"{name}_tol10": getattr(loose, name) for name in METRIC_NAMES if name != "final_error"}
    return got


def children() -> list:
    """This process's live child processes, but multiprocessing's resource tracker: the standard
    library starts it with the first spawned process and it ends with this process."""
    found = []
    for child in psutil.Process().children(recursive=True):
        try:
            if child.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(child.cmdline()):
                found.append(child.pid)
        except psutil.NoSuchProcess:
            pass
    return found


# --- Dask -------------------------------------------------------------------------------------------


@pytest.mark.fmu
def test_local_dask_cluster_gives_the_numbers_of_the_points_run_one_by_one(build_dir, tmp_path):
    path = write_spec(
        tmp_path,
        """
        [factors."trajectory.shaper"]
        values = ["none", "smoother", "zv"]

        [factors."servo.kp"]
        values = [320.0, -1.0]   # -1 is refused by the servo: a failing point
        """,
    )
    spec = designs.load_sweep(path)
    before = children()
    rows = runner.run_sweep(spec, tmp_path / "table.csv", workers=2, build_dir=build_dir, timeout=60)
    np.testing.assert_array_equal(children(), before, err_msg="no process left behind")
    np.testing.assert_array_equal([r["index"] for r in rows], range(6), err_msg="one row per point, in order")
    np.testing.assert_array_equal([r["status"] for r in rows], ["ok", "error"] * 3, err_msg="status")
    table = runner.read_table(tmp_path / "table.csv")
    text = list(csv.DictReader((tmp_path / "table.csv").read_text().splitlines()))
    np.testing.assert_array_equal(
        [r["point_id"] for r in table], [r["point_id"] for r in rows], err_msg="table"
    )
    np.testing.assert_array_equal(
        [r["worker"].endswith(f":{os.getpid()}") for r in table], False, err_msg="run in worker processes"
    )
    unshaped = {}
    for row in table:
        if row["servo.kp"] < 0:
            assert row["error"].startswith("SimulationError: servo: fmi2ExitInitializationMode"), row["error"]
            np.testing.assert_array_equal(row["motion_time"], None, err_msg="no metrics for a failed point")
            continue
        expected = one_by_one(spec, row)
        cells = text[row["index"]]
        for name, value in expected.items():
            # the file holds mm and %: its cell is exactly the text of the double computed one by one,
            # in that unit; read back in SI, the value may differ from it by an ulp
            unit = runner.column_unit(name)
            np.testing.assert_array_equal(
                cells[f"{name} [{unit}]"], runner._cell(value, unit), err_msg=f"{name}, point {row['index']}"
            )
            if isinstance(value, float):
                np.testing.assert_allclose(
                    row[name], value, rtol=1e-15, err_msg=f"{name}, point {row['index']}"
                )
        if row["trajectory.shaper"] == "none":
            unshaped = {"": expected["motion_time"], "_tol10": expected["motion_time_tol10"]}
    for row in (r for r in table if r["status"] == "ok"):
        for suffix, reference in unshaped.items():
            np.testing.assert_array_equal(row[f"unshaped_motion_time{suffix}"], reference, err_msg="unshaped")
            np.testing.assert_allclose(
                row[f"motion_time_increase{suffix}"],
                row[f"motion_time{suffix}"] / reference - 1,
                rtol=1e-15,
                err_msg=f"increase{suffix}",
            )


CRASHING_SLAVE = '''
"""Ends its process, as a crashing FMU binary would, when tag = crash_at."""

import os

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class CrashingSlave(Fmi2Slave):
    description = "Test FMU that ends its process on purpose"
    units = {"steps": ("1", None)}
    output_dependencies = {"steps": []}
    initial_dependencies = {"steps": []}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tag = 0
        self.crash_at = -1
        self.steps = 0.0
        self.register_variable(Integer("tag", causality=Fmi2Causality.parameter,
                               variability=Fmi2Variability.fixed, description="The point"))
        self.register_variable(Integer("crash_at", causality=Fmi2Causality.parameter,
                               variability=Fmi2Variability.fixed, description="The tag that crashes"))
        self.register_variable(Real("steps", causality=Fmi2Causality.output, description="Steps"))

    def do_step(self, current_time, step_size):
        if self.tag == self.crash_at:
            os._exit(3)
        self.steps += 1
        return True
'''


@pytest.mark.fmu
def test_a_point_that_crashes_its_worker_is_recorded_and_the_sweep_goes_on(build_dir, tmp_path, monkeypatch):
    # 40 short points: after the first ones the workers get them in batches (runner.evaluate_batch),
    # and point 30 ends its worker's process in the middle of one: its batch is run again point by
    # point, so only point 30 is recorded as failed
    source = tmp_path / "crashing_slave.py"
    source.write_text(CRASHING_SLAVE)
    fmu = build_fmu(source, tmp_path)
    (tmp_path / "base.toml").write_text(f'[components.crash]\nfmu = "{fmu.name}"\n')
    spec = tmp_path / "crash.toml"
    spec.write_text(
        '[sweep]\nscenario = "base.toml"\n[experiment]\nstop_time = 0.05\n'
        '[parameters]\n"crash.crash_at" = 30\n'
        f'[factors."crash.tag"]\nvalues = {list(range(40))}\n'
    )
    monkeypatch.setattr(runner, "BATCH_SECONDS", 100.0)  # batches as large as the share left allows
    before = children()
    rows = runner.run_sweep(
        designs.load_sweep(spec), tmp_path / "table.csv", workers=2, build_dir=build_dir, timeout=30
    )
    np.testing.assert_array_equal(children(), before, err_msg="no process left behind")
    expected = ["error" if i == 30 else "ok" for i in range(40)]
    np.testing.assert_array_equal([r["status"] for r in rows], expected, err_msg="status")
    assert rows[30]["error"].startswith("KilledWorker:"), rows[30]["error"]


def test_points_go_to_the_workers_in_batches_of_about_half_a_second():
    # 1 until a point has finished; then about BATCH_SECONDS of work, at most MAX_BATCH points and
    # no more than an even share of what is left over two tasks per worker thread
    np.testing.assert_array_equal(runner._batch_size([], 1000, 2), 1, err_msg="nothing known yet")
    np.testing.assert_array_equal(runner._batch_size([0.07] * 5, 1000, 2), 7, err_msg="0.5 s / 70 ms")
    np.testing.assert_array_equal(runner._batch_size([1e-4], 1000, 2), runner.MAX_BATCH, err_msg="capped")
    np.testing.assert_array_equal(runner._batch_size([1e-4], 20, 2), 5, err_msg="the share of 20 left")
    np.testing.assert_array_equal(runner._batch_size([3.0], 1000, 2), 1, err_msg="long points alone")
    # the mean is over the last 20 points: a worker's first point also loads its FMUs
    np.testing.assert_array_equal(runner._batch_size([5.0] + [0.05] * 20, 1000, 2), 10, err_msg="recent")


# --- resume, failures, time limits (in-process: the same code path without Dask) -----------------------


class Counting:
    """Stands in for runner.evaluate: counts the points run, and can interrupt after some."""

    def __init__(self, interrupt_after: int | None = None):
        self.calls = []
        self.interrupt_after = interrupt_after

    def __call__(self, task):
        if self.interrupt_after is not None and len(self.calls) == self.interrupt_after:
            raise KeyboardInterrupt
        self.calls.append(task["index"])
        return EVALUATE(task)


EVALUATE = runner.evaluate
VARIABLE = ("wall_time", "worker")  # columns that describe the run, not the point


def comparable(rows):
    return [{k: v for k, v in row.items() if k not in VARIABLE} for row in rows]


@pytest.fixture
def four_points(tmp_path):
    path = write_spec(
        tmp_path,
        """
        [factors."trajectory.shaper"]
        values = ["none", "smoother"]

        [factors."servo.kd"]
        values = [0.96, 1.92]
        """,
    )
    return designs.load_sweep(path)


@pytest.mark.fmu
def test_resume_after_an_interruption_computes_only_the_missing_points(
    build_dir, tmp_path, four_points, monkeypatch
):
    reference = runner.run_sweep(four_points, tmp_path / "reference.csv", workers=0)
    table = tmp_path / "table.csv"
    interrupted = Counting(interrupt_after=2)
    monkeypatch.setattr(runner, "evaluate", interrupted)
    with pytest.raises(KeyboardInterrupt):
        runner.run_sweep(four_points, table, workers=0)
    np.testing.assert_array_equal(len(runner.read_table(table)), 2, err_msg="the finished points are kept")
    with table.open("a") as handle:  # and a half-written line, as a kill in the middle of a write leaves
        handle.write("2,0123abcd,smoo")
    resumed = Counting()
    monkeypatch.setattr(runner, "evaluate", resumed)
    rows = runner.run_sweep(four_points, table, workers=0)
    np.testing.assert_array_equal(resumed.calls, [2, 3], err_msg="only the missing points run")
    np.testing.assert_array_equal(comparable(rows), comparable(reference), err_msg="the same table")
    np.testing.assert_array_equal(
        comparable(runner.read_table(table)), comparable(reference), err_msg="on disk"
    )
    again = Counting()
    monkeypatch.setattr(runner, "evaluate", again)
    runner.run_sweep(four_points, table, workers=0)
    np.testing.assert_array_equal(again.calls, [], err_msg="a finished sweep computes nothing")


@pytest.mark.fmu
def test_a_failing_point_is_recorded_and_retried_on_request(build_dir, tmp_path, four_points, monkeypatch):
    spec = designs.SweepSpec(
        four_points.factors + (designs.Factor("servo.ki", ("servo.ki",), values=(1.5, -1.0)),),
        experiment=four_points.experiment,
        parameters=four_points.parameters,
        window=0.3,
    )
    table = tmp_path / "table.csv"
    rows = runner.run_sweep(spec, table, workers=0)
    failed = [r["index"] for r in rows if r["status"] == "error"]
    np.testing.assert_array_equal(failed, [1, 3, 5, 7], err_msg="the ki = -1 points fail, the others run")
    np.testing.assert_array_equal(
        [r["residual_vibration"] is not None for r in rows], [True, False] * 4, err_msg="metrics where ok"
    )
    retried = Counting()
    monkeypatch.setattr(runner, "evaluate", retried)
    runner.run_sweep(spec, table, workers=0)
    np.testing.assert_array_equal(retried.calls, [], err_msg="failed points are finished points")
    runner.run_sweep(spec, table, workers=0, retry_failed=True)
    np.testing.assert_array_equal(retried.calls, failed, err_msg="--retry-failed runs them again")


@pytest.mark.fmu
def test_a_point_over_its_time_limit_is_recorded(build_dir, tmp_path, four_points):
    # The limit is checked every 1000 steps (the master's progress callback): 1200 steps here.
    spec = designs.SweepSpec(
        four_points.factors, experiment={"stop_time": 1.2}, parameters=four_points.parameters
    )
    rows = runner.run_sweep(spec, tmp_path / "table.csv", workers=0, timeout=1e-9)
    np.testing.assert_array_equal([r["status"] for r in rows], ["error"] * 4, err_msg="status")
    assert rows[0]["error"].startswith(
        "PointTimeout: the point exceeded its time limit of 1e-09 s at step 1000"
    ), rows[0]


@pytest.mark.fmu
def test_a_table_of_another_sweep_is_refused(build_dir, tmp_path, four_points):
    table = tmp_path / "table.csv"
    runner.run_sweep(four_points, table, workers=0)
    other = designs.SweepSpec(
        four_points.factors[:1],
        experiment=four_points.experiment,
        parameters=four_points.parameters,
        window=0.3,
    )
    with pytest.raises(errors.SweepError, match="holds a table with other columns"):
        runner.run_sweep(other, table, workers=0)
    changed = designs.SweepSpec(
        four_points.factors,
        experiment=four_points.experiment,
        parameters={**four_points.parameters, "trajectory.distance": 0.06},
        window=four_points.window,
        extra_tolerances=four_points.extra_tolerances,
    )
    with pytest.raises(errors.SweepError, match="4 point\\(s\\) that are not points of this sweep"):
        runner.run_sweep(changed, table, workers=0)


# --- the design of experiments -----------------------------------------------------------------------


def test_grid_is_the_full_factorial_in_order(tmp_path):
    spec = designs.SweepSpec(
        (
            designs.Factor("a", ("servo.kd",), values=(1.0, 2.0)),
            designs.Factor("b", ("servo.kp",), low=100.0, high=300.0, count=3),
            designs.Factor("c", ("servo.ki",), low=0.1, high=10.0, count=3, scale="log"),
        )
    )
    values = designs.design_values(spec)
    np.testing.assert_array_equal(len(values), 18, err_msg="2 x 3 x 3 points")
    np.testing.assert_allclose([v["b"] for v in values[:3]], [100.0] * 3, err_msg="last factor fastest")
    np.testing.assert_allclose(
        [v["c"] for v in values[:3]], [0.1, 1.0, 10.0], rtol=1e-15, err_msg="log scale"
    )
    np.testing.assert_allclose(sorted({v["b"] for v in values}), [100.0, 200.0, 300.0], err_msg="linear")


@pytest.mark.parametrize("design", ["random", "lhs"])
def test_random_and_latin_hypercube_designs_are_reproducible_and_inside_the_ranges(design):
    factors = (
        designs.Factor("tau", ("trajectory.smoother_time_constant",), low=0.0, high=0.1),
        designs.Factor("wn", ("trajectory.shaper_frequency",), low=50.0, high=200.0, scale="log"),
        designs.Factor("shaper", ("trajectory.shaper",), values=("zv", "zvd")),
    )
    spec = designs.SweepSpec(factors, design=design, points=20, seed=7)
    values = designs.design_values(spec)
    np.testing.assert_array_equal(values, designs.design_values(spec), err_msg="same seed, same points")
    other = designs.design_values(designs.SweepSpec(factors, design=design, points=20, seed=8))
    np.testing.assert_array_equal(values == other, False, err_msg="another seed, other points")
    tau = np.array([v["tau"] for v in values])
    wn = np.array([v["wn"] for v in values])
    np.testing.assert_array_equal((tau >= 0) & (tau < 0.1) & (wn >= 50) & (wn < 200), True, err_msg="ranges")
    np.testing.assert_array_equal({v["shaper"] for v in values}, {"zv", "zvd"}, err_msg="levels")
    if design == "lhs":  # one point in each of the 20 strata of each factor
        np.testing.assert_array_equal(np.sort(np.floor(tau / 0.1 * 20)), np.arange(20), err_msg="tau strata")
        strata = np.floor(np.log(wn / 50) / np.log(4) * 20)
        np.testing.assert_array_equal(np.sort(strata), np.arange(20), err_msg="wn strata (log)")


BAD_SPECS = [
    ("[sweep]\ndesign = 'sobol'\n", "sweep.design: 'sobol'; allowed: grid, random, lhs"),
    (
        "[sweep]\ndesign = 'lhs'\n[factors.'servo.kd']\nmin = 1.0\nmax = 2.0\n",
        "sweep.points: None: a lhs design needs a positive integer number of points",
    ),
    (
        "[factors.'servo.kd']\nmin = 1.0\nmax = 2.0\n",
        "factors.servo.kd: a grid design needs 'count' (or 'values') for a range",
    ),
    (
        "[factors.'servo.kd']\nvalues = [1.0]\nmin = 1.0\n",
        "factors.servo.kd: give either 'values' or a range ('min', 'max', 'count'), not both",
    ),
    ("[factors.kd]\nvalues = [1.0]\n", "factors.kd: 'kd' must read 'instance.parameter', e.g. 'servo.kd'"),
    (
        "[factors.'servo.kd']\nmin = 2.0\nmax = 1.0\ncount = 2\n",
        "factors.servo.kd: max = 1.0 is below min = 2.0",
    ),
    ("[factors.'servo.kd']\nvalues = [1.0]\nstep = 2\n", "factors.servo.kd: unknown key(s) ['step']"),
    (
        "[sweep]\n[metrics]\nwindow = 0\n[factors.'servo.kd']\nvalues = [1.0]\n",
        "metrics.window: 0 must be > 0",
    ),
    ("[sweep]\n", 'needs at least one [factors."instance.parameter"] table'),
    (
        "[sweep]\ndesign = 'grid'\npoints = 64\n[factors.'servo.kd']\nvalues = [1.0]\n",
        "sweep.points: a grid design does not use it (it runs every combination of the factors' "
        "levels); allowed in [sweep] for a grid design: design, scenario",
    ),
    (
        "[sweep]\nseed = 3\n[factors.'servo.kd']\nvalues = [1.0]\n",
        "sweep.seed: a grid design does not use it",
    ),
    (
        "[sweep]\ndesign = 'random'\npoints = 4\n[factors.'servo.kd']\nmin = 1.0\nmax = 2.0\ncount = 3\n",
        "factors.servo.kd.count: a random design does not use it (it draws uniformly in the range); "
        "allowed for a range in a random design: min, max, scale, set, relative",
    ),
]


@pytest.mark.parametrize(("text", "message"), BAD_SPECS)
def test_bad_sweep_specifications_are_refused_with_their_message(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as raised:
        designs.load_sweep(path)
    assert message in str(raised.value), str(raised.value)


def test_every_point_is_validated_before_anything_runs(build_dir, tmp_path):
    spec = designs.SweepSpec((designs.Factor("servo.kq", ("servo.kq",), values=(1.0,)),))
    with pytest.raises(
        ScenarioError, match="sweep point 0 \\(servo.kq = 1\\): component servo: parameter kq"
    ):
        designs.make_points(spec)
    spec = designs.SweepSpec((designs.Factor("servo.dac_bits", ("servo.dac_bits",), values=(16, 12.5)),))
    with pytest.raises(ScenarioError, match="sweep point 1 .*dac_bits is an Integer, got float"):
        designs.make_points(spec)


def test_relative_factor_multiplies_the_base_value(build_dir):
    factor = designs.Factor(
        "friction", ("plant.coulomb_friction", "plant.static_friction"), values=(0.8, 1.2), relative=True
    )
    points = designs.make_points(designs.SweepSpec((factor,)))
    base = 0.66 * 0.1129848290276167  # paper: m_f = 0.66 lb.in (TrackPlant's default)
    np.testing.assert_allclose(
        [p.overrides["plant.static_friction"] for p in points],
        [0.8 * base, 1.2 * base],
        rtol=1e-15,
        err_msg="both targets scaled",
    )
    np.testing.assert_array_equal([p.values["friction"] for p in points], [0.8, 1.2], err_msg="the column")


def test_the_example_sweep_loads_and_validates(build_dir):
    from pathlib import Path

    spec = designs.load_sweep(
        Path(__file__).resolve().parent.parent / "scenarios" / "sweeps" / "sweep_tau.toml"
    )
    points = designs.make_points(spec)
    np.testing.assert_array_equal(len(points) >= 20, True, err_msg=f"{len(points)} points")


def test_the_specification_example_of_the_docs_runs_as_written(build_dir, tmp_path, capsys):
    # docs/sweeps.md: "runs as written when saved as scenarios/sweeps/example.toml"
    import re
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    docs = (root / "docs" / "sweeps.md").read_text()
    section = docs.split("### The specification")[1]
    example = re.search(r"```toml\n(.*?)```", section, flags=re.DOTALL).group(1)
    (tmp_path / "scenarios" / "sweeps").mkdir(parents=True)
    for scenario in (root / "scenarios").glob("*.toml"):
        shutil.copy(scenario, tmp_path / "scenarios")
    path = tmp_path / "scenarios" / "sweeps" / "example.toml"
    path.write_text(example)
    out = tmp_path / "example.csv"
    np.testing.assert_array_equal(
        main(["sweep", str(path), "--workers", "0", "--out", str(out)]), 0, err_msg="exit code"
    )
    printed = capsys.readouterr().out
    assert "16 points (grid design over trajectory.shaper_frequency, servo.kd, friction), 16 ok" in printed
    rows = runner.read_table(out)
    assert all(r["residual_vibration_end_effector"] is not None for r in rows), "the compliant plant"


# --- the commands ----------------------------------------------------------------------------------------


@pytest.mark.fmu
def test_sweep_command_writes_the_table_and_summarises(build_dir, tmp_path, capsys):
    path = write_spec(tmp_path, '[factors."servo.kd"]\nvalues = [0.96, 1.92]\n')
    out = tmp_path / "out.csv"
    np.testing.assert_array_equal(
        main(["sweep", str(path), "--workers", "0", "--out", str(out)]), 0, err_msg="exit code"
    )
    printed = capsys.readouterr().out
    assert "2 points (grid design over servo.kd), 2 ok, 0 failed" in printed, printed
    assert f"table: {out}" in printed, printed
    np.testing.assert_array_equal(len(runner.read_table(out)), 2, err_msg="rows")


@pytest.mark.fmu
def test_optimize_command_prints_the_trade_off_and_draws_it(build_dir, tmp_path, capsys, monkeypatch):
    # A tiny search (three candidates, the nominal plant, no refinement) through the real pipeline.

    def grid(mode, quick=False):
        return [
            Candidate("none"),
            Candidate("smoother", 0.05),
            Candidate("zv", 0.0, mode.frequency, mode.damping),
        ]

    monkeypatch.setattr(shaping, "candidate_grid", grid)
    out = tmp_path / "opt"
    code = main(["optimize", "--workers", "0", "--uncertainty", "0", "--refinements", "0", "--out", str(out)])
    np.testing.assert_array_equal(code, 0, err_msg="exit code")
    printed = capsys.readouterr().out
    for expected in (
        "dominant mode wn = 116.58 rad/s, zeta = 0.1429 sampled",
        "the nominal plant only",
        "smoother tau 50 ms",
        "paper",
        "OPTIMUM",
        "against the paper's tau = 0.05 s",
        "motion completion within 10 encoder counts",
    ):
        assert expected in printed, (expected, printed)
    assert "optimum: ZV 116.6 rad/s, zeta 0.143" in printed, printed
    np.testing.assert_array_equal(
        (out.with_suffix(".png").stat().st_size > 10_000, len(runner.read_table(out.with_suffix(".csv")))),
        (True, 3),
        err_msg="figure and table",
    )


def test_optimizer_refines_around_the_best_within_the_bound():

    mode = shaping.closed_loop_mode()
    neighbours = shaping.refine_around(Candidate("zv", 0.0, 116.0, 0.14), mode, 1)
    np.testing.assert_array_equal(len(neighbours), 8, err_msg="a 3 x 3 neighbourhood less its centre")
    np.testing.assert_allclose(
        sorted({c.shaper_frequency for c in neighbours}),
        [116.0 - 0.025 * mode.frequency, 116.0, 116.0 + 0.025 * mode.frequency],
        rtol=1e-12,
        err_msg="half the grid spacing",
    )
    smoother = shaping.refine_around(Candidate("smoother", 0.02), mode, 2)
    np.testing.assert_allclose(
        [c.smoother_time_constant for c in smoother],
        [0.02 * 0.9375, 0.02 * 1.0625],
        rtol=1e-12,
        err_msg="tau neighbours",
    )
    rows = []
    for candidate, increase, vibrations in (
        (Candidate("none"), 0.0, [3e-4, 4e-4]),
        (Candidate("zv", 0.0, 116.0, 0.14), 0.03, [1e-5, 3e-5]),
        (Candidate("zvd", 0.0, 116.0, 0.14), 0.06, [0.0, 1e-5]),
    ):
        for variant, vibration in zip(shaping.plant_variants(0.2)[:2], vibrations, strict=True):
            rows.append(
                (
                    candidate,
                    variant,
                    {
                        "status": "ok",
                        "motion_time": 1.0,
                        "motion_time_increase": increase,
                        "residual_vibration": vibration,
                        "residual_vibration_plant": vibration,
                    },
                )
            )
    summaries = shaping.summarize(rows)
    np.testing.assert_array_equal(
        [s.worst_vibration for s in summaries], [4e-4, 3e-5, 1e-5], err_msg="worst case"
    )
    np.testing.assert_array_equal(
        shaping.choose(summaries, "vibration", 0.0345).candidate.shaper,
        "zv",
        err_msg="the bound excludes ZVD",
    )
    np.testing.assert_array_equal(
        shaping.choose(summaries, "vibration", 0.1).candidate.shaper,
        "zvd",
        err_msg="a looser bound admits it",
    )
    np.testing.assert_array_equal(
        shaping.choose(summaries, "time", 5e-5).candidate.shaper, "zv", err_msg="the fastest within 0.05 mm"
    )
    np.testing.assert_array_equal(
        [s.candidate.shaper for s in shaping.pareto(summaries)],
        ["none", "zv", "zvd"],
        err_msg="all three are non-dominated",
    )
    assert math.isclose(shaping.plant_variants(0.2)[1].inertia, 0.8), "corners at 1 -+ 0.2"


def test_the_ranking_measure_can_be_the_plants_continuous_position():

    a = shaping.Summary(Candidate("zv", 0.0, 110.0, 0.1), 0.9, 0.02, 0.0, 1.5e-5, 3e-5, 0)
    b = shaping.Summary(Candidate("zv", 0.0, 120.0, 0.1), 0.9, 0.02, 0.0, 2.9e-5, 1e-5, 0)
    np.testing.assert_array_equal(
        [
            shaping.choose([a, b], "vibration", 0.0345, rank_by=r).candidate.shaper_frequency
            for r in shaping.RANK_BY
        ],
        [110.0, 120.0],
        err_msg="encoder first (SPEC section 5), or the plant's position first",
    )
    np.testing.assert_array_equal(
        shaping.choose([a, b], "time", 2e-5, rank_by="plant").candidate.shaper_frequency,
        120.0,
        err_msg="a vibration bound on the plant's position",
    )


# --- motion completion from the command (SPEC section 4) -------------------------------------------


def test_command_completion_is_the_first_sample_after_which_the_command_stays_within():
    # A command that enters a 0.1 mm band at 0.3 s, leaves it over [0.4, 0.5) s (0.5 mm over) and is
    # on the target from 0.5 s: SPEC section 4's completion is 0.5 s, the first entry is not.
    from orchestrator.engine.master import Result

    time = np.arange(1001) * 1e-3
    target, move_start = 0.1, 0.05
    position = np.where(time < 0.3, target - 0.01 * (0.3 - time), target)
    position = np.where((time >= 0.4 - 1e-9) & (time < 0.5 - 1e-9), target + 5e-4, position)
    rows = np.zeros(len(time), dtype=[("time", float), ("trajectory.position", float)])
    rows["time"], rows["trajectory.position"] = time, position
    move = {"start_position": 0.0, "distance": target, "move_start": move_start, "sample_time": 1e-3}
    command = Result(rows, parameters={"trajectory": move})
    np.testing.assert_allclose(
        [metrics.result_command_completion(command, 1e-4), experiments.command_completion(command, 1e-4)],
        [0.5, 0.5 - move_start],
        rtol=1e-12,
        err_msg="the sweep's (absolute) and the report's (from the move start)",
    )


@pytest.mark.fmu
def test_a_points_few_outputs_give_the_metrics_of_the_whole_result(build_dir):
    # A point records the command and the servo's measured_position (Reals, read in calls a step
    # makes anyway), not the generator's done and the encoder counts: the completion found from
    # the command is done's sample, and measured_position is counts x travel, to the bit.
    short = {"distance": 0.05, "max_velocity": 0.5, "max_acceleration": 2.5, "max_jerk": 500.0}
    cases = [
        {"shaper": "none", "smoother_time_constant": 0.0},
        {"shaper": "smoother", "smoother_time_constant": 0.02},
        {"smoother_time_constant": 0.05, "start_position": 0.3, "distance": -0.05},
        {"shaper": "zv", "shaper_frequency": 122.4},
        {"shaper": "zvd", "shaper_frequency": 100.0, "shaper_damping": 0.1, "start_position": -0.123},
        {"smoother_time_constant": 0.01, "completion_tolerance": 1e-5, "move_start": 0.0123},
    ]
    experiment = Experiment(stop_time=1.2)
    for case in cases:
        system = default_system(**{**short, **case})
        outputs = runner.point_outputs(system)
        assert outputs == ("trajectory.position", "servo.measured_position"), outputs
        whole = simulate(system, experiment, build_dir=build_dir)
        few = simulate(system, experiment, build_dir=build_dir, output=[*outputs, "plant.position"])
        travel = whole.parameters["servo"]["travel_per_count"]
        np.testing.assert_array_equal(
            few["servo.measured_position"], whole["servo.encoder_counts"] * travel, err_msg=str(case)
        )
        expected = result_metrics(whole, window=0.3)
        assert expected.completion_time is not None and expected.residual_vibration is not None, case
        assert result_metrics(few, trajectory="trajectory", servo="servo", window=0.3) == expected, case
    # another FMU as the trajectory or the servo: its done flag, its encoder counts
    other = default_system()
    for name in ("trajectory", "servo"):
        other = other.with_component(replace(other.component(name), fmu=f"other_{name}.fmu"))
    assert runner.point_outputs(other) == ("trajectory.position", "trajectory.done", "servo.encoder_counts")


def test_command_completions_follow_the_start_time():
    # The paper's move, replayed from the slave class: started at 200 s it completes 200 s later.
    move = {**default_system().component("trajectory").parameters, "move_start": 0.0}
    count = 0.57755e-3 * 0.0254  # m per encoder count (SPEC section 2)
    tolerances = [None, 1 * count, 10 * count]
    at_zero = runner.command_completions(move, tolerances)
    later = runner.command_completions({**move, "move_start": 200.0}, tolerances, start_time=200.0)
    assert None not in at_zero and None not in later, (at_zero, later)
    np.testing.assert_allclose(np.subtract(later, 200.0), at_zero, atol=1e-9, err_msg="shifted by 200 s")
    # and the horizon counts from the start: a 0.5 s horizon is too short for a 0.88 s move
    for start in (0.0, 200.0):
        short = runner.command_completions({**move, "move_start": start}, tolerances, start, horizon=0.5)
        np.testing.assert_array_equal(short, [None] * 3, err_msg=f"start {start} s")


def test_command_completions_are_kept_by_what_determines_the_command(monkeypatch):
    # kept answers are the replay's own; the unshaped command of a sweep over the smoother's or
    # ZV's parameters is replayed once; any parameter that the shaper reads makes another command
    monkeypatch.setattr(runner, "_COMMANDS", {})
    move = dict(default_system().component("trajectory").parameters)
    tolerances = [None, 10 * 0.57755e-3 * 0.0254]
    cases = [
        {"shaper": "none", "smoother_time_constant": tau, "shaper_frequency": wn}
        for tau in (0.0, 0.02, 0.05)
        for wn in (100.0, 122.4)
    ]

    def replayed(case):
        return runner._replay_completions({**move, **case}, tolerances, 0.0, 120.0)

    for case in cases:
        got = runner.command_completions({**move, **case}, tolerances)
        np.testing.assert_array_equal(got, replayed(case))
    np.testing.assert_array_equal(len(runner._COMMANDS), 1, err_msg="one unshaped command")
    shaped = [
        {"shaper": "smoother", "smoother_time_constant": 0.02},
        {"shaper": "smoother", "smoother_time_constant": 0.05},
        {"shaper": "zv", "shaper_frequency": 100.0},
        {"shaper": "zv", "shaper_frequency": 122.4},
        {"shaper": "zv", "shaper_frequency": 122.4, "shaper_damping": 0.1},
    ]
    answers = [runner.command_completions({**move, **case}, tolerances) for case in shaped]
    for case, got in zip(shaped, answers, strict=True):
        np.testing.assert_array_equal(got, replayed(case))
    np.testing.assert_array_equal(len(runner._COMMANDS), 6, err_msg="each shaped command its own")
    assert len({tuple(a) for a in answers}) == 5, answers
    # a refused parameter is refused on every call, never answered from what was kept
    for _ in range(2):
        with pytest.raises(Exception, match="smoother_time_constant"):
            runner.command_completions({**move, "shaper": "none", "smoother_time_constant": -1.0}, tolerances)


def test_a_table_row_without_an_index_is_kept_and_sorted_last(tmp_path):
    # a row of the table with an empty index (a table written by hand, or by another tool)
    columns = runner.table_columns(["a"], ())
    table = tmp_path / "table.csv"
    rows = [
        {"index": None, "point_id": "foreign", "a": 2.0, "status": "ok", "error": ""},
        {"index": 0, "point_id": "p0", "a": 1.0, "status": "ok", "error": ""},
    ]
    runner.write_table(table, columns, rows)
    point = designs.Point(
        0, {"a": 1.0}, {}, {"index": 0, "point_id": "p0", "values": {"a": 1.0}, "timeout": 1.0}
    )
    got = runner.run_points([point], table, columns, workers=0, keep_other=True)
    np.testing.assert_array_equal(list(got), ["p0"], err_msg="the point's row, from the table")
    np.testing.assert_array_equal(
        [r["point_id"] for r in runner.read_table(table)], ["p0", "foreign"], err_msg="sorted, None last"
    )


# --- the optimizer's table: points known by their content ------------------------------------------


def test_a_point_is_known_by_its_content_not_by_its_index(build_dir):
    spec = designs.SweepSpec((designs.Factor("servo.kd", ("servo.kd",), values=(0.96,)),))
    values = [{"servo.kd": 0.96}, {"servo.kd": 1.92}]
    first = designs.make_points(spec, values)
    later = designs.make_points(spec, values[::-1], first_index=7)
    np.testing.assert_array_equal(
        [p.point_id for p in later],
        [p.point_id for p in first[::-1]],
        err_msg="the same points, other indices",
    )
    assert first[0].point_id != first[1].point_id


def _optimize(table, monkeypatch, candidates, **options):
    """sweep.optimize on the nominal plant, one tolerance, no refinement, the given grid."""

    monkeypatch.setattr(shaping, "candidate_grid", lambda mode, quick=False: candidates(mode))
    return optimizer.optimize(table, uncertainty=0.0, tolerances=(), refinements=0, workers=0, **options)


def _zv(mode):
    return Candidate("zv", 0.0, mode.frequency, mode.damping)


@pytest.mark.fmu
def test_runs_with_other_options_reuse_the_table_and_keep_its_index_unique(build_dir, tmp_path, monkeypatch):
    table = tmp_path / "optimize.csv"
    first = _optimize(table, monkeypatch, lambda mode: [Candidate("none"), Candidate("smoother", 0.05)])
    np.testing.assert_array_equal(first.computed, 2, err_msg="a new table: both computed")
    # another grid and another ranking: the smoother's point is the same point
    second = _optimize(
        table, monkeypatch, lambda mode: [Candidate("smoother", 0.05), _zv(mode)], rank_by="plant"
    )
    np.testing.assert_array_equal(second.computed, 1, err_msg="only the ZV point is new")
    rows = runner.read_table(table)
    np.testing.assert_array_equal(sorted(r["index"] for r in rows), [0, 1, 2], err_msg="one index a point")
    np.testing.assert_array_equal(len({r["point_id"] for r in rows}), 3, err_msg="one row a point")
    third = _optimize(table, monkeypatch, lambda mode: [Candidate("none"), _zv(mode)], rank_by="plant")
    np.testing.assert_array_equal(third.computed, 0, err_msg="all in the table")


@pytest.mark.fmu
def test_the_answer_is_the_best_candidate_the_table_holds_for_the_study(build_dir, tmp_path, monkeypatch):
    table = tmp_path / "optimize.csv"
    first = _optimize(table, monkeypatch, lambda mode: [Candidate("none"), _zv(mode)])
    zv = next(s for s in first.summaries[""] if s.candidate.shaper == "zv")

    # a later search that does not visit the ZV candidate, bounded on the vibration
    def smoother_only(mode):
        return [Candidate("smoother", 0.05)]

    loose = _optimize(table, monkeypatch, smoother_only, objective="time", bound=1.0)
    tau = next(s for s in loose.summaries[""] if s.candidate.shaper == "smoother")
    assert zv.worst_vibration < tau.worst_vibration, (zv, tau)
    assert zv.motion_time_increase < tau.motion_time_increase, (zv, tau)
    bound = (zv.worst_vibration + tau.worst_vibration) / 2  # ZV within it, tau = 0.05 s not
    study = _optimize(table, monkeypatch, smoother_only, objective="time", bound=bound)
    np.testing.assert_array_equal(study.computed, 0, err_msg="nothing new")
    np.testing.assert_array_equal(
        study.optimum().candidate, zv.candidate, err_msg="the ZV point of the first run, from the table"
    )


@pytest.mark.fmu
def test_a_second_run_with_the_same_options_computes_nothing_and_answers_the_same(
    build_dir, tmp_path, monkeypatch
):
    """The table's candidates take part in the answer but do not seed the search's refinements:
    an earlier run's last round once moved the next run's first one, so the same command computed
    new points and named another best smoother (docs/sweeps.md's transcript, run twice)."""
    table = tmp_path / "optimize.csv"
    grid = [Candidate("none"), Candidate("smoother", 0.004), Candidate("smoother", 0.008)]
    monkeypatch.setattr(shaping, "candidate_grid", lambda mode, quick=False: grid)

    def run():
        return optimizer.optimize(table, uncertainty=0.0, tolerances=(), refinements=2, workers=0)

    first, second = run(), run()
    assert first.computed > len(grid), "the refinements added candidates"
    np.testing.assert_array_equal(second.computed, 0, err_msg="everything is in the table")
    answers = [{(s.candidate, s.worst_vibration) for s in study.summaries[""]} for study in (first, second)]
    assert answers[0] == answers[1], "the same candidates, the same vibrations"

    np.testing.assert_array_equal(second.optimum().candidate, first.optimum().candidate)
