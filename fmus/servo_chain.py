"""ServoChain: PID + 16-bit DAC + current amplifier + motor constant + encoder, sampled.

The Galil-type motion controller of the robot track (SPEC section 3), as an FMI 2.0
co-simulation slave. At each sample instant ``t_k = start + k * sample_time`` (``k`` from an
integer counter, never from adding up time)::

    y_k = nint(theta(t_k) * encoder_resolution)                 encoder counts
    r_k = position_command(t_k) / travel_per_count               real-valued, not rounded
    e_k = r_k - y_k,  e_{-1} = 0
    "galil":    u_k = 4*kp*e_k + 4*(kd/T)*(e_k - e_{k-1}) + I_k,   I_k = clamp(I_{k-1} + (ki/2)*e_k)
    "textbook": u_k =   kp*e_k +   (kd/T)*(e_k - e_{k-1}) + I_k,   I_k = clamp(I_{k-1} + ki*T*e_k)
    dac_k  = nint(clip(u_k, -2**(dac_bits-1), 2**(dac_bits-1) - 1))
    torque = dac_k * dac_gain * amplifier_gain * torque_constant,  held over [t_k, t_k + T)
    measured_position = y_k * travel_per_count                  the encoder's track position [m]

``clamp`` limits the integral term to +-integrator_limit DAC counts (anti-windup), ``nint`` is
the nearest integer with halves rounded away from zero. The "galil" convention takes ``kd`` in
seconds; a real Galil controller's KD register value ``KD_reg`` (a per-sample difference gain)
corresponds to ``kd = KD_reg * sample_time``.

Tunable gains: ``kp``, ``kd`` and ``ki`` are declared ``variability="tunable"`` (with ``min="0"``)
and may be set between two ``doStep`` calls of a run (a live operator over OPC UA:
docs/real-time.md). The law's coefficients are worked out at initialization; a ``doStep`` that
finds a gain changed since checks it as at initialization and works ``(p, d, i)`` out again
(:func:`pid_coefficients`, the same operations) before its first sample: the new gain acts from
that step's first sample instant on, with the error history and the integral term as they were
(no bump is added or removed). A bad gain fails that step with the parameter's message.

Co-simulation semantics (SPEC section 6), for any communication step h, fixed or variable, on
the sample grid or off it: a ``doStep`` from ``t`` to ``t + h`` takes, in order, every sample
instant ``t_k`` in ``[t, t + h)`` (two instants within :func:`~fmus.slave_support.instant_tolerance`
are one: 1e-9 sample times, or a few units in the last place of t at large times), each with the
inputs as they were set before the ``doStep`` (held: ``canInterpolateInputs="false"``). The
measured outputs (``encoder_counts``, ``error_counts``, ``measured_position``) and ``dac_counts``
are those of the last sample taken. The drive outputs are what the servo applied over the step,
its mean: the DAC held each sample's count from its instant to the next, the count in effect at
``t`` until the step's first instant, so::

    mean_dac = (sum over the step's segments of dac * duration) / h
    voltage = mean_dac * dac_gain,  current = voltage * amplifier_gain,  torque = current * torque_constant

the impulse the servo delivered, divided by h: exactly the last sample's values whenever one
count was in effect over the whole step (every step of h = T/n on the grid, a step without a
sample instant). For ``h > T`` the inputs are the same for every sample of the step, so the
loop's feedback is sampled every ``h`` and each sample after the first sees no change of the
error: the last sample alone would carry no derivative term (the loop would turn PI, and KD
would change nothing); the mean carries each sample's part, the first's derivative included,
so every term of the law acts at every step size (docs/third-party.md has the measurement that
chose it). The slave says once in its log that the feedback is then sampled every ``h``.
Setting an input never changes an output before the next ``doStep`` (no direct feedthrough at
communication points).

Failure: a non-finite input at a sample instant, or a bad parameter at the end of
initialization, is logged and returned as fmi2Fatal, with the Real outputs set to NaN and every
later step refused (``fmus.slave_support``).

Units: SI at every port (m, rad, N.m, V, A); counts are dimensionless.
Runtime: standard library only.
"""

import math

from pythonfmu import DefaultExperiment, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from fmus.slave_support import LB_IN, MIL, RobotrackSlave, check_choice, check_parameter, instant_tolerance

GAIN_CONVENTIONS = ("galil", "textbook")

# The chain of the paper's track (SPEC section 2), the slave's defaults and the analysis' (one place).
SAMPLE_TIME = 1e-3  # s: not in the paper; the usual default of this class of controller
DEFAULT_GAINS = {"kp": 320.0, "kd": 0.96, "ki": 1.5}  # paper, "Parameter determination" (original)
DAC_GAIN = 0.0003  # V/count: 16 bit over +-10 V
DAC_BITS = 16
INTEGRATOR_LIMIT = 32767.0  # DAC counts
AMPLIFIER_GAIN = 10.0 / 7.0  # A/V
TORQUE_CONSTANT = 16.8 / 16.0 * LB_IN  # N.m/A (paper: 16.8/16 lb.in/A)
ENCODER_RESOLUTION = 636.62  # count/rad, 1000 lines x4
TRAVEL_PER_COUNT = 0.57755 * MIL  # m of track per encoder count (paper: 0.57755 mil)


def pid_coefficients(gain_convention: str, kp: float, kd: float, ki: float, sample_time: float) -> tuple:
    """The PID law's coefficients under a gain convention (SPEC section 3): ``(p, d, i)`` in

        u_k = p * e_k + d * (e_k - e_{k-1}) + I_k,    I_k = clamp(I_{k-1} + i * e_k)

    galil: ``(4 KP, 4 KD/T, KI/2)``; textbook: ``(KP, KD/T, KI T)``.
    """
    if gain_convention == "galil":
        return 4.0 * kp, 4.0 * kd / sample_time, 0.5 * ki
    if gain_convention == "textbook":
        return kp, kd / sample_time, ki * sample_time
    raise ValueError(f"gain convention {gain_convention!r}: expected one of {', '.join(GAIN_CONVENTIONS)}")


def nearest_integer(x: float) -> int:
    """Nearest integer, halves rounded away from zero (a symmetric quantiser).

    ``floor(|x| + 0.5)`` would be wrong next to a half (0.49999999999999994 + 0.5 rounds to 1.0);
    the fractional part ``|x| - floor(|x|)`` is exact, so it is compared instead.
    """
    magnitude = abs(x)
    whole = math.floor(magnitude)
    n = int(whole) + (1 if magnitude - whole >= 0.5 else 0)
    return -n if x < 0 else n


def servo_sample(
    position_command: float, theta: float, previous_error: float, integral: float, *law, **named
) -> tuple:
    """One sample of the PID + DAC chain.

    Parameters
    ----------
    position_command : float
        Commanded track position at the sample instant [m].
    theta : float
        Motor angle at the sample instant [rad].
    previous_error, integral : float
        Controller state: e_{k-1} [counts] and the integral term I_{k-1} [DAC counts].
    *law, **named
        The parameters of :func:`servo_law` (:data:`LAW_PARAMETERS`), by position or by name, as
        the FMU parameters of the same names.

    Returns
    -------
    tuple
        ``(encoder_counts, error, integral, dac_counts)``: y_k (int), e_k (float, counts),
        I_k (float, DAC counts) and the DAC output (int, counts).
    """
    return servo_update(position_command, theta, previous_error, integral, servo_law(*law, **named))


#: the parameters of the law, in the order :func:`servo_law` takes them (the FMU's of the same names)
LAW_PARAMETERS = ("sample_time", "kp", "kd", "ki", "gain_convention", "integrator_limit", "dac_bits",
                  "encoder_resolution", "travel_per_count")  # fmt: skip


def servo_law(
    sample_time: float,
    kp: float,
    kd: float,
    ki: float,
    gain_convention: str,
    integrator_limit: float,
    dac_bits: int,
    encoder_resolution: float,
    travel_per_count: float,
) -> tuple:
    """What :func:`servo_update` takes of the parameters, worked out once for a run:
    ``(p, d, i, integrator_limit, dac_low, dac_high, encoder_resolution, travel_per_count)``."""
    p_gain, d_gain, i_gain = pid_coefficients(gain_convention, kp, kd, ki, sample_time)
    low, high = -(2 ** (dac_bits - 1)), 2 ** (dac_bits - 1) - 1
    return p_gain, d_gain, i_gain, integrator_limit, low, high, encoder_resolution, travel_per_count


def servo_update(position_command: float, theta: float, previous_error: float, integral: float, law: tuple):
    """:func:`servo_sample` with the parameters as :func:`servo_law` gives them: the law itself
    (the slave calls it at every sample, with ``law`` from its parameters at initialization)."""
    p_gain, d_gain, i_gain, limit, low, high, encoder_resolution, travel_per_count = law
    encoder_counts = nearest_integer(theta * encoder_resolution)
    error = position_command / travel_per_count - encoder_counts
    integral = integral + i_gain * error  # clamped to +-limit (a NaN passes, as through min and max)
    integral = -limit if integral < -limit else limit if integral > limit else integral
    u = p_gain * error + d_gain * (error - previous_error) + integral
    dac_counts = nearest_integer(low if u < low else high if u > high else u)
    return encoder_counts, error, integral, dac_counts


class ServoChain(RobotrackSlave):
    """PID + 16-bit DAC + amplifier + encoder of the robot track's motion controller, sampled."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = (
        "Sampled PID + DAC + current amplifier + encoder (Galil-type controller). Any communication "
        "step: a doStep from t to t+h takes every sample instant k*sample_time in [t, t+h) in order "
        "with the inputs held as set before it; the measured outputs are those of the last sample, "
        "torque, current and voltage the mean of what the samples applied over the step (for "
        "h > sample_time the feedback is then sampled every h)"
    )

    units = {
        "sample_time": ("s", None),
        "kp": ("1", None),
        "kd": ("s", None),
        "ki": ("1", None),
        "integrator_limit": ("1", None),
        "dac_gain": ("V", None),
        "amplifier_gain": ("A/V", None),
        "torque_constant": ("N.m/A", "lb.in/A"),
        "encoder_resolution": ("1/rad", None),
        "travel_per_count": ("m", "mil"),
        "position_command": ("m", "in"),
        "theta": ("rad", None),
        "torque": ("N.m", "lb.in"),
        "voltage": ("V", None),
        "current": ("A", None),
        "error_counts": ("1", None),
        "measured_position": ("m", "in"),
    }
    # No output changes when an input is set at a communication point: the inputs are sampled
    # inside doStep only (FMI 2.0 ModelStructure: the dependencies hold "at Communication Points"
    # for co-simulation).
    output_names = (
        "torque",
        "encoder_counts",
        "dac_counts",
        "voltage",
        "current",
        "error_counts",
        "measured_position",
    )
    output_dependencies = {name: [] for name in output_names}
    # Before the first sample the chain outputs zero: no initial output depends on anything.
    initial_dependencies = {name: [] for name in output_dependencies}
    # the gains an operator may change during a run (FMI 2.0 variability "tunable"), and their lower
    # bounds (the model description's min; problems() checks the same)
    tunable = ("kp", "kd", "ki")
    minimums = {"kp": 0.0, "kd": 0.0, "ki": 0.0}
    # _law: the parameters as the law takes them (servo_law), worked out at initialization and again
    # when a tunable gain changes; _gains: the (kp, kd, ki) it was worked out from
    internal_state = ("_next_sample", "_start_time", "_previous_error", "_integral", "_told_macro_step",
                      "_law", "_gains")  # fmt: skip

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.sample_time = SAMPLE_TIME
        self.kp = DEFAULT_GAINS["kp"]  # paper, original gains
        self.kd = DEFAULT_GAINS["kd"]
        self.ki = DEFAULT_GAINS["ki"]
        self.gain_convention = "galil"
        self.integrator_limit = INTEGRATOR_LIMIT
        self.dac_gain = DAC_GAIN
        self.dac_bits = DAC_BITS
        self.amplifier_gain = AMPLIFIER_GAIN
        self.torque_constant = TORQUE_CONSTANT
        self.encoder_resolution = ENCODER_RESOLUTION
        self.travel_per_count = TRAVEL_PER_COUNT
        self.position_command = 0.0
        self.theta = 0.0
        self.torque = 0.0
        self.encoder_counts = 0
        self.dac_counts = 0
        self.voltage = 0.0
        self.current = 0.0
        self.error_counts = 0.0
        self.measured_position = 0.0
        self._next_sample = 0
        self._start_time = 0.0
        self._previous_error = 0.0
        self._integral = 0.0
        self._told_macro_step = False
        self._law = ()
        self._gains = ()

        self.parameter(Real, "sample_time", "Controller sample time T")
        self.parameter(
            Real, "kp", "Proportional gain KP (paper: 320); tunable: acts from the next doStep", True
        )
        self.parameter(
            Real,
            "kd",
            "Derivative gain KD in seconds (paper: 0.96, retuned 1.92); a Galil KD register value "
            "KD_reg corresponds to kd = KD_reg * sample_time; tunable: acts from the next doStep",
            True,
        )
        self.parameter(
            Real,
            "ki",
            "Integral gain KI (paper: 1.5); per sample under galil, 1/s under textbook; tunable: acts "
            "from the next doStep",
            True,
        )
        self.parameter(String, "gain_convention", "PID law: 'galil' (4*KP, 4*KD/T, KI/2) or 'textbook'")
        self.parameter(Real, "integrator_limit", "Clamp on the integral term, DAC counts")
        self.parameter(Real, "dac_gain", "DAC output voltage per count (paper: 0.0003 V)")
        self.parameter(Integer, "dac_bits", "DAC resolution; counts clip at [-2^(bits-1), 2^(bits-1)-1]")
        self.parameter(Real, "amplifier_gain", "Current amplifier gain (paper: 10/7 A/V)")
        self.parameter(Real, "torque_constant", "Motor torque constant (paper: 16.8/16 lb.in/A)")
        self.parameter(Real, "encoder_resolution", "Encoder counts per motor radian (paper: 636.62)")
        self.parameter(Real, "travel_per_count", "Track travel per encoder count (paper: 0.57755 mil)")
        self.input(Real, "position_command", "Commanded track position, sampled at each sample instant")
        self.input(Real, "theta", "Motor angle, sampled (encoder) at each sample instant")
        self.output(
            Real,
            "torque",
            "Motor torque the servo applied over the last communication step, its mean (the impulse "
            "divided by the step): the last sample's torque whenever no sample changed it within the step",
        )
        self.output(Integer, "encoder_counts", "Encoder reading y_k at the last sample")
        self.output(Integer, "dac_counts", "DAC output u_k after clipping and rounding, at the last sample")
        self.output(Real, "voltage", "DAC output voltage over the last communication step, its mean")
        self.output(Real, "current", "Amplifier output current over the last communication step, its mean")
        self.output(
            Real, "error_counts", "Following error e_k = r_k - y_k at the last sample, encoder counts"
        )
        # registered last, so that the value references of the variables before it stay as they were
        self.output(
            Real,
            "measured_position",
            "Track position the encoder reads at the last sample: encoder_counts * travel_per_count",
        )

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_time = float(start_time)

    def problems(self):
        problems = [
            check_parameter("sample_time", self.sample_time, 0.0, inclusive=False),
            check_parameter("kp", self.kp, 0.0, inclusive=True),
            check_parameter("kd", self.kd, 0.0, inclusive=True),
            check_parameter("ki", self.ki, 0.0, inclusive=True),
            check_parameter("integrator_limit", self.integrator_limit, 0.0, inclusive=True),
            check_parameter("dac_gain", self.dac_gain, 0.0, inclusive=False),
            check_parameter("amplifier_gain", self.amplifier_gain, 0.0, inclusive=False),
            check_parameter("torque_constant", self.torque_constant, 0.0, inclusive=False),
            check_parameter("encoder_resolution", self.encoder_resolution, 0.0, inclusive=False),
            check_parameter("travel_per_count", self.travel_per_count, 0.0, inclusive=False),
            check_choice("gain_convention", self.gain_convention, GAIN_CONVENTIONS),
        ]
        if not 2 <= self.dac_bits <= 32:
            problems.append(f"parameter dac_bits = {self.dac_bits!r} is out of range: it must be in [2, 32]")
        return problems

    def start(self):
        self._law = servo_law(*(getattr(self, name) for name in LAW_PARAMETERS))
        self._gains = (self.kp, self.kd, self.ki)
        self._next_sample = 0
        self._previous_error = 0.0
        self._integral = 0.0
        self.torque = self.voltage = self.current = self.error_counts = self.measured_position = 0.0
        self.encoder_counts = self.dac_counts = 0

    def retune(self, current_time):
        """A tunable gain changed since the law was worked out: check the gains as at
        initialization, then work the law's ``(p, d, i)`` out again (the rest of it is fixed)."""
        problems = [check_parameter(name, getattr(self, name), 0.0, inclusive=True) for name in self.tunable]
        problems = [f"at t = {current_time!r} s: {problem}" for problem in problems if problem]
        if problems:
            self.fail(*problems)
        pid = pid_coefficients(self.gain_convention, self.kp, self.kd, self.ki, self.sample_time)
        self._law = (*pid, *self._law[3:])
        self._gains = (self.kp, self.kd, self.ki)

    def step(self, current_time, step_size):
        gains = self._gains
        if self.kp != gains[0] or self.kd != gains[1] or self.ki != gains[2]:
            self.retune(current_time)
        T = self.sample_time
        end = current_time + step_size
        tolerance = instant_tolerance(T, current_time, end)
        instant = self._start_time + self._next_sample * T
        held = self.dac_counts  # the count in effect when the step begins
        if instant >= end - tolerance:
            mean = held  # no sample instant in [t, t + h): the DAC held its count over the step
        else:
            if not (math.isfinite(self.position_command) and math.isfinite(self.theta)):
                self.fail(
                    f"input position_command = {self.position_command!r} m, theta = {self.theta!r} rad "
                    f"at t = {current_time!r} s: inputs must be finite numbers"
                )
            if not self._told_macro_step and step_size > T + tolerance:
                self._told_macro_step = True
                self.log(
                    f"{self.instance_name}: communication step {step_size!r} s > sample_time {T!r} s: each "
                    "step takes every sample instant in it with the inputs held, so the loop's feedback is "
                    "sampled every communication step, not every sample; torque, current and voltage are "
                    "the mean of what the samples applied over the step (said once per instance)",
                    Fmi2Status.warning,
                )
            # the step's segments: the count in effect from `since`, up to each sample instant
            impulse, since, seen, differ = 0.0, current_time, None, False  # impulse: DAC count-seconds
            while instant < end - tolerance:
                counts, error, integral, dac = servo_update(
                    self.position_command, self.theta, self._previous_error, self._integral, self._law
                )
                begin = instant if instant > current_time else current_time
                if begin - since > tolerance:  # the count before this instant applied for a while
                    impulse += held * (begin - since)
                    differ = differ or (seen is not None and seen != held)
                    seen = held
                since, held = begin, dac
                self._next_sample += 1
                self._previous_error, self._integral = error, integral
                self.encoder_counts, self.error_counts, self.dac_counts = counts, error, dac
                instant = self._start_time + self._next_sample * T
            impulse += held * (end - since)  # the last sample's count, to the end of the step
            differ = differ or (seen is not None and seen != held)
            mean = impulse / step_size if differ else held  # one count throughout: exactly it
        self.voltage = mean * self.dac_gain
        self.current = self.voltage * self.amplifier_gain
        self.torque = self.current * self.torque_constant
        self.measured_position = self.encoder_counts * self.travel_per_count
        return True
