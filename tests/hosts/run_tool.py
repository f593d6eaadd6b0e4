"""Run the robot track through one third-party master, in a process of its own; write the result.

    python run_tool.py TOOL SOURCE OUTPUT.json --stop-time S --step-size H

TOOL and SOURCE:

- ``libcosim-ssp``: libcosim's fixed-step algorithm (libcosimpy), loading SOURCE, an .ssp file
  written by ``robotrack export ssp``; the step is the SSP's (its DefaultExperiment annotation);
- ``libcosim-osp``: the same, loading SOURCE, a folder written by ``robotrack export osp``;
- ``libcosim-code``: libcosim built from code (local slaves, initial values, connections),
  SOURCE a scenario file or ``default``; the FMUs are built as ``robotrack run`` builds them;
- ``fmpy-ssp``: fmpy's SSP simulator (``fmpy.ssp.simulation.simulate_ssp``) on an .ssp file;
- ``fmpy-container``: ``fmpy.simulate_fmu`` on SOURCE, an FMU written by ``robotrack export
  container``;
- ``fmpy-fmi3``: ``fmpy.simulate_fmu`` on each FMI 3.0 FMU in SOURCE, a folder written by
  ``orchestrator.fmi3.build_all``, closed in a loop by :mod:`orchestrator.fmi3`'s master.

OUTPUT.json holds ``time`` (t_k = k*h, k = 1..n), the columns of :data:`COLUMNS`, ``elapsed``
(seconds from loading the system to the last value read) and ``tool``. The file is written,
flushed and synced, then the process leaves with ``os._exit(0)``: some of these hosts crash in
their exit handlers (SPEC section 6), and the caller checks the numbers, not the exit code.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

COLUMNS = ("trajectory.position", "servo.encoder_counts", "servo.torque", "plant.position")


def _libcosim(execution, stop_time: float, step_size: float) -> dict:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    n = round(stop_time / step_size)
    observer = CosimObserver.create_time_series(buffer_size=n + 1)
    execution.add_observer(observer)
    observed = {}
    for column in COLUMNS:
        instance, _, name = column.partition(".")
        index = execution.slave_index_from_instance_name(instance)
        variable = next(v for v in execution.slave_variables(index) if v.name.decode() == name)
        kind = CosimVariableType(variable.type)
        observer.start_time_series(index, variable.reference, kind)
        observed[column] = (index, variable.reference, kind)
    if not execution.simulate_until(round(stop_time * 1e9)):
        raise RuntimeError("libcosim: simulate_until failed")
    values = {}
    times = None
    for column, (index, reference, kind) in observed.items():
        read = (
            observer.time_series_integer_samples
            if kind == CosimVariableType.INTEGER
            else observer.time_series_real_samples
        )
        # from step 1: libcosimpy drops a sample per step number 0 that it sees (it counts zeros)
        t, steps, samples = read(index, reference, 1, n)
        if len(samples) != n or list(steps) != list(range(1, n + 1)):
            raise RuntimeError(f"libcosim returned {len(samples)} samples of {column}, expected {n}")
        times = [x * 1e-9 for x in t]
        values[column] = list(samples)
    return {"time": times, **values}


def libcosim_ssp(source: str, stop_time: float, step_size: float) -> dict:
    from libcosimpy.CosimExecution import CosimExecution

    return _libcosim(CosimExecution.from_ssp_file(source), stop_time, step_size)


def libcosim_osp(source: str, stop_time: float, step_size: float) -> dict:
    from libcosimpy.CosimExecution import CosimExecution

    return _libcosim(CosimExecution.from_osp_config_file(source), stop_time, step_size)


def libcosim_code(source: str, stop_time: float, step_size: float) -> dict:
    """libcosim assembled from our System record: what a user's own libcosimpy script does."""
    from libcosimpy import CosimConstants
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    from orchestrator import default_system, load_scenario
    from orchestrator.master import resolve_fmus
    from orchestrator.system import model_info

    system = default_system() if source == "default" else load_scenario(source)[0]
    paths = resolve_fmus(system)
    execution = CosimExecution.from_step_size(round(step_size * 1e9))
    index = {}
    for component in system.components:
        slave = CosimLocalSlave(fmu_path=str(paths[component.name]), instance_name=component.name)
        index[component.name] = execution.add_local_slave(slave)
        ports = model_info(paths[component.name]).ports
        for name, value in component.parameters.items():
            port = ports[name]
            setter = {
                "Real": execution.real_initial_value,
                "Integer": execution.integer_initial_value,
                "Boolean": execution.boolean_initial_value,
                "String": execution.string_initial_value,
            }[port.type]
            if not setter(index[component.name], port.value_reference, value):
                raise RuntimeError(f"libcosim refused {component.name}.{name} = {value!r}")
    for connection in system.connections:
        source_name, _, output = connection.source.partition(".")
        target_name, _, input_ = connection.target.partition(".")
        out = model_info(paths[source_name]).ports[output]
        in_ = model_info(paths[target_name]).ports[input_]
        connect = {"Real": execution.connect_real_variables, "Integer": execution.connect_integer_variables}
        status = connect[out.type](
            index[source_name], out.value_reference, index[target_name], in_.value_reference
        )
        if status != CosimConstants.success:  # this one returns libcosim's status code, not a bool
            raise RuntimeError(f"libcosim refused the connection {connection}")
    return _libcosim(execution, stop_time, step_size)


def fmpy_ssp(source: str, stop_time: float, step_size: float) -> dict:
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    # simulate_ssp does not apply the SSD's ParameterBindings itself: pass them as a parameter
    # set, named as it expects them ("instance.parameter")
    ssd = read_ssd(source)
    parameters = ParameterSet(name="bindings")
    for element in ssd.system.elements:
        for binding in element.parameterBindings:
            for parameter_set in binding.parameterValues:
                for p in parameter_set.parameters:
                    parameters.parameters.append(
                        Parameter(name=f"{element.name}.{p.name}", type=p.type, value=p.value)
                    )
    rows = simulate_ssp(source, stop_time=stop_time, step_size=step_size, parameter_set=parameters)
    # row i holds the outputs after the step from rows["time"][i]; the loop accumulates time
    # (time += h), so it may run one step past stop_time: keep the first n
    n = round(stop_time / step_size)
    rows = rows[:n]
    return {"time": [(i + 1) * step_size for i in range(n)], **{c: rows[c].tolist() for c in COLUMNS}}


def fmpy_container(source: str, stop_time: float, step_size: float) -> dict:
    from fmpy import simulate_fmu

    rows = simulate_fmu(
        source, stop_time=stop_time, step_size=step_size, output_interval=step_size, output=list(COLUMNS)
    )
    rows = rows[1:]
    return {"time": rows["time"].tolist(), **{c: rows[c].tolist() for c in COLUMNS}}


def fmpy_fmi3(source: str, stop_time: float, step_size: float) -> dict:
    from orchestrator.fmi3 import simulate_fmi3

    return simulate_fmi3(Path(source), stop_time, step_size, COLUMNS)


TOOLS = {
    "libcosim-ssp": libcosim_ssp,
    "libcosim-osp": libcosim_osp,
    "libcosim-code": libcosim_code,
    "fmpy-ssp": fmpy_ssp,
    "fmpy-container": fmpy_container,
    "fmpy-fmi3": fmpy_fmi3,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tool", choices=sorted(TOOLS))
    parser.add_argument("source")
    parser.add_argument("output")
    parser.add_argument("--stop-time", type=float, required=True)
    parser.add_argument("--step-size", type=float, required=True)
    args = parser.parse_args()
    if args.tool.startswith("libcosim"):
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

        log_output_level(CosimLogLevel.WARNING)
    start = time.perf_counter()
    result = TOOLS[args.tool](args.source, args.stop_time, args.step_size)
    result["elapsed"] = time.perf_counter() - start
    result["tool"] = args.tool
    with open(args.output, "w") as file:
        json.dump(result, file)
        file.flush()
        os.fsync(file.fileno())
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
