"""The paper's metrics of a point-to-point move (SPEC section 5), and of a cycle of moves, from
recorded signals.

- commanded motion time: from ``move_start`` to motion completion, the first sample from which
  the (smoothed) command stays within the completion tolerance of the target (the trajectory
  generator's ``done`` output, or the recorded command where a result does not hold ``done``);
- residual vibration: the peak-to-peak (max - min) of the measured track position over a
  window (default 1 s) from motion completion; the measured position is the encoder count
  times the travel per count (the servo's ``measured_position``), as the paper's controller
  sees it;
- settling time: from motion completion until the measured position enters, and stays in
  until the end of the record, a band around the target (default +-0.1 mm: the wafer-handling
  placement class; the paper does not state one). ``None`` if it never settles in the record.

A cycle of moves (:mod:`orchestrator.system.cycles`): the same per move, from the move's start and up
to the next move's, with its in-position time (:class:`MoveInCycle`), each cycle's time and the
throughput (:class:`CycleMetrics`), and the throughput loss of a shaper (:func:`throughput_loss`).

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


def measured_position(result, servo: str = "servo") -> np.ndarray:
    """The track position the encoder of ``servo`` measured [m], row by row.

    ServoChain's ``measured_position`` where the result holds it, else ``encoder_counts *
    travel_per_count`` (a result without that column: an older ServoChain, a chosen ``output``):
    the same values to the bit, as the servo computes it so.
    """
    column = f"{servo}.measured_position"
    if column in result.columns:
        return result[column]
    return result[f"{servo}.encoder_counts"] * result.parameters[servo]["travel_per_count"]


def result_metrics(
    result, trajectory: str | None = None, servo: str | None = None, measured: str | None = None, **options
) -> MoveMetrics:
    """:func:`move_metrics` of a co-simulation result of the robot track.

    The measured position is the column ``measured`` of the result, named as its columns are
    (``"plant.end_effector_position"``: the compliant plant's end-effector, what the paper's laser
    measured; ``"plant.position"``: the track's exact position), by default the encoder's,
    :func:`measured_position`. The target and the move start are the trajectory generator's
    parameters, as recorded in ``result.parameters``. The completion is the generator's ``done``
    output, whatever is measured; a result that does not hold it (a sweep's, which records fewer
    outputs) takes it from the recorded command by the same rule (SPEC section 4,
    :func:`command_completion_time` at the generator's ``completion_tolerance``).
    ``trajectory`` and ``servo`` name the instances; by default :func:`move_instances` finds them.

    Examples
    --------
    >>> from orchestrator import Component, Experiment, default_system, simulate
    >>> system = default_system().with_component(Component("plant", "CompliantTrackPlant"))
    >>> result = simulate(system, Experiment(stop_time=2.5))
    >>> encoder = result_metrics(result)
    >>> end_effector = result_metrics(result, measured="plant.end_effector_position")
    >>> print(f"{encoder.residual_vibration * 1e3:.4f} mm, {end_effector.residual_vibration * 1e3:.4f} mm")
    0.2494 mm, 1.1500 mm
    """
    if trajectory is None or servo is None:
        found = move_instances(result)
        if found is None:
            raise ValueError("the result holds no trajectory generator and servo chain outputs")
        trajectory, servo = trajectory or found[0], servo or found[1]
    move = result.parameters[trajectory]
    target = move["start_position"] + move["distance"]
    if f"{trajectory}.done" in result.columns:
        done = result[f"{trajectory}.done"]
    else:  # true from the command's completion on: completion_time gives that completion back
        completion = result_command_completion(result, trajectory=trajectory)
        done = np.zeros(len(result.time), bool) if completion is None else result.time >= completion
    if measured is None:
        position = measured_position(result, servo)
    elif measured in result.columns[1:]:
        position = np.asarray(result[measured], dtype=float)
    else:
        positions = [c for c in result.columns[1:] if c.endswith("position")]
        raise ValueError(
            f"measured = {measured!r} is not a column of the result; its positions: {', '.join(positions)}"
        )
    return move_metrics(result.time, done, position, target, move["move_start"], **options)


def result_command_completion(result, tolerance: float | None = None, trajectory: str = "trajectory"):
    """:func:`command_completion_time` of the command a result recorded (absolute, s; None: never).

    The target, move start and sample time are the trajectory generator's parameters in
    ``result.parameters``; ``tolerance`` [m] defaults to the generator's ``completion_tolerance``.
    """
    move = result.parameters[trajectory]
    return command_completion_time(
        result.time,
        result[f"{trajectory}.position"],
        move["start_position"] + move["distance"],
        move["completion_tolerance"] if tolerance is None else tolerance,
        move["move_start"],
        move["sample_time"],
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


# --- a cycle of moves (orchestrator.system.cycles) -------------------------------------------------


@dataclass(frozen=True)
class MoveInCycle:
    """One move of a cycle, from the record (SI: s, m); ``None`` where the record cannot tell.

    Times are from the move's ``start``, the instant its S-curve begins: ``motion_time`` to the
    command's completion (SPEC section 4: the first sample after which the command stays within
    the completion tolerance of the target until the next move begins), ``in_position_time`` to
    the generator's completion by its rule (``completion_rule``: the command, or also the measured
    position within the in-position window; the next move may begin from then). The residual
    vibration is the measured position's peak-to-peak over ``window`` from the command's
    completion, cut at the next move's start (``window`` is the one used); the settling time is
    from the command's completion until the measured position stays within the band until then.
    """

    index: int  # in the sequence, from 0
    cycle: int  # from 1
    move: int  # in the cycle, from 1
    start: float
    target: float
    motion_time: float | None
    in_position_time: float | None
    residual_vibration: float | None
    window: float | None
    settling_time: float | None


@dataclass(frozen=True)
class CycleMetrics:
    """A cycle's metrics: every move, and the time of each cycle (SI: s, m).

    ``cycle_times[c]`` runs from the start of cycle ``c``'s first move to the start of the next
    cycle's (for the last cycle: its last completion plus that move's dwell); None if the record
    ends before. The throughput is that of the last complete cycle, the steady state when the
    cycle ends where it begins.
    """

    moves: tuple[MoveInCycle, ...]
    cycle_times: tuple[float | None, ...]
    moves_per_cycle: int
    completion_rule: str
    settling_band: float

    @property
    def complete(self) -> bool:
        """Every move of every cycle completed within the record."""
        return all(t is not None for t in self.cycle_times)

    @property
    def completed_moves(self) -> int:
        return sum(m.in_position_time is not None for m in self.moves)

    @property
    def cycle_time(self) -> float | None:
        """The last complete cycle's time [s]."""
        return next((t for t in reversed(self.cycle_times) if t is not None), None)

    @property
    def moves_per_hour(self) -> float | None:
        t = self.cycle_time
        return None if t is None else 3600.0 * self.moves_per_cycle / t

    @property
    def cycles_per_hour(self) -> float | None:
        t = self.cycle_time
        return None if t is None else 3600.0 / t

    def of_cycle(self, cycle: int) -> tuple[MoveInCycle, ...]:
        """The moves of cycle ``cycle`` (from 1)."""
        return tuple(m for m in self.moves if m.cycle == cycle)


def cycle_metrics(
    time: np.ndarray,
    sequence: np.ndarray,
    completed: np.ndarray,
    command: np.ndarray,
    measured: np.ndarray,
    parameters,
    window: float = DEFAULT_WINDOW,
    settling_band: float = DEFAULT_SETTLING_BAND,
) -> CycleMetrics:
    """:class:`CycleMetrics` from a cycle's record.

    ``sequence`` is the active move's number in the sequence (from 0) at each recorded instant,
    ``completed`` the generator's ``completed_moves``, ``command`` its position, ``measured`` the
    measured track position [m]; ``parameters`` the generator's parameters as run (a mapping:
    ``result.parameters[trajectory]``, the cycle's with ``move_start``, ``sample_time`` and
    ``completion_tolerance``). Exact when the record holds every sample instant (``h = T/n``).
    """
    from ..system.cycles import cycle_of  # the cycle's description imports the system, which this need not

    cycle = cycle_of(parameters)
    count, per_cycle = cycle.move_count, len(cycle.moves)
    sample_time = float(parameters["sample_time"])
    tolerance = float(parameters["completion_tolerance"])
    time, sequence, completed = np.asarray(time), np.asarray(sequence), np.asarray(completed)
    starts: list[float | None] = [float(parameters.get("move_start", 0.0))]
    for m in range(1, count):
        rows = np.flatnonzero(sequence >= m)
        starts.append(float(time[rows[0]]) if rows.size else None)
    completions = []
    for m in range(count):
        rows = np.flatnonzero(completed >= m + 1)
        completions.append(float(time[rows[0]]) if rows.size else None)
    moves = []
    for m in range(count):
        spec = cycle.moves[m % per_cycle]
        start, completion = starts[m], completions[m]
        following = starts[m + 1] if m + 1 < count else None
        motion = vibration = used = settle = None
        if start is not None:
            segment = (time >= start - TIME_TOLERANCE * sample_time) & (sequence == m)
            within = np.abs(command - spec.target) <= tolerance
            done = completion_time(time[segment], within[segment]) if segment.any() else None
            if done is not None:
                motion = done - start
                end = following if following is not None else float(time[-1])
                used = min(window, end - done) if following is not None else window
                if following is not None or time[-1] >= done + window - TIME_TOLERANCE * sample_time:
                    vibration = residual_vibration(time, measured, done, used) if used > 0 else 0.0
                else:
                    used = None
                span = (time >= done - TIME_TOLERANCE * sample_time) & (
                    time <= end + TIME_TOLERANCE * sample_time
                )
                settle = settling_time(time[span], measured[span], spec.target, done, settling_band)
        moves.append(
            MoveInCycle(
                m,
                m // per_cycle + 1,
                m % per_cycle + 1,
                start,
                spec.target,
                motion,
                None if completion is None or start is None else completion - start,
                vibration,
                used,
                settle,
            )
        )
    last_dwell = math.ceil(cycle.moves[-1].dwell / sample_time - 1e-9) * sample_time
    cycle_times = []
    for c in range(cycle.repeats):
        begin = starts[c * per_cycle]
        if c + 1 < cycle.repeats:
            end = starts[(c + 1) * per_cycle]
        else:
            end = None if completions[-1] is None else completions[-1] + last_dwell
        cycle_times.append(None if begin is None or end is None else end - begin)
    return CycleMetrics(tuple(moves), tuple(cycle_times), per_cycle, cycle.completion_rule, settling_band)


def result_cycle_metrics(
    result, trajectory: str | None = None, servo: str | None = None, measured: str | None = None, **options
) -> CycleMetrics:
    """:func:`cycle_metrics` of a co-simulation result of the robot track running a cycle.

    The measured position is :func:`measured_position` (as for a single move), or the column
    ``measured`` (``"plant.end_effector_position"``, say); the instances are found as
    :func:`result_metrics` finds them.
    """
    if trajectory is None or servo is None:
        found = move_instances(result)
        if found is None:
            raise ValueError("the result holds no trajectory generator and servo chain outputs")
        trajectory, servo = trajectory or found[0], servo or found[1]
    parameters = result.parameters[trajectory]
    count = int(parameters["move_count"])
    sequence = (result[f"{trajectory}.cycle"].astype(np.int64) - 1) * count + result[f"{trajectory}.move"] - 1
    if measured is None:
        position = measured_position(result, servo)
    else:
        position = result[measured]
    return cycle_metrics(
        result.time,
        sequence,
        result[f"{trajectory}.completed_moves"],
        result[f"{trajectory}.position"],
        position,
        parameters,
        **options,
    )


def throughput_loss(cycle_time: float, unshaped_cycle_time: float) -> tuple[float, float]:
    """What a shaper costs a track that cycles all hour: ``(seconds per hour, percent)``.

    The fraction of the hour's moves lost is ``1 - unshaped / shaped`` (the cycle rate falls from
    ``1/unshaped`` to ``1/shaped``); in seconds per hour, 3600 times that (the paper's 7.1 s/h is
    0.197 % of an hour). Negative: the shaper gains throughput.
    """
    if not (cycle_time > 0 and unshaped_cycle_time > 0):
        raise ValueError(f"cycle times {cycle_time!r}, {unshaped_cycle_time!r} s must be > 0")
    fraction = 1.0 - unshaped_cycle_time / cycle_time
    return 3600.0 * fraction, 100.0 * fraction
