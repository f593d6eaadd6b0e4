"""Parameter determination and root-cause analysis (orchestrator.paper.analysis, orchestrator.measure.loop).

Hand derivations used below (SI; SPEC sections 1-3):

- loop constant K = 0.0003 V/count * 10/7 A/V * (16.8/16 lb.in/A * 0.1129848290276167 N.m/lb.in)
  * 636.62 count/rad = 4.285714e-4 * 0.1186341 * 636.62 = 0.0323678 N.m/rad per count;
- galil, continuous: C(s) = 4 KP + 4 KD s + (KI/2)/T / s, G(s) = 1/(s (a1 s + a2)), so the
  closed loop's characteristic polynomial is
      a1 s^3 + (a2 + 4 K KD) s^2 + 4 K KP s + K KI/(2T) = 0.
  Without the small integral term it is a second-order pair with
      wn^2 = 4 K KP / a1,   2 zeta wn = (a2 + 4 K KD) / a1;
  with a1 = 0.028 lb.in.s^2 = 3.163575e-3 kg.m^2, a2 = 0.0057 lb.in.s/rad = 6.440135e-4 N.m.s/rad,
  KP 320, KD 0.96: wn = sqrt(41.4308 / 3.163575e-3) = 114.44 rad/s, zeta = 0.124936 / (2 *
  sqrt(3.163575e-3 * 41.4308)) = 0.1726. The integral pole sits near -(K KI/(2T)) / (4 K KP) =
  -750/1280 = -0.586 1/s and pulls the pair by about 1.5 %: tolerance 2 % against these.
  Textbook: a1 s^3 + (a2 + K KD) s^2 + K KP s + K KI = 0, wn = sqrt(K KP/a1) = 57.22 rad/s,
  zeta = (a2 + K KD) / (2 sqrt(a1 K KP)) = 0.0876 (the integral pole at -KI/KP, 0.005 1/s, moves
  it by less than 0.1 %: tolerance 0.5 %).
- KD for zeta = 0.707 (continuous galil, no integral term): 4 K KD = 2 zeta sqrt(4 K KP a1) - a2,
  KD = (1.41421 * 0.362036 - 6.44e-4) / 0.129471 = 3.9496 (tolerance 1 %, the integral term).
- sampled (T = 1 ms, ZOH): checked against an independent state-space construction of the
  sampled-data loop (below), not against a formula.
"""

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg

from orchestrator.measure import loop as linear
from orchestrator.paper import analysis
from orchestrator.system import track
from orchestrator.system.description import Component

LB_IN = 0.1129848290276167
A1 = 0.028 * LB_IN  # SPEC section 2, identified
A2 = 0.0057 * LB_IN
K = 0.0003 * (10 / 7) * (16.8 / 16 * LB_IN) * 636.62
T = 1e-3


def sampled_loop_poles(kp, kd, ki, T=T, convention="galil"):
    """Closed-loop poles of the sampled-data loop, built as a state-space system by hand.

    State (theta, omega, e_{k-1}, I_{k-1}); over one sample the plant moves by the exact ZOH
    matrices (expm of [[A, B], [0, 0]] T); with r = 0, e_k = -636.62 theta_k and
    u_k = p e_k + d (e_k - e_{k-1}) + I_{k-1} + i e_k, the increments of SPEC section 3.
    """
    p, d, i = (4 * kp, 4 * kd / T, ki / 2) if convention == "galil" else (kp, kd / T, ki * T)
    a = np.array([[0.0, 1.0], [0.0, -A2 / A1]])
    b = np.array([[0.0], [1.0 / A1]])
    m = scipy.linalg.expm(np.block([[a, b], [np.zeros((1, 3))]]) * T)
    ad, bd = m[:2, :2], m[:2, 2:] * (K / 636.62)  # torque per DAC count
    c = np.array([[-636.62, 0.0]])  # e_k from the state
    closed = np.zeros((4, 4))
    closed[:2, :2] = ad + bd @ ((p + d + i) * c)
    closed[:2, 2:3] = bd * (-d)
    closed[:2, 3:4] = bd
    closed[2, :2] = c[0]
    closed[3, :2] = i * c[0]
    closed[3, 3] = 1.0
    return np.linalg.eigvals(closed)


def test_loop_constant_and_loop_transfer_function():
    np.testing.assert_allclose(linear.DEFAULT_CHAIN.loop_gain, K, rtol=1e-12)
    np.testing.assert_allclose(K, 0.0323678, rtol=1e-6, err_msg="hand value of the module docstring")
    s = 3.0 + 40.0j
    for convention, c in (
        ("galil", 4 * 320 + 4 * 0.96 * s + (1.5 / 2) / T / s),
        ("textbook", 320 + 0.96 * s + 1.5 / s),
    ):
        loop = linear.loop_transfer_function(replace(linear.ORIGINAL, convention=convention))
        np.testing.assert_allclose(loop(s), c * K / (s * (A1 * s + A2)), rtol=1e-12, err_msg=convention)


def test_sampled_loop_is_the_zoh_plant_and_the_difference_equation():
    loop = linear.loop_transfer_function(linear.ORIGINAL, sampled=True)
    assert loop.dt == T
    z = 0.9 + 0.2j
    controller = 4 * 320 + 4 * 0.96 / T * (1 - 1 / z) + 0.75 * z / (z - 1)
    # ZOH of 1/(s (a1 s + a2)): with p = exp(-a2 T / a1), G(z) = ((T - tau (1 - p)) z + (tau (1 - p) - p T))
    # / (a2 (z - 1)(z - p)), tau = a1/a2 (the standard table entry for K / (s (s + alpha)))
    tau, p = A1 / A2, math.exp(-A2 * T / A1)
    plant = ((T - tau * (1 - p)) * z + (tau * (1 - p) - p * T)) / (A2 * (z - 1) * (z - p))
    np.testing.assert_allclose(loop(z), controller * K * plant, rtol=1e-7)


def test_continuous_poles_and_damping_against_the_hand_values():
    loop = linear.closed_loop(linear.ORIGINAL)
    roots = np.roots([A1, A2 + 4 * K * 0.96, 4 * K * 320, K * 1.5 / (2 * T)])
    np.testing.assert_allclose(np.sort_complex(loop.poles), np.sort_complex(roots), rtol=1e-9)
    np.testing.assert_allclose(loop.natural_frequency, 114.44, rtol=0.02, err_msg="hand wn, no integral")
    np.testing.assert_allclose(loop.damping_ratio, 0.1726, rtol=0.02, err_msg="hand zeta, no integral")
    real = loop.poles[np.abs(loop.poles.imag) < 1e-9].real
    np.testing.assert_allclose(real, [-750 / 1280], rtol=0.01, err_msg="the integral pole")
    textbook = linear.closed_loop(replace(linear.ORIGINAL, convention="textbook"))
    np.testing.assert_allclose(textbook.natural_frequency, math.sqrt(K * 320 / A1), rtol=0.005)
    np.testing.assert_allclose(
        textbook.damping_ratio, (A2 + K * 0.96) / (2 * math.sqrt(A1 * K * 320)), rtol=0.005
    )


@pytest.mark.parametrize(
    ("gains", "continuous", "sampled"),
    [
        (linear.ORIGINAL, 0.170, 0.143),  # SPEC section 3: about 0.17 and 0.14
        (linear.RETUNED, 0.342, 0.324),  # SPEC section 3: about 0.32-0.34
        (replace(linear.ORIGINAL, convention="textbook"), 0.0876, 0.0734),  # SPEC: 0.09 (0.07 sampled)
    ],
)
def test_damping_ratios_continuous_and_sampled(gains, continuous, sampled):
    np.testing.assert_allclose(linear.closed_loop(gains).damping_ratio, continuous, atol=5e-4)
    loop = linear.closed_loop(gains, sampled=True)
    np.testing.assert_allclose(loop.damping_ratio, sampled, atol=5e-4)
    reference = sampled_loop_poles(gains.kp, gains.kd, gains.ki, convention=gains.convention)
    np.testing.assert_allclose(np.sort_complex(loop.poles), np.sort_complex(reference), rtol=1e-8, atol=1e-10)
    s = np.log(reference[np.argmax(reference.imag)]) / T
    np.testing.assert_allclose(loop.damping_ratio, -s.real / abs(s), rtol=1e-8)
    np.testing.assert_allclose(loop.natural_frequency, abs(s), rtol=1e-8)


def test_galil_reproduces_the_papers_damping_ratio_and_textbook_does_not():
    paper = track.PAPER.damping_ratio  # paper, section 'Root-cause analysis': about 0.16
    galil = [linear.closed_loop(linear.ORIGINAL, sampled=s).damping_ratio for s in (False, True)]
    textbook = [
        linear.closed_loop(replace(linear.ORIGINAL, convention="textbook"), sampled=s).damping_ratio
        for s in (False, True)
    ]
    assert min(galil) < paper < max(galil), galil
    assert max(textbook) < 0.6 * paper, textbook


def test_root_locus_shape_and_its_point_at_the_current_gains():
    values = np.concatenate([np.geomspace(1.0, 3000.0, 50), [320.0]])
    locus = linear.root_locus("kp", values, linear.ORIGINAL)
    assert locus.loci.shape == (51, 3) and locus.gains.shape == (51,)
    np.testing.assert_allclose(
        np.sort_complex(locus.loci[-1]), np.sort_complex(linear.closed_loop(linear.ORIGINAL).poles), rtol=1e-9
    )
    # at KP = 0 the poles are the roots of the rest of the polynomial
    zero = linear.root_locus("kp", [0.0], linear.ORIGINAL).loci[0]
    np.testing.assert_allclose(
        np.sort_complex(zero),
        np.sort_complex(np.roots([A1, A2 + 4 * K * 0.96, 0.0, K * 0.75 / T])),
        rtol=1e-9,
        atol=1e-9,
    )
    sampled = linear.root_locus("kd", [0.96, 1.92], linear.ORIGINAL, sampled=True)
    assert sampled.loci.shape == (2, 4)
    np.testing.assert_allclose(
        np.sort_complex(sampled.loci[1]),
        np.sort_complex(linear.closed_loop(linear.RETUNED, sampled=True).poles),
        rtol=1e-9,
    )
    zetas = sampled.damping_ratios(T)
    np.testing.assert_allclose(
        np.min(zetas[0]), linear.closed_loop(linear.ORIGINAL, sampled=True).damping_ratio, rtol=1e-9
    )


def test_root_locus_refuses_other_gains():
    with pytest.raises(ValueError, match="vary = 'ki': expected 'kp' or 'kd'"):
        linear.root_locus("ki", [1.0], linear.ORIGINAL)


def test_gains_refuse_an_unknown_convention():
    with pytest.raises(ValueError, match="gain convention 'galli': expected 'galil' or 'textbook'"):
        linear.Gains(320, 0.96, 1.5, "galli")


def test_tuning_limits():
    kd = linear.gain_for_damping(track.CRITICAL_DAMPING, "kd", linear.ORIGINAL)
    np.testing.assert_allclose(kd, 3.9496, rtol=0.01, err_msg="hand value, module docstring")
    np.testing.assert_allclose(
        linear.closed_loop(replace(linear.ORIGINAL, kd=kd)).damping_ratio, track.CRITICAL_DAMPING, rtol=1e-9
    )
    # lowering KP alone never reaches 0.707 with KI = 1.5: the integral pole joins the pair
    assert linear.gain_for_damping(track.CRITICAL_DAMPING, "kp", linear.ORIGINAL) is None
    zetas, growth = linear.damping_scan("kp", [320.0, 23.0, 2.0], linear.ORIGINAL)
    assert zetas[1] > zetas[0] and zetas[1] < track.CRITICAL_DAMPING and growth[2] > 0 > growth[0]
    np.testing.assert_allclose(linear.derivative_gain(linear.ORIGINAL, T), 4 * 0.96 / T, rtol=1e-15)
    np.testing.assert_allclose(
        linear.derivative_gain(replace(linear.ORIGINAL, convention="textbook"), T), 960.0, rtol=1e-15
    )
    np.testing.assert_allclose(
        linear.quantization_noise(linear.ORIGINAL, T), 3840.0 / math.sqrt(6.0), rtol=1e-15
    )


def test_sample_time_that_gives_the_papers_damping_ratio():
    implied = linear.sample_time_for_damping(0.16, linear.ORIGINAL)
    assert 1e-4 < implied < 1e-3
    ki = linear.ORIGINAL.ki * implied / T  # the integral held as a continuous gain
    loop = linear.closed_loop(
        replace(linear.ORIGINAL, ki=ki), replace(linear.DEFAULT_CHAIN, sample_time=implied), sampled=True
    )
    np.testing.assert_allclose(loop.damping_ratio, 0.16, rtol=1e-9)


def test_following_error_of_a_step_starts_at_the_step_and_vanishes():
    error = linear.following_error(linear.ORIGINAL, np.full(2000, 100.0))
    np.testing.assert_allclose(error[0], 100.0, rtol=1e-12, err_msg="y_0 = 0 before the loop acts")
    np.testing.assert_allclose(error[-1], 0.0, atol=0.5, err_msg="integral action: no steady-state error")


def test_inertia_from_table_i():
    # paper, Table I with eq. (4): 0.00187 + 0.0025 (0.4425/1.52)^2 + (68/386.09) 1.263^2 (0.4425/1.52)^2
    ratio = (0.4425 / 1.52) ** 2
    hand = 0.00187 + 0.0025 * ratio + 68 / 386.09 * 1.263**2 * ratio
    np.testing.assert_allclose(analysis.inertia_from_table(), hand, rtol=1e-12)
    np.testing.assert_allclose(analysis.inertia_from_table(), 0.02589, rtol=2e-4, err_msg="about 0.0259")
    assert abs(analysis.inertia_from_table() / 0.0291 - 1) > 0.1, (
        "the paper's 0.0291 does not follow from Table I"
    )
    gap = analysis.inertia_gap()
    for field, value in (("weight", gap.weight_needed), ("r2", gap.r2_needed)):
        closed = analysis.inertia_from_table(replace(track.TABLE_I, **{field: value}))
        np.testing.assert_allclose(closed, 0.0291, rtol=1e-12, err_msg=field)
    np.testing.assert_allclose(gap.computed + gap.rotor_inertia_needed, 0.0291, rtol=1e-12)
    np.testing.assert_allclose(gap.pulleys_unreduced, hand + 0.0025 * (1 - ratio), rtol=1e-12)


def test_damping_from_the_papers_constant_speed_numbers():
    # paper: M_m = 0.901 lb.in, m_f = 0.66 lb.in at 5000 counts/s = 7.85398 rad/s
    a2 = track.damping_from_constant_speed(0.901, 0.66, 5000 / 636.62)
    np.testing.assert_allclose(a2, 0.241 / 7.853979, rtol=1e-6)
    np.testing.assert_allclose(
        track.damping_from_constant_speed(0.901, 0.855, 5000 / 636.62), 0.0058, rtol=0.02
    )
    with pytest.raises(ValueError, match="speed = 0.0 rad/s must be > 0"):
        track.damping_from_constant_speed(0.9, 0.66, 0.0)


def test_breakaway_test_finds_the_static_friction_within_one_ramp_step(build_dir):
    # uniform friction 0.0746 N.m, asymmetry 0.2: forward 0.8 x, backward 1.2 x. The ramp adds
    # 0.1 N.m/s * 1 ms = 1e-4 N.m per sample, rounded by the DAC to whole counts (5.08e-5 N.m):
    # the torque held when the track first moves is above the friction by at most 2 counts.
    friction = 0.66 * LB_IN
    plant = Component("plant", "TrackPlant", {"friction_asymmetry": 0.2})
    points = analysis.breakaway_test([0.1, 0.3], plant, ramp_rate=0.1)
    assert [p.direction for p in points] == [1, 1, -1, -1]
    count = linear.DEFAULT_CHAIN.torque_per_count
    for point in points:
        expected = friction * (1 - 0.2 * point.direction)
        assert point.torque * point.direction > expected, point
        np.testing.assert_allclose(abs(point.torque), expected, atol=2 * count, err_msg=str(point))
        assert abs(point.encoder_torque) >= abs(point.torque), "the encoder sees the motion later"
        np.testing.assert_allclose(point.time, expected / 0.1, rtol=0.01)


def test_breakaway_system_refuses_bad_input():
    plant = Component("plant", "TrackPlant", {})
    with pytest.raises(ValueError, match="direction = 0: expected"):
        analysis.breakaway_system(0.0, 0, plant, 0.1)
    with pytest.raises(ValueError, match="ramp_rate = -1.0 N.m/s must be > 0"):
        analysis.breakaway_system(0.0, 1, plant, -1.0)


def test_constant_speed_test_recovers_the_damping(build_dir):
    # eq. (3) at constant speed: mean torque = a2 * omega + m_f = 0.0448 + 0.66 = 0.705 lb.in with
    # uniform friction. The torque is quantisation noise of about 1 lb.in per sample (the derivative
    # kick of one count); its mean over the ~400 samples of the window is within 1 % of that. 1 % of
    # 0.705 lb.in is 16 % of a2 * omega: a2 from this test is only good to about 20 % even on an ideal
    # track, the paper's point that the direct a2 is fragile.
    plant = Component("plant", "TrackPlant", {})
    runs = analysis.constant_speed_test({1: 0.01, -1: 0.43}, plant)
    assert [r.direction for r in runs] == [1, -1]
    for run in runs:
        np.testing.assert_allclose(
            run.speed, 5000 / 636.62, rtol=1e-3, err_msg="constant speed in the window"
        )
        expected = A2 * run.speed + 0.66 * LB_IN
        np.testing.assert_allclose(
            abs(run.mean_torque), expected, rtol=0.01, err_msg=f"direction {run.direction}"
        )
        a2 = track.damping_from_constant_speed(abs(run.mean_torque), 0.66 * LB_IN, run.speed)
        np.testing.assert_allclose(a2, A2, rtol=0.25, err_msg=f"direction {run.direction}")
        assert np.sign(run.mean_torque) == run.direction
