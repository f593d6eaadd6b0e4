"""robotrack's master on FMI 3.0 FMUs, alone and mixed with FMI 2.0, in a process of its own.

    python fmi3_master.py JOB OUTPUT

PythonFMU3 FMUs can abort the process at exit (SPEC section 6), so they are loaded here, never in
the test process; this process writes its results, flushes and leaves with ``os._exit(0)``.
JOB:

- ``runs``: every case of :func:`cases` with its FMI 3.0 FMUs; OUTPUT.npz holds each run's rows
  (``<case>`` or ``<case>:<i>`` for the runs of one simulator), the test computes the same cases
  on the FMI 2.0 FMUs and compares them bit for bit;
- ``errors``: a bad parameter of an FMI 3.0 FMU, alone and within a simulator that runs again
  afterwards; OUTPUT.json holds the error's text and fields, and whether the next run's rows are
  those of a fresh run;
- ``plain-start``: FMI 3.0 FMUs with PythonFMU3's plain binary (no loader: ``$PLAIN_FMI3``) from
  a start time of 0.5 s; OUTPUT.json holds the refusal;
- ``state``: FMU state get/set and serialise/deserialise on each FMI 3.0 FMU through fmpy's
  FMU3Slave; OUTPUT.json says, per model and way, whether the continuation after the restore is
  the original continuation bit for bit.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from orchestrator import Component, Experiment, Simulator, default_system, simulate

T = 1e-3  # s, the servo's sample time


def twin(model: str) -> Path:
    """The FMI 3.0 FMU of a built-in model, in the build folder (built where needed)."""
    from orchestrator.builder.build3 import ensure_built

    return ensure_built(None, [model])[model]


def cases(fmi3: bool) -> dict:
    """name -> (system, experiment, fmi_version, parameter sets of a simulator's runs or None).

    With ``fmi3`` the components marked 3 below are FMI 3.0 FMUs, else every one is FMI 2.0: the
    same system, the reference.
    """

    def mixed(system, versions):
        for name, version in versions.items():
            component = system.component(name)
            if fmi3 and version == 3:
                system = system.with_component(Component(name, twin(component.fmu), component.parameters))
        return system

    version = 3 if fmi3 else 2
    short = Experiment(stop_time=0.3)
    compliant = default_system().with_component(Component("plant", "CompliantTrackPlant"))
    multirate = default_system()
    for name in ("servo", "trajectory"):
        c = multirate.component(name)
        multirate = multirate.with_component(Component(name, c.fmu, c.parameters, "auto"))
    return {
        # a mixed system: the FMI 2.0 servo and trajectory drive an FMI 3.0 plant
        "servo 2, plant 3": (mixed(default_system(), {"plant": 3}), Experiment(stop_time=1.5), 2, None),
        # and the other way: FMI 3.0 servo and trajectory, the FMI 2.0 compliant plant
        "servo 3, compliant plant 2": (
            mixed(compliant, {"servo": 3, "trajectory": 3}), Experiment(stop_time=1.5), 2, None),
        "jacobi at T/10": (default_system(), Experiment(stop_time=0.3, step_size=T / 10, algorithm="jacobi"),
                           version, None),
        "multi-rate at T/10, recorded every T": (
            multirate, Experiment(stop_time=0.3, step_size=T / 10, output_interval=T), version, None),
        "a step of 2T": (default_system(), Experiment(stop_time=0.3, step_size=2 * T), version, None),
        # PythonFMU3 drops fmi3EnterInitializationMode's startTime: the loader passes it on
        "a start at 0.5 s": (default_system(), Experiment(start_time=0.5, stop_time=1.0), version, None),
        "a start at 1e6 s": (
            default_system(), Experiment(start_time=1e6, stop_time=1e6 + 0.2), version, None),
        "one simulator, three runs": (
            default_system(), short, version, [{"servo.kd": 0.96}, {"servo.kd": 1.92}, {"servo.kd": 0.96}]),
    }  # fmt: skip


def runs(output: str) -> None:
    import warnings

    rows = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the step warnings of "a step of 2T"
        for name, (system, experiment, version, parameter_sets) in cases(True).items():
            if parameter_sets is None:
                rows[name] = simulate(system, experiment, fmi_version=version).rows
                continue
            with Simulator(system, experiment, fmi_version=version) as simulator:
                for i, parameters in enumerate(parameter_sets):
                    rows[f"{name}:{i}"] = simulator.run(parameters).rows
    np.savez(output, **rows)


def errors(output: str) -> dict:
    from orchestrator import SimulationError

    found = {}
    bad = default_system().with_parameters({"plant.inertia": -1.0})
    try:
        simulate(bad, Experiment(stop_time=0.01), fmi_version=3)
    except SimulationError as error:
        found["alone"] = {"text": str(error), "component": error.component, "call": error.call,
                          "time": error.time, "status": error.status}  # fmt: skip
    experiment = Experiment(stop_time=0.05)
    fresh = simulate(default_system(), experiment, fmi_version=3).rows
    with Simulator(default_system(), experiment, fmi_version=3) as simulator:
        first = simulator.run().rows
        try:
            simulator.run({"plant.inertia": -1.0})
        except SimulationError as error:
            found["in a simulator"] = {"text": str(error), "call": error.call, "status": error.status}
        again = simulator.run().rows
    found["runs after the failure equal a fresh run"] = bool(
        all(
            np.array_equal(fresh[c], first[c]) and np.array_equal(fresh[c], again[c])
            for c in fresh.dtype.names
        )
    )
    with open(output, "w") as file:
        json.dump(found, file)


def plain_start(output: str) -> None:
    """The FMI 3.0 servo with PythonFMU3's plain binary (folder ``$PLAIN_FMI3``, built without a C
    compiler), from t = 0.5 s: refused at the first step, never run on the grid from 0."""
    from orchestrator import SimulationError

    folder = Path(os.environ["PLAIN_FMI3"])
    system = default_system()
    for name in ("servo", "trajectory"):
        component = system.component(name)
        system = system.with_component(Component(name, folder / f"{component.fmu}.fmu", component.parameters))
    found = {}
    try:
        simulate(system, Experiment(start_time=0.5, stop_time=0.6), fmi_version=2)
        found["outcome"] = "ran"
    except SimulationError as error:
        found = {"outcome": "refused", "text": str(error), "component": error.component, "call": error.call,
                 "time": error.time}  # fmt: skip
    found["from 0"] = len(simulate(system, Experiment(stop_time=0.1)).time)
    with open(output, "w") as file:
        json.dump(found, file)


def state(output: str) -> None:
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    from fmus import MODELS

    found = {}
    for model in MODELS:
        path = str(twin(model))
        md = read_model_description(path)
        variables = list(md.modelVariables)
        inputs = [v for v in variables if v.causality == "input" and v.type == "Float64"]
        outputs = [v for v in variables if v.causality == "output"]
        for serialize in (False, True):
            fmu = FMU3Slave(
                guid=md.guid, unzipDirectory=extract(path), modelIdentifier=model, instanceName="x"
            )
            fmu.instantiate(loggingOn=True)
            fmu.enterInitializationMode(startTime=0.0)
            fmu.exitInitializationMode()

            def run(k0, k1, fmu=fmu, inputs=inputs, outputs=outputs):
                trace = []
                for k in range(k0, k1):  # deterministic inputs that move the plant and the servo
                    for v in inputs:
                        fmu.setFloat64([v.valueReference], [0.3 * np.sin(0.05 * k) + 1e-3 * k])
                    fmu.doStep(k * T, T)
                    get = {"Float64": fmu.getFloat64, "Int32": fmu.getInt32, "Boolean": fmu.getBoolean}
                    trace.append([get[v.type]([v.valueReference])[0] for v in outputs])
                return trace

            run(0, 150)
            saved = fmu.getFMUState()
            size = None
            if serialize:
                serialized = fmu.serializeFMUState(saved)
                size = len(serialized)
                fmu.freeFMUState(saved)
            first = run(150, 300)
            if serialize:
                saved = fmu.deserializeFMUState(serialized)
            fmu.setFMUState(saved)
            second = run(150, 300)
            fmu.freeFMUState(saved)
            fmu.terminate()
            fmu.freeInstance()
            differing = [k for k in range(len(first)) if first[k] != second[k]]
            found[f"{model}, {'serialized' if serialize else 'in memory'}"] = {
                "steps": len(first), "differing": len(differing), "bytes": size,
                "flags": [md.coSimulation.canGetAndSetFMUstate, md.coSimulation.canSerializeFMUstate],
            }  # fmt: skip
    with open(output, "w") as file:
        json.dump(found, file)


if __name__ == "__main__":
    job, out = sys.argv[1], sys.argv[2]
    {"runs": runs, "errors": errors, "state": state, "plain-start": plain_start}[job](out)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
