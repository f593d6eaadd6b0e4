"""The co-simulation master on fmpy: fixed communication step, Gauss-Seidel or Jacobi.

Coupling schemes (one macro step from ``t = start + k*h``, ``k`` an integer counter):

- **Gauss-Seidel**: the components step one after the other in a fixed order; each one first
  takes the newest outputs of its sources, including those computed earlier in the same macro
  step. The order is given, or derived from the connection graph, the outputs' declared
  dependencies and which components sample their inputs
  (:func:`orchestrator.system.description.gauss_seidel_order`). For the robot track,
  servo -> plant -> trajectory at ``h = T`` reproduces the sampled-data loop exactly: the
  servo samples the plant and the command at ``t_k`` and its torque drives the plant over
  ``[t_k, t_k + T)``. A cycle with an in-position check, where the generator samples the
  plant's position too, gets servo -> trajectory -> plant.
- **Jacobi**: every component takes its inputs from the outputs at ``t``, then all step. The
  plant then sees the servo's torque one macro step late: one step of delay between servo and
  plant, as any parallel (Jacobi) master adds.

Any communication step: the servo and the trajectory generator take every sample instant of a
step (SPEC section 6). When ``h`` is not ``sample_time / n`` the run goes on, with a
:class:`StepSizeWarning` that says what the step does to the loop.

A component with a step multiple ``m`` steps every ``m`` macro steps with a step of ``m*h``
(multi-rate); its last step is cut to end on the stop time. Results are recorded every
``output_every`` macro steps, at ``time = start + k*h`` exactly, as a structured array with
``time`` first and one ``instance.variable`` column per recorded variable: every output by
default, or the variables named in ``output``. They are kept in memory (:class:`Result`), or
written to a CSV file as they are computed (``csv=``: for long runs; the file is renamed into
place when the run ends).

Two ways to run. :func:`simulate` runs once: it extracts the FMUs, loads and instantiates them,
runs, and frees everything. A :class:`Simulator` does the extracting, loading and instantiating
once (for a pythonfmu FMU instantiating executes its slave module anew: most of a short run's
cost); each :meth:`Simulator.run` resets the instances (``fmi2Reset``), which for a pythonfmu
FMU creates a new slave object from the loaded class, and runs again, with the parameters given.
An instance left after ``fmi2Fatal`` is never called again: the next run instantiates a new one.

What a macro step does (docs/performance.md; the buffers and plans are laid out in
:mod:`orchestrator.engine.exchange`): it reads only the outputs that feed a connection
(one ``fmi2Get<Type>`` per instance and type; a lone connected output that drives a lone input
is read straight into that input's buffer) and, at the output interval only, everything recorded
or connected, into one buffer that is copied into the rows at once. The FMI functions of the
step are planned once per run as calls with ctypes arguments built once; a run of macro steps is
made by the C loop of :mod:`orchestrator.engine.stepper` where it is built (the same calls, arguments
and times, with no Python between them), else by the Python loop below, through ctypes with no
per-call conversion. A pythonfmu FMU, which runs Python, is called without releasing the GIL
that it would take back at once.

Initialization: every instance is instantiated (or reset), enters initialization mode and gets
its parameters; then the initial values are exchanged in dependency order (:func:`_initialize`),
every instance leaves initialization mode (in the stepping order) and its outputs are read for
the first row.

Concurrency: several runs may go on at once on threads of one process, each with its own
:func:`simulate` or :class:`Simulator` (one simulator runs one run at a time): the log messages
of each instance reach its own run (:class:`_LogRouter`), and the FMUs' libraries are loaded one
at a time (fmpy changes the process's working directory while it loads one). A concurrent
``fmpy.simulate_fmu`` in the same process replaces fmpy's one logger proxy; each run reinstalls
it when it starts.

FMI 2.0 and FMI 3.0: each instance is driven through its FMU's own C API
(:mod:`orchestrator.engine.instances`: fmpy's FMU2Slave or FMU3Slave, with the differences listed
there), with the same semantics, the same step counter, the same errors and the same rows; a
system may mix both versions (an FMI 2.0 servo driving an FMI 3.0 plant), the connections
checked across them (Float64 as Real, Int32 as Integer, Boolean; units). The built-in models are
FMI 2.0 unless ``fmi_version=3`` asks for their FMI 3.0 twins.

Every FMI call is checked: a status other than OK becomes a :class:`SimulationError` naming the
component, the call, the time and the FMU's last log messages. A failure mid-run keeps the rows
computed so far (``error.result``). A warning (fmi2Warning, fmi3Warning) is not a failure: the
call was done (FMI 2.0, 2.1.3), the run goes on, and the first one of each instance in a run is
said as an :class:`orchestrator.errors.FMUWarning` with the FMU's log messages. FMUs are freed
in every case (by :func:`simulate`, or by :meth:`Simulator.close`).
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import threading
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import extract

from ..builder.catalogue import check_fmi_version, check_native, resolve_fmus
from ..errors import InitializationWarning, Interrupted, SimulationError
from ..system.description import (
    Component,
    Experiment,
    StepSizeWarning,
    System,
    gauss_seidel_order,
    model_info,
    parameter_values,
    step_warnings,
    validate,
)
from .clocked import check_clocked_experiment, check_clocks, run_clocked
from .exchange import NUMPY, copy_value, lay_out, planner, recorded_ports
from .fmilog import ROUTER as _ROUTER
from .instances import Instance2, load_instance
from .interrupt import CHECK_EVERY, deferred, interrupted, requested
from .realtime import Link, pacer_of
from .rows import Result, Rows
from .stepper import compile_calls


class Simulator:
    """A system's FMUs, loaded once, for many runs.

    Parameters
    ----------
    system, experiment
        What to run and how (validated at once; a run may take other parameters and another
        experiment).
    build_dir
        Where built-in models are built (default ``$ROBOTRACK_BUILD_DIR``, else the user cache,
        ``~/.cache/robotrack/fmus``: :func:`orchestrator.builder.build.default_build_dir`).
    output
        The recorded variables, ``"instance.variable"`` names in column order (fmpy's
        ``output``); default: every output of every instance.
    fmi_version
        The FMI version of the built-in models (2, the default, or 3: their FMI 3.0 twins,
        :mod:`orchestrator.builder.build3`). A component that names an .fmu file runs that file, of
        either version: a system may mix FMI 2.0 and FMI 3.0 FMUs.
    native
        Run the built-in models' native C twins (:mod:`orchestrator.builder.native`, built with the
        machine's C compiler): the same rows, bit for bit, with no Python in the FMUs.
    clocks
        Tick the FMI 3.0 input clocks (:mod:`orchestrator.engine.clocked`): each FMU that has
        them runs in event mode and the master stops at every tick, whatever the communication
        step. The built-in models' clocked twins are the native FMI 3.0 ones (``fmi_version=3,
        native=True``: the servo and the trajectory generator tick at their sample time). Needs
        the Gauss-Seidel algorithm and no step multiple; refused if no FMU has a clock.

    The constructor extracts the FMUs and loads their libraries; the first :meth:`run`
    instantiates them, each later one resets them (``fmi2Reset``) and runs with the same
    bits as fresh instances. :meth:`close` (or the ``with`` block) frees everything. One
    simulator runs one run at a time: give each thread its own.

    Examples
    --------
    >>> from orchestrator import Experiment, Simulator, default_system
    >>> with Simulator(default_system(), Experiment(stop_time=1.5), output=["plant.position"]) as sim:
    ...     finals = [sim.run({"servo.kd": kd})["plant.position"][-1] for kd in (0.96, 1.92)]
    >>> [f"{x / 0.0254:.2f} in" for x in finals]
    ['17.50 in', '17.50 in']
    """

    def __init__(
        self,
        system: System,
        experiment: Experiment | None = None,
        *,
        build_dir: Path | None = None,
        output: Sequence[str] | None = None,
        fmi_version: int = 2,
        native: bool = False,
        clocks: bool = False,
    ):
        self.system = system
        self.experiment = Experiment() if experiment is None else experiment
        self.fmi_version = check_fmi_version(fmi_version)
        self.native = check_native(native)
        self._paths = resolve_fmus(system, build_dir, fmi_version, self.native)
        self._models = {name: model_info(path) for name, path in self._paths.items()}
        validate(system, self.experiment, self._models)
        self.clocks = check_clocks(clocks, system, self._models)
        self._recorded = recorded_ports(system, self._models, output)
        self._layout = lay_out(system, self._models, self._recorded)
        self._dtype = np.dtype(
            [("time", np.float64)]
            + [(f"{name}.{port.name}", NUMPY[port.type]) for name, port in self._recorded]
        )
        self._units = {"time": "s"} | {f"{name}.{port.name}": port.unit for name, port in self._recorded}
        self._lock = threading.Lock()
        self._extracted: dict[Path, str] = {}
        self._instances: dict[str, Instance2] = {}
        self._closed = False
        self._calls = (0, 0)  # FMI calls of a macro step in the last run: without and with recording
        self._tables = ()  # the C loop's tables of the last run (none: the Python loop ran it)
        _ROUTER.register()
        try:
            with deferred():  # Ctrl-C waits until the libraries are loaded (orchestrator.engine.interrupt)
                for component in system.components:
                    path = self._paths[component.name]
                    if path not in self._extracted:
                        self._extracted[path] = _extraction_folder()  # deleted by close()
                        extract(str(path), unzipdir=self._extracted[path])
                    self._instances[component.name] = self._load(component)
        except BaseException:
            self.close()
            raise

    def _load(self, component: Component) -> Instance2:
        folder = self._extracted[self._paths[component.name]]
        instance = load_instance(component, self._models[component.name], folder)
        instance.clocked = component.name in self.clocks
        return instance

    @property
    def columns(self) -> tuple[str, ...]:
        """The columns of every result: ``time``, then the recorded variables."""
        return self._dtype.names

    @property
    def _loop(self) -> str:
        """Which loop made the last run's macro steps: "C" or "Python"."""
        return "C" if self._tables else "Python"

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Free the instances and their libraries, and delete the extracted FMUs."""
        with self._lock, deferred():
            if self._closed:
                return
            self._closed = True
            self._tables = ()  # they point into the instances' buffers
            try:
                for instance in self._instances.values():
                    instance.free()
            finally:
                for folder in self._extracted.values():
                    _delete_folder(folder)

    def run(
        self,
        parameters: Mapping[str, object] | None = None,
        *,
        experiment: Experiment | None = None,
        progress: Callable[[int, int], None] | None = None,
        csv: str | Path | None = None,
        real_time: float | None = None,
        live: Link | None = None,
        tuning: Sequence[tuple[float, str, float]] = (),
    ) -> Result:
        """Run once.

        Parameters
        ----------
        parameters
            ``{"instance.parameter": value}`` over the system's own (as
            :meth:`System.with_parameters`); they hold for this run only.
        experiment
            This run's experiment (default: the simulator's).
        progress
            Called as ``progress(done_steps, total_steps)`` every 1000 macro steps.
        csv
            Write the rows to this CSV file as they are computed (``files.write_csv``'s
            format), holding at most :data:`orchestrator.engine.rows.CSV_CHUNK_ROWS` in memory:
            for long runs. The file appears when the run ends, under a temporary name until then.
            Default: the rows stay in memory (``result.rows``).
        real_time
            Pace the run to the wall clock: communication point ``t`` is reached ``(t - start) /
            real_time`` of wall time after the start (1: real time; 10: ten times faster). A run
            that falls behind catches up and never skips a step: the rows are the unpaced run's.
            ``result.lateness`` says how it kept time (:mod:`orchestrator.engine.realtime`).
            Default None: unpaced, as fast as it goes.
        live
            A live link for a paced run (:class:`orchestrator.engine.realtime.Link`: the OPC UA
            server of :mod:`orchestrator.live`): it is given the recorded values while the run
            goes on, and the values of tunable parameters to set at the next communication point.
        tuning
            ``(time, "instance.parameter", value)`` entries: set a tunable parameter (declared
            ``variability="tunable"``, as the servo's kp, kd, ki) before the first macro step
            that starts at or after ``time`` (a live session replayed). Every change made is in
            ``result.changes``, with its time.

        Returns
        -------
        Result
            The recorded rows (in ``rows``, or in the file ``csv``).

        Raises
        ------
        ScenarioError
            The parameters or the experiment are invalid (nothing has run).
        SimulationError
            An FMI call failed; ``error.result`` holds the rows recorded until then (with
            ``csv``: written to the file, unless there are none).
        orchestrator.errors.Interrupted
            Ctrl-C, inside :func:`orchestrator.engine.interrupt.stopping_on_sigint`: the run stopped
            between two macro steps; ``error.result`` holds the rows until then (as above),
            ``error.time`` the last one's time.
        """
        return self._run(parameters, experiment, progress, csv, stacklevel=3, real_time=real_time, live=live,
                         tuning=tuning)  # fmt: skip

    def _run(self, parameters, experiment, progress, csv, stacklevel: int, real_time=None, live=None,
             tuning=()) -> Result:  # fmt: skip
        if not self._lock.acquire(blocking=False):
            raise RuntimeError(
                "this Simulator is running already: one run at a time, one simulator per thread"
            )
        try:
            if self._closed:
                raise RuntimeError("this Simulator is closed")
            experiment = self.experiment if experiment is None else experiment
            system = self.system.with_parameters(parameters) if parameters else self.system
            multiples = validate(system, experiment, self._models)
            if self.clocks:
                check_clocked_experiment(experiment, multiples, real_time, live, tuning)
            for message in step_warnings(system, experiment, self._models, multiples, skip=self.clocks):
                warnings.warn(message, StepSizeWarning, stacklevel=stacklevel)
            if experiment.algorithm == "gauss-seidel":
                order = (
                    list(experiment.order) if experiment.order else gauss_seidel_order(system, self._models)
                )
            else:
                order = system.names()
            used = parameter_values(system, self._models)
            pacer = pacer_of(self, system, experiment, used, real_time, live, tuning)
            if requested():  # Ctrl-C before the run: nothing to keep
                raise interrupted()
            rows = Rows(self, experiment, order, used, csv)
            try:
                if live is not None:
                    outputs = {f"{name}.{port.name}": (port.type, port.unit) for name, port in self._recorded}
                    live.open(outputs, pacer.tunable)
                with deferred():  # no FMU call is interrupted: the loop looks at the flag
                    self._simulate(system, experiment, order, multiples, progress, rows, pacer)
                if live is not None:
                    pacer.finish(rows.last_time())
            except (SimulationError, Interrupted) as error:
                error.result = rows.result(keep=True)
                if pacer is not None:
                    error.result.lateness, error.result.changes = pacer.summary(), tuple(pacer.changes)
                if isinstance(error, Interrupted):
                    error.time = rows.last_time()
                raise
            except BaseException:
                rows.result(keep=False)
                raise
            finally:
                if live is not None:
                    live.close()
            result = rows.result(keep=True)
            if pacer is not None:
                result.lateness, result.changes = pacer.summary(), tuple(pacer.changes)
            return result
        finally:
            self._lock.release()

    def _simulate(self, system, experiment, order, multiples, progress, rows, pacer=None) -> None:
        start, h = float(experiment.start_time), float(experiment.step_size)
        n, every = experiment.n_steps, experiment.output_every
        instances = self._instances
        _ROUTER.register()
        try:
            for component in system.components:
                if instances[component.name].fatal:  # never called again: a new instance
                    instances[component.name].free()
                    instances[component.name] = self._load(component)
            now = ctypes.c_double(start)
            for component in system.components:
                instance = instances[component.name]
                instance.multiple = multiples[component.name]
                instance.step = instance.multiple * h
                instance.start(start, float(experiment.stop_time))
                instance.enter_initialization(start, float(experiment.stop_time))
                instance.set_parameters(component.parameters, start)
                instance.plan(self._layout, now)
            _initialize(system, instances, start)
            for name in order:
                instances[name].call("ExitInitializationMode", start)
                instances[name].initialized = True
            for name in system.names():
                instances[name].read_outputs(start)
            rows.record()
            # a run with a Pacer: pieces of one macro step, the pacer between two (engine.realtime)
            stride = CHECK_EVERY if pacer is None else 1
            if pacer is not None:
                pacer.begin()

            sequence = [instances[name] for name in order]
            owner = {}  # the arguments of each planned call -> its instance
            for instance in sequence:
                for _, arguments in (*instance.pre, *instance.stepping, *instance.plain, *instance.full):
                    owner[id(arguments)] = instance
            plan = planner(sequence, experiment.algorithm == "jacobi")
            if self.clocks:  # the loop that stops at every tick (orchestrator.engine.clocked)
                self._calls = (0, 0)

                def checked(status, function, arguments, time):
                    owner[id(arguments)].check(status, function.__name__, time)

                loop = run_clocked(sequence, plan, start, h, n, every, now, rows, checked, progress)
                self._tables = (True,) if loop == "C" else ()
                return
            everyone = tuple(range(len(sequence)))
            uniform = all(instance.multiple == 1 for instance in sequence)
            plain, recording = plan(everyone, False), plan(everyone, True)
            self._calls = tuple(sum(f is not copy_value for f, _ in calls) for calls in (plain, recording))

            def due(k: int, record: bool):  # multi-rate: who steps at macro step k, and how far
                chosen = tuple(i for i, instance in enumerate(sequence) if k % instance.multiple == 0)
                for i in chosen:
                    instance = sequence[i]
                    if instance.multiple > 1:  # a slow component's last step ends on the stop time
                        fits = k + instance.multiple <= n
                        instance.size.value = instance.step if fits else (n - k) * h
                return plan(chosen, record)

            def check(status, function, arguments, k):  # a call that did not return OK, at step k
                instance = owner[id(arguments)]
                t = start + k * h
                if function.__name__[4:].startswith("Get"):  # fmi2Get..., fmi3Get...
                    # the outputs' time: the end of the instance's last step, which began at the
                    # macro step k0 <= k (k0 < k: a slow instance that did not step in this one)
                    t = start + (k - k % instance.multiple) * h + instance.size.value
                instance.check(status, function.__name__, t)  # raises, but for a warning

            # the C loop's tables of the plain and the recorded step (None: the Python loop runs it)
            fast_plain, fast_recording = (
                (compile_calls(plain), compile_calls(recording)) if uniform else (None, None)
            )
            self._tables = tuple(table for table in (fast_plain, fast_recording) if table is not None)

            def stopped(step, calls, index, status):  # the C loop stopped at a call that did not return OK
                check(status, *calls[index], step)
                for function, arguments in calls[index + 1 :]:  # a warning: the step's rest
                    if status := function(*arguments):
                        check(status, function, arguments, step)

            def in_c(table, first, last, record):  # the macro steps first <= k < last in C
                table.run_through(now, start, h, first, last, rows, record, stopped)

            if uniform and every == 1:  # every macro step recorded: one loop, nothing to decide
                for first in range(0, n, stride):
                    if requested():  # Ctrl-C: stop between two macro steps (orchestrator.engine.interrupt)
                        raise interrupted()
                    if fast_recording is not None:
                        k, end = first, min(n, first + stride)
                        while k < end:  # in pieces that fit in the rows' block (a streamed run)
                            last = min(end, k + rows.room())
                            in_c(fast_recording, k, last, True)
                            k = last
                        if progress is not None and end % 1000 == 0:
                            progress(end, n)
                        if pacer is not None:
                            pacer.reached(end)
                        continue
                    for step in range(first, min(n, first + stride)):
                        now.value = start + step * h
                        for function, arguments in recording:
                            if status := function(*arguments):
                                check(status, function, arguments, step)
                        rows.record()
                        if progress is not None and (step + 1) % 1000 == 0:
                            progress(step + 1, n)
                    if pacer is not None:
                        pacer.reached(min(n, first + stride))
                if requested():
                    raise interrupted()
                return
            # The loop: segments of plain macro steps, each closed by a recorded one, and cut
            # every CHECK_EVERY steps to look at the Ctrl-C flag.
            k = 0
            while k < n:
                if requested():
                    raise interrupted()
                end = min(n, (k // every + 1) * every, (k // stride + 1) * stride)
                if progress is not None:
                    end = min(end, (k // 1000 + 1) * 1000)
                recorded = end % every == 0
                last = end - 1 if recorded else end
                if fast_plain is not None:
                    in_c(fast_plain, k, last, False)
                elif uniform:
                    for step in range(k, last):
                        now.value = start + step * h
                        for function, arguments in plain:
                            if status := function(*arguments):
                                check(status, function, arguments, step)
                else:
                    for step in range(k, last):
                        now.value = start + step * h
                        for function, arguments in due(step, False):
                            if status := function(*arguments):
                                check(status, function, arguments, step)
                if recorded and fast_recording is not None:
                    k = end - 1
                    in_c(fast_recording, k, end, True)
                elif recorded:
                    k = end - 1
                    now.value = start + k * h
                    for function, arguments in recording if uniform else due(k, True):
                        if status := function(*arguments):
                            check(status, function, arguments, k)
                    rows.record()
                if progress is not None and end % 1000 == 0:
                    progress(end, n)
                if pacer is not None:
                    pacer.reached(end, recorded)
                k = end
            if requested():
                raise interrupted()
        finally:
            for instance in instances.values():
                instance.finish()


#: the folders of the FMUs extracted by the simulators of this process, until deleted
_FOLDERS: set[str] = set()
_FOLDERS_LOCK = threading.Lock()


def _extraction_folder() -> str:
    """A new folder in the temporary folder for one extracted FMU, known to :func:`delete_extracted`."""
    folder = tempfile.mkdtemp(prefix="robotrack_fmu_")
    with _FOLDERS_LOCK:
        _FOLDERS.add(folder)
    return folder


def _delete_folder(folder: str) -> None:
    shutil.rmtree(folder, ignore_errors=True)
    with _FOLDERS_LOCK:
        _FOLDERS.discard(folder)


def delete_extracted() -> None:
    """Delete the extracted FMUs of every simulator of this process not closed yet.

    For a process about to leave without its exit hooks (the command line's ``os._exit``,
    :func:`orchestrator.cli.console`): such a simulator cannot run again. Its libraries stay loaded
    until the process ends.
    """
    with _FOLDERS_LOCK:
        folders = list(_FOLDERS)
    for folder in folders:
        _delete_folder(folder)


def simulate(
    system: System,
    experiment: Experiment | None = None,
    build_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    output: Sequence[str] | None = None,
    csv: str | Path | None = None,
    fmi_version: int = 2,
    native: bool = False,
    clocks: bool = False,
    real_time: float | None = None,
    live: Link | None = None,
    tuning: Sequence[tuple[float, str, float]] = (),
) -> Result:
    """Co-simulate ``system`` over ``experiment``, once.

    For many runs of one system, a :class:`Simulator` pays the fixed cost of a run (extracting,
    loading and instantiating the FMUs) once.

    Parameters
    ----------
    system, experiment
        What to run and how (validated before any FMU is instantiated).
    build_dir
        Where built-in models are built (default ``$ROBOTRACK_BUILD_DIR``, else the user cache,
        ``~/.cache/robotrack/fmus``: :func:`orchestrator.builder.build.default_build_dir`).
    progress
        Called as ``progress(done_steps, total_steps)`` every 1000 macro steps.
    output
        The recorded variables (``"instance.variable"``, in column order); default every output.
    csv
        Stream the rows to this CSV file instead of keeping them (see :meth:`Simulator.run`).
    fmi_version
        The FMI version of the built-in models: 2 (default) or 3 (see :class:`Simulator`).
    native
        Run the built-in models' native C twins (see :class:`Simulator`).
    clocks
        Tick the FMI 3.0 input clocks, stopping at every tick (see :class:`Simulator`).
    real_time, live, tuning
        A paced run, its live link, tunable parameters set during the run (see :meth:`Simulator.run`).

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
    simulator = Simulator(
        system,
        experiment,
        build_dir=build_dir,
        output=output,
        fmi_version=fmi_version,
        native=native,
        clocks=clocks,
    )
    try:
        return simulator._run(None, None, progress, csv, stacklevel=3, real_time=real_time, live=live,
                              tuning=tuning)  # fmt: skip
    finally:
        simulator.close()


def _initialize(system: System, instances: Mapping[str, Instance2], start: float) -> None:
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
