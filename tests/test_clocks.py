"""FMI 3.0 clocks: the native servo and trajectory generator tick at their sample time.

The native FMI 3.0 ServoChain and TrajectoryGenerator declare an input clock (``sample_clock``,
periodic, interval = sample_time, intervalVariability "fixed") and an event mode; robotrack's
master ticks it with ``clocks=True`` (orchestrator.engine.clocked), stopping at every tick. What
is shown here: the clock in the model description (and the FMI 3.0 schema); the FMI 2.0 loop's
rows bit for bit at h = T; the 1 ms loop at any communication step; the same rows from a second
master written on fmpy's FMI 3.0 API; what an importer that does not tick the clock gets.
"""

from __future__ import annotations

import signal
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import fmpy.validation
import numpy as np
import pytest
import xmlschema
from hosts import fmpy_clock_host

from orchestrator import Component, Experiment, ScenarioError, Simulator, default_system, simulate
from orchestrator.builder.native import ensure_native
from orchestrator.cli import main
from orchestrator.errors import StepSizeWarning
from orchestrator.system.description import model_info, parameter_values
from orchestrator.system.scenario import load_scenario

T = 1e-3
CLOCKED = ("ServoChain", "TrajectoryGenerator")


@pytest.fixture(scope="module")
def native3(build_dir):
    return ensure_native(build_dir, fmi_version=3)


def _same(a, b, what: str) -> None:
    assert a.rows.dtype == b.rows.dtype, what
    for column in a.rows.dtype.names:
        np.testing.assert_array_equal(a[column], b[column], err_msg=f"{what}: {column}")


def _clocked(system, experiment, **options):
    return simulate(system, experiment, fmi_version=3, native=True, clocks=True, **options)


@pytest.mark.parametrize("model", CLOCKED)
def test_the_clock_is_in_the_model_description_and_it_validates(native3, model):
    with zipfile.ZipFile(native3[model]) as archive:
        text = archive.read("modelDescription.xml")
    root = ET.fromstring(text)
    assert root.find("CoSimulation").get("hasEventMode") == "true"
    clocks = root.find("ModelVariables").findall("Clock")
    assert [(c.get("name"), c.get("causality"), c.get("variability"), c.get("intervalVariability"))
            for c in clocks] == [("sample_clock", "input", "discrete", "fixed")]  # fmt: skip
    vr = clocks[0].get("valueReference")
    discrete_outputs = [v for v in root.find("ModelVariables")
                        if v.get("causality") == "output" and v.get("variability") == "discrete"]  # fmt: skip
    assert discrete_outputs and all(v.get("clocks") == vr for v in discrete_outputs)
    unknowns = {u.get("valueReference") for u in root.find("ModelStructure").findall("InitialUnknown")}
    assert not unknowns & {v.get("valueReference") for v in discrete_outputs}
    schema = Path(fmpy.__file__).parent / "schema" / "fmi3" / "fmi3ModelDescription.xsd"
    assert list(xmlschema.XMLSchema(str(schema)).iter_errors(text.decode())) == []
    assert fmpy.validation.validate_fmu(str(native3[model])) == []
    info = model_info(native3[model])
    assert info.clocks == {"sample_clock": int(vr)} and info.has_event_mode
    assert "sample_clock" not in info.ports


def test_the_plant_has_no_clock(native3):
    with zipfile.ZipFile(native3["TrackPlant"]) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    assert root.find("ModelVariables").findall("Clock") == []
    assert root.find("CoSimulation").get("hasEventMode") in (None, "false")


CASES = {
    "default": (default_system(), Experiment(stop_time=2.0)),
    "compliant plant, smoother": (
        default_system().with_component(Component("plant", "CompliantTrackPlant"))
        .with_parameters({"trajectory.smoother_time_constant": 0.05}), Experiment(stop_time=2.0)),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES))
def test_the_clocked_loop_at_h_equal_t_is_the_fmi2_loop_bit_for_bit(case):
    system, experiment = CASES[case]
    _same(_clocked(system, experiment), simulate(system, experiment), case)


def test_the_clocked_wafer_cycle_is_the_fmi2_one_bit_for_bit():
    system, experiment = load_scenario("scenarios/wafer_cycle.toml")
    _same(_clocked(system, experiment), simulate(system, experiment), "wafer cycle")


def test_at_5_ms_the_clocked_loop_is_the_1_ms_loop_and_says_nothing():
    system = default_system()
    reference = simulate(system, Experiment(stop_time=2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error", StepSizeWarning)
        coarse = _clocked(system, Experiment(stop_time=2.0, step_size=5 * T))
    assert len(coarse.rows) == 401
    for column in reference.columns:
        np.testing.assert_array_equal(coarse[column], reference[column][::5], err_msg=column)
    # the FMI 2.0 loop at 5 ms is another loop: the feedback sampled every 5 ms
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StepSizeWarning)
        fmi2 = simulate(system, Experiment(stop_time=2.0, step_size=5 * T))
    assert np.max(np.abs(fmi2["plant.position"] - coarse["plant.position"])) > 1e-4


@pytest.mark.parametrize("h", [1.5e-3, 0.7e-3, 0.5e-3, 0.3e-3])
def test_at_any_step_the_clocked_loop_samples_as_the_1_ms_loop(h):
    """The counts are the 1 ms loop's exactly; the plant, which then also steps to communication
    points between ticks, within 1e-13 m."""
    stop = 2.1
    reference = simulate(default_system(), Experiment(stop_time=stop))
    clocked = _clocked(default_system(), Experiment(stop_time=stop, step_size=h))
    k = np.rint(clocked.time / T)
    on_tick = np.abs(clocked.time - k * T) < 1e-12
    rows = k[on_tick].astype(int)
    assert on_tick.sum() >= 300  # the common instants: every 3 ms, 1 ms, 7 ms, 3 ms
    for column in ("servo.encoder_counts", "servo.dac_counts", "servo.error_counts", "trajectory.position"):
        np.testing.assert_array_equal(clocked[column][on_tick], reference[column][rows], err_msg=column)
    assert np.max(np.abs(clocked["plant.position"][on_tick] - reference["plant.position"][rows])) < 1e-13


def test_between_ticks_the_clocked_outputs_hold():
    clocked = _clocked(default_system(), Experiment(stop_time=0.1, step_size=T / 4))
    for column in ("servo.torque", "servo.dac_counts", "trajectory.position"):
        values = clocked[column][1:].reshape(-1, 4)
        assert (values[:, :3] == values[:, :1]).all(), column  # t_k + T/4 ... t_k + 3T/4 hold t_k's


def test_a_clocked_simulator_runs_again_bit_for_bit():
    experiment = Experiment(stop_time=0.5)
    with Simulator(default_system(), experiment, fmi_version=3, native=True, clocks=True) as clocked:
        for kd in (0.96, 1.92, 0.96):
            _same(clocked.run({"servo.kd": kd}), simulate(default_system().with_parameters({"servo.kd": kd}),
                                                          experiment), f"kd = {kd}")  # fmt: skip


def test_a_master_on_fmpys_fmi3_api_gives_the_same_rows(native3):
    system = default_system()
    parameters = parameter_values(system, {c.name: model_info(native3[c.fmu]) for c in system.components})
    given = {c.name: dict(c.parameters) for c in system.components}
    assert set(given["servo"]) <= set(parameters["servo"])
    for coarse in (1, 5):
        rows = fmpy_clock_host.run(native3, given, stop_time=1.0, multiple=coarse)
        ours = _clocked(system, Experiment(stop_time=1.0, step_size=coarse * T))
        for column, values in rows.items():
            if column != "time":
                what = f"{column}, h = {coarse} T"
                np.testing.assert_array_equal(np.asarray(values), ours[column], err_msg=what)


def test_an_importer_that_does_not_tick_the_clock_is_told(native3):
    """fmpy's simulate_fmu with event mode activates no input clock: the outputs hold, and the
    FMU says why (once) instead of passing a frozen run silently."""
    messages = []

    def logger(environment, status, category, message):
        messages.append((status, message.decode()))

    result = fmpy.simulate_fmu(str(native3["TrajectoryGenerator"]), stop_time=0.5, output_interval=T,
                               use_event_mode=True, logger=logger, debug_logging=True)  # fmt: skip
    assert (result["position"] == 0.0).all()
    told = [m for s, m in messages if "passes the tick of sample_clock" in m]
    assert len(told) == 1 and "not activated" in told[0]
    # without event mode: every step samples, as the FMI 2.0 FMU
    plain = fmpy.simulate_fmu(str(native3["TrajectoryGenerator"]), stop_time=2.0, output_interval=T)
    assert plain["position"][-1] == pytest.approx(17.5 * 0.0254, abs=1e-9)


def test_clocks_are_refused_where_they_cannot_run():
    with pytest.raises(ScenarioError, match=r"clocks = True: no FMU of the system has an input clock"):
        simulate(default_system(), Experiment(stop_time=0.01), clocks=True)
    with pytest.raises(ScenarioError, match=r"algorithm = 'jacobi' with clocks = True"):
        _clocked(default_system(), Experiment(stop_time=0.01, algorithm="jacobi"))
    servo = default_system().component("servo")
    slow = default_system().with_component(Component("servo", servo.fmu, servo.parameters, 2))
    with pytest.raises(ScenarioError, match=r"servo step_multiple = 2 with clocks = True"):
        _clocked(slow, Experiment(stop_time=0.01, step_size=T / 2))
    with pytest.raises(ScenarioError, match=r"clocks = 'yes': allowed: True"):
        simulate(default_system(), Experiment(stop_time=0.01), clocks="yes")


def test_robotrack_run_clocks(tmp_path, capsys):
    out = tmp_path / "run.csv"
    command = ["run", "--set", "servo.kd=1.92", "--clocks", "--step-size", "0.005", "--output-file", str(out)]
    assert main(command) == 0
    said = capsys.readouterr().out
    assert "FMI 3.0, native, clocks ticked at every sample instant" in said
    reference = simulate(default_system().with_parameters({"servo.kd": 1.92}), Experiment())
    written = np.genfromtxt(out, delimiter=",", names=True, deletechars="")
    np.testing.assert_array_equal(written["plant.position"], reference["plant.position"][::5])
    assert main(["run", "--clocks", "--fmi-version", "2", "--set", "servo.kd=1"]) == 2
    assert "FMI 2.0 has no clocks" in capsys.readouterr().err


@pytest.mark.parametrize("h", [T / 2, T, 5 * T])
def test_a_clocked_run_reports_its_progress_in_communication_steps(h):
    seen = []
    _clocked(
        default_system(), Experiment(stop_time=10.0, step_size=h), progress=lambda d, n: seen.append((d, n))
    )
    n = round(10.0 / h)
    assert seen == [(k * 1000, n) for k in range(1, n // 1000 + 1)]


def test_a_build_without_clocks_declares_none_and_steps_as_fmi2_even_in_event_mode(build_dir, tmp_path):
    """``clocks=False`` (what ``robotrack export ssp --native --fmi-version 3`` packs): no Clock,
    no event mode in the description, and a binary that steps as the FMI 2.0 FMU even when an
    importer asks for event mode anyway."""
    plain = ensure_native(build_dir, ["TrajectoryGenerator"], fmi_version=3, clocks=False)[
        "TrajectoryGenerator"
    ]
    assert "noclock" in plain.parent.name
    root = ET.fromstring(zipfile.ZipFile(plain).read("modelDescription.xml"))
    assert root.find("ModelVariables").findall("Clock") == []
    assert root.find("CoSimulation").get("hasEventMode") is None
    assert not [v for v in root.find("ModelVariables") if v.get("clocks")]
    messages = []
    logger = lambda environment, status, category, message: messages.append(message.decode())  # noqa: E731
    options = {"stop_time": 2.0, "output_interval": T}
    moved = fmpy.simulate_fmu(str(plain), **options, use_event_mode=True, logger=logger, debug_logging=True)
    stepped = fmpy.simulate_fmu(str(plain), **options)
    np.testing.assert_array_equal(moved["position"], stepped["position"])
    assert any("instantiated with eventModeUsed, but this FMU has no event mode" in m for m in messages)


def test_the_clocked_fmu_says_why_it_refuses_a_call(native3, tmp_path):
    """Every fmi3Error of the event-mode calls and of a getter given the clock comes with a message."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    path = native3["ServoChain"]
    description = read_model_description(str(path))
    messages = []
    folder = extract(str(path), str(tmp_path))
    fmu = FMU3Slave(
        guid=description.guid, unzipDirectory=folder, modelIdentifier="ServoChain", instanceName="servo"
    )
    fmu.instantiate(loggingOn=True, logMessage=lambda e, s, c, m: messages.append((s, m.decode())))
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    status = fmu.dll.fmi3EnterEventMode(fmu.component)
    assert status == 3 and messages[-1] == (
        3,
        "servo: fmi3EnterEventMode: instantiated without eventModeUsed: no event mode",
    )
    clock = model_info(path).clocks["sample_clock"]
    with pytest.raises(Exception, match="fmi3GetInt32"):
        fmu.getInt32([clock])
    assert messages[-1] == (
        3,
        f"servo: fmi3GetInt32: value reference {clock} is sample_clock, a Clock (fmi3GetClock, fmi3SetClock)",
    )
    with pytest.raises(Exception, match="fmi3GetFloat64"):
        fmu.getFloat64([description.modelVariables[1].valueReference + 1000])
    assert messages[-1][1].endswith("is no variable of this FMU")
    fmu.terminate()
    fmu.freeInstance()
    fmu.freeLibrary()


@pytest.mark.parametrize("h", [T, 5 * T])
def test_the_clocked_c_loop_is_the_python_loop(h, monkeypatch):
    """A clocked run at h = m T is made by the C loop (ticks and steps planned once); with the
    Python loop chosen instead, the same rows bit for bit."""
    system, experiment = default_system(), Experiment(stop_time=1.0, step_size=h)
    with Simulator(system, experiment, fmi_version=3, native=True, clocks=True) as simulator:
        in_c = simulator.run()
        assert simulator._loop == "C"
        monkeypatch.setattr("orchestrator.engine.stepper.ENABLED", False)
        in_python = simulator.run()
        assert simulator._loop == "Python"
    _same(in_c, in_python, f"h = {h}")


@pytest.mark.parametrize("h", [T, T / 2])
def test_ctrl_c_stops_a_clocked_run_between_steps_and_keeps_the_rows(h):
    """In the C loop (h = T) and the Python loop (T/2): a clocked run that opts in stops at its
    next check, keeps the rows, and the simulator's next run is whole."""
    from orchestrator.engine.interrupt import stopping_on_sigint
    from orchestrator.errors import Interrupted

    def ctrl_c_at(steps):
        def progress(done, total):
            if done == steps:
                signal.raise_signal(signal.SIGINT)

        return progress

    experiment = Experiment(stop_time=3.0, step_size=h)
    with Simulator(default_system(), experiment, fmi_version=3, native=True, clocks=True) as simulator:
        with stopping_on_sigint(), pytest.raises(Interrupted) as caught:
            simulator.run(progress=ctrl_c_at(1000))
        rows = caught.value.result.rows
        assert 1001 <= len(rows) < round(3.0 / h) + 1 and caught.value.time == rows["time"][-1]
        whole = simulator.run()
        np.testing.assert_array_equal(whole.rows[: len(rows)], rows)
        assert len(whole.rows) == round(3.0 / h) + 1


def test_a_paced_or_retuned_clocked_run_is_refused():
    for options, named in (
        ({"real_time": 10.0}, "real_time"),
        ({"tuning": [(0.1, "servo.kd", 1.92)]}, "tuning"),
    ):
        with pytest.raises(ScenarioError, match=rf"{named} with clocks = True: not done"):
            _clocked(default_system(), Experiment(stop_time=0.01), **options)
