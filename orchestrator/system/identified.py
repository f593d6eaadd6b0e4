"""A scenario's identified plant: the ``[identification]`` table that ``robotrack identify
--scenario-out`` writes, read back as a record.

A scenario made from a log (docs/your-track.md) sets the plant's and the servo's parameters in
its ``[components.*]`` tables, like any scenario, so that ``run``, ``sweep``, ``optimize`` and
``tune`` use them as they are. Beside them, the ``[identification]`` table says where they come
from and how sure they are::

    [identification]
    tool = "robotrack 0.1.0"
    date = "2026-12-18T10:00:00Z"
    method = "reconstructed"          # robotrack identify --method
    friction_model = "coulomb"        # or "directional"
    logs = [{ path = "log.csv", sha256 = "...", samples = 3468, rate = 250.0, ei = 0.013 }]

    [identification.standard_error]   # SI, the identification's standard errors
    inertia = 3.1e-6                  # plant.inertia (a1) [kg.m^2]
    damping = 2.6e-5                  # plant.damping (a2) [N.m.s/rad]
    coulomb_friction = 4.6e-4         # plant.coulomb_friction (m_f) [N.m]

The scenario loader (:func:`orchestrator.system.scenario.load_scenario`) accepts the table and leaves it
alone: it describes the parameters, it sets none. :func:`read_identification` reads it for the
tools that use the uncertainty (``robotrack optimize`` takes the plant variants from it).
Standard errors are named by the TrackPlant parameter they belong to; the static friction
equals the Coulomb friction (eq. 3 has one m_f) and moves with it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from ..errors import ScenarioError
from .description import read_toml

TABLE = "identification"
#: the TrackPlant parameters an identification estimates, by the identifier's name for them
PLANT_PARAMETERS = MappingProxyType(
    {
        "inertia": "inertia",
        "damping": "damping",
        "friction": "coulomb_friction",
        "asymmetry": "friction_asymmetry",
    }
)
#: what the optimiser's plant variants multiply: a1, a2 and the friction (both torques)
VARIED = ("inertia", "damping", "coulomb_friction")
#: standard errors per side of the box of plant variants that ``robotrack optimize`` searches over
COVERAGE = 2.0


@dataclass(frozen=True)
class LogRecord:
    """One identification log: its path as given, its SHA-256, its samples, rate [Hz] and EI."""

    path: str
    sha256: str
    samples: int
    rate: float
    ei: float


@dataclass(frozen=True)
class Identification:
    """The ``[identification]`` table of a scenario (SI values)."""

    tool: str
    date: str
    method: str
    friction_model: str
    logs: tuple[LogRecord, ...]
    standard_error: Mapping[str, float] = field(default_factory=dict)

    def relative_uncertainty(
        self, plant: Mapping[str, float], coverage: float = COVERAGE
    ) -> dict[str, float]:
        """``coverage`` standard errors of a1, a2 and the friction, relative to ``plant``'s values
        (the scenario's TrackPlant parameters), by :data:`VARIED` name; a parameter held in the
        identification (no standard error) is 0."""
        relative = {}
        for name in VARIED:
            error, value = self.standard_error.get(name, 0.0), plant.get(name)
            if error and not (isinstance(value, (int, float)) and value > 0):
                raise ScenarioError(
                    f"identification: a standard error of {name} but the plant's {name} is {value!r}"
                )
            relative[name] = coverage * error / value if error else 0.0
        return relative


def _fail(path: Path, where: str, message: str):
    raise ScenarioError(f"{path}: {TABLE}{where} {message}")


def _number(path: Path, where: str, value, minimum: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(path, where, f"= {value!r}: expected a finite number")
    if value < minimum:
        _fail(path, where, f"= {value!r}: must be >= {minimum:g}")
    return float(value)


def _text(path: Path, where: str, value) -> str:
    if not isinstance(value, str):
        _fail(path, where, f"= {value!r}: expected a string")
    return value


def identification_from_table(table, path: Path) -> Identification:
    """The record of an ``[identification]`` table; :class:`ScenarioError` naming a bad entry."""
    if not isinstance(table, dict):
        _fail(path, "", "must be a table")
    allowed = {"tool", "date", "method", "friction_model", "logs", "standard_error"}
    unknown = set(table) - allowed
    if unknown:
        _fail(path, "", f"has unknown key(s) {sorted(unknown)}; allowed: {', '.join(sorted(allowed))}")
    logs = []
    entries = table.get("logs", [])
    if not isinstance(entries, list):
        _fail(path, ".logs", "must be a list of tables")
    for i, entry in enumerate(entries):
        where = f".logs[{i}]"
        if not isinstance(entry, dict) or set(entry) != {"path", "sha256", "samples", "rate", "ei"}:
            _fail(path, where, "needs exactly the keys path, sha256, samples, rate, ei")
        samples = entry["samples"]
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
            _fail(path, f"{where}.samples", f"= {samples!r}: expected a whole number >= 0")
        logs.append(
            LogRecord(
                _text(path, f"{where}.path", entry["path"]),
                _text(path, f"{where}.sha256", entry["sha256"]),
                samples,
                _number(path, f"{where}.rate", entry["rate"]),
                _number(path, f"{where}.ei", entry["ei"]),
            )
        )
    errors = table.get("standard_error", {})
    if not isinstance(errors, dict):
        _fail(path, ".standard_error", "must be a table of parameter = value")
    known = set(PLANT_PARAMETERS.values())
    for name, value in errors.items():
        if name not in known:
            names = ", ".join(sorted(known))
            _fail(path, f".standard_error.{name}", f"is not an identified parameter; known: {names}")
        _number(path, f".standard_error.{name}", value)
    return Identification(
        _text(path, ".tool", table.get("tool", "")),
        _text(path, ".date", table.get("date", "")),
        _text(path, ".method", table.get("method", "")),
        _text(path, ".friction_model", table.get("friction_model", "")),
        tuple(logs),
        MappingProxyType({name: float(value) for name, value in errors.items()}),
    )


def read_identification(path: str | Path) -> Identification | None:
    """The ``[identification]`` table of the scenario at ``path``, or None if it has none."""
    path = Path(path)
    data = read_toml(path, "scenario file")
    return identification_from_table(data[TABLE], path) if TABLE in data else None
