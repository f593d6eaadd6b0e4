"""TrajectoryGenerator: the 7-segment jerk-limited S-curve with the acceleration smoother or an
input shaper (ZV, ZVD).

The robot track's commanded motion (SPEC section 4), as an FMI 2.0 co-simulation slave.

S-curve. A symmetric rest-to-rest profile over ``|distance|``, limited by ``max_velocity``
(v), ``max_acceleration`` (a) and ``max_jerk`` (j). The acceleration half is jerk +j for Tj,
zero jerk for Ta, jerk -j for Tj; then a cruise of Tv; the deceleration half mirrors the
acceleration half. With ``x = Tj + Ta`` the peak velocity is ``j*Tj*x`` and the acceleration
half covers ``j*Tj*x*(Tj + x)/2``. The durations follow from the first limit reached:

- v reached:  Tj = min(a/j, sqrt(v/j)), Ta = v/(j*Tj) - Tj, Tv = (d - v*(2*Tj + Ta))/v;
- a reached but not v:  Tj = a/j, x = (-Tj + sqrt(Tj^2 + 4*d/a))/2, Ta = x - Tj, Tv = 0;
- neither:  Tj = (d/(2*j))**(1/3), Ta = Tv = 0.

Within a segment the position is the exact cubic ``p0 + v0*t + a0*t^2/2 + jerk*t^3/6``. The
second half is evaluated by symmetry, ``p(t) = d - p(T_total - t)``, so that the profile ends
exactly on the target.

Sampling and smoother. The profile is sampled at ``t_k = start + k*sample_time`` (``k`` an
integer counter). The acceleration smoother is the unity-gain first-order filter
``y_k = a*y_{k-1} + (1 - a)*u_k``, ``a = exp(-T/tau)``. It is linear and time-invariant, so
filtering the sampled acceleration and integrating twice equals filtering the sampled
position: position, velocity and acceleration are each filtered, and the position filter is
run on the deviation from the target, so that the command converges onto the target and never
drifts. ``tau = 0`` turns the smoother off. (The paper prints z/(z - a), whose DC gain is
1/(1 - a); the unity-gain form is meant, SPEC section 4.)

Shapers. ``shaper`` selects what shapes the sampled S-curve: ``"smoother"`` (the default:
the first-order smoother above, with ``smoother_time_constant``; 0 = off), ``"zv"`` or
``"zvd"`` (input shapers, tuned by ``shaper_frequency`` and ``shaper_damping``), or
``"none"`` (the raw sampled S-curve). ``smoother_time_constant`` acts only under
``"smoother"``; ``shaper_frequency`` and ``shaper_damping`` only under ``"zv"``/``"zvd"``. The
defaults (``"smoother"``, tau = 0.05 s) give exactly the outputs of the smoother alone.

An input shaper convolves the command with a train of impulses that cancels the residual
oscillation of a mode of undamped natural frequency ``wn = shaper_frequency`` [rad/s] and
damping ratio ``zeta = shaper_damping`` (Singer and Seering 1990; Singhose et al. 1994). With
``K = exp(-zeta*pi/sqrt(1 - zeta^2))`` and the damped half period ``h = pi/(wn*sqrt(1 - zeta^2))``:

- ZV:   amplitudes ``(1, K)/(1 + K)``             at times ``(0, h)``;
- ZVD:  amplitudes ``(1, 2K, K^2)/(1 + K)^2``     at times ``(0, h, 2h)``.

The amplitudes are positive and sum to one (unity gain); ZV cancels the mode exactly at its
design point, ZVD also cancels the derivative of the residual with respect to the frequency
(more robust to a frequency error, at twice the delay). ``wn`` and ``zeta`` are those of
python-control's ``damp`` (for a sampled loop, of ``s = ln(z)/T``), so an identified pole
pair goes in as it is; the defaults are the default closed loop's sampled dominant pair
(KP 320, KD 0.96, KI 1.5, galil, T = 1 ms: 116.58 rad/s, 0.1429, rounded).

On the sampled command the impulse train becomes taps at whole samples: an impulse at
``t = (n + f)*T`` (``0 <= f < 1``) is split linearly, ``(1 - f)`` of its amplitude at sample
``n`` and ``f`` at sample ``n + 1`` (:func:`sampled_taps`), which keeps the sum, the sign and
the centre of each impulse; against the exact delay ``exp(-s*f*T)`` its error is at most
``f*(1 - f)*|s*T|^2/2`` (1e-3 of the mode's amplitude at 117 rad/s and T = 1 ms). A design
time on a sample instant is used exactly. The shaped sample ``k`` is then
``sum_i w_i * x_{k - n_i}`` for each of position, velocity and acceleration, ``x_j`` the
sampled S-curve (at rest on the start position for ``j < 0``); the position is taken in the
deviation-from-target form, ``distance + sum_i w_i * (p_{k - n_i} - distance)``, so that once
every tap has passed the end of the S-curve the command is exactly on the target. The taps
are evaluated from the closed-form S-curve, so the shaper needs no history buffer.

Outputs, held between samples: ``position`` [m], ``velocity`` [m/s], ``acceleration``
[m/s^2], and ``done``: true from the first sample at or after ``move_start`` at which the
(shaped) command is within ``completion_tolerance`` of the target. The sampled S-curve is
monotone and the smoother's impulse response and the shapers' taps are positive, so the
command never leaves the tolerance band again once inside it.

Co-simulation semantics (SPEC section 6), for any communication step, fixed or variable, on the
sample grid or off it: after a ``doStep`` to ``t + h`` the outputs are the sample of the last
sample instant at or before ``t + h`` (within 1e-9 sample times, or a few units in the last place
of t at large times: ``fmus.slave_support.instant_tolerance``), every instant in between taken
in order (the smoother is a recursion). The single move reads no input, so its value at
``t + h`` is known at the end of the step: at ``h = T`` the servo, stepped first, reads the
command of the instant at which it samples (a cycle's in-position check reads one, below).
The first sample is taken at the start time, in initialization mode already (an importer that
reads the outputs then gets it). A bad parameter is logged and returned as fmi2Fatal at the end
of initialization, with the Real outputs NaN (``fmus.slave_support``).

Move cycles. With ``move_count = M >= 1`` the generator runs a sequence instead of the one move
of ``distance``: the moves ``i = 1..M`` go to the absolute positions ``move_target[i]`` with the
limits ``move_max_velocity[i]``, ``move_max_acceleration[i]``, ``move_max_jerk[i]`` (0: the
generator's ``max_velocity``, ``max_acceleration``, ``max_jerk``) and rest ``move_dwell[i]``
seconds after each, the whole list ``cycle_count`` times, from ``start_position``. (FMI 2.0 has
no arrays: ``move_target[i]`` are the elements of one, in the structured naming convention, up
to :data:`MAX_MOVES`; slots beyond ``move_count`` are ignored.) Each move is the S-curve above
from the previous target, rest to rest; the first begins at ``move_start``.

The shaper acts on the sequence as one command: the raw command is the concatenation of the
moves' S-curves (each held on its target until the next begins), and the smoother's recursion
or the impulse train runs over it without a reset, so a ZV tap that is still finishing one move
when the next begins is summed as it should be. The raw samples are evaluated from the closed
form of the moves still within reach of the taps (``_moves``), no history buffer.

A move may begin only when the previous one is complete, by ``completion_rule``:

- ``"command"`` (the default; SPEC section 4's rule, nothing measured): the move's S-curve has
  ended and the (shaped) command is within ``completion_tolerance`` of its target;
- ``"in_position"`` (a motion controller's in-position check): that, and the measured position
  (the input ``measured_position``, connected from the plant or an encoder model) within
  ``in_position_window`` of the target at every sample instant over ``in_position_time`` (that
  is, at ``1 + ceil(in_position_time / T)`` consecutive sample instants).

The check at the sample instant ``t_k`` uses the command the generator output at ``t_k`` and the
measured position as set before the ``doStep`` that contains ``t_k`` (held over the step, as the
servo's inputs are: for a step longer than ``sample_time`` the check sees the measurement of the
step's start, said once in the log); its result shows from the next sample ``t_{k+1}``, the
move's *completion time*: ``completed_moves`` counts it, ``move_complete`` is true during the
dwell, and the next move's profile begins at ``t_{k+1} + ceil(move_dwell / T) * T``. With the
generator stepped before the plant (the Gauss-Seidel order servo -> trajectory -> plant that the
sampled input implies), ``t_k``'s measurement is the plant's position at ``t_k`` exactly at
``h = T``. ``done`` is true once the last move of the last cycle is complete; ``move``,
``cycle`` and ``target`` are the active move's (its number in the cycle, the cycle's number,
its target). With ``move_count = 0`` (the default) none of this acts: the generator is the one
move above, ``move_complete`` equals ``done``.

Runtime: standard library only.
"""

import math

from pythonfmu import Boolean, DefaultExperiment, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from fmus.slave_support import INCH, MIL, RobotrackSlave, check_choice, check_parameter, instant_tolerance

ENCODER_COUNT = 0.57755 * MIL  # track travel per encoder count [m] (SPEC section 2)
_TIME_TOLERANCE = 1e-9  # fraction of the sample time within which two instants are equal
SHAPERS = ("smoother", "zv", "zvd", "none")
COMPLETION_RULES = ("command", "in_position")
#: the number of move slots of a cycle (the length of the move_* parameter arrays)
MAX_MOVES = 16
#: the columns of a cycle's move table: parameter array -> (unit, display unit, description)
MOVE_ARRAYS = {
    "move_target": ("m", "in", "Absolute track position the move goes to"),
    "move_max_velocity": ("m/s", "in/s", "Velocity limit of the move, 0 = max_velocity"),
    "move_max_acceleration": ("m/s2", "in/s2", "Acceleration limit of the move, 0 = max_acceleration"),
    "move_max_jerk": ("m/s3", "in/s3", "Jerk limit of the move, 0 = max_jerk"),
    "move_dwell": ("s", None, "Rest after the move is complete, before the next one begins"),
}
#: the default in-position check (an assumption, not the paper's: it states none): +-0.1 mm, the
#: wafer-handling placement class of orchestrator.measure.metrics' settling band, held for 20 ms
DEFAULT_IN_POSITION_WINDOW = 1e-4  # m
DEFAULT_IN_POSITION_TIME = 0.02  # s
#: the default closed loop's sampled dominant mode (orchestrator.sweep.shaping.closed_loop_mode)
DEFAULT_SHAPER_FREQUENCY = 116.58  # rad/s
DEFAULT_SHAPER_DAMPING = 0.1429
_PARAMETERS = (
    "start_position",
    "distance",
    "max_velocity",
    "max_acceleration",
    "max_jerk",
    "smoother_time_constant",
    "shaper",
    "shaper_frequency",
    "shaper_damping",
    "sample_time",
    "move_start",
    "completion_tolerance",
    "move_count",
    "cycle_count",
    "completion_rule",
    "in_position_window",
    "in_position_time",
)


def indexed(array: str, i: int) -> str:
    """The name of element ``i`` (from 1) of a parameter array: ``move_target[3]``."""
    return f"{array}[{i}]"


#: every element of the move arrays, in the order of the model description
MOVE_PARAMETERS = tuple(indexed(array, i) for i in range(1, MAX_MOVES + 1) for array in MOVE_ARRAYS)


def scurve_durations(distance: float, max_velocity: float, max_acceleration: float, max_jerk: float) -> tuple:
    """Return ``(Tj, Ta, Tv)``: jerk, constant-acceleration and cruise durations [s].

    ``distance`` is the unsigned travel [m]; the limits are positive.
    """
    d, v, a, j = abs(distance), max_velocity, max_acceleration, max_jerk
    if d == 0.0:
        return 0.0, 0.0, 0.0
    tj = min(a / j, math.sqrt(v / j))
    ta = max(0.0, v / (j * tj) - tj)  # 0 when a is not reached (clamps a -1e-18 residue)
    if v * (2.0 * tj + ta) <= d:
        return tj, ta, (d - v * (2.0 * tj + ta)) / v
    tj = a / j
    x = 0.5 * (-tj + math.sqrt(tj * tj + 4.0 * d / a))
    if x >= tj:
        return tj, x - tj, 0.0
    return (d / (2.0 * j)) ** (1.0 / 3.0), 0.0, 0.0


def _first_half(t: float, tj: float, ta: float, jerk: float) -> tuple:
    """Position, velocity, acceleration of the acceleration half (and cruise) at time t >= 0."""
    # Segment 1: jerk +j.
    if t <= tj:
        return jerk * t**3 / 6.0, 0.5 * jerk * t * t, jerk * t
    a1 = jerk * tj
    v1 = 0.5 * jerk * tj * tj
    p1 = jerk * tj**3 / 6.0
    # Segment 2: constant acceleration.
    if t <= tj + ta:
        s = t - tj
        return p1 + v1 * s + 0.5 * a1 * s * s, v1 + a1 * s, a1
    v2 = v1 + a1 * ta
    p2 = p1 + v1 * ta + 0.5 * a1 * ta * ta
    # Segment 3: jerk -j.
    if t <= 2.0 * tj + ta:
        s = t - tj - ta
        return (
            p2 + v2 * s + 0.5 * a1 * s * s - jerk * s**3 / 6.0,
            v2 + a1 * s - 0.5 * jerk * s * s,
            a1 - jerk * s,
        )
    # Cruise.
    s = t - 2.0 * tj - ta
    vmax = v2 + 0.5 * a1 * tj
    p3 = p2 + v2 * tj + 0.5 * a1 * tj * tj - jerk * tj**3 / 6.0
    return p3 + vmax * s, vmax, 0.0


def scurve_state(t: float, distance: float, tj: float, ta: float, tv: float, max_jerk: float) -> tuple:
    """Exact S-curve ``(position, velocity, acceleration)`` at time ``t`` from the move's start.

    ``distance`` is signed; the position is relative to the start. Before the move the state is
    at rest at 0, after it at rest exactly on ``distance``.
    """
    sign = 1.0 if distance >= 0.0 else -1.0
    d = abs(distance)
    total = 4.0 * tj + 2.0 * ta + tv
    if t <= 0.0 or d == 0.0:
        return 0.0, 0.0, 0.0
    if t >= total:
        return distance, 0.0, 0.0
    half = 2.0 * tj + ta + 0.5 * tv
    if t <= half:
        p, v, a = _first_half(t, tj, ta, max_jerk)
    else:
        p, v, a = _first_half(total - t, tj, ta, max_jerk)
        p, a = d - p, -a
    return sign * p, sign * v, sign * a


def shaper_impulses(shaper: str, frequency: float, damping: float) -> tuple:
    """Return ``(amplitudes, times)`` of the ZV or ZVD input shaper (times in s).

    ``frequency`` is the mode's undamped natural frequency wn [rad/s], ``damping`` its damping
    ratio, ``0 <= damping < 1``. The amplitudes sum to one.
    """
    root = math.sqrt(1.0 - damping * damping)
    k = math.exp(-damping * math.pi / root)
    half = math.pi / (frequency * root)  # half the damped period
    if shaper == "zv":
        return (1.0 / (1.0 + k), k / (1.0 + k)), (0.0, half)
    if shaper == "zvd":
        norm = (1.0 + k) * (1.0 + k)
        return (1.0 / norm, 2.0 * k / norm, k * k / norm), (0.0, half, 2.0 * half)
    raise ValueError(f"shaper {shaper!r} has no impulse train; input shapers: 'zv', 'zvd'")


def sampled_taps(amplitudes, times, sample_time: float) -> list:
    """The impulse train on the sample grid: a sorted list of ``[delay in samples, weight]``.

    An impulse at ``t = (n + f)*T`` is split linearly: ``(1 - f)`` of it at sample ``n``, ``f``
    at ``n + 1``. A time within 1e-9 T of a sample instant is taken on that instant.
    """
    weights = {}
    for amplitude, time in zip(amplitudes, times, strict=True):
        x = time / sample_time
        n = math.floor(x + _TIME_TOLERANCE)
        f = x - n
        if f <= _TIME_TOLERANCE:
            weights[n] = weights.get(n, 0.0) + amplitude
        else:
            weights[n] = weights.get(n, 0.0) + (1.0 - f) * amplitude
            weights[n + 1] = weights.get(n + 1, 0.0) + f * amplitude
    return [[n, w] for n, w in sorted(weights.items()) if w != 0.0]


def shaped_sample(
    sample: int,
    taps,
    start_time: float,
    sample_time: float,
    move_start: float,
    distance: float,
    durations,
    max_jerk: float,
) -> tuple:
    """The shaped command at sample index ``sample``: ``(deviation from target, velocity, acceleration)``.

    ``sum_i w_i * x_{sample - n_i}`` over the taps ``[n_i, w_i]``, ``x_j`` the S-curve sampled at
    ``start_time + j*sample_time`` (at rest on the start for ``j < 0``), the position taken as
    its deviation ``p - distance`` from the target.
    """
    deviation = velocity = acceleration = 0.0
    for delay, weight in taps:
        j = sample - delay
        if j < 0:
            p, v, a = 0.0, 0.0, 0.0
        else:  # the time into the move from integers: no rounding of a large start time in it
            into = (start_time - move_start) + j * sample_time
            p, v, a = scurve_state(into, distance, *durations, max_jerk)
        deviation += weight * (p - distance)
        velocity += weight * v
        acceleration += weight * a
    return deviation, velocity, acceleration


def planned_move(index: int, first: int, origin: float, start: float, target: float, limits: tuple) -> list:
    """One move of a cycle as the generator keeps it: ``[index, first, origin, distance, target,
    Tj, Ta, Tv, jerk]``.

    ``index`` is its number in the sequence (from 0), ``first`` the first sample at which it is
    the active move, ``origin`` [s] the instant its S-curve begins (from ``start`` to ``target``
    [m]), ``limits`` its ``(velocity, acceleration, jerk)``. A list of numbers, so that the FMU
    state saves it as it is.
    """
    distance = target - start
    return [index, first, origin, distance, target, *scurve_durations(distance, *limits), limits[2]]


def move_ended(move, t: float) -> bool:
    """Whether the S-curve of ``move`` (:func:`planned_move`) has ended at the instant ``t`` [s]."""
    _, _, origin, _, _, tj, ta, tv, _ = move
    return t - origin >= 4.0 * tj + 2.0 * ta + tv


def cycle_raw_sample(
    j: int, moves, start_time: float, sample_time: float, start_position: float, target: float
) -> tuple:
    """The raw (unshaped) command of a cycle at sample ``j``: ``(deviation from target, v, a)``.

    The active move at ``j`` is the last of ``moves`` (:func:`planned_move`, in order) whose first
    sample is at or before ``j``; before sample 0 the command rests on ``start_position``. The
    position is returned as its deviation from ``target`` (the active move's target at the sample
    being shaped): ``(p - distance) + (move target - target)``, exactly 0 once a move has ended
    on ``target``.
    """
    if j < 0:
        return start_position - target, 0.0, 0.0
    move = moves[0]
    for candidate in moves:
        if candidate[1] > j:
            break
        move = candidate
    _, _, origin, distance, move_target, tj, ta, tv, jerk = move
    p, v, a = scurve_state(start_time + j * sample_time - origin, distance, tj, ta, tv, jerk)
    return (p - distance) + (move_target - target), v, a


class TrajectoryGenerator(RobotrackSlave):
    """7-segment jerk-limited S-curve with a first-order acceleration smoother or a ZV/ZVD shaper."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = (
        "Jerk-limited S-curve point-to-point move with the acceleration smoother or an input shaper, "
        "sampled every sample_time. Any communication step: after a doStep to t+h the outputs are "
        "the sample at the last sample instant at or before t+h; a cycle of moves checks its moves at "
        "the sample instants in [t, t+h) with measured_position held"
    )

    units = {
        "start_position": ("m", "in"),
        "distance": ("m", "in"),
        "max_velocity": ("m/s", "in/s"),
        "max_acceleration": ("m/s2", "in/s2"),
        "max_jerk": ("m/s3", "in/s3"),
        "smoother_time_constant": ("s", None),
        "shaper_frequency": ("rad/s", None),
        "shaper_damping": ("1", None),
        "sample_time": ("s", None),
        "move_start": ("s", None),
        "completion_tolerance": ("m", "mil"),
        "in_position_window": ("m", "mm"),
        "in_position_time": ("s", None),
        "measured_position": ("m", "in"),
        "position": ("m", "in"),
        "velocity": ("m/s", "in/s"),
        "acceleration": ("m/s2", "in/s2"),
        "target": ("m", "in"),
        **{indexed(a, i): MOVE_ARRAYS[a][:2] for a in MOVE_ARRAYS for i in range(1, MAX_MOVES + 1)},
    }
    # No output follows the input at a communication point: the measured position is read at the
    # sample instants inside doStep only (the ServoChain's semantics).
    output_dependencies = dict.fromkeys(
        ("position", "velocity", "acceleration", "done", "target", "move", "cycle", "completed_moves",
         "move_complete"), []
    )  # fmt: skip
    # The first sample depends on every parameter: the move may start before the start time.
    initial_dependencies = {name: [*_PARAMETERS, *MOVE_PARAMETERS] for name in output_dependencies}
    internal_state = (
        "_sample", "_start_time", "_filtered", "_durations", "_taps", "_checked", "_moves", "_in_window",
        "_pending_complete", "_told_macro_step",
    )  # fmt: skip

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.start_position = 0.0
        self.distance = 17.5 * INCH  # the paper's end-to-end move
        self.max_velocity = 30.0 * INCH
        self.max_acceleration = 100.0 * INCH
        self.max_jerk = 20000.0 * INCH
        self.smoother_time_constant = 0.05  # paper: tau = 0.05 s
        self.shaper = "smoother"
        self.shaper_frequency = DEFAULT_SHAPER_FREQUENCY
        self.shaper_damping = DEFAULT_SHAPER_DAMPING
        self.sample_time = 1e-3
        self.move_start = 0.0
        self.completion_tolerance = ENCODER_COUNT
        self.move_count = 0  # the single move of distance
        self.cycle_count = 1
        self.completion_rule = "command"
        self.in_position_window = DEFAULT_IN_POSITION_WINDOW
        self.in_position_time = DEFAULT_IN_POSITION_TIME
        for i in range(1, MAX_MOVES + 1):  # FMI 2.0 arrays: one attribute per element
            for array in MOVE_ARRAYS:
                setattr(self, indexed(array, i), 0.0)
        self.measured_position = 0.0
        self.position = 0.0
        self.velocity = 0.0
        self.acceleration = 0.0
        self.done = False
        self.target = 0.0
        self.move = 1
        self.cycle = 1
        self.completed_moves = 0
        self.move_complete = False
        self._sample = 0
        self._start_time = 0.0
        self._filtered = [0.0, 0.0, 0.0]  # deviation from target, velocity, acceleration
        self._durations = [0.0, 0.0, 0.0]
        self._taps = []  # [delay in samples, weight] of an input shaper; empty otherwise
        # A cycle: the checks taken (the next one is of sample _checked), the moves within reach of
        # the taps (planned_move; never changed in place: the saved FMU state shares the lists),
        # the consecutive in-position checks, a completion found by the last check, shown from the
        # next sample; whether the long-step message was logged.
        self._checked = 0
        self._moves = []
        self._in_window = 0
        self._pending_complete = False
        self._told_macro_step = False

        self.parameter(Real, "start_position", "Track position at rest before the move")
        self.parameter(Real, "distance", "Signed travel of the move (paper: 17.5 in end to end)")
        self.parameter(Real, "max_velocity", "Velocity limit (paper's case: 30 in/s)")
        self.parameter(Real, "max_acceleration", "Acceleration limit (paper's case: 100 in/s^2)")
        self.parameter(Real, "max_jerk", "Jerk limit (paper's case: 20000 in/s^3)")
        self.parameter(
            Real,
            "smoother_time_constant",
            "Acceleration smoother time constant tau, 0 = off (paper: 0.05 s); used when shaper = 'smoother'",
        )
        self.parameter(
            String,
            "shaper",
            "Command shaping: 'smoother' (first-order, smoother_time_constant), 'zv', 'zvd' or 'none'",
        )
        self.parameter(
            Real, "shaper_frequency", "ZV/ZVD design mode: undamped natural frequency wn (rad/s, not Hz)"
        )
        self.parameter(Real, "shaper_damping", "ZV/ZVD design mode: damping ratio, 0 <= zeta < 1")
        self.parameter(Real, "sample_time", "Trajectory sample time T")
        self.parameter(Real, "move_start", "Time at which the move begins")
        self.parameter(
            Real, "completion_tolerance", "Distance to the target within which the motion is complete"
        )
        self.parameter(
            Integer,
            "move_count",
            f"Moves in a cycle (the move_* arrays' first elements), 0..{MAX_MOVES}; 0 = the one move of "
            "distance",
        )
        self.parameter(Integer, "cycle_count", "Times the cycle of moves runs, >= 1")
        self.parameter(
            String,
            "completion_rule",
            "When a move of a cycle is complete: 'command' (the command within completion_tolerance of "
            "the target, its S-curve ended) or 'in_position' (also measured_position within "
            "in_position_window for in_position_time)",
        )
        self.parameter(
            Real, "in_position_window", "In-position check: distance of measured_position to the target"
        )
        self.parameter(
            Real, "in_position_time", "In-position check: time measured_position must stay in the window"
        )
        for i in range(1, MAX_MOVES + 1):
            for array, (_, _, text) in MOVE_ARRAYS.items():
                self.parameter(Real, indexed(array, i), f"{text} (move {i} of a cycle)")
        self.input(
            Real,
            "measured_position",
            "Measured track position for the in-position check (a cycle with completion_rule = "
            "'in_position'), sampled at each sample instant",
        )
        self.output(Real, "position", "Commanded track position, held between samples")
        self.output(Real, "velocity", "Commanded track velocity, held between samples")
        self.output(Real, "acceleration", "Commanded track acceleration, held between samples")
        self.output(
            Boolean,
            "done",
            "Commanded motion complete: within completion_tolerance of the target (a cycle: its last move "
            "complete)",
        )
        self.output(Real, "target", "Target position of the active move")
        self.output(Integer, "move", "Number of the active move in its cycle, from 1")
        self.output(Integer, "cycle", "Number of the active cycle, from 1")
        self.output(Integer, "completed_moves", "Moves of the sequence complete so far")
        self.output(Boolean, "move_complete", "The active move is complete (a cycle: during its dwell)")

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_time = float(start_time)

    def problems(self):
        problems = [
            check_parameter("start_position", self.start_position, -math.inf, inclusive=True),
            check_parameter("distance", self.distance, -math.inf, inclusive=True),
            check_parameter("max_velocity", self.max_velocity, 0.0, inclusive=False),
            check_parameter("max_acceleration", self.max_acceleration, 0.0, inclusive=False),
            check_parameter("max_jerk", self.max_jerk, 0.0, inclusive=False),
            check_parameter("smoother_time_constant", self.smoother_time_constant, 0.0, inclusive=True),
            check_parameter("sample_time", self.sample_time, 0.0, inclusive=False),
            check_parameter("move_start", self.move_start, -math.inf, inclusive=True),
            check_parameter("completion_tolerance", self.completion_tolerance, 0.0, inclusive=True),
            check_choice("shaper", self.shaper, SHAPERS),
        ]
        if self.shaper in ("zv", "zvd"):
            problems.append(check_parameter("shaper_frequency", self.shaper_frequency, 0.0, inclusive=False))
            damping = check_parameter("shaper_damping", self.shaper_damping, 0.0, inclusive=True, below=1.0)
            if damping.endswith("it must be < 1.0"):
                damping += " (an underdamped mode)"
            problems.append(damping)
        return problems + self._cycle_problems()

    def _cycle_problems(self) -> list:
        """The cycle's parameters: checked when there is a cycle (move_count >= 1), its slots only."""
        count = self.move_count
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= MAX_MOVES:
            return [
                f"parameter move_count = {count!r} is out of range: it must be an integer in "
                f"[0, {MAX_MOVES}] (0: the one move of distance)"
            ]
        if count == 0:
            return []
        repeats = self.cycle_count
        problems = [
            check_choice("completion_rule", self.completion_rule, COMPLETION_RULES),
            check_parameter("in_position_window", self.in_position_window, 0.0, inclusive=True),
            check_parameter("in_position_time", self.in_position_time, 0.0, inclusive=True),
        ]
        if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
            problems.append(
                f"parameter cycle_count = {repeats!r} is out of range: it must be an integer >= 1"
            )
        for i in range(1, count + 1):
            name = indexed("move_target", i)
            problems.append(check_parameter(name, getattr(self, name), -math.inf, inclusive=True))
            for array in ("move_max_velocity", "move_max_acceleration", "move_max_jerk", "move_dwell"):
                name = indexed(array, i)
                problem = check_parameter(name, getattr(self, name), 0.0, inclusive=True)
                if problem and array != "move_dwell":
                    problem += f" (0: the generator's {array[5:]})"
                problems.append(problem)
        return problems

    def start(self):
        self._durations = list(
            scurve_durations(self.distance, self.max_velocity, self.max_acceleration, self.max_jerk)
        )
        self._taps = []
        if self.shaper in ("zv", "zvd"):
            amplitudes, times = shaper_impulses(self.shaper, self.shaper_frequency, self.shaper_damping)
            self._taps = sampled_taps(amplitudes, times, self.sample_time)
        self._sample = 0
        self._checked = 0
        self._in_window = 0
        self._pending_complete = False
        self.done = self.move_complete = False
        self.move = self.cycle = 1
        self.completed_moves = 0
        if self.move_count == 0:
            # The smoother has been at rest on the start position before the start time.
            self._filtered = [-self.distance, 0.0, 0.0]
            self._moves = []
            self.target = self.start_position + self.distance
            self._take_sample()
            return
        self._moves = [self._plan(0, 0, self.move_start, self.start_position)]
        self.target = self._moves[0][4]
        self._filtered = [self.start_position - self.target, 0.0, 0.0]
        self._take_cycle_sample()

    def _take_sample(self):
        """Sample the S-curve at sample index self._sample and shape it (smoother or impulse train)."""
        # the time into the move, from the sample counter: (start - move_start) is exact when the two
        # are close, so a run that starts at a large time samples the S-curve as one from 0 does
        into = (self._start_time - self.move_start) + self._sample * self.sample_time
        if self._taps:
            self._filtered = list(
                shaped_sample(
                    self._sample,
                    self._taps,
                    self._start_time,
                    self.sample_time,
                    self.move_start,
                    self.distance,
                    self._durations,
                    self.max_jerk,
                )
            )
            self.position = self.start_position + (self.distance + self._filtered[0])
        else:
            p, v, a = scurve_state(into, self.distance, *self._durations, self.max_jerk)
            raw = (p - self.distance, v, a)
            tau = 0.0 if self.shaper == "none" else self.smoother_time_constant
            if tau == 0.0:
                self._filtered = list(raw)
                self.position = self.start_position + p  # exactly the sampled S-curve
            else:
                decay = math.exp(-self.sample_time / tau)
                f, gain = self._filtered, 1.0 - decay  # y_k = a*y_{k-1} + (1 - a)*u_k, written out
                self._filtered = [
                    decay * f[0] + gain * raw[0],
                    decay * f[1] + gain * raw[1],
                    decay * f[2] + gain * raw[2],
                ]
                self.position = self.start_position + (self.distance + self._filtered[0])
        self.velocity, self.acceleration = self._filtered[1], self._filtered[2]
        if not self.done and into >= -_TIME_TOLERANCE * self.sample_time:
            self.done = abs(self._filtered[0]) <= self.completion_tolerance
        self.move_complete = self.done
        self.completed_moves = int(self.done)

    # --- a cycle of moves ----------------------------------------------------------------------

    def _plan(self, index: int, first: int, origin: float, start: float) -> list:
        """The move ``index`` of the sequence (from 0), from ``start`` [m]: :func:`planned_move`."""
        slot = index % self.move_count + 1
        limits = tuple(
            getattr(self, indexed(f"move_{name}", slot)) or getattr(self, name)
            for name in ("max_velocity", "max_acceleration", "max_jerk")
        )
        return planned_move(index, first, origin, start, getattr(self, indexed("move_target", slot)), limits)

    def _take_cycle_sample(self):
        """Sample ``self._sample`` of a cycle: show a completion found at the previous sample
        (plan the next move), switch to a move that begins here, then shape the raw command."""
        i, T = self._sample, self.sample_time
        if self._pending_complete:
            self._pending_complete = False
            self.completed_moves += 1
            self.move_complete = True
            index = self._moves[-1][0]
            if index + 1 == self.move_count * self.cycle_count:
                self.done = True
            else:
                dwell = getattr(self, indexed("move_dwell", index % self.move_count + 1))
                first = i + math.ceil(dwell / T - _TIME_TOLERANCE)
                upcoming = self._plan(index + 1, first, self._start_time + first * T, self._moves[-1][4])
                self._moves = [*self._moves, upcoming]
        upcoming = self._moves[-1]
        if self.move_complete and upcoming[0] == self.completed_moves and upcoming[1] <= i:
            # the next move begins: the smoother's deviation is taken from its target from now on
            self._filtered = [self._filtered[0] + (self.target - upcoming[4]), *self._filtered[1:]]
            self.target = upcoming[4]
            self.move_complete = False
            self._in_window = 0
            self.move = upcoming[0] % self.move_count + 1
            self.cycle = upcoming[0] // self.move_count + 1
        if self._taps:
            deviation = velocity = acceleration = 0.0
            for delay, weight in self._taps:
                d, v, a = self._raw(i - delay)
                deviation += weight * d
                velocity += weight * v
                acceleration += weight * a
            self._filtered = [deviation, velocity, acceleration]
        else:
            raw = self._raw(i)
            tau = 0.0 if self.shaper == "none" else self.smoother_time_constant
            if tau == 0.0:
                self._filtered = list(raw)
            else:
                decay = math.exp(-T / tau)
                self._filtered = [decay * self._filtered[k] + (1.0 - decay) * raw[k] for k in range(3)]
        self.position = self.target + self._filtered[0]
        self.velocity, self.acceleration = self._filtered[1], self._filtered[2]
        # the moves that no later sample reaches, through the taps or the checks, are let go
        oldest = i + 1 - (self._taps[-1][0] if self._taps else 0)
        keep = 0
        while keep + 1 < len(self._moves) and self._moves[keep + 1][1] <= oldest:
            keep += 1
        if keep:
            self._moves = self._moves[keep:]

    def _raw(self, j: int) -> tuple:
        return cycle_raw_sample(
            j, self._moves, self._start_time, self.sample_time, self.start_position, self.target
        )

    def _check(self, k: int):
        """The completion check at sample instant ``k`` (the command of sample k, the measured
        position as set before this doStep); a completion shows from sample k + 1."""
        if self.done or self.move_complete:
            return  # dwelling, or every move is complete
        move = self._moves[0]
        for candidate in self._moves:
            if candidate[1] > k:
                break
            move = candidate
        t = self._start_time + k * self.sample_time
        complete = move_ended(move, t) and abs(self.position - self.target) <= self.completion_tolerance
        if self.completion_rule == "in_position":
            measured = self.measured_position
            if not math.isfinite(measured):
                self.fail(
                    f"input measured_position = {measured!r} m at t = {t!r} s (the in-position check): it "
                    "must be a finite number"
                )
            inside = complete and abs(measured - self.target) <= self.in_position_window
            self._in_window = self._in_window + 1 if inside else 0
            settle = math.ceil(self.in_position_time / self.sample_time - _TIME_TOLERANCE)
            complete = self._in_window > settle
        self._pending_complete = complete

    def step(self, current_time, step_size):
        T = self.sample_time
        end = current_time + step_size
        tolerance = instant_tolerance(T, current_time, end)
        # Advance to the last sample instant at or before the end of the step.
        last = math.floor((end - self._start_time + tolerance) / T)
        if self.move_count == 0:
            while self._sample < last:
                self._sample += 1
                self._take_sample()
            return True
        if (
            self.completion_rule == "in_position"
            and not self._told_macro_step
            and step_size > T * (1.0 + _TIME_TOLERANCE)
        ):
            self._told_macro_step = True
            self.log(
                f"{self.instance_name}: communication step {step_size!r} s > sample_time {T!r} s: each "
                "in-position check of the step sees measured_position as it was at the step's start "
                "(said once per instance)",
                Fmi2Status.warning,
            )
        # In time order: the check of each sample instant in [t, t + h), the samples in (t, t + h].
        while True:
            if self._checked <= self._sample:
                if self._start_time + self._sample * T >= end - tolerance:
                    break
                self._check(self._sample)
                self._checked = self._sample + 1
            elif self._sample < last:
                self._sample += 1
                self._take_cycle_sample()
            else:
                break
        return True
