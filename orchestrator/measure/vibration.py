"""What a residual vibration is made of: the paper's peak-to-peak, taken apart.

The paper's metric (SPEC section 5, :func:`orchestrator.measure.metrics.residual_vibration`) is the
peak-to-peak of the measured position over a window from motion completion. It does not say
whether the track oscillates or is simply still arriving: at completion the command has reached
its target, the measurement lags behind it by the following error, and that remaining approach
counts in the peak-to-peak as much as an oscillation does. :func:`decompose` keeps the metric
and says what it consists of, from the recorded signal alone (no model is fitted):

- the band: the minimum and the maximum over the window (peak-to-peak = maximum - minimum);
- the final value: the middle of the range over the last fifth of the window (where a signal
  still oscillates, the centre it oscillates about; where it has settled, its value);
- the turning points: where the signal reverses by more than :data:`REVERSAL` of the
  peak-to-peak and by more than one quantisation step (the encoder's count: a reversal of one
  count is quantisation, not motion);
- the approach: how much of the band lies outside the band of what follows once the signal
  first reaches its final value (crosses it, coming from the side it starts on): the part of the
  peak-to-peak that is the measurement still on its way; the rest, the band from then on, is the
  overshoot and oscillation about the final value;
- the oscillation, from the turning points after the final value is first reached (at least
  three, one full cycle): its frequency (from their spacing, half a period apart), its
  amplitude (half the largest swing between successive turning points) and, from four on, its
  damping ratio (from the decay of successive swings, the logarithmic decrement).

Lengths in m, relative to the target; times in s after motion completion; frequency in Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .metrics import DEFAULT_WINDOW, measured_position, residual_vibration

#: a turning point: the signal reverses by more than this fraction of the peak-to-peak
REVERSAL = 0.1
#: the final value: the middle of the range over this last fraction of the window
FINAL_FRACTION = 0.2


@dataclass(frozen=True)
class ResidualVibration:
    """The residual vibration of one measured position and what it is made of (see the module
    docstring). Lengths in m relative to the target, times in s after motion completion."""

    peak_to_peak: float  # the paper's metric: maximum - minimum over the window
    window: float
    at_completion: float
    maximum: float
    maximum_time: float
    minimum: float
    minimum_time: float
    final: float
    reached: float | None  # when the signal first reaches the final value; None if it does not
    approach: float  # the part of the band from before the final value is first reached
    turning_points: tuple[tuple[float, float], ...]  # (time, value) after the final value is reached
    frequency: float | None  # Hz, None without a full cycle
    amplitude: float | None  # half the largest swing, None without a full cycle
    damping: float | None  # damping ratio from the decay of the swings, None with fewer than 4 points

    @property
    def oscillation(self) -> float:
        """The band from when the final value is first reached: overshoot and oscillation."""
        return self.peak_to_peak - self.approach

    def oscillation_text(self, scale: float = 1e3, unit: str = "mm") -> str:
        """The oscillation about the final value in words: frequency, amplitude, damping ratio."""
        if self.frequency is None:
            if self.reached is None:
                return "the final value is not reached in the window"
            count = len(self.turning_points)
            if count == 0:
                return "no overshoot, no oscillation"
            return "one overshoot, no full cycle" if count == 1 else f"{count} turning points, no full cycle"
        damping = "" if self.damping is None else f", damping ratio {self.damping:.3f}"
        return f"{self.frequency:.1f} Hz, amplitude {self.amplitude * scale:.4f} {unit}{damping}"


def turning_points(values: np.ndarray, threshold: float) -> list[int]:
    """Indices of the turning points of ``values``: each extreme from which the signal then
    reverses by more than ``threshold`` (the first sample of a flat extreme). The first and the
    last samples are not turning points."""
    found: list[int] = []
    direction = 0
    extreme = 0
    for i in range(1, len(values)):
        if direction == 0:
            if abs(values[i] - values[0]) > threshold:
                direction = 1 if values[i] > values[0] else -1
                segment = values[: i + 1]
                extreme = int(np.argmax(segment) if direction > 0 else np.argmin(segment))
            continue
        if (values[i] - values[extreme]) * direction > 0:
            extreme = i
        elif (values[extreme] - values[i]) * direction > threshold:
            if extreme > 0:
                found.append(extreme)
            direction = -direction
            extreme = i
    return found


def decompose(
    time: np.ndarray,
    position: np.ndarray,
    target: float,
    start: float,
    window: float = DEFAULT_WINDOW,
    resolution: float = 0.0,
) -> ResidualVibration | None:
    """Take the residual vibration of ``position`` from ``start`` (motion completion) apart.

    Parameters
    ----------
    time, position
        The record [s, m].
    target
        The commanded end position [m].
    start
        Motion completion [s], absolute.
    window
        The residual-vibration window [s] (SPEC section 5).
    resolution
        The signal's quantisation step [m] (the encoder's travel per count; 0 for a continuous
        signal): a reversal must exceed it to be a turning point.

    Returns
    -------
    ResidualVibration or None
        None if the record ends inside the window (as :func:`residual_vibration`).
    """
    peak_to_peak = residual_vibration(time, position, start, window)
    if peak_to_peak is None:
        return None
    tolerance = 1e-9 * max(1.0, abs(start + window))
    inside = (time >= start - tolerance) & (time <= start + window + tolerance)
    t = np.asarray(time[inside], dtype=float) - start
    y = np.asarray(position[inside], dtype=float) - target
    last = t >= (1.0 - FINAL_FRACTION) * window - tolerance
    final = 0.5 * (float(y[last].max()) + float(y[last].min()))
    i_max, i_min = int(np.argmax(y)), int(np.argmin(y))
    side = np.sign(y[0] - final)
    crossed = np.flatnonzero(np.sign(y - final) != side) if side != 0 else np.array([0])
    reached_index = int(crossed[0]) if crossed.size else None
    approach = peak_to_peak if reached_index is None else peak_to_peak - float(np.ptp(y[reached_index:]))
    points = [
        i
        for i in turning_points(y, max(REVERSAL * peak_to_peak, resolution * (1.0 + 1e-9)))
        if reached_index is not None and i >= reached_index
    ]
    frequency = amplitude = damping = None
    if len(points) >= 3:
        frequency = (len(points) - 1) / (2.0 * float(t[points[-1]] - t[points[0]]))
        swings = np.abs(np.diff(y[points]))
        amplitude = 0.5 * float(swings.max())
        if len(swings) >= 3 and np.all(swings > 0):
            decrement = -np.polyfit(np.arange(len(swings)), np.log(swings), 1)[0]  # per half cycle
            damping = float(decrement / math.hypot(math.pi, decrement)) if decrement > 0 else None
    return ResidualVibration(
        peak_to_peak=peak_to_peak,
        window=window,
        at_completion=float(y[0]),
        maximum=float(y[i_max]),
        maximum_time=float(t[i_max]),
        minimum=float(y[i_min]),
        minimum_time=float(t[i_min]),
        final=final,
        reached=None if reached_index is None else float(t[reached_index]),
        approach=approach,
        turning_points=tuple((float(t[i]), float(y[i])) for i in points),
        frequency=frequency,
        amplitude=amplitude,
        damping=damping,
    )


#: the measured positions of a move: label -> (column of the result, or None for the encoder)
ENCODER = "encoder"
END_EFFECTOR = "end-effector"


def measured_signals(result) -> dict[str, tuple[np.ndarray, float]]:
    """The measured positions of a robot-track result: ``{"encoder": (position [m], resolution
    [m])}``, and ``"end-effector"`` where the plant has an ``end_effector_position`` output
    (CompliantTrackPlant), resolution 0."""
    from .metrics import move_instances

    found = move_instances(result)
    if found is None:
        raise ValueError("the result holds no trajectory generator and servo chain outputs")
    _, servo = found
    travel = result.parameters[servo]["travel_per_count"]
    signals = {ENCODER: (measured_position(result, servo), travel)}
    column = end_effector_column(result)
    if column is not None:
        signals[END_EFFECTOR] = (np.asarray(result[column], dtype=float), 0.0)
    return signals


def end_effector_column(result) -> str | None:
    """The result's ``<plant>.end_effector_position`` column, or None."""
    return next((c for c in result.columns if c.endswith(".end_effector_position")), None)
