"""Ctrl-C: a command stops at a clean point, keeps what makes sense, exits 130, no traceback.

The commands run as a user runs them, ``robotrack ...`` in a child process that gets SIGINT at
a random moment (a seeded generator: the same moments every run). A library user's
``simulate()`` keeps Python's KeyboardInterrupt unless it opts in
(:func:`orchestrator.engine.interrupt.stopping_on_sigint`); both are tested in-process on the real FMUs.
"""

from __future__ import annotations

import csv
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator import Experiment, Simulator, default_system, simulate
from orchestrator.engine.interrupt import stopping_on_sigint
from orchestrator.errors import Interrupted

ROOT = Path(__file__).resolve().parent.parent
ROBOTRACK = str(Path(sys.executable).with_name("robotrack"))
SPEC = ROOT / "scenarios" / "sweeps" / "sweep_tau.toml"
#: a record of 60 moves (two minutes of track time: seconds to record, minutes to identify)
LONG_RECORD = [f"--move={(-1) ** k * 0.3}:0.5:1.0" for k in range(60)]


def _start(argv: list[str], folder: Path) -> subprocess.Popen:
    """``robotrack argv`` in ``folder``, in a session of its own (a terminal's Ctrl-C reaches the
    whole process group: :func:`_ctrl_c` sends it so)."""
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.Popen(
        [ROBOTRACK, *argv], cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip


def _ctrl_c(child: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str, str]:
    """Ctrl-C as a terminal sends it (SIGINT to the process group); the exit status and output."""
    os.killpg(child.pid, signal.SIGINT)
    out, err = child.communicate(timeout=timeout)
    return child.returncode, out, err


def _wait_for(predicate, child: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline, "the command did not get there in time"
        time.sleep(0.05)


def _read_rows(path: Path) -> np.ndarray:
    with path.open() as handle:
        lines = list(csv.reader(handle))
    assert lines[0][0] == "time" and len(lines) > 1
    return np.array([[float(x) for x in row] for row in lines[1:]])


# --- robotrack run ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_ctrl_c_during_a_long_run_keeps_the_rows_at_ten_random_moments(build_dir, tmp_path):
    """``robotrack run --stop-time 3000 --output-file X.csv``: the comparison, each case streamed to
    its CSV file (X_rigid_original.csv first); Ctrl-C after a random 0.5 to 3 s of stepping."""
    moments = random.Random(11).sample([0.5 + 0.25 * k for k in range(11)], 10)
    stops = []
    for attempt, delay in enumerate(moments):
        folder = tmp_path / f"try{attempt}"
        folder.mkdir()
        child = _start(["run", "--stop-time", "3000", "--output-file", "X.csv"], folder)
        first = child.stdout.readline() + child.stdout.readline()  # the FMUs, then the streaming note
        assert "streamed to its CSV file" in first, first
        time.sleep(delay)
        code, out, err = _ctrl_c(child)
        assert code == 130, (delay, err)
        assert "Traceback" not in err and "Fatal" not in err, err
        line = err.strip().splitlines()[-1]
        assert line.startswith("robotrack run: interrupted (Ctrl-C) at t = "), line
        rows = _read_rows(folder / "X_rigid_original.csv")
        assert f"kept the {len(rows)} rows computed so far in X_rigid_original.csv" in line, line
        np.testing.assert_array_equal(rows[:, 0], np.arange(len(rows)) * 1e-3)  # whole rows, in order
        assert rows[-1, 0] < 3000 and f"at t = {rows[-1, 0]:.6g} s (simulated)" in line
        assert not list(folder.glob(".*.part")), "no temporary file stays behind"
        stops.append(rows[-1, 0])
    print(f"Ctrl-C at {len(stops)} random moments: stopped at t = {', '.join(f'{t:g}' for t in stops)} s")


def test_ctrl_c_before_the_run_starts_leaves_nothing_and_no_traceback(build_dir, tmp_path):
    child = _start(
        ["run", "--stop-time", "3000", "--set", "servo.kd=1.92", "--output-file", "x.csv"], tmp_path
    )
    time.sleep(0.3)  # importing the command's modules
    code, out, err = _ctrl_c(child)
    assert code == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("robotrack run: interrupted (Ctrl-C)")
    assert not list(tmp_path.iterdir()) or not list(tmp_path.glob("*.part"))


# --- the other commands ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_ctrl_c_stops_a_serial_sweep_that_then_resumes(build_dir, tmp_path):
    table = tmp_path / "t.csv"
    argv = ["sweep", str(SPEC), "--workers", "0", "--out", str(table)]
    child = _start(argv, tmp_path)
    _wait_for(lambda: table.exists() and len(table.read_text().splitlines()) >= 4, child)
    code, out, err = _ctrl_c(child)
    assert code == 130 and "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("robotrack sweep: interrupted (Ctrl-C)") and "run the same command again" in last
    with table.open() as handle:
        kept = [row for row in csv.DictReader(handle)]
    assert 3 <= len(kept) < 42 and all(row["status"] == "ok" for row in kept), kept
    done = subprocess.run([ROBOTRACK, *argv], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{42 - len(kept)} computed" in done.stdout and f"{len(kept)} read from the table" in done.stdout


@pytest.mark.slow
def test_ctrl_c_to_the_process_group_stops_a_dask_sweep_and_keeps_its_points(build_dir, tmp_path):
    """The terminal's Ctrl-C reaches the Dask workers too: they ignore it, so no point is recorded
    as failed; the parent closes the cluster."""
    table = tmp_path / "t.csv"
    child = _start(["sweep", str(SPEC), "--workers", "2", "--out", str(table)], tmp_path)
    _wait_for(lambda: table.exists() and len(table.read_text().splitlines()) >= 3, child, timeout=120)
    code, out, err = _ctrl_c(child, timeout=120)
    assert code == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("robotrack sweep: interrupted (Ctrl-C)")
    with table.open() as handle:
        kept = [row for row in csv.DictReader(handle)]
    assert kept and all(row["status"] == "ok" for row in kept), [row["error"] for row in kept]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "delay", "written", "last"),
    [
        (["record", "--out", "log.csv", *LONG_RECORD], 1.5, "log.csv",
         "robotrack record: interrupted (Ctrl-C)"),
        (["reproduce", "--out", "report", "--optimizer", "off"], 4.0, "report",
         "robotrack reproduce: interrupted (Ctrl-C): the report was not written"),
        (["optimize", "--quick", "--workers", "0", "--out", "opt"], 4.0, "opt.png",
         "robotrack optimize: interrupted (Ctrl-C): opt.csv keeps every co-simulation finished"),
    ],
)  # fmt: skip
def test_ctrl_c_stops_the_tools_without_a_traceback_or_a_half_written_file(
    build_dir, tmp_path, argv, delay, written, last
):
    child = _start(argv, tmp_path)
    time.sleep(delay)
    code, out, err = _ctrl_c(child)
    assert code == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith(last), err
    assert not (tmp_path / written).exists()
    assert not list(tmp_path.rglob("*.part"))


@pytest.mark.slow
def test_ctrl_c_stops_identify_without_a_traceback(build_dir, tmp_path):
    done = subprocess.run(
        [ROBOTRACK, "record", "--out", "log.csv", *LONG_RECORD],
        cwd=tmp_path,
        capture_output=True,
        timeout=300,
    )
    assert done.returncode == 0
    child = _start(["identify", "log.csv", "--output-file", "fit.csv", "--plot", "fit.png"], tmp_path)
    time.sleep(2.0)
    code, out, err = _ctrl_c(child)
    assert code == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "robotrack identify: interrupted (Ctrl-C): nothing half-written"
    assert not (tmp_path / "fit.csv").exists() and not (tmp_path / "fit.png").exists()


# --- the library: Python's KeyboardInterrupt unless it opts in -------------------------------------------


def _ctrl_c_at(step: int):
    """A progress callback that sends this process SIGINT once ``step`` macro steps are done."""

    def progress(done: int, total: int) -> None:
        if done == step:
            os.kill(os.getpid(), signal.SIGINT)

    return progress


def test_a_library_run_keeps_pythons_keyboard_interrupt(build_dir):
    with pytest.raises(KeyboardInterrupt) as caught:
        simulate(default_system(), Experiment(stop_time=3.0), progress=_ctrl_c_at(1000))
    assert not isinstance(caught.value, Interrupted)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_library_run_that_opts_in_stops_between_steps_and_keeps_the_rows(build_dir, tmp_path):
    system, experiment = default_system(), Experiment(stop_time=3.0)
    with Simulator(system, experiment) as simulator:
        with stopping_on_sigint(), pytest.raises(Interrupted) as caught:
            simulator.run(progress=_ctrl_c_at(1000))
        rows = caught.value.result.rows
        assert 1001 <= len(rows) < 3001 and caught.value.time == rows["time"][-1]
        whole = simulator.run()  # the instances were terminated cleanly: the next run is whole
        np.testing.assert_array_equal(whole.rows[: len(rows)], rows)
        with stopping_on_sigint(), pytest.raises(Interrupted) as caught:  # streamed: the file keeps them
            simulator.run(progress=_ctrl_c_at(2000), csv=tmp_path / "part.csv")
        assert caught.value.result.csv == tmp_path / "part.csv"
        assert len(_read_rows(tmp_path / "part.csv")) == caught.value.result.csv_rows >= 2001
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_local_sweep_worker_ignores_sigint_also_after_its_nanny_restarts_it():
    """Ctrl-C reaches the whole process group; a local Dask worker leaves it to the sweep, which
    stops the cluster. A worker that died and was started again by its nanny ignores it too
    (it does not inherit the SIG_IGN under which the cluster was made)."""
    pytest.importorskip("distributed")
    from orchestrator.sweep.runner import dask_client

    def disposition():
        return signal.getsignal(signal.SIGINT) == signal.SIG_IGN, os.getpid()

    with dask_client(1) as client:
        [(ignored, first)] = client.run(disposition).values()
        assert ignored
        os.kill(first, signal.SIGKILL)  # the nanny starts another worker process
        deadline = time.monotonic() + 60
        while True:
            try:
                answers = list(client.run(disposition).values())
            except OSError:  # the scheduler still knows the dead worker (distributed's CommClosedError)
                answers = []
            if answers and answers[0][1] != first:
                break
            assert time.monotonic() < deadline, "the nanny did not restart the worker"
            time.sleep(0.2)
        [(ignored, second)] = answers
        assert ignored, "the restarted worker would die of Ctrl-C"
        os.kill(second, signal.SIGINT)
        time.sleep(1.0)
        assert [pid for _, pid in client.run(disposition).values()] == [second]
