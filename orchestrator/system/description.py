"""The system description: components, connections and the experiment, as data.

A :class:`System` is a set of :class:`Component` (an FMU, an instance name, parameter values,
a step multiple) and :class:`Connection` (``instance.variable`` pairs, output to input). An
:class:`Experiment` holds the master's settings. Both are frozen records;
:func:`orchestrator.system.scenario.load_scenario` reads them from a TOML file,
:func:`default_system` is the robot track of SPEC section 6, and :func:`validate` checks
everything against the FMUs' model descriptions before any FMU is instantiated.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

from fmpy import read_model_description

from fmus.servo_chain import DEFAULT_GAINS, SAMPLE_TIME

from ..checks import read_text
from ..errors import ScenarioError, StepSizeWarning  # noqa: F401 (StepSizeWarning: re-exported)

ALGORITHMS = ("gauss-seidel", "jacobi")
#: FMI 3.0 variable types as the FMI 2.0 ones they correspond to (the ones robotrack's FMUs use)
FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}
#: variable types that a connection may carry (the master exchanges these every step)
CONNECTABLE = ("Real", "Integer", "Boolean")
INCH = 0.0254  # m
#: built-in model names that a scenario may use instead of a path
BUILTIN_MODELS = ("TrackPlant", "ServoChain", "TrajectoryGenerator", "CompliantTrackPlant")
_RELATIVE_TOLERANCE = 1e-9  # for "is an integer multiple of" checks on times


Value = float | int | bool | str


@dataclass(frozen=True)
class Component:
    """One FMU instance of the system.

    ``fmu`` is a path to an .fmu or the name of a built-in model (see ``BUILTIN_MODELS``).
    ``step_multiple`` steps the component every n communication steps with a step of n*h
    (multi-rate); "auto" takes n = sample_time / h from a ``sample_time`` parameter.
    """

    name: str
    fmu: str | Path
    parameters: Mapping[str, Value] = field(default_factory=dict)
    step_multiple: int | str = 1

    def __post_init__(self):
        object.__setattr__(self, "parameters", MappingProxyType(dict(self.parameters)))


@dataclass(frozen=True)
class Connection:
    """An output of one instance drives an input of another: ``"plant.theta" -> "servo.theta"``."""

    source: str
    target: str

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}"


@dataclass(frozen=True)
class Experiment:
    """The master's settings. Times in seconds; ``output_interval`` None means every step."""

    start_time: float = 0.0
    stop_time: float = 2.0
    step_size: float = 1e-3
    output_interval: float | None = None
    algorithm: str = "gauss-seidel"
    order: tuple[str, ...] | None = None  # Gauss-Seidel order; None derives it from the graph

    @property
    def n_steps(self) -> int:
        check_experiment(self)
        return round((self.stop_time - self.start_time) / self.step_size)

    @property
    def output_every(self) -> int:
        if self.output_interval is None:
            return 1
        return round(self.output_interval / self.step_size)


@dataclass(frozen=True)
class System:
    """Components and connections."""

    components: tuple[Component, ...]
    connections: tuple[Connection, ...]

    def component(self, name: str) -> Component:
        for component in self.components:
            if component.name == name:
                return component
        raise ScenarioError(f"no component named {name!r}; the system has {self.names()}")

    def names(self) -> list[str]:
        return [c.name for c in self.components]

    def with_parameters(self, values: Mapping[str, Value]) -> System:
        """A copy with ``{"instance.parameter": value}`` applied (the CLI's ``--set``)."""
        components = {c.name: c for c in self.components}
        for key, value in values.items():
            instance, _, parameter = key.partition(".")
            if instance not in components or not parameter:
                raise ScenarioError(
                    f"--set {key}={value!r}: expected INSTANCE.PARAMETER with INSTANCE one of {self.names()}"
                )
            merged = dict(components[instance].parameters, **{parameter: value})
            components[instance] = replace(components[instance], parameters=merged)
        return replace(self, components=tuple(components.values()))

    def with_component(self, component: Component) -> System:
        """A copy where ``component`` replaces the one of the same name (or is added)."""
        others = [c for c in self.components if c.name != component.name]
        if len(others) == len(self.components):
            return replace(self, components=(*self.components, component))
        return replace(
            self, components=tuple(component if c.name == component.name else c for c in self.components)
        )


DEFAULT_CONNECTIONS = (
    Connection("trajectory.position", "servo.position_command"),
    Connection("plant.theta", "servo.theta"),
    Connection("servo.torque", "plant.torque"),
)


def default_system(**trajectory: Value) -> System:
    """The robot track of SPEC section 6, the paper's 17.5 in move with the original gains.

    Keyword arguments override the trajectory generator's parameters (SI).
    """
    move = {
        "distance": 17.5 * INCH,
        "max_velocity": 30.0 * INCH,
        "max_acceleration": 100.0 * INCH,
        "max_jerk": 20000.0 * INCH,
        "smoother_time_constant": 0.0,
        "sample_time": 1e-3,
    }
    move.update(trajectory)
    return System(
        components=(
            Component("trajectory", "TrajectoryGenerator", move),
            Component("servo", "ServoChain", {**DEFAULT_GAINS, "sample_time": SAMPLE_TIME}),
            Component("plant", "TrackPlant", {}),
        ),
        connections=DEFAULT_CONNECTIONS,
    )


def parse_value(text: str) -> Value:
    """A parameter value written on a command line: integer, float, true/false, else a string."""
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def parse_assignments(
    items: list[str], instances: tuple[str, ...] | None = None, example: str = "servo.kd=1.92"
) -> dict[str, Value]:
    """``["servo.kd=1.92", ...]`` (a ``--set`` option) as ``{"servo.kd": 1.92, ...}``.

    ``instances``: the instance names allowed (default: any); the one parser of every command's
    ``--set``.
    """
    expected = (
        "INSTANCE.PARAM=VALUE"
        if instances is None
        else " or ".join(f"{instance}.PARAM=VALUE" for instance in instances)
    )
    values = {}
    for item in items:
        key, equals, text = item.partition("=")
        instance, dot, name = key.strip().partition(".")
        if not equals or not dot or not instance or not name or (instances and instance not in instances):
            raise ScenarioError(f"--set {item!r}: expected {expected}, e.g. {example}")
        values[key.strip()] = parse_value(text.strip())
    return values


def read_toml(path: Path, kind: str) -> dict:
    """The TOML document at ``path``; ``kind`` ("scenario file") names it in the errors."""
    text = read_text(path, kind, ScenarioError)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{kind} {path} is not valid TOML: {error}") from None


@dataclass(frozen=True)
class Port:
    """A variable of an FMU, as the master needs it."""

    name: str
    value_reference: int
    type: str  # Real, Integer, Boolean, String
    causality: str
    variability: str
    unit: str | None
    start: str | None
    minimum: float | None = None  # the model description's min (a Real's), if it gives one

    @property
    def tunable(self) -> bool:
        """A parameter that may be set during a run (FMI variability "tunable")."""
        return self.causality == "parameter" and self.variability == "tunable"


@dataclass(frozen=True)
class ModelInfo:
    """What the master reads from one FMU's modelDescription.xml."""

    path: Path
    guid: str
    model_identifier: str
    ports: Mapping[str, Port]
    output_dependencies: Mapping[str, tuple[str, ...] | None]  # None: depends on all inputs
    #: InitialUnknowns: output -> the variables its initial value depends on (None: all knowns)
    initial_dependencies: Mapping[str, tuple[str, ...] | None] = field(default_factory=dict)
    fmi_version: str = "2.0"
    #: FMI 3.0 input clocks (name -> value reference); their variables are not ports
    clocks: Mapping[str, int] = field(default_factory=dict)
    #: FMI 3.0 co-simulation: the FMU has an event mode (hasEventMode)
    has_event_mode: bool = False

    def inputs(self) -> list[str]:
        return [p.name for p in self.ports.values() if p.causality == "input"]

    def initial_outputs_depend_on_inputs(self) -> bool:
        """True if an output's initial value depends on an input (InitialUnknowns)."""
        inputs = set(self.inputs())
        return bool(inputs) and any(
            names is None or inputs.intersection(names) for names in self.initial_dependencies.values()
        )

    def sample_time(self, parameters: Mapping[str, Value]) -> float | None:
        """The ``sample_time`` parameter's value (given or the start value), if the FMU has one."""
        port = self.ports.get("sample_time")
        if port is None or port.causality != "parameter" or port.type != "Real":
            return None
        return float(parameters.get("sample_time", float(port.start)))


@lru_cache(maxsize=64)
def _model_info(path: Path, mtime_ns: int) -> ModelInfo:
    try:
        description = read_model_description(str(path), validate=False)
    except Exception as error:  # fmpy raises several kinds for a broken file
        raise ScenarioError(f"{path} is not a readable FMU: {error}") from None
    if description.fmiVersion not in ("2.0", "3.0") or description.coSimulation is None:
        raise ScenarioError(f"{path} is not an FMI 2.0 or 3.0 co-simulation FMU")
    ports, clocks = {}, {}
    for v in description.modelVariables:
        if v.causality == "independent":
            continue  # FMI 3.0's time variable
        if v.type == "Clock":
            clocks[v.name] = v.valueReference
            continue
        unit = v.unit if v.unit is not None else (v.declaredType.unit if v.declaredType else None)
        kind = FMI3_TYPES.get(v.type, v.type)
        low = None if getattr(v, "min", None) is None else float(v.min)
        ports[v.name] = Port(v.name, v.valueReference, kind, v.causality, v.variability, unit, v.start, low)

    def dependencies(unknowns):
        return {
            u.variable.name: None if u.dependencies is None else tuple(d.name for d in u.dependencies)
            for u in unknowns
        }

    outputs = [p.name for p in ports.values() if p.causality == "output"]
    # InitialUnknowns lists the outputs computed in initialization mode; one missing from a
    # listed structure has an exact start value. Without the list, assume the worst: every
    # output depends on every known (FMI 2.0's default for a missing dependency list).
    if description.initialUnknowns:
        listed = dependencies(description.initialUnknowns)
        initial = {name: listed.get(name, ()) for name in outputs}
    else:
        initial = dict.fromkeys(outputs)
    return ModelInfo(
        path,
        description.guid,
        description.coSimulation.modelIdentifier,
        ports,
        dependencies(description.outputs),
        initial,
        description.fmiVersion,
        clocks,
        bool(description.coSimulation.hasEventMode) if description.fmiVersion == "3.0" else False,
    )


def model_info(path: Path) -> ModelInfo:
    """The model description of the FMU at ``path`` (cached while the file is unchanged)."""
    path = Path(path).resolve()
    if not path.is_file():
        raise ScenarioError(f"FMU file {path} does not exist")
    return _model_info(path, path.stat().st_mtime_ns)


def _check_value(where: str, port: Port, value: Value) -> None:
    expected = {"Real": (float, int), "Integer": (int,), "Boolean": (bool,), "String": (str,)}[port.type]
    if isinstance(value, bool) and port.type != "Boolean" or not isinstance(value, expected):
        article = "an" if port.type[0] in "AEIOU" else "a"
        raise ScenarioError(
            f"{where} = {value!r}: {port.name} is {article} {port.type}, got {type(value).__name__}"
        )
    if port.type == "Real" and not math.isfinite(value):
        raise ScenarioError(f"{where} = {value!r}: must be a finite number")


def _split(endpoint: str, role: str, connection: Connection) -> tuple[str, str]:
    instance, dot, variable = endpoint.partition(".")
    if not dot or not instance or not variable:
        raise ScenarioError(f"connection {connection}: {role} {endpoint!r} must read 'instance.variable'")
    return instance, variable


def check_experiment(e: Experiment) -> None:
    """Check the experiment's own settings; raise :class:`ScenarioError` naming the one at fault."""
    for name in ("start_time", "stop_time", "step_size"):
        value = getattr(e, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise ScenarioError(f"experiment {name} = {value!r} must be a finite number")
    if e.step_size <= 0:
        raise ScenarioError(f"experiment step_size = {e.step_size!r} s must be > 0")
    if e.stop_time <= e.start_time:
        raise ScenarioError(
            f"experiment stop_time = {e.stop_time!r} s must be > start_time = {e.start_time!r} s"
        )
    span = (e.stop_time - e.start_time) / e.step_size
    if not math.isfinite(span):
        raise ScenarioError(
            f"experiment: (stop_time - start_time) / step_size = {span!r} steps; make the step larger "
            "or the run shorter"
        )
    if abs(span - round(span)) > _RELATIVE_TOLERANCE * max(1.0, span):
        raise ScenarioError(
            f"experiment: stop_time - start_time = {e.stop_time - e.start_time!r} s is not a whole number "
            f"of steps of step_size = {e.step_size!r} s"
        )
    if e.output_interval is not None:
        if not isinstance(e.output_interval, (int, float)) or not math.isfinite(e.output_interval):
            raise ScenarioError(f"experiment output_interval = {e.output_interval!r} must be a finite number")
        ratio = e.output_interval / e.step_size if e.output_interval > 0 else 0.0
        if ratio < 1 - _RELATIVE_TOLERANCE or abs(ratio - round(ratio)) > _RELATIVE_TOLERANCE * ratio:
            raise ScenarioError(
                f"experiment output_interval = {e.output_interval!r} s must be a positive whole multiple "
                f"of step_size = {e.step_size!r} s"
            )
    if e.algorithm not in ALGORITHMS:
        raise ScenarioError(f"experiment algorithm = {e.algorithm!r}; allowed: {', '.join(ALGORITHMS)}")


def validate(system: System, experiment: Experiment, models: Mapping[str, ModelInfo]) -> dict[str, int]:
    """Check a system and experiment against the FMUs; return each component's step multiple.

    ``models`` maps instance names to their model descriptions. Raises :class:`ScenarioError`
    naming the connection, component or parameter at fault.
    """
    e = experiment
    check_experiment(e)

    names = system.names()
    if len(set(names)) != len(names):
        raise ScenarioError(f"component names must be unique, got {names}")
    if not names:
        raise ScenarioError("the system has no components")
    multiples = {}
    for component in system.components:
        info = models[component.name]
        for parameter, value in component.parameters.items():
            where = f"component {component.name}: parameter {parameter}"
            port = info.ports.get(parameter)
            if port is None or port.causality != "parameter":
                known = sorted(p.name for p in info.ports.values() if p.causality == "parameter")
                raise ScenarioError(f"{where} is not a parameter of {info.model_identifier}; known: {known}")
            _check_value(where, port, value)
        multiples[component.name] = _step_multiple(component, info, e)

    driven = {}
    for connection in system.connections:
        for role, endpoint, causality in (
            ("source", connection.source, "output"),
            ("target", connection.target, "input"),
        ):
            instance, variable = _split(endpoint, role, connection)
            if instance not in models:
                raise ScenarioError(
                    f"connection {connection}: unknown component {instance!r}; known: {names}"
                )
            port = models[instance].ports.get(variable)
            if port is None:
                raise ScenarioError(
                    f"connection {connection}: {models[instance].model_identifier} ({instance}) has no "
                    f"variable {variable!r}"
                )
            if port.causality != causality:
                article = "an" if port.causality[0] in "aeiou" else "a"
                raise ScenarioError(
                    f"connection {connection}: {endpoint} is {article} {port.causality}, the {role} must be "
                    f"an {causality} (connections go from an output to an input)"
                )
        if connection.target in driven:
            raise ScenarioError(
                f"connection {connection}: input {connection.target} is already driven by "
                f"{driven[connection.target]} (one driver per input)"
            )
        driven[connection.target] = connection.source
        source, target = (_port(models, x) for x in (connection.source, connection.target))
        if source.type != target.type and not (source.type == "Integer" and target.type == "Real"):
            raise ScenarioError(f"connection {connection}: type mismatch, {source.type} -> {target.type}")
        if source.type not in CONNECTABLE:
            raise ScenarioError(
                f"connection {connection}: a {source.type} connection; the master connects "
                f"{', '.join(CONNECTABLE)} variables (set a String as a parameter instead)"
            )
        if source.unit != target.unit:
            raise ScenarioError(
                f"connection {connection}: unit mismatch, {connection.source} is in "
                f"{source.unit or 'no unit'} "
                f"but {connection.target} is in {target.unit or 'no unit'}"
            )
    if e.order is not None:
        if sorted(e.order) != sorted(names):
            raise ScenarioError(f"experiment order = {list(e.order)} must list each component once: {names}")
    return multiples


def _port(models: Mapping[str, ModelInfo], endpoint: str) -> Port:
    instance, _, variable = endpoint.partition(".")
    return models[instance].ports[variable]


def _step_multiple(component: Component, info: ModelInfo, e: Experiment) -> int:
    """The component's step multiple: given, or ``"auto"`` from its ``sample_time`` parameter."""
    multiple = component.step_multiple
    sample_time = info.sample_time(component.parameters)
    if multiple == "auto":
        if sample_time is None:
            raise ScenarioError(
                f"component {component.name}: step_multiple = 'auto' needs a sample_time parameter, "
                f"{info.model_identifier} has none"
            )
        multiple = max(1, round(sample_time / e.step_size)) if sample_time > 0 else 1
    if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
        raise ScenarioError(
            f"component {component.name}: step_multiple = {multiple!r} must be a positive integer or 'auto'"
        )
    return multiple


def step_warnings(
    system: System,
    experiment: Experiment,
    models: Mapping[str, ModelInfo],
    multiples: Mapping[str, int],
    skip: Collection[str] = (),
) -> list[str]:
    """What a communication step does to a sampled component, for the components where it matters.

    A component with inputs and a ``sample_time`` runs at any step, but the loop is the
    sampled-data loop only when its step divides the sample time: a larger step holds its inputs
    over several samples (the feedback is then sampled every step), a step that does not divide
    it takes each sample with the inputs of the communication point before it. A component
    none of whose inputs is connected (the trajectory generator of a single move) is exact at
    any step, and so is one in ``skip`` (a clocked one: the master stops at its ticks).
    """
    warnings = []
    fed = {connection.target.partition(".")[0] for connection in system.connections}
    for component in system.components:
        sample_time = models[component.name].sample_time(component.parameters)
        if sample_time is None or not sample_time > 0 or component.name not in fed or component.name in skip:
            continue
        step = multiples[component.name] * experiment.step_size
        ratio = sample_time / step
        if ratio < 1 - _RELATIVE_TOLERANCE:
            warnings.append(
                f"component {component.name}: communication step {step!r} s > its sample_time = "
                f"{sample_time!r} s: its inputs are held over {1 / ratio:.3g} samples, so the loop's "
                "feedback is sampled every communication step (use a step of sample_time / n for the "
                "sampled-data loop)"
            )
        elif abs(ratio - round(ratio)) > _RELATIVE_TOLERANCE * ratio:
            warnings.append(
                f"component {component.name}: communication step {step!r} s does not divide its "
                f"sample_time = {sample_time!r} s: each sample takes the inputs of the communication "
                "point before it (up to one step early); use sample_time / n for the sampled-data loop"
            )
    return warnings


def is_sampled(info: ModelInfo) -> bool:
    """A sampled-data component: it has inputs, a ``sample_time`` and only discrete outputs.

    Such a component reads its inputs at the start of a step (its sample instant) and holds its
    outputs over the step: in a Gauss-Seidel master it must step before the components that
    feed it, or it would sample their values at the end of the step.
    """
    outputs = [p for p in info.ports.values() if p.causality == "output"]
    return (
        bool(info.inputs())
        and info.sample_time({}) is not None
        and bool(outputs)
        and all(p.variability == "discrete" for p in outputs)
    )


def gauss_seidel_order(system: System, models: Mapping[str, ModelInfo]) -> list[str]:
    """Order the components for a Gauss-Seidel master, from what their model descriptions say.

    Two rules, for a connection ``a.y -> b.u``:

    - **direct feedthrough**: if ``a.y`` depends on an input of ``a`` at communication points
      (ModelStructure/Outputs, which FMI 2.0 defines "for Communication Points (CoSimulation)"),
      ``a`` steps before ``b``, so that ``b`` gets the value that follows ``a``'s inputs;
    - **sampled data**: if ``b`` is a sampled-data component (:func:`is_sampled`: it samples its
      inputs when its step begins and holds its outputs), ``b`` steps before ``a``, so that it
      samples ``a``'s output at the start of the step, not at its end.

    Among free choices, a component that others wait for goes first, then one fed by a component
    already placed, then the system's order. The default system gives servo -> plant ->
    trajectory: the servo samples the plant and the command at ``t_k``, and its torque drives the
    plant over ``[t_k, t_k + T)``, the sampled-data loop of SPEC section 6. A cycle that waits
    for the plant to be in position (``plant.position -> trajectory.measured_position``, where
    the trajectory generator samples its input) gives servo -> trajectory -> plant: the generator
    then samples the plant at ``t_k`` too, before the plant steps.
    """
    names = system.names()
    before = {name: set() for name in names}  # before[b]: the components that must step before b
    feeds = {name: set() for name in names}
    for connection in system.connections:
        a, _, y = connection.source.partition(".")
        b, _, _ = connection.target.partition(".")
        feeds[b].add(a)
        dependencies = models[a].output_dependencies.get(y)
        if dependencies is None or dependencies:
            before[b].add(a)
        if is_sampled(models[b]) and a != b:
            before[a].add(b)
    order = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if not (before[n] - set(order))]
        if not ready:
            loop = ", ".join(remaining)
            raise ScenarioError(
                f"no Gauss-Seidel order for {loop}: each one must step before another of them (direct "
                "feedthrough or a sampled input); give an explicit experiment order or use the jacobi "
                "algorithm"
            )
        waited_for = {n: sum(n in before[m] for m in remaining) for n in ready}
        ready.sort(key=lambda n: (-waited_for[n], -len(feeds[n] & set(order)), names.index(n)))
        order.append(ready[0])
        remaining.remove(ready[0])
    return order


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
