"""Build the FMI 3.0 twins of the robot track's FMUs (PythonFMU3), and keep them in the build folder.

Each FMI 3.0 FMU runs the code of the FMI 2.0 one: its script is a subclass of
``fmus/fmi3/facade.py``'s ``Fmi3Facade`` whose core is the FMI 2.0 slave class of
``fmus/<model>.py``, packed into the FMU unchanged as a project file (with pythonfmu, the core's
base class). One implementation of each equation, two FMI versions. The variables keep their
names, causalities, variabilities, descriptions and SI units (``UnitDefinitions`` with the
base-unit exponents of :mod:`orchestrator.builder.build`); FMU state get/set and serialisation are
complete (the core's whole state, as in the FMI 2.0 FMU).

Module names: the packed core keeps the FMI 2.0 FMU's digest name
(``robotrack_track_plant_<digest>``: the same code under the same name, so an FMI 2.0 and an
FMI 3.0 FMU of one version can share a process), the facade and the script carry digests of
their own (SPEC section 6, the module-name trap).

Where they live: :func:`ensure_built` keeps them in the build folder as
:func:`orchestrator.builder.build.ensure_built` does the FMI 2.0 ones, each at
``<folder>/<script module name>/<Model>.fmu`` (``robotrack3_track_plant_<digest>``), so the two
versions of a model sit side by side and a changed source is a new folder.

PythonFMU3 FMUs can abort the process at exit after all results are written (SPEC section 6):
a process that loads them leaves with ``os._exit`` (the ``robotrack`` command does).
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable
from pathlib import Path

import pythonfmu
import pythonfmu3

from fmus import FMU_DIR, MODELS

from ..errors import BuildError
from . import loader
from .build import (
    _BUILD_LOCK,
    UNITS,
    built_as,
    default_build_dir,
    keep_built,
    module_name,
    slave_class,
    slave_modules,
    write_zip,
)

FACADE = FMU_DIR / "fmi3" / "facade.py"
_TOKEN_NAMESPACE = uuid.UUID("0b7c4f5e-3a91-4d2e-8f60-9e1d2c3b4a59")  # robotrack's FMI 3.0 tokens

_SCRIPT = '''"""{model} as an FMI 3.0 co-simulation FMU: written by orchestrator.builder.build3, do not edit.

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


def script_name(model: str) -> str:
    """The module name of ``model``'s FMI 3.0 script: ``robotrack3_<stem>_<digest>``, the digest
    covering the core's module name (its source, the shared slave module and the FMI 2.0 build),
    the facade, this module and the PythonFMU3 version."""
    source = _source(model)
    digest = _digest(module_name(source).encode(), FACADE.read_bytes(), Path(__file__).read_bytes(),
                     pythonfmu3.__version__.encode())  # fmt: skip
    return f"robotrack3_{source.stem}_{digest}"


def _source(model: str) -> Path:
    if model not in MODELS:
        raise BuildError(f"unknown model {model!r}; known: {', '.join(MODELS)}")
    return MODELS[model]


def build_fmi3(model: str, out_dir: Path) -> Path:
    """Build the FMI 3.0 FMU of ``model`` (a key of ``fmus.MODELS``) into ``out_dir``."""
    from pythonfmu3 import FmuBuilder

    source = _source(model)
    core = module_name(source)
    facade = f"robotrack_fmi3_facade_{_digest(FACADE.read_bytes())}"
    script_name_ = script_name(model)
    cls = slave_class(source)
    units = {unit: UNITS[unit][0] for unit in sorted({u for u, _ in cls.units.values()})}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robotrack_fmi3_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{script_name_}.py"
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
            for name in (script_name_, facade, *modules):
                sys.modules.pop(name, None)
    _complete(built, cls)
    return built


def _complete(fmu: Path, cls) -> None:
    """Pin what PythonFMU3 leaves loose, as :mod:`orchestrator.builder.build` does for FMI 2.0.

    Start values as ``repr`` of the core's defaults (PythonFMU3 writes 16 significant digits,
    which do not always read back to the same double), the outputs' real dependencies and the
    initial unknowns' from the core class, the lower bounds it declares (``min``), an
    instantiation token derived from the content instead of a random one, no build date, sorted
    zip entries with a fixed time stamp: the same sources give the same bytes.
    """
    with zipfile.ZipFile(fmu) as archive:
        entries = {i.filename: archive.read(i) for i in archive.infolist() if not i.is_dir()}
    root = ET.fromstring(entries.pop("modelDescription.xml"))
    root.attrib.pop("generationDateAndTime", None)
    root.set("description", cls.description)
    cosim = root.find("CoSimulation")
    # the facade saves the core's complete state (fmus/fmi3/facade.py): say so
    cosim.attrib.update(canGetAndSetFMUState="true", canSerializeFMUState="true")
    _default_experiment(root, cls)
    loader.install(entries, cosim.get("modelIdentifier"), 3)
    defaults = cls(instance_name="build")
    variables = {v.get("name"): v for v in root.find("ModelVariables")}
    for name, variable in variables.items():
        if variable.tag == "Float64" and variable.get("start") is not None and name != "time":
            variable.set("start", repr(float(getattr(defaults, name))))
        if variable.tag == "Float64" and name in getattr(cls, "minimums", {}):
            variable.set("min", repr(float(cls.minimums[name])))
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


def _default_experiment(root: ET.Element, cls) -> None:
    """The core's DefaultExperiment (start, stop, step, as the FMI 2.0 FMU's), which PythonFMU3
    does not write for a value set in the slave's ``__init__``; in the schema's place, after
    ``LogCategories`` (or the unit and type definitions)."""
    experiment = cls.default_experiment
    if experiment is None or root.find("DefaultExperiment") is not None:
        return
    attributes = {
        key: repr(float(value))
        for key, value in (
            ("startTime", experiment.start_time),
            ("stopTime", experiment.stop_time),
            ("stepSize", experiment.step_size),
        )  # fmt: skip
        if value is not None
    }
    element = ET.Element("DefaultExperiment", attributes)
    kinds = ("CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories")
    before = [i for i, child in enumerate(root) if child.tag in kinds]
    element.tail = root[before[-1]].tail
    root.insert(before[-1] + 1, element)


def build_all(out_dir: Path) -> dict[str, Path]:
    """Build every model as a plain ``out_dir/<Model>.fmu`` FMI 3.0 FMU; model name -> path."""
    return {model: build_fmi3(model, out_dir) for model in MODELS}


def stored_fmu(out_dir: Path, model: str) -> Path:
    """Where :func:`ensure_built` keeps ``model``'s FMI 3.0 FMU: ``<out_dir>/<script name>/<model>.fmu``."""
    return Path(out_dir) / script_name(model) / f"{model}.fmu"


def is_current(fmu: Path, model: str) -> bool:
    """True if ``fmu`` exists and is ``model``'s FMI 3.0 FMU as this build makes it now."""
    return built_as(fmu, script_name(model))


def ensure_built(
    out_dir: Path | None = None,
    names: list[str] | None = None,
    on_build: Callable[[str, Path], None] | None = None,
) -> dict[str, Path]:
    """The FMI 3.0 FMUs of the named models (default: all) in the build folder, built where
    missing; name -> FMU path. As :func:`orchestrator.builder.build.ensure_built`, whose folder it shares."""
    out_dir = default_build_dir() if out_dir is None else Path(out_dir)

    def build(name: str, target: Path) -> None:
        with _BUILD_LOCK, tempfile.TemporaryDirectory(prefix="robotrack_fmi3_") as tmp:
            built = build_fmi3(name, Path(tmp))
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(built, target)

    return keep_built(out_dir, names, lambda name: stored_fmu(out_dir, name), script_name, build, on_build)
