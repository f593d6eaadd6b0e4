"""Real-time runs on this machine: the lateness of the communication points at a 1 ms step.

    python benchmarks/bench_realtime.py [--stop-time S] [--repeat N]

The default system (the paper's move, servo at 1 ms) on a reused ``orchestrator.Simulator``,
paced at factors 1 and 10 (``Simulator.run(real_time=FACTOR)``), on the pythonfmu FMUs and on
their native C twins (``native=True``), then once more at each factor with the OPC UA server
publishing every output at 50 Hz (``live=OpcUaServer(...)``, no client). For each: the achieved
factor and the lateness of the points (median, 99th percentile, maximum; how many were later
than one step of wall time, h / FACTOR). Every paced run's rows are checked against the unpaced
run's, byte for byte. Last, what pacing costs when it is off: the unpaced run's time per macro
step, the median of ``--repeat`` runs (compare it with the same figure of the tree before pacing
existed: ``git stash`` or another checkout, the same command).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from orchestrator import Experiment, Simulator, default_system
from orchestrator.engine import stepper
from orchestrator.live.opcua import OpcUaServer


def _row(label: str, lateness) -> str:
    ms = 1e3
    return (
        f"{label:34s} {lateness.factor:6g} {lateness.achieved:9.4f} {lateness.median * ms:9.3f} "
        f"{lateness.p99 * ms:9.3f} {lateness.maximum * ms:9.3f} {lateness.late:7d} / {lateness.points}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=2.0, help="simulated seconds per paced run")
    parser.add_argument("--repeat", type=int, default=5, help="unpaced runs timed for the cost of pacing off")
    args = parser.parse_args()
    experiment = Experiment(stop_time=args.stop_time)
    machine = f"{platform.machine()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}"
    loop = "C" if stepper.available() else "Python"
    print(f"robotrack real-time benchmark: {machine}; Python {platform.python_version()}; the macro-step "
          f"loop in {loop}")  # fmt: skip
    print(f"the default system, {experiment.n_steps} macro steps of 1 ms ({args.stop_time:g} s) per run\n")
    print(f"{'':34s} {'':6s} {'':9s} {'lateness [ms]':>29s} {'later than':>17s}")
    columns = ("factor", 6), ("achieved", 9), ("median", 9), ("p99", 9), ("max", 9), ("one step", 17)
    print(" " * 34 + "".join(f" {name:>{width}s}" for name, width in columns))
    costs = {}
    for native in (False, True):
        kind = "native C twins" if native else "pythonfmu FMUs"
        with Simulator(default_system(), experiment, native=native) as simulator:
            reference = simulator.run()
            for factor in (1, 10):
                paced = simulator.run(real_time=factor)
                assert paced.rows.tobytes() == reference.rows.tobytes(), "the paced rows are the unpaced ones"
                print(_row(kind, paced.lateness))
            for factor in (1, 10):
                with OpcUaServer("opc.tcp://127.0.0.1:0/robotrack", 50.0, say=lambda line: None) as server:
                    paced = simulator.run(real_time=factor, live=server)
                assert paced.rows.tobytes() == reference.rows.tobytes(), "the paced rows are the unpaced ones"
                print(_row(f"{kind}, OPC UA at 50 Hz", paced.lateness))
            times = []
            for _ in range(args.repeat):
                started = time.perf_counter()
                simulator.run()
                times.append(time.perf_counter() - started)
            costs[kind] = statistics.median(times) / experiment.n_steps
    print("\nunpaced (pacing off), the median of", args.repeat, "runs per macro step:")
    for kind, cost in costs.items():
        print(f"  {kind:16s} {cost * 1e6:8.2f} us")


if __name__ == "__main__":
    main()
