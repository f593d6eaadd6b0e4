"""What a macro step exchanges: the buffers, laid out once per simulator, and the calls, planned.

The outputs of each instance are read, per type, into one stage buffer (:func:`lay_out`): the
connected outputs first, then the recorded ones, every 8-byte value aligned, so that a row is a
copy of the buffer. A connected input is filled by copying a value from its source's slice of the
buffer (:func:`copy_value`), or, for a lone connected output that drives one input of several,
read by fmpy's ``fmi2Get<Type>`` straight into the input's value array; a lone input of its
type (of the same C type as its source) is set straight from its source's place in the stage
buffer, with no copy at all. The buffers are typed per
instance: an FMI 3.0 FMU passes its Booleans as C's one-byte ``bool`` (:func:`ctype`).
:func:`planner` turns a macro step (which instances step, whether the row is recorded) into the
list of calls to make, cached.
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference
from fmpy.fmi3 import fmi3Boolean, fmi3Float64, fmi3Int32

from ..errors import ScenarioError
from ..system.description import CONNECTABLE, ModelInfo, Port, System

CTYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}
#: the C types of FMI 3.0's Float64, Int32 and Boolean (C's bool, one byte), by FMI 2.0 name
CTYPES3 = {"Real": fmi3Float64, "Integer": fmi3Int32, "Boolean": fmi3Boolean}
NUMPY = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_}
_STAGED = {  # how each version passes them, as NumPy reads them from the stage buffer
    "2": {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32},
    "3": {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_},
}
_TYPES = ("Real", "Integer", "Boolean")


def ctype(info: ModelInfo, kind: str):
    """The C type in which the FMU of ``info`` passes values of ``kind`` (Real, Integer, Boolean)."""
    return (CTYPES3 if info.fmi_version.startswith("3") else CTYPES)[kind]


def copy_value(target, i, source, j):
    """One value from an output buffer to an input buffer (an entry of a planned macro step)."""
    target[i] = source[j]


@dataclass
class _Reads:
    """The outputs of one type that one instance gives: the connected ones first, then the rest
    of the recorded ones, read into ``stage`` (a slice of the simulator's one stage buffer)."""

    type: str
    ports: list[Port]
    vrs: ctypes.Array
    n_connected: int
    stage: ctypes.Array
    offset: int  # in bytes, in the stage buffer
    direct: tuple[ctypes.Array, int] | None = None  # the one input its lone connected output drives

    @property
    def n_all(self) -> int:
        return len(self.ports)

    def place(self, port: Port) -> int:
        """Where the value of ``port`` is in the stage buffer [bytes]."""
        return self.offset + self.ports.index(port) * ctypes.sizeof(self.stage._type_)


@dataclass
class _Inputs:
    """The connected inputs of one type of one instance: value references and values to set,
    and the copies that fill the values from the sources' stages (none for a direct read, and
    none for a lone input, whose values are its source's place in the stage buffer)."""

    type: str
    vrs: ctypes.Array
    values: ctypes.Array
    copies: list[tuple[int, ctypes.Array, int]]

    @property
    def n(self) -> int:
        return len(self.vrs)


@dataclass
class Layout:
    """Where every exchanged and recorded value lives, for the life of a simulator."""

    reads: dict[str, list[_Reads]]
    inputs: dict[str, list[_Inputs]]
    stage: ctypes.Array  # bytes: the Reals, then the Integers, then the Booleans
    record: np.dtype  # a stage buffer as a row: field "c<k>" is recorded column k


def lay_out(system: System, models: Mapping[str, ModelInfo], recorded: Sequence[tuple[str, Port]]) -> Layout:
    """Lay out the buffers of the connections and of the recorded variables."""
    connected: dict[tuple[str, str], list[Port]] = {}
    drives: dict[tuple[str, str], list[tuple[str, Port]]] = {}
    for connection in system.connections:
        source, _, output = connection.source.partition(".")
        target, _, variable = connection.target.partition(".")
        port = models[source].ports[output]
        ports = connected.setdefault((source, port.type), [])
        if port not in ports:
            ports.append(port)
        drives.setdefault((source, output), []).append((target, models[target].ports[variable]))
    wanted: dict[tuple[str, str], list[Port]] = {}
    for name, port in recorded:
        wanted.setdefault((name, port.type), []).append(port)

    reads: dict[str, list[_Reads]] = {}
    offset = 0
    for t in _TYPES:  # the Reals first: every 8-byte value is aligned
        for name in system.names():
            ports = list(connected.get((name, t), []))
            ports += [p for p in wanted.get((name, t), []) if p not in ports]
            if ports:
                vrs = (fmi2ValueReference * len(ports))(*(p.value_reference for p in ports))
                n_connected = len(connected.get((name, t), []))
                size = ctypes.sizeof(ctype(models[name], t))
                offset = -(-offset // size) * size  # aligned: a 4-byte FMI 2.0 Boolean after 1-byte ones
                reads.setdefault(name, []).append(_Reads(t, ports, vrs, n_connected, None, offset))
                offset += len(ports) * size
    size = max(8, -(-offset // 8) * 8)
    stage = (ctypes.c_char * size)()
    for name, entries in reads.items():
        for entry in entries:
            entry.stage = (ctype(models[name], entry.type) * entry.n_all).from_buffer(stage, entry.offset)

    inputs: dict[str, list[_Inputs]] = {}
    by_target: dict[tuple[str, str], list] = {}
    for connection in system.connections:
        source, _, output = connection.source.partition(".")
        target, _, variable = connection.target.partition(".")
        port = models[target].ports[variable]
        by_target.setdefault((target, port.type), []).append((port, source, models[source].ports[output]))
    source_reads = {(name, entry.type): entry for name, entries in reads.items() for entry in entries}
    for (target, t), entries in by_target.items():
        vrs = (fmi2ValueReference * len(entries))(*(port.value_reference for port, _, _ in entries))
        kind = ctype(models[target], t)
        # the sources whose values the input takes as they are (the same C type): no conversion
        same = [output.type == t and ctype(models[source], t) is kind for _, source, output in entries]
        if len(entries) == 1 and same[0]:  # a lone input of its type: its source's value in the stage
            _, source, output = entries[0]
            values = (kind * 1).from_buffer(stage, source_reads[source, output.type].place(output))
            inputs.setdefault(target, []).append(_Inputs(t, vrs, values, []))
            continue
        values = (kind * len(entries))()
        copies = []
        for i, (_, source, output) in enumerate(entries):
            entry = source_reads[source, output.type]
            if entry.n_connected == 1 and len(drives[source, output.name]) == 1 and same[i]:
                entry.direct = (values, i)  # read straight into this input's value
            else:
                copies.append((i, entry.stage, entry.ports.index(output)))
        inputs.setdefault(target, []).append(_Inputs(t, vrs, values, copies))

    fields = {"names": [], "formats": [], "offsets": [], "itemsize": size}
    for k, (name, port) in enumerate(recorded):
        fields["names"].append(f"c{k}")
        fields["formats"].append(_STAGED[models[name].fmi_version[0]][port.type])
        fields["offsets"].append(source_reads[name, port.type].place(port))
    return Layout(reads, inputs, stage, np.dtype(fields))


def recorded_ports(system: System, models: Mapping[str, ModelInfo], output: Sequence[str] | None):
    """The recorded variables as ``(instance, port)``: every output by default, or ``output``."""
    if output is None:
        outputs = {
            name: [p for p in models[name].ports.values() if p.causality == "output"] for name in models
        }
        return [(name, p) for name in system.names() for t in _TYPES for p in outputs[name] if p.type == t]
    if isinstance(output, str):
        raise ScenarioError(f"output = {output!r}: give a list of 'instance.variable' names")
    recorded = []
    for name in output:
        instance, dot, variable = str(name).partition(".")
        if instance not in models or not dot:
            known = system.names()
            raise ScenarioError(f"output {name!r}: expected 'instance.variable' with instance one of {known}")
        port = models[instance].ports.get(variable)
        if port is None:
            model = models[instance].model_identifier
            raise ScenarioError(f"output {name!r}: {model} ({instance}) has no variable {variable!r}")
        if port.type not in CONNECTABLE:
            kinds = ", ".join(CONNECTABLE)
            raise ScenarioError(
                f"output {name!r}: a {port.type} variable; the master records {kinds} variables"
            )
        if (instance, port) in recorded:
            raise ScenarioError(f"output {name!r} is listed twice")
        recorded.append((instance, port))
    return recorded


def planner(sequence: Sequence, jacobi: bool):
    """``plan(due, record)``: the calls of a macro step in which the instances ``due`` (indices
    into ``sequence``, the master's instances with their planned ``pre``, ``stepping``,
    ``plain`` and ``full`` calls) step, recording or not; cached."""
    cache = {}

    def plan(due: tuple[int, ...], record: bool) -> list:
        calls = cache.get((due, record))
        if calls is None:
            chosen = [sequence[i] for i in due]
            others = [instance for instance in sequence if instance not in chosen]
            calls = []
            if jacobi:  # inputs from the outputs at t, then every step, then the outputs
                for instance in chosen:
                    calls += instance.pre
                for instance in chosen:
                    calls += instance.stepping
                for instance in chosen + (others if record else []):
                    calls += instance.full if record else instance.plain
            else:  # each takes the newest outputs, steps, and passes its own on
                for instance in chosen:
                    calls += [
                        *instance.pre,
                        *instance.stepping,
                        *(instance.full if record else instance.plain),
                    ]
                for instance in others if record else []:
                    calls += instance.full  # held outputs, for the row
            cache[due, record] = calls
        return calls

    return plan
