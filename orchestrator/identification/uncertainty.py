"""The uncertainty of the estimate: a noise model of the output-error residual (a white torque
error that the model integrates, plus white angle quantisation while the track moves)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .logs import Log
from .model import simulate_log

# --- the uncertainty: a noise model of the output-error residual -------------------------------


def _kernel(log: Log, parameters: Mapping[str, float]) -> tuple[np.ndarray, ...]:
    """The model's speed response to a torque error over one interval (linearised while moving).

    For interval ``k`` of length ``h``, ``tau = a1 / a2``: ``phi = exp(-h / tau)`` (the speed's
    decay), ``b = (1 - phi) / a2`` (the speed at its end per N.m over it), ``c1 = tau (1 - phi) / h``
    (the mean over it of a speed decaying from 1) and ``c0 = (1 - c1) / a2`` (its mean speed per
    N.m over it, from 0); a2 = 0 is the limit h/a1, 1, h/a1, h/(2 a1). ``moving``: the model moves
    over the interval (a track at rest absorbs a torque error: the response restarts from 0).
    """
    a1, a2 = parameters["inertia"], parameters["damping"]
    h = np.diff(log.time)
    x = h * a2 / a1
    small = x < 1e-4
    one_minus_phi = -np.expm1(-x)
    with np.errstate(divide="ignore", invalid="ignore"):
        c1 = np.where(small, 1.0 - x / 2 + x**2 / 6, one_minus_phi / np.where(small, 1.0, x))
        b = np.where(small, h / a1 * (1.0 - x / 2 + x**2 / 6), one_minus_phi / np.where(a2 > 0, a2, 1.0))
        c0 = np.where(small, h / a1 * (0.5 - x / 6 + x**2 / 24), (1.0 - c1) / np.where(a2 > 0, a2, 1.0))
    phi = 1.0 - one_minus_phi
    moving = np.diff(simulate_log(log, parameters)) != 0
    return phi, b, c1, c0, moving


def _response_transposed(x: np.ndarray, kernel) -> np.ndarray:
    """``G' x``, ``G[k, m]`` the model's interval-``k`` speed error per N.m of torque error over ``m``."""
    phi, b, c1, c0, moving = kernel
    out, tail = np.zeros(len(x)), 0.0
    for m in range(len(x) - 1, -1, -1):
        if not moving[m]:
            tail = 0.0
            continue
        out[m] = c0[m] * x[m] + b[m] * tail
        tail = c1[m] * x[m] + phi[m] * tail
    return out


def _response_traces(kernel) -> tuple[float, float]:
    """``trace(G G')`` and (to leading order) ``trace(dG dG')``, ``dG`` the first difference over k."""
    phi, b, c1, c0, moving = kernel
    total, tail = 0.0, 0.0
    for m in range(len(phi) - 1, -1, -1):
        if not moving[m]:
            tail = 0.0
            continue
        total += c0[m] ** 2 + b[m] ** 2 * tail
        tail = c1[m] ** 2 + phi[m] ** 2 * tail
    following = np.append(c1[1:] * moving[1:], 0.0)
    differenced = float(np.sum(moving * (c0**2 + (b * following - c0) ** 2)))
    return total, differenced


@dataclass(frozen=True)
class NoiseModel:
    """The residual's noise model: torque error ``input_noise`` [N.m] per interval, white, and the
    angle's quantisation ``angle_noise`` [rad], white while the track moves (its speed error is the
    first difference; where the logged angle stays, it does not change)."""

    input_noise: float
    angle_noise: float
    covariance: np.ndarray  # of the free parameters (SI), in the order of ``Fit.free``


def noise_model_covariance(
    logs: Sequence[Log], parameters: Mapping[str, float], jacobian: np.ndarray, residual: np.ndarray
) -> NoiseModel:
    """The estimates' covariance under the residual's noise model (the module docstring, "Uncertainty").

    ``jacobian`` (d residual / d parameter, SI) and ``residual`` (model speed - measured speed)
    at the estimate, the logs' intervals concatenated. The two variances come from the residual
    itself (two quadratic forms: its sum of squares and that of its first differences, the
    estimate's projection accounted for); the covariance is the sandwich
    ``A J' (s_u^2 G G' + s_q^2 V) J A``, ``A = (J' J)^-1``.
    """
    n_free = jacobian.shape[1]
    inverse = np.linalg.pinv(jacobian.T @ jacobian)
    projected_input = np.zeros((n_free, n_free))  # J' G G' J
    projected_angle = np.zeros((n_free, n_free))  # J' V J
    traces = np.zeros((2, 2))  # [sum of squares, of differences] x [input, angle]
    observed = np.zeros(2)
    start = 0
    for log in logs:
        stop = start + len(log.time) - 1
        jac, res = jacobian[start:stop], residual[start:stop]
        kernel = _kernel(log, parameters)
        response = np.array([_response_transposed(jac[:, i], kernel) for i in range(n_free)])
        projected_input += response @ response.T
        # the angle error of a track at rest does not change: no speed error where the angle stays
        g = (np.diff(log.theta) != 0) / np.diff(log.time)
        spread = np.zeros((len(g) + 1, n_free))  # D' J, D the angle-to-speed difference operator
        spread[1:] += jac * g[:, None]
        spread[:-1] -= jac * g[:, None]
        projected_angle += spread.T @ spread
        input_trace, input_differenced = _response_traces(kernel)
        traces[0, 0] += input_trace
        traces[0, 1] += float(np.sum(2.0 * g**2))
        traces[1, 0] += input_differenced
        traces[1, 1] += float(np.sum(g[1:] ** 2 + (g[1:] + g[:-1]) ** 2 + g[:-1] ** 2))
        observed += (float(res @ res), float(np.sum(np.diff(res) ** 2)))
        start = stop
    traces[0, 0] -= float(np.trace(inverse @ projected_input))
    traces[0, 1] -= float(np.trace(inverse @ projected_angle))
    try:
        variances = np.linalg.solve(traces, observed)
    except np.linalg.LinAlgError:
        variances = np.zeros(2)
    s_u2, s_q2 = (max(float(v), 0.0) for v in variances)
    covariance = inverse @ (s_u2 * projected_input + s_q2 * projected_angle) @ inverse
    return NoiseModel(math.sqrt(s_u2), math.sqrt(s_q2), covariance)
