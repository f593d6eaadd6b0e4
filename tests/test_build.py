"""The built FMUs: validation, units, model structure, capability flags, reproducible builds."""

import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from fmus import SOURCES
from orchestrator.builder.build import BuildError, build_fmu, ensure_built, is_current, module_name

THREE = ("TrackPlant", "ServoChain", "TrajectoryGenerator")


@pytest.mark.parametrize("name", THREE)
def test_fmpy_validation_reports_nothing(fmu_paths, name):
    problems = validate_fmu(str(fmu_paths[name]))
    assert problems == [], f"{name}: {problems}"


@pytest.mark.parametrize("name", THREE)
def test_every_real_has_a_defined_si_unit_and_every_variable_a_description(fmu_paths, name):
    md = read_model_description(str(fmu_paths[name]))
    units = {u.name: u for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, f"{name}.{v.name} has no description"
        if v.type == "Real":
            assert v.unit in units, f"{name}.{v.name}: unit {v.unit!r} not in UnitDefinitions"


def test_units_of_the_ports_are_the_spec_ones(fmu_paths):
    expected = {
        "TrackPlant": {"torque": "N.m", "theta": "rad", "omega": "rad/s", "position": "m", "velocity": "m/s"},
        "ServoChain": {
            "position_command": "m",
            "theta": "rad",
            "torque": "N.m",
            "voltage": "V",
            "current": "A",
        },
        "TrajectoryGenerator": {"position": "m", "velocity": "m/s", "acceleration": "m/s2"},
    }
    for name, ports in expected.items():
        md = read_model_description(str(fmu_paths[name]))
        got = {v.name: v.unit for v in md.modelVariables if v.name in ports}
        assert got == ports, name


def test_display_units_carry_the_paper_units(fmu_paths):
    md = read_model_description(str(fmu_paths["TrackPlant"]))
    units = {u.name: {d.name: d.factor for d in u.displayUnits} for u in md.unitDefinitions}
    # 1 lb.in = 0.1129848290276167 N.m (SPEC section 2): 1 N.m = 8.8507457913 lb.in
    np.testing.assert_allclose(units["N.m"]["lb.in"], 1 / 0.1129848290276167, rtol=1e-15)
    np.testing.assert_allclose(units["m"]["in"], 1 / 0.0254, rtol=1e-15)
    np.testing.assert_allclose(units["m"]["mil"], 1 / 25.4e-6, rtol=1e-15)
    torque = next(v for v in md.modelVariables if v.name == "torque")
    assert torque.displayUnit == "lb.in"


def _dependencies(md):
    outputs = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    initial = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    return outputs, initial


def test_model_structure_lists_the_real_dependencies(fmu_paths):
    plant_outputs, plant_initial = _dependencies(read_model_description(str(fmu_paths["TrackPlant"])))
    # the plant's outputs depend on its state only, not on the torque at the same instant
    assert plant_outputs == {"theta": [], "omega": [], "position": [], "velocity": []}
    assert plant_initial["position"] == ["lead", "theta_start"]
    # the servo samples its inputs inside doStep only: setting an input at a communication point
    # changes no output (FMI 2.0 defines Outputs' dependencies "for Communication Points")
    servo_outputs, servo_initial = _dependencies(read_model_description(str(fmu_paths["ServoChain"])))
    assert servo_outputs == dict.fromkeys(
        ("torque", "encoder_counts", "dac_counts", "voltage", "current", "error_counts", "measured_position"),
        [],
    )
    assert servo_initial["torque"] == []
    trajectory_outputs, trajectory_initial = _dependencies(
        read_model_description(str(fmu_paths["TrajectoryGenerator"]))
    )
    assert trajectory_outputs["position"] == []
    # the first sample depends on the whole move, the sample time and the shaping
    move = {"max_velocity", "max_acceleration", "max_jerk", "sample_time", "smoother_time_constant",
            "move_start", "distance", "start_position"}  # fmt: skip
    for name in ("position", "velocity", "acceleration", "done"):
        assert move <= set(trajectory_initial[name]), name


def test_an_output_read_in_initialization_mode_follows_the_parameters(fmu_paths):
    """An importer that reads the initial outputs before leaving initialization mode gets the
    values the parameters imply (InitialUnknowns), not the start values."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = fmu_paths["TrajectoryGenerator"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="trajectory")  # fmt: skip
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["start_position"], vr["move_start"]], [0.1, -0.05])
        position, velocity = fmu.getReal([vr["position"], vr["velocity"]])
        # 50 ms into the paper's move, smoothed: under way, beyond the start
        assert position > 0.1 and velocity > 0.0, (position, velocity)
        fmu.exitInitializationMode()
        assert fmu.getReal([vr["position"], vr["velocity"]]) == [position, velocity]
        fmu.terminate()
    finally:
        fmu.freeInstance()


@pytest.mark.parametrize("name", THREE)
def test_capability_flags(fmu_paths, name):
    cs = read_model_description(str(fmu_paths[name])).coSimulation
    assert cs.needsExecutionTool is False
    assert cs.canGetAndSetFMUstate is True
    assert cs.canSerializeFMUstate is True
    assert cs.canHandleVariableCommunicationStepSize is True


@pytest.mark.parametrize("name", THREE)
def test_default_experiment(fmu_paths, name):
    experiment = read_model_description(str(fmu_paths[name])).defaultExperiment
    times = tuple(float(x) for x in (experiment.startTime, experiment.stopTime, experiment.stepSize))
    assert times == (0.0, 2.0, 1e-3)


def test_rebuilding_unchanged_sources_is_byte_identical(tmp_path):
    first = build_fmu(SOURCES["TrackPlant"], tmp_path / "a").read_bytes()
    second = build_fmu(SOURCES["TrackPlant"], tmp_path / "b").read_bytes()
    assert first == second


def test_guid_and_module_name_follow_the_content(tmp_path):
    source = tmp_path / "track_plant.py"
    text = SOURCES["TrackPlant"].read_text()
    source.write_text(text)
    original = build_fmu(source, tmp_path / "a")
    source.write_text(text.replace("DEFAULT_FRICTION = 0.66 * LB_IN", "DEFAULT_FRICTION = 0.50 * LB_IN"))
    changed = build_fmu(source, tmp_path / "b")
    guids = [read_model_description(str(p)).guid for p in (original, changed)]
    assert guids[0] != guids[1]
    modules = [zipfile.ZipFile(p).read("resources/slavemodule.txt").decode() for p in (original, changed)]
    assert modules[0] != modules[1]
    assert modules[1] == module_name(source)
    assert modules[1].startswith("robotrack_track_plant_")


def test_the_build_leaves_no_module_behind(tmp_path):
    build_fmu(SOURCES["ServoChain"], tmp_path)
    name = module_name(SOURCES["ServoChain"])
    assert name not in sys.modules
    assert not any("robotrack_build_" in entry for entry in sys.path)


@pytest.mark.fmu
def test_a_new_instance_leaves_no_class_behind(build_dir):
    """pythonfmu 0.7.0 runs the text of an FMU's slave module again for every instance it creates
    and never frees what that defines (three slave classes per one-shot run, measured); the slave
    module is one import (orchestrator.builder.build.slave_modules): one-shot runs leave no class behind,
    and the module outlives pythonfmu's extra release of its namespace (the second run failed)."""
    import gc

    from orchestrator import Experiment, default_system, simulate

    def classes() -> int:
        gc.collect()
        return sum(isinstance(o, type) for o in gc.get_objects())

    experiment = Experiment(stop_time=0.005)
    for _ in range(2):
        simulate(default_system(), experiment, build_dir=build_dir)
    before = classes()
    for _ in range(5):
        simulate(default_system(), experiment, build_dir=build_dir)
    assert classes() == before, "classes left behind by five one-shot runs"


def test_zip_entries_are_sorted_with_a_fixed_timestamp(fmu_paths):
    with zipfile.ZipFile(fmu_paths["ServoChain"]) as archive:
        infos = archive.infolist()
    names = [i.filename for i in infos]
    assert names == sorted(names)
    assert {i.date_time for i in infos} == {(1980, 1, 1, 0, 0, 0)}
    assert "binaries/linux64/ServoChain.so" in names


def test_ensure_built_rebuilds_only_what_is_stale(tmp_path):
    paths = ensure_built(tmp_path, ["TrackPlant"])
    stamp = paths["TrackPlant"].stat().st_mtime_ns
    assert ensure_built(tmp_path, ["TrackPlant"])["TrackPlant"].stat().st_mtime_ns == stamp
    assert is_current(paths["TrackPlant"], SOURCES["TrackPlant"])
    assert not is_current(paths["TrackPlant"], SOURCES["ServoChain"])
    paths["TrackPlant"].write_bytes(b"not a zip")
    assert not is_current(paths["TrackPlant"], SOURCES["TrackPlant"])
    rebuilt = ensure_built(tmp_path, ["TrackPlant"])["TrackPlant"]
    assert validate_fmu(str(rebuilt)) == []


def test_build_refuses_unknown_model_and_missing_source(tmp_path):
    with pytest.raises(BuildError, match="unknown model 'Robot'; known: TrackPlant"):
        ensure_built(tmp_path, ["Robot"])
    with pytest.raises(BuildError, match="does not exist"):
        build_fmu(Path(tmp_path / "nothing.py"), tmp_path)


def test_build_refuses_a_real_without_unit(tmp_path):
    source = tmp_path / "no_unit.py"
    text = SOURCES["TrackPlant"].read_text().replace('"omega_start": ("rad/s", None),', "")
    source.write_text(text)
    with pytest.raises(BuildError, match="TrackPlant.omega_start is a Real without a unit"):
        build_fmu(source, tmp_path / "out")


@pytest.mark.parametrize("name", THREE)
def test_start_values_in_the_model_description_are_the_slaves_defaults_exactly(fmu_paths, name):
    from orchestrator.builder.build import slave_class

    defaults = slave_class(SOURCES[name])(instance_name="defaults")
    for v in read_model_description(str(fmu_paths[name])).modelVariables:
        if v.type == "Real" and v.start is not None:
            assert float(v.start) == getattr(defaults, v.name), f"{name}.{v.name}"


def test_atomic_writes_never_touch_the_process_umask(tmp_path, monkeypatch):
    # os.umask() can only be read by setting it: a write on one thread would race with file
    # creation on another. The writers use the value read once, at import.
    import os

    from orchestrator.files import write_csv

    def forbidden(mask):
        raise AssertionError("os.umask called while writing")

    monkeypatch.setattr(os, "umask", forbidden)
    rows = np.zeros(3, dtype=[("time", np.float64)])
    path = write_csv(tmp_path / "a.csv", rows)
    monkeypatch.undo()
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask


def test_a_zip_that_fails_mid_write_leaves_nothing_behind(tmp_path, monkeypatch):
    """write_zip (the FMI 2.0 and FMI 3.0 builds, the SSP and container exports) writes to a
    temporary name and renames it: a failure keeps the old file and leaves no part file."""
    import zipfile

    from orchestrator.builder.build import write_zip

    target = write_zip({"a.txt": b"old"}, tmp_path / "x.zip")
    calls = []

    def failing(self, info, data):
        calls.append(info)
        if len(calls) == 2:
            raise OSError("disk full")
        return original(self, info, data)

    original = zipfile.ZipFile.writestr
    monkeypatch.setattr(zipfile.ZipFile, "writestr", failing)
    with pytest.raises(OSError, match="disk full"):
        write_zip({"a.txt": b"new", "b.txt": b"new"}, target)
    assert [p.name for p in tmp_path.iterdir()] == ["x.zip"]
    assert zipfile.ZipFile(target).read("a.txt") == b"old"
