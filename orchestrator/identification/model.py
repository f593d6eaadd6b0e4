"""The model the fit runs, eq. (3) on the logged torque, and the paper's error index EI; the paper's
direct measurement of a2 from a constant-speed stretch (section 3)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from fmus.track_plant import step_rigid_track

from ..system.track import damping_from_constant_speed
from .logs import CRUISE_TOLERANCE, CRUISE_WINDOW, MIN_CRUISE_TIME, Log, find_moves, interval_speed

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
    (:func:`orchestrator.system.track.damping_from_constant_speed` on the magnitudes.)
    """
    return damping_from_constant_speed(abs(mean_torque), friction, abs(speed))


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
