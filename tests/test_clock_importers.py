"""FMI 3.0 clocks in the third-party importers that install here (issue 32, item 3).

The native FMI 3.0 ServoChain and TrajectoryGenerator declare an input clock (``sample_clock``,
periodic, interval = sample_time, intervalVariability "fixed") and an event mode; robotrack's
master ticks it (tests/test_clocks.py). What each importer does with it, on the default
robot-track system at 1 ms and 5 ms communication steps, against our rows: the clocked loop
(``clocks=True``) and the FMI 2.0 loop (native FMUs, Gauss-Seidel and Jacobi):

- fmpy 0.3.32 ``simulate_fmu``: sets no clock. Without event mode the FMUs step as the FMI 2.0
  ones (our FMI 2.0 rows); with ``use_event_mode`` the servo and the trajectory hold their
  initial outputs and say so once, and the plant (no event mode) says it has none and steps;
- fmpy's SSP simulator: loads every FMU as FMI 2.0 and fails on the FMI 3.0 ones;
- fmu-manipulation-toolbox 2.0, an FMI 3.0 container of the FMI 3.0 FMUs: instantiates the
  clocked FMUs with event mode, never sets their clock (it schedules countdown clocks only):
  every output holds; it drops the links from clocked outputs too;
- Ecos 0.7.2 (ecospy and the command line): instantiates without event mode: our FMI 2.0
  Jacobi rows; aborts when it frees an FMU with a Clock or a clocked variable (fmi4c frees
  their ``intervalVariability`` and ``clocks`` attributes twice); the command line reads the
  servo's integers with the clock among them and prints 0. So ``robotrack export ssp --native
  --fmi-version 3`` packs the FMUs without their clocks (SSP 1.0 has no clock connectors
  either): Ecos runs that package and exits cleanly, every integer printed;
- libcosim (libcosimpy 0.0.6): no FMI 3.0 at all.

Every third-party importer runs in a child process (``tests/hosts/run_tool.py``).
"""

from __future__ import annotations

import importlib.util
import io
import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchestrator import Experiment, default_system, simulate
from orchestrator.builder.native import ensure_native
from orchestrator.interop.export import write_ssp
from orchestrator.system.description import StepSizeWarning, gauss_seidel_order, model_info

RUN_TOOL = Path(__file__).parent / "hosts" / "run_tool.py"
STOP = 0.3  # s: the move's first third, through the peak torque
T = 1e-3  # s, the sample time (the clocks' interval)
STEPS = (T, 5 * T)
COLUMNS = ("trajectory.position", "servo.encoder_counts", "servo.torque", "plant.position")
CLOCKED = ("servo", "trajectory")
MISSED = "passes the tick of sample_clock at t = 0.0 s, which was not activated"
PRINTED = 0.5e-6  # Ecos's command line prints six decimals


def _needs(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed")


@pytest.fixture(scope="module")
def native3(build_dir):
    return ensure_native(build_dir, fmi_version=3)


@pytest.fixture(scope="module")
def ours(native3):
    """Our rows at each step: the clocked loop, the FMI 2.0 loop Gauss-Seidel and Jacobi."""
    rows = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StepSizeWarning)  # the FMI 2.0 loop at 5 ms: said, and meant
        for h in STEPS:
            experiment = Experiment(stop_time=STOP, step_size=h)
            rows[h] = {
                "clocked": simulate(default_system(), experiment, fmi_version=3, native=True, clocks=True),
                "gauss-seidel": simulate(default_system(), experiment, native=True),
                "jacobi": simulate(default_system(), replace(experiment, algorithm="jacobi"), native=True),
            }
    return rows


@pytest.fixture(scope="module")
def ssp3(native3, tmp_path_factory):
    """``robotrack export ssp --native --fmi-version 3`` of the default system (no clocks)."""
    target = tmp_path_factory.mktemp("ssp3") / "exported.ssp"
    experiment = Experiment(stop_time=STOP)
    return write_ssp(default_system(), experiment, target, step_size=T, fmi_version=3, native=True)


@pytest.fixture(scope="module")
def clocked_ssp(ssp3, native3):
    """The exported package with the clocked native FMI 3.0 servo and trajectory generator in it."""
    target = ssp3.with_name("clocked.ssp")
    with zipfile.ZipFile(ssp3) as archive, zipfile.ZipFile(target, "w") as out:
        for name in archive.namelist():
            model = Path(name).stem
            clocked = name.startswith("resources/") and model in ("ServoChain", "TrajectoryGenerator")
            out.writestr(name, native3[model].read_bytes() if clocked else archive.read(name))
    with zipfile.ZipFile(target) as archive:
        fmus = [archive.read(n) for n in archive.namelist() if n.endswith(".fmu")]
    assert sum(b"<Clock " in zipfile.ZipFile(io.BytesIO(f)).read("modelDescription.xml") for f in fmus) == 2
    return target


def run_tool(tool: str, source, folder: Path, steps=STEPS) -> tuple[subprocess.CompletedProcess, list | None]:
    """One importer in a child process: its process and its runs (None: it wrote nothing)."""
    output = folder / f"{tool}.json"
    output.unlink(missing_ok=True)
    env = dict(os.environ)
    if tool.startswith("ecos"):  # the tbb wheel's libtbb.so.12, which Ecos's library needs
        env["LD_LIBRARY_PATH"] = os.pathsep.join(
            filter(None, [str(Path(sys.prefix) / "lib"), env.get("LD_LIBRARY_PATH")])
        )
    command = [sys.executable, str(RUN_TOOL), tool, str(source), str(output), "--stop-time", repr(STOP)]
    for h in steps:
        command += ["--step-size", repr(h)]
    process = subprocess.run(command, capture_output=True, text=True, timeout=120, env=env)
    if not output.exists():
        return process, None
    data = json.loads(output.read_text())
    return process, data["runs"] if "runs" in data else [data]


def _written(process, runs, tool: str) -> list:
    assert runs is not None, f"{tool} wrote nothing ({process.returncode}):\n{process.stderr[-3000:]}"
    return runs


def worst(run: dict, reference, column: str) -> float:
    values = np.asarray(run[column], dtype=float)
    return float(np.max(np.abs(values - reference[column][1 : len(values) + 1])))


# --- fmpy ----------------------------------------------------------------------------------------


def test_fmpy_simulate_fmu_without_event_mode_steps_the_clocked_fmus_as_fmi2(ours, tmp_path):
    """Each FMU alone, fed our inputs: no event mode asked, none used, no clock set; the FMI 2.0
    loop's rows (servo and trajectory bit for bit, the plant to rounding: fmpy's steps are
    differences of its time points); at 1 ms that is the clocked loop, at 5 ms it is not."""
    runs = _written(*run_tool("fmpy-fmu3", "default", tmp_path), "fmpy-fmu3")
    for run in runs:
        h = run["step"]
        assert len(run["time"]) == round(STOP / h)
        for name, calls in run["calls"].items():
            assert calls["eventModeUsed"] is False, name
            for function in ("fmi3SetClock", "fmi3EnterEventMode", "fmi3UpdateDiscreteStates"):
                assert function not in calls, f"{name}: {function}"
        fmi2 = ours[h]["gauss-seidel"]
        for column in ("trajectory.position", "servo.encoder_counts"):
            np.testing.assert_array_equal(run[column], fmi2[column][1:], err_msg=f"{column}, h = {h}")
        assert worst(run, fmi2, "servo.torque") <= 1e-14  # measured: 0 at 1 ms, 2.9e-15 N.m at 5 ms
        assert worst(run, fmi2, "plant.position") <= 1e-15  # measured: 6e-17 m
        told = [m for m in run["messages"] if m[1] >= 1]
        if h == T:
            clocked = ours[h]["clocked"]["servo.encoder_counts"][1:]
            np.testing.assert_array_equal(run["servo.encoder_counts"], clocked)
            assert told == []
        else:  # the FMI 2.0 loop at 5 ms samples its feedback every 5 ms: measured 236 counts off
            assert worst(run, ours[h]["clocked"], "servo.encoder_counts") > 100
            assert [name for name, _, _ in told] == ["servo"] and "communication step 0.005 s" in told[0][2]


def test_fmpy_simulate_fmu_with_event_mode_sets_no_clock_and_the_outputs_hold(ours, tmp_path):
    """``use_event_mode=True``: fmpy instantiates with event mode, updates the discrete states
    once after initialization, never sets the clock: the servo's and the trajectory's outputs
    hold their initial values (0) over the run, and each says so once, as a warning. The plant
    has no event mode: fmpy calls fmi3UpdateDiscreteStates on it all the same, and the plant,
    which said at instantiation that it has none, steps as without event mode."""
    runs = _written(*run_tool("fmpy-fmu3-event", "default", tmp_path), "fmpy-fmu3-event")
    for run in runs:
        h = run["step"]
        for name in CLOCKED:
            calls = run["calls"][name]
            assert calls["eventModeUsed"] is True, name
            assert calls["fmi3UpdateDiscreteStates"] == 1 and calls["fmi3EnterStepMode"] == 1, calls
            assert "fmi3SetClock" not in calls and "fmi3EnterEventMode" not in calls, calls
            assert calls["fmi3DoStep"] == round(STOP / h)
        for column in ("trajectory.position", "servo.encoder_counts", "servo.torque"):
            assert set(run[column]) == {0}, f"{column}, h = {h}"
            assert np.max(np.abs(ours[h]["clocked"][column])) > 0.1, column  # the clocked loop moves
        told = [(name, status) for name, status, message in run["messages"] if MISSED in message]
        assert sorted(told) == [("servo", 1), ("trajectory", 1)], run["messages"]
        assert run["plant_event_mode_error"] is None


def test_fmpys_ssp_simulator_cannot_load_fmi3_fmus(clocked_ssp, tmp_path):
    """fmpy.ssp.simulation instantiates every component as an FMU2Slave: it looks for the FMI 2.0
    binary folder and fails on the FMI 3.0 package."""
    process, runs = run_tool("fmpy-ssp", clocked_ssp, tmp_path, steps=(T,))
    assert runs is None
    said = process.stderr
    assert re.search(r"Cannot find shared library \S+/binaries/linux64/\w+\.so", said), said


# --- fmu-manipulation-toolbox --------------------------------------------------------------------


def fmi3_container(native3, target: Path, step_size: float) -> tuple[Path, list[str]]:
    """An FMI 3.0 FMU container of the native FMI 3.0 FMUs, built as ``write_container`` builds
    its FMI 2.0 one (sequential, our Gauss-Seidel order); returns it and the toolbox's log."""
    from fmu_manipulation_toolbox.container import FMUContainer

    system = default_system()
    paths = {c.name: native3[c.fmu] for c in system.components}
    models = {name: model_info(path) for name, path in paths.items()}
    order = gauss_seidel_order(system, models)
    folder = target.parent / f"{target.stem}_build"
    folder.mkdir()
    for name in order:
        shutil.copyfile(paths[name], folder / f"{name}.fmu")
    logged = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = lambda record: logged.append(record.getMessage())
    toolbox = logging.getLogger("fmu_manipulation_toolbox")
    level = toolbox.level
    toolbox.addHandler(handler)
    toolbox.setLevel(logging.WARNING)
    try:
        container = FMUContainer(target.stem, folder, fmi_version=3)
        for name in order:
            container.get_fmu(f"{name}.fmu")
        for connection in system.connections:
            (a, _, x), (b, _, y) = connection.source.partition("."), connection.target.partition(".")
            container.add_link(f"{a}.fmu", x, f"{b}.fmu", y)
        linked = {c.source for c in system.connections}
        for name in order:
            for port in models[name].ports.values():
                if port.causality == "output" and f"{name}.{port.name}" not in linked:
                    container.add_output(f"{name}.fmu", port.name, f"{name}.{port.name}")
        container.add_implicit_rule(auto_input=False, auto_output=False, auto_link=False, auto_parameter=True)
        container.make_fmu("container.fmu", step_size=step_size, sequential=True)
    finally:
        toolbox.removeHandler(handler)
        toolbox.setLevel(level)
    shutil.copyfile(folder / "container.fmu", target)
    return target, logged


def test_the_fmi3_fmu_container_uses_event_mode_and_never_ticks_the_clocks(native3, ours, tmp_path):
    """The container instantiates the FMUs that have an event mode with it (container.txt: FMI 3,
    event mode 1), never sets their clock: every output holds at 0 at 1 ms and 5 ms, and each
    clocked FMU's warning is passed on once. It also drops the links from clocked outputs
    (the trajectory's position, the servo's torque): even ticked, the loop would be open."""
    _needs("fmu_manipulation_toolbox")
    for h in STEPS:
        container, logged = fmi3_container(native3, tmp_path / f"container_{round(h * 1e3)}ms.fmu", h)
        dropped = {m for m in logged if m.startswith("Cannot expose clocked output")}
        assert dropped == {"Cannot expose clocked output: Port trajectory.fmu/position",
                           "Cannot expose clocked output: Port servo.fmu/torque"}, logged  # fmt: skip
        text = zipfile.ZipFile(container).read("resources/container.txt").decode().splitlines()
        assert {"servo.fmu 3 1", "plant.fmu 3 0", "trajectory.fmu 3 1"} <= set(text)
        (run,) = _written(*run_tool("fmpy-container-log", container, tmp_path, steps=(h,)), "the container")
        assert len(run["time"]) == round(STOP / h)
        for column in COLUMNS:
            assert set(run[column]) == {0}, f"{column}, h = {h}"
        assert worst(run, ours[h]["clocked"], "plant.position") > 0.1  # what the clocked loop does
        told = sorted(m[2].partition(":")[0] for m in run["messages"] if MISSED in m[2])
        assert told == ["servo.fmu", "trajectory.fmu"], run["messages"]


# --- Ecos ----------------------------------------------------------------------------------------


def test_ecos_runs_the_clocked_fmus_without_event_mode_as_our_fmi2_jacobi_master(
    ours, clocked_ssp, ssp3, tmp_path
):
    """Ecos (ecospy) instantiates FMI 3.0 FMUs without event mode: the FMUs step as the FMI 2.0
    ones, and Ecos, a Jacobi master, gives our FMI 2.0 Jacobi rows (1 ms: every value; 5 ms: every
    count, the torque to 1e-13: Ecos adds up its time). It aborts when it frees them: 'double
    free or corruption' (fmi4c frees the ``intervalVariability`` of a Clock and the ``clocks`` of
    a clocked variable when it parses them, and again with the FMU); the exported package, whose
    FMUs have no clock, is freed cleanly."""
    _needs("ecospy")
    runs = _written(*run_tool("ecos-ssp-kept", clocked_ssp, tmp_path), "ecos-ssp-kept")
    for run in runs:
        h = run["step"]
        jacobi = ours[h]["jacobi"]
        assert len(run["time"]) == round(STOP / h)
        for column in ("trajectory.position", "servo.encoder_counts"):
            np.testing.assert_array_equal(run[column], jacobi[column][1:], err_msg=f"{column}, h = {h}")
        assert worst(run, jacobi, "servo.torque") <= (0 if h == T else 1e-12)  # measured: 0, 1.1e-13
        assert worst(run, jacobi, "plant.position") <= (0 if h == T else 1e-15)  # measured: 0, 1e-16
        # the clocked loop is Gauss-Seidel: measured 3 counts off at 1 ms, 478 at 5 ms
        assert worst(run, ours[h]["clocked"], "servo.encoder_counts") >= (1 if h == T else 100)
    process, runs = run_tool("ecos-ssp", clocked_ssp, tmp_path, steps=(T,))  # frees the simulation
    said = f"exit {process.returncode}: {process.stderr[-2000:]}"
    assert runs is None and process.returncode == -signal.SIGABRT, said
    assert "double free or corruption" in process.stderr
    process, runs = run_tool("ecos-ssp", ssp3, tmp_path, steps=(T,))
    (run,) = _written(process, runs, "ecos-ssp on the exported package")
    assert process.returncode == 0, process.stderr[-2000:]
    np.testing.assert_array_equal(run["servo.encoder_counts"], ours[T]["jacobi"]["servo.encoder_counts"][1:])


def test_the_ecos_command_line_prints_no_integers_of_the_servo_and_aborts_at_exit(
    ours, clocked_ssp, ssp3, tmp_path
):
    """The ``ecos`` program on the clocked FMUs: the real columns are our FMI 2.0 Jacobi rows to
    its six printed decimals; it reads each FMU's integers in one fmi3GetInt32 call, the servo's
    with its clock among them, which the FMU refuses (a Clock is no Int32, and it says so): every
    encoder count prints 0. After writing the CSV it aborts ('double free or corruption', as
    ecospy). On the exported package (no clocks): every count printed, exit 0."""
    _needs("ecospy")
    if not (Path(importlib.util.find_spec("ecospy").origin).parent / "binaries" / "ecos").exists():
        pytest.skip("the ecospy wheel has no ecos program")
    runs = _written(*run_tool("ecos-cli", clocked_ssp, tmp_path), "ecos-cli")
    for run in runs:
        h = run["step"]
        assert run["exit"] == -signal.SIGABRT and "double free or corruption" in run["log"], run["exit"]
        assert run["rows"] >= round(STOP / h) - 1
        for column in ("trajectory.position", "servo.torque", "plant.position"):
            assert worst(run, ours[h]["jacobi"], column) <= PRINTED, f"{column}, h = {h}"
        assert set(run["text"]["servo.encoder_counts"]) == {"0"}
        assert np.max(ours[h]["jacobi"]["servo.encoder_counts"]) > 7000
    for run in _written(*run_tool("ecos-cli", ssp3, tmp_path), "ecos-cli on the exported package"):
        h = run["step"]
        assert run["exit"] == 0, run["log"][-2000:]
        counts = run["servo.encoder_counts"]  # from t_1
        assert len(counts) >= round(STOP / h) - 1
        np.testing.assert_array_equal(counts, ours[h]["jacobi"]["servo.encoder_counts"][1 : len(counts) + 1])


# --- libcosim ------------------------------------------------------------------------------------


def test_libcosim_does_not_load_fmi3_fmus(clocked_ssp, tmp_path):
    """libcosim (libcosimpy 0.0.6) refuses the FMI 3.0 package and each FMI 3.0 FMU ('Unsupported
    FMI version'); libcosimpy hands the NULL slave on to add_local_slave, which crashes."""
    _needs("libcosimpy")
    (run,) = _written(*run_tool("libcosim-load", clocked_ssp, tmp_path, steps=(T,)), "libcosim-load")
    assert "Unsupported FMI version for FMU" in run["ssp_error"]
    assert set(run["slaves"]) == {"ServoChain", "TrajectoryGenerator", "TrackPlant"}
    for model, slave in run["slaves"].items():
        assert slave["created"] is False and "Unsupported FMI version" in slave["error"], model
    process, runs = run_tool("libcosim-add", clocked_ssp, tmp_path, steps=(T,))
    said = f"exit {process.returncode}: {process.stderr[-2000:]}"
    assert runs is None and process.returncode == -signal.SIGSEGV, said
