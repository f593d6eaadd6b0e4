"""Sweeps and the optimizer on a cycle of moves (orchestrator.sweep.cycles): the table's numbers
are those of the same point run on its own, the optimum is the table's least worst-case cycle."""

import textwrap

import numpy as np
import pytest

from orchestrator import Experiment, load_scenario, simulate
from orchestrator.cli import main
from orchestrator.measure.metrics import result_cycle_metrics, throughput_loss
from orchestrator.sweep import design, runner
from orchestrator.sweep.cycles import CYCLE_METRICS, choose_cycle, cycle_point_metrics
from orchestrator.sweep.optimize import optimize_cycle

CYCLE = textwrap.dedent(
    """
    [experiment]
    stop_time = 3.0

    [components.trajectory.parameters]
    shaper = "smoother"
    smoother_time_constant = 0.02

    [cycle]
    repeats = 2
    completion_rule = "in_position"
    moves = [{ target = 0.03, dwell = 0.1 }, { target = 0.05, dwell = 0.05 }, { target = 0.0, dwell = 0.1 }]
    """
)


@pytest.fixture
def cycle_scenario(tmp_path):
    path = tmp_path / "cycle.toml"
    path.write_text(CYCLE)
    return path


def write_sweep(folder, scenario, metrics: str = "window = 0.3") -> object:
    path = folder / "sweep.toml"
    path.write_text(
        textwrap.dedent(
            f"""
            [sweep]
            scenario = "{scenario.name}"

            [experiment]
            stop_time = "auto"

            [metrics]
            {metrics}

            [factors."trajectory.smoother_time_constant"]
            values = [0.0, 0.02, 0.05]
            """
        )
    )
    return path


def test_a_sweep_over_a_cycle_holds_the_cycle_metrics_of_each_point_run_on_its_own(
    build_dir, tmp_path, cycle_scenario
):
    spec = design.load_sweep(write_sweep(tmp_path, cycle_scenario))
    rows = runner.run_sweep(spec, tmp_path / "table.csv", workers=0)
    assert [r["status"] for r in rows] == ["ok"] * 3, [r["error"] for r in rows]
    assert runner.read_header(tmp_path / "table.csv")[-len(CYCLE_METRICS) - 3 : -3] == list(CYCLE_METRICS)
    base, _ = load_scenario(cycle_scenario)
    for row in rows:
        tau = row["trajectory.smoother_time_constant"]
        system = base.with_parameters({"trajectory.smoother_time_constant": tau})
        result = simulate(system, Experiment(stop_time=row["stop_time"]))
        expected = cycle_point_metrics(result, window=0.3)
        for name in CYCLE_METRICS:
            assert row[name] == expected[name], (name, row[name], expected[name])
        metrics = result_cycle_metrics(result, window=0.3)
        assert metrics.complete and row["cycle_time"] == metrics.cycle_time
        np.testing.assert_allclose(row["moves_per_hour"], 3600 * 3 / row["cycle_time"], rtol=1e-15)
    # a longer smoother, a longer cycle (in position: the command's tail dominates here)
    assert rows[0]["cycle_time"] < rows[2]["cycle_time"]


def test_extra_tolerances_are_refused_on_a_cycle(build_dir, tmp_path, cycle_scenario):
    spec = design.load_sweep(write_sweep(tmp_path, cycle_scenario, "extra_tolerances = [10]"))
    with pytest.raises(
        runner.SweepError, match=r"extra_tolerances = \[10.0\]: the extra completion tolerances"
    ):
        runner.run_sweep(spec, tmp_path / "table.csv", workers=0)


def test_a_cycle_that_does_not_complete_is_a_failed_point_with_its_message(
    build_dir, tmp_path, cycle_scenario
):
    path = write_sweep(tmp_path, cycle_scenario)
    path.write_text(path.read_text().replace('stop_time = "auto"', "stop_time = 0.5"))
    rows = runner.run_sweep(design.load_sweep(path), tmp_path / "table.csv", workers=0)
    assert {r["status"] for r in rows} == {"error"}
    assert all("the cycle did not complete by stop_time = 0.5 s (" in r["error"] for r in rows), rows[0][
        "error"
    ]


@pytest.mark.slow
def test_the_optimum_on_a_cycle_is_the_least_worst_case_cycle_of_the_table(build_dir, tmp_path):
    # one cycle of two moves, a 0.2 s window: 17 candidates on 9 plants
    scenario = tmp_path / "two.toml"
    scenario.write_text(
        '[components.trajectory.parameters]\nshaper = "none"\n\n[cycle]\ncompletion_rule = "in_position"\n'
        "moves = [{ target = 0.03, dwell = 0.02 }, { target = 0.0, dwell = 0.02 }]\n"
    )
    table = tmp_path / "optimize.csv"
    study = optimize_cycle(table, scenario, uncertainty=0.1, quick=True, refinements=0, workers=0, window=0.2)
    rows = runner.read_table(table)
    assert len(rows) == study.runs == 17 * 9 and study.failed == 0
    worst: dict = {}
    for row in rows:
        key = (row["shaper"], row["smoother_time_constant"], row["shaper_frequency"], row["shaper_damping"])
        worst[key] = max(worst.get(key, 0.0), row["cycle_time"])
    best = min(worst, key=worst.get)
    optimum = study.optimum()
    assert (optimum.candidate.shaper, optimum.candidate.smoother_time_constant) == best[:2]
    assert optimum.worst_cycle_time == worst[best]
    # the loss against the unshaped cycle on the nominal plant, from the table's two rows
    nominal = [r for r in rows if r["inertia"] == r["damping"] == r["friction"] == 1.0]
    unshaped = next(r for r in nominal if r["shaper"] == "none")
    mine = next(
        r for r in nominal if (r["shaper"], r["smoother_time_constant"], r["shaper_frequency"]) ==
        (best[0], best[1], best[2])
    )  # fmt: skip
    np.testing.assert_allclose(
        3600 * optimum.loss, throughput_loss(mine["cycle_time"], unshaped["cycle_time"])[0], rtol=1e-12
    )
    # a bound on the vibration keeps the optimum within it
    bound = 0.5 * max(s.worst_vibration for s in study.summaries if s.complete)
    bounded = choose_cycle(study.summaries, bound)
    assert bounded is not None and bounded.worst_vibration <= bound
    assert any("OPTIMUM" in line for line in study.table())


def test_robotrack_optimize_on_a_cycle(build_dir, tmp_path, cycle_scenario, capsys):
    out = tmp_path / "opt"
    argv = ["optimize", "--scenario", str(cycle_scenario), "--quick", "--uncertainty", "0",
            "--refinements", "0", "--workers", "0", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "objective: the least worst-case cycle time over the plants" in printed
    assert "against the unshaped cycle: cycle" in printed and "optimum:" in printed
    assert out.with_suffix(".png").stat().st_size > 1000
    assert main([*argv, "--max-increase", "3.45"]) == 2
    assert "runs a cycle, which is optimised on its throughput" in capsys.readouterr().err


def test_robotrack_sweep_on_a_cycle_names_the_shortest_cycle(build_dir, tmp_path, cycle_scenario, capsys):
    assert main(["sweep", str(write_sweep(tmp_path, cycle_scenario)), "--workers", "0",
                 "--out", str(tmp_path / "t.csv")]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "shortest cycle:" in printed and "moves/h) at trajectory.smoother_time_constant = 0.0" in printed
