"""The parts of ``bench_master.py`` that run in a process of their own; one JSON line out.

    python benchmarks/child.py ecos SSP STEPS          Ecos (ecospy) stepping an SSP, nothing recorded
    python benchmarks/child.py libcosim SSP STEPS      libcosim (libcosimpy) stepping an SSP
    python benchmarks/child.py memory simulator|simulate RUNS
    python benchmarks/child.py long STOP_TIME CSV      one long run streamed to CSV

``ecos`` and ``libcosim`` initialise the SSP written by ``robotrack export ssp`` at h = 1 ms,
take one step (the engines' own start-up), then time ``STEPS`` steps: the result is seconds per
step, initialisation excluded, as ``bench_master`` measures the robotrack master's step.
``memory`` runs the default system for 10 ms ``RUNS`` times after a warm-up, with one reused
``Simulator`` (a parameter changing every run) or with one-shot ``simulate()``, and gives the
growth of the resident set. ``long`` runs the default system for ``STOP_TIME`` seconds,
recording every step, streamed to ``CSV``, and gives the wall time and the peak resident set
of this process. A process that cannot do its part (a tool not installed) prints
``{"error": ...}``. Every child flushes and leaves with ``os._exit`` (SPEC section 6).
"""

from __future__ import annotations

import gc
import json
import os
import resource
import sys
import time
from pathlib import Path

STEP = 1e-3


def ecos(ssp: str, steps: int) -> dict:
    from ecospy import EcosLib, EcosSimulation

    from orchestrator.interop.export import PARAMETER_SET

    EcosLib.set_log_level("warn")
    simulation = EcosSimulation(ssp_path=ssp, step_size=STEP)
    if not simulation.init(parameter_set=PARAMETER_SET):
        raise RuntimeError(f"Ecos: init failed: {EcosLib.get_last_error()}")
    simulation.step()
    start = time.perf_counter()
    for _ in range(steps):
        simulation.step()
    per_step = (time.perf_counter() - start) / steps
    position = simulation.get_real("plant::position")
    simulation.terminate()
    return {"per_step": per_step, "position": position}


def libcosim(ssp: str, steps: int) -> dict:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    nanoseconds = round(STEP * 1e9)
    execution = CosimExecution.from_ssp_file(ssp, step_size=nanoseconds)
    if not execution.step():
        raise RuntimeError("libcosim: the first step failed")
    start = time.perf_counter()
    if not execution.step(steps):
        raise RuntimeError("libcosim: step failed")
    return {"per_step": (time.perf_counter() - start) / steps}


def _resident() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def memory(mode: str, runs: int) -> dict:
    from orchestrator import Experiment, default_system, simulate

    experiment = Experiment(stop_time=0.01)
    system = default_system()
    if mode == "simulator":
        from orchestrator import Simulator

        simulator = Simulator(system, experiment)

        def once(i):
            simulator.run({"servo.kd": 0.5 + (i % 7) * 0.1})
    else:

        def once(i):
            simulate(system.with_parameters({"servo.kd": 0.5 + (i % 7) * 0.1}), experiment)

    for i in range(20):
        once(i)
    gc.collect()
    before = _resident()
    start = time.perf_counter()
    for i in range(runs):
        once(i)
    elapsed = time.perf_counter() - start
    gc.collect()
    return {"growth": _resident() - before, "runs": runs, "per_run": elapsed / runs}


def long(stop_time: float, csv: str) -> dict:
    from orchestrator import Experiment, default_system

    try:
        from orchestrator import Simulator
    except ImportError:  # before the Simulator: keep the rows, then write them (files.write_csv)
        from orchestrator import simulate
        from orchestrator.files import write_csv

        start = time.perf_counter()
        write_csv(csv, simulate(default_system(), Experiment(stop_time=stop_time)).rows)
        how = "simulate() in memory, then files.write_csv"
    else:
        start = time.perf_counter()
        with Simulator(default_system(), Experiment(stop_time=stop_time)) as simulator:
            simulator.run(csv=csv)
        how = "Simulator.run(csv=...), streamed"
    elapsed = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux
    return {"wall": elapsed, "peak_rss": peak, "csv_bytes": Path(csv).stat().st_size, "how": how}


def main() -> None:
    kind, *args = sys.argv[1:]
    try:
        if kind in ("ecos", "libcosim"):
            result = {"ecos": ecos, "libcosim": libcosim}[kind](args[0], int(args[1]))
        elif kind == "memory":
            result = memory(args[0], int(args[1]))
        elif kind == "long":
            result = long(float(args[0]), args[1])
        else:
            raise SystemExit(f"unknown part {kind!r}")
    except (ImportError, OSError, RuntimeError) as error:
        result = {"error": f"{type(error).__name__}: {error}"}
    print(json.dumps(result), flush=True)
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
