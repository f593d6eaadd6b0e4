"""An FMI 3.0 facade (PythonFMU3) over one of robotrack's FMI 2.0 slave classes.

The FMI 3.0 FMUs run the very code of the FMI 2.0 ones: the slave class of ``fmus/<model>.py``
(physics functions, parameter checks, sampling, refusals) is packed into the FMI 3.0 FMU and
instantiated as the *core* of the FMI 3.0 slave. The facade registers one FMI 3.0 variable
per core variable, of the matching type (Real -> Float64, Integer -> Int32, Boolean,
String), with the same name, causality, variability, description and SI unit, whose getter
and setter read and write the core's attribute; every FMI call is handed to the core's method
of the same meaning. Nothing is computed here.

FMU state. PythonFMU3's ``fmi3GetFMUState`` keeps what the slave's ``_get_fmu_state`` returns
(a Python object) and ``fmi3SerializeFMUState`` writes it as JSON. Its own ``_get_fmu_state``
saves the registered variables only, through their getters: here, the facade's, which leaves
out the core's internal state (measured: a restored ServoChain or TrajectoryGenerator departs
from the original continuation at the first step after the restore). The facade saves the
core's complete state instead, as the FMI 2.0 FMU does (``fmus/slave_support.py``), with the
facade's ``time``: a restore continues bit for bit.

Start time. PythonFMU3 0.3.4 never calls ``setup_experiment`` (its ``fmi3EnterInitializationMode``
drops the ``startTime``). The FMU's binary, robotrack's loader (``fmus/loader.c``), sets the
independent variable ``time`` (value reference 0) to the start time just before it forwards
``fmi3EnterInitializationMode``, and the facade hands that time to the core as its start time: a
run of the FMI 3.0 FMUs from any start time is the FMI 2.0 one. An FMU built without a C compiler
has PythonFMU3's plain binary, which sets nothing: its core starts at 0, and a first ``doStep`` at
another time is refused with a message that says so (never a run on the wrong sample grid).

``orchestrator.interop.fmi3`` writes the FMU's script: a subclass of this facade and of
``pythonfmu3.Fmi3Slave`` that names the core class, the model name and the unit definitions.

Runtime: the standard library, pythonfmu3 and pythonfmu (the core's base class), all packed
into the FMU.
"""

from pythonfmu3 import Boolean, DefaultExperiment, Float64, Int32, String
from pythonfmu3.enums import Fmi3Causality, Fmi3Status, Fmi3Variability
from pythonfmu3.unit import Unit

_TYPES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}


class Fmi3Facade:
    """Mixin before ``Fmi3Slave``: set ``core_class``, ``model_name`` and ``unit_definitions``."""

    core_class = None  # the FMI 2.0 slave class of the model
    model_name = ""  # the model identifier (the FMI 2.0 one)
    unit_definitions: dict = {}  # unit name -> SI base-unit exponents, e.g. {"N.m": {"kg": 1, ...}}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        core = self.core_class(instance_name=kwargs["instance_name"], resources=kwargs.get("resources"))
        self._core = core
        core.log = self._forward_log
        self.modelName = self.model_name
        self.description = core.description
        self.author = core.author
        experiment = core.default_experiment
        if experiment is not None:
            self.default_experiment = DefaultExperiment(
                start_time=experiment.start_time,
                stop_time=experiment.stop_time,
                step_size=experiment.step_size,
            )
        self.time = 0.0  # the independent variable that FMI 3.0 requires; the start time at entry
        self._start_time = None  # the start time the core was given (enter_initialization_mode)
        self.register_variable(
            Float64(
                "time",
                causality=Fmi3Causality.independent,
                variability=Fmi3Variability.continuous,
                description="Simulation time",
                unit="s",
            )
        )
        units = getattr(self.core_class, "units", {})
        used = sorted({unit for unit, _ in units.values()} | {"s"})
        self.register_units([Unit(name, **self.unit_definitions.get(name, {})) for name in used])
        for variable in core.vars.values():
            self.register_variable(self._variable(variable, units))

    def _variable(self, variable, units):
        name = variable.name
        kind = type(variable).__name__
        core = self._core

        def getter():
            core._initial()  # in initialization mode: the outputs the parameters imply
            return getattr(core, name)

        options = dict(
            causality=Fmi3Causality[variable.causality.name],
            description=variable.description,
            getter=getter,
            setter=lambda value: setattr(self._core, name, value),
        )
        if variable.variability is not None:
            options["variability"] = Fmi3Variability[variable.variability.name]
        if kind == "Real" and name in units:
            options["unit"] = units[name][0]
        return _TYPES[kind](name, **options)

    def _forward_log(self, msg, status=None, category=None, debug=None):
        level = Fmi3Status.ok if status is None else Fmi3Status[status.name]
        self.log(msg, level, category)

    def setup_experiment(self, start_time):
        self.time = start_time
        self._core.setup_experiment(start_time, None, None)

    def enter_initialization_mode(self):
        # the start time: "time" as the loader set it just before (fmus/loader.c), else 0
        self._start_time = float(self.time)
        self._core.setup_experiment(self._start_time, None, None)
        self._core.enter_initialization_mode()

    def exit_initialization_mode(self):
        self._core.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        if self._start_time is not None:
            start, self._start_time = self._start_time, None  # checked at the first step only
            if current_time != start:
                self._core.fail(
                    f"the first doStep starts at t = {current_time!r} s, not at the start time the FMU "
                    f"was initialized with, {start!r} s. An FMU with PythonFMU3's plain binary (built "
                    "without a C compiler) does not receive fmi3EnterInitializationMode's startTime "
                    "and starts at 0: start the run at 0, or rebuild the FMU where a C compiler is "
                    "present (robotrack build)"
                )
        done = bool(self._core.do_step(current_time, step_size))
        if done:
            self.time = current_time + step_size
        return done

    def terminate(self):
        self._core.terminate()

    def _get_fmu_state(self):
        return {"core": self._core._get_fmu_state(), "time": self.time}

    def _set_fmu_state(self, state):
        self._core._set_fmu_state(state["core"])
        self.time = state["time"]
