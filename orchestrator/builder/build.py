"""Build the robot track's FMUs with pythonfmu, then complete and pin their metadata.

pythonfmu 0.7.0 writes no units, no output dependencies and no InitialUnknowns, sets
``needsExecutionTool="true"``, stamps the build time and a random GUID (SPEC section 6). This
module builds each slave with pythonfmu and rewrites ``modelDescription.xml`` from the metadata
that the slave class declares (``units``, ``output_dependencies``, ``initial_dependencies``):

- every Real carries its SI unit, with ``UnitDefinitions`` (base units and the paper's display
  units: lb.in, in, mil), and the lower bound the slave checks where it declares one
  (``minimums``: ``min``, for the servo's tunable gains);
- ``ModelStructure`` lists the outputs with their real dependencies and the InitialUnknowns;
- the capability flags say what is true (``needsExecutionTool="false"``; FMU state get/set and
  serialisation, since every piece of state is saved);
- the build is reproducible: the slave module is named after a digest of its source
  (``robotrack_track_plant_<digest>``), and so is the module every slave shares
  (``fmus/slave_support.py`` as ``robotrack_slave_support_<digest>``, packed beside it, the
  slave's import rewritten to that name), which keeps two versions of one FMU, or our FMUs and
  another vendor's, apart in one interpreter and defeats pythonfmu's stale-module trap; the GUID
  is derived from the content; the zip entries are sorted and carry a fixed timestamp.
  Rebuilding unchanged sources gives byte-identical FMUs;
- the slave module that pythonfmu loads is one import of the slave's code (packed as
  ``<module name>_code``): pythonfmu runs that module's text again for every instance and keeps
  what it defines (:func:`slave_modules`).

Where the built-in models live (:func:`ensure_built`, what ``robotrack run`` and every tool use):
a build folder per user, not per working folder: ``$ROBOTRACK_BUILD_DIR`` if set, else
:func:`user_cache_dir` / ``fmus`` (on Linux ``$XDG_CACHE_HOME/robotrack/fmus``, by default
``~/.cache/robotrack/fmus``). The folder is a store keyed by the build identity: each model's FMU
is ``<folder>/<module name>/<Model>.fmu``, the module name being the digest-named slave module
above. A changed source is a new name, so it is built once, beside the old one; a file once
written there never changes. So two checkouts or versions of robotrack can share the folder,
and a process never loads an FMU that another one replaced after it checked it. Two processes
that build the same model at once take turns on a lock file: the second finds the first's FMU
and builds nothing (each write is a complete file renamed into place in any case). Versions of a
model not used for :data:`PRUNE_AFTER_DAYS` days are removed when a new version is built.
``robotrack build --out DIR`` writes plain ``DIR/<Model>.fmu`` files, to hand to other tools.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import inspect
import io
import os
import sys
import tempfile
import threading
import time
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import pythonfmu
from pythonfmu import Fmi2Slave, FmuBuilder

from fmus import FMU_DIR, MODELS

from .. import __version__
from ..errors import BuildError
from ..files import replacing
from . import loader

#: the environment variable that names the build folder (the user cache by default)
BUILD_DIR_VARIABLE = "ROBOTRACK_BUILD_DIR"
#: a model's versions in the build folder unused for this long are removed when another is built
PRUNE_AFTER_DAYS = 30
#: the module every slave shares (fmus/slave_support.py), packed beside it under a digest name
SUPPORT = FMU_DIR / "slave_support.py"
_SUPPORT_IMPORT = b"from fmus.slave_support import "

LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
INCH = 0.0254  # m

# unit name -> (SI base-unit exponents, {display unit: factor}); display = factor * SI value
UNITS: dict[str, tuple[dict[str, int], dict[str, float]]] = {
    "1": ({}, {}),
    "s": ({"s": 1}, {"ms": 1e3}),
    "rad": ({"rad": 1}, {"deg": 180.0 / 3.141592653589793}),
    "rad/s": ({"rad": 1, "s": -1}, {"rpm": 30.0 / 3.141592653589793}),
    "1/rad": ({"rad": -1}, {}),
    "m": ({"m": 1}, {"mm": 1e3, "in": 1.0 / INCH, "mil": 1e3 / INCH}),
    "m/rad": ({"m": 1, "rad": -1}, {"in/rad": 1.0 / INCH}),
    "m/s": ({"m": 1, "s": -1}, {"in/s": 1.0 / INCH}),
    "m/s2": ({"m": 1, "s": -2}, {"in/s2": 1.0 / INCH}),
    "m/s3": ({"m": 1, "s": -3}, {"in/s3": 1.0 / INCH}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {"lb.in": 1.0 / LB_IN}),
    "N.m/A": ({"kg": 1, "m": 2, "s": -2, "A": -1}, {"lb.in/A": 1.0 / LB_IN}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {"lb.in.s/rad": 1.0 / LB_IN}),
    "kg.m2": ({"kg": 1, "m": 2}, {"lb.in.s2": 1.0 / LB_IN}),
    "N/m": ({"kg": 1, "s": -2}, {"lb/in": INCH / 4.4482216152605}),
    "N.s/m": ({"kg": 1, "s": -1}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {"lbf": 1.0 / 4.4482216152605}),
    "kg": ({"kg": 1}, {}),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, {}),
    "A": ({"A": 1}, {}),
    "A/V": ({"kg": -1, "m": -2, "s": 3, "A": 2}, {}),
}
_FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
# pythonfmu's builder changes process-wide state (sys.path, sys.modules): one build at a time
_BUILD_LOCK = threading.Lock()
_GUID_NAMESPACE = uuid.UUID("6f1d3c2a-5b8e-4f0a-9c7d-2e4b6a8c0d1f")  # robotrack's own namespace


def slave_class(source: Path) -> type[Fmi2Slave]:
    """Load ``source`` under a private module name and return the Fmi2Slave class it defines."""
    name = f"_robotrack_build_{source.stem}"
    spec = importlib.util.spec_from_file_location(name, source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    classes = [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj) and issubclass(obj, Fmi2Slave) and obj.__module__ == name
    ]
    if len(classes) != 1:
        raise BuildError(f"{source} must define exactly one Fmi2Slave class, found {len(classes)}")
    return classes[0]


def _digest(*parts: bytes) -> str:
    return hashlib.sha256(b"".join(parts) + pythonfmu.__version__.encode()).hexdigest()[:12]


def support_module_name() -> str:
    """The name of the shared slave module inside an FMU: ``robotrack_slave_support_<digest>``."""
    return f"robotrack_slave_support_{_digest(SUPPORT.read_bytes(), Path(__file__).read_bytes())}"


def module_name(source: Path) -> str:
    """The unique module name of a slave inside its FMU: stem plus a digest of what built it.

    The digest covers the slave source, the shared slave module, this build module, the FMUs'
    loader (``fmus/loader.c`` and the FMI headers it is compiled with) and the pythonfmu version,
    so an FMU whose module name matches is up to date (see :func:`ensure_built`).
    """
    digest = _digest(
        Path(source).read_bytes(), SUPPORT.read_bytes(), Path(__file__).read_bytes(), loader.source_digest()
    )
    return f"robotrack_{Path(source).stem}_{digest}"


_ENTRY = '''"""pythonfmu's slave module: {cls}, from {code} (orchestrator.builder.build.slave_modules)."""

from {code} import {cls}  # noqa: F401

# pythonfmu 0.7.0 runs this text again for every instance it creates, with this module's namespace
# as its globals, and releases one reference to that namespace more than it takes each time (a
# namespace that nothing else holds is freed while the module lives: measured, the second instance
# then finds no {cls}). Each run keeps one, so that the count never falls.
globals().setdefault("_KEPT", []).append(globals())
'''


def slave_modules(source: Path) -> dict[str, bytes]:
    """The Python modules of a slave inside its FMU: module name -> source, the entry first.

    The entry, under :func:`module_name` (what ``slavemodule.txt`` names), only imports the slave
    class from the slave's code, packed as ``<module name>_code`` with its import of
    ``fmus.slave_support`` rewritten to the digest-named copy of that module, which comes last
    (when the slave uses it). pythonfmu 0.7.0 runs the text of the entry again for every instance
    it creates, and what that defines is never freed (measured: the three slave classes with
    their functions, ~130 kB per one-shot simulate of the three FMUs): an entry of one import
    defines nothing new.
    """
    code = Path(source).read_bytes()
    name, cls = module_name(source), slave_class(source).__name__
    entry = _ENTRY.format(cls=cls, code=f"{name}_code").encode()
    modules = {name: entry, f"{name}_code": code}
    if _SUPPORT_IMPORT in code:
        support = support_module_name()
        modules[f"{name}_code"] = code.replace(_SUPPORT_IMPORT, f"from {support} import ".encode())
        modules[support] = SUPPORT.read_bytes()
    return modules


def user_cache_dir() -> Path:
    """robotrack's folder in the platform's per-user cache.

    Linux and other Unix: ``$XDG_CACHE_HOME/robotrack``, by default ``~/.cache/robotrack`` (the XDG
    base directory specification); macOS: ``~/Library/Caches/robotrack``; Windows:
    ``%LOCALAPPDATA%\\robotrack\\Cache``.
    """
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "robotrack" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "robotrack"
    base = os.environ.get("XDG_CACHE_HOME", "")
    # the specification: a relative path is invalid and is ignored
    return (Path(base) if os.path.isabs(base) else Path.home() / ".cache") / "robotrack"


def default_build_dir() -> Path:
    """``$ROBOTRACK_BUILD_DIR``, else :func:`user_cache_dir` / ``fmus``: the same folder from any
    working directory."""
    configured = os.environ.get(BUILD_DIR_VARIABLE, "")
    return Path(configured).expanduser() if configured else user_cache_dir() / "fmus"


def built_as(fmu: Path, module: str) -> bool:
    """True if ``fmu`` exists and is a pythonfmu FMU of the slave module ``module``."""
    try:
        with zipfile.ZipFile(fmu) as archive:
            return archive.read("resources/slavemodule.txt").decode().strip() == module
    except (OSError, KeyError, zipfile.BadZipFile):
        return False


def is_current(fmu: Path, source: Path) -> bool:
    """True if ``fmu`` exists and was built from ``source`` as it is now, by this build."""
    return built_as(fmu, module_name(source))


def stored_fmu(out_dir: Path, name: str) -> Path:
    """Where :func:`ensure_built` keeps model ``name`` in the build folder ``out_dir``:
    ``<out_dir>/<module name>/<name>.fmu``."""
    if name not in MODELS:
        raise BuildError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return Path(out_dir) / module_name(MODELS[name]) / f"{name}.fmu"


@contextlib.contextmanager
def _exclusive(lock_file: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``lock_file`` (created if missing) across processes; where the
    platform has no ``fcntl`` (Windows), no lock: the writes are atomic renames of identical
    bytes, so concurrent builds only repeat work."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_file, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_built(
    out_dir: Path | None = None,
    names: list[str] | None = None,
    on_build: Callable[[str, Path], None] | None = None,
) -> dict[str, Path]:
    """The named models (default: all) in the build folder, built where missing; name -> FMU path.

    Parameters
    ----------
    out_dir
        The build folder (default :func:`default_build_dir`); each model is kept at
        :func:`stored_fmu`, so a model is rebuilt only when its sources (or this build, or
        pythonfmu) change.
    names
        Model names, keys of ``fmus.MODELS``.
    on_build
        Called with the name and path of each model this call built (not of those it found).
    """
    out_dir = default_build_dir() if out_dir is None else Path(out_dir)
    return keep_built(
        out_dir,
        names,
        lambda name: stored_fmu(out_dir, name),
        lambda name: module_name(MODELS[name]),
        lambda name, target: build_fmu(MODELS[name], target.parent),
        on_build,
    )


def keep_built(
    out_dir: Path,
    names: list[str] | None,
    stored: Callable[[str], Path],
    module: Callable[[str], str],
    build: Callable[[str, Path], None],
    on_build: Callable[[str, Path], None] | None,
) -> dict[str, Path]:
    """The build folder's cache, for either FMI version: each model at ``stored(name)``, current
    while it is built as the slave module ``module(name)``, else built there by ``build(name,
    target)`` under a lock across processes, the model's unused old versions pruned."""
    paths = {}
    for name in MODELS if names is None else names:
        target = stored(name)
        if not _current(target, module(name)):
            with _exclusive(out_dir / f".{target.parent.name}.lock"):
                if not _current(target, module(name)):  # another process may have built it meanwhile
                    build(name, target)
                    _prune(out_dir, target.parent)
                    if on_build is not None:
                        on_build(name, target)
        with contextlib.suppress(OSError):  # a read-only shared folder: used, but not marked
            os.utime(target.parent)
        paths[name] = target
    return paths


def _current(fmu: Path, module: str) -> bool:
    """True if ``fmu`` is built as ``module`` and has the binary this machine would give it now:
    an FMU that got PythonFMU's plain binary for want of a C compiler is built again once the
    loader compiles (:mod:`orchestrator.builder.loader`)."""
    if not built_as(fmu, module):
        return False
    if loader.binary_kind(fmu) == loader.LOADER:
        return True
    return loader.loader_binary(2)[0] is None


def _prune(out_dir: Path, keep: Path) -> None:
    """Remove the other versions of ``keep``'s model (the folders of the same slave module stem)
    that no build or run has used for :data:`PRUNE_AFTER_DAYS` days."""
    stem = keep.name.rpartition("_")[0] + "_"
    limit = time.time() - PRUNE_AFTER_DAYS * 86400.0
    for folder in out_dir.glob(f"{stem}*"):
        if folder == keep or not folder.is_dir() or folder.name.rpartition("_")[0] + "_" != stem:
            continue
        with contextlib.suppress(OSError):
            if folder.stat().st_mtime < limit:
                for entry in folder.iterdir():
                    entry.unlink()
                folder.rmdir()


def build_fmu(source: Path, out_dir: Path) -> Path:
    """Build one FMU from a slave source file and complete its model description.

    Parameters
    ----------
    source : Path
        A slave file of ``fmus/`` (or any file in the same shape).
    out_dir : Path
        Destination folder, created if missing.

    Returns
    -------
    Path
        The written ``<ModelIdentifier>.fmu``.
    """
    source = Path(source).resolve()
    if not source.is_file():
        raise BuildError(f"slave source {source} does not exist")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cls = slave_class(source)
    modules = slave_modules(source)
    with _BUILD_LOCK, tempfile.TemporaryDirectory(prefix="robotrack_build_") as tmp:
        tmp = Path(tmp)
        files = []
        for name, code in modules.items():
            files.append(tmp / f"{name}.py")
            files[-1].write_bytes(code)
        dont_write_bytecode = sys.dont_write_bytecode
        sys.dont_write_bytecode = True
        try:
            raw = FmuBuilder.build_FMU(files[0], dest=tmp / "raw", project_files=files[1:])
        finally:
            sys.dont_write_bytecode = dont_write_bytecode
            for name in modules:
                sys.modules.pop(name, None)
            while str(tmp) in sys.path:
                sys.path.remove(str(tmp))
        target = out_dir / raw.name
        _write_reproducible(raw, target, cls)
    return target


def build_all(out_dir: Path) -> dict[str, Path]:
    """Build every model (the robot track's three FMUs and the extra plants) as plain
    ``out_dir/<Model>.fmu`` files (``robotrack build --out``); name -> FMU path."""
    return {identifier: build_fmu(source, out_dir) for identifier, source in MODELS.items()}


def _write_reproducible(raw: Path, target: Path, cls: type[Fmi2Slave]) -> None:
    with zipfile.ZipFile(raw) as archive:
        entries = {info.filename: archive.read(info) for info in archive.infolist() if not info.is_dir()}
    root = ET.fromstring(entries.pop("modelDescription.xml"))
    _complete_model_description(root, cls)
    loader.install(entries, root.find("CoSimulation").get("modelIdentifier"), 2)
    content = hashlib.sha256()
    for filename in sorted(entries):
        content.update(filename.encode() + b"\0" + hashlib.sha256(entries[filename]).digest())
    content.update(ET.tostring(root, encoding="utf-8"))
    root.set("guid", f"{{{uuid.uuid5(_GUID_NAMESPACE, content.hexdigest())}}}")
    ET.indent(root)
    buffer = io.BytesIO()
    ET.ElementTree(root).write(buffer, encoding="UTF-8", xml_declaration=True)
    entries["modelDescription.xml"] = buffer.getvalue() + b"\n"
    write_zip(entries, target)


def write_zip(entries: Mapping[str, bytes], target: Path) -> Path:
    """A zip archive with sorted entries and fixed timestamps (byte-identical for equal input),
    written to a temporary name and renamed."""
    with replacing(target) as partial, zipfile.ZipFile(partial, "w") as archive:
        for filename in sorted(entries):
            info = zipfile.ZipInfo(filename, date_time=_FIXED_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = 0o644 << 16
            archive.writestr(info, entries[filename])
    return target


def _complete_model_description(root: ET.Element, cls: type[Fmi2Slave]) -> None:
    root.attrib.pop("generationDateAndTime", None)
    root.set("guid", "")  # pythonfmu's is random (uuid1); the real one is derived from the content
    root.set("generationTool", f"robotrack {__version__} (PythonFMU {pythonfmu.__version__})")
    root.set("version", __version__)
    cosim = root.find("CoSimulation")
    cosim.attrib.update(
        needsExecutionTool="false",
        canHandleVariableCommunicationStepSize="true",
        canInterpolateInputs="false",
        canBeInstantiatedOnlyOncePerProcess="false",
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
    )
    variables = root.find("ModelVariables")
    index = {}
    used_units = set()
    defaults = cls(instance_name="build")
    for i, variable in enumerate(variables, start=1):
        name = variable.get("name")
        index[name] = i
        typed = variable[0]
        if typed.tag == "Real" and typed.get("start") is not None:
            # pythonfmu writes 16 significant digits; repr round-trips every double exactly
            typed.set("start", repr(float(getattr(defaults, name))))
        if not variable.get("description"):
            raise BuildError(f"{cls.__name__}.{name} has no description")
        if variable.get("causality") == "output":
            variable.set("initial", "calculated")
        if typed.tag != "Real":
            continue
        if name not in cls.units:
            raise BuildError(f"{cls.__name__}.{name} is a Real without a unit in {cls.__name__}.units")
        unit, display = cls.units[name]
        typed.set("unit", unit)
        if name in getattr(cls, "minimums", {}):  # a lower bound the slave checks (a tunable gain's)
            typed.set("min", repr(float(cls.minimums[name])))
        used_units.add(unit)
        if display is not None:
            if display not in UNITS[unit][1]:
                raise BuildError(f"display unit {display!r} is not defined for {unit!r}")
            typed.set("displayUnit", display)

    definitions = ET.Element("UnitDefinitions")
    for unit in sorted(used_units):
        exponents, displays = UNITS[unit]
        element = ET.SubElement(definitions, "Unit", name=unit)
        ET.SubElement(element, "BaseUnit", {key: str(value) for key, value in exponents.items()})
        for display, factor in displays.items():
            ET.SubElement(element, "DisplayUnit", name=display, factor=repr(factor))
    root.insert(list(root).index(cosim) + 1, definitions)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v.get("name") for v in variables if v.get("causality") == "output"]
    if set(outputs) != set(cls.output_dependencies) or set(outputs) != set(cls.initial_dependencies):
        raise BuildError(f"{cls.__name__}: output_dependencies/initial_dependencies must list every output")
    variability = {v.get("name"): v.get("variability", "continuous") for v in variables}
    outputs_node = ET.SubElement(structure, "Outputs")
    for name in outputs:
        depends = [str(index[d]) for d in cls.output_dependencies[name]]
        # a sampled (discrete) output follows its inputs at its sample instants only
        kind = "discrete" if variability[name] == "discrete" else "dependent"
        ET.SubElement(
            outputs_node,
            "Unknown",
            index=str(index[name]),
            dependencies=" ".join(depends),
            dependenciesKind=" ".join([kind] * len(depends)),
        )
    initial_node = ET.SubElement(structure, "InitialUnknowns")
    for name in outputs:
        depends = [str(index[d]) for d in cls.initial_dependencies[name]]
        ET.SubElement(initial_node, "Unknown", index=str(index[name]), dependencies=" ".join(depends))
