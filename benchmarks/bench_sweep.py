"""Sweep throughput: co-simulations per second on Dask with 1 and 2 workers, beside a plain loop.

The same N points (the paper's 17.5 in move, the smoother's tau from 0 to 0.1 s, a fixed
``--stop-time``) run four ways, interleaved round after round after one warm-up round:

- **plain loop**: ``simulate`` + ``result_metrics`` for each point, one after the other, in this
  process: the floor, with no sweep machinery at all;
- **one Simulator**: the same with one ``orchestrator.Simulator`` reused for every point
  (``run({"trajectory.smoother_time_constant": tau})``): what a sweep worker that keeps its
  FMUs loaded would pay per point, and the projected wall time of a 10,000-point sweep on two
  such workers (one per core, no Dask overhead counted);
- **sweep, no Dask**: ``orchestrator.sweep.runner.run_points`` with ``workers = 0``: the same points
  through the sweep's own machinery (validation, the in-process replay of the command for the
  unshaped motion time, the metrics at two tolerances, the table written line by line), in this
  process;
- **Dask, 1 worker** and **Dask, 2 workers**: ``run_points`` on a ``LocalCluster`` of worker
  processes (one thread each), as ``robotrack sweep`` runs it.

Figures:

- **co-sims/s**: N over the wall time of the N points (the cluster's start excluded);
- **ms per point**: the wall time over N;
- **overhead per point**: against the plain loop, and for Dask with one worker against the sweep
  without Dask (what Dask itself adds per point: serialisation, scheduling, the round trips);
- **cluster**: the start of the cluster with its workers' first point (imports in each worker
  process), and its shutdown; a fixed cost per sweep, not per point.

The figures are medians over ``--repeat`` rounds, with the range (min-max). Every case is
checked to give the same metrics for every point (the plain loop's ``motion_time`` and
``residual_vibration``, and the whole metric columns of the three tables, exactly); the script
exits with status 1, after printing everything, if one differs. It flushes and leaves with
``os._exit``, as the other benchmarks do (SPEC section 6).

With ``--sweep-points M`` it then runs one sweep of M more points (tau from 0 to 0.1 s) on a
cluster of two workers, as ``robotrack sweep`` runs it, after two warm-up points: its wall time
and co-simulations per second, measured rather than projected (the goal: 10,000 points in under
5 minutes), and each worker's resident set after the warm-up, after the first fifth of the points
and at the end (the goal: flat).

With ``--native`` that sweep runs on the built-in models' native C twins (``orchestrator.builder.native``).

Run: ``python benchmarks/bench_sweep.py [--points N] [--repeat R] [--stop-time S] [--sweep-points M]
[--native]``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import common
import numpy as np

from orchestrator.builder.build import ensure_built
from orchestrator.engine.master import Simulator, simulate
from orchestrator.measure.metrics import result_metrics
from orchestrator.sweep import design, runner
from orchestrator.system.description import Experiment, default_system

CASES = ("plain loop", "one Simulator", "sweep, no Dask", "Dask, 1 worker", "Dask, 2 workers")
WARM_UP_POINTS = 2  # per cluster: the workers' imports, before the timed points


def spec_for(n: int, stop_time: float) -> design.SweepSpec:
    taus = tuple(np.linspace(0.0, 0.1, n).tolist())
    factor = design.Factor("trajectory.smoother_time_constant", ("trajectory.smoother_time_constant",), taus)
    return design.SweepSpec((factor,), experiment={"stop_time": stop_time})


def plain_loop(taus, stop_time: float, build_dir: Path) -> tuple[float, list]:
    started = time.perf_counter()
    metrics = []
    for tau in taus:
        system = default_system(smoother_time_constant=tau)
        m = result_metrics(simulate(system, Experiment(stop_time=stop_time), build_dir=build_dir))
        metrics.append((m.motion_time, m.residual_vibration))
    return time.perf_counter() - started, metrics


def simulator_loop(taus, stop_time: float, build_dir: Path) -> tuple[float, list]:
    started = time.perf_counter()
    metrics = []
    with Simulator(default_system(), Experiment(stop_time=stop_time), build_dir=build_dir) as simulator:
        for tau in taus:
            m = result_metrics(simulator.run({"trajectory.smoother_time_constant": tau}))
            metrics.append((m.motion_time, m.residual_vibration))
    return time.perf_counter() - started, metrics


def sweep_run(points, columns, folder: Path, workers: int, client=None) -> tuple[float, list]:
    table = Path(tempfile.mkdtemp(dir=folder)) / "table.csv"
    started = time.perf_counter()
    rows = runner.run_points(points, table, columns, workers=workers, client=client, label="bench")
    elapsed = time.perf_counter() - started
    return elapsed, [rows[p.point_id] for p in points]


def dask_run(points, warm_up, columns, folder: Path, workers: int) -> tuple[float, list, float, float]:
    """(points' wall time, rows, cluster start + first points, shutdown)."""
    started = time.perf_counter()
    stack = contextlib.ExitStack()
    client = stack.enter_context(runner.dask_client(workers))
    sweep_run(warm_up, columns, folder, workers, client)
    startup = time.perf_counter() - started
    try:
        elapsed, rows = sweep_run(points, columns, folder, workers, client)
    finally:
        closing = time.perf_counter()
        stack.close()
        shutdown = time.perf_counter() - closing
    return elapsed, rows, startup, shutdown


def worker_memory(client) -> dict:
    """Each worker's ``(pid, resident set [MB])``, by worker address."""
    import psutil

    def memory() -> tuple[int, float]:
        return os.getpid(), psutil.Process().memory_info().rss / 1e6

    return client.run(memory)


def long_sweep(count: int, stop_time: float, build_dir: Path, folder: Path, native: bool = False) -> None:
    """One sweep of ``count`` points on two workers: wall time, rate, the workers' resident sets
    after the warm-up, after the first fifth of the points and at the end (``native``: on the
    built-in models' native C twins)."""
    spec = spec_for(count, stop_time)
    options = {"native": True} if native else {}  # older commits: no native FMUs
    points = design.make_points(spec, build_dir=build_dir, first_index=20_000, **options)
    warm_up = design.make_points(spec_for(WARM_UP_POINTS, stop_time), build_dir=build_dir, first_index=90_000,
                                 **options)  # fmt: skip
    columns = runner.table_columns([f.name for f in spec.factors], ())
    first = max(1, count // 5)
    with runner.dask_client(2) as client:
        sweep_run(warm_up, columns, folder, 2, client)
        memory = [worker_memory(client)]
        elapsed, rows = 0.0, []
        for part in (points[:first], points[first:]):  # the pause between them is not timed
            if part:
                took, part_rows = sweep_run(part, columns, folder, 2, client)
                elapsed, rows = elapsed + took, rows + part_rows
            memory.append(worker_memory(client))
    failed = sum(row["status"] != "ok" for row in rows)
    busy = sum(row["wall_time"] for row in rows) / 2  # s per worker inside evaluate
    kind = "the native FMUs" if native else "the pythonfmu FMUs"
    print(f"\none sweep of {count} points of {kind} on 2 workers (after {WARM_UP_POINTS} warm-up points):")
    rate = count / elapsed
    print(f"  wall time {elapsed:.1f} s ({elapsed / 60:.2f} min), {rate:.2f} co-sims/s, {failed} failed")
    print(f"  inside the points (their wall_time, summed, over 2): {busy:.1f} s ({busy / elapsed:.1%})")
    for address, (pid, start) in sorted(memory[0].items()):
        counts = [
            sum(row["worker"].endswith(f":{pid}") for row in part) for part in (rows[:first], rows[first:])
        ]
        if any(m.get(address, (None,))[0] != pid for m in memory[1:]):
            print(f"  worker {pid}: {start:.1f} MB after the warm-up; not the same process at the end")
            continue
        middle, end = memory[1][address][1], memory[2][address][1]
        print(
            f"  worker {pid}: {sum(counts)} points, resident set {start:.1f} -> {middle:.1f} MB after its "
            f"first {counts[0]} -> {end:.1f} MB: {(middle - start) * 1e3 / max(counts[0], 1):+.2f} kB per "
            f"point over those, {(end - middle) * 1e3 / max(counts[1], 1):+.2f} kB over the other {counts[1]}"
        )


def stat(samples) -> str:
    s = common.Stat.of(samples)
    return f"{s.median:8.2f} ({s.low:.2f}-{s.high:.2f})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=40, help="points per sweep (default 40)")
    parser.add_argument("--repeat", type=int, default=3, help="timed rounds (default 3)")
    parser.add_argument(
        "--stop-time", type=float, default=2.0, help="simulated time per point, s (default 2)"
    )
    parser.add_argument(
        "--sweep-points",
        type=int,
        default=0,
        help="then one sweep of this many points on 2 workers (default 0: none)",
    )
    parser.add_argument(
        "--native", action="store_true", help="the --sweep-points sweep on the native C twins of the FMUs"
    )
    args = parser.parse_args()
    if args.points < 2 or args.repeat < 1 or not 0.1 <= args.stop_time <= 60 or args.sweep_points < 0:
        parser.error("--points >= 2, --repeat >= 1, 0.1 <= --stop-time <= 60, --sweep-points >= 0")
    folder = Path(tempfile.mkdtemp(prefix="robotrack_bench_sweep_"))
    build_dir = folder / "fmus"
    ensure_built(build_dir, ["TrajectoryGenerator", "ServoChain", "TrackPlant"])
    spec = spec_for(args.points, args.stop_time)
    points = design.make_points(spec, build_dir=build_dir)
    warm_up = design.make_points(
        spec_for(WARM_UP_POINTS, args.stop_time), build_dir=build_dir, first_index=10_000
    )
    columns = runner.table_columns([f.name for f in spec.factors], ())
    taus = [p.values["trajectory.smoother_time_constant"] for p in points]

    print("bench_sweep: sweep throughput on Dask (LocalCluster of processes) beside a plain loop")
    for line in common.environment():
        print(line)
    versions = ", ".join(f"{name} {metadata.version(name)}" for name in ("dask", "distributed"))
    print(f"dask:      {versions}")
    print(f"FMUs:      built into {build_dir} with orchestrator.builder.build")
    print(
        f"run:       {args.points} points (tau 0-0.1 s, the 17.5 in move, {args.stop_time:g} s simulated, "
        f"h = 1 ms) per case, {args.repeat} timed rounds after one warm-up round"
    )
    sys.stdout.flush()

    times = {case: [] for case in CASES}
    startups = {1: [], 2: []}
    shutdowns = {1: [], 2: []}
    results = {}
    for round_ in range(args.repeat + 1):
        timed = round_ > 0
        elapsed, results["plain loop"] = plain_loop(taus, args.stop_time, build_dir)
        if timed:
            times["plain loop"].append(elapsed)
        elapsed, results["one Simulator"] = simulator_loop(taus, args.stop_time, build_dir)
        if timed:
            times["one Simulator"].append(elapsed)
        elapsed, results["sweep, no Dask"] = sweep_run(points, columns, folder, 0)
        if timed:
            times["sweep, no Dask"].append(elapsed)
        for workers in (1, 2):
            case = f"Dask, {workers} worker{'s' if workers > 1 else ''}"
            elapsed, results[case], startup, shutdown = dask_run(points, warm_up, columns, folder, workers)
            if timed:
                times[case].append(elapsed)
                startups[workers].append(startup)
                shutdowns[workers].append(shutdown)

    n = args.points

    def per_point(case, against=None):
        """ms per point of ``case`` (minus ``against``, round by round: paired, so that a slow
        spell of the machine cancels)."""
        return [
            (t - (0.0 if against is None else times[against][r])) / n * 1e3 for r, t in enumerate(times[case])
        ]

    print("\nmedian (min-max) over the rounds; overhead: ms per point above the plain loop, paired by round")
    print(f"{'case':18s} {'co-sims/s':>22s} {'ms per point':>24s} {'overhead, ms':>24s}")
    for case in CASES:
        rate = [n / t for t in times[case]]
        print(f"{case:18s} {stat(rate):>22s} {stat(per_point(case)):>24s} "
              f"{stat(per_point(case, 'plain loop')):>24s}")  # fmt: skip
    ten_thousand = [t / n * 10_000 / 2 for t in times["one Simulator"]]
    print(f"\n10,000 points on two processes with one Simulator each (projected): {stat(ten_thousand)} s")
    dask_itself = stat(per_point("Dask, 1 worker", "sweep, no Dask"))
    print(f"\nDask itself, ms per point (1 worker against the sweep without Dask): {dask_itself}")
    speedup = [one / two for one, two in zip(times["Dask, 1 worker"], times["Dask, 2 workers"], strict=True)]
    print(f"2 workers against 1: {stat(speedup)} times the throughput, on {os.cpu_count()} logical CPUs")
    for workers in (1, 2):
        print(
            f"cluster of {workers}: start + first {WARM_UP_POINTS} points {stat(startups[workers])} s, "
            f"shutdown {stat(shutdowns[workers])} s"
        )

    status = 0
    reference = results["plain loop"]
    print("\ncheck: every case gives the plain loop's metrics, point by point (exact)")
    metric_columns = [c for c in columns if c in runner.metric_columns(())]
    same = results["one Simulator"] == reference
    status |= not same
    print(f"  {'one Simulator':18s} {'agrees' if same else 'DIFFERS'}")
    for case in CASES[2:]:
        rows = results[case]
        got = [(r["motion_time"], r["residual_vibration"]) for r in rows]
        same = got == reference and [[r[c] for c in metric_columns] for r in rows] == [
            [r[c] for c in metric_columns] for r in results["sweep, no Dask"]
        ]
        status |= not same
        print(f"  {case:18s} {'agrees' if same else 'DIFFERS'}")
    sys.stdout.flush()
    if args.sweep_points:
        long_sweep(args.sweep_points, args.stop_time, build_dir, folder, args.native)
    return status


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
