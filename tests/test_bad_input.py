"""Bad input to every command, as a new user types it: refused with one clear line, never a traceback.

Each case runs the real command line (``orchestrator.cli.main``, in-process: the parser, the
checks, the scenario reader, the FMUs' model descriptions; the few cases that get as far as an
FMU run it) in a folder that holds the fixture files below, and checks the exit status (2:
refused before any work, 1: failed during it), the message (``robotrack COMMAND: error: ...``,
one line, with the fragment that names the thing and what is allowed) and that nothing was
written. A few run through the installed ``robotrack`` in a child process, as a shell runs it.

``UNWRITABLE`` is a folder that this process cannot write in: a folder without write permission,
or, for a user who may write anywhere (root), ``/sys``, where no one may create a file.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from orchestrator.cli import main

SPEC = "scenarios/sweeps/sweep_tau.toml"  # the shipped sweep, from the project's root
ROOT = Path(__file__).resolve().parent.parent

#: name -> content of the fixture files (bytes: written as they are)
FILES = {
    "afile": "not a folder\n",
    "garbage.toml": bytes(range(128, 256)) * 3,
    "empty.csv": "",
    "nul.csv": "time,torque,theta\n0,\x00,1\n",
    "huge_cell.csv": "time,torque,theta\n" + "1" * 200_000 + ",0,0\n",
    "words.csv": "time,torque,theta\n0,0,0\n0.004,abc,0\n",
    "log.csv": "time,torque,theta\n0,0,0\n",
    "step0.toml": "[experiment]\nstep_size = 0\n",
    "abc.toml": '[experiment]\nstop_time = "abc"\n',
    "broken.toml": "[experiment\nstop_time = 1\n",
    "top.toml": "foo = 1\n",
    "key.toml": "[experiment]\nstop = 1\n",
    "order.toml": "[experiment]\norder = 5\n",
    "components.toml": "components = 5\n",
    "parameters.toml": "[components.plant]\nparameters = 5\n",
    "list_value.toml": "[components.servo.parameters]\nkd = [1, 2]\n",
    "connections.toml": "connections = 5\n",
    "endpoint.toml": "[[connections]]\nfrom = 1\nto = 2\n",
    "algorithm.toml": '[experiment]\nalgorithm = "rk4"\n',
    "fmu.toml": "[components.plant]\nfmu = 5\n",
    "new.toml": "[components.extra.parameters]\nk = 1\n",
    "interval_type.toml": '[experiment]\noutput_interval = "x"\n',
    "interval.toml": "[experiment]\noutput_interval = 0.0015\n",
    "extends.toml": 'extends = "other"\n',
    "multiple.toml": "[components.servo]\nstep_multiple = 0\n",
    "date.toml": "[experiment]\nstop_time = 1979-05-27\n",
    "direction.toml": '[[connections]]\nfrom = "servo.position_command"\nto = "plant.torque"\n',
    "overdamped.toml": "[components.servo.parameters]\nkd = 100.0\n",
    "unstable.toml": "[components.servo.parameters]\nkp = -1.0\n",
    "spec_design.toml": '[sweep]\ndesign = "sobol"\n[factors."servo.kd"]\nvalues = [1.0]\n',
    "spec_range.toml": '[factors."servo.kd"]\nmin = "a"\nmax = 2\n',
    "spec_unknown.toml": '[factors."servo.kq"]\nvalues = [1.0]\n',
    "spec_top.toml": "[sweeps]\n",
}

CASES = [
    # robotrack run: the experiment's numbers
    (["run", "--step-size", "0", "--set", "servo.kd=1"], 2, "experiment step_size = 0.0 s must be > 0"),
    (["run", "--stop-time", "nan", "--set", "servo.kd=1"], 2, "experiment stop_time = nan must be a finite"),
    (["run", "--stop-time", "inf"], 2, "experiment stop_time = inf must be a finite number"),
    (["run", "--stop-time", "-1", "--set", "servo.kd=1"], 2, "stop_time = -1.0 s must be > start_time"),
    (["run", "--stop-time", "abc"], 2, "argument --stop-time: invalid float value: 'abc'"),
    (["run", "--step-size", "0.0003", "--stop-time", "0.001", "--set", "servo.kd=1"], 2,
     "is not a whole number of steps of step_size"),
    (["run", "--step-size", "1e-300", "--stop-time", "1e300", "--set", "servo.kd=1"], 2,
     "(stop_time - start_time) / step_size = inf steps"),
    # the run's size: too big for the disk, too big to plot
    (["run", "--stop-time", "1e12", "--set", "servo.kd=1"], 2,
     "--stop-time 1e+12 s: 1e+15 rows, about 400 PB as CSV, more than the"),
    (["run", "--stop-time", "1e12"], 2, "--stop-time 1e+12 s: 6 runs of 1e+15 rows"),
    (["run", "--stop-time", "1500", "--set", "servo.kd=1", "--plot", "x.png"], 2,
     "more than the 1000000 a plot keeps in memory"),
    # scenario files
    (["run", "step0.toml"], 2, "experiment step_size = 0 s must be > 0"),
    (["run", "abc.toml"], 2, "experiment.stop_time = 'abc': expected a number of seconds"),
    (["run", "date.toml"], 2, "experiment.stop_time = datetime.date(1979, 5, 27): expected a number"),
    (["run", "garbage.toml"], 2, "garbage.toml is not a text file (UTF-8): byte 0x80 at offset 0"),
    (["run", "afile/"], 2, "scenario file afile"),
    (["run", "UNWRITABLE"], 2, "is a folder; expected a file"),
    (["run", "no_such.toml"], 2, "scenario file no_such.toml does not exist"),
    (["run", "broken.toml"], 2, "broken.toml is not valid TOML"),
    (["run", "top.toml"], 2, "unknown top-level key(s) ['foo']"),
    (["run", "key.toml"], 2, "experiment has unknown key(s) ['stop']"),
    (["run", "order.toml"], 2, "experiment.order = 5: expected a list of instance names"),
    (["run", "components.toml"], 2, "components = 5: expected a table of components"),
    (["run", "parameters.toml"], 2, "components.plant.parameters = 5: expected a table"),
    (["run", "list_value.toml"], 2, "parameters.kd = [1, 2]: expected a number, a boolean or a string"),
    (["run", "connections.toml"], 2, "connections = 5: expected [[connections]] tables"),
    (["run", "endpoint.toml"], 2, "connections[0].from = 1: expected 'instance.variable'"),
    (["run", "direction.toml"], 2, "servo.position_command is an input, the source must be an output"),
    (["run", "algorithm.toml"], 2, "experiment algorithm = 'rk4'; allowed: gauss-seidel, jacobi"),
    (["run", "fmu.toml"], 2, "components.plant.fmu = 5: expected a built-in model or a path"),
    (["run", "new.toml"], 2, "components.extra is new and needs an 'fmu'"),
    (["run", "interval_type.toml"], 2, "experiment.output_interval = 'x': expected a number"),
    (["run", "interval.toml"], 2, "output_interval = 0.0015 s must be a positive whole multiple"),
    (["run", "extends.toml"], 2, "extends = 'other'; allowed: 'default', 'none'"),
    (["run", "multiple.toml"], 2, "step_multiple = 0 must be a positive integer or 'auto'"),
    # --set
    (["run", "--set", "servo.kd"], 2, "--set 'servo.kd': expected INSTANCE.PARAM=VALUE"),
    (["run", "--set", "servo.kq=1"], 2, "parameter kq is not a parameter of ServoChain"),
    (["run", "--set", "servo.kd=abc"], 2, "parameter kd = 'abc': kd is a Real, got str"),
    (["run", "--set", "servo.kd=nan"], 2, "parameter kd = nan: must be a finite number"),
    (["run", "--set", "nobody.kd=1"], 2, "expected INSTANCE.PARAMETER with INSTANCE one of"),
    (["run", "--algorithm", "rk4"], 2, "argument --algorithm: invalid choice: 'rk4'"),
    # an FMU's refusal: a failure during the work (status 1), with the FMU's message
    (["run", "--set", "plant.inertia=-1", "--stop-time", "0.1", "--output-file", "x.csv"], 1,
     "plant: fmi2ExitInitializationMode at t = 0.0 s returned Fatal"),
    # output paths of run
    (["run", "--set", "servo.kd=1", "--output-file", "afile/x.csv"], 2, "afile is a file, so the folder"),
    (["run", "--set", "servo.kd=1", "--output-file", "UNWRITABLE"], 2, "is a folder; give a file name"),
    (["run", "--set", "servo.kd=1", "--output-file", "UNWRITABLE/x.csv"], 2, "cannot write in"),
    (["run", "--set", "servo.kd=1", "--plot", "afile/x.png"], 2, "--plot 'afile/x.png': afile is a file"),
    (["run", "--out-dir", "afile"], 2, "--out-dir 'afile' is a file; it must be a folder"),
    (["run", "--out-dir", "UNWRITABLE/results"], 2, "cannot write in"),
    (["run", "--build-dir", "afile"], 2, "--build-dir 'afile' is a file; it must be a folder"),
    # robotrack build
    (["build", "--out", "afile"], 2, "--out 'afile' is a file; it must be a folder"),
    (["build", "--out", "UNWRITABLE/fmus"], 2, "cannot write in"),
    (["build", "--fmi-version", "4"], 2, "argument --fmi-version: invalid choice: '4'"),
    # robotrack export
    (["export", "ssp", "afile/x.ssp"], 2, "OUT.ssp 'afile/x.ssp': afile is a file"),
    (["export", "ssp", "UNWRITABLE"], 2, "is a folder; give a file name"),
    (["export", "ssp", "UNWRITABLE/x.ssp"], 2, "cannot write in"),
    (["export", "ssp", "x.ssp", "--step-size", "0"], 2, "experiment step_size = 0.0 s must be > 0"),
    (["export", "ssp", "x.ssp", "garbage.toml"], 2, "is not a text file (UTF-8)"),
    (
        ["export", "ssp", "x.ssp", "--ssp-version", "2"],
        2,
        "ssp_version = 2 with native = False, fmi_version = 2: SSP 2.0 is for the native FMI 3.0 FMUs' "
        "sample clocks (robotrack export ssp --ssp-version 2 --native --fmi-version 3)",
    ),
    (["export", "osp", "afile"], 2, "DIR 'afile' is a file; it must be a folder"),
    (["export", "container", "x.fmu", "--step-size", "nan"], 2, "step_size = nan must be a finite number"),
    (["export", "crosscheck", "afile/cc"], 2, "afile is a file, so the folder cannot be created"),
    (["export", "crosscheck", "cc", "--stop-time", "-2"], 2, "stop_time = -2.0 s must be > start_time"),
    (["export", "fmi4", "x"], 2, "argument format: invalid choice: 'fmi4'"),
    # robotrack reproduce
    (["reproduce", "--out", "afile"], 2, "--out afile: is a file, not a folder"),
    (["reproduce", "--out", "UNWRITABLE/report"], 2, "cannot write in"),
    (["reproduce", "--optimizer", "fast"], 2, "argument --optimizer: invalid choice: 'fast'"),
    # robotrack sweep
    (["sweep", "garbage.toml"], 2, "sweep file garbage.toml is not a text file"),
    (["sweep", "no_such.toml"], 2, "sweep file no_such.toml does not exist"),
    (["sweep", "spec_design.toml"], 2, "sweep.design: 'sobol'; allowed: grid, random, lhs"),
    (["sweep", "spec_range.toml"], 2, "min: 'a' must be a finite number"),
    (["sweep", "spec_unknown.toml"], 2, "kq is not a parameter of ServoChain"),
    (["sweep", "spec_top.toml"], 2, "unknown top-level key(s) ['sweeps']"),
    (["sweep", SPEC, "--timeout", "0"], 2, "--timeout 0.0 must be a positive number of seconds"),
    (["sweep", SPEC, "--workers", "-1"], 2, "--workers -1 must be 0 (no Dask) or more"),
    (["sweep", SPEC, "--out", "afile/x.csv"], 2, "--out 'afile/x.csv': afile is a file"),
    (["sweep", SPEC, "--workers", "two"], 2, "argument --workers: invalid int value: 'two'"),
    # robotrack optimize
    (["optimize", "--max-vibration", "0"], 2, "--max-vibration 0.0 mm: must be > 0"),
    (["optimize", "--max-increase", "-5"], 2, "--max-increase -5.0 %: must be >= 0"),
    (["optimize", "--max-increase", "nan"], 2, "--max-increase nan %: must be a finite number"),
    (["optimize", "--uncertainty", "1"], 2, "--uncertainty 1.0 must be in [0, 1)"),
    (["optimize", "--refinements", "-1"], 2, "--refinements -1 must be 0 or more"),
    (["optimize", "--max-increase", "1", "--max-vibration", "1"], 2,
     "give --max-increase or --max-vibration, not both"),
    (["optimize", "--tolerance-counts", "0"], 2, "--tolerance-counts [0.0] must be positive"),
    (["optimize", "--out", "afile/x"], 2, "--out 'afile/x.csv': afile is a file"),
    (["optimize", "--scenario", "garbage.toml", "--workers", "0"], 2, "is not a text file (UTF-8)"),
    (["optimize", "--scenario", "unstable.toml", "--workers", "0"], 2,
     "the base system's closed loop is unstable (damping ratio -0.179"),
    (["optimize", "--scenario", "overdamped.toml", "--workers", "0"], 2,
     "the base system's closed loop: the closed loop has no underdamped pole pair"),
    # robotrack identify
    (["identify", "garbage.toml"], 2, "log garbage.toml cannot be read as text"),
    (["identify", "no_such.csv"], 2, "log no_such.csv does not exist"),
    (["identify", "empty.csv"], 2, "log empty.csv is empty; expected a header line"),
    (["identify", "nul.csv"], 2, "log nul.csv, line 2, column 'torque': '\\x00' is not a number"),
    (["identify", "huge_cell.csv"], 2, "log huge_cell.csv is not a CSV file: field larger than field limit"),
    (["identify", "words.csv"], 2, "log words.csv, line 3, column 'torque': 'abc' is not a number"),
    (["identify", "log.csv"], 2, "log log.csv is too short: 1 samples"),
    (["identify", "log.csv", "--plot", "afile/x.png"], 2, "--plot 'afile/x.png': afile is a file"),
    (["identify", "log.csv", "--plot", "fit.txt"], 2, "the figure's suffix must be one of .png, .pdf, .svg"),
    (["identify", "log.csv", "--output-file", "UNWRITABLE"], 2, "is a folder; give a file name"),
    (["identify", "log.csv", "--counts-per-rad", "0"], 2, "servo encoder_resolution = 0.0 must be > 0"),
    (["identify", "log.csv", "--initial", "a1=abc"], 2, "--initial 'a1=abc': 'abc' is not a number"),
    (["identify", "log.csv", "--fix", "q=1"], 2, "--fix 'q=1': expected NAME=VALUE with NAME one of"),
    (["identify", "log.csv", "--servo", "kp=x"], 2, "--servo 'kp=x'"),
    # robotrack record
    (["record", "--out", "afile/x.csv"], 2, "--out 'afile/x.csv': afile is a file"),
    (["record", "--out", "UNWRITABLE/log.csv"], 2, "cannot write in"),
    (["record", "--log-rate", "0"], 2, "--log-rate 0.0: must be a positive number of samples per second"),
    (["record", "--torque-noise", "nan"], 2, "torque_noise = nan is not a finite number"),
    (["record", "--torque-gain", "0"], 2, "torque_gain = 0.0 must be > 0"),
    (["record", "--move", "1:0"], 2, "move 1 max_velocity = 0.0 must be > 0.0"),
    (["record", "--move", "abc"], 2, "--move 'abc': expected DISTANCE:MAX_VELOCITY[:DWELL]"),
    (["record", "--set", "plant.damping"], 2, "--set 'plant.damping': expected plant.PARAM=VALUE"),
    # robotrack tune
    (["tune", "--port", "70000"], 2, "--port 70000: a TCP port is 1 to 65535"),
    (["tune", "--host", "nowhere"], 2, "--host 'nowhere': an IP address"),
    (["tune", "garbage.toml"], 2, "is not a text file (UTF-8)"),
    # no such command
    (["simulate"], 2, "argument command: invalid choice: 'simulate'"),
]  # fmt: skip


def _unwritable(base: Path) -> Path:
    """A folder this process cannot create a file in (see the module docstring), or skip."""
    folder = base / "read-only"
    folder.mkdir(exist_ok=True)
    folder.chmod(0o555)
    for candidate in (folder, Path("/sys")):
        try:
            handle, probe = tempfile.mkstemp(dir=candidate)
        except OSError:
            return candidate
        os.close(handle)
        os.unlink(probe)
    pytest.skip("no folder here refuses this process a new file")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> tuple[Path, Path]:
    """The fixture files, the shipped sweep, and the unwritable folder."""
    folder = tmp_path_factory.mktemp("bad_input")
    for name, content in FILES.items():
        target = folder / name
        target.write_bytes(content) if isinstance(content, bytes) else target.write_text(content)
    (folder / SPEC).parent.mkdir(parents=True)
    (folder / SPEC).write_text((ROOT / SPEC).read_text())
    yield folder, _unwritable(folder)
    (folder / "read-only").chmod(0o755)


def _argv(argv: list[str], unwritable: Path) -> list[str]:
    return [word.replace("UNWRITABLE", str(unwritable)) for word in argv]


def _listing(folder: Path) -> set[Path]:
    return {path for path in folder.rglob("*") if "read-only" not in path.parts}


def test_there_are_at_least_fifty_bad_inputs_and_every_command_has_some():
    assert len(CASES) >= 50
    commands = {argv[0] for argv, _, _ in CASES}
    assert commands >= {
        "run",
        "build",
        "export",
        "reproduce",
        "sweep",
        "optimize",
        "identify",
        "record",
        "tune",
    }


@pytest.mark.parametrize(("argv", "status", "fragment"), CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_input_is_one_clear_line_and_its_exit_status(
    argv, status, fragment, workspace, monkeypatch, capsys
):
    folder, unwritable = workspace
    monkeypatch.chdir(folder)
    before = _listing(folder)
    try:
        code = main(_argv(argv, unwritable))
    except SystemExit as error:  # argparse's refusals: its usage, then one error line
        code = error.code
    err = capsys.readouterr().err
    assert code == status, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    error_line = next(line for line in lines if line.startswith("robotrack") and ": warning: " not in line)
    command = " ".join(argv[:2]) if argv[0] == "export" and len(argv) > 1 else argv[0]
    if status == 2 and "argument " not in fragment:  # argparse's line begins with its own prog
        assert error_line.startswith(f"robotrack {command}: error: "), err
        assert lines[-1] == error_line, f"one line, and the last: {err}"
    assert fragment in error_line, err
    assert _listing(folder) == before, "a refused command writes nothing"


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["run", "garbage.toml"], "robotrack run: error: scenario file garbage.toml is not a text file"),
        (["run", "--stop-time", "1e12"], "robotrack run: error: --stop-time 1e+12 s: 6 runs of 1e+15 rows"),
        (
            ["export", "ssp", "afile/x.ssp"],
            "robotrack export ssp: error: OUT.ssp 'afile/x.ssp': afile is a file",
        ),
    ],
)
def test_the_installed_command_says_the_same_in_a_shell(argv, fragment, workspace):
    folder, _ = workspace
    robotrack = Path(sys.executable).with_name("robotrack")
    done = subprocess.run([str(robotrack), *argv], cwd=folder, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.strip() == done.stderr.strip().splitlines()[-1]
    assert fragment in done.stderr and "Traceback" not in done.stderr
