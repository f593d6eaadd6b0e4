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
- ``robotrack-fmi3``: robotrack's own master (Gauss-Seidel) on the FMI 3.0 FMUs in SOURCE, a
  folder written by ``orchestrator.interop.fmi3.build_all`` (fmpy's FMU3Slave underneath);
- ``ecos-ssp``: Ecos (``ecospy``, a C++ co-simulation engine) on an .ssp file, initialised with
  the one parameter set name that ``robotrack export ssp`` gives every component;
- ``ecos-cli``: the Ecos command-line engine (the ``ecos`` program of the ecospy wheel, a C++
  host with no Python in it), run as a user runs it on an .ssp file: ``ecos simulate --path
  SOURCE --stopTime S --stepSize H --parameterSet parameters``, in the environment this process
  was given (no LD_PRELOAD unless the caller sets one); its CSV (six decimals) is read back (the
  time as the iteration number times H), ``text`` keeps its cells as printed, and ``exit`` and
  ``log`` say how the program ended and what it printed;
- ``robotrack-native``: robotrack's own master (Gauss-Seidel) on the built-in models' native C twins
  (``simulate(..., native=True)``), SOURCE ``default``;
- ``fmpy-fmu``: each FMU of the default system alone under ``fmpy.simulate_fmu`` (open loop),
  fed the inputs that our Gauss-Seidel master gave it at the same step (SOURCE ``default``):
  the trajectory with none, the servo with the command and the angle at each communication
  point, the plant with the torque the servo held over each step.

The FMI 3.0 clock probes (tests/test_clock_importers.py: what each importer does with the input
clock ``sample_clock`` of the native FMI 3.0 servo and trajectory generator):

- ``fmpy-fmu3``, ``fmpy-fmu3-event``: as ``fmpy-fmu``, on the native FMI 3.0 FMUs, fed the
  inputs of our Gauss-Seidel master on the native FMI 2.0 FMUs; ``-event`` passes
  ``use_event_mode=True``. Also ``calls`` (per instance, how many times fmpy called each FMI
  function, and ``eventModeUsed`` of its fmi3InstantiateCoSimulation) and ``messages`` (what the
  FMUs logged: ``[instance, status, message]``);
- ``fmpy-container-log``: as ``fmpy-container`` (SOURCE an FMU container), with ``messages``,
  what the container and its embedded FMUs logged;
- ``ecos-ssp-kept``: as ``ecos-ssp``, the simulation kept alive until the process leaves hard:
  Ecos 0.7.2 aborts ("double free or corruption") when it frees an FMI 3.0 FMU that has clocked
  variables, which the plain job does on returning, before its result is written;
- ``libcosim-load``: no rows; ``ssp_error``, what libcosim says loading SOURCE (an .ssp file),
  and ``slaves``, for each FMU in it, whether ``cosim_local_slave_create`` gave a slave and
  libcosim's last error message;
- ``libcosim-add``: adds the slave of each FMU of SOURCE (an .ssp file) to an execution, as a
  user's libcosimpy script does, and writes the indices it got (where libcosimpy hands libcosim a
  NULL slave, the process dies instead).

With one ``--step-size``, OUTPUT.json holds ``time`` (the tool's t_k, k = 1..n), the columns of
:data:`COLUMNS`, ``step`` (the step the tool ran: libcosim's is a whole number of nanoseconds),
``elapsed`` (seconds from loading the system to the last value read) and ``tool``; with several,
``runs``, a list of such results. The file is written, flushed and synced, then the process
leaves with ``os._exit(0)``: some of these hosts crash in their exit handlers (SPEC section 6),
and the caller checks the numbers, not the exit code.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

COLUMNS = ("trajectory.position", "servo.encoder_counts", "servo.torque", "plant.position")


def _alone_columns(times, n, trajectory, servo, plant) -> dict:
    """The columns compared with our master's rows, from the three FMUs run alone (rows 1..n)."""
    return {
        "time": list(times[1:]),
        "trajectory.position": trajectory["position"][1 : n + 1].tolist(),
        "servo.encoder_counts": servo["encoder_counts"][1 : n + 1].tolist(),
        "servo.torque": servo["torque"][1 : n + 1].tolist(),
        "plant.position": plant["position"][1 : n + 1].tolist(),
    }


def _signals(times, inputs):
    """fmpy's input array of (port, values) pairs over ``times``, or None for no input."""
    if not inputs:
        return None
    import numpy as np

    dtype = [("time", np.float64)] + [(port, np.float64) for port, _ in inputs]
    signals = np.zeros(len(times), dtype=dtype)
    signals["time"] = times
    for port, values in inputs:
        signals[port] = values
    return signals


def _nanoseconds(step_size: float) -> int:
    return round(step_size * 1e9)


def _libcosim(execution, stop_time: float, step_size: float) -> dict:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    step = _nanoseconds(step_size)  # libcosim's time is integer nanoseconds
    n = round(stop_time / (step * 1e-9))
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
    if not execution.simulate_until(n * step):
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
    return {"time": times, "step": step * 1e-9, **values}


def libcosim_ssp(source: str, stop_time: float, step_size: float) -> dict:
    from libcosimpy.CosimExecution import CosimExecution

    return _libcosim(
        CosimExecution.from_ssp_file(source, step_size=_nanoseconds(step_size)), stop_time, step_size
    )


def libcosim_osp(source: str, stop_time: float, step_size: float) -> dict:
    from libcosimpy.CosimExecution import CosimExecution

    return _libcosim(CosimExecution.from_osp_config_file(source), stop_time, step_size)


def libcosim_code(source: str, stop_time: float, step_size: float) -> dict:
    """libcosim assembled from our System record: what a user's own libcosimpy script does."""
    from libcosimpy import CosimConstants
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    from orchestrator import default_system, load_scenario
    from orchestrator.builder.catalogue import resolve_fmus
    from orchestrator.system.description import model_info

    system = default_system() if source == "default" else load_scenario(source)[0]
    paths = resolve_fmus(system)
    execution = CosimExecution.from_step_size(_nanoseconds(step_size))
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


def robotrack_fmi3(source: str, stop_time: float, step_size: float) -> dict:
    from orchestrator import Component, Experiment, default_system, simulate

    system = default_system()
    for c in system.components:
        system = system.with_component(Component(c.name, Path(source) / f"{c.fmu}.fmu", c.parameters))
    result = simulate(system, Experiment(stop_time=stop_time, step_size=step_size), output=COLUMNS)
    return {"time": result.time[1:].tolist(), **{c: result[c][1:].tolist() for c in COLUMNS}}


def ecos_ssp(source: str, stop_time: float, step_size: float) -> dict:
    from ecospy import EcosLib, EcosSimulation

    from orchestrator.interop.export import PARAMETER_SET

    EcosLib.set_log_level("warn")
    simulation = EcosSimulation(ssp_path=source, step_size=step_size)
    if not simulation.init(parameter_set=PARAMETER_SET):
        raise RuntimeError(f"Ecos: init failed: {EcosLib.get_last_error()}")
    n = round(stop_time / step_size)
    result = {"time": [], **{column: [] for column in COLUMNS}}
    for _ in range(n):
        result["time"].append(simulation.step())  # Ecos adds up its time: t_k may drift by ulps
        for column in COLUMNS:
            identifier = column.replace(".", "::")
            get = simulation.get_integer if column == "servo.encoder_counts" else simulation.get_real
            result[column].append(get(identifier))
    simulation.terminate()
    return result


def robotrack_native(source: str, stop_time: float, step_size: float) -> dict:
    from orchestrator import Experiment, default_system, simulate

    result = simulate(default_system(), Experiment(stop_time=stop_time, step_size=step_size), output=COLUMNS,
                      native=True)  # fmt: skip
    return {"time": result.time[1:].tolist(), **{c: result[c][1:].tolist() for c in COLUMNS}}


def ecos_program(folder: Path) -> Path:
    """The Ecos command-line program of the installed ecospy wheel, copied into ``folder`` with its
    run bit (the wheel installs it without one)."""
    import ecospy

    program = Path(folder) / "ecos"
    shutil.copyfile(Path(ecospy.__file__).parent / "binaries" / "ecos", program)
    program.chmod(0o755)
    return program


def ecos_cli(source: str, stop_time: float, step_size: float) -> dict:
    import csv
    import subprocess
    import tempfile

    from orchestrator.interop.export import PARAMETER_SET

    with tempfile.TemporaryDirectory(prefix="robotrack_ecos_cli_") as tmp:
        ssp = Path(tmp) / "track.ssp"
        shutil.copyfile(source, ssp)
        command = [str(ecos_program(Path(tmp))), "simulate", "--path", str(ssp), "--stopTime",
                   repr(stop_time), "--stepSize", repr(step_size), "--parameterSet", PARAMETER_SET,
                   "--logLevel", "debug"]  # fmt: skip
        process = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=tmp)
        rows = []
        if (Path(tmp) / "track.csv").exists():
            with open(Path(tmp) / "track.csv", newline="") as file:
                rows = [[cell.strip() for cell in row] for row in csv.reader(file)]
    result = {"exit": process.returncode, "log": process.stdout + process.stderr, "rows": len(rows) - 1}
    if rows:
        header = rows[0]
        index = {column: header.index(f"{column.replace('.', '::')}[{kind}]")
                 for column, kind in (("trajectory.position", "REAL"), ("servo.encoder_counts", "INT"),
                                      ("servo.torque", "REAL"), ("plant.position", "REAL"))}  # fmt: skip
        body = rows[2:]  # from t_1: the row of t = 0 is the initial values
        # the CSV prints Ecos's time with six significant digits: t_k is its iteration k times h
        result["time"] = [int(row[header.index("iterations")]) * step_size for row in body]
        for column, i in index.items():
            kind = int if column == "servo.encoder_counts" else float
            result[column] = [kind(row[i]) for row in body]
        result["text"] = {column: [row[i] for row in rows[1:]] for column, i in index.items()}
    return result


def fmpy_fmu(source: str, stop_time: float, step_size: float) -> dict:
    import warnings

    import numpy as np
    from fmpy import simulate_fmu

    from orchestrator import Experiment, default_system, simulate
    from orchestrator.builder.catalogue import resolve_fmus

    system = default_system() if source == "default" else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the step warnings: what the caller measures
        ours = simulate(system, Experiment(stop_time=stop_time, step_size=step_size))
    paths = resolve_fmus(system)
    n = round(stop_time / step_size)
    times = ours.time

    def alone(name, inputs):
        signals = _signals(times, inputs)
        return simulate_fmu(
            str(paths[name]), stop_time=stop_time, step_size=step_size, output_interval=step_size,
            start_values=dict(system.component(name).parameters), input=signals,
        )  # fmt: skip

    trajectory = alone("trajectory", [])
    command, theta = ours["trajectory.position"], ours["plant.theta"]
    servo = alone("servo", [("position_command", command), ("theta", theta)])
    # the torque over [t_k, t_(k+1)) is the servo's output after its step at t_k: row k + 1
    torque = np.append(ours["servo.torque"][1:], ours["servo.torque"][-1])
    plant = alone("plant", [("torque", torque)])
    return {
        **_alone_columns(times, n, trajectory, servo, plant),
    }


# --- FMI 3.0 clock probes ------------------------------------------------------------------------


def _fmi_calls(counts: dict, name: str):
    """An ``fmi_call_logger`` for fmpy that counts the calls of one instance in ``counts[name]``."""
    calls = counts.setdefault(name, {})

    def log(message: str) -> None:
        function = message.partition("(")[0]
        calls[function] = calls.get(function, 0) + 1
        if function == "fmi3InstantiateCoSimulation":
            calls["eventModeUsed"] = "eventModeUsed=1" in message or "eventModeUsed=True" in message

    return log


def _fmi_messages(messages: list, name: str):
    """A ``logger`` for fmpy that keeps what one instance logs as ``[name, status, message]``."""

    def log(environment, status, category, message) -> None:
        messages.append([name, int(status), message.decode(errors="replace")])

    return log


def _fmpy_fmu3(source: str, stop_time: float, step_size: float, event_mode: bool) -> dict:
    import warnings

    import numpy as np
    from fmpy import simulate_fmu

    from orchestrator import Experiment, default_system, simulate
    from orchestrator.builder.catalogue import resolve_fmus

    system = default_system() if source == "default" else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the step warnings: what the caller measures
        ours = simulate(system, Experiment(stop_time=stop_time, step_size=step_size), native=True)
    paths = resolve_fmus(system, fmi_version=3, native=True)
    n = round(stop_time / step_size)
    times = ours.time
    calls, messages = {}, []

    def alone(name, inputs, use_event_mode=event_mode):
        signals = _signals(times, inputs)
        return simulate_fmu(
            str(paths[name]), stop_time=stop_time, step_size=step_size, output_interval=step_size,
            start_values=dict(system.component(name).parameters), input=signals,
            use_event_mode=use_event_mode, logger=_fmi_messages(messages, name), debug_logging=True,
            fmi_call_logger=_fmi_calls(calls, name),
        )  # fmt: skip

    trajectory = alone("trajectory", [])
    command, theta = ours["trajectory.position"], ours["plant.theta"]
    servo = alone("servo", [("position_command", command), ("theta", theta)])
    torque = np.append(ours["servo.torque"][1:], ours["servo.torque"][-1])  # as fmpy_fmu: held over a step
    plant_error = None
    if event_mode:
        # the plant has no event mode (no hasEventMode): what fmpy does with use_event_mode there,
        # then the plant without it
        try:
            simulate_fmu(str(paths["plant"]), stop_time=stop_time, step_size=step_size, use_event_mode=True,
                         start_values=dict(system.component("plant").parameters))  # fmt: skip
        except Exception as error:  # fmpy's FMICallException
            plant_error = str(error)
    plant = alone("plant", [("torque", torque)], use_event_mode=False)
    return {
        **_alone_columns(times, n, trajectory, servo, plant),
        "calls": calls,
        "messages": messages,
        "plant_event_mode_error": plant_error,
    }


def fmpy_fmu3(source: str, stop_time: float, step_size: float) -> dict:
    return _fmpy_fmu3(source, stop_time, step_size, event_mode=False)


def fmpy_fmu3_event(source: str, stop_time: float, step_size: float) -> dict:
    return _fmpy_fmu3(source, stop_time, step_size, event_mode=True)


def fmpy_container_log(source: str, stop_time: float, step_size: float) -> dict:
    from fmpy import simulate_fmu

    messages = []
    rows = simulate_fmu(
        source, stop_time=stop_time, step_size=step_size, output_interval=step_size, output=list(COLUMNS),
        logger=_fmi_messages(messages, "container"), debug_logging=True,
    )  # fmt: skip
    rows = rows[1:]
    return {"time": rows["time"].tolist(), **{c: rows[c].tolist() for c in COLUMNS}, "messages": messages}


#: what must outlive the job: freeing it would abort the process before the result is written
_KEPT = []


def ecos_ssp_kept(source: str, stop_time: float, step_size: float) -> dict:
    from ecospy import EcosLib, EcosSimulation

    from orchestrator.interop.export import PARAMETER_SET

    EcosLib.set_log_level("warn")
    simulation = EcosSimulation(ssp_path=source, step_size=step_size)
    _KEPT.append(simulation)
    if not simulation.init(parameter_set=PARAMETER_SET):
        raise RuntimeError(f"Ecos: init failed: {EcosLib.get_last_error()}")
    result = {"time": [], **{column: [] for column in COLUMNS}}
    for _ in range(round(stop_time / step_size)):
        result["time"].append(simulation.step())
        for column in COLUMNS:
            identifier = column.replace(".", "::")
            get = simulation.get_integer if column == "servo.encoder_counts" else simulation.get_real
            result[column].append(get(identifier))
    simulation.terminate()
    return result


def _ssp_fmus(source: str, folder: Path) -> dict[str, Path]:
    import zipfile

    paths = {}
    with zipfile.ZipFile(source) as archive:
        for name in archive.namelist():
            if name.startswith("resources/") and name.endswith(".fmu"):
                paths[Path(name).stem] = Path(archive.extract(name, folder))
    return paths


def libcosim_load(source: str, stop_time: float, step_size: float) -> dict:
    import tempfile

    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    result = {"time": [], "slaves": {}}
    try:
        CosimExecution.from_ssp_file(source, step_size=_nanoseconds(step_size))
        result["ssp_error"] = None
    except AssertionError:
        result["ssp_error"] = get_last_error_message()
    with tempfile.TemporaryDirectory(prefix="robotrack_libcosim_") as tmp:
        for model, path in _ssp_fmus(source, Path(tmp)).items():
            slave = CosimLocalSlave(fmu_path=str(path), instance_name=model)
            _KEPT.append(slave)  # its destructor takes the pointer as it is
            result["slaves"][model] = {"created": bool(slave.ptr()), "error": get_last_error_message()}
    return result


def libcosim_add(source: str, stop_time: float, step_size: float) -> dict:
    import tempfile

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    execution = CosimExecution.from_step_size(_nanoseconds(step_size))
    added = {}
    with tempfile.TemporaryDirectory(prefix="robotrack_libcosim_") as tmp:
        for model, path in _ssp_fmus(source, Path(tmp)).items():
            slave = CosimLocalSlave(fmu_path=str(path), instance_name=model)
            _KEPT.append(slave)
            added[model] = execution.add_local_slave(slave)
    return {"time": [], "added": added}


TOOLS = {
    "libcosim-ssp": libcosim_ssp,
    "libcosim-osp": libcosim_osp,
    "libcosim-code": libcosim_code,
    "fmpy-ssp": fmpy_ssp,
    "fmpy-container": fmpy_container,
    "robotrack-fmi3": robotrack_fmi3,
    "ecos-ssp": ecos_ssp,
    "ecos-cli": ecos_cli,
    "robotrack-native": robotrack_native,
    "fmpy-fmu": fmpy_fmu,
    "fmpy-fmu3": fmpy_fmu3,
    "fmpy-fmu3-event": fmpy_fmu3_event,
    "fmpy-container-log": fmpy_container_log,
    "ecos-ssp-kept": ecos_ssp_kept,
    "libcosim-load": libcosim_load,
    "libcosim-add": libcosim_add,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tool", choices=sorted(TOOLS))
    parser.add_argument("source", help="the system, as the tool takes it; '{step}' is replaced by the step")
    parser.add_argument("output")
    parser.add_argument("--stop-time", type=float, required=True)
    parser.add_argument("--step-size", type=float, required=True, action="append")
    args = parser.parse_args()
    if args.tool.startswith("libcosim"):
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

        log_output_level(CosimLogLevel.WARNING)
    runs = []
    for step in args.step_size:
        start = time.perf_counter()
        result = TOOLS[args.tool](args.source.replace("{step}", repr(step)), args.stop_time, step)
        result["elapsed"] = time.perf_counter() - start
        result["tool"] = args.tool
        result.setdefault("step", step)
        runs.append(result)
    with open(args.output, "w") as file:
        json.dump(runs[0] if len(runs) == 1 else {"runs": runs}, file)
        file.flush()
        os.fsync(file.fileno())
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
