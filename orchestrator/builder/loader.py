"""The FMUs' own loader: the binary that finds a Python for PythonFMU's, compiled at build time.

PythonFMU's binary does not link libpython, so outside a Python process (a C or C++ host) it
cannot load (SPEC section 6). ``fmus/loader.c`` is compiled with the system's C compiler against
the FMI headers of the installed fmpy package and becomes each FMU's binary,
``binaries/<platform>/<Model>.so``; PythonFMU's binary moves beside it as
``<Model>.pythonfmu.so``, and ``resources/libpython.txt`` records the shared library of the
Python that builds the FMU. At instantiation the loader uses the interpreter already in the
process, else the library named by ``$ROBOTRACK_LIBPYTHON``, else the recorded one, else a
``libpython3.X.so.1.0`` on the loader's path (the order and the messages: ``fmus/loader.c``).

Where no C compiler is found (``$CC``, else ``cc``, else ``gcc``) or it fails, the FMU keeps
PythonFMU's plain binary, which loads only where Python's symbols are already global (a Python
host, or ``LD_PRELOAD`` of libpython): :func:`loader_binary` says why, and the build says which
binary each FMU got (:func:`binary_kind`). Linux only; the Windows binary is PythonFMU's.

The compile is reproducible (no debug information, symbols stripped, the source given by a
relative name), so equal sources give byte-identical FMUs.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

import fmpy

from fmus import FMU_DIR

#: the loader's C source
SOURCE = FMU_DIR / "loader.c"
#: the environment variable that names the Python shared library an FMU uses (fmus/loader.c)
LIBRARY_VARIABLE = "ROBOTRACK_LIBPYTHON"
#: in an FMU: the shared library of the Python that built it
RECORD = "resources/libpython.txt"
#: PythonFMU's binary beside the loader: <Model>.so -> <Model>.pythonfmu.so
INNER_SUFFIX = ".pythonfmu.so"
#: the platform folders of each FMI version that get the loader
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
#: IEEE results, warnings on, only the FMI functions exported, no debug information, stripped
FLAGS = (
    "-shared",
    "-fPIC",
    "-O2",
    "-std=c11",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-ffp-contract=off",
    "-fno-fast-math",
    "-fvisibility=hidden",
    "-s",
)

LOADER = "loader"  # binary_kind: the FMU's binary is robotrack's loader
PLAIN = "pythonfmu"  # binary_kind: PythonFMU's own binary
NATIVE = "native"  # binary_kind: a native C twin (orchestrator.builder.native), no Python in it


def headers() -> Path:
    """The FMI headers of the installed fmpy package (``fmpy/c-code``)."""
    return Path(fmpy.__file__).parent / "c-code"


def compiler() -> list[str] | None:
    """The C compiler's command: ``$CC`` (split as a shell would), else ``cc``, else ``gcc``;
    None if none is found."""
    configured = os.environ.get("CC", "").strip()
    if configured:
        command = shlex.split(configured)
        return command if shutil.which(command[0]) else None
    found = shutil.which("cc") or shutil.which("gcc")
    return [found] if found else None


def source_digest() -> bytes:
    """What the loader's binary is made from: its source and the FMI headers (for build digests)."""
    digest = hashlib.sha256(SOURCE.read_bytes())
    for name in (
        "fmi2Functions.h",
        "fmi2FunctionTypes.h",
        "fmi2TypesPlatform.h",
        "fmi3Functions.h",
        "fmi3FunctionTypes.h",
        "fmi3PlatformTypes.h",
    ):
        digest.update(name.encode() + (headers() / name).read_bytes())
    return digest.digest()


@functools.cache
def _compiled(fmi_version: int, command: tuple[str, ...], digest: bytes) -> tuple[bytes | None, str]:
    with tempfile.TemporaryDirectory(prefix="robotrack_loader_") as tmp:
        output = Path(tmp) / "loader.so"
        arguments = [
            *command,
            *FLAGS,
            f"-DROBOTRACK_FMI_VERSION={fmi_version}",
            "-I",
            str(headers()),
            SOURCE.name,
            "-ldl",
            "-lpthread",
            "-o",
            str(output),
        ]
        try:
            process = subprocess.run(
                arguments, cwd=SOURCE.parent, capture_output=True, text=True, timeout=120
            )
        except (OSError, subprocess.TimeoutExpired) as error:
            return None, f"the C compiler {command[0]} could not run: {error}"
        if process.returncode != 0 or not output.is_file():
            return (
                None,
                f"the C compiler {command[0]} failed on fmus/loader.c: {process.stderr.strip()[-800:]}",
            )
        return output.read_bytes(), ""


def loader_binary(fmi_version: int) -> tuple[bytes | None, str]:
    """The loader compiled for ``fmi_version`` (2 or 3), and "" ; or None and why not (no C
    compiler, a failed compile, a platform without the loader). Compiled once per process."""
    if not sys.platform.startswith("linux"):
        return None, f"the loader is built on Linux only (this is {sys.platform})"
    command = compiler()
    if command is None:
        return None, "no C compiler (set CC, or install cc or gcc)"
    return _compiled(fmi_version, tuple(command), source_digest())


def python_library() -> str:
    """The shared library of the Python running this build (``libpython3.X.so.1.0``), or "" if
    it has none on disk (a Python linked statically whose shared library is not installed)."""
    name = sysconfig.get_config_var("INSTSONAME") or ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    if not name.startswith("libpython") or ".so" not in name:
        version = f"{sys.version_info.major}.{sys.version_info.minor}{getattr(sys, 'abiflags', '')}"
        name = f"libpython{version}.so.1.0"
    folders = [libdir, os.path.join(libdir, sysconfig.get_config_var("MULTIARCH") or "")]
    for folder in folders:
        candidate = os.path.join(folder, name)
        if folder and os.path.isfile(candidate):
            return candidate
    return ""


def install(entries: dict[str, bytes], identifier: str, fmi_version: int) -> str:
    """Make the loader ``identifier``'s binary in an FMU's ``entries`` (archive name -> bytes):
    PythonFMU's binary becomes ``<identifier>.pythonfmu.so`` beside it, and :data:`RECORD` names
    this Python's library. Returns "" if it did, else why the plain binary stays."""
    binary, why = loader_binary(fmi_version)
    if binary is None:
        return why
    folder = f"binaries/{PLATFORM[fmi_version]}/"
    plain = entries.pop(f"{folder}{identifier}.so")
    entries[f"{folder}{identifier}{INNER_SUFFIX}"] = plain
    entries[f"{folder}{identifier}.so"] = binary
    entries[RECORD] = (python_library() + "\n").encode()
    return ""


def binary_kind(fmu: Path) -> str:
    """:data:`LOADER` if ``fmu``'s Linux binary is robotrack's loader, :data:`NATIVE` if it is a
    native C twin (no slave module), else :data:`PLAIN`."""
    with zipfile.ZipFile(fmu) as archive:
        names = archive.namelist()
    if "resources/slavemodule.txt" not in names:
        return NATIVE
    return LOADER if any(name.endswith(INNER_SUFFIX) for name in names) else PLAIN


def describe(kind: str) -> str:
    """What a user reads about a binary kind."""
    if kind == LOADER:
        return "robotrack's loader (finds a Python in any host)"
    if kind == NATIVE:
        return "native C (no Python needed)"
    return "PythonFMU's binary (outside a Python host it needs LD_PRELOAD=libpython3.X.so.1.0)"
