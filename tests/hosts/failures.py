"""What each importer does when an FMU fails: fmi2Discard, fmi2Fatal, and our FMUs' own refusals.

    python tests/hosts/failures.py [--json OUT.json]

Four cases, each 0.1 s at 1 ms steps, the failure at t = 0.05 s:

- ``discard``: a test FMU (``tests/slaves/faulty_slave.py``) returns fmi2Discard from doStep;
- ``fatal``: the same FMU raises in doStep, which pythonfmu returns as fmi2Fatal;
- ``nan-input``: that FMU's output turns NaN and drives our TrackPlant's torque: our plant
  refuses (fmi2Fatal, its Real outputs NaN, every later step refused);
- ``bad-parameter``: our TrackPlant with ``inertia = -1``: refused at fmi2ExitInitializationMode
  (fmi2Fatal, outputs NaN).

Importers: robotrack's master, ``fmpy.simulate_fmu`` (one FMU: the case's failing one; for
``nan-input`` the plant alone with a NaN torque input from 0.05 s), fmpy's SSP simulator,
libcosim and Ecos from an SSP package. Each case runs in a child process of its own (a crash is
an outcome); the table says, per cell, whether the importer stopped (and where), carried on
(and with what values), or crashed, and whether our log message reached the user.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

HOSTS = Path(__file__).resolve().parent
SLAVE = HOSTS.parent / "slaves" / "faulty_slave.py"
STOP, STEP, FAIL = 0.1, 1e-3, 0.05
CASES = ("discard", "fatal", "nan-input", "bad-parameter")
IMPORTERS = ("robotrack", "fmpy-simulate_fmu", "fmpy-ssp", "libcosim-ssp", "ecos-ssp")
#: what the message of each case says (to tell whether it reached the user)
MESSAGES = {
    "discard": "refusing the step",
    "fatal": "failing on purpose",
    "nan-input": "input torque = nan",
    "bad-parameter": "inertia = -1.0",
}
#: the output watched in each case: the failing FMU's, or our plant's
WATCHED = {"discard": "faulty.steps", "fatal": "faulty.steps", "nan-input": "plant.position",
           "bad-parameter": "plant.position"}  # fmt: skip


def system(case: str, faulty: Path):
    from orchestrator import Component, Connection, System

    if case in ("discard", "fatal"):
        parameters = {"mode": 0 if case == "discard" else 1, "fail_time": FAIL}
        return System((Component("faulty", faulty, parameters),), ())
    if case == "nan-input":
        components = (
            Component("faulty", faulty, {"mode": 2, "fail_time": FAIL}),
            Component("plant", "TrackPlant"),
        )
        return System(components, (Connection("faulty.y", "plant.torque"),))
    return System((Component("plant", "TrackPlant", {"inertia": -1.0}),), ())


# --- in the child: run one case in one importer ----------------------------------------------------


def run_robotrack(case, faulty, ssp):
    from orchestrator import Experiment, SimulationError, simulate

    try:
        result = simulate(system(case, faulty), Experiment(stop_time=STOP, step_size=STEP))
        return {
            "outcome": "completed",
            "time": result.time.tolist(),
            "values": result[WATCHED[case]].tolist(),
        }
    except SimulationError as error:
        rows = error.result.rows if error.result is not None else None
        return {
            "outcome": "stopped",
            "raised": f"SimulationError ({error.status} from {error.call})",
            "message": str(error),
            "time": [] if rows is None or not len(rows) else rows["time"].tolist(),
            "values": [] if rows is None or not len(rows) else rows[WATCHED[case]].tolist(),
        }


def run_fmpy(case, faulty, ssp):
    import numpy as np
    from fmpy import simulate_fmu

    from orchestrator.builder.catalogue import resolve_fmus

    the_system = system(case, faulty)
    name = "plant" if case in ("nan-input", "bad-parameter") else "faulty"
    path = resolve_fmus(the_system)[name]
    signals = None
    if case == "nan-input":
        signals = np.array([(0.0, 0.0), (FAIL - 1e-9, 0.0), (FAIL, np.nan), (STOP, np.nan)],
                           dtype=[("time", np.float64), ("torque", np.float64)])  # fmt: skip
    messages = []

    def logger(component, instance, status, category, message):
        messages.append(message.decode(errors="replace"))

    try:
        rows = simulate_fmu(str(path), stop_time=STOP, step_size=STEP, output_interval=STEP, input=signals,
                            start_values=dict(the_system.component(name).parameters), logger=logger,
                            debug_logging=True)  # fmt: skip
    except Exception as error:
        return {
            "outcome": "stopped",
            "raised": f"{type(error).__name__}: {error}",
            "message": " ".join(messages),
        }
    variable = WATCHED[case].split(".")[1]
    return {"outcome": "completed", "time": rows["time"].tolist(), "values": rows[variable].tolist(),
            "message": " ".join(messages)}  # fmt: skip


def run_fmpy_ssp(case, faulty, ssp):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    parameters = ParameterSet(name="bindings")
    for element in read_ssd(ssp).system.elements:
        for binding in element.parameterBindings:
            for parameter_set in binding.parameterValues:
                for p in parameter_set.parameters:
                    parameters.parameters.append(
                        Parameter(name=f"{element.name}.{p.name}", type=p.type, value=p.value)
                    )
    try:
        rows = simulate_ssp(ssp, stop_time=STOP, step_size=STEP, parameter_set=parameters)
    except Exception as error:
        return {"outcome": "stopped", "raised": f"{type(error).__name__}: {error}"}
    return {"outcome": "completed", "time": rows["time"].tolist(), "values": rows[WATCHED[case]].tolist()}


def run_libcosim(case, faulty, ssp):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)  # libcosim prints the FMUs' error messages
    execution = CosimExecution.from_ssp_file(ssp, step_size=round(STEP * 1e9))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    instance, _, variable = WATCHED[case].partition(".")
    index = execution.slave_index_from_instance_name(instance)
    reference = next(v.reference for v in execution.slave_variables(index) if v.name.decode() == variable)
    ok = execution.simulate_until(round(STOP * 1e9))
    status = execution.status()
    value = observer.last_real_values(index, [reference])[0]
    outcome = "completed" if ok else "stopped"
    return {"outcome": outcome, "raised": None if ok else "simulate_until returned False",
            "time": [status.current_time * 1e-9], "values": [value]}  # fmt: skip


def run_ecos(case, faulty, ssp):
    from ecospy import EcosLib, EcosSimulation

    from orchestrator.interop.export import PARAMETER_SET

    EcosLib.set_log_level("warn")
    simulation = EcosSimulation(ssp_path=ssp, step_size=STEP)
    if not simulation.init(parameter_set=PARAMETER_SET):
        return {"outcome": "stopped", "raised": f"init returned False: {EcosLib.get_last_error()}"}
    times, values = [], []
    for _ in range(round(STOP / STEP)):
        times.append(simulation.step())
        values.append(simulation.get_real(WATCHED[case].replace(".", "::")))
        print(f"t = {times[-1]!r} s: {values[-1]!r}", flush=True)  # what was reached, if it crashes
    return {"outcome": "completed", "time": times, "values": values}


RUNNERS = {"robotrack": run_robotrack, "fmpy-simulate_fmu": run_fmpy, "fmpy-ssp": run_fmpy_ssp,
           "libcosim-ssp": run_libcosim, "ecos-ssp": run_ecos}  # fmt: skip


def child(importer: str, case: str, faulty: Path, ssp: str, output: Path) -> None:
    warnings.simplefilter("ignore")
    result = RUNNERS[importer](case, faulty, ssp)
    output.write_text(json.dumps(result))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


# --- in the parent ----------------------------------------------------------------------------------


def describe(case: str, run: dict) -> str:
    """One cell of the table."""
    import math

    if run["outcome"] == "crashed":
        reached = run.get("reached")
        return f"crashes ({run['signal']}){f' after t = {reached}' if reached else ''}"
    told = " (message shown)" if run.get("told") else " (no message)"
    values = run.get("values") or []
    nan = [
        t
        for t, v in zip(run.get("time") or [], values, strict=False)
        if isinstance(v, float) and math.isnan(v)
    ]
    if run["outcome"] == "stopped":
        where = f" at t = {run['time'][-1]:g} s" if run.get("time") else ""
        return f"stops{where}: {run['raised'].split(':')[0]}{told}"
    end = run["time"][-1] if run.get("time") else None
    ended = f"ends at t = {end:g} s" if end is not None else "ends"
    if end is not None and end < STOP - STEP / 2:
        return f"{ended}, no error{told}"
    if nan:
        return f"carries on to {STOP:g} s; outputs NaN from t = {nan[0]:g} s{told}"
    return f"carries on to {STOP:g} s with numbers (last {values[-1]!r}){told}"


def measure(folder: Path) -> list[dict]:
    from orchestrator import Experiment
    from orchestrator.builder.build import build_fmu
    from orchestrator.interop.export import write_ssp

    faulty = build_fmu(SLAVE, folder / "faulty")
    cells = []
    for case in CASES:
        ssp = folder / f"{case}.ssp"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            write_ssp(system(case, faulty), Experiment(stop_time=STOP, step_size=STEP), ssp, step_size=STEP)
        for importer in IMPORTERS:
            output = folder / f"{case}_{importer}.json"
            env = dict(os.environ)
            env["LD_LIBRARY_PATH"] = os.pathsep.join(
                filter(None, [str(Path(sys.prefix) / "lib"), env.get("LD_LIBRARY_PATH")])
            )
            process = subprocess.run(
                [sys.executable, __file__, "--child", importer, case, str(faulty), str(ssp), str(output)],
                capture_output=True, text=True, timeout=300, env=env,
            )  # fmt: skip
            if output.exists():
                run = json.loads(output.read_text())
            else:
                name = (
                    signal.Signals(-process.returncode).name
                    if process.returncode < 0
                    else str(process.returncode)
                )
                reached = [line for line in process.stdout.splitlines() if line.startswith("t = ")]
                run = {
                    "outcome": "crashed",
                    "signal": name,
                    "reached": reached[-1].split(" s:")[0][4:] if reached else None,
                }
            shown = process.stdout + process.stderr + run.get("message", "") + (run.get("raised") or "")
            run["told"] = MESSAGES[case] in shown
            cells.append({"case": case, "importer": importer, **run, "cell": describe(case, run)})
    return cells


def table(cells: list[dict]) -> str:
    lines = ["| importer | " + " | ".join(CASES) + " |", "|---|" + "---|" * len(CASES)]
    for importer in IMPORTERS:
        row = {c["case"]: c["cell"] for c in cells if c["importer"] == importer}
        lines.append(f"| {importer} | " + " | ".join(row[case] for case in CASES) + " |")
    return "\n".join(lines)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        importer, case, faulty, ssp, output = sys.argv[2:7]
        child(importer, case, Path(faulty), ssp, Path(output))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write every cell here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="robotrack_failures_") as tmp:
        os.environ.setdefault("ROBOTRACK_BUILD_DIR", str(Path(tmp) / "fmus"))
        cells = measure(Path(tmp))
    print(f"The failure at t = {FAIL:g} s of a {STOP:g} s run at {STEP * 1e3:g} ms steps:\n")
    print(table(cells))
    if args.json:
        Path(args.json).write_text(json.dumps(cells, indent=1))
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
