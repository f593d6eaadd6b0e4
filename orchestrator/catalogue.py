"""The catalogue: what FMU file a component's ``fmu`` names.

A component names a built-in model (``"TrackPlant"``, see :data:`orchestrator.system.BUILTIN_MODELS`)
or a path to an ``.fmu``. :func:`resolve_fmus` turns every name of a system into a file: a path as
it is, a built-in model as the FMU that :mod:`orchestrator.build` keeps up to date in the build
folder (built there when missing or stale). The master takes the files; it builds nothing.
"""

from __future__ import annotations

from pathlib import Path

from .build import ensure_built
from .system import BUILTIN_MODELS, ScenarioError, System


def is_builtin(fmu) -> bool:
    return isinstance(fmu, str) and fmu in BUILTIN_MODELS


def resolve_fmus(system: System, build_dir: Path | None = None) -> dict[str, Path]:
    """Map each component to its FMU file, building the built-in models where needed.

    ``build_dir`` defaults to :func:`orchestrator.build.default_build_dir`.
    """
    builtin = sorted({c.fmu for c in system.components if is_builtin(c.fmu)})
    built = ensure_built(build_dir, builtin) if builtin else {}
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
