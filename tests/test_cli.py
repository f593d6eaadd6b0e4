"""The robotrack command line, run as a user runs it (in-process, through its main())."""

import doctest
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy.util import read_csv

import orchestrator.engine.master
from orchestrator.cli import main
from orchestrator.system.description import parse_value


def test_default_comparison_prints_the_three_cases_on_both_plants_and_writes_csv_and_plot(
    build_dir, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    assert main(["run"]) == 0
    out = capsys.readouterr().out
    for heading in (
        "original: KD 0.96 s, no smoother",
        "new PID (KD x2): KD 1.92 s, no smoother",
        "smoother 0.05 s: KD 0.96 s, acceleration smoother tau 0.05 s",
    ):
        assert f"\n{heading}\n" in out, heading
    assert out.count("  commanded motion time   ") == 3
    for measured in (
        "rigid track, encoder: ",
        "compliant plant, encoder: ",
        "compliant plant, end-effector: ",
    ):
        assert out.count(f"\n  {measured}") == 3, measured
    # every residual vibration is taken apart: its band, then the approach and the rest
    assert out.count("      band ") == 9 and out.count("      approach ") == 9
    # the paper's Table III, track 1, beside the end-effector (the paper's figures: orchestrator.system.track)
    for paper in ("laser: 1.35 mm)", "laser: 1.02 mm)", "laser: 0.71 mm)"):
        assert paper in out
    names = [f"comparison_{plant}_{case}.csv" for case in ("original", "new_pid", "smoother")
             for plant in ("rigid", "compliant")]  # fmt: skip
    for name in names:
        rows = read_csv(tmp_path / "results" / name)
        assert rows.dtype.names[0] == "time" and "plant.position" in rows.dtype.names
        np.testing.assert_array_equal(rows["time"], np.arange(2501) * 1e-3)
        assert ("plant.end_effector_position" in rows.dtype.names) == ("compliant" in name), name
        assert f"  results/{name}  (new)" in out
    assert "7 file(s) written: 7 new, 0 replaced" in out
    assert (tmp_path / "results" / "comparison.png").stat().st_size > 10_000
    assert not list((tmp_path / "results").glob("*.part"))


def test_a_second_run_says_which_files_it_replaced_and_out_dir_puts_them_elsewhere(
    build_dir, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    argv = ["run", "--set", "trajectory.distance=0.05", "--stop-time", "0.6"]
    assert main([*argv, "--plot", "a.png"]) == 0
    first = capsys.readouterr().out
    assert "2 file(s) written: 2 new, 0 replaced\n  results/run.csv  (new)\n  a.png  (new)" in first
    assert main([*argv, "--plot", "a.png"]) == 0
    second = capsys.readouterr().out
    assert "2 file(s) written: 0 new, 2 replaced (the previous results are gone)" in second
    assert "  results/run.csv  (replaced)\n  a.png  (replaced)" in second
    assert main([*argv, "--out-dir", "elsewhere"]) == 0
    assert "  elsewhere/run.csv  (new)" in capsys.readouterr().out
    assert read_csv(tmp_path / "elsewhere" / "run.csv")["time"][-1] == 0.6


def test_out_dir_and_build_dir_that_are_files_are_refused_before_any_work(
    build_dir, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("")
    assert main(["run", "--out-dir", "file"]) == 2
    assert "--out-dir 'file' is a file; it must be a folder (created if missing)" in capsys.readouterr().err
    assert main(["run", "--build-dir", "file"]) == 2
    assert "--build-dir 'file' is a file; it must be a folder (created if missing)" in capsys.readouterr().err
    assert not (tmp_path / "results").exists()


def test_run_with_set_writes_one_csv_at_full_precision(build_dir, tmp_path, capsys):
    output = tmp_path / "kd.csv"
    code = main(["run", "--set", "servo.kd=1.92", "--stop-time", "1.5", "--output-file", str(output),
                 "--plot", str(tmp_path / "kd.png")])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "default system: 1500 steps of 0.001 s (gauss-seidel, order servo -> plant -> trajectory)" in out
    assert "residual vibration" in out
    rows = read_csv(output)
    assert len(rows) == 1501
    text = output.read_text().splitlines()
    assert text[0].startswith('"time","trajectory.position"')
    # full precision: values read back are the doubles that were written
    assert float(text[-1].split(",")[1]) == rows["trajectory.position"][-1]
    assert (tmp_path / "kd.png").exists()


def test_run_scenario_file(build_dir, tmp_path, capsys):
    scenario = tmp_path / "jacobi.toml"
    scenario.write_text('[experiment]\nstop_time = 0.2\nalgorithm = "jacobi"\n')
    assert main(["run", str(scenario), "--output-file", str(tmp_path / "j.csv")]) == 0
    assert "jacobi: 200 steps of 0.001 s (jacobi" in capsys.readouterr().out


def test_each_scenario_writes_results_named_after_it_and_never_overwrites_another(
    build_dir, tmp_path, monkeypatch, capsys
):
    """Issue 33, item 1: results/<scenario>.csv and .png; a second run of one says it replaced them."""
    monkeypatch.chdir(tmp_path)
    for name, kd in (("first", 0.96), ("second", 1.92)):
        scenario = f"[experiment]\nstop_time = 1.2\n[components.servo.parameters]\nkd = {kd}\n"
        (tmp_path / f"{name}.toml").write_text(scenario)
    assert main(["run", "first.toml"]) == 0
    first = capsys.readouterr().out
    written = "2 file(s) written: 2 new, 0 replaced\n  results/first.csv  (new)\n  results/first.png  (new)"
    assert written in first, first
    assert main(["run", "second.toml"]) == 0
    assert "  results/second.csv  (new)\n  results/second.png  (new)" in capsys.readouterr().out
    first_rows, second_rows = (
        read_csv(tmp_path / "results/first.csv"),
        read_csv(tmp_path / "results/second.csv"),
    )
    assert first_rows["servo.torque"].tobytes() != second_rows["servo.torque"].tobytes(), (
        "two runs, two files"
    )
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == [
        "first.csv", "first.png", "second.csv", "second.png"
    ]  # fmt: skip
    assert main(["run", "first.toml"]) == 0
    again = capsys.readouterr().out
    assert "2 file(s) written: 0 new, 2 replaced (the previous results are gone)" in again
    assert "  results/first.csv  (replaced)\n  results/first.png  (replaced)" in again
    (tmp_path / "results" / "first.png").unlink()
    (tmp_path / "results" / "first.png").mkdir()  # a folder where the figure goes: refused before any work
    assert main(["run", "first.toml"]) == 2
    assert "--out-dir 'results/first.png': is a folder; give a file name" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--set", "servo.kd"], "--set 'servo.kd': expected INSTANCE.PARAM=VALUE"),
        (["run", "--set", "servo.kq=1"], "component servo: parameter kq is not a parameter of ServoChain"),
        (["run", "--set", "servo.kp=1", "--step-size", "0"], "experiment step_size = 0.0 s must be > 0"),
        (["run", "no_such.toml"], "scenario file no_such.toml does not exist"),
    ],
)
def test_bad_input_is_a_clear_error_and_exit_code_2(build_dir, tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "results").exists(), "nothing may be written for refused input"


def test_a_step_larger_than_the_sample_time_runs_with_one_warning_line(build_dir, tmp_path, capsys):
    output = tmp_path / "h2.csv"
    argv = ["run", "--set", "servo.kd=0.96", "--step-size", "0.002", "--stop-time", "0.2"]
    assert main([*argv, "--output-file", str(output)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "robotrack: warning: component servo: communication step 0.002 s > its sample_time = 0.001 s: its "
        "inputs are held over 2 samples, so the loop's feedback is sampled every communication step (use a "
        "step of sample_time / n for the sampled-data loop)"
    ]
    rows = read_csv(output)
    np.testing.assert_array_equal(rows["time"], np.arange(101) * 2e-3)
    assert rows["plant.position"][-1] > 0.01, "the track moves"


def test_simulation_failure_is_exit_code_1_and_keeps_nothing_half_written(build_dir, tmp_path, capsys):
    output = tmp_path / "bad.csv"
    assert main(["run", "--set", "plant.inertia=-1", "--output-file", str(output)]) == 1
    err = capsys.readouterr().err
    assert "plant: fmi2ExitInitializationMode at t = 0.0 s returned Fatal" in err
    assert "parameter inertia = -1.0 is out of range" in err
    assert not output.exists()


def test_a_refused_parameter_shows_our_line_and_the_fmus_message_only(build_dir, tmp_path, capsys):
    """pythonfmu's report of the slave's exception (its call and "unknown error") is not shown."""
    argv = [
        "run",
        "--set",
        "plant.inertia=-1",
        "--stop-time",
        "0.1",
        "--output-file",
        str(tmp_path / "x.csv"),
    ]
    assert main(argv) == 1
    assert capsys.readouterr().err == (
        "robotrack run: simulation failed: plant: fmi2ExitInitializationMode at t = 0.0 s returned Fatal: "
        "the FMU did not return OK\n"
        "  plant logged: [Error] plant: parameter inertia = -1.0 is out of range: it must be > 0.0\n"
    )


def test_build_command_fmi3(tmp_path, capsys):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert main(["build", "--fmi-version", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for name in ("TrackPlant", "ServoChain", "TrajectoryGenerator"):
        path = tmp_path / f"{name}.fmu"
        assert str(path) in out
        assert read_model_description(str(path)).fmiVersion == "3.0"
        assert validate_fmu(str(path)) == []


def test_build_refuses_an_out_that_is_a_file(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("")
    assert main(["build", "--out", str(target)]) == 2
    assert "is a file; it must be a folder" in capsys.readouterr().err


def test_build_command(tmp_path, capsys):
    assert main(["build", "--out", str(tmp_path)]) == 0
    for name in ("TrackPlant", "ServoChain", "TrajectoryGenerator"):
        assert (tmp_path / f"{name}.fmu").exists()
    assert "CompliantTrackPlant" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("text", "value"), [("3", 3), ("1.92", 1.92), ("true", True), ("textbook", "textbook")]
)
def test_parse_value(text, value):
    assert parse_value(text) == value and type(parse_value(text)) is type(value)


def test_the_api_example_in_the_docs_runs(build_dir):
    failures, tried = doctest.testmod(orchestrator.engine.master, raise_on_error=False)
    assert tried >= 3 and failures == 0


SCENARIOS = __import__("pathlib").Path(__file__).resolve().parent.parent / "scenarios"


@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.toml")))
def test_shipped_scenarios_load_and_validate(build_dir, name, tmp_path):
    from orchestrator import load_scenario
    from orchestrator.builder.catalogue import resolve_fmus
    from orchestrator.system.description import model_info, validate

    path = SCENARIOS / name
    if name == "fmi3_plant.toml":  # names ../fmi3/TrackPlant.fmu, which robotrack build writes
        from orchestrator.builder.build3 import build_fmi3

        (tmp_path / "scenarios").mkdir()
        path = Path(shutil.copy(path, tmp_path / "scenarios"))
        build_fmi3("TrackPlant", tmp_path / "fmi3")
    system, experiment = load_scenario(path)
    paths = resolve_fmus(system)
    validate(system, experiment, {n: model_info(p) for n, p in paths.items()})


def test_swapping_the_plant_for_the_compliant_one_shows_the_end_effector(build_dir, tmp_path, capsys):
    from orchestrator import load_scenario, simulate

    system, experiment = load_scenario(SCENARIOS / "compliant_original.toml")
    result = simulate(system, experiment)
    assert "plant.end_effector_position" in result.columns
    done = result.time >= 1.0  # after the move: the arm still swings about the platform
    arm = result["plant.end_effector_position"][done] - result["plant.load_position"][done]
    assert np.ptp(arm) > 0.0
    assert (
        main(["run", str(SCENARIOS / "compliant_smoother.toml"), "--output-file", str(tmp_path / "c.csv")])
        == 0
    )
    assert "compliant_smoother: 2500 steps" in capsys.readouterr().out


CHANGE = r"[+-]\d+\.\d %"
MISSING = r"n/a \(record ends inside the window\)"
ORIGINAL_MISSING = r"n/a \(the original's record ends inside the window\)"


@pytest.mark.parametrize(
    ("stop_time", "expected"),
    [
        # the smoother completes at 1.19 s: its 1 s window ends after 1.95 s, the others' before
        ("1.95", [("new PID (KD x2)", CHANGE, CHANGE), ("smoother 0.05 s", MISSING, CHANGE)]),
        # no case records its whole window, the original (the reference) neither
        ("1.5", [("new PID (KD x2)", MISSING, CHANGE), ("smoother 0.05 s", MISSING, CHANGE)]),
    ],
)
def test_the_comparison_summary_labels_every_line_when_a_metric_is_missing(
    build_dir, tmp_path, monkeypatch, capsys, stop_time, expected
):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--stop-time", stop_time]) == 0
    out = capsys.readouterr().out
    summary = out.split("and the commanded motion time:\n")[1].split("\n\n")[0].splitlines()
    np.testing.assert_array_equal(len(summary), 2 * len(expected), err_msg=out)
    for i, (label, vibration, time) in enumerate(expected):
        end_effector = vibration if vibration != CHANGE or stop_time != "1.5" else ORIGINAL_MISSING
        rigid = rf"  {re.escape(label)} +residual vibration {vibration}, commanded motion time {time}"
        rigid += r" \(rigid track\)"
        compliant = (
            rf" +end-effector {end_effector} \(compliant plant; paper, Table III, track 1: -\d+\.\d %\)"
        )
        for line, pattern in zip(summary[2 * i : 2 * i + 2], (rigid, compliant), strict=True):
            assert re.fullmatch(pattern, line), (pattern, line)


def _commands(parser):
    """Every sub-command's parser, by name."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield name, sub
                for inner, subsub in _commands(sub):
                    yield f"{name} {inner}", subsub


def test_every_help_text_reads_as_written():
    """No doubled %% (argparse formats help strings, not descriptions), no %(...) left over."""
    from orchestrator.cli import build_parser

    parser = build_parser()
    texts = {"robotrack": parser.format_help()}
    texts |= {f"robotrack {name}": sub.format_help() for name, sub in _commands(parser)}
    assert len(texts) > 10, sorted(texts)
    for name, text in texts.items():
        assert "%%" not in text and "%(" not in text, f"{name} --help: {text}"
    assert "the paper's 3.45 %), or" in " ".join(texts["robotrack optimize"].split())


def test_a_reader_that_stops_early_ends_the_command_quietly_with_the_sigpipe_status(build_dir, tmp_path):
    """``robotrack run | head -1``: the run stops when its reader goes away, as Unix tools do,
    with no traceback and no error line, and the shell's status for SIGPIPE (141)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, ROBOTRACK_BUILD_DIR=str(build_dir))
    process = subprocess.Popen(
        [sys.executable, "-c", "from orchestrator.cli import console; console()", "run", "--out-dir",
         str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert process.stdout.readline().startswith(b"robot track, 17.5 in move")
    process.stdout.close()  # the reader goes away before the summary is printed
    with process.stderr:
        stderr = process.stderr.read().decode()
    assert process.wait(timeout=120) == 141, stderr
    assert "Traceback" not in stderr and "error" not in stderr, stderr


# --- the temporary folder after a command ----------------------------------------------------------

QUICK_CYCLE = """\
[components.trajectory.parameters]
shaper = "none"

[cycle]
completion_rule = "in_position"
moves = [{ target = 0.03, dwell = 0.02 }, { target = 0.0, dwell = 0.02 }]
"""
QUICK_SWEEP = """\
[sweep]
scenario = "cycle.toml"

[experiment]
stop_time = "auto"

[metrics]
window = 0.2

[factors."trajectory.smoother_time_constant"]
values = [0.0, 0.02]
"""
#: robotrack reproduce on a configuration shorter than the tests' QUICK (one motion, no cycle):
#: the same code, which keeps the simulators of its experiments
QUICK_REPRODUCE = """\
import dataclasses
from orchestrator.paper import experiments, report
quick = experiments.QUICK
report.FULL = dataclasses.replace(
    quick, motions=quick.motions[:1], repeat_distances=quick.repeat_distances[:1],
    breakaway_spacing=quick.track_length, tolerances=(1,), locus_points=20, compliant=False, cycle=None,
)
"""


#: every command that keeps simulators (orchestrator.engine.simulators.run_kept), with quick options, and
#: what its child process runs before the command
KEEPING = {
    "record": ("record --move 0.05:0.2:0.1 --out log.csv", ""),
    "sweep of a cycle": ("sweep sweep.toml --workers 0 --out sweep.csv", ""),
    "optimize on a cycle": (
        "optimize --scenario cycle.toml --quick --uncertainty 0 --refinements 0 --workers 0 --out optimize",
        "",
    ),
    "reproduce": ("reproduce --out report --optimizer off", QUICK_REPRODUCE),
}


@pytest.mark.parametrize(
    ("argv", "prelude"), [(a.split(), p) for a, p in KEEPING.values()], ids=list(KEEPING)
)
def test_a_command_that_keeps_simulators_leaves_no_extracted_fmu_in_the_temporary_folder(
    build_dir, tmp_path, argv, prelude
):
    """The console script leaves with os._exit (past pythonfmu's exit-time crash), which skips the
    atexit hook of orchestrator.engine.simulators: the kept simulators are closed before it. Each command
    runs as a user runs it, in a child process, with TMPDIR an empty folder of its own."""
    import os
    import subprocess
    import sys

    (tmp_path / "cycle.toml").write_text(QUICK_CYCLE)
    (tmp_path / "sweep.toml").write_text(QUICK_SWEEP)
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    env = dict(os.environ, ROBOTRACK_BUILD_DIR=str(build_dir), TMPDIR=str(temporary), MPLBACKEND="Agg")
    script = prelude + "from orchestrator.cli import console\nconsole()\n"
    done = subprocess.run([sys.executable, "-c", script, *argv], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert sorted(p.name for p in temporary.iterdir()) == [], f"left in TMPDIR by robotrack {argv[0]}"


def test_the_extracted_fmus_of_a_simulator_left_open_are_deleted_before_the_hard_exit(build_dir):
    """A simulator that no one closed (a tool's, an API user's) has its folders deleted by the
    console script's release all the same."""
    from orchestrator import Experiment, Simulator, default_system
    from orchestrator.cli import _release

    simulator = Simulator(default_system(), Experiment(stop_time=0.01))
    try:
        folders = [Path(folder) for folder in simulator._extracted.values()]
        assert len(folders) == 3 and all((folder / "modelDescription.xml").is_file() for folder in folders)
        _release()
        assert [folder for folder in folders if folder.exists()] == []
    finally:
        simulator.close()
