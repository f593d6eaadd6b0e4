"""The builder: the robot track's FMUs built from ``fmus/``, kept in a build folder per user.

- :mod:`.build`: the FMI 2.0 FMUs (pythonfmu), their metadata completed and pinned, the build
  folder (:func:`.build.ensure_built`) and ``robotrack build --out``;
- :mod:`.build3`: their FMI 3.0 twins (PythonFMU3), in the same folder;
- :mod:`.loader`: each FMU's own loader, ``fmus/loader.c`` compiled at build time;
- :mod:`.catalogue`: the FMU file that a component's ``fmu`` names, built when missing or stale.

Above the system (docs/architecture.md): it may import :mod:`orchestrator.system`, nothing of the
engine or the measures.
"""
