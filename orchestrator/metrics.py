"""The paper's metrics of a point-to-point move (SPEC section 5), from recorded signals.

- commanded motion time: from ``move_start`` to motion completion, the first sample from which
  the (smoothed) command stays within the completion tolerance of the target (the trajectory
  generator's ``done`` output);
- residual vibration: the peak-to-peak (max - min) of the measured track position over a
  window (default 1 s) from motion completion; the measured position is the encoder count
  times the travel per count, as the paper's controller sees it;
- settling time: from motion completion until the measured position enters, and stays in
  until the end of the record, a band around the target (default +-0.1 mm: the wafer-handling
  placement class; the paper does not state one). ``None`` if it never settles in the record.

All inputs and outputs are SI (s, m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TIME_TOLERANCE = 1e-9  # fraction of a sample time within which two instants are equal

DEFAULT_WINDOW = 1.0  # s, SPEC section 5
DEFAULT_SETTLING_BAND = 1e-4  # m


@dataclass(frozen=True)
class MoveMetrics:
    """Metrics of one move; times in s, lengths in m. ``None`` where the record cannot tell."""

    completion_time: float | None  # absolute time of motion completion
    motion_time: float | None  # completion_time - move_start
    residual_vibration: float | None  # peak-to-peak over the window
    settling_time: float | None  # after completion
    final_error: float  # measured - target at the last sample
    window: float
    settling_band: float


def completion_time(time: np.ndarray, done: np.ndarray) -> float | None:
    """The first time at which ``done`` is true and stays true; None if it never is."""
    done = np.asarray(done, dtype=bool)
    if not done[-1]:
        return None
    not_done = np.flatnonzero(~done)
    first = 0 if not_done.size == 0 else not_done[-1] + 1
    return float(time[first])


def residual_vibration(
    time: np.ndarray, position: np.ndarray, start: float, window: float = DEFAULT_WINDOW
) -> float | None:
    """Peak-to-peak of ``position`` over ``[start, start + window]``; None if not fully recorded."""
    if window <= 0 or not math.isfinite(window):
        raise ValueError(f"window = {window!r} s must be a positive number")
    tolerance = 1e-9 * max(1.0, abs(start + window))
    if time[-1] < start + window - tolerance:
        return None
    inside = (time >= start - tolerance) & (time <= start + window + tolerance)
    return float(np.ptp(position[inside]))


def settling_time(
    time: np.ndarray, position: np.ndarray, target: float, start: float, band: float = DEFAULT_SETTLING_BAND
) -> float | None:
    """Time from ``start`` until ``position`` stays within ``band`` of ``target``; None if never."""
    if band <= 0 or not math.isfinite(band):
        raise ValueError(f"settling band = {band!r} m must be a positive number")
    outside = np.flatnonzero((np.abs(position - target) > band) & (time >= start))
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == len(time) - 1:
        return None
    return max(0.0, float(time[last + 1]) - start)


def move_metrics(
    time: np.ndarray,
    done: np.ndarray,
    measured: np.ndarray,
    target: float,
    move_start: float = 0.0,
    window: float = DEFAULT_WINDOW,
    settling_band: float = DEFAULT_SETTLING_BAND,
) -> MoveMetrics:
    """All metrics of one move from its time, ``done`` flag and measured position."""
    completion = completion_time(time, done)
    if completion is None:
        vibration = settle = motion = None
    else:
        motion = completion - move_start
        vibration = residual_vibration(time, measured, completion, window)
        settle = settling_time(time, measured, target, completion, settling_band)
    return MoveMetrics(
        completion, motion, vibration, settle, float(measured[-1] - target), window, settling_band
    )


#: the outputs that tell a move's instances apart in a result: a command with its completion
#: flag (TrajectoryGenerator's), and the encoder and following error (ServoChain's)
COMMAND_OUTPUTS = ("position", "done")
SERVO_OUTPUTS = ("encoder_counts", "error_counts", "torque")


def move_instances(result) -> tuple[str, str] | None:
    """The instances of a result that command the move and measure it: ``(trajectory, servo)``.

    Found by their outputs (:data:`COMMAND_OUTPUTS`, :data:`SERVO_OUTPUTS`), whatever the
    instances are named; None if the result has no such pair (not a move of the robot track).
    """
    outputs: dict[str, set] = {}
    for column in result.columns[1:]:
        instance, _, variable = column.partition(".")
        outputs.setdefault(instance, set()).add(variable)

    def having(names):
        return [i for i, have in outputs.items() if set(names) <= have]

    commands = [i for i in having(COMMAND_OUTPUTS) if i not in having(SERVO_OUTPUTS)]
    servos = having(SERVO_OUTPUTS)
    if not commands or not servos:
        return None
    return commands[0], servos[0]


def result_metrics(result, trajectory: str | None = None, servo: str | None = None, **options) -> MoveMetrics:
    """:func:`move_metrics` of a co-simulation result of the robot track.

    The measured position is ``<servo>.encoder_counts * travel_per_count``; the target and the
    move start are the trajectory generator's parameters, as recorded in ``result.parameters``.
    ``trajectory`` and ``servo`` name the instances; by default :func:`move_instances` finds them.
    """
    if trajectory is None or servo is None:
        found = move_instances(result)
        if found is None:
            raise ValueError("the result holds no trajectory generator and servo chain outputs")
        trajectory, servo = trajectory or found[0], servo or found[1]
    move = result.parameters[trajectory]
    measured = result[f"{servo}.encoder_counts"] * result.parameters[servo]["travel_per_count"]
    target = move["start_position"] + move["distance"]
    return move_metrics(
        result.time, result[f"{trajectory}.done"], measured, target, move["move_start"], **options
    )


def command_completion_time(
    time: np.ndarray,
    position: np.ndarray,
    target: float,
    tolerance: float,
    move_start: float,
    sample_time: float,
) -> float | None:
    """Motion completion of a sampled command (SPEC section 4), absolute [s].

    The first sample, at or after ``move_start``, after which the command stays within
    ``tolerance`` [m] of ``target`` to the end of the record; None if it does not end within it.
    The one definition of the sweep's, the optimizer's and the report's completions from a command.
    """
    time = np.asarray(time)
    eligible = time >= move_start - TIME_TOLERANCE * sample_time
    within = np.abs(np.asarray(position) - target) <= tolerance
    return completion_time(time, eligible & within)
