"""The reconstruction's bias, estimated by a parametric bootstrap of the closed loop and removed.

On a log that keeps one servo sample in n, the servo's counts at the samples in between are not
known (:mod:`.reconstruct`, step 3): the track often sits on an encoder edge, where its count
flips from one servo sample to the next with sub-hundredth-count motions, so that even the exact
angle at the log instants leaves about one in eight of those counts undetermined. The torque
rebuilt from them is then off by about 0.1 N.m per servo sample, and what that error does to the
estimate is not only noise: on a given track and set of moves it shifts a1 with one sign over all
seeds (-0.08 % on issue 13's track, more than a1's spread from log to log:
docs/identification.md). That shift is a property of the closed loop (the plant, the servo's law,
the command) and of the logger, all of which the identification knows after the fit: so it is
measured by replaying the closed loop.

Method (Efron's bootstrap bias correction, parametric): ``B`` replicas of each log are simulated
at the servo's rate, the servo's law (:func:`fmus.servo_chain.servo_update`) on the fitted plant
(:func:`fmus.track_plant.step_rigid_track`), following the log's own command (the spline of
:func:`.reconstruct.command_counts`), each from the log's first count with its own sub-count start
angle, and logged as the log was (the same instants, one servo sample in n or the interval's mean,
with torque noise of the log's own level, :func:`logged_noise`); each replica is identified as the
log was. The replicas' mean estimate less the fitted parameters is the estimator's bias at the
fit; the corrected estimate is the fit less that bias, and its variance is the noise model's plus
the bias estimate's own (the replicas' variance over ``B``). No truth is used: what the replicas
share with the log is what the identification already assumes (the servo's law and the model
structure). Where the model is wrong (a friction the model set does not contain), the replicas
cannot know it: the bias they measure is the logger's, not the model's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from fmus.servo_chain import servo_law, servo_update
from fmus.track_plant import step_rigid_track

from .logs import Log
from .reconstruct import (
    CONSISTENCY_TOLERANCE,
    TRACKER_MEMORY,
    Reconstruction,
    ServoLaw,
    accrued_integral,
    command_counts,
    decimation_of,
)

#: replicas per log when the torque was rebuilt from one servo sample in n (``identify``'s default)
DEFAULT_REPLICAS = 10
#: the bias-correcting seed: the same log gives the same estimate
DEFAULT_SEED = 0
#: log intervals before a motion that the command's cubic spline still reaches (its ringing falls
#: by about 0.27 per interval: 3e-5 of the first step eight intervals before)
SPLINE_REACH = 8


@dataclass(frozen=True)
class Bootstrap:
    """The parametric bootstrap of an estimate (SI, in the order of ``Fit.free``).

    ``bias``: the replicas' mean estimate less the fit, removed from the estimate; ``spread``: the
    replicas' standard deviation; ``replicas``: how many were identified; ``failed``: how many were
    refused (a replica whose log the reconstruction refuses is left out, and said); ``noise``: the
    logged torque's noise standard deviation the replicas were given, per log [N.m];
    ``uncorrected``: the fit the replicas were made at (the estimate before the correction).
    """

    bias: np.ndarray
    spread: np.ndarray
    replicas: int
    failed: int
    noise: tuple[float, ...]
    uncorrected: Mapping[str, float]

    @property
    def variance(self) -> np.ndarray:
        """The variance of the bias estimate (the replicas' variance over their number)."""
        return self.spread**2 / max(self.replicas, 1)


def logged_noise(reconstruction: Reconstruction | None, servo: ServoLaw, fallback: float) -> float:
    """The logged torque's noise standard deviation [N.m], from the servo-law check where there is one.

    For a rebuilt log each lawful sample's residual is its torque noise over the derivative gain,
    less the tracker's prediction (the mean of 8 samples: variance 1 + 1/8 times); a robust spread
    (1.4826 x the median absolute deviation) keeps the few samples that broke the law out. A log with
    nothing rebuilt (the servo's rate, an averaging logger) has no such check: ``fallback`` (the
    noise model's torque error per interval) is taken.
    """
    if reconstruction is None or reconstruction.decimation == 1:
        return fallback
    residual = reconstruction.residual[1:]
    lawful = residual[np.abs(residual) < CONSISTENCY_TOLERANCE]
    if lawful.size < 10:
        return fallback
    _, d_gain, _ = servo.gains()
    mad = float(np.median(np.abs(lawful - np.median(lawful))))
    return 1.4826 * mad * d_gain * servo.torque_per_count / math.sqrt(1.0 + 1.0 / 8.0)


def _first_integral(
    log: Log, reconstruction: Reconstruction, servo: ServoLaw, reference: np.ndarray
) -> float:
    """The servo's integral term at the log's first sample [DAC counts], from the rebuilt ones.

    Each rebuilt value carries the sample's torque noise (hundreds of DAC counts at 3 %), and the
    integral holds it for the whole run: so the replica starts from their mean over the samples
    before the command or the track first moves (the last :data:`SPLINE_REACH` left out; at most
    :data:`~.reconstruct.TRACKER_MEMORY` x 8), each less what the integral accrued since the first
    (the trapezoid of ``I e`` over the servo samples: nothing, on a track at rest on a constant
    command).
    """
    counts = np.round(log.theta * servo.encoder_resolution)
    accrued = accrued_integral(reference - counts, servo.gains()[2], reconstruction.decimation)
    moved = np.flatnonzero((counts != counts[0]) | (reference != reference[0]))  # the command or the track
    # the command's spline rings into the last few intervals before the motion: leave them out
    window = int(min(moved[0] - SPLINE_REACH if moved.size else len(counts), 8 * TRACKER_MEMORY))
    window = max(window, 1)
    return float(np.mean(reconstruction.integral[:window] - accrued[:window]))


def replica(
    log: Log,
    parameters: Mapping[str, float],
    servo: ServoLaw,
    logged_torque: str,
    noise: float,
    rng: np.random.Generator,
    reconstruction: Reconstruction | None = None,
    start_angle: float | None = None,
    command: np.ndarray | None = None,
) -> Log:
    """One closed-loop run of the fitted plant under the servo's law along ``log``'s command, logged as it.

    The loop runs at the servo's rate from the log's first instant: the track at the log's first
    count, a uniform sub-count offset within it, the speed of the log's first interval; the servo's
    state before that sample is the one the log implies (the integral term rebuilt over the samples
    before the track first moves, and the encoder's last step, where there is one, else a servo
    at rest). The replica has the log's instants and command; its torque is the sample at each
    instant (``"sample"``) or the mean over each interval (``"mean"``), plus white noise of
    ``noise`` N.m. ``start_angle`` [rad] replaces the drawn start (it must read the log's first
    count), ``command`` [counts] the spline: the reference at every servo sample, in
    :func:`.reconstruct.command_counts`' layout.
    """
    n = decimation_of(log, servo)
    res = servo.encoder_resolution
    r = command_counts(log, servo, n) if command is None else np.asarray(command, dtype=float)
    law = servo_law(
        servo.sample_time, servo.kp, servo.kd, servo.ki, servo.gain_convention, servo.integrator_limit,
        servo.dac_bits, res, 1.0,
    )  # fmt: skip
    a1, a2, mf = parameters["inertia"], parameters["damping"], parameters["friction"]
    asymmetry = parameters.get("asymmetry", 0.0)
    count0 = round(float(log.theta[0]) * res)
    offset = float(rng.uniform(-0.5, 0.5))
    theta = (count0 + offset) / res if start_angle is None else float(start_angle)
    omega = float(log.theta[1] - log.theta[0]) / float(log.time[1] - log.time[0])
    step = 0.0
    integral = 0.0
    if reconstruction is not None and reconstruction.integral is not None and n > 1:
        step = float(reconstruction.steps[0])
        integral = _first_integral(log, reconstruction, servo, r[1::n]) - servo.gains()[2] * (
            float(r[1]) - count0
        )
    error = float(r[0]) - (count0 - step)
    samples = len(r) - 1
    counts = np.empty(samples)
    torque = np.empty(samples)
    T, volts, amps, newtons = servo.sample_time, servo.dac_gain, servo.amplifier_gain, servo.torque_constant
    command = r[1:].tolist()
    for j in range(samples):
        counts[j], error, integral, dac = servo_update(command[j], theta, error, integral, law)
        torque[j] = u = dac * volts * amps * newtons  # as ServoChain forms it: the same doubles
        theta, omega = step_rigid_track(theta, omega, u, T, a1, a2, mf, mf, asymmetry)
    if logged_torque == "mean" and n > 1:
        logged = np.append(torque[:-1].reshape(-1, n).mean(axis=1), torque[-1])
    else:
        logged = torque[::n]
    logged = logged + rng.normal(0.0, noise, size=logged.shape)
    return replace(log, torque=logged, theta=counts[::n] / res)


def bootstrap(
    logs: Sequence[Log],
    parameters: Mapping[str, float],
    free: Sequence[str],
    refit: Callable[[Sequence[Log]], Mapping[str, float]],
    servo: ServoLaw,
    logged_torque: str,
    noises: Sequence[float],
    reconstructions: Sequence[Reconstruction | None],
    replicas: int = DEFAULT_REPLICAS,
    seed: int = DEFAULT_SEED,
    errors: tuple[type[Exception], ...] = (),
) -> Bootstrap:
    """``replicas`` closed-loop replicas of ``logs`` at ``parameters``, each identified by ``refit``.

    ``refit`` takes the replica logs and returns their estimate (the identification as it was run
    on ``logs``); a replica for which it raises one of ``errors`` is counted as failed.
    """
    rng = np.random.default_rng(seed)
    estimates, failed = [], 0
    for _ in range(replicas):
        copies = [
            replica(log, parameters, servo, logged_torque, noise, rng, rebuilt)
            for log, noise, rebuilt in zip(logs, noises, reconstructions, strict=True)
        ]
        try:
            estimate = refit(copies)
        except errors:
            failed += 1
            continue
        estimates.append([estimate[name] for name in free])
    fitted = np.array([parameters[name] for name in free])
    parameters = MappingProxyType(dict(parameters))
    if len(estimates) < 2:
        zeros = np.zeros(len(free))
        return Bootstrap(zeros, np.full(len(free), np.nan), len(estimates), failed, tuple(noises), parameters)
    values = np.array(estimates)
    bias, spread = values.mean(axis=0) - fitted, values.std(axis=0, ddof=1)
    return Bootstrap(bias, spread, len(values), failed, tuple(noises), parameters)
