"""The native CompliantTrackPlant (fmus/native/compliant_track_plant.c) against its Python twin, bit for bit.

Both FMUs are built here (the pythonfmu one by ``orchestrator.builder.build``, the native one by
``orchestrator.builder.native``) and run through fmpy with the same calls; every output column of the
native run must equal the Python run's exactly (``np.testing.assert_array_equal``): the C twin
performs the same floating-point operations in the same order, so any difference is a defect.

The torque profile takes the track through its regimes: at rest (stuck, quiet), held below the
breakaway torque, broken away and accelerated (the belt rings the motor side through zero speed),
braked to a stop and reversed, coasting to a stop with the arm swinging, held just under the
breakaway, driven by a sine around zero (stick/slip back and forth), reversed again. The
parameter sets cover every branch of the model: stiff and soft belt and arm, no damping at all,
Coulomb friction above the static friction (the breakaway bound is the Coulomb value), static
above Coulomb, no friction (no event search), a moving start. A variable step of 40 sizes
replayed in shuffled orders covers the propagator cache (more sizes than its 32 entries: entries
are evicted and rebuilt) and a zero step.
"""

import math

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

import fmus
from orchestrator.builder.build import build_fmu
from orchestrator.builder.native import build_native_fmu
from orchestrator.engine.fmilog import ROUTER, readable

pytestmark = pytest.mark.fmu

MODEL = "CompliantTrackPlant"
T = 1e-3  # s, the DefaultExperiment's step
KINDS = ("python", "native")
#: instances left after fmi2Fatal (no further call is made on them) and their log callbacks
_LEFT = []


@pytest.fixture(scope="module")
def fmu_pair(tmp_path_factory) -> dict:
    """Both FMUs of the model: kind -> (FMU path, unzipped folder, model description)."""
    folder = tmp_path_factory.mktemp("native_compliant_track_plant")
    paths = {
        "python": build_fmu(fmus.MODELS[MODEL], folder / "python"),
        "native": build_native_fmu(MODEL, folder / "native", 2),
    }
    return {
        kind: (
            path,
            extract(str(path), unzipdir=str(folder / f"{kind}_unzipped")),
            read_model_description(path),
        )
        for kind, path in paths.items()
    }


def _profile() -> np.ndarray:
    """The torque input table [s, N.m] (fmpy interpolates linearly; a repeated time is a step)."""
    time = [0.0, 0.05, 0.05, 0.12, 0.12, 0.3, 0.3, 0.45, 0.45, 0.55, 0.55, 0.6]
    torque = [0.0, 0.0, 0.05, 0.05, 0.3, 0.3, -0.3, -0.3, 0.0, 0.0, 0.07, 0.07]
    sine = np.linspace(0.6, 0.8, 41)  # 15 Hz around zero, peaks above the 0.0746 N.m breakaway
    time += list(sine)
    torque += list(0.12 * np.sin(2.0 * np.pi * 15.0 * (sine - 0.6)))
    time += [0.8, 0.9, 0.9, 1.0]
    torque += [-0.2, -0.2, 0.0, 0.0]
    table = np.zeros(len(time), dtype=[("time", np.float64), ("torque", np.float64)])
    table["time"], table["torque"] = time, torque
    return table


PROFILE = _profile()
STOP = 1.0  # s, the profile's length

PARAMETERS = {
    "defaults": {},
    "undamped": {"belt_damping": 0.0, "arm_damping": 0.0, "damping": 0.0},
    "stiff": {"belt_stiffness": 3.3e8, "arm_stiffness": 2.0e6},  # 10x the frequencies: 18 cells per T
    "soft": {"belt_stiffness": 3.3e4, "arm_stiffness": 197.0},  # 1/10 the frequencies: 1 cell per T
    "coulomb_above_static": {"coulomb_friction": 0.1, "static_friction": 0.05},
    "static_above_coulomb": {"coulomb_friction": 0.05, "static_friction": 0.12},
    "frictionless": {"coulomb_friction": 0.0, "static_friction": 0.0},
    "moving_start": {"theta_start": 0.3, "omega_start": -5.0},
}


def _assert_same(python: np.ndarray, native: np.ndarray) -> None:
    assert python.dtype.names == native.dtype.names
    for name in python.dtype.names:
        np.testing.assert_array_equal(native[name], python[name], err_msg=name)


def _simulate_both(fmu_pair, **options) -> dict:
    return {kind: simulate_fmu(str(fmu_pair[kind][0]), **options) for kind in KINDS}


def test_defaults_equal_the_python_twin(fmu_pair):
    runs = _simulate_both(fmu_pair)  # the DefaultExperiment: 2 s, torque 0
    assert len(runs["native"]) == 1001  # fmpy's output interval, 2 ms, is its step
    _assert_same(runs["python"], runs["native"])


def _profile_run(fmu_pair, step: float, parameters: dict) -> dict:
    runs = _simulate_both(
        fmu_pair, stop_time=STOP, step_size=step, output_interval=step, input=PROFILE, start_values=parameters
    )
    _assert_same(runs["python"], runs["native"])
    return runs["native"]


@pytest.mark.parametrize("step", [T / 10, T / 3, T, 2 * T, 5 * T], ids=["T/10", "T/3", "T", "2T", "5T"])
@pytest.mark.parametrize("name", ["defaults", "undamped"])
def test_the_torque_profile_at_every_step_size(fmu_pair, name, step):
    native = _profile_run(fmu_pair, step, PARAMETERS[name])
    omega = native["omega"]
    # the run went through the regimes: stuck, forwards, backwards, and reversals
    assert np.any(omega == 0.0) and np.any(omega > 0.0) and np.any(omega < 0.0)
    assert np.count_nonzero(np.diff(np.sign(omega))) > 10


@pytest.mark.parametrize("step", [T, 5 * T], ids=["T", "5T"])
@pytest.mark.parametrize(
    "name", ["stiff", "soft", "coulomb_above_static", "static_above_coulomb", "frictionless", "moving_start"]
)
def test_the_torque_profile_with_other_parameters(fmu_pair, name, step):
    native = _profile_run(fmu_pair, step, PARAMETERS[name])
    moving = native["omega"][native["time"] > 0.13]  # after the breakaway at 0.12 s
    if name == "frictionless":
        assert np.all(moving != 0.0)  # nothing holds it: it never sticks
    else:
        assert np.any(moving == 0.0)


# --- driving both FMUs call by call ---------------------------------------------------------------


class _Instance:
    """An FMU2Slave of one kind, instantiated with logging into ``messages``."""

    def __init__(self, fmu_pair, kind: str, name: str = "plant", messages=None):
        path, unzipped, description = fmu_pair[kind]
        self.fmu = FMU2Slave(
            guid=description.guid,
            unzipDirectory=unzipped,
            modelIdentifier=description.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.messages = [] if messages is None else messages
        ROUTER.register()
        callbacks, _, self.key = ROUTER.callbacks(self.messages)
        self.callbacks = callbacks
        self.fmu.instantiate(callbacks=callbacks, loggingOn=True)
        self.vr = {v.name: v.valueReference for v in description.modelVariables}
        self.output_names = [v.name for v in description.modelVariables if v.causality == "output"]
        self.outputs = [self.vr[name] for name in self.output_names]

    def initialize(self, parameters: dict) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in parameters.items():
            self.fmu.setReal([self.vr[name]], [value])
        self.fmu.exitInitializationMode()

    def read(self) -> list:
        return self.fmu.getReal(self.outputs)

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        ROUTER.release(self.key)

    def leave(self) -> None:
        """After fmi2Fatal: no further call (FMI 2.0, 2.1.3); the callbacks stay alive."""
        _LEFT.append((self.fmu, self.callbacks))


def _variable_steps() -> list:
    """40 step sizes from T/10 to 5T once (more than the 32 cached propagators: the first ones are
    evicted), then a pattern of six sizes over the rest of the profile (the evicted ones rebuilt),
    with a zero step in it."""
    sizes = [T / 10, T / 3, T, 2 * T, 5 * T] + [T * (0.15 + 0.123 * i) for i in range(35)]
    pattern = [T, 2 * T, T / 3, 5 * T, T / 10, 0.7 * T]
    steps = list(sizes)
    while sum(steps) < STOP:
        steps += pattern
        if len(steps) == len(sizes) + 20 * len(pattern):
            steps.append(0.0)  # not a step: the state stays (step_compliant_track: not h > 0)
    return steps


STEPS = _variable_steps()


def _torque(t: float) -> float:
    return float(np.interp(t, PROFILE["time"], PROFILE["torque"]))


def _drive(instance: _Instance, steps: list, t: float = 0.0) -> tuple:
    """Set the profile's torque, step, read every output, for each step; the rows and the end time."""
    rows = []
    for h in steps:
        instance.fmu.setReal([instance.vr["torque"]], [_torque(t)])
        instance.fmu.doStep(t, h)
        rows.append(instance.read())
        t += h
    return rows, t


@pytest.mark.parametrize("name", ["defaults", "undamped", "stiff", "coulomb_above_static"])
def test_a_variable_step_equals_the_python_twin(fmu_pair, name):
    assert len(set(STEPS) - {0.0}) == 41  # more step sizes than the 32 cached propagators
    rows = {}
    for kind in KINDS:
        instance = _Instance(fmu_pair, kind)
        instance.initialize(PARAMETERS[name])
        rows[kind] = np.array([instance.read()] + _drive(instance, STEPS)[0])
        instance.free()
    for column, output in enumerate(instance.output_names):
        np.testing.assert_array_equal(rows["native"][:, column], rows["python"][:, column], err_msg=output)
    omega = rows["native"][:, instance.output_names.index("omega")]
    assert np.any(omega == 0.0) and np.any(omega > 0.0) and np.any(omega < 0.0)  # stuck, both ways


def test_outputs_read_in_initialization_mode_equal_the_python_twin(fmu_pair):
    values = {}
    for kind in KINDS:
        instance = _Instance(fmu_pair, kind)
        instance.fmu.setupExperiment(startTime=0.0)
        instance.fmu.enterInitializationMode()
        instance.fmu.setReal([instance.vr["theta_start"], instance.vr["omega_start"]], [0.25, -3.0])
        during = instance.read()
        instance.fmu.exitInitializationMode()
        values[kind] = (during, instance.read())
        instance.free()
    assert values["native"] == values["python"]
    assert values["native"][0][0] == 0.25  # theta: the start, computed in initialization mode


@pytest.mark.parametrize("serialize", [False, True], ids=["state", "serialized"])
def test_fmu_state_restores_a_bit_identical_continuation(fmu_pair, serialize):
    instance = _Instance(fmu_pair, "native")
    instance.initialize(PARAMETERS["undamped"])
    half = len(STEPS) // 2
    try:
        _, t = _drive(instance, STEPS[:half])
        state = instance.fmu.getFMUstate()
        if serialize:
            serialized = instance.fmu.serializeFMUstate(state)
            instance.fmu.freeFMUstate(state)
        first, _ = _drive(instance, STEPS[half:], t)
        if serialize:
            state = instance.fmu.deSerializeFMUstate(serialized)
        instance.fmu.setFMUstate(state)
        second, _ = _drive(instance, STEPS[half:], t)
        instance.fmu.freeFMUstate(state)
    finally:
        instance.free()
    assert np.array_equal(np.array(first), np.array(second))  # bit for bit, every output, every step
    # and the continuation is the Python twin's, which ran without a restore
    python = _Instance(fmu_pair, "python")
    python.initialize(PARAMETERS["undamped"])
    reference, _ = _drive(python, STEPS)
    python.free()
    assert np.array_equal(np.array(second), np.array(reference[half:]))


# --- refusals --------------------------------------------------------------------------------------

BAD_PARAMETERS = [
    ("motor_inertia", 0.0, "parameter motor_inertia = 0.0 is out of range: it must be > 0.0"),
    ("platform_mass", -1.0, "parameter platform_mass = -1.0 is out of range: it must be > 0.0"),
    (
        "arm_mass",
        math.nan,
        "parameter arm_mass = nan is not a finite number: it must be a finite number > 0.0",
    ),
    ("belt_stiffness", -3.3e6, "parameter belt_stiffness = -3300000.0 is out of range: it must be > 0.0"),
    ("belt_damping", -1e-3, "parameter belt_damping = -0.001 is out of range: it must be >= 0.0"),
    (
        "arm_stiffness",
        math.inf,
        "parameter arm_stiffness = inf is not a finite number: it must be a finite number > 0.0",
    ),
    ("arm_damping", -0.5, "parameter arm_damping = -0.5 is out of range: it must be >= 0.0"),
    ("damping", -5e-324, "parameter damping = -5e-324 is out of range: it must be >= 0.0"),
    ("coulomb_friction", -0.1, "parameter coulomb_friction = -0.1 is out of range: it must be >= 0.0"),
    (
        "static_friction",
        -math.inf,
        "parameter static_friction = -inf is not a finite number: it must be a finite number >= 0.0",
    ),
    ("lead", 0.0, "parameter lead = 0.0 is out of range: it must be > 0.0"),
    (
        "theta_start",
        math.inf,
        "parameter theta_start = inf is not a finite number: it must be a finite number",
    ),
    (
        "omega_start",
        -math.nan,
        "parameter omega_start = nan is not a finite number: it must be a finite number",
    ),
]


def _refusal(fmu_pair, kind: str, parameters: dict) -> tuple:
    instance = _Instance(fmu_pair, kind)
    instance.fmu.setupExperiment(startTime=0.0)
    instance.fmu.enterInitializationMode()
    for name, value in parameters.items():
        instance.fmu.setReal([instance.vr[name]], [value])
    with pytest.raises(FMICallException) as refused:
        instance.fmu.exitInitializationMode()
    instance.leave()
    return refused.value.status, readable(instance.messages)


@pytest.mark.parametrize(("name", "value", "expected"), BAD_PARAMETERS, ids=[b[0] for b in BAD_PARAMETERS])
def test_a_bad_parameter_is_refused_with_the_same_message(fmu_pair, name, value, expected):
    refusals = {kind: _refusal(fmu_pair, kind, {name: value}) for kind in KINDS}
    assert refusals["native"] == refusals["python"]
    assert refusals["native"] == (4, [f"[Error] plant: {expected}"])


def test_every_bad_parameter_at_once_is_refused_with_every_message(fmu_pair):
    parameters = {name: value for name, value, _ in BAD_PARAMETERS}
    refusals = {kind: _refusal(fmu_pair, kind, parameters) for kind in KINDS}
    assert refusals["native"] == refusals["python"]
    assert refusals["native"][1] == [f"[Error] plant: {expected}" for _, _, expected in BAD_PARAMETERS]


def _failure(fmu_pair, kind: str, parameters: dict, torques: list, steps: list) -> tuple:
    """Steps until one fails: (the statuses of the failed step and the next, the log, the outputs)."""
    instance = _Instance(fmu_pair, kind)
    instance.initialize(parameters)
    t = 0.0
    for torque, h in zip(torques, steps, strict=True):
        instance.fmu.setReal([instance.vr["torque"]], [torque])
        try:
            instance.fmu.doStep(t, h)
        except FMICallException as failed:
            with pytest.raises(FMICallException) as refused:  # latched: every later step refused
                instance.fmu.doStep(t, h)
            outputs = instance.read()
            instance.leave()
            return failed.status, refused.value.status, readable(instance.messages), outputs
        t += h
    raise AssertionError(f"no step of the {kind} FMU failed")


@pytest.mark.parametrize("torque", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_a_non_finite_torque_fails_with_the_same_message(fmu_pair, torque):
    failures = {kind: _failure(fmu_pair, kind, {}, [0.3, 0.3, torque], [T, T, T]) for kind in KINDS}
    status, later, log, outputs = failures["native"]
    assert (status, later, log) == failures["python"][:3]
    assert (status, later) == (4, 2)  # fmi2Fatal, then fmi2Discard
    assert log == [f"[Error] plant: input torque = {torque!r} at t = 0.002 s is not a finite number"]
    assert all(math.isnan(x) for x in outputs) and all(math.isnan(x) for x in failures["python"][3])


@pytest.mark.parametrize(
    ("parameters", "steps", "expected"),
    [
        # an arm damping this large makes the balanced norm of A infinite: math.ceil(inf) raises
        (
            {"arm_damping": 1e308},
            [T],
            "at t = 0.0 s: OverflowError: cannot convert float infinity to integer",
        ),
        # a step this long makes h * nu infinite: the cell count cannot be an int
        ({}, [T, 1e308], "at t = 0.001 s: OverflowError: cannot convert float infinity to integer"),
        # parameters that overflowed one entry of A hung the balancing (both twins) before its
        # non-finite skip; now the cell count refuses them
        (
            {"belt_stiffness": 1e308},
            [T],
            "at t = 0.0 s: OverflowError: cannot convert float infinity to integer",
        ),
        # a mode of 1e298 1/s would take 1e295 cells a step: refused at MAX_CELLS
        (
            {"motor_inertia": 1e-300},
            [T],
            "at t = 0.0 s: ValueError: the model's fastest mode (9.815581809003035e+298 1/s) needs more than "
            "1000000 cells in a step of 0.001 s: its parameters are out of any physical range",
        ),
    ],
    ids=["arm_damping=1e308", "h=1e308", "belt_stiffness=1e308", "motor_inertia=1e-300"],
)
def test_an_exception_in_the_physics_fails_with_the_same_message(fmu_pair, parameters, steps, expected):
    torques = [0.3] * len(steps)
    failures = {kind: _failure(fmu_pair, kind, parameters, torques, steps) for kind in KINDS}
    assert failures["native"][:3] == failures["python"][:3]
    assert failures["native"][:3] == (4, 2, [f"[Error] plant: {expected}"])


@pytest.mark.slow  # the Python twin locates 10001 events in one step: about 6 s
def test_a_chattering_step_fails_with_the_same_message(fmu_pair):
    # undamped, nearly frictionless: a torque pulse leaves the motor ringing against the platform at
    # 185 Hz through zero speed, two stops (and slides on, reversed) per period: 10000 in 27 s
    parameters = {**PARAMETERS["undamped"], "coulomb_friction": 1e-7, "static_friction": 1e-7}
    failures = {kind: _failure(fmu_pair, kind, parameters, [0.3, 0.0], [T, 28.0]) for kind in KINDS}
    assert failures["native"][:3] == failures["python"][:3]
    expected = (
        "at t = 0.001 s: more than 10000 stick/slip events in one step of 28.0 s: the motor chatters; "
        "a smaller communication step resolves the events"
    )
    assert failures["native"][:3] == (4, 2, [f"[Error] plant: {expected}"])
