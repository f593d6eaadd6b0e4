"""A client session with a live run: the transcript of docs/real-time.md.

    python docs/live_session.py [--factor F] [--stop-time S]

Starts ``robotrack run scenarios/wafer_cycle.toml --real-time F --stop-time S --opcua
opc.tcp://127.0.0.1:0`` (any free port) in a child process, connects an asyncua client to the
server it names, and prints what the client does and sees, one line each (``client>``), between
the command's own lines (``run>``): the nodes it browses, values read while the cycle goes on,
kd written (and a negative kd, which the server refuses), the run's end. The command's rows go to
a temporary folder.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time

from asyncua import Client, ua

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the command's lines that the transcript shows: the server's, the pacing's (not the cycle's summary)
SHOWN = ("OPC UA:", "real time:", "  lateness", "  later than", "  a late point")


def _lines(stream, into: queue.Queue) -> None:
    for line in stream:
        into.put(line.rstrip("\n"))
    into.put(None)


def _said(lines: queue.Queue, until: str | None = None, timeout: float = 120.0) -> str | None:
    """Print the command's lines (``run>``) as they come, up to one that starts with ``until``
    (returned), or all of them that are there (``until`` None)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            line = lines.get(timeout=0.05 if until is None else max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            if until is None:
                return None
            raise SystemExit(f"live_session: the command did not say {until!r} in {timeout:g} s") from None
        if line is None:
            return None
        if line.startswith(SHOWN):
            print(f"run>    {line}", flush=True)
        if until is not None and line.startswith(until):
            return line


async def session(url: str, lines: queue.Queue) -> None:
    async with Client(url, timeout=10) as client:
        print(f"client> connected to {url}")
        ns = await client.get_namespace_index("urn:robotrack:live")
        position = client.get_node(f"ns={ns};s=plant.position")
        while True:  # the run's nodes appear once its FMUs are loaded and initialized
            try:
                await position.read_value()
                break
            except ua.uaerrors.BadNodeIdUnknown:
                await asyncio.sleep(0.02)
        root = await client.nodes.objects.get_child(f"{ns}:robotrack")
        for child in await root.get_children():
            name = (await child.read_browse_name()).Name
            leaves = [(await leaf.read_browse_name()).Name for leaf in await child.get_children()]
            leaves = [leaf for leaf in leaves if leaf != "EngineeringUnits"]
            print(f"client> browse Objects/robotrack/{name}" + (f": {', '.join(leaves)}" if leaves else ""))
        units = await (await position.get_child("0:EngineeringUnits")).read_value()
        unit = f"{units.DisplayName.Text} ({units.Description.Text}, UNECE UnitId {units.UnitId:#x})"
        print(f"client> read plant.position EngineeringUnits: {unit}")
        names = ("time", "trajectory.position", "plant.position", "servo.error_counts")
        nodes = [client.get_node(f"ns={ns};s={name}") for name in names]
        kd = client.get_node(f"ns={ns};s=servo.kd")
        print(f"client> read servo.kd = {await kd.read_value()!r}")
        for target in (0.3, 0.6, 0.9, 2.0):
            while (now := await nodes[0].read_value()) < target:
                await asyncio.sleep(0.02)  # a poll at 50 Hz, the server's rate (a subscription would do)
            values = [now, *[await node.read_value() for node in nodes[1:]]]
            print("client> read " + ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, values, strict=True)))
        _said(lines)
        await kd.write_value(1.92)
        print("client> write servo.kd = 1.92: Good")
        await asyncio.sleep(0.1)
        _said(lines)
        try:
            await kd.write_value(-1.0)
            print("client> write servo.kd = -1.0: Good")
        except ua.uaerrors.BadOutOfRange as refused:
            print(f"client> write servo.kd = -1.0: {type(refused).__name__}")
        await asyncio.sleep(0.1)
        _said(lines)
        print(f"client> read servo.kd = {await kd.read_value()!r}")
        running = client.get_node(f"ns={ns};s=running")
        while await running.read_value():
            await asyncio.sleep(0.05)
        values = [await node.read_value() for node in nodes]
        print(
            "client> read running = False; "
            + ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, values, strict=True))
        )
    print("client> disconnected")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--factor", type=float, default=10.0)
    parser.add_argument("--stop-time", type=float, default=20.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="robotrack_live_") as folder:
        command = ["run", "scenarios/wafer_cycle.toml", "--real-time", f"{args.factor:g}", "--stop-time",
                   f"{args.stop_time:g}", "--opcua", "opc.tcp://127.0.0.1:0"]  # fmt: skip
        print(f"command> robotrack {' '.join(command)}")
        command[1] = os.path.join(ROOT, command[1])
        command += ["--out-dir", folder]
        logging.getLogger("asyncua").setLevel(logging.ERROR)  # the client's notes on the session's timeout
        child = subprocess.Popen(
            [sys.executable, "-c", "from orchestrator.cli import console; console()", *command],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=folder,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=_lines, args=(child.stdout, lines), daemon=True).start()
        try:
            served = _said(lines, "OPC UA: serving ")
            asyncio.run(session(served.split()[3], lines))
            status = child.wait(120)
            while _said(lines, None, 1.0) is not None:
                pass
        finally:
            if child.poll() is None:
                child.kill()
            child.wait()
            child.stdout.close()
    if status != 0:
        raise SystemExit(f"live_session: the command ended with status {status}")


if __name__ == "__main__":
    main()
