"""System identification of the rigid track from logged motor torque and motor angle (paper, section 4).

The model is the paper's eq. (3) on the motor angle, with Coulomb friction and stiction::

    a1 * theta'' + a2 * theta' = M_m - m_f * sign(theta')      (at rest: stays while |M_m| <= m_f)

simulated by the project's one implementation of that physics,
:func:`fmus.track_plant.step_rigid_track`, driven by a torque held constant over each log
interval ``[t_k, t_(k+1))`` (the logged sample, or the servo's torque over the interval rebuilt
from it: "Estimator" below), static friction taken equal to the Coulomb friction as the paper
does. The simulation starts from the
log's first angle, at the speed of its first interval (0 for a log that starts at rest), and runs
free over the whole log: the model never sees the measured angle again. A log of several moves
needs no segmenting: the model's stiction brings it to rest between moves as the track comes to
rest. With ``friction="directional"`` the friction is ``m_f * (1 - s * asymmetry)`` for the
direction ``s`` of motion (the paper's 0.56 lb.in forward and 0.76 backward), a fourth parameter.

Output and error index. The compared output is the motor speed over each log interval,
``(theta[k+1] - theta[k]) / (t[k+1] - t[k])``, measured and simulated alike (no numerical
derivative of different kinds on the two sides). The paper's EI (section 4, "Validation")::

    EI = sqrt(sum (model output - actual output)^2) / sqrt(sum actual output^2)

The paper says "theta data is used for comparison" but plots Figure 7 in rad/s, its Figure 6
shows the computed speed, and its state-space form (x' = A x + B u with A = -a2/a1, a scalar) is
the speed equation: the speed is what the paper compared. The speed is also the only choice for
which EI is a property of the fit: an EI on the angle itself depends on where the encoder's zero
is (adding a constant to theta changes the denominator but not the numerator), and the angle of a
long move dwarfs any error (EI on theta is reported too, for comparison, never as the index).

Estimator. Output-error least squares: the parameters minimise the numerator of EI, the sum of
squared speed errors of the free-run simulation, by :func:`scipy.optimize.least_squares` (trust
region reflective, bounds a1 > 0, a2 >= 0, m_f >= 0, 0 <= asymmetry < 0.95; a forward-difference
Jacobian, since the model has no analytic sensitivities at a stick or slip event), started from
the direct-measurement values as the paper did. Several logs are fitted together, each simulated
from its own start (MATLAB's multi-experiment data). What drives the model is the method's:

- ``output-error``: the logged torque, held from each sample to the next (the paper's way);
- ``reconstructed`` (the default): the servo's torque over each log interval, rebuilt from the
  logged sample and the servo's law (below). At the servo rate, or for a logger that averages the
  torque over its interval, there is nothing to rebuild and the two methods are one.

The logger's decimation. The paper's logger, like a controller's data record, takes one servo
sample in n (250 Hz on the 1 kHz loop: n = 4). The servo's torque is
``u_j = P e_j + D (e_j - e_(j-1)) + I_j`` (SPEC section 3; galil: P = 4 KP, D = 4 KD / T per
count), and its derivative term moves it by D = 3840 DAC counts (0.195 N.m, more than the
friction) per encoder count of change in the following error: the logged sample is 0.8 lb.in RMS
off its interval's mean torque on issue 13's track. That is an error in the input variable, and it
is tied to the output's own noise (the encoder count the log holds is the one that made the jump),
which is what output-error fitting cannot absorb: on that track, over 20 starting points within an
encoder count, the logged-torque estimate of a2 scatters from -44 % to +58 %. The reconstruction
uses what the log and the servo's law determine:

1. the command ``r`` (the log's ``command``, the servo's reference) between log samples, by a cubic
   spline through the logged samples (the S-curve is piecewise cubic: at 250 Hz, 0.002 count RMS
   off, 0.03 at most where its jerk switches);
2. the encoder's last step before each log instant, ``dy_k = y_k - y(t_k - T)``: in
   ``w_k = u_k - P e_k - D (r_k - r(t_k - T)) = I_k - D dy_k`` the integral term ``I_k`` changes by
   a few DAC counts per interval while ``dy_k`` is whole counts, D apart; so ``dy_k`` is the whole
   number that keeps ``I_k`` next to its prediction (the mean of its last 8 lawful values, each
   carried forward by ``I * sum(e)``: a tracker). Torque
   noise shifts that choice only beyond D / 2 (0.1 N.m; 3 % noise is 0.013 N.m). A sample whose
   residual exceeds a quarter of D breaks the law (a PID restart, a clipped DAC, an outlier):
   between such samples the whole counts are re-anchored on the encoder's speed. More than 5 % of
   the moving samples breaking it means the law is not the one given (``--servo``) or the noise is
   too high: the log is refused;
3. the counts at the servo samples in between, which no logged value determines, by the cubic
   through the four known counts around the interval (``y(t_k - T), y_k, y(t_(k+1) - T), y_(k+1)``);
4. :func:`fmus.servo_chain.servo_sample` (the project's one implementation of the law, with its
   rounding, clipping and clamp) over the skipped samples, from the state the logged sample implies.

The model is then driven by each interval's mean of those n torques (sub-stepping the model over
the n samples changes a1 and m_f by less than 0.05 %, a2 by about 0.2 %, measured). What is left
is the torque noise and the unknown counts of step 3: 0.15 lb.in RMS over an interval with 3 %
torque noise on issue 13's track, against 0.8 logged.

The bias that is left, and the bootstrap. The counts of step 3 are not only unknown but often
undeterminable: the closed loop holds the track on an encoder edge, where its count flips from one
servo sample to the next with sub-hundredth-count motions (with the exact angle at the log
instants, about one in eight of them is still wrong). On a given track and set of moves what that
does to the estimate has a sign: a1 -0.08 % on issue 13's track over 24 seeds, more than its spread
from log to log. :mod:`.bootstrap` measures it (``replicas``, default 10 on such a log): the closed loop is
replayed at the fit under the servo's law along the log's command, logged as the log was, and
identified as it was; the replicas' mean less the fit is removed from the estimate, and the bias
estimate's variance is added to the standard error (Efron's bootstrap bias correction). On issue
13's track a1's mean error goes to -0.010 %, and 2 of 72 estimates lie outside 1.96 standard
errors. It costs a closed-loop run and a fit per replica (about 2 s per estimate instead of
0.2 s).

Uncertainty. The free-run residual is not white: a torque error in one interval stays in the
model's speed until the model stops (the track is nearly an integrator, a1 / a2 = 6 s), and the
encoder's quantisation is white in the angle, so its speed error is a first difference. The
residual's noise model says exactly that: ``r = G u - D q``, ``u`` a white torque error per
interval (variance s_u^2: the torque noise and what the reconstruction leaves), ``q`` a white angle
error (s_q^2), ``G`` the model's speed response to a torque over one interval, linearised along
the fitted run (``_kernel``: exponential with tau = a1 / a2, restarting wherever the model is at
rest) and ``D`` the first difference over the interval. The two variances come from the residual
itself, by two quadratic forms (its sum of squares, the fit's projection accounted for, and the sum
of squares of its first differences, which the quantisation dominates), and the standard errors
from the sandwich ``A J' (s_u^2 G G' + s_q^2 D D') J A``, ``A = (J' J)^-1``, J the Jacobian. It
needs no repeated fit (the products with G are one backward recursion each). The textbook standard
error, which takes the residual as white, is printed beside it for comparison: it is 5 to 10 times
too small here. A jackknife over the log's moves (refit with each move left out) shows the spread
between moves that model error makes (the Figure 4 friction, which a2 absorbs).

How it compares with MATLAB's ``pem`` (what the paper used). ``pem`` minimises the one-step-ahead
prediction errors of the model structure. For a structure without a noise model (an output-error
model, or a state-space model whose disturbance gain K is held at zero) the predictor is the
simulation and the criterion is the one here. With a noise model estimated (K free), the
predictor corrects itself with each measured output and weights the data by the noise spectrum
it estimates; here the noise model is used for the uncertainty only, and the estimate stays the
output-error one, which is consistent under coloured noise. The paper's structure is linear: it
formed M = M_m + M_f beforehand (m_f fixed, the sign from the measured speed) and fitted a
first-order model in A, B. Here the friction acts inside the simulation (on the model's own
speed, with stiction) and m_f is estimated with a1 and a2: MATLAB's ``nlgreyest`` on a grey-box
model is the analogue. Neither ``pem`` nor ``nlgreyest`` knows the logger's decimation.

Bias, as measured on synthetic logs (``orchestrator.record``; docs/identification.md has the
Monte-Carlo table): at 1 kHz, with an averaging logger, and with the reconstruction on the paper's
logger, the mean over seeds is within the noise's scatter; without it, on the paper's logger, the
error is the aliased torque's. The closed loop makes the torque depend on the quantised angle,
which voids output error's consistency in principle; measured at 1 kHz without torque noise it
leaves a1, a2, m_f within 0.05 %. The model's own error moves a2 most: the friction of a real track
depends on the direction and the place (Figure 4), and a2 * speed and m_f both oppose the motion,
so a2 absorbs what one m_f does not describe (+25 % to +50 % with the Figure 4 friction; the
directional model brings it back). The paper's "PEM provides unbiased estimation" holds when the
model set contains the truth and the input is exact.

Units: SI inside (s, N.m, rad, kg.m^2, N.m.s/rad); the paper's lb.in units at the edges.
"""

from __future__ import annotations

import math
import time as clock
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
from scipy.optimize import least_squares

from ..errors import LogError
from ..measure.figures import save_figure, subplots
from .bootstrap import DEFAULT_REPLICAS, DEFAULT_SEED, Bootstrap, bootstrap, logged_noise
from .logs import (
    _LOWER,
    _UPPER_ASYMMETRY,
    DIRECT_MEASUREMENT,
    FRICTION_MODELS,
    LOGGED_TORQUES,
    METHODS,
    PAPER_EI_RANGE,
    QUANTITIES,
    Log,
    find_moves,
    in_paper_units,
)
from .model import angle_error_index, error_index, model_speed, speed_error_index
from .reconstruct import MAX_INCONSISTENT, Reconstruction, ServoLaw, reconstruct_torque
from .uncertainty import NoiseModel, noise_model_covariance

# --- the estimator ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Fit:
    """An identification: parameters (SI), their uncertainties, the EI on each log.

    ``method``: "reconstructed" or "output-error" (:data:`METHODS`); ``inputs``: the logs as the
    model saw them (for "reconstructed", the torque over each interval rebuilt from the servo's
    law; ``reconstructions`` holds how), each with its own name. ``standard_error``: from the
    residual's noise model (``noise``; the module docstring, "Uncertainty");
    ``white_standard_error``: the textbook one, which takes the residual as white (it is not: for
    comparison only); ``jackknife_error``: over the identification logs' moves (``None`` with
    fewer than 3 moves). ``free`` names the estimated parameters, ``fixed`` those the caller held
    (for the Coulomb model the asymmetry is held at 0 as well). ``correlation`` is the estimates'
    correlation matrix (noise model), in the order of ``free``.
    """

    parameters: Mapping[str, float]
    initial: Mapping[str, float]
    free: tuple[str, ...]
    fixed: Mapping[str, float]
    standard_error: Mapping[str, float]
    white_standard_error: Mapping[str, float]
    jackknife_error: Mapping[str, float] | None
    correlation: np.ndarray
    noise: NoiseModel
    ei: Mapping[str, float]  # log name -> EI (speed) on the identification logs
    ei_angle: Mapping[str, float]
    evaluations: int
    elapsed: float  # s, the estimate with its uncertainties (and the reconstruction)
    moves: int
    message: str
    method: str = "reconstructed"
    logged_torque: str = "sample"
    servo: ServoLaw = ServoLaw()
    inputs: tuple[Log, ...] = ()
    reconstructions: tuple[Reconstruction, ...] | None = None
    #: the parametric bootstrap whose bias was removed from ``parameters`` (None: not corrected)
    bootstrap: Bootstrap | None = None


def _parameter_names(friction: str) -> tuple[str, ...]:
    if friction not in FRICTION_MODELS:
        raise LogError(f"friction model {friction!r} is not known; allowed: {', '.join(FRICTION_MODELS)}")
    return ("inertia", "damping", "friction") + (("asymmetry",) if friction == "directional" else ())


def check_values(values: Mapping[str, float], what: str) -> None:
    """Refuse unknown names and values outside the model's domain (a1 > 0, a2 >= 0, m_f >= 0)."""
    for name, value in values.items():
        if name not in QUANTITIES:
            known = ", ".join(f"{q[3]} ({n})" for n, q in QUANTITIES.items())
            raise LogError(f"{what}: {name!r} is not a parameter; known: {known}")
        symbol = QUANTITIES[name][3]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise LogError(f"{what}: {symbol} = {value!r} is not a finite number")
        if name == "inertia" and value <= 0:
            raise LogError(f"{what}: {symbol} = {value!r} must be > 0")
        if name == "asymmetry" and not 0 <= value < _UPPER_ASYMMETRY:
            raise LogError(f"{what}: {symbol} = {value!r} must be in [0, {_UPPER_ASYMMETRY})")
        if value < 0:
            raise LogError(f"{what}: {symbol} = {value!r} must be >= 0")


def model_input(
    log: Log, method: str = "reconstructed", servo: ServoLaw | None = None, logged_torque: str = "sample"
) -> tuple[Log, Reconstruction | None]:
    """The log as the model is driven by it: the torque reconstructed over each interval, or as logged."""
    servo = ServoLaw() if servo is None else servo
    if method not in METHODS:
        raise LogError(f"method {method!r} is not known; allowed: {', '.join(METHODS)}")
    if method == "output-error":
        return log, None
    rebuilt = reconstruct_torque(log, servo, logged_torque)
    if rebuilt.inconsistent > MAX_INCONSISTENT:
        gains = f"kp {servo.kp:g}, kd {servo.kd:g} s, ki {servo.ki:g} ({servo.gain_convention})"
        raise LogError(
            f"log {log.name}: the logged torque does not follow the servo's law at "
            f"{100 * rebuilt.inconsistent:.1f} % of the moving samples (allowed: up to "
            f"{100 * MAX_INCONSISTENT:g} %) with {gains}, T = {servo.sample_time:g} s, "
            f"{servo.torque_per_count:.6g} N.m per DAC count; check --servo (a Galil KD register value "
            "KD_reg is kd = KD_reg * T) and the torque's unit and calibration, or the torque noise is too "
            "high to recover the servo's samples; --method output-error does not need the law"
        )
    return replace(log, torque=rebuilt.torque), rebuilt


def identify(
    logs: Sequence[Log],
    initial: Mapping[str, float] | None = None,
    friction: str = "coulomb",
    fixed: Mapping[str, float] | None = None,
    jackknife: bool = True,
    method: str = "reconstructed",
    servo: ServoLaw | None = None,
    logged_torque: str = "sample",
    replicas: int | None = None,
    seed: int = DEFAULT_SEED,
) -> Fit:
    """Estimate a1, a2, m_f (and the friction asymmetry) from one or more logs by output error.

    Parameters
    ----------
    logs
        Checked logs (:func:`read_log`), fitted together, each simulated from its own start.
    initial
        Start values (SI) over :data:`DIRECT_MEASUREMENT`, the paper's direct measurement.
    friction
        "coulomb" (the paper's eq. 3: one m_f) or "directional" (m_f and an asymmetry).
    fixed
        Parameters held at a value (SI) instead of estimated, e.g. ``{"friction": 0.0}`` for a
        model without friction.
    jackknife
        Also refit with each move left out, for the between-move uncertainty.
    method
        "reconstructed" (the default): the model is driven by the torque over each log interval
        rebuilt from the logged sample and the servo's law (:func:`reconstruct_torque`), which
        removes the bias of a logger that takes one servo sample in n; "output-error": driven by
        the logged torque as it is (the paper's way, for comparison).
    servo
        The servo chain that made the torque (default: the paper's, :class:`ServoLaw`).
    logged_torque
        "sample" (the logger takes the torque at its instant) or "mean" (over its interval).
    replicas
        Closed-loop replicas of the parametric bootstrap whose bias estimate is removed from the
        fit (:mod:`.bootstrap`; the reconstructed method only). None (the default):
        :data:`~.bootstrap.DEFAULT_REPLICAS` where a torque was rebuilt from one servo sample in n,
        0 (no correction) otherwise.
    seed
        The bootstrap's random seed (the same log and seed give the same estimate).

    Returns
    -------
    Fit
    """
    if method not in METHODS:
        raise LogError(f"method {method!r} is not known; allowed: {', '.join(METHODS)}")
    if logged_torque not in LOGGED_TORQUES:
        raise LogError(f"logged torque {logged_torque!r} is not known; allowed: {', '.join(LOGGED_TORQUES)}")
    servo = (servo or ServoLaw()).check()
    if replicas is not None and (isinstance(replicas, bool) or not isinstance(replicas, int) or replicas < 0):
        raise LogError(f"replicas = {replicas!r}: expected a whole number >= 0 (0: no bootstrap)")
    if replicas and method != "reconstructed":
        raise LogError(
            f"replicas = {replicas}: the bootstrap replays the closed loop under the servo's law, which "
            f"method {method!r} does not use; use the reconstructed method, or replicas = 0"
        )
    if replicas == 1:
        raise LogError("replicas = 1: the bootstrap needs at least 2 replicas for a spread (0: no bootstrap)")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise LogError(f"seed = {seed!r}: the bootstrap's seed is a whole number >= 0")
    names = _parameter_names(friction)
    initial = dict(DIRECT_MEASUREMENT, **(initial or {}))
    held = dict(fixed or {})
    check_values(initial, "initial value")
    check_values(held, "fixed value")
    fixed = dict(held)
    if friction == "coulomb":
        fixed.setdefault("asymmetry", 0.0)
    free = tuple(n for n in names if n not in fixed)
    if not free:
        raise LogError("every parameter is fixed: nothing to identify")
    if not logs:
        raise LogError("no log to identify from")
    started = clock.perf_counter()
    prepared = [model_input(log, method, servo, logged_torque) for log in logs]
    inputs = tuple(log for log, _ in prepared)
    reconstructions = tuple(r for _, r in prepared) if method == "reconstructed" else None
    # scaled unknowns x = p / scale, all of order 1 at the start
    scale = np.array([initial[n] if initial[n] > 0 else DIRECT_MEASUREMENT[n] for n in free])
    x0 = np.array([initial[n] for n in free]) / scale
    lower = np.array([_LOWER[n] for n in free])
    upper = np.array(
        [_UPPER_ASYMMETRY / s if n == "asymmetry" else np.inf for n, s in zip(free, scale, strict=True)]
    )
    x0 = np.clip(x0, lower, np.where(np.isfinite(upper), upper * 0.999, np.inf))
    measured = [log.speed for log in inputs]
    moves = [(i, m) for i, log in enumerate(inputs) for m in find_moves(log)]
    evaluations = 0

    def parameters_of(x):
        return dict(initial, **fixed, **{n: float(v) for n, v in zip(free, x * scale, strict=True)})

    def residuals(x, weights=None):
        nonlocal evaluations
        evaluations += 1
        p = parameters_of(x)
        parts = [model_speed(log, p) - speed for log, speed in zip(inputs, measured, strict=True)]
        if weights is not None:
            parts = [r * w for r, w in zip(parts, weights, strict=True)]
        return np.concatenate(parts)

    solution = least_squares(residuals, x0, bounds=(lower, upper), method="trf", x_scale=1.0)
    estimate = parameters_of(solution.x)
    n_residuals, n_free = solution.fun.size, len(free)
    jacobian = solution.jac / scale  # d residual / d parameter (SI)
    variance = float(np.sum(solution.fun**2)) / max(1, n_residuals - n_free)
    try:
        white = np.sqrt(np.abs(np.diag(np.linalg.inv(jacobian.T @ jacobian) * variance)))
    except np.linalg.LinAlgError:
        white = np.full(n_free, np.nan)
    noise = noise_model_covariance(inputs, estimate, jacobian, solution.fun)
    covariance = noise.covariance
    if replicas is None:
        rebuilt = reconstructions is not None and any(r.decimation > 1 for r in reconstructions)
        replicas = DEFAULT_REPLICAS if rebuilt else 0
    boot = None
    if replicas:

        def identify_replica(copies):  # as the logs were identified, from the estimate, no bootstrap
            options = {"friction": friction, "fixed": held, "method": method, "servo": servo}
            options |= {"logged_torque": logged_torque, "jackknife": False, "replicas": 0}
            again = identify(copies, estimate, **options)
            return again.parameters

        noises = [logged_noise(r, servo, noise.input_noise) for r in reconstructions]
        boot = bootstrap(
            logs, estimate, free, identify_replica, servo, logged_torque, noises, reconstructions,
            replicas, seed, errors=(LogError,),
        )  # fmt: skip
        if boot.replicas >= 2:
            corrected = np.array([estimate[n] for n in free]) - boot.bias
            low = lower * np.where(np.array(free) == "inertia", scale, 1.0)  # a1 > 0, the others >= 0
            high = np.where(np.array(free) == "asymmetry", _UPPER_ASYMMETRY * 0.999, np.inf)
            estimate = dict(estimate, **dict(zip(free, np.clip(corrected, low, high).tolist(), strict=True)))
            covariance = covariance + np.diag(boot.variance)
    sigma = np.sqrt(np.abs(np.diag(covariance)))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    jack = None
    if jackknife and len(moves) >= 3:
        replicates = []
        for i, move in moves:
            weights = [np.ones(len(s)) for s in measured]
            weights[i][move.start : move.stop] = 0.0
            refit = least_squares(residuals, solution.x, bounds=(lower, upper), method="trf", args=(weights,))
            replicates.append(refit.x * scale)
        replicates = np.array(replicates)
        n = len(replicates)
        spread = np.sqrt((n - 1) / n * np.sum((replicates - replicates.mean(axis=0)) ** 2, axis=0))
        jack = MappingProxyType({name: float(s) for name, s in zip(free, spread, strict=True)})
    elapsed = clock.perf_counter() - started
    return Fit(
        parameters=MappingProxyType(estimate),
        initial=MappingProxyType(dict(initial, **fixed)),
        free=free,
        fixed=MappingProxyType(held),
        standard_error=MappingProxyType({name: float(s) for name, s in zip(free, sigma, strict=True)}),
        white_standard_error=MappingProxyType({name: float(s) for name, s in zip(free, white, strict=True)}),
        jackknife_error=jack,
        correlation=correlation,
        noise=noise,
        ei=MappingProxyType({log.name: speed_error_index(log, estimate) for log in inputs}),
        ei_angle=MappingProxyType({log.name: angle_error_index(log, estimate) for log in inputs}),
        evaluations=evaluations,
        elapsed=elapsed,
        moves=len(moves),
        message=solution.message,
        method=method,
        logged_torque=logged_torque,
        servo=servo,
        inputs=inputs,
        reconstructions=reconstructions,
        bootstrap=boot,
    )


# --- the figure -------------------------------------------------------------------------------


def plot_fit(fit: Fit, logs: Sequence[tuple[str, Log]], path: str | Path) -> Path:
    """Save :func:`fit_figure` at ``path``, atomically."""
    return save_figure(fit_figure(fit, logs), path)


def fit_figure(fit: Fit, logs: Sequence[tuple[str, Log]]):
    """Model speed against measured speed, the error and the torque, one row per log (a matplotlib Figure).

    ``logs`` holds ``(role, log)``, the role ("identification" or "validation") for the titles, each
    log as the model saw it (``fit.inputs``, :func:`model_input`).
    """

    figure, axes = subplots(
        len(logs),
        3,
        figsize=(15, 3.2 * len(logs)),
        squeeze=False,
        constrained_layout=True,
        gridspec_kw={"width_ratios": (2.2, 1.4, 1.4)},
    )
    p = fit.parameters
    source = (  # two lines: a title wider than its panel is cut at the figure's edge
        "Model input: the servo's torque\n(the mean over each interval)"
        if fit.method == "reconstructed"
        else "Model input:\nthe logged motor torque"
    )
    for (role, log), (ax_speed, ax_error, ax_torque) in zip(logs, axes, strict=True):
        mid = 0.5 * (log.time[1:] + log.time[:-1])
        model = model_speed(log, p)
        ei = error_index(model, log.speed)
        name = Path(log.name).name
        ax_speed.plot(mid, log.speed, color="k", lw=1.4, label="measured (encoder)")
        ax_speed.plot(mid, model, color="tab:red", lw=1.0, ls="--", label="model, eq. (3)")
        ax_speed.set(xlabel="time [s]", ylabel="motor speed [rad/s]", title=f"{role}: {name}\nEI = {ei:.3f}")
        ax_error.plot(mid, model - log.speed, color="tab:red", lw=0.8)
        ax_error.set(
            xlabel="time [s]", ylabel="model - measured [rad/s]", title="Speed error\n(model - measured)"
        )
        ax_torque.plot(log.time, log.torque, color="tab:blue", lw=0.6)
        ax_torque.set(xlabel="time [s]", ylabel="motor torque [N.m]", title=source)
        for axis in (ax_speed, ax_error, ax_torque):
            axis.grid(True, alpha=0.3)
        ax_speed.legend(fontsize=8, loc="upper right")
    summary = ", ".join(in_paper_units(n, p[n]) for n in p if n in fit.free or n in fit.fixed)
    low, high = PAPER_EI_RANGE
    figure.suptitle(
        f"Output-error fit of eq. (3), --method {fit.method}: {summary}\n"
        f"(paper, Table II: EI {low} to {high})"
    )
    return figure
