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

``clamp`` limits the integral term to +-integrator_limit DAC counts (anti-windup), ``nint`` is
the nearest integer with halves rounded away from zero. The "galil" convention takes ``kd`` in
seconds; a real Galil controller's KD register value ``KD_reg`` (a per-sample difference gain)
corresponds to ``kd = KD_reg * sample_time``.

Co-simulation semantics: the inputs are sampled at the start of a ``doStep`` that begins on a
sample instant, and the outputs after that ``doStep`` hold the new sample's values until the
next sample instant (a zero-order hold). The communication step may be the sample time or an
integer fraction of it. A step that would cross a sample instant (in particular one larger than
the sample time) is refused with fmi2Discard and a logged message, the state left untouched.

Units: SI at every port (m, rad, N.m, V, A); counts are dimensionless.
Runtime: standard library only.
"""

import math

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
MIL = 25.4e-6  # m

GAIN_CONVENTIONS = ("galil", "textbook")
_TIME_TOLERANCE = 1e-9  # fraction of the sample time within which two instants are equal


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
    position_command: float,
    theta: float,
    previous_error: float,
    integral: float,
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
    """One sample of the PID + DAC chain.

    Parameters
    ----------
    position_command : float
        Commanded track position at the sample instant [m].
    theta : float
        Motor angle at the sample instant [rad].
    previous_error, integral : float
        Controller state: e_{k-1} [counts] and the integral term I_{k-1} [DAC counts].
    sample_time, kp, kd, ki, gain_convention, integrator_limit, dac_bits, encoder_resolution,
    travel_per_count
        As the FMU parameters of the same names.

    Returns
    -------
    tuple
        ``(encoder_counts, error, integral, dac_counts)``: y_k (int), e_k (float, counts),
        I_k (float, DAC counts) and the DAC output (int, counts).
    """
    encoder_counts = nearest_integer(theta * encoder_resolution)
    error = position_command / travel_per_count - encoder_counts
    if gain_convention == "galil":
        p_gain, d_gain, i_increment = 4.0 * kp, 4.0 * kd / sample_time, 0.5 * ki * error
    else:
        p_gain, d_gain, i_increment = kp, kd / sample_time, ki * sample_time * error
    integral = min(max(integral + i_increment, -integrator_limit), integrator_limit)
    u = p_gain * error + d_gain * (error - previous_error) + integral
    low, high = -(2 ** (dac_bits - 1)), 2 ** (dac_bits - 1) - 1
    dac_counts = nearest_integer(min(max(u, low), high))
    return encoder_counts, error, integral, dac_counts


def check_parameter(name: str, value: float, minimum: float, inclusive: bool) -> str:
    """Return an error message if ``value`` is not finite or below its bound, else ''."""
    relation = ">=" if inclusive else ">"
    allowed = "a finite number" if minimum == -math.inf else f"a finite number {relation} {minimum!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"parameter {name} = {value!r} is not a finite number: it must be {allowed}"
    if (inclusive and value < minimum) or (not inclusive and value <= minimum):
        return f"parameter {name} = {value!r} is out of range: it must be {relation} {minimum!r}"
    return ""


class ServoChain(Fmi2Slave):
    """PID + 16-bit DAC + amplifier + encoder of the robot track's motion controller, sampled."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = "Sampled PID + DAC + current amplifier + encoder (Galil-type controller)"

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
    }
    # The outputs follow the inputs sampled at the start of the same step (direct feedthrough
    # at a sample instant, held in between).
    output_dependencies = {
        name: ["position_command", "theta"]
        for name in ("torque", "encoder_counts", "dac_counts", "voltage", "current", "error_counts")
    }
    # Before the first sample the chain outputs zero: no initial output depends on anything.
    initial_dependencies = {name: [] for name in output_dependencies}
    internal_state = ("_next_sample", "_start_time", "_previous_error", "_integral")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.sample_time = 1e-3
        self.kp = 320.0  # paper, original gains
        self.kd = 0.96
        self.ki = 1.5
        self.gain_convention = "galil"
        self.integrator_limit = 32767.0
        self.dac_gain = 0.0003  # V/count
        self.dac_bits = 16
        self.amplifier_gain = 10.0 / 7.0  # A/V
        self.torque_constant = 16.8 / 16.0 * LB_IN  # N.m/A
        self.encoder_resolution = 636.62  # count/rad
        self.travel_per_count = 0.57755 * MIL  # m/count
        self.position_command = 0.0
        self.theta = 0.0
        self.torque = 0.0
        self.encoder_counts = 0
        self.dac_counts = 0
        self.voltage = 0.0
        self.current = 0.0
        self.error_counts = 0.0
        self._next_sample = 0
        self._start_time = 0.0
        self._previous_error = 0.0
        self._integral = 0.0

        def parameter(variable_type, name, description):
            self.register_variable(
                variable_type(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    description=description,
                )
            )

        parameter(Real, "sample_time", "Controller sample time T")
        parameter(Real, "kp", "Proportional gain KP (paper, original: 320)")
        parameter(
            Real,
            "kd",
            "Derivative gain KD in seconds (paper: 0.96, retuned 1.92); a Galil KD register value "
            "KD_reg corresponds to kd = KD_reg * sample_time",
        )
        parameter(Real, "ki", "Integral gain KI (paper: 1.5); per sample under galil, 1/s under textbook")
        parameter(String, "gain_convention", "PID law: 'galil' (4*KP, 4*KD/T, KI/2) or 'textbook'")
        parameter(Real, "integrator_limit", "Clamp on the integral term, DAC counts")
        parameter(Real, "dac_gain", "DAC output voltage per count (paper: 0.0003 V)")
        parameter(Integer, "dac_bits", "DAC resolution; counts clip at [-2^(bits-1), 2^(bits-1)-1]")
        parameter(Real, "amplifier_gain", "Current amplifier gain (paper: 10/7 A/V)")
        parameter(Real, "torque_constant", "Motor torque constant (paper: 16.8/16 lb.in/A)")
        parameter(Real, "encoder_resolution", "Encoder counts per motor radian (paper: 636.62)")
        parameter(Real, "travel_per_count", "Track travel per encoder count (paper: 0.57755 mil)")
        self.register_variable(
            Real("position_command", causality=Fmi2Causality.input, description="Commanded track position")
        )
        self.register_variable(Real("theta", causality=Fmi2Causality.input, description="Motor angle"))

        def output(variable_type, name, description):
            self.register_variable(
                variable_type(
                    name,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.discrete,
                    description=description,
                )
            )

        output(Real, "torque", "Motor torque, held between samples")
        output(Integer, "encoder_counts", "Encoder reading y_k at the last sample")
        output(Integer, "dac_counts", "DAC output u_k after clipping and rounding")
        output(Real, "voltage", "DAC output voltage")
        output(Real, "current", "Amplifier output current")
        output(Real, "error_counts", "Following error e_k = r_k - y_k, encoder counts")

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_time = float(start_time)

    def exit_initialization_mode(self):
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
        ]
        if self.gain_convention not in GAIN_CONVENTIONS:
            problems.append(
                f"parameter gain_convention = {self.gain_convention!r} is not one of "
                f"{', '.join(repr(c) for c in GAIN_CONVENTIONS)}"
            )
        if not 2 <= self.dac_bits <= 32:
            problems.append(f"parameter dac_bits = {self.dac_bits!r} is out of range: it must be in [2, 32]")
        problems = [p for p in problems if p]
        for problem in problems:
            self.log(f"{self.instance_name}: {problem}", Fmi2Status.error)
        if problems:
            raise ValueError("; ".join(problems))

    def _refuse(self, message):
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False

    def do_step(self, current_time, step_size):
        T = self.sample_time
        tolerance = _TIME_TOLERANCE * T
        sample_instant = self._start_time + self._next_sample * T
        sampling = current_time >= sample_instant - tolerance
        next_instant = sample_instant + T if sampling else sample_instant
        if current_time + step_size > next_instant + tolerance:
            return self._refuse(
                f"communication step {step_size!r} s from t = {current_time!r} s crosses the "
                f"sample instant {next_instant!r} s: the step must be sample_time = {T!r} s or "
                "an integer fraction of it"
            )
        if not sampling:
            return True
        if not (math.isfinite(self.position_command) and math.isfinite(self.theta)):
            return self._refuse(
                f"input position_command = {self.position_command!r} m, theta = {self.theta!r} rad "
                f"at t = {current_time!r} s: inputs must be finite numbers"
            )
        counts, error, integral, dac = servo_sample(
            self.position_command,
            self.theta,
            self._previous_error,
            self._integral,
            T,
            self.kp,
            self.kd,
            self.ki,
            self.gain_convention,
            self.integrator_limit,
            self.dac_bits,
            self.encoder_resolution,
            self.travel_per_count,
        )
        self._next_sample += 1
        self._previous_error, self._integral = error, integral
        self.encoder_counts, self.error_counts, self.dac_counts = counts, error, dac
        self.voltage = dac * self.dac_gain
        self.current = self.voltage * self.amplifier_gain
        self.torque = self.current * self.torque_constant
        return True

    def _get_fmu_state(self):
        # pythonfmu saves registered variables only: add the internal state.
        state = super()._get_fmu_state()
        state.update((name, getattr(self, name)) for name in self.internal_state)
        return state
