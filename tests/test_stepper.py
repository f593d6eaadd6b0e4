"""The macro-step loop in C (orchestrator.engine.stepper, orchestrator/engine/_steps.c) gives what the Python
loop gives, to the bit: rows, streamed files, errors and the rows they keep, progress; and it is
the loop that runs where it is built."""

import ctypes
import hashlib
import shutil
import sysconfig
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchestrator import Component, Experiment, SimulationError, Simulator, default_system, simulate
from orchestrator.builder.build import build_fmu
from orchestrator.engine import rows as rows_module
from orchestrator.engine import stepper
from orchestrator.engine.exchange import copy_value

T = 1e-3
SHORT = {"distance": 0.05, "max_velocity": 0.5, "max_acceleration": 2.5, "max_jerk": 500.0}
EXPERIMENT = Experiment(stop_time=0.3, step_size=T)


def _compiler() -> bool:
    compiler = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(compiler) is not None


def _loops(monkeypatch, run):
    """What ``run()`` gives with the C loop, then with the Python loop (and which loop ran)."""
    outcomes = []
    for enabled in (True, False):
        monkeypatch.setattr(stepper, "ENABLED", enabled)
        outcomes.append(run())
    return outcomes


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return build_fmu(Path(__file__).parent / "slaves" / "faulty_slave.py", tmp_path_factory.mktemp("faulty"))


def test_the_c_loop_is_built_and_runs_the_built_in_system(build_dir):
    if stepper._steps is None and not _compiler():
        pytest.skip("orchestrator.engine._steps is not built: no C compiler here (the Python loop runs)")
    assert stepper._steps is not None, (
        "orchestrator/engine/_steps.c was not built by pip install, with a C compiler here"
    )
    assert stepper.available()
    with Simulator(default_system(**SHORT), EXPERIMENT) as simulator:
        simulator.run()
        assert simulator._loop == "C"
        simulator.run(experiment=replace(EXPERIMENT, output_interval=0.01))
        assert simulator._loop == "C"


def test_both_loops_give_the_same_bits_on_the_fmi3_twins(build_dir, monkeypatch):
    """FMI 3.0's calls (fmi3Get/Set<Type> with nValues, fmi3DoStep with its four pointers)."""

    def run():
        with Simulator(default_system(**SHORT), EXPERIMENT, fmi_version=3) as simulator:
            return simulator.run().rows, simulator._loop

    (c, c_loop), (python, python_loop) = _loops(monkeypatch, run)
    assert (c_loop, python_loop) == ("C" if stepper._steps is not None else "Python", "Python")
    assert c.tobytes() == python.tobytes() and len(c) == 301


@pytest.mark.parametrize(
    "experiment, output",
    [
        (EXPERIMENT, None),
        (replace(EXPERIMENT, algorithm="jacobi"), None),
        (replace(EXPERIMENT, output_interval=0.007), None),
        (
            replace(EXPERIMENT, start_time=0.25, stop_time=0.55, output_interval=0.003),
            ["plant.theta", "servo.torque"],
        ),
        (
            replace(EXPERIMENT, step_size=T / 4, algorithm="jacobi"),
            ["trajectory.done", "servo.encoder_counts"],
        ),
        (replace(EXPERIMENT, step_size=3 * T), None),
    ],
    ids=[
        "gauss-seidel",
        "jacobi",
        "every 7",
        "from 0.25 s, two columns",
        "h = T/4, Boolean and Integer",
        "h = 3T",
    ],
)
@pytest.mark.filterwarnings("ignore::orchestrator.system.description.StepSizeWarning")  # h = 3T, said
def test_both_loops_give_the_same_bits(build_dir, monkeypatch, experiment, output):
    system = default_system(**SHORT)

    def run():
        with Simulator(system, experiment, output=output) as simulator:
            return simulator.run().rows, simulator._loop

    (c, c_loop), (python, python_loop) = _loops(monkeypatch, run)
    assert python_loop == "Python" and c_loop == ("C" if stepper._steps is not None else "Python")
    assert c.dtype == python.dtype and len(c) == len(python) > 10
    assert c.tobytes() == python.tobytes()


def test_both_loops_stream_the_same_bytes_in_chunks(build_dir, monkeypatch, tmp_path):
    monkeypatch.setattr(rows_module, "CSV_CHUNK_ROWS", 7)  # pieces end on every chunk's end
    system = default_system(**SHORT)
    files = []
    for every in (None, 0.003):
        experiment = replace(EXPERIMENT, output_interval=every)

        def run(experiment=experiment):
            path = tmp_path / f"{len(files)}.csv"
            files.append(path)
            return simulate(system, experiment, csv=path).csv.read_bytes()

        c, python = _loops(monkeypatch, run)
        assert c == python and c.count(b"\n") > 50


def test_both_loops_fail_alike_and_keep_the_same_rows(build_dir, monkeypatch, faulty):
    system = default_system(**SHORT).with_component(Component("faulty", faulty, {"fail_time": 0.05}))
    for parameters, every in (({}, None), ({}, 0.004), ({"faulty.fail_time": 0.1, "faulty.mode": 1}, None)):

        def run(parameters=parameters, every=every):
            with Simulator(system, replace(EXPERIMENT, output_interval=every)) as simulator:
                with pytest.raises(SimulationError) as raised:
                    simulator.run(parameters)
                error = raised.value
                return (error.component, error.status, error.time, str(error)), error.result.rows

        (c_error, c_rows), (python_error, python_rows) = _loops(monkeypatch, run)
        assert c_error == python_error, parameters
        assert c_rows.tobytes() == python_rows.tobytes() and len(c_rows) > 10


def test_both_loops_report_progress_alike(build_dir, monkeypatch):
    system = default_system(**SHORT)
    experiment = replace(EXPERIMENT, stop_time=2.5)

    def run():
        calls = []
        rows = simulate(system, experiment, progress=lambda done, total: calls.append((done, total))).rows
        return calls, rows

    (c_calls, c_rows), (python_calls, python_rows) = _loops(monkeypatch, run)
    assert c_calls == python_calls == [(1000, 2500), (2000, 2500)]
    assert c_rows.tobytes() == python_rows.tobytes()


def test_calls_into_a_library_that_releases_the_gil_give_the_same_bits(build_dir, monkeypatch):
    """A compiled FMU is called releasing the GIL (ctypes.CDLL); pythonfmu takes it back in each
    call, so its FMUs can be called that way too: the C loop's other branch, on real FMUs."""
    if stepper._steps is None:
        pytest.skip("orchestrator.engine._steps is not built")
    system = default_system(**SHORT)
    with Simulator(system, EXPERIMENT) as simulator:
        held = simulator.run().rows
        for instance in simulator._instances.values():
            instance.raw = ctypes.CDLL(instance.raw._name, handle=instance.raw._handle)
        released = simulator.run().rows
        assert simulator._loop == "C"
        assert not any(entry.keep_gil for table in simulator._tables for entry in table.table)
    assert released.tobytes() == held.tobytes()


def test_a_plan_the_c_loop_does_not_know_runs_in_python():
    if not stepper.available():
        pytest.skip("orchestrator.engine._steps is not built")
    reals, integers = (ctypes.c_double * 2)(), (ctypes.c_int * 2)()
    assert stepper.compile_calls([(copy_value, (reals, 0, reals, 1))]) is not None
    assert stepper.compile_calls([(copy_value, (reals, 0, integers, 1))]) is None  # a conversion
    assert stepper.compile_calls([(lambda: 0, ())]) is None
    assert stepper.compile_calls([(copy_value, (reals, 0, reals, 1)), (print, ("x",))]) is None
    step = ctypes.CDLL(None).memcmp  # never called: a C function under an FMI name, for the checks
    step.__name__ = "fmi2DoStep"
    size, flag = ctypes.c_double(1e-3), ctypes.c_int(1)
    assert stepper.compile_calls([(step, (ctypes.c_void_p(), ctypes.c_double(), size, flag))]) is not None
    assert stepper.compile_calls([(step, (ctypes.c_void_p(), 0.0, size, flag))]) is None  # by value
    assert stepper.compile_calls([(step, (ctypes.c_void_p(), ctypes.c_double(), size))]) is None
    step.__name__ = "fmi2GetReal"
    assert stepper.compile_calls([(step, (ctypes.c_void_p(), reals, ctypes.c_size_t(2), reals))]) is not None
    assert stepper.compile_calls([(step, (ctypes.c_void_p(), reals, 2, reals))]) is None
    step.__name__ = "fmi2GetRealOutputDerivatives"
    assert stepper.compile_calls([(step, (ctypes.c_void_p(), reals, ctypes.c_size_t(2), reals))]) is None
    table = stepper.compile_calls([(copy_value, (reals, 0, reals, 1))])
    reals[1] = 2.5
    now = ctypes.c_double()
    assert table.run(now, 0.25, 0.125, 3, 5) is None
    assert (reals[0], now.value, table.reached) == (2.5, 0.25 + 4 * 0.125, 5)
    np.testing.assert_array_equal(list(reals), [2.5, 2.5])


SOURCE = Path(stepper.__file__).with_name("_steps.c")


def test_the_extension_carries_the_digest_of_the_source_it_was_built_from():
    """setup.py compiles the SHA-256 of _steps.c into the extension; stepper compares it with the
    file's: no number to keep in step by hand."""
    if stepper._steps is None:
        pytest.skip("orchestrator.engine._steps is not built")
    assert stepper._steps.SOURCE_DIGEST == hashlib.sha256(SOURCE.read_bytes()).hexdigest()
    assert stepper.SOURCE == SOURCE and stepper.available()


def test_an_extension_of_another_version_is_not_used_and_says_so(monkeypatch, tmp_path):
    """An editable install keeps the built extension when _steps.c changes: it must not be run."""
    if stepper._steps is None:
        pytest.skip("orchestrator.engine._steps is not built")
    edited = tmp_path / "_steps.c"
    edited.write_bytes(SOURCE.read_bytes() + b"/* an edit, not compiled yet */\n")
    monkeypatch.setattr(stepper, "SOURCE", edited)
    monkeypatch.setattr(stepper, "_said", False)
    with pytest.warns(stepper.StaleExtensionWarning, match=r"another version .*pip install -e \."):
        assert not stepper.available()
    assert not stepper.available()  # said once
    assert stepper.compile_calls([]) is None


def test_an_extension_without_its_source_beside_it_is_the_one_it_was_installed_with(monkeypatch, tmp_path):
    """A plain install may leave out _steps.c: nothing to compare, the extension built with it runs."""
    if stepper._steps is None:
        pytest.skip("orchestrator.engine._steps is not built")
    monkeypatch.setattr(stepper, "SOURCE", tmp_path / "_steps.c")
    assert stepper.available()
    import types

    unknown = types.SimpleNamespace(__file__="_steps.so", ENTRY_SIZE=ctypes.sizeof(stepper.Entry) + 8)
    monkeypatch.setattr(stepper, "_steps", unknown)  # an entry of another layout is never run
    monkeypatch.setattr(stepper, "_said", False)
    with pytest.warns(stepper.StaleExtensionWarning):
        assert not stepper.available()
