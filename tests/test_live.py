"""The live co-simulation over OPC UA: a real asyncua client against the server of a real run.

The run is ``robotrack run scenarios/wafer_cycle.toml --real-time 10 --opcua ...`` in a child
process (the command itself, which loads the pythonfmu FMUs and leaves with ``os._exit``); the
client, here, browses the nodes, reads values that move during the cycle, writes ``servo.kd`` (and
a value it must refuse), and the rows the command wrote are checked against runs of this process:
until the change the unpaced run's, from it on the unpaced run with the same change at the same
time (``tuning=``), bit for bit. Ctrl-C stops the run and the server and keeps the rows. The
refusals of the command line come first (in-process: they start nothing).
"""

from __future__ import annotations

import asyncio
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest
from asyncua import Client, ua

from orchestrator import Simulator
from orchestrator.cli import main
from orchestrator.files import write_csv
from orchestrator.system.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
WAFER_CYCLE = ROOT / "scenarios" / "wafer_cycle.toml"
FACTOR, STOP = "10", 20.0  # 2 s of wall time: the first moves and dwells of the cycle


# --- refused before any work ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["--real-time", "0"],
            "--real-time = 0.0: the pacing factor must be a finite number > 0 (simulated seconds per second "
            "of wall time: 1 is real time, 10 ten times faster), or None for an unpaced run",
        ),
        (["--real-time", "nan"], "--real-time = nan: the pacing factor must be a finite number > 0"),
        (
            ["--opcua"],
            "--opcua opc.tcp://127.0.0.1:4840/robotrack: a live server needs a paced run; add --real-time "
            "[FACTOR] (1: real time)",
        ),
        (["--real-time", "--opcua-rate", "5"], "--opcua-rate 5: there is no --opcua server to publish for"),
        (
            ["--real-time", "--opcua", "http://127.0.0.1:4840"],
            "--opcua 'http://127.0.0.1:4840': the scheme is http://, not opc.tcp://; expected "
            "opc.tcp://HOST:PORT[/PATH], e.g. opc.tcp://127.0.0.1:4840/robotrack (PORT 0: any free port)",
        ),
        (["--real-time", "--opcua", "opc.tcp://:4840"], "--opcua 'opc.tcp://:4840': no host; expected"),
        (
            ["--real-time", "--opcua", "opc.tcp://127.0.0.1"],
            "--opcua 'opc.tcp://127.0.0.1': no port; expected",
        ),
        (
            ["--real-time", "--opcua", "opc.tcp://127.0.0.1:99999"],
            "--opcua 'opc.tcp://127.0.0.1:99999': the port is not a number in 0..65535; expected",
        ),
        (
            ["--real-time", "--opcua", "opc.tcp://127.0.0.1:0", "--opcua-rate", "0"],
            "--opcua-rate 0.0: the publication rate must be a number in (0, 1000] per second",
        ),
    ],
    ids=[
        "factor 0",
        "factor nan",
        "no pacing",
        "rate without server",
        "http",
        "no host",
        "no port",
        "port too big",
        "rate 0",
    ],  # fmt: skip
)
def test_a_bad_real_time_or_opcua_option_is_refused_before_any_work(argv, expected, tmp_path, monkeypatch,
                                                                     capsys):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    assert main(["run", *argv]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"robotrack run: error: {expected}"), error
    assert not (tmp_path / "results").exists(), "nothing ran"


def test_a_port_in_use_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        endpoint = f"opc.tcp://127.0.0.1:{port}/robotrack"
        assert main(["run", "--real-time", "--opcua", endpoint]) == 2
    captured = capsys.readouterr()
    assert captured.err == (
        f"robotrack run: error: --opcua {endpoint!r}: 127.0.0.1 port {port} is in use; choose another port "
        "(or 0: any free one)\n"
    )
    assert "FMUs" not in captured.out and not (tmp_path / "results").exists(), "nothing ran"


# --- a live run ----------------------------------------------------------------------------------


class Command:
    """``robotrack ARGS`` in a child process, its output lines as they come; a ``with`` block ends
    it (killed if it still runs) and closes its pipes."""

    def __init__(self, folder: Path, *args: str):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.process = subprocess.Popen(
            [sys.executable, "-c", "from orchestrator.cli import console; console()", *args],
            cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.out: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def __enter__(self) -> Command:
        return self

    def __exit__(self, *exc) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(30)
        self.reader.join(30)
        self.process.stdout.close()
        self.process.stderr.close()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout: float = 120.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                assert self.process.poll() is None, f"the command ended: {self.process.stderr.read()}"
                continue
            self.out.append(line)
            if found := re.search(pattern, line):
                return found
        raise AssertionError(f"no line {pattern!r} in {self.out}")

    def finish(self, timeout: float = 120.0) -> tuple[int, str, str]:
        """Wait for the command to end: its exit status, all its output, its error output."""
        code = self.process.wait(timeout)
        self.reader.join(30)
        while not self.lines.empty():
            self.out.append(self.lines.get())
        return code, "\n".join(self.out), self.process.stderr.read()


async def _run_nodes(client: Client, ns: int, timeout: float = 60.0) -> None:
    """Wait until the run has opened its nodes (the FMUs are loaded and initialized)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            await client.get_node(f"ns={ns};s=plant.position").read_value()
            return
        except ua.uaerrors.BadNodeIdUnknown:
            assert time.monotonic() < deadline, "the run's nodes did not appear"
            await asyncio.sleep(0.02)


async def _session(url: str) -> dict:
    """The client's session: browse, read, write kd (and -1, refused), read until the run ends."""
    seen = {}
    async with Client(url, timeout=10) as client:
        ns = await client.get_namespace_index("urn:robotrack:live")
        await _run_nodes(client, ns)
        root = await client.nodes.objects.get_child(f"{ns}:robotrack")
        seen["tree"] = {
            (await child.read_browse_name()).Name: sorted(
                [(await leaf.read_browse_name()).Name for leaf in await child.get_children()]
            )
            for child in await root.get_children()
        }
        position = client.get_node(f"ns={ns};s=plant.position")
        units = await (await position.get_child("0:EngineeringUnits")).read_value()
        seen["units"] = (units.NamespaceUri, units.UnitId, units.DisplayName.Text)
        names = ("time", "trajectory.position", "plant.position", "servo.dac_counts", "servo.kd")
        node = {name: client.get_node(f"ns={ns};s={name}") for name in names}
        samples = []
        while not samples or samples[-1][0] < 6.0:  # the first two moves and their dwells
            samples.append(tuple([await node[n].read_value() for n in list(node)[:4]]))
            await asyncio.sleep(0.02)
        seen["samples"] = samples
        await node["servo.kd"].write_value(1.92)
        try:
            await node["servo.kd"].write_value(-1.0)
        except ua.uaerrors.BadOutOfRange:
            seen["refused"] = True
        seen["kd"] = await node["servo.kd"].read_value()
        running = client.get_node(f"ns={ns};s=running")
        while await running.read_value():
            await asyncio.sleep(0.05)
        seen["last time"] = await node["time"].read_value()
    return seen


def _reference_runs(change_time: float):
    """The wafer cycle unpaced in this process: untuned, and with kd set at ``change_time``."""
    system, experiment = load_scenario(WAFER_CYCLE)
    experiment = replace(experiment, stop_time=STOP)
    with Simulator(system, experiment) as simulator:
        return simulator.run(), simulator.run(tuning=[(change_time, "servo.kd", 1.92)])


@pytest.mark.fmu
def test_a_client_reads_the_live_wafer_cycle_and_retunes_the_servo(tmp_path):
    argv = ("run", str(WAFER_CYCLE), "--real-time", FACTOR, "--stop-time", str(STOP), "--opcua",
            "opc.tcp://127.0.0.1:0/robotrack", "--output-file", "live.csv")  # fmt: skip
    with Command(tmp_path, *argv) as command:
        url = command.wait_for(r"^OPC UA: serving (opc\.tcp://\S+) ").group(1)
        seen = asyncio.run(_session(url))
        code, out, err = command.finish()
    assert code == 0, err

    # the nodes: every output of every instance, named instance.variable, and the tunable gains
    tree = seen["tree"]
    assert tree["plant"] == ["plant.omega", "plant.position", "plant.theta", "plant.velocity"]
    outputs = [
        "torque",
        "encoder_counts",
        "dac_counts",
        "voltage",
        "current",
        "error_counts",
        "measured_position",
    ]
    assert tree["servo"] == sorted(f"servo.{name}" for name in [*outputs, "kp", "kd", "ki"])
    assert "trajectory.position" in tree["trajectory"] and "trajectory.completed_moves" in tree["trajectory"]
    assert tree["time"] == ["EngineeringUnits"] and tree["running"] == []
    assert seen["units"] == ("http://www.opcfoundation.org/UA/units/un/cefact", 0x4D5452, "m")  # MTR, metre

    # the values moved while the cycle went on: the time, the command, the track
    times, commands, positions, _ = zip(*seen["samples"], strict=True)
    assert times[-1] > times[0] and len(set(times)) > 10
    assert len(set(commands)) > 3 and len(set(positions)) > 3
    assert max(positions) > 0.08, "the first move, to the aligner at 3.5 in (0.0889 m)"

    # kd: the written value taken, the bad one refused, both said by the command with the time
    assert seen["refused"] and seen["kd"] == 1.92
    change = re.search(r"^OPC UA: t = (\S+) s: servo\.kd = 1\.92 \(was 0\.96\), set by OPC UA$", out, re.M)
    assert change, out
    assert "OPC UA: refused servo.kd = -1.0 is out of range: it must be >= 0.0" in out
    assert re.search(r"^real time: factor 10 asked, \S+ achieved \(20000 communication points", out, re.M)
    assert seen["last time"] == pytest.approx(STOP, abs=1e-9), "the last values were published"

    # the rows: the unpaced run's until the change, and the unpaced run changed there from it on
    at = float(change.group(1))
    assert 6.0 <= at < STOP
    untuned, tuned = _reference_runs(at)
    write_csv(tmp_path / "untuned.csv", untuned.rows)
    write_csv(tmp_path / "tuned.csv", tuned.rows)
    live = (tmp_path / "live.csv").read_text().splitlines()
    k = round(at / 1e-3) + 1  # the line of the row at the change (after the header)
    assert live == (tmp_path / "tuned.csv").read_text().splitlines(), "the live rows are the replayed ones"
    assert live[: k + 1] == (tmp_path / "untuned.csv").read_text().splitlines()[: k + 1]
    assert live != (tmp_path / "untuned.csv").read_text().splitlines(), "kd changed the loop"
    assert tuned.changes[0].time == pytest.approx(at, abs=1e-12), "the same point (printed to 6 digits)"


@pytest.mark.fmu
def test_ctrl_c_stops_the_run_and_the_server_and_keeps_the_rows(tmp_path):
    with Command(tmp_path, "run", str(WAFER_CYCLE), "--real-time", FACTOR, "--stop-time", "60",
                 "--opcua", "opc.tcp://127.0.0.1:0", "--output-file", "live.csv") as command:  # fmt: skip
        url = command.wait_for(r"^OPC UA: serving (opc\.tcp://\S+) ").group(1)
        port = int(url.rsplit(":", 1)[1])

        async def until_moving() -> float:
            async with Client(url, timeout=10) as client:
                ns = await client.get_namespace_index("urn:robotrack:live")
                await _run_nodes(client, ns)
                clock = client.get_node(f"ns={ns};s=time")
                while (now := await clock.read_value()) < 1.0:
                    await asyncio.sleep(0.02)
                return now

        assert asyncio.run(until_moving()) >= 1.0
        command.process.send_signal(signal.SIGINT)
        code, out, err = command.finish()
    assert code == 130, err
    said = r"interrupted \(Ctrl-C\) at t = (\S+) s \(simulated\): kept the (\d+) rows computed so far in "
    said += r"live\.csv"
    kept = re.search(said, err)
    assert kept, err
    rows = (tmp_path / "live.csv").read_text().splitlines()
    assert len(rows) == int(kept.group(2)) + 1 and 1000 < int(kept.group(2)) < 60001
    assert "real time: factor 10 asked" in out, "the lateness of the points reached is said"
    with socket.socket() as probe:  # the server is gone: its port is free
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind(("127.0.0.1", port))
