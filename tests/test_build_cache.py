"""The build folder: one per user (not per working folder), keyed by the build identity, rebuilt
only when the sources change, and safe when two processes build at once."""

import os
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmus import MODELS, SOURCES
from orchestrator.builder import build
from orchestrator.cli import BUILD_DIR_VARIABLE, main


def test_the_default_build_folder_is_the_users_cache_whatever_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("ROBOTRACK_BUILD_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("XDG_CACHE_HOME")
    folders = set()
    for cwd in (tmp_path / "a", tmp_path / "b"):
        cwd.mkdir()
        monkeypatch.chdir(cwd)
        folders.add(build.default_build_dir())
    assert folders == {tmp_path / "home" / ".cache" / "robotrack" / "fmus"}
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert build.default_build_dir() == tmp_path / "xdg" / "robotrack" / "fmus"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # the XDG specification: ignored
    assert build.default_build_dir() == tmp_path / "home" / ".cache" / "robotrack" / "fmus"
    monkeypatch.setenv("ROBOTRACK_BUILD_DIR", str(tmp_path / "mine"))
    assert build.default_build_dir() == tmp_path / "mine"
    assert build.BUILD_DIR_VARIABLE == BUILD_DIR_VARIABLE == "ROBOTRACK_BUILD_DIR"


def test_a_model_is_kept_under_its_build_identity_and_built_only_when_its_sources_change(tmp_path):
    built = []
    paths = build.ensure_built(tmp_path, ["TrackPlant"], on_build=lambda name, path: built.append(name))
    assert built == ["TrackPlant"]
    expected = tmp_path / build.module_name(SOURCES["TrackPlant"]) / "TrackPlant.fmu"
    assert paths == {"TrackPlant": expected}
    stamp = expected.stat().st_mtime_ns
    assert build.ensure_built(tmp_path, ["TrackPlant"], on_build=lambda n, p: built.append(n)) == paths
    assert built == ["TrackPlant"], "found, not built again"
    assert expected.stat().st_mtime_ns == stamp
    assert validate_fmu(str(expected)) == []


def test_old_versions_are_removed_only_when_unused_for_a_month(tmp_path):
    stem = build.module_name(SOURCES["TrackPlant"]).rpartition("_")[0]
    old, recent = tmp_path / f"{stem}_000000000000", tmp_path / f"{stem}_111111111111"
    other = tmp_path / f"{build.module_name(MODELS['CompliantTrackPlant']).rpartition('_')[0]}_222222222222"
    for folder in (old, recent, other):
        folder.mkdir()
        (folder / "TrackPlant.fmu").write_bytes(b"an older build")
    month = time.time() - (build.PRUNE_AFTER_DAYS + 1) * 86400.0
    for folder in (old, other):
        os.utime(folder, (month, month))
    build.ensure_built(tmp_path, ["TrackPlant"])
    assert not old.exists(), "unused for more than PRUNE_AFTER_DAYS: removed"
    assert recent.exists(), "used recently: kept"
    assert other.exists(), "another model's version: not this build's to remove"


CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from orchestrator.builder import build

    folder, go = Path(sys.argv[1]), Path(sys.argv[2])
    original = build.build_fmu

    def slow_build(source, out_dir):
        time.sleep(1.0)  # widen the window in which the other process could build too
        return original(source, out_dir)

    build.build_fmu = slow_build
    while not go.exists():
        time.sleep(0.005)
    built = []
    paths = build.ensure_built(folder, ["ServoChain"], on_build=lambda name, path: built.append(name))
    print("built" if built else "found", paths["ServoChain"])
    """
)


def test_two_processes_that_build_at_once_build_once_and_both_get_a_complete_fmu(tmp_path):
    folder, go = tmp_path / "fmus", tmp_path / "go"
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    command = [sys.executable, str(script), str(folder), str(go)]
    children = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    time.sleep(2.0)  # both are started and waiting (importing orchestrator takes about a second)
    go.write_text("")
    outputs = [child.communicate(timeout=120)[0].split() for child in children]
    assert [child.returncode for child in children] == [0, 0]
    assert sorted(what for what, _ in outputs) == ["built", "found"], outputs
    assert len({path for _, path in outputs}) == 1, outputs
    fmu = Path(outputs[0][1])
    assert validate_fmu(str(fmu)) == []
    assert zipfile.ZipFile(fmu).testzip() is None
    leftovers = [p.name for p in fmu.parent.iterdir() if p.name != "ServoChain.fmu"]
    assert leftovers == [], "no partial file left"


def test_a_run_from_a_second_folder_does_not_build_again(tmp_path, capsys, monkeypatch):
    """What a user sees: the first run builds into the user cache, a run from another working
    folder finds the FMUs there (and builds no build/ folder of its own)."""
    monkeypatch.delenv("ROBOTRACK_BUILD_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cache = tmp_path / "cache" / "robotrack" / "fmus"
    argv = ["run", "--set", "trajectory.distance=0.05", "--stop-time", "0.3"]
    outputs = []
    for name in ("first", "second"):
        (tmp_path / name).mkdir()
        monkeypatch.chdir(tmp_path / name)
        assert main(argv) == 0
        outputs.append(capsys.readouterr().out.splitlines()[0])
        assert sorted(p.name for p in (tmp_path / name).iterdir()) == ["results"]
    assert outputs[0] == (
        f"FMUs: built ServoChain, TrackPlant, TrajectoryGenerator in {cache} "
        "(their sources changed, or first use)"
    )
    assert outputs[1] == f"FMUs: ServoChain, TrackPlant, TrajectoryGenerator up to date in {cache}"


def test_build_dir_on_the_command_line_holds_for_the_command_only(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = os.environ["ROBOTRACK_BUILD_DIR"]
    argv = ["--set", "trajectory.distance=0.05", "--stop-time", "0.3"]
    assert main(["--build-dir", "global", "run", *argv]) == 0
    assert main(["run", "--build-dir", "after", *argv]) == 0
    out = capsys.readouterr().out
    assert f"FMUs: built ServoChain, TrackPlant, TrajectoryGenerator in {tmp_path / 'global'}" in out
    assert f"FMUs: built ServoChain, TrackPlant, TrajectoryGenerator in {tmp_path / 'after'}" in out
    assert os.environ["ROBOTRACK_BUILD_DIR"] == before
    found = sorted(p.parent.parent.name for p in tmp_path.glob("*/*/*.fmu"))
    np.testing.assert_array_equal(found, ["after"] * 3 + ["global"] * 3)


def test_build_command_makes_the_build_folder_current_or_writes_plain_files(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROBOTRACK_BUILD_DIR", str(tmp_path / "cache"))
    assert main(["build"]) == 0
    first = capsys.readouterr().out
    assert first.startswith("built: TrackPlant, ServoChain, TrajectoryGenerator, CompliantTrackPlant; ")
    assert main(["build"]) == 0
    assert capsys.readouterr().out.startswith("built: none (all up to date); the build folder: ")
    assert main(["build", "--out", str(tmp_path / "plain")]) == 0
    assert sorted(p.name for p in (tmp_path / "plain").iterdir()) == sorted(f"{n}.fmu" for n in MODELS)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_stored_fmu_is_the_plain_build_byte_for_byte(tmp_path, fmu_paths, name):
    plain = build.build_fmu(MODELS[name], tmp_path)
    assert plain.read_bytes() == fmu_paths[name].read_bytes()
    assert fmu_paths[name] == build.stored_fmu(fmu_paths[name].parent.parent, name)
