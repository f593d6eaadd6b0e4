"""The logs that identification reads: a CSV of time, motor torque, motor angle (and the command),
checked, split into moves; and what identification knows of the paper's numbers and units."""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fmus.servo_chain import ENCODER_RESOLUTION

from ..errors import LogError
from ..system.track import FIGURE_4_FRICTION, LB_IN, PAPER
from . import FRICTION_MODELS, LOGGED_TORQUES, METHODS  # noqa: F401 (re-exported)

#: the estimated quantities: SI unit, paper unit, SI per paper unit, symbol
QUANTITIES = MappingProxyType(
    {
        "inertia": ("kg.m^2", "lb.in.s^2", LB_IN, "a1"),
        "damping": ("N.m.s/rad", "lb.in.s/rad", LB_IN, "a2"),
        "friction": ("N.m", "lb.in", LB_IN, "m_f"),
        "asymmetry": ("1", "1", 1.0, "asym"),
    }
)
SYMBOLS = MappingProxyType({v[3]: k for k, v in QUANTITIES.items()})

#: the paper's direct measurement (section 3): a1 = 0.0291 lb.in.s^2, a2 = 0.032 forward and
#: 0.019 backward lb.in.s/rad (started from their mean, 0.0255, for a log of both directions),
#: m_f = 0.66 lb.in (0.56 forward, 0.76 backward: asymmetry (0.76 - 0.56) / (0.76 + 0.56) = 0.15)
DIRECT_MEASUREMENT = MappingProxyType(
    {
        "inertia": PAPER.a1_direct * LB_IN,
        "damping": 0.5 * (PAPER.a2_forward + PAPER.a2_backward) * LB_IN,
        "friction": PAPER.friction_average * LB_IN,
        "asymmetry": FIGURE_4_FRICTION["friction_asymmetry"],
    }
)
#: the paper's identified values (section 4, by PEM) and its Table II range of EI
PAPER_IDENTIFIED = MappingProxyType(
    {"inertia": PAPER.a1_identified * LB_IN, "damping": PAPER.a2_identified * LB_IN}
)
PAPER_EI_RANGE = PAPER.error_index_range
_LOWER = {"inertia": 1e-6, "damping": 0.0, "friction": 0.0, "asymmetry": 0.0}  # x initial
_UPPER_ASYMMETRY = 0.95  # step_rigid_track takes asymmetry in [0, 1)

MIN_SAMPLES = 100  # a log shorter than this cannot identify three parameters with any confidence
MIN_MOVING_INTERVALS = 25  # 0.1 s of motion at 250 Hz
GAP_FACTOR = 1.5  # an interval longer than this many times the median one is a gap
REST_TIME = 0.1  # s: a pause in the motion at least this long separates two moves
CRUISE_WINDOW = 0.1  # s: speed smoothing, and the settling skipped at the start of a cruise
CRUISE_TOLERANCE = 0.03  # a move cruises where its smoothed speed is within 3 % of its plateau
MIN_CRUISE_TIME = 0.2  # s


def in_paper_units(name: str, value: float) -> str:
    _, paper, factor, symbol = QUANTITIES[name]
    return f"{symbol} = {value / factor:.4g}" + ("" if paper == "1" else f" {paper}")


# --- the log ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Log:
    """A log: time [s], motor torque [N.m], motor angle [rad] at each sample. ``name`` for messages.

    ``command``: the commanded motor angle [rad] at each sample (the servo's reference ``r_k``
    divided by the encoder's counts per radian), or None when the log has none.
    """

    name: str
    time: np.ndarray
    torque: np.ndarray
    theta: np.ndarray
    command: np.ndarray | None = None
    first_line: int = 2  # the file's line of sample 0, as an editor numbers it (after the header)

    @property
    def speed(self) -> np.ndarray:
        """Mean motor speed over each interval [rad/s] (one fewer than the samples)."""
        return interval_speed(self.time, self.theta)

    @property
    def interval(self) -> float:
        """The median sampling interval [s]."""
        return float(np.median(np.diff(self.time)))


@dataclass(frozen=True)
class Move:
    """A move found in a log: intervals ``start`` .. ``stop - 1`` and its direction (+1 / -1)."""

    start: int
    stop: int
    direction: int


def interval_speed(time: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Mean speed over each interval, ``diff(theta) / diff(time)``."""
    return np.diff(theta) / np.diff(time)


def read_log(
    path: str | Path,
    time_column: str = "time",
    torque_column: str = "torque",
    theta_column: str = "theta",
    torque_unit: str = "N.m",
    angle_unit: str = "rad",
    counts_per_rad: float = ENCODER_RESOLUTION,
    command_column: str = "command",
) -> Log:
    """Read a CSV log (a header of column names, then one row per sample) and check it.

    ``torque_unit`` is "N.m" or "lb.in"; ``angle_unit`` is "rad" or "count" (encoder counts,
    ``counts_per_rad`` per radian), for the angle and the commanded angle alike. The commanded
    angle (``command_column``) is read when the log has that column and is None otherwise (only
    the ``reconstructed`` method needs it). Raises :class:`LogError` naming the file, the line, the
    column and the value for anything that cannot identify the model (see :func:`check_log`).
    """
    path = Path(path)
    if torque_unit not in ("N.m", "lb.in"):
        raise LogError(f"torque unit {torque_unit!r} is not known; allowed: 'N.m', 'lb.in'")
    if angle_unit not in ("rad", "count"):
        raise LogError(f"angle unit {angle_unit!r} is not known; allowed: 'rad', 'count'")
    if not (
        isinstance(counts_per_rad, (int, float)) and math.isfinite(counts_per_rad) and counts_per_rad > 0
    ):
        raise LogError(f"counts per rad = {counts_per_rad!r} must be a finite number > 0")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise LogError(f"log {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise LogError(f"log {path} cannot be read as text: {error}") from None
    lines = text.splitlines()
    skipped = len(settings_lines(lines))  # the header's "# name = value" lines, before the columns
    try:
        rows = [row for row in csv.reader(lines[skipped:]) if row]
    except csv.Error as error:  # a NUL character, say
        raise LogError(f"log {path} is not a CSV file: {error}") from None
    if not rows:
        raise LogError(f"log {path} is empty; expected a header line naming the columns, then the samples")
    header = [name.strip() for name in rows[0]]
    wanted = {"time": time_column, "torque": torque_column, "theta": theta_column}
    index = {}
    for role, name in wanted.items():
        if name not in header:
            raise LogError(
                f"log {path} has no column {name!r} (the {role}); its columns are "
                f"{', '.join(repr(h) for h in header)}; name the column with --{role}-column"
            )
        index[role] = header.index(name)
    if command_column in header:
        wanted["command"] = command_column
        index["command"] = header.index(command_column)
    data = {role: np.empty(len(rows) - 1) for role in wanted}
    for line, row in enumerate(rows[1:], start=2 + skipped):
        for role, column in index.items():
            cell = row[column].strip() if column < len(row) else ""
            try:
                data[role][line - 2 - skipped] = float(cell)
            except ValueError:
                raise LogError(
                    f"log {path}, line {line}, column {wanted[role]!r}: {cell!r} is not a number"
                ) from None
    torque_scale = LB_IN if torque_unit == "lb.in" else 1.0
    angle_scale = 1.0 / counts_per_rad if angle_unit == "count" else 1.0
    command = data["command"] * angle_scale if "command" in data else None
    torque, theta = data["torque"] * torque_scale, data["theta"] * angle_scale
    log = Log(str(path), data["time"], torque, theta, command, first_line=2 + skipped)
    return check_log(log, columns=wanted, header_line=1 + skipped)


def settings_lines(lines: Sequence[str]) -> list[str]:
    """The comment lines (``#``) at the top of a log, before its header of column names."""
    found = []
    for line in lines:
        if not line.lstrip().startswith("#"):
            break
        found.append(line)
    return found


def log_settings(path: str | Path) -> dict[str, str]:
    """The ``# name = value`` lines at the top of a log (``robotrack record`` writes the servo's
    parameters there as ``# servo.kp = 320.0``): name -> value text; other comments are ignored."""
    try:
        with open(path, encoding="utf-8-sig") as file:
            lines = []
            for line in file:
                if not line.lstrip().startswith("#"):
                    break
                lines.append(line)
    except FileNotFoundError:
        raise LogError(f"log {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise LogError(f"log {path} cannot be read as text: {error}") from None
    settings = {}
    for line in lines:
        name, equals, value = line.lstrip()[1:].partition("=")
        if equals and name.strip() and " " not in name.strip():
            settings[name.strip()] = value.strip()
    return settings


def check_log(log: Log, columns: Mapping[str, str] | None = None, header_line: int = 1) -> Log:
    """Refuse a log that cannot identify the model; return it unchanged otherwise.

    Refused, each with its reason: a value that is not finite (NaN, inf), too few samples, a time
    that does not increase, a gap (an interval over 1.5 times the median one), no motion. Line
    numbers are as a text editor shows the file: the header of column names is ``header_line``
    (1, or after the comment lines of settings).
    """
    line = header_line - 1  # + k + 2: the line of sample k
    columns = columns or {"time": "time", "torque": "torque", "theta": "theta", "command": "command"}
    for role in ("time", "torque", "theta", "command"):
        values = getattr(log, role)
        if values is None:
            continue
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            k = int(bad[0])
            raise LogError(
                f"log {log.name}, line {line + k + 2}, column {columns[role]!r}: {float(values[k])!r} is "
                f"not a finite number ({bad.size} such value(s)); every sample must have a finite time, "
                "torque and angle (and commanded angle, if logged)"
            )
    n = len(log.time)
    if n < MIN_SAMPLES:
        raise LogError(
            f"log {log.name} is too short: {n} samples; at least {MIN_SAMPLES} are needed "
            f"({MIN_SAMPLES * 0.004:g} s at 250 Hz), with moves in it"
        )
    steps = np.diff(log.time)
    backwards = np.flatnonzero(steps <= 0)
    if backwards.size:
        k = int(backwards[0])
        raise LogError(
            f"log {log.name}, line {line + k + 3}: time {float(log.time[k + 1])!r} s does not increase "
            f"after {float(log.time[k])!r} s (line {line + k + 2}); the samples must be in time order, "
            "without repeats"
        )
    median = float(np.median(steps))
    gaps = np.flatnonzero(steps > GAP_FACTOR * median)
    if gaps.size:
        k = int(gaps[0])
        raise LogError(
            f"log {log.name}, lines {line + k + 2}-{line + k + 3}: a gap of {steps[k]:.6g} s between "
            f"samples at t = {float(log.time[k])!r} and {float(log.time[k + 1])!r} s, where the log's "
            f"interval is {median:.6g} s "
            f"(allowed: up to {GAP_FACTOR:g} times that; {gaps.size} gap(s)); the model would hold the "
            "torque over the gap: split the log there"
        )
    moving = moving_intervals(log)
    if moving.sum() < MIN_MOVING_INTERVALS:
        span = float(np.ptp(log.theta))
        raise LogError(
            f"log {log.name} has no motion to identify from: {int(moving.sum())} interval(s) with the "
            f"track moving (theta spans {span:.6g} rad over the log); at least {MIN_MOVING_INTERVALS} "
            "are needed, from moves forward and backward"
        )
    return log


def moving_intervals(log: Log) -> np.ndarray:
    """Intervals in which the track moves: the angle changes by more than 1.5 quanta.

    The quantum is the smallest non-zero angle change in the log (one encoder count); a 1-count
    dither of a track at rest is not motion.
    """
    steps = np.abs(np.diff(log.theta))
    nonzero = steps[steps > 0]
    if nonzero.size == 0:
        return np.zeros(len(steps), dtype=bool)
    threshold = max(1.5 * float(nonzero.min()), 1e-3 * float(nonzero.max()))
    return steps > threshold


def find_moves(log: Log) -> list[Move]:
    """The moves of a log: runs of motion, joined across pauses shorter than REST_TIME."""
    moving = moving_intervals(log)
    join = max(1, round(REST_TIME / log.interval))
    moves, k, n = [], 0, len(moving)
    while k < n:
        if not moving[k]:
            k += 1
            continue
        start = stop = k
        while k < n:
            if moving[k]:
                stop = k + 1
                k += 1
            elif k - stop < join:
                k += 1
            else:
                break
        travel = log.theta[stop] - log.theta[start]
        moves.append(Move(start, stop, 1 if travel >= 0 else -1))
    return moves
