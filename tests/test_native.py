"""The native FMUs' framework (fmus/native/, orchestrator/builder/native.py), with TrackPlant's C twin.

The C twins are equal to the pythonfmu FMUs bit for bit (SPEC section 7): checked here through
fmpy, each FMU alone with the same inputs, FMI 2.0 and FMI 3.0 (the FMI 3.0 ones in a child
process, which PythonFMU3 FMUs may abort at exit), and the glue's parts (Python's repr of a
float, the messages, FMU state, value references) against what the Python slaves do. The other
models' C twins have test files of their own (tests/test_native_<model>.py).
"""

from __future__ import annotations

import ctypes
import json
import math
import shutil
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from fmus import MODELS
from orchestrator.builder import loader as fmu_loader
from orchestrator.builder.build import build_fmu
from orchestrator.builder.build3 import build_fmi3
from orchestrator.builder.native import NATIVE_DIR, build_native_fmu, compile_binary, ensure_native

T = 1e-3  # s, the servo's sample time: the steps the plant is stepped at below
TORQUE = np.array(
    [(0.0, 0.3), (0.05, 0.9), (0.2, -1.2), (0.35, 0.05), (0.5, 0.0), (0.7, -0.6), (2.0, -0.6)],
    dtype=[("time", np.float64), ("torque", np.float64)],
)  # accelerates, brakes through a stop, sticks, breaks away backwards


@pytest.fixture(scope="module")
def plants(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("native")
    return {
        "python": build_fmu(MODELS["TrackPlant"], folder / "python"),
        "native": build_native_fmu("TrackPlant", folder / "native", 2),
        "python3": build_fmi3("TrackPlant", folder / "python3"),
        "native3": build_native_fmu("TrackPlant", folder / "native3", 3),
    }


def _equal(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.dtype.names == b.dtype.names, what
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=f"{what}: {name}")


@pytest.mark.parametrize(
    "parameters",
    [{}, {"friction_asymmetry": 0.15, "friction_ripple": 0.2, "friction_ripple_period": 0.01},
     {"damping": 0.0}, {"coulomb_friction": 0.09}, {"theta_start": 0.3, "omega_start": -2.0}],
    ids=["defaults", "asymmetry and ripple", "no damping", "coulomb above static", "moving start"],
)  # fmt: skip
@pytest.mark.parametrize("h", [T / 10, T / 3, T, 2 * T, 5 * T], ids=["T/10", "T/3", "T", "2T", "5T"])
def test_the_native_track_plant_is_the_python_one_bit_for_bit(plants, parameters, h):
    runs = [simulate_fmu(str(plants[kind]), stop_time=1.0, output_interval=h, input=TORQUE,
                         start_values=parameters) for kind in ("python", "native")]  # fmt: skip
    _equal(runs[1], runs[0], f"h = {h}, {parameters}")
    if not parameters:  # the torque profile takes the track through its regimes
        assert np.any(runs[0]["omega"] == 0.0) and np.any(runs[0]["omega"] < 0.0), "stops and reverses"


def _drive(path: Path, steps: list[float], inputs: list[float], save_at: int | None = None) -> list:
    """Step one TrackPlant through fmpy's FMU2Slave at the given (variable) steps; the outputs
    after each. With ``save_at``, its state is saved there, serialized, and restored after the
    run, which then continues from it a second time."""
    description = read_model_description(str(path))
    references = {v.name: v.valueReference for v in description.modelVariables}
    from fmpy import extract

    fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier="TrackPlant", instanceName="plant")  # fmt: skip
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    outputs = [references[n] for n in ("theta", "omega", "position", "velocity")]
    rows, t, saved = [], 0.0, None
    for k, (h, torque) in enumerate(zip(steps, inputs, strict=True)):
        if k == save_at:
            state = fmu.getFMUstate()
            saved = (t, fmu.serializeFMUstate(state))
            fmu.freeFMUstate(state)
        fmu.setReal([references["torque"]], [torque])
        fmu.doStep(t, h)
        t += h
        rows.append(fmu.getReal(outputs))
    if saved is not None:
        t = saved[0]
        state = fmu.deSerializeFMUstate(saved[1])
        fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
        for h, torque in zip(steps[save_at:], inputs[save_at:], strict=True):
            fmu.setReal([references["torque"]], [torque])
            fmu.doStep(t, h)
            t += h
            rows.append(fmu.getReal(outputs))
    fmu.terminate()
    fmu.freeInstance()
    return rows


def test_a_variable_step_and_a_restored_state_are_the_python_ones(plants):
    rng = np.random.default_rng(3)
    steps = list(rng.choice([0.4e-3, 1.7e-3, 0.1e-3, 0.8e-3, 2.5e-3, 1e-3, 0.25e-3, 3.1e-3], size=400))
    inputs = list(np.round(rng.normal(0.0, 0.6, size=400), 3))
    python, native = (_drive(plants[kind], steps, inputs, save_at=150) for kind in ("python", "native"))
    np.testing.assert_array_equal(native, python, err_msg="variable steps, then a restored continuation")
    np.testing.assert_array_equal(native[400:], native[150:400], err_msg="the restored continuation")


def test_the_native_fmi3_track_plant_is_the_pythonfmu3_one_bit_for_bit(plants, tmp_path):
    """In a child process (PythonFMU3 FMUs can abort a process at exit), from a start time of
    0.5 s (the FMI 3.0 twins get it through their loader; the native one directly)."""
    script = (
        "import json, os, sys, numpy as np\n"
        "from fmpy import simulate_fmu\n"
        f"torque = np.array({TORQUE.tolist()!r}, dtype=[('time', float), ('torque', float)])\n"
        "runs = [simulate_fmu(p, start_time=0.5, stop_time=1.5, output_interval=1e-3, input=torque,\n"
        "                     start_values={'friction_ripple': 0.2}) for p in sys.argv[1:3]]\n"
        "same = all(np.array_equal(runs[0][n], runs[1][n]) for n in runs[0].dtype.names)\n"
        f"json.dump({{'same': bool(same), 'rows': len(runs[0])}}, open({str(tmp_path / 'r.json')!r}, 'w'))\n"
        "sys.stdout.flush(); os._exit(0)\n"
    )
    process = subprocess.run([sys.executable, "-c", script, str(plants["python3"]), str(plants["native3"])],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
    assert (tmp_path / "r.json").exists(), process.stderr[-2000:]
    assert json.loads((tmp_path / "r.json").read_text()) == {"same": True, "rows": 1001}


@pytest.mark.parametrize("kind", ["native", "native3"])
def test_the_native_fmus_validate_and_run_with_fmpys_defaults(plants, kind):
    assert validate_fmu(str(plants[kind])) == []
    if kind == "native":  # FMI 3.0: the same call, in test_the_native_fmi3_... (a child process) above
        result = simulate_fmu(str(plants[kind]))
        assert len(result) >= 1000 and result["time"][-1] == 2.0


def _description(path: Path) -> ET.Element:
    with zipfile.ZipFile(path) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


@pytest.mark.parametrize("version", [2, 3])
def test_the_model_description_is_the_pythonfmu_fmus_with_its_sources(plants, version):
    native, python = (_description(plants[k + ("3" if version == 3 else "")]) for k in ("native", "python"))
    key = "guid" if version == 2 else "instantiationToken"
    assert native.get(key) != python.get(key) and native.get("generationTool") == "robotrack 0.1.0 (native C)"
    for root in (native, python):
        root.attrib.pop(key), root.attrib.pop("generationTool")
        for element in list(root.iter("SourceFiles")):
            root.find("CoSimulation").remove(element)
        for element in root.iter():  # the layout's whitespace aside
            element.text = element.tail = None
    assert ET.tostring(native) == ET.tostring(python)
    with zipfile.ZipFile(plants["native" if version == 2 else "native3"]) as archive:
        names = set(archive.namelist())
        if version == 2:
            listed = {f.get("name") for f in _description(plants["native"]).iter("File")}
        else:
            build = ET.fromstring(archive.read("sources/buildDescription.xml"))
            listed = {f.get("name") for f in build.iter("SourceFile")}
    assert {f"sources/{n}" for n in listed} <= names and "sources/track_plant_variables.h" in names
    assert not any(n.startswith("sources/fmi") and n.endswith(".h") for n in names), (
        "the importer has the headers"
    )


@pytest.mark.parametrize("version", [2, 3])
def test_a_native_binary_needs_no_python_and_two_builds_are_byte_identical(tmp_path, version):
    binary = compile_binary("TrackPlant", version, tmp_path)
    nm = shutil.which("nm")
    if nm:
        listing = subprocess.run([nm, "-D", "--undefined-only", str(binary)], capture_output=True, text=True)
        undefined = listing.stdout.split()
        assert not [s for s in undefined if s.lstrip("_").startswith("Py")], undefined
    readelf = shutil.which("readelf")
    if readelf:
        needed = subprocess.run([readelf, "-d", str(binary)], capture_output=True, text=True).stdout
        assert "libpython" not in needed
    first = build_native_fmu("TrackPlant", tmp_path / "a", version).read_bytes()
    assert build_native_fmu("TrackPlant", tmp_path / "b", version).read_bytes() == first


def test_the_build_folder_keeps_a_native_fmu_until_its_sources_change(tmp_path):
    built = []
    first = ensure_native(tmp_path, ["TrackPlant"], 2, on_build=lambda name, path: built.append(name))
    again = ensure_native(tmp_path, ["TrackPlant"], 2, on_build=lambda name, path: built.append(name))
    assert first == again and built == ["TrackPlant"]
    assert first["TrackPlant"].parent.name.startswith("robotrack_native2_track_plant_")


def _logged(path: Path, **options) -> tuple[list[str], str]:
    """fmpy's simulate_fmu of one FMU with its log captured: the messages, and how the run ended."""
    lines = []

    def logger(*args):
        lines.append(args[-1].decode() if isinstance(args[-1], bytes) else args[-1])

    try:
        result = simulate_fmu(str(path), debug_logging=True, logger=logger, **options)
        ended = f"{len(result)} rows"
    except Exception as error:  # fmpy's FMICallException: the call and the status
        ended = str(error)
    return lines, ended


@pytest.mark.parametrize(
    ("name", "value"),
    [("inertia", -1.0), ("damping", float("nan")), ("friction_asymmetry", 1.0), ("theta_start", float("inf")),
     ("lead", 0.0), ("friction_ripple_period", -2.5e-17)],
)  # fmt: skip
def test_a_bad_parameter_is_refused_with_the_python_slaves_message(plants, name, value):
    python, native = (_logged(plants[kind], stop_time=0.01, start_values={name: value})
                      for kind in ("python", "native"))  # fmt: skip
    refusals = [[line for line in log if "parameter" in line] for log, _ in (python, native)]
    assert refusals[0] == refusals[1] and len(refusals[0]) == 1, (python, native)
    assert refusals[0][0].startswith(f"TrackPlant: parameter {name} = {value!r} ")
    assert python[1] == native[1] == "fmi2ExitInitializationMode failed with status 4 (fatal).", (
        python,
        native,
    )


def test_a_non_finite_input_fails_with_the_python_slaves_message(plants):
    torque = np.array([(0.0, 0.1), (0.0045, 0.1), (0.0045, float("nan")), (1.0, float("nan"))],
                      dtype=[("time", np.float64), ("torque", np.float64)])  # fmt: skip
    python, native = (_logged(plants[kind], stop_time=0.01, output_interval=1e-3, input=torque)
                      for kind in ("python", "native"))  # fmt: skip
    failing = [[line for line in log if "not a finite number" in line] for log, _ in (python, native)]
    expected = ["TrackPlant: input torque = nan at t = 0.0045 s is not a finite number"]  # fmpy steps to it
    assert failing[0] == failing[1] == expected, (python, native)
    assert python[1] == native[1] == "fmi2DoStep failed with status 4 (fatal).", (python, native)


# --- the glue's parts -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def support(tmp_path_factory) -> ctypes.CDLL:
    """fmus/native/slave_support.c compiled alone (with a stand-in MODEL the glue's file needs not)."""
    command = fmu_loader.compiler()
    if command is None:
        pytest.skip("no C compiler")
    folder = tmp_path_factory.mktemp("support")
    library = folder / "support.so"
    stub = folder / "stub.c"
    stub.write_text(
        '#include "model.h"\nvoid probe(Problems *p, const char *t) { add_problem(p, "%s", t); }\n'
    )
    subprocess.run([*command, "-shared", "-fPIC", "-O2", "-std=c99", "-D_DEFAULT_SOURCE", "-ffp-contract=off",
                    "-I", str(NATIVE_DIR), str(NATIVE_DIR / "slave_support.c"), str(stub), "-lm", "-o",
                    str(library)], check=True, capture_output=True, text=True)  # fmt: skip
    return ctypes.CDLL(str(library))


def test_repr_float_is_pythons_repr(support):
    support.repr_float.restype = ctypes.c_char_p
    support.repr_float.argtypes = [ctypes.c_double, ctypes.c_char_p, ctypes.c_size_t]
    rng = np.random.default_rng(11)
    values = [0.0, -0.0, 1.0, -1.0, 0.1, 1e-3, 1e-4, 1e-5, 1.5e-7, 1e16, 1e15, 123456789012345678.0, 0.5]
    values += [2.5, math.inf, -math.inf, math.nan, 5e-324, 1.7976931348623157e308, 0.0254, 1e22]
    values += [9.999999999999999e15, 1e-1 + 2e-1, 0.0006440135254574152]
    values += list(rng.normal(0, 1, 500) * 10.0 ** rng.integers(-20, 20, 500))
    values += [struct.unpack("d", rng.bytes(8))[0] for _ in range(500)]
    buffer = ctypes.create_string_buffer(64)
    for x in values:
        assert support.repr_float(x, buffer, 64).decode() == repr(float(x)), x


def test_repr_str_is_pythons_repr(support):
    support.repr_str.restype = ctypes.c_char_p
    support.repr_str.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t]
    buffer = ctypes.create_string_buffer(256)
    for text in [
        "galil",
        "",
        "it's",
        'say "x"',
        "both ' and \"",
        "back\\slash",
        "tab\tnew\nline",
        "bell\x07",
    ]:
        assert support.repr_str(text.encode(), buffer, 256).decode() == repr(text), text


def test_instant_tolerance_is_the_python_ones(support):
    from fmus.slave_support import instant_tolerance

    support.instant_tolerance.restype = ctypes.c_double
    support.instant_tolerance.argtypes = [ctypes.c_double] * 3
    for T, a, b in [(1e-3, 0.0, 1e-3), (1e-3, 86400.0, 86400.001), (1e-4, -3600.0, 1e7), (0.5, 1e300, 0.0)]:
        assert support.instant_tolerance(T, a, b) == instant_tolerance(T, a, b), (T, a, b)


def test_an_unknown_value_reference_or_type_is_an_error(plants):
    from fmpy import extract
    from fmpy.fmi1 import FMICallException

    description = read_model_description(str(plants["native"]))
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(plants["native"])),
                    modelIdentifier="TrackPlant", instanceName="plant")  # fmt: skip
    fmu.instantiate()
    for call in (
        lambda: fmu.getReal([999]),
        lambda: fmu.getInteger([0]),
        lambda: fmu.setBoolean([1], [True]),
    ):
        with pytest.raises(FMICallException):
            call()
    assert fmu.getReal([0]) == [0.028 * 0.1129848290276167], "the start value of inertia, exactly"
    fmu.freeInstance()


@pytest.fixture(scope="module")
def all_native(tmp_path_factory) -> dict[tuple[str, int], Path]:
    folder = tmp_path_factory.mktemp("all_native")
    return {(model, version): build_native_fmu(model, folder / str(version), version)
            for model in MODELS for version in (2, 3)}  # fmt: skip


def test_all_eight_native_fmus_validate_and_need_no_python(all_native):
    nm = shutil.which("nm")
    for (model, version), path in all_native.items():
        assert validate_fmu(str(path)) == [], (model, version)
        with zipfile.ZipFile(path) as archive:
            folder = "linux64" if version == 2 else "x86_64-linux"
            binary = archive.read(f"binaries/{folder}/{model}.so")
        if nm:
            (path.parent / f"{model}.so").write_bytes(binary)
            listing = subprocess.run([nm, "-D", "--undefined-only", str(path.parent / f"{model}.so")],
                                     capture_output=True, text=True, check=True)  # fmt: skip
            assert not [s for s in listing.stdout.split() if s.lstrip("_").startswith("Py")], (model, version)


def test_fmpy_simulates_each_native_fmi2_fmu_with_its_defaults(all_native):
    for (model, version), path in all_native.items():
        if version == 2:
            result = simulate_fmu(str(path))
            assert len(result) >= 1000 and result["time"][-1] == 2.0, model


def test_fmpy_simulates_each_native_fmi3_fmu_with_its_defaults(all_native, tmp_path):
    paths = [str(path) for (model, version), path in all_native.items() if version == 3]
    script = (
        "import json, os, sys\nfrom fmpy import simulate_fmu\n"
        "rows = [len(simulate_fmu(p)) for p in sys.argv[1:]]\n"
        f"json.dump(rows, open({str(tmp_path / 'rows.json')!r}, 'w'))\nsys.stdout.flush(); os._exit(0)\n"
    )
    process = subprocess.run(
        [sys.executable, "-c", script, *paths], capture_output=True, text=True, timeout=120
    )
    assert (tmp_path / "rows.json").exists(), process.stderr[-2000:]
    assert all(n >= 1000 for n in json.loads((tmp_path / "rows.json").read_text())), process.stdout


def test_without_a_c_compiler_a_native_build_is_refused_saying_why(tmp_path, monkeypatch):
    from orchestrator.errors import BuildError

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(
        BuildError, match=r"native FMUs need a C compiler: none found \(set CC, or install cc or gcc\)"
    ):
        build_native_fmu("TrackPlant", tmp_path, 2)
