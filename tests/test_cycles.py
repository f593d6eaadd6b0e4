"""A cycle of moves as one co-simulation: exactness against an independent sampled-data loop, the
cycle's description (orchestrator.system.cycles), its metrics and throughput, and ``robotrack run``."""

import math
import warnings
from decimal import ROUND_HALF_UP, Decimal

import numpy as np
import pytest
from reference_cycle import COUNT, CycleCommand

from fmus.track_plant import (
    DEFAULT_DAMPING,
    DEFAULT_FRICTION,
    DEFAULT_INERTIA,
    DEFAULT_LEAD,
    step_rigid_track,
)
from fmus.trajectory_generator import indexed, sampled_taps, shaper_impulses
from orchestrator import Experiment, ScenarioError, load_scenario, simulate
from orchestrator.measure.metrics import cycle_metrics, result_cycle_metrics, throughput_loss
from orchestrator.system.cycles import (
    MEASUREMENT,
    Cycle,
    CycleMove,
    command_schedule,
    cycle_from_table,
    cycle_of,
    cycle_stop_time,
    cycle_system,
)

T = 1e-3
LB_IN = 0.1129848290276167
TRAVEL = 0.57755 * 25.4e-6  # m per encoder count (SPEC section 2)
TORQUE_PER_COUNT = 0.0003 * (10 / 7) * (16.8 / 16 * LB_IN)  # N.m per DAC count (SPEC section 3)

#: ten moves (target [m], dwell [s], limits (v, a, j) or None; 0 = the generator's): both ways, one
#: of zero length, dwells of zero and of a fraction of a sample, limits of their own
TEN = (
    (0.02, 0.03, None),
    (0.05, 0.0, (0.3, 0.0, 0.0)),
    (0.01, 0.1, None),
    (0.06, 0.02, (0.0, 1.5, 300.0)),
    (0.0, 0.0, None),
    (0.03, 0.0304, None),
    (-0.01, 0.0, (0.0, 0.0, 200.0)),
    (0.04, 0.05, None),
    (0.04, 0.0, None),
    (0.0, 0.08, None),
)


def ten_move_cycle(rule: str) -> Cycle:
    moves = []
    for target, dwell, limits in TEN:
        names = dict(zip(("max_velocity", "max_acceleration", "max_jerk"), limits or (0.0,) * 3, strict=True))
        moves.append(CycleMove(target, dwell, **{k: v for k, v in names.items() if v}))
    return Cycle(tuple(moves), repeats=1, completion_rule=rule)


def _round(x):
    """Nearest integer, halves away from zero (Decimal(x) is the double's exact value)."""
    return int(Decimal(x).quantize(Decimal(1), rounding=ROUND_HALF_UP))


def cycle_loop(n: int, command: CycleCommand, kp=320.0, kd=0.96, ki=1.5) -> dict:
    """The robot track's sampled-data loop on a cycle, without FMI and without the slaves.

    The galil PID, the 16-bit DAC and the encoder written again from SPEC section 3, the rigid
    plant's exact step (step_rigid_track), the command and its in-position check from
    tests/reference_cycle.py. At each sample k: the servo reads the command r_k and the encoder
    y_k; the generator checks the move with r_k and the plant's position at t_k; the plant
    integrates over [t_k, t_k + T) with the servo's torque; the generator samples r_(k+1).
    Returns the values after each step, as the master records them (row 0: the initial values).
    """
    theta = omega = 0.0
    previous = integral = 0.0
    r = command.sample(0)
    out = {"counts": [0], "theta": [theta], "position": [r], "completed": [0]}
    for k in range(n):
        y = _round(theta * 636.62)
        e = r / TRAVEL - y
        integral = max(-32767.0, min(32767.0, integral + ki / 2 * e))
        u = 4 * kp * e + 4 * kd / T * (e - previous) + integral
        previous = e
        torque = _round(max(-32768.0, min(32767.0, u))) * TORQUE_PER_COUNT
        command.check(k, DEFAULT_LEAD * theta)
        theta, omega = step_rigid_track(
            theta, omega, torque, T, DEFAULT_INERTIA, DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_FRICTION
        )
        r = command.sample(k + 1)
        for name, value in (
            ("counts", y),
            ("theta", theta),
            ("position", r),
            ("completed", command.completed),
        ):
            out[name].append(value)
    return {name: np.array(values) for name, values in out.items()}


ZV = {"shaper": "zv", "shaper_frequency": 122.4, "shaper_damping": 0.197}


@pytest.mark.parametrize(
    ("rule", "shaping"),
    [
        ("in_position", {"shaper": "none"}),
        ("in_position", ZV),
        ("command", {"shaper": "smoother", "smoother_time_constant": 0.02}),
    ],
    ids=["in-position, unshaped", "in-position, ZV", "command, smoother"],
)
def test_a_ten_move_cycle_is_the_independent_sampled_data_loop_exactly(build_dir, rule, shaping):
    cycle = ten_move_cycle(rule)
    system = cycle_system(cycle, **shaping)
    result = simulate(system, Experiment(stop_time=5.0, step_size=T))
    # the generator steps before the plant when it samples the plant's position (in position),
    # after it when nothing feeds it: at h = T both are the sampled-data loop
    order = ("servo", "trajectory", "plant") if rule == "in_position" else ("servo", "plant", "trajectory")
    assert result.order == order
    taps = None
    if shaping["shaper"] == "zv":
        taps = sampled_taps(*shaper_impulses("zv", ZV["shaper_frequency"], ZV["shaper_damping"]), T)
    command = CycleCommand(TEN, 1, 0.0, T, shaping.get("smoother_time_constant", 0.0), taps, rule)
    reference = cycle_loop(5000, command)
    # integers: equal sample for sample over the whole cycle
    np.testing.assert_array_equal(result["servo.encoder_counts"], reference["counts"], err_msg="y_k")
    np.testing.assert_array_equal(
        result["trajectory.completed_moves"], reference["completed"], err_msg="moves"
    )
    # the angle to rounding (the reference multiplies the DAC count by one torque per count, the
    # servo by its three gains in turn), relative to the angles the cycle covers
    scale = np.max(np.abs(reference["theta"]))
    np.testing.assert_allclose(
        result["plant.theta"], reference["theta"], rtol=0, atol=1e-12 * scale, err_msg="theta"
    )
    np.testing.assert_allclose(result["trajectory.position"], reference["position"], rtol=0, atol=1e-15)
    # premises: every move completes, and the track really moves between them
    np.testing.assert_array_equal(reference["completed"][-1], 10, err_msg="the ten moves complete")
    assert np.ptp(reference["counts"]) > 4000
    if shaping["shaper"] == "none":
        # unshaped, the track rings through the 0.1 mm window: the check waits for the plant longer
        # than its 21 samples, and stepped after the plant (seeing t_(k+1)) it would decide otherwise
        waits = [m.in_position_time - m.motion_time for m in result_cycle_metrics(result).moves]
        assert max(waits) > 0.05, waits
        late = simulate(system, Experiment(stop_time=5.0, order=("servo", "plant", "trajectory")))
        assert not np.array_equal(late["trajectory.completed_moves"], reference["completed"])


def test_the_in_position_check_waits_for_the_plant(build_dir):
    # the same cycle under both rules: each in-position completion is later than the command's
    results = {}
    for rule in ("command", "in_position"):
        result = simulate(cycle_system(ten_move_cycle(rule), **ZV), Experiment(stop_time=5.0))
        results[rule] = result_cycle_metrics(result)
    # the metrics on another column: the plant's continuous position, within the encoder's counts
    continuous = result_cycle_metrics(result, measured="plant.position")
    for a, b in zip(results["in_position"].moves, continuous.moves, strict=True):
        assert a.in_position_time == b.in_position_time and a.motion_time == b.motion_time
        assert abs(a.residual_vibration - b.residual_vibration) <= 2 * TRAVEL, (a, b)
    command, in_position = results["command"], results["in_position"]
    for a, b in zip(command.moves, in_position.moves, strict=True):
        assert b.in_position_time >= a.in_position_time + 0.02 - 1e-9, (a, b)  # at least the 20 ms
    assert in_position.cycle_time > command.cycle_time


def test_the_cycle_system_connects_the_measurement_only_for_the_in_position_rule(build_dir):
    cycle = ten_move_cycle("in_position")
    system = cycle_system(cycle)
    assert MEASUREMENT in system.connections
    assert MEASUREMENT not in cycle_system(ten_move_cycle("command")).connections
    parameters = system.component("trajectory").parameters
    assert parameters["move_count"] == 10 and parameters[indexed("move_max_jerk", 7)] == 200.0
    assert parameters[indexed("move_max_velocity", 1)] == 0.0  # the generator's own
    # the plant starts where the cycle starts: the last target, here 0 (and elsewhere by its lead)
    moved = Cycle(cycle.moves, start_position=0.1)
    np.testing.assert_allclose(
        cycle_system(moved).component("plant").parameters["theta_start"], 0.1 / DEFAULT_LEAD, rtol=1e-15
    )
    # round trip: the generator's parameters describe the same cycle
    assert cycle_of({**parameters}) == Cycle(cycle.moves, 1, 0.0, "in_position")


def test_a_longer_step_warns_about_the_generator_only_when_its_input_is_connected(build_dir):
    for rule, expected in (("in_position", ["servo", "trajectory"]), ("command", ["servo"])):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            simulate(cycle_system(ten_move_cycle(rule)), Experiment(stop_time=0.01, step_size=2 * T))
        said = [
            str(w.message).split(":")[0] for w in caught if "communication step 0.002 s" in str(w.message)
        ]
        assert sorted(said) == [f"component {name}" for name in expected], (rule, said)


def test_the_command_schedule_is_the_reference_command_rule():
    cycle = ten_move_cycle("command")
    schedule = command_schedule(cycle_system(cycle, **ZV).component("trajectory").parameters)
    taps = sampled_taps(*shaper_impulses("zv", ZV["shaper_frequency"], ZV["shaper_damping"]), T)
    command = CycleCommand(TEN, 1, 0.0, T, taps=taps)
    completions = []
    for k in range(5000):
        command.sample(k)
        while len(completions) < command.completed:
            completions.append(k * T)
        command.check(k)
    np.testing.assert_allclose(schedule.completions, completions, rtol=1e-12, err_msg="completions")
    np.testing.assert_allclose(schedule.end, completions[-1] + 0.08, rtol=1e-12, err_msg="the last dwell")
    in_position = cycle_system(ten_move_cycle("in_position"), **ZV)
    assert cycle_stop_time(in_position) > schedule.end + 1.0


# --- the description's checks ---------------------------------------------------------------------------


ONE = (CycleMove(0.1),)
BAD_CYCLES = [
    (Cycle(()), "cycle.moves has 0 moves: a cycle has 1 to 16"),
    (Cycle(ONE * 17), "cycle.moves has 17 moves: a cycle has 1 to 16"),
    (Cycle(ONE, repeats=0), "cycle.repeats = 0 must be an integer >= 1"),
    (Cycle((CycleMove(math.nan),)), "cycle.moves[1].target = nan is not a finite number"),
    (
        Cycle((*ONE, CycleMove(0.2, dwell=-1.0))),
        "cycle.moves[2].dwell = -1.0 is out of range: it must be >= 0.0",
    ),
    (
        Cycle((CycleMove(0.1, max_velocity=0.0),)),
        "cycle.moves[1].max_velocity = 0.0 is out of range: it must be > 0.0",
    ),
    (
        Cycle(ONE, completion_rule="settled"),
        "cycle.completion_rule = 'settled' is not one of 'command', 'in_position'",
    ),
    (Cycle(ONE, in_position_window=-1e-4), "cycle.in_position_window = -0.0001 is out of range"),
    (Cycle(ONE, start_position=math.inf), "cycle.start_position = inf is not a finite number"),
    (Cycle(ONE, measurement="position"), "cycle.measurement = 'position' must read 'instance.output'"),
]


@pytest.mark.parametrize(("cycle", "message"), BAD_CYCLES)
def test_a_bad_cycle_is_refused_before_anything_runs(cycle, message):
    with pytest.raises(ScenarioError, match=None) as info:
        cycle_system(cycle)
    assert message in str(info.value), str(info.value)


BAD_TABLES = [
    ({"moves": []}, "cycle.moves must be a non-empty list of tables"),
    (
        {"moves": [{"target": 0.1}], "repeat": 2},
        "cycle has unknown key(s) ['repeat']; allowed: moves, repeats",
    ),
    ({"moves": [{"dwell": 1.0}]}, "cycle.moves[1] needs 'target' and allows target, dwell, max_velocity"),
    ({"moves": [{"target": 0.1, "speed": 1.0}]}, "cycle.moves[1] needs 'target' and allows"),
    ({"moves": [0.1]}, "cycle.moves[1] must be a table"),
    ({"moves": [{"target": "far"}]}, "cycle.moves[1].target = 'far' is not a finite number"),
]


@pytest.mark.parametrize(("table", "message"), BAD_TABLES)
def test_a_bad_cycle_table_is_refused_with_a_message(table, message):
    with pytest.raises(ScenarioError) as info:
        cycle_from_table(table)
    assert message in str(info.value), str(info.value)


def test_a_scenario_with_a_cycle_table(tmp_path, build_dir):
    path = tmp_path / "cycle.toml"
    path.write_text(
        '[components.trajectory.parameters]\nshaper = "zv"\n\n'
        '[cycle]\nrepeats = 3\ncompletion_rule = "in_position"\nin_position_time = 0.01\n'
        "moves = [{ target = 0.1, dwell = 0.5 }, { target = 0.0, dwell = 0.25, max_velocity = 0.4 }]\n"
    )
    system, _ = load_scenario(path)
    parameters = system.component("trajectory").parameters
    assert parameters["shaper"] == "zv" and parameters["cycle_count"] == 3
    assert parameters[indexed("move_max_velocity", 2)] == 0.4 and parameters["in_position_time"] == 0.01
    assert MEASUREMENT in system.connections
    # the in-position check may read another output, the compliant plant's end-effector say
    path.write_text(
        '[components.plant]\nfmu = "CompliantTrackPlant"\n\n[cycle]\ncompletion_rule = "in_position"\n'
        'measurement = "plant.end_effector_position"\nmoves = [{ target = 0.1 }]\n'
    )
    system, experiment = load_scenario(path)
    measured = [c for c in system.connections if c.target == "trajectory.measured_position"]
    assert [c.source for c in measured] == ["plant.end_effector_position"]
    path.write_text("[cycle]\nmoves = [{ target = 0.1, dwel = 0.5 }]\n")
    with pytest.raises(ScenarioError, match=r"cycle.toml: cycle.moves\[1\] needs 'target' and allows"):
        load_scenario(path)


# --- metrics and throughput ------------------------------------------------------------------------------


def test_cycle_metrics_on_a_record_made_by_hand():
    # two moves (to 10 mm, dwell 5 ms; back to 0, dwell 4 ms) twice; commands ramp over 10 samples;
    # the generator's completions at samples 15, 34, 52; the record ends inside the fourth move
    time = np.arange(60) * T
    sequence = np.zeros(60, dtype=int)
    sequence[20:], sequence[38:], sequence[57:] = 1, 2, 3
    completed = np.zeros(60, dtype=int)
    completed[15:], completed[34:], completed[52:] = 1, 2, 3
    ramp = np.linspace(0.0, 0.01, 11)
    command = np.full(60, 0.01)
    command[:11], command[20:31], command[31:38], command[38:49] = ramp, ramp[::-1], 0.0, ramp
    command[57:] = [0.01, 0.009, 0.008]  # a move begins at rest (its S-curve at t = 0)
    measured = command.copy()
    measured[11], measured[12] = 0.01015, 0.00995  # 0.15 mm out, then back within 0.1 mm
    parameters = {
        "move_count": 2, "cycle_count": 2, "start_position": 0.0, "completion_rule": "in_position",
        "in_position_window": 1e-4, "in_position_time": 0.0, "sample_time": T, "completion_tolerance": COUNT,
        "move_start": 0.0, "move_target[1]": 0.01, "move_dwell[1]": 0.005, "move_target[2]": 0.0,
        "move_dwell[2]": 0.004,
    }  # fmt: skip
    metrics = cycle_metrics(time, sequence, completed, command, measured, parameters, window=1.0)
    moves = metrics.moves
    np.testing.assert_allclose([m.start for m in moves], [0.0, 0.020, 0.038, 0.057], rtol=1e-12)
    np.testing.assert_allclose([m.motion_time for m in moves[:3]], [0.010] * 3, rtol=1e-12)
    np.testing.assert_allclose([m.in_position_time for m in moves[:3]], [0.015, 0.014, 0.014], rtol=1e-12)
    assert (moves[3].motion_time, moves[3].in_position_time) == (None, None)
    np.testing.assert_allclose(moves[0].residual_vibration, 0.0002, rtol=1e-9)  # 10.15 - 9.95 mm
    np.testing.assert_allclose(
        [m.window for m in moves[:3]], [0.010, 0.008, 0.009], rtol=1e-9
    )  # cut at the next
    np.testing.assert_allclose(moves[0].settling_time, 0.002, rtol=1e-9)  # in the band from sample 12
    assert [m.settling_time for m in moves[1:3]] == [0.0, 0.0] and moves[1].residual_vibration == 0.0
    np.testing.assert_allclose(metrics.cycle_times[0], 0.038, rtol=1e-12)
    assert metrics.cycle_times[1] is None and not metrics.complete and metrics.completed_moves == 3
    np.testing.assert_allclose(metrics.moves_per_hour, 3600 * 2 / 0.038, rtol=1e-12)
    assert [(m.cycle, m.move) for m in moves] == [(1, 1), (1, 2), (2, 1), (2, 2)]


def test_throughput_loss_is_the_fraction_of_the_hour_lost():
    seconds, percent = throughput_loss(110.0, 100.0)
    np.testing.assert_allclose(percent, 100 * (1 - 100 / 110), rtol=1e-15)
    np.testing.assert_allclose(seconds, 36.0 * percent, rtol=1e-15)  # the paper: 7.1 s/h is 0.197 %
    assert throughput_loss(90.0, 100.0)[0] < 0  # a faster cycle gains
    with pytest.raises(ValueError, match="must be > 0"):
        throughput_loss(0.0, 100.0)


def test_robotrack_run_on_a_cycle_prints_its_moves_and_the_throughput_loss(build_dir, tmp_path, capsys):
    from orchestrator.cli import main

    scenario = tmp_path / "short_cycle.toml"
    scenario.write_text(
        "[experiment]\nstop_time = 3.0\n\n"
        '[components.trajectory.parameters]\nshaper = "smoother"\nsmoother_time_constant = 0.02\n\n'
        '[cycle]\nrepeats = 2\ncompletion_rule = "in_position"\n'
        "moves = [{ target = 0.03, dwell = 0.1 }, { target = 0.05, dwell = 0.05 },\n"
        "  { target = 0.0, dwell = 0.1 }]\n"
    )
    out = tmp_path / "out" / "cycle.csv"
    assert main(["run", str(scenario), "--output-file", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cycle: 3 moves x 2, a move is complete when in position (+-0.1 mm for 0.02 s" in printed
    assert "shaper smoother (tau 0.02 s)" in printed and "shaper none (raw S-curve)" in printed
    assert "throughput loss of the shaper against the unshaped cycle:" in printed
    for path in (out, out.with_name("cycle_unshaped.csv"), out.with_suffix(".png")):
        assert path.stat().st_size > 1000, path
    # the printed cycle times are the metrics of the same co-simulation through the API
    system, experiment = load_scenario(scenario)
    metrics = result_cycle_metrics(simulate(system, experiment))
    assert metrics.complete
    assert f"cycle times [s]: {metrics.cycle_times[0]:.3f}, {metrics.cycle_times[1]:.3f}" in printed
    assert f"{metrics.moves_per_hour:.1f} moves/h" in printed


def test_robotrack_run_says_when_the_record_ends_before_the_cycle(build_dir, tmp_path, capsys):
    from orchestrator.cli import main

    scenario = tmp_path / "cut.toml"
    scenario.write_text(
        '[experiment]\nstop_time = 0.5\n\n[components.trajectory.parameters]\nshaper = "none"\n\n'
        "[cycle]\nmoves = [{ target = 0.03, dwell = 0.3 }, { target = 0.0 }]\n"
    )
    assert main(["run", str(scenario), "--output-file", str(tmp_path / "cut.csv")]) == 0
    printed = capsys.readouterr().out
    assert (
        "throughput: n/a, no cycle completed in the record (1 of 2 moves complete): raise the stop time"
        in printed
    )
    assert "unshaped" not in printed  # the cycle is unshaped already


def test_the_guides_python_example_runs(build_dir, capsys):
    import re
    from pathlib import Path

    guide = Path(__file__).resolve().parent.parent / "docs" / "cycles.md"
    (block,) = re.findall(r"```python\n(.*?)```", guide.read_text(), flags=re.DOTALL)
    exec(compile(block, "docs/cycles.md python block", "exec"), {})
    printed = capsys.readouterr().out
    assert re.fullmatch(r"\(\d+\.\d+, \d+\.\d+\) \d+\.\d+\n", printed), printed
