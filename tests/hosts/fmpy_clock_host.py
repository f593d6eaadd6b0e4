"""A master written on fmpy's FMI 3.0 API (FMU3Slave), not on robotrack's engine: the robot track
with the servo's and the trajectory generator's clocks ticked, the call sequence of FMI 3.0
Co-Simulation with event mode (FMI 3.0, section 4.2.3: event mode, input clocks).

:func:`run` takes the three native FMI 3.0 FMUs (TrajectoryGenerator, ServoChain, TrackPlant) and
the parameters of each component, and runs the default system's connections with a
communication step of ``multiple`` sample times. At each tick ``t_j = start + j * T`` the
clocked instances (servo, then trajectory generator) enter event mode, take their inputs, have
their clock set, update their discrete states and return to step mode; then every instance
steps by ``T`` (the plant from tick to tick). Rows are taken at the communication points,
before their ticks. Used by tests/test_clocks.py against robotrack's clocked master.
"""

from __future__ import annotations

import ctypes
import shutil

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3ValueReference


def _instance(path, name: str, parameters, event_mode: bool):
    description = read_model_description(str(path))
    unzipdir = extract(str(path))
    fmu = FMU3Slave(
        guid=description.guid,
        unzipDirectory=unzipdir,
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate(eventModeUsed=event_mode)
    variables = {v.name: v for v in description.modelVariables}
    for key, value in parameters.items():
        variable = variables[key]
        if variable.type == "Float64":
            fmu.setFloat64([variable.valueReference], [float(value)])
        elif variable.type == "Int32":
            fmu.setInt32([variable.valueReference], [int(value)])
        elif variable.type == "Boolean":
            fmu.setBoolean([variable.valueReference], [bool(value)])
        else:
            fmu.setString([variable.valueReference], [str(value).encode()])
    clocks = [v.valueReference for v in description.modelVariables if v.type == "Clock"]
    return fmu, {n: v.valueReference for n, v in variables.items()}, clocks, unzipdir


def run(paths, parameters, stop_time: float, multiple: int = 1) -> dict:
    """The rows of the clocked run: ``{"instance.variable": [values]}`` and ``"time"``."""
    trajectory, t_vr, t_clocks, t_dir = _instance(
        paths["TrajectoryGenerator"], "trajectory", parameters["trajectory"], True
    )
    servo, s_vr, s_clocks, s_dir = _instance(paths["ServoChain"], "servo", parameters["servo"], True)
    plant, p_vr, _, p_dir = _instance(paths["TrackPlant"], "plant", parameters["plant"], False)
    fmus = (servo, plant, trajectory)
    for fmu in fmus:
        fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)

    def exchange_servo_inputs():
        servo.setFloat64([s_vr["position_command"]], trajectory.getFloat64([t_vr["position"]]))
        servo.setFloat64([s_vr["theta"]], plant.getFloat64([p_vr["theta"]]))

    exchange_servo_inputs()
    plant.setFloat64([p_vr["torque"]], servo.getFloat64([s_vr["torque"]]))
    for fmu in fmus:
        fmu.exitInitializationMode()  # servo, trajectory: now in event mode
    intervals, qualifiers = (ctypes.c_double * 1)(), (ctypes.c_int * 1)()
    # fmpy 0.3.32's getIntervalDecimal passes its first argument on as it is: a ctypes array
    servo.getIntervalDecimal((fmi3ValueReference * 1)(*s_clocks), intervals, qualifiers)
    interval = intervals[0]

    rows = {"time": [], "plant.position": [], "servo.dac_counts": [], "servo.torque": [],
            "trajectory.position": []}  # fmt: skip

    def record(t):
        rows["time"].append(t)
        rows["plant.position"].append(plant.getFloat64([p_vr["position"]])[0])
        rows["servo.dac_counts"].append(servo.getInt32([s_vr["dac_counts"]])[0])
        rows["servo.torque"].append(servo.getFloat64([s_vr["torque"]])[0])
        rows["trajectory.position"].append(trajectory.getFloat64([t_vr["position"]])[0])

    def tick(first: bool):
        for fmu, clocks, inputs in ((servo, s_clocks, exchange_servo_inputs), (trajectory, t_clocks, None)):
            if not first:
                fmu.enterEventMode()
            if inputs:
                inputs()
            fmu.setClock(clocks, [True])
            while fmu.updateDiscreteStates()[0]:  # discreteStatesNeedUpdate
                pass
            fmu.enterStepMode()

    ticks = round(stop_time / interval)
    record(0.0)
    tick(True)
    for j in range(ticks):
        t = j * interval
        plant.setFloat64([p_vr["torque"]], servo.getFloat64([s_vr["torque"]]))
        for fmu in fmus:
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=interval)
        if (j + 1) % multiple == 0:
            record((j + 1) * interval)
        if j + 1 < ticks:
            tick(False)
    for fmu in fmus:
        fmu.terminate()
        fmu.freeInstance()
        fmu.freeLibrary()
    for folder in (t_dir, s_dir, p_dir):
        shutil.rmtree(folder, ignore_errors=True)
    return rows
