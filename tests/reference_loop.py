"""The robot track's loop as SPEC section 6 describes it, written without FMI and without the slaves.

An independent reference for the master and for every third-party importer: the galil PID law,
the 16-bit DAC and the encoder are written here again from SPEC section 3 (with an exact
rounding of halves away from zero), the plant and the S-curve are the project's physics
functions (``step_rigid_track``, ``scurve_state``), whose own tests check them against closed
forms. The default system's trajectory has no smoother, so the command is the sampled S-curve.

For any sequence of communication points ``t_0 < t_1 < ... < t_n`` (fixed or variable, on the
sample grid or off it):

- the servo's step from ``t_i`` to ``t_(i+1)`` takes every sample instant ``k*T`` in
  ``[t_i, t_(i+1))``, each with the command and the angle as they were at ``t_i``; its torque
  output is the mean of the torque it applied over the step (each sample's DAC count from its
  instant on, the count before the step's first instant until then), or with ``torque="last"``
  the torque of the step's last sample, with ``torque="first"`` that of its first (the
  candidates that docs/step_size_figure.py compares);
- the plant integrates over the step with the servo's torque output: the one of the step just
  taken (Gauss-Seidel, servo -> plant -> trajectory) or the one it held at ``t_i`` (Jacobi);
- the command at ``t_i`` is the S-curve at the last sample instant at or before ``t_i``.
"""

from decimal import ROUND_HALF_UP, Decimal

import numpy as np

from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_INERTIA, step_rigid_track
from fmus.trajectory_generator import scurve_durations, scurve_state

T = 1e-3  # s, the servo's and the trajectory's sample time
LB_IN = 0.1129848290276167
TRAVEL = 0.57755 * 25.4e-6  # m per encoder count (SPEC section 2)
TORQUE_PER_COUNT = 0.0003 * (10 / 7) * (16.8 / 16 * LB_IN)  # N.m per DAC count (SPEC section 3)
_TOLERANCE = 1e-9  # of T: two instants closer than this are one


def nint(x: float) -> int:
    """Nearest integer, halves away from zero (Decimal(x) is the double's exact value)."""
    return int(Decimal(x).quantize(Decimal(1), rounding=ROUND_HALF_UP))


def reference_loop(points, move, kp=320.0, kd=0.96, ki=1.5, algorithm="gauss-seidel", torque="mean") -> dict:
    """Run the loop over the communication ``points``; return the values at each point.

    ``move`` holds the trajectory's distance and limits (SI); ``torque`` is the servo's torque
    output over a step: ``"mean"`` (what the servo applied over it), ``"last"`` or ``"first"``
    (the torque of its last or first sample). Returns ``time``, ``servo.encoder_counts``,
    ``servo.dac_counts``, ``plant.theta``, ``trajectory.position`` as arrays, one value per point
    (the first: the initial values).
    """
    if torque not in ("mean", "last", "first"):
        raise ValueError(f"torque = {torque!r}: expected 'mean', 'last' or 'first'")
    points = np.asarray(points, dtype=float)
    limits = (move["max_velocity"], move["max_acceleration"], move["max_jerk"])
    durations = scurve_durations(move["distance"], *limits)

    def command(t):
        k = np.floor(t / T + _TOLERANCE)
        return scurve_state(k * T, move["distance"], *durations, move["max_jerk"])[0]

    theta = omega = 0.0
    error = integral = 0.0
    counts = dac = 0
    output = 0.0  # N.m, the servo's torque output
    k = 0
    out = {"servo.encoder_counts": [0], "servo.dac_counts": [0], "plant.theta": [0.0]}
    out["trajectory.position"] = [command(points[0])]
    for t, end in zip(points[:-1], points[1:], strict=True):
        held = output
        reference, y = command(t) / TRAVEL, nint(theta * 636.62)
        counts_from = [(t, dac)]  # the DAC count in effect from each instant of the step on
        while k * T < end - _TOLERANCE * T:
            e = reference - y
            integral = max(-32767.0, min(32767.0, integral + ki / 2 * e))
            u = 4 * kp * e + 4 * kd / T * (e - error) + integral
            error, counts = e, y
            dac = nint(max(-32768.0, min(32767.0, u)))
            counts_from.append((max(k * T, t), dac))
            k += 1
        if torque == "last" or len(counts_from) == 1:
            output = dac * TORQUE_PER_COUNT
        elif torque == "first":
            output = counts_from[1][1] * TORQUE_PER_COUNT
        else:
            edges = [instant for instant, _ in counts_from[1:]] + [end]
            impulse = sum(c * (b - a) for (a, c), b in zip(counts_from, edges, strict=True))
            output = impulse / (end - t) * TORQUE_PER_COUNT
        applied = output if algorithm == "gauss-seidel" else held
        plant = (DEFAULT_INERTIA, DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_FRICTION)
        theta, omega = step_rigid_track(theta, omega, applied, end - t, *plant)
        out["servo.encoder_counts"].append(counts)
        out["servo.dac_counts"].append(dac)
        out["plant.theta"].append(theta)
        out["trajectory.position"].append(command(end))
    return {"time": points, **{name: np.array(values) for name, values in out.items()}}
