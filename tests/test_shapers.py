"""The input shapers of the TrajectoryGenerator (ZV, ZVD), in-process and as a built FMU, and the
closed-loop mode they are designed for (orchestrator.sweep.shaping).

References, each independent of the slave's formulas:

- ZV and ZVD (Singer and Seering 1990; Singhose, Seering and Singer 1994) are the shortest
  positive impulse trains whose residual vibration on a mode s = -zeta*wn + i*wd is zero (ZV),
  and also its derivative with respect to the frequency (ZVD):
  sum_i A_i exp(-s*t_i) = 0 and sum_i A_i t_i exp(-s*t_i) = 0 (the common factor exp(s*t_end)
  left out), with sum_i A_i = 1. For zeta = 0 they are (1/2, 1/2) at (0, pi/wn) and
  (1/4, 1/2, 1/4) at (0, pi/wn, 2 pi/wn), by hand.
- A plain second-order system y'' + 2 zeta wn y' + wn^2 y = wn^2 u, discretised exactly for a
  zero-order-hold input (matrix exponential), driven by the sampled command: after the command
  has settled, the free response is a damped sinusoid; the ZV shaper at that mode, with both
  impulses on sample instants, cancels it up to rounding.
"""

import cmath
import math

import numpy as np
import pytest
import scipy.linalg
from fmpy import read_model_description
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fmus.slave_support import SlaveFailure
from fmus.trajectory_generator import (
    DEFAULT_SHAPER_DAMPING,
    DEFAULT_SHAPER_FREQUENCY,
    ENCODER_COUNT,
    TrajectoryGenerator,
    sampled_taps,
    scurve_durations,
    scurve_state,
    shaper_impulses,
)
from orchestrator import Experiment, default_system, simulate
from orchestrator.measure import loop as linear
from orchestrator.measure.metrics import result_metrics
from orchestrator.sweep.shaping import candidate_grid, closed_loop_mode, refine_around, shaper_delay

RTOL = 1e-12
INCH = 0.0254
T = 1e-3
MODES = [(116.58, 0.1429), (50.0, 0.0), (300.0, 0.05), (20.0, 0.3), (116.58, 0.7)]


# --- the impulse trains ------------------------------------------------------------------------------


def test_undamped_zv_and_zvd_by_hand():
    wn = 100.0
    amplitudes, times = shaper_impulses("zv", wn, 0.0)
    np.testing.assert_allclose(amplitudes, [0.5, 0.5], rtol=RTOL, err_msg="ZV amplitudes, zeta = 0")
    np.testing.assert_allclose(times, [0.0, math.pi / wn], rtol=RTOL, err_msg="ZV times, zeta = 0")
    amplitudes, times = shaper_impulses("zvd", wn, 0.0)
    np.testing.assert_allclose(amplitudes, [0.25, 0.5, 0.25], rtol=RTOL, err_msg="ZVD amplitudes, zeta = 0")
    np.testing.assert_allclose(times, [0.0, math.pi / wn, 2 * math.pi / wn], rtol=RTOL, err_msg="ZVD times")


@pytest.mark.parametrize(("wn", "zeta"), MODES)
def test_zv_and_zvd_against_their_closed_form(wn, zeta):
    # Closed form: K = exp(-zeta*pi/sqrt(1 - zeta^2)), half damped period pi/wd.
    wd = wn * math.sqrt(1 - zeta**2)
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    amplitudes, times = shaper_impulses("zv", wn, zeta)
    np.testing.assert_allclose(amplitudes, [1 / (1 + k), k / (1 + k)], rtol=RTOL, err_msg="ZV amplitudes")
    np.testing.assert_allclose(times, [0.0, math.pi / wd], rtol=RTOL, err_msg="ZV times")
    amplitudes, times = shaper_impulses("zvd", wn, zeta)
    np.testing.assert_allclose(
        amplitudes, np.array([1, 2 * k, k * k]) / (1 + k) ** 2, rtol=RTOL, err_msg="ZVD amplitudes"
    )
    np.testing.assert_allclose(times, [0.0, math.pi / wd, 2 * math.pi / wd], rtol=RTOL, err_msg="ZVD times")


@pytest.mark.parametrize(("wn", "zeta"), MODES)
@pytest.mark.parametrize("shaper", ["zv", "zvd"])
def test_impulse_trains_cancel_the_mode_with_unity_gain(shaper, wn, zeta):
    # The defining constraints, independent of the closed form.
    amplitudes, times = shaper_impulses(shaper, wn, zeta)
    s = complex(-zeta * wn, wn * math.sqrt(1 - zeta**2))
    residual = sum(a * cmath.exp(-s * t) for a, t in zip(amplitudes, times, strict=True))
    np.testing.assert_allclose(abs(residual), 0.0, atol=1e-14, err_msg="residual vibration at the mode")
    if shaper == "zvd":
        derivative = sum(a * t * cmath.exp(-s * t) for a, t in zip(amplitudes, times, strict=True))
        np.testing.assert_allclose(abs(derivative) * wn, 0.0, atol=1e-13, err_msg="its frequency derivative")
    np.testing.assert_allclose(sum(amplitudes), 1.0, rtol=1e-15, err_msg="unity gain")
    np.testing.assert_array_equal(np.array(amplitudes) > 0, True, err_msg="positive impulses")


def test_unknown_shaper_has_no_impulse_train():
    with pytest.raises(ValueError, match="shaper 'smoother' has no impulse train"):
        shaper_impulses("smoother", 100.0, 0.1)


# --- the impulse train on the sample grid ----------------------------------------------------------


def test_taps_on_sample_instants_are_exact():
    taps = sampled_taps((0.25, 0.5, 0.25), (0.0, 27 * T, 54 * T), T)
    np.testing.assert_array_equal(taps, [[0, 0.25], [27, 0.5], [54, 0.25]], err_msg="taps on the grid")


def test_off_grid_impulse_is_split_linearly_keeping_sum_and_centre():
    # An impulse of 0.4 at 27.3 T: 0.7 of it at sample 27, 0.3 at 28.
    amplitudes, times = (0.6, 0.4), (0.0, 27.3 * T)
    taps = np.array(sampled_taps(amplitudes, times, T))
    np.testing.assert_array_equal(taps[:, 0], [0, 27, 28], err_msg="tap samples")
    np.testing.assert_allclose(taps[:, 1], [0.6, 0.4 * 0.7, 0.4 * 0.3], rtol=1e-12, err_msg="tap weights")
    np.testing.assert_allclose(taps[:, 1].sum(), 1.0, rtol=1e-15, err_msg="sum kept")
    np.testing.assert_allclose(taps[:, 0] @ taps[:, 1] * T, 0.4 * 27.3 * T, rtol=1e-12, err_msg="centre kept")


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
def test_taps_of_the_default_mode(shaper):
    amplitudes, times = shaper_impulses(shaper, DEFAULT_SHAPER_FREQUENCY, DEFAULT_SHAPER_DAMPING)
    taps = np.array(sampled_taps(amplitudes, times, T))
    np.testing.assert_allclose(taps[:, 1].sum(), 1.0, rtol=1e-15, err_msg="unity gain on the grid")
    np.testing.assert_allclose(
        taps[:, 0] @ taps[:, 1] * T, np.dot(amplitudes, times), rtol=1e-12, err_msg="centre of the train"
    )
    np.testing.assert_array_equal(len(taps), 2 * len(amplitudes) - 1, err_msg="each later impulse split")


# --- the closed loop's mode (python-control) -----------------------------------------------------------


def test_closed_loop_mode_of_the_default_system():
    # SPEC section 3: zeta about 0.17 continuous, 0.14 sampled at 1 ms; KD doubled about 0.32-0.34.
    sampled, continuous = closed_loop_mode(), closed_loop_mode(sampled=False)
    # rounded to 0.01 rad/s and 1e-4: half a unit of the last digit
    rounding = np.array([0.005, 0.00005])
    np.testing.assert_array_less(
        np.abs([sampled.frequency - 116.58, sampled.damping - 0.1429]),
        rounding,
        err_msg="sampled dominant mode",
    )
    np.testing.assert_array_less(
        np.abs([continuous.frequency - 114.34, continuous.damping - 0.1701]),
        rounding,
        err_msg="continuous dominant mode",
    )
    retuned = closed_loop_mode(default_system().with_parameters({"servo.kd": 1.92}))
    np.testing.assert_array_equal(0.32 <= retuned.damping <= 0.34, True, err_msg=f"KD x2: {retuned.damping}")
    # the generator's defaults are this mode, rounded
    np.testing.assert_array_less(
        np.abs([DEFAULT_SHAPER_FREQUENCY - sampled.frequency, DEFAULT_SHAPER_DAMPING - sampled.damping]),
        rounding,
        err_msg="the generator's defaults",
    )
    # the sampled poles are those of the mode: z = exp(s*T), s = -zeta*wn +- i*wd
    s = complex(-sampled.damping * sampled.frequency, sampled.damped_frequency)
    nearest = min(abs(p - cmath.exp(s * T)) for p in sampled.poles)
    np.testing.assert_allclose(nearest, 0.0, atol=1e-12, err_msg="the z-plane pole of the mode")


def _loop(poles) -> linear.ClosedLoop:
    """A continuous closed loop with the given s-plane poles (wn = |s|, zeta = -Re(s)/|s|, as
    python-control's damp gives them)."""
    poles = np.asarray(poles, dtype=complex)
    return linear.ClosedLoop(linear.ORIGINAL, False, poles, np.abs(poles), -poles.real / np.abs(poles))


@pytest.mark.parametrize(
    "poles",
    [
        # a real double pole that rounding split into a pair 1e-14 of its size apart
        [-5 + 5e-14j, -5 - 5e-14j, -100],
        # the same split 2e-10 apart: python-control's damping ratio rounds to exactly 1
        [-5 + 1e-9j, -5 - 1e-9j, -100],
    ],
)
def test_a_loop_without_an_underdamped_pair_has_no_mode_to_shape_for(poles, monkeypatch):
    monkeypatch.setattr(linear, "chain_from_system", lambda system: (linear.DEFAULT_CHAIN, linear.ORIGINAL))
    monkeypatch.setattr(linear, "closed_loop", lambda gains, chain, sampled: _loop(poles))
    with pytest.raises(ValueError, match="no underdamped pole pair"):
        closed_loop_mode(default_system(), sampled=False)


def test_the_dominant_mode_is_the_least_damped_underdamped_pair(monkeypatch):
    # one definition for the analysis (ClosedLoop.dominant) and the shaper design
    poles = [-5 + 5e-14j, -5 - 5e-14j, -20 + 80j, -20 - 80j, -60 + 60j, -60 - 60j, -100]
    closed = _loop(poles)
    monkeypatch.setattr(linear, "chain_from_system", lambda system: (linear.DEFAULT_CHAIN, linear.ORIGINAL))
    monkeypatch.setattr(linear, "closed_loop", lambda gains, chain, sampled: closed)
    mode = closed_loop_mode(default_system(), sampled=False)
    np.testing.assert_allclose(
        [mode.frequency, mode.damping, closed.natural_frequency, closed.damping_ratio],
        [math.hypot(20, 80), 20 / math.hypot(20, 80)] * 2,
        rtol=1e-12,
        err_msg="the pair -20 +- 80i, in both",
    )
    np.testing.assert_array_equal(closed.underdamped, [2, 4], err_msg="one pole of each underdamped pair")


def test_the_candidates_are_underdamped_shapers_when_the_loop_is_well_damped():
    # KD 3.5: python-control gives the sampled loop zeta = 0.644, so twice zeta would be 1.29,
    # a damping ratio that the TrajectoryGenerator refuses
    mode = closed_loop_mode(default_system().with_parameters({"servo.kd": 3.5}))
    np.testing.assert_array_equal(0.6 < mode.damping < 0.7, True, err_msg=f"zeta = {mode.damping}")
    for quick, allowed in ((False, (0.0, 0.5, 1.0, 1.5)), (True, (0.5, 1.0))):
        candidates = [c for c in candidate_grid(mode, quick) if c.shaper in ("zv", "zvd")]
        dampings = sorted({c.shaper_damping for c in candidates})
        np.testing.assert_allclose(
            dampings, [mode.damping * d for d in allowed], rtol=1e-15, err_msg=f"quick = {quick}"
        )
        delays = [shaper_delay(c.shaper, c.shaper_frequency, c.shaper_damping) for c in candidates]
        np.testing.assert_array_equal(np.isfinite(delays), True, err_msg="every train has a length")
        for candidate in candidates:
            for neighbour in refine_around(candidate, mode, 1, quick):
                assert 0 <= neighbour.shaper_damping < 1, neighbour


@pytest.mark.parametrize(
    ("frequency", "damping", "message"),
    [
        (116.58, 1.0, "shaper_damping = 1.0: a ZV shaper needs 0 <= shaper_damping < 1"),
        (116.58, 1.29, "shaper_damping = 1.29: a ZV shaper needs 0 <= shaper_damping < 1"),
        (116.58, -0.1, "shaper_damping = -0.1: a ZV shaper needs 0 <= shaper_damping < 1"),
        (0.0, 0.1, r"shaper_frequency = 0.0 rad/s: a ZV shaper needs a frequency > 0"),
    ],
)
def test_shaper_delay_refuses_what_the_generator_refuses(frequency, damping, message):
    with pytest.raises(ValueError, match=f"^{message}"):
        shaper_delay("zv", frequency, damping)


# --- the slave ------------------------------------------------------------------------------------------


def make_generator(**parameters) -> TrajectoryGenerator:
    s = TrajectoryGenerator(instance_name="trajectory")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def run(s: TrajectoryGenerator, steps: int, h: float = T, first: int = 0) -> np.ndarray:
    """Rows (position, velocity, acceleration, done) after initialisation and after each step."""
    rows = [[s.position, s.velocity, s.acceleration, s.done]] if first == 0 else []
    for i in range(first, first + steps):
        np.testing.assert_array_equal(s.do_step(i * h, h), True, err_msg=f"step {i}")
        rows.append([s.position, s.velocity, s.acceleration, s.done])
    return np.array(rows, dtype=float)


def sampled_scurve(s: TrajectoryGenerator, samples: int) -> np.ndarray:
    durations = scurve_durations(s.distance, s.max_velocity, s.max_acceleration, s.max_jerk)
    t = np.arange(samples) * s.sample_time - s.move_start
    return np.array([scurve_state(tk, s.distance, *durations, s.max_jerk) for tk in t])


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
@pytest.mark.parametrize(("start", "distance", "move_start"), [(0.0, 17.5 * INCH, 0.0), (0.2, -0.1, 0.03)])
def test_shaped_command_is_the_tap_convolution_of_the_sampled_scurve(shaper, start, distance, move_start):
    s = make_generator(
        shaper=shaper,
        start_position=start,
        distance=distance,
        move_start=move_start,
        shaper_frequency=97.3,
        shaper_damping=0.12,
    )
    got = run(s, 1299)
    raw = sampled_scurve(s, 1300)  # rows p, v, a relative to the start
    taps = sampled_taps(*shaper_impulses(shaper, 97.3, 0.12), T)
    ref = np.zeros_like(raw)
    for delay, weight in taps:  # x_j at rest (0) for j < 0
        ref[delay:] += weight * raw[: len(raw) - delay]
    np.testing.assert_allclose(
        got[:, 0], start + ref[:, 0], rtol=RTOL, atol=RTOL * abs(distance), err_msg="position"
    )
    np.testing.assert_allclose(got[:, 1], ref[:, 1], rtol=RTOL, atol=RTOL * 0.762, err_msg="velocity")
    np.testing.assert_allclose(got[:, 2], ref[:, 2], rtol=RTOL, atol=RTOL * 2.54, err_msg="acceleration")


@pytest.mark.parametrize("shaper", ["zv", "zvd"])
@pytest.mark.parametrize(("start", "distance"), [(0.0, 17.5 * INCH), (0.3, -17.5 * INCH), (0.1, 1e-4)])
def test_shaped_command_ends_exactly_on_the_target(shaper, start, distance):
    s = make_generator(shaper=shaper, start_position=start, distance=distance, move_start=0.01)
    durations = scurve_durations(distance, s.max_velocity, s.max_acceleration, s.max_jerk)
    end = 0.01 + 4 * durations[0] + 2 * durations[1] + durations[2]
    last = shaper_impulses(shaper, s.shaper_frequency, s.shaper_damping)[1][-1]
    got = run(s, 1500)
    after = np.arange(1501) * T > end + last + T  # every tap past the end of the S-curve
    np.testing.assert_array_equal(after[-1], True, err_msg="premise: the run passes the end")
    np.testing.assert_array_equal(got[after, 0], start + distance, err_msg="position exactly on the target")
    np.testing.assert_array_equal(got[after, 1:3], 0.0, err_msg="velocity and acceleration exactly zero")
    steps = np.diff(got[:, 0]) * math.copysign(1.0, distance)
    np.testing.assert_array_equal(steps >= 0.0, True, err_msg="monotone (positive taps)")


def test_done_flag_of_a_shaped_command():
    s = make_generator(shaper="zv", move_start=0.02, start_position=0.1)
    got = run(s, 1200)
    within = np.abs(got[:, 0] - (0.1 + s.distance)) <= ENCODER_COUNT
    first = int(np.argmax(within))
    np.testing.assert_array_equal(got[:, 3], np.arange(1201) >= first, err_msg=f"done from sample {first}")


@pytest.mark.parametrize("n", [2, 10])
def test_fractional_steps_hold_the_samples(n):
    reference = run(make_generator(shaper="zvd", move_start=0.01), 300)
    got = run(make_generator(shaper="zvd", move_start=0.01), 300 * n, h=T / n)
    np.testing.assert_array_equal(got, reference[np.arange(300 * n + 1) // n], err_msg=f"h = T/{n}")


def test_defaults_are_the_paper_smoother_and_none_is_the_raw_scurve():
    default = TrajectoryGenerator(instance_name="t")
    np.testing.assert_array_equal(
        (default.shaper, default.smoother_time_constant), ("smoother", 0.05), err_msg="defaults"
    )
    np.testing.assert_array_equal(
        run(make_generator(), 1500),
        run(make_generator(shaper="smoother", shaper_frequency=50.0), 1500),
        err_msg="shaper_frequency does not act on the smoother",
    )
    np.testing.assert_array_equal(
        run(make_generator(shaper="none"), 1500),
        run(make_generator(smoother_time_constant=0.0), 1500),
        err_msg="'none' is tau = 0",
    )


def discrete_second_order(wn: float, zeta: float):
    """(Ad, Bd) of y'' + 2 zeta wn y' + wn^2 y = wn^2 u, exact for u held over each sample."""
    a = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    b = np.array([[0.0], [wn**2]])
    m = scipy.linalg.expm(np.block([[a, b], [np.zeros((1, 3))]]) * T)
    return m[:2, :2], m[:2, 2]


def residual_amplitude(
    command: np.ndarray, wn: float, zeta: float, settled_from: int, target: float
) -> float:
    ad, bd = discrete_second_order(wn, zeta)
    x = np.array([command[0], 0.0])
    y = []
    for u in command:
        y.append(x[0])
        x = ad @ x + bd * u
    return float(np.max(np.abs(np.array(y[settled_from:]) - target)))


def test_zv_leaves_no_residual_vibration_on_a_second_order_system_at_its_design_mode():
    # Mode chosen so that the half damped period is 30 samples exactly: both impulses on the grid.
    zeta = 0.1
    wn = math.pi / (30 * T) / math.sqrt(1 - zeta**2)
    d = 0.2
    raw = run(make_generator(shaper="none", distance=d), 1499)[:, 0]
    shaped = run(make_generator(shaper="zv", distance=d, shaper_frequency=wn, shaper_damping=zeta), 1499)[
        :, 0
    ]
    np.testing.assert_array_equal(
        np.array(sampled_taps(*shaper_impulses("zv", wn, zeta), T))[:, 0],
        [0, 30],
        err_msg="premise: taps on samples 0 and 30",
    )
    durations = scurve_durations(d, 0.762, 2.54, 508.0)
    settled = math.ceil((4 * durations[0] + 2 * durations[1] + durations[2]) / T) + 31
    unshaped = residual_amplitude(raw, wn, zeta, settled, d)
    residual = residual_amplitude(shaped, wn, zeta, settled, d)
    np.testing.assert_array_less(1e-6, unshaped, err_msg="premise: the raw command leaves a vibration")
    np.testing.assert_allclose(
        residual, 0.0, atol=1e-12 * d, err_msg=f"ZV residual (unshaped {unshaped:.3g} m)"
    )


def test_split_impulses_leave_a_bounded_residual_and_zvd_is_more_robust():
    # Off the grid (the default mode), the linear split errs by at most f(1 - f)|s T|^2 / 2 of the
    # mode's amplitude per impulse (module docstring). With a 10 % frequency error ZVD leaves less
    # than ZV.
    wn, zeta, d = DEFAULT_SHAPER_FREQUENCY, DEFAULT_SHAPER_DAMPING, 0.2
    raw = run(make_generator(shaper="none", distance=d), 1499)[:, 0]
    settled = 1000
    unshaped = residual_amplitude(raw, wn, zeta, settled, d)
    residual = {}
    for shaper in ("zv", "zvd"):
        for factor in (1.0, 1.1):
            s = make_generator(shaper=shaper, distance=d, shaper_frequency=wn * factor, shaper_damping=zeta)
            residual[shaper, factor] = residual_amplitude(run(s, 1499)[:, 0], wn, zeta, settled, d)
    bound = 2 * 0.25 * (wn * T) ** 2 / 2  # two split impulses at most, f(1 - f) <= 1/4
    for shaper in ("zv", "zvd"):
        np.testing.assert_array_less(residual[shaper, 1.0], bound * unshaped, err_msg=f"{shaper} at the mode")
    np.testing.assert_array_less(residual["zvd", 1.1], residual["zv", 1.1], err_msg="ZVD more robust than ZV")
    np.testing.assert_array_less(residual["zv", 1.1], 0.5 * unshaped, err_msg="ZV still helps at +10 %")


# --- parameters and state -------------------------------------------------------------------------------


BAD_SHAPERS = [
    ({"shaper": "zvdd"}, "parameter shaper = 'zvdd' is not one of 'smoother', 'zv', 'zvd', 'none'"),
    (
        {"shaper": "zv", "shaper_frequency": 0.0},
        "parameter shaper_frequency = 0.0 is out of range: it must be > 0.0",
    ),
    (
        {"shaper": "zvd", "shaper_frequency": math.nan},
        "parameter shaper_frequency = nan is not a finite number: it must be a finite number > 0.0",
    ),
    (
        {"shaper": "zv", "shaper_damping": -0.1},
        "parameter shaper_damping = -0.1 is out of range: it must be >= 0.0",
    ),
    (
        {"shaper": "zvd", "shaper_damping": 1.0},
        "parameter shaper_damping = 1.0 is out of range: it must be < 1.0 (an underdamped mode)",
    ),
]


@pytest.mark.parametrize(("parameters", "expected"), BAD_SHAPERS)
def test_bad_shaper_parameters_are_refused_with_their_message(parameters, expected):
    s = TrajectoryGenerator(instance_name="trajectory")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    with pytest.raises(SlaveFailure) as info:
        s.exit_initialization_mode()
    logged = [m.msg for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(logged, [f"trajectory: {expected}"], err_msg="the logged message")
    np.testing.assert_array_equal(str(info.value), expected, err_msg="the exception")


def test_shaper_parameters_are_not_checked_when_unused():
    s = make_generator(shaper="smoother", shaper_frequency=-1.0, shaper_damping=2.0)
    np.testing.assert_array_equal(s.position, 0.0, err_msg="initialised")


def test_shaper_state_round_trip_is_bit_identical():
    # Saved mid-move, between samples (h = T/2); restored twice, and into a fresh instance with
    # other parameters from its bytes.
    h = T / 2
    s = make_generator(shaper="zvd", move_start=0.02, shaper_frequency=90.0)
    run(s, 601, h=h)
    saved = s._get_fmu_state()
    np.testing.assert_array_equal("_taps" in saved, True, err_msg="the taps are saved")
    serialised = Fmi2Slave._fmu_state_to_bytes(saved)
    first = run(s, 3400, h=h, first=601)
    for attempt in range(2):
        s._set_fmu_state(saved)
        np.testing.assert_array_equal(run(s, 3400, h=h, first=601), first, err_msg=f"restore {attempt + 1}")
    fresh = make_generator(distance=0.01)
    fresh._set_fmu_state(Fmi2Slave._fmu_state_from_bytes(serialised))
    np.testing.assert_array_equal(run(fresh, 3400, h=h, first=601), first, err_msg="fresh instance, bytes")
    np.testing.assert_array_equal(first[-1, 3], 1.0, err_msg="premise: the continuation reaches done")


# --- the built FMU ------------------------------------------------------------------------------------


def test_built_fmu_declares_the_shaper_parameters(fmu_paths):
    md = read_model_description(str(fmu_paths["TrajectoryGenerator"]))
    variables = {v.name: v for v in md.modelVariables}
    got = [
        (variables["shaper"].type, variables["shaper"].start, variables["shaper"].causality),
        (variables["shaper_frequency"].unit, float(variables["shaper_frequency"].start)),
        (variables["shaper_damping"].unit, float(variables["shaper_damping"].start)),
    ]
    expected = [
        ("String", "smoother", "parameter"),
        ("rad/s", DEFAULT_SHAPER_FREQUENCY),
        ("1", DEFAULT_SHAPER_DAMPING),
    ]
    np.testing.assert_array_equal(
        np.array(got, dtype=object), np.array(expected, dtype=object), err_msg="ports"
    )
    initial = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    np.testing.assert_array_equal(
        {"shaper", "shaper_frequency", "shaper_damping"} <= set(initial["position"]),
        True,
        err_msg=f"initial position depends on the shaper: {initial['position']}",
    )


@pytest.mark.fmu
def test_zv_at_the_closed_loop_mode_in_the_co_simulation(build_dir):
    # The paper's move: ZV at the identified mode against no shaping, through the built FMUs.
    mode = closed_loop_mode()
    experiment = Experiment(stop_time=2.0)
    raw = result_metrics(simulate(default_system(shaper="none"), experiment))
    zv = result_metrics(
        simulate(
            default_system(shaper="zv", shaper_frequency=mode.frequency, shaper_damping=mode.damping),
            experiment,
        )
    )
    np.testing.assert_array_less(zv.residual_vibration, 0.2 * raw.residual_vibration, err_msg="vibration")
    # ZV delays the completion by its delay at most (the delayed copy's last counts are scaled
    # by its amplitude, so it enters the one-count band a little earlier)
    delay = shaper_impulses("zv", mode.frequency, mode.damping)[1][-1]
    increase = zv.motion_time - raw.motion_time
    np.testing.assert_array_equal(
        0.8 * delay <= increase <= delay + T, True, err_msg=f"{increase} s vs {delay} s"
    )
