"""One FMU instance as the master drives it: FMI 2.0 (fmpy's FMU2Slave) or FMI 3.0 (FMU3Slave).

The master (:mod:`orchestrator.engine.master`) sees one interface: start a run (instantiate or reset),
enter initialization mode with the experiment's times, set parameters, plan the calls of a macro
step, finish and free. :class:`Instance2` and :class:`Instance3` map it onto each version's C
API, which differ in these points (FMI 3.0, sections 2.2 and 4.2):

- FMI 3.0 has no ``SetupExperiment``: the start and stop times go to
  ``fmi3EnterInitializationMode``;
- its getters and setters take the number of values after the values (``nValues``; one per
  value reference for the scalars robotrack exchanges); their types are ``Float64``, ``Int32``,
  ``Boolean``, ``String`` for FMI 2.0's ``Real``, ``Integer``, ``Boolean``, ``String``;
- an FMI 3.0 ``Boolean`` is C's ``bool`` (one byte), an FMI 2.0 one an ``int``: the buffers of
  the exchange are typed per instance (:func:`orchestrator.engine.exchange.ctype`), and a Boolean
  connection between the versions is a copy with conversion;
- ``fmi3DoStep`` returns, besides its status, whether the FMU asks for event handling, to
  terminate, or returned early, and the last time it reached: robotrack instantiates without
  early return, and the status alone says whether the step was done (an FMU that asks to
  terminate is not told apart: none of robotrack's does);
- clocks (a run with ``clocks=True``, :mod:`orchestrator.engine.clocked`): an FMU with input
  clocks is instantiated with ``eventModeUsed``, is in event mode after
  ``fmi3ExitInitializationMode``, tells its clocks' intervals (``fmi3GetIntervalDecimal``) and
  is ticked in event mode (:meth:`Instance3.plan_tick`); every other instance is instantiated
  without event mode, as in a run without clocks;
- the log callback: FMI 3.0 passes the instance environment, the status, the category and a
  formatted message (no variadic arguments): :mod:`orchestrator.engine.fmilog` routes both kinds.

The status values are the same in both versions (OK 0, Warning 1, Discard 2, Error 3, Fatal 4),
and so is the rule after a fatal status: no further call, ``FreeInstance`` included.
"""

from __future__ import annotations

import ctypes
import os
import threading
import warnings
from collections.abc import Mapping
from pathlib import Path

from fmpy.fmi2 import FMU2Slave, fmi2True, fmi2ValueReference
from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3ValueReference

from ..errors import FMUWarning, SimulationError
from ..system.description import Component, ModelInfo
from .exchange import Layout, copy_value, ctype
from .fmilog import ROUTER as _ROUTER
from .fmilog import STATUS as _STATUS
from .fmilog import readable

_LOAD_LOCK = threading.Lock()
#: a NULL intermediateUpdate callback (robotrack asks for no intermediate update)
_NO_INTERMEDIATE_UPDATE = fmi3IntermediateUpdateCallback()
#: instances left after a fatal status: never freed (FMI 2.0, 2.1.3; FMI 3.0, 2.2.1), their
#: callbacks kept alive
_ABANDONED: list = []


class Instance2:
    """One FMI 2.0 instance: its library, its FMI calls, its state between runs.

    ``call`` is the checked way to call any FMI function. The macro step's calls are planned
    per run (:meth:`plan`) as ``(function, arguments)`` pairs on the library's untyped
    functions, with every argument a ctypes object of the FMI type, built once.
    """

    prefix = "fmi2"
    slave = FMU2Slave  # fmpy's class of the version's C API
    #: the FMI type names of the C API, by robotrack's (FMI 2.0) type names
    type_names = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}
    version = "2.0"

    def __init__(self, component: Component, info: ModelInfo, unzip_dir: str):
        self.name = component.name
        self.info = info
        self.multiple, self.step = 1, 0.0  # step multiple and communication step of the run
        self._callbacks()
        with _LOAD_LOCK:  # fmpy changes the process's working directory while it loads a library
            self.fmu = _load_library(self._load, info, unzip_dir, component.name)
        # The same library again (no second load), its functions without argument types. A
        # pythonfmu FMU (resources/slavemodule.txt) runs Python: it is called holding the GIL.
        python = (Path(unzip_dir) / "resources" / "slavemodule.txt").is_file()
        library = ctypes.PyDLL if python else ctypes.CDLL
        self.raw = library(self.fmu.dll._name, handle=self.fmu.dll._handle)
        self.functions = {}  # FMI function name -> fmpy's typed ctypes function, resolved on first use
        self.instantiated = self.initialized = self.failed = self.fatal = False
        self.warned = False  # a call returned a warning in this run (said once)
        self.used = False  # run since it was instantiated or reset: reset before the next run
        self.pre = self.stepping = self.plain = self.full = ()
        self.clocked = False  # FMI 3.0: instantiated with event mode, its clocks ticked by the master

    def _callbacks(self) -> None:
        self.callbacks, self.log, self.log_key = _ROUTER.callbacks()

    @classmethod
    def _load(cls, info: ModelInfo, unzip_dir: str, name: str):
        return cls.slave(
            guid=info.guid, unzipDirectory=unzip_dir, modelIdentifier=info.model_identifier, instanceName=name
        )

    def call(self, name: str, time: float, *args):
        """Call ``<prefix><name>`` of this instance; any status but OK and Warning raises
        SimulationError (:meth:`check`).

        The function is the one fmpy loaded and typed (``fmu.dll``), called without fmpy's
        per-call wrapper: the status is checked here.
        """
        function = self.functions.get(name)
        if function is None:
            function = self.functions[name] = getattr(self.fmu.dll, self.prefix + name)
        status = function(self.fmu.component, *args)
        if status != 0:
            self.check(status, self.prefix + name, time)

    def check(self, status: int, call: str, time: float) -> None:
        """What a call that returned ``status`` (not OK) leads to: a SimulationError; but a warning
        means the call was done (FMI 2.0, 2.1.3; the same in FMI 3.0): the run goes on, and the first
        warning of the run is said, with the FMU's log (an :class:`FMUWarning`)."""
        if status != 1:
            raise self.failure(status, call, time)
        if not self.warned:
            self.warned = True
            details = "".join(f"\n  {self.name} logged: {line}" for line in readable(self.log))
            message = f"{self.name}: {call} at t = {time!r} s returned Warning: the call was done and the run"
            warnings.warn(f"{message} goes on (said once per run){details}", FMUWarning, stacklevel=3)

    def failure(self, status: int, call: str, time: float) -> SimulationError:
        """Mark the instance failed (fatal for a fatal status) and return the error to raise."""
        self.failed = True
        self.fatal = self.fatal or status >= 4
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        return SimulationError("the FMU did not return OK", self.name, call, time, label, readable(self.log))

    def start(self, start_time: float, stop_time: float) -> None:
        """Instantiate the instance, or reset it if it has run."""
        self.log.clear()
        if self.instantiated and self.used:
            try:
                self.call("Reset", start_time)
            except SimulationError:
                if self.fatal:
                    raise
                self._free_instance()  # cannot reset: a new instance
                self.instantiated = False
        if not self.instantiated:
            try:
                self._instantiate()
            except Exception as error:  # fmpy raises a plain Exception for a NULL instance
                raise SimulationError(
                    str(error), self.name, f"{self.prefix}Instantiate", start_time, "NULL", readable(self.log)
                ) from None
            self.instantiated = True
        self.used = True
        self.initialized = self.failed = self.warned = False

    def _instantiate(self) -> None:
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def _free_instance(self) -> None:
        self.fmu.fmi2FreeInstance(self.fmu.component)

    def enter_initialization(self, start_time: float, stop_time: float) -> None:
        """Set up the experiment and enter initialization mode."""
        self.call("SetupExperiment", start_time, 0, 0.0, start_time, 1, stop_time)
        self.call("EnterInitializationMode", start_time)

    def _values(self, kind: str, values):
        """The ``(values, nValues)`` arguments of a getter or setter: FMI 2.0 has no nValues."""
        return (values,)

    def set_parameters(self, parameters: Mapping, time: float):
        for name, value in parameters.items():
            port = self.info.ports[name]
            vr = (fmi2ValueReference * 1)(port.value_reference)
            if port.type == "String":
                values = (ctypes.c_char_p * 1)(value.encode())
            else:
                values = (ctype(self.info, port.type) * 1)(value)
            self.call("Set" + self.type_names[port.type], time, vr, 1, *self._values(port.type, values))

    def _step_call(self, component, now: ctypes.c_double):
        return (self.raw.fmi2DoStep, (component, now, self.size, ctypes.c_int(fmi2True)))

    def plan(self, layout: Layout, now: ctypes.c_double) -> None:
        """The calls of a macro step, for this run: ``pre`` (copy and set the inputs),
        ``stepping`` (doStep), ``plain`` (get the connected outputs), ``full`` (get everything
        connected or recorded, and pass it on to the inputs read straight into)."""
        component = ctypes.c_void_p(self.fmu.component)
        self.size = ctypes.c_double(self.step)
        raw, prefix = self.raw, self.prefix
        self.pre = []
        for inputs in layout.inputs.get(self.name, ()):
            self.pre.extend((copy_value, (inputs.values, i, source, j)) for i, source, j in inputs.copies)
            setter = getattr(raw, f"{prefix}Set{self.type_names[inputs.type]}")
            n = ctypes.c_size_t(inputs.n)
            self.pre.append((setter, (component, inputs.vrs, n, inputs.values, *self._counted(n))))
        self.stepping = [self._step_call(component, now)]
        self.plain, self.full = [], []
        for reads in layout.reads.get(self.name, ()):
            getter = getattr(raw, f"{prefix}Get{self.type_names[reads.type]}")
            if reads.n_connected:
                if reads.direct is None:
                    destination = reads.stage
                else:
                    target, index = reads.direct
                    destination = ctypes.c_void_p(
                        ctypes.addressof(target) + index * ctypes.sizeof(target._type_)
                    )
                n = ctypes.c_size_t(reads.n_connected)
                self.plain.append((getter, (component, reads.vrs, n, destination, *self._counted(n))))
            n = ctypes.c_size_t(reads.n_all)
            self.full.append((getter, (component, reads.vrs, n, reads.stage, *self._counted(n))))
            if reads.direct is not None:
                self.full.append((copy_value, (*reads.direct, reads.stage, 0)))

    def _counted(self, n: ctypes.c_size_t) -> tuple:
        """The trailing ``nValues`` of a planned getter or setter call (FMI 3.0 only)."""
        return ()

    def execute(self, calls, time: float) -> None:
        """Run planned calls outside the macro step loop (initialization), checking each."""
        for function, arguments in calls:
            if status := function(*arguments):
                self.check(status, function.__name__, time)

    def write_inputs(self, time: float):
        self.execute(self.pre, time)

    def read_outputs(self, time: float):
        self.execute(self.full, time)

    def finish(self) -> None:
        """End a run: terminate, unless it failed (then only a reset or a free is allowed)."""
        if self.initialized and not self.failed:
            try:
                self.call("Terminate", 0.0)
            except SimulationError:
                pass  # the run has already succeeded or failed; it is marked failed, a reset follows
        self.initialized = False

    def free(self):
        """Terminate and free the instance, and unload its library.

        After a fatal status no further call is allowed (FMI 2.0, 2.1.3), FreeInstance included:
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
                self.finish()
            finally:
                self._free_instance()
                self.instantiated = False
        self.fmu.freeLibrary()


class Instance3(Instance2):
    """One FMI 3.0 co-simulation instance (the module docstring lists what differs)."""

    prefix = "fmi3"
    slave = FMU3Slave
    type_names = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    version = "3.0"

    def _callbacks(self) -> None:
        self.callbacks, self.log, self.log_key = _ROUTER.callbacks3()

    def _instantiate(self) -> None:
        fmu = self.fmu
        resources = str(Path(fmu.unzipDirectory) / "resources") + "/"
        component = fmu.fmi3InstantiateCoSimulation(
            fmu.instanceName.encode(), fmu.guid.encode(), resources.encode(),
            False, True, self.clocked, False,  # invisible, logging on, event mode if clocked, no early return
            (fmi3ValueReference * 0)(), 0, self.log_key, self.callbacks, _NO_INTERMEDIATE_UPDATE,
        )  # fmt: skip
        if not component:
            raise Exception("fmi3InstantiateCoSimulation returned NULL")
        fmu.component = component

    def _free_instance(self) -> None:
        self.fmu.fmi3FreeInstance(self.fmu.component)

    def enter_initialization(self, start_time: float, stop_time: float) -> None:
        self.call("EnterInitializationMode", start_time, False, 0.0, start_time, True, stop_time)

    def _values(self, kind: str, values):
        return (values, 1)

    def _counted(self, n: ctypes.c_size_t) -> tuple:
        return (n,)

    def _step_call(self, component, now: ctypes.c_double):
        self.event, self.terminate, self.early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
        self.reached = ctypes.c_double()
        pointers = (
            ctypes.c_void_p(ctypes.addressof(x))
            for x in (self.event, self.terminate, self.early, self.reached)
        )
        return (self.raw.fmi3DoStep, (component, now, self.size, ctypes.c_bool(True), *pointers))

    def clock_intervals(self, time: float) -> dict[str, float]:
        """The intervals of the instance's input clocks [s], by clock name (fmi3GetIntervalDecimal,
        after initialization); an interval that is not a positive finite number is an error."""
        n = len(self.info.clocks)
        vrs = (fmi3ValueReference * n)(*self.info.clocks.values())
        intervals, qualifiers = (ctypes.c_double * n)(), (ctypes.c_int * n)()
        component = ctypes.c_void_p(self.fmu.component)
        status = self.raw.fmi3GetIntervalDecimal(component, vrs, ctypes.c_size_t(n), intervals, qualifiers)
        if status != 0:
            self.check(status, "fmi3GetIntervalDecimal", time)
        told = dict(zip(self.info.clocks, intervals, strict=True))
        for name, interval in told.items():
            if not (0.0 < interval < float("inf")):
                raise SimulationError(
                    f"clock {name} has the interval {interval!r} s: a periodic clock's interval must be a "
                    "positive finite number",
                    self.name, "fmi3GetIntervalDecimal", time, "bad interval", readable(self.log),
                )  # fmt: skip
        return told

    def plan_tick(self, enter: bool) -> tuple[list, tuple, list, list]:
        """The calls of one tick of every input clock, after :meth:`plan`, as ``(before, update,
        after, flags)``: before, enter event mode (unless ``enter`` is false: the first tick, in
        the event mode that initialization ends in), set the inputs and activate the clocks;
        ``update``, fmi3UpdateDiscreteStates (called again while the FMU asks for it) whose results
        are ``flags`` (kept with the plan: the call writes into them); after, enter step mode and
        get the connected outputs."""
        component = ctypes.c_void_p(self.fmu.component)
        raw = self.raw
        n = len(self.info.clocks)
        vrs = (fmi3ValueReference * n)(*self.info.clocks.values())
        active = (ctypes.c_bool * n)(*([True] * n))
        # fmi3UpdateDiscreteStates's results: discreteStatesNeedUpdate, terminateSimulation,
        # nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged,
        # nextEventTimeDefined, nextEventTime
        flags = [ctypes.c_bool() for _ in range(5)] + [ctypes.c_double()]
        pointers = tuple(ctypes.c_void_p(ctypes.addressof(x)) for x in flags)
        before = [(raw.fmi3EnterEventMode, (component,))] if enter else []
        before += [*self.pre, (raw.fmi3SetClock, (component, vrs, ctypes.c_size_t(n), active))]
        update = (raw.fmi3UpdateDiscreteStates, (component, *pointers))
        after = [(raw.fmi3EnterStepMode, (component,)), *self.plain]
        return before, update, after, flags


def _load_library(load, info: ModelInfo, unzip_dir: str, name: str):
    """``load(info, unzip_dir, name)``: fmpy's slave, which loads the FMU's library, in the working
    folder the call was made in; a library that does not load is a :class:`SimulationError` that
    names the FMU and says what the loader said.

    fmpy changes into the library's folder to load it and raises before changing back when the
    loader refuses it; that folder is deleted with the extracted FMU, and the process would be
    left in a folder that no longer exists (every relative path failing from then on).
    """
    folder = os.getcwd()
    try:
        return load(info, unzip_dir, name)
    except Exception as error:  # fmpy raises a plain Exception: no library file, or the loader's refusal
        loader = error.__context__ if isinstance(error.__context__, OSError) else error
        reason = str(loader).replace(os.path.join(unzip_dir, ""), "")  # paths inside the FMU
        raise SimulationError(
            f"the binary of {info.path} cannot be loaded: {reason}", name, "load", None, "not loaded"
        ) from None
    finally:
        os.chdir(folder)


def load_instance(component: Component, info: ModelInfo, unzip_dir: str) -> Instance2:
    """The instance of ``component`` for its FMU's FMI version (``info.fmi_version``)."""
    return (Instance3 if info.fmi_version.startswith("3") else Instance2)(component, info, unzip_dir)
