"""In-process tests of the S-curve and smoother: ``scurve_durations``, ``scurve_state`` and the
``TrajectoryGenerator`` slave (SPEC section 4).

References, derived by hand for the symmetric 7-segment profile (jerk +j, 0, -j over the
acceleration half; cruise; the mirror image over the deceleration half):

- The velocity over the acceleration half (duration 2*Tj + Ta) is point-symmetric about its
  midpoint, so that half covers v_peak * (2*Tj + Ta) / 2, and the whole move d = v_peak*(2*Tj + Ta)
  + v_peak*Tv, with v_peak = j*Tj*(Tj + Ta).
- v and a reached:   Tj = a/j,  Ta = v/a - a/j,  Tv = d/v - v/a - a/j;
  total = 4*Tj + 2*Ta + Tv = d/v + v/a + a/j.
- v reached, a not (a > sqrt(v*j)):  Tj = sqrt(v/j), Ta = 0, Tv = d/v - 2*Tj.
- a reached, v not:  Tj = a/j, v_peak = a*x with x = Tj + Ta, and d = a*x*(Tj + x), so
  x = (-Tj + sqrt(Tj^2 + 4*d/a)) / 2.
- neither:  Ta = Tv = 0, d = 2*j*Tj^3, Tj = (d/(2*j))^(1/3).

The profile itself is checked against an independent forward integration of the piecewise-constant
jerk (no symmetry trick), and the smoother against its own recursion written out here.
"""

import math

import numpy as np
import pytest
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fmus.slave_support import SlaveFailure
from fmus.trajectory_generator import ENCODER_COUNT, TrajectoryGenerator, scurve_durations, scurve_state

RTOL = 1e-12  # exact closed forms and exact discrete sequences: rounding only
INCH = 0.0254

# The project's default move (17.5 in end to end: the paper's identification run, section
# "system identification"; 30 in/s, 100 in/s^2, 20000 in/s^3 are TrajectoryGenerator's defaults).
V, A, J = 30 * INCH, 100 * INCH, 20000 * INCH
PAPER_DISTANCE = 17.5 * INCH


def hand_durations(regime: str, d: float, v: float, a: float, j: float) -> tuple:
    """(Tj, Ta, Tv) from the hand formulas of the module docstring."""
    if regime == "cruise":
        return a / j, v / a - a / j, d / v - v / a - a / j
    if regime == "cruise, a not reached":
        tj = math.sqrt(v / j)
        return tj, 0.0, d / v - 2 * tj
    if regime == "a reached":
        tj = a / j
        return tj, (-tj + math.sqrt(tj * tj + 4 * d / a)) / 2 - tj, 0.0
    return (d / (2 * j)) ** (1 / 3), 0.0, 0.0


# (regime, signed distance [m], max_acceleration [m/s^2]); V and J as above.
CASES = [
    ("cruise", PAPER_DISTANCE, A),
    ("cruise", -PAPER_DISTANCE, A),
    ("cruise, a not reached", PAPER_DISTANCE, 100.0),  # sqrt(v*j) = 19.7 m/s^2 < a
    ("a reached", 0.1, A),  # d < v*(v/a + a/j) = 0.232 m and d > 2*a^3/j^2 = 1.27e-4 m
    ("a reached", -0.1, A),
    ("a reached", 0.99 * V * (V / A + A / J), A),  # just below the cruise boundary
    ("cruise", 1.01 * V * (V / A + A / J), A),  # just above it
    ("a reached", 1.01 * 2 * A**3 / J**2, A),  # just above the boundary d = 2*a^3/j^2 (x = Tj)
    ("neither", 0.99 * 2 * A**3 / J**2, A),  # just below it
    ("neither", 5e-5, A),  # d < 1.27e-4 m
    ("neither", -5e-5, A),
    ("neither", 1e-9, A),  # tiny move
    ("neither", -1e-12, A),
]
CASE_IDS = [f"{regime}, {d:g} m" for regime, d, _ in CASES]


def forward_profile(t: np.ndarray, distance: float, tj: float, ta: float, tv: float, j: float) -> np.ndarray:
    """Exact (p, v, a) by integrating the 7 jerk segments forward from rest (independent reference)."""
    durations = [tj, ta, tj, tv, tj, ta, tj]
    jerks = [j, 0.0, -j, 0.0, -j, 0.0, j]
    t = np.asarray(t, dtype=float)
    out = np.zeros((3, t.size))
    start, p0, v0, a0 = 0.0, 0.0, 0.0, 0.0
    for duration, jerk in zip(durations, jerks, strict=True):
        s = t - start
        inside = (s >= 0) & (s <= duration)
        si = s[inside]
        out[0, inside] = p0 + v0 * si + a0 * si**2 / 2 + jerk * si**3 / 6
        out[1, inside] = v0 + a0 * si + jerk * si**2 / 2
        out[2, inside] = a0 + jerk * si
        p0, v0, a0 = (
            p0 + v0 * duration + a0 * duration**2 / 2 + jerk * duration**3 / 6,
            v0 + a0 * duration + jerk * duration**2 / 2,
            a0 + jerk * duration,
        )
        start += duration
    out[0, t > start] = p0
    return math.copysign(1.0, distance) * out


def profile(t, distance, durations, j=J) -> np.ndarray:
    return np.array([scurve_state(ti, distance, *durations, j) for ti in t]).T


# --- durations -------------------------------------------------------------------------------------


def test_paper_move_total_duration_by_hand():
    # 17.5 in at 30 in/s, 100 in/s^2, 20000 in/s^3: Tj = 100/20000 = 0.005 s, Ta = 30/100 - 0.005
    # = 0.295 s, Tv = 17.5/30 - 0.3 - 0.005 = 0.278333 s; total = 17.5/30 + 30/100 + 100/20000
    # = 0.583333 + 0.3 + 0.005 = 0.888333 s. Units cancel: the same in inches and in metres.
    for scale in (1.0, INCH):
        tj, ta, tv = scurve_durations(17.5 * scale, 30 * scale, 100 * scale, 20000 * scale)
        np.testing.assert_allclose([tj, ta, tv], [0.005, 0.295, 8.35 / 30.0], rtol=RTOL, err_msg="Tj, Ta, Tv")
        np.testing.assert_allclose(4 * tj + 2 * ta + tv, 2.665 / 3.0, rtol=RTOL, err_msg="total duration")


@pytest.mark.parametrize(("regime", "distance", "a"), CASES, ids=CASE_IDS)
def test_durations_against_hand_formulas(regime, distance, a):
    got = scurve_durations(distance, V, a, J)
    expected = hand_durations(regime, abs(distance), V, a, J)
    # Durations that are 0 by the formula may come out as a rounding residue (~1e-18 s).
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=1e-15, err_msg=f"(Tj, Ta, Tv), {regime}")


def test_zero_distance_is_no_move():
    np.testing.assert_array_equal(scurve_durations(0.0, V, A, J), (0.0, 0.0, 0.0), err_msg="durations")
    for t in (-1.0, 0.0, 0.5, 10.0):
        np.testing.assert_array_equal(
            scurve_state(t, 0.0, 0.0, 0.0, 0.0, J), (0.0, 0.0, 0.0), err_msg=f"t = {t}"
        )


# --- the profile ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("regime", "distance", "a"), CASES, ids=CASE_IDS)
def test_profile_matches_forward_integration(regime, distance, a):
    durations = scurve_durations(distance, V, a, J)
    total = 4 * durations[0] + 2 * durations[1] + durations[2]
    t = np.linspace(-0.01 * total, 1.01 * total, 2001)
    got = profile(t, distance, durations)
    ref = forward_profile(t, distance, *durations, J)
    scale = np.abs(ref).max(axis=1)  # distance, peak velocity, peak acceleration
    for row, name in enumerate(("position", "velocity", "acceleration")):
        np.testing.assert_allclose(
            got[row], ref[row], rtol=RTOL, atol=RTOL * scale[row], err_msg=f"{name}, {regime}"
        )


@pytest.mark.parametrize(("regime", "distance", "a"), CASES, ids=CASE_IDS)
def test_rest_to_rest_and_exact_end(regime, distance, a):
    durations = scurve_durations(distance, V, a, J)
    total = 4 * durations[0] + 2 * durations[1] + durations[2]
    np.testing.assert_array_equal(
        scurve_state(0.0, distance, *durations, J), (0.0, 0.0, 0.0), err_msg="start"
    )
    np.testing.assert_array_equal(
        scurve_state(-1.0, distance, *durations, J), (0.0, 0.0, 0.0), err_msg="before"
    )
    for t in (total, total + 1e-9, 10 * total):
        np.testing.assert_array_equal(
            scurve_state(t, distance, *durations, J), (distance, 0.0, 0.0), err_msg=f"t = {t}"
        )
    # Within delta of either end the jerk is +-j (first and last segment), so the profile there is
    # (j*delta^3/6, j*delta^2/2, j*delta) from rest at the start and (d - j*delta^3/6, j*delta^2/2,
    # -j*delta) into rest at the end (times the sign of the move).
    sign = math.copysign(1.0, distance)
    t_end = total * (1 - 1e-6)
    delta = total - t_end  # exact (Sterbenz)
    cases = [
        (delta, (J * delta**3 / 6, J * delta**2 / 2, J * delta), 0.0),
        (t_end, (abs(distance) - J * delta**3 / 6, J * delta**2 / 2, -J * delta), abs(distance)),
    ]
    for t, expected, offset in cases:
        got = sign * np.array(scurve_state(t, distance, *durations, J))
        # rtol 1e-6: delta^2 and delta^3 terms evaluated as differences of larger terms in the slave.
        np.testing.assert_allclose(
            got, expected, rtol=1e-6, atol=4 * np.finfo(float).eps * offset, err_msg=f"t = {t}"
        )


@pytest.mark.parametrize(("regime", "distance", "a"), CASES, ids=CASE_IDS)
def test_limits_never_exceeded(regime, distance, a):
    # On a fine grid (20000 intervals): |v| <= v_max, |a| <= a_max directly, and the finite
    # differences of position, velocity and acceleration are bounded by v_max, a_max, j_max (a
    # difference quotient is a mean of the derivative). Tolerance 1e-9 relative: the rounding of a
    # difference quotient is below eps*scale/dt, at most 6e-10*j_max here for the tiny move. A jump
    # in the acceleration would show up as a jerk far above the limit.
    durations = scurve_durations(distance, V, a, J)
    total = 4 * durations[0] + 2 * durations[1] + durations[2]
    t = np.linspace(0.0, total, 20001)
    p, v, acc = profile(t, distance, durations)
    dt = t[1] - t[0]
    tol = 1 + 1e-9
    np.testing.assert_array_less(np.abs(v), V * tol, err_msg="velocity limit")
    np.testing.assert_array_less(np.abs(acc), a * tol, err_msg="acceleration limit")
    np.testing.assert_array_less(np.abs(np.diff(p)) / dt, V * tol, err_msg="velocity by finite differences")
    np.testing.assert_array_less(
        np.abs(np.diff(v)) / dt, a * tol, err_msg="acceleration by finite differences"
    )
    np.testing.assert_array_less(np.abs(np.diff(acc)) / dt, J * tol, err_msg="jerk by finite differences")
    # Which limits are reached: by the regime (peak values at the grid's sample nearest the peak,
    # which the grid hits within dt*j of the acceleration and dt^2*j of the velocity).
    reaches_v = regime.startswith("cruise")
    reaches_a = regime in ("cruise", "a reached")
    peak_v = durations[0] * J * (durations[0] + durations[1])
    np.testing.assert_allclose(np.abs(v).max(), peak_v, rtol=1e-6, err_msg="peak velocity j*Tj*(Tj + Ta)")
    np.testing.assert_array_equal(
        [math.isclose(peak_v, V, rel_tol=1e-12), math.isclose(np.abs(acc).max(), a, rel_tol=1e-6)],
        [reaches_v, reaches_a],
        err_msg="limits reached (velocity, acceleration)",
    )


@pytest.mark.parametrize(("regime", "distance", "a"), CASES, ids=CASE_IDS)
def test_continuity_at_segment_boundaries(regime, distance, a):
    # Just before and just after each of the 8 boundaries (and the switch to the mirrored half at
    # mid-move), delta = 1e-9*total apart: position, velocity, acceleration may change by at most
    # 2*delta times their derivative's bound, plus rounding (16 eps of their scale).
    tj, ta, tv = durations = scurve_durations(distance, V, a, J)
    total = 4 * tj + 2 * ta + tv
    boundaries = np.cumsum([tj, ta, tj, tv / 2, tv / 2, tj, ta, tj])
    delta = 1e-9 * total
    before = profile(boundaries - delta, distance, durations)
    after = profile(boundaries + delta, distance, durations)
    peak_v = tj * J * (tj + ta)
    eps = np.finfo(float).eps
    for row, name, bound, scale in (
        (0, "position", peak_v, abs(distance)),
        (1, "velocity", J * tj, peak_v),
        (2, "acceleration", J, J * tj),
    ):
        np.testing.assert_allclose(
            after[row],
            before[row],
            rtol=0,
            atol=2 * delta * bound * (1 + 1e-6) + 16 * eps * scale,
            err_msg=name,
        )


@pytest.mark.parametrize(("regime", "distance", "a"), CASES, ids=CASE_IDS)
def test_negative_move_mirrors_positive(regime, distance, a):
    durations = scurve_durations(distance, V, a, J)
    t = np.linspace(0.0, 4 * durations[0] + 2 * durations[1] + durations[2], 501)
    np.testing.assert_array_equal(
        profile(t, -distance, durations), -profile(t, distance, durations), err_msg="mirror"
    )


# --- the slave and its smoother ------------------------------------------------------------------


def make_generator(**parameters) -> TrajectoryGenerator:
    s = TrajectoryGenerator(instance_name="trajectory")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def run(s: TrajectoryGenerator, steps: int, h: float | None = None, first: int = 0) -> np.ndarray:
    """Rows (position, velocity, acceleration, done) after initialisation and after each step."""
    h = s.sample_time if h is None else h
    rows = [[s.position, s.velocity, s.acceleration, s.done]] if first == 0 else []
    for i in range(first, first + steps):
        np.testing.assert_array_equal(s.do_step(i * h, h), True, err_msg=f"step {i}")
        rows.append([s.position, s.velocity, s.acceleration, s.done])
    return np.array(rows, dtype=float)


def sampled_scurve(s: TrajectoryGenerator, samples: int) -> np.ndarray:
    """The raw S-curve at t_k = k*T: rows (p, v, a) relative to the start position."""
    durations = scurve_durations(s.distance, s.max_velocity, s.max_acceleration, s.max_jerk)
    t = np.arange(samples) * s.sample_time - s.move_start
    return np.array([scurve_state(tk, s.distance, *durations, s.max_jerk) for tk in t])


def test_smoother_is_the_first_order_recursion():
    # y_k = a*y_{k-1} + (1 - a)*u_k, a = exp(-T/tau), on the absolute position (not the slave's
    # deviation form), velocity and acceleration, y_{-1} = rest at the start position.
    s = make_generator(start_position=0.3, move_start=0.02)
    samples = 1500
    got = run(s, samples - 1)
    raw = sampled_scurve(s, samples)
    raw[:, 0] += 0.3
    a = math.exp(-1e-3 / 0.05)
    y, ref = np.array([0.3, 0.0, 0.0]), []
    for u in raw:
        y = a * y + (1 - a) * u
        ref.append(y)
    ref = np.array(ref)
    for row, name, scale in ((0, "position", 1.0), (1, "velocity", V), (2, "acceleration", A)):
        np.testing.assert_allclose(got[:, row], ref[:, row], rtol=RTOL, atol=RTOL * scale, err_msg=name)


def test_smoother_has_unity_dc_gain():
    # A 2 m move cruises at v_max from 0.305 s to 2.63 s. 1.7 s (34 tau) into the cruise the
    # filtered velocity equals the constant input v_max (transient e^-34 ~ 2e-15), the
    # acceleration is 0, and the position lags the ramp by its steady-state lag v*T*a/(1 - a)
    # (from y_k = a*y_{k-1} + (1 - a)*(c + v*T*k) with y_k = c + v*T*k - L: L = a*v*T/(1 - a)).
    s = make_generator(distance=2.0)
    got = run(s, 2000)
    raw = sampled_scurve(s, 2001)
    a = math.exp(-1e-3 / 0.05)
    np.testing.assert_allclose(got[2000, 1], V, rtol=RTOL, err_msg="cruise velocity")
    np.testing.assert_allclose(got[2000, 2], 0.0, atol=RTOL * A, err_msg="cruise acceleration")
    np.testing.assert_allclose(
        raw[2000, 0] - got[2000, 0], a * V * 1e-3 / (1 - a), rtol=1e-9, err_msg="ramp lag"
    )
    # rtol 1e-9: the lag (38 mm) is the difference of two positions of about 1.5 m.


@pytest.mark.parametrize("tau", [0.05, 0.0])
@pytest.mark.parametrize(
    ("start", "distance"), [(0.0, PAPER_DISTANCE), (0.3, -PAPER_DISTANCE), (-0.1, 0.1), (0.2, 1e-9)]
)
def test_command_ends_exactly_on_target(start, distance, tau):
    # After the move and 40 tau more (e^-40 = 4e-18 < eps/2) the command is the target, bit for bit.
    s = make_generator(start_position=start, distance=distance, smoother_time_constant=tau)
    got = run(s, 3000)
    np.testing.assert_array_equal(got[-1, 0], start + distance, err_msg="final position")
    np.testing.assert_allclose(got[-1, 1:3], 0.0, atol=1e-15, err_msg="final velocity and acceleration")


@pytest.mark.parametrize("move_start", [0.0, 0.05])
@pytest.mark.parametrize(("start", "distance"), [(0.0, PAPER_DISTANCE), (0.3, -PAPER_DISTANCE), (0.0, 1e-4)])
def test_smoothed_command_is_monotone(start, distance, move_start):
    # A monotone S-curve through a filter with a positive impulse response stays monotone.
    s = make_generator(start_position=start, distance=distance, move_start=move_start)
    got = run(s, 1500)
    steps = np.diff(got[:, 0]) * math.copysign(1.0, distance)
    np.testing.assert_array_equal(steps >= 0.0, True, err_msg="position steps in the direction of the move")


def test_tau_zero_is_the_raw_sampled_scurve():
    # smoother_time_constant = 0 turns the smoother off (SPEC section 4): the outputs are the
    # sampled S-curve itself, start + p(t_k), v(t_k), a(t_k), exactly.
    s = make_generator(start_position=0.1, smoother_time_constant=0.0, move_start=0.01)
    got = run(s, 1000)
    raw = sampled_scurve(s, 1001)
    np.testing.assert_array_equal(got[:, 1:3], raw[:, 1:3], err_msg="velocity, acceleration")
    np.testing.assert_array_equal(got[:, 0], 0.1 + raw[:, 0], err_msg="position")


@pytest.mark.parametrize(
    ("distance", "tau", "move_start"),
    [
        (PAPER_DISTANCE, 0.05, 0.05),
        (-PAPER_DISTANCE, 0.0, 0.0),
        (0.0, 0.05, 0.1),
        (0.3 * ENCODER_COUNT, 0.05, 0.1),
    ],
)
def test_done_flag(distance, tau, move_start):
    # done: false before move_start; true from the first sample at or after move_start within
    # completion_tolerance (one encoder count) of the target; never false again. Expected from the
    # outputs themselves, sample by sample.
    s = make_generator(
        distance=distance, smoother_time_constant=tau, move_start=move_start, start_position=0.2
    )
    got = run(s, 2000)
    t = np.arange(2001) * 1e-3
    within = np.abs(got[:, 0] - (0.2 + distance)) <= ENCODER_COUNT
    eligible = within & (t >= move_start - 1e-12)
    first = int(np.argmax(eligible))
    np.testing.assert_array_equal(eligible.any(), True, err_msg="premise: the move completes in the run")
    np.testing.assert_array_equal(
        got[:, 3], np.arange(2001) >= first, err_msg=f"done (first at sample {first})"
    )
    np.testing.assert_array_equal(within[first:], True, err_msg="the command never leaves the band")
    if abs(distance) < ENCODER_COUNT:
        np.testing.assert_allclose(
            t[first], move_start, rtol=RTOL, err_msg="a move inside the band is done at once"
        )


def test_zero_distance_holds_the_start_position():
    s = make_generator(distance=0.0, start_position=0.125)
    got = run(s, 200)
    np.testing.assert_array_equal(got[:, :3], np.tile([0.125, 0.0, 0.0], (201, 1)), err_msg="at rest")


@pytest.mark.parametrize("n", [1, 2, 10])
def test_sample_and_hold_with_fractional_steps(n):
    # h = T/n, t = i*h: after step i the outputs hold sample floor((i + 1)/n), equal to the h = T
    # sequence exactly.
    reference = run(make_generator(move_start=0.01), 400)
    s = make_generator(move_start=0.01)
    got = run(s, 400 * n, h=1e-3 / n)
    held = reference[(np.arange(400 * n + 1)) // n]
    np.testing.assert_array_equal(got, held, err_msg=f"outputs with h = T/{n}")


# --- parameters ---------------------------------------------------------------------------------------


BAD_PARAMETERS = [
    ("max_velocity", 0.0, "is out of range: it must be > 0.0"),
    ("max_velocity", -0.762, "is out of range: it must be > 0.0"),
    ("max_acceleration", 0.0, "is out of range: it must be > 0.0"),
    ("max_acceleration", -2.54, "is out of range: it must be > 0.0"),
    ("max_jerk", 0.0, "is out of range: it must be > 0.0"),
    ("max_jerk", -508.0, "is out of range: it must be > 0.0"),
    ("smoother_time_constant", -0.05, "is out of range: it must be >= 0.0"),
    ("sample_time", 0.0, "is out of range: it must be > 0.0"),
    ("sample_time", -1e-3, "is out of range: it must be > 0.0"),
    ("completion_tolerance", -1e-5, "is out of range: it must be >= 0.0"),
    ("distance", math.nan, "is not a finite number: it must be a finite number"),
    ("start_position", math.inf, "is not a finite number: it must be a finite number"),
    ("max_velocity", math.inf, "is not a finite number: it must be a finite number > 0.0"),
    ("max_acceleration", math.nan, "is not a finite number: it must be a finite number > 0.0"),
    ("max_jerk", -math.inf, "is not a finite number: it must be a finite number > 0.0"),
    ("smoother_time_constant", math.nan, "is not a finite number: it must be a finite number >= 0.0"),
    ("sample_time", math.inf, "is not a finite number: it must be a finite number > 0.0"),
    ("move_start", math.nan, "is not a finite number: it must be a finite number"),
]


@pytest.mark.parametrize(("name", "value", "expected"), BAD_PARAMETERS)
def test_bad_parameter_is_refused_with_its_message(name, value, expected):
    s = TrajectoryGenerator(instance_name="trajectory")
    setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    with pytest.raises(SlaveFailure) as info:
        s.exit_initialization_mode()
    message = f"trajectory: parameter {name} = {value!r} {expected}"
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(logged[0].msg, message, err_msg="the logged message")
    np.testing.assert_array_equal(
        f"{name} = {value!r} {expected}" in str(info.value), True, err_msg=str(info.value)
    )


# --- FMU state -------------------------------------------------------------------------------------------


def test_state_round_trip_is_bit_identical():
    # Saved mid-move (sample 300, smoother loaded), with h = T/2 so that the save falls between
    # samples. Restored twice from the same saved dict (a state may be restored many times), and
    # into a fresh instance from its bytes.
    h = 0.5e-3
    s = make_generator(move_start=0.02)
    run(s, 601, h=h)
    saved = s._get_fmu_state()
    for name in ("_sample", "_start_time", "_filtered", "_durations"):
        np.testing.assert_array_equal(name in saved, True, err_msg=f"{name} saved")
    serialised = Fmi2Slave._fmu_state_to_bytes(saved)
    first = run(s, 3400, h=h, first=601)  # to t = 2 s, past completion
    for attempt in range(2):
        s._set_fmu_state(saved)
        np.testing.assert_array_equal(run(s, 3400, h=h, first=601), first, err_msg=f"restore {attempt + 1}")
    fresh = make_generator(distance=0.01)
    fresh._set_fmu_state(Fmi2Slave._fmu_state_from_bytes(serialised))
    np.testing.assert_array_equal(
        run(fresh, 3400, h=h, first=601), first, err_msg="fresh instance, from bytes"
    )
    np.testing.assert_array_equal(first[-1, 3], 1.0, err_msg="premise: the continuation reaches done")
