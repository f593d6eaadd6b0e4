"""The catalogue: what FMU file a component's ``fmu`` names.

A component names a built-in model (``"TrackPlant"``, see
:data:`orchestrator.system.description.BUILTIN_MODELS`) or a path to an ``.fmu``.
:func:`resolve_fmus` turns every name of a system into a file: a path as it is, a built-in model
as the FMU that :mod:`orchestrator.builder.build` keeps up to date in the build folder (built there when
missing or stale), FMI 2.0 by default or its FMI 3.0 twin (``fmi_version=3``,
:mod:`orchestrator.builder.build3`), the pythonfmu FMU by default or its native C twin
(``native=True``, :mod:`orchestrator.builder.native`: the same variables and the same rows, bit for
bit, with no Python in it). The master takes the files; it builds nothing.
"""

from __future__ import annotations

from pathlib import Path

from ..system.description import BUILTIN_MODELS, ScenarioError, System
from .build import ensure_built


def is_builtin(fmu) -> bool:
    return isinstance(fmu, str) and fmu in BUILTIN_MODELS


#: the FMI versions of the built-in models
FMI_VERSIONS = (2, 3)


def check_fmi_version(fmi_version) -> int:
    """``fmi_version`` if it is one of :data:`FMI_VERSIONS`, else a ScenarioError naming it."""
    if isinstance(fmi_version, bool) or fmi_version not in FMI_VERSIONS:
        raise ScenarioError(
            f"fmi_version = {fmi_version!r}: the built-in models are built as FMI 2.0 or FMI 3.0 FMUs; "
            f"allowed: {', '.join(map(str, FMI_VERSIONS))}"
        )
    return int(fmi_version)


def check_native(native) -> bool:
    """``native`` if it is a bool, else a ScenarioError naming it."""
    if not isinstance(native, bool):
        raise ScenarioError(
            f"native = {native!r}: allowed: True, False (the built-in models' native C twins, or their "
            "pythonfmu FMUs)"
        )
    return native


def builder(fmi_version: int = 2, native: bool = False, clocks: bool = True):
    """The ``ensure_built`` of the FMI version: :func:`orchestrator.builder.build.ensure_built` or
    :func:`orchestrator.builder.build3.ensure_built`; with ``native``, that of the native twins
    (:func:`orchestrator.builder.native.ensure_native` of the version; ``clocks=False``: the FMI
    3.0 ones without their input clocks)."""
    version = check_fmi_version(fmi_version)
    if check_native(native):
        from .native import ensure_native

        def ensure_native_of_version(out_dir=None, names=None, on_build=None):
            return ensure_native(out_dir, names, version, on_build, clocks=clocks)

        return ensure_native_of_version
    if version == 3:
        from .build3 import ensure_built as ensure_built3  # pythonfmu3, only when asked for

        return ensure_built3
    return ensure_built


def resolve_fmus(
    system: System,
    build_dir: Path | None = None,
    fmi_version: int = 2,
    native: bool = False,
    clocks: bool = True,
) -> dict[str, Path]:
    """Map each component to its FMU file, building the built-in models where needed.

    ``build_dir`` defaults to :func:`orchestrator.builder.build.default_build_dir`; ``fmi_version`` (2 or
    3) is the version of the built-in models (a path is taken as it is, of either version), and
    ``native`` asks for their native C twins (``clocks=False``: the FMI 3.0 ones without their
    input clocks).
    """
    builtin = sorted({c.fmu for c in system.components if is_builtin(c.fmu)})
    built = builder(fmi_version, native, clocks)(build_dir, builtin) if builtin else {}
    paths = {}
    for component in system.components:
        if is_builtin(component.fmu):
            paths[component.name] = built[component.fmu]
            continue
        path = Path(component.fmu)
        if path.suffix != ".fmu":
            raise ScenarioError(
                f"component {component.name}: fmu = {str(component.fmu)!r} is neither a built-in model "
                f"({', '.join(BUILTIN_MODELS)}) nor a path to an .fmu file"
            )
        paths[component.name] = path
    return paths
