"""What every robotrack slave shares: parameter checks, registration, FMU state, and failure.

Inside an FMU this module is packed beside the slave module under a name that carries a digest
of its source (``robotrack_slave_support_<digest>``, written by ``orchestrator.builder.build``), so two
versions of it never meet in one interpreter; in this package it is ``fmus.slave_support``.

The life of a slave (:class:`RobotrackSlave`):

- **Instantiated / initialization mode.** Parameters and inputs are set. An output read in
  initialization mode is computed from the parameters set so far (:meth:`~RobotrackSlave.start`,
  as the InitialUnknowns declare): an importer that initialises its connections from our
  outputs gets the real initial values, not the start values.
- **Exit initialization mode.** Every parameter is checked (:meth:`~RobotrackSlave.problems`);
  a bad one is a failure (below). Then :meth:`~RobotrackSlave.start` sets the initial state.
- **Step mode.** ``do_step`` calls :meth:`~RobotrackSlave.step`.
- **Failure.** A bad parameter, a non-finite input, anything the physics cannot do:
  :meth:`~RobotrackSlave.fail` logs the message (``fmi2Error`` category, instance name first),
  sets every Real output to NaN, and raises, which pythonfmu returns as ``fmi2Fatal``. From
  then on the slave is latched: every later step is refused (``fmi2Discard``) and the Real
  outputs stay NaN. A master that stops on the status (fmpy, libcosim, robotrack) stops with the
  message; a master that ignores statuses (Ecos, measured: docs/third-party.md) records NaN,
  never a plausible wrong number.

Why a failed slave keeps references to itself. On an exception pythonfmu 0.7.0 releases the
slave's Python objects (the instance, its class, its log queue) but keeps using them if the
master calls the instance again, which FMI forbids after ``fmi2Fatal`` and Ecos does; and
``fmi2FreeInstance`` releases them once more. Either way the objects would be used after they
were freed (measured: a segmentation fault in Ecos at the next step). :meth:`fail` therefore
holds two more references to each, in a module-level list: a failed instance is never freed
(a bounded leak, one slave per failure), and nothing of it is used after being freed.

Getting and setting, directly. pythonfmu's C++ calls ``get_real(vrs)`` (and the other types)
with a list of value references and expects a list back; pythonfmu's own implementation goes
through a getter closure and a type check per value. :meth:`RobotrackSlave.register_variable`
keeps, per type, the attribute name of each plain variable, so that a get is one attribute
read per value and a set one attribute write; a value reference of the wrong type, or a variable
with a getter of its own, goes the pythonfmu way (its ``TypeError`` included).

Runtime: the standard library and pythonfmu.
"""

import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
INCH = 0.0254  # m
MIL = 1e-3 * INCH  # m

#: slaves that failed, with the objects pythonfmu releases on a fatal error (see the docstring)
_FAILED = []


class SlaveFailure(RuntimeError):
    """A slave cannot go on; pythonfmu returns it to the master as fmi2Fatal."""


def instant_tolerance(sample_time: float, *times: float) -> float:
    """How close two instants must be to be one: 1e-9 of a sample time, or 64 units in the last
    place of the largest of ``times``, whichever is more.

    A master's time ``t = start + k*h`` and a sample instant ``start + n*T`` each carry a few
    units of rounding in the last place, which grow with |t|: an absolute tolerance alone (1e-9 T
    is 1e-12 s at T = 1 ms) is below one unit in the last place from t ~ 4,000 s on, and the
    sampling would then miss or repeat an instant (measured: a run from one day was 52 counts
    off). 64 units stay far below a sample time up to t ~ 1e9 T.
    """
    largest = max(abs(t) for t in times) if times else 0.0
    return max(1e-9 * sample_time, 64.0 * math.ulp(largest))


def check_parameter(name: str, value: float, minimum: float, inclusive: bool, below: float = math.inf) -> str:
    """Return an error message if ``value`` is not a finite number in range, else ''.

    The range is ``value >= minimum`` (``inclusive``) or ``value > minimum``, and
    ``value < below`` when ``below`` is finite.
    """
    relation = ">=" if inclusive else ">"
    allowed = "a finite number" if minimum == -math.inf else f"a finite number {relation} {minimum!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"parameter {name} = {value!r} is not a finite number: it must be {allowed}"
    if (inclusive and value < minimum) or (not inclusive and value <= minimum):
        return f"parameter {name} = {value!r} is out of range: it must be {relation} {minimum!r}"
    if value >= below:
        return f"parameter {name} = {value!r} is out of range: it must be < {below!r}"
    return ""


def check_choice(name: str, value: str, choices) -> str:
    """Return an error message if ``value`` is not one of ``choices``, else ''."""
    if value in choices:
        return ""
    return f"parameter {name} = {value!r} is not one of {', '.join(repr(c) for c in choices)}"


class RobotrackSlave(Fmi2Slave):
    """The shared life cycle of the robot track's slaves (see the module docstring).

    A subclass registers its variables with :meth:`parameter`, :meth:`input` and :meth:`output`
    and implements :meth:`problems`, :meth:`start` and :meth:`step`; ``internal_state`` names the
    attributes beyond the registered variables that FMU state save/restore must carry.
    """

    internal_state = ()

    def __init__(self, **kwargs):
        # per type: value reference -> attribute, for the plain variables (see the module docstring)
        self._getters = {Real: {}, Integer: {}, Boolean: {}}
        self._setters = {Real: {}, Integer: {}, Boolean: {}}
        super().__init__(**kwargs)
        self._initializing = False
        self._failure = ""
        self._real_outputs = []

    def register_variable(self, var, nested: bool = True):
        plain = var.getter is None and var.setter is None and not (nested and "." in var.name)
        super().register_variable(var, nested)
        kind = type(var)
        if plain and kind in self._getters:
            self._getters[kind][var.value_reference] = var.name
            if var.setter is not None:  # pythonfmu gives none to a constant or a missing attribute
                self._setters[kind][var.value_reference] = var.name

    # --- registration --------------------------------------------------------------------------

    def parameter(self, variable_type, name: str, description: str, tunable: bool = False) -> None:
        """Register a parameter (the attribute ``name`` must exist): fixed, or ``tunable`` (it may be
        set between two steps of a run; the slave's ``step`` must then take the new value)."""
        self.register_variable(
            variable_type(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable if tunable else Fmi2Variability.fixed,
                description=description,
            )
        )

    def input(self, variable_type, name: str, description: str) -> None:
        """Register an input (continuous Real, or discrete for other types)."""
        self.register_variable(variable_type(name, causality=Fmi2Causality.input, description=description))

    def output(self, variable_type, name: str, description: str, variability=Fmi2Variability.discrete):
        """Register an output; Real outputs are the ones set to NaN on a failure."""
        self.register_variable(
            variable_type(
                name, causality=Fmi2Causality.output, variability=variability, description=description
            )
        )
        if variable_type is Real:
            self._real_outputs.append(name)

    # --- what a subclass implements ------------------------------------------------------------

    def problems(self) -> list:
        """Messages for every bad parameter value ('' entries are ignored)."""
        return []

    def start(self) -> None:
        """Set the state and the outputs at the start time from the parameters (idempotent)."""

    def step(self, current_time: float, step_size: float) -> bool:
        """Advance from ``current_time`` by ``step_size``; call :meth:`fail` to refuse."""
        return True

    # --- the FMI life cycle --------------------------------------------------------------------

    def enter_initialization_mode(self):
        self._initializing = True

    def exit_initialization_mode(self):
        self._initializing = False
        problems = [p for p in self.problems() if p]
        if problems:
            self.fail(*problems)
        try:
            self.start()
        except Exception as error:
            self.fail(f"at initialization: {type(error).__name__}: {error}")

    def do_step(self, current_time, step_size):
        if self._failure:
            return False  # latched: the outputs stay NaN (see the module docstring)
        try:
            return self.step(current_time, step_size)
        except SlaveFailure:
            raise
        except Exception as error:  # a defect or an arithmetic failure: fail loudly, never go on
            self.fail(f"at t = {current_time!r} s: {type(error).__name__}: {error}")

    def fail(self, *messages: str) -> None:
        """Log each message, set the Real outputs to NaN, latch, and raise :class:`SlaveFailure`."""
        for message in messages:
            self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        self._failure = "; ".join(messages)
        for name in self._real_outputs:
            setattr(self, name, math.nan)
        _FAILED.extend((self, self, type(self), type(self), self.log_queue, self.log_queue))
        raise SlaveFailure(self._failure)

    def _initial(self):
        """In initialization mode, compute the outputs from the parameters set so far."""
        if self._initializing and not self._failure and not any(self.problems()):
            self.start()

    # Plain loops, no comprehensions and no zip(strict=...): the cheapest form in CPython 3.11.
    def get_real(self, vrs):
        if self._initializing:
            self._initial()
        names, values = self._getters[Real], []
        try:
            for vr in vrs:
                values.append(float(getattr(self, names[vr])))
        except KeyError:
            return Fmi2Slave.get_real(self, vrs)
        return values

    def get_integer(self, vrs):
        if self._initializing:
            self._initial()
        names, values = self._getters[Integer], []
        try:
            for vr in vrs:
                values.append(int(getattr(self, names[vr])))
        except KeyError:
            return Fmi2Slave.get_integer(self, vrs)
        return values

    def get_boolean(self, vrs):
        if self._initializing:
            self._initial()
        names, values = self._getters[Boolean], []
        try:
            for vr in vrs:
                values.append(bool(getattr(self, names[vr])))
        except KeyError:
            return Fmi2Slave.get_boolean(self, vrs)
        return values

    def set_real(self, vrs, values):
        names = self._setters[Real]
        for vr in vrs:
            if vr not in names:
                return Fmi2Slave.set_real(self, vrs, values)  # pythonfmu's way, and its TypeError
        i = 0
        for vr in vrs:  # pythonfmu's C++ passes as many values as value references
            setattr(self, names[vr], values[i])
            i += 1

    def set_integer(self, vrs, values):
        names = self._setters[Integer]
        for vr in vrs:
            if vr not in names:
                return Fmi2Slave.set_integer(self, vrs, values)
        i = 0
        for vr in vrs:  # pythonfmu's C++ passes as many values as value references
            setattr(self, names[vr], values[i])
            i += 1

    def set_boolean(self, vrs, values):
        names = self._setters[Boolean]
        for vr in vrs:
            if vr not in names:
                return Fmi2Slave.set_boolean(self, vrs, values)
        i = 0
        for vr in vrs:  # pythonfmu's C++ passes as many values as value references
            setattr(self, names[vr], values[i])
            i += 1

    def _get_fmu_state(self):
        # pythonfmu saves the registered variables only: add the internal state (lists copied).
        state = super()._get_fmu_state()
        for name in self.internal_state:
            value = getattr(self, name)
            state[name] = (
                [list(x) if isinstance(x, list) else x for x in value] if isinstance(value, list) else value
            )
        return state
