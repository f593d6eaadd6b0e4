"""The logger's decimation: the servo's torque between log samples, rebuilt from its law.

See :mod:`.estimate` for why and how (``--method reconstructed``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline

from fmus.servo_chain import (
    AMPLIFIER_GAIN,
    DAC_BITS,
    DAC_GAIN,
    DEFAULT_GAINS,
    ENCODER_RESOLUTION,
    GAIN_CONVENTIONS,
    INTEGRATOR_LIMIT,
    SAMPLE_TIME,
    TORQUE_CONSTANT,
    servo_sample,
)

from ..errors import LogError
from .logs import LOGGED_TORQUES, Log

# --- the logger's decimation: the servo's torque between log samples ---------------------------


#: the servo chain's parameters that the reconstruction uses (ServoChain's names, SI)
SERVO_PARAMETERS = (
    "kp", "kd", "ki", "gain_convention", "sample_time", "dac_gain", "amplifier_gain", "torque_constant",
    "encoder_resolution", "dac_bits", "integrator_limit",
)  # fmt: skip
WHOLE_COUNT_TOLERANCE = 1e-6  # count: a logged angle farther than this from a whole count is refused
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

    kp: float = DEFAULT_GAINS["kp"]
    kd: float = DEFAULT_GAINS["kd"]
    ki: float = DEFAULT_GAINS["ki"]
    gain_convention: str = "galil"
    sample_time: float = SAMPLE_TIME
    dac_gain: float = DAC_GAIN
    amplifier_gain: float = AMPLIFIER_GAIN
    torque_constant: float = TORQUE_CONSTANT
    encoder_resolution: float = ENCODER_RESOLUTION
    dac_bits: int = DAC_BITS
    integrator_limit: float = INTEGRATOR_LIMIT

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
    #: the integral term I_k at each log instant [DAC counts] (zeros where nothing was rebuilt)
    integral: np.ndarray | None = None


def accrued_integral(error: np.ndarray, i_gain: float, n: int) -> np.ndarray:
    """What the integral term gains from the first log sample to each [DAC counts]: the trapezoid of
    ``I e`` over the ``n`` servo samples of each interval, ``error`` the following error at the log
    instants [counts]."""
    return np.concatenate([[0.0], np.cumsum(i_gain * n * 0.5 * (error[1:] + error[:-1]))])


def command_counts(log: Log, servo: ServoLaw, n: int) -> np.ndarray:
    """The servo's reference [counts] at every servo sample from ``t_0 - T`` to the last log instant.

    A cubic spline through the logged commands (exact at the log instants): element ``j + 1`` is
    the reference of servo sample ``j``, at ``t_0 + j T``.
    """
    r_log = log.command * servo.encoder_resolution
    grid = np.arange(n * (len(log.time) - 1) + 1)
    r = CubicSpline(grid[::n], r_log)(np.arange(-1, n * (len(log.time) - 1) + 1))
    r[1::n] = r_log
    return r


def decimation_of(log: Log, servo: ServoLaw) -> int:
    """Servo samples per log sample; LogError if the log is not on the servo's sample grid."""
    ratio = log.interval / servo.sample_time
    n = round(ratio)
    steps = np.diff(log.time) / servo.sample_time
    off = np.flatnonzero(np.abs(steps - n) > 1e-6 * max(n, 1))
    if n < 1 or off.size:
        k = int(off[0]) if off.size else 0
        line = log.first_line + k + 1
        raise LogError(
            f"log {log.name}, line {line}: the interval {float(np.diff(log.time)[k]):.6g} s is not "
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
    off = np.flatnonzero(np.abs(y - np.round(y)) > WHOLE_COUNT_TOLERANCE)
    if off.size:
        k = int(off[0])
        line = log.first_line + k
        whole = round(float(y[k]))
        offset = float(y[k]) - whole
        raise LogError(
            f"log {log.name}, line {line}: the angle {float(log.theta[k])!r} rad is {abs(offset):.3g} count "
            f"{'above' if offset > 0 else 'below'} the whole count {whole} at {res:g} count/rad (tolerance "
            f"{WHOLE_COUNT_TOLERANCE:g} count): not a whole count; the reconstructed method needs the "
            "encoder's counts (--counts-per-rad)"
        )
    y = np.round(y)
    p_gain, d_gain, i_gain = servo.gains()
    u = log.torque / servo.torque_per_count  # DAC counts
    r = command_counts(log, servo, n)  # r[j + 1]: the servo sample j
    r_log = r[1::n]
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
    accrued = accrued_integral(e, i_gain, n)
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
    return Reconstruction(torque, n, dy, residual, inconsistent, samples, integral)
