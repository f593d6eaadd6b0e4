"""The TrajectoryGenerator's cycle of moves, in-process: the sequence, the shaping across moves,
the completion rules, any communication step, FMU state, and the refusals.

The expected commands come from tests/reference_cycle.py, the rules of
``fmus/trajectory_generator.py``'s docstring written again in another form than the slave's: the
raw command as an array of absolute positions, the smoother as the recursion on it, a shaper as
the convolution of it with the taps.
"""

import math

import numpy as np
import pytest
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from reference_cycle import CycleCommand

from fmus.slave_support import SlaveFailure
from fmus.trajectory_generator import MAX_MOVES, TrajectoryGenerator, indexed, sampled_taps, shaper_impulses

T = 1e-3
#: (target [m], dwell [s], limits or None): short moves both ways, one of zero length, dwells of
#: zero (a ZV tap then reaches across the boundary) and not a whole number of samples
MOVES = (
    (0.03, 0.0, None),
    (0.01, 0.0504, (0.3, 0.0, 0.0)),
    (0.01, 0.0, None),
    (0.05, 0.02, (0.0, 1.5, 300.0)),
)


def cycle_parameters(moves=MOVES, repeats=2, start=None, **others) -> dict:
    """The generator's parameters of a cycle of ``moves``, from ``start`` (default: the last target)."""
    start = moves[-1][0] if start is None else start
    values = {"move_count": len(moves), "cycle_count": repeats, "start_position": start, **others}
    for i, (target, dwell, limits) in enumerate(moves, start=1):
        values[indexed("move_target", i)] = target
        values[indexed("move_dwell", i)] = dwell
        for name, value in zip(("velocity", "acceleration", "jerk"), limits or (0.0,) * 3, strict=True):
            values[indexed(f"move_max_{name}", i)] = value
    return values


def make_generator(**parameters) -> TrajectoryGenerator:
    s = TrajectoryGenerator(instance_name="trajectory")
    for name, value in parameters.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


OUTPUTS = (
    "position",
    "velocity",
    "acceleration",
    "target",
    "move",
    "cycle",
    "completed_moves",
    "move_complete",
    "done",
)


def run(s, steps, h=T, first=0, measured=None):
    """Rows of OUTPUTS after initialisation (if first == 0) and after each step; ``measured``
    (a function of the step's start time) drives measured_position."""
    rows = [[getattr(s, name) for name in OUTPUTS]] if first == 0 else []
    for i in range(first, first + steps):
        if measured is not None:
            s.measured_position = measured(i * h)
        np.testing.assert_array_equal(s.do_step(i * h, h), True, err_msg=f"step {i}")
        rows.append([getattr(s, name) for name in OUTPUTS])
    return np.array(rows, dtype=float)


def expected_command(moves, repeats, n, tau=0.0, taps=None, start=None):
    """The command rule's sequence, from the reference: ``(position, completed)`` for samples 0..n-1."""
    command = CycleCommand(moves, repeats, moves[-1][0] if start is None else start, T, tau, taps)
    position, completed = [], []
    for k in range(n):
        position.append(command.sample(k))
        completed.append(command.completed)
        command.check(k)
    return np.array(position), np.array(completed)


@pytest.mark.parametrize(
    ("shaper", "options"),
    [
        ("none", {}),
        ("smoother", {"smoother_time_constant": 0.02}),
        ("zv", {"shaper_frequency": 122.4, "shaper_damping": 0.197}),
        ("zvd", {"shaper_frequency": 60.0, "shaper_damping": 0.1}),
    ],
)
def test_the_command_rule_sequence_is_the_moves_shaped_as_one_command(shaper, options):
    s = make_generator(shaper=shaper, **options, **cycle_parameters())
    got = run(s, 2999)
    taps = None
    if shaper in ("zv", "zvd"):
        taps = sampled_taps(
            *shaper_impulses(shaper, options["shaper_frequency"], options["shaper_damping"]), T
        )
    tau = options.get("smoother_time_constant", 0.0)
    position, completed = expected_command(MOVES, 2, 3000, tau, taps)
    np.testing.assert_allclose(got[:, 0], position, rtol=0, atol=1e-15, err_msg="position")
    np.testing.assert_array_equal(got[:, 6], completed, err_msg="completed_moves")
    np.testing.assert_array_equal(completed[-1], 8, err_msg="premise: the two cycles complete")
    np.testing.assert_array_equal(got[-1, 8], 1.0, err_msg="done at the end")
    np.testing.assert_array_equal(got[-1, 0], MOVES[-1][0], err_msg="ends exactly on the last target")


def test_the_active_move_its_cycle_and_its_target_are_reported():
    s = make_generator(**cycle_parameters())
    rows = run(s, 2999)
    # the targets the record passes through, in order, are the moves' (the zero-length move included)
    changes = np.flatnonzero(np.diff(rows[:, 4] + 10 * rows[:, 5])) + 1
    sequence = [(int(rows[i, 5]), int(rows[i, 4]), rows[i, 3]) for i in (0, *changes)]
    expected = [(c, m, MOVES[m - 1][0]) for c in (1, 2) for m in range(1, 5)]
    np.testing.assert_array_equal(sequence, expected, err_msg="(cycle, move, target)")
    # move_complete only during a dwell: after move 2 (50.4 ms: 51 samples), never after move 1 (0 s)
    completion = np.flatnonzero(np.diff(rows[:, 6]) > 0) + 1
    np.testing.assert_array_equal(rows[completion[0], 7], 0.0, err_msg="no dwell after move 1")
    np.testing.assert_array_equal(rows[completion[1] : completion[1] + 51, 7], 1.0, err_msg="dwell of move 2")
    np.testing.assert_array_equal(rows[completion[1] + 51, 7], 0.0, err_msg="move 3 begins")


def test_in_position_waits_for_the_measurement_to_stay_in_the_window():
    # one move of 1 cm; the measurement is 0.2 mm off until 0.5 s, then 0.05 mm off, but 0.15 mm
    # off at 0.51 s: the 20 ms count (21 checks in the window) restarts after it
    parameters = cycle_parameters(((0.01, 0.0, None), (0.0, 0.0, None)), repeats=1, start=0.0)
    s = make_generator(completion_rule="in_position", **parameters)

    def measured(t):
        offset = 2e-4 if t < 0.5 - 1e-12 else (1.5e-4 if abs(t - 0.51) < 1e-9 else 5e-5)
        return s.target - offset

    rows = run(s, 800, measured=measured)
    first = np.flatnonzero(rows[:, 6] >= 1)[0]
    # the checks at 0.511 .. 0.531 s (21 of them) are in the window: complete, shown at 0.532 s
    np.testing.assert_allclose(first * T, 0.532, rtol=1e-12, err_msg="in-position completion")
    command = make_generator(**parameters)
    rows_command = run(command, 800)
    early = np.flatnonzero(rows_command[:, 6] >= 1)[0]
    # premise: the (smoothed, tau = 0.05 s) command alone completes before the measurement settles
    np.testing.assert_array_less(early * T, 0.5, err_msg="the command alone completes before 0.5 s")


def test_a_zero_in_position_time_completes_at_the_first_check_in_the_window():
    parameters = cycle_parameters(((0.01, 0.0, None),), repeats=1, start=0.0)
    s = make_generator(completion_rule="in_position", in_position_time=0.0, **parameters)
    command = make_generator(completion_rule="command", **parameters)
    rows = run(s, 600, measured=lambda t: 0.01)
    reference = run(command, 600)
    # the measurement sits on the target: in position exactly when the command is complete
    np.testing.assert_array_equal(rows[:, 6], reference[:, 6])


@pytest.mark.parametrize("h", [T / 3, T / 2, 2 * T, 2.5 * T, 7 * T])
def test_any_communication_step_gives_the_samples_of_the_sample_time(h):
    # the command rule needs no input: at every communication point the outputs are the sample of
    # the last sample instant at or before it, for any step
    parameters = {"shaper": "zv", "shaper_frequency": 122.4, "shaper_damping": 0.197, **cycle_parameters()}
    reference = run(make_generator(**parameters), 3100)
    n = round(2.999 / h)
    got = run(make_generator(**parameters), n, h=h)
    samples = np.floor(np.arange(n + 1) * h / T + 1e-9).astype(int)
    np.testing.assert_array_equal(got, reference[samples], err_msg=f"h = {h!r}")


def test_the_in_position_check_takes_each_sample_with_the_measurement_held():
    # h = T/4 with the measurement set every step equals h = T with it set at the sample instants
    parameters = {"completion_rule": "in_position", **cycle_parameters()}

    def measured(t):  # settles onto the target 40 ms after each move's end, as a loop would
        return s.target + 3e-4 * math.cos(200 * t) * math.exp(-40 * (t % 0.25))

    s = make_generator(**parameters)
    reference = run(s, 2999, measured=measured)
    s = make_generator(**parameters)
    rows = run(s, 4 * 2999, h=T / 4, measured=lambda t: measured(math.floor(t / T + 1e-9) * T))
    np.testing.assert_array_equal(rows[::4], reference)
    np.testing.assert_array_less(3, reference[-1, 6], err_msg="premise: moves complete")


def test_a_step_longer_than_the_sample_time_says_once_what_the_check_sees():
    s = make_generator(completion_rule="in_position", **cycle_parameters())
    run(s, 10, h=2 * T, measured=lambda t: 0.0)
    warnings = [m.msg for m in s.log_queue if m.status == Fmi2Status.warning]
    np.testing.assert_array_equal(len(warnings), 1, err_msg=str(warnings))
    np.testing.assert_array_equal("measured_position as it was at the step's start" in warnings[0], True)


def test_state_round_trip_mid_cycle_is_bit_identical():
    # saved between two samples (h = T/2) during move 2's dwell, move 3 planned (two moves kept),
    # the ZV shaper on; restored twice, and into a fresh instance from bytes
    parameters = {
        "shaper": "zv",
        "shaper_frequency": 122.4,
        "shaper_damping": 0.197,
        "completion_rule": "in_position",
        **cycle_parameters(),
    }
    h = T / 2

    def measured(t):
        return s.target + 5e-5 * math.sin(300 * t)

    s = make_generator(**parameters)
    run(s, 901, h=h, measured=measured)
    saved = s._get_fmu_state()
    for name in ("_moves", "_checked", "_in_window", "_pending_complete"):
        np.testing.assert_array_equal(name in saved, True, err_msg=f"{name} saved")
    np.testing.assert_array_equal(
        (len(saved["_moves"]), saved["move_complete"]), (2, True), err_msg="premise"
    )
    serialised = Fmi2Slave._fmu_state_to_bytes(saved)
    first = run(s, 5000, h=h, first=901, measured=measured)
    for attempt in range(2):
        s._set_fmu_state(saved)
        np.testing.assert_array_equal(
            run(s, 5000, h=h, first=901, measured=measured), first, err_msg=f"restore {attempt + 1}"
        )
    fresh = s = make_generator(**cycle_parameters(((0.2, 1.0, None),), repeats=1))
    fresh._set_fmu_state(Fmi2Slave._fmu_state_from_bytes(serialised))
    np.testing.assert_array_equal(run(fresh, 5000, h=h, first=901, measured=measured), first, err_msg="fresh")
    np.testing.assert_array_less(5, first[-1, 6], err_msg="premise: the continuation completes moves")


def test_the_single_move_is_unchanged_by_the_cycle_parameters():
    # move_count = 0: the cycle's parameters, even bad ones in the slots, do nothing
    plain = run(make_generator(move_start=0.02), 1500)
    slots = {indexed("move_target", 3): math.nan, "cycle_count": 0, "completion_rule": "in_position"}
    np.testing.assert_array_equal(run(make_generator(move_start=0.02, **slots), 1500), plain)


BAD_CYCLES = [
    (
        {"move_count": MAX_MOVES + 1},
        f"parameter move_count = {MAX_MOVES + 1} is out of range: it must be an "
        f"integer in [0, {MAX_MOVES}] (0: the one move of distance)",
    ),  # fmt: skip
    ({"move_count": -1}, "parameter move_count = -1 is out of range"),
    ({"cycle_count": 0}, "parameter cycle_count = 0 is out of range: it must be an integer >= 1"),
    (
        {"completion_rule": "settled"},
        "parameter completion_rule = 'settled' is not one of 'command', 'in_position'",
    ),
    ({indexed("move_target", 2): math.nan}, "parameter move_target[2] = nan is not a finite number"),
    (
        {indexed("move_max_velocity", 1): -0.5},
        "parameter move_max_velocity[1] = -0.5 is out of range: it must be >= 0.0 (0: the generator's "
        "max_velocity)",
    ),
    (
        {indexed("move_max_jerk", 4): math.inf},
        "parameter move_max_jerk[4] = inf is not a finite number: it must be a finite number >= 0.0 (0: the "
        "generator's max_jerk)",
    ),
    ({indexed("move_dwell", 3): -0.1}, "parameter move_dwell[3] = -0.1 is out of range: it must be >= 0.0"),
    (
        {"in_position_window": -1e-4},
        "parameter in_position_window = -0.0001 is out of range: it must be >= 0.0",
    ),
    ({"in_position_time": math.nan}, "parameter in_position_time = nan is not a finite number"),
]


@pytest.mark.parametrize(("values", "expected"), BAD_CYCLES)
def test_a_bad_cycle_parameter_is_refused_with_its_message(values, expected):
    s = TrajectoryGenerator(instance_name="trajectory")
    for name, value in {**cycle_parameters(), **values}.items():
        setattr(s, name, value)
    s.setup_experiment(0.0, None, None)
    with pytest.raises(SlaveFailure, match=None) as info:
        s.exit_initialization_mode()
    logged = [m.msg for m in s.log_queue if m.status == Fmi2Status.error]
    np.testing.assert_array_equal(len(logged), 1, err_msg=str(logged))
    np.testing.assert_array_equal(logged[0].startswith(f"trajectory: {expected}"), True, err_msg=logged[0])
    np.testing.assert_array_equal(expected in str(info.value), True, err_msg=str(info.value))


def test_a_slot_beyond_move_count_is_not_checked():
    s = make_generator(**cycle_parameters(), **{indexed("move_target", MAX_MOVES): math.nan})
    np.testing.assert_array_equal(s.position, MOVES[-1][0])


def test_a_non_finite_measurement_is_refused_only_when_the_check_uses_it():
    s = make_generator(**cycle_parameters())
    run(s, 5, measured=lambda t: math.nan)  # the command rule reads no measurement
    s = make_generator(completion_rule="in_position", **cycle_parameters())
    s.measured_position = math.inf
    with pytest.raises(SlaveFailure, match=r"input measured_position = inf m at t = 0.0 s \(the in-position"):
        s.do_step(0.0, T)
    np.testing.assert_array_equal(math.isnan(s.position), True, err_msg="outputs NaN after the failure")


# --- the built FMU (fmpy) ------------------------------------------------------------------------------


def test_the_fmu_declares_the_cycle_as_arrays_with_units_and_its_input_without_feedthrough(fmu_paths):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = str(fmu_paths["TrajectoryGenerator"])
    assert validate_fmu(path) == []
    md = read_model_description(path)
    variables = {v.name: v for v in md.modelVariables}
    assert md.variableNamingConvention == "structured"  # move_target[3] is an array element
    for i in (1, MAX_MOVES):
        for name, unit, display in (
            ("move_target", "m", "in"),
            ("move_max_velocity", "m/s", "in/s"),
            ("move_max_acceleration", "m/s2", "in/s2"),
            ("move_max_jerk", "m/s3", "in/s3"),
            ("move_dwell", "s", None),
        ):
            v = variables[indexed(name, i)]
            assert (v.causality, v.variability, v.unit, v.displayUnit) == (
                "parameter",
                "fixed",
                unit,
                display,
            )
            assert f"move {i} of a cycle" in v.description
    assert (variables["move_count"].type, variables["cycle_count"].type) == ("Integer", "Integer")
    measured = variables["measured_position"]
    assert (measured.causality, measured.unit) == ("input", "m")
    outputs = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert set(outputs) == {"position", "velocity", "acceleration", "done", "target", "move", "cycle",
                            "completed_moves", "move_complete"}  # fmt: skip
    assert all(depends == [] for depends in outputs.values()), outputs  # sampled inside doStep only
    initial = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert {"move_count", "move_target[1]", "start_position", "completion_rule"} <= initial["target"]
    assert "measured_position" not in initial["position"]


def test_a_cycle_through_fmpy_equals_the_slave_in_process(fmu_paths):
    from fmpy import simulate_fmu

    parameters = {"shaper": "zv", "shaper_frequency": 122.4, "shaper_damping": 0.197, **cycle_parameters()}
    result = simulate_fmu(
        str(fmu_paths["TrajectoryGenerator"]),
        stop_time=3.0,
        step_size=T,
        output_interval=T,
        start_values=parameters,
        output=["position", "completed_moves", "move", "cycle"],
    )
    rows = run(make_generator(**parameters), 3000)
    np.testing.assert_array_equal(result["position"], rows[:, 0], err_msg="position")
    np.testing.assert_array_equal(result["completed_moves"], rows[:, 6], err_msg="completed_moves")
    np.testing.assert_array_equal(result["completed_moves"][-1], 8, err_msg="premise: complete")


def test_fmu_state_of_a_cycle_restores_through_fmpy(fmu_paths):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = str(fmu_paths["TrajectoryGenerator"])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    identifier = md.coSimulation.modelIdentifier
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=identifier, instanceName="t")
    parameters = {"completion_rule": "in_position", "smoother_time_constant": 0.01, **cycle_parameters()}
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for name, value in parameters.items():
            setter = {int: fmu.setInteger, float: fmu.setReal, str: fmu.setString}[type(value)]
            setter([vr[name]], [value])
        fmu.exitInitializationMode()

        def go(k0, k1):
            trace = []
            for k in range(k0, k1):
                target = fmu.getReal([vr["target"]])[0]
                fmu.setReal([vr["measured_position"]], [target + 8e-5 * math.sin(0.37 * k)])
                fmu.doStep(k * T, T)
                trace.append((*fmu.getReal([vr["position"]]), *fmu.getInteger([vr["completed_moves"]])))
            return trace

        go(0, 400)
        state = fmu.serializeFMUstate(fmu.getFMUstate())
        first = go(400, 2500)
        fmu.setFMUstate(fmu.deSerializeFMUstate(state))
        assert go(400, 2500) == first
        assert first[-1][1] > 3, "premise: the continuation completes moves"
        fmu.terminate()
    finally:
        fmu.freeInstance()
