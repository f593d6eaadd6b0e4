"""Native FMUs: the models' C twins (``fmus/native/``) compiled into FMI 2.0 and FMI 3.0 FMUs.

Each model has a C file (``fmus/native/<stem>.c``) that mirrors its Python slave function for
function, and one FMI glue per version (``fmi2Functions.c``, ``fmi3Functions.c`` over
``glue.c``) mirrors the slaves' shared life cycle (``fmus/slave_support.py``). What the two must
share exactly is generated here from the Python slave, the one source of truth:
``<stem>_variables.h`` holds the struct of the registered variables (one field per variable, in
registration order, element arrays for ``name[i]``), their start values (``float.hex``: the
same doubles), and the table of value references (FMI 2.0: pythonfmu's order; FMI 3.0: one more,
the facade's ``time`` being 0), kinds, causalities and offsets.

The FMU's model description is the pythonfmu FMU's, as :mod:`orchestrator.builder.build` and
:mod:`orchestrator.builder.build3` complete it (names, value references, units, causality, start values,
descriptions, dependencies), with what is true of a native binary: the generation tool, the
source files (FMI 2.0 ``SourceFiles``; FMI 3.0 ``sources/buildDescription.xml``) and a GUID /
instantiation token from the content. The sources are packed under ``sources/`` (the FMI headers
are not: the importer has them), so a tool on another platform can compile them.

Compiled with the system's C compiler (``$CC``, else ``cc``/``gcc``) with flags that keep IEEE
results (no fused multiply-add, no fast-math) and the FMI headers of the installed fmpy
package; a missing compiler is a clear refusal.
"""

from __future__ import annotations

import hashlib
import io
import re
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from fmus import FMU_DIR, MODELS

from .. import __version__
from ..errors import BuildError
from . import loader
from .build import slave_class

NATIVE_DIR = FMU_DIR / "native"
#: the sources every model's binary is made of, beside the model's own C file and its header
GLUE = ("model.h", "slave_support.h", "slave_support.c", "glue.h", "glue.c")
GLUE_OF_VERSION = {2: "fmi2Functions.c", 3: "fmi3Functions.c"}
#: IEEE results, warnings as errors, only the FMI functions exported
FLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-D_DEFAULT_SOURCE", "-Wall", "-Wextra", "-Werror",
         "-ffp-contract=off", "-fno-fast-math", "-fvisibility=hidden")  # fmt: skip

_KINDS = {"Real": ("double", "KIND_REAL"), "Integer": ("int", "KIND_INTEGER"),
          "Boolean": ("int", "KIND_BOOLEAN"), "String": ("char *", "KIND_STRING")}  # fmt: skip
_CAUSALITIES = {"parameter": "CAUSALITY_PARAMETER", "input": "CAUSALITY_INPUT", "output": "CAUSALITY_OUTPUT"}
_ELEMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]$")


def stem(model: str) -> str:
    """The file stem of ``model``'s slave (``track_plant`` for ``TrackPlant``)."""
    if model not in MODELS:
        raise BuildError(f"unknown model {model!r}; known: {', '.join(MODELS)}")
    return Path(MODELS[model]).stem


def model_source(model: str) -> Path:
    """``fmus/native/<stem>.c``."""
    return NATIVE_DIR / f"{stem(model)}.c"


def _c_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def _c_value(kind: str, value) -> str:
    if kind == "Real":
        value = float(value)
        if value != value:
            return "NAN"
        if value in (float("inf"), float("-inf")):
            return "INFINITY" if value > 0 else "-INFINITY"
        return value.hex()
    if kind == "Boolean":
        return "1" if value else "0"
    if kind == "Integer":
        return str(int(value))
    return _c_string(str(value))


def variables_header(model: str) -> str:
    """The generated ``<stem>_variables.h`` of ``model`` (see the module docstring)."""
    cls = slave_class(MODELS[model])
    slave = cls(instance_name="build")
    name = stem(model)
    struct, guard = f"{model}Variables", f"ROBOTRACK_{name.upper()}_VARIABLES_H"
    fields: dict[str, tuple[str, int]] = {}  # C field -> (kind, number of elements; 0: a scalar)
    rows, defaults = [], []
    for reference, variable in sorted(slave.vars.items()):
        kind = type(variable).__name__
        if kind not in _KINDS:
            raise BuildError(f"{model}.{variable.name}: variables of type {kind} have no C twin")
        element = _ELEMENT.match(variable.name)
        if element:
            field, place = element.group(1), f"{element.group(1)}[{int(element.group(2)) - 1}]"
        else:
            field, place = variable.name, variable.name
        count = int(element.group(2)) if element else 0
        if field in fields and (fields[field][0] != kind or not element):
            raise BuildError(f"{model}.{variable.name}: the C field {field} would be declared twice")
        fields[field] = (kind, max(count, fields.get(field, (kind, 0))[1]))
        causality = _CAUSALITIES[variable.causality.name]
        rows.append(f"    {{{_c_string(variable.name)}, {reference}u, {reference + 1}u, {_KINDS[kind][1]}, "
                    f"{causality}, offsetof({struct}, {place})}},")  # fmt: skip
        defaults.append(f"    v->{place} = {_c_value(kind, getattr(slave, variable.name))};")
    declarations = []
    for field, (kind, count) in fields.items():
        c_type = _KINDS[kind][0]
        separator = "" if c_type.endswith("*") else " "
        declarations.append(f"    {c_type}{separator}{field}{f'[{count}]' if count else ''};")
    return "\n".join(
        [
            f"/* {model}'s variables: generated from fmus/{name}.py by "
            "orchestrator.builder.native; do not edit. */",
            f"#ifndef {guard}",
            f"#define {guard}",
            "",
            "#include <math.h>",
            "#include <stddef.h>",
            "",
            '#include "model.h"',
            "",
            "/* One field per registered variable, in the slave's order. */",
            "typedef struct {",
            *declarations,
            f"}} {struct};",
            "",
            f"/* The start values of {model}.__init__ (strings: literals, copied by the glue). */",
            f"static inline void {name}_defaults({struct} *v) {{",
            *defaults,
            "}",
            "",
            "/* name, FMI 2.0 and FMI 3.0 value references, kind, causality, offset in the struct */",
            f"static const Variable {name.upper()}_VARIABLES[] = {{",
            *rows,
            "};",
            "",
            "#endif",
            "",
        ]
    )


def sources(model: str, fmi_version: int) -> dict[str, bytes]:
    """The C sources of ``model``'s native binary for ``fmi_version``: name -> bytes (the generated
    variables header included)."""
    files = {name: (NATIVE_DIR / name).read_bytes() for name in (*GLUE, GLUE_OF_VERSION[fmi_version])}
    source = model_source(model)
    if not source.is_file():
        raise BuildError(f"{model} has no native twin yet ({source.relative_to(FMU_DIR.parent)} is missing)")
    files[source.name] = source.read_bytes()
    files[f"{stem(model)}_variables.h"] = variables_header(model).encode()
    return files


def compile_binary(model: str, fmi_version: int, folder: Path, clocks: bool = True) -> Path:
    """Compile ``model``'s native binary for ``fmi_version`` into ``folder``; its path. Without
    ``clocks`` an FMI 3.0 binary has no input clock and no event mode (``ROBOTRACK_CLOCKS=0``).

    Raises BuildError if there is no C compiler or the compile fails (with the compiler's words).
    """
    command = loader.compiler()
    if command is None:
        raise BuildError("native FMUs need a C compiler: none found (set CC, or install cc or gcc)")
    files = sources(model, fmi_version)
    with tempfile.TemporaryDirectory(prefix="robotrack_native_") as tmp:
        for name, data in files.items():
            (Path(tmp) / name).write_bytes(data)
        output = Path(folder) / f"{model}.so"
        compiled = [name for name in files if name.endswith(".c")]
        defines = [f"-DFMI_VERSION={fmi_version}"] + ([] if clocks else ["-DROBOTRACK_CLOCKS=0"])
        arguments = [*command, *FLAGS, *defines, "-I", str(loader.headers()), "-I", ".",
                     *sorted(compiled), "-lm", "-o", str(output.resolve())]  # fmt: skip
        process = subprocess.run(arguments, cwd=tmp, capture_output=True, text=True, timeout=300)
        if process.returncode != 0:
            raise BuildError(f"compiling {model}'s native FMU failed:\n{process.stderr.strip()[-4000:]}")
    return output


_GUID_NAMESPACE = uuid.UUID("3c9e8f2d-71a4-4b6e-9d05-8a2f6c1e4b77")  # robotrack's native FMUs
_SOURCE_ORDER = ("model.h", "slave_support.h", "slave_support.c", "glue.h", "glue.c")


def _python_description(model: str, fmi_version: int, folder: Path) -> ET.Element:
    """The model description of ``model``'s pythonfmu FMU (FMI 2.0) or PythonFMU3 twin (3.0)."""
    if fmi_version == 2:
        from .build import build_fmu

        fmu = build_fmu(MODELS[model], folder)
    else:
        from .build3 import build_fmi3

        fmu = build_fmi3(model, folder)
    with zipfile.ZipFile(fmu) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


def _build_description(model: str, files: list[str], clocks: bool = True) -> bytes:
    """FMI 3.0's sources/buildDescription.xml: one source file set, C99, the headers beside
    (``ROBOTRACK_CLOCKS=0`` for a build without the input clock)."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    configuration = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model)
    file_set = ET.SubElement(configuration, "SourceFileSet", language="C99")
    for name in files:
        if name.endswith(".c"):
            ET.SubElement(file_set, "SourceFile", name=name)
    ET.SubElement(file_set, "PreprocessorDefinition", name="FMI_VERSION", value="3")
    ET.SubElement(file_set, "PreprocessorDefinition", name="_DEFAULT_SOURCE")
    if not clocks:
        ET.SubElement(file_set, "PreprocessorDefinition", name="ROBOTRACK_CLOCKS", value="0")
    ET.SubElement(file_set, "IncludeDirectory", name=".")
    ET.SubElement(configuration, "Library", name="m")
    ET.indent(root)
    buffer = io.BytesIO()
    ET.ElementTree(root).write(buffer, encoding="UTF-8", xml_declaration=True)
    return buffer.getvalue() + b"\n"


def has_clock(model: str) -> bool:
    """True if ``model``'s C twin samples on a grid (it defines ``Model.clock_interval``): its FMI
    3.0 FMU then has an input clock (fmus/native/fmi3Functions.c)."""
    return ".clock_interval = clock_interval" in model_source(model).read_text()


def _add_clock(root: ET.Element, model: str) -> None:
    """The input clock of a clocked model's FMI 3.0 description: a periodic clock, last value
    reference, its interval the sample time ("fixed": told by fmi3GetIntervalDecimal after
    initialization), event mode in co-simulation, and the discrete outputs clocked by it."""
    variables = root.find("ModelVariables")
    reference = max(int(v.get("valueReference")) for v in variables) + 1
    clock = ET.SubElement(variables, "Clock", name="sample_clock", valueReference=str(reference),
                          causality="input", variability="discrete", intervalVariability="fixed",
                          description="The sample instants, every sample_time from the start time: in "
                          "event mode each tick samples the inputs and updates the outputs, which hold "
                          "between ticks")  # fmt: skip
    clock.tail = variables[-2].tail if len(variables) > 1 else None
    clocked = set()
    for variable in variables:
        if variable.get("causality") == "output" and variable.get("variability") == "discrete":
            variable.set("clocks", str(reference))
            clocked.add(variable.get("valueReference"))
    structure = root.find("ModelStructure")
    for unknown in list(structure.findall("InitialUnknown")):  # a clocked variable is none (FMI 3.0)
        if unknown.get("valueReference") in clocked:
            structure.remove(unknown)
    root.find("CoSimulation").set("hasEventMode", "true")


def build_native_fmu(model: str, out_dir: Path, fmi_version: int = 2, clocks: bool = True) -> Path:
    """Build ``model``'s native FMU for ``fmi_version`` (2 or 3) into ``out_dir``; its path.

    An FMI 3.0 build of a clocked model (:func:`has_clock`: the servo, the trajectory generator)
    declares its input clock and event mode; ``clocks=False`` leaves both out (model description
    and binary), for importers that break on a Clock variable (docs/third-party.md: Ecos 0.7.2).
    """
    from .build import write_zip

    if fmi_version not in (2, 3):
        raise BuildError(f"fmi_version = {fmi_version!r}: allowed: 2, 3")
    files = sources(model, fmi_version)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robotrack_native_") as tmp:
        binary = compile_binary(model, fmi_version, Path(tmp), clocks).read_bytes()
        root = _python_description(model, fmi_version, Path(tmp) / "python")
    first = {name: i for i, name in enumerate(_SOURCE_ORDER)}  # the shared files, then the model's
    names = sorted(files, key=lambda n: (first.get(n, len(first)), n))
    entries = {f"sources/{name}": files[name] for name in names}
    root.set("generationTool", f"robotrack {__version__} (native C)")
    cosim = root.find("CoSimulation")
    if fmi_version == 2:
        source_files = ET.SubElement(cosim, "SourceFiles")
        for name in names:
            if name.endswith(".c"):
                ET.SubElement(source_files, "File", name=name)
        entries[f"binaries/linux64/{model}.so"] = binary
        key = "guid"
    else:
        if clocks and has_clock(model):
            _add_clock(root, model)
        entries["sources/buildDescription.xml"] = _build_description(model, names, clocks)
        entries[f"binaries/x86_64-linux/{model}.so"] = binary
        key = "instantiationToken"
    root.set(key, "")
    content = hashlib.sha256(ET.tostring(root))
    for filename in sorted(entries):
        content.update(filename.encode() + b"\0" + hashlib.sha256(entries[filename]).digest())
    root.set(key, f"{{{uuid.uuid5(_GUID_NAMESPACE, content.hexdigest())}}}")
    ET.indent(root)
    buffer = io.BytesIO()
    ET.ElementTree(root).write(buffer, encoding="UTF-8", xml_declaration=True)
    entries["modelDescription.xml"] = buffer.getvalue() + b"\n"
    return write_zip(entries, out_dir / f"{model}.fmu")


def compiler_identity() -> str:
    """The C compiler's first line of ``--version`` (part of a native build's digest), or ""."""
    command = loader.compiler()
    if command is None:
        return ""
    try:
        process = subprocess.run([*command, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return command[0]
    return (process.stdout.splitlines() or [command[0]])[0]


def native_name(model: str, fmi_version: int, clocks: bool = True) -> str:
    """The build-folder name of ``model``'s native FMU: ``robotrack_native<version>_<stem>_<digest>``
    (``..._noclock_<digest>`` without its clock), the digest covering its C sources (the generated
    variables header included), this module, the Python FMU it takes its model description from,
    and the compiler."""
    from .build import module_name

    digest = hashlib.sha256()
    for name, data in sorted(sources(model, fmi_version).items()):
        digest.update(name.encode() + b"\0" + data)
    digest.update(Path(__file__).read_bytes())
    digest.update(module_name(MODELS[model]).encode())
    if fmi_version == 3:
        from .build3 import script_name

        digest.update(script_name(model).encode())
    digest.update(compiler_identity().encode())
    variant = "" if clocks or fmi_version == 2 or not has_clock(model) else "_noclock"
    return f"robotrack_native{fmi_version}_{stem(model)}{variant}_{digest.hexdigest()[:12]}"


def ensure_native(
    out_dir: Path | None = None,
    names: list[str] | None = None,
    fmi_version: int = 2,
    on_build=None,
    clocks: bool = True,
) -> dict[str, Path]:
    """The native FMUs of the named models (default: all) in the build folder, built where missing;
    name -> path. As :func:`orchestrator.builder.build.ensure_built` (the same folder, locks and pruning):
    each at ``<folder>/<native_name>/<Model>.fmu``, a file that never changes once written.
    ``clocks=False``: the FMI 3.0 FMUs without their input clocks (:func:`build_native_fmu`)."""
    from .build import _exclusive, _prune, default_build_dir

    out_dir = default_build_dir() if out_dir is None else Path(out_dir)
    paths = {}
    for name in MODELS if names is None else names:
        target = out_dir / native_name(name, fmi_version, clocks) / f"{name}.fmu"
        if not target.is_file():
            with _exclusive(out_dir / f".{target.parent.name}.lock"):
                if not target.is_file():
                    build_native_fmu(name, target.parent, fmi_version, clocks)
                    _prune(out_dir, target.parent)
                    if on_build is not None:
                        on_build(name, target)
        paths[name] = target
    return paths
