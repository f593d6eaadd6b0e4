"""robotrack's master on FMI 3.0 FMUs (orchestrator.builder.build3's twins), alone and mixed with FMI 2.0.

The FMI 3.0 FMUs (PythonFMU3) can abort a process at exit (SPEC section 6), so every run that
loads them is in a child process that leaves with ``os._exit``: the ``robotrack`` command itself,
or ``tests/hosts/fmi3_master.py``. This process builds them (which imports their Python classes,
not their binaries), reads their model descriptions, and computes the FMI 2.0 references.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from fmus import MODELS
from orchestrator import Component, Connection, Experiment, ScenarioError, Simulator, default_system, simulate
from orchestrator.builder.build3 import ensure_built as ensure_built3
from orchestrator.cli import main
from orchestrator.system.description import model_info, validate

HOST = Path(__file__).parent / "hosts" / "fmi3_master.py"
_spec = importlib.util.spec_from_file_location("fmi3_master_host", HOST)
host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(host)


@pytest.fixture(scope="module")
def twins(build_dir) -> dict[str, Path]:
    """The FMI 3.0 FMUs of every model, in the session's build folder."""
    return ensure_built3(build_dir)


def child(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ))  # fmt: skip


def _equal(result: np.ndarray, reference: np.ndarray, what: str) -> None:
    assert result.dtype.names == reference.dtype.names, what
    for column in reference.dtype.names:
        np.testing.assert_array_equal(result[column], reference[column], err_msg=f"{what}: {column}")


def test_every_fmi3_twin_validates_with_no_finding_and_says_it_saves_its_state(twins):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert set(twins) == set(MODELS)
    for model, path in twins.items():
        assert validate_fmu(str(path)) == [], f"{model} (FMI 3.0)"
        description = read_model_description(str(path))
        assert description.fmiVersion == "3.0", model
        assert description.coSimulation.canGetAndSetFMUstate, model
        assert description.coSimulation.canSerializeFMUstate, model


def test_every_fmi3_twin_has_the_fmi2_fmus_default_experiment_and_description(twins, fmu_paths):
    """PythonFMU3 writes neither for values set in the slave's __init__ (the facade's): the build
    adds them, so that ``fmpy simulate`` of the FMI 3.0 TrajectoryGenerator with its defaults runs
    the whole 2 s move, as the FMI 2.0 one does, not the 1 s of fmpy's fallback."""
    from fmpy import read_model_description, simulate_fmu

    for model, path in twins.items():
        three, two = read_model_description(str(path)), read_model_description(str(fmu_paths[model]))
        assert three.description == two.description and three.description, model
        for field in ("startTime", "stopTime", "stepSize"):
            assert getattr(three.defaultExperiment, field) == getattr(two.defaultExperiment, field), model
    assert read_model_description(str(twins["TrajectoryGenerator"])).defaultExperiment.stopTime == "2.0"
    del simulate_fmu  # run in a child below: PythonFMU3 FMUs may abort a process at exit
    script = (
        "import os, sys; from fmpy import simulate_fmu; "
        f"r = simulate_fmu({str(twins['TrajectoryGenerator'])!r}); "
        "print(len(r), r['time'][-1], r['done'][-1]); sys.stdout.flush(); os._exit(0)"
    )
    process = child("-c", script)
    rows, last, done = process.stdout.split()
    assert int(rows) >= 1000 and float(last) == 2.0 and done == "True", process.stdout + process.stderr


def test_an_fmi3_fmu_without_the_loader_refuses_a_start_time_it_cannot_know(tmp_path):
    """PythonFMU3's plain binary (no C compiler at build time) drops the start time: the first step
    at 0.5 s is refused, saying so, where it would have sampled on a grid from 0 (134 counts off)."""
    plain = tmp_path / "plain"
    environment = dict(os.environ, CC="false")
    process = subprocess.run(
        [sys.executable, "-c",
         f"from orchestrator.builder.build3 import build_all; build_all({str(plain)!r})"],
        capture_output=True, text=True, timeout=300, env=environment,
    )  # fmt: skip
    assert process.returncode == 0, process.stderr
    output = tmp_path / "plain.json"
    process = subprocess.run([sys.executable, str(HOST), "plain-start", str(output)], capture_output=True,
                             text=True, timeout=300, env=dict(os.environ, PLAIN_FMI3=str(plain)))  # fmt: skip
    assert output.exists(), f"no result (exit code {process.returncode}):\n{process.stderr}"
    found = json.loads(output.read_text())
    assert found["outcome"] == "refused" and found["call"] == "fmi3DoStep" and found["time"] == 0.5, found
    assert (
        "the first doStep starts at t = 0.5 s, not at the start time the FMU was initialized with, 0.0 s. "
        "An FMU with PythonFMU3's plain binary (built without a C compiler)" in found["text"]
    ), found["text"]
    assert found["from 0"] == 101, "from t = 0 the same FMUs run"


def test_the_fmi3_twins_are_kept_in_the_build_folder_and_rebuilt_only_when_stale(twins, build_dir):
    assert all(path.parent.parent == build_dir and path.parent.name.startswith("robotrack3_")
               for path in twins.values()), twins  # fmt: skip
    built = []
    again = ensure_built3(build_dir, on_build=lambda name, path: built.append(name))
    assert again == twins and built == []


def test_the_default_comparison_on_fmi3_is_the_fmi2_one_bit_for_bit(twins, tmp_path, capsys):
    """``robotrack run --fmi-version 3`` in a child process (the console script, which exits hard)
    against ``robotrack run`` on the FMI 2.0 FMUs: the same six CSV files byte for byte (floats
    written shortest-exact, so every value bit for bit) and the same summary."""
    assert main(["run", "--out-dir", str(tmp_path / "fmi2")]) == 0
    two = capsys.readouterr().out
    process = child(
        "-m", "orchestrator.cli", "run", "--fmi-version", "3", "--out-dir", str(tmp_path / "fmi3")
    )
    assert process.returncode == 0, process.stderr  # the console script's hard exit: never an abort
    csvs = sorted(p.name for p in (tmp_path / "fmi2").glob("*.csv"))
    assert len(csvs) == 6, csvs
    for name in csvs:
        assert (tmp_path / "fmi3" / name).read_bytes() == (tmp_path / "fmi2" / name).read_bytes(), name

    def summary(text):  # the lines about the runs, not about the FMUs' files and folders
        return [line for line in text.splitlines() if not line.startswith(("FMUs", "  " + str(tmp_path)))]

    assert summary(process.stdout) == summary(two)
    assert "FMUs (FMI 3.0):" in process.stdout


def test_a_scenario_may_name_an_fmi3_fmu_file_and_mix_it_with_fmi2(twins, tmp_path, capsys):
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(
        f'[experiment]\nstop_time = 1.5\n\n[components.plant]\nfmu = "{twins["TrackPlant"]}"\n'
    )
    plain = tmp_path / "plain.toml"
    plain.write_text("[experiment]\nstop_time = 1.5\n")
    assert main(["run", str(plain), "--output-file", str(tmp_path / "fmi2.csv")]) == 0
    process = child(
        "-m", "orchestrator.cli", "run", str(scenario), "--output-file", str(tmp_path / "mixed.csv")
    )
    assert process.returncode == 0, process.stderr
    assert (tmp_path / "mixed.csv").read_bytes() == (tmp_path / "fmi2.csv").read_bytes()


def test_fmi3_and_mixed_systems_run_like_fmi2_bit_for_bit(twins, tmp_path):
    """Mixed systems both ways, Jacobi, multi-rate with an output interval, a step over the sample
    time, one simulator's runs (reset between them): each the same rows as on FMI 2.0 FMUs."""
    output = tmp_path / "runs.npz"
    process = child(str(HOST), "runs", str(output))
    assert output.exists(), f"no result (exit code {process.returncode}):\n{process.stderr}"
    rows = np.load(output)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the step warnings of "a step of 2T"
        for name, (system, experiment, _, parameter_sets) in host.cases(False).items():
            if parameter_sets is None:
                _equal(rows[name], simulate(system, experiment).rows, name)
                continue
            with Simulator(system, experiment) as simulator:
                for i, parameters in enumerate(parameter_sets):
                    _equal(rows[f"{name}:{i}"], simulator.run(parameters).rows, f"{name}, run {i}")
    assert set(rows) == {f"{n}:{i}" if s else n for n, (_, _, _, s) in host.cases(False).items()
                         for i in range(len(s or [None]))}  # fmt: skip


def test_a_refusal_of_an_fmi3_fmu_is_a_simulation_error_with_its_message(twins, tmp_path):
    output = tmp_path / "errors.json"
    process = child(str(HOST), "errors", str(output))
    assert output.exists(), f"no result (exit code {process.returncode}):\n{process.stderr}"
    found = json.loads(output.read_text())
    alone = found["alone"]
    assert (alone["component"], alone["call"], alone["time"], alone["status"]) == (
        "plant", "fmi3ExitInitializationMode", 0.0, "Fatal")  # fmt: skip
    assert "parameter inertia = -1.0 is out of range: it must be > 0.0" in alone["text"]
    assert found["in a simulator"]["call"] == "fmi3ExitInitializationMode"
    assert found["runs after the failure equal a fresh run"] is True


def test_a_refused_fmi3_run_ends_with_the_command_s_own_exit_status(twins, tmp_path):
    """The refused instance is never freed (FMI 3.0 forbids any call after Fatal) and stays loaded
    until the process ends: the console script still exits with its status, 1, and the message."""
    process = child("-m", "orchestrator.cli", "run", "--fmi-version", "3", "--set", "plant.inertia=-1",
                    "--stop-time", "0.1", "--output-file", str(tmp_path / "run.csv"))  # fmt: skip
    assert process.returncode == 1, process.stderr
    assert "parameter inertia = -1.0 is out of range: it must be > 0.0" in process.stderr


def test_fmi3_fmu_state_restores_a_bit_identical_continuation(twins, tmp_path):
    """Get/set and serialise/deserialise, each model: the core's whole state is saved (the facade
    replaces PythonFMU3's registered-variables-only state; docs/third-party.md has what that gave)."""
    output = tmp_path / "state.json"
    process = child(str(HOST), "state", str(output))
    assert output.exists(), f"no result (exit code {process.returncode}):\n{process.stderr}"
    found = json.loads(output.read_text())
    assert set(found) == {f"{m}, {way}" for m in MODELS for way in ("in memory", "serialized")}
    for case, outcome in found.items():
        assert outcome["steps"] == 150 and outcome["differing"] == 0, (case, outcome)


def test_connections_across_fmi_versions_are_checked_by_type_and_unit(twins, fmu_paths):
    """FMI 3.0's Float64, Int32 and Boolean are checked as FMI 2.0's Real, Integer and Boolean,
    and units across the versions, before anything runs (only model descriptions are read)."""
    system = default_system().with_component(Component("plant", twins["TrackPlant"]))
    models = {c.name: model_info(twins[c.fmu] if c.name == "plant" else fmu_paths[c.fmu])
              for c in default_system().components}  # fmt: skip
    validate(system, Experiment(), models)  # the default connections hold across versions
    for source, target, message in (
        ("plant.position", "servo.theta", "unit mismatch, plant.position is in m but servo.theta is in rad"),
        ("trajectory.done", "plant.torque", "type mismatch, Boolean -> Real"),
    ):
        connections = [c for c in system.connections if c.target != target]
        wrong = system.__class__(system.components, (*connections, Connection(source, target)))
        with pytest.raises(ScenarioError, match=message):
            validate(wrong, Experiment(), models)


def test_a_bad_fmi_version_is_refused_naming_it():
    with pytest.raises(ScenarioError, match=r"fmi_version = 4: .* allowed: 2, 3"):
        simulate(default_system(), Experiment(stop_time=0.01), fmi_version=4)
