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
sample instant at or before ``t + h`` (within 1e-9 sample times), every instant in between taken
in order (the smoother is a recursion). The generator has no inputs, so its value at ``t + h``
is known at the end of the step: at ``h = T`` the servo, stepped first, reads the command of the
instant at which it samples. The first sample is taken at the start time, in initialization
mode already (an importer that reads the outputs then gets it). A bad parameter is logged and
returned as fmi2Fatal at the end of initialization, with the Real outputs NaN
(``fmus.slave_support``).

Runtime: standard library only.
"""

import math

from pythonfmu import Boolean, DefaultExperiment, Real, String

from fmus.slave_support import INCH, MIL, RobotrackSlave, check_choice, check_parameter

ENCODER_COUNT = 0.57755 * MIL  # track travel per encoder count [m] (SPEC section 2)
_TIME_TOLERANCE = 1e-9  # fraction of the sample time within which two instants are equal
SHAPERS = ("smoother", "zv", "zvd", "none")
#: the default closed loop's sampled dominant mode (orchestrator.studies.shaping.closed_loop_mode)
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
)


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
        else:
            t = start_time + j * sample_time
            p, v, a = scurve_state(t - move_start, distance, *durations, max_jerk)
        deviation += weight * (p - distance)
        velocity += weight * v
        acceleration += weight * a
    return deviation, velocity, acceleration


class TrajectoryGenerator(RobotrackSlave):
    """7-segment jerk-limited S-curve with a first-order acceleration smoother or a ZV/ZVD shaper."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = (
        "Jerk-limited S-curve point-to-point move with the acceleration smoother or an input shaper, "
        "sampled every sample_time. Any communication step: after a doStep to t+h the outputs are "
        "the sample at the last sample instant at or before t+h (the generator has no inputs)"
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
        "position": ("m", "in"),
        "velocity": ("m/s", "in/s"),
        "acceleration": ("m/s2", "in/s2"),
    }
    output_dependencies = {"position": [], "velocity": [], "acceleration": [], "done": []}
    # The first sample depends on every parameter: the move may start before the start time.
    initial_dependencies = {name: list(_PARAMETERS) for name in output_dependencies}
    internal_state = ("_sample", "_start_time", "_filtered", "_durations", "_taps")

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
        self.position = 0.0
        self.velocity = 0.0
        self.acceleration = 0.0
        self.done = False
        self._sample = 0
        self._start_time = 0.0
        self._filtered = [0.0, 0.0, 0.0]  # deviation from target, velocity, acceleration
        self._durations = [0.0, 0.0, 0.0]
        self._taps = []  # [delay in samples, weight] of an input shaper; empty otherwise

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
        self.output(Real, "position", "Commanded track position, held between samples")
        self.output(Real, "velocity", "Commanded track velocity, held between samples")
        self.output(Real, "acceleration", "Commanded track acceleration, held between samples")
        self.output(Boolean, "done", "Commanded motion complete: within completion_tolerance of the target")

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
        # The smoother has been at rest on the start position before the start time.
        self._filtered = [-self.distance, 0.0, 0.0]
        self.done = False
        self._take_sample()

    def _take_sample(self):
        """Sample the S-curve at sample index self._sample and shape it (smoother or impulse train)."""
        t = self._start_time + self._sample * self.sample_time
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
            p, v, a = scurve_state(t - self.move_start, self.distance, *self._durations, self.max_jerk)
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
        if not self.done and t >= self.move_start - _TIME_TOLERANCE * self.sample_time:
            self.done = abs(self._filtered[0]) <= self.completion_tolerance

    def step(self, current_time, step_size):
        T = self.sample_time
        end = current_time + step_size
        # Advance to the last sample instant at or before the end of the step.
        last = math.floor((end - self._start_time) / T + _TIME_TOLERANCE)
        while self._sample < last:
            self._sample += 1
            self._take_sample()
        return True
