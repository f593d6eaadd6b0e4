"""Scenario files: a system and an experiment read from TOML (:func:`load_scenario`).

Scenario files (TOML)::

    [experiment]
    stop_time = 2.0            # s
    step_size = 0.001          # s, the communication step
    output_interval = 0.001    # s, a multiple of step_size
    algorithm = "gauss-seidel" # or "jacobi"

    [components.plant]         # replaces or adds the instance "plant"
    fmu = "CompliantTrackPlant"   # a built-in model, or a path to an .fmu (relative to this file)
    parameters = { damping = 6.4e-4 }

    [[connections]]            # when given, they replace the default connections
    from = "servo.torque"
    to = "plant.torque"

Without ``extends = "none"`` a scenario starts from the default system: its components are
overridden or added by name (parameters merge), its connections kept unless given. A ``[cycle]``
table runs a cycle of moves on the trajectory generator (:mod:`orchestrator.system.cycles`); an
``[identification]`` table (``robotrack identify --scenario-out``) records where the plant's
values come from and their standard errors, and sets nothing (:mod:`orchestrator.system.identified`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import ScenarioError
from .cycles import cycle_from_table, with_cycle
from .description import (
    ALGORITHMS,
    BUILTIN_MODELS,
    Component,
    Connection,
    Experiment,
    System,
    default_system,
    read_toml,
)
from .identified import identification_from_table


def _typed(where: str, value, kind: type | tuple, expected: str):
    """``value`` if it is of ``kind`` (a bool is no number), else a ScenarioError naming it."""
    number = kind in ((int, float), int, float)
    if not isinstance(value, kind) or (number and isinstance(value, bool)):
        raise ScenarioError(f"{where} = {value!r}: expected {expected}")
    return value


#: the experiment's keys in a scenario file: their types, and how the error says them
_SETTINGS = {
    "start_time": ((int, float), "a number of seconds"),
    "stop_time": ((int, float), "a number of seconds"),
    "step_size": ((int, float), "a number of seconds"),
    "output_interval": ((int, float), "a number of seconds"),
    "algorithm": (str, f"one of {', '.join(repr(a) for a in ALGORITHMS)}"),
    "order": (list, "a list of instance names"),
}


def load_scenario(path: str | Path) -> tuple[System, Experiment]:
    """Read a TOML scenario file; relative FMU paths are taken from the file's folder."""
    path = Path(path)
    data = read_toml(path, "scenario file")
    unknown = set(data) - {"extends", "experiment", "components", "connections", "cycle", "identification"}
    if unknown:
        raise ScenarioError(
            f"{path}: unknown top-level key(s) {sorted(unknown)}; "
            "allowed: extends, experiment, components, connections, cycle, identification"
        )
    if "identification" in data:  # where the plant's values come from (orchestrator.system.identified)
        identification_from_table(data["identification"], path)
    extends = data.get("extends", "default")
    if extends not in ("default", "none"):
        raise ScenarioError(f"{path}: extends = {extends!r}; allowed: 'default', 'none'")
    system = default_system() if extends == "default" else System((), ())
    components = _typed(f"{path}: components", data.get("components", {}), dict, "a table of components")
    for name, table in components.items():
        if not isinstance(table, dict):
            raise ScenarioError(f"{path}: components.{name} must be a table")
        unknown = set(table) - {"fmu", "parameters", "step_multiple"}
        if unknown:
            raise ScenarioError(
                f"{path}: components.{name} has unknown key(s) {sorted(unknown)}; "
                "allowed: fmu, parameters, step_multiple"
            )
        existing = next((c for c in system.components if c.name == name), None)
        if existing is None and "fmu" not in table:
            raise ScenarioError(f"{path}: components.{name} is new and needs an 'fmu'")
        fmu = table.get("fmu", existing.fmu if existing else None)
        if isinstance(fmu, str) and fmu not in BUILTIN_MODELS:
            fmu = (path.parent / fmu).resolve()
        elif not isinstance(fmu, (str, Path)):
            _typed(f"{path}: components.{name}.fmu", fmu, str, "a built-in model or a path to an .fmu")
        parameters = dict(existing.parameters) if existing and "fmu" not in table else {}
        where = f"{path}: components.{name}.parameters"
        parameters.update(_typed(where, table.get("parameters", {}), dict, "a table of name = value"))
        for parameter, value in parameters.items():
            if not isinstance(value, (int, float, str)):  # a bool is an int
                raise ScenarioError(
                    f"{where}.{parameter} = {value!r}: expected a number, a boolean or a string"
                )
        step_multiple = table.get("step_multiple", existing.step_multiple if existing else 1)
        system = system.with_component(Component(name, fmu, parameters, step_multiple))
    if "connections" in data:
        connections = []
        tables = _typed(f"{path}: connections", data["connections"], list, "[[connections]] tables")
        for i, table in enumerate(tables):
            if not isinstance(table, dict) or set(table) != {"from", "to"}:
                raise ScenarioError(f"{path}: connections[{i}] needs exactly the keys 'from' and 'to'")
            for key in ("from", "to"):
                _typed(f"{path}: connections[{i}].{key}", table[key], str, "'instance.variable'")
            connections.append(Connection(table["from"], table["to"]))
        system = replace(system, connections=tuple(connections))
    if "cycle" in data:  # a cycle of moves (orchestrator.system.cycles)
        system = with_cycle(system, cycle_from_table(data["cycle"], f"{path}: cycle"))
    settings = dict(_typed(f"{path}: experiment", data.get("experiment", {}), dict, "an [experiment] table"))
    if set(settings) - set(_SETTINGS):
        raise ScenarioError(
            f"{path}: experiment has unknown key(s) {sorted(set(settings) - set(_SETTINGS))}; "
            f"allowed: {sorted(_SETTINGS)}"
        )
    for key, value in settings.items():
        _typed(f"{path}: experiment.{key}", value, *_SETTINGS[key])
    if "order" in settings:
        for name in settings["order"]:
            _typed(f"{path}: experiment.order", name, str, "a list of instance names")
        settings["order"] = tuple(settings["order"])
    return system, Experiment(**settings)
