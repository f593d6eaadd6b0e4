"""The co-simulation master on fmpy: fixed communication step, Gauss-Seidel or Jacobi.

Coupling schemes (one macro step from ``t = start + k*h``, ``k`` an integer counter):

- **Gauss-Seidel**: the components step one after the other in a fixed order; each one first
  takes the newest outputs of its sources, including those computed earlier in the same macro
  step. The order is given, or derived from the connection graph, the outputs' declared
  dependencies and which components sample their inputs
  (:func:`orchestrator.system.gauss_seidel_order`). For the robot track,
  servo -> plant -> trajectory at ``h = T`` reproduces the sampled-data loop exactly: the
  servo samples the plant and the command at ``t_k`` and its torque drives the plant over
  ``[t_k, t_k + T)``.
- **Jacobi**: every component takes its inputs from the outputs at ``t``, then all step. The
  plant then sees the servo's torque one macro step late: one step of delay between servo and
  plant, as any parallel (Jacobi) master adds.

Any communication step: the servo and the trajectory generator take every sample instant of a
step (SPEC section 6). When ``h`` is not ``sample_time / n`` the run goes on, with a
:class:`StepSizeWarning` that says what the step does to the loop.

A component with a step multiple ``m`` steps every ``m`` macro steps with a step of ``m*h``
(multi-rate); its last step is cut to end on the stop time. Results are recorded every
``output_every`` macro steps, at ``time = start + k*h`` exactly, as a structured array with
``time`` first and one ``instance.variable`` column per output.

Initialization: every instance is instantiated, enters initialization mode and gets its
parameters; then the initial values are exchanged in dependency order (:func:`_initialize`),
every instance leaves initialization mode (in the stepping order) and its outputs are read for
the first row.

Concurrency: several :func:`simulate` calls may run at once on threads of one process: the log
messages of each instance reach its own run (:class:`_LogRouter`), and the FMUs' libraries are
loaded one at a time (fmpy changes the process's working directory while it loads one). A
concurrent ``fmpy.simulate_fmu`` in the same process replaces fmpy's one logger proxy; each
:func:`simulate` reinstalls it when it starts.

Every FMI call goes through :meth:`_Instance.call`: a status other than OK becomes a
:class:`SimulationError` naming the component, the call, the time and the FMU's last log
messages. A failure mid-run keeps the rows computed so far (``error.result``). FMUs are freed
in every case.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import threading
import warnings
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
)
from fmpy.logging import addLoggerProxy

from .catalogue import resolve_fmus
from .errors import InitializationWarning, ScenarioError, SimulationError
from .system import (
    Component,
    Experiment,
    ModelInfo,
    StepSizeWarning,
    System,
    gauss_seidel_order,
    model_info,
    step_warnings,
    validate,
)

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_CTYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}
_NUMPY = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_}
_TYPES = ("Real", "Integer", "Boolean")


@dataclass
class Result:
    """A co-simulation result: ``rows`` is a structured array, ``time`` first.

    ``result["plant.theta"]`` is a column; ``units`` maps columns to their units.
    """

    rows: np.ndarray
    units: Mapping[str, str | None] = field(default_factory=dict)
    order: tuple[str, ...] = ()
    algorithm: str = ""
    parameters: Mapping[str, Mapping[str, object]] = field(default_factory=dict)  # every parameter used

    def __getitem__(self, column: str) -> np.ndarray:
        return self.rows[column]

    @property
    def time(self) -> np.ndarray:
        return self.rows["time"]

    @property
    def columns(self) -> tuple[str, ...]:
        return self.rows.dtype.names


class _LogRouter:
    """The process's one FMI logger: every instance of every run logs through it.

    fmpy formats an FMU's variadic message in a native proxy that holds one Python callback for
    the whole process (the last one registered). So the router's callback is registered once,
    lives as long as the process (an FMU left after fmi2Fatal may still log), and each instance
    gets callbacks of its own whose ``componentEnvironment`` is a key: FMI hands it back with
    every message, and pythonfmu does, so messages reach the run and instance that caused them
    even with several runs on several threads.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._queues: dict[int, deque] = {}
        self._next_key = 1
        self._callback = fmi2CallbackLoggerTYPE(self._log)
        self._allocate = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._free = fmi2CallbackFreeMemoryTYPE(free)
        self._proxy = None

    def register(self) -> None:
        """(Re)install the callback behind fmpy's proxy (another fmpy user may have replaced it)."""
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._callback
        addLoggerProxy(ctypes.byref(callbacks))
        self._proxy = callbacks.logger  # now the native proxy, which calls self._callback

    def callbacks(self, queue=None) -> tuple[fmi2CallbackFunctions, deque, int]:
        """Callbacks for one new instance, the queue its messages go to, and its key.

        ``queue`` (anything with ``append``) receives the messages; default: the last 20.
        """
        with self._lock:
            key = self._next_key
            self._next_key += 1
            queue = self._queues[key] = deque(maxlen=20) if queue is None else queue
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._proxy
        callbacks.allocateMemory = self._allocate
        callbacks.freeMemory = self._free
        callbacks.componentEnvironment = key
        return callbacks, queue, key

    def release(self, key: int) -> None:
        with self._lock:
            self._queues.pop(key, None)

    def _log(self, environment, instance_name, status, category, message):
        queue = self._queues.get(environment or 0)
        if queue is not None:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            queue.append(f"[{label}] {message.decode('utf-8', 'replace')}")


_ROUTER = _LogRouter()
_LOAD_LOCK = threading.Lock()
#: instances left after fmi2Fatal: never freed (FMI 2.0, 2.1.3), their callbacks kept alive
_ABANDONED: list = []


class _Instance:
    """One FMU instance: its FMI calls, its input and output buffers."""

    def __init__(self, component: Component, info: ModelInfo, unzip_dir: str, multiple: int, step: float):
        self.name = component.name
        self.info = info
        self.multiple = multiple
        self.step = multiple * step  # its communication step
        self.callbacks, self.log, self.log_key = _ROUTER.callbacks()
        with _LOAD_LOCK:  # fmpy changes the process's working directory while it loads a library
            self.fmu = FMU2Slave(
                guid=info.guid,
                unzipDirectory=unzip_dir,
                modelIdentifier=info.model_identifier,
                instanceName=component.name,
            )
        self.functions = {}  # FMI function name -> ctypes function, resolved on first use
        self.instantiated = False
        self.initialized = False
        self.failed = False
        self.fatal = False
        # outputs: one buffer per type, refreshed after every step
        self.outputs = {
            t: [p for p in info.ports.values() if p.causality == "output" and p.type == t] for t in _TYPES
        }
        self.out_vr = {
            t: (fmi2ValueReference * len(ps))(*(p.value_reference for p in ps))
            for t, ps in self.outputs.items()
        }
        self.out_values = {t: (_CTYPES[t] * len(ps))() for t, ps in self.outputs.items()}
        self.inputs = {}  # type -> (vr array, value array, [(source values, index)])

    def call(self, name: str, time: float, *args):
        """Call ``fmi2<name>`` of this instance; any status but OK raises SimulationError.

        The function is the one fmpy loaded and typed (``fmu.dll``), called without fmpy's
        per-call wrapper: the status is checked here, warnings included.
        """
        function = self.functions.get(name)
        if function is None:
            function = self.functions[name] = getattr(self.fmu.dll, "fmi2" + name)
        status = function(self.fmu.component, *args)
        if status != 0:
            self.failed = True
            self.fatal = status >= 4
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            message = "the FMU did not return OK"
            raise SimulationError(message, self.name, "fmi2" + name, time, label, self.log)

    def instantiate(self, start_time: float, stop_time: float):
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception as error:  # fmpy raises a plain Exception for a NULL instance
            raise SimulationError(
                str(error), self.name, "fmi2Instantiate", start_time, "NULL", self.log
            ) from None
        self.instantiated = True
        self.call("SetupExperiment", start_time, 0, 0.0, start_time, 1, stop_time)

    def set_parameters(self, parameters: Mapping, time: float):
        for name, value in parameters.items():
            port = self.info.ports[name]
            vr = (fmi2ValueReference * 1)(port.value_reference)
            if port.type == "String":
                self.call("SetString", time, vr, 1, (ctypes.c_char_p * 1)(value.encode()))
            else:
                self.call("Set" + port.type, time, vr, 1, (_CTYPES[port.type] * 1)(value))

    def read_outputs(self, time: float):
        for t in _TYPES:
            if self.outputs[t]:
                self.call("Get" + t, time, self.out_vr[t], len(self.outputs[t]), self.out_values[t])

    def write_inputs(self, time: float):
        for t, (vr, values, sources) in self.inputs.items():
            for i, (buffer, j) in enumerate(sources):
                values[i] = buffer[j]
            self.call("Set" + t, time, vr, len(sources), values)

    def free(self):
        """Terminate and free the instance, and unload its library.

        After fmi2Fatal no further call is allowed (FMI 2.0, 2.1.3), fmi2FreeInstance included:
        the instance is left as it is. With pythonfmu 0.7.0 this is also what keeps the process
        alive: its fatal path already released the slave's Python objects, and freeing the
        instance releases them a second time, which corrupts the interpreter (a segmentation
        fault at a later garbage collection, measured here).
        """
        if self.fatal:
            _ABANDONED.append(self)  # its callbacks must outlive it
            return
        _ROUTER.release(self.log_key)
        if self.instantiated:
            try:
                if self.initialized and not self.failed:
                    self.fmu.fmi2Terminate(self.fmu.component)
            except FMICallException:
                pass  # the run has already succeeded or failed; freeing must go on
            finally:
                self.fmu.fmi2FreeInstance(self.fmu.component)
                self.instantiated = False
        self.fmu.freeLibrary()


def simulate(
    system: System,
    experiment: Experiment | None = None,
    build_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Result:
    """Co-simulate ``system`` over ``experiment``.

    Parameters
    ----------
    system, experiment
        What to run and how (validated before any FMU is instantiated).
    build_dir
        Where built-in models are built (default ``build/fmus``, or ``$ROBOTRACK_BUILD_DIR``).
    progress
        Called as ``progress(done_steps, total_steps)`` every 1000 macro steps.

    Returns
    -------
    Result
        The recorded outputs.

    Raises
    ------
    ScenarioError
        The system or experiment is invalid (nothing has run).
    SimulationError
        An FMI call failed; ``error.result`` holds the rows recorded until then.

    Examples
    --------
    >>> from orchestrator import default_system, Experiment, simulate
    >>> result = simulate(default_system(), Experiment(stop_time=1.5))
    >>> f"{result['plant.position'][-1] / 0.0254:.2f} in"
    '17.50 in'
    """
    experiment = Experiment() if experiment is None else experiment
    paths = resolve_fmus(system, build_dir)
    models = {name: model_info(path) for name, path in paths.items()}
    for name, info in models.items():
        if info.fmi_version != "2.0":
            raise ScenarioError(
                f"component {name}: {info.path.name} is an FMI {info.fmi_version} FMU; this master runs "
                "FMI 2.0 co-simulation FMUs (FMI 3.0: orchestrator.interop.fmi3.simulate_fmi3)"
            )
    multiples = validate(system, experiment, models)
    for message in step_warnings(system, experiment, models, multiples):
        warnings.warn(message, StepSizeWarning, stacklevel=2)
    parameters = parameter_values(system, models)
    if experiment.algorithm == "gauss-seidel":
        order = list(experiment.order) if experiment.order else gauss_seidel_order(system, models)
    else:
        order = system.names()

    start, h = float(experiment.start_time), float(experiment.step_size)
    n_steps, every = experiment.n_steps, experiment.output_every
    extracted = {}
    instances: dict[str, _Instance] = {}
    columns = []
    rows = np.zeros(0)
    n_rows = 0
    _ROUTER.register()
    try:
        for component in system.components:
            path = paths[component.name]
            if path not in extracted:
                extracted[path] = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="robotrack_fmu_"))
            instances[component.name] = _Instance(
                component, models[component.name], extracted[path], multiples[component.name], h
            )
        _connect(system, instances)
        for component in system.components:
            instance = instances[component.name]
            instance.instantiate(start, float(experiment.stop_time))
            instance.call("EnterInitializationMode", start)
            instance.set_parameters(component.parameters, start)
        _initialize(system, instances, start)
        for name in order:
            instances[name].call("ExitInitializationMode", start)
            instances[name].initialized = True
        for instance in instances.values():
            instance.read_outputs(start)

        columns = [(name, t, i, port) for name in system.names()
                   for t in _TYPES for i, port in enumerate(instances[name].outputs[t])]  # fmt: skip
        dtype = [("time", np.float64)] + [(f"{name}.{port.name}", _NUMPY[t]) for name, t, _, port in columns]
        rows = np.zeros(n_steps // every + 1, dtype=dtype)
        buffers = [(instances[name].out_values[t], i) for name, t, i, _ in columns]

        def record(time):
            nonlocal n_rows
            rows[n_rows] = (time, *(buffer[i] for buffer, i in buffers))
            n_rows += 1

        record(start)
        sequence = [instances[name] for name in order]
        jacobi = experiment.algorithm == "jacobi"
        for step in range(n_steps):
            t = start + step * h
            due = [instance for instance in sequence if step % instance.multiple == 0]
            if jacobi:
                for instance in due:
                    instance.write_inputs(t)
            for instance in due:
                # a slow component's last step ends on the stop time, not beyond it
                size = instance.step if step + instance.multiple <= n_steps else (n_steps - step) * h
                if not jacobi:
                    instance.write_inputs(t)
                instance.call("DoStep", t, t, size, fmi2True)
                if not jacobi:
                    instance.read_outputs(t + size)
            if jacobi:
                for instance in due:
                    instance.read_outputs(t + instance.step)
            if (step + 1) % every == 0:
                record(start + (step + 1) * h)
            if progress is not None and (step + 1) % 1000 == 0:
                progress(step + 1, n_steps)
    except SimulationError as error:
        error.result = _result(rows[:n_rows], columns, order, experiment, parameters)
        raise
    finally:
        for instance in instances.values():
            instance.free()
        for folder in extracted.values():
            shutil.rmtree(folder, ignore_errors=True)
    return _result(rows, columns, order, experiment, parameters)


def _initialize(system: System, instances: Mapping[str, _Instance], start: float) -> None:
    """Exchange the initial values in initialization mode, in dependency order, with real values.

    An instance's inputs are written once every instance feeding it has had its outputs read;
    its outputs are read once its inputs are written, or at once if its InitialUnknowns say they
    depend on no input. So an FMU whose initial outputs follow its inputs gets the initial
    values of its sources, not zeros. A loop of such dependencies (an algebraic loop at
    initialization) is broken at the first component of the system, with a warning.
    """
    names = system.names()
    sources = {name: set() for name in names}
    for connection in system.connections:
        sources[connection.target.partition(".")[0]].add(connection.source.partition(".")[0])
    read, written = set(), set()
    while len(read) < len(names) or len(written) < len(names):
        progress = False
        for name in names:
            instance = instances[name]
            if name not in written and sources[name] <= read:
                instance.write_inputs(start)
                written.add(name)
                progress = True
            if name not in read and (name in written or not instance.info.initial_outputs_depend_on_inputs()):
                instance.read_outputs(start)
                read.add(name)
                progress = True
        if not progress:
            stuck = next(name for name in names if name not in read)
            warnings.warn(
                f"initialization: the initial outputs of {sorted(set(names) - read)} depend on each other's "
                f"(an algebraic loop); {stuck}'s outputs are read before its inputs are set",
                InitializationWarning,
                stacklevel=3,
            )
            instances[stuck].read_outputs(start)
            read.add(stuck)


def _result(rows, columns, order, experiment, parameters) -> Result:
    units = {"time": "s"} | {f"{name}.{port.name}": port.unit for name, _, _, port in columns}
    return Result(rows, units, tuple(order), experiment.algorithm, parameters)


def parameter_values(system: System, models: Mapping[str, ModelInfo]) -> dict[str, dict[str, object]]:
    """Each component's parameters as run: the scenario's values over the FMU's start values."""
    parse = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1"), "String": str}
    values = {}
    for component in system.components:
        ports = models[component.name].ports.values()
        start = {
            p.name: parse[p.type](p.start)
            for p in ports
            if p.causality == "parameter" and p.start is not None
        }
        values[component.name] = start | dict(component.parameters)
    return values


def _connect(system: System, instances: Mapping[str, _Instance]) -> None:
    """Give each instance its input buffers, filled from its sources' output buffers."""
    grouped: dict[str, dict[str, list]] = {}
    for connection in system.connections:
        source_name, _, source_var = connection.source.partition(".")
        target_name, _, target_var = connection.target.partition(".")
        source, target = instances[source_name], instances[target_name]
        source_port = source.info.ports[source_var]
        target_port = target.info.ports[target_var]
        index = source.outputs[source_port.type].index(source_port)
        grouped.setdefault(target_name, {}).setdefault(target_port.type, []).append(
            (target_port.value_reference, source.out_values[source_port.type], index)
        )
    for name, by_type in grouped.items():
        for t, entries in by_type.items():
            vr = (fmi2ValueReference * len(entries))(*(e[0] for e in entries))
            values = (_CTYPES[t] * len(entries))()
            instances[name].inputs[t] = (vr, values, [(e[1], e[2]) for e in entries])
