"""ServoChain's C twin (fmus/native/servo_chain.c) against the pythonfmu FMU, bit for bit.

Both FMUs are built here and run through fmpy alone (no master), with the same inputs and the
same calls: every output column is compared as values and as the bits of its doubles (SPEC
section 7), at communication steps T/10, T/3, T, 2T and 5T of the default sample time T = 1 ms
(fmpy's ``simulate_fmu`` steps at ``output_interval``) and at variable steps driven through
fmpy's ``FMU2Slave``; the parameter sets take each branch of the law (the two gain conventions,
the integrator clamp, DAC widths 2, 8, 16 and 32 bits, zero gains, a sample time off the
communication grid, a late start), the inputs take the servo through tracking, saturation both
ways, a constant error that winds the integrator up, and encoder counts of both signs. The
refusals (each parameter check, a non-finite input, an input whose count overflows) carry the
same status and the same message text; a saved, serialized and restored FMU state continues
exactly as the run it was saved from.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fmus import MODELS
from fmus.servo_chain import ENCODER_RESOLUTION, TRAVEL_PER_COUNT, ServoChain
from orchestrator.builder.build import build_fmu
from orchestrator.builder.native import build_native_fmu
from orchestrator.engine.fmilog import ROUTER

T = 1e-3  # s: the default sample time
STEPS = [T / 10, T / 3, T, 2 * T, 5 * T]
STEP_IDS = ["T/10", "T/3", "T", "2T", "5T"]
OUTPUTS = ServoChain.output_names
#: pythonfmu's own line for the exception a failed slave raises (the native glue has none)
PYTHONFMU_LINE = "[Fatal] Fatal py exception encountered"
#: the binary-exact servo of tests/test_servo_chain.py: every product and quotient exact
EXACT = {
    "sample_time": 2.0**-10,
    "kp": 1.0,
    "kd": 2.0**-9,
    "ki": 0.5,
    "encoder_resolution": 1024.0,
    "travel_per_count": 2.0**-16,
}


@pytest.fixture(scope="module")
def servos(tmp_path_factory) -> dict[str, Path]:
    """The pythonfmu FMU and the native one, each extracted once (fmpy takes the folder)."""
    folder = tmp_path_factory.mktemp("native_servo_chain")
    built = {
        "python": build_fmu(MODELS["ServoChain"], folder / "python"),
        "native": build_native_fmu("ServoChain", folder / "native", 2),
    }
    return {
        kind: Path(extract(str(path), unzipdir=str(folder / f"{kind}_unzipped")))
        for kind, path in built.items()
    }


def _same(native, python, what: str) -> None:
    """Equal values and equal bits (a -0.0 is not a 0.0), in float64 (the counts are exact in it)."""
    native, python = np.asarray(native, dtype=np.float64), np.asarray(python, dtype=np.float64)
    np.testing.assert_array_equal(native, python, err_msg=what)
    np.testing.assert_array_equal(native.view(np.uint64), python.view(np.uint64), err_msg=f"{what} (bits)")


def _same_runs(native: np.ndarray, python: np.ndarray, what: str) -> None:
    assert native.dtype.names == python.dtype.names, what
    for name in python.dtype.names:
        _same(native[name], python[name], f"{what}: {name}")


def _both(servos, **arguments) -> tuple[np.ndarray, np.ndarray]:
    """simulate_fmu on the native FMU and the Python one, the same arguments."""
    return tuple(simulate_fmu(str(servos[kind]), **arguments) for kind in ("native", "python"))


def _inputs(start: float = 0.0, stop: float = 0.3) -> np.ndarray:
    """Command and angle that take the servo through its regimes, sampled every 0.1 ms from
    ``start`` (fmpy interpolates between the rows):

    - to 60 ms: a ramp of the command that the angle follows 2 ms behind (a small error);
    - 60-120 ms: the command 5 mm ahead (340 counts: the DAC saturates at its top);
    - 120-180 ms: 5 mm behind (saturates at its bottom);
    - 180-260 ms: a constant error of 3 counts (the integral term grows, to its clamp if small);
    - 260-300 ms: the angle swinging through zero at 50 Hz with the command at zero.
    """
    per_radian = TRAVEL_PER_COUNT * ENCODER_RESOLUTION  # m of command per rad of theta, the default chain
    s = np.round(np.arange(0.0, stop + 1e-9, 1e-4), 10)
    ramp = 2e-3 * np.minimum(s, 0.06) / 0.06
    command = np.where(s < 0.06, ramp, 2e-3)
    theta = 2e-3 * np.clip(s - 0.002, 0.0, 0.06) / 0.06 / per_radian
    command = np.where((s >= 0.06) & (s < 0.12), command + 5e-3, command)
    command = np.where((s >= 0.12) & (s < 0.18), command - 5e-3, command)
    command = np.where((s >= 0.18) & (s < 0.26), command + 3 * TRAVEL_PER_COUNT, command)
    swing = (s >= 0.26) & (s <= stop)
    command = np.where(swing, 0.0, command)
    theta = np.where(swing, 0.05 * np.sin(2 * np.pi * 50 * (s - 0.26)), theta)
    table = np.zeros(
        len(s), dtype=[("time", np.float64), ("position_command", np.float64), ("theta", np.float64)]
    )
    table["time"], table["position_command"], table["theta"] = start + s, command, theta
    return table


INPUTS = _inputs()

# --- fmpy's simulate_fmu -------------------------------------------------------------------------


def test_the_defaults_are_the_python_ones(servos):
    native, python = _both(servos)  # the DefaultExperiment: 0 to 2 s at 1 ms, the inputs at 0
    _same_runs(native, python, "defaults")
    assert python["time"][-1] == 2.0 and len(python) > 500


PARAMETERS = {
    "defaults": {},
    "textbook": {"gain_convention": "textbook", "kp": 80.0, "kd": 0.5, "ki": 3000.0},
    "integrator clamp": {"ki": 60.0, "integrator_limit": 400.0},
    "no integrator": {"integrator_limit": 0.0},
    "2-bit DAC": {"dac_bits": 2},
    "8-bit DAC": {"dac_bits": 8},
    "32-bit DAC": {"dac_bits": 32, "kp": 2.0e5},
    "zero gains": {"kp": 0.0, "kd": 0.0, "ki": 0.0},
    "sample time 0.7 ms": {"sample_time": 7e-4, "kd": 0.3},
    "other chain": {
        "dac_gain": 1e-3,
        "amplifier_gain": 2.0,
        "torque_constant": 0.5,
        "encoder_resolution": 1000.0,
        "travel_per_count": 1e-5,
    },
}


@pytest.mark.parametrize("parameters", list(PARAMETERS.values()), ids=list(PARAMETERS))
@pytest.mark.parametrize("h", STEPS, ids=STEP_IDS)
def test_with_inputs_every_parameter_set_and_step_is_the_python_one(servos, parameters, h):
    native, python = _both(servos, stop_time=0.3, output_interval=h, input=INPUTS, start_values=parameters)
    _same_runs(native, python, f"h = {h!r}, {parameters}")
    assert len(python) == round(0.3 / h) + 1


def test_the_inputs_reach_every_regime(servos):
    """The inputs above do what they are for (the defaults at T, and the clamp's parameters)."""
    run = simulate_fmu(str(servos["native"]), stop_time=0.3, output_interval=T, input=INPUTS)
    assert run["dac_counts"].max() == 32767 and run["dac_counts"].min() == -32768, "saturation both ways"
    assert run["encoder_counts"].min() < 0 < run["encoder_counts"].max(), "counts of both signs"
    clamp = simulate_fmu(
        str(servos["native"]),
        stop_time=0.3,
        output_interval=T,
        input=INPUTS,
        start_values=PARAMETERS["integrator clamp"],
    )
    wound = (clamp["time"] >= 0.23) & (clamp["time"] < 0.26)
    error = clamp["error_counts"][wound]
    assert np.all(error == error[0]) and 3.0 < error[0] < 3.5, "a constant error of about 3 counts"
    # no change of the error: u = 4 KP e + the integral term, at its clamp of 400 counts
    assert np.all(np.abs(clamp["dac_counts"][wound] - (4 * 320.0 * error + 400.0)) <= 0.5), "the clamp holds"


@pytest.mark.parametrize("h", [T / 3, T, 5 * T], ids=["T/3", "T", "5T"])
def test_a_late_start_is_the_python_one(servos, h):
    start = 1e6 + 0.25e-3  # s: the sample instants and the master's times carry rounding of 1e6
    native, python = _both(
        servos, start_time=start, stop_time=start + 0.1, output_interval=h, input=_inputs(start, stop=0.1)
    )  # fmpy's inputs are slow at 1e6 s: 0.1 s of them
    _same_runs(native, python, f"start {start!r}, h = {h!r}")


# --- fmpy's FMU2Slave, driven call by call --------------------------------------------------------

_KEPT = []  # the callbacks of every instance, kept for the process (an instance left after fmi2Fatal)


def _open(folder: Path, messages: list, parameters: dict, start_time: float = 0.0):
    """An instance in initialization mode with the parameters set; its variables by name."""
    description = read_model_description(str(folder))
    variables = {v.name: v for v in description.modelVariables}
    fmu = FMU2Slave(
        guid=description.guid, unzipDirectory=str(folder), modelIdentifier="ServoChain", instanceName="servo"
    )
    ROUTER.register()  # the router's callback behind fmpy's proxy (simulate_fmu may have replaced it)
    callbacks, _, _ = ROUTER.callbacks(messages)
    _KEPT.append(callbacks)
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=start_time)
    fmu.enterInitializationMode()
    for name, value in parameters.items():
        reference = [variables[name].valueReference]
        if isinstance(value, str):
            fmu.setString(reference, [value])
        elif isinstance(value, int):
            fmu.setInteger(reference, [value])
        else:
            fmu.setReal(reference, [value])
    return fmu, variables


def _outputs(fmu, variables) -> list[float]:
    """Every output, in the description's order (counts as floats: exact)."""
    row = []
    for name in OUTPUTS:
        v = variables[name]
        row.append((fmu.getReal if v.type == "Real" else fmu.getInteger)([v.valueReference])[0])
    return [float(x) for x in row]


def _step(fmu, variables, t: float, h: float, command: float, theta: float) -> list[float]:
    fmu.setReal(
        [variables["position_command"].valueReference, variables["theta"].valueReference], [command, theta]
    )
    fmu.doStep(t, h)
    return _outputs(fmu, variables)


def _drive(
    folder: Path,
    parameters: dict,
    calls: list,
    start_time: float = 0.0,
    save_at: int | None = None,
    serialize: bool = False,
    tune: dict | None = None,
) -> tuple[list, list]:
    """Run one instance through ``calls`` ((h, command, theta) each, the time added up from
    ``start_time`` as a master does); the outputs in initialization mode and after each step, and
    the log. With ``save_at``, the state saved before that call (serialized if asked) is restored
    after the run, which goes on from it a second time. ``tune``: {k: {gain: value}}, set before
    call k (the tunable gains, during the run)."""
    messages = []
    fmu, variables = _open(folder, messages, parameters, start_time)
    rows = [_outputs(fmu, variables)]  # in initialization mode: computed from the parameters
    fmu.exitInitializationMode()
    t, saved = start_time, None
    for k, (h, command, theta) in enumerate(calls):
        for name, value in (tune or {}).get(k, {}).items():
            fmu.setReal([variables[name].valueReference], [value])
        if k == save_at:
            state = fmu.getFMUstate()
            if serialize:
                saved = (t, fmu.serializeFMUstate(state))
                fmu.freeFMUstate(state)
            else:
                saved = (t, state)
        rows.append(_step(fmu, variables, t, h, command, theta))
        t += h
    if saved is not None:
        t, state = saved[0], fmu.deSerializeFMUstate(saved[1]) if serialize else saved[1]
        fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
        for h, command, theta in calls[save_at:]:
            rows.append(_step(fmu, variables, t, h, command, theta))
            t += h
    fmu.terminate()
    fmu.freeInstance()
    return rows, messages


def _variable_calls(seed: int, n: int, counts_per_radian: float, metres_per_count: float) -> list:
    """Variable steps (below, at and above T, a hair either side of T, a tiny one) and inputs
    whose counts fall on halves, next to halves and on integers, of both signs."""
    rng = np.random.default_rng(seed)
    steps = rng.choice(
        [0.1 * T, 0.37 * T, T, 1.6 * T, 2 * T, 4.3 * T, T * (1 - 1e-13), T * (1 + 1e-13), 1e-13], n
    )
    halves = np.array([0.5, 2.5, -2.5, 12.5, -7.5, 0.49999999999999994, -0.49999999999999994, 3.0, 8.6, 0.0])
    theta = (rng.choice(halves, n) + rng.integers(-40, 40, n)) / counts_per_radian
    command = (rng.choice(halves, n) * 4 + rng.integers(-60, 60, n)) * metres_per_count
    return [(float(h), float(c), float(x)) for h, c, x in zip(steps, command, theta, strict=True)]


@pytest.mark.parametrize(
    ("parameters", "start_time"),
    [({}, 0.0), (EXACT, 0.0), ({**EXACT, "gain_convention": "textbook", "ki": 256.0}, 0.0), ({}, 86400.0)],
    ids=["defaults", "exact galil", "exact textbook", "from one day"],
)
def test_variable_steps_are_the_python_ones(servos, parameters, start_time):
    resolution = parameters.get("encoder_resolution", ENCODER_RESOLUTION)
    calls = _variable_calls(5, 400, resolution, parameters.get("travel_per_count", TRAVEL_PER_COUNT))
    native, python = (_drive(servos[kind], parameters, calls, start_time) for kind in ("native", "python"))
    _same(native[0], python[0], f"variable steps, {parameters}")
    assert native[1] == python[1], "the same log"
    assert len(native[1]) == 1 and "[Warning] servo: communication step " in native[1][0], "said once"


def test_a_non_finite_input_between_sample_instants_is_not_sampled(servos):
    calls = [(T / 10, 1e-4, 0.01)] * 12
    calls[3:6] = [(T / 10, math.nan, math.inf)] * 3  # within (0, T): no sample instant
    native, python = (_drive(servos[kind], {}, calls) for kind in ("native", "python"))
    _same(native[0], python[0], "a NaN between the instants")
    assert native[1] == python[1] == []


def test_counts_beyond_32_bits_are_pythonfmus_integers(servos):
    """An encoder count past 2^31: the Integer port gives it modulo 2^32 as pythonfmu's getInteger
    (static_cast of PyLong_AsLong) does, measured_position the whole count."""
    calls = [(T, 0.0, 1e7), (T / 2, 0.0, -4e9), (T / 2, 0.0, -4e9), (2 * T, 1.0, 3.3e9)]
    native, python = (_drive(servos[kind], {}, calls) for kind in ("native", "python"))
    _same(native[0], python[0], "counts beyond 32 bits")
    assert native[0][1][1] == 6366200000 - 2**32 and native[0][1][6] == 6366200000 * TRAVEL_PER_COUNT


@pytest.mark.parametrize("serialize", [False, True], ids=["state", "serialized state"])
def test_a_restored_state_continues_bit_for_bit(servos, serialize):
    calls = _variable_calls(8, 300, ENCODER_RESOLUTION, TRAVEL_PER_COUNT)
    calls[:150] = [(h if h <= T else T / 3, c, x) for h, c, x in calls[:150]]  # no step > T before the save
    runs = {
        kind: _drive(servos[kind], {"ki": 20.0}, calls, save_at=150, serialize=serialize)
        for kind in ("native", "python")
    }
    rows, log = runs["native"]
    _same(rows[301:], rows[151:301], "the continuation after the restore")
    _same(rows, runs["python"][0], "the native run, the Python one")
    assert log == runs["python"][1] and len(log) == 2, "the warning once in each continuation"


# --- the tunable gains ---------------------------------------------------------------------------


def test_the_gains_are_tunable_with_their_lower_bound_in_both_descriptions(servos):
    for kind in ("native", "python"):
        variables = {v.name: v for v in read_model_description(str(servos[kind])).modelVariables}
        tunable = sorted(name for name, v in variables.items() if v.variability == "tunable")
        assert tunable == ["kd", "ki", "kp"], kind
        assert [float(variables[name].min) for name in ("kp", "kd", "ki")] == [0.0, 0.0, 0.0], kind
        assert variables["sample_time"].variability == "fixed", kind


@pytest.mark.parametrize(
    "parameters", [{}, {"gain_convention": "textbook", "kp": 80.0, "kd": 0.5, "ki": 3000.0}],
    ids=["galil", "textbook"],
)  # fmt: skip
def test_a_gain_set_mid_run_acts_from_the_next_step_as_in_python(servos, parameters):
    """kd doubled before step 60 (at T), kp and ki changed before step 140 (a step of 2T, and one
    of T/3 before it): from the next step on, the same rows in both twins, and not the untuned ones."""
    # an error of -2 to 2 counts, changing at every step: the derivative term acts, the DAC mostly
    # not saturated
    per_radian = TRAVEL_PER_COUNT * ENCODER_RESOLUTION
    calls = [(T, (k % 5 - 2) * TRAVEL_PER_COUNT + 1e-7 * k, 1e-7 * k / per_radian) for k in range(200)]
    calls[139], calls[140] = (T / 3, *calls[139][1:]), (2 * T, *calls[140][1:])
    kd = parameters.get("kd", 0.96)
    tune = {60: {"kd": 2 * kd}, 140: {"kp": 150.0, "ki": 0.0}}
    native, python = (_drive(servos[kind], parameters, calls, tune=tune) for kind in ("native", "python"))
    _same(native[0], python[0], f"tuned mid-run, {parameters}")
    assert native[1] == python[1]
    untuned, _ = _drive(servos["native"], parameters, calls)
    _same(native[0][:61], untuned[:61], "before the change")  # rows[k + 1]: after step k
    dac = OUTPUTS.index("dac_counts")
    assert native[0][61][dac] != untuned[61][dac], "kd acts at the first step after it was set"
    assert [row[dac] for row in native[0][141:]] != [row[dac] for row in untuned[141:]]


def test_a_bad_gain_set_mid_run_fails_the_next_step_as_in_python(servos):
    calls = [(T, 1e-4 * k, 0.0) for k in range(6)]
    tune = {3: {"kd": -1.0, "ki": math.nan}}
    runs = {}
    for kind in ("native", "python"):
        messages = []
        fmu, variables = _open(servos[kind], messages, {})
        fmu.exitInitializationMode()
        for k, (h, command, theta) in enumerate(calls):
            for name, value in tune.get(k, {}).items():
                fmu.setReal([variables[name].valueReference], [value])
            try:
                _step(fmu, variables, k * h, h, command, theta)
            except FMICallException as refused:
                runs[kind] = (k, refused.status, [m for m in messages if not m.startswith(PYTHONFMU_LINE)])
                break
    assert (
        runs["native"]
        == runs["python"]
        == (
            3,
            4,
            [
                "[Error] servo: at t = 0.003 s: parameter kd = -1.0 is out of range: it must be >= 0.0",
                "[Error] servo: at t = 0.003 s: parameter ki = nan is not a finite number: it must be a "
                "finite number >= 0.0",
            ],
        )
    )


# --- refusals -----------------------------------------------------------------------------------


def _refusal(folder: Path, parameters: dict, calls: list) -> tuple[str, int, list]:
    """Where an instance is refused (exitInitializationMode or doStep k), its status, its log
    (the slave's messages; not pythonfmu's own line). fmi2Fatal: no further call, not even
    fmi2FreeInstance (FMI 2.0, 2.1.3)."""
    messages = []
    fmu, variables = _open(folder, messages, parameters)
    where = "exitInitializationMode"
    try:
        fmu.exitInitializationMode()
        for k, (h, command, theta) in enumerate(calls):
            where = f"doStep {k}"
            _step(fmu, variables, k * h, h, command, theta)
    except FMICallException as refused:
        return (
            where,
            refused.status,
            [m for m in messages if not m.startswith(PYTHONFMU_LINE)],
        )
    fmu.terminate()
    fmu.freeInstance()
    return "none", 0, messages


@pytest.mark.parametrize(
    ("parameters", "expected"),
    [
        ({"sample_time": 0.0}, "parameter sample_time = 0.0 is out of range: it must be > 0.0"),
        (
            {"sample_time": math.nan},
            "parameter sample_time = nan is not a finite number: it must be a finite number > 0.0",
        ),
        ({"kp": -1e-300}, "parameter kp = -1e-300 is out of range: it must be >= 0.0"),
        ({"kd": -0.96}, "parameter kd = -0.96 is out of range: it must be >= 0.0"),
        ({"ki": math.inf}, "parameter ki = inf is not a finite number: it must be a finite number >= 0.0"),
        (
            {"integrator_limit": -math.inf},
            "parameter integrator_limit = -inf is not a finite number: it must be a finite number >= 0.0",
        ),
        ({"dac_gain": 0.0}, "parameter dac_gain = 0.0 is out of range: it must be > 0.0"),
        (
            {"amplifier_gain": -1.4285714285714286},
            "parameter amplifier_gain = -1.4285714285714286 is out of range: it must be > 0.0",
        ),
        ({"torque_constant": -0.0}, "parameter torque_constant = -0.0 is out of range: it must be > 0.0"),
        ({"encoder_resolution": 0.0}, "parameter encoder_resolution = 0.0 is out of range: it must be > 0.0"),
        (
            {"travel_per_count": -1.5e-05},
            "parameter travel_per_count = -1.5e-05 is out of range: it must be > 0.0",
        ),
        ({"gain_convention": "pid"}, "parameter gain_convention = 'pid' is not one of 'galil', 'textbook'"),
        (
            {"gain_convention": "Galil's"},
            "parameter gain_convention = \"Galil's\" is not one of 'galil', 'textbook'",
        ),
        ({"gain_convention": ""}, "parameter gain_convention = '' is not one of 'galil', 'textbook'"),
        ({"dac_bits": 1}, "parameter dac_bits = 1 is out of range: it must be in [2, 32]"),
        ({"dac_bits": 33}, "parameter dac_bits = 33 is out of range: it must be in [2, 32]"),
        (
            {"dac_bits": -2147483648},
            "parameter dac_bits = -2147483648 is out of range: it must be in [2, 32]",
        ),
    ],
    ids=lambda x: "" if isinstance(x, str) else ",".join(f"{k}={v!r}" for k, v in x.items()),
)
def test_a_bad_parameter_is_the_python_refusal(servos, parameters, expected):
    native, python = (_refusal(servos[kind], parameters, []) for kind in ("native", "python"))
    assert native == python == ("exitInitializationMode", 4, [f"[Error] servo: {expected}"])


def test_every_bad_parameter_is_said_in_the_python_order(servos):
    parameters = {
        "dac_bits": 40,
        "gain_convention": "PID",
        "travel_per_count": 0.0,
        "kp": -1.0,
        "sample_time": -1e-3,
    }
    native, python = (_refusal(servos[kind], parameters, []) for kind in ("native", "python"))
    assert native == python and [m.split(" = ")[0] for m in native[2]] == [
        "[Error] servo: parameter sample_time",
        "[Error] servo: parameter kp",
        "[Error] servo: parameter travel_per_count",
        "[Error] servo: parameter gain_convention",
        "[Error] servo: parameter dac_bits",
    ]


@pytest.mark.parametrize(
    ("parameters", "calls", "expected"),
    [
        (
            {},
            [(T, math.nan, 0.0)],
            "input position_command = nan m, theta = 0.0 rad at t = 0.0 s: inputs must be finite numbers",
        ),
        (
            {},
            [(T, 1e-3, 0.0)] * 3 + [(T, 1e-3, math.inf)],
            "input position_command = 0.001 m, theta = inf rad at t = 0.003 s: inputs must be finite numbers",
        ),
        (
            {},
            [(2 * T, -math.inf, -math.inf)],
            "input position_command = -inf m, theta = -inf rad at t = 0.0 s: inputs must be finite numbers",
        ),
        # finite inputs whose count is not: math.floor raises, RobotrackSlave.do_step words it
        ({}, [(T, 0.0, 1e306)], "at t = 0.0 s: OverflowError: cannot convert float infinity to integer"),
        ({}, [(T, 1e305, 0.0)] * 2, "at t = 0.001 s: ValueError: cannot convert float NaN to integer"),
        ({"kp": 0.0}, [(T, 1e305, 0.0)], "at t = 0.0 s: ValueError: cannot convert float NaN to integer"),
        ({"ki": 0.0}, [(T, -1e305, 0.0)], "at t = 0.0 s: ValueError: cannot convert float NaN to integer"),
    ],
    ids=[
        "nan command",
        "inf angle at 3 ms",
        "both -inf at 2T",
        "count overflows",
        "error inf twice",
        "0 * inf proportional",
        "0 * inf integral",
    ],
)
def test_a_non_finite_input_or_count_is_the_python_failure(servos, parameters, calls, expected):
    native, python = (_refusal(servos[kind], parameters, calls) for kind in ("native", "python"))
    assert native == python == (f"doStep {len(calls) - 1}", 4, [f"[Error] servo: {expected}"])
