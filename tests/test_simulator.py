"""The reusable Simulator: reused instances give the bits of fresh ones, recorded variables,
results streamed to CSV, and what a run leaves behind in the process."""

import gc
import os
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchestrator import (
    Component,
    Experiment,
    ScenarioError,
    SimulationError,
    Simulator,
    default_system,
    simulate,
)
from orchestrator.builder.build import build_fmu
from orchestrator.engine import instances as instances_module
from orchestrator.engine import rows as rows_module
from orchestrator.files import write_csv

T = 1e-3
SHORT = {"distance": 0.05, "max_velocity": 0.5, "max_acceleration": 2.5, "max_jerk": 500.0}
EXPERIMENT = Experiment(stop_time=0.2, step_size=T)
GAINS = ({"servo.kd": 1.92}, {"servo.kd": 0.5, "trajectory.distance": -0.03}, {})


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return build_fmu(Path(__file__).parent / "slaves" / "faulty_slave.py", tmp_path_factory.mktemp("faulty"))


@pytest.fixture(scope="module")
def fresh(build_dir):
    """What one-shot simulate() gives for each parameter set: fresh instances every time."""
    return [simulate(default_system(**SHORT).with_parameters(p), EXPERIMENT).rows for p in GAINS]


def _equal(result, rows, what):
    np.testing.assert_array_equal(result.rows, rows, err_msg=what)


def test_reused_instances_give_the_bits_of_fresh_ones_across_parameter_changes(build_dir, fresh):
    with Simulator(default_system(**SHORT), EXPERIMENT) as simulator:
        _equal(simulator.run(GAINS[-1]), fresh[-1], "first run")
        components = {name: i.fmu.component for name, i in simulator._instances.items()}
        for round_ in range(2):
            for parameters, rows in zip(GAINS, fresh, strict=True):
                _equal(simulator.run(parameters), rows, f"round {round_}, {parameters}")
        # the same instances all along (fmi2Reset), none instantiated anew
        assert {name: i.fmu.component for name, i in simulator._instances.items()} == components


def test_the_bits_after_failed_runs_are_those_of_fresh_instances(build_dir, fresh, faulty):
    system = default_system(**SHORT).with_component(Component("faulty", faulty, {"fail_time": 1.0}))
    reference = simulate(system, EXPERIMENT).rows
    with Simulator(system, EXPERIMENT) as simulator:
        _equal(simulator.run(), reference, "first run")
        # a refused step (fmi2Discard): the instance is reset and reused
        with pytest.raises(SimulationError) as raised:
            simulator.run({"faulty.fail_time": 0.05})
        assert (raised.value.component, raised.value.status) == ("faulty", "Discard")
        kept = simulator._instances["faulty"]
        _equal(simulator.run(), reference, "after a Discard")
        assert simulator._instances["faulty"] is kept
        # a bad parameter (fmi2Fatal at initialization): that instance is abandoned, a new one runs
        abandoned = len(instances_module._ABANDONED)
        plant = simulator._instances["plant"]
        with pytest.raises(SimulationError) as raised:
            simulator.run({"plant.inertia": -1.0})
        assert (raised.value.component, raised.value.status) == ("plant", "Fatal")
        assert "inertia = -1.0 is out of range" in str(raised.value)
        _equal(simulator.run(), reference, "after a Fatal")
        assert simulator._instances["plant"] is not plant and plant in instances_module._ABANDONED
        assert len(instances_module._ABANDONED) == abandoned + 1
        # a fatal failure mid-run (a raising slave), then a run interrupted by its progress callback
        with pytest.raises(SimulationError) as raised:
            simulator.run({"faulty.fail_time": 0.1, "faulty.mode": 1})
        assert (raised.value.status, raised.value.time) == ("Fatal", 0.1)

        def interrupt(done, total):
            raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            simulator.run(progress=interrupt, experiment=replace(EXPERIMENT, stop_time=2.0))
        _equal(simulator.run(), reference, "after a fatal step and an interrupted run")


def test_the_error_keeps_the_rows_and_the_log_of_its_own_run_only(build_dir, faulty):
    system = default_system(**SHORT).with_component(Component("faulty", faulty, {"fail_time": 0.05}))
    with Simulator(system, EXPERIMENT) as simulator:
        for _ in range(2):
            with pytest.raises(SimulationError) as raised:
                simulator.run()
            error = raised.value
            np.testing.assert_array_equal(error.result.rows["time"], np.arange(51) * 1e-3)
            np.testing.assert_array_equal(error.result.rows["faulty.steps"], np.arange(51))
            assert len([line for line in error.log if "refusing the step" in line]) == 1, error.log


def test_each_run_may_have_its_own_experiment(build_dir):
    system = default_system(**SHORT)
    cases = [
        Experiment(stop_time=0.05),
        Experiment(start_time=0.25, stop_time=0.45, output_interval=0.01),
        Experiment(stop_time=0.1, algorithm="jacobi"),
        Experiment(stop_time=0.1, step_size=T / 5, output_interval=T),
    ]
    multi_rate = system
    for name in ("servo", "trajectory"):
        multi_rate = multi_rate.with_component(replace(system.component(name), step_multiple="auto"))
    with Simulator(system) as simulator, Simulator(multi_rate) as slow:
        for experiment in cases:
            _equal(simulator.run(experiment=experiment), simulate(system, experiment).rows, str(experiment))
        _equal(slow.run(experiment=cases[3]), simulate(multi_rate, cases[3]).rows, "multi-rate")


def test_recorded_variables_are_the_ones_named_in_their_order(build_dir):
    system = default_system(**SHORT)
    everything = simulate(system, EXPERIMENT)
    names = ["servo.dac_counts", "plant.theta", "trajectory.done", "servo.position_command", "plant.inertia"]
    for every in (None, 0.01):
        experiment = replace(EXPERIMENT, output_interval=every)
        full = everything if every is None else simulate(system, experiment)
        chosen = simulate(system, experiment, output=names)
        assert chosen.columns == ("time", *names)
        assert chosen.units == {"time": "s", **{name: full.units.get(name) for name in names[:3]},
                                "servo.position_command": "m", "plant.inertia": "kg.m2"}  # fmt: skip
        for name in ("time", *names[:3]):
            np.testing.assert_array_equal(chosen[name], full[name], err_msg=name)
        assert chosen.rows.dtype["trajectory.done"] == np.bool_
        if every is None:  # an input: the value set before the step that ends at the row's time
            np.testing.assert_array_equal(
                chosen["servo.position_command"][1:], full["trajectory.position"][:-1]
            )
        np.testing.assert_array_equal(chosen["plant.inertia"], full.parameters["plant"]["inertia"])
    nothing = simulate(system, EXPERIMENT, output=[])
    assert nothing.columns == ("time",) and len(nothing.rows) == 201


@pytest.mark.parametrize(
    ("output", "message"),
    [
        (["plant.nothing"], "output 'plant.nothing': TrackPlant (plant) has no variable 'nothing'"),
        (["crane.theta"], "output 'crane.theta': expected 'instance.variable' with instance one of"),
        (["theta"], "output 'theta': expected 'instance.variable'"),
        (["servo.gain_convention"], "output 'servo.gain_convention': a String variable"),
        (["plant.theta", "plant.theta"], "output 'plant.theta' is listed twice"),
        ("plant.theta", "output = 'plant.theta': give a list of 'instance.variable' names"),
    ],
)
def test_a_bad_recorded_variable_is_refused_before_anything_runs(build_dir, output, message):
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Simulator(default_system(), EXPERIMENT, output=output)


def test_bad_run_parameters_are_refused_before_anything_runs(build_dir):
    with Simulator(default_system(**SHORT), EXPERIMENT) as simulator:
        with pytest.raises(ScenarioError, match="parameter kq is not a parameter of ServoChain"):
            simulator.run({"servo.kq": 1.0})
        with pytest.raises(ScenarioError, match="kd = 'x': kd is a Real, got str"):
            simulator.run({"servo.kd": "x"})
        with pytest.raises(ScenarioError, match="stop_time = 0.0 s must be > start_time"):
            simulator.run(experiment=Experiment(stop_time=0.0))
        assert simulator.run().time[-1] == 0.2


@pytest.mark.parametrize("every", [None, 0.003])
def test_a_streamed_run_writes_the_bytes_of_write_csv(build_dir, tmp_path, monkeypatch, every):
    monkeypatch.setattr(rows_module, "CSV_CHUNK_ROWS", 7)  # many chunks, the last one partial
    system = default_system(**SHORT)
    experiment = replace(EXPERIMENT, output_interval=every)
    kept = simulate(system, experiment)
    streamed = simulate(system, experiment, csv=tmp_path / "streamed.csv")
    assert streamed.csv == tmp_path / "streamed.csv" and streamed.csv_rows == len(kept.rows)
    assert len(streamed.rows) == 0 and streamed.columns == kept.columns
    write_csv(tmp_path / "kept.csv", kept.rows)
    assert streamed.csv.read_bytes() == (tmp_path / "kept.csv").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.csv", "streamed.csv"]


def test_a_failed_streamed_run_keeps_the_rows_so_far_and_a_refused_one_leaves_no_file(
    build_dir, tmp_path, faulty, monkeypatch
):
    monkeypatch.setattr(rows_module, "CSV_CHUNK_ROWS", 16)
    system = default_system(**SHORT).with_component(Component("faulty", faulty, {"fail_time": 0.05}))
    with Simulator(system, EXPERIMENT) as simulator:
        with pytest.raises(SimulationError) as raised:
            simulator.run(csv=tmp_path / "failed.csv")
        assert raised.value.result.csv_rows == 51
        lines = (tmp_path / "failed.csv").read_text().splitlines()
        assert len(lines) == 52 and lines[-1].startswith("0.05,")
        with pytest.raises(SimulationError):
            simulator.run({"plant.inertia": -1.0}, csv=tmp_path / "refused.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["failed.csv"]


def test_a_simulator_runs_one_run_at_a_time_and_not_after_close(build_dir):
    simulator = Simulator(default_system(**SHORT), EXPERIMENT)
    started, release = threading.Event(), threading.Event()

    def slow(done, total):
        started.set()
        release.wait(30)

    thread = threading.Thread(target=simulator.run, kwargs={"progress": slow,
                              "experiment": replace(EXPERIMENT, stop_time=1.0)})  # fmt: skip
    thread.start()
    assert started.wait(30)
    with pytest.raises(RuntimeError, match="running already: one run at a time"):
        simulator.run()
    release.set()
    thread.join(30)
    simulator.close()
    simulator.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        simulator.run()


def test_simulators_on_threads_are_each_exact(build_dir, fresh):
    results = {}

    def work(i):
        with Simulator(default_system(**SHORT), EXPERIMENT) as simulator:
            results[i] = [simulator.run(GAINS[(i + j) % 3]).rows for j in range(3)]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    for i in range(3):
        for j in range(3):
            np.testing.assert_array_equal(results[i][j], fresh[(i + j) % 3], err_msg=f"thread {i}, run {j}")


def _resident() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="reads the resident size from /proc")
def test_runs_of_a_simulator_leave_nothing_behind(build_dir):
    # one-shot simulate() leaves ~80 kB per run here (pythonfmu executes the slave module for
    # every instance, and fmpy loads a library copy per extraction): 300 runs would add ~24 MB
    # the process's memory settles over the first few hundred runs (~1.5 MB once, the allocator's
    # and the FMUs' caches: measured flat from 300 to 1000 runs), so warm up that long first
    with Simulator(default_system(**SHORT), Experiment(stop_time=0.01)) as simulator:
        for i in range(300):
            simulator.run({"servo.kd": 0.5 + i % 5 * 0.1})
        gc.collect()
        before = _resident()
        for i in range(300):
            simulator.run({"servo.kd": 0.5 + i % 5 * 0.1})
        gc.collect()
        growth = _resident() - before
    assert growth < 300 * 10_000, f"{growth / 300:.0f} bytes per run"


def test_a_macro_step_reads_only_the_connected_outputs_unless_it_records(build_dir):
    # default system: servo set, doStep, get torque; plant set, doStep, get theta; trajectory
    # doStep, get position (straight into the inputs); recording: every output, one get per
    # instance and type (the trajectory's Real, Integer and Boolean outputs: three)
    with Simulator(default_system(**SHORT), EXPERIMENT) as simulator:
        simulator.run()
        assert simulator._calls == (8, 11)
        simulator.run(experiment=replace(EXPERIMENT, algorithm="jacobi"))
        assert simulator._calls == (8, 11)
    with Simulator(default_system(**SHORT), EXPERIMENT, output=["plant.theta"]) as simulator:
        simulator.run()
        assert simulator._calls == (8, 8)  # theta is read anyway: one get of the connected and recorded


def test_kept_simulators_give_what_simulate_gives_and_are_bounded(build_dir):
    """run_kept (the sweeps' and the optimizer's runs) keeps one simulator per system shape: the
    rows of simulate() for every system, also for two of one shape where only one sets a value
    (kd set to 1.92, then left at the FMU's start: different shapes, never the stale 1.92)."""
    from orchestrator.engine import simulators

    base = default_system(**SHORT)
    servo = base.component("servo")
    unset = {k: v for k, v in servo.parameters.items() if k != "kd"}
    systems = [
        base.with_parameters({"servo.kd": 1.92}),
        base.with_parameters({"servo.kd": 0.5}),
        base.with_component(Component("servo", servo.fmu, unset)),  # kd not set: the FMU's start value
        default_system(**SHORT).with_component(Component("plant", "CompliantTrackPlant")),
        default_system(**SHORT).with_parameters({"servo.kd": 1.92}),
    ]
    simulators.close_kept()  # what earlier tests left on this thread (the paper's runs keep theirs)
    try:
        for system in systems:
            kept = simulators.run_kept(system, EXPERIMENT)
            assert kept.rows.tobytes() == simulate(system, EXPERIMENT).rows.tobytes()
        assert len(simulators._LOCAL.kept) == 3  # three shapes: kd set, kd not set, the compliant plant
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(simulators, "KEPT_PER_THREAD", 1)
            simulators.run_kept(systems[2], EXPERIMENT)
            assert len(simulators._LOCAL.kept) == 1
    finally:
        simulators.close_kept()
    assert not simulators._LOCAL.kept and not simulators._ALL


def test_kept_simulators_record_what_they_are_asked_and_the_optional_outputs_the_plant_has(build_dir):
    """A sweep point records only what its metrics read (run_kept(output=, output_if_present=)):
    the named columns, then those of the optional ones the system's FMUs have, with the bits of
    the same columns of a run that records everything."""
    from orchestrator.engine import simulators

    wanted = ("trajectory.position", "servo.encoder_counts")
    optional = ("plant.position", "plant.end_effector_position")
    simulators.close_kept()  # what earlier tests left on this thread
    try:
        for plant, present in (("TrackPlant", ["plant.position"]), ("CompliantTrackPlant", list(optional))):
            system = default_system(**SHORT).with_component(Component("plant", plant))
            kept = simulators.run_kept(system, EXPERIMENT, output=wanted, output_if_present=optional)
            assert kept.columns == ("time", *wanted, *present)
            full = simulate(system, EXPERIMENT)
            for column in kept.columns:
                assert kept[column].tobytes() == full[column].tobytes(), column
        every = simulators.run_kept(system, EXPERIMENT)  # the same shape, every output: another simulator
        assert every.columns == full.columns
        assert len(simulators._LOCAL.kept) == 3
    finally:
        simulators.close_kept()
