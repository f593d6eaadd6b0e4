"""The FMUs' own loader (fmus/loader.c, orchestrator/builder/loader.py): they load in any FMI host.

PythonFMU's binary needs Python's symbols in the process before it loads; the loader, which is
the FMU's binary, finds a Python itself (SPEC section 6). Checked here with real hosts, each in a
child process: the Ecos command-line engine (a C++ program with no Python in it) on the project's
SSP packages, FMI 2.0 and FMI 3.0, with no LD_PRELOAD and no variable set; a python3 linked
statically and this Python, which must keep their own interpreter (never a second one); libcosim
inside Python; the no-Python case in Ecos. The C host's runs (with and without a Python to find)
are in tests/test_third_party.py beside its other tests.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmus import MODELS
from orchestrator import Experiment, default_system, simulate
from orchestrator.builder import loader as fmu_loader
from orchestrator.builder.build import build_fmu
from orchestrator.builder.build3 import ensure_built as ensure_built_fmi3
from orchestrator.interop.export import write_ssp

HOSTS = Path(__file__).parent / "hosts"
RUN_TOOL = HOSTS / "run_tool.py"
STOP, H = 2.0, 1e-3  # the run: the 2 s move at 1 ms, 2001 rows


def _environment(**extra) -> dict:
    """This environment without LD_PRELOAD and ROBOTRACK_LIBPYTHON; Ecos's libtbb on the path."""
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "ROBOTRACK_LIBPYTHON")}
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        filter(None, [str(Path(sys.prefix) / "lib"), os.environ.get("LD_LIBRARY_PATH")])
    )
    return env | extra


def _run(tool: str, source: Path, folder: Path, env: dict, name: str, stop=STOP, step=H) -> dict:
    output = folder / f"{name}.json"
    command = [
        sys.executable,
        str(RUN_TOOL),
        tool,
        str(source),
        str(output),
        "--stop-time",
        repr(stop),
        "--step-size",
        repr(step),
    ]
    process = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env)
    assert output.exists(), f"{tool} wrote nothing ({process.returncode}): {process.stderr[-3000:]}"
    return json.loads(output.read_text())


@pytest.fixture(scope="module")
def jacobi() -> dict:
    """Our master, Jacobi at Ecos's step over the whole move (Ecos is a Jacobi master)."""
    return simulate(default_system(), Experiment(stop_time=STOP, step_size=H, algorithm="jacobi"))


def libpython() -> str:
    path = fmu_loader.python_library()
    assert path, "this Python has no shared libpython"
    return path


# --- what is built ----------------------------------------------------------------------------


def test_every_fmu_gets_the_loader_and_the_python_that_built_it(fmu_paths):
    fmi3 = ensure_built_fmi3()
    for fmi_version, paths in ((2, fmu_paths), (3, fmi3)):
        for name, path in paths.items():
            assert fmu_loader.binary_kind(path) == fmu_loader.LOADER, (fmi_version, name)
            folder = f"binaries/{fmu_loader.PLATFORM[fmi_version]}/"
            with zipfile.ZipFile(path) as archive:
                names = set(archive.namelist())
                recorded = archive.read(fmu_loader.RECORD).decode().strip()
                binary = archive.read(f"{folder}{name}.so")
            assert f"{folder}{name}.pythonfmu.so" in names, (fmi_version, name)
            assert recorded == libpython() and Path(recorded).is_file(), recorded
            assert binary == fmu_loader.loader_binary(fmi_version)[0], (fmi_version, name)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_the_loader_needs_no_python_symbol(tmp_path, fmi_version):
    """No undefined Python symbol and no libpython among its needed libraries: it looks Python's
    functions up with dlsym in the library it found."""
    nm, readelf = shutil.which("nm"), shutil.which("readelf")
    if not (nm and readelf):
        pytest.skip("binutils (nm, readelf) are not installed")
    binary = tmp_path / "loader.so"
    binary.write_bytes(fmu_loader.loader_binary(fmi_version)[0])
    undefined = subprocess.run(
        [nm, "-D", "--undefined-only", str(binary)], capture_output=True, text=True, check=True
    ).stdout.split()
    assert undefined and not [s for s in undefined if s.lstrip("_").startswith("Py")], undefined
    needed = subprocess.run([readelf, "-d", str(binary)], capture_output=True, text=True, check=True).stdout
    assert "libpython" not in needed, needed
    exported = subprocess.run(
        [nm, "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True
    ).stdout.split()[2::3]
    assert exported and all(s.startswith(f"fmi{fmi_version}") for s in exported), exported


def test_without_a_c_compiler_the_fmu_keeps_pythonfmus_binary_and_the_build_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "false")  # a compiler that fails
    binary, why = fmu_loader.loader_binary(2)
    assert binary is None and why.startswith("the C compiler false failed on fmus/loader.c"), why
    fmu = build_fmu(MODELS["TrackPlant"], tmp_path)
    assert fmu_loader.binary_kind(fmu) == fmu_loader.PLAIN
    with zipfile.ZipFile(fmu) as archive:
        assert fmu_loader.RECORD not in archive.namelist()
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    assert fmu_loader.loader_binary(2) == (None, "no C compiler (set CC, or install cc or gcc)")


def test_robotrack_build_says_which_binary_each_fmu_got(tmp_path):
    out = tmp_path / "fmus"
    process = subprocess.run(
        [sys.executable, "-m", "orchestrator.cli", "build", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert process.returncode == 0, process.stderr
    for name in MODELS:
        line = next(line for line in process.stdout.splitlines() if line.startswith(name + " "))
        assert line.endswith("robotrack's loader (finds a Python in any host)"), line
    plain = dict(os.environ, CC="false")
    process = subprocess.run(
        [sys.executable, "-m", "orchestrator.cli", "build", "--out", str(out / "plain")],
        capture_output=True,
        text=True,
        timeout=300,
        env=plain,
    )
    assert process.returncode == 0, process.stderr
    assert (
        "PythonFMU's binary (outside a Python host it needs LD_PRELOAD=libpython3.X.so.1.0)" in process.stdout
    )
    assert "the loader was not built: the C compiler false failed on fmus/loader.c" in process.stdout


# --- the Ecos command line: a C++ host with no Python ---------------------------------------------


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_ecos_command_line_runs_the_ssp_with_nothing_set(tmp_path, jacobi, fmi_version):
    """``ecos simulate --path track.ssp --stopTime 2 --stepSize 0.001 --parameterSet parameters``
    with no LD_PRELOAD: exit 0, 2001 rows, the rows of the run with libpython preloaded (the only
    way it ran before the loader) to the character, and our Jacobi master's numbers as Ecos
    prints them (six decimals; the encoder counts exactly)."""
    ssp = write_ssp(
        default_system(), Experiment(stop_time=STOP), tmp_path / "track.ssp", fmi_version=fmi_version
    )
    plain = _run("ecos-cli", ssp, tmp_path, _environment(), "plain")
    assert plain["exit"] == 0 and plain["rows"] == 2001, (plain["exit"], plain["rows"], plain["log"][-3000:])
    preloaded = _run("ecos-cli", ssp, tmp_path, _environment(LD_PRELOAD=libpython()), "preloaded")
    assert preloaded["exit"] == 0, preloaded["log"][-3000:]
    assert plain["text"] == preloaded["text"], "Ecos without LD_PRELOAD against Ecos with it"
    np.testing.assert_array_equal(
        plain["servo.encoder_counts"],
        jacobi["servo.encoder_counts"][1:],
        err_msg="encoder counts: Ecos against our Jacobi master",
    )
    for column in ("trajectory.position", "servo.torque", "plant.position"):
        ours = [f"{value:.6f}" for value in jacobi[column]]
        assert plain["text"][column] == ours, f"{column}: Ecos against our Jacobi master (six decimals)"


def test_ecos_command_line_with_no_python_records_nan_and_does_not_crash(tmp_path):
    """Ecos ignores fmi2Instantiate's NULL and every status after it; the loader's functions take
    the NULL instance and give NaN (never a crash): the message is in Ecos's debug log."""
    ssp = write_ssp(default_system(), Experiment(stop_time=0.01), tmp_path / "track.ssp")
    missing = str(tmp_path / "none" / "libpython3.11.so.1.0")
    result = _run("ecos-cli", ssp, tmp_path, _environment(ROBOTRACK_LIBPYTHON=missing), "none", stop=0.01)
    assert result["exit"] == 0, (result["exit"], result["log"][-3000:])  # no signal, no crash
    assert result["rows"] >= 10, result["rows"]  # Ecos adds up its time: the last step may fall short
    assert np.all(np.isnan(result["plant.position"])) and np.all(np.isnan(result["trajectory.position"]))
    assert (
        f"no Python to run this FMU (a robotrack pythonfmu FMU needs a Python 3 shared library). Tried: "
        f"{missing} ($ROBOTRACK_LIBPYTHON)" in result["log"]
    )


# --- hosts with a Python of their own ------------------------------------------------------------


def _static_python() -> str | None:
    """A python3 linked statically (no libpython among its libraries), such as Debian's."""
    for candidate in ("/usr/bin/python3", "/usr/local/bin/python3"):
        if not os.path.isfile(candidate) or os.path.realpath(candidate) == os.path.realpath(sys.executable):
            continue
        libraries = subprocess.run(["ldd", candidate], capture_output=True, text=True).stdout
        if "libpython" not in libraries:
            return candidate
    return None


def _ctypes_host(python: str, folder: Path, fmu: Path, env: dict) -> dict:
    unzipped = extract(str(fmu), unzipdir=str(folder / "plant"))
    description = read_model_description(str(fmu))
    output = folder / f"{Path(python).name}.json"
    process = subprocess.run(
        [
            python,
            str(HOSTS / "ctypes_host.py"),
            unzipped,
            description.coSimulation.modelIdentifier,
            description.guid,
            str(output),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert output.exists(), f"{python} wrote nothing ({process.returncode}): {process.stderr[-2000:]}"
    return json.loads(output.read_text())


def test_a_python_host_keeps_its_own_interpreter_and_loads_no_other(tmp_path, fmu_paths):
    """This Python (libpython shared) and a python3 linked statically: the FMU runs on the
    interpreter of the process, and no libpython is mapped that was not mapped before (the loader
    would find the system's libpython3.11.so.1.0 on its path: it must not load it)."""
    env = _environment()
    own = _ctypes_host(sys.executable, tmp_path / "own", fmu_paths["TrackPlant"], env)
    assert own["instantiated"] and len(own["theta"]) == 50, own["messages"]
    assert own["after"] == own["before"] == [os.path.realpath(libpython())], own
    static = _static_python()
    if static is None:
        pytest.skip("no python3 linked statically on this machine (Debian's /usr/bin/python3 is one)")
    other = _ctypes_host(static, tmp_path / "static", fmu_paths["TrackPlant"], env)
    assert other["instantiated"], other["messages"]
    assert other["before"] == other["after"] == [], f"{static} mapped {other['after']}: a second interpreter"
    assert other["theta"] == own["theta"], "the same slave on another interpreter of the same numbers"


def test_fmpy_and_libcosim_run_on_the_interpreter_already_there(tmp_path):
    script = f"""
import json, os, sys
sys.path.insert(0, {str(HOSTS)!r})
def maps():
    with open("/proc/self/maps") as f:
        return sorted({{l.split()[-1] for l in f if "libpython" in l}})
before = maps()
import run_tool
from orchestrator import Experiment, default_system, simulate
from orchestrator.interop.export import write_ssp
rows = len(simulate(default_system(), Experiment(stop_time=0.05)).time)
ssp = write_ssp(default_system(), Experiment(stop_time=0.05, step_size=1e-3), {str(tmp_path / "t.ssp")!r})
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.WARNING)
cosim = len(run_tool.libcosim_ssp(str(ssp), 0.05, 1e-3)["time"])
with open({str(tmp_path / "maps.json")!r}, "w") as f:
    json.dump({{"before": before, "after": maps(), "rows": rows, "cosim": cosim}}, f)
sys.stdout.flush()
os._exit(0)
"""
    process = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=_environment()
    )
    assert (tmp_path / "maps.json").exists(), process.stderr[-3000:]
    seen = json.loads((tmp_path / "maps.json").read_text())
    assert seen["rows"] == 51 and seen["cosim"] == 50, seen
    assert seen["after"] == seen["before"] == [os.path.realpath(libpython())], seen
