"""System identification (orchestrator.identification): EI, the estimator, the log checks, the command.

Two tiers. In-process: the error index on hand-computed cases, the model against
``step_rigid_track`` sample for sample, exact recovery from logs that the model itself made, the
noise model's response and variances against known ones, the refused logs and options. Through
the FMUs (``build_dir``): the reconstruction of the servo's torque between log samples against
the servo's own samples, recovery from synthetic closed-loop logs of
``orchestrator.identification.record`` with realistic noise on four tracks, the coverage of the
standard errors over seeds, and what friction
ignored, a torque gain error or wrong servo gains do.

Tolerances of the recovery tests come from the reported standard error, which the coverage test
(marked slow, about 80 s) checks over 24 seeds: a single log must be within 3 standard errors of
the truth (a calibrated standard error fails that once in 370), and over the seeds the standard
scores must have an RMS near 1 with no more estimates outside 1.96 standard errors than a binomial
count allows. docs/identification.md has the Monte-Carlo table these numbers come from.
"""

import json
import math
import re
import time
from dataclasses import replace

import numpy as np
import pytest

from fmus.track_plant import step_rigid_track
from orchestrator.errors import LogError
from orchestrator.identification import logs, model, reconstruct, uncertainty
from orchestrator.identification.estimate import identify
from orchestrator.identification.logs import DIRECT_MEASUREMENT, Log, check_log, read_log
from orchestrator.identification.model import (
    direct_damping,
    error_index,
    model_speed,
    simulate_log,
    speed_error_index,
)
from orchestrator.identification.record import TRACKS
from orchestrator.system.track import LB_IN

PAPER = {"inertia": 0.028 * LB_IN, "damping": 0.0057 * LB_IN, "friction": 0.66 * LB_IN}
#: the open-loop logs below are made by the model itself, not by a servo: nothing to reconstruct
OE = {"method": "output-error"}
#: the paper's identified track, and three others: a heavier payload with more damping, a lighter
#: and slicker one, and a strongly damped one with little friction (lb.in units)
SETS = {
    "paper": (0.028, 0.0057, 0.66),
    "heavy": (0.042, 0.012, 0.9),
    "light": (0.020, 0.002, 0.4),
    "damped": (0.028, 0.03, 0.3),
}


def _si(a1, a2, mf):
    return {"inertia": a1 * LB_IN, "damping": a2 * LB_IN, "friction": mf * LB_IN}


def _relative_errors(fit, truth):
    return {name: fit.parameters[name] / truth[name] - 1.0 for name in ("inertia", "damping", "friction")}


# --- the error index --------------------------------------------------------------------------


def test_error_index_on_hand_computed_cases():
    # (3, 4) has norm 5; an error of (0, 0.5) has norm 0.5: EI = 0.1
    np.testing.assert_allclose(error_index([3.0, 4.0 + 0.5], [3.0, 4.0]), 0.1, rtol=1e-15)
    # (1, -2, 2) has norm 3; the error (0, 0, 2) has norm 2: EI = 2/3
    np.testing.assert_allclose(error_index([1.0, -2.0, 4.0], [1.0, -2.0, 2.0]), 2.0 / 3.0, rtol=1e-15)
    # the paper's two anchors: identical outputs give 0; an error of the actual output's size at
    # every point (model = 0, or model = 2 x actual) gives 1
    actual = np.array([0.5, -1.5, 2.0, 7.0])
    assert error_index(actual, actual) == 0.0
    np.testing.assert_allclose(error_index(np.zeros(4), actual), 1.0, rtol=1e-15)
    np.testing.assert_allclose(error_index(2.0 * actual, actual), 1.0, rtol=1e-15)


@pytest.mark.parametrize(
    ("model", "actual", "message"),
    [
        ([1.0, 2.0], [1.0, 2.0, 3.0], "model and actual differ in shape, (2,) vs (3,)"),
        ([1.0, 2.0], [0.0, 0.0], "the actual output is zero everywhere: EI is not defined"),
    ],
)
def test_error_index_refuses_what_it_cannot_compute(model, actual, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        error_index(model, actual)


# --- the model is step_rigid_track with the torque held between log samples -------------------


def _open_loop_log(parameters, asymmetry=0.0, interval=0.004, seed=0):
    """A log made by the model itself: torque pulses forward and backward, rests, exact angles.

    Each move: an accelerating pulse, a stretch at a torque a little above friction (where the
    damping shows), a braking pulse, then zero torque until the track has stopped.
    """
    rng = np.random.default_rng(seed)
    torque = [0.0] * 10
    for direction, push, hold in ((1, 0.5, 0.30), (-1, 0.6, 0.20), (1, 0.3, 0.50), (-1, 0.45, 0.35)):
        n_push, n_hold = round(0.08 / interval), round(hold / interval)
        friction = parameters["friction"] * (1 - direction * asymmetry)
        torque += [direction * push * (1 + 0.1 * rng.standard_normal())] * n_push
        torque += [direction * (friction + 0.03)] * n_hold
        torque += [-direction * 0.4] * round(0.05 / interval)
        torque += [0.0] * round(0.6 / interval)
    time = np.arange(len(torque)) * interval
    theta, omega, thetas = 0.0, 0.0, [0.0]
    for k in range(len(torque) - 1):
        theta, omega = step_rigid_track(
            theta,
            omega,
            torque[k],
            interval,
            parameters["inertia"],
            parameters["damping"],
            parameters["friction"],
            parameters["friction"],
            asymmetry,
        )
        thetas.append(theta)
    return Log("open-loop", time, np.array(torque), np.array(thetas))


def test_simulated_output_is_step_rigid_track_with_the_log_torque_held():
    log = _open_loop_log(PAPER)
    irregular = Log("irregular", log.time + 0.001 * np.sin(np.arange(len(log.time))), log.torque, log.theta)
    for case in (log, irregular):
        theta, omega, expected = float(case.theta[0]), 0.0, [float(case.theta[0])]
        for k in range(len(case.time) - 1):
            h = case.time[k + 1] - case.time[k]
            theta, omega = step_rigid_track(
                theta, omega, case.torque[k], h, *PAPER.values(), PAPER["friction"]
            )
            expected.append(theta)
        np.testing.assert_array_equal(simulate_log(case, PAPER), expected, err_msg=case.name)
    assert speed_error_index(log, PAPER) < 1e-12  # the log was made by the model (times differ by rounding)


@pytest.mark.parametrize("friction", ["coulomb", "directional"])
def test_a_log_made_by_the_model_is_recovered_exactly_from_the_direct_measurement(friction):
    asymmetry = 0.15 if friction == "directional" else 0.0
    truth = _si(0.028, 0.0057, 0.66) | ({"asymmetry": asymmetry} if asymmetry else {})
    log = _open_loop_log(truth, asymmetry)
    fit = identify([log], friction=friction, **OE)
    for name, value in truth.items():
        # exact data, exact model: only the optimiser's tolerance is left
        np.testing.assert_allclose(fit.parameters[name], value, rtol=1e-5, err_msg=name)
    assert fit.ei["open-loop"] < 1e-6
    assert fit.free == tuple(truth)
    assert fit.initial["damping"] == DIRECT_MEASUREMENT["damping"]


def test_held_parameters_are_held_and_friction_ignored_costs_fit():
    log = _open_loop_log(PAPER)
    held = identify([log], fixed={"friction": 0.0}, jackknife=False, **OE)
    assert held.parameters["friction"] == 0.0 and held.free == ("inertia", "damping")
    # without friction the model cannot stop where the track stops: the best fit's error index
    # grows from 0 to (measured) 0.15 on this log
    assert held.ei["open-loop"] > 0.1, held.ei


def test_the_estimate_does_not_depend_on_the_encoder_zero():
    log = _open_loop_log(PAPER)
    shifted = Log("shifted", log.time, log.torque, log.theta + 1000.0)
    a, b = identify([log], jackknife=False, **OE), identify([shifted], jackknife=False, **OE)
    for name in PAPER:
        np.testing.assert_allclose(a.parameters[name], b.parameters[name], rtol=1e-6, err_msg=name)
    np.testing.assert_allclose(a.ei["open-loop"], b.ei["shifted"], atol=1e-9)
    # the angle's EI is another matter: it depends on where zero is
    assert model.angle_error_index(shifted, PAPER) < 1e-12


# --- the paper's direct measurement -----------------------------------------------------------


def test_direct_measurement_reproduces_the_paper():
    speed = 5000.0 / 636.62  # the paper's slow move, 5000 count/s, in rad/s
    # paper, section 3: M_m = 0.901 lb.in, m_f = 0.66 -> a2 = 0.032. 0.241 / 7.854 = 0.0307: the
    # paper's speed was "approximately" 5000 count/s (0.241 / 0.032 = 7.53 rad/s = 4794 count/s)
    np.testing.assert_allclose(direct_damping(0.901, speed, 0.66), 0.032, rtol=0.05)
    # paper, section 4: static friction 0.855 lb.in (12.2 in, backward) gives a2 ~ 0.0058
    np.testing.assert_allclose(direct_damping(0.901, speed, 0.855), 0.0058, rtol=0.02)
    # a2 moves by -1/speed per unit of m_f: 0.195 lb.in moves it by 0.0248 lb.in.s/rad
    np.testing.assert_allclose(
        direct_damping(0.901, speed, 0.66) - direct_damping(0.901, speed, 0.855), 0.195 / speed, rtol=1e-12
    )
    # a backward move: torque and speed negative, the same formula on magnitudes
    assert direct_damping(-0.901, -speed, 0.66) == direct_damping(0.901, speed, 0.66)


# --- refused logs -----------------------------------------------------------------------------


def _write(path, rows, header=("time", "torque", "theta")):
    lines = [",".join(f'"{h}"' for h in header)] + [",".join(str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _good_rows(n=400):
    log = _open_loop_log(PAPER)
    return [
        [float(t), float(m), float(x)]
        for t, m, x in zip(log.time[:n], log.torque[:n], log.theta[:n], strict=True)
    ]


def _refused(tmp_path, rows, **options):
    path = _write(tmp_path / "bad.csv", rows)
    with pytest.raises(LogError) as error:
        read_log(path, **options)
    return str(error.value)


def test_a_good_log_reads_back_in_si_and_in_the_papers_units(tmp_path):
    rows = _good_rows()
    si = read_log(_write(tmp_path / "si.csv", rows))
    paper = [[t, m / LB_IN, x * 636.62] for t, m, x in rows]
    converted = read_log(
        _write(tmp_path / "paper.csv", paper, header=("t", "Mm", "counts")),
        time_column="t",
        torque_column="Mm",
        theta_column="counts",
        torque_unit="lb.in",
        angle_unit="count",
    )
    np.testing.assert_allclose(converted.torque, si.torque, rtol=1e-14)
    np.testing.assert_allclose(converted.theta, si.theta, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(converted.time, si.time)


def test_refused_too_short(tmp_path):
    message = _refused(tmp_path, _good_rows(60))
    assert message == (
        f"log {tmp_path / 'bad.csv'} is too short: 60 samples; at least 100 are needed (0.4 s at 250 Hz), "
        "with moves in it"
    )


def test_refused_no_motion(tmp_path):
    rows = [[k * 0.004, 0.01 * math.sin(k), 0.25] for k in range(500)]
    message = _refused(tmp_path, rows)
    assert "has no motion to identify from: 0 interval(s) with the track moving (theta spans 0 rad" in message
    assert "at least 25 are needed, from moves forward and backward" in message


def test_refused_time_not_increasing(tmp_path):
    rows = _good_rows()
    rows[5][0], rows[6][0] = rows[6][0], rows[5][0]
    message = _refused(tmp_path, rows)
    assert message.endswith(
        "line 8: time 0.02 s does not increase after 0.024 s (line 7); the samples must be in time order, "
        "without repeats"
    ), message


def test_refused_gap(tmp_path):
    rows = _good_rows()
    del rows[200:210]
    message = _refused(tmp_path, rows)
    assert (
        ", lines 201-202: a gap of 0.044 s between samples at t = 0.796 and 0.84 s, where the log's "
        in message
    )
    assert "interval is 0.004 s (allowed: up to 1.5 times that; 1 gap(s)); " in message
    assert message.endswith("the model would hold the torque over the gap: split the log there")


@pytest.mark.parametrize(("column", "value"), [(1, "nan"), (2, "inf"), (0, "NaN")])
def test_refused_not_finite(tmp_path, column, value):
    rows = _good_rows()
    rows[9][column] = value
    name = ("time", "torque", "theta")[column]
    message = _refused(tmp_path, rows)
    assert (
        f"line 11, column '{name}': " in message and " is not a finite number (1 such value(s)); " in message
    )


@pytest.mark.parametrize(
    ("edit", "options", "expected"),
    [
        ("missing", {}, "has no column 'torque' (the torque); its columns are 'time', 'tau', 'theta'; "
                        "name the column with --torque-column"),
        ("text", {}, "line 4, column 'theta': 'abc' is not a number"),
        ("none", {"torque_unit": "kN.m"}, "torque unit 'kN.m' is not known; allowed: 'N.m', 'lb.in'"),
        ("none", {"angle_unit": "deg"}, "angle unit 'deg' is not known; allowed: 'rad', 'count'"),
        ("none", {"counts_per_rad": 0.0}, "counts per rad = 0.0 must be a finite number > 0"),
    ],
)  # fmt: skip
def test_refused_columns_cells_and_units(tmp_path, edit, options, expected):
    rows = _good_rows()
    header = ("time", "tau", "theta") if edit == "missing" else ("time", "torque", "theta")
    if edit == "text":
        rows[2][2] = "abc"
    path = _write(tmp_path / "bad.csv", rows, header)
    with pytest.raises(LogError) as error:
        read_log(path, **options)
    assert expected in str(error.value)


def test_refused_missing_and_empty_files(tmp_path):
    with pytest.raises(LogError, match="does not exist"):
        read_log(tmp_path / "nothing.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(LogError, match="is empty; expected a header line naming the columns"):
        read_log(tmp_path / "empty.csv")


def test_check_log_accepts_irregular_sampling_below_the_gap_limit():
    log = _open_loop_log(PAPER)
    jitter = Log("jitter", log.time + 0.0015 * (np.arange(len(log.time)) % 2), log.torque, log.theta)
    assert check_log(jitter) is jitter


@pytest.mark.parametrize(
    ("initial", "fixed", "message"),
    [
        ({"inertia": -1.0}, {}, "initial value: a1 = -1.0 must be > 0"),
        ({"damping": math.nan}, {}, "initial value: a2 = nan is not a finite number"),
        ({}, {"friction": -0.1}, "fixed value: m_f = -0.1 must be >= 0"),
        ({}, {"spring": 1.0}, "fixed value: 'spring' is not a parameter; known: a1 (inertia)"),
        (
            {},
            {"inertia": 1e-3, "damping": 1e-4, "friction": 0.1},
            "every parameter is fixed: nothing to identify",
        ),
    ],
)
def test_refused_start_and_held_values(initial, fixed, message):
    with pytest.raises(LogError) as error:
        identify([_open_loop_log(PAPER)], initial=initial, fixed=fixed, **OE)
    assert message in str(error.value)


# --- the command line, in-process -------------------------------------------------------------


def run(argv):
    """robotrack's sub-commands, through the real command line (orchestrator.cli.main)."""
    from orchestrator.cli import main

    return main(argv)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--initial", "a1=0.03,b=2"],
            "--initial 'b=2': expected NAME=VALUE with NAME one of a1, a2, m_f, asym",
        ),
        (["--initial", "a1=x"], "--initial 'a1=x': 'x' is not a number"),
        (["--fix", "m_f=-1"], "--fix: m_f = -1.0 must be >= 0"),
        (["--plot", "fit.jpg"], "--plot fit.jpg: the figure's suffix must be one of .png, .pdf, .svg"),
        (["--validate", "missing.csv"], "log missing.csv does not exist"),
    ],
)
def test_bad_options_are_refused_before_any_work(tmp_path, monkeypatch, capsys, extra, message):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "log.csv", _good_rows(1000))
    plot = [] if "--plot" in extra else ["--plot", "fit.png"]
    assert run(["identify", "log.csv", "--method", "output-error", *extra, *plot]) == 2
    err = capsys.readouterr().err
    assert err.startswith("robotrack identify: error: ") and message in err, err
    assert not list(tmp_path.glob("fit.*")), "nothing may be written for refused input"


def test_the_default_method_refuses_a_decimated_log_without_the_command(tmp_path, capsys):
    path = _write(tmp_path / "log.csv", _good_rows(1000))
    assert run(["identify", str(path)]) == 2
    err = capsys.readouterr().err
    assert (
        f"log {path} has no commanded angle (column 'command', or --command-column): the reconstructed "
        in err
    )
    assert "use --method output-error (biased on such a log: docs/identification.md)" in err


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["kq=1"], "--servo 'kq=1': expected NAME=VALUE with NAME one of kp, kd, ki, gain_convention, "),
        (["kd=fast"], "--servo 'kd=fast': 'fast' is not a number"),
        (["dac_bits=16.5"], "--servo 'dac_bits=16.5': '16.5' is not a whole number"),
        (["gain_convention=pid"], "servo gain_convention = 'pid' is not known; allowed: 'galil', 'textbook'"),
        (["sample_time=0"], "servo sample_time = 0.0 must be > 0"),
        (["kd=-1"], "servo kd = -1.0 must be >= 0"),
        (["ki=nan"], "servo ki = nan is not a finite number"),
    ],
)
def test_refused_servo_settings(tmp_path, capsys, items, message):
    path = _write(tmp_path / "log.csv", _good_rows(1000))
    assert run(["identify", str(path), *(f"--servo={item}" for item in items)]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"method": "pem"}, "method 'pem' is not known; allowed: reconstructed, output-error"),
        ({"logged_torque": "peak"}, "logged torque 'peak' is not known; allowed: sample, mean"),
        ({"replicas": -1}, "replicas = -1: expected a whole number >= 0 (0: no bootstrap)"),
        ({"replicas": 2.5}, "replicas = 2.5: expected a whole number >= 0 (0: no bootstrap)"),
        ({"replicas": True}, "replicas = True: expected a whole number >= 0 (0: no bootstrap)"),
        ({"replicas": 1}, "replicas = 1: the bootstrap needs at least 2 replicas for a spread (0: no "),
        ({"seed": -3}, "seed = -3: the bootstrap's seed is a whole number >= 0"),
        (
            {"replicas": 4, "method": "output-error"},
            "replicas = 4: the bootstrap replays the closed loop under the servo's law, which method "
            "'output-error' does not use; use the reconstructed method, or replicas = 0",
        ),
    ],
)
def test_refused_methods(options, message):
    with pytest.raises(LogError, match=re.escape(message)):
        identify([_open_loop_log(PAPER)], **options)


def test_the_reconstruction_refuses_a_log_off_the_servo_grid_or_not_in_counts():
    log = _open_loop_log(PAPER)
    counts = np.round(log.theta * 636.62) / 636.62
    with_command = Log("grid", log.time, log.torque, counts, counts)
    jittered = replace(with_command, time=log.time + 1e-4 * (np.arange(len(log.time)) == 5))
    with pytest.raises(LogError) as error:
        reconstruct.reconstruct_torque(jittered)
    assert "line 7: the interval 0.0041 s is not 4 servo samples of 0.001 s (--servo sample_time)" in str(
        error.value
    )
    with pytest.raises(LogError) as error:
        reconstruct.reconstruct_torque(replace(with_command, theta=log.theta))
    assert "rad is " in str(error.value) and "count/rad (tolerance 1e-06 count): not a whole count" in str(
        error.value
    )
    # an angle written with 8 decimals: 6509.0000030 counts, which looks whole at 4 decimals
    theta = counts.copy()
    theta[20] = 10.22430964
    with pytest.raises(LogError) as error:
        reconstruct.reconstruct_torque(replace(with_command, theta=theta))
    assert str(error.value) == (
        "log grid, line 22: the angle 10.22430964 rad is 3.02e-06 count above the whole count 6509 at "
        "636.62 count/rad (tolerance 1e-06 count): not a whole count; the reconstructed method needs the "
        "encoder's counts (--counts-per-rad)"
    )
    theta[20] = 0.0010914217959607907  # 0.6948 counts
    with pytest.raises(LogError, match=r"is 0.305 count below the whole count 1 at 636.62 count/rad"):
        reconstruct.reconstruct_torque(replace(with_command, theta=theta))


def test_a_refused_log_is_a_clear_error_and_exit_code_2(tmp_path, capsys):
    path = _write(tmp_path / "short.csv", _good_rows(30))
    assert run(["identify", str(path)]) == 2
    assert "is too short: 30 samples; at least 100 are needed" in capsys.readouterr().err


def test_the_papers_units_on_the_command_line(tmp_path, capsys):
    rows = [[t, m / LB_IN, x] for t, m, x in _good_rows(1600)]
    path = _write(tmp_path / "paper.csv", rows)
    assert run(["identify", str(path), "--torque-unit", "lb.in", "--initial", "a1=0.0291,a2=0.02,m_f=0.6",
                "--json", "--no-jackknife", "--method", "output-error"]) == 0  # fmt: skip
    data = json.loads(capsys.readouterr().out)
    assert data["estimate"]["a1"]["initial"] == pytest.approx(0.0291 * LB_IN, rel=1e-12)
    for symbol, name in (("a1", "inertia"), ("a2", "damping"), ("m_f", "friction")):
        np.testing.assert_allclose(data["estimate"][symbol]["value"], PAPER[name], rtol=1e-4, err_msg=symbol)
        np.testing.assert_allclose(data["estimate"][symbol]["paper_value"], PAPER[name] / LB_IN, rtol=1e-4)


# --- synthetic closed-loop logs through the FMUs ----------------------------------------------


def _recording(build_dir, a1, a2, mf, uniform=True, **logger):
    from orchestrator.identification.record import DEFAULT_MOVES, Logger, record, uniform_plant

    plant = uniform_plant(a1, a2, mf)
    if not uniform:
        plant = {k: v for k, v in plant.items() if k not in ("friction_asymmetry", "friction_ripple")}
    return record(DEFAULT_MOVES, Logger(**logger), plant=plant, build_dir=build_dir)


def _log(recording, name="synthetic", torque=None):
    torque = recording.torque if torque is None else torque
    return Log(name, recording.time, torque, recording.theta, recording.command)


@pytest.fixture(scope="module")
def issue_track(build_dir):
    """Issue 13's track (light damping, high friction), the paper's logger: 250 Hz, one sample in four."""
    return _recording(build_dir, *TRACKS["light damping, high friction"], seed=1)


def test_the_servo_law_as_servo_sample_applies_it():
    # SPEC section 3, "galil": 4 KP, 4 KD / T, KI / 2 per count; "textbook": KP, KD / T, KI T
    np.testing.assert_allclose(reconstruct.ServoLaw().gains(), (1280.0, 3840.0, 0.75), rtol=1e-9)
    np.testing.assert_allclose(
        reconstruct.ServoLaw(gain_convention="textbook").gains(), (320.0, 960.0, 1.5e-3), rtol=1e-9
    )
    # the paper's chain: 0.0003 V x 10/7 A/V x 16.8/16 lb.in/A per DAC count
    np.testing.assert_allclose(
        reconstruct.ServoLaw().torque_per_count, 0.0003 * 10 / 7 * 1.05 * LB_IN, rtol=1e-15
    )


def test_with_every_count_known_the_reconstruction_is_the_servos_torque(issue_track):
    from orchestrator.identification.record import Logger, relog

    # at 500 Hz the logger skips one servo sample in two, and the encoder count of the skipped one
    # is recovered from the next logged torque: nothing is interpolated but the command
    log = _log(relog(issue_track, Logger(log_interval=0.002, torque_noise=0.0)))
    rebuilt = reconstruct.reconstruct_torque(log)
    servo = issue_track.servo_torque[: 2 * (len(log.time) - 1)].reshape(-1, 2)
    error = np.abs(rebuilt.samples - servo) / reconstruct.ServoLaw().torque_per_count  # DAC counts
    assert np.all(error[:, 0] < 1e-9)  # the logged samples are kept
    # the skipped samples: the servo's DAC count, or one off where the command's spline through the
    # logged samples (off by 1.6e-4 count RMS; 4 KP + 4 KD / T = 5120 DAC counts per count) rounds
    # the other way, up to 12 off where the command's jerk switches (0.003 count) (measured: 73 %
    # exact, 97.9 % within one count, all within 12; 99.9 % within 20 when the recorder restarted
    # the servo at each move, which broke the law at a few samples)
    skipped = error[:, 1]
    assert np.mean(skipped < 1.5) > 0.97 and np.mean(skipped < 20.5) > 0.998, np.flatnonzero(skipped > 20)


def test_on_the_papers_logger_the_reconstruction_removes_the_aliased_jitter(issue_track):
    log = _log(issue_track)
    rebuilt = reconstruct.reconstruct_torque(log)
    assert rebuilt.decimation == 4
    n = len(log.time)
    steps = issue_track.servo_counts[4::4][: n - 1] - issue_track.servo_counts[3::4][: n - 1]
    # the encoder's last step before each log instant, recovered from the logged torque
    assert np.mean(rebuilt.steps[1:] == steps) > 0.995, np.flatnonzero(rebuilt.steps[1:] != steps)
    mean = issue_track.servo_torque[: 4 * (n - 1)].reshape(-1, 4).mean(axis=1)
    raw = np.sqrt(np.mean((log.torque[:-1] - mean) ** 2)) / LB_IN
    rebuilt_error = np.sqrt(np.mean((rebuilt.torque[:-1] - mean) ** 2)) / LB_IN
    noise = issue_track.torque_noise_std / LB_IN
    # measured: the logged sample is 0.8 lb.in RMS off its interval's mean torque (more than the
    # friction); rebuilt, what is left is the torque noise (0.1 lb.in here) and the two skipped
    # encoder counts of each interval, P / 4 x 0.3 count each, 0.07 lb.in
    assert raw > 0.6 and rebuilt_error < 1.5 * math.hypot(noise, 0.08), (raw, rebuilt_error, noise)
    assert rebuilt.inconsistent < 0.01  # the noise alone: measured 0.1 to 0.3 %
    print(f"interval torque error: logged sample {raw:.3f} lb.in RMS, reconstructed {rebuilt_error:.3f}")


def test_at_the_servo_rate_and_for_an_averaging_logger_nothing_is_reconstructed(issue_track):
    from orchestrator.identification.record import Logger, relog

    fast = _log(relog(issue_track, Logger(log_interval=1e-3, seed=2)))
    a = identify([fast], jackknife=False)
    b = identify([fast], jackknife=False, method="output-error")
    assert a.reconstructions[0].decimation == 1 and a.parameters == b.parameters
    averaged = _log(relog(issue_track, Logger(average_torque=True, seed=2)))
    a = identify([averaged], jackknife=False, logged_torque="mean")
    b = identify([averaged], jackknife=False, method="output-error")
    np.testing.assert_array_equal(a.inputs[0].torque, averaged.torque)
    assert a.parameters == b.parameters


@pytest.mark.parametrize(
    ("servo", "gain"),
    [
        (reconstruct.ServoLaw(kd=1.92), 1.0),  # the retuned gains, where the log was made with the original
        (reconstruct.ServoLaw(gain_convention="textbook"), 1.0),
        (reconstruct.ServoLaw(), 1.1),  # a torque logged 10 % high
    ],
)
def test_a_torque_that_does_not_follow_the_given_law_is_refused(issue_track, servo, gain):
    log = _log(issue_track, torque=gain * issue_track.torque)
    with pytest.raises(LogError) as error:
        identify([log], servo=servo)
    message = str(error.value)
    # measured: 33 %, 47 % and 8 % of the moving samples, against 0.1 % with the right law
    assert message.startswith("log synthetic: the logged torque does not follow the servo's law at "), message
    assert (
        "(allowed: up to 5 %)" in message and "a Galil KD register value KD_reg is kd = KD_reg * T" in message
    )
    assert reconstruct.reconstruct_torque(_log(issue_track)).inconsistent < 0.01


def test_a_replica_at_the_truth_is_the_fmus_closed_loop_bit_for_bit(build_dir):
    from orchestrator.identification.bootstrap import replica
    from orchestrator.identification.record import DEFAULT_MOVES, Logger, record, relog, uniform_plant

    a1, a2, mf = TRACKS["light damping, high friction"]
    # three moves, one co-simulation: the recorder's servo runs on from move to move as the
    # replica's does (a recorder that restarted the servo at each move fails this)
    plant = uniform_plant(a1, a2, mf)
    run_ = record(DEFAULT_MOVES[:3], Logger(torque_noise=0.0, seed=2), plant=plant, build_dir=build_dir)
    log, servo = _log(run_), reconstruct.ServoLaw()
    spline = reconstruct.command_counts(log, servo, 4)
    np.testing.assert_array_equal(spline[1::4], log.command * servo.encoder_resolution)
    # the trajectory FMU's own reference at every servo sample, in the spline's layout
    reference = np.concatenate([spline[:1], run_.servo_command[: len(spline) - 1]])
    rng = np.random.default_rng(0)
    start = {"start_angle": run_.start_angle, "command": reference}
    rebuilt = reconstruct.reconstruct_torque(log)
    copy = replica(log, _si(a1, a2, mf), servo, "sample", 0.0, rng, rebuilt, **start)
    np.testing.assert_array_equal(copy.theta, log.theta)
    np.testing.assert_array_equal(copy.torque, log.torque)
    averaged = _log(relog(run_, Logger(torque_noise=0.0, average_torque=True)))
    copy = replica(averaged, _si(a1, a2, mf), servo, "mean", 0.0, rng, None, **start)
    # (the last sample's mean is over an interval after the log, which no model step uses)
    np.testing.assert_array_equal(copy.torque[:-1], averaged.torque[:-1])
    # what the bootstrap has of a real log is the spline: off the S-curve by 0.002 count RMS, which
    # turns some roundings the other way and so a different realisation of the quantisation
    # (measured: the counts at most one off), the same motion
    copy = replica(log, _si(a1, a2, mf), servo, "sample", 0.0, rng, start_angle=run_.start_angle)
    assert np.max(np.abs(copy.theta - log.theta)) * servo.encoder_resolution < 1.5
    # noise of the given level on the logged torque, and a start angle drawn within the first count
    noisy = [replica(log, _si(a1, a2, mf), servo, "sample", 0.01, rng) for _ in range(3)]
    first = round(log.theta[0] * servo.encoder_resolution)
    assert all(round(copy.theta[0] * servo.encoder_resolution) == first for copy in noisy)
    at_rest = np.concatenate([c.torque[:20] - log.torque[:20] for c in noisy])  # the lead-in: 0 N.m
    deviation = np.std(at_rest)
    assert 0.005 < deviation < 0.02, deviation


def test_the_logged_noise_comes_back_from_the_servo_law_check(issue_track):
    from orchestrator.identification.bootstrap import logged_noise

    rebuilt = reconstruct.reconstruct_torque(_log(issue_track))
    # measured 0.01135 N.m against the 0.01124 that the recorder added (3 % of the RMS torque)
    np.testing.assert_allclose(
        logged_noise(rebuilt, reconstruct.ServoLaw(), math.nan), issue_track.torque_noise_std, rtol=0.1
    )
    # nothing rebuilt, no law to check: the fallback
    assert logged_noise(None, reconstruct.ServoLaw(), 0.5) == 0.5


def test_the_noise_models_response_is_the_models_own():
    # G[k, m]: the interval-k speed change per N.m added over interval m, against the simulation
    log = _open_loop_log(PAPER)
    kernel = uncertainty._kernel(log, PAPER)
    base = model_speed(log, PAPER)
    moving = np.flatnonzero(kernel[4])
    for m in moving[[5, len(moving) // 2, -30]]:
        bumped = log.torque.copy()
        bumped[m] += 1e-6
        column = (model_speed(replace(log, torque=bumped), PAPER) - base) / 1e-6
        unit = np.zeros(len(base))
        unit[m + 3] = 1.0  # G' e_(m+3) is row m + 3 of G
        row = uncertainty._response_transposed(unit, kernel)
        np.testing.assert_allclose(row[m], column[m + 3], rtol=1e-5, err_msg=f"G[{m + 3}, {m}]")
        np.testing.assert_allclose(column[m], kernel[3][m], rtol=1e-5, err_msg=f"G[{m}, {m}]")


def test_the_noise_model_recovers_known_noise_levels():
    # a log made by the model, its torque then disturbed by white noise and its angle quantised:
    # the two variances of the noise model come back from the residual of the fit
    truth = PAPER
    log = _open_loop_log(truth, seed=3)
    quantum = 1 / 636.62
    rng = np.random.default_rng(7)
    noisy = Log("noisy", log.time, log.torque + rng.normal(0.0, 0.01, len(log.time)), log.theta)
    quantised = replace(noisy, theta=np.round(log.theta / quantum) * quantum)
    fit = identify([quantised], jackknife=False, **OE)
    # the model is driven by the noisy torque: the torque error it sees is the added noise
    np.testing.assert_allclose(fit.noise.input_noise, 0.01, rtol=0.25)
    np.testing.assert_allclose(fit.noise.angle_noise, quantum / math.sqrt(12), rtol=0.1)
    white = identify([quantised], jackknife=False, **OE).white_standard_error
    assert fit.standard_error["damping"] > 2 * white["damping"]


@pytest.mark.parametrize("name", TRACKS)
def test_recovery_on_the_papers_logger_within_its_standard_error(build_dir, name):
    a1, a2, mf = TRACKS[name]
    truth = _si(a1, a2, mf)
    fit = identify([_log(_recording(build_dir, a1, a2, mf, seed=104))], jackknife=False)
    for parameter, value in truth.items():
        error, standard = fit.parameters[parameter] - value, fit.standard_error[parameter]
        # seed 104 is outside the Monte-Carlo (seeds 0-23); a 3-standard-error band fails once in
        # 370 if the standard error is right (the coverage test below checks that it is)
        assert abs(error) < 3 * standard, (
            f"{name}: {parameter} off by {error / standard:+.2f} standard errors"
        )
    # and the estimate is informative: docs/identification.md has the standard errors of each track
    relative = {p: fit.standard_error[p] / fit.parameters[p] for p in truth}
    assert relative["inertia"] < 0.01 and relative["damping"] < 0.2, relative


def _standard_scores(build_dir, seeds, method, white=False, uncorrected=None):
    a1, a2, mf = TRACKS["light damping, high friction"]
    truth = _si(a1, a2, mf)
    scores, errors = [], []
    for seed in seeds:
        fit = identify([_log(_recording(build_dir, a1, a2, mf, seed=seed))], jackknife=False, method=method)
        se = fit.white_standard_error if white else fit.standard_error
        scores.append([(fit.parameters[p] - truth[p]) / se[p] for p in truth])
        errors.append([fit.parameters[p] / truth[p] - 1 for p in truth])
        if uncorrected is not None:
            uncorrected.append([fit.bootstrap.uncorrected[p] / truth[p] - 1 for p in truth])
    return np.array(scores), np.array(errors)


@pytest.mark.slow
def test_the_standard_errors_cover_the_truth_over_seeds(build_dir):
    """24 closed-loop logs of issue 13's track, the paper's logger with 3 % torque noise (about 80 s)."""
    seeds = range(24)
    uncorrected = []
    scores, errors = _standard_scores(build_dir, seeds, "reconstructed", uncorrected=uncorrected)
    uncorrected = np.array(uncorrected)
    outside = int(np.sum(np.abs(scores) > 1.96))
    rms = np.sqrt(np.mean(scores**2, axis=0))
    print(f"reconstructed: {outside} of {scores.size} estimates outside 1.96 standard errors; RMS z {rms}")
    print(f"  mean error [%]: {100 * errors.mean(axis=0)}, spread [%]: {100 * errors.std(axis=0, ddof=1)}")
    print(f"  before the bootstrap's correction: mean error [%] {100 * uncorrected.mean(axis=0)}")
    # 95 % confidence: 3.6 of 72 expected outside; 10 or more has a binomial probability of 0.3 %.
    # Measured: 2 (a1's mean error before the bootstrap's correction, -0.08 %, is more than a1's
    # spread from log to log: a remainder of the two encoder counts per interval that no logged
    # value determines, docs/identification.md)
    assert outside <= 9, scores
    # the bootstrap measures that bias at the fit and removes it: a1's mean error -0.082 % ->
    # -0.010 % (24 seeds: the mean's own standard error is 0.013 %)
    assert uncorrected[:, 0].mean() < -0.0005, uncorrected[:, 0]
    assert abs(errors[:, 0].mean()) < 0.0004, errors[:, 0]
    # calibrated: the standard score's RMS over the seeds is 1, within +-3 sampling sigmas (0.14
    # each), for a2 and m_f (measured 0.93, 0.91). a1's standard error is conservative on this
    # logger (measured RMS 0.55: a spread of 0.064 % over the seeds against a standard error of
    # about 0.12 %; the noise model takes the reconstruction's error as white from interval to
    # interval, docs/identification.md): checked to be neither overconfident nor twice too wide
    assert np.all((rms[1:] > 0.55) & (rms[1:] < 1.45)), rms
    assert 0.45 < rms[0] < 1.45, rms
    # issue 13: a1 within 1 %, a2 within 5 % on the mean over the seeds
    assert abs(errors[:, 0].mean()) < 0.01 and abs(errors[:, 1].mean()) < 0.05, errors.mean(axis=0)
    # the check can fail: the textbook standard error, which takes the residual as white, is 5 to
    # 10 times too small here, and the logged-torque fit's errors spread 5 times wider
    white, _ = _standard_scores(build_dir, seeds[:6], "reconstructed", white=True)
    assert np.sqrt(np.mean(white**2)) > 3, white
    _, old = _standard_scores(build_dir, seeds[:6], "output-error")
    assert old[:, 1].std(ddof=1) > 3 * errors[:6, 1].std(ddof=1), (old, errors[:6])


@pytest.fixture(scope="module")
def paper_logger(build_dir):
    """The paper's track and the paper's logger (250 Hz, the torque at the log instant), uniform friction."""
    return _recording(build_dir, *SETS["paper"], seed=1)


@pytest.fixture(scope="module")
def paper_averaged(paper_logger):
    """The same run logged by a 250 Hz logger that averages the torque."""
    from orchestrator.identification.record import Logger, relog

    return relog(paper_logger, Logger(seed=1, average_torque=True))


def test_the_servo_torque_jitters_by_more_than_the_friction(paper_logger):
    # what aliases: the derivative term 4*KD/T turns a one-count change of the following error
    # into 4 * 0.96 / 1e-3 = 3840 DAC counts, 0.195 N.m; while the track moves the DAC torque
    # changes from one servo sample to the next by (measured) 0.17 N.m RMS, 2.3 x m_f
    steps = np.diff(paper_logger.servo_torque)
    moving = np.abs(np.diff(paper_logger.servo_theta)) > 0
    assert np.sqrt(np.mean(steps[moving] ** 2)) > 2 * PAPER["friction"]


def test_friction_ignored_makes_the_ei_grow(paper_logger):
    log = _log(paper_logger)
    with_friction = identify([log], jackknife=False)
    without = identify([log], fixed={"friction": 0.0}, jackknife=False)
    ratio = without.ei["synthetic"] / with_friction.ei["synthetic"]
    # measured: EI 0.049 -> 0.357 (x 7.2): without friction the model cannot stop where the track does
    assert ratio > 5, (with_friction.ei, without.ei)
    print(
        f"friction ignored: EI {with_friction.ei['synthetic']:.4f} -> {without.ei['synthetic']:.4f} "
        f"(x {ratio:.1f})"
    )


def test_a_torque_gain_error_scales_the_estimate_and_shows_only_in_validation(build_dir, paper_logger):
    gain = 1.1
    calibrated = _log(paper_logger)
    miscalibrated = _log(paper_logger, "gain 1.1", torque=gain * paper_logger.torque)
    fit = identify([calibrated], jackknife=False, **OE)
    scaled = identify([miscalibrated], jackknife=False, **OE)
    # eq. (3) is homogeneous in (a1, a2, m_f, M): a gain on the torque scales every estimate by it
    # and leaves the fit as good as it was; no log alone can reveal a torque gain error
    for name in PAPER:
        np.testing.assert_allclose(
            scaled.parameters[name], gain * fit.parameters[name], rtol=1e-3, err_msg=name
        )
    np.testing.assert_allclose(scaled.ei["gain 1.1"], fit.ei["synthetic"], rtol=1e-3)
    # the model identified on calibrated data, driven by the miscalibrated torque, is off: measured
    # EI 0.049 -> 0.157 (x 3.2) on this log; the 10 % gain error makes it overshoot and drift
    validation = speed_error_index(miscalibrated, fit.parameters)
    assert validation > 2 * fit.ei["synthetic"], validation
    print(f"torque gain 1.1: EI {fit.ei['synthetic']:.4f} -> {validation:.4f} in validation")


def test_figure_4_friction_with_the_directional_model(build_dir):
    from orchestrator.system.track import FIGURE_4_FRICTION

    recording = _recording(build_dir, *SETS["paper"], uniform=False, seed=1)
    log = _log(recording)
    coulomb = identify([log])
    directional = identify([log], friction="directional")
    errors = _relative_errors(directional, PAPER)
    # the asymmetry comes back (ripple and aliasing leave some error), and a1 with it
    np.testing.assert_allclose(
        directional.parameters["asymmetry"], FIGURE_4_FRICTION["friction_asymmetry"], atol=0.04
    )
    assert abs(errors["inertia"]) < 0.02 and abs(errors["damping"]) < 0.3, errors
    # one Coulomb friction for both directions is a model error: the EI is (measured) 3x larger
    assert coulomb.ei["synthetic"] > 2 * directional.ei["synthetic"], (coulomb.ei, directional.ei)
    low, high = logs.PAPER_EI_RANGE  # paper, Table II: 0.047 to 0.196; measured 0.10 here
    assert low < coulomb.ei["synthetic"] < high
    # the jackknife over the 8 moves says how much a2 moves between moves; it exceeds the white-
    # residual standard error, which ignores that the residual of a free-run model is correlated
    assert coulomb.jackknife_error["damping"] > coulomb.standard_error["damping"]


def test_direct_measurement_on_a_synthetic_log_depends_on_the_friction_value(paper_logger, paper_averaged):
    # at the paper's 5000 count/s the constant-speed torque gives a2 back at the true m_f
    # (measured +6 % on the averaged log; the servo's ringing is not quite gone); at the paper's
    # 0.855 lb.in it is lower by 0.195 lb.in / 7.854 rad/s = 0.0248 lb.in.s/rad, four times a2
    def slow(recording):
        found = model.cruise_measurements(_log(recording))
        return {c.direction: c for c in found if abs(abs(c.mean_speed) - 7.854) < 0.1}

    averaged = slow(paper_averaged)
    assert set(averaged) == {1, -1}
    for c in averaged.values():
        a2 = c.damping(PAPER["friction"])
        np.testing.assert_allclose(a2, PAPER["damping"], rtol=0.1, err_msg=f"direction {c.direction}")
        np.testing.assert_allclose(
            a2 - c.damping(0.855 * LB_IN), 0.195 * LB_IN / abs(c.mean_speed), rtol=1e-12
        )
    # the paper's logger aliases here too: forward and backward differ by a factor, one way or the
    # other with the realisation of the quantisation (measured 0.0007 forward and 0.0102 backward
    # against 0.0060 averaged; 0.0082 and 0.0023 when the recorder restarted the servo at each
    # move), as the paper's 0.032 forward and 0.019 backward did
    sampled = {d: c.damping(PAPER["friction"]) for d, c in slow(paper_logger).items()}
    assert max(sampled.values()) > 2 * min(sampled.values()), sampled


def test_identification_run_time(paper_logger):
    log = _log(paper_logger)
    started = time.perf_counter()
    fit = identify([log])
    elapsed = time.perf_counter() - started
    # 3468 samples (13.9 s at 250 Hz), 8 moves, with the jackknife: measured 0.7 to 1.4 s here
    assert elapsed < 10.0 and fit.evaluations > 10
    print(f"identification: {elapsed:.2f} s, {fit.evaluations} simulations of {len(log.time)} samples")


def drawn_renderer(figure):
    """The figure drawn as a PNG is (Agg, constrained layout done): its renderer, for extents."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    return canvas.get_renderer()


def test_every_title_of_the_fit_figure_is_drawn_whole_inside_it(paper_logger):
    """Issue 33, item 5: the torque panel's title ran past the figure's edge ("interval mear")."""
    from orchestrator.identification.estimate import fit_figure

    fit = identify([_log(paper_logger)])
    figure = fit_figure(fit, [("identification", log) for log in fit.inputs])
    renderer = drawn_renderer(figure)
    canvas = figure.bbox
    titles = [axis.title for axis in figure.axes] + [figure._suptitle]
    assert [t.get_text().split("\n")[0] for t in titles[1:3]] == [
        "Speed error",
        "Model input: the servo's torque",
    ]
    for title in titles:
        box = title.get_window_extent(renderer)
        assert canvas.x0 <= box.x0 and box.x1 <= canvas.x1 and box.y1 <= canvas.y1, (title.get_text(), box)


def test_record_then_identify_on_the_command_line(build_dir, tmp_path, capsys):
    log, other, figure = tmp_path / "log.csv", tmp_path / "other.csv", tmp_path / "fit.png"
    moves = ["--move", "0.3:0.6", "--move=-0.3:0.6", "--move", "0.1:0.2", "--move=-0.1:0.2"]
    assert run(["record", "--out", str(log), *moves]) == 0
    assert run(["record", "--out", str(other), "--seed", "7", "--move", "0.2:0.4", "--move=-0.2:0.3"]) == 0
    recorded = capsys.readouterr().out
    assert "robotrack record: 4 moves (2 forward, 2 backward" in recorded
    assert f"identify it with: robotrack identify {log} --plot {log.with_suffix('.png')}" in recorded
    assert run(["identify", str(log), "--validate", str(other), "--plot", str(figure),
                "--output-file", str(tmp_path / "fit.csv")]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "robotrack identify: eq. (3) with coulomb friction, output error on the motor speed" in out
    assert f"identification log {log}: " in out and f"validation log {other}: " in out
    assert "error index EI on the motor speed (paper, Table II: 0.047 to 0.196)" in out
    # the paper's logger: the bias the bootstrap measured, removed from what the table shows
    bias = "  the estimator's bias at the fit, by a parametric bootstrap of the closed loop (10 replicas, "
    assert bias in out, out
    for line in (f"{log} (identification; EI of the angle", f"{other} (validation)"):
        assert line in out, out
    assert figure.stat().st_size > 20_000 and not list(tmp_path.glob("*.part"))
    fitted = np.genfromtxt(tmp_path / "fit.csv", delimiter=",", names=True)
    assert set(fitted.dtype.names) >= {"speed", "model_speed", "model_theta"}
    # the CSV holds the model output whose EI the command printed
    printed = _ei_from(out, f"{log} (identification")
    np.testing.assert_allclose(error_index(fitted["model_speed"], fitted["speed"]), printed, atol=5e-5)


def _ei_from(out, suffix):
    line = next(line for line in out.splitlines() if suffix in line)
    return float(line.split()[0])


def test_json_output_and_the_cli_registers_both_commands(build_dir, tmp_path, capsys):
    from orchestrator.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    assert {"identify", "record"} <= set(commands)
    log = tmp_path / "log.csv"
    assert run(["record", "--out", str(log), "--move", "0.2:0.5", "--move=-0.2:0.5"]) == 0
    capsys.readouterr()
    assert run(["identify", str(log), "--json", "--friction", "directional"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["estimate"]) == {"a1", "a2", "m_f", "asym"}
    boot = data["bootstrap"]
    assert boot["replicas"] == 10 and boot["failed"] == 0 and boot["corrected"], boot
    for symbol in ("a1", "a2", "m_f", "asym"):  # the table's estimate is the fit less the bias
        np.testing.assert_allclose(
            data["estimate"][symbol]["value"], boot["uncorrected"][symbol] - boot["bias"][symbol], rtol=1e-12
        )
    assert run(["identify", str(log), "--json", "--replicas", "0", "--no-jackknife"]) == 0
    assert json.loads(capsys.readouterr().out)["bootstrap"] is None
    assert data["paper_ei_range"] == [0.047, 0.196] and 0 < data["ei"][str(log)] < 1
    assert (
        data["estimate"]["a2"]["unit"] == "N.m.s/rad"
        and data["estimate"]["a2"]["paper_unit"] == "lb.in.s/rad"
    )


def test_model_speed_is_the_interval_mean_like_the_measured_one():
    log = _open_loop_log(PAPER)
    np.testing.assert_allclose(model_speed(log, PAPER), np.diff(log.theta) / np.diff(log.time), rtol=1e-9)
