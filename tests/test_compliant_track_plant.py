"""Tests of the compliant track: ``step_compliant_track`` and the ``CompliantTrackPlant`` slave.

In-process first (the physics function and the slave class), then the built FMU through fmpy.

References, each independent of the module's matrices:

- the rigid limit is ``fmus.track_plant.step_rigid_track`` (paper eq. 3) with
  a1 = J + (m_p + m_a) * lead^2;
- the free oscillation is the closed form of the undamped chain. Motor stuck (held by stiction),
  the platform-arm pair on the belt has omega^2 = (B -+ sqrt(B^2 - 4 m_p m_a k_b k_a)) / (2 m_p m_a),
  B = m_a (k_b + k_a) + m_p k_a, and the mode shape x_e / x_p = (k_b + k_a - omega^2 m_p) / k_a.
  Motor free (no friction), the three-mass chain m_m = J / lead^2, m_p, m_a has, besides the rigid
  mode, m_m m_p m_a L^2 - (k_b m_a (m_m + m_p) + k_a m_m (m_p + m_a)) L + k_b k_a (m_m + m_p + m_a)
  = 0 with L = omega^2, and the mode shape x_p / x_m = (k_b - L m_m) / k_b,
  x_e / x_p = k_a / (k_a - L m_a). Started on a mode shape at rest, every coordinate is
  x0 * cos(omega t): compared at every step;
- the breakaway of a stuck motor under a swinging arm: with the motor at theta = 0 and the
  undamped pair started on its lower mode with x_p(0) = -S / (lead k_b), the torque on the shaft
  other than friction is P(t) = M - lead F_b = M - S cos(omega_1 t), which first exceeds the
  static friction S at cos(omega_1 t*) = (M - S) / S.
"""

import math
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

import fmus
from fmus.compliant_track_plant import (
    DEFAULT_ARM_MASS,
    DEFAULT_FRICTION,
    DEFAULT_MOTOR_INERTIA,
    DEFAULT_PLATFORM_MASS,
    TRANSLATING_MASS,
    CompliantTrack,
    CompliantTrackPlant,
    _propagators,
    _system,
    matrix_exponential,
    mechanical_energy,
    step_compliant_track,
)
from fmus.slave_support import SlaveFailure
from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_INERTIA, DEFAULT_LEAD, step_rigid_track
from orchestrator.builder.build import build_fmu

LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
T = 1e-3
DEFAULT = CompliantTrack()
LEAD = DEFAULT.lead
UNDAMPED = CompliantTrack(belt_damping=0.0, arm_damping=0.0)
FREE = CompliantTrack(
    belt_damping=0.0, arm_damping=0.0, damping=0.0, coulomb_friction=0.0, static_friction=0.0
)
# Exact integration: only rounding separates two ways of splitting an interval. Measured: below
# 1.5e-13 relative (positions) and 2.5e-13 rad/s (speeds of a few rad/s) with 100 sub-steps.
SPLIT_RTOL = 1e-11


def moving(omega: float, theta: float = 0.1) -> tuple:
    """All three bodies together at the motor's position and speed, springs relaxed."""
    return (theta, omega, LEAD * theta, LEAD * omega, LEAD * theta, LEAD * omega)


def run(state, torques, track, h=T) -> np.ndarray:
    rows = []
    for torque in torques:
        state = step_compliant_track(state, torque, h, track)
        rows.append(state)
    return np.array(rows)


def make_plant(**parameters) -> CompliantTrackPlant:
    s = CompliantTrackPlant(instance_name="plant")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


# --- defaults ----------------------------------------------------------------------------------


def test_rigid_limit_inertia_is_the_identified_a1():
    # SPEC section 2: a1 = 0.028 lb.in.s^2 (identification), the TrackPlant default; Table I:
    # J = I0 + (I1 + I2)(r0/r1)^2 = 0.00187 + 0.0025 * (0.4425/1.52)^2 = 0.0020819 lb.in.s^2.
    np.testing.assert_allclose(
        DEFAULT.rigid_inertia, DEFAULT_INERTIA, rtol=1e-15, err_msg="J + M lead^2 = a1"
    )
    np.testing.assert_allclose(DEFAULT.rigid_inertia / LB_IN, 0.028, rtol=1e-15, err_msg="a1 in lb.in.s^2")
    np.testing.assert_allclose(DEFAULT_MOTOR_INERTIA / LB_IN, 0.0020819, rtol=1e-4, err_msg="J, Table I")
    np.testing.assert_allclose(DEFAULT.lead, DEFAULT_LEAD, rtol=0, err_msg="lead as TrackPlant")
    np.testing.assert_allclose(
        DEFAULT_PLATFORM_MASS + DEFAULT_ARM_MASS, TRANSLATING_MASS, rtol=1e-15, err_msg="split"
    )
    # the translating mass implied by a1 (33.58 kg) against the paper's m = 68 lb = 30.84 kg
    np.testing.assert_allclose(TRANSLATING_MASS, 33.575, rtol=1e-4, err_msg="(a1 - J) / lead^2")


def _modes(track: CompliantTrack, locked: bool) -> list:
    """(frequency [Hz], damping ratio) of the oscillating modes, from M, C, K written here."""
    mm = track.motor_inertia / track.lead**2
    kb, ka, cb, ca = track.belt_stiffness, track.arm_stiffness, track.belt_damping, track.arm_damping
    cm = track.damping / track.lead**2
    m = np.diag([mm, track.platform_mass, track.arm_mass])
    k = np.array([[kb, -kb, 0.0], [-kb, kb + ka, -ka], [0.0, -ka, ka]])
    c = np.array([[cb + cm, -cb, 0.0], [-cb, cb + ca, -ca], [0.0, -ca, ca]])
    keep = [1, 2] if locked else [0, 1, 2]
    m, k, c = (x[np.ix_(keep, keep)] for x in (m, k, c))
    n = len(keep)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    poles = [p for p in np.linalg.eigvals(a) if p.imag > 0]
    return sorted((abs(p) / (2 * np.pi), -p.real / abs(p)) for p in poles)


@pytest.mark.parametrize(
    ("locked", "expected"),
    [(False, [(10.77, 0.0218), (184.6, 0.186)]), (True, [(9.969, 0.0199), (54.36, 0.0547)])],
)
def test_default_modes_are_the_documented_ones(locked, expected):
    # The figures quoted in the module docstring (3 to 4 digits there, hence rtol 2e-3).
    np.testing.assert_allclose(_modes(DEFAULT, locked), expected, rtol=2e-3, err_msg=f"locked = {locked}")


# --- the matrix exponential --------------------------------------------------------------------


def _scaled_error(ours, reference):
    # Entry by entry against the size of its row and column: the units are mixed (rad, m), and
    # the entries span 1e-6 to 1e8.
    scale = np.sqrt(np.outer(np.abs(reference).max(axis=1), np.abs(reference).max(axis=0)))
    return np.abs(np.asarray(ours) - reference) / scale


@pytest.mark.parametrize("stiffness", [None, 1e9])
@pytest.mark.parametrize("h", [1e-5, 1e-3, 0.05])
def test_cell_propagators_match_scipy(stiffness, h):
    # The exact propagators over one cell (h split into cells of nu * delta <= 1), sliding with
    # the input column, and stuck. Measured: below 2e-14.
    track = (
        DEFAULT if stiffness is None else CompliantTrack(belt_stiffness=stiffness, arm_stiffness=stiffness)
    )
    system = _system(track)
    cells, delta, phi, gamma, phi_stick = _propagators(track, h)
    np.testing.assert_allclose(cells * delta, h, rtol=1e-15, err_msg="the cells cover the step")
    augmented = np.zeros((7, 7))
    augmented[:6, :6], augmented[:6, 6] = system.slip, system.slip_input
    reference = scipy.linalg.expm(augmented * delta)
    ours = np.hstack([np.array(phi), np.array(gamma)[:, None]])
    np.testing.assert_array_less(
        _scaled_error(ours, reference[:6]), 1e-13, err_msg=f"slip, h = {h}, k = {stiffness}"
    )
    reference = scipy.linalg.expm(np.array(system.stick) * delta)
    np.testing.assert_array_less(
        _scaled_error(phi_stick, reference), 1e-13, err_msg=f"stick, h = {h}, k = {stiffness}"
    )


def test_matrix_exponential_of_a_rotation_and_a_large_norm():
    # exp([[0, w], [-w, 0]]) is the rotation by w; w = 100 needs 8 squarings.
    for w in (0.3, 100.0):
        got = matrix_exponential([[0.0, w], [-w, 0.0]])
        expected = [[math.cos(w), math.sin(w)], [-math.sin(w), math.cos(w)]]
        np.testing.assert_allclose(
            got, expected, rtol=0, atol=1e-13 * max(1.0, w), err_msg=f"rotation by {w}"
        )


# --- rigid limit ---------------------------------------------------------------------------------


def _stiff(k: float, zeta: float = 0.7) -> CompliantTrack:
    return CompliantTrack(
        belt_stiffness=k,
        belt_damping=2 * zeta * math.sqrt(k * TRANSLATING_MASS),
        arm_stiffness=k,
        arm_damping=2 * zeta * math.sqrt(k * DEFAULT_ARM_MASS),
    )


# A move: 0.3 N.m for 0.1 s (about 4 x friction), then coasting until friction stops it and
# stiction holds it (at about 0.39 s).
MOVE = [0.3] * 100 + [0.0] * 300


def _rigid(torques) -> np.ndarray:
    state, rows = (0.0, 0.0), []
    for torque in torques:
        state = step_rigid_track(
            *state, torque, T, DEFAULT_INERTIA, DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_FRICTION
        )
        rows.append(state)
    return np.array(rows)


def test_rigid_limit_agrees_with_the_rigid_track():
    # Stiff, well damped (zeta = 0.7) belt and arm: the three bodies move as one, and the motor
    # leads the rigid solution by its share of the belt stretch, at most F_b / (k_b * lead), F_b
    # being the largest belt force, (m_p + m_a) times the track's largest acceleration (from the
    # rigid solution: 22 N here, so 2.4e-5 rad = 0.015 encoder count at k = 1e8). That bound,
    # doubled, is the tolerance, and the difference must shrink as 1/k.
    rigid = _rigid(MOVE)
    acceleration = np.abs(np.diff(np.concatenate([[0.0], rigid[:, 1]]))).max() / T * LEAD
    force = TRANSLATING_MASS * acceleration
    errors = {}
    for k in (1e7, 1e8):
        compliant = run((0.0,) * 6, MOVE, _stiff(k))
        bound = 2.0 * force / (k * LEAD)
        errors[k] = np.abs(compliant[:, 0] - rigid[:, 0]).max()
        np.testing.assert_array_less(errors[k], bound, err_msg=f"theta against the rigid track, k = {k}")
        np.testing.assert_array_less(
            np.abs(compliant[:, 2] - LEAD * rigid[:, 0]), bound * LEAD, err_msg="platform"
        )
        # both stop at the same step and stay (omega exactly zero from there on)
        np.testing.assert_array_equal(
            compliant[:, 1] == 0.0, rigid[:, 1] == 0.0, err_msg=f"stuck steps, k = {k}"
        )
    np.testing.assert_allclose(errors[1e7] / errors[1e8], 10.0, rtol=0.2, err_msg="first order in 1/k")


# --- free oscillation ---------------------------------------------------------------------------


def _locked_mode(track, lower=True):
    mp, ma, kb, ka = track.platform_mass, track.arm_mass, track.belt_stiffness, track.arm_stiffness
    b = ma * (kb + ka) + mp * ka
    root = math.sqrt(b * b - 4 * mp * ma * kb * ka)
    w2 = (b - root if lower else b + root) / (2 * mp * ma)
    return math.sqrt(w2), (kb + ka - w2 * mp) / ka


def _free_mode(track, lower=True):
    mm, mp, ma = track.motor_inertia / track.lead**2, track.platform_mass, track.arm_mass
    kb, ka = track.belt_stiffness, track.arm_stiffness
    a, b, c = mm * mp * ma, kb * ma * (mm + mp) + ka * mm * (mp + ma), kb * ka * (mm + mp + ma)
    root = math.sqrt(b * b - 4 * a * c)
    w2 = (b - root if lower else b + root) / (2 * a)
    return math.sqrt(w2), (kb - w2 * mm) / kb, ka / (ka - w2 * ma)


@pytest.mark.parametrize("lower", [True, False], ids=["arm mode", "belt mode"])
def test_free_oscillation_with_the_motor_stuck(lower):
    # Motor held by stiction (a static friction no belt force can beat), no dampers: the platform
    # and the arm swing at the locked-chain frequency (9.97 Hz arm mode with the defaults) and the
    # motor does not move at all, bit for bit.
    track = CompliantTrack(belt_damping=0.0, arm_damping=0.0, static_friction=1e3, coulomb_friction=1e3)
    omega, shape = _locked_mode(track, lower)
    amplitude = 1e-4  # m
    state = (0.0, 0.0, amplitude, 0.0, amplitude * shape, 0.0)
    n = 300
    rows = run(state, [0.2] * n, track)
    t = np.arange(1, n + 1) * T
    np.testing.assert_array_equal(rows[:, :2], 0.0, err_msg="the motor stays stuck")
    for column, x0 in ((2, amplitude), (4, amplitude * shape)):
        np.testing.assert_allclose(
            rows[:, column], x0 * np.cos(omega * t), rtol=0, atol=1e-10 * abs(x0), err_msg=f"column {column}"
        )
    if lower:
        np.testing.assert_allclose(
            omega / (2 * np.pi), 9.969, rtol=1e-3, err_msg="default arm mode, motor held"
        )


@pytest.mark.parametrize("lower", [True, False], ids=["arm mode", "belt mode"])
def test_free_oscillation_with_the_motor_free(lower):
    # No friction, no damping anywhere: the three-mass chain started on a mode shape at rest
    # (zero momentum) oscillates at the free-chain frequency (10.77 Hz arm mode with the defaults).
    omega, platform, arm = _free_mode(FREE, lower)
    xm = 1e-4  # m, motor side
    state = (xm / LEAD, 0.0, xm * platform, 0.0, xm * platform * arm, 0.0)
    n = 300
    h = T if lower else 2.5e-4  # 300 steps: 3.2 periods of the arm mode, 13.8 of the belt mode
    rows = run(state, [0.0] * n, FREE, h=h)
    t = np.arange(1, n + 1) * h
    # against the mode's largest amplitude (the arm barely moves in the belt mode: 2.8e-8 m)
    for column, x0, scale in ((0, state[0], state[0]), (2, state[2], xm), (4, state[4], xm)):
        np.testing.assert_allclose(
            rows[:, column],
            x0 * np.cos(omega * t),
            rtol=0,
            atol=1e-10 * abs(scale),
            err_msg=f"column {column}",
        )
    if lower:
        np.testing.assert_allclose(
            omega / (2 * np.pi), 10.77, rtol=1e-3, err_msg="default arm mode, motor free"
        )


# --- energy ---------------------------------------------------------------------------------------


def test_energy_never_grows_without_input_and_the_track_comes_to_rest():
    # Defaults, no torque, started moving with the belt stretched and the arm deflected: the
    # mechanical energy can only be dissipated (dampers, a2, friction), step after step; friction
    # brings the motor to rest, stuck, and the swing dies out.
    state = (0.0, 3.0, -2e-5, 3.0 * LEAD, 1e-3, 3.0 * LEAD)
    energies = [mechanical_energy(state, DEFAULT)]
    rows = run(state, [0.0] * 3000, DEFAULT)
    energies += [mechanical_energy(tuple(row), DEFAULT) for row in rows]
    growth = np.diff(energies)
    np.testing.assert_array_less(growth, 1e-12 * energies[0], err_msg="energy grew")
    np.testing.assert_array_equal(rows[-1000:, 1], 0.0, err_msg="the motor ends stuck (from 0.35 s on)")
    # Stuck, the arm swings out at the locked arm mode's rate: energy ~ exp(2 Re(lambda) t), the
    # pole from the independent M, C, K (the belt mode, 18 times faster, is long gone). Over the
    # last second (ten periods), rtol 1e-2 (measured 3e-3).
    frequency, zeta = _modes(DEFAULT, locked=True)[0]
    np.testing.assert_allclose(
        np.log(energies[-1] / energies[-1001]),
        -2 * zeta * 2 * np.pi * frequency,
        rtol=1e-2,
        err_msg="decay rate",
    )


def test_energy_is_conserved_without_damping_and_friction():
    # Exactness: undamped and frictionless, the energy is an invariant of the exact solution;
    # measured drift 9.5e-13 relative over 2000 steps (rounding only).
    state = (0.0, 2.0, 1e-5, 0.0, -2e-4, 0.01)
    e0 = mechanical_energy(state, FREE)
    rows = run(state, [0.0] * 2000, FREE)
    energies = np.array([mechanical_energy(tuple(row), FREE) for row in rows])
    np.testing.assert_allclose(energies, e0, rtol=5e-12, err_msg="energy of the undamped chain")


# --- exactness: one step equals many sub-steps ---------------------------------------------------


SPLIT_CASES = {
    "start-up chatter": (DEFAULT, (0.0,) * 6, 0.3, 0.02),  # the motor rings through zero speed
    "coasting": (DEFAULT, moving(5.0), 0.0, 0.05),
    "stop and stick": (DEFAULT, moving(1.0), 0.03, 0.1),
    "reversal": (DEFAULT, moving(1.0), -0.5, 0.05),
    "reversal, mirrored": (DEFAULT, moving(-1.0), 0.5, 0.05),
    "breakaway under the swing": (UNDAMPED, None, 0.5 * DEFAULT_FRICTION, 0.06),
}


def _swinging_stuck_state(track):
    """Motor at rest at 0, pair on its lower mode with P(t) = M - S cos(omega_1 t) (docstring)."""
    omega, shape = _locked_mode(track)
    xp = -track.static_friction / (track.lead * track.belt_stiffness)
    return omega, (0.0, 0.0, xp, 0.0, xp * shape, 0.0)


@pytest.mark.parametrize("case", SPLIT_CASES)
def test_one_step_equals_many_substeps(case):
    track, state, torque, h = SPLIT_CASES[case]
    if state is None:
        state = _swinging_stuck_state(track)[1]
    one = np.array(step_compliant_track(state, torque, h, track))
    for pieces in (2, 7, 100):
        split = run(state, [torque] * pieces, track, h / pieces)[-1]
        # positions at their own scale, speeds at the run's speed scale
        np.testing.assert_allclose(
            split[[0, 2, 4]], one[[0, 2, 4]], rtol=SPLIT_RTOL, err_msg=f"positions, {pieces}"
        )
        np.testing.assert_allclose(
            split[1], one[1], rtol=0, atol=SPLIT_RTOL * 10.0, err_msg=f"omega, {pieces}"
        )
        np.testing.assert_allclose(
            split[[3, 5]], one[[3, 5]], rtol=0, atol=SPLIT_RTOL * 10.0 * LEAD, err_msg=f"velocities, {pieces}"
        )


# --- stiction and breakaway ----------------------------------------------------------------------


@pytest.mark.parametrize("factor", [0.0, 0.5, 0.999, 1.0, -0.5, -1.0])
def test_stiction_holds_at_rest(factor):
    # At rest, springs relaxed, |M| <= static friction (equality included): nothing moves, bit
    # for bit, over any step (the relative state keeps the rest exact).
    torque = factor * DEFAULT.static_friction
    state = moving(0.0, theta=0.25)
    for h in (1e-3, 1.0):
        np.testing.assert_array_equal(
            step_compliant_track(state, torque, h, DEFAULT), state, err_msg=f"h = {h}"
        )


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_breakaway_just_above_static_friction(sign):
    torque = sign * DEFAULT.static_friction * (1.0 + 1e-6)
    theta, omega, xp, vp, xe, ve = step_compliant_track(moving(0.0, theta=0.0), torque, 0.01, DEFAULT)
    np.testing.assert_array_less(0.0, sign * np.array([theta, omega]), err_msg="moves in the direction of M")
    np.testing.assert_array_less(0.0, sign * np.array([xp, xe]), err_msg="and pulls the platform and the arm")


def test_breakaway_cannot_sustain_sliding_when_coulomb_exceeds_static():
    # As TrackPlant: static < |M| < m_f, breaking away would leave a net torque against the
    # motion, so the motor stays.
    track = CompliantTrack(coulomb_friction=1.2 * DEFAULT_FRICTION)
    state = moving(0.0, theta=0.5)
    np.testing.assert_array_equal(step_compliant_track(state, 1.1 * DEFAULT_FRICTION, 0.1, track), state)


def test_stuck_motor_breaks_away_when_the_swing_beats_static_friction():
    # Reference in the module docstring of this file: t* = arccos((M - S)/S) / omega_1 = 2 pi /
    # (3 omega_1) for M = S/2. The breakaway is located, not smeared: stuck (bit for bit) until
    # t*(1 - 1e-9), moving forward from t*(1 + 1e-9).
    torque = 0.5 * DEFAULT_FRICTION
    omega, state = _swinging_stuck_state(UNDAMPED)
    t_star = math.acos((torque - DEFAULT_FRICTION) / DEFAULT_FRICTION) / omega
    before = step_compliant_track(state, torque, t_star * (1 - 1e-9), UNDAMPED)
    after = step_compliant_track(state, torque, t_star * (1 + 1e-9), UNDAMPED)
    np.testing.assert_array_equal(before[:2], (0.0, 0.0), err_msg="still stuck just before t*")
    np.testing.assert_array_less(0.0, after[:2], err_msg="moving forward just after t*")
    # In 1 ms steps: stuck for the steps that end before t*, moving on the step that contains it.
    rows = run(state, [torque] * 40, UNDAMPED)
    ends = np.arange(1, 41) * T
    np.testing.assert_array_equal(rows[:, 1] == 0.0, ends < t_star, err_msg="stuck exactly until t*")


def test_stop_inside_a_step_leaves_omega_exactly_zero():
    # Moving at 1 rad/s with M = 0.03 N.m < friction: the motor stops inside the step and stays.
    theta, omega, *_ = step_compliant_track(moving(1.0), 0.03, 0.1, DEFAULT)
    np.testing.assert_array_equal(omega, 0.0, err_msg="omega after the stop")
    again = step_compliant_track((theta, omega, *_), 0.03, 0.1, DEFAULT)
    np.testing.assert_array_equal(again[:2], (theta, 0.0), err_msg="stuck after the stop")


# --- the slave ------------------------------------------------------------------------------------


def test_slave_steps_are_the_physics_function():
    s = make_plant(theta_start=0.5, omega_start=-1.5)
    np.testing.assert_allclose(
        [s.position, s.load_position, s.end_effector_position, s.belt_stretch],
        [0.5 * LEAD, 0.5 * LEAD, 0.5 * LEAD, 0.0],
        rtol=1e-15,
        err_msg="after initialisation: together, springs relaxed",
    )
    state = moving(-1.5, theta=0.5)
    for k, torque in enumerate([0.3, 0.3, -0.2, 0.0, 0.05, -1.0]):
        s.torque = torque
        np.testing.assert_array_equal(s.do_step(k * T, T), True, err_msg="do_step accepted")
        state = step_compliant_track(state, torque, T, DEFAULT)
        got = (
            s.theta,
            s.omega,
            s.load_position,
            s.load_velocity,
            s.end_effector_position,
            s.end_effector_velocity,
        )
        np.testing.assert_array_equal(got, state, err_msg=f"state after step {k}")
        np.testing.assert_array_equal(
            [s.position, s.velocity, s.belt_stretch],
            [LEAD * state[0], LEAD * state[1], LEAD * state[0] - state[2]],
            err_msg=f"outputs after step {k}",
        )


BAD_PARAMETERS = [
    ("motor_inertia", 0.0, "must be > 0.0"),
    ("platform_mass", -1.0, "must be > 0.0"),
    ("arm_mass", 0.0, "must be > 0.0"),
    ("belt_stiffness", 0.0, "must be > 0.0"),
    ("belt_damping", -1.0, "must be >= 0.0"),
    ("arm_stiffness", -5.0, "must be > 0.0"),
    ("arm_damping", -1e-3, "must be >= 0.0"),
    ("damping", -1e-6, "must be >= 0.0"),
    ("coulomb_friction", -0.07, "must be >= 0.0"),
    ("static_friction", -0.07, "must be >= 0.0"),
    ("lead", 0.0, "must be > 0.0"),
    ("motor_inertia", math.nan, "is not a finite number: it must be a finite number > 0.0"),
    ("belt_stiffness", math.inf, "is not a finite number: it must be a finite number > 0.0"),
    ("arm_mass", math.nan, "is not a finite number: it must be a finite number > 0.0"),
    ("theta_start", math.nan, "is not a finite number: it must be a finite number"),
    ("omega_start", -math.inf, "is not a finite number: it must be a finite number"),
]


@pytest.mark.parametrize(("name", "value", "expected"), BAD_PARAMETERS)
def test_bad_parameter_is_refused_with_its_message(name, value, expected):
    s = CompliantTrackPlant(instance_name="plant")
    setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    with pytest.raises(SlaveFailure, match=f"parameter {name} = {value!r}") as info:
        s.exit_initialization_mode()
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(
        logged[0].msg.startswith(f"plant: parameter {name} = {value!r}"), True, err_msg=logged[0].msg
    )
    np.testing.assert_array_equal(expected in logged[0].msg, True, err_msg=logged[0].msg)
    np.testing.assert_array_equal(expected in str(info.value), True, err_msg=str(info.value))


def test_several_bad_parameters_are_all_reported():
    s = CompliantTrackPlant(instance_name="plant")
    s.arm_mass, s.belt_stiffness = -1.0, 0.0
    with pytest.raises(SlaveFailure, match="arm_mass.*belt_stiffness"):
        s.exit_initialization_mode()
    names = sorted(m.msg.split(" = ")[0] for m in s.log_queue)
    np.testing.assert_array_equal(names, ["plant: parameter arm_mass", "plant: parameter belt_stiffness"])


@pytest.mark.parametrize("torque", [math.nan, math.inf, -math.inf])
def test_non_finite_torque_fails_loudly_and_latches(torque):
    s = make_plant(omega_start=1.0)
    s.torque = 0.1
    s.do_step(0.0, T)
    s.torque = torque
    with pytest.raises(SlaveFailure, match=re.escape(f"input torque = {torque!r}")):  # fmi2Fatal
        s.do_step(T, T)
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(f"input torque = {torque!r}" in logged[0].msg, True, err_msg=logged[0].msg)
    # a master that ignores the status records NaN and gets no more steps
    np.testing.assert_array_equal(math.isnan(s.theta) and math.isnan(s.position), True, err_msg="NaN outputs")
    s.torque = 0.0
    np.testing.assert_array_equal(s.do_step(2 * T, T), False, err_msg="latched")


def _continue(s, k0, torques) -> np.ndarray:
    rows = []
    for k, torque in enumerate(torques, start=k0):
        s.torque = torque
        s.do_step(k * T, T)
        rows.append([getattr(s, v.name) for v in s.vars.values() if v.causality.name == "output"])
    return np.array(rows)


def test_state_round_trip_is_bit_identical():
    # Saved mid-move with the belt and the arm swinging; the continuation stops, sticks (the arm
    # still swinging) and reverses.
    torques = [0.3] * 40 + [-0.05] * 60 + [-0.3] * 40
    s = make_plant(theta_start=0.1)
    _continue(s, 0, torques[:20])
    saved = s._get_fmu_state()
    serialised = Fmi2Slave._fmu_state_to_bytes(saved)
    first = _continue(s, 20, torques[20:])
    np.testing.assert_array_equal(np.any(first[:, 1] == 0.0), True, err_msg="the premise: it sticks")
    s._set_fmu_state(saved)
    np.testing.assert_array_equal(_continue(s, 20, torques[20:]), first, err_msg="after restoring the state")
    fresh = make_plant()
    fresh._set_fmu_state(Fmi2Slave._fmu_state_from_bytes(serialised))
    np.testing.assert_array_equal(_continue(fresh, 20, torques[20:]), first, err_msg="after deserialising")


# --- the built FMU, through fmpy ------------------------------------------------------------------


@pytest.fixture(scope="module")
def compliant_fmu(tmp_path_factory) -> Path:
    return build_fmu(Path(fmus.FMU_DIR) / "compliant_track_plant.py", tmp_path_factory.mktemp("compliant"))


@pytest.mark.fmu
def test_built_fmu_validates(compliant_fmu):
    np.testing.assert_array_equal(validate_fmu(str(compliant_fmu)), [], err_msg="fmpy validation problems")


@pytest.mark.fmu
def test_built_fmu_under_fmpy_equals_the_slave_in_process(compliant_fmu):
    # 0.1 s under a constant 0.3 N.m from rest: start-up ringing, stick/slip, then sliding.
    n, torque = 100, 0.3
    table = np.zeros(2, dtype=[("time", np.float64), ("torque", np.float64)])
    table["time"], table["torque"] = [0.0, n * T], torque
    result = simulate_fmu(str(compliant_fmu), stop_time=n * T, step_size=T, output_interval=T, input=table)
    s = make_plant()
    theta = [s.theta]
    for k in range(n):
        s.torque = torque
        s.do_step(k * T, T)
        theta.append(s.theta)
    np.testing.assert_array_equal(result["time"], np.arange(n + 1) * T, err_msg="time grid")
    np.testing.assert_allclose(
        result["theta"], theta, rtol=1e-12, atol=0, err_msg="theta, fmpy against in-process"
    )
    np.testing.assert_array_less(0.0, result["theta"][-1], err_msg="the premise: it moved")
