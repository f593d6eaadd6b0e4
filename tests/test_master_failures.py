"""The master's failure paths: every non-OK status becomes an exception that names the component,
the call and the time; the rows computed before the failure are kept; nothing is left behind."""

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import platform, sharedLibraryExtension

from orchestrator import (
    Component,
    Connection,
    Experiment,
    SimulationError,
    Simulator,
    default_system,
    simulate,
)
from orchestrator.builder.build import build_fmu
from orchestrator.cli import main
from orchestrator.engine import stepper
from orchestrator.errors import FMUWarning

SHORT = {"distance": 0.05, "max_velocity": 0.5, "max_acceleration": 2.5, "max_jerk": 500.0}


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return build_fmu(Path(__file__).parent / "slaves" / "faulty_slave.py", tmp_path_factory.mktemp("faulty"))


def _system(faulty, **parameters):
    return default_system(**SHORT).with_component(Component("faulty", faulty, parameters))


@pytest.mark.parametrize(
    ("mode", "status", "logged"),
    [
        (0, "Discard", "[Error] refusing the step at t = 0.05 s on purpose"),
        (1, "Fatal", "[Fatal] RuntimeError('failing on purpose')"),  # what the slave raised
    ],
)
def test_a_failure_mid_run_names_component_call_time_and_keeps_the_rows(
    build_dir, faulty, mode, status, logged
):
    with pytest.raises(SimulationError) as raised:
        simulate(_system(faulty, fail_time=0.05, mode=mode), Experiment(stop_time=0.2))
    error = raised.value
    assert (error.component, error.call, error.time, error.status) == ("faulty", "fmi2DoStep", 0.05, status)
    assert str(error).startswith(f"faulty: fmi2DoStep at t = 0.05 s returned {status}")
    assert error.log == [logged], "the FMU's own message, without pythonfmu's report around it"
    rows = error.result.rows
    # the rows recorded before the failing step: t = 0, 1 ms, ..., 50 ms
    np.testing.assert_array_equal(rows["time"], np.arange(51) * 1e-3)
    np.testing.assert_array_equal(rows["faulty.steps"], np.arange(51))
    assert rows["plant.theta"][-1] > 0.0


def test_a_failing_get_of_an_instance_that_did_not_step_is_at_the_time_of_its_outputs(build_dir, faulty):
    """Multi-rate: faulty steps every 3 macro steps (3 ms). It steps from 27 to 30 ms at macro
    step 27 (its outputs read after it); in macro step 28 it does not step, and the read of its
    held outputs, those at 30 ms, fails: at 30 ms, not 28 ms + its step."""
    component = Component("faulty", faulty, {"fail_time": 0.03, "mode": 3}, step_multiple=3)
    system = default_system(**SHORT).with_component(component)
    with pytest.raises(SimulationError) as raised:
        simulate(system, Experiment(stop_time=0.1))
    error = raised.value
    assert (error.component, error.call, error.status) == ("faulty", "fmi2GetReal", "Fatal")
    assert error.log == ["[Fatal] RuntimeError('failing a get on purpose')"]
    np.testing.assert_allclose(error.time, 0.03, rtol=1e-12, err_msg="the time of the outputs read")
    # the rows before the failing macro step: t = 0, 1 ms, ..., 28 ms
    np.testing.assert_array_equal(error.result.rows["time"], np.arange(29) * 1e-3)


def test_a_bad_parameter_fails_at_initialization_with_the_fmus_message(build_dir):
    system = default_system().with_parameters({"plant.inertia": -1.0})
    with pytest.raises(SimulationError) as raised:
        simulate(system, Experiment(stop_time=0.05))
    error = raised.value
    assert (error.component, error.call, error.time) == ("plant", "fmi2ExitInitializationMode", 0.0)
    assert "plant: parameter inertia = -1.0 is out of range: it must be > 0.0" in str(error)
    assert len(error.result.rows) == 0


def test_fmus_are_freed_and_the_next_run_works(build_dir, faulty):
    for _ in range(3):
        with pytest.raises(SimulationError):
            simulate(_system(faulty, fail_time=0.0, mode=0), Experiment(stop_time=0.01))
    result = simulate(default_system(**SHORT), Experiment(stop_time=0.05))
    assert result.time[-1] == 0.05


def test_a_connected_faulty_fmu(build_dir, faulty):
    system = _system(faulty, fail_time=1.0)
    system = system.__class__(
        system.components, (*system.connections, Connection("servo.torque", "faulty.u"))
    )
    result = simulate(system, Experiment(stop_time=0.02))
    assert result["faulty.steps"][-1] == 20


def test_the_process_survives_repeated_fatal_failures(build_dir, faulty):
    """After fmi2Fatal the master must not free the instance (pythonfmu 0.7.0 would release the
    slave's Python objects twice and the interpreter would crash at a later garbage collection).
    Run in a child process, so that a crash fails this test and not the whole session."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(
        f"""
        import gc
        import os
        from orchestrator import Component, Experiment, SimulationError, default_system, simulate
        from fmus.servo_chain import ServoChain
        for i in range(30):
            system = default_system().with_component(Component("faulty", {str(faulty)!r}, {{"mode": 1}}))
            system = system.with_parameters({{"plant.inertia": -1.0}} if i % 2 else {{}})
            try:
                simulate(system, Experiment(stop_time=0.01))
            except SimulationError as error:
                assert error.status == "Fatal", error
            gc.collect()
            slaves = [ServoChain(instance_name="x") for _ in range(200)]
        print("survived", flush=True)
        os._exit(0)  # past this point only pythonfmu's own exit-time crash remains (SPEC section 6)
        """
    )
    child = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert child.returncode == 0, child.stderr[-2000:]
    assert child.stdout.strip().endswith("survived")


@pytest.mark.parametrize("instance", ["trajectory", "servo", "plant"])
def test_each_instance_gets_its_own_log_messages(build_dir, instance):
    parameter = {"trajectory": "max_jerk", "servo": "sample_time", "plant": "inertia"}[instance]
    system = default_system().with_parameters({f"{instance}.{parameter}": -1.0})
    with pytest.raises(SimulationError) as raised:
        simulate(system, Experiment(stop_time=0.01))
    error = raised.value
    assert error.component == instance
    assert any(f"{instance}: parameter {parameter} = -1.0 is out of range" in line for line in error.log), (
        error.log
    )


@pytest.fixture(scope="module")
def unloadable(fmu_paths, tmp_path_factory) -> Path:
    """A copy of the built TrackPlant whose binary is garbage: the loader refuses it."""
    path = tmp_path_factory.mktemp("unloadable") / "Unloadable.fmu"
    with zipfile.ZipFile(fmu_paths["TrackPlant"]) as source, zipfile.ZipFile(path, "w") as target:
        for item in source.infolist():
            garbage = item.filename.endswith(sharedLibraryExtension)
            target.writestr(item, b"not a shared library\n" * 64 if garbage else source.read(item))
    return path


def test_a_binary_that_cannot_load_is_a_simulation_error_in_the_working_folder_it_was_in(
    build_dir, unloadable, tmp_path, monkeypatch
):
    """fmpy changes into the binary's folder to load it and raises before changing back; the
    folder is then deleted with the extracted FMU: the process must be back where it was."""
    monkeypatch.chdir(tmp_path)
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temporary))
    system = default_system(**SHORT).with_component(Component("plant", unloadable))
    with pytest.raises(SimulationError) as raised:
        simulate(system, Experiment(stop_time=0.01))
    assert os.getcwd() == str(tmp_path)
    library = f"binaries/{platform}/TrackPlant{sharedLibraryExtension}"
    assert str(raised.value) == (
        f"plant: the binary of {unloadable} cannot be loaded: {library}: invalid ELF header"
    )
    assert raised.value.component == "plant"
    assert sorted(temporary.iterdir()) == [], "the extracted FMUs are deleted"
    Path("relative.txt").write_text("a relative write works")


def test_the_command_line_says_which_binary_cannot_load_in_one_line(build_dir, unloadable, tmp_path, capsys):
    scenario = tmp_path / "unloadable.toml"
    scenario.write_text(f'[experiment]\nstop_time = 0.01\n\n[components.plant]\nfmu = "{unloadable}"\n')
    assert main(["run", str(scenario), "--out-dir", str(tmp_path / "results")]) == 1
    err = capsys.readouterr().err
    assert err == (
        f"robotrack run: simulation failed: plant: the binary of {unloadable} cannot be loaded: "
        f"binaries/{platform}/TrackPlant{sharedLibraryExtension}: invalid ELF header\n"
    )


#: pythonfmu 0.7.0's report of a Python exception in a slave, as logged here
REPORT = "[Fatal] Fatal py exception encountered: [{call}] {function}\n{raised}"
REFUSAL = "[Error] plant: parameter inertia = -1.0 is out of range: it must be > 0.0"  # our slave's


@pytest.mark.parametrize(
    ("log", "shown"),
    [
        ([REFUSAL, REPORT.format(call="exitInitializationMode", function="PyObject_CallMethod",
                                 raised="unknown error")], [REFUSAL]),
        ([REPORT.format(call="doStep", function="PyObject_CallMethod", raised="unknown error")],
         ["[Fatal] a Python exception in the slave's doStep, with no message"]),
        ([REPORT.format(call="ctor", function="PyImport_ImportModule", raised="ModuleNotFoundError('x')")],
         ["[Fatal] ModuleNotFoundError('x')"]),
        (["[Warning] any other message\nover two lines"], ["[Warning] any other message\nover two lines"]),
    ],
)  # fmt: skip
def test_pythonfmus_report_of_a_python_exception_is_reduced_to_the_exception(log, shown):
    from orchestrator.engine.fmilog import readable

    assert readable(log) == shown


def test_the_fmi3_twins_show_the_fmus_message_without_pythonfmu3s_report(build_dir):
    system = default_system().with_parameters({"plant.inertia": -1.0})
    with pytest.raises(SimulationError) as raised:
        simulate(system, Experiment(stop_time=0.01), fmi_version=3)
    assert raised.value.log == [REFUSAL]


#: another vendor's FMU, built with plain PythonFMU3 (pythonfmu 0.7.0 cannot return fmi2Warning: its
#: do_step's result is True or False); it counts its steps and warns from t = 0.05 s on
WARNING_VENDOR = """
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3StepResult, Float64


class WarningVendor(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.steps = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent))
        self.register_variable(Float64("steps", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        self.steps += 1
        if current_time >= 0.05 - 1e-12:
            self.log(f"the step from t = {current_time!r} s is not quite right", Fmi3Status.warning)
            return Fmi3StepResult(status=Fmi3Status.warning)
        return True
"""


@pytest.fixture(scope="module")
def warning_vendor(tmp_path_factory) -> Path:
    from pythonfmu3 import FmuBuilder

    folder = tmp_path_factory.mktemp("warning_vendor")
    source = folder / "warning_vendor.py"
    source.write_text(WARNING_VENDOR)
    return Path(FmuBuilder.build_FMU(source, dest=folder / "out"))


@pytest.mark.parametrize("loop", ["C", "Python"])
def test_a_warning_from_a_third_party_do_step_is_said_once_and_the_run_goes_on(
    build_dir, warning_vendor, monkeypatch, loop
):
    """FMI 2.0 (2.1.3) and 3.0: a call that returns a warning was done; the master says it and
    goes on. Both loops: the C loop hands the rest of the macro step to Python and goes on."""
    monkeypatch.setattr(stepper, "ENABLED", loop == "C")
    system = default_system(**SHORT).with_component(Component("vendor", warning_vendor))
    with pytest.warns(FMUWarning) as said, Simulator(system, Experiment(stop_time=0.1)) as simulator:
        result = simulator.run()
        assert simulator._loop == (loop if stepper._steps is not None else "Python")
    assert [str(w.message) for w in said] == [
        "vendor: fmi3DoStep at t = 0.05 s returned Warning: the call was done and the run goes on (said "
        "once per run)\n  vendor logged: [Warning] the step from t = 0.05 s is not quite right"
    ]
    np.testing.assert_array_equal(result["vendor.steps"], np.arange(101), err_msg="every step was made")
    alone = simulate(default_system(**SHORT), Experiment(stop_time=0.1))
    for column in alone.columns:
        np.testing.assert_array_equal(result[column], alone[column], err_msg=column)
