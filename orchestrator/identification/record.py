"""A synthetic identification log: the FMUs in closed loop, logged as a real track's controller logs.

What it does (``robotrack record``): the default system (S-curve -> PID + DAC + amplifier ->
rigid track, SPEC section 6) runs a sequence of moves, forward and backward, short and long, at
several speeds, through :func:`orchestrator.simulate` (on a simulator kept loaded:
:func:`orchestrator.engine.simulators.run_kept`, the same rows) as one co-simulation: a cycle of the
trajectory generator (:mod:`orchestrator.system.cycles`), each move beginning when the last one's
command has settled on its target and its dwell is over. A sequence longer than the generator's
:data:`~fmus.trajectory_generator.MAX_MOVES` moves runs as several such runs, each starting where
the last one ended (the plant's ``theta_start`` / ``omega_start``, the trajectory's
``start_position``, and a time axis that continues). What is recorded is what a motion
controller's data logger sees at its sample instants ``t_k``:

- the motor angle as the encoder reports it, ``y_k / encoder_resolution`` (quantised to
  1/636.62 rad: the encoder count at ``t_k``);
- the commanded motor angle, ``r_k / encoder_resolution``, ``r_k`` the servo's reference in
  encoder counts (real-valued: SPEC section 3); a Galil controller's data record logs it as the
  reference position (``_RP``), and the identifier's ``reconstructed`` method needs it;
- the motor torque that the DAC puts out at ``t_k`` and holds over ``[t_k, t_k + T)``, times a
  gain (1 = a calibrated torque measurement), plus white Gaussian noise whose standard deviation
  is a fraction of the RMS torque of the record (a current or torque measurement is never exact);
- one controller sample in ``log_interval / T`` (the paper's 250 Hz logger on the 1 kHz loop),
  or, with ``average_torque``, the torque averaged over the log interval (a logger that filters
  before it decimates; the angle is still the count at the log instant).

Where the track starts within an encoder count. The closed loop with a quantised encoder is
sensitive to the sub-count phase of the angle: the encoder's rounding pattern, and with it the
PID's torque jitter, depends on where within a count the track is, and any difference grows over
the moves. A real track starts wherever its last move left it, so the start angle is drawn
uniformly within half a count of zero from the logger's seed (``start_angle=None``, the default;
the encoder reads 0 there, and the log starts at rest on count 0 either way). A seed is then a
new realisation of both the torque noise and the quantisation, as repeated runs of a real track
are; a Monte-Carlo over seeds samples both. :func:`relog` logs the same closed-loop run with
another logger (rate, averaging, noise), for comparisons on one realisation of the motion.

Why the averaging matters. The derivative term of the PID (4 * KD / T) turns each encoder count
of change in the following error into about 0.2 N.m of torque for one servo sample, so the DAC
torque jitters by more than the whole friction torque (0.17 N.m RMS from sample to sample while
moving, against 0.075 N.m of friction), and one sample in four is 0.8 lb.in RMS off the mean
torque of its interval. The track is nearly an integrator (a1 / a2 = 5 s), so a free-run model
driven by the sampled torque drifts on that error, and the error is made of the same encoder
counts as the logged angle. A log at the servo rate, or an averaging logger, does not have it;
the identifier's default method rebuilds the skipped samples from the servo's law and the logged
command (:func:`orchestrator.identification.reconstruct.reconstruct_torque`).

The plant's friction follows the paper's Figure 4 rather than eq. (3)
(:data:`orchestrator.system.track.FIGURE_4_FRICTION`, which the report uses too): it depends on the
direction (``friction_asymmetry``: 0.56 lb.in forward, 0.76 backward on average, so
(0.76 - 0.56) / (0.76 + 0.56) = 0.15) and varies along the track (``friction_ripple``: the
paper's peak 0.855 lb.in against the 0.76 lb.in backward average is +12 %; the period of the
variation, 5 in, is an assumption: Figure 4 samples one point per inch). The identifier's
model has one Coulomb friction, so a log from here carries the kind of model error that a real
track's log has.

In the result rows of the master, row ``j`` (time ``t_j``) holds the servo's sample taken at
``t_{j-1}`` (an FMU's outputs after doStep(t, h) are its values at t + h, and the servo's are the
sample taken at t, held), so a log sample at ``t_k`` is row ``k + 1``'s ``servo.torque`` and
``servo.encoder_counts``, and row ``k``'s ``plant.theta`` (the true angle).

The servo's state (integral, previous error) runs on from one move to the next, as a controller
that logs a sequence of moves keeps it (before 2026-12-18 each move was a run of its own, and the
servo restarted at each: the derivative term saw the last move's residual error as a step). Only
between runs of :data:`~fmus.trajectory_generator.MAX_MOVES` moves does it start from zero again.

Units: SI (s, N.m, rad, m, m/s). The CSV has the columns ``time``, ``torque``, ``theta``,
``command``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fmus.servo_chain import ENCODER_RESOLUTION, SAMPLE_TIME, TRAVEL_PER_COUNT
from fmus.trajectory_generator import MAX_MOVES, scurve_durations

from .. import checks
from ..engine.simulators import run_kept
from ..files import csv_text, write_text
from ..system.cycles import Cycle, CycleMove, with_cycle
from ..system.description import Experiment, ScenarioError, Value, default_system, parse_assignments
from ..system.moves import Move
from ..system.track import FIGURE_4_FRICTION, INCH, LB_IN, PAPER
from .reconstruct import SERVO_PARAMETERS

CONTROLLER_SAMPLE_TIME = SAMPLE_TIME  # s, the servo's T (SPEC section 2)
SETTLE = 0.2  # s per move allowed for the command to settle on its target after its S-curve
#: the log's column names, as :mod:`orchestrator.identification` reads them by default
COLUMNS = ("time", "torque", "theta", "command")


#: tracks for identification studies, eq. (3)'s parameters in the paper's units (a1 lb.in.s^2,
#: a2 lb.in.s/rad, m_f lb.in): light and heavy damping (the paper's identified a2 is 0.0057) by low
#: and high friction (its m_f is 0.66); "light damping, high friction" is issue 13's track, where
#: the paper's 250 Hz logger biased the output-error estimate most
TRACKS = MappingProxyType(
    {
        "light damping, low friction": (0.024, 0.004, 0.3),
        "light damping, high friction": (0.024, 0.004, 0.8),
        "heavy damping, low friction": (0.024, 0.03, 0.3),
        "heavy damping, high friction": (0.024, 0.03, 0.8),
    }
)


def uniform_plant(inertia: float, damping: float, friction: float) -> dict[str, float]:
    """TrackPlant parameters (SI) of eq. (3) itself, from a1, a2, m_f in the paper's units.

    Static friction equal to the Coulomb friction, no direction dependence, no ripple: the plant
    is in the identifier's model set, so what is left of an estimate's error is the logger's.
    """
    return {
        "inertia": inertia * LB_IN,
        "damping": damping * LB_IN,
        "coulomb_friction": friction * LB_IN,
        "static_friction": friction * LB_IN,
        "friction_asymmetry": 0.0,
        "friction_ripple": 0.0,
    }


DWELL = 0.5  # s at rest after each move of a log (the default of --move)
#: the paper's slow constant-speed move for the direct measurement of a2 (section 3, Figure 5):
#: 5000 count/s, i.e. 5000 / 636.62 rad/s times the track travel per radian
SLOW_SPEED = PAPER.test_speed * TRAVEL_PER_COUNT  # m/s (2.89 in/s)
#: forward and backward, end to end (17.5 in) and short, at 10 to 30 in/s, and the paper's slow
#: move both ways, all within 0..17.5 in of the track
DEFAULT_MOVES = (
    Move(17.5 * INCH, 30.0 * INCH, DWELL),
    Move(-17.5 * INCH, 30.0 * INCH, DWELL),
    Move(6.0 * INCH, 10.0 * INCH, DWELL),
    Move(8.0 * INCH, 20.0 * INCH, DWELL),
    Move(-4.0 * INCH, 15.0 * INCH, DWELL),
    Move(-10.0 * INCH, 25.0 * INCH, DWELL),
    Move(8.0 * INCH, SLOW_SPEED, DWELL),
    Move(-8.0 * INCH, SLOW_SPEED, DWELL),
)


@dataclass(frozen=True)
class Logger:
    """What the data logger adds: its rate, the torque measurement's noise and gain, the seed."""

    log_interval: float = 0.004  # s: the paper's 250 Hz
    torque_noise: float = 0.03  # standard deviation, as a fraction of the record's RMS torque
    torque_gain: float = 1.0  # logged torque = gain * DAC torque (+ noise); 1 = calibrated
    seed: int = 0
    #: False: the torque at the log instant (a subsample, as a controller's data record takes it);
    #: True: the torque averaged over the log interval (a logger that filters before decimating)
    average_torque: bool = False


@dataclass(frozen=True)
class Recording:
    """A synthetic log and the truth behind it (SI).

    ``time``, ``torque``, ``theta``, ``command`` are what the logger wrote (the commanded motor
    angle ``r_k / encoder_resolution``); ``true_torque`` is the torque it sampled before gain and
    noise (the DAC torque at the log instant, or its mean over the log interval), ``true_theta``
    the plant's angle at the log instants. ``servo_time``, ``servo_torque``, ``servo_theta``,
    ``servo_counts``, ``servo_command``: every controller sample (the DAC torque held over
    ``[t_k, t_k + T)``, the plant's angle, the encoder count and the reference ``r_k`` in counts at
    ``t_k``); ``move_starts`` indexes them where each move's run begins (the first run begins with
    the lead-in at rest). ``plant`` and ``servo`` hold the TrackPlant and ServoChain parameters of
    the run, ``start_angle`` the plant's angle at the start [rad], ``torque_noise_std`` the noise
    [N.m].
    """

    time: np.ndarray
    torque: np.ndarray
    theta: np.ndarray
    command: np.ndarray
    true_torque: np.ndarray
    true_theta: np.ndarray
    plant: Mapping[str, float]
    servo: Mapping[str, Value]
    moves: tuple[Move, ...]
    logger: Logger
    torque_noise_std: float
    encoder_resolution: float
    start_angle: float
    servo_time: np.ndarray
    servo_torque: np.ndarray
    servo_theta: np.ndarray
    servo_counts: np.ndarray
    servo_command: np.ndarray
    move_starts: tuple[int, ...]  # the servo sample at which each move's run begins
    controller_sample_time: float = CONTROLLER_SAMPLE_TIME

    def rows(self) -> np.ndarray:
        """The log as a structured array with the columns ``time``, ``torque``, ``theta``, ``command``."""
        rows = np.zeros(len(self.time), dtype=[(name, np.float64) for name in COLUMNS])
        for name in COLUMNS:
            rows[name] = getattr(self, name)
        return rows


def check_moves(moves: Sequence[Move]) -> None:
    """Refuse a move sequence that cannot run (raises ScenarioError naming the move and value)."""
    if not moves:
        raise ScenarioError("record: no moves given; at least one move is needed")
    for i, move in enumerate(moves, start=1):
        for name in ("distance", "max_velocity", "dwell"):
            value = getattr(move, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ScenarioError(f"record: move {i} {name} = {value!r} is not a finite number")
        if move.max_velocity is None or not move.max_velocity > 0:
            raise ScenarioError(f"record: move {i} max_velocity = {move.max_velocity!r} must be > 0.0")
        if move.dwell < 0:
            raise ScenarioError(f"record: move {i} dwell = {move.dwell!r} must be >= 0.0")


def check_logger(logger: Logger, sample_time: float = CONTROLLER_SAMPLE_TIME) -> int:
    """Refuse bad logger settings; return the decimation (controller samples per log sample)."""
    for name in ("log_interval", "torque_noise", "torque_gain"):
        value = getattr(logger, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise ScenarioError(f"record: {name} = {value!r} is not a finite number")
    if logger.torque_noise < 0:
        raise ScenarioError(f"record: torque_noise = {logger.torque_noise!r} must be >= 0 (a fraction)")
    if not isinstance(logger.average_torque, bool):
        raise ScenarioError(f"record: average_torque = {logger.average_torque!r} must be True or False")
    if logger.torque_gain <= 0:
        raise ScenarioError(f"record: torque_gain = {logger.torque_gain!r} must be > 0")
    ratio = logger.log_interval / sample_time
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ScenarioError(
            f"record: log_interval = {logger.log_interval!r} s must be a whole multiple of the controller's "
            f"sample time {sample_time!r} s (the logger takes one controller sample in n)"
        )
    return round(ratio)


def move_duration(move: Move, max_acceleration: float, max_jerk: float) -> float:
    """The S-curve's duration [s] (fmus.trajectory_generator.scurve_durations) plus the dwell."""
    tj, ta, tv = scurve_durations(move.distance, move.max_velocity, max_acceleration, max_jerk)
    return 4.0 * tj + 2.0 * ta + tv + move.dwell


def record(
    moves: Sequence[Move] = DEFAULT_MOVES,
    logger: Logger = Logger(),
    plant: Mapping[str, Value] | None = None,
    servo: Mapping[str, Value] | None = None,
    max_acceleration: float = 100.0 * INCH,
    max_jerk: float = 20000.0 * INCH,
    lead_in: float = 0.1,
    build_dir: Path | None = None,
    start_angle: float | None = None,
) -> Recording:
    """Run ``moves`` in closed loop on the FMUs and log them as a real logger would.

    Parameters
    ----------
    moves
        The move sequence; positions start at 0.
    logger
        Log rate, torque noise and gain, random seed.
    plant, servo
        TrackPlant / ServoChain parameters (SI) over the default system's; the plant's default
        here adds the paper's Figure 4 friction (:data:`FIGURE_4_FRICTION`).
    max_acceleration, max_jerk
        The S-curve limits of every move [m/s^2, m/s^3] (default: the paper's 100 in/s^2,
        20000 in/s^3).
    lead_in
        Time at rest logged before the first move [s] (a log should start at rest).
    build_dir
        Where the FMUs are built (see :func:`orchestrator.simulate`).
    start_angle
        The motor angle at the start [rad]; None (the default): drawn uniformly within half an
        encoder count of zero from ``logger.seed`` (see the module docstring).

    Returns
    -------
    Recording
        The log and the truth behind it.
    """
    moves = tuple(moves)
    check_moves(moves)
    if not (isinstance(lead_in, (int, float)) and math.isfinite(lead_in) and lead_in >= 0):
        raise ScenarioError(f"record: lead_in = {lead_in!r} s must be a finite number >= 0")
    if start_angle is not None and not (
        isinstance(start_angle, (int, float))
        and not isinstance(start_angle, bool)
        and math.isfinite(start_angle)
    ):
        raise ScenarioError(f"record: start_angle = {start_angle!r} rad must be a finite number or None")
    plant_parameters = dict(FIGURE_4_FRICTION, **(plant or {}))
    base = default_system(max_acceleration=max_acceleration, max_jerk=max_jerk).with_parameters(
        {f"plant.{k}": v for k, v in plant_parameters.items()}
        | {f"servo.{k}": v for k, v in (servo or {}).items()}
    )
    sample_time = base.component("servo").parameters["sample_time"]
    check_logger(logger, sample_time)
    resolution = float(base.component("servo").parameters.get("encoder_resolution", ENCODER_RESOLUTION))
    if start_angle is None:
        # its own stream of the seed, so that the torque noise of a seed stays what it was
        start_angle = float(np.random.default_rng([logger.seed, 1]).uniform(-0.5, 0.5)) / resolution
    torques, counts, thetas, commands, starts = [], [], [], [], []
    start_step, position, theta, omega = 0, 0.0, float(start_angle), 0.0
    used_plant, used_servo = {}, {}
    # one co-simulation per MAX_MOVES moves (a cycle of the trajectory generator): the servo runs
    # on from one move to the next, as a controller that logs a sequence of moves does
    for first in range(0, len(moves), MAX_MOVES):
        chunk = moves[first : first + MAX_MOVES]
        lead = round(lead_in / sample_time) if first == 0 else 0
        targets = position + np.cumsum([move.distance for move in chunk])
        cycle = Cycle(
            tuple(CycleMove(float(x), m.dwell, m.max_velocity) for x, m in zip(targets, chunk, strict=True)),
            start_position=position,
        )
        system = with_cycle(base, cycle).with_parameters(
            {
                "trajectory.move_start": (start_step + lead) * sample_time,
                "plant.theta_start": theta,
                "plant.omega_start": omega,
            }
        )
        # each move begins when the last one's command has settled on its target and its dwell is
        # over (the generator's completion rule): run long enough for that, then end the chunk
        # where the next move would have begun
        budget = lead + sum(
            math.ceil((move_duration(m, max_acceleration, max_jerk) + SETTLE) / sample_time) for m in chunk
        )
        result = run_kept(
            system,
            Experiment(start_step * sample_time, (start_step + budget) * sample_time, sample_time),
            build_dir=build_dir,
        )
        completed = np.asarray(result["trajectory.completed_moves"])
        if completed[-1] < len(chunk):
            raise ScenarioError(
                f"record: moves {first + 1} to {first + len(chunk)} did not complete within "
                f"{budget * sample_time:g} s (the command settles within one encoder count of each target)"
            )
        # row j holds the generator's sample at t_j: the last move is complete from the first row
        # that counts it, and the chunk ends where a next move's profile would begin, after the dwell
        done_row = int(np.argmax(completed >= len(chunk)))
        n_steps = min(done_row + math.ceil(chunk[-1].dwell / sample_time - 1e-9), len(completed) - 1)
        move_rows = np.asarray(result["trajectory.move"])
        starts.append(start_step)  # the first move's run begins with the lead-in
        starts += [start_step + int(np.argmax(move_rows == i)) for i in range(2, len(chunk) + 1)]
        # row j + 1 holds the servo's sample at t_j; row j the plant's angle at t_j
        torques.append(result["servo.torque"][1 : n_steps + 1])
        counts.append(result["servo.encoder_counts"][1 : n_steps + 1])
        thetas.append(result["plant.theta"][:n_steps])
        # e_k = r_k - y_k: the reference the servo used, in counts (SPEC section 3)
        commands.append(
            result["servo.error_counts"][1 : n_steps + 1] + result["servo.encoder_counts"][1 : n_steps + 1]
        )
        start_step += n_steps
        position = float(targets[-1])
        theta, omega = float(result["plant.theta"][n_steps]), float(result["plant.omega"][n_steps])
        used_plant = {
            k: float(v)
            for k, v in result.parameters["plant"].items()
            if k not in ("theta_start", "omega_start")
        }
        used_servo = dict(result.parameters["servo"])
    run = Recording(
        time=np.zeros(0),
        torque=np.zeros(0),
        theta=np.zeros(0),
        command=np.zeros(0),
        true_torque=np.zeros(0),
        true_theta=np.zeros(0),
        plant=MappingProxyType(used_plant),
        servo=MappingProxyType(used_servo),
        moves=moves,
        logger=logger,
        torque_noise_std=0.0,
        encoder_resolution=resolution,
        start_angle=float(start_angle),
        servo_time=np.arange(start_step) * sample_time,
        servo_torque=np.concatenate(torques),
        servo_theta=np.concatenate(thetas),
        servo_counts=np.concatenate(counts).astype(np.float64),
        servo_command=np.concatenate(commands),
        move_starts=tuple(starts),
        controller_sample_time=sample_time,
    )
    return relog(run, logger)


def relog(recording: Recording, logger: Logger) -> Recording:
    """The same closed-loop run as ``recording``, logged by ``logger`` (its rate, averaging, noise).

    The motion (and so the start angle and the quantisation) is the recording's; only what the
    logger adds changes, the torque noise drawn from ``logger.seed``.
    """
    decimation = check_logger(logger, recording.controller_sample_time)
    n = len(recording.servo_time) // decimation * decimation  # whole log intervals only
    blocks = recording.servo_torque[:n].reshape(-1, decimation)
    true_torque = blocks.mean(axis=1) if logger.average_torque else blocks[:, 0]
    rng = np.random.default_rng(logger.seed)
    noise_std = logger.torque_noise * float(np.sqrt(np.mean(true_torque**2)))
    torque = logger.torque_gain * true_torque + rng.normal(0.0, noise_std, size=true_torque.shape)
    resolution = recording.encoder_resolution
    return replace(
        recording,
        time=recording.servo_time[:n:decimation],
        torque=torque,
        theta=recording.servo_counts[:n:decimation] / resolution,
        command=recording.servo_command[:n:decimation] / resolution,
        true_torque=true_torque,
        true_theta=recording.servo_theta[:n:decimation],
        logger=logger,
        torque_noise_std=noise_std,
    )


def write_log(path: str | Path, recording: Recording, rows: np.ndarray | None = None) -> Path:
    """Write the log (``time``, ``torque``, ``theta``, ``command``; ``rows`` if given, e.g. in
    lb.in) as CSV, atomically, after a header of the servo's parameters (:func:`settings_header`)."""
    rows = recording.rows() if rows is None else rows
    return write_text(path, settings_header(recording.servo) + csv_text(rows))


def settings_header(servo: Mapping[str, Value]) -> str:
    """The log's first lines: the servo chain that made the torque, ``# servo.NAME = VALUE`` (SI),
    as a controller's data record can state its gains; ``robotrack identify`` reads them
    (:func:`orchestrator.identification.logs.log_settings`)."""
    lines = ["# robotrack record: the servo chain that made this log's torque (ServoChain's parameters, SI)"]
    for name in SERVO_PARAMETERS:
        if name in servo:
            lines.append(f"# servo.{name} = {servo[name]}")
    return "\n".join(lines) + "\n"


# --- the command line -------------------------------------------------------------------------

AVERAGED = ", the torque averaged over each log interval"


def parse_move(text: str) -> Move:
    """``"0.4445:0.762"`` or ``"-0.1:0.25:1.0"``: distance [m], max velocity [m/s], dwell [s]."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise ScenarioError(
            f"--move {text!r}: expected DISTANCE:MAX_VELOCITY[:DWELL] in m, m/s, s, e.g. 0.3:0.5"
        )
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ScenarioError(f"--move {text!r}: the fields must be numbers (m, m/s, s)") from None
    return Move(*values) if len(values) == 3 else Move(*values, DWELL)


def _parse_sets(items: Sequence[str]) -> tuple[dict, dict]:
    """``--set`` of the plant's and the servo's parameters: (plant, servo) parameter dicts."""
    values = parse_assignments(list(items), instances=("plant", "servo"), example="plant.damping=1e-3")
    plant = {k.partition(".")[2]: v for k, v in values.items() if k.startswith("plant.")}
    servo = {k.partition(".")[2]: v for k, v in values.items() if k.startswith("servo.")}
    return plant, servo


def command_record(args) -> int:
    checks.output_file(args.out, "--out")
    moves = tuple(parse_move(m) for m in args.move) if args.move else DEFAULT_MOVES
    check_moves(moves)
    if not (math.isfinite(args.log_rate) and args.log_rate > 0):
        raise ScenarioError(
            f"--log-rate {args.log_rate!r}: must be a positive number of samples per second [Hz]"
        )
    logger = Logger(1.0 / args.log_rate, args.torque_noise, args.torque_gain, args.seed, args.average_torque)
    check_logger(logger)
    plant, servo = _parse_sets(args.set)
    output = Path(args.out)
    recording = record(moves, logger, plant=plant, servo=servo)
    rows = recording.rows()
    if args.torque_unit == "lb.in":
        rows["torque"] /= LB_IN
    write_log(output, recording, rows)
    p = recording.plant
    distances = [abs(m.distance) / INCH for m in moves]
    speeds = [m.max_velocity / INCH for m in moves]
    forward = sum(1 for m in moves if m.distance > 0)
    rms = recording.torque_noise_std / logger.torque_noise if logger.torque_noise else float("nan")
    print(
        f"robotrack record: {len(moves)} moves ({forward} forward, {len(moves) - forward} backward, "
        f"{_span(distances, 'in')} at {_span(speeds, 'in/s')}), "
        f"closed loop on the FMUs, {recording.time[-1] - recording.time[0] + logger.log_interval:.3f} s"
    )
    decimation = round(logger.log_interval / recording.controller_sample_time)
    print(
        f"  logger: {1.0 / logger.log_interval:g} Hz (1 in {decimation} servo samples), encoder quantisation "
        f"1/{recording.encoder_resolution:g} rad, torque noise {recording.torque_noise_std:.4g} N.m "
        f"({100 * logger.torque_noise:g} % of the RMS torque {rms:.4g} N.m), "
        f"torque gain {logger.torque_gain:g}{AVERAGED if logger.average_torque else ''}; the track starts "
        f"{recording.start_angle * recording.encoder_resolution:+.3f} count from encoder count 0"
    )
    print(
        f"  the truth: a1 = {p['inertia']:.5e} kg.m^2 ({p['inertia'] / LB_IN:.4g} lb.in.s^2), "
        f"a2 = {p['damping']:.5e} N.m.s/rad ({p['damping'] / LB_IN:.4g} lb.in.s/rad), "
        f"m_f = {p['coulomb_friction']:.5e} N.m ({p['coulomb_friction'] / LB_IN:.4g} lb.in, static "
        f"{p['static_friction'] / LB_IN:.4g}), asymmetry {p['friction_asymmetry']:g}, ripple "
        f"{100 * p['friction_ripple']:g} % over {p['friction_ripple_period'] / INCH:g} in"
    )
    unit = "lb.in" if args.torque_unit == "lb.in" else "N.m"
    print(f"log: {output} ({len(rows)} samples: time [s], torque [{unit}], theta [rad], command [rad])")
    flag = " --torque-unit lb.in" if args.torque_unit == "lb.in" else ""
    print(f"identify it with: robotrack identify {output}{flag} --plot {output.with_suffix('.png')}")
    return 0


def _span(values, unit: str) -> str:
    """``"4 to 17.5 in"``, or ``"12 in"`` when every value prints the same."""
    low, high = f"{min(values):.3g}", f"{max(values):.3g}"
    return f"{low} {unit}" if low == high else f"{low} to {high} {unit}"
