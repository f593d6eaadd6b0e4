"""In-process tests of the sampled servo chain: ``servo_sample`` and the ``ServoChain`` slave.

The discrete law is SPEC section 3, exactly:

    y_k = nint(theta_k * encoder_resolution)          halves away from zero
    r_k = position_command_k / travel_per_count       real-valued
    e_k = r_k - y_k,  e_{-1} = 0
    galil:    u_k = 4*KP*e_k + 4*(KD/T)*(e_k - e_{k-1}) + I_k,  I_k = clamp(I_{k-1} + (KI/2)*e_k)
    textbook: u_k =   KP*e_k +   (KD/T)*(e_k - e_{k-1}) + I_k,  I_k = clamp(I_{k-1} + KI*T*e_k)
    dac_k = nint(clip(u_k, -32768, 32767)),  torque = dac_k * 0.0003 * (10/7) * Kt

The hand-computed sequences use binary-exact numbers (T = 2^-10 s, KD = 2^-9 s so that
KD/T = 2, encoder 1024 count/rad, 2^-16 m per count), so that every intermediate value is exact
in floating point and the designed halves (12.5 counts, u = -31.5) are really halves.
"""

import inspect
import math
import re

import numpy as np
import pytest
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fmus.servo_chain import LAW_PARAMETERS, LB_IN, MIL, ServoChain, nearest_integer, servo_law, servo_sample
from fmus.slave_support import SlaveFailure

RTOL = 1e-12  # exact discrete sequences: rounding only

T_EXACT = 2.0**-10  # s
COUNT = 2.0**-16  # m of track per count
RESOLUTION = 1024.0  # counts per rad
EXACT = {
    "sample_time": T_EXACT,
    "kp": 1.0,
    "kd": 2.0**-9,  # KD/T = 2
    "integrator_limit": 32767.0,
    "encoder_resolution": RESOLUTION,
    "travel_per_count": COUNT,
}

# (r_k [counts], theta_k * resolution [counts]) of the hand computations below.
HAND_INPUTS = [(10.0, 3.0), (12.5, 8.6), (12.5, 12.5), (-4.25, -7.5)]


def make_servo(**parameters) -> ServoChain:
    s = ServoChain(instance_name="servo")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def sample(position_command, theta, previous_error=0.0, integral=0.0, **overrides):
    """servo_sample with the paper's defaults, overridable by keyword."""
    parameters = {
        "sample_time": 1e-3,
        "kp": 320.0,
        "kd": 0.96,
        "ki": 1.5,
        "gain_convention": "galil",
        "integrator_limit": 32767.0,
        "dac_bits": 16,
        "encoder_resolution": 636.62,
        "travel_per_count": 0.57755 * MIL,
        **overrides,
    }
    return servo_sample(position_command, theta, previous_error, integral, **parameters)


def run_hand_sequence(convention: str, ki: float) -> np.ndarray:
    s = make_servo(**EXACT, ki=ki, gain_convention=convention)
    rows = []
    for k, (r, y) in enumerate(HAND_INPUTS):
        s.position_command, s.theta = r * COUNT, y / RESOLUTION
        np.testing.assert_array_equal(s.do_step(k * T_EXACT, T_EXACT), True, err_msg=f"sample {k} accepted")
        rows.append([s.encoder_counts, s.error_counts, s._integral, s.dac_counts, s.torque])
    return np.array(rows)


# --- the control law, by hand --------------------------------------------------------------------


def test_galil_law_hand_computed_sequence():
    # galil, KP = 1, KD/T = 2, KI = 0.5 (KI/2 = 0.25), by hand:
    # k=0: y = 3,  e = 7;     u = 4*7 + 8*(7 - 0) + 1.75             = 85.75   -> 86
    # k=1: y = nint(8.6) = 9, e = 3.5;   u = 14 + 8*(3.5 - 7) + 2.625  = -11.375 -> -11
    # k=2: y = nint(12.5) = 13, e = -0.5; u = -2 + 8*(-4) + 2.5        = -31.5   -> -32 (half away)
    # k=3: y = nint(-7.5) = -8, e = 3.75; u = 15 + 8*4.25 + 3.4375     = 52.4375 -> 52
    got = run_hand_sequence("galil", ki=0.5)
    np.testing.assert_array_equal(got[:, 0], [3, 9, 13, -8], err_msg="encoder counts y_k")
    np.testing.assert_allclose(got[:, 1], [7.0, 3.5, -0.5, 3.75], rtol=RTOL, err_msg="error e_k")
    np.testing.assert_allclose(got[:, 2], [1.75, 2.625, 2.5, 3.4375], rtol=RTOL, err_msg="integral I_k")
    np.testing.assert_array_equal(got[:, 3], [86, -11, -32, 52], err_msg="DAC counts")


def test_textbook_law_hand_computed_sequence():
    # textbook, KP = 1, KD/T = 2, KI = 256 1/s (KI*T = 0.25), same inputs, by hand:
    # k=0: e = 7;    u = 7 + 2*7 + 1.75           = 22.75   -> 23
    # k=1: e = 3.5;  u = 3.5 + 2*(-3.5) + 2.625   = -0.875  -> -1
    # k=2: e = -0.5; u = -0.5 + 2*(-4) + 2.5      = -6.0    -> -6
    # k=3: e = 3.75; u = 3.75 + 2*4.25 + 3.4375   = 15.6875 -> 16
    got = run_hand_sequence("textbook", ki=256.0)
    np.testing.assert_array_equal(got[:, 0], [3, 9, 13, -8], err_msg="encoder counts y_k")
    np.testing.assert_allclose(got[:, 1], [7.0, 3.5, -0.5, 3.75], rtol=RTOL, err_msg="error e_k")
    np.testing.assert_allclose(got[:, 2], [1.75, 2.625, 2.5, 3.4375], rtol=RTOL, err_msg="integral I_k")
    np.testing.assert_array_equal(got[:, 3], [23, -1, -6, 16], err_msg="DAC counts")


def test_paper_gains_one_sample():
    # The paper's gains (KP 320, KD 0.96 s, KI 1.5) at T = 1 ms, galil, e_0 = 0.01 count, theta = 0:
    # u = 4*320*0.01 + 4*(0.96/1e-3)*0.01 + 0.75*0.01 = 12.8 + 38.4 + 0.0075 = 51.2075 -> 51.
    counts, error, integral, dac = sample(0.01 * 0.57755 * MIL, 0.0)
    np.testing.assert_allclose([error, integral], [0.01, 0.0075], rtol=RTOL, err_msg="e_0, I_0")
    np.testing.assert_array_equal([counts, dac], [0, 51], err_msg="y_0, dac_0")


def test_torque_is_dac_times_the_chain_gains():
    # SPEC section 2: 0.0003 V/count, 10/7 A/V, 16.8/16 lb.in/A (= 0.118634 N.m/A).
    got = run_hand_sequence("galil", ki=0.5)
    kt = 16.8 / 16.0 * 0.1129848290276167
    np.testing.assert_allclose(got[:, 4], got[:, 3] * 0.0003 * (10.0 / 7.0) * kt, rtol=RTOL, err_msg="torque")
    np.testing.assert_allclose(kt, 0.118634, rtol=1e-5, err_msg="torque constant, SPEC table")
    s = make_servo(**EXACT, ki=0.5)
    s.position_command = 40000.0 * COUNT  # saturates the DAC at +32767
    s.do_step(0.0, T_EXACT)
    np.testing.assert_allclose(
        [s.voltage, s.current, s.torque],
        [32767 * 0.0003, 32767 * 0.0003 * 10 / 7, 32767 * 0.0003 * 10 / 7 * kt],
        rtol=RTOL,
        err_msg="voltage, current, torque at full scale",
    )
    np.testing.assert_allclose(LB_IN, 0.1129848290276167, rtol=0, err_msg="lb.in in N.m, SPEC section 2")


# --- encoder, command, DAC, integrator --------------------------------------------------------------


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        (0.0, 0),
        (2.4, 2),
        (2.5, 3),  # half away from zero (round() would give 2)
        (2.6, 3),
        (3.5, 4),
        (0.5, 1),
        (-0.5, -1),
        (-2.4, -2),
        (-2.5, -3),
        (-2.6, -3),
        (636.62, 637),
        (-636.62, -637),
    ],
)
def test_encoder_rounds_to_nearest_halves_away_from_zero(x, expected):
    # encoder_resolution = 1 count/rad, so the count is nint(theta).
    counts, _, _, _ = sample(0.0, x, encoder_resolution=1.0)
    np.testing.assert_array_equal(counts, expected, err_msg=f"nint({x!r})")
    np.testing.assert_array_equal(nearest_integer(x), expected, err_msg=f"nearest_integer({x!r})")


@pytest.mark.parametrize("x", [0.49999999999999994, -0.49999999999999994, 2.0**52 + 1.0])
def test_nearest_integer_is_exact_next_to_a_half(x):
    # 0.49999999999999994 (the largest double below 0.5) is nearer to 0 than to 1, and 2^52 + 1
    # is an integer already; floor(|x| + 0.5) gets both wrong because |x| + 0.5 rounds up.
    expected = {0.49999999999999994: 0, -0.49999999999999994: 0, 2.0**52 + 1.0: 2**52 + 1}[x]
    np.testing.assert_array_equal(nearest_integer(x), expected, err_msg=f"nearest_integer({x!r})")


def test_default_encoder_count_of_a_real_angle():
    # 636.62 count/rad (SPEC section 2): theta = 0.1 rad is 63.662 counts -> 64; -0.1 -> -64.
    counts = [sample(0.0, theta)[0] for theta in (0.1, -0.1, 1.0, -1.0)]
    np.testing.assert_array_equal(counts, [64, -64, 637, -637], err_msg="encoder counts of +-0.1, +-1 rad")


def test_command_is_real_valued_not_rounded():
    # r_k = position_command / travel_per_count, not rounded: 12.3 counts of command at y = 0.
    travel = 0.57755 * MIL
    _, error, _, _ = sample(12.3 * travel, 0.0)
    np.testing.assert_allclose(error, 12.3, rtol=RTOL, err_msg="e_k = r_k for y_k = 0")
    _, error, _, _ = sample(-0.4 * travel, 2.0 / 636.62)  # y = nint(2.0 up to rounding) = 2
    np.testing.assert_allclose(error, -2.4, rtol=RTOL, err_msg="e_k = r_k - y_k")


@pytest.mark.parametrize(
    ("u", "expected"),
    [
        (40000.0, 32767),
        (-40000.0, -32768),
        (32767.4, 32767),  # clipped to 32767
        (32766.5, 32767),  # half away from zero
        (32766.4, 32766),
        (-32767.5, -32768),
        (-32768.4, -32768),  # clipped to -32768
        (0.5, 1),
        (-0.5, -1),
        (-1e12, -32768),
    ],
)
def test_dac_clips_then_rounds(u, expected):
    # KP = 0.25 under galil (4*KP = 1), no D, no I: u_k = e_k = r_k exactly.
    _, _, _, dac = sample(u, 0.0, kp=0.25, kd=0.0, ki=0.0, travel_per_count=1.0, encoder_resolution=1.0)
    np.testing.assert_array_equal(dac, expected, err_msg=f"DAC of u = {u!r}")


def test_dac_range_follows_dac_bits():
    # 12 bits: [-2048, 2047].
    dacs = [
        sample(u, 0.0, kp=0.25, kd=0.0, ki=0.0, travel_per_count=1.0, dac_bits=12)[3]
        for u in (5000.0, -5000.0)
    ]
    np.testing.assert_array_equal(dacs, [2047, -2048], err_msg="12-bit DAC limits")


def test_integrator_is_clamped():
    # galil, KI = 2 (KI/2 = 1: the integral adds e_k), KP = KD = 0: u_k = I_k. Limit 100.
    # By hand: 60, 100 (120 clamped), 100 (160 clamped), 70, -100 (-130 clamped), -100, -50.
    errors = [60.0, 60.0, 60.0, -30.0, -200.0, -200.0, 50.0]
    integral, integrals, dacs = 0.0, [], []
    for e in errors:
        _, _, integral, dac = sample(
            e, 0.0, 0.0, integral, kp=0.0, kd=0.0, ki=2.0, integrator_limit=100.0, travel_per_count=1.0
        )
        integrals.append(integral)
        dacs.append(dac)
    expected = [60.0, 100.0, 100.0, 70.0, -100.0, -100.0, -50.0]
    np.testing.assert_allclose(integrals, expected, rtol=RTOL, err_msg="clamped integral")
    np.testing.assert_array_equal(dacs, expected, err_msg="DAC = integral")


def test_default_integrator_limit_is_dac_full_scale():
    # SPEC section 3: the integral term is clamped to +-32767 counts.
    np.testing.assert_array_equal(
        ServoChain(instance_name="servo").integrator_limit, 32767.0, err_msg="default"
    )


# --- sample and hold --------------------------------------------------------------------------------


def reference_chain(commands, thetas, parameters) -> np.ndarray:
    """Chain servo_sample over the samples: rows (y_k, e_k, I_k, dac_k)."""
    previous, integral, rows = 0.0, 0.0, []
    for command, theta in zip(commands, thetas, strict=True):
        counts, previous, integral, dac = servo_sample(command, theta, previous, integral, **parameters)
        rows.append([counts, previous, integral, dac])
    return np.array(rows)


@pytest.mark.parametrize("n", [1, 2, 10])
def test_sample_and_hold_with_fractional_steps(n):
    # Communication step h = T/n, time t = i*h from the step counter (as the master does). The
    # inputs at sample instants follow a move; between them they are set to unrelated values, which
    # the chain must ignore. Outputs change only at sample instants, and the samples equal the
    # chain of servo_sample calls (the h = T sequence) exactly.
    T, samples = 1e-3, 60
    rng = np.random.default_rng(7)
    commands = 2e-4 * np.sin(np.arange(samples) * 0.2) + 1e-5 * np.arange(samples)
    thetas = commands / 9.33907e-3 + rng.normal(0.0, 2e-3, samples)  # plus a few counts of error
    s = make_servo()
    parameters = {
        name: getattr(s, name)
        for name in (
            "sample_time",
            "kp",
            "kd",
            "ki",
            "gain_convention",
            "integrator_limit",
            "dac_bits",
            "encoder_resolution",
            "travel_per_count",
        )
    }
    reference = reference_chain(commands, thetas, parameters)
    h = T / n
    rows = []
    for i in range(samples * n):
        k, phase = divmod(i, n)
        if phase == 0:
            s.position_command, s.theta = commands[k], thetas[k]
        else:
            s.position_command, s.theta = rng.normal(0.0, 0.01), rng.normal(0.0, 1.0)
        np.testing.assert_array_equal(s.do_step(i * h, h), True, err_msg=f"step {i} accepted")
        rows.append([s.encoder_counts, s.error_counts, s._integral, s.dac_counts, s.torque])
    rows = np.array(rows).reshape(samples, n, 5)
    for phase in range(n):
        np.testing.assert_allclose(
            rows[:, phase, :4], reference, rtol=RTOL, err_msg=f"outputs {phase} sub-steps after each sample"
        )
        np.testing.assert_array_equal(rows[:, phase], rows[:, 0], err_msg="outputs held between samples")
    np.testing.assert_array_less(
        10, np.count_nonzero(np.diff(reference[:, 3])), err_msg="premise: DAC varies"
    )


def test_sample_instants_follow_the_start_time():
    # setup_experiment(start_time = 0.25): samples at 0.25 + k*T; the first step samples.
    s = ServoChain(instance_name="servo")
    s.setup_experiment(0.25, None, None)
    s.exit_initialization_mode()
    s.position_command = 5.0 * s.travel_per_count
    np.testing.assert_array_equal(s.do_step(0.25, 5e-4), True, err_msg="first half step")
    np.testing.assert_allclose(s.error_counts, 5.0, rtol=RTOL, err_msg="sampled at 0.25 s")
    s.position_command = 9.0 * s.travel_per_count
    s.do_step(0.2505, 5e-4)
    np.testing.assert_allclose(s.error_counts, 5.0, rtol=RTOL, err_msg="held until 0.251 s")
    s.do_step(0.251, 5e-4)
    np.testing.assert_allclose(s.error_counts, 9.0, rtol=RTOL, err_msg="sampled at 0.251 s")


def _state(s: ServoChain) -> dict:
    return s._get_fmu_state()


def _outputs(s: ServoChain) -> list:
    return [s.torque, s.encoder_counts, s.dac_counts, s.voltage, s.current, s.error_counts]


def sampled_reference(points, inputs, T):
    """The servo's outputs after each step, written from SPEC section 6 without the slave's loop.

    ``points`` are the communication points t_0 < t_1 < ...; ``inputs[i]`` the (command, theta)
    set before the step from t_i. A sample instant k*T belongs to the step whose interval
    [t_i, t_(i+1)) holds it, and uses that step's inputs. Returns the DAC counts after each step.
    """
    error = integral = 0.0
    dac = 0
    k = 0
    out = []
    for i in range(len(points) - 1):
        while k * T < points[i + 1] - 1e-9 * T:
            assert k * T >= points[i] - 1e-9 * T, (
                "a sample instant before the step: the steps must be contiguous"
            )
            command, theta = inputs[i]
            _, error, integral, dac = servo_sample(
                command,
                theta,
                error,
                integral,
                T,
                320.0,
                0.96,
                1.5,
                "galil",
                32767.0,
                16,
                636.62,
                0.57755 * MIL,
            )
            k += 1
        out.append(dac)
    return out


@pytest.mark.parametrize(
    "steps",
    [
        [1e-3] * 12,  # h = T
        [1e-4] * 40,  # T/10
        [1e-3 / 3] * 30,  # T/3, off the grid in floating point
        [3e-4] * 30,  # 0.3 T: sample instants inside steps
        [2e-3] * 8,  # 2T
        [5e-3] * 4,  # 5T
        [0.4e-3, 1.7e-3, 0.1e-3, 0.8e-3, 2.5e-3, 1e-3, 0.25e-3, 3.1e-3],  # variable
    ],
    ids=["T", "T/10", "T/3", "0.3T", "2T", "5T", "variable"],
)
def test_any_communication_step_takes_every_sample_instant_with_the_held_inputs(steps):
    s = make_servo()
    rng = np.random.default_rng(7)
    points = np.concatenate([[0.0], np.cumsum(steps)])
    inputs = [(rng.normal(0.0, 2e-4), rng.normal(0.0, 0.3)) for _ in steps]
    dac = []
    for i, h in enumerate(steps):
        s.position_command, s.theta = inputs[i]
        np.testing.assert_array_equal(s.do_step(points[i], h), True, err_msg=f"step {i} accepted")
        dac.append(s.dac_counts)
    np.testing.assert_array_equal(dac, sampled_reference(points, inputs, s.sample_time), err_msg="dac_k")
    np.testing.assert_array_equal(s._next_sample, math.ceil(points[-1] / s.sample_time - 1e-9))


def test_a_long_step_equals_as_many_samples_with_the_same_inputs_and_says_so_once():
    one, many = make_servo(), make_servo()
    for s in (one, many):
        s.position_command, s.theta = 40.0 * s.travel_per_count, 0.01
    one.do_step(0.0, 3e-3)
    for k in range(3):
        many.do_step(k * 1e-3, 1e-3)
    np.testing.assert_array_equal(_outputs(one), _outputs(many), err_msg="outputs")
    # the same state but for having said so (below)
    np.testing.assert_array_equal(
        dict(_state(one), _told_macro_step=False) == _state(many), True, err_msg="state"
    )
    one.do_step(3e-3, 3e-3)
    said = [m.msg for m in one.log_queue if "communication step" in m.msg]
    np.testing.assert_array_equal(len(said), 1, err_msg=f"said once per instance: {said}")
    np.testing.assert_array_equal(
        "feedback is sampled every communication step" in said[0], True, err_msg=said[0]
    )
    np.testing.assert_array_equal([m.msg for m in many.log_queue if "communication step" in m.msg], [])


def _torque_of(s: ServoChain, dac: float) -> float:
    return dac * s.dac_gain * s.amplifier_gain * s.torque_constant


def test_the_torque_over_a_step_is_the_mean_of_what_the_samples_applied():
    """A step from 0.5 T to 3 T holds the instants T and 2T: the count of the sample at 0 applies
    over [0.5T, T), the first sample's over [T, 2T), the second's over [2T, 3T); the torque,
    current and voltage are their mean over the step; the measured outputs the last sample's."""
    s = make_servo()
    s.position_command, s.theta = 3.0 * s.travel_per_count, 0.0
    s.do_step(0.0, 0.5e-3)  # the sample at 0
    first = s.dac_counts
    np.testing.assert_array_equal(
        s.torque, _torque_of(s, first), err_msg="one count over the step: exactly it"
    )
    s.position_command, s.theta = 7.0 * s.travel_per_count, 0.0
    probe = make_servo()  # the same samples, one step each, to read each sample's count
    probe.position_command, probe.theta = 3.0 * s.travel_per_count, 0.0
    probe.do_step(0.0, 1e-3)
    probe.position_command, probe.theta = 7.0 * s.travel_per_count, 0.0
    counts = []
    for k in (1, 2):
        probe.do_step(k * 1e-3, 1e-3)
        counts.append(probe.dac_counts)
    assert len({first, *counts}) == 3, (first, counts)  # three different counts: the mean is not one of them
    s.do_step(0.5e-3, 2.5e-3)
    mean = (first * 0.5e-3 + counts[0] * 1e-3 + counts[1] * 1e-3) / 2.5e-3
    np.testing.assert_allclose(s.voltage, mean * s.dac_gain, rtol=RTOL, err_msg="voltage")
    np.testing.assert_allclose(s.current, mean * s.dac_gain * s.amplifier_gain, rtol=RTOL, err_msg="current")
    np.testing.assert_allclose(s.torque, _torque_of(s, mean), rtol=RTOL, err_msg="torque: the mean")
    np.testing.assert_array_equal((s.dac_counts, s.encoder_counts), (counts[1], probe.encoder_counts))
    s.do_step(3e-3, 0.5e-3)  # a step with the instant 3T at its start: that sample's count alone
    np.testing.assert_array_equal(s.torque, _torque_of(s, s.dac_counts), err_msg="the count of 3T, exactly")


@pytest.mark.parametrize("n", [2, 5])
def test_at_a_step_of_several_samples_every_term_of_the_law_acts(n):
    """With the inputs held, the samples after the first see no change of the error: their
    derivative term is zero. The torque (the mean) still carries the first sample's: KD changes
    it (the last sample's torque alone did not: the loop turned PI at h = 2T)."""
    torques = {}
    for kd in (0.96, 1.92, 5.0):
        s = make_servo(kd=kd)
        s.position_command, s.theta = 2.0 * s.travel_per_count, 0.0
        s.do_step(0.0, n * 1e-3)
        s.position_command = 5.0 * s.travel_per_count
        s.do_step(n * 1e-3, n * 1e-3)
        torques[kd] = s.torque
    assert len(set(torques.values())) == 3, torques


def test_the_samples_are_counted_right_at_large_times():
    """t = start + k*h carries rounding that grows with |t|: a tolerance of 1e-9 T alone is below
    one unit in the last place from ~4,000 s (T = 1 ms), ~400 s (T = 0.1 ms) on. Every step of
    h = T takes one sample, from one day, from 1e6 s and, at T = 0.1 ms, from 3,600 s."""
    for start, T, n in ((86400.0, 1e-3, 2000), (1e6, 1e-3, 2000), (3600.0, 1e-4, 5000), (1e7, 1e-3, 200)):
        s = ServoChain(instance_name="servo")
        s.sample_time = T
        s.setup_experiment(start, None, None)
        s.exit_initialization_mode()
        for k in range(n):
            s.do_step(start + k * T, T)
            assert s._next_sample == k + 1, (
                f"from {start} s at T = {T} s: {s._next_sample} samples after step {k}"
            )


@pytest.mark.slow
def test_ten_million_steps_take_ten_million_samples():
    s = make_servo()
    T = s.sample_time
    for k in range(10_000_000):
        s.do_step(k * T, T)
    np.testing.assert_array_equal(s._next_sample, 10_000_000, err_msg="one sample per step to 10,000 s")


def test_setting_an_input_changes_no_output_before_the_next_step():
    # no direct feedthrough at communication points (the declared, empty, output dependencies)
    s = make_servo()
    s.position_command = 3.0 * s.travel_per_count
    s.do_step(0.0, s.sample_time)
    before = _outputs(s)
    s.position_command, s.theta = 9.0 * s.travel_per_count, 0.5
    np.testing.assert_array_equal(_outputs(s), before)


@pytest.mark.parametrize(
    ("command", "theta", "named"),
    [
        (math.nan, 0.0, "position_command = nan"),
        (math.inf, 0.0, "position_command = inf"),
        (0.0, math.nan, "theta = nan"),
        (0.0, -math.inf, "theta = -inf"),
    ],
)
def test_non_finite_input_fails_loudly_and_latches(command, theta, named):
    s = make_servo()
    s.position_command = 3.0 * s.travel_per_count
    s.do_step(0.0, s.sample_time)
    s.position_command, s.theta = command, theta
    with pytest.raises(SlaveFailure, match=re.escape(named)):  # pythonfmu: fmi2Fatal
        s.do_step(s.sample_time, s.sample_time)
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(named in logged[0].msg, True, err_msg=logged[0].msg)
    # a master that ignores the status records NaN, never a plausible torque, and gets no more steps
    np.testing.assert_array_equal([s.torque, s.voltage, s.current, s.error_counts], [math.nan] * 4)
    s.position_command, s.theta = 0.0, 0.0
    np.testing.assert_array_equal(s.do_step(2 * s.sample_time, s.sample_time), False, err_msg="latched")
    np.testing.assert_array_equal(math.isnan(s.torque), True, err_msg="still NaN")


def test_a_non_finite_input_between_samples_is_not_read():
    s = make_servo()
    s.do_step(0.0, 0.5 * s.sample_time)
    s.theta = math.nan  # set by a master between two sample instants, replaced before the next one
    np.testing.assert_array_equal(s.do_step(0.5 * s.sample_time, 0.5 * s.sample_time), True)


# --- parameters ---------------------------------------------------------------------------------------


BAD_PARAMETERS = [
    ("sample_time", 0.0, "is out of range: it must be > 0.0"),
    ("sample_time", -1e-3, "is out of range: it must be > 0.0"),
    ("sample_time", math.nan, "is not a finite number: it must be a finite number > 0.0"),
    ("kp", -1.0, "is out of range: it must be >= 0.0"),
    ("kp", math.inf, "is not a finite number: it must be a finite number >= 0.0"),
    ("kd", math.nan, "is not a finite number: it must be a finite number >= 0.0"),
    ("ki", -math.inf, "is not a finite number: it must be a finite number >= 0.0"),
    ("integrator_limit", -1.0, "is out of range: it must be >= 0.0"),
    ("dac_gain", 0.0, "is out of range: it must be > 0.0"),
    ("amplifier_gain", math.nan, "is not a finite number: it must be a finite number > 0.0"),
    ("torque_constant", 0.0, "is out of range: it must be > 0.0"),
    ("encoder_resolution", -636.62, "is out of range: it must be > 0.0"),
    ("travel_per_count", math.inf, "is not a finite number: it must be a finite number > 0.0"),
    ("gain_convention", "pid", "is not one of 'galil', 'textbook'"),
    ("gain_convention", "Galil", "is not one of 'galil', 'textbook'"),
    ("dac_bits", 1, "is out of range: it must be in [2, 32]"),
    ("dac_bits", 33, "is out of range: it must be in [2, 32]"),
]


@pytest.mark.parametrize(("name", "value", "expected"), BAD_PARAMETERS)
def test_bad_parameter_is_refused_with_its_message(name, value, expected):
    s = ServoChain(instance_name="servo")
    setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    with pytest.raises(SlaveFailure) as info:
        s.exit_initialization_mode()
    message = f"servo: parameter {name} = {value!r} {expected}"
    logged = [m for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg="one error logged")
    np.testing.assert_array_equal(
        logged[0].msg.startswith(message), True, err_msg=f"{logged[0].msg!r} vs {message!r}"
    )
    np.testing.assert_array_equal(f"{name} = {value!r}" in str(info.value), True, err_msg=str(info.value))


def test_defaults_are_the_paper_chain():
    # SPEC section 2 and 3: T = 1 ms, KP 320, KD 0.96, KI 1.5, galil, 16 bits, 0.0003 V/count,
    # 10/7 A/V, 0.118634 N.m/A, 636.62 count/rad, 1.466977e-5 m/count (6 digits: rtol 1e-5).
    s = ServoChain(instance_name="servo")
    np.testing.assert_allclose(
        [s.sample_time, s.kp, s.kd, s.ki, s.dac_bits, s.dac_gain, s.amplifier_gain]
        + [s.torque_constant, s.encoder_resolution, s.travel_per_count],
        [1e-3, 320.0, 0.96, 1.5, 16, 0.0003, 1.428571, 0.118634, 636.62, 1.466977e-5],
        rtol=1e-5,
        err_msg="defaults",
    )
    np.testing.assert_array_equal(s.gain_convention, "galil", err_msg="default convention")


# --- FMU state ----------------------------------------------------------------------------------------


def _continue(s: ServoChain, i0: int, inputs, h: float) -> np.ndarray:
    rows = []
    for i, (command, theta) in enumerate(inputs, start=i0):
        s.position_command, s.theta = command, theta
        s.do_step(i * h, h)
        rows.append(
            [
                s.torque,
                s.encoder_counts,
                s.dac_counts,
                s.error_counts,
                s._next_sample,
                s._previous_error,
                s._integral,
            ]
        )
    return np.array(rows)


def test_state_round_trip_includes_internal_state():
    # h = T/2, state saved between two sample instants (after an odd number of half steps), so
    # that _next_sample matters; the integrator is loaded by a constant error.
    s = make_servo(ki=50.0)
    h = s.sample_time / 2
    rng = np.random.default_rng(3)
    inputs = [(3e-4 + 1e-6 * i, rng.normal(0.0, 1e-3)) for i in range(80)]
    _continue(s, 0, inputs[:21], h)
    saved = s._get_fmu_state()
    for name in ("_next_sample", "_start_time", "_previous_error", "_integral"):
        np.testing.assert_array_equal(name in saved, True, err_msg=f"{name} saved")
    np.testing.assert_array_equal(saved["_next_sample"], 11, err_msg="11 samples taken in 21 half steps")
    serialised = Fmi2Slave._fmu_state_to_bytes(saved)
    first = _continue(s, 21, inputs[21:], h)

    s._set_fmu_state(saved)
    np.testing.assert_array_equal(
        _continue(s, 21, inputs[21:], h), first, err_msg="after restoring the state"
    )

    fresh = make_servo()
    fresh._set_fmu_state(Fmi2Slave._fmu_state_from_bytes(serialised))
    np.testing.assert_array_equal(
        _continue(fresh, 21, inputs[21:], h), first, err_msg="fresh instance, from bytes"
    )


def test_the_slave_gives_the_law_its_parameters_in_the_order_the_law_takes_them():
    # ServoChain.start builds servo_law(*LAW_PARAMETERS): a parameter added to the law and not to
    # the tuple, or the two in another order, would feed the law the wrong values
    np.testing.assert_array_equal(list(inspect.signature(servo_law).parameters), list(LAW_PARAMETERS))
