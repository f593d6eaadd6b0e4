"""What a residual vibration is made of (orchestrator.measure.vibration): analytic signals first, then the
paper's move on both plants."""

import math

import numpy as np
import pytest

from orchestrator import Experiment, default_system, simulate
from orchestrator.measure.metrics import residual_vibration, result_metrics
from orchestrator.measure.vibration import ENCODER, END_EFFECTOR, decompose, measured_signals, turning_points
from orchestrator.system.description import Component

T = 1e-3  # s, the servo's sample time: the records' grid
TIME = np.arange(0, 1.5 + T / 2, T)
START, TARGET = 0.2, 0.4  # s, m


def damped(amplitude, frequency, damping, final=0.0):
    """final + amplitude e^(-sigma t) sin(omega_d t) after START (the target plus ``final`` before)."""
    t = np.clip(TIME - START, 0.0, None)
    omega = 2 * math.pi * frequency / math.sqrt(1 - damping**2)  # natural frequency, for f = omega_d / 2 pi
    sigma = damping * omega
    return TARGET + final + amplitude * np.exp(-sigma * t) * np.sin(2 * math.pi * frequency * t), sigma


def test_a_damped_oscillation_gives_its_frequency_amplitude_and_damping_ratio():
    amplitude, frequency, damping = 0.5e-3, 10.0, 0.03
    position, sigma = damped(amplitude, frequency, damping, final=2e-5)
    parts = decompose(TIME, position, TARGET, START)
    assert parts.peak_to_peak == residual_vibration(TIME, position, START), "the paper's metric, unchanged"
    np.testing.assert_allclose(
        parts.frequency, frequency, rtol=2e-3, err_msg="from the turning points' spacing"
    )
    # the first two extrema of e^(-sigma t) sin(omega_d t): omega_d t = atan(omega_d / sigma) + k pi
    omega_d = 2 * math.pi * frequency
    t0 = math.atan(omega_d / sigma) / omega_d
    first_swing = (
        amplitude
        * (math.exp(-sigma * t0) + math.exp(-sigma * (t0 + math.pi / omega_d)))
        * math.sin(omega_d * t0)
    )
    # the 1 ms samples miss the extremes by at most (omega_d T)^2 / 2 = 0.2 %
    np.testing.assert_allclose(parts.amplitude, first_swing / 2, rtol=3e-3, err_msg="half the largest swing")
    np.testing.assert_allclose(
        parts.damping, damping, rtol=0.02, err_msg="logarithmic decrement of the swings"
    )
    np.testing.assert_allclose(parts.final, 2e-5, atol=0.05 * amplitude, err_msg="the centre it rings about")
    assert parts.approach < 0.01 * parts.peak_to_peak, "it starts on its final value: nothing to approach"
    np.testing.assert_allclose(parts.maximum - parts.minimum, parts.peak_to_peak, rtol=1e-15)


def test_an_exponential_approach_is_all_approach_and_no_oscillation():
    tau, gap = 0.05, 0.3e-3  # s, m: still 0.3 mm short of the target at completion
    position = TARGET - gap * np.exp(-np.clip(TIME - START, 0.0, None) / tau)
    parts = decompose(TIME, position, TARGET, START)
    np.testing.assert_allclose(parts.peak_to_peak, gap * (1 - math.exp(-1 / tau)), rtol=1e-12)
    np.testing.assert_allclose(parts.at_completion, -gap, rtol=1e-12)
    np.testing.assert_allclose(
        parts.approach, parts.peak_to_peak, rtol=1e-6, err_msg="the band is the approach"
    )
    assert parts.turning_points == () and parts.frequency is None and parts.amplitude is None
    assert parts.oscillation_text() == "no overshoot, no oscillation"


def test_an_encoder_flicking_by_one_count_is_quantisation_not_oscillation():
    count = 1.466977e-5  # m, the encoder's travel per count
    steps = np.where((TIME - START) % 0.05 < 0.025, 1.0, 0.0) * count
    position = TARGET + np.where(TIME - START < 0.03, 3 * count, steps)  # 3 counts away, then flicking
    quantised = decompose(TIME, position, TARGET, START, resolution=count)
    assert quantised.frequency is None, "a one-count reversal is within the resolution"
    continuous = decompose(TIME, position, TARGET, START)
    np.testing.assert_allclose(
        continuous.frequency, 20.0, rtol=0.02, err_msg="read as a signal, it flicks at 20 Hz"
    )


def test_turning_points_need_a_reversal_beyond_the_threshold():
    values = np.array([0.0, 1.0, 0.95, 1.2, 0.0, 0.3, 0.25, 0.1, 0.6])
    assert turning_points(values, 0.1) == [3, 4, 5, 7]
    assert turning_points(values, 0.4) == [3, 4]


def test_a_record_ending_inside_the_window_has_no_decomposition():
    position, _ = damped(1e-3, 10.0, 0.02)
    assert decompose(TIME, position, TARGET, START, window=1.4) is None


@pytest.fixture(scope="module")
def papers_move(build_dir):
    """The paper's 17.5 in move, original gains, on both plants: (rigid, compliant) results."""
    system = default_system()
    return tuple(
        simulate(system.with_component(Component("plant", model)), Experiment(stop_time=2.5))
        for model in ("TrackPlant", "CompliantTrackPlant")
    )


@pytest.mark.fmu
def test_the_compliant_end_effector_rings_at_the_arm_mode_and_the_rigid_encoder_is_mostly_approach(
    papers_move,
):
    from fmus.compliant_track_plant import ARM_FREQUENCY

    rigid, compliant = papers_move
    metrics = result_metrics(compliant)
    position, resolution = measured_signals(compliant)[END_EFFECTOR]
    target = compliant.parameters["trajectory"]["distance"]
    parts = decompose(compliant.time, position, target, metrics.completion_time, resolution=resolution)
    # the arm mode is 10 Hz with the platform held; free on the belt and in the loop it is a little lower
    np.testing.assert_allclose(parts.frequency, ARM_FREQUENCY, rtol=0.05, err_msg="the arm mode")
    assert parts.approach < 0.05 * parts.peak_to_peak, "the end-effector's band is its oscillation"
    assert 2 * parts.amplitude > 0.95 * parts.peak_to_peak
    metrics = result_metrics(rigid)
    position, resolution = measured_signals(rigid)[ENCODER]
    parts = decompose(rigid.time, position, target, metrics.completion_time, resolution=resolution)
    assert parts.peak_to_peak == metrics.residual_vibration
    assert parts.frequency is None, "the rigid track's encoder: no full cycle"
    assert parts.approach > 0.5 * parts.peak_to_peak, "most of its band is the measurement still arriving"


@pytest.mark.fmu
def test_result_metrics_takes_the_measured_signal_by_its_column_name(papers_move):
    """Issue 33, item 6: the end-effector's metrics in one call, the same numbers as computed by hand;
    an unknown column is refused naming the positions the result has."""
    import doctest

    import orchestrator.measure.metrics as metrics_module

    _, compliant = papers_move
    encoder = result_metrics(compliant)
    effector = result_metrics(compliant, measured="plant.end_effector_position")
    assert effector.completion_time == encoder.completion_time, "the completion is the command's, either way"
    assert effector.residual_vibration == residual_vibration(
        compliant.time, compliant["plant.end_effector_position"], encoder.completion_time
    )
    assert effector.residual_vibration > 4 * encoder.residual_vibration, "the arm rings, the platform not"
    target = compliant.parameters["trajectory"]["distance"]
    assert effector.final_error == compliant["plant.end_effector_position"][-1] - target
    with pytest.raises(ValueError, match=r"measured = 'plant.laser' is not a column of the result; its "
                       r"positions: trajectory.position, .*plant.end_effector_position"):  # fmt: skip
        result_metrics(compliant, measured="plant.laser")
    finder = doctest.DocTestFinder()
    (example,) = finder.find(metrics_module.result_metrics, "result_metrics", globs=vars(metrics_module))
    runner = doctest.DocTestRunner()
    runner.run(example)
    assert (runner.failures, runner.tries) == (0, 6), "the docstring's example runs and prints its numbers"
