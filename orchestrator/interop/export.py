"""Export the robot track for third-party co-simulation tools.

    robotrack export ssp OUT.ssp [SCENARIO.toml] [--step-size H] [--stop-time S]
    robotrack export osp DIR [SCENARIO.toml] [--step-size H] [--stop-time S]
    robotrack export container OUT.fmu [SCENARIO.toml] [--step-size H]
    robotrack export crosscheck DIR [SCENARIO.toml] [--stop-time S]

What each writes:

- ``ssp``: an SSP 1.0 package (System Structure and Parameterization, Modelica Association
  Project "SSP"): ``SystemStructure.ssd`` with one component per instance, its output and its
  connected input connectors with their types and units (an input that no connection drives
  keeps its start value and is left out: fmpy's SSP simulator fails on a loose input), its
  parameter values (inline ``ssv:ParameterSet``, the values the scenario sets, every
  component's set named :data:`PARAMETER_SET`, so that an importer that applies one named set,
  such as Ecos, applies them all), the connections, the units and a DefaultExperiment; the FMUs
  under ``resources/``. The document is valid against
  the SSP 1.0 schema (tested with the XSDs that pyssp-standard ships). The DefaultExperiment
  carries libcosim's annotation (``osp:FixedStepAlgorithm baseStepSize``), so libcosim runs it
  at the exported step.
- ``osp``: the same system as libcosim's native ``OspSystemStructure.xml``, the FMUs beside it
  in DIR: what the ``cosim`` command line and libcosimpy's ``from_osp_config_file`` load.
- ``container``: the closed loop as one FMI 2.0 co-simulation FMU (fmu-manipulation-toolbox's
  FMU container), for tools that take a single FMU. Its embedded FMUs step one after the other
  (the toolbox's "sequential" mode) in the Gauss-Seidel order of our master, so at the
  servo's sample time it is the sampled-data loop of SPEC section 6, sample for sample.
- ``crosscheck``: the FMUs in the FMI Cross-Check layout, with the reference results of our
  master (see :func:`write_crosscheck`).

The communication step. Every third-party master we could run (libcosim's fixed-step
algorithm, fmpy's SSP simulator) is a Jacobi master: all components step in parallel on the
outputs of the previous communication point, so the plant sees the servo's torque one
communication step late. The exported step is therefore, unless ``--step-size`` says
otherwise, a tenth of the smallest ``sample_time`` of the system (0.1 ms for the robot track):
the delay becomes a tenth of a servo sample. Any other step runs too (the servo takes every
sample instant of a step); one that does not divide a ``sample_time`` is exported with the
warning that says what it does to the loop.
"""

from __future__ import annotations

import io
import logging
import re
import shutil
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from .. import __version__, checks
from ..builder.build import write_zip
from ..builder.catalogue import resolve_fmus
from ..engine.master import simulate
from ..files import replacing, write_text
from ..system.description import (
    FMI3_TYPES,
    Experiment,
    ModelInfo,
    ScenarioError,
    StepSizeWarning,
    System,
    default_system,
    gauss_seidel_order,
    model_info,
    parse_assignments,
    step_warnings,
    validate,
)
from ..system.scenario import load_scenario

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_ANNOTATION_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
#: libcosim's SSP reader looks elements up by these literal prefixes: keep them
PREFIXES = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_ANNOTATION_NS}
#: the name of every component's parameter set: an importer that applies one named set (Ecos)
#: applies them all when given this name
PARAMETER_SET = "parameters"
JACOBI_FRACTION = 10  # exported step = smallest sample_time / 10 (one step of coupling delay)
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


class ExportError(ScenarioError):
    """A system that cannot be exported as asked; the message says why."""


FMI3_NAMES = {name: kind for kind, name in FMI3_TYPES.items()}  # Real -> Float64, ...
#: why an SSP packs the native FMI 3.0 FMUs without their input clocks (measured here)
SSP_WITHOUT_CLOCKS = (
    "SSP 1.0 has no clock connectors, and the one SSP importer here that loads FMI 3.0, Ecos 0.7.2, "
    "frees the strings of a Clock variable twice (an abort as it exits) and reads the clock as an Int32"
)


# --- what every export shares --------------------------------------------------------------------


def _models(
    system: System, build_dir: Path | None, fmi_version: int = 2, native: bool = False, clocks: bool = True
) -> tuple[dict[str, Path], dict[str, ModelInfo]]:
    paths = resolve_fmus(system, build_dir, fmi_version, native, clocks)
    return paths, {name: model_info(path) for name, path in paths.items()}


def _sample_times(system: System, models: Mapping[str, ModelInfo]) -> list[float]:
    times = []
    for component in system.components:
        port = models[component.name].ports.get("sample_time")
        if port is not None and port.causality == "parameter":
            times.append(float(component.parameters.get("sample_time", float(port.start))))
    return times


def exchange_step(system: System, models: Mapping[str, ModelInfo], experiment: Experiment) -> float:
    """The communication step for a Jacobi importer: the smallest sample_time / 10.

    Without a ``sample_time`` parameter in the system, the experiment's step.
    """
    times = [t for t in _sample_times(system, models) if t > 0]
    return min(times) / JACOBI_FRACTION if times else float(experiment.step_size)


def prepare(
    system: System,
    experiment: Experiment,
    step_size: float | None = None,
    build_dir: Path | None = None,
    jacobi: bool = True,
    fmi_version: int = 2,
    native: bool = False,
    clocks: bool = True,
) -> tuple[dict[str, Path], dict[str, ModelInfo], Experiment]:
    """Resolve and validate a system for export; return its FMUs, models and the experiment to export.

    The experiment's step is ``step_size`` if given, else :func:`exchange_step` for a Jacobi
    importer (``jacobi``), else the experiment's own; it is validated like a run of our master.
    ``fmi_version`` is the FMI version of the built-in models (2 or 3), ``native`` asks for their
    native C twins (:mod:`orchestrator.builder.native`; ``clocks=False``: the FMI 3.0 ones without
    their input clocks).
    """
    paths, models = _models(system, build_dir, fmi_version, native, clocks)
    if step_size is None:
        step_size = exchange_step(system, models, experiment) if jacobi else experiment.step_size
    exported = replace(experiment, step_size=float(step_size), output_interval=None)
    multiples = validate(system, exported, models)
    for message in step_warnings(system, exported, models, multiples):
        warnings.warn(message, StepSizeWarning, stacklevel=2)
    return paths, models, exported


def _resource_names(paths: Mapping[str, Path]) -> dict[Path, str]:
    """A unique file name for each distinct FMU: its own name, numbered if two share one."""
    names: dict[Path, str] = {}
    for path in paths.values():
        path = Path(path).resolve()
        if path in names:
            continue
        stem, n = path.stem, 1
        while f"{stem}.fmu" in names.values():
            n += 1
            stem = f"{path.stem}_{n}"
        names[path] = f"{stem}.fmu"
    return names


def _format(value, port_type: str) -> str:
    if port_type == "Real":
        return repr(float(value))
    if port_type == "Integer":
        return str(int(value))
    if port_type == "Boolean":
        return "true" if value else "false"
    return str(value)


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root)
    buffer = io.BytesIO()
    ET.ElementTree(root).write(buffer, encoding="UTF-8", xml_declaration=True)
    return buffer.getvalue() + b"\n"


def _unit_definitions(paths: Mapping[str, Path]) -> dict[str, dict[str, str]]:
    """Every unit declared by the FMUs: name -> BaseUnit attributes (from modelDescription.xml)."""
    units: dict[str, dict[str, str]] = {}
    for path in sorted({Path(p).resolve() for p in paths.values()}):
        with zipfile.ZipFile(path) as archive:
            root = ET.fromstring(archive.read("modelDescription.xml"))
        for unit in root.iterfind("UnitDefinitions/Unit"):
            base = unit.find("BaseUnit")
            attributes = {} if base is None else {k: v for k, v in base.attrib.items() if k in _BASE_UNITS}
            units.setdefault(unit.get("name"), attributes)
    return units


# --- SSP -----------------------------------------------------------------------------------------


def ssd_document(
    system: System,
    experiment: Experiment,
    models: Mapping[str, ModelInfo],
    sources: Mapping[str, str],
    units: Mapping[str, Mapping[str, str]],
    name: str = "robotrack",
    ssp_version: int = 1,
    clocks: Mapping[str, tuple[dict[str, dict[str, str]], dict[str, list[str]]]] | None = None,
) -> bytes:
    """``SystemStructure.ssd`` (SSP 1.0, or 2.0) for ``system``.

    ``sources`` maps each instance to its FMU inside the package (``resources/X.fmu``),
    ``units`` the unit names to their SI base-unit exponents. SSP 2.0 only: ``clocks`` maps an
    instance to its input clocks (name -> the ``ssc:Clock`` attributes) and its outputs' clocks
    (:func:`_clock_connectors`); each clock is a connector, each output names its clocks.
    """
    clocks = clocks or {}
    version = f"{ssp_version}.0"

    def typename(info, port):  # SSP 2.0 has FMI 3.0's own types (Float64, Int32), SSP 1.0 FMI 2.0's
        own = ssp_version == 2 and info.fmi_version == "3.0"
        return FMI3_NAMES.get(port.type, port.type) if own else port.type

    for prefix, uri in PREFIXES.items():
        ET.register_namespace(prefix, uri)

    def ssd(tag):
        return f"{{{SSD_NS}}}{tag}"

    def ssc(tag):
        return f"{{{SSC_NS}}}{tag}"

    def ssv(tag):
        return f"{{{SSV_NS}}}{tag}"

    root = ET.Element(ssd("SystemStructureDescription"), version=version, name=name)
    root.set("generationTool", f"robotrack {__version__}")
    top = ET.SubElement(
        root, ssd("System"), name=name, description="Robot track: trajectory, servo chain and plant"
    )
    elements = ET.SubElement(top, ssd("Elements"))
    used_units = set()
    driven = {connection.target for connection in system.connections}
    for component in system.components:
        info = models[component.name]
        element = ET.SubElement(
            elements,
            ssd("Component"),
            name=component.name,
            type="application/x-fmu-sharedlibrary",
            source=sources[component.name],
            implementation="CoSimulation",
        )
        connectors = ET.SubElement(element, ssd("Connectors"))
        inputs, outputs = clocks.get(component.name, ({}, {}))
        for clock, attributes in inputs.items():  # an input clock: the importer ticks it
            connector = ET.SubElement(connectors, ssd("Connector"), name=clock, kind="input")
            ET.SubElement(connector, ssc("Clock"), attributes)
        for port in info.ports.values():
            if port.causality not in ("input", "output"):
                continue
            if port.causality == "input" and f"{component.name}.{port.name}" not in driven:
                continue  # an input left at its start value: fmpy's SSP reader fails on a loose one
            connector = ET.SubElement(connectors, ssd("Connector"), name=port.name, kind=port.causality)
            typed = ET.SubElement(connector, ssc(typename(info, port)))
            if port.type == "Real" and port.unit:
                typed.set("unit", port.unit)
                used_units.add(port.unit)
            for clock in outputs.get(port.name, []):
                ET.SubElement(connector, ssd("Clock"), name=clock)
        if component.parameters:
            bindings = ET.SubElement(element, ssd("ParameterBindings"))
            binding = ET.SubElement(bindings, ssd("ParameterBinding"))
            values = ET.SubElement(binding, ssd("ParameterValues"))
            parameter_set = ET.SubElement(values, ssv("ParameterSet"), version=version, name=PARAMETER_SET)
            parameters = ET.SubElement(parameter_set, ssv("Parameters"))
            for parameter, value in component.parameters.items():
                port = info.ports[parameter]
                entry = ET.SubElement(parameters, ssv("Parameter"), name=parameter)
                ET.SubElement(entry, ssv(typename(info, port)), value=_format(value, port.type))
    # the schema wants at least one Connection in a Connections element: none for a lone FMU
    connections = ET.SubElement(top, ssd("Connections")) if system.connections else None
    for connection in system.connections:
        source, _, output = connection.source.partition(".")
        target, _, input_ = connection.target.partition(".")
        ET.SubElement(
            connections,
            ssd("Connection"),
            startElement=source,
            startConnector=output,
            endElement=target,
            endConnector=input_,
        )
    if used_units:
        units_node = ET.SubElement(root, ssd("Units"))
        for unit in sorted(used_units):
            node = ET.SubElement(units_node, ssc("Unit"), name=unit)
            ET.SubElement(node, ssc("BaseUnit"), dict(units.get(unit, {})))
    default = ET.SubElement(
        root,
        ssd("DefaultExperiment"),
        startTime=repr(float(experiment.start_time)),
        stopTime=repr(float(experiment.stop_time)),
    )
    annotations = ET.SubElement(default, ssd("Annotations"))
    annotation = ET.SubElement(annotations, ssc("Annotation"), type="com.opensimulationplatform")
    algorithm = ET.SubElement(annotation, f"{{{OSP_ANNOTATION_NS}}}Algorithm")
    ET.SubElement(
        algorithm,
        f"{{{OSP_ANNOTATION_NS}}}FixedStepAlgorithm",
        baseStepSize=repr(float(experiment.step_size)),
    )
    return _xml_bytes(root)


def write_ssp(
    system: System,
    experiment: Experiment,
    target: str | Path,
    step_size: float | None = None,
    build_dir: Path | None = None,
    fmi_version: int = 2,
    native: bool = False,
    ssp_version: int = 1,
) -> Path:
    """Write ``system`` as an SSP 1.0 package (or 2.0: ``ssp_version=2``); return its path.

    ``native=True`` packs the native C twins of the built-in models (no Python needed by the
    importer); ``fmi_version=3`` packs their FMI 3.0 twins (an .fmu file named by a
    component goes in as it is, of either version). The SSD is the same: SSP 1.0 connectors and
    parameters are typed Real, Integer, Boolean, String whatever the FMI version of the FMU
    (FMI 3.0's Float64, Int32, Boolean, String), which importers map onto the FMU's variables.
    The native FMI 3.0 servo and trajectory generator go in without their input clocks
    (:data:`SSP_WITHOUT_CLOCKS`), unless ``ssp_version=2``: an SSP 2.0 package of the native FMI
    3.0 FMUs with their clocks, each input clock a connector typed ``ssc:Clock`` (its
    intervalVariability from the FMU, its interval the component's ``sample_time``) and each
    clocked output associated to it (``ssd:Clock``); it validates against SSP 2.0's schemas, but
    no importer installed here reads SSP 2.0 (docs/third-party.md).

    The FMUs go under ``resources/`` (one file per distinct FMU); the DefaultExperiment has the
    experiment's start and stop time and the step of :func:`prepare` (a tenth of the servo's
    sample time unless ``step_size`` is given), also as libcosim's fixed-step annotation.
    The package is reproducible: the same system and FMUs give the same bytes.
    """
    if ssp_version not in (1, 2):
        raise ExportError(f"ssp_version = {ssp_version!r}: must be 1 or 2")
    if ssp_version == 2 and not (native and fmi_version == 3):
        raise ExportError(
            f"ssp_version = 2 with native = {native}, fmi_version = {fmi_version}: SSP 2.0 is for the native "
            "FMI 3.0 FMUs' sample clocks (robotrack export ssp --ssp-version 2 --native --fmi-version 3)"
        )
    clocked = ssp_version == 2
    paths, models, exported = prepare(
        system, experiment, step_size, build_dir, fmi_version=fmi_version, native=native, clocks=clocked
    )
    names = _resource_names(paths)
    sources = {name: f"resources/{names[Path(path).resolve()]}" for name, path in paths.items()}
    entries = {f"resources/{file}": path.read_bytes() for path, file in names.items()}
    clocks = _clock_connectors(system, paths, models) if clocked else None
    entries["SystemStructure.ssd"] = ssd_document(
        system, exported, models, sources, _unit_definitions(paths), ssp_version=ssp_version, clocks=clocks
    )
    target = Path(target)
    return write_zip(entries, target)


def _clock_connectors(
    system: System, paths: Mapping[str, Path], models: Mapping[str, ModelInfo]
) -> dict[str, tuple[dict[str, dict[str, str]], dict[str, list[str]]]]:
    """Each clocked instance's input clocks (name -> ``ssc:Clock`` attributes: the FMU's
    intervalVariability, the component's sample_time as intervalDecimal) and its outputs' clocks."""
    found = {}
    for component in system.components:
        info = models[component.name]
        if not info.clocks:
            continue
        variables = read_model_description(str(paths[component.name]), validate=False).modelVariables
        interval = info.sample_time(component.parameters)
        inputs = {}
        for v in variables:
            if v.type == "Clock" and v.causality == "input":
                inputs[v.name] = {"intervalVariability": v.intervalVariability or "fixed"}
                if interval is not None:
                    inputs[v.name]["intervalDecimal"] = repr(float(interval))
        outputs = {
            v.name: [c.name for c in v.clocks] for v in variables if v.causality == "output" and v.clocks
        }
        found[component.name] = (inputs, outputs)
    return found


# --- OSP (libcosim's own format) -----------------------------------------------------------------


def osp_document(
    system: System, experiment: Experiment, models: Mapping[str, ModelInfo], sources: Mapping[str, str]
) -> bytes:
    """``OspSystemStructure.xml`` (libcosim, version 0.1) for ``system``."""

    def osp(tag):  # the default namespace, declared on the root (ElementTree would add a prefix)
        return tag

    root = ET.Element("OspSystemStructure", xmlns=OSP_NS, version="0.1")
    ET.SubElement(root, osp("StartTime")).text = repr(float(experiment.start_time))
    ET.SubElement(root, osp("BaseStepSize")).text = repr(float(experiment.step_size))
    ET.SubElement(root, osp("Algorithm")).text = "fixedStep"
    simulators = ET.SubElement(root, osp("Simulators"))
    for component in system.components:
        simulator = ET.SubElement(
            simulators, osp("Simulator"), name=component.name, source=sources[component.name]
        )
        if component.parameters:
            initial = ET.SubElement(simulator, osp("InitialValues"))
            for parameter, value in component.parameters.items():
                port = models[component.name].ports[parameter]
                entry = ET.SubElement(initial, osp("InitialValue"), variable=parameter)
                ET.SubElement(entry, osp(port.type), value=_format(value, port.type))
    connections = ET.SubElement(root, osp("Connections"))
    for connection in system.connections:
        pair = ET.SubElement(connections, osp("VariableConnection"))
        for endpoint in (connection.source, connection.target):
            instance, _, variable = endpoint.partition(".")
            ET.SubElement(pair, osp("Variable"), simulator=instance, name=variable)
    return _xml_bytes(root)


def write_osp(
    system: System,
    experiment: Experiment,
    directory: str | Path,
    step_size: float | None = None,
    build_dir: Path | None = None,
    native: bool = False,
) -> Path:
    """Write ``OspSystemStructure.xml`` and the FMUs into ``directory`` (``native``: the built-in
    models' native C twins); return the XML's path."""
    paths, models, exported = prepare(system, experiment, step_size, build_dir, native=native)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    names = _resource_names(paths)
    for path, file in names.items():
        _copy(path, directory / file)
    sources = {name: names[Path(path).resolve()] for name, path in paths.items()}
    target = directory / "OspSystemStructure.xml"
    with replacing(target) as partial:
        partial.write_bytes(osp_document(system, exported, models, sources))
    return target


# --- FMU container (fmu-manipulation-toolbox) -----------------------------------------------------


def write_container(
    system: System,
    experiment: Experiment,
    target: str | Path,
    step_size: float | None = None,
    build_dir: Path | None = None,
    native: bool = False,
) -> Path:
    """Write the closed loop as one FMI 2.0 co-simulation FMU; return its path (``native``: of the
    built-in models' native C twins).

    fmu-manipulation-toolbox's FMU container embeds one FMU per instance (``servo.fmu``,
    ``plant.fmu``, ...) and steps them one after the other ("sequential" mode) in the
    Gauss-Seidel order of our master (the experiment's ``order``, or the one derived from the
    connections: servo -> plant -> trajectory), each with the outputs just computed: at the
    servo's sample time this is the sampled-data loop of SPEC section 6. Its internal step is
    ``step_size`` (default: the experiment's); an importer's communication step must be a
    whole multiple of it.

    The container's variables are named as our master's result columns: every parameter is
    exposed as ``instance.parameter`` (start value: the scenario's value, else the FMU's), every
    output as ``instance.output`` (the outputs that feed a connection are exposed by the toolbox
    as *local* variables under that name).
    """
    from fmu_manipulation_toolbox.container import FMUContainer, FMUContainerError

    paths, models, exported = prepare(system, experiment, step_size, build_dir, jacobi=False, native=native)
    order = list(experiment.order) if experiment.order else gauss_seidel_order(system, models)
    linked = {c.source for c in system.connections}
    target = Path(target)
    with tempfile.TemporaryDirectory(prefix="robotrack_container_") as tmp:
        folder = Path(tmp)
        for name in order:
            shutil.copyfile(paths[name], folder / f"{name}.fmu")
        container = FMUContainer(target.stem, folder, fmi_version=2)
        for name in order:
            container.get_fmu(f"{name}.fmu")
        for connection in system.connections:
            source, _, output = connection.source.partition(".")
            destination, _, input_ = connection.target.partition(".")
            container.add_link(f"{source}.fmu", output, f"{destination}.fmu", input_)
        for name in order:
            for port in models[name].ports.values():
                if port.causality == "output" and f"{name}.{port.name}" not in linked:
                    container.add_output(f"{name}.fmu", port.name, f"{name}.{port.name}")
        for component in system.components:
            for parameter, value in component.parameters.items():
                port = models[component.name].ports[parameter]
                container.add_start_value(f"{component.name}.fmu", parameter, _format(value, port.type))
        container.add_implicit_rule(auto_input=False, auto_output=False, auto_link=False, auto_parameter=True)
        built = folder / "container.fmu"
        # The toolbox warns that the loop servo <-> plant is initialized without the loop's values
        # (true, and harmless: both start at rest) and that the sequential order is not its
        # topological one (trajectory first): servo -> plant -> trajectory is meant, as in our
        # master. Its errors still show, but for those it logs as errors about what is meant
        # (_ExpectedToolboxErrors).
        toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
        level = toolbox_log.level
        expected = _ExpectedToolboxErrors(system, models)
        toolbox_log.setLevel(logging.ERROR)
        toolbox_log.addFilter(expected)
        try:
            container.make_fmu(built.name, step_size=exported.step_size, sequential=True)
        except FMUContainerError as error:
            raise ExportError(f"fmu-manipulation-toolbox refused the container: {error}") from None
        finally:
            toolbox_log.removeFilter(expected)
            toolbox_log.setLevel(level)
        _copy(built, target)
    return target


class _ExpectedToolboxErrors(logging.Filter):
    """Drops what fmu-manipulation-toolbox logs as errors about a container that is as meant, and
    nothing else:

    - ``Input 'Port trajectory.fmu/measured_position' is not connected``: an input that no
      connection of the system drives stays at its start value, as in our master (the trajectory
      generator's measured position is read only by a cycle's in-position check);
    - ``Cannot expose FMI-2 array aggregate 'trajectory.move_target' ...``: FMI 2.0 has no arrays;
      a cycle's move table is its scalar elements (``trajectory.move_target[1]`` ...), which the
      container does expose, each as a parameter.
    """

    UNCONNECTED = re.compile(r"Input 'Port (\w+)\.fmu/(\S+)' is not connected")
    AGGREGATE = re.compile(r"Cannot expose FMI-2 array aggregate '(\w+)\.(\w+)' in an FMI-2 container")

    def __init__(self, system: System, models: Mapping):
        super().__init__()
        driven = {c.target for c in system.connections}
        self._unconnected = {
            (name, port.name)
            for name, model in models.items()
            for port in model.ports.values()
            if port.causality == "input" and f"{name}.{port.name}" not in driven
        }
        self._models = models

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        unconnected = self.UNCONNECTED.match(message)
        if unconnected:
            return unconnected.groups() not in self._unconnected
        aggregate = self.AGGREGATE.match(message)
        if aggregate:
            name, array = aggregate.groups()
            return f"{array}[1]" not in getattr(self._models.get(name), "ports", {})
        return True


# --- FMI Cross-Check layout -----------------------------------------------------------------------


def _cell(value, port_type: str) -> str:
    """A CSV value: Booleans as 1/0 (what CSV readers, fmpy's among them, parse), else as _format."""
    if port_type == "Boolean":
        return "1" if value else "0"
    return _format(value, port_type)


def _table(time, ports, values: Mapping[str, object], hold: bool) -> str:
    """One CSV of the cross-check: a quoted header (``time`` first), full-precision values.

    With ``hold``, the signals are sample-and-hold (a value set at t_k holds over
    [t_k, t_k+1)): the cross-check rules write such a step as two rows at t_k, the value before
    and the value after, so that an importer taking the right-hand value at a discontinuity
    (fmpy does) sets what our master set.
    """
    rows: list[list[str]] = []
    for i, t in enumerate(time):
        row = [repr(float(t)), *(_cell(values[p.name][i], p.type) for p in ports)]
        if hold and rows and row[1:] != rows[-1][1:]:
            rows.append([row[0], *rows[-1][1:]])
        rows.append(row)
    header = ",".join(f'"{name}"' for name in ["time", *(p.name for p in ports)])
    return "\n".join([header, *(",".join(row) for row in rows)]) + "\n"


def _input_signal(result, source: str, target: str, order: list[str]):
    """What ``target`` saw at its input over each step [t_k, t_k+1) of a Gauss-Seidel run.

    A source that steps before the target in the macro step has already moved on to t_k+1:
    the target took its output recorded at t_k+1 (the servo's torque, applied by the plant over
    [t_k, t_k+1)). A source that steps after it gave its output at t_k. The last row (t_n) is
    not stepped from; it repeats the last value.
    """
    values = result[source]
    if order.index(source.partition(".")[0]) < order.index(target):
        values = np.concatenate([values[1:], values[-1:]])
    return values


def _copy(source: Path, target: Path) -> None:
    with replacing(target) as partial:
        shutil.copyfile(source, partial)


_CROSSCHECK_README = """{model}: {description}

Exported by robotrack {version} with PythonFMU. At run time the FMU needs a Python 3 with its
standard library and shared library. On Linux its binary finds one in any host: the interpreter
already in the process, else $ROBOTRACK_LIBPYTHON, else the Python that built it
(resources/libpython.txt), else libpython3.X.so.1.0 on the loader's path. On Windows:
python3X.dll on PATH.

Reference: the closed loop TrajectoryGenerator -> ServoChain -> TrackPlant at the FMUs' start
values, stepped Gauss-Seidel (servo, plant, trajectory) at StepSize by robotrack's master.
{inputs}"""


def write_crosscheck(
    directory: str | Path,
    stop_time: float = 2.0,
    build_dir: Path | None = None,
    tool: str = "robotrack",
    platform: str = "linux64",
) -> list[Path]:
    """Write our FMUs in the FMI Cross-Check layout under ``directory``; return the model folders.

    Layout (FMI Cross-Check rules, the ``fmus`` tree of a vendor repository)::

        DIRECTORY/fmus/2.0/cs/linux64/robotrack/<version>/<Model>/
            <Model>.fmu        the FMU
            <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol
            <Model>_in.csv     the inputs over time (models with inputs)
            <Model>_ref.csv    the reference outputs
            ReadMe.txt         what the reference is and how it was made

    An importer runs each FMU alone, at its start values (the format has no parameters), so the
    reference is the closed loop of the three FMUs with no parameter set: the paper's 17.5 in
    move with the acceleration smoother (tau = 0.05 s), as the TrajectoryGenerator's start
    values have it, run by our master Gauss-Seidel at the servo's sample time. Each FMU's
    ``_in.csv`` holds the inputs the loop gave it, its ``_ref.csv`` the outputs it answered:
    fed with those inputs at StepSize, the FMU alone reproduces them to rounding (fmpy: the
    servo and the trajectory exactly, the plant within 1e-15 relative, from the step sizes
    that fmpy computes at the input events).
    """
    base = default_system()
    system = replace(base, components=tuple(replace(c, parameters={}) for c in base.components))
    paths, models = _models(system, build_dir)
    step = min(_sample_times(system, models))
    experiment = Experiment(stop_time=float(stop_time), step_size=step)
    validate(system, experiment, models)
    result = simulate(system, experiment, build_dir=build_dir)
    order = list(result.order)
    feeds = {c.target: c.source for c in system.connections}
    root = Path(directory) / "fmus" / "2.0" / "cs" / platform / tool / __version__
    folders = []
    for component in system.components:
        info = models[component.name]
        model = info.model_identifier
        folder = root / model
        folder.mkdir(parents=True, exist_ok=True)
        _copy(paths[component.name], folder / f"{model}.fmu")
        write_text(
            folder / f"{model}_ref.opt",
            f"StartTime, {float(experiment.start_time)!r}\nStopTime, {float(stop_time)!r}\n"
            f"StepSize, {step!r}\nRelTol, 1e-06\n",
        )
        # an input the loop leaves unconnected keeps its start value (the generator's measured_position)
        inputs = [
            p for p in info.ports.values() if p.causality == "input" and f"{component.name}.{p.name}" in feeds
        ]
        outputs = [p for p in info.ports.values() if p.causality == "output"]
        if inputs:
            values = {}
            for port in inputs:
                source = feeds[f"{component.name}.{port.name}"]
                values[port.name] = _input_signal(result, source, component.name, order)
            write_text(folder / f"{model}_in.csv", _table(result.time, inputs, values, hold=True))
        values = {p.name: result[f"{component.name}.{p.name}"] for p in outputs}
        write_text(folder / f"{model}_ref.csv", _table(result.time, outputs, values, hold=False))
        with zipfile.ZipFile(paths[component.name]) as archive:
            description = ET.fromstring(archive.read("modelDescription.xml")).get("description", "")
        note = (
            f"{model}_in.csv: sample-and-hold inputs; a step is two rows at the same time (the value\n"
            "before, then after): set the value after the step.\n"
            if inputs
            else ""
        )
        write_text(
            folder / "ReadMe.txt",
            _CROSSCHECK_README.format(model=model, description=description, version=__version__, inputs=note),
        )
        folders.append(folder)
    return folders


# --- the command line ----------------------------------------------------------------------------


def _system(args) -> tuple[System, Experiment]:
    if args.scenario:
        system, experiment = load_scenario(args.scenario)
    else:
        system, experiment = default_system(), Experiment()
    if getattr(args, "stop_time", None) is not None:
        experiment = replace(experiment, stop_time=args.stop_time)
    return system.with_parameters(parse_assignments(args.set)), experiment


def _describe_step(path: Path, experiment: Experiment, note: str) -> None:
    step = experiment.step_size
    print(f"{path}: stop time {experiment.stop_time:g} s, communication step {step:g} s ({note})")


def _count(number: int, noun: str) -> str:
    """``1 component``, ``3 components``."""
    return f"{number} {noun}{'' if number == 1 else 's'}"


def command_ssp(args) -> int:
    checks.output_file(args.output, "OUT.ssp")
    system, experiment = _system(args)
    version = int(args.fmi_version)
    ssp_version = int(args.ssp_version)
    target = write_ssp(system, experiment, args.output, step_size=args.step_size, fmi_version=version,
                       native=args.native, ssp_version=ssp_version)  # fmt: skip
    with zipfile.ZipFile(target) as archive:
        ssd = ET.fromstring(archive.read("SystemStructure.ssd"))
    step = float(ssd.find(f".//{{{OSP_ANNOTATION_NS}}}FixedStepAlgorithm").get("baseStepSize"))
    print(f"{target}: SSP {ssp_version}.0, {_count(len(system.components), 'component')} "
          f"({', '.join(system.names())}), {_count(len(system.connections), 'connection')}, "
          f"FMI {version}.0 FMUs{' (native C)' if args.native else ''}")  # fmt: skip
    if ssp_version == 2:
        print("  the servo and the trajectory generator with their FMI 3.0 sample clocks as clock "
              "connectors; no importer installed here reads SSP 2.0 (docs/third-party.md)")  # fmt: skip
    elif args.native and version == 3:
        print("  the servo and the trajectory generator without their FMI 3.0 sample clocks: "
              f"{SSP_WITHOUT_CLOCKS}; robotrack build --native --fmi-version 3 writes the clocked "
              "FMUs, --ssp-version 2 packs them as SSP 2.0")  # fmt: skip
    _describe_step(
        target,
        replace(experiment, step_size=step),
        "a Jacobi importer adds one step of delay between servo and plant",
    )
    return 0


def command_osp(args) -> int:
    checks.output_folder(args.output, "DIR")
    system, experiment = _system(args)
    target = write_osp(system, experiment, args.output, step_size=args.step_size, native=args.native)
    step = float(ET.parse(target).getroot().findtext(f"{{{OSP_NS}}}BaseStepSize"))
    count = len(set(resolve_fmus(system, native=args.native).values()))
    print(f"{target}: libcosim OspSystemStructure 0.1 and {count} FMUs{' (native C)' if args.native else ''}")
    _describe_step(target, replace(experiment, step_size=step), "libcosim's fixed-step algorithm is Jacobi")
    return 0


def command_container(args) -> int:
    checks.output_file(args.output, "OUT.fmu")
    system, experiment = _system(args)
    target = write_container(system, experiment, args.output, step_size=args.step_size, native=args.native)
    step = args.step_size if args.step_size is not None else experiment.step_size
    print(f"{target}: FMU container of {', '.join(system.names())}, internal step {step:g} s, "
          "Gauss-Seidel (sequential) inside")  # fmt: skip
    return 0


def command_crosscheck(args) -> int:
    checks.output_folder(args.output, "DIR")
    folders = write_crosscheck(args.output, stop_time=args.stop_time if args.stop_time is not None else 2.0)
    for folder in folders:
        print(folder)
    return 0
