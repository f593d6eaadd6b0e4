"""The robot track's FMUs as FMI 3.0 co-simulation FMUs for other tools (robotrack build --fmi-version 3).

The build itself is the core's (:mod:`orchestrator.builder.build3`), since robotrack's own master runs
the FMI 3.0 twins too (``robotrack run --fmi-version 3``, ``simulate(..., fmi_version=3)``);
this module names what the export side uses: :func:`build_fmi3` and :func:`build_all`, which
write plain ``<Model>.fmu`` files.
"""

from __future__ import annotations

from ..builder.build3 import build_all, build_fmi3

__all__ = ["build_all", "build_fmi3"]
