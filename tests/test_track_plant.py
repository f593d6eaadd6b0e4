"""In-process tests of the rigid track: ``step_rigid_track`` and the ``TrackPlant`` slave.

The reference for the free motion is the closed-form solution of (paper eq. 3, SPEC section 1)

    a1 * theta'' + a2 * theta' = F,      F = M - m_f * sign(theta')  (constant while s is fixed)

written here in its own form, independent of the slave's phi1/phi2 functions, and evaluated in
50-digit decimal arithmetic so that the reference itself carries no rounding error:

    a2 > 0:  omega(t) = w + (omega0 - w) * exp(-t/tau),  w = F/a2,  tau = a1/a2
             theta(t) = theta0 + w*t + tau*(omega0 - w)*(1 - exp(-t/tau))
    a2 = 0:  omega(t) = omega0 + (F/a1)*t,  theta(t) = theta0 + omega0*t + (F/(2*a1))*t**2

A stop (F opposing the motion) happens at omega(t*) = 0:

    t* = tau * ln(1 - omega0*a2/F)           (a2 > 0);    t* = -omega0*a1/F   (a2 = 0)

and the position there follows from integrating the equation of motion once over [0, t*]
(momentum balance), a second independent form:

    a1*(0 - omega0) + a2*(theta* - theta0) = F*t*   ->   theta* = theta0 + (F*t* + a1*omega0)/a2
    a2 = 0: constant deceleration, theta* = theta0 + omega0*t*/2
"""

import decimal
import math
import re

import numpy as np
import pytest
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fmus.slave_support import SlaveFailure
from fmus.track_plant import (
    DEFAULT_DAMPING,
    DEFAULT_FRICTION,
    DEFAULT_INERTIA,
    DEFAULT_LEAD,
    TrackPlant,
    step_rigid_track,
)

# Exact integration: the only error is rounding, a few eps per step (measured: below 6e-14 after
# 2000 steps), so every comparison with the closed form is at rtol 1e-12.
RTOL = 1e-12
DECIMAL_DIGITS = 50

# The paper's identified plant (SPEC section 2), and a strongly damped variant whose time constant
# a1/a2 = 63 ms is comparable to the step sizes (exercises the expm1 branch, not only the series).
PAPER = {
    "inertia": DEFAULT_INERTIA,
    "damping": DEFAULT_DAMPING,
    "coulomb_friction": DEFAULT_FRICTION,
    "static_friction": DEFAULT_FRICTION,
}
DAMPED = {**PAPER, "damping": 0.05}
UNDAMPED = {**PAPER, "damping": 0.0}
# Breakaway above sliding friction (the usual case; the paper's 0.56 / 0.76 lb.in forward and
# backward friction show that m_f is not one number): stiction at |M| = static friction is then
# distinguishable from sliding with a zero net torque.
STICKY = {**PAPER, "coulomb_friction": 0.8 * DEFAULT_FRICTION}
PLANTS = {"paper": PAPER, "damped": DAMPED, "undamped": UNDAMPED, "sticky": STICKY}


# --- references -------------------------------------------------------------------------------


def _d(x: float) -> decimal.Decimal:
    return decimal.Decimal(x)  # exact conversion of the binary float


def free_motion(theta0, omega0, net_torque, t, inertia, damping):
    """Closed-form (theta, omega) at t under a constant net torque, in 50-digit arithmetic."""
    with decimal.localcontext() as ctx:
        ctx.prec = DECIMAL_DIGITS
        th0, w0, f, t, i, c = map(_d, (theta0, omega0, net_torque, t, inertia, damping))
        if c == 0:
            return float(th0 + w0 * t + f / (2 * i) * t * t), float(w0 + f / i * t)
        tau = i / c
        w_inf = f / c
        e = (-t / tau).exp()
        omega = w_inf + (w0 - w_inf) * e
        theta = th0 + w_inf * t + tau * (w0 - w_inf) * (1 - e)
        return float(theta), float(omega)


def stop(theta0, omega0, net_torque, inertia, damping):
    """Time to stop t* and the position theta* there (momentum balance), 50-digit arithmetic."""
    with decimal.localcontext() as ctx:
        ctx.prec = DECIMAL_DIGITS
        th0, w0, f, i, c = map(_d, (theta0, omega0, net_torque, inertia, damping))
        if c == 0:
            t_stop = -w0 * i / f
            return float(t_stop), float(th0 + w0 * t_stop / 2)
        t_stop = i / c * (1 - w0 * c / f).ln()
        return float(t_stop), float(th0 + (f * t_stop + i * w0) / c)


def run_steps(theta, omega, torque, h, n, plant):
    """Apply step_rigid_track n times; return the arrays of theta and omega after each step."""
    thetas, omegas = [], []
    for _ in range(n):
        theta, omega = step_rigid_track(theta, omega, torque, h, **plant)
        thetas.append(theta)
        omegas.append(omega)
    return np.array(thetas), np.array(omegas)


def make_plant(**parameters) -> TrackPlant:
    s = TrackPlant(instance_name="plant")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


# --- free motion against the closed form -------------------------------------------------------


@pytest.mark.parametrize("plant_name", PLANTS)
@pytest.mark.parametrize(
    ("h", "n"),
    [(1e-4, 2000), (1e-3, 300), (1e-2, 40), (0.1, 5), (0.35, 1)],
)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_driven_motion_matches_closed_form(plant_name, h, n, sign):
    # Moving forward at 2 rad/s with 0.5 N.m (about 7 x friction) pushing: s stays +1, so
    # F = M - m_f is constant and the closed form holds over the whole run. Mirrored for sign -1.
    plant = PLANTS[plant_name]
    theta0, omega0, torque = sign * 0.3, sign * 2.0, sign * 0.5
    net = torque - sign * plant["coulomb_friction"]
    thetas, omegas = run_steps(theta0, omega0, torque, h, n, plant)
    reference = [
        free_motion(theta0, omega0, net, (k + 1) * h, plant["inertia"], plant["damping"]) for k in range(n)
    ]
    ref_theta, ref_omega = np.array(reference).T
    np.testing.assert_allclose(thetas, ref_theta, rtol=RTOL, err_msg=f"theta, {plant_name}, h = {h}")
    np.testing.assert_allclose(omegas, ref_omega, rtol=RTOL, err_msg=f"omega, {plant_name}, h = {h}")


@pytest.mark.parametrize("plant_name", PLANTS)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_coasting_deceleration_without_stop_matches_closed_form(plant_name, sign):
    # Coasting at 50 rad/s with no torque: friction and damping brake it, F = -s*m_f opposes the
    # motion, but the stop (0.22 s damped, about 2 s otherwise) lies beyond the 0.2 s simulated.
    plant = PLANTS[plant_name]
    theta0, omega0, h, n = 0.0, sign * 50.0, 5e-3, 40
    net = -sign * plant["coulomb_friction"]
    t_stop, _ = stop(theta0, omega0, net, plant["inertia"], plant["damping"])
    np.testing.assert_array_less(n * h, t_stop, err_msg="the test's premise: no stop inside the run")
    thetas, omegas = run_steps(theta0, omega0, 0.0, h, n, plant)
    ref = np.array(
        [free_motion(theta0, omega0, net, (k + 1) * h, plant["inertia"], plant["damping"]) for k in range(n)]
    )
    np.testing.assert_allclose(thetas, ref[:, 0], rtol=RTOL, err_msg=f"theta, {plant_name}")
    np.testing.assert_allclose(omegas, ref[:, 1], rtol=RTOL, err_msg=f"omega, {plant_name}")


def test_undamped_motion_is_the_exact_parabola():
    # damping = 0: theta = theta0 + omega0*t + (F/(2*a1))*t^2, here with binary-exact numbers
    # (a1 = 0.5, F = 1 - 0.25 = 0.75, t = 0.5) so that the result is exact in floating point.
    theta, omega = step_rigid_track(
        1.0, 2.0, 1.0, 0.5, inertia=0.5, damping=0.0, coulomb_friction=0.25, static_friction=0.25
    )
    np.testing.assert_allclose(
        [theta, omega],
        [1.0 + 2.0 * 0.5 + 0.75 / (2 * 0.5) * 0.25, 2.0 + 0.75 / 0.5 * 0.5],
        rtol=RTOL,
        err_msg="undamped step against the parabola",
    )


# --- exactness: one step equals many sub-steps -------------------------------------------------


@pytest.mark.parametrize("plant_name", PLANTS)
@pytest.mark.parametrize(
    ("theta0", "omega0", "torque", "h"),
    [
        (0.1, 3.0, 0.4, 0.05),  # driven forward
        (0.0, 50.0, 0.0, 0.5),  # coasting, no stop
        (0.0, 1.0, 0.03, 0.2),  # stops inside the step and sticks (|M| < static friction)
        (0.0, 1.0, -0.5, 0.2),  # stops inside the step and reverses
        (0.0, -1.0, 0.5, 0.2),  # the same, mirrored
    ],
)
def test_one_step_equals_many_substeps(plant_name, theta0, omega0, torque, h):
    # Exact integration: the solution over h does not depend on how h is split.
    plant = PLANTS[plant_name]
    one = step_rigid_track(theta0, omega0, torque, h, **plant)
    for pieces in (2, 7, 1000):
        theta, omega = theta0, omega0
        for _ in range(pieces):
            theta, omega = step_rigid_track(theta, omega, torque, h / pieces, **plant)
        # omega is compared against the velocity scale, not its own (possibly zero) value.
        np.testing.assert_allclose(theta, one[0], rtol=RTOL, err_msg=f"theta, {pieces} pieces")
        np.testing.assert_allclose(
            omega, one[1], rtol=RTOL, atol=RTOL * abs(omega0), err_msg=f"omega, {pieces} pieces"
        )


# --- stiction and breakaway ----------------------------------------------------------------------


@pytest.mark.parametrize("factor", [0.0, 0.5, 0.999, 1.0, -0.5, -1.0])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_stiction_holds_at_rest(plant_name, factor):
    # At rest with |M| <= static friction (SPEC section 1), equality included: the track stays,
    # bit for bit, over any step.
    plant = PLANTS[plant_name]
    torque = factor * plant["static_friction"]
    for h in (1e-3, 1.0):
        theta, omega = step_rigid_track(0.25, 0.0, torque, h, **plant)
        np.testing.assert_array_equal([theta, omega], [0.25, 0.0], err_msg=f"M = {torque!r}, h = {h}")


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_breakaway_just_above_static_friction(plant_name, sign):
    # |M| = static friction * (1 + 1e-6): the track breaks away in the direction of M and moves
    # under F = M - s*m_f (a tiny net torque, 7.5e-8 N.m) as the closed form says.
    plant = PLANTS[plant_name]
    torque = sign * plant["static_friction"] * (1.0 + 1e-6)
    net = torque - sign * plant["coulomb_friction"]
    theta, omega = step_rigid_track(0.0, 0.0, torque, 0.01, **plant)
    ref = free_motion(0.0, 0.0, net, 0.01, plant["inertia"], plant["damping"])
    np.testing.assert_array_less(0.0, sign * omega, err_msg="moves in the direction of the torque")
    np.testing.assert_allclose([theta, omega], ref, rtol=1e-9, err_msg="breakaway motion")
    # rtol 1e-9: the net torque M - m_f cancels 6 digits, leaving about 1e-10 relative rounding.


def test_breakaway_cannot_sustain_sliding_when_coulomb_exceeds_static():
    # m_f > static friction and static < |M| < m_f: breaking away would leave a net torque against
    # the motion, so the track stays at rest (the slave's documented rule).
    plant = {**PAPER, "coulomb_friction": 1.2 * PAPER["static_friction"]}
    torque = 1.1 * PAPER["static_friction"]
    theta, omega = step_rigid_track(0.5, 0.0, torque, 0.1, **plant)
    np.testing.assert_array_equal([theta, omega], [0.5, 0.0], err_msg="stays at rest")


# --- stop inside a step -------------------------------------------------------------------------


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_stop_inside_step_is_located(plant_name, sign):
    # Moving at 1 rad/s with M = +-0.5*m_f (helping the motion, but less than friction):
    # F = M - s*m_f = -s*0.5*m_f brakes the track to a stop at t* (about 85 ms) inside a 0.2 s
    # step; after the stop |M| < static friction, so it stays there with omega exactly 0.0.
    plant = PLANTS[plant_name]
    theta0, omega0 = 0.125, sign * 1.0
    torque = sign * 0.5 * plant["static_friction"]
    net = torque - sign * plant["coulomb_friction"]
    t_stop, theta_stop = stop(theta0, omega0, net, plant["inertia"], plant["damping"])
    np.testing.assert_array_less(t_stop, 0.2, err_msg="the test's premise: the stop is inside the step")
    theta, omega = step_rigid_track(theta0, omega0, torque, 0.2, **plant)
    np.testing.assert_allclose(theta, theta_stop, rtol=RTOL, err_msg="position at the stop")
    np.testing.assert_array_equal(omega, 0.0, err_msg="omega after the stop")
    # And it stays there, bit for bit.
    theta2, omega2 = step_rigid_track(theta, omega, torque, 0.2, **plant)
    np.testing.assert_array_equal([theta2, omega2], [theta, 0.0], err_msg="stuck after the stop")


@pytest.mark.parametrize("plant_name", PLANTS)
def test_stop_exactly_at_step_end_gives_zero_velocity(plant_name):
    # A step that ends exactly where the velocity reaches zero: omega must be 0.0, never a tiny
    # negative value (which would flip the friction's sign on the next step).
    plant = PLANTS[plant_name]
    net = -plant["coulomb_friction"]
    t_stop, theta_stop = stop(0.0, 1.0, net, plant["inertia"], plant["damping"])
    theta, omega = step_rigid_track(0.0, 1.0, 0.0, t_stop, **plant)
    np.testing.assert_array_equal(omega, 0.0, err_msg="omega at the end of a step ending on the stop")
    np.testing.assert_allclose(theta, theta_stop, rtol=RTOL, err_msg="position at the stop")


@pytest.mark.parametrize("plant_name", PLANTS)
@pytest.mark.parametrize(
    ("omega0", "torque"), [(1.0, 0.0), (0.37, 0.03), (5.0, -0.05), (-1.0, 0.0), (-2.3, 0.05)]
)
def test_no_sign_flip_at_a_stop_near_the_step_end(plant_name, omega0, torque):
    # Steps ending within +-200 ulps of the stop time t*: the velocity is never of the opposite
    # sign (a rounding residue past the stop would reverse the friction on the next step). The
    # sticking torques (|M| <= static friction) keep it at rest after the stop.
    plant = PLANTS[plant_name]
    sign = math.copysign(1.0, omega0)
    net = torque - sign * plant["coulomb_friction"]
    t_stop, theta_stop = stop(0.0, omega0, net, plant["inertia"], plant["damping"])
    steps = t_stop * (1.0 + np.arange(-200, 201) * np.finfo(float).eps)
    results = np.array([step_rigid_track(0.0, omega0, torque, float(h), **plant) for h in steps])
    np.testing.assert_array_equal(
        results[:, 1] * sign >= 0.0, True, err_msg="omega keeps its sign up to the stop"
    )
    np.testing.assert_allclose(results[:, 0], theta_stop, rtol=RTOL, err_msg="position at the stop")


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_velocity_reversal_inside_one_step(plant_name, sign):
    # Moving + at 1 rad/s, M = -0.5 N.m (|M| > static friction): piece 1 brakes under
    # F1 = M - m_f to a stop at t*, piece 2 starts from rest and moves - under F2 = M + m_f for
    # the rest of the step. Reference: the closed form of each piece, chained at the stop.
    plant = PLANTS[plant_name]
    theta0, omega0, torque, h = 0.0, sign * 1.0, -sign * 0.5, 0.05
    f1 = torque - sign * plant["coulomb_friction"]
    f2 = torque + sign * plant["coulomb_friction"]
    t_stop, theta_stop = stop(theta0, omega0, f1, plant["inertia"], plant["damping"])
    np.testing.assert_array_less(t_stop, h, err_msg="the test's premise: the stop is inside the step")
    ref = free_motion(theta_stop, 0.0, f2, h - t_stop, plant["inertia"], plant["damping"])
    theta, omega = step_rigid_track(theta0, omega0, torque, h, **plant)
    np.testing.assert_array_less(0.0, -sign * omega, err_msg="moving the other way at the end")
    np.testing.assert_allclose([theta, omega], ref, rtol=RTOL, err_msg="theta, omega after the reversal")


# --- the slave ------------------------------------------------------------------------------------


def test_defaults_are_the_papers_identified_plant():
    # SPEC section 2 table (6 significant digits there, hence rtol 1e-5).
    s = make_plant()
    np.testing.assert_allclose(
        [s.inertia, s.damping, s.coulomb_friction, s.static_friction, s.lead],
        [3.16358e-3, 6.44014e-4, 7.45700e-2, 7.45700e-2, 9.33907e-3],
        rtol=1e-5,
        err_msg="default inertia, damping, friction, lead",
    )
    # SPEC section 2: lead = r2*r0/r1 = 0.367682 in/rad (Table I) = 636.62 count/rad x 0.57755 mil.
    np.testing.assert_allclose(DEFAULT_LEAD / 0.0254, 0.367682, rtol=1e-5, err_msg="lead in in/rad")


def test_slave_outputs_track_position_and_velocity():
    # position = lead * theta, velocity = lead * omega, from the start values on, and each step
    # equals step_rigid_track with the slave's parameters.
    s = make_plant(theta_start=0.5, omega_start=-1.5, lead=0.01)
    np.testing.assert_allclose(
        [s.position, s.velocity], [0.005, -0.015], rtol=RTOL, err_msg="after initialisation"
    )
    theta, omega = 0.5, -1.5
    for k, torque in enumerate([0.3, 0.3, -0.2, 0.0, 0.05, -1.0]):
        s.torque = torque
        np.testing.assert_array_equal(s.do_step(k * 1e-3, 1e-3), True, err_msg="do_step accepted")
        theta, omega = step_rigid_track(theta, omega, torque, 1e-3, **PAPER)
        np.testing.assert_array_equal([s.theta, s.omega], [theta, omega], err_msg=f"state after step {k}")
        np.testing.assert_allclose(
            [s.position, s.velocity],
            [0.01 * theta, 0.01 * omega],
            rtol=RTOL,
            err_msg=f"outputs after step {k}",
        )


BAD_PARAMETERS = [
    ("inertia", 0.0, "must be > 0.0"),
    ("inertia", -3e-3, "must be > 0.0"),
    ("damping", -1e-6, "must be >= 0.0"),
    ("coulomb_friction", -0.07, "must be >= 0.0"),
    ("static_friction", -0.07, "must be >= 0.0"),
    ("lead", 0.0, "must be > 0.0"),
    ("lead", -9e-3, "must be > 0.0"),
    ("inertia", math.nan, "is not a finite number: it must be a finite number > 0.0"),
    ("damping", math.inf, "is not a finite number: it must be a finite number >= 0.0"),
    ("coulomb_friction", math.nan, "is not a finite number: it must be a finite number >= 0.0"),
    ("static_friction", -math.inf, "is not a finite number: it must be a finite number >= 0.0"),
    ("lead", math.inf, "is not a finite number: it must be a finite number > 0.0"),
    ("theta_start", math.nan, "is not a finite number: it must be a finite number"),
    ("omega_start", math.inf, "is not a finite number: it must be a finite number"),
]


@pytest.mark.parametrize(("name", "value", "expected"), BAD_PARAMETERS)
def test_bad_parameter_is_refused_with_its_message(name, value, expected):
    s = TrackPlant(instance_name="plant")
    setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    with pytest.raises(SlaveFailure, match=re.escape(f"parameter {name} = {value!r}")) as info:
        s.exit_initialization_mode()
    message = f"plant: parameter {name} = {value!r}"
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(logged[0].msg.startswith(message), True, err_msg=logged[0].msg)
    np.testing.assert_array_equal(expected in logged[0].msg, True, err_msg=logged[0].msg)
    np.testing.assert_array_equal(expected in str(info.value), True, err_msg=str(info.value))


def test_several_bad_parameters_are_all_reported():
    s = TrackPlant(instance_name="plant")
    s.inertia, s.lead = -1.0, 0.0
    with pytest.raises(SlaveFailure, match="inertia.*lead"):
        s.exit_initialization_mode()
    names = sorted(m.msg.split(" = ")[0] for m in s.log_queue)
    np.testing.assert_array_equal(
        names, ["plant: parameter inertia", "plant: parameter lead"], err_msg="both reported"
    )


@pytest.mark.parametrize("torque", [math.nan, math.inf, -math.inf])
def test_non_finite_torque_fails_loudly_and_latches(torque):
    s = make_plant(theta_start=0.5, omega_start=1.0)
    s.torque = 0.1
    s.do_step(0.0, 1e-3)
    s.torque = torque
    with pytest.raises(SlaveFailure, match=re.escape(f"input torque = {torque!r}")):  # fmi2Fatal
        s.do_step(1e-3, 1e-3)
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(f"input torque = {torque!r}" in logged[0].msg, True, err_msg=logged[0].msg)
    # a master that ignores the status records NaN and gets no more steps
    np.testing.assert_array_equal(math.isnan(s.theta) and math.isnan(s.position), True, err_msg="NaN outputs")
    s.torque = 0.0
    np.testing.assert_array_equal(s.do_step(2 * 1e-3, 1e-3), False, err_msg="latched")


# --- FMU state -----------------------------------------------------------------------------------


def _continue(s: TrackPlant, k0: int, torques) -> np.ndarray:
    rows = []
    for k, torque in enumerate(torques, start=k0):
        s.torque = torque
        s.do_step(k * 1e-3, 1e-3)
        rows.append([s.theta, s.omega, s.position, s.velocity])
    return np.array(rows)


def test_state_round_trip_is_bit_identical():
    # Torque sequence that drives, brakes to a stop, sticks and reverses, so that the saved state
    # is mid-motion and the continuation goes through every branch.
    torques = list(np.concatenate([np.full(40, 0.3), np.full(60, -0.05), np.full(40, -0.3)]))
    s = make_plant(theta_start=0.1)
    _continue(s, 0, torques[:20])
    saved = s._get_fmu_state()
    serialised = Fmi2Slave._fmu_state_to_bytes(saved)
    first = _continue(s, 20, torques[20:])

    s._set_fmu_state(saved)
    again = _continue(s, 20, torques[20:])
    np.testing.assert_array_equal(again, first, err_msg="continuation after restoring the saved state")

    fresh = make_plant()
    fresh._set_fmu_state(Fmi2Slave._fmu_state_from_bytes(serialised))
    from_bytes = _continue(fresh, 20, torques[20:])
    np.testing.assert_array_equal(
        from_bytes, first, err_msg="continuation of a fresh instance from the bytes"
    )


# --- friction along the track: direction asymmetry and position ripple (paper, Figure 4) ---

ASYMMETRY = 0.1 / 0.66  # paper: 0.56 lb.in forward, 0.76 backward, around the 0.66 average


@pytest.mark.parametrize(("direction", "scale"), [(1.0, 1 - ASYMMETRY), (-1.0, 1 + ASYMMETRY)])
def test_asymmetric_breakaway_torque_per_direction(direction, scale):
    limit = DEFAULT_FRICTION * scale  # forward 0.56, backward 0.76 lb.in
    held = step_rigid_track(0.0, 0.0, direction * limit, 1e-3, **PAPER, asymmetry=ASYMMETRY)
    np.testing.assert_array_equal(held, (0.0, 0.0), err_msg="at the breakaway torque it holds")
    moving = step_rigid_track(0.0, 0.0, direction * limit * 1.01, 1e-3, **PAPER, asymmetry=ASYMMETRY)
    assert moving[1] * direction > 0.0, "just above the breakaway torque it moves that way"


def test_asymmetric_sliding_friction_against_the_closed_form():
    # moving backward at 20 rad/s with no torque: F = +m_f (1 + a), constant; 1 ms is no stop
    a1, a2 = DEFAULT_INERTIA, DEFAULT_DAMPING
    force = DEFAULT_FRICTION * (1 + ASYMMETRY)
    h, omega0 = 1e-3, -20.0
    tau, w = a1 / a2, force / a2
    expected = w + (omega0 - w) * math.exp(-h / tau)
    _, omega = step_rigid_track(0.0, omega0, 0.0, h, **PAPER, asymmetry=ASYMMETRY)
    np.testing.assert_allclose(omega, expected, rtol=1e-12)


def test_friction_ripple_follows_the_position_where_the_step_starts():
    slave = TrackPlant(instance_name="plant")
    slave.friction_ripple, slave.friction_ripple_period = 0.5, 0.1
    slave.theta_start = 0.025 / slave.lead  # a quarter period: friction x 1.5
    slave.exit_initialization_mode()
    slave.torque = 1.4 * DEFAULT_FRICTION  # above the uniform 0.66 lb.in, below 1.5 x
    assert slave.do_step(0.0, 1e-3)
    np.testing.assert_array_equal(slave.omega, 0.0, err_msg="held by the higher local friction")
    slave.theta = 0.075 / slave.lead  # three quarters: friction x 0.5
    slave.position = 0.075
    assert slave.do_step(1e-3, 1e-3)
    assert slave.omega > 0.0


def test_default_friction_shape_is_the_uniform_model_bit_for_bit():
    uniform = step_rigid_track(0.1, 3.0, -0.2, 1e-3, **PAPER)
    shaped = step_rigid_track(0.1, 3.0, -0.2, 1e-3, **PAPER, asymmetry=0.0)
    assert uniform == shaped


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("friction_asymmetry", 1.0, "parameter friction_asymmetry = 1.0 is out of range: it must be < 1.0"),
        (
            "friction_asymmetry",
            -0.1,
            "parameter friction_asymmetry = -0.1 is out of range: it must be >= 0.0",
        ),
        ("friction_ripple", 2.0, "parameter friction_ripple = 2.0 is out of range: it must be < 1.0"),
        (
            "friction_ripple_period",
            0.0,
            "parameter friction_ripple_period = 0.0 is out of range: it must be > 0.0",
        ),
    ],
)
def test_friction_shape_parameters_are_checked(name, value, message):
    slave = TrackPlant(instance_name="plant")
    setattr(slave, name, value)
    with pytest.raises(SlaveFailure, match=re.escape(message)):
        slave.exit_initialization_mode()
    assert [m.msg for m in slave.log_queue] == [f"plant: {message}"]
