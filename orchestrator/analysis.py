"""Parameter determination and root-cause analysis of the robot track (paper, sections 3 and 5).

Parameter determination, as the paper did it:

- the inertia ``a1`` from Table I with eq. (4), the weight ``m`` turned into mass with
  g = 386.09 in/s^2 (SPEC section 1)::

      a1 = I0 + (I1 + I2) (r0/r1)^2 + (m/g) r2^2 (r0/r1)^2

- the breakaway test: the motor torque is ramped slowly until the track moves, at points along
  the track and in both directions; the static friction of a direction is the average. Here it
  is a simulated experiment through the FMUs: the servo chain with ``kp = kd = 0`` and a
  command held a fixed distance away is an integrator, so its DAC output (and the torque) rises
  by the same step every sample; the breakaway torque is the torque held over the first step
  after which the plant's speed is not zero;
- the constant-speed test: a slow move (5000 counts/s in the paper), the motor torque averaged
  over a stretch at constant speed (10000 to 12000 counts), minus the static friction, over the
  speed, gives ``a2`` (eq. 3 with ``theta'' = 0``).

Root-cause analysis with python-control. The loop, from the DAC input to the encoder count::

    L(s) = C(s) * K * G(s),    G(s) = 1 / (s (a1 s + a2)),
    K = dac_gain [V/count] * amplifier_gain [A/V] * torque_constant [N.m/A] * encoder [count/rad]

with the PID law of SPEC section 3, continuous and sampled at T (the plant with a zero-order
hold, the controller as the difference equation the servo runs; the torque is held from the
sample on, no computation delay)::

    galil      C(s) = 4 KP + 4 KD s + (KI/2)/T / s
               C(z) = 4 KP + (4 KD/T)(1 - 1/z) + (KI/2) z/(z - 1)
    textbook   C(s) = KP + KD s + KI / s
               C(z) = KP + (KD/T)(1 - 1/z) + KI T z/(z - 1)

The closed-loop poles are the roots of ``den_C den_G + K num_G num_C``; the natural frequency
and damping ratio of a sampled pole ``z`` are those of ``s = ln(z)/T``. The root locus over one
gain ``g`` (KP or KD) writes ``num_C = n_rest + g * n_unit`` and follows the roots of
``(den_C den_G + K num_G n_rest) + g * (K num_G n_unit)``.

Units: SI (kg.m^2, N.m.s/rad, N.m, rad, m, s); counts are dimensionless. The paper's units
(lb.in, in) only where a function says so (Table I, the paper's own figures).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType

import control
import numpy as np
from scipy.optimize import brentq

from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_INERTIA

from .catalogue import resolve_fmus
from .master import Result, parameter_values, simulate
from .system import Component, Experiment, System, default_system, model_info

LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
INCH = 0.0254  # m
GRAVITY_IN = 386.09  # in/s^2, weight to mass (SPEC section 1)
CRITICAL_DAMPING = 1.0 / math.sqrt(2.0)  # the paper's "critical damping ratio region: 0.707"
BREAKAWAY_OFFSET = 10000.0  # counts between the command and the track in the breakaway test


@dataclass(frozen=True)
class TableI:
    """The paper's Table I (physical parameters of the robot track), in the paper's units."""

    weight: float = 68.0  # m [lb], robot plus platform
    r0: float = 0.4425  # in, motor pulley
    r1: float = 1.52  # in, pulley 1
    r2: float = 1.263  # in, pulley 2 (track belt)
    i0: float = 0.00187  # lb.in.s^2, motor pulley (and rotor)
    i1: float = 0.00125  # lb.in.s^2
    i2: float = 0.00125  # lb.in.s^2


@dataclass(frozen=True)
class PaperFigures:
    """The figures the paper prints, in its units, each with its source."""

    a1_direct: float = 0.0291  # lb.in.s^2, "Overall inertial a1", from Table I with eq. (4)
    a1_identified: float = 0.028  # lb.in.s^2, system identification (PEM)
    a2_identified: float = 0.0057  # lb.in.s/rad, system identification
    a2_forward: float = 0.032  # lb.in.s/rad, constant-speed test
    a2_backward: float = 0.019  # lb.in.s/rad, "The a2 for backward motion is about 0.019"
    friction_forward: float = 0.56  # lb.in, breakaway test, average forward
    friction_backward: float = 0.76  # lb.in, average backward
    friction_average: float = 0.66  # lb.in, m_f
    friction_peak: float = 0.855  # lb.in, backward at 12.2 in, "as big as 0.855"
    friction_peak_location: float = 12.2  # in
    a2_with_peak_friction: float = 0.0058  # lb.in.s/rad, "results in a a2 value about 0.0058"
    test_speed: float = 5000.0  # counts/s, constant-speed test
    test_acceleration_end: float = 7000.0  # counts, "The acceleration phase ends after 7,000"
    test_window: tuple = (10000.0, 12000.0)  # counts, torque averaged "between 10,000 and 12,000"
    test_torque: float = 0.901  # lb.in, M_m, the average motor torque
    test_damping_torque: float = 0.241  # lb.in, "M = M_m + M_f = 0.241"
    travel_per_count: float = 0.57755  # mil/count
    encoder_resolution: float = 636.62  # count/rad, "1000 lines x4"
    dac_gain: float = 0.0003  # V/count, 16 bit over +-10 V
    damping_ratio: float = 0.16  # "The damping ratio is about 0.16", original gains


PAPER = PaperFigures()
TABLE_I = TableI()


#: TrackPlant's friction of the paper's Figure 4 (the breakaway torque along the track, both
#: directions), from the figures the paper prints, to their two digits: the direction split of
#: 0.56 / 0.76 lb.in is an asymmetry (b - f)/(b + f) = 0.20 / 1.32 = 0.15; the location
#: dependence is a sine, ``1 + ripple sin(2 pi x / period)``, of amplitude 0.855 / 0.76 - 1 = 0.12
#: (the backward peak, "as big as 0.855" lb.in at 12.2 in, against the backward average). The
#: sine and its period, 5 in, are an assumption: Figure 4's profile is not in the text (its points
#: are one inch apart). With this period the backward maxima, 0.850 lb.in, lie at 1.25, 6.25,
#: 11.25 and 16.25 in, the paper's one at 12.2 in. The identification log
#: (:mod:`orchestrator.record`) and the report (:mod:`orchestrator.reproduce`) both use this one.
FIGURE_4_FRICTION = MappingProxyType(
    {"friction_asymmetry": 0.15, "friction_ripple": 0.12, "friction_ripple_period": 5.0 * INCH}
)


# --- parameter determination: arithmetic ---------------------------------------------------------


def inertia_from_table(table: TableI = TABLE_I, gravity: float = GRAVITY_IN) -> float:
    """``a1`` from Table I with eq. (4), in lb.in.s^2.

    Parameters
    ----------
    table
        The paper's Table I.
    gravity
        Standard gravity in in/s^2, to turn the weight (lb) into mass (lb.s^2/in).

    Returns
    -------
    float
        ``I0 + (I1 + I2)(r0/r1)^2 + (m/g) r2^2 (r0/r1)^2`` [lb.in.s^2].
    """
    ratio = (table.r0 / table.r1) ** 2
    return table.i0 + (table.i1 + table.i2) * ratio + table.weight / gravity * table.r2**2 * ratio


@dataclass(frozen=True)
class InertiaGap:
    """What Table I gives against what the paper prints, and what would close the gap alone."""

    computed: float  # lb.in.s^2, eq. (4) on Table I
    printed: float  # lb.in.s^2, the paper's a1
    weight_needed: float  # lb: the weight m that alone gives the printed a1
    r2_needed: float  # in: the radius r2 that alone gives it
    pulleys_unreduced: float  # lb.in.s^2: eq. (4) with I1 + I2 not reduced by (r0/r1)^2
    rotor_inertia_needed: float  # lb.in.s^2: the extra inertia on the motor shaft that closes it

    @property
    def relative(self) -> float:
        """(printed - computed) / computed."""
        return self.printed / self.computed - 1.0


def inertia_gap(table: TableI = TABLE_I, printed: float = PAPER.a1_direct) -> InertiaGap:
    """Quantify the gap between eq. (4) on Table I and the paper's printed ``a1`` (lb.in.s^2)."""
    computed = inertia_from_table(table)
    ratio = (table.r0 / table.r1) ** 2
    load = computed - table.i0 - (table.i1 + table.i2) * ratio  # the (m/g) r2^2 (r0/r1)^2 term
    needed_load = load + printed - computed
    return InertiaGap(
        computed=computed,
        printed=printed,
        weight_needed=table.weight * needed_load / load,
        r2_needed=table.r2 * math.sqrt(needed_load / load),
        pulleys_unreduced=table.i0 + table.i1 + table.i2 + load,
        rotor_inertia_needed=printed - computed,
    )


def damping_from_constant_speed(torque: float, friction: float, speed: float) -> float:
    """``a2 = (M_m - m_f) / theta'`` (eq. 3 at zero acceleration), any consistent units.

    Parameters
    ----------
    torque
        Average motor torque over the constant-speed stretch (magnitude).
    friction
        Static (= Coulomb) friction torque subtracted (magnitude).
    speed
        Motor speed over the stretch [rad/s] (magnitude).
    """
    if not speed > 0.0:
        raise ValueError(f"speed = {speed!r} rad/s must be > 0")
    return (torque - friction) / speed


# --- the servo chain as the analysis sees it -----------------------------------------------------


@dataclass(frozen=True)
class Chain:
    """The plant and the servo chain's constants, SI (SPEC section 2 by default)."""

    inertia: float = DEFAULT_INERTIA  # a1, kg.m^2
    damping: float = DEFAULT_DAMPING  # a2, N.m.s/rad
    dac_gain: float = 0.0003  # V/count
    amplifier_gain: float = 10.0 / 7.0  # A/V
    torque_constant: float = 16.8 / 16.0 * LB_IN  # N.m/A
    encoder_resolution: float = 636.62  # count/rad
    sample_time: float = 1e-3  # s

    @property
    def torque_per_count(self) -> float:
        """Motor torque per DAC count [N.m]."""
        return self.dac_gain * self.amplifier_gain * self.torque_constant

    @property
    def loop_gain(self) -> float:
        """``K``: DAC count -> torque -> (through G) rad -> encoder count [N.m/rad per count]."""
        return self.torque_per_count * self.encoder_resolution


@dataclass(frozen=True)
class Gains:
    """PID gains and their convention (SPEC section 3); ``kd`` in seconds."""

    kp: float
    kd: float
    ki: float
    convention: str = "galil"

    def __post_init__(self):
        if self.convention not in ("galil", "textbook"):
            raise ValueError(f"gain convention {self.convention!r}: expected 'galil' or 'textbook'")


ORIGINAL = Gains(kp=320.0, kd=0.96, ki=1.5)  # paper, "Parameter determination"
RETUNED = Gains(kp=320.0, kd=1.92, ki=1.5)  # paper, "the new parameters ... double the KD"
DEFAULT_CHAIN = Chain()


def system_parameters(system: System, build_dir: Path | None = None) -> dict[str, dict[str, object]]:
    """Every parameter of every component as it would run: the FMUs' start values, overridden.

    The FMUs are built if needed; nothing is instantiated.
    """
    models = {name: model_info(path) for name, path in resolve_fmus(system, build_dir).items()}
    return parameter_values(system, models)


def chain_from_system(system: System, build_dir: Path | None = None) -> tuple[Chain, Gains]:
    """The :class:`Chain` and :class:`Gains` of a robot-track system, read from its FMUs.

    The plant's ``inertia`` is the rigid one; a plant without it (the compliant plant) is
    taken at its rigid limit, ``J + (m_p + m_a) lead^2``.
    """
    parameters = system_parameters(system, build_dir)
    servo, plant = parameters["servo"], parameters["plant"]
    if "inertia" in plant:
        inertia = plant["inertia"]
    else:
        inertia = plant["motor_inertia"] + (plant["platform_mass"] + plant["arm_mass"]) * plant["lead"] ** 2
    chain = Chain(
        inertia=inertia,
        damping=plant["damping"],
        dac_gain=servo["dac_gain"],
        amplifier_gain=servo["amplifier_gain"],
        torque_constant=servo["torque_constant"],
        encoder_resolution=servo["encoder_resolution"],
        sample_time=servo["sample_time"],
    )
    gains = Gains(servo["kp"], servo["kd"], servo["ki"], servo["gain_convention"])
    return chain, gains


# --- root-cause analysis -------------------------------------------------------------------------


def _controller_parts(convention: str, sample_time: float, sampled: bool) -> dict[str, np.ndarray]:
    """Numerators of the P, D and I parts per unit gain over the common denominator ``den``.

    Continuous: over ``s``. Sampled: over ``z (z - 1)``.
    """
    T = sample_time
    four = 4.0 if convention == "galil" else 1.0
    integral = 0.5 if convention == "galil" else T  # per-sample increment per unit KI
    if not sampled:
        return {
            "kp": four * np.array([1.0, 0.0]),
            "kd": four * np.array([1.0, 0.0, 0.0]),
            "ki": np.array([integral / T]),
            "den": np.array([1.0, 0.0]),
        }
    return {
        "kp": four * np.array([1.0, -1.0, 0.0]),  # 4 KP z (z - 1)
        "kd": four / T * np.array([1.0, -2.0, 1.0]),  # (4 KD/T)(1 - 1/z) -> (z - 1)^2
        "ki": integral * np.array([1.0, 0.0, 0.0]),  # (KI/2) z/(z - 1) -> z^2
        "den": np.array([1.0, -1.0, 0.0]),
    }


def _plant_polynomials(chain: Chain, sampled: bool) -> tuple[np.ndarray, np.ndarray]:
    plant = control.tf([1.0], [chain.inertia, chain.damping, 0.0])
    if sampled:
        plant = control.c2d(plant, chain.sample_time, method="zoh")
    return np.atleast_1d(plant.num[0][0]), np.atleast_1d(plant.den[0][0])


def _polyadd(*polynomials: np.ndarray) -> np.ndarray:
    size = max(len(p) for p in polynomials)
    return sum(np.pad(p, (size - len(p), 0)) for p in polynomials)


def _split_gain(gains: Gains, chain: Chain, sampled: bool, vary: str | None):
    """(rest, unit) numerators of the controller: num_C = rest + value(vary) * unit."""
    parts = _controller_parts(gains.convention, chain.sample_time, sampled)
    values = {"kp": gains.kp, "kd": gains.kd, "ki": gains.ki}
    rest = _polyadd(*(values[k] * parts[k] for k in ("kp", "kd", "ki") if k != vary))
    unit = parts[vary] if vary else np.zeros(1)
    return rest, unit, parts["den"]


def loop_transfer_function(gains: Gains, chain: Chain = DEFAULT_CHAIN, sampled: bool = False):
    """The loop ``L = C * K * G`` from the error in counts to the encoder count.

    Parameters
    ----------
    gains
        PID gains and convention.
    chain
        Plant and chain constants.
    sampled
        False: continuous ``L(s)``; True: ``L(z)`` at ``chain.sample_time``, plant with ZOH.

    Returns
    -------
    control.TransferFunction
    """
    rest, _, den_c = _split_gain(gains, chain, sampled, None)
    num_g, den_g = _plant_polynomials(chain, sampled)
    dt = chain.sample_time if sampled else 0
    return control.tf(chain.loop_gain * np.polymul(num_g, rest), np.polymul(den_c, den_g), dt)


#: relative size of the imaginary part below which a pole pair is a real pole split by rounding
SPLIT_TOLERANCE = 1e-12


def underdamped_poles(poles: np.ndarray, damping_ratios: np.ndarray) -> np.ndarray:
    """Indices of the underdamped pole pairs: of each pair, the pole with the positive imaginary part.

    A pair is underdamped when its imaginary part is more than rounding (``SPLIT_TOLERANCE`` times
    ``max(1, |p|)``, in the plane of the poles) and its damping ratio is below 1 (a pair whose
    ratio rounds to 1 is a real double pole). A sampled pole on the negative real axis, alone,
    oscillates at the Nyquist frequency but is no pair: it is not counted.
    """
    poles = np.asarray(poles, dtype=complex)
    split = poles.imag > SPLIT_TOLERANCE * np.maximum(1.0, np.abs(poles))
    return np.flatnonzero(split & (np.asarray(damping_ratios) < 1.0))


@dataclass(frozen=True)
class ClosedLoop:
    """Closed-loop poles of the servo loop and their natural frequencies and damping ratios.

    ``poles`` are in the s-plane (continuous) or the z-plane (sampled); ``natural_frequencies``
    [rad/s] and ``damping_ratios`` are those of ``s`` (``s = ln(z)/T`` when sampled).
    """

    gains: Gains
    sampled: bool
    poles: np.ndarray
    natural_frequencies: np.ndarray
    damping_ratios: np.ndarray

    @property
    def underdamped(self) -> np.ndarray:
        """Indices of the underdamped pole pairs, one pole of each: see :func:`underdamped_poles`."""
        return underdamped_poles(self.poles, self.damping_ratios)

    @property
    def dominant(self) -> int:
        """Index of the dominant mode: the least damped underdamped pair's pole with the positive
        imaginary part; the slowest pole if there is no underdamped pair."""
        underdamped = self.underdamped
        if underdamped.size:
            return int(underdamped[np.argmin(self.damping_ratios[underdamped])])
        return int(np.argmin(self.natural_frequencies))

    @property
    def damping_ratio(self) -> float:
        """Damping ratio of the dominant (least damped underdamped) pole pair."""
        return float(self.damping_ratios[self.dominant])

    @property
    def natural_frequency(self) -> float:
        """Natural frequency of the dominant pole pair [rad/s]."""
        return float(self.natural_frequencies[self.dominant])


def closed_loop(gains: Gains, chain: Chain = DEFAULT_CHAIN, sampled: bool = False) -> ClosedLoop:
    """Closed-loop poles, natural frequencies and damping ratios (``control.damp``)."""
    loop = loop_transfer_function(gains, chain, sampled)
    natural, damping, poles = control.damp(control.feedback(loop, 1), doprint=False)
    return ClosedLoop(gains, sampled, np.asarray(poles), np.asarray(natural), np.asarray(damping))


def s_plane(poles: np.ndarray, sample_time: float | None) -> np.ndarray:
    """Poles as s-plane values: ``ln(z)/T`` for sampled poles, unchanged when ``sample_time`` is None."""
    poles = np.asarray(poles, dtype=complex)
    return poles if sample_time is None else np.log(poles) / sample_time


@dataclass(frozen=True)
class RootLocus:
    """The closed-loop poles as one gain varies: ``loci[i]`` are the poles at ``gains[i]``."""

    parameter: str  # "kp" or "kd"
    gains: np.ndarray
    loci: np.ndarray  # (len(gains), number of poles), s- or z-plane
    sampled: bool
    fixed: Gains  # the other gains

    def damping_ratios(self, sample_time: float) -> np.ndarray:
        """Damping ratio of every locus point (``-Re(s)/|s|``)."""
        s = s_plane(self.loci, sample_time if self.sampled else None)
        magnitude = np.abs(s)
        return np.where(magnitude > 0, -s.real / np.where(magnitude > 0, magnitude, 1.0), 1.0)


def root_locus(
    vary: str, values: Sequence[float], gains: Gains, chain: Chain = DEFAULT_CHAIN, sampled: bool = False
) -> RootLocus:
    """Root locus over KP or KD (``vary``), the other gains as in ``gains`` (``control.root_locus_map``).

    The locus system is ``K num_G n_unit / (den_C den_G + K num_G n_rest)``, so that its
    closed loop at gain g has the poles of the servo loop with ``vary = g``.
    """
    if vary not in ("kp", "kd"):
        raise ValueError(f"vary = {vary!r}: expected 'kp' or 'kd'")
    rest, unit, den_c = _split_gain(gains, chain, sampled, vary)
    num_g, den_g = _plant_polynomials(chain, sampled)
    numerator = chain.loop_gain * np.polymul(num_g, unit)
    denominator = _polyadd(np.polymul(den_c, den_g), chain.loop_gain * np.polymul(num_g, rest))
    system = control.tf(numerator, denominator, chain.sample_time if sampled else 0)
    data = control.root_locus_map(system, np.asarray(values, dtype=float))
    return RootLocus(vary, np.asarray(data.gains), np.asarray(data.loci), sampled, gains)


def gain_for_damping(
    target: float,
    vary: str,
    gains: Gains,
    chain: Chain = DEFAULT_CHAIN,
    sampled: bool = False,
    factor: float = 1000.0,
) -> float | None:
    """The KP (decreasing from ``gains.kp``) or KD (increasing) at which the damping ratio is ``target``.

    The search walks from the current gain by up to ``factor`` (down for KP, up for KD) on a
    logarithmic grid and refines the first crossing with Brent's method. None if there is none.
    """
    start = getattr(gains, vary)
    ends = (start, start / factor) if vary == "kp" else (start, start * factor)
    grid = np.geomspace(*ends, 400)

    def excess(value: float) -> float:
        return closed_loop(replace(gains, **{vary: float(value)}), chain, sampled).damping_ratio - target

    previous = excess(grid[0])
    for a, b in zip(grid[:-1], grid[1:], strict=True):
        current = excess(b)
        if previous < 0.0 <= current:
            return float(brentq(excess, a, b, xtol=1e-12 * b))
        previous = current
    return None


def sample_time_for_damping(target: float, gains: Gains, chain: Chain = DEFAULT_CHAIN) -> float | None:
    """The sample time at which the sampled loop's damping ratio is ``target`` (None if not in range).

    The controller is held fixed as a continuous law while T changes: KD is in seconds under
    both conventions, and a galil KI (an increment per sample) is scaled by ``T / chain.sample_time``
    so that ``(KI/2)/T`` stays. The damping ratio then falls from its continuous value as T grows
    (the hold's delay); searched from 1 us to 10 ms.
    """

    def excess(T: float) -> float:
        ki = gains.ki * T / chain.sample_time if gains.convention == "galil" else gains.ki
        at = closed_loop(replace(gains, ki=ki), replace(chain, sample_time=float(T)), sampled=True)
        return at.damping_ratio - target

    grid = np.geomspace(1e-6, 1e-2, 200)
    previous = excess(grid[0])
    for a, b in zip(grid[:-1], grid[1:], strict=True):
        current = excess(b)
        if previous * current <= 0.0:
            return float(brentq(excess, a, b, xtol=1e-15))
        previous = current
    return None


def damping_scan(
    vary: str, values: Sequence[float], gains: Gains, chain: Chain = DEFAULT_CHAIN, sampled: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Damping ratio of the dominant pair, and the largest real part of s, at each value of KP or KD.

    A largest real part >= 0 means the loop is unstable at that gain.
    """
    zetas, growth = [], []
    for value in values:
        loop = closed_loop(replace(gains, **{vary: float(value)}), chain, sampled)
        zetas.append(loop.damping_ratio)
        growth.append(float(np.max(s_plane(loop.poles, chain.sample_time if sampled else None).real)))
    return np.array(zetas), np.array(growth)


def derivative_gain(gains: Gains, sample_time: float) -> float:
    """DAC counts per encoder count of the derivative term: ``4 KD/T`` (galil) or ``KD/T``.

    A one-count flicker of the encoder steps the DAC by this much for one sample.
    """
    return (4.0 if gains.convention == "galil" else 1.0) * gains.kd / sample_time


def quantization_noise(gains: Gains, sample_time: float) -> float:
    """RMS DAC counts of the derivative term from the encoder's quantisation alone.

    The rounding error of each count is uniform on [-1/2, 1/2] (variance 1/12), independent
    sample to sample, so ``e_k - e_{k-1}`` has variance 1/6: RMS = ``derivative_gain / sqrt(6)``.
    """
    return derivative_gain(gains, sample_time) / math.sqrt(6.0)


def following_error(gains: Gains, command: np.ndarray, chain: Chain = DEFAULT_CHAIN) -> np.ndarray:
    """Following error [counts] of the linear sampled loop for a command sampled every T [counts].

    ``E(z) = R(z) / (1 + L(z))`` (``control.forced_response``): no friction, no quantisation.
    """
    loop = loop_transfer_function(gains, chain, sampled=True)
    sensitivity = control.feedback(control.tf([1.0], [1.0], chain.sample_time), loop)
    time = np.arange(len(command)) * chain.sample_time
    return np.asarray(control.forced_response(sensitivity, T=time, U=np.asarray(command)).outputs)


# --- parameter determination: simulated experiments through the FMUs ----------------------------

Progress = Callable[[str], None]


@dataclass(frozen=True)
class BreakawayPoint:
    """One breakaway measurement: torques in N.m (signed), position in m, direction +1 / -1."""

    position: float
    direction: int
    torque: float | None  # held over the first step after which the speed is not zero
    encoder_torque: float | None  # at the first sample at which the encoder count has changed
    time: float | None  # s from the start of the ramp


def breakaway_system(
    position: float,
    direction: int,
    plant: Component,
    ramp_rate: float,
    offset_counts: float = BREAKAWAY_OFFSET,
    chain: Chain = DEFAULT_CHAIN,
    travel_per_count: float | None = None,
    lead: float | None = None,
) -> System:
    """The breakaway test's system: the servo as a torque ramp of ``ramp_rate`` [N.m/s].

    The command is held ``offset_counts`` encoder counts away from the track at ``position``;
    with ``kp = kd = 0`` the galil integral term adds ``ki/2 * offset`` DAC counts per sample,
    which gives ``ki = 2 * ramp_rate * T / (torque_per_count * offset)``.
    """
    if direction not in (1, -1):
        raise ValueError(f"direction = {direction!r}: expected +1 or -1")
    if not ramp_rate > 0:
        raise ValueError(f"ramp_rate = {ramp_rate!r} N.m/s must be > 0")
    travel = travel_per_count if travel_per_count is not None else _count()
    lead = lead if lead is not None else travel * chain.encoder_resolution
    start = round(position / travel) * travel  # on a count: the error is exactly the offset
    ki = 2.0 * ramp_rate * chain.sample_time / (chain.torque_per_count * offset_counts)
    system = default_system(
        start_position=start + direction * offset_counts * travel, distance=0.0, sample_time=chain.sample_time
    ).with_parameters(
        {
            "servo.kp": 0.0,
            "servo.kd": 0.0,
            "servo.ki": ki,
            "servo.gain_convention": "galil",
            "servo.sample_time": chain.sample_time,
        }
    )
    return system.with_component(replace(plant, parameters={**plant.parameters, "theta_start": start / lead}))


def _count() -> float:
    return PAPER.travel_per_count * 1e-3 * INCH


def breakaway_test(
    positions: Sequence[float],
    plant: Component,
    ramp_rate: float = 0.1,
    build_dir: Path | None = None,
    progress: Progress | None = None,
) -> list[BreakawayPoint]:
    """Run the breakaway test at each position [m] in both directions through the FMUs.

    Parameters
    ----------
    positions
        Track positions of the test points [m].
    plant
        The plant component (``TrackPlant`` with its friction parameters).
    ramp_rate
        Torque ramp [N.m/s]; the breakaway torque is resolved to ``ramp_rate * T``.
    build_dir, progress
        Where the FMUs are; called with a label after each simulation.

    Returns
    -------
    list of BreakawayPoint
        Forward points first, then backward, in the order of ``positions``.
    """
    probe = breakaway_system(0.0, 1, plant, ramp_rate)
    parameters = system_parameters(probe, build_dir)
    chain, _ = chain_from_system(probe, build_dir)
    travel, lead = parameters["servo"]["travel_per_count"], parameters["plant"]["lead"]
    largest = max(parameters["plant"]["static_friction"], parameters["plant"]["coulomb_friction"])
    scale = (1.0 + parameters["plant"].get("friction_asymmetry", 0.0)) * (
        1.0 + parameters["plant"].get("friction_ripple", 0.0)
    )
    T = chain.sample_time
    stop = math.ceil(1.25 * largest * scale / ramp_rate / T + 20) * T  # past the largest breakaway
    points = []
    for direction in (1, -1):
        for position in positions:
            system = breakaway_system(
                position, direction, plant, ramp_rate, chain=chain, travel_per_count=travel, lead=lead
            )
            result = simulate(system, Experiment(stop_time=stop, step_size=T), build_dir=build_dir)
            points.append(_breakaway_point(result, position, direction))
            if progress is not None:
                progress(
                    f"breakaway {'forward' if direction > 0 else 'backward'} at {position / INCH:.1f} in"
                )
    return points


def _breakaway_point(result: Result, position: float, direction: int) -> BreakawayPoint:
    moving = np.flatnonzero(result["plant.omega"] != 0.0)
    counts = result["servo.encoder_counts"]
    # row 0 holds the servo's output before its first sample; the rest track the encoder
    changed = np.flatnonzero(counts[1:] != counts[1]) + 1
    torque = time = encoder_torque = None
    if moving.size:
        torque, time = float(result["servo.torque"][moving[0]]), float(result.time[moving[0]])
    if changed.size:
        encoder_torque = float(result["servo.torque"][changed[0]])
    return BreakawayPoint(position, direction, torque, encoder_torque, time)


@dataclass(frozen=True)
class ConstantSpeedRun:
    """The constant-speed test in one direction: averages over the counting window."""

    direction: int
    mean_torque: float  # N.m, signed
    torque_std: float  # N.m
    speed: float  # rad/s, measured over the window from the encoder, magnitude
    nominal_speed: float  # rad/s, the commanded cruise speed
    result: Result  # the whole run, for the plot
    window: tuple  # counts from the start


def constant_speed_system(
    direction: int,
    start: float,
    plant: Component,
    speed_counts: float = PAPER.test_speed,
    acceleration_counts: float = PAPER.test_acceleration_end,
    window: tuple = PAPER.test_window,
    travel_per_count: float | None = None,
    lead: float | None = None,
    max_jerk: float = 20000.0 * INCH,
) -> tuple[System, float]:
    """The constant-speed test's system and its stop time [s].

    The S-curve cruises at ``speed_counts`` counts/s; its acceleration phase covers
    ``acceleration_counts`` (``a = v^2 / (2 * acceleration_counts)``), and its travel reaches
    past the end of the window by the deceleration, so that the window is at constant speed.
    """
    travel = travel_per_count if travel_per_count is not None else _count()
    lead = lead if lead is not None else travel * PAPER.encoder_resolution
    velocity = speed_counts * travel
    acceleration = velocity**2 / (2.0 * acceleration_counts * travel)
    distance = (window[1] + acceleration_counts + 0.1 * speed_counts) * travel
    start = round(start / travel) * travel
    system = default_system(
        start_position=start,
        distance=direction * distance,
        max_velocity=velocity,
        max_acceleration=acceleration,
        max_jerk=max_jerk,
    )
    system = system.with_component(
        replace(plant, parameters={**plant.parameters, "theta_start": start / lead})
    )
    stop = (
        velocity / acceleration + acceleration / max_jerk + (window[1] - acceleration_counts) / speed_counts
    )
    return system, round(stop + 0.2, 3)


def constant_speed_test(
    start: dict[int, float],
    plant: Component,
    speed_counts: float = PAPER.test_speed,
    acceleration_counts: float = PAPER.test_acceleration_end,
    window: tuple = PAPER.test_window,
    build_dir: Path | None = None,
    progress: Progress | None = None,
) -> list[ConstantSpeedRun]:
    """Run the constant-speed test forward and backward through the FMUs.

    ``start`` maps the direction (+1, -1) to the start position [m]. The motor torque
    (``servo.torque``) is averaged over the samples whose encoder count, measured from the
    start in the direction of motion, is within ``window``.
    """
    probe = system_parameters(default_system().with_component(plant), build_dir)
    travel, lead = probe["servo"]["travel_per_count"], probe["plant"]["lead"]
    runs = []
    for direction in (1, -1):
        system, stop = constant_speed_system(
            direction, start[direction], plant, speed_counts, acceleration_counts, window, travel, lead
        )
        parameters = system_parameters(system, build_dir)
        result = simulate(system, Experiment(stop_time=stop), build_dir=build_dir)
        travel = parameters["servo"]["travel_per_count"]
        origin = round(parameters["trajectory"]["start_position"] / travel)
        counts = direction * (result["servo.encoder_counts"].astype(float) - origin)
        inside = (counts >= window[0]) & (counts <= window[1])
        inside[0] = False  # the servo's output before its first sample
        rows = np.flatnonzero(inside)
        if rows.size < 2:
            raise ValueError(f"constant-speed test: the run never covered counts {window}")
        torque = result["servo.torque"][rows]
        elapsed = result.time[rows[-1]] - result.time[rows[0]]
        speed = (counts[rows[-1]] - counts[rows[0]]) / elapsed / parameters["servo"]["encoder_resolution"]
        nominal = speed_counts / parameters["servo"]["encoder_resolution"]
        runs.append(
            ConstantSpeedRun(
                direction,
                float(np.mean(torque)),
                float(np.std(torque)),
                float(speed),
                nominal,
                result,
                tuple(window),
            )
        )
        if progress is not None:
            progress(f"constant speed {'forward' if direction > 0 else 'backward'}")
    return runs
