"""Simulators kept loaded for the many runs of a study: :func:`run_kept` is :func:`simulate`
without the fixed cost of each run.

A sweep, the optimizer and the paper's experiments run the same few systems again and again with
other parameter values. :func:`run_kept` keeps one :class:`orchestrator.engine.master.Simulator` per
system *shape* and thread (the components, their FMUs, the names of the parameters they set, the
connections), at most :data:`KEPT_PER_THREAD` of them (the least recently used is closed), and
runs it with the system's parameter values: the rows are those of :func:`simulate`, bit for bit
(the simulator resets its instances before each run). Two systems of one shape differ only in
the values of the parameters both set, so every value a run needs is the run's own.

A kept simulator holds its FMUs' libraries and its extracted folder until :func:`close_kept`
(this thread's) or :func:`close_all` (every thread's, at the end of the process). The FMU files
are read when a simulator is made: a file rebuilt or replaced afterwards is not seen by a
simulator already kept (a new built-in model is a new file of the build folder: a new shape).
"""

from __future__ import annotations

import atexit
import contextlib
import contextvars
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path

from ..builder.catalogue import resolve_fmus
from ..system.description import Experiment, System, model_info
from .master import Result, Simulator

#: simulators kept per thread (a sweep's base case and its plant variants are a few shapes)
KEPT_PER_THREAD = 4

_LOCAL = threading.local()
#: the kind of built-in FMUs a run_kept without ``native`` runs (:func:`native_fmus`)
_NATIVE = contextvars.ContextVar("robotrack_native", default=False)


@contextlib.contextmanager
def native_fmus(native: bool = True):
    """Within the block, :func:`run_kept` (and the sweep points made, which carry it to their
    workers) run the built-in models' native C twins unless told otherwise: how a tool that runs
    many co-simulations through several layers (the paper's report) takes ``--native``."""
    token = _NATIVE.set(bool(native))
    try:
        yield
    finally:
        _NATIVE.reset(token)


def native_default() -> bool:
    """The kind of built-in FMUs of the current :func:`native_fmus` block (False outside one)."""
    return _NATIVE.get()


_ALL: set[Simulator] = set()  # every kept simulator of every thread, for close at exit
_ALL_LOCK = threading.Lock()


def shape(system: System, build_dir: Path | None) -> tuple:
    """What a kept simulator is looked up by: everything of the system but its parameter values."""
    components = tuple(
        (c.name, str(c.fmu), c.step_multiple, tuple(sorted(c.parameters))) for c in system.components
    )
    connections = tuple((c.source, c.target) for c in system.connections)
    return components, connections, None if build_dir is None else str(Path(build_dir).resolve())


def run_kept(
    system: System,
    experiment: Experiment,
    build_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    output: Sequence[str] | None = None,
    output_if_present: Sequence[str] = (),
    native: bool | None = None,
) -> Result:
    """:func:`orchestrator.engine.master.simulate` (same arguments, same rows) on a simulator kept
    loaded for the next run of a system of the same shape on this thread.

    ``output`` names the recorded variables as :func:`simulate` does (default every output);
    with ``output`` given, the variables of ``output_if_present`` that the system's FMUs have are
    recorded after them (a study's optional columns, such as a compliant plant's end-effector). A
    simulator is kept per shape, recorded variables and kind of built-in FMUs (``native``: their
    native C twins; None: as the current :func:`native_fmus` block says)."""
    native = native_default() if native is None else native
    kept: OrderedDict = getattr(_LOCAL, "kept", None)
    if kept is None:
        kept = _LOCAL.kept = OrderedDict()
    # every output (output None) holds those of output_if_present already
    wanted = None if output is None else (tuple(output), tuple(output_if_present))
    key = (shape(system, build_dir), wanted, bool(native))
    simulator = kept.get(key)
    if simulator is None:
        recorded = None
        if wanted is not None:
            paths = resolve_fmus(system, build_dir, native=native)
            models = {name: model_info(path) for name, path in paths.items()}
            recorded = list(wanted[0]) + [name for name in wanted[1] if _has_output(models, name)]
        simulator = Simulator(system, experiment, build_dir=build_dir, output=recorded, native=native)
        kept[key] = simulator
        with _ALL_LOCK:
            _ALL.add(simulator)
    kept.move_to_end(key)
    while len(kept) > max(1, KEPT_PER_THREAD):
        _close(kept.popitem(last=False)[1])  # the least recently used
    values = {f"{c.name}.{name}": value for c in system.components for name, value in c.parameters.items()}
    return simulator.run(values, experiment=experiment, progress=progress)


def _has_output(models, name: str) -> bool:
    instance, _, variable = name.partition(".")
    port = models[instance].ports.get(variable) if instance in models else None
    return port is not None and port.causality == "output"


def close_kept() -> None:
    """Close the simulators this thread keeps (their instances, libraries, extracted folders)."""
    kept = getattr(_LOCAL, "kept", None)
    while kept:
        _close(kept.popitem()[1])


def _close(simulator: Simulator) -> None:
    with _ALL_LOCK:
        _ALL.discard(simulator)
    simulator.close()


@atexit.register
def close_all() -> None:
    """Close the simulators every thread keeps: at the end of the process (an exit hook, and
    :func:`orchestrator.cli.console` before its hard exit, which skips the hooks)."""
    with _ALL_LOCK:
        remaining = list(_ALL)
        _ALL.clear()
    for simulator in remaining:
        simulator.close()
