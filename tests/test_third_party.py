"""The robot track in third-party co-simulation tools, compared with our master.

Every third-party master runs in a child process (``tests/hosts/run_tool.py``) that writes its
numbers to a file and leaves with ``os._exit(0)``: some of these hosts crash in their exit
handlers (SPEC section 6), and a test process that aborts at exit fails CI even when every
test passed. So libcosim and the FMU container are never loaded in this process; the tests
check the numbers, not the child's exit code.

The references are our master's runs of the same system:

- the sampled-data loop, Gauss-Seidel at the servo's sample time T = 1 ms (SPEC section 6);
- the same system under our master's Jacobi scheme at the tool's step h.

libcosim's fixed-step algorithm and fmpy's SSP simulator are Jacobi masters: the plant gets
the servo's torque one communication step late. At h = T/10 they agree with our Jacobi master
to the last count and to rounding (libcosim's times are integer nanoseconds), and with the
sampled-data loop to within one encoder count: the torque, held for T, reaches the plant h
late, an impulse error of (u_k - u_k-1) * h per sample. The FMU container (sequential inside)
and the C host are Gauss-Seidel and reproduce the sampled-data loop exactly.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import warnings
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
import xmlschema
from fmpy import extract, read_model_description
from fmpy.cross_check.validate_vendor_repo import validate_repo
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.ssd import read_ssd
from fmpy.util import read_csv, read_ref_opt_file
from pyssp_standard.standard import ModelicaStandard

from fmus import MODELS
from orchestrator import Component, Experiment, System, default_system, simulate
from orchestrator.builder.build import build_fmu, module_name
from orchestrator.cli import main
from orchestrator.interop.export import PARAMETER_SET, write_container, write_osp, write_ssp
from orchestrator.system.description import StepSizeWarning, gauss_seidel_order, model_info

HOSTS = Path(__file__).parent / "hosts"
RUN_TOOL = HOSTS / "run_tool.py"
STOP = 0.3  # s of simulated time per comparison: the move's first third, through peak torque
T = 1e-3  # s, the servo's sample time
H = T / 10  # s, the communication step of the Jacobi importers
COUNT = 636.62 * 0.57755e-3 * 0.0254 / 636.62  # m of track per encoder count (SPEC section 2)
# the system under test: the retuned PID (paper: KD 1.92), so that a parameter the SSP binds
# and the importer ignores shows up as a difference
SYSTEM = default_system().with_parameters({"servo.kd": 1.92})
# agreement of a Jacobi master at h = T/10 with the sampled-data loop, measured 1 count
# (0.0107 mm): the tolerance leaves one count more
JACOBI_COUNTS = 2
JACOBI_MM = JACOBI_COUNTS * COUNT * 1e3


@pytest.fixture(scope="module")
def references(build_dir):
    """Our master: the sampled-data loop (Gauss-Seidel at T) and Jacobi at H."""
    return {
        "gauss-seidel": simulate(SYSTEM, Experiment(stop_time=STOP, step_size=T)),
        "jacobi": simulate(SYSTEM, Experiment(stop_time=STOP, step_size=H, algorithm="jacobi")),
    }


def run_tool(tool: str, source: Path | str, folder: Path, step: float) -> dict:
    """Run one third-party master in a child process; return what it wrote."""
    output = folder / f"{tool}.json"
    process = subprocess.run(
        [sys.executable, str(RUN_TOOL), tool, str(source), str(output),
         "--stop-time", repr(STOP), "--step-size", repr(step)],
        capture_output=True, text=True, timeout=120, env=dict(os.environ),
    )  # fmt: skip
    assert output.exists(), (
        f"{tool} wrote no result (exit code {process.returncode}):\n{process.stdout}\n{process.stderr}"
    )
    result = json.loads(output.read_text())
    n = round(STOP / step)
    np.testing.assert_allclose(result["time"], np.arange(1, n + 1) * step, rtol=0, atol=1e-12)
    return result


def differences(result: dict, reference, step: float) -> tuple[int, float, float]:
    """Max |difference| in encoder counts, track position [mm] and torque [N.m] at the tool's
    time points that are also the reference's (every k*step for k >= 1)."""
    times = np.asarray(result["time"])
    ratio = times / (reference.time[1] - reference.time[0])
    on_grid = np.abs(ratio - np.round(ratio)) < 1e-6
    index = np.round(ratio[on_grid]).astype(int)

    def worst(column):
        return float(np.max(np.abs(np.asarray(result[column])[on_grid] - reference[column][index])))

    return int(worst("servo.encoder_counts")), worst("plant.position") * 1e3, worst("servo.torque")


# --- SSP: the package and its schema --------------------------------------------------------------


@pytest.fixture(scope="module")
def ssp_file(build_dir, tmp_path_factory) -> Path:
    return write_ssp(SYSTEM, Experiment(stop_time=STOP), tmp_path_factory.mktemp("ssp") / "track.ssp")


def test_ssp_validates_against_the_ssp_1_0_and_2_0_schemas(ssp_file):
    document = zipfile.ZipFile(ssp_file).read("SystemStructure.ssd")
    schemas = ModelicaStandard.schemas
    for key, kind in (("ssd", xmlschema.XMLSchema10), ("ssd11", xmlschema.XMLSchema11),
                      ("ssd2", xmlschema.XMLSchema10), ("ssd2_11", xmlschema.XMLSchema11)):  # fmt: skip
        errors = [str(e) for e in kind(str(schemas[key])).iter_errors(io.BytesIO(document))]
        assert errors == [], f"SystemStructure.ssd against {schemas[key].name} ({key}): {errors}"
    read_ssd(str(ssp_file), validate=True)  # fmpy's reader validates with lxml too


def test_ssp_holds_the_three_components_their_connections_parameters_and_fmus(ssp_file, fmu_paths):
    ssd = read_ssd(str(ssp_file))
    components = {c.name: c for c in ssd.system.elements}
    assert list(components) == ["trajectory", "servo", "plant"]
    sources = {name: c.source for name, c in components.items()}
    assert sources == {
        "trajectory": "resources/TrajectoryGenerator.fmu",
        "servo": "resources/ServoChain.fmu",
        "plant": "resources/TrackPlant.fmu",
    }
    with zipfile.ZipFile(ssp_file) as archive:
        for source in sources.values():
            model = Path(source).stem
            assert archive.read(source) == fmu_paths[model].read_bytes(), f"{source} is not the built FMU"
    connections = {
        (c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections
    }
    assert connections == {
        ("trajectory", "position", "servo", "position_command"),
        ("plant", "theta", "servo", "theta"),
        ("servo", "torque", "plant", "torque"),
    }
    servo = {p.name: p.value for b in components["servo"].parameterBindings
             for s in b.parameterValues for p in s.parameters}  # fmt: skip
    assert servo == {"kp": "320.0", "kd": "1.92", "ki": "1.5", "sample_time": "0.001"}
    kinds = {(c.name, c.kind) for c in components["servo"].connectors}
    assert ("position_command", "input") in kinds and ("encoder_counts", "output") in kinds
    root = zipfile.ZipFile(ssp_file).read("SystemStructure.ssd").decode()
    assert 'baseStepSize="0.0001"' in root and 'stopTime="0.3"' in root
    assert '<ssc:Real unit="N.m" />' in root and '<ssc:Unit name="N.m">' in root


def test_ssp_export_is_reproducible(ssp_file, tmp_path):
    again = write_ssp(SYSTEM, Experiment(stop_time=STOP), tmp_path / "again.ssp")
    assert again.read_bytes() == ssp_file.read_bytes()


def test_export_ssp_command(build_dir, tmp_path, capsys):
    target = tmp_path / "cli.ssp"
    assert main(["export", "ssp", str(target), "--set", "servo.kd=1.92", "--stop-time", "0.3"]) == 0
    out = capsys.readouterr().out
    assert f"{target}: SSP 1.0, 3 components (trajectory, servo, plant), 3 connections" in out
    assert "communication step 0.0001 s (a Jacobi importer adds one step of delay" in out
    assert zipfile.ZipFile(target).read("SystemStructure.ssd") == zipfile.ZipFile(
        write_ssp(SYSTEM, Experiment(stop_time=STOP), tmp_path / "api.ssp")
    ).read("SystemStructure.ssd")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["export", "ssp", "x.ssp", "--step-size", "3e-4"], "is not a whole number of steps of step_size"),
        (["export", "osp", "d", "--set", "servo.kq=1"], "parameter kq is not a parameter of ServoChain"),
        (["export", "container", "x.fmu", "--set", "servo.kd"], "expected INSTANCE.PARAM=VALUE"),
    ],
)  # fmt: skip
def test_export_rejects_what_cannot_run(build_dir, tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir()), "a refused export must leave nothing behind"


# --- Jacobi importers: libcosim and fmpy's SSP simulator -----------------------------------------


@pytest.mark.parametrize("tool", ["libcosim-ssp", "fmpy-ssp"])
def test_ssp_runs_in_third_party_master_like_ours(tool, ssp_file, references, tmp_path):
    result = run_tool(tool, ssp_file, tmp_path, H)
    counts, mm, torque = differences(result, references["jacobi"], H)
    assert counts == 0 and mm < 1e-9 and torque < 1e-9, (
        f"{tool} against our Jacobi master at h = {H} s: {counts} counts, {mm} mm, {torque} N.m"
    )
    counts, mm, _ = differences(result, references["gauss-seidel"], H)
    assert counts <= JACOBI_COUNTS and mm <= JACOBI_MM, (
        f"{tool} at h = T/10 against the sampled-data loop: {counts} counts, {mm:.4f} mm "
        f"(tolerance {JACOBI_COUNTS} counts, {JACOBI_MM:.4f} mm)"
    )


def test_libcosim_from_the_osp_export_and_from_code(references, tmp_path):
    osp = write_osp(SYSTEM, Experiment(stop_time=STOP), tmp_path / "osp")
    scenario = tmp_path / "kd.toml"
    scenario.write_text("[components.servo.parameters]\nkd = 1.92\n")
    for tool, source in (("libcosim-osp", osp.parent), ("libcosim-code", scenario)):
        result = run_tool(tool, source, tmp_path, H)
        counts, mm, torque = differences(result, references["jacobi"], H)
        assert counts == 0 and mm < 1e-9 and torque < 1e-9, f"{tool}: {counts} counts, {mm} mm, {torque} N.m"


# --- the FMU container ---------------------------------------------------------------------------


def test_container_fmu_simulated_by_fmpy_is_the_sampled_data_loop(references, tmp_path):
    container = write_container(SYSTEM, Experiment(stop_time=STOP), tmp_path / "RobotTrack.fmu")
    description = read_model_description(str(container), validate=True)
    names = {v.name: v for v in description.modelVariables}
    assert names["servo.kd"].causality == "parameter" and names["servo.kd"].start == "1.92"
    assert names["servo.encoder_counts"].causality == "output"
    assert names["servo.torque"].causality == "local"  # a linked output: the toolbox keeps it local
    result = run_tool("fmpy-container", container, tmp_path, T)
    counts, mm, torque = differences(result, references["gauss-seidel"], T)
    assert (counts, mm, torque) == (0, 0.0, 0.0), f"container: {counts} counts, {mm} mm, {torque} N.m"


def test_the_container_export_prints_its_summary_without_the_toolboxs_expected_errors(fmu_paths, tmp_path):
    """Issue 33, item 7: the toolbox logs as errors an input no connection drives and each FMI 2.0
    array of the cycle's move table (its elements are exposed): expected, so not shown; any other
    message of the toolbox still is."""
    import logging

    from orchestrator.interop.export import _ExpectedToolboxErrors
    from orchestrator.system.description import model_info

    command = [sys.executable, "-c", "from orchestrator.cli import console; console()", "export", "container",
               str(tmp_path / "RobotTrack.fmu")]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout + done.stderr == (
        f"{tmp_path / 'RobotTrack.fmu'}: FMU container of trajectory, servo, plant, internal step 0.001 s, "
        "Gauss-Seidel (sequential) inside\n"
    )
    description = read_model_description(str(tmp_path / "RobotTrack.fmu"))
    names = {v.name for v in description.modelVariables}
    assert {f"trajectory.move_target[{k}]" for k in (1, 16)} <= names, "the array's elements are exposed"
    models = {
        "trajectory": model_info(fmu_paths["TrajectoryGenerator"]),
        "servo": model_info(fmu_paths["ServoChain"]),
    }
    expected = _ExpectedToolboxErrors(default_system(), models)

    def shown(message: str) -> bool:
        return expected.filter(
            logging.LogRecord("fmu_manipulation_toolbox", logging.ERROR, "", 0, message, (), None)
        )

    assert not shown("Input 'Port trajectory.fmu/measured_position' is not connected")
    assert shown("Input 'Port servo.fmu/theta' is not connected"), "a driven input left unconnected: a defect"
    assert not shown(
        "Cannot expose FMI-2 array aggregate 'trajectory.move_dwell' in an FMI-2 container (...)"
    )
    assert shown("Cannot expose FMI-2 array aggregate 'servo.gains' in an FMI-2 container (...)")
    assert shown("Cannot expose (output) 'servo.x' because type 'binary' is not compatible with FMI-2.0")


# --- Ecos, and the SSP's one parameter set name --------------------------------------------------


def test_every_parameter_set_of_the_ssp_has_the_one_name(ssp_file):
    ssd = read_ssd(str(ssp_file))
    names = {s.name for c in ssd.system.elements for b in c.parameterBindings for s in b.parameterValues}
    assert names == {PARAMETER_SET} == {"parameters"}


def test_ecos_runs_the_ssp_like_our_jacobi_master_over_the_whole_move(build_dir, tmp_path):
    """Over the paper's 2 s move: at T/10, and at 2 ms and 5 ms, where the servo takes two and
    five samples per step with its inputs held (the track still moves; the loop rings)."""
    ssp = write_ssp(SYSTEM, Experiment(stop_time=2.0), tmp_path / "track.ssp")
    output = tmp_path / "ecos.json"
    lib = str(Path(sys.prefix) / "lib")  # the tbb wheel's libtbb.so.12, which Ecos's library needs
    env = dict(
        os.environ, LD_LIBRARY_PATH=os.pathsep.join(filter(None, [lib, os.environ.get("LD_LIBRARY_PATH")]))
    )
    command = [sys.executable, str(RUN_TOOL), "ecos-ssp", str(ssp), str(output), "--stop-time", "2.0",
               "--step-size", "1e-4", "--step-size", "2e-3", "--step-size", "5e-3"]  # fmt: skip
    process = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert output.exists(), f"Ecos wrote nothing ({process.returncode}): {process.stderr[-2000:]}"
    for run in json.loads(output.read_text())["runs"]:
        h, n = run["step"], len(run["time"])
        assert n == round(2.0 / h)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", StepSizeWarning)
            ours = simulate(SYSTEM, Experiment(stop_time=2.0, step_size=h, algorithm="jacobi"))
        counts = np.abs(np.asarray(run["servo.encoder_counts"]) - ours["servo.encoder_counts"][1:])
        assert counts.max() <= 1, f"Ecos at h = {h}: {counts.max()} counts from our Jacobi master"
        moved = np.max(run["plant.position"]) / 0.0254
        assert moved > 17.0, f"Ecos at h = {h}: the track got to {moved:.3f} in, not to the 17.5 in target"


def test_ecos_runs_the_ssp_of_fmi3_fmus_like_that_of_fmi2_fmus_bit_for_bit(build_dir, tmp_path):
    """``write_ssp(..., fmi_version=3)`` packs the FMI 3.0 twins under the same SSD; Ecos (which
    imports FMI 3.0) runs it with the same numbers as the FMI 2.0 package, every value."""
    env = dict(os.environ, LD_LIBRARY_PATH=os.pathsep.join(
        filter(None, [str(Path(sys.prefix) / "lib"), os.environ.get("LD_LIBRARY_PATH")])))  # fmt: skip
    runs = {}
    for version in (2, 3):
        ssp = write_ssp(
            SYSTEM, Experiment(stop_time=STOP), tmp_path / f"track{version}.ssp", fmi_version=version
        )
        with zipfile.ZipFile(ssp) as archive:
            fmus = [n for n in archive.namelist() if n.endswith(".fmu")]
            for name in fmus:
                inner = zipfile.ZipFile(io.BytesIO(archive.read(name)))
                assert f'fmiVersion="{version}.0"' in inner.read("modelDescription.xml").decode(), name
        assert len(fmus) == 3, fmus
        output = tmp_path / f"ecos{version}.json"
        command = [sys.executable, str(RUN_TOOL), "ecos-ssp", str(ssp), str(output),
                   "--stop-time", repr(STOP), "--step-size", repr(H)]  # fmt: skip
        process = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
        assert output.exists(), f"Ecos wrote nothing ({process.returncode}): {process.stderr[-2000:]}"
        runs[version] = json.loads(output.read_text())
    for column in ("time", "trajectory.position", "servo.encoder_counts", "servo.torque", "plant.position"):
        assert len(runs[3][column]) == round(STOP / H), column
        assert runs[3][column] == runs[2][column], f"Ecos, FMI 3.0 against FMI 2.0: {column}"
    counts, _, _ = differences(runs[3], simulate(SYSTEM, Experiment(stop_time=STOP, step_size=H,
                                                                      algorithm="jacobi")), H)  # fmt: skip
    assert counts == 0, f"Ecos on FMI 3.0: {counts} counts from our Jacobi master"


def test_an_ssp_of_a_lone_fmu_validates(build_dir, tmp_path):
    system = System((Component("plant", "TrackPlant", {"omega_start": 1.0}),), ())
    document = zipfile.ZipFile(write_ssp(system, Experiment(stop_time=0.1), tmp_path / "x.ssp"))
    errors = list(xmlschema.XMLSchema10(str(ModelicaStandard.schemas["ssd"])).iter_errors(
        io.BytesIO(document.read("SystemStructure.ssd"))))  # fmt: skip
    assert errors == [], errors  # an empty Connections element is not allowed
    read_ssd(str(tmp_path / "x.ssp"), validate=True)


# --- fmpy simulate with no options -------------------------------------------------------------------


@pytest.mark.parametrize(
    "model", ["TrajectoryGenerator", "ServoChain", "TrackPlant", "CompliantTrackPlant", "container"]
)
def test_fmpy_simulate_with_no_options_gives_the_whole_default_experiment(model, fmu_paths, tmp_path):
    """``fmpy simulate X.fmu`` (fmpy's command line) with no options: fmpy picks a 2 ms step for the
    2 s default experiment, more than the servo's sample time; every FMU must run it through."""
    if model == "container":
        path = write_container(default_system(), Experiment(stop_time=2.0), tmp_path / "RobotTrack.fmu")
    else:
        path = fmu_paths[model]
    output = tmp_path / "out.csv"
    fmpy_cli = [sys.executable, "-c", 'import sys; from fmpy.cli import main; sys.argv[0] = "fmpy"; main()']
    process = subprocess.run([*fmpy_cli, "simulate", str(path), "--output-file", str(output)],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
    assert process.returncode == 0, process.stderr[-2000:]
    rows = np.genfromtxt(output, delimiter=",", names=True, dtype=None, encoding="utf-8", deletechars="")
    assert len(rows) >= 1000 and rows["time"][-1] == 2.0, (len(rows), rows["time"][-1])
    if model in ("TrajectoryGenerator", "container"):
        end = rows["position" if model == "TrajectoryGenerator" else "plant.position"][-1] / 0.0254
        assert abs(end - 17.5) < 0.01, f"{model} ends at {end} in"


# --- a host that is not Python: the FMI C API from C ----------------------------------------------


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert compiler, "no C compiler (cc or gcc) on PATH"
    headers = Path(fmpy.__file__).parent / "c-code"
    executable = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run(
        [compiler, "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(headers), str(HOSTS / "fmi2_host.c"),
         "-ldl", "-o", str(executable)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return executable


def libpython() -> str:
    path = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    assert path.exists(), f"{path}: this Python has no shared libpython to preload"
    return str(path)


def c_host_config(system, experiment: Experiment, folder: Path) -> Path:
    """The host's configuration: the extracted FMUs, start values, connections, what to record."""
    from orchestrator.builder.catalogue import resolve_fmus

    paths = resolve_fmus(system)
    models = {name: model_info(path) for name, path in paths.items()}
    lines = []
    for component in system.components:
        info = models[component.name]
        unzipped = extract(str(paths[component.name]), unzipdir=str(folder / component.name))
        lines.append(f"fmu {component.name} {unzipped} {info.model_identifier} {info.guid}")
        for name, value in component.parameters.items():
            port = info.ports[name]
            lines.append(f"{port.type.lower()} {component.name} {port.value_reference} {value!r}")
    for connection in system.connections:
        (a, _, x), (b, _, y) = connection.source.partition("."), connection.target.partition(".")
        out, in_ = models[a].ports[x], models[b].ports[y]
        lines.append(f"connect {out.type.lower()} {a} {out.value_reference} {b} {in_.value_reference}")
    for column in ("trajectory.position", "servo.encoder_counts", "servo.torque", "plant.position"):
        instance, _, name = column.partition(".")
        port = models[instance].ports[name]
        lines.append(f"record {port.type.lower()} {instance} {port.value_reference} {column}")
    lines.append("order " + " ".join(gauss_seidel_order(system, models)))
    lines.append(f"experiment {experiment.step_size!r} {experiment.n_steps}")
    config = folder / "config.txt"
    config.write_text("\n".join(lines) + "\n")
    return config


def test_c_host_runs_the_loop_like_our_master_and_exits_cleanly(c_host, references, tmp_path):
    config = c_host_config(SYSTEM, Experiment(stop_time=STOP, step_size=T), tmp_path)
    output = tmp_path / "c_host.csv"
    env = dict(os.environ, LD_PRELOAD=libpython())
    process = subprocess.run([str(c_host), str(config), str(output), "--exit-normally"],
                             capture_output=True, text=True, timeout=60, env=env)  # fmt: skip
    assert output.exists(), f"the C host wrote nothing (exit {process.returncode}): {process.stderr}"
    rows = np.genfromtxt(output, delimiter=",", names=True, deletechars="")
    reference = references["gauss-seidel"]
    for column in rows.dtype.names:
        np.testing.assert_array_equal(rows[column], reference[column], err_msg=f"C host: {column}")
    # measured here: the host that terminates and frees its instances and returns from main
    # exits with 0 (10 runs of 10); the host's default is still _exit(0) after the results
    assert process.returncode == 0, f"the C host did not exit cleanly: {process.returncode}\n{process.stderr}"


def test_c_host_without_libpython_preloaded_runs_the_loop_like_our_master(c_host, references, tmp_path):
    """The FMUs' loader (fmus/loader.c) finds the Python that built them: no LD_PRELOAD, no variable."""
    config = c_host_config(SYSTEM, Experiment(stop_time=STOP, step_size=T), tmp_path)
    output = tmp_path / "c_host.csv"
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "ROBOTRACK_LIBPYTHON")}
    process = subprocess.run([str(c_host), str(config), str(output), "--exit-normally"],
                             capture_output=True, text=True, timeout=60, env=env)  # fmt: skip
    assert output.exists(), f"the C host wrote nothing (exit {process.returncode}): {process.stderr}"
    rows = np.genfromtxt(output, delimiter=",", names=True, deletechars="")
    for column in rows.dtype.names:
        np.testing.assert_array_equal(rows[column], references["gauss-seidel"][column], err_msg=column)
    # the loader started the Python itself and never finalizes it: the host returns from main and
    # exits with 0 (before the loader, this host needed _exit after its results)
    assert process.returncode == 0, f"the C host did not exit cleanly: {process.returncode}\n{process.stderr}"


NO_PYTHON = "no Python to run this FMU (a robotrack pythonfmu FMU needs a Python 3 shared library). Tried: "
HOW_TO_POINT = (
    "To point the FMU at a Python 3 (3.11 or newer, with its standard library), set ROBOTRACK_LIBPYTHON to "
    "its shared library in the host's environment"
)


def test_c_host_with_the_variable_naming_a_missing_library_gets_the_message_and_no_crash(c_host, tmp_path):
    config = c_host_config(SYSTEM, Experiment(stop_time=STOP, step_size=T), tmp_path)
    missing = tmp_path / "nowhere" / "libpython3.11.so.1.0"
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"} | {"ROBOTRACK_LIBPYTHON": str(missing)}
    process = subprocess.run([str(c_host), str(config), str(tmp_path / "x.csv")],
                             capture_output=True, text=True, timeout=60, env=env)  # fmt: skip
    # the host checks fmi2Instantiate's NULL: its own exit status 2, not a signal
    assert process.returncode == 2, (process.returncode, process.stderr)
    message = process.stderr.splitlines()[0]
    expected = (
        f"[trajectory] status 3: trajectory: {NO_PYTHON}{missing} ($ROBOTRACK_LIBPYTHON): {missing}: cannot "
        "open shared object file: No such file or directory; when ROBOTRACK_LIBPYTHON is set, no other "
        f"library is tried. {HOW_TO_POINT}"
    )
    assert message.startswith(expected), message
    assert process.stderr.splitlines()[1] == "fmi2_host: trajectory: fmi2Instantiate returned NULL"
    assert not (tmp_path / "x.csv").exists()


def _python_libraries_on_the_loaders_path() -> list[str]:
    """The real files of the libpython3.X.so.1.0 (X = 11..14) that the ld.so cache names."""
    listing = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    names = {f"libpython3.{x}.so.1.0" for x in range(11, 15)}
    return sorted({os.path.realpath(line.split("=>")[-1].strip()) for line in listing.splitlines()
                   if line.split() and line.split()[0] in names})  # fmt: skip


def test_c_host_with_no_python_anywhere_gets_the_message_listing_every_attempt(c_host, tmp_path):
    """No variable, the recorded library absent, the system's libpython hidden (a mount namespace
    binds /dev/null over each): the message lists each attempt, the host exits with its status."""
    if subprocess.run(["unshare", "-r", "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("unshare -r -m (a user and mount namespace) is not allowed here: cannot hide libpython")
    config = c_host_config(SYSTEM, Experiment(stop_time=STOP, step_size=T), tmp_path)
    for record in tmp_path.glob("*/resources/libpython.txt"):
        record.write_text("/nonexistent/lib/libpython3.11.so.1.0\n")
    hidden = _python_libraries_on_the_loaders_path()
    mounts = " && ".join(f"mount --bind /dev/null {path}" for path in hidden) or "true"
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "ROBOTRACK_LIBPYTHON",
                                                            "LD_LIBRARY_PATH")}  # fmt: skip
    script = f'{mounts} && exec "$0" "$@"'
    command = ["unshare", "-r", "-m", "sh", "-c", script, str(c_host), str(config), str(tmp_path / "x.csv")]
    process = subprocess.run(command, capture_output=True, text=True, timeout=60, env=env)
    assert process.returncode == 2, (process.returncode, process.stderr)
    message = process.stderr.splitlines()[0]
    recorded = (
        "/nonexistent/lib/libpython3.11.so.1.0 (the Python that built the FMU, resources/libpython.txt)"
    )
    assert message.startswith(f"[trajectory] status 3: trajectory: {NO_PYTHON}{recorded}: "), message
    for version in ("3.14", "3.13", "3.12", "3.11"):
        assert f"libpython{version}.so.1.0 (on the loader's path): " in message, (version, message)
    assert message.endswith("(Debian and Ubuntu: apt-get install libpython3.11)."), message
    assert not (tmp_path / "x.csv").exists()


# --- two versions, and another vendor's pythonfmu FMU, in one process ------------------------------

VENDOR_SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class TrackPlant(Fmi2Slave):
    """Another vendor's plant, built with plain pythonfmu: theta = 1000 * torque * t."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.torque = 0.0
        self.theta = 0.0
        self.register_variable(Real("torque", causality=Fmi2Causality.input))
        self.register_variable(Real("theta", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.theta = 1000.0 * self.torque * (current_time + step_size)
        return True
'''


def _slave(path: Path, name: str) -> FMU2Slave:
    description = read_model_description(str(path))
    variables = {v.name: v.valueReference for v in description.modelVariables}
    fmu = FMU2Slave(
        guid=description.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.variables = variables
    return fmu


def test_two_versions_of_our_fmus_and_a_vendor_pythonfmu_fmu_coexist_in_one_process(fmu_paths, tmp_path):
    from pythonfmu import FmuBuilder

    from fmus import MODELS

    # version 2: the same slave file with the paper's directly measured inertia (0.0291 lb.in.s^2)
    source = MODELS["TrackPlant"].read_text()
    assert "DEFAULT_INERTIA = 0.028 * LB_IN" in source
    v2_source = tmp_path / "v2" / "track_plant.py"
    v2_source.parent.mkdir()
    v2_source.write_text(
        source.replace("DEFAULT_INERTIA = 0.028 * LB_IN", "DEFAULT_INERTIA = 0.0291 * LB_IN")
    )
    v2 = build_fmu(v2_source, tmp_path / "v2" / "out")
    assert module_name(v2_source) != module_name(MODELS["TrackPlant"])
    # another vendor: pythonfmu's own build, module "track_plant", the stem our slave file has
    vendor_source = tmp_path / "vendor" / "track_plant.py"
    vendor_source.parent.mkdir()
    vendor_source.write_text(VENDOR_SLAVE)
    vendor = FmuBuilder.build_FMU(vendor_source, dest=tmp_path / "vendor" / "out")
    sys.modules.pop("track_plant", None)

    from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_FRICTION, step_rigid_track

    instances = {
        "v1": _slave(fmu_paths["TrackPlant"], "v1"),
        "v2": _slave(v2, "v2"),
        "vendor": _slave(vendor, "vendor"),
    }
    inertia = {"v1": 0.028 * 0.1129848290276167, "v2": 0.0291 * 0.1129848290276167}
    state = {"v1": (0.0, 0.0), "v2": (0.0, 0.0)}
    torque, h = 0.5, 1e-3
    try:
        for k in range(20):
            for fmu in instances.values():
                fmu.setReal([fmu.variables["torque"]], [torque])
                fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            for name in ("v1", "v2"):
                theta, omega = step_rigid_track(*state[name], torque, h, inertia[name], DEFAULT_DAMPING,
                                                DEFAULT_FRICTION, DEFAULT_FRICTION, 0.0)  # fmt: skip
                state[name] = (theta, omega)
                got = instances[name].getReal([instances[name].variables["theta"]])[0]
                np.testing.assert_allclose(got, theta, rtol=1e-12, err_msg=f"{name} at step {k}")
            got = instances["vendor"].getReal([instances["vendor"].variables["theta"]])[0]
            np.testing.assert_allclose(got, 1000.0 * torque * (k + 1) * h, rtol=1e-12, err_msg="vendor FMU")
        assert state["v1"][0] > state["v2"][0] > 0.0, "the heavier version must lag: both codes ran"
    finally:
        for fmu in instances.values():
            fmu.terminate()
            fmu.freeInstance()
            fmu.freeLibrary()


# --- the FMI Cross-Check layout ------------------------------------------------------------------


def test_crosscheck_layout_validates_and_each_fmu_alone_reproduces_its_reference(build_dir, tmp_path, capsys):
    assert main(["export", "crosscheck", str(tmp_path), "--stop-time", "0.3"]) == 0
    assert validate_repo(str(tmp_path))[-1] == [], "fmpy's cross-check validator found problems"
    root = tmp_path / "fmus" / "2.0" / "cs" / "linux64" / "robotrack"
    models = sorted(p.name for p in root.glob("*/*"))
    assert models == ["ServoChain", "TrackPlant", "TrajectoryGenerator"]
    for folder in root.glob("*/*"):
        model = folder.name
        files = {p.name for p in folder.iterdir()}
        expected = {f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.txt"}
        if model != "TrajectoryGenerator":
            expected.add(f"{model}_in.csv")
        assert files == expected, f"{model}: {sorted(files)}"
        options = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
        assert options == {"StartTime": 0.0, "StopTime": 0.3, "StepSize": 0.001, "RelTol": 1e-6}
        reference = read_csv(str(folder / f"{model}_ref.csv"))
        inputs = folder / f"{model}_in.csv"
        result = fmpy.simulate_fmu(
            str(folder / f"{model}.fmu"), stop_time=0.3, step_size=0.001, output_interval=0.001,
            input=read_csv(str(inputs)) if inputs.exists() else None, output=list(reference.dtype.names[1:]),
        )  # fmt: skip
        for name in reference.dtype.names[1:]:
            np.testing.assert_allclose(
                result[name].astype(float), reference[name].astype(float), rtol=1e-12, atol=1e-15,
                err_msg=f"{model}.{name} driven by {model}_in.csv",
            )  # fmt: skip


# --- FMI 3.0: the same code as PythonFMU3 FMUs ----------------------------------------------------


@pytest.fixture(scope="module")
def fmi3_dir(build_dir, tmp_path_factory) -> Path:
    """The FMI 3.0 FMUs, built here (building imports their Python classes, not their binaries)."""
    from orchestrator.interop.fmi3 import build_all

    folder = tmp_path_factory.mktemp("fmi3")
    build_all(folder)
    return folder


def test_fmi3_fmus_validate_and_keep_the_fmi2_interface_with_units(fmi3_dir, fmu_paths):
    from fmpy.validation import validate_fmu

    for model in MODELS:
        path = fmi3_dir / f"{model}.fmu"
        assert validate_fmu(str(path)) == [], f"{model} (FMI 3.0)"
        fmi3 = read_model_description(str(path))
        fmi2 = read_model_description(str(fmu_paths[model]))
        assert fmi3.fmiVersion == "3.0" and fmi3.coSimulation.modelIdentifier == model
        three = {v.name: v for v in fmi3.modelVariables if v.name != "time"}
        two = {v.name: v for v in fmi2.modelVariables}
        assert list(three) == list(two), f"{model}: the FMI 3.0 variables are the FMI 2.0 ones"
        for name, variable in two.items():
            assert three[name].causality == variable.causality, f"{model}.{name}"
            assert three[name].unit == variable.unit, f"{model}.{name}: unit"
            if variable.type == "Real" and variable.start is not None:
                assert float(three[name].start) == float(variable.start), f"{model}.{name}: start"
        with zipfile.ZipFile(path) as archive:
            packed = [n for n in archive.namelist() if n.startswith("resources/robotrack_")]
        core = f"resources/{module_name(MODELS[model])}.py"
        assert core in packed, f"{model}: the FMI 2.0 slave module is packed as the core"


def test_our_master_on_the_plain_fmi3_files_is_the_sampled_data_loop(fmi3_dir, build_dir, tmp_path):
    reference = simulate(default_system(), Experiment(stop_time=STOP, step_size=T))
    result = run_tool("robotrack-fmi3", fmi3_dir, tmp_path, T)
    counts, mm, torque = differences(result, reference, T)
    assert (counts, mm, torque) == (0, 0.0, 0.0), f"FMI 3.0 loop: {counts} counts, {mm} mm, {torque} N.m"


def test_no_fmu_imports_the_project_package_at_run_time(fmi3_dir, fmu_paths):
    """Inside an FMU the slave must import only what is packed with it: an import of ``fmus``
    would silently run this checkout's code wherever robotrack happens to be installed."""
    for path in [*fmu_paths.values(), *fmi3_dir.glob("*.fmu")]:
        with zipfile.ZipFile(path) as archive:
            ours = [n for n in archive.namelist() if n.startswith("resources/robotrack")]
            assert ours, f"{path.name}: no robotrack module packed"
            for name in ours:
                code = archive.read(name).decode()
                assert "from fmus" not in code and "import fmus" not in code, f"{path.name}: {name}"
