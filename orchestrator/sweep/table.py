"""The sweep table's file: its columns, their units, reading and writing it.

One CSV row per point (:mod:`orchestrator.sweep.runner` computes them): ``index``,
``point_id``, one column per factor, ``status``, ``error``, the metrics of SPEC section 5,
``stop_time``, ``wall_time``, ``worker``. The header is quoted, as fmpy quotes its CSV header, and
each cell of it carries its column's unit, ``"residual_vibration [mm]"``: the metrics in the units
the terminal prints (mm for vibrations and the final error, s, % for the motion time increase), a
factor in its parameter's unit (from the FMU's model description) or ``relative``. Rows in the
API are SI (m, s, fractions): :func:`read_table` converts by the header, so a table of the earlier
layout (bare names, SI) reads right too. Floats are written at full precision (``repr``).
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from ..files import replacing
from ..measure.figures import MM
from .design import SweepSpec

#: metrics at the primary tolerance (the trajectory's completion_tolerance); the same but
#: final_error are repeated with the suffix _tolN for each extra tolerance of N counts
METRICS = (
    "motion_time",
    "motion_time_increase",
    "unshaped_motion_time",
    "residual_vibration",
    "residual_vibration_plant",
    "residual_vibration_end_effector",
    "settling_time",
    "final_error",
    "completion_time",
)
_PER_TOLERANCE = tuple(m for m in METRICS if m != "final_error")
_LEADING = ("index", "point_id")
_STATUS = ("status", "error")
_TRAILING = ("stop_time", "wall_time", "worker")
_TEXT_COLUMNS = ("point_id", "status", "error", "worker")  # read back as text, never as numbers


def metric_columns(extra_tolerances: Sequence[float]) -> list[str]:
    """The metric columns of a table with these extra tolerances."""
    return list(METRICS) + [f"{m}_tol{n:g}" for n in extra_tolerances for m in _PER_TOLERANCE]


def table_columns(
    factor_names: Sequence[str], extra_tolerances: Sequence[float], cycle: bool = False
) -> list[str]:
    """Every column of a sweep table, in order (the names, as the rows hold them); ``cycle``: a
    base that runs a cycle of moves (:data:`orchestrator.sweep.cycles.CYCLE_METRICS`)."""
    from .cycles import CYCLE_METRICS

    metrics = list(CYCLE_METRICS) if cycle else metric_columns(extra_tolerances)
    return [*_LEADING, *factor_names, *_STATUS, *metrics, *_TRAILING]


#: the unit of each metric in the table: the units the terminal prints (SPEC section 5: mm for
#: vibrations), and the factor from the SI value the rows hold
_METRIC_UNITS = {
    "motion_time": "s",
    "motion_time_increase": "%",
    "unshaped_motion_time": "s",
    "residual_vibration": "mm",
    "residual_vibration_plant": "mm",
    "residual_vibration_end_effector": "mm",
    "settling_time": "s",
    "final_error": "mm",
    "completion_time": "s",
    "cycle_time": "s",  # a cycle's (orchestrator.sweep.cycles.CYCLE_METRICS)
    "moves_per_hour": "1/h",
    "in_position_time": "s",
    "stop_time": "s",
    "wall_time": "s",
}
_FROM_SI = {"mm": MM, "%": 100.0}  # table value = SI value x this, for a column in that unit
_TOLERANCE_SUFFIX = re.compile(r"_tol[0-9.e+-]+$")
_HEADER_CELL = re.compile(r"^(?P<name>.*?)(?: \[(?P<unit>[^\]]+)\])?$")
RELATIVE = "relative"  # the unit of a relative factor: a multiplier of the parameter's base value


def column_unit(column: str, factor_units: Mapping[str, str | None] | None = None) -> str | None:
    """The unit a table column is written in: a metric's (mm, s, %), a factor's (its parameter's
    SI unit, or ``relative``), else None."""
    metric = _TOLERANCE_SUFFIX.sub("", column)
    if metric in _METRIC_UNITS:
        return _METRIC_UNITS[metric]
    return (factor_units or {}).get(column)


def table_header(columns: Sequence[str], factor_units: Mapping[str, str | None] | None = None) -> list[str]:
    """The header cells of a table: each column's name and its unit, ``"residual_vibration [mm]"``."""
    header = []
    for column in columns:
        unit = column_unit(column, factor_units)
        header.append(column if unit is None else f"{column} [{unit}]")
    return header


def factor_units(spec: SweepSpec, build_dir: Path | None = None) -> dict[str, str | None]:
    """Each factor's unit: its (first) parameter's unit in the FMU's model description (SI), None
    for a dimensionless one (unit "1") or one without a unit (an Integer, String or Boolean), and
    :data:`RELATIVE` for a relative factor."""
    from ..builder.catalogue import resolve_fmus
    from ..system.description import model_info
    from .design import base_case

    system, _ = base_case(spec)
    paths = resolve_fmus(system, build_dir)
    units = {}
    for factor in spec.factors:
        if factor.relative:
            units[factor.name] = RELATIVE
            continue
        instance, _, parameter = factor.targets[0].partition(".")
        port = model_info(paths[instance]).ports.get(parameter) if instance in paths else None
        unit = None if port is None else port.unit
        units[factor.name] = None if unit in (None, "", "1") else unit
    return units


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse(text: str, column: str = ""):
    if column in _TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


def _cell(value, unit: str | None) -> str:
    """The table's text of an SI value in ``unit``."""
    if unit in _FROM_SI and isinstance(value, int | float) and not isinstance(value, bool):
        value = float(value) * _FROM_SI[unit]
    return _format(value)


def _value(text: str, column: str, unit: str | None):
    """The SI value of a table cell in ``unit``."""
    value = _parse(text, column)
    if unit in _FROM_SI and isinstance(value, int | float) and not isinstance(value, bool):
        value = float(value) / _FROM_SI[unit]
    return value


def _by_index(rows: Iterable[Mapping]) -> list[Mapping]:
    """Rows sorted by their index; rows without one (an empty cell) last, in their order."""
    return sorted(rows, key=lambda r: (r.get("index") is None, r.get("index") or 0))


def _read_cells(path: str | Path) -> tuple[list[str], list[str | None], list[list[str]]]:
    """A table's column names, their units (from the header) and its rows of cells as written.
    A half-written last line (an interrupted write) is left out."""
    text = Path(path).read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = list(csv.reader(text.splitlines()))
    if not lines:
        return [], [], []
    cells = [_HEADER_CELL.match(cell) for cell in lines[0]]
    return [c["name"] for c in cells], [c["unit"] for c in cells], lines[1:]


def read_table(path: str | Path) -> list[dict]:
    """The rows of a sweep table, values parsed (numbers, booleans, strings; empty = None), in SI
    (the header says each column's unit: mm and % are turned back into m and fractions)."""
    names, units, rows = _read_cells(path)
    return [
        {name: _value(text, name, unit) for name, unit, text in zip(names, units, row, strict=False)}
        for row in rows
    ]


def read_header(path: Path) -> list[str] | None:
    """A table's column names, without their units; None for an empty file."""
    names, _, _ = _read_cells(path)
    return names or None


def _write_cells(path: Path, header: Sequence[str], rows: Iterable[Sequence[str]]) -> Path:
    """Write a whole table atomically: the header quoted (as fmpy's CSV has it), then the rows."""
    with replacing(path) as partial, partial.open("w", newline="") as handle:
        csv.writer(handle, lineterminator="\n", quoting=csv.QUOTE_ALL).writerow(header)
        writer = csv.writer(handle, lineterminator="\n")
        for row in rows:
            writer.writerow(row)
    return path


def write_table(
    path: Path,
    columns: Sequence[str],
    rows: Iterable[Mapping],
    factor_units: Mapping[str, str | None] | None = None,
) -> Path:
    """Write a whole table of rows (SI values) atomically, each column in its unit."""
    units = [column_unit(c, factor_units) for c in columns]
    cells = ([_cell(row.get(c), u) for c, u in zip(columns, units, strict=True)] for row in rows)
    return _write_cells(path, table_header(columns, factor_units), cells)
