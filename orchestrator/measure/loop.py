"""The servo loop's linear model: the closed-loop poles, their damping, the root locus.

The loop, from the DAC input to the encoder count::

    L(s) = C(s) * K * G(s),    G(s) = 1 / (s (a1 s + a2)),
    K = dac_gain [V/count] * amplifier_gain [A/V] * torque_constant [N.m/A] * encoder [count/rad]

with the PID law of SPEC section 3 (the coefficients of :func:`fmus.servo_chain.pid_coefficients`,
the servo's own), continuous and sampled at T (the plant with a zero-order hold, the controller as
the difference equation the servo runs; the torque is held from the sample on, no computation
delay)::

    galil      C(s) = 4 KP + 4 KD s + (KI/2)/T / s
               C(z) = 4 KP + (4 KD/T)(1 - 1/z) + (KI/2) z/(z - 1)
    textbook   C(s) = KP + KD s + KI / s
               C(z) = KP + (KD/T)(1 - 1/z) + KI T z/(z - 1)

The closed-loop poles are the roots of ``den_C den_G + K num_G num_C``; the natural frequency
and damping ratio of a sampled pole ``z`` are those of ``s = ln(z)/T``. The root locus over one
gain ``g`` (KP or KD) writes ``num_C = n_rest + g * n_unit`` and follows the roots of
``(den_C den_G + K num_G n_rest) + g * (K num_G n_unit)``. Computed with python-control.

Units: SI (kg.m^2, N.m.s/rad, N.m, rad, s); counts are dimensionless. The paper's root cause
(section 5) and the shaper design (:mod:`orchestrator.sweep.shaping`) both read it from here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import control
import numpy as np
from scipy.optimize import brentq

from fmus.servo_chain import (
    AMPLIFIER_GAIN,
    DAC_GAIN,
    DEFAULT_GAINS,
    ENCODER_RESOLUTION,
    GAIN_CONVENTIONS,
    SAMPLE_TIME,
    TORQUE_CONSTANT,
    pid_coefficients,
)
from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_INERTIA

from ..builder.catalogue import resolve_fmus
from ..system.description import System, model_info, parameter_values

# --- the servo chain as the analysis sees it -----------------------------------------------------


@dataclass(frozen=True)
class Chain:
    """The plant and the servo chain's constants, SI (SPEC section 2 by default)."""

    inertia: float = DEFAULT_INERTIA  # a1, kg.m^2
    damping: float = DEFAULT_DAMPING  # a2, N.m.s/rad
    dac_gain: float = DAC_GAIN  # V/count
    amplifier_gain: float = AMPLIFIER_GAIN  # A/V
    torque_constant: float = TORQUE_CONSTANT  # N.m/A
    encoder_resolution: float = ENCODER_RESOLUTION  # count/rad
    sample_time: float = SAMPLE_TIME  # s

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
        if self.convention not in GAIN_CONVENTIONS:
            raise ValueError(f"gain convention {self.convention!r}: expected 'galil' or 'textbook'")


ORIGINAL = Gains(**DEFAULT_GAINS)  # paper, "Parameter determination"
RETUNED = Gains(**{**DEFAULT_GAINS, "kd": 2 * DEFAULT_GAINS["kd"]})  # paper: "... double the KD"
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
    p = pid_coefficients(convention, 1.0, 0.0, 0.0, T)[0]  # per unit KP
    d = pid_coefficients(convention, 0.0, 1.0, 0.0, T)[1]  # per unit KD, per count of difference
    i = pid_coefficients(convention, 0.0, 0.0, 1.0, T)[2]  # per unit KI, increment per sample
    if not sampled:
        return {
            "kp": p * np.array([1.0, 0.0]),
            "kd": d * T * np.array([1.0, 0.0, 0.0]),  # d (e_k - e_k-1) -> d T de/dt
            "ki": np.array([i / T]),
            "den": np.array([1.0, 0.0]),
        }
    return {
        "kp": p * np.array([1.0, -1.0, 0.0]),  # p z (z - 1)
        "kd": d * np.array([1.0, -2.0, 1.0]),  # d (1 - 1/z) -> (z - 1)^2
        "ki": i * np.array([1.0, 0.0, 0.0]),  # i z/(z - 1) -> z^2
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
    return pid_coefficients(gains.convention, gains.kp, gains.kd, gains.ki, sample_time)[1]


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
