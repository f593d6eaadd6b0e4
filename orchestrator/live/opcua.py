"""A paced run served over OPC UA (asyncua): its outputs to read, its tunable parameters to write.

    robotrack run scenarios/wafer_cycle.toml --real-time --opcua             # opc.tcp://127.0.0.1:4840/robotrack
    robotrack run ... --real-time 10 --opcua opc.tcp://0.0.0.0:4841 --opcua-rate 20

:class:`OpcUaServer` is a live link of the engine (:class:`orchestrator.engine.realtime.Link`):
``start`` binds the endpoint (a bad one, or a port in use, is a :class:`UsageError` before the run
starts) and serves it from a thread of its own, with its own asyncio loop; the run's master hands
it the recorded values and takes the parameter values written by clients, at communication
points. The address space, in the server's namespace ``urn:robotrack:live``:

- ``Objects/robotrack/time``: the simulated time of the values [s], and ``running`` (False once
  the run has ended: the values are then its last);
- ``Objects/robotrack/<instance>/<instance>.<variable>``, node id ``ns=<i>;s=<instance>.<variable>``:
  every recorded output (by default every output of every instance), Double, Int32 or Boolean,
  read-only, updated at most ``rate`` times a second of wall time (at recorded communication
  points); a Real carries its SI unit as the ``EngineeringUnits`` property (EUInformation with
  the UNECE code, OPC UA Part 8), and so does each tunable parameter;
- the tunable parameters (FMI ``variability="tunable"``: ``servo.kp``, ``servo.kd``, ``servo.ki``),
  Double, readable and writable. A written value is checked (a finite number, not below the
  model description's ``min``): a bad one is refused with ``BadOutOfRange`` and said; a good one
  is set before the run's next macro step (the servo takes it at its next ``doStep``) and said
  with its simulated time (``say``, the command's output: ``OPC UA: t = 0.512 s: servo.kd = 1.92
  (was 0.96), set by OPC UA``); the run's result lists it (``result.changes``).

No security (``SecurityPolicy#None``, anonymous): a server for loopback or a closed lab network.
The server runs in this process: its thread takes the interpreter's lock while it writes values
(measured: benchmarks/bench_realtime.py); the pacing and the rows are unaffected, the lateness
may be.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from urllib.parse import urlsplit

from asyncua import Server, ua

from ..engine.realtime import Change, Tunable, check_tuning
from ..errors import UsageError
from . import DEFAULT_ENDPOINT, DEFAULT_RATE

NAMESPACE = "urn:robotrack:live"
#: EUInformation's namespace for the UNECE codes (OPC UA Part 8, 5.6.3)
UNECE = "http://www.opcfoundation.org/UA/units/un/cefact"
#: the FMUs' SI units -> (UNECE Recommendation 20 common code, symbol, name)
UNITS = {
    "1": ("C62", "1", "one"),
    "s": ("SEC", "s", "second"),
    "m": ("MTR", "m", "metre"),
    "m/s": ("MTS", "m/s", "metre per second"),
    "m/s2": ("MSK", "m/s²", "metre per second squared"),
    "rad": ("C81", "rad", "radian"),
    "rad/s": ("2A", "rad/s", "radian per second"),
    "N.m": ("NU", "N·m", "newton metre"),
    "V": ("VLT", "V", "volt"),
    "A": ("AMP", "A", "ampere"),
}
_VARIANTS = {
    "Real": ua.VariantType.Double,
    "Integer": ua.VariantType.Int32,
    "Boolean": ua.VariantType.Boolean,
}
_START_TIMEOUT = 60.0  # s: asyncua loads its standard address space first (about a second)


def unit_id(code: str) -> int:
    """EUInformation's UnitId of a UNECE common code: its characters as the bytes of an Int32."""
    value = 0
    for character in code:
        value = value << 8 | ord(character)
    return value


def engineering_units(unit: str | None) -> ua.EUInformation | None:
    """The EUInformation of one of the FMUs' SI units, or None (no unit, or none known: no property)."""
    if unit not in UNITS:
        return None
    code, symbol, name = UNITS[unit]
    return ua.EUInformation(
        NamespaceUri=UNECE,
        UnitId=unit_id(code),
        DisplayName=ua.LocalizedText(symbol),
        Description=ua.LocalizedText(name),
    )


@dataclass(frozen=True)
class Endpoint:
    """An ``opc.tcp://HOST:PORT[/PATH]`` endpoint, checked."""

    url: str
    host: str
    port: int  # 0: any free port (the server says which)


def check_endpoint(text, name: str = "--opcua") -> Endpoint:
    """``text`` as an OPC UA endpoint, or a :class:`UsageError` naming ``name``, the value and what is
    allowed."""
    allowed = f"expected opc.tcp://HOST:PORT[/PATH], e.g. {DEFAULT_ENDPOINT} (PORT 0: any free port)"
    if not isinstance(text, str):
        raise UsageError(f"{name} {text!r}: not a text; {allowed}")
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = -1
    if parts.scheme != "opc.tcp":
        problem = f"the scheme is {parts.scheme + '://' if parts.scheme else 'missing'}, not opc.tcp://"
    elif not parts.hostname:
        problem = "no host"
    elif port is None or port < 0:
        problem = "no port" if port is None else "the port is not a number in 0..65535"
    elif parts.query or parts.fragment or parts.username:
        problem = "a query, fragment or user name, which an endpoint has none of"
    else:
        return Endpoint(text, parts.hostname, port)
    raise UsageError(f"{name} {text!r}: {problem}; {allowed}")


def check_rate(value, name: str = "--opcua-rate") -> float:
    """Publications per second: a finite number in (0, 1000]."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not math.isfinite(value) or not 0 < value <= 1000:
        raise UsageError(f"{name} {value!r}: the publication rate must be a number in (0, 1000] per second")
    return float(value)


def _bindable(endpoint: Endpoint) -> None:
    """Refuse an endpoint whose address cannot be listened on (a port in use, an address not of
    this machine), as asyncio's server would bind it, with a clear message instead of asyncua's
    logged traceback."""
    try:
        addresses = socket.getaddrinfo(
            endpoint.host, endpoint.port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )
    except socket.gaierror as error:
        raise UsageError(
            f"--opcua {endpoint.url!r}: the host {endpoint.host!r} is unknown ({error})"
        ) from None
    family, kind, protocol, _, address = addresses[0]
    with socket.socket(family, kind, protocol) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's create_server
        try:
            probe.bind(address)
        except OSError as error:
            why = "is in use" if error.errno == 98 else f"cannot be listened on ({error.strerror})"
            raise UsageError(
                f"--opcua {endpoint.url!r}: {endpoint.host} port {endpoint.port} {why}; choose another port "
                "(or 0: any free one)"
            ) from None


def _refusals_said(record: logging.LogRecord) -> bool:
    """asyncua logs every service fault as an error; a refused value is said by the server already."""
    return not (record.getMessage().startswith("sending service fault response") and "BadOutOfRange" in
                record.getMessage())  # fmt: skip


class OpcUaServer:
    """An OPC UA server of one paced run at a time (the module docstring); a live link.

    Parameters
    ----------
    endpoint
        ``opc.tcp://HOST:PORT[/PATH]`` (default loopback, port 4840); PORT 0 takes a free port,
        :attr:`url` says which.
    rate
        Publications of the values per second of wall time, at most (default 50).
    say
        Where the server's lines go (the applied and the refused values): ``print`` by default.
    """

    name = "OPC UA"

    def __init__(self, endpoint: str = DEFAULT_ENDPOINT, rate: float = DEFAULT_RATE, *,
                 say: Callable[[str], None] = lambda line: print(line, flush=True)):  # fmt: skip
        self.endpoint = check_endpoint(endpoint, "endpoint")
        self.rate = check_rate(rate, "rate")
        self.say = say
        self.url: str | None = None  # what it serves, once started
        self._requests: deque[tuple[str, float]] = deque()  # written by clients, for the run
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._server: Server | None = None
        self._ns = 0
        self._nodes: list[ua.NodeId] = []  # the run's nodes (removed when another run opens)
        self._outputs: list[tuple[ua.NodeId, ua.VariantType]] = []
        self._tunable: Mapping[str, Tunable] = {}
        self._latest: tuple | None = None  # the newest values not yet written
        self._running = None  # the node "running", once a run has opened its nodes
        self._writing = False

    # --- the server's life ---------------------------------------------------------------------

    def start(self) -> str:
        """Listen; the URL served. A :class:`UsageError` if the endpoint cannot be listened on."""
        _bindable(self.endpoint)
        logging.getLogger("asyncua").setLevel(logging.ERROR)  # its info lines are not the run's
        logging.getLogger("asyncua.server.uaprocessor").addFilter(_refusals_said)
        ready, failure = threading.Event(), []
        self._thread = threading.Thread(target=self._serve, args=(ready, failure), name="robotrack OPC UA",
                                        daemon=True)  # fmt: skip
        self._thread.start()
        if not ready.wait(_START_TIMEOUT):
            raise UsageError(
                f"--opcua {self.endpoint.url!r}: the server did not start in {_START_TIMEOUT:g} s"
            )
        if failure:
            self._thread.join()
            raise UsageError(f"--opcua {self.endpoint.url!r}: the server cannot listen: {failure[0]}")
        return self.url

    def _serve(self, ready: threading.Event, failure: list) -> None:
        asyncio.run(self._main(ready, failure))

    async def _main(self, ready: threading.Event, failure: list) -> None:
        self._loop, self._stopping = asyncio.get_running_loop(), asyncio.Event()
        try:
            server = Server()
            await server.init()
            server.set_endpoint(self.endpoint.url)
            server.set_server_name("robotrack live co-simulation")
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
            self._ns = await server.register_namespace(NAMESPACE)
            await server.start()
        except Exception as error:  # a bind that failed after the check, a refused address
            failure.append(error)
            ready.set()
            return
        self._server = server
        port = server.bserver.port if server.bserver is not None else self.endpoint.port
        parts = urlsplit(self.endpoint.url)
        self.url = parts._replace(netloc=f"{parts.hostname}:{port}").geturl()
        ready.set()
        try:
            await self._stopping.wait()
        finally:
            await server.stop()

    def stop(self) -> None:
        """Stop serving (the clients are disconnected); idempotent."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        if self._loop is not None and self._stopping is not None and thread.is_alive():
            self._loop.call_soon_threadsafe(self._stopping.set)
        thread.join(30)

    def __enter__(self) -> OpcUaServer:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _call(self, coroutine, timeout: float = 30.0):
        """Run ``coroutine`` on the server's loop and wait for it (from the run's thread)."""
        if self._loop is None or self._server is None:
            coroutine.close()
            raise RuntimeError("the OPC UA server is not started")
        return asyncio.run_coroutine_threadsafe(coroutine, self._loop).result(timeout)

    # --- the link of a run (orchestrator.engine.realtime.Link) -----------------------------------

    def open(self, outputs: Mapping[str, tuple[str, str | None]], tunable: Mapping[str, Tunable]) -> None:
        """A run starts: a node for each recorded output (``column -> (type, unit)``) and each
        tunable parameter; the previous run's nodes are removed."""
        self._tunable = dict(tunable)
        self._requests.clear()
        self._call(self._open(outputs, self._tunable))

    async def _open(self, outputs, tunable) -> None:
        server, ns = self._server, self._ns
        if self._nodes:
            await server.delete_nodes([server.get_node(node) for node in self._nodes], recursive=True)
        root = await server.nodes.objects.add_object(
            ua.NodeId("robotrack", ns), ua.QualifiedName("robotrack", ns)
        )
        self._nodes = [root.nodeid]
        self._time = await self._variable(root, "time", 0.0, ua.VariantType.Double, "s")
        self._running = await self._variable(root, "running", True, ua.VariantType.Boolean, None)
        folders = {}
        for name in (*outputs, *tunable):
            instance = name.partition(".")[0]
            if instance not in folders:
                folders[instance] = await root.add_object(
                    ua.NodeId(instance, ns), ua.QualifiedName(instance, ns)
                )
        self._outputs = []
        for name, (kind, unit) in outputs.items():
            variant = _VARIANTS[kind]
            initial = {"Real": 0.0, "Integer": 0, "Boolean": False}[kind]
            node = await self._variable(folders[name.partition(".")[0]], name, initial, variant, unit)
            self._outputs.append((node.nodeid, variant))
        for name, parameter in tunable.items():
            node = await self._variable(folders[name.partition(".")[0]], name, parameter.value,
                                        ua.VariantType.Double, parameter.unit)  # fmt: skip
            await node.set_writable()
            server.iserver.set_attribute_value_setter(node.nodeid, self._setter(name))

    async def _variable(self, parent, name: str, value, variant: ua.VariantType, unit: str | None):
        node = await parent.add_variable(ua.NodeId(name, self._ns), ua.QualifiedName(name, self._ns), value,
                                         variant)  # fmt: skip
        units = engineering_units(unit)
        if units is not None:
            await node.add_property(0, "EngineeringUnits", units)
        return node

    def _setter(self, name: str):
        """What a write to tunable parameter ``name`` does (in the server's thread): check it, keep
        it as the node's value and hand it to the run, or refuse it."""

        def setter(node, attribute, value: ua.DataValue) -> None:
            number = value.Value.Value if value.Value is not None else None
            problem = check_tuning(name, number, self._tunable)
            if problem:
                self.say(f"OPC UA: refused {problem}")
                raise ua.uaerrors.BadOutOfRange()
            node.attributes[attribute].value = value
            self._requests.append((name, float(number)))

        return setter

    def publish(self, time: float, values: Sequence) -> None:
        """The recorded values at ``time`` (from the run's thread): written to the nodes by the
        server's thread; a publication that finds the previous one still being written replaces it."""
        self._loop.call_soon_threadsafe(self._take, time, values)

    def _take(self, time: float, values: Sequence) -> None:
        self._latest = (time, values)
        if not self._writing:
            self._writing = True
            self._loop.create_task(self._write())

    async def _write(self) -> None:
        write = self._server.iserver.aspace.write_attribute_value
        value_attribute = ua.AttributeIds.Value
        try:
            while self._latest is not None:
                (time, values), self._latest = self._latest, None
                for (node, variant), value in zip(self._outputs, values, strict=True):
                    if variant is ua.VariantType.Boolean:
                        value = bool(value)
                    await write(node, value_attribute, ua.DataValue(ua.Variant(value, variant)))
                await write(
                    self._time.nodeid, value_attribute, ua.DataValue(ua.Variant(time, ua.VariantType.Double))
                )
        finally:
            self._writing = False

    def requests(self) -> list[tuple[str, float]]:
        """The values written by clients since the last call, taken."""
        taken = []
        while self._requests:
            taken.append(self._requests.popleft())
        return taken

    def applied(self, change: Change) -> None:
        self.say(f"OPC UA: {change}")

    def close(self) -> None:
        """The run ended: ``running`` is False; the nodes keep the last values until :meth:`stop`."""
        alive = self._server is not None and self._thread is not None and self._thread.is_alive()
        if alive and self._running is not None:
            self._call(self._running.write_value(False))
