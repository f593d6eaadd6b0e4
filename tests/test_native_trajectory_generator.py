"""TrajectoryGenerator's C twin (fmus/native/trajectory_generator.c) against its Python slave.

Both FMUs are built here (the pythonfmu one and the native one) and run through fmpy with the same
calls; every output column must be equal bit for bit (SPEC section 7): the single move (each
regime of the S-curve, each shaper with smoother time constants 0 and > 0, the sampled-tap edges),
a cycle of moves with dwells under both completion rules (the in-position rule fed a measured
position that settles onto each target with a decaying oscillation), several cycles, the
communication steps T/10, T/3, T, 2T, 5T and a variable one, FMU state, every parameter check and
its message, the failures at run time (a non-finite input, Python's exceptions) and the one place
where the twin is not the slave (its fixed number of kept moves).
"""

from __future__ import annotations

import math
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from fmus import MODELS
from fmus.trajectory_generator import sampled_taps, shaper_impulses
from orchestrator.builder.build import build_fmu
from orchestrator.builder.native import build_native_fmu

pytestmark = pytest.mark.fmu

T = 1e-3  # s, the generator's default sample time
MODEL = "TrajectoryGenerator"
OUTPUTS = ["position", "velocity", "acceleration", "done", "target", "move", "cycle", "completed_moves",
           "move_complete"]  # fmt: skip
STEPS = {"T/10": T / 10, "T/3": T / 3, "T": T, "2T": 2 * T, "5T": 5 * T}

#: a cycle of three moves, twice, from 10 mm: the second with its own velocity and acceleration
#: limits, the third with its own jerk; dwells after the first and the third
CYCLE = {
    "start_position": 0.01, "move_count": 3, "cycle_count": 2, "smoother_time_constant": 0.005,
    "move_target[1]": 0.03, "move_target[2]": 0.012, "move_target[3]": 0.04,
    "move_max_velocity[2]": 0.2, "move_max_acceleration[2]": 1.5, "move_max_jerk[3]": 300.0,
    "move_dwell[1]": 0.02, "move_dwell[3]": 0.0125,
}  # fmt: skip
CYCLE_TARGETS = [0.03, 0.012, 0.04] * 2
CYCLE_STOP = 1.8  # s: both rules finish the cycles by then (measured below)


def measured_position(t: np.ndarray) -> np.ndarray:
    """A measured track position for the in-position rule: at rest on the start, then from
    0.15 s + 0.3 s * m on the target of move m, with a decaying 25 Hz oscillation of 0.4 mm that
    leaves and re-enters the 0.1 mm window a few times (a check inside, then outside, resets the
    count). Moves whose command ends after that complete on the command, the others on the
    measurement."""
    m = np.full_like(t, CYCLE["start_position"])
    for k, target in enumerate(CYCLE_TARGETS):
        arrival = 0.15 + 0.3 * k
        after = t >= arrival
        s = t[after] - arrival
        m[after] = target + 4e-4 * np.exp(-s / 0.02) * np.cos(2 * np.pi * 25 * s)
    return m


def _table(t: np.ndarray, values: np.ndarray) -> np.ndarray:
    table = np.zeros(len(t), dtype=[("time", np.float64), ("measured_position", np.float64)])
    table["time"], table["measured_position"] = t, values
    return table


MEASURED = _table(np.arange(0.0, 3.0, 2.5e-4), measured_position(np.arange(0.0, 3.0, 2.5e-4)))


@pytest.fixture(scope="module")
def generators(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("native_trajectory_generator")
    return {
        "python": build_fmu(MODELS[MODEL], folder / "python"),
        "native": build_native_fmu(MODEL, folder / "native", 2),
    }


def _both(generators, **options) -> list[np.ndarray]:
    """fmpy's simulate_fmu of the Python FMU and of the native one, every output recorded."""
    return [simulate_fmu(str(generators[kind]), output=OUTPUTS, **options) for kind in ("python", "native")]


def _equal(runs: list, what: str) -> None:
    python, native = runs
    assert python.dtype.names == native.dtype.names and len(python) == len(native), what
    for name in python.dtype.names:
        np.testing.assert_array_equal(native[name], python[name], err_msg=f"{what}: {name}")


# --- the single move ------------------------------------------------------------------------------

SINGLE = {
    "defaults": {},  # the paper's move: the velocity limit reached
    "short move, no limit reached": {"distance": 1e-4},
    "acceleration limit only": {"distance": 0.05},
    "negative distance": {"start_position": 0.1, "distance": -0.3, "move_start": 0.25},
    "zero distance": {"start_position": -0.02, "distance": 0.0},
    # the sample at the move's start is 1.7e-18 s before it (within 1e-9 sample times): done there
    "zero distance, done at the start": {"distance": 0.0, "sample_time": 7e-4, "move_start": 0.0119},
    "begun before the start": {"move_start": -0.15},
    "tolerance 0": {"completion_tolerance": 0.0, "shaper": "none"},  # done exactly at the S-curve's end
    "tolerance 0, smoothed": {"completion_tolerance": 0.0, "smoother_time_constant": 0.01},  # never done
    "sample time 0.25 ms": {"sample_time": 2.5e-4},
    "sample time 3 ms": {"sample_time": 3e-3, "shaper": "zvd"},
    "zv, impulses on the grid": {"shaper": "zv", "shaper_frequency": math.pi / 0.02, "shaper_damping": 0.0},
    "zvd within two samples": {"shaper": "zvd", "shaper_frequency": 3000.0, "shaper_damping": 0.3},
    "zv, K underflows to 0": {"shaper": "zv", "shaper_damping": 0.9999999},
    **{f"{shaper}, tau {tau}": {"shaper": shaper, "smoother_time_constant": tau, "distance": -0.2}
       for shaper in ("smoother", "zv", "zvd", "none") for tau in (0.0, 0.02)},
}  # fmt: skip


def test_the_sampled_tap_edges_are_reached():
    """The shaper sets above reach each branch of sampled_taps: an impulse on a sample instant,
    impulses that share a sample, and a weight of 0 left out."""
    on_grid = sampled_taps(*shaper_impulses("zv", math.pi / 0.02, 0.0), T)
    assert [n for n, _ in on_grid] == [0, 20]
    shared = sampled_taps(*shaper_impulses("zvd", 3000.0, 0.3), T)
    assert [n for n, _ in shared] == [0, 1, 2, 3]  # the second and the third impulse share sample 2
    assert [n for n, _ in sampled_taps(*shaper_impulses("zv", 116.58, 0.9999999), T)] == [0]


@pytest.mark.parametrize("parameters", SINGLE.values(), ids=SINGLE.keys())
def test_a_single_move_is_the_python_ones_bit_for_bit(generators, parameters):
    runs = _both(generators, start_values=parameters)  # the DefaultExperiment (fmpy steps it at 2 ms)
    _equal(runs, str(parameters))
    assert len(runs[0]) == 1001, "the default experiment, 2 s, recorded every 2 ms"
    assert runs[0]["done"][-1] == (parameters != SINGLE["tolerance 0, smoothed"]), "the move ends within it"


@pytest.mark.parametrize("h", STEPS.values(), ids=STEPS.keys())
@pytest.mark.parametrize("shaper", ["smoother", "zvd"])
def test_a_single_move_at_any_step_is_the_python_ones(generators, shaper, h):
    runs = _both(generators, stop_time=1.2, output_interval=h, start_values={"shaper": shaper})
    _equal(runs, f"{shaper}, h = {h}")


@pytest.mark.parametrize("h", [T, T / 3], ids=["T", "T/3"])
def test_a_large_start_time_is_the_python_ones(generators, h):
    """A day into a run: the time into the move comes from the sample counter, the instants from
    instant_tolerance's units in the last place."""
    start = 86400.0
    runs = _both(generators, start_time=start, stop_time=start + 0.8, output_interval=h,
                 start_values={"move_start": start + 0.05, "distance": 0.1})  # fmt: skip
    _equal(runs, f"start {start}, h = {h}")
    runs = _both(generators, start_time=start, stop_time=start + 0.8, output_interval=h,
                 start_values={**CYCLE, "move_start": start + 0.05, "cycle_count": 1})  # fmt: skip
    _equal(runs, f"a cycle from {start}, h = {h}")


# --- cycles of moves ------------------------------------------------------------------------------


def _cycle(rule: str, **extra) -> dict:
    return {"start_values": {**CYCLE, "completion_rule": rule, **extra}, "stop_time": CYCLE_STOP,
            "input": MEASURED if rule == "in_position" else None}  # fmt: skip


@pytest.mark.parametrize("h", STEPS.values(), ids=STEPS.keys())
@pytest.mark.parametrize("rule", ["command", "in_position"])
def test_a_cycle_at_any_step_is_the_python_ones(generators, rule, h):
    runs = _both(generators, output_interval=h, **_cycle(rule))
    _equal(runs, f"{rule}, h = {h}")
    python = runs[0]
    assert python["done"][-1] and python["completed_moves"][-1] == 6 and python["cycle"][-1] == 2
    assert set(python["move"]) == {1, 2, 3} and np.any(python["move_complete"] & ~python["done"]), "dwells"


def test_the_in_position_rule_waits_for_the_measurement(generators):
    """What the cycle tests exercise (measured here, h = T): under "command" each move completes
    when its command has settled; under "in_position" the first one 21 checks (in_position_time
    20 ms) after its command did, the later ones 21 checks after the oscillation of the measurement
    has stayed within the window, and the dwell and the next move wait for it."""
    completions = {}
    for rule in ("command", "in_position"):
        runs = _both(generators, output_interval=T, **_cycle(rule))
        _equal(runs, rule)
        changed = np.flatnonzero(np.diff(runs[0]["completed_moves"])) + 1
        completions[rule] = runs[0]["time"][changed]
    np.testing.assert_allclose(completions["command"], [0.189, 0.435, 0.658, 0.808, 1.054, 1.277], atol=1e-9)
    np.testing.assert_allclose(
        completions["in_position"], [0.209, 0.495, 0.795, 1.095, 1.395, 1.695], atol=1e-9
    )


SHAPINGS = {
    f"{shaper}, tau {tau}": {"shaper": shaper, "smoother_time_constant": tau}
    for shaper in ("smoother", "zv", "zvd", "none")
    for tau in (0.0, 0.01)
}


@pytest.mark.parametrize("rule", ["command", "in_position"])
@pytest.mark.parametrize("shaping", SHAPINGS.values(), ids=SHAPINGS.keys())
def test_a_cycle_under_each_shaper_is_the_python_ones(generators, rule, shaping):
    options = {**_cycle(rule, cycle_count=1, **shaping), "stop_time": 1.0}  # one cycle: its three moves
    runs = _both(generators, output_interval=T, **options)
    _equal(runs, f"{rule}, {shaping}")
    assert runs[0]["done"][-1] and runs[0]["completed_moves"][-1] == 3


def test_a_move_of_zero_distance_waits_in_position_again(generators):
    """Moves back onto the target the track is on: under "in_position" each waits its own 21 checks
    (the count of the move before starts again), and the dwell before it is kept."""
    parameters = {**CYCLE, "move_count": 2, "move_target[2]": 0.03, "completion_rule": "in_position"}
    on_target = _table(np.array([0.0, 10.0]), np.array([0.03, 0.03]))
    runs = _both(generators, stop_time=0.5, output_interval=T, start_values=parameters, input=on_target)
    _equal(runs, "zero-distance moves, in position")
    completions = runs[0]["time"][np.flatnonzero(np.diff(runs[0]["completed_moves"])) + 1]
    np.testing.assert_allclose(
        np.diff(completions), [0.041, 0.021, 0.041], atol=1e-9
    )  # dwell 20 ms + 21 checks


def test_several_cycles_of_shaped_moves_are_the_python_ones(generators):
    """Three cycles of four moves (one of them a move of zero distance, completed at once) under
    ZVD, whose taps reach back over the ends of the moves."""
    parameters = {**CYCLE, "move_count": 4, "cycle_count": 3, "shaper": "zvd", "shaper_frequency": 60.0,
                  "move_target[4]": 0.04, "move_dwell[4]": 0.0, "move_dwell[2]": 0.0034}  # fmt: skip
    runs = _both(generators, stop_time=3.5, output_interval=T, start_values=parameters)
    _equal(runs, "three cycles under ZVD")
    assert runs[0]["done"][-1] and runs[0]["completed_moves"][-1] == 12 and runs[0]["cycle"][-1] == 3


# --- a variable step and FMU state ----------------------------------------------------------------


def _callbacks(lines: list[str]) -> fmi2CallbackFunctions:
    def logger(component, instance, status, category, message):
        lines.append(message.decode())

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(callbacks))
    return callbacks


def _drive(path: Path, parameters: dict, steps: list[float], saves: tuple[int, ...] = ()) -> dict:
    """Step one generator through fmpy's FMU2Slave at the given steps, measured_position set before
    each from :func:`measured_position`; every output in initialization mode (the start's, from the
    parameters set) and after each step. At each index of ``saves``
    the state is saved (the first with getFMUstate, the others serialized too); after the run each
    is restored in turn and the run continued from it to the end. Stops at a failed call."""
    description = read_model_description(str(path))
    variables = {v.name: v for v in description.modelVariables}
    lines: list[str] = []
    callbacks = _callbacks(lines)
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(path)), modelIdentifier=MODEL,
                    instanceName=MODEL)  # fmt: skip
    fmu.instantiate(loggingOn=True, callbacks=callbacks)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for name, value in parameters.items():
        reference = [variables[name].valueReference]
        kind = variables[name].type
        if kind == "Real":
            fmu.setReal(reference, [float(value)])
        elif kind == "Integer":
            fmu.setInteger(reference, [int(value)])
        else:
            fmu.setString(reference, [value])
    kinds = {
        kind: [n for n in OUTPUTS if variables[n].type == kind] for kind in ("Real", "Integer", "Boolean")
    }
    getters = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}

    def outputs() -> list[float]:
        row = {}
        for kind, names in kinds.items():
            row.update(zip(names, getters[kind]([variables[n].valueReference for n in names]), strict=True))
        return [float(row[n]) for n in OUTPUTS]  # in the order of OUTPUTS

    result = {"initial": outputs(), "rows": [], "failure": None, "continued": []}  # read in initialization
    fmu.exitInitializationMode()
    measured = variables["measured_position"].valueReference
    times = np.concatenate([[0.0], np.cumsum(steps)])

    def run(first: int, last: int, rows: list) -> None:
        for k in range(first, last):
            fmu.setReal([measured], [float(measured_position(times[k : k + 1])[0])])
            fmu.doStep(float(times[k]), float(steps[k]))
            rows.append(outputs())

    saved = []
    bounds = (0, *saves, len(steps))
    try:
        for first, last in zip(bounds[:-1], bounds[1:], strict=True):
            if first in saves:
                state = fmu.getFMUstate()
                if first == saves[0]:
                    saved.append((first, state))
                else:
                    saved.append((first, fmu.serializeFMUstate(state)))
                    fmu.freeFMUstate(state)
            run(first, last, result["rows"])
        for first, state in saved:
            if isinstance(state, bytes):
                restored = fmu.deSerializeFMUstate(state)
                fmu.setFMUstate(restored)
                fmu.freeFMUstate(restored)
            else:
                fmu.setFMUstate(state)
            result["continued"].append([])
            run(first, len(steps), result["continued"][-1])
    except FMICallException as error:
        result["failure"] = str(error)  # a failed instance is left as it is (pythonfmu's are never freed)
    else:
        fmu.terminate()
        fmu.freeInstance()
    result["log"] = lines
    return result


VARIABLE = [T / 10, T / 3, 0.7 * T, T, 1.3 * T, 2 * T, 2.5 * T, 5 * T]  # s
DRIVEN = {
    "defaults": {},
    "zvd": {"shaper": "zvd", "distance": -0.15},
    "cycle, command, zv": {**CYCLE, "shaper": "zv"},
    "cycle, in_position": {**CYCLE, "completion_rule": "in_position"},
    "cycle, in_position, zvd": {**CYCLE, "completion_rule": "in_position", "shaper": "zvd"},
}


@pytest.mark.parametrize("parameters", DRIVEN.values(), ids=DRIVEN.keys())
def test_a_variable_step_and_restored_states_are_the_python_ones(generators, parameters):
    """Both FMUs at the same variable steps (T/10 to 5T, on the grid and off it); the native one's
    state saved mid-move (getFMUstate; and serialized, a move later) and restored after the run:
    each continuation is the original one, bit for bit, and the Python slave's."""
    steps = list(np.random.default_rng(5).choice(VARIABLE, size=1200))  # about 1.9 s
    python, native = (
        _drive(generators[kind], parameters, steps, saves=(300, 700)) for kind in ("python", "native")
    )
    assert python["failure"] is None and native["failure"] is None, (python["failure"], native["failure"])
    np.testing.assert_array_equal(native["initial"], python["initial"], err_msg="read in initialization mode")
    np.testing.assert_array_equal(native["rows"], python["rows"], err_msg="variable steps")
    for k, first in enumerate((300, 700)):
        np.testing.assert_array_equal(
            native["continued"][k], native["rows"][first:], err_msg=f"restored at {first}"
        )
        np.testing.assert_array_equal(
            python["continued"][k], python["rows"][first:], err_msg=f"Python, {first}"
        )
    if parameters.get("move_count"):
        assert python["rows"][-1][OUTPUTS.index("completed_moves")] == 6, "the cycles end within the run"


# --- the log: refusals, failures, the long-step message ------------------------------------------


def _logged(path: Path, **options) -> tuple[list[str], str]:
    """fmpy's simulate_fmu of one FMU with its log captured: the slave's messages, and how the run
    ended."""
    lines = []

    def logger(*args):
        lines.append(args[-1].decode() if isinstance(args[-1], bytes) else args[-1])

    try:
        result = simulate_fmu(str(path), debug_logging=True, logger=logger, output=OUTPUTS, **options)
        ended = f"{len(result)} rows"
    except FMICallException as error:
        ended = str(error)
    # the slave's own messages (pythonfmu adds one of its wrapper after an exception: not the model's)
    return [line for line in lines if line.startswith(f"{MODEL}: ")], ended


def _refusal(generators, parameters: dict) -> list[str]:
    """The messages of a refusal at the end of initialization, the same from both FMUs."""
    python, native = (_logged(generators[kind], stop_time=0.01, start_values=parameters)
                      for kind in ("python", "native"))  # fmt: skip
    assert python == native, (python, native)
    assert python[1] == "fmi2ExitInitializationMode failed with status 4 (fatal).", python
    return [line.removeprefix(f"{MODEL}: ") for line in python[0]]


NAN, INF = float("nan"), float("inf")
FINITE = "is not a finite number: it must be a finite number"
RANGE = "is out of range: it must be"
MOVES = "it must be an integer in [0, 16] (0: the one move of distance)"
BAD = {
    "start_position nan": ({"start_position": NAN}, [f"parameter start_position = nan {FINITE}"]),
    "distance -inf": ({"distance": -INF}, [f"parameter distance = -inf {FINITE}"]),
    "max_velocity 0": ({"max_velocity": 0.0}, [f"parameter max_velocity = 0.0 {RANGE} > 0.0"]),
    "max_acceleration < 0": (
        {"max_acceleration": -2.5},
        [f"parameter max_acceleration = -2.5 {RANGE} > 0.0"],
    ),
    "max_jerk nan": ({"max_jerk": NAN}, [f"parameter max_jerk = nan {FINITE} > 0.0"]),
    "smoother_time_constant < 0": (
        {"smoother_time_constant": -1e-20},
        [f"parameter smoother_time_constant = -1e-20 {RANGE} >= 0.0"],
    ),
    "sample_time 0": ({"sample_time": 0.0}, [f"parameter sample_time = 0.0 {RANGE} > 0.0"]),
    "move_start inf": ({"move_start": INF}, [f"parameter move_start = inf {FINITE}"]),
    "completion_tolerance < 0": (
        {"completion_tolerance": -1.0},
        [f"parameter completion_tolerance = -1.0 {RANGE} >= 0.0"],
    ),
    "shaper unknown": (
        {"shaper": "zv'd"},
        ["parameter shaper = \"zv'd\" is not one of 'smoother', 'zv', 'zvd', 'none'"],
    ),
    "shaper_frequency 0": (
        {"shaper": "zv", "shaper_frequency": 0.0},
        [f"parameter shaper_frequency = 0.0 {RANGE} > 0.0"],
    ),
    "shaper_damping 1": (
        {"shaper": "zvd", "shaper_damping": 1.0},
        [f"parameter shaper_damping = 1.0 {RANGE} < 1.0 (an underdamped mode)"],
    ),
    "shaper_damping < 0": (
        {"shaper": "zv", "shaper_damping": -0.1},
        [f"parameter shaper_damping = -0.1 {RANGE} >= 0.0"],
    ),
    "shaper_damping nan": (
        {"shaper": "zvd", "shaper_damping": NAN},
        [f"parameter shaper_damping = nan {FINITE} >= 0.0"],
    ),
    "move_count 17": ({"move_count": 17}, [f"parameter move_count = 17 is out of range: {MOVES}"]),
    "move_count -1": (
        {"move_count": -1, "cycle_count": 0},
        [f"parameter move_count = -1 is out of range: {MOVES}"],
    ),
    "completion_rule unknown": (
        {"move_count": 1, "completion_rule": "settled"},
        ["parameter completion_rule = 'settled' is not one of 'command', 'in_position'"],
    ),
    "in_position_window < 0": (
        {"move_count": 1, "in_position_window": -1e-4},
        [f"parameter in_position_window = -0.0001 {RANGE} >= 0.0"],
    ),
    "in_position_time nan": (
        {"move_count": 2, "in_position_time": NAN},
        [f"parameter in_position_time = nan {FINITE} >= 0.0"],
    ),
    "cycle_count 0": (
        {"move_count": 1, "cycle_count": 0},
        [f"parameter cycle_count = 0 {RANGE} an integer >= 1"],
    ),
    "move_target nan": (
        {"move_count": 3, "move_target[2]": NAN},
        [f"parameter move_target[2] = nan {FINITE}"],
    ),
    "move limits": (
        {
            "move_count": 16,
            "move_max_velocity[1]": -1.0,
            "move_max_acceleration[9]": INF,
            "move_max_jerk[16]": -3e-300,
            "move_dwell[16]": -0.5,
        },
        [
            f"parameter move_max_velocity[1] = -1.0 {RANGE} >= 0.0 (0: the generator's max_velocity)",
            f"parameter move_max_acceleration[9] = inf {FINITE} >= 0.0 (0: the generator's max_acceleration)",
            f"parameter move_max_jerk[16] = -3e-300 {RANGE} >= 0.0 (0: the generator's max_jerk)",
            f"parameter move_dwell[16] = -0.5 {RANGE} >= 0.0",
        ],
    ),
    "several at once": (
        {
            "max_velocity": -1.0,
            "sample_time": NAN,
            "shaper": "zv",
            "shaper_damping": 2.0,
            "move_count": 2,
            "cycle_count": -3,
            "completion_rule": "",
            "move_dwell[2]": NAN,
        },
        [
            f"parameter max_velocity = -1.0 {RANGE} > 0.0",
            f"parameter sample_time = nan {FINITE} > 0.0",
            f"parameter shaper_damping = 2.0 {RANGE} < 1.0 (an underdamped mode)",
            "parameter completion_rule = '' is not one of 'command', 'in_position'",
            f"parameter cycle_count = -3 {RANGE} an integer >= 1",
            f"parameter move_dwell[2] = nan {FINITE} >= 0.0",
        ],
    ),
}


@pytest.mark.parametrize(("parameters", "expected"), BAD.values(), ids=BAD.keys())
def test_a_bad_parameter_is_refused_with_the_python_slaves_message(generators, parameters, expected):
    assert _refusal(generators, parameters) == expected


def test_what_acts_only_in_another_mode_is_not_checked(generators):
    """The shaper's design mode outside "zv"/"zvd", a cycle's parameters with move_count = 0, and the
    slots beyond move_count: not checked, not used."""
    parameters = {"shaper_frequency": -1.0, "shaper_damping": NAN, "cycle_count": 0, "completion_rule": "x",
                  "in_position_time": -1.0, "move_target[1]": NAN}  # fmt: skip
    _equal(_both(generators, stop_time=0.5, start_values=parameters), "move_count 0")
    parameters = {**CYCLE, "cycle_count": 1, "move_target[4]": NAN, "move_dwell[16]": -1.0}
    _equal(_both(generators, stop_time=0.8, start_values=parameters), "the slots beyond move_count")


def _measured_table(value: float, at: float) -> np.ndarray:
    return _table(np.array([0.0, at, at, 10.0]), np.array([0.01, 0.01, value, value]))


@pytest.mark.parametrize("value", [NAN, -INF])
def test_a_non_finite_measured_position_fails_with_the_python_slaves_message(generators, value):
    options = {"stop_time": 0.5, "output_interval": T, "input": _measured_table(value, 0.1),
               "start_values": {**CYCLE, "completion_rule": "in_position"}}  # fmt: skip
    with np.errstate(invalid="ignore"):  # fmpy's interpolation of the input between two -inf
        python, native = (_logged(generators[kind], **options) for kind in ("python", "native"))
    assert python == native, (python, native)
    failing = [line for line in python[0] if "measured_position" in line]
    assert len(failing) == 1 and failing[0].startswith(
        f"{MODEL}: input measured_position = {value!r} m at t = "
    )
    assert failing[0].endswith(" s (the in-position check): it must be a finite number"), failing
    assert python[1] == "fmi2DoStep failed with status 4 (fatal).", python
    # under the command rule the measured position is not read
    options["start_values"] = CYCLE
    with np.errstate(invalid="ignore"):
        _equal(_both(generators, **options), "a non-finite measured_position, not read")


DIVISION = "ZeroDivisionError: float division by zero"
INFINITE = "OverflowError: cannot convert float infinity to integer"
RAISED = {
    "j*Tj underflows to 0": ({"max_acceleration": 5e-324, "max_jerk": 3.0}, f"at initialization: {DIVISION}"),
    "a move's j*Tj underflows to 0": (
        {"move_count": 2, "move_target[2]": 0.1, "move_max_velocity[2]": 5e-324, "max_jerk": 3.0},
        f"at t = 0.0 s: {DIVISION}",
    ),
    "wn*sqrt(1 - zeta^2) underflows to 0": (
        {"shaper": "zv", "shaper_frequency": 5e-324, "shaper_damping": 0.9999999},
        f"at initialization: {DIVISION}",
    ),
    "the shaper's delay is inf samples": (
        {"shaper": "zvd", "shaper_frequency": 1e-309},
        f"at initialization: {INFINITE}",
    ),
    "t**3 overflows": (
        {
            "move_start": -1e200,
            "max_jerk": 1e-300,
            "max_acceleration": 1.0,
            "max_velocity": 1.0,
            "distance": 1.0,
        },
        "at initialization: OverflowError: (34, 'Numerical result out of range')",
    ),
    "the step is inf samples": ({"sample_time": 5e-324}, f"at t = 0.0 s: {INFINITE}"),
    "the dwell is inf samples": ({"move_count": 2, "move_dwell[1]": 1e308}, f"at t = 0.0 s: {INFINITE}"),
    "in_position_time is inf samples": (
        {"move_count": 1, "completion_rule": "in_position", "in_position_time": 1e308},
        f"at t = 0.0 s: {INFINITE}",
    ),
}


@pytest.mark.parametrize(("parameters", "expected"), RAISED.values(), ids=RAISED.keys())
def test_a_python_exception_at_run_time_is_the_same_failure(generators, parameters, expected):
    """Parameters that pass the checks but take Python's arithmetic to an exception (limits near the
    smallest or the largest double): the same failure, in the same words, at the same call."""
    python, native = (_logged(generators[kind], stop_time=0.01, output_interval=T, start_values=parameters)
                      for kind in ("python", "native"))  # fmt: skip
    assert python == native, (python, native)
    assert python[0] == [f"{MODEL}: {expected}"], python
    call = "fmi2ExitInitializationMode" if expected.startswith("at initialization") else "fmi2DoStep"
    assert python[1] == f"{call} failed with status 4 (fatal).", python


@pytest.mark.parametrize("h", [2 * T, 5 * T, T], ids=["2T", "5T", "T"])
def test_a_step_longer_than_a_sample_is_said_once_under_the_in_position_rule(generators, h):
    logs = {
        rule: [_logged(generators[kind], output_interval=h, **_cycle(rule)) for kind in ("python", "native")]
        for rule in ("in_position", "command")
    }
    said = (
        f"{MODEL}: communication step {h!r} s > sample_time 0.001 s: each in-position check of the step sees "
        "measured_position as it was at the step's start (said once per instance)"
    )
    expected = [] if h == T else [said]
    for rule, (python, native) in logs.items():
        assert python == native, rule
        assert python[0] == (expected if rule == "in_position" else []), (rule, python[0])


def test_more_kept_moves_than_the_native_twin_holds_is_a_failure_with_a_message(generators):
    """The one place where the twin is not the slave: the Python slave keeps every move within reach
    of the shaper's last tap (here 400 samples back), the twin 256. Zero-distance moves without a
    dwell complete one per sample, so the 257th within reach fails the native run, with its
    message; up to there the two are equal. (A real cycle's moves take far longer than a sample.)"""
    parameters = {"move_count": 16, "cycle_count": 20, "shaper": "zv", "shaper_frequency": math.pi / 0.4,
                  "shaper_damping": 0.0}  # fmt: skip
    python, native = (_drive(generators[kind], parameters, [T] * 400) for kind in ("python", "native"))
    assert python["failure"] is None and python["rows"][-1][OUTPUTS.index("completed_moves")] == 320
    assert native["failure"] == "fmi2DoStep failed with status 4 (fatal).", native["failure"]
    t = float(np.cumsum([T] * 400)[254])  # the master's time of the 256th step: about 0.255 s
    assert native["log"] == [
        f"{MODEL}: at t = {t!r} s: the native twin keeps at most 256 moves within reach of the shaper's taps "
        "(the last one 400.0 samples back): more began within them"
    ]
    np.testing.assert_array_equal(native["rows"], python["rows"][: len(native["rows"])])
    assert len(native["rows"]) == 255
