"""The synthetic logger (orchestrator.identification.record): what it logs, against the FMUs' own signals.

The log must be what a controller's data logger sees: the encoder count and the DAC torque of the
servo's sample at each log instant, one sample in four at 250 Hz, with the torque noise and gain
asked for; and it must be a consistent input-output record of the plant, which the identifier's
recovery tests rely on: the plant's angle follows from the logged torque by the project's physics.
"""

import math
import re

import numpy as np
import pytest

from orchestrator.identification.logs import Log, read_log
from orchestrator.identification.model import simulate_log
from orchestrator.identification.record import (
    DEFAULT_MOVES,
    SLOW_SPEED,
    Logger,
    check_logger,
    check_moves,
    parse_move,
    record,
    relog,
)
from orchestrator.system.description import ScenarioError
from orchestrator.system.moves import Move
from orchestrator.system.track import FIGURE_4_FRICTION, INCH, LB_IN

TORQUE_PER_COUNT = 0.0003 * (10 / 7) * (16.8 / 16 * LB_IN)  # N.m per DAC count (SPEC section 3)
RESOLUTION = 636.62  # count/rad
SHORT = (Move(0.1, 0.3, 0.2), Move(-0.15, 0.4, 0.2), Move(0.05, 0.1, 0.2))
UNIFORM = {"friction_asymmetry": 0.0, "friction_ripple": 0.0}


@pytest.fixture(scope="module")
def logged(build_dir):
    return record(SHORT, Logger(seed=3), build_dir=build_dir)


def test_the_log_is_the_servos_samples_one_in_four(logged):
    n = len(logged.time)
    np.testing.assert_array_equal(logged.time, np.arange(n) * 4 * 1e-3)  # 250 Hz, k*T exactly
    np.testing.assert_array_equal(logged.true_torque, logged.servo_torque[: 4 * n : 4])
    np.testing.assert_array_equal(logged.true_theta, logged.servo_theta[: 4 * n : 4])
    counts = logged.theta * RESOLUTION
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9, err_msg="theta is counts / 636.62")
    assert np.max(np.abs(logged.theta - logged.true_theta)) <= 0.5 / RESOLUTION + 1e-12
    dac = logged.true_torque / TORQUE_PER_COUNT
    np.testing.assert_allclose(dac, np.round(dac), atol=1e-6, err_msg="the torque is the DAC's")
    assert logged.time[0] == 0.0 and logged.theta[1] == logged.theta[0] == 0.0, "the log starts at rest"


def test_torque_noise_is_the_asked_fraction_of_the_rms_torque(logged):
    noise = logged.torque - logged.true_torque
    rms = math.sqrt(float(np.mean(logged.true_torque**2)))
    np.testing.assert_allclose(logged.torque_noise_std, 0.03 * rms, rtol=1e-12)
    # the sample standard deviation of n normal values is within 4/sqrt(2n) of the truth
    np.testing.assert_allclose(np.std(noise), 0.03 * rms, rtol=4 / math.sqrt(2 * noise.size))
    assert abs(np.mean(noise)) < 4 * 0.03 * rms / math.sqrt(noise.size)


def test_the_moves_run_forward_and_backward_to_their_targets(logged):
    travel = 0.57755e-3 * INCH  # m per encoder count (SPEC section 2)
    lead = RESOLUTION * travel  # m of track per motor radian
    position = logged.servo_theta * lead
    ends = [*logged.move_starts[1:], len(position) - 1]
    np.testing.assert_array_equal(logged.servo_time, np.arange(len(position)) * 1e-3)  # one time axis, k*T
    # each move ends on its target within a few encoder counts (the servo's residual) after its dwell
    targets = np.cumsum([m.distance for m in SHORT])
    np.testing.assert_allclose(position[ends], targets, atol=5 * travel)
    peaks = [
        np.max(np.abs(np.diff(position[a:b]))) / 1e-3 for a, b in zip(logged.move_starts, ends, strict=True)
    ]
    # each move reaches its speed limit; the under-damped servo (zeta 0.16) overshoots it, by up
    # to a quarter here (measured 6 %, 4 %, 23 %)
    speeds = np.array([m.max_velocity for m in SHORT])
    assert np.all(np.array(peaks) > 0.98 * speeds) and np.all(np.array(peaks) < 1.3 * speeds), peaks


def test_the_log_is_a_consistent_record_of_the_plant(build_dir):
    # at the servo rate, without noise, the plant's angle follows from the logged torque by
    # step_rigid_track exactly, across the chained moves: the rows are aligned, nothing is lost
    plant = {**UNIFORM, "friction_asymmetry": 0.15}
    recording = record(SHORT, Logger(log_interval=1e-3, torque_noise=0.0), plant=plant, build_dir=build_dir)
    truth = {
        "inertia": recording.plant["inertia"],
        "damping": recording.plant["damping"],
        "friction": recording.plant["coulomb_friction"],
        "asymmetry": 0.15,
    }
    log = Log("exact", recording.time, recording.true_torque, recording.true_theta)
    np.testing.assert_allclose(simulate_log(log, truth), recording.true_theta, rtol=0, atol=1e-9)


def test_an_averaging_logger_logs_the_mean_torque_of_each_interval(build_dir):
    recording = record(SHORT[:1], Logger(torque_noise=0.0, average_torque=True), build_dir=build_dir)
    n = len(recording.time)
    blocks = recording.servo_torque[: 4 * n].reshape(n, 4)
    np.testing.assert_allclose(recording.torque, blocks.mean(axis=1), rtol=1e-15)
    assert not np.array_equal(recording.torque, blocks[:, 0])


def test_the_torque_gain_and_the_seed(build_dir):
    a = record(SHORT[:1], Logger(torque_noise=0.0, torque_gain=1.1), build_dir=build_dir)
    np.testing.assert_allclose(a.torque, 1.1 * a.true_torque, rtol=1e-15)
    b, c = (record(SHORT[:1], Logger(seed=s), build_dir=build_dir) for s in (5, 5))
    np.testing.assert_array_equal(b.torque, c.torque)
    np.testing.assert_array_equal(b.servo_theta, c.servo_theta)
    # another seed: other noise, and the track starts elsewhere within the encoder count, so the
    # quantisation, and with it the servo's torque, is another realisation too
    d = record(SHORT[:1], Logger(seed=6), build_dir=build_dir)
    assert b.start_angle != d.start_angle and not np.array_equal(b.true_torque, d.true_torque)
    # the same start angle given explicitly: the same motion, only the noise differs
    e = record(SHORT[:1], Logger(seed=6), build_dir=build_dir, start_angle=b.start_angle)
    np.testing.assert_array_equal(b.true_torque, e.true_torque)
    assert not np.array_equal(b.torque, e.torque)


def test_the_track_starts_at_rest_within_half_a_count_of_zero(build_dir):
    starts = [record(SHORT[:1], Logger(seed=s), build_dir=build_dir) for s in range(6)]
    angles = np.array([r.start_angle for r in starts]) * RESOLUTION
    assert np.all(np.abs(angles) <= 0.5) and len(set(angles)) == 6, angles
    for r in starts:
        assert r.servo_theta[0] == r.start_angle and r.theta[0] == 0.0  # the encoder reads count 0
    with pytest.raises(ScenarioError, match=r"record: start_angle = nan rad must be a finite number or None"):
        record(SHORT[:1], Logger(), build_dir=build_dir, start_angle=math.nan)


def test_the_command_is_the_servos_reference(logged):
    # r_k = e_k + y_k in counts (SPEC section 3), logged as the commanded motor angle r_k / 636.62
    np.testing.assert_array_equal(
        logged.command, logged.servo_command[: 4 * len(logged.time) : 4] / RESOLUTION
    )
    # it starts on 0 and ends each move on its target, in motor radians (m / travel per radian)
    lead = RESOLUTION * 0.57755e-3 * INCH
    ends = [*logged.move_starts[1:], len(logged.servo_command)]
    targets = np.cumsum([m.distance for m in SHORT]) / lead
    np.testing.assert_allclose(logged.servo_command[np.array(ends) - 1] / RESOLUTION, targets, rtol=1e-9)
    assert logged.command[0] == 0.0
    # the servo's following error is small against the command: it tracks it
    assert np.max(np.abs(logged.servo_command - logged.servo_counts)) < 50


def test_relog_logs_the_same_run_with_another_logger(logged):
    fast = relog(logged, Logger(log_interval=1e-3, torque_noise=0.0))
    np.testing.assert_array_equal(fast.true_torque, logged.servo_torque)
    np.testing.assert_array_equal(fast.theta, logged.servo_counts / RESOLUTION)
    averaged = relog(logged, Logger(average_torque=True, seed=3))
    n = len(averaged.time)
    np.testing.assert_allclose(averaged.true_torque, logged.servo_torque[: 4 * n].reshape(n, 4).mean(axis=1))
    np.testing.assert_array_equal(averaged.theta, logged.theta)
    # the same seed draws the same normal deviates, scaled to each record's RMS torque
    np.testing.assert_allclose(
        (averaged.torque - averaged.true_torque) / averaged.torque_noise_std,
        (logged.torque - logged.true_torque) / logged.torque_noise_std,
        rtol=1e-9,
    )


def test_the_default_plant_has_the_papers_figure_4_friction(logged):
    # paper, section 3: 0.56 lb.in forward, 0.76 backward -> (0.76 - 0.56) / (0.76 + 0.56) = 0.15
    np.testing.assert_allclose(
        FIGURE_4_FRICTION["friction_asymmetry"], (0.76 - 0.56) / (0.76 + 0.56), atol=0.002
    )
    # paper, section 4: 0.855 lb.in at 12.2 in, backward, against the backward mean 0.76: +12 %
    np.testing.assert_allclose(FIGURE_4_FRICTION["friction_ripple"], 0.855 / 0.76 - 1, atol=0.006)
    for name, value in FIGURE_4_FRICTION.items():
        assert logged.plant[name] == value
    # the default moves: both directions, within the 17.5 in of the track, and the paper's slow
    # 5000 count/s move (section 3) for the direct measurement
    positions = np.cumsum([m.distance for m in DEFAULT_MOVES])
    assert positions.min() >= -1e-12 and positions.max() <= 17.5 * INCH + 1e-12
    assert {math.copysign(1, m.distance) for m in DEFAULT_MOVES} == {1.0, -1.0}
    np.testing.assert_allclose(SLOW_SPEED / (0.57755e-3 * INCH), 5000.0, rtol=1e-12)
    assert sum(1 for m in DEFAULT_MOVES if m.max_velocity == SLOW_SPEED) == 2


@pytest.mark.parametrize(
    ("moves", "message"),
    [
        ((), "record: no moves given; at least one move is needed"),
        ((Move(math.nan, 0.3),), "record: move 1 distance = nan is not a finite number"),
        ((Move(0.1, 0.3), Move(0.1, 0.0)), "record: move 2 max_velocity = 0.0 must be > 0.0"),
        ((Move(0.1, -0.3),), "record: move 1 max_velocity = -0.3 must be > 0.0"),
        ((Move(0.1, 0.3, -1.0),), "record: move 1 dwell = -1.0 must be >= 0.0"),
    ],
)
def test_refused_moves(moves, message):
    with pytest.raises(ScenarioError) as error:
        check_moves(moves)
    assert str(error.value) == message


@pytest.mark.parametrize(
    ("logger", "message"),
    [
        (Logger(log_interval=0.0025), "record: log_interval = 0.0025 s must be a whole multiple of the "
                                      "controller's sample time 0.001 s (the logger takes one controller "
                                      "sample in n)"),
        (Logger(log_interval=0.0005), "record: log_interval = 0.0005 s must be a whole multiple"),
        (Logger(torque_noise=-0.01), "record: torque_noise = -0.01 must be >= 0 (a fraction)"),
        (Logger(torque_gain=0.0), "record: torque_gain = 0.0 must be > 0"),
        (Logger(torque_noise=math.inf), "record: torque_noise = inf is not a finite number"),
        (Logger(average_torque="yes"), "record: average_torque = 'yes' must be True or False"),
    ],
)  # fmt: skip
def test_refused_logger_settings(logger, message):
    with pytest.raises(ScenarioError) as error:
        check_logger(logger)
    assert message in str(error.value)


def test_parse_move():
    assert parse_move("0.3:0.5") == Move(0.3, 0.5, 0.5)
    assert parse_move("-0.1:0.25:1.0") == Move(-0.1, 0.25, 1.0)
    for text, message in (
        ("0.3", "expected DISTANCE:MAX_VELOCITY[:DWELL]"),
        ("a:b", "the fields must be numbers"),
    ):
        with pytest.raises(ScenarioError, match=re.escape(message)):
            parse_move(text)


def run(argv):
    """robotrack's record and identify sub-commands, through orchestrator.cli.main."""
    from orchestrator.cli import main

    return main(argv)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--move", "0.3"], "--move '0.3': expected DISTANCE:MAX_VELOCITY[:DWELL] in m, m/s, s"),
        (["--log-rate", "300"], "record: log_interval = 0.0033333333333333335 s must be a whole multiple"),
        (["--log-rate", "0"], "--log-rate 0.0: must be a positive number of samples per second [Hz]"),
        (
            ["--set", "plant.damping"],
            "--set 'plant.damping': expected plant.PARAM=VALUE or servo.PARAM=VALUE",
        ),
        (["--set", "trajectory.distance=1"], "--set 'trajectory.distance=1': expected plant.PARAM=VALUE"),
        (
            ["--set", "plant.dampng=1e-3"],
            "component plant: parameter dampng is not a parameter of TrackPlant",
        ),
    ],
)
def test_bad_record_options_are_refused_and_nothing_is_written(build_dir, tmp_path, capsys, argv, message):
    out = tmp_path / "log.csv"
    assert run(["record", "--out", str(out), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_record_command_writes_a_log_that_identify_reads(build_dir, tmp_path, capsys):
    si, paper = tmp_path / "si.csv", tmp_path / "paper.csv"
    moves = ["--move", "0.1:0.3:0.2", "--move=-0.1:0.3:0.2"]
    assert run(["record", "--out", str(si), *moves, "--set", "plant.damping=1e-3"]) == 0
    out = capsys.readouterr().out
    assert "robotrack record: 2 moves (1 forward, 1 backward, 3.94 in at 11.8 in/s)" in out
    assert "a2 = 1.00000e-03 N.m.s/rad (0.008851 lb.in.s/rad)" in out
    assert "asymmetry 0.15, ripple 12 % over 5 in" in out
    assert (
        run(["record", "--out", str(paper), *moves, "--set", "plant.damping=1e-3", "--torque-unit", "lb.in"])
        == 0
    )
    assert "torque [lb.in]" in capsys.readouterr().out
    lines = si.read_text().splitlines()
    columns = next(line for line in lines if not line.startswith("#"))  # after the servo's header lines
    assert columns == '"time","torque","theta","command"', lines[:14]
    assert "# servo.kd = 0.96" in lines and "# servo.gain_convention = galil" in lines, lines[:14]
    a, b = read_log(si), read_log(paper, torque_unit="lb.in")
    np.testing.assert_allclose(b.torque, a.torque, rtol=1e-14)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.command, b.command)
    assert not list(tmp_path.glob("*.part"))


def test_a_sequence_runs_as_one_co_simulation_and_a_longer_one_in_runs_of_max_moves(build_dir):
    from fmus.trajectory_generator import MAX_MOVES

    # (that the servo runs on from move to move within a run: tests/test_identify.py, the
    # bootstrap's replica against the recorder bit for bit)
    moves = tuple(Move((-1) ** i * 0.02, 0.1, 0.05) for i in range(MAX_MOVES + 2))
    logged = record(moves, Logger(log_interval=1e-3, torque_noise=0.0), build_dir=build_dir)
    assert len(logged.move_starts) == len(moves)
    np.testing.assert_array_equal(np.diff(logged.move_starts) > 0, True, err_msg="moves in order")
    travel = 0.57755e-3 * INCH
    position = logged.servo_theta * RESOLUTION * travel
    ends = [*logged.move_starts[1:], len(position) - 1]
    targets = np.cumsum([m.distance for m in moves])
    np.testing.assert_allclose(position[ends], targets, atol=5 * travel)
    # within a run the reference goes on from one move's target into the next move's S-curve
    # without a step; the 17th move begins a new run of the generator, from rest on its target
    reference = logged.servo_command
    steps = np.abs(np.diff(reference)) * travel
    assert np.max(steps) < 0.1 * 1e-3 + 1e-12, "the command moves at most 0.1 m/s x 1 ms a sample"
