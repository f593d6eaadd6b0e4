"""System identification of the rigid track from logged motor torque and motor angle (paper, section 4).

The model is the paper's eq. (3) on the motor angle, with Coulomb friction and stiction::

    a1 * theta'' + a2 * theta' = M_m - m_f * sign(theta')      (at rest: stays while |M_m| <= m_f)

simulated by the project's one implementation of that physics,
:func:`fmus.track_plant.step_rigid_track`, driven by a torque held constant over each log
interval ``[t_k, t_(k+1))`` (the logged sample, or the servo's torque over the interval rebuilt
from it: "Estimator" below), static friction taken equal to the Coulomb friction as the paper
does. The simulation starts from the
log's first angle, at the speed of its first interval (0 for a log that starts at rest), and runs
free over the whole log: the model never sees the measured angle again. A log of several moves
needs no segmenting: the model's stiction brings it to rest between moves as the track comes to
rest. With ``friction="directional"`` the friction is ``m_f * (1 - s * asymmetry)`` for the
direction ``s`` of motion (the paper's 0.56 lb.in forward and 0.76 backward), a fourth parameter.

Output and error index. The compared output is the motor speed over each log interval,
``(theta[k+1] - theta[k]) / (t[k+1] - t[k])``, measured and simulated alike (no numerical
derivative of different kinds on the two sides). The paper's EI (section 4, "Validation")::

    EI = sqrt(sum (model output - actual output)^2) / sqrt(sum actual output^2)

The paper says "theta data is used for comparison" but plots Figure 7 in rad/s, its Figure 6
shows the computed speed, and its state-space form (x' = A x + B u with A = -a2/a1, a scalar) is
the speed equation: the speed is what the paper compared. The speed is also the only choice for
which EI is a property of the fit: an EI on the angle itself depends on where the encoder's zero
is (adding a constant to theta changes the denominator but not the numerator), and the angle of a
long move dwarfs any error (EI on theta is reported too, for comparison, never as the index).

Estimator. Output-error least squares: the parameters minimise the numerator of EI, the sum of
squared speed errors of the free-run simulation, by :func:`scipy.optimize.least_squares` (trust
region reflective, bounds a1 > 0, a2 >= 0, m_f >= 0, 0 <= asymmetry < 0.95; a forward-difference
Jacobian, since the model has no analytic sensitivities at a stick or slip event), started from
the direct-measurement values as the paper did. Several logs are fitted together, each simulated
from its own start (MATLAB's multi-experiment data). What drives the model is the method's:

- ``output-error``: the logged torque, held from each sample to the next (the paper's way);
- ``reconstructed`` (the default): the servo's torque over each log interval, rebuilt from the
  logged sample and the servo's law (below). At the servo rate, or for a logger that averages the
  torque over its interval, there is nothing to rebuild and the two methods are one.

The logger's decimation. The paper's logger, like a controller's data record, takes one servo
sample in n (250 Hz on the 1 kHz loop: n = 4). The servo's torque is
``u_j = P e_j + D (e_j - e_(j-1)) + I_j`` (SPEC section 3; galil: P = 4 KP, D = 4 KD / T per
count), and its derivative term moves it by D = 3840 DAC counts (0.195 N.m, more than the
friction) per encoder count of change in the following error: the logged sample is 0.8 lb.in RMS
off its interval's mean torque on issue 13's track. That is an error in the input variable, and it
is tied to the output's own noise (the encoder count the log holds is the one that made the jump),
which is what output-error fitting cannot absorb: on that track, over 20 starting points within an
encoder count, the logged-torque estimate of a2 scatters from -42 % to +53 %. The reconstruction
uses what the log and the servo's law determine:

1. the command ``r`` (the log's ``command``, the servo's reference) between log samples, by a cubic
   spline through the logged samples (the S-curve is piecewise cubic: at 250 Hz, 0.002 count RMS
   off, 0.03 at most where its jerk switches);
2. the encoder's last step before each log instant, ``dy_k = y_k - y(t_k - T)``: in
   ``w_k = u_k - P e_k - D (r_k - r(t_k - T)) = I_k - D dy_k`` the integral term ``I_k`` changes by
   a few DAC counts per interval while ``dy_k`` is whole counts, D apart; so ``dy_k`` is the whole
   number that keeps ``I_k`` next to its prediction (the mean of its last 8 lawful values, each
   carried forward by ``I * sum(e)``: a tracker). Torque
   noise shifts that choice only beyond D / 2 (0.1 N.m; 3 % noise is 0.013 N.m). A sample whose
   residual exceeds a quarter of D breaks the law (a PID restart, a clipped DAC, an outlier):
   between such samples the whole counts are re-anchored on the encoder's speed. More than 5 % of
   the moving samples breaking it means the law is not the one given (``--servo``) or the noise is
   too high: the log is refused;
3. the counts at the servo samples in between, which no logged value determines, by the cubic
   through the four known counts around the interval (``y(t_k - T), y_k, y(t_(k+1) - T), y_(k+1)``);
4. :func:`fmus.servo_chain.servo_sample` (the project's one implementation of the law, with its
   rounding, clipping and clamp) over the skipped samples, from the state the logged sample implies.

The model is then driven by each interval's mean of those n torques (sub-stepping the model over
the n samples changes a1 and m_f by less than 0.05 %, a2 by about 0.2 %, measured). What is left
is the torque noise and the unknown counts of step 3: 0.15 lb.in RMS over an interval with 3 %
torque noise on issue 13's track, against 0.8 logged.

Uncertainty. The free-run residual is not white: a torque error in one interval stays in the
model's speed until the model stops (the track is nearly an integrator, a1 / a2 = 6 s), and the
encoder's quantisation is white in the angle, so its speed error is a first difference. The
residual's noise model says exactly that: ``r = G u - D q``, ``u`` a white torque error per
interval (variance s_u^2: the torque noise and what the reconstruction leaves), ``q`` a white angle
error (s_q^2), ``G`` the model's speed response to a torque over one interval, linearised along
the fitted run (``_kernel``: exponential with tau = a1 / a2, restarting wherever the model is at
rest) and ``D`` the first difference over the interval. The two variances come from the residual
itself, by two quadratic forms (its sum of squares, the fit's projection accounted for, and the sum
of squares of its first differences, which the quantisation dominates), and the standard errors
from the sandwich ``A J' (s_u^2 G G' + s_q^2 D D') J A``, ``A = (J' J)^-1``, J the Jacobian. It
needs no repeated fit (the products with G are one backward recursion each). The textbook standard
error, which takes the residual as white, is printed beside it for comparison: it is 5 to 10 times
too small here. A jackknife over the log's moves (refit with each move left out) shows the spread
between moves that model error makes (the Figure 4 friction, which a2 absorbs).

How it compares with MATLAB's ``pem`` (what the paper used). ``pem`` minimises the one-step-ahead
prediction errors of the model structure. For a structure without a noise model (an output-error
model, or a state-space model whose disturbance gain K is held at zero) the predictor is the
simulation and the criterion is the one here. With a noise model estimated (K free), the
predictor corrects itself with each measured output and weights the data by the noise spectrum
it estimates; here the noise model is used for the uncertainty only, and the estimate stays the
output-error one, which is consistent under coloured noise. The paper's structure is linear: it
formed M = M_m + M_f beforehand (m_f fixed, the sign from the measured speed) and fitted a
first-order model in A, B. Here the friction acts inside the simulation (on the model's own
speed, with stiction) and m_f is estimated with a1 and a2: MATLAB's ``nlgreyest`` on a grey-box
model is the analogue. Neither ``pem`` nor ``nlgreyest`` knows the logger's decimation.

Bias, as measured on synthetic logs (``orchestrator.record``; docs/identification.md has the
Monte-Carlo table): at 1 kHz, with an averaging logger, and with the reconstruction on the paper's
logger, the mean over seeds is within the noise's scatter; without it, on the paper's logger, the
error is the aliased torque's. The closed loop makes the torque depend on the quantised angle,
which voids output error's consistency in principle; measured at 1 kHz without torque noise it
leaves a1, a2, m_f within 0.05 %. The model's own error moves a2 most: the friction of a real track
depends on the direction and the place (Figure 4), and a2 * speed and m_f both oppose the motion,
so a2 absorbs what one m_f does not describe (+25 % to +50 % with the Figure 4 friction; the
directional model brings it back). The paper's "PEM provides unbiased estimation" holds when the
model set contains the truth and the input is exact.

Units: SI inside (s, N.m, rad, kg.m^2, N.m.s/rad); the paper's lb.in units at the edges.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time as clock
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares

from fmus.servo_chain import GAIN_CONVENTIONS, servo_sample
from fmus.track_plant import step_rigid_track

from .results import save_figure, write_csv

LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
ENCODER_RESOLUTION = 636.62  # count/rad (SPEC section 2)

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
FRICTION_MODELS = ("coulomb", "directional")
#: "reconstructed": the torque between log samples rebuilt from the servo's law (the default);
#: "output-error": the logged torque held between samples, as the paper's fit did
METHODS = ("reconstructed", "output-error")
#: what the logger takes of the servo's torque: the sample at its instant, or the interval's mean
LOGGED_TORQUES = ("sample", "mean")

#: the paper's direct measurement (section 3): a1 = 0.0291 lb.in.s^2, a2 = 0.032 forward and
#: 0.019 backward lb.in.s/rad (started from their mean, 0.0255, for a log of both directions),
#: m_f = 0.66 lb.in (0.56 forward, 0.76 backward: asymmetry (0.76 - 0.56) / (0.76 + 0.56) = 0.15)
DIRECT_MEASUREMENT = MappingProxyType(
    {
        "inertia": 0.0291 * LB_IN,
        "damping": 0.5 * (0.032 + 0.019) * LB_IN,
        "friction": 0.66 * LB_IN,
        "asymmetry": 0.15,
    }
)
#: the paper's identified values (section 4, by PEM) and its Table II range of EI
PAPER_IDENTIFIED = MappingProxyType({"inertia": 0.028 * LB_IN, "damping": 0.0057 * LB_IN})
PAPER_EI_RANGE = (0.047, 0.196)
_LOWER = {"inertia": 1e-6, "damping": 0.0, "friction": 0.0, "asymmetry": 0.0}  # x initial
_UPPER_ASYMMETRY = 0.95  # step_rigid_track takes asymmetry in [0, 1)

MIN_SAMPLES = 100  # a log shorter than this cannot identify three parameters with any confidence
MIN_MOVING_INTERVALS = 25  # 0.1 s of motion at 250 Hz
GAP_FACTOR = 1.5  # an interval longer than this many times the median one is a gap
REST_TIME = 0.1  # s: a pause in the motion at least this long separates two moves
CRUISE_WINDOW = 0.1  # s: speed smoothing, and the settling skipped at the start of a cruise
CRUISE_TOLERANCE = 0.03  # a move cruises where its smoothed speed is within 3 % of its plateau
MIN_CRUISE_TIME = 0.2  # s


class LogError(ValueError):
    """A log that cannot identify the model, or a bad option; the message names what and where."""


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
    rows = [row for row in csv.reader(text.splitlines()) if row]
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
    for line, row in enumerate(rows[1:], start=2):
        for role, column in index.items():
            cell = row[column].strip() if column < len(row) else ""
            try:
                data[role][line - 2] = float(cell)
            except ValueError:
                raise LogError(
                    f"log {path}, line {line}, column {wanted[role]!r}: {cell!r} is not a number"
                ) from None
    torque_scale = LB_IN if torque_unit == "lb.in" else 1.0
    angle_scale = 1.0 / counts_per_rad if angle_unit == "count" else 1.0
    command = data["command"] * angle_scale if "command" in data else None
    log = Log(str(path), data["time"], data["torque"] * torque_scale, data["theta"] * angle_scale, command)
    return check_log(log, columns=wanted)


def check_log(log: Log, columns: Mapping[str, str] | None = None) -> Log:
    """Refuse a log that cannot identify the model; return it unchanged otherwise.

    Refused, each with its reason: a value that is not finite (NaN, inf), too few samples, a time
    that does not increase, a gap (an interval over 1.5 times the median one), no motion. Line
    numbers count the header as line 1, as a text editor shows the file.
    """
    columns = columns or {"time": "time", "torque": "torque", "theta": "theta", "command": "command"}
    for role in ("time", "torque", "theta", "command"):
        values = getattr(log, role)
        if values is None:
            continue
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            k = int(bad[0])
            raise LogError(
                f"log {log.name}, line {k + 2}, column {columns[role]!r}: {float(values[k])!r} is not a "
                f"finite number ({bad.size} such value(s)); every sample must have a finite time, torque "
                "and angle (and commanded angle, if logged)"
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
            f"log {log.name}, line {k + 3}: time {float(log.time[k + 1])!r} s does not increase after "
            f"{float(log.time[k])!r} s (line {k + 2}); the samples must be in time order, without repeats"
        )
    median = float(np.median(steps))
    gaps = np.flatnonzero(steps > GAP_FACTOR * median)
    if gaps.size:
        k = int(gaps[0])
        raise LogError(
            f"log {log.name}, lines {k + 2}-{k + 3}: a gap of {steps[k]:.6g} s between samples at "
            f"t = {float(log.time[k])!r} and {float(log.time[k + 1])!r} s, where the log's interval is "
            f"{median:.6g} s "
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


# --- the model and the error index ------------------------------------------------------------


def error_index(model: np.ndarray, actual: np.ndarray) -> float:
    """The paper's EI: ``sqrt(sum((model - actual)^2)) / sqrt(sum(actual^2))``.

    0 when the model output equals the actual output; 1 when the error has the actual output's
    magnitude at every point.
    """
    model, actual = np.asarray(model, dtype=float), np.asarray(actual, dtype=float)
    if model.shape != actual.shape:
        raise ValueError(f"error_index: model and actual differ in shape, {model.shape} vs {actual.shape}")
    scale = math.sqrt(float(np.sum(actual**2)))
    if scale == 0.0:
        raise ValueError("error_index: the actual output is zero everywhere: EI is not defined")
    return math.sqrt(float(np.sum((model - actual) ** 2))) / scale


def simulate_log(log: Log, parameters: Mapping[str, float]) -> np.ndarray:
    """The model's motor angle at the log's instants, driven by the log's torque held between samples.

    ``parameters`` has ``inertia``, ``damping``, ``friction`` (SI) and optionally ``asymmetry``;
    static friction = Coulomb friction = ``friction``. Starts at the log's first angle with the
    speed of its first interval.
    """
    a1, a2, mf = parameters["inertia"], parameters["damping"], parameters["friction"]
    asymmetry = parameters.get("asymmetry", 0.0)
    time, torque = log.time.tolist(), log.torque.tolist()
    theta = float(log.theta[0])
    omega = float(log.theta[1] - log.theta[0]) / (time[1] - time[0])
    out = [theta]
    for k in range(len(time) - 1):
        theta, omega = step_rigid_track(
            theta, omega, torque[k], time[k + 1] - time[k], a1, a2, mf, mf, asymmetry
        )
        out.append(theta)
    return np.array(out)


def model_speed(log: Log, parameters: Mapping[str, float]) -> np.ndarray:
    """The model's mean speed over each log interval [rad/s]."""
    return interval_speed(log.time, simulate_log(log, parameters))


def speed_error_index(log: Log, parameters: Mapping[str, float]) -> float:
    """EI of the model's speed against the log's."""
    return error_index(model_speed(log, parameters), log.speed)


def angle_error_index(log: Log, parameters: Mapping[str, float]) -> float:
    """EI on the angle itself (depends on the encoder's zero: for comparison only)."""
    return error_index(simulate_log(log, parameters), log.theta)


# --- the paper's direct measurement -----------------------------------------------------------


def direct_damping(mean_torque: float, speed: float, friction: float) -> float:
    """The paper's direct-measurement damping (section 3): ``(|M_m| - m_f) / |omega|``.

    At constant speed eq. (3) leaves ``a2 * omega = M_m - m_f * sign(omega)``; ``mean_torque`` is
    the motor torque averaged over the constant-speed phase (same sign as the speed), ``speed``
    the speed there. Any unit system: lb.in and rad/s give lb.in.s/rad.
    """
    if speed == 0.0:
        raise ValueError("direct_damping: speed = 0: a constant-speed phase is needed")
    return (abs(mean_torque) - friction) / abs(speed)


@dataclass(frozen=True)
class CruiseMeasurement:
    """The constant-speed stretch of one move: mean torque [N.m], mean speed [rad/s], intervals."""

    direction: int
    mean_torque: float
    mean_speed: float
    samples: int

    def damping(self, friction: float) -> float:
        """a2 by the paper's direct method at Coulomb friction ``friction`` [N.m.s/rad]."""
        return direct_damping(abs(self.mean_torque), abs(self.mean_speed), friction)


def cruise_measurements(log: Log) -> list[CruiseMeasurement]:
    """Mean torque and speed over the constant-speed phase of each of the log's moves.

    The paper's direct measurement (section 3, Figure 5) averages the torque over a stretch of a
    slow move at constant speed. Here: the speed averaged over CRUISE_WINDOW (which smooths the
    encoder's quantisation), the move's plateau speed (the median of that speed where it exceeds
    90 % of its peak), and the longest run of samples within 3 % of the plateau, less its first
    CRUISE_WINDOW (the servo's ringing after the acceleration). Moves whose run is shorter than
    MIN_CRUISE_TIME have no constant-speed phase and give no measurement. The speed of the run is
    its travel over its duration.
    """
    speed = log.speed
    width = max(1, round(CRUISE_WINDOW / log.interval))
    smooth = np.convolve(speed, np.ones(width) / width, mode="same")
    found = []
    for move in find_moves(log):
        window = np.arange(move.start, move.stop)
        magnitude = np.abs(smooth[window])
        plateau = float(np.median(magnitude[magnitude >= 0.9 * magnitude.max()]))
        inside = window[np.abs(magnitude - plateau) <= CRUISE_TOLERANCE * plateau]
        if inside.size == 0:
            continue
        runs = np.split(inside, np.flatnonzero(np.diff(inside) > 1) + 1)
        run = max(runs, key=len)[width:]
        if run.size * log.interval < MIN_CRUISE_TIME:
            continue
        first, last = int(run[0]), int(run[-1]) + 1
        mean_speed = (log.theta[last] - log.theta[first]) / (log.time[last] - log.time[first])
        found.append(
            CruiseMeasurement(
                move.direction, float(np.mean(log.torque[first:last])), float(mean_speed), last - first
            )
        )
    return found


# --- the logger's decimation: the servo's torque between log samples ---------------------------


#: the servo chain's parameters that the reconstruction uses (ServoChain's names, SI)
SERVO_PARAMETERS = (
    "kp", "kd", "ki", "gain_convention", "sample_time", "dac_gain", "amplifier_gain", "torque_constant",
    "encoder_resolution", "dac_bits", "integrator_limit",
)  # fmt: skip
CONSISTENCY_TOLERANCE = 0.25  # |residual| of the servo-law check above this: the sample breaks the law
TRACKER_MEMORY = 8  # log samples whose integral term predicts the next one
MAX_INCONSISTENT = 0.05  # more than this fraction of breaking moving samples: the law or the log is wrong


@dataclass(frozen=True)
class ServoLaw:
    """The servo chain that made the logged torque (SPEC section 3; defaults: the paper's track).

    The names and units are ServoChain's: gains ``kp``, ``kd`` [s], ``ki`` under
    ``gain_convention`` ("galil" or "textbook"; a Galil KD register value ``KD_reg`` is
    ``kd = KD_reg * sample_time``), the servo's ``sample_time`` [s], the DAC's volts per count,
    the amplifier [A/V], the torque constant [N.m/A], the encoder [count/rad], the DAC's bits and
    the clamp of the integral term [DAC counts].
    """

    kp: float = 320.0
    kd: float = 0.96
    ki: float = 1.5
    gain_convention: str = "galil"
    sample_time: float = 1e-3
    dac_gain: float = 0.0003
    amplifier_gain: float = 10.0 / 7.0
    torque_constant: float = 16.8 / 16.0 * LB_IN
    encoder_resolution: float = ENCODER_RESOLUTION
    dac_bits: int = 16
    integrator_limit: float = 32767.0

    @property
    def torque_per_count(self) -> float:
        """Motor torque per DAC count [N.m]."""
        return self.dac_gain * self.amplifier_gain * self.torque_constant

    def check(self) -> ServoLaw:
        """Refuse a value outside the servo chain's domain (LogError naming it); return self."""
        if self.gain_convention not in GAIN_CONVENTIONS:
            raise LogError(
                f"servo gain_convention = {self.gain_convention!r} is not known; allowed: "
                f"{', '.join(repr(c) for c in GAIN_CONVENTIONS)}"
            )
        for name in SERVO_PARAMETERS:
            value = getattr(self, name)
            if name == "gain_convention":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise LogError(f"servo {name} = {value!r} is not a finite number")
            positive = name in ("sample_time", "dac_gain", "amplifier_gain", "torque_constant",
                                "encoder_resolution")  # fmt: skip
            if positive and value <= 0:
                raise LogError(f"servo {name} = {value!r} must be > 0")
            if value < 0:
                raise LogError(f"servo {name} = {value!r} must be >= 0")
        if not isinstance(self.dac_bits, int) or not 2 <= self.dac_bits <= 32:
            raise LogError(f"servo dac_bits = {self.dac_bits!r} must be a whole number from 2 to 32")
        return self

    def sample(self, error: float, previous_error: float, integral: float) -> tuple[float, float, int]:
        """One servo sample on a following error [counts]: ``(error, integral, dac_counts)``.

        :func:`fmus.servo_chain.servo_sample`, the project's one implementation of the law, fed
        the error as a command of ``error`` counts on an encoder at count 0.
        """
        _, error, integral, dac = servo_sample(
            error, 0.0, previous_error, integral, self.sample_time, self.kp, self.kd, self.ki,
            self.gain_convention, self.integrator_limit, self.dac_bits, 1.0, 1.0,
        )  # fmt: skip
        return error, integral, dac

    def gains(self) -> tuple[float, float, float]:
        """``(P, D, I)``: DAC counts per count of error, of error change, and the integral's step.

        Read off :func:`servo_sample` (so that they are the law as it is implemented): with no
        clamp and no DAC limit, ``u = P e + D (e - e_prev) + I_prev + I e``.
        """
        big = float(2**30)
        wide = replace(self, integrator_limit=math.inf, dac_bits=60)
        _, step, steady = wide.sample(big, big, 0.0)
        _, _, kick = wide.sample(big, 0.0, 0.0)
        integral = step / big
        proportional = steady / big - integral
        return proportional, kick / big - proportional - integral, integral


def parse_servo(items: Sequence[str], encoder_resolution: float = ENCODER_RESOLUTION) -> ServoLaw:
    """``["kd=1.92", "gain_convention=textbook"]`` (the CLI's ``--servo``) over the paper's servo.

    The encoder's counts per radian are the log's (``--counts-per-rad``), not a ``--servo`` item.
    """
    values = {"encoder_resolution": encoder_resolution}
    names = tuple(n for n in SERVO_PARAMETERS if n != "encoder_resolution")
    for item in items:
        key, equals, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not equals or key not in names:
            raise LogError(
                f"--servo {item!r}: expected NAME=VALUE with NAME one of {', '.join(names)} "
                "(ServoChain's parameters, SI), e.g. kd=1.92"
            )
        if key == "gain_convention":
            values[key] = text
            continue
        try:
            values[key] = int(text) if key == "dac_bits" else float(text)
        except ValueError:
            kind = "a whole number" if key == "dac_bits" else "a number"
            raise LogError(f"--servo {item!r}: {text!r} is not {kind}") from None
    return ServoLaw(**values).check()


@dataclass(frozen=True)
class Reconstruction:
    """The torque over each log interval as the servo put it out, from one logged sample of it.

    ``torque`` [N.m]: at sample ``k``, the mean of the servo's DAC torque over ``[t_k, t_(k+1))``
    (the last sample keeps its logged value: no interval follows it); ``decimation``: servo
    samples per log sample; ``steps``: the encoder's one-sample step ``y(t_k) - y(t_k - T)``
    [counts] recovered at each log instant; ``residual``: the servo-law check at each sample, in
    units of one count of derivative torque (the noise alone gives a few hundredths);
    ``inconsistent``: the fraction of the moving samples whose residual exceeds
    :data:`CONSISTENCY_TOLERANCE`.
    """

    torque: np.ndarray
    decimation: int
    steps: np.ndarray
    residual: np.ndarray
    inconsistent: float
    samples: np.ndarray  # (intervals, decimation): the servo's torque at each of its samples [N.m]


def decimation_of(log: Log, servo: ServoLaw) -> int:
    """Servo samples per log sample; LogError if the log is not on the servo's sample grid."""
    ratio = log.interval / servo.sample_time
    n = round(ratio)
    steps = np.diff(log.time) / servo.sample_time
    off = np.flatnonzero(np.abs(steps - n) > 1e-6 * max(n, 1))
    if n < 1 or off.size:
        k = int(off[0]) if off.size else 0
        raise LogError(
            f"log {log.name}, line {k + 3}: the interval {float(np.diff(log.time)[k]):.6g} s is not "
            f"{max(n, 1)} servo samples of {servo.sample_time:g} s (--servo sample_time); the reconstructed "
            "method needs a log taken every n servo samples, on the servo's clock; use --method "
            "output-error for this log"
        )
    return n


def reconstruct_torque(
    log: Log, servo: ServoLaw = ServoLaw(), logged_torque: str = "sample"
) -> Reconstruction:
    """The torque over each log interval, from the logged sample and the servo's law.

    ``logged_torque``: "sample" (the logger takes the servo's torque at its instant, one servo
    sample in n: the paper's 250 Hz logger, a controller's data record) or "mean" (it logs the
    mean over its interval: nothing to reconstruct). A log at the servo rate (n = 1) is returned
    as it is. For n > 1 the log must have the commanded angle; the method is in the module
    docstring ("The logger's decimation").
    """
    if logged_torque not in LOGGED_TORQUES:
        raise LogError(f"logged torque {logged_torque!r} is not known; allowed: {', '.join(LOGGED_TORQUES)}")
    servo.check()
    n = 1 if logged_torque == "mean" else decimation_of(log, servo)
    count = len(log.time)
    if n == 1:
        return Reconstruction(
            log.torque.copy(), n, np.zeros(count), np.zeros(count), 0.0, log.torque[:-1, None].copy()
        )
    if log.command is None:
        raise LogError(
            f"log {log.name} has no commanded angle (column 'command', or --command-column): the "
            f"reconstructed method needs it to recover the {n - 1} servo sample(s) that the logger skips "
            "in each interval (a Galil data record logs it as the reference position, _RP); log it, or "
            "use --method output-error (biased on such a log: docs/identification.md)"
        )
    res = servo.encoder_resolution
    y = log.theta * res
    off = np.flatnonzero(np.abs(y - np.round(y)) > 1e-6)
    if off.size:
        k = int(off[0])
        raise LogError(
            f"log {log.name}, line {k + 2}: the angle {float(log.theta[k])!r} rad is {y[k]:.4f} encoder "
            f"counts at {res:g} count/rad, not a whole count; the reconstructed method needs the encoder's "
            "counts (--counts-per-rad)"
        )
    y = np.round(y)
    p_gain, d_gain, i_gain = servo.gains()
    u = log.torque / servo.torque_per_count  # DAC counts
    r_log = log.command * res
    grid = np.arange(n * (count - 1) + 1)
    r = CubicSpline(grid[::n], r_log)(np.arange(-1, n * (count - 1) + 1))  # r[j + 1]: the servo sample j
    r[1::n] = r_log
    e = r_log - y
    # the tracker: I_k = u_k - P e_k - D (e_k - e_(k-1)) is the slowly varying integral term, and
    # e_(k-1) = e_k - (r_k - r_(k-1)) + dy_k with dy_k the whole counts of the encoder's last step
    w = u - p_gain * e - d_gain * (r[1::n] - r[0:-1:n])  # = I_k - D dy_k
    step = np.diff(y, prepend=y[0])
    speed = np.empty(count)  # counts per servo sample around each log instant
    speed[1:-1] = (y[2:] - y[:-2]) / (2 * n)
    speed[0], speed[-1] = step[1] / n, step[-1] / n
    limit = 2 ** (servo.dac_bits - 1) - 1
    dy, integral, residual = np.empty(count), np.empty(count), np.zeros(count)
    dy[0] = round(speed[0])
    integral[0] = w[0] + d_gain * dy[0]
    # the integral less its increments, constant while the law holds: its mean over the last
    # TRACKER_MEMORY samples that kept the law predicts the next one (less noisy than one sample)
    accrued = np.concatenate([[0.0], np.cumsum(i_gain * n * 0.5 * (e[1:] + e[:-1]))])
    recent = [integral[0]]
    broken = 0
    for k in range(1, count):
        predicted = sum(recent) / len(recent) + accrued[k]
        if abs(u[k]) >= limit:  # a clipped DAC breaks the law: keep the integral, take the speed
            dy[k], integral[k], residual[k] = round(speed[k]), predicted, math.inf
            continue
        dy[k] = round((predicted - w[k]) / d_gain)
        integral[k] = w[k] + d_gain * dy[k]
        residual[k] = (integral[k] - predicted) / d_gain
        broken = broken + 1 if abs(residual[k]) > CONSISTENCY_TOLERANCE else 0
        if broken == 1:
            continue  # one sample off the law (an outlier, a PID restart's kick): not remembered
        if broken > 1:  # the integral has jumped (a PID restart): start again from here
            recent = []
        recent = [*recent[-(TRACKER_MEMORY - 1) :], integral[k] - accrued[k]]
    # between samples that break the law (a servo reset, a clipped DAC, a noise outlier) the whole
    # counts can be off by a constant: the recovered steps must follow the encoder's speed
    breaks = np.flatnonzero(np.abs(residual) > CONSISTENCY_TOLERANCE)
    edges = np.concatenate([[0], breaks, [count]])
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b > a:
            offset = float(np.round(np.median(dy[a:b] - speed[a:b])))
            dy[a:b] -= offset
            integral[a:b] -= d_gain * offset
    before = y - dy  # the count one servo sample before each log instant
    # the counts in between: the cubic through the four known counts around the interval
    nodes = np.array([-1.0, 0.0, n - 1.0, float(n)])
    weights = [
        [
            float(np.prod([(i - nodes[m]) / (nodes[j] - nodes[m]) for m in range(4) if m != j]))
            for j in range(4)
        ]
        for i in range(1, n - 1)
    ]
    samples = np.empty((count - 1, n))
    samples[:, 0] = u[:-1]
    for k in range(count - 1):
        known = (before[k], y[k], before[k + 1], y[k + 1])
        counts = [sum(c * v for c, v in zip(row, known, strict=True)) for row in weights] + [before[k + 1]]
        error, integ = e[k], integral[k]
        for i, y_i in enumerate(counts, start=1):
            error, integ, samples[k, i] = servo.sample(r[n * k + i + 1] - y_i, error, integ)
    samples *= servo.torque_per_count
    torque = np.append(samples.mean(axis=1), log.torque[-1])
    moving = np.abs(step) > 0
    inconsistent = float(np.mean(np.abs(residual[moving]) > CONSISTENCY_TOLERANCE)) if moving.any() else 0.0
    return Reconstruction(torque, n, dy, residual, inconsistent, samples)


# --- the uncertainty: a noise model of the output-error residual -------------------------------


def _kernel(log: Log, parameters: Mapping[str, float]) -> tuple[np.ndarray, ...]:
    """The model's speed response to a torque error over one interval (linearised while moving).

    For interval ``k`` of length ``h``, ``tau = a1 / a2``: ``phi = exp(-h / tau)`` (the speed's
    decay), ``b = (1 - phi) / a2`` (the speed at its end per N.m over it), ``c1 = tau (1 - phi) / h``
    (the mean over it of a speed decaying from 1) and ``c0 = (1 - c1) / a2`` (its mean speed per
    N.m over it, from 0); a2 = 0 is the limit h/a1, 1, h/a1, h/(2 a1). ``moving``: the model moves
    over the interval (a track at rest absorbs a torque error: the response restarts from 0).
    """
    a1, a2 = parameters["inertia"], parameters["damping"]
    h = np.diff(log.time)
    x = h * a2 / a1
    small = x < 1e-4
    one_minus_phi = -np.expm1(-x)
    with np.errstate(divide="ignore", invalid="ignore"):
        c1 = np.where(small, 1.0 - x / 2 + x**2 / 6, one_minus_phi / np.where(small, 1.0, x))
        b = np.where(small, h / a1 * (1.0 - x / 2 + x**2 / 6), one_minus_phi / np.where(a2 > 0, a2, 1.0))
        c0 = np.where(small, h / a1 * (0.5 - x / 6 + x**2 / 24), (1.0 - c1) / np.where(a2 > 0, a2, 1.0))
    phi = 1.0 - one_minus_phi
    moving = np.diff(simulate_log(log, parameters)) != 0
    return phi, b, c1, c0, moving


def _response_transposed(x: np.ndarray, kernel) -> np.ndarray:
    """``G' x``, ``G[k, m]`` the model's interval-``k`` speed error per N.m of torque error over ``m``."""
    phi, b, c1, c0, moving = kernel
    out, tail = np.zeros(len(x)), 0.0
    for m in range(len(x) - 1, -1, -1):
        if not moving[m]:
            tail = 0.0
            continue
        out[m] = c0[m] * x[m] + b[m] * tail
        tail = c1[m] * x[m] + phi[m] * tail
    return out


def _response_traces(kernel) -> tuple[float, float]:
    """``trace(G G')`` and (to leading order) ``trace(dG dG')``, ``dG`` the first difference over k."""
    phi, b, c1, c0, moving = kernel
    total, tail = 0.0, 0.0
    for m in range(len(phi) - 1, -1, -1):
        if not moving[m]:
            tail = 0.0
            continue
        total += c0[m] ** 2 + b[m] ** 2 * tail
        tail = c1[m] ** 2 + phi[m] ** 2 * tail
    following = np.append(c1[1:] * moving[1:], 0.0)
    differenced = float(np.sum(moving * (c0**2 + (b * following - c0) ** 2)))
    return total, differenced


@dataclass(frozen=True)
class NoiseModel:
    """The residual's noise model: torque error ``input_noise`` [N.m] per interval, white, and the
    angle's quantisation ``angle_noise`` [rad], white while the track moves (its speed error is the
    first difference; where the logged angle stays, it does not change)."""

    input_noise: float
    angle_noise: float
    covariance: np.ndarray  # of the free parameters (SI), in the order of ``Fit.free``


def noise_model_covariance(
    logs: Sequence[Log], parameters: Mapping[str, float], jacobian: np.ndarray, residual: np.ndarray
) -> NoiseModel:
    """The estimates' covariance under the residual's noise model (the module docstring, "Uncertainty").

    ``jacobian`` (d residual / d parameter, SI) and ``residual`` (model speed - measured speed)
    at the estimate, the logs' intervals concatenated. The two variances come from the residual
    itself (two quadratic forms: its sum of squares and that of its first differences, the
    estimate's projection accounted for); the covariance is the sandwich
    ``A J' (s_u^2 G G' + s_q^2 V) J A``, ``A = (J' J)^-1``.
    """
    n_free = jacobian.shape[1]
    inverse = np.linalg.pinv(jacobian.T @ jacobian)
    projected_input = np.zeros((n_free, n_free))  # J' G G' J
    projected_angle = np.zeros((n_free, n_free))  # J' V J
    traces = np.zeros((2, 2))  # [sum of squares, of differences] x [input, angle]
    observed = np.zeros(2)
    start = 0
    for log in logs:
        stop = start + len(log.time) - 1
        jac, res = jacobian[start:stop], residual[start:stop]
        kernel = _kernel(log, parameters)
        response = np.array([_response_transposed(jac[:, i], kernel) for i in range(n_free)])
        projected_input += response @ response.T
        # the angle error of a track at rest does not change: no speed error where the angle stays
        g = (np.diff(log.theta) != 0) / np.diff(log.time)
        spread = np.zeros((len(g) + 1, n_free))  # D' J, D the angle-to-speed difference operator
        spread[1:] += jac * g[:, None]
        spread[:-1] -= jac * g[:, None]
        projected_angle += spread.T @ spread
        input_trace, input_differenced = _response_traces(kernel)
        traces[0, 0] += input_trace
        traces[0, 1] += float(np.sum(2.0 * g**2))
        traces[1, 0] += input_differenced
        traces[1, 1] += float(np.sum(g[1:] ** 2 + (g[1:] + g[:-1]) ** 2 + g[:-1] ** 2))
        observed += (float(res @ res), float(np.sum(np.diff(res) ** 2)))
        start = stop
    traces[0, 0] -= float(np.trace(inverse @ projected_input))
    traces[0, 1] -= float(np.trace(inverse @ projected_angle))
    try:
        variances = np.linalg.solve(traces, observed)
    except np.linalg.LinAlgError:
        variances = np.zeros(2)
    s_u2, s_q2 = (max(float(v), 0.0) for v in variances)
    covariance = inverse @ (s_u2 * projected_input + s_q2 * projected_angle) @ inverse
    return NoiseModel(math.sqrt(s_u2), math.sqrt(s_q2), covariance)


# --- the estimator ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Fit:
    """An identification: parameters (SI), their uncertainties, the EI on each log.

    ``method``: "reconstructed" or "output-error" (:data:`METHODS`); ``inputs``: the logs as the
    model saw them (for "reconstructed", the torque over each interval rebuilt from the servo's
    law; ``reconstructions`` holds how), each with its own name. ``standard_error``: from the
    residual's noise model (``noise``; the module docstring, "Uncertainty");
    ``white_standard_error``: the textbook one, which takes the residual as white (it is not: for
    comparison only); ``jackknife_error``: over the identification logs' moves (``None`` with
    fewer than 3 moves). ``free`` names the estimated parameters, ``fixed`` those the caller held
    (for the Coulomb model the asymmetry is held at 0 as well). ``correlation`` is the estimates'
    correlation matrix (noise model), in the order of ``free``.
    """

    parameters: Mapping[str, float]
    initial: Mapping[str, float]
    free: tuple[str, ...]
    fixed: Mapping[str, float]
    standard_error: Mapping[str, float]
    white_standard_error: Mapping[str, float]
    jackknife_error: Mapping[str, float] | None
    correlation: np.ndarray
    noise: NoiseModel
    ei: Mapping[str, float]  # log name -> EI (speed) on the identification logs
    ei_angle: Mapping[str, float]
    evaluations: int
    elapsed: float  # s, the estimate with its uncertainties (and the reconstruction)
    moves: int
    message: str
    method: str = "reconstructed"
    logged_torque: str = "sample"
    servo: ServoLaw = ServoLaw()
    inputs: tuple[Log, ...] = ()
    reconstructions: tuple[Reconstruction, ...] | None = None


def _parameter_names(friction: str) -> tuple[str, ...]:
    if friction not in FRICTION_MODELS:
        raise LogError(f"friction model {friction!r} is not known; allowed: {', '.join(FRICTION_MODELS)}")
    return ("inertia", "damping", "friction") + (("asymmetry",) if friction == "directional" else ())


def check_values(values: Mapping[str, float], what: str) -> None:
    """Refuse unknown names and values outside the model's domain (a1 > 0, a2 >= 0, m_f >= 0)."""
    for name, value in values.items():
        if name not in QUANTITIES:
            known = ", ".join(f"{q[3]} ({n})" for n, q in QUANTITIES.items())
            raise LogError(f"{what}: {name!r} is not a parameter; known: {known}")
        symbol = QUANTITIES[name][3]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise LogError(f"{what}: {symbol} = {value!r} is not a finite number")
        if name == "inertia" and value <= 0:
            raise LogError(f"{what}: {symbol} = {value!r} must be > 0")
        if name == "asymmetry" and not 0 <= value < _UPPER_ASYMMETRY:
            raise LogError(f"{what}: {symbol} = {value!r} must be in [0, {_UPPER_ASYMMETRY})")
        if value < 0:
            raise LogError(f"{what}: {symbol} = {value!r} must be >= 0")


def model_input(
    log: Log, method: str = "reconstructed", servo: ServoLaw = ServoLaw(), logged_torque: str = "sample"
) -> tuple[Log, Reconstruction | None]:
    """The log as the model is driven by it: the torque reconstructed over each interval, or as logged."""
    if method not in METHODS:
        raise LogError(f"method {method!r} is not known; allowed: {', '.join(METHODS)}")
    if method == "output-error":
        return log, None
    rebuilt = reconstruct_torque(log, servo, logged_torque)
    if rebuilt.inconsistent > MAX_INCONSISTENT:
        gains = f"kp {servo.kp:g}, kd {servo.kd:g} s, ki {servo.ki:g} ({servo.gain_convention})"
        raise LogError(
            f"log {log.name}: the logged torque does not follow the servo's law at "
            f"{100 * rebuilt.inconsistent:.1f} % of the moving samples (allowed: up to "
            f"{100 * MAX_INCONSISTENT:g} %) with {gains}, T = {servo.sample_time:g} s, "
            f"{servo.torque_per_count:.6g} N.m per DAC count; check --servo (a Galil KD register value "
            "KD_reg is kd = KD_reg * T) and the torque's unit and calibration, or the torque noise is too "
            "high to recover the servo's samples; --method output-error does not need the law"
        )
    return replace(log, torque=rebuilt.torque), rebuilt


def identify(
    logs: Sequence[Log],
    initial: Mapping[str, float] | None = None,
    friction: str = "coulomb",
    fixed: Mapping[str, float] | None = None,
    jackknife: bool = True,
    method: str = "reconstructed",
    servo: ServoLaw | None = None,
    logged_torque: str = "sample",
) -> Fit:
    """Estimate a1, a2, m_f (and the friction asymmetry) from one or more logs by output error.

    Parameters
    ----------
    logs
        Checked logs (:func:`read_log`), fitted together, each simulated from its own start.
    initial
        Start values (SI) over :data:`DIRECT_MEASUREMENT`, the paper's direct measurement.
    friction
        "coulomb" (the paper's eq. 3: one m_f) or "directional" (m_f and an asymmetry).
    fixed
        Parameters held at a value (SI) instead of estimated, e.g. ``{"friction": 0.0}`` for a
        model without friction.
    jackknife
        Also refit with each move left out, for the between-move uncertainty.
    method
        "reconstructed" (the default): the model is driven by the torque over each log interval
        rebuilt from the logged sample and the servo's law (:func:`reconstruct_torque`), which
        removes the bias of a logger that takes one servo sample in n; "output-error": driven by
        the logged torque as it is (the paper's way, for comparison).
    servo
        The servo chain that made the torque (default: the paper's, :class:`ServoLaw`).
    logged_torque
        "sample" (the logger takes the torque at its instant) or "mean" (over its interval).

    Returns
    -------
    Fit
    """
    if method not in METHODS:
        raise LogError(f"method {method!r} is not known; allowed: {', '.join(METHODS)}")
    if logged_torque not in LOGGED_TORQUES:
        raise LogError(f"logged torque {logged_torque!r} is not known; allowed: {', '.join(LOGGED_TORQUES)}")
    servo = (servo or ServoLaw()).check()
    names = _parameter_names(friction)
    initial = dict(DIRECT_MEASUREMENT, **(initial or {}))
    held = dict(fixed or {})
    check_values(initial, "initial value")
    check_values(held, "fixed value")
    fixed = dict(held)
    if friction == "coulomb":
        fixed.setdefault("asymmetry", 0.0)
    free = tuple(n for n in names if n not in fixed)
    if not free:
        raise LogError("every parameter is fixed: nothing to identify")
    if not logs:
        raise LogError("no log to identify from")
    started = clock.perf_counter()
    prepared = [model_input(log, method, servo, logged_torque) for log in logs]
    inputs = tuple(log for log, _ in prepared)
    reconstructions = tuple(r for _, r in prepared) if method == "reconstructed" else None
    # scaled unknowns x = p / scale, all of order 1 at the start
    scale = np.array([initial[n] if initial[n] > 0 else DIRECT_MEASUREMENT[n] for n in free])
    x0 = np.array([initial[n] for n in free]) / scale
    lower = np.array([_LOWER[n] for n in free])
    upper = np.array(
        [_UPPER_ASYMMETRY / s if n == "asymmetry" else np.inf for n, s in zip(free, scale, strict=True)]
    )
    x0 = np.clip(x0, lower, np.where(np.isfinite(upper), upper * 0.999, np.inf))
    measured = [log.speed for log in inputs]
    moves = [(i, m) for i, log in enumerate(inputs) for m in find_moves(log)]
    evaluations = 0

    def parameters_of(x):
        return dict(initial, **fixed, **{n: float(v) for n, v in zip(free, x * scale, strict=True)})

    def residuals(x, weights=None):
        nonlocal evaluations
        evaluations += 1
        p = parameters_of(x)
        parts = [model_speed(log, p) - speed for log, speed in zip(inputs, measured, strict=True)]
        if weights is not None:
            parts = [r * w for r, w in zip(parts, weights, strict=True)]
        return np.concatenate(parts)

    solution = least_squares(residuals, x0, bounds=(lower, upper), method="trf", x_scale=1.0)
    estimate = parameters_of(solution.x)
    n_residuals, n_free = solution.fun.size, len(free)
    jacobian = solution.jac / scale  # d residual / d parameter (SI)
    variance = float(np.sum(solution.fun**2)) / max(1, n_residuals - n_free)
    try:
        white = np.sqrt(np.abs(np.diag(np.linalg.inv(jacobian.T @ jacobian) * variance)))
    except np.linalg.LinAlgError:
        white = np.full(n_free, np.nan)
    noise = noise_model_covariance(inputs, estimate, jacobian, solution.fun)
    sigma = np.sqrt(np.abs(np.diag(noise.covariance)))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = noise.covariance / np.outer(sigma, sigma)
    jack = None
    if jackknife and len(moves) >= 3:
        replicates = []
        for i, move in moves:
            weights = [np.ones(len(s)) for s in measured]
            weights[i][move.start : move.stop] = 0.0
            refit = least_squares(residuals, solution.x, bounds=(lower, upper), method="trf", args=(weights,))
            replicates.append(refit.x * scale)
        replicates = np.array(replicates)
        n = len(replicates)
        spread = np.sqrt((n - 1) / n * np.sum((replicates - replicates.mean(axis=0)) ** 2, axis=0))
        jack = MappingProxyType({name: float(s) for name, s in zip(free, spread, strict=True)})
    elapsed = clock.perf_counter() - started
    return Fit(
        parameters=MappingProxyType(estimate),
        initial=MappingProxyType(dict(initial, **fixed)),
        free=free,
        fixed=MappingProxyType(held),
        standard_error=MappingProxyType({name: float(s) for name, s in zip(free, sigma, strict=True)}),
        white_standard_error=MappingProxyType({name: float(s) for name, s in zip(free, white, strict=True)}),
        jackknife_error=jack,
        correlation=correlation,
        noise=noise,
        ei=MappingProxyType({log.name: speed_error_index(log, estimate) for log in inputs}),
        ei_angle=MappingProxyType({log.name: angle_error_index(log, estimate) for log in inputs}),
        evaluations=evaluations,
        elapsed=elapsed,
        moves=len(moves),
        message=solution.message,
        method=method,
        logged_torque=logged_torque,
        servo=servo,
        inputs=inputs,
        reconstructions=reconstructions,
    )


# --- the figure -------------------------------------------------------------------------------


def plot_fit(fit: Fit, logs: Sequence[tuple[str, Log]], path: str | Path) -> Path:
    """Model speed against measured speed, the error and the torque, one row per log; saved atomically.

    ``logs`` holds ``(role, log)``, the role ("identification" or "validation") for the titles, each
    log as the model saw it (``fit.inputs``, :func:`model_input`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(
        len(logs),
        3,
        figsize=(15, 3.2 * len(logs)),
        squeeze=False,
        constrained_layout=True,
        gridspec_kw={"width_ratios": (2.2, 1.4, 1.4)},
    )
    p = fit.parameters
    source = (
        "Model input: the servo's torque, interval means"
        if fit.method == "reconstructed"
        else "Logged motor torque (model input)"
    )
    for (role, log), (ax_speed, ax_error, ax_torque) in zip(logs, axes, strict=True):
        mid = 0.5 * (log.time[1:] + log.time[:-1])
        model = model_speed(log, p)
        ei = error_index(model, log.speed)
        name = Path(log.name).name
        ax_speed.plot(mid, log.speed, color="k", lw=1.4, label="measured (encoder)")
        ax_speed.plot(mid, model, color="tab:red", lw=1.0, ls="--", label="model, eq. (3)")
        ax_speed.set(xlabel="time [s]", ylabel="motor speed [rad/s]", title=f"{role}: {name}, EI = {ei:.3f}")
        ax_error.plot(mid, model - log.speed, color="tab:red", lw=0.8)
        ax_error.set(xlabel="time [s]", ylabel="model - measured [rad/s]", title="Speed error")
        ax_torque.plot(log.time, log.torque, color="tab:blue", lw=0.6)
        ax_torque.set(xlabel="time [s]", ylabel="motor torque [N.m]", title=source)
        for axis in (ax_speed, ax_error, ax_torque):
            axis.grid(True, alpha=0.3)
        ax_speed.legend(fontsize=8, loc="upper right")
    summary = ", ".join(_in_paper_units(n, p[n]) for n in p if n in fit.free or n in fit.fixed)
    low, high = PAPER_EI_RANGE
    figure.suptitle(
        f"Output-error fit of eq. (3), --method {fit.method}: {summary}   "
        f"(paper, Table II: EI {low} to {high})"
    )
    saved = save_figure(figure, path)
    plt.close(figure)
    return saved


# --- the command line -------------------------------------------------------------------------

PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def parse_assignments(text: str, option: str, torque_unit: str) -> dict[str, float]:
    """``"a1=0.0291,a2=0.0255"`` -> SI values by name; the values are in ``torque_unit``'s system."""
    values = {}
    scale_index = 2 if torque_unit == "lb.in" else None
    for item in (part.strip() for part in text.split(",")):
        key, equals, number = item.partition("=")
        key = key.strip()
        name = SYMBOLS.get(key, key)
        if not equals or name not in QUANTITIES:
            known = ", ".join(q[3] for q in QUANTITIES.values())
            raise LogError(f"{option} {item!r}: expected NAME=VALUE with NAME one of {known}, e.g. a1=0.0291")
        try:
            value = float(number)
        except ValueError:
            raise LogError(f"{option} {item!r}: {number.strip()!r} is not a number") from None
        factor = QUANTITIES[name][scale_index] if scale_index is not None else 1.0
        values[name] = value * factor
    check_values(values, option)
    return values


def _in_paper_units(name: str, value: float) -> str:
    _, paper, factor, symbol = QUANTITIES[name]
    return f"{symbol} = {value / factor:.4g}" + ("" if paper == "1" else f" {paper}")


def _percent(error: float | None, value: float) -> str:
    if error is None or not math.isfinite(error):
        return "n/a"
    return f"+-{100.0 * error / abs(value):.2g} %" if value else f"+-{error:.3g}"


def _describe_log(log: Log) -> str:
    moves = find_moves(log)
    forward = sum(1 for m in moves if m.direction > 0)
    return (
        f"{log.name}: {len(log.time)} samples at {1.0 / log.interval:.4g} Hz over "
        f"{log.time[-1] - log.time[0]:.3f} s, {len(moves)} moves ({forward} forward, "
        f"{len(moves) - forward} backward)"
    )


def report(fit: Fit, logs: Sequence[Log], validations: Sequence[Log], friction: str) -> dict:
    """Everything the command shows, as plain data (SI values, with the paper's units beside)."""
    estimate = {}
    for name, value in fit.parameters.items():
        if name not in fit.free and name not in fit.fixed:
            continue
        si, paper, factor, symbol = QUANTITIES[name]
        jack = fit.jackknife_error.get(name) if fit.jackknife_error else None
        estimate[symbol] = {
            "name": name,
            "value": value,
            "unit": si,
            "paper_value": value / factor,
            "paper_unit": paper,
            "estimated": name in fit.free,
            "standard_error": fit.standard_error.get(name),
            "white_standard_error": fit.white_standard_error.get(name),
            "jackknife_error": jack,
            "initial": fit.initial[name],
        }
    cruise = []
    friction_used = fit.parameters["friction"]
    for log in logs:
        for c in cruise_measurements(log):
            cruise.append(
                {
                    "log": log.name,
                    "direction": "forward" if c.direction > 0 else "backward",
                    "mean_torque": c.mean_torque,
                    "mean_speed": c.mean_speed,
                    "samples": c.samples,
                    "interval": log.interval,
                    "damping_at_initial_friction": c.damping(fit.initial["friction"]),
                    "damping_at_identified_friction": c.damping(friction_used),
                    "damping_per_friction": -1.0 / abs(c.mean_speed),
                }
            )
    slope = None
    if "damping" in fit.free and "friction" in fit.free:
        i, j = fit.free.index("damping"), fit.free.index("friction")
        slope = float(fit.correlation[i, j] * fit.standard_error["damping"] / fit.standard_error["friction"])
    torque = (
        "the torque over each interval reconstructed from the logged sample and the servo's law"
        if fit.method == "reconstructed"
        else "the logged torque held between samples"
    )
    rebuilt = [
        {"log": log.name, "decimation": r.decimation, "inconsistent": r.inconsistent}
        for log, r in zip(logs, fit.reconstructions or (), strict=False)
    ]
    validation_inputs = [model_input(log, fit.method, fit.servo, fit.logged_torque)[0] for log in validations]
    return {
        "model": f"eq. (3) with {friction} friction, output error on the motor speed, driven by {torque}",
        "method": fit.method,
        "logged_torque": fit.logged_torque,
        "servo": {name: getattr(fit.servo, name) for name in SERVO_PARAMETERS},
        "reconstruction": rebuilt,
        "noise_model": {
            "input_noise": fit.noise.input_noise,
            "angle_noise": fit.noise.angle_noise,
            "angle_noise_counts": fit.noise.angle_noise * fit.servo.encoder_resolution,
        },
        "logs": [_describe_log(log) for log in logs],
        "validation_logs": [_describe_log(log) for log in validations],
        "estimate": estimate,
        "correlation": {
            f"{QUANTITIES[a][3]}-{QUANTITIES[b][3]}": float(fit.correlation[i, j])
            for i, a in enumerate(fit.free)
            for j, b in enumerate(fit.free)
            if i < j
        },
        "ei": dict(fit.ei),
        "ei_validation": {log.name: speed_error_index(log, fit.parameters) for log in validation_inputs},
        "ei_angle": dict(fit.ei_angle),
        "paper_ei_range": list(PAPER_EI_RANGE),
        "paper_identified": {QUANTITIES[n][3]: v / LB_IN for n, v in PAPER_IDENTIFIED.items()},
        "direct_measurement": cruise,
        "damping_per_friction_in_fit": slope,
        "moves": fit.moves,
        "evaluations": fit.evaluations,
        "elapsed_s": fit.elapsed,
        "optimizer": fit.message,
    }


def _print_report(data: dict) -> None:
    print(f"robotrack identify: {data['model']}")
    for line in data["logs"]:
        print(f"  identification log {line}")
    for line in data["validation_logs"]:
        print(f"  validation log {line}")
    servo = data["servo"]
    for r in data["reconstruction"]:
        if r["decimation"] == 1:
            print(f"  {r['log']}: the torque needs no reconstruction (logged at the servo rate or averaged)")
            continue
        print(
            f"  {r['log']}: the torque reconstructed for the {r['decimation'] - 1} of {r['decimation']} "
            f"servo samples the logger skips (servo {servo['gain_convention']} kp {servo['kp']:g}, kd "
            f"{servo['kd']:g} s, ki {servo['ki']:g}, T {servo['sample_time']:g} s); "
            f"{100 * r['inconsistent']:.2g} % of the moving samples break the servo's law"
        )
    jack = f"jackknife ({data['moves']} moves)"
    print(
        f"\n{'estimate':>18s}{'paper units':>23s}{'std. error':>24s} {'white-residual':>15s} {jack:>20s}"
        "  start"
    )
    for symbol, e in data["estimate"].items():
        unit, paper = (u if u != "1" else "" for u in (e["unit"], e["paper_unit"]))
        start = e["initial"] / QUANTITIES[e["name"]][2]
        value, standard, jackknife = e["value"], e["standard_error"], e["jackknife_error"]
        if e["estimated"]:
            white = _percent(e["white_standard_error"], value)
            errors = f"{_percent(standard, value):>10s} {white:>15s} {_percent(jackknife, value):>20s}"
        else:
            errors = f"{'(held)':>10s} {'':>15s} {'':>20s}"
        print(
            f"  {symbol:4s}{value:>12.5e} {unit:11s}{e['paper_value']:>11.5g} {paper:13s}{errors}"
            f"  {start:.4g}"
        )
    if data["correlation"]:
        pairs = ", ".join(f"{pair} {value:+.2f}" for pair, value in data["correlation"].items())
        print(f"  correlation of the estimates: {pairs}")
    noise = data["noise_model"]
    print(
        f"  std. error from the residual's noise model: torque error {noise['input_noise']:.3g} N.m per "
        f"interval, angle {noise['angle_noise_counts']:.3g} count; the white-residual one, for comparison, "
        "understates it"
    )
    a1, a2 = data["paper_identified"]["a1"], data["paper_identified"]["a2"]
    print(f"  paper (PEM, one 17.5 in backward move): a1 = {a1:g} lb.in.s^2, a2 = {a2:g} lb.in.s/rad")
    low, high = data["paper_ei_range"]
    print(f"\nerror index EI on the motor speed (paper, Table II: {low} to {high})")
    for name, value in data["ei"].items():
        angle = data["ei_angle"][name]
        print(
            f"  {value:.4f}  {name} (identification; EI of the angle, which depends on its zero: {angle:.3g})"
        )
    for name, value in data["ei_validation"].items():
        print(f"  {value:.4f}  {name} (validation)")
    if data["direct_measurement"]:
        m_f = data["estimate"]["m_f"]
        initial, fitted = m_f["initial"] / LB_IN, m_f["paper_value"]
        print("\ndirect measurement (paper, section 3: a2 = (mean torque - m_f) / speed, at constant speed)")
        a2_at = "a2 at m_f"
        print(f"  {'':9s}{'speed':>8s}{'stretch':>9s}{'torque':>9s}{a2_at:>11s}{a2_at:>11s}  d a2 / d m_f")
        print(f"  {'':9s}{'[rad/s]':>8s}{'[s]':>9s}{'[lb.in]':>9s}{initial:>11.4g}{fitted:>11.4g}  [s/rad]")
        for c in data["direct_measurement"]:
            speed, stretch, torque = abs(c["mean_speed"]), c["samples"] * c["interval"], abs(c["mean_torque"])
            a2_initial = c["damping_at_initial_friction"] / LB_IN
            a2_fitted = c["damping_at_identified_friction"] / LB_IN
            print(
                f"  {c['direction']:9s}{speed:8.2f}{stretch:9.2f}{torque / LB_IN:9.4f}{a2_initial:11.5f}"
                f"{a2_fitted:11.5f}  {c['damping_per_friction']:.4f}"
            )
        speed = 5000 / ENCODER_RESOLUTION
        at_066, at_0855 = direct_damping(0.901, speed, 0.66), direct_damping(0.901, speed, 0.855)
        print(
            f"  the paper's numbers: (0.901 - 0.66) lb.in / {speed:.3f} rad/s = {at_066:.4f} (paper: 0.032); "
            f"with 0.855 lb.in (12.2 in, backward) {at_0855:.5f} (paper: ~0.0058)"
        )
    slope = data["damping_per_friction_in_fit"]
    if slope is not None:
        print(
            f"  in the fit, a2 trades against m_f at d a2 / d m_f = {slope:.4f} s/rad (a1 re-fitted); "
            "--fix m_f=VALUE holds m_f to show it"
        )
    print(
        f"\nidentification: {data['elapsed_s']:.2f} s, {data['evaluations']} simulations of the log"
        f" (scipy least_squares, trf: {data['optimizer']})"
    )


def _command_identify(args) -> int:
    try:
        initial = parse_assignments(args.initial, "--initial", args.torque_unit) if args.initial else {}
        fixed = {}
        for text in args.fix:
            fixed.update(parse_assignments(text, "--fix", args.torque_unit))
        _parameter_names(args.friction)
        if args.plot and Path(args.plot).suffix.lower() not in PLOT_SUFFIXES:
            raise LogError(
                f"--plot {args.plot}: the figure's suffix must be one of {', '.join(PLOT_SUFFIXES)}"
            )
        options = {
            "time_column": args.time_column,
            "torque_column": args.torque_column,
            "theta_column": args.theta_column,
            "torque_unit": args.torque_unit,
            "angle_unit": args.angle_unit,
            "counts_per_rad": args.counts_per_rad,
        }
        servo = parse_servo(args.servo, encoder_resolution=args.counts_per_rad)
        logs = [read_log(path, command_column=args.command_column, **options) for path in args.logs]
        validations = [
            read_log(path, command_column=args.command_column, **options) for path in args.validate
        ]
        method = {"method": args.method, "servo": servo, "logged_torque": args.logged_torque}
        inputs = [model_input(log, **method)[0] for log in validations]  # refused before any fitting
        fit = identify(
            logs, initial, friction=args.friction, fixed=fixed, jackknife=not args.no_jackknife, **method
        )
    except LogError as error:
        print(f"robotrack identify: error: {error}", file=sys.stderr)
        return 2
    data = report(fit, logs, validations, args.friction)
    if args.plot:
        roles = [("identification", log) for log in fit.inputs] + [("validation", log) for log in inputs]
        data["plot"] = str(plot_fit(fit, roles, args.plot))
    if args.output_file:
        data["output_file"] = str(write_model_output(args.output_file, fit.inputs[0], fit))
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    _print_report(data)
    if args.plot:
        print(f"plot: {data['plot']}")
    if args.output_file:
        print(f"model output: {data['output_file']}")
    return 0


def write_model_output(path: str | Path, log: Log, fit: Fit) -> Path:
    """The log with the model's angle and the measured and model speed per interval, as CSV.

    ``log`` as the model saw it (``fit.inputs``): its torque column is the model's input.
    """
    rows = np.zeros(
        len(log.time) - 1,
        dtype=[(n, np.float64) for n in ("time", "torque", "theta", "model_theta", "speed", "model_speed")],
    )
    theta = simulate_log(log, fit.parameters)
    rows["time"], rows["torque"], rows["theta"] = log.time[:-1], log.torque[:-1], log.theta[:-1]
    rows["model_theta"], rows["speed"], rows["model_speed"] = (
        theta[:-1],
        log.speed,
        interval_speed(log.time, theta),
    )
    return write_csv(path, rows)


def add_commands(subparsers) -> None:
    """Register ``robotrack identify`` and ``robotrack record``."""
    from . import record

    parser = subparsers.add_parser(
        "identify",
        help="estimate a1, a2, m_f of eq. (3) from a log of motor torque and motor angle (paper, section 4)",
        description=(
            "Output-error fit of the rigid track model a1*theta'' + a2*theta' = M_m - m_f*sign(theta') "
            "(with stiction) to logged motor torque and motor angle, started from the paper's direct "
            "measurement, with the torque between log samples rebuilt from the servo's law (--method); "
            "prints the estimate, its uncertainty and the error index EI on the motor speed."
        ),
    )
    parser.add_argument("logs", nargs="+", metavar="LOG.csv", help="log(s) to identify from, fitted together")
    parser.add_argument(
        "--initial",
        metavar="a1=V,a2=V,m_f=V",
        help="start values (default: the paper's direct measurement 0.0291, 0.0255, 0.66 lb.in "
        "units), in the --torque-unit system",
    )
    parser.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAME=V",
        help="hold a parameter instead of estimating it, e.g. m_f=0 (no friction); repeatable",
    )
    parser.add_argument(
        "--friction",
        choices=FRICTION_MODELS,
        default="coulomb",
        help="coulomb: one m_f, the paper's eq. (3); directional: m_f*(1 - sign(speed)*asym)",
    )
    parser.add_argument(
        "--validate",
        action="extend",
        nargs="+",
        default=[],
        metavar="OTHER.csv",
        help="logs to validate the fitted model on (EI)",
    )
    parser.add_argument(
        "--plot", metavar="FIG.png", help="model output against measured output (png, pdf, svg)"
    )
    parser.add_argument(
        "--output-file", metavar="FIT.csv", help="the first log with the model's output beside it"
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="reconstructed",
        help="reconstructed (default): drive the model with the torque over each log interval rebuilt "
        "from the logged sample and the servo's law (unbiased on a log that takes one servo sample in n; "
        "needs the commanded angle); output-error: the logged torque held between samples (the paper's)",
    )
    parser.add_argument(
        "--logged-torque",
        choices=LOGGED_TORQUES,
        default="sample",
        help="what the logger takes of the servo's torque: its value at the log instant (default; a "
        "controller's data record, the paper's 250 Hz log) or the mean over the log interval",
    )
    parser.add_argument(
        "--servo",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="the servo chain that made the torque, ServoChain's parameters in SI (default: the paper's "
        "galil kp=320, kd=0.96, ki=1.5, sample_time=0.001, 16-bit DAC 0.0003 V, 10/7 A/V, 16.8/16 "
        "lb.in/A); a Galil KD register value KD_reg is kd=KD_reg*sample_time; repeatable",
    )
    parser.add_argument(
        "--command-column",
        default="command",
        help="name of the commanded motor angle column, same unit as the angle (default: command)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-jackknife", action="store_true", help="skip the leave-one-move-out refits")
    parser.add_argument("--time-column", default="time", help="name of the time column [s] (default: time)")
    parser.add_argument(
        "--torque-column", default="torque", help="name of the motor torque column (default: torque)"
    )
    parser.add_argument(
        "--theta-column", default="theta", help="name of the motor angle column (default: theta)"
    )
    parser.add_argument(
        "--torque-unit",
        choices=("N.m", "lb.in"),
        default="N.m",
        help="unit of the torque column, and of --initial/--fix (lb.in: lb.in.s^2, lb.in.s/rad)",
    )
    parser.add_argument(
        "--angle-unit",
        choices=("rad", "count"),
        default="rad",
        help="unit of the angle column: rad, or encoder counts (see --counts-per-rad)",
    )
    parser.add_argument(
        "--counts-per-rad",
        type=float,
        default=ENCODER_RESOLUTION,
        help=f"encoder counts per motor radian (default: {ENCODER_RESOLUTION})",
    )
    parser.set_defaults(handler=_command_identify)
    record.add_command(subparsers)
