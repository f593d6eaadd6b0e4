"""The closed loop on the native FMUs: the pythonfmu FMUs' rows, bit for bit, wherever a user picks them.

``simulate(..., native=True)``, ``Simulator(..., native=True)``, ``robotrack run --native``,
``robotrack build --native`` and ``robotrack export ssp|osp|container --native`` take the built-in
models' C twins (orchestrator.builder.native). Every recorded value of every row equals the run on
the pythonfmu FMUs: the default comparison, the compliant plant, the wafer cycle, Jacobi,
multi-rate, steps T/10, T/3, T, 2T and 5T; third-party hosts run the native FMUs in
tests/test_conformance.py.
"""

from __future__ import annotations

import csv
import dataclasses
import warnings
import zipfile

import numpy as np
import pytest

from fmus import MODELS
from orchestrator import Component, Experiment, ScenarioError, Simulator, default_system, simulate
from orchestrator.builder.loader import NATIVE, binary_kind
from orchestrator.cli import main
from orchestrator.system.scenario import load_scenario

T = 1e-3


def _same(a, b, what: str) -> None:
    assert a.rows.dtype == b.rows.dtype, what
    for column in a.rows.dtype.names:
        np.testing.assert_array_equal(a[column], b[column], err_msg=f"{what}: {column}")


def _multirate():
    system = default_system()
    for name in ("servo", "trajectory"):
        c = system.component(name)
        system = system.with_component(Component(name, c.fmu, c.parameters, "auto"))
    return system


CASES = {
    "default, h = T": (default_system(), Experiment(stop_time=2.0)),
    "KD x2, h = T/10, Jacobi": (default_system().with_parameters({"servo.kd": 1.92}),
                                Experiment(stop_time=1.0, step_size=T / 10, algorithm="jacobi")),
    "h = T/3": (default_system(), Experiment(stop_time=1.0, step_size=T / 3)),
    "h = 2T": (default_system(), Experiment(stop_time=2.0, step_size=2 * T)),
    "h = 5T, Jacobi": (default_system(), Experiment(stop_time=2.0, step_size=5 * T, algorithm="jacobi")),
    "compliant plant, smoother": (
        default_system().with_component(Component("plant", "CompliantTrackPlant"))
        .with_parameters({"trajectory.smoother_time_constant": 0.05}), Experiment(stop_time=2.0)),
    "multi-rate at T/10, output every T": (_multirate(),
                                           Experiment(stop_time=0.5, step_size=T / 10, output_interval=T)),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES))
def test_the_loop_on_the_native_fmus_is_the_pythonfmu_loop_bit_for_bit(case):
    system, experiment = CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the step warnings of h > T
        _same(simulate(system, experiment, native=True), simulate(system, experiment), case)


def test_the_wafer_cycle_on_the_native_fmus_is_the_pythonfmu_one(build_dir):
    system, experiment = load_scenario("scenarios/wafer_cycle.toml")
    _same(simulate(system, experiment, native=True), simulate(system, experiment), "wafer cycle")


def test_a_native_simulator_runs_again_with_other_parameters_bit_for_bit():
    experiment = Experiment(stop_time=0.5)
    with (
        Simulator(default_system(), experiment, native=True) as native,
        Simulator(default_system(), experiment) as ours,
    ):
        for kd in (0.96, 1.92, 5.0, 0.96):
            _same(native.run({"servo.kd": kd}), ours.run({"servo.kd": kd}), f"kd = {kd}")
    assert native.native and not ours.native


def test_native_must_be_a_bool():
    with pytest.raises(ScenarioError, match=r"native = 'yes': allowed: True, False"):
        simulate(default_system(), Experiment(stop_time=0.01), native="yes")


def test_robotrack_run_native_writes_the_same_files_byte_for_byte(tmp_path, capsys):
    assert main(["run", "--out-dir", str(tmp_path / "python")]) == 0
    ours = capsys.readouterr().out
    assert main(["run", "--native", "--out-dir", str(tmp_path / "native")]) == 0
    native = capsys.readouterr().out
    csvs = sorted(p.name for p in (tmp_path / "python").glob("*.csv"))
    assert len(csvs) == 6
    for name in csvs:
        assert (tmp_path / "native" / name).read_bytes() == (tmp_path / "python" / name).read_bytes(), name
    assert "FMUs (native): " in native

    def summary(text):
        return [line for line in text.splitlines() if not line.startswith(("FMUs", "  " + str(tmp_path)))]

    assert summary(native) == summary(ours)


@pytest.mark.parametrize("version", ["2", "3"])
def test_robotrack_build_native_writes_native_fmus(tmp_path, capsys, version):
    assert main(["build", "--native", "--fmi-version", version, "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    for model in MODELS:
        path = tmp_path / f"{model}.fmu"
        assert binary_kind(path) == NATIVE
        with zipfile.ZipFile(path) as archive:
            assert f'fmiVersion="{version}.0"' in archive.read("modelDescription.xml").decode()
        assert any(line.startswith(model) and line.endswith("native C (no Python needed)") for line in lines)


def test_the_exports_pack_the_native_fmus(tmp_path, capsys):
    assert main(["export", "ssp", str(tmp_path / "t.ssp"), "--native"]) == 0
    assert "FMI 2.0 FMUs (native C)" in capsys.readouterr().out
    with zipfile.ZipFile(tmp_path / "t.ssp") as archive:
        fmus = [name for name in archive.namelist() if name.endswith(".fmu")]
        for name in fmus:
            archive.extract(name, tmp_path / "ssp")
    assert len(fmus) == 3 and all(binary_kind(tmp_path / "ssp" / name) == NATIVE for name in fmus)
    assert main(["export", "osp", str(tmp_path / "osp"), "--native"]) == 0
    assert "3 FMUs (native C)" in capsys.readouterr().out
    assert all(binary_kind(path) == NATIVE for path in (tmp_path / "osp").glob("*.fmu"))


def test_a_sweep_on_the_native_fmus_is_the_pythonfmu_sweep(tmp_path, capsys):
    spec = "scenarios/sweeps/sweep_tau.toml"
    tables = {}
    for kind, extra in (("python", []), ("native", ["--native"])):
        assert main(["sweep", spec, "--workers", "0", "--out", str(tmp_path / f"{kind}.csv"), *extra]) == 0
        with open(tmp_path / f"{kind}.csv", newline="") as file:
            tables[kind] = list(csv.reader(file))
    capsys.readouterr()
    header = tables["python"][0]
    kept = [i for i, name in enumerate(header) if "wall_time" not in name and "worker" not in name]
    for python, native in zip(tables["python"], tables["native"], strict=True):
        assert [python[i] for i in kept] == [native[i] for i in kept]
    assert len(tables["native"]) == 43 and len(kept) < len(header)


def test_the_tuning_pages_evaluator_on_the_native_fmus_gives_the_same_evaluation():
    from orchestrator.tune.model import Evaluator, Settings

    evaluations = []
    for native in (False, True):
        evaluator = Evaluator(native)
        try:
            evaluations.append(evaluator.evaluate(Settings()))
        finally:
            evaluator.close()
    python, native = evaluations
    _same(native.result, python.result, "the tuning page's run")
    assert native.metrics == python.metrics and native.vibration == python.vibration


@pytest.mark.slow  # two quick reproductions: about a minute
def test_the_papers_report_on_the_native_fmus_has_the_same_numbers():
    from orchestrator.paper.experiments import QUICK, reproduce

    python, native = reproduce(QUICK), reproduce(QUICK, native=True)
    for field in ("runs", "repeat_runs", "breakaway", "constant_speed", "commands", "cycle_runs"):
        np.testing.assert_equal(_plain(getattr(native, field)), _plain(getattr(python, field)), err_msg=field)


def _plain(value):
    """A report's data as plain values to compare: a result as its rows' bytes, arrays as bytes."""
    if hasattr(value, "rows") and hasattr(value, "columns"):
        return value.rows.tobytes()
    if isinstance(value, np.ndarray):
        return (str(value.dtype), value.tobytes())
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
