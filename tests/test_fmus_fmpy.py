"""Second tier: each built FMU simulated by fmpy, compared with the same slave run in-process."""

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
)

from fmus.servo_chain import ServoChain
from fmus.track_plant import TrackPlant
from fmus.trajectory_generator import TrajectoryGenerator
from orchestrator.engine.master import _ROUTER

T = 1e-3


def _table(time, **columns):
    dtype = [("time", np.float64)] + [(name, np.float64) for name in columns]
    table = np.zeros(len(time), dtype=dtype)
    table["time"] = time
    for name, values in columns.items():
        table[name] = values
    return table


def _in_process(cls, parameters, inputs, h, n):
    """Run the slave class itself: set inputs at t_k, step, read all outputs (fmpy's order)."""
    slave = cls(instance_name="in_process")
    for name, value in parameters.items():
        setattr(slave, name, value)
    if hasattr(slave, "setup_experiment"):
        slave.setup_experiment(0.0, None, None)
    slave.exit_initialization_mode()
    outputs = [v.name for v in slave.vars.values() if v.causality.name == "output"]
    rows = [[getattr(slave, o) for o in outputs]]
    for k in range(n):
        for name, values in inputs.items():
            setattr(slave, name, float(values[k]))
        assert slave.do_step(k * h, h)
        rows.append([getattr(slave, o) for o in outputs])
    return {o: np.array([r[i] for r in rows]) for i, o in enumerate(outputs)}


def _logger_capture(messages):
    def logger(component, instance, status, category, message):
        messages.append(message.decode())

    return logger


def test_track_plant_through_fmpy_equals_in_process(fmu_paths):
    n = 400
    rng = np.random.default_rng(7)
    # piecewise-constant torque with reversals, and stretches below the 0.0746 N.m breakaway
    torque = np.repeat(rng.uniform(-0.3, 0.3, n // 20), 20)
    torque[100:140] = 0.05
    time = np.arange(n + 1) * T
    table = _table(time, torque=np.append(torque, torque[-1]))
    result = simulate_fmu(
        str(fmu_paths["TrackPlant"]), stop_time=n * T, step_size=T, output_interval=T, input=table
    )
    reference = _in_process(TrackPlant, {}, {"torque": torque}, T, n)
    for name in ("theta", "omega", "position", "velocity"):
        np.testing.assert_allclose(result[name], reference[name], rtol=1e-12, atol=0, err_msg=name)
    assert np.any(result["omega"] == 0.0), "the torque profile should make the track stick"


@pytest.mark.parametrize("divisions", [1, 2, 10])
def test_servo_chain_through_fmpy_equals_in_process(fmu_paths, divisions):
    h = T / divisions
    n = 300 * divisions
    time = np.arange(n + 1) * h
    command = 2e-3 * np.sin(2 * np.pi * 3 * time)  # m
    theta = 0.2 * np.sin(2 * np.pi * 3 * (time - 0.004))  # rad, lagging
    table = _table(time, position_command=command, theta=theta)
    result = simulate_fmu(
        str(fmu_paths["ServoChain"]), stop_time=n * h, step_size=h, output_interval=h, input=table
    )
    reference = _in_process(ServoChain, {}, {"position_command": command, "theta": theta}, h, n)
    for name in ServoChain.output_names:
        np.testing.assert_allclose(result[name], reference[name], rtol=1e-12, atol=0, err_msg=name)
    # the outputs only change at the sample instants (zero-order hold)
    changes = np.flatnonzero(np.diff(result["dac_counts"]) != 0) + 1
    assert np.all(changes % divisions == 1 % divisions), "output changed between sample instants"


def test_trajectory_generator_through_fmpy_equals_in_process(fmu_paths):
    parameters = {"smoother_time_constant": 0.05, "distance": -0.3, "move_start": 0.1}
    n = 1500
    result = simulate_fmu(
        str(fmu_paths["TrajectoryGenerator"]),
        stop_time=n * T,
        step_size=T,
        output_interval=T,
        start_values=parameters,
    )
    reference = _in_process(TrajectoryGenerator, parameters, {}, T, n)
    for name in ("position", "velocity", "acceleration", "done"):
        np.testing.assert_allclose(result[name], reference[name], rtol=1e-12, atol=0, err_msg=name)
    np.testing.assert_array_equal(result["time"], np.arange(n + 1) * T)


def _instance(path, name="x", messages=None):
    """A plain fmpy FMU2Slave, initialised; log messages go to ``messages`` if given.

    The callbacks come from the master's process-wide log router: fmpy's native logger proxy
    holds one callback for the whole process, and a callback freed after a test (while an FMU
    left after fmi2Fatal, or the next test's FMU, may still log) would crash the process.
    """
    md = read_model_description(str(path))
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    _ROUTER.register()
    callbacks, _, _ = _ROUTER.callbacks(messages)
    _KEPT.append(callbacks)  # an instance left after fmi2Fatal keeps pointing at them
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v for v in md.modelVariables}


_KEPT = []


def _outputs(fmu, variables):
    values = []
    for v in variables.values():
        if v.causality == "output":
            getter = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[v.type]
            values.append(getter([v.valueReference])[0])
    return values


@pytest.mark.parametrize("name", ["TrackPlant", "ServoChain", "TrajectoryGenerator"])
@pytest.mark.parametrize("serialize", [False, True])
def test_fmu_state_restores_a_bit_identical_continuation(fmu_paths, name, serialize):
    fmu, variables = _instance(fmu_paths[name])
    inputs = [v for v in variables.values() if v.causality == "input"]

    def run(k0, k1):
        trace = []
        for k in range(k0, k1):
            for v in inputs:  # deterministic inputs that move the plant and the servo
                fmu.setReal([v.valueReference], [0.3 * np.sin(0.05 * k) + 1e-3 * k])
            fmu.doStep(k * T, T)
            trace.append(_outputs(fmu, variables))
        return trace

    try:
        run(0, 150)
        state = fmu.getFMUstate()
        if serialize:
            serialized = fmu.serializeFMUstate(state)
            fmu.freeFMUstate(state)
        first = run(150, 300)
        if serialize:
            state = fmu.deSerializeFMUstate(serialized)
        fmu.setFMUstate(state)
        second = run(150, 300)
        fmu.freeFMUstate(state)
    finally:
        fmu.terminate()
        fmu.freeInstance()
    assert first == second  # bit-identical, every output, every step


@pytest.mark.parametrize(
    ("name", "values", "expected"),
    [
        ("TrackPlant", {"inertia": -1.0}, "parameter inertia = -1.0 is out of range: it must be > 0.0"),
        (
            "TrackPlant",
            {"static_friction": float("nan")},
            "parameter static_friction = nan is not a finite number: it must be a finite number >= 0.0",
        ),
        ("ServoChain", {"sample_time": 0.0}, "parameter sample_time = 0.0 is out of range: it must be > 0.0"),
        (
            "ServoChain",
            {"gain_convention": "pid"},
            "parameter gain_convention = 'pid' is not one of 'galil', 'textbook'",
        ),
        (
            "TrajectoryGenerator",
            {"max_jerk": 0.0},
            "parameter max_jerk = 0.0 is out of range: it must be > 0.0",
        ),
        (
            "TrajectoryGenerator",
            {"smoother_time_constant": -0.05},
            "parameter smoother_time_constant = -0.05 is out of range: it must be >= 0.0",
        ),
    ],
)
def test_bad_parameters_are_refused_at_initialization_with_a_message(fmu_paths, name, values, expected):
    messages = []
    # pythonfmu 0.7.0 turns any Python exception into fmi2Fatal; the message is logged first
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 4"):
        simulate_fmu(
            str(fmu_paths[name]),
            stop_time=0.01,
            start_values=values,
            logger=_logger_capture(messages),
            debug_logging=True,
        )
    assert any(expected in m for m in messages), messages


@pytest.mark.parametrize(
    ("name", "inputs", "expected"),
    [
        ("TrackPlant", {"torque": float("nan")}, "input torque = nan at t = 0.0 s is not a finite number"),
        ("ServoChain", {"theta": float("inf")}, "inputs must be finite numbers"),
        ("CompliantTrackPlant", {"torque": float("-inf")}, "input torque = -inf at t = 0.0 s"),
    ],
)
def test_a_non_finite_input_is_fatal_with_a_message(fmu_paths, name, inputs, expected):
    messages = []
    fmu, variables = _instance(fmu_paths[name], messages=messages)
    for key, value in inputs.items():
        fmu.setReal([variables[key].valueReference], [value])
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 4") as refused:
        fmu.doStep(0.0, T)
    assert refused.value.status == 4  # fmi2Fatal: every importer measured here stops on it
    # no further call after fmi2Fatal (FMI 2.0, 2.1.3), fmi2FreeInstance included
    assert any(expected in m for m in messages), messages


@pytest.mark.parametrize("step", [2e-3, 5e-3, 0.3e-3, 1e-3 / 3])
def test_the_servo_takes_any_communication_step(fmu_paths, step):
    fmu, variables = _instance(fmu_paths["ServoChain"])
    vr = {name: variables[name].valueReference for name in ("position_command", "dac_counts")}
    try:
        fmu.setReal([vr["position_command"]], [0.5e-3])
        n = round(20e-3 / step)
        for k in range(n):
            fmu.doStep(k * step, step)
        # a constant error of 34 counts: the integral term has grown with every sample taken
        assert fmu.getInteger([vr["dac_counts"]])[0] > 0
    finally:
        fmu.terminate()
        fmu.freeInstance()
