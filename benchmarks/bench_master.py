"""Cost of one master step of ``orchestrator.master.simulate``, beside its two baselines.

In one run, at h = 1 ms over ``--stop-time`` of simulated time:

- **robot track**: ``simulate(default_system(), ...)``, the three FMUs, Gauss-Seidel with the
  results recorded every step and every 10 steps, and Jacobi recording every step;
- **trivial ring**: the bare FMI call floor, three ``TrivialSlave`` FMUs
  (``benchmarks/trivial_slave.py``) connected ``a.y -> b.u -> ... -> a.u`` and run by the same
  ``simulate`` with the same settings: three doSteps and their inputs and outputs per master step,
  no physics;
- **direct physics**: the same sampled-data loop with the slaves' physics functions called in
  plain Python, no FMI (``common.closed_loop``: ``servo_sample`` and the torque, then
  ``step_rigid_track``, then ``scurve_state`` and the smoother recursion). It is checked to give
  the master's ``plant.theta`` (rtol 1e-12).

A master step's cost excludes the fixed cost of a ``simulate`` call (the build check, FMU
extraction, instantiation, initialisation, freeing): each repeat times a run of N steps and a
run of N0 = 10 steps, and the cost per step is ``(W(N) - median W(N0)) / (N - N0)``. The FMI
calls per master step are counted in separate, untimed runs. The real-time factor is simulated
time over wall time: ``h / (cost per step)`` for the loop, ``stop_time / W(N)`` for a whole
``simulate`` call. Figures are medians over ``--repeat`` repeats, with the range; the cases
run interleaved, one round after another, after one warm-up round. The ratios are given of
the medians and of the minima.

Run: ``python benchmarks/bench_master.py [--repeat N] [--stop-time S]``.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from time import perf_counter

import common

from orchestrator import master
from orchestrator.master import simulate
from orchestrator.system import Component, Connection, Experiment, System, default_system

SHORT_STEPS = 10  # N0: the short run that carries the fixed cost of a simulate() call
ALGORITHM_LABEL = {"gauss-seidel": "Gauss-Seidel", "jacobi": "Jacobi"}
#: (algorithm, record every n steps) for both the robot track and the trivial ring
SETTINGS = (("gauss-seidel", 1), ("gauss-seidel", 10), ("jacobi", 1))


def trivial_ring(fmu: Path) -> System:
    """Three TrivialSlave FMUs in a loop: a.y -> b.u, b.y -> c.u, c.y -> a.u."""
    names = ("a", "b", "c")
    return System(
        components=tuple(Component(name, fmu) for name in names),
        connections=tuple(
            Connection(f"{source}.y", f"{target}.u")
            for source, target in zip(names, names[1:] + names[:1], strict=True)
        ),
    )


def experiment(n_steps: int, algorithm: str, every: int) -> Experiment:
    h = common.STEP
    return Experiment(
        stop_time=n_steps * h,
        step_size=h,
        output_interval=None if every == 1 else every * h,
        algorithm=algorithm,
    )


def count_calls(system: System, settings: Experiment, build_dir: Path) -> int:
    """Run ``simulate`` once with every FMI call of the master counted (not timed)."""
    original = master._Instance.call
    count = 0

    def counting(self, name, time, *args):
        nonlocal count
        count += 1
        return original(self, name, time, *args)

    master._Instance.call = counting
    try:
        simulate(system, settings, build_dir=build_dir)
    finally:
        master._Instance.call = original
    return count


def label(kind: str, algorithm: str, every: int) -> str:
    recorded = "every step" if every == 1 else f"every {every} steps"
    return f"{kind}, {ALGORITHM_LABEL[algorithm]}, output {recorded}"


def main() -> int:
    parser = common.argument_parser(__doc__.splitlines()[0], repeat=15, stop_time=2.0)
    args = parser.parse_args()
    n = common.steps_of(parser, args, minimum=10 * SHORT_STEPS)
    h = common.STEP
    print("bench_master: cost of one master step of orchestrator.master.simulate")
    print("\n".join(common.environment()))

    parameters = common.slave_parameters(default_system())
    with tempfile.TemporaryDirectory(prefix="robotrack_bench_") as tmp:
        build_dir = Path(tmp) / "fmus"
        paths = common.build(build_dir)
        print(f"FMUs:      built into {build_dir} with orchestrator.build")
        systems = {"robot track": default_system(), "trivial ring": trivial_ring(paths[common.TRIVIAL_MODEL])}
        cases = [(kind, algorithm, every) for kind in systems for algorithm, every in SETTINGS]

        calls = {}
        for case in cases:
            kind, algorithm, every = case
            long, short = (
                count_calls(systems[kind], experiment(steps, algorithm, every), build_dir)
                for steps in (n, SHORT_STEPS)
            )
            calls[case] = (long - short) / (n - SHORT_STEPS)

        def one_round() -> dict:
            sample = {}
            for case in cases:
                kind, algorithm, every = case
                walls = []
                for steps in (SHORT_STEPS, n):
                    start = perf_counter()
                    result = simulate(systems[kind], experiment(steps, algorithm, every), build_dir=build_dir)
                    walls.append(perf_counter() - start)
                sample[case] = tuple(walls)
                if case == ("robot track", "gauss-seidel", 1):
                    sample["result"] = result
            start = perf_counter()
            common.closed_loop(parameters, n)
            sample["direct"] = perf_counter() - start
            return sample

        one_round()  # warm-up: first loads of the FMUs' libraries and slave modules, caches
        samples = [one_round() for _ in range(args.repeat)]

    # The fixed cost is a constant: take it from the median short run, so that each long run
    # gives one sample of the cost per step and its spread is the long runs' own.
    short = {case: common.Stat.of([s[case][0] for s in samples]) for case in cases}
    per_step = {
        case: common.Stat.of([(s[case][1] - short[case].median) / (n - SHORT_STEPS) for s in samples])
        for case in cases
    }
    whole = {case: common.Stat.of([s[case][1] for s in samples]) for case in cases}
    fixed = {case: short[case].median - SHORT_STEPS * per_step[case].median for case in cases}
    direct = common.Stat.of([s["direct"] / n for s in samples])
    recorded = common.closed_loop(parameters, n, record=True)
    difference, verdict = common.agreement(samples[-1]["result"]["plant.theta"][1:], recorded["theta"])

    print(
        f"run:       {n} master steps of h = {h * 1e3:g} ms ({n * h:g} s simulated) against "
        f"{SHORT_STEPS} steps, {args.repeat} timed repeats after one warm-up round"
    )
    print()
    print("cost per master step: median (min-max) over the repeats; real-time factor = simulated / wall time")
    print(
        f"{'case':<52}{'FMI calls':>10}  {'µs per step':<24}{'µs per call':>12}"
        f"{'RT factor, loop':>17}{'RT factor, run':>16}"
    )
    for case in cases:
        cost = per_step[case]
        print(
            f"{label(*case):<52}{calls[case]:>10g}  {cost.us():<24}{cost.median / calls[case] * 1e6:>12.2f}"
            f"{h / cost.median:>17.1f}{n * h / whole[case].median:>16.1f}"
        )
    print(
        f"{'direct physics, Python loop, no FMI':<52}{0:>10}  {direct.us():<24}{'-':>12}"
        f"{h / direct.median:>17.1f}{h / direct.median:>16.1f}"
    )
    print(
        "  RT factor, loop: h / (µs per step); RT factor, run: stop time / wall time of a whole simulate()\n"
        "  call, its fixed cost included (the direct loop has none)"
    )
    print()
    print("ratios (robot-track master step over the baseline with the same settings),")
    print("of the medians and, less sensitive to other load on the machine, of the minima")
    print(f"{'settings':<40}{'master / direct physics':>26}{'master / trivial floor':>26}")
    for algorithm, every in SETTINGS:
        robot = per_step["robot track", algorithm, every]
        floor = per_step["trivial ring", algorithm, every]
        settings = label("", algorithm, every).removeprefix(", ")
        print(
            f"{settings:<40}{robot.median / direct.median:>14.1f} (min {robot.low / direct.low:4.1f})"
            f"{robot.median / floor.median:>15.2f} (min {robot.low / floor.low:4.2f})"
        )
    print()
    print("fixed cost of one simulate() call (build check, extract, instantiate, initialise, free):")
    for case in cases:
        print(f"  {label(*case):<52}{fixed[case] * 1e3:>8.1f} ms")
    print(
        f"check: direct loop vs master (Gauss-Seidel) plant.theta over {n} steps: "
        f"max |difference| = {difference:.3g} rad, {verdict}"
    )
    return 0 if verdict.startswith("agrees") else 1


if __name__ == "__main__":
    code = main()
    # pythonfmu binaries may crash at process exit after all is written (SPEC section 6):
    # flush, then exit hard.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
