"""The robot track's three components as FMI 3.0 co-simulation FMUs (PythonFMU3), and a master.

Each FMI 3.0 FMU runs the code of the FMI 2.0 one: its script is a subclass of
``fmus/fmi3/facade.py``'s ``Fmi3Facade`` whose core is the FMI 2.0 slave class of
``fmus/<model>.py``, packed into the FMU unchanged as a project file (with pythonfmu, the core's
base class). One implementation of each equation, two FMI versions. The variables keep their
names, causalities, variabilities, descriptions and SI units (``UnitDefinitions`` with the
base-unit exponents of :mod:`orchestrator.build`).

Module names: the packed core keeps the FMI 2.0 FMU's digest name
(``robotrack_track_plant_<digest>``: the same code under the same name, so an FMI 2.0 and an
FMI 3.0 FMU of one version can share a process), the facade and the script carry digests of
their own (SPEC section 6, the module-name trap).

:func:`simulate_fmi3` closes the loop of the default system on fmpy's ``FMU3Slave``,
Gauss-Seidel in our master's order (servo, plant, trajectory), ``t = k*h``: at the servo's
sample time it is the sampled-data loop of SPEC section 6, like :func:`orchestrator.simulate`.

PythonFMU3 FMUs can abort the process at exit after all results are written (SPEC section 6):
load them in a child process that exits hard (``os._exit``), never in a test process.
"""

from __future__ import annotations

import hashlib
import io
import shutil
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from pathlib import Path

import pythonfmu
import pythonfmu3

from fmus import FMU_DIR, SOURCES

from ..build import SUPPORT, UNITS, module_name, slave_class, slave_modules, write_zip
from ..system import Experiment, default_system, gauss_seidel_order

FACADE = FMU_DIR / "fmi3" / "facade.py"
_TOKEN_NAMESPACE = uuid.UUID("0b7c4f5e-3a91-4d2e-8f60-9e1d2c3b4a59")  # robotrack's FMI 3.0 tokens

_SCRIPT = '''"""{model} as an FMI 3.0 co-simulation FMU: written by orchestrator.interop.fmi3, do not edit.

The FMI 2.0 slave class {model} (fmus/{stem}.py, packed as {core}.py) behind the FMI 3.0
facade of fmus/fmi3/facade.py (packed as {facade}.py).
"""

from pythonfmu3 import Fmi3Slave

from {core} import {model} as Core
from {facade} import Fmi3Facade


class {model}Fmi3(Fmi3Facade, Fmi3Slave):
    core_class = Core
    model_name = "{model}"
    unit_definitions = {units!r}
'''


def _digest(*parts: bytes) -> str:
    return hashlib.sha256(b"\0".join(parts)).hexdigest()[:12]


def build_fmi3(model: str, out_dir: Path) -> Path:
    """Build the FMI 3.0 FMU of ``model`` (a key of ``fmus.SOURCES``) into ``out_dir``."""
    from pythonfmu3 import FmuBuilder

    source = SOURCES[model]
    core = module_name(source)
    digest = _digest(source.read_bytes(), SUPPORT.read_bytes(), FACADE.read_bytes(),
                     Path(__file__).read_bytes(), pythonfmu3.__version__.encode())  # fmt: skip
    facade = f"robotrack_fmi3_facade_{_digest(FACADE.read_bytes())}"
    script_name = f"robotrack3_{source.stem}_{digest}"
    cls = slave_class(source)
    units = {unit: UNITS[unit][0] for unit in sorted({u for u, _ in cls.units.values()})}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robotrack_fmi3_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{script_name}.py"
        script.write_text(
            _SCRIPT.format(model=model, stem=source.stem, core=core, facade=facade, units=units)
        )
        project = tmp / "project"
        project.mkdir()
        modules = slave_modules(source)  # the core under its digest name, and what it imports
        for name, code in modules.items():
            (project / f"{name}.py").write_bytes(code)
        shutil.copyfile(FACADE, project / f"{facade}.py")
        shutil.copytree(Path(pythonfmu.__file__).parent, project / "pythonfmu",
                        ignore=shutil.ignore_patterns("__pycache__", "resources"))  # fmt: skip
        dont_write_bytecode = sys.dont_write_bytecode
        sys.dont_write_bytecode = True
        try:
            built = FmuBuilder.build_FMU(
                script,
                dest=out_dir,
                project_files=[*project.iterdir()],
                canHandleVariableCommunicationStepSize=True,
                needsExecutionTool=False,
            )
        finally:
            sys.dont_write_bytecode = dont_write_bytecode
            for name in (script_name, facade, *modules):
                sys.modules.pop(name, None)
    _complete(built, cls)
    return built


def _complete(fmu: Path, cls) -> None:
    """Pin what PythonFMU3 leaves loose, as :mod:`orchestrator.build` does for FMI 2.0.

    Start values as ``repr`` of the core's defaults (PythonFMU3 writes 16 significant digits,
    which do not always read back to the same double), the outputs' real dependencies and the
    initial unknowns' from the core class, an instantiation token derived from the content
    instead of a random one, no build date, sorted zip entries with a fixed time stamp: the
    same sources give the same bytes.
    """
    with zipfile.ZipFile(fmu) as archive:
        entries = {i.filename: archive.read(i) for i in archive.infolist() if not i.is_dir()}
    root = ET.fromstring(entries.pop("modelDescription.xml"))
    root.attrib.pop("generationDateAndTime", None)
    defaults = cls(instance_name="build")
    variables = {v.get("name"): v for v in root.find("ModelVariables")}
    for name, variable in variables.items():
        if variable.tag == "Float64" and variable.get("start") is not None and name != "time":
            variable.set("start", repr(float(getattr(defaults, name))))
    reference = {name: v.get("valueReference") for name, v in variables.items()}
    structure = root.find("ModelStructure")
    for element in structure:
        name = next(n for n, vr in reference.items() if vr == element.get("valueReference"))
        table = cls.output_dependencies if element.tag == "Output" else cls.initial_dependencies
        if name in table:
            element.set("dependencies", " ".join(reference[d] for d in table[name]))
            if element.tag == "Output" and table[name]:
                kind = "discrete" if variables[name].get("variability") == "discrete" else "dependent"
                element.set("dependenciesKind", " ".join([kind] * len(table[name])))
    root.set("instantiationToken", "")
    content = hashlib.sha256(ET.tostring(root))
    for filename in sorted(entries):
        content.update(filename.encode() + b"\0" + hashlib.sha256(entries[filename]).digest())
    root.set("instantiationToken", f"{{{uuid.uuid5(_TOKEN_NAMESPACE, content.hexdigest())}}}")
    buffer = io.BytesIO()
    ET.ElementTree(root).write(buffer, encoding="UTF-8", xml_declaration=True)
    entries["modelDescription.xml"] = buffer.getvalue() + b"\n"
    write_zip(entries, fmu)


def build_all(out_dir: Path) -> dict[str, Path]:
    """Build the FMI 3.0 FMUs of the three components; model name -> path."""
    return {model: build_fmi3(model, out_dir) for model in SOURCES}


def simulate_fmi3(
    folder: Path, stop_time: float, step_size: float, columns: Sequence[str], system=None
) -> dict[str, list]:
    """Run the default system (or ``system``) on the FMI 3.0 FMUs in ``folder`` with fmpy.

    Gauss-Seidel in our master's order, ``t = k*h``; returns ``time`` (k = 1..n) and the
    ``columns`` (``instance.variable``) after each step. Every FMI call goes through fmpy,
    which raises on a status other than OK.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    from ..system import model_info

    system = default_system() if system is None else system
    order = gauss_seidel_order(
        system, {c.name: model_info(Path(folder) / f"{c.fmu}.fmu") for c in system.components}
    )
    experiment = Experiment(stop_time=stop_time, step_size=step_size)
    instances, variables = {}, {}
    try:
        for component in system.components:
            path = Path(folder) / f"{component.fmu}.fmu"
            description = read_model_description(str(path), validate=True)
            variables[component.name] = {v.name: v for v in description.modelVariables}
            fmu = FMU3Slave(
                guid=description.guid,
                unzipDirectory=extract(str(path)),
                modelIdentifier=description.coSimulation.modelIdentifier,
                instanceName=component.name,
            )
            fmu.instantiate()
            instances[component.name] = fmu
            fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
            for name, value in component.parameters.items():
                _set(fmu, variables[component.name][name], value)
        feeds = {}
        for connection in system.connections:
            source, _, output = connection.source.partition(".")
            target, _, input_ = connection.target.partition(".")
            feeds.setdefault(target, []).append(
                (source, variables[source][output], variables[target][input_])
            )

        def set_inputs(name):
            for source, out, in_ in feeds.get(name, []):
                _set(instances[name], in_, _get(instances[source], out))

        for name in order:
            set_inputs(name)
            instances[name].exitInitializationMode()
        result = {"time": [], **{column: [] for column in columns}}
        h = float(step_size)
        for k in range(experiment.n_steps):
            for name in order:
                set_inputs(name)
                instances[name].doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            result["time"].append((k + 1) * h)
            for column in columns:
                instance, _, variable = column.partition(".")
                result[column].append(_get(instances[instance], variables[instance][variable]))
        for fmu in instances.values():
            fmu.terminate()
        return result
    finally:
        for fmu in instances.values():
            fmu.freeInstance()


def _get(fmu, variable):
    getter = {"Float64": fmu.getFloat64, "Int32": fmu.getInt32, "Boolean": fmu.getBoolean}[variable.type]
    return getter([variable.valueReference])[0]


def _set(fmu, variable, value):
    setter = {
        "Float64": fmu.setFloat64,
        "Int32": fmu.setInt32,
        "Boolean": fmu.setBoolean,
        "String": fmu.setString,
    }[variable.type]
    setter([variable.valueReference], [value])
