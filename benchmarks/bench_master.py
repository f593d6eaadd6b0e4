"""What a co-simulation costs with robotrack's master, beside a C++ engine, libcosim and the floors.

In one run, pinned to one CPU (``--cpu``; child processes inherit it), at h = 1 ms:

1. **Cost of a master step**, rounds interleaved after one warm-up round:

   - **robot track**: the default system (three FMUs) with a reused
     :class:`orchestrator.Simulator`, Gauss-Seidel recording every output every step and every
     100 steps, and Jacobi every step. A step's cost excludes the fixed cost of a run: each
     round times a run of N steps and one of N0 = 10, and the cost per step is
     ``(W(N) - median W(N0)) / (N - N0)``;
   - **robot track, FMI 3.0**: the same system and settings on the FMI 3.0 twins of the FMUs
     (``Simulator(..., fmi_version=3)``, :mod:`orchestrator.builder.build3`: the same slave code behind
     PythonFMU3's binary and the facade of ``fmus/fmi3/facade.py``), timed in the same rounds,
     interleaved with the FMI 2.0 runs, so that their ratio is measured side by side;
   - **robot track, PythonFMU's plain binary**: the same system and settings on FMUs built
     without robotrack's loader (``CC=false``: the binary is PythonFMU's own, as before the
     loader), timed in the same rounds, so that the loader's cost of a call is measured side by
     side (``orchestrator.builder.loader``: each FMI call goes through one forwarding function);
   - **robot track, native**: the same system and settings on the built-in models' native C twins
     (``Simulator(..., native=True)``, :mod:`orchestrator.builder.native`), timed in the same rounds,
     beside Ecos and libcosim stepping the same native FMUs from an SSP (``export ssp --native``);
   - **robot track, native FMI 3.0, clocks ticked**: the native FMI 3.0 FMUs with their sample
     clocks ticked (``Simulator(..., fmi_version=3, native=True, clocks=True)``,
     :mod:`orchestrator.engine.clocked`), a whole run at h = T and at h = 5T (the master stops at
     every tick), beside the same FMUs without clocks at h = T, in the same rounds;
   - **trivial ring**: three ``TrivialSlave`` FMUs (``benchmarks/trivial_slave.py``, which copy
     their input to their output) in a ring, run the same way: the floor of three pythonfmu
     doSteps with their inputs and outputs, no physics;
   - **Ecos** and **libcosim**: the C++ engine Ecos (``ecospy``) and libcosim (``libcosimpy``)
     stepping the same three FMUs from the SSP that ``robotrack export ssp`` writes, each in a
     child process per round (``benchmarks/child.py``), initialisation excluded, nothing
     recorded; skipped with a note where they are not installed. Ecos needs the tbb wheel's
     ``libtbb.so.12``: the children get ``<sys.prefix>/lib`` on ``LD_LIBRARY_PATH``;
   - **direct physics**: the slaves' physics functions in a plain Python loop, no FMI
     (``common.closed_loop``), checked to give the master's ``plant.theta``.

2. **Fixed cost of a run**, from the same rounds: one-shot ``simulate()`` (extract, load,
   instantiate, initialise, free), a ``Simulator``'s first run (its construction included) and
   a repeated ``Simulator.run`` (reset, initialise); and a whole 2 s run of each.
3. **Memory**: the growth of the resident set over ``--runs`` runs of 10 ms with one
   ``Simulator``, and over ``--runs-oneshot`` one-shot ``simulate()`` calls, each in a child.
4. **A long run**: ``--long-run`` seconds (default one hour: 3.6 M steps), every output
   recorded every step, streamed to a CSV file in a temporary folder, in a child: wall time,
   peak resident set, file size. ``--long-run 0`` skips it.

Figures are medians over ``--repeat`` rounds with the range (min-max); ratios are of the
medians, and of the minima (which other load on a shared machine moves less). On the commit
before the Simulator existed, the script measures ``simulate()`` for every case (printed as such).

Run: ``python benchmarks/bench_master.py [--repeat N] [--stop-time S] [--cpu K] [--long-run S]
[--no-fmi3]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from time import perf_counter

import common
import numpy as np

from orchestrator import Experiment, default_system, simulate
from orchestrator.interop.export import write_ssp
from orchestrator.system.description import Component, Connection, System

try:
    from orchestrator import Simulator
except ImportError:  # the commit before it: every case through simulate()
    Simulator = None
try:
    from orchestrator.engine import stepper
except ImportError:  # the commits before the macro-step loop in C
    stepper = None
try:
    from orchestrator.builder import loader
except ImportError:  # the commits before the FMUs' own loader
    loader = None

HERE = Path(__file__).resolve().parent
SHORT_STEPS = 10  # N0: the short run that carries the fixed cost of a run
#: (label, algorithm, record every n steps)
SETTINGS = (
    ("Gauss-Seidel, output every step", "gauss-seidel", 1),
    ("Gauss-Seidel, output every 100 steps", "gauss-seidel", 100),
    ("Jacobi, output every step", "jacobi", 1),
)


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


def experiment(n_steps: int, algorithm: str = "gauss-seidel", every: int = 1) -> Experiment:
    h = common.STEP
    return Experiment(
        stop_time=n_steps * h,
        step_size=h,
        output_interval=None if every == 1 else every * h,
        algorithm=algorithm,
    )


class Runner:
    """Runs one system with one setting: a reused Simulator, or simulate() when there is none."""

    def __init__(
        self,
        system: System,
        algorithm: str,
        every: int,
        build_dir: Path,
        fmi_version: int = 2,
        python_loop: bool = False,
        native: bool = False,
    ):
        self.system, self.algorithm, self.every, self.build_dir = system, algorithm, every, build_dir
        self.python_loop = python_loop  # the master's Python loop even where the C loop is built
        options = {} if fmi_version == 2 else {"fmi_version": fmi_version}  # older commits: FMI 2.0 only
        if native:
            options["native"] = True
        self.simulator = None if Simulator is None else Simulator(system, build_dir=build_dir, **options)

    def __call__(self, n_steps: int):
        settings = experiment(n_steps, self.algorithm, self.every)
        if self.simulator is None:
            return simulate(self.system, settings, build_dir=self.build_dir)
        if not self.python_loop:
            return self.simulator.run(experiment=settings)
        stepper.ENABLED = False
        try:
            return self.simulator.run(experiment=settings)
        finally:
            stepper.ENABLED = True


def child(*args: str) -> dict:
    """Run ``benchmarks/child.py`` with ``args``; its one JSON line."""
    lib = str(Path(sys.prefix) / "lib")  # Ecos: the tbb wheel's libtbb.so.12
    env = dict(
        os.environ, LD_LIBRARY_PATH=os.pathsep.join(filter(None, [lib, os.environ.get("LD_LIBRARY_PATH")]))
    )
    done = subprocess.run(
        [sys.executable, str(HERE / "child.py"), *args], capture_output=True, text=True, env=env, timeout=7200
    )
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if not lines:
        return {"error": f"no result (exit {done.returncode}): {done.stderr.strip()[-300:]}"}
    return json.loads(lines[-1])


def print_clocked(samples: list, n: int) -> None:
    """The clocked runs' section: their whole runs against the same FMUs without clocks."""
    print()
    print("   FMI 3.0 clocks: a whole run of a reused Simulator on the native FMI 3.0 FMUs, Gauss-Seidel,")
    print("   every output recorded, the same rounds")
    plain = common.Stat.of([s["native FMI 3.0", 1] for s in samples])
    for steps_of in (1, 5):
        run = common.Stat.of([s["clocked", steps_of] for s in samples])
        print(f"   clocks ticked, h = {steps_of}T: {run.median * 1e3:8.2f} ms (min {run.low * 1e3:.2f}), "
              f"{run.median / n * 1e6:.2f} µs a sample time, {run.median / plain.median:.2f} times the run "
              "without clocks at h = T")  # fmt: skip
    print(f"   without clocks, h = T:   {plain.median * 1e3:8.2f} ms (min {plain.low * 1e3:.2f})")
    last = samples[-1]
    fine, coarse, unclocked = (last[key] for key in (("clocked", 1, "result"), ("clocked", 5, "result"),
                                                     ("native FMI 3.0", 1, "result")))  # fmt: skip
    same = all(np.array_equal(fine[c], unclocked[c]) for c in fine.columns)
    same5 = all(np.array_equal(coarse[c], fine[c][::5]) for c in coarse.columns)
    print(f"   the clocked rows at h = T {'equal' if same else 'DIFFER FROM'} the unclocked ones bit for "
          f"bit; at 5T they {'are' if same5 else 'are NOT'} those of h = T at every 5th instant")  # fmt: skip


def pin(cpu: int | None) -> str:
    """Pin this process (and so its children) to one CPU; say which."""
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity on this platform)"
    usable = sorted(os.sched_getaffinity(0))
    cpu = usable[-1] if cpu is None else cpu
    os.sched_setaffinity(0, {cpu})
    return f"pinned to CPU {cpu} (of {usable}), children too"


def main() -> int:
    parser = common.argument_parser(__doc__.splitlines()[0], repeat=15, stop_time=2.0)
    parser.add_argument(
        "--cpu", type=int, default=None, help="the CPU to pin to (default: the last usable one)"
    )
    parser.add_argument("--runs", type=int, default=1000, help="Simulator runs for the memory growth (1000)")
    parser.add_argument(
        "--runs-oneshot", type=int, default=200, help="simulate() calls for its memory growth (200)"
    )
    parser.add_argument(
        "--long-run", type=float, default=3600.0, help="the long run's simulated time [s], 0: none"
    )
    parser.add_argument(
        "--no-fmi3", action="store_true", help="leave out the robot track on its FMI 3.0 twins"
    )
    args = parser.parse_args()
    fmi3 = not args.no_fmi3 and Simulator is not None
    n = common.steps_of(parser, args, minimum=10 * SHORT_STEPS)
    h = common.STEP
    pinned = pin(args.cpu)
    print("bench_master: one co-simulation step and run with robotrack's master, beside Ecos and libcosim")
    print("\n".join(common.environment()))
    print(f"affinity:  {pinned}")
    mode = "simulate() (no Simulator in this commit)" if Simulator is None else "a reused Simulator"
    print(f"master:    the robot track and the trivial ring through {mode}")
    c_loop = stepper is not None and stepper.available()
    if stepper is None:
        print("loop:      the Python loop (no orchestrator.engine.stepper in this commit)")
    else:
        loop = (
            "the C loop (orchestrator.engine._steps)"
            if c_loop
            else "the Python loop: the C loop is not built"
        )
        also = "; and the robot track through the Python loop, for the comparison" if c_loop else ""
        print(f"loop:      {loop}{also}")

    parameters = common.slave_parameters(default_system())
    with tempfile.TemporaryDirectory(prefix="robotrack_bench_") as tmp:
        tmp = Path(tmp)
        build_dir = tmp / "fmus"
        os.environ["ROBOTRACK_BUILD_DIR"] = str(build_dir)  # the children build nothing: they find them
        paths = common.build(build_dir)
        ssp = write_ssp(default_system(), experiment(n), tmp / "track.ssp", step_size=h, build_dir=build_dir)
        print(
            f"FMUs:      built into {build_dir} with orchestrator.builder.build; "
            f"SSP {ssp.name} for Ecos and libcosim"
        )
        systems = {"robot track": default_system(), "trivial ring": trivial_ring(paths[common.TRIVIAL_MODEL])}
        versions = {"robot track": 2, "trivial ring": 2}
        if fmi3:
            from orchestrator.builder.build3 import ensure_built as ensure_built3

            ensure_built3(build_dir, sorted({c.fmu for c in default_system().components}))
            systems["robot track, FMI 3.0"], versions["robot track, FMI 3.0"] = default_system(), 3
            print("           and their FMI 3.0 twins with orchestrator.builder.build3 (PythonFMU3), "
                  "same folder")  # fmt: skip
        python_loop = "robot track, Python loop"
        if c_loop:
            systems[python_loop], versions[python_loop] = default_system(), 2
        plain = "robot track, PythonFMU's plain binary"
        if loader is not None:
            from orchestrator.builder.build import build_all

            compiler, os.environ["CC"] = os.environ.get("CC"), "false"  # no loader: PythonFMU's binary
            try:
                plain_paths = build_all(tmp / "plain")
            finally:
                os.environ.pop("CC") if compiler is None else os.environ.__setitem__("CC", compiler)
            system = default_system()
            for c in system.components:
                system = system.with_component(Component(c.name, plain_paths[c.fmu], c.parameters))
            systems[plain], versions[plain] = system, 2
            print("           and the same FMUs with PythonFMU's plain binary (built with CC=false), for the "
                  "loader's cost")  # fmt: skip
        native = "robot track, native"
        ssp_native = None
        if Simulator is not None and "native" in Simulator.__init__.__code__.co_varnames:
            systems[native], versions[native] = default_system(), 2
            ssp_native = write_ssp(default_system(), experiment(n), tmp / "native.ssp", step_size=h,
                                   build_dir=build_dir, native=True)  # fmt: skip
            print(f"           and the native C twins (orchestrator.builder.native), SSP {ssp_native.name}")
        clocked = {}  # the clocked runs: a reused Simulator each, Gauss-Seidel, every output
        if Simulator is not None and "clocks" in Simulator.__init__.__code__.co_varnames:
            for key, clocks in (("clocked", True), ("native FMI 3.0", False)):
                clocked[key] = Simulator(default_system(), build_dir=build_dir, fmi_version=3, native=True,
                                         clocks=clocks)  # fmt: skip
            print("           and the native FMI 3.0 FMUs with their clocks ticked "
                  "(orchestrator.engine.clocked)")  # fmt: skip
        cases = [(kind, label) for kind in systems for label, _, _ in SETTINGS]
        runners = {(kind, label): Runner(systems[kind], algorithm, every, build_dir, versions[kind],
                                         python_loop=kind == python_loop, native=kind == native)
                   for kind in systems for label, algorithm, every in SETTINGS}  # fmt: skip
        robot = default_system()

        def one_round() -> dict:
            sample = {}
            for case in cases:
                walls = []
                for steps in (SHORT_STEPS, n):
                    start = perf_counter()
                    result = runners[case](steps)
                    walls.append(perf_counter() - start)
                sample[case] = tuple(walls)
                if case == ("robot track", SETTINGS[0][0]):
                    sample["result"] = result
                if case == ("robot track, FMI 3.0", SETTINGS[0][0]):
                    sample["result3"] = result
                if case == (python_loop, SETTINGS[0][0]):
                    sample["result_python"] = result
                if case == (plain, SETTINGS[0][0]):
                    sample["result_plain"] = result
                if case == (native, SETTINGS[0][0]):
                    sample["result_native_run"] = result
            for steps in (SHORT_STEPS, n):  # one-shot simulate(): extract, load, instantiate, free
                start = perf_counter()
                simulate(robot, experiment(steps), build_dir=build_dir)
                sample["simulate", steps] = perf_counter() - start
            if Simulator is not None:  # a Simulator's first run, its construction included
                start = perf_counter()
                with Simulator(robot, experiment(SHORT_STEPS), build_dir=build_dir) as first:
                    first.run()
                sample["first"] = perf_counter() - start
            start = perf_counter()
            common.closed_loop(parameters, n)
            sample["direct"] = perf_counter() - start
            for key, steps_of in (("clocked", 1), ("clocked", 5), ("native FMI 3.0", 1)):
                if key in clocked:
                    coarse = Experiment(stop_time=n * h, step_size=steps_of * h)
                    start = perf_counter()
                    sample[key, steps_of, "result"] = clocked[key].run(experiment=coarse)
                    sample[key, steps_of] = perf_counter() - start
            for tool in ("ecos", "libcosim"):
                sample[tool] = child(tool, str(ssp), str(n))
                if ssp_native is not None:
                    sample[tool, "native"] = child(tool, str(ssp_native), str(n))
            if ssp_native is not None:
                sample["result_native"] = sample.get("result_native_run")
            return sample

        one_round()  # warm-up: first loads of the libraries and slave modules, caches
        samples = [one_round() for _ in range(args.repeat)]

        short = {case: common.Stat.of([s[case][0] for s in samples]) for case in cases}
        per_step = {
            case: common.Stat.of([(s[case][1] - short[case].median) / (n - SHORT_STEPS) for s in samples])
            for case in cases
        }
        whole = {case: common.Stat.of([s[case][1] for s in samples]) for case in cases}
        direct = common.Stat.of([s["direct"] / n for s in samples])
        tools = {}
        for tool in ("ecos", "libcosim"):
            for key in (tool, (tool, "native")) if ssp_native is not None else (tool,):
                errors = [s[key]["error"] for s in samples if "error" in s[key]]
                tools[key] = errors[0] if errors else common.Stat.of([s[key]["per_step"] for s in samples])
        recorded = common.closed_loop(parameters, n, record=True)
        difference, verdict = common.agreement(samples[-1]["result"]["plant.theta"][1:], recorded["theta"])

        print(
            f"run:       {n} master steps of h = {h * 1e3:g} ms ({n * h:g} s simulated) against "
            f"{SHORT_STEPS}, {args.repeat} rounds after one warm-up round"
        )
        print()
        print("1. cost per master step: median (min-max) over the rounds, µs; RT factor = h / cost")
        print(f"{'case':<58}{'µs per step':<26}{'RT factor':>10}")
        rows = [(f"{kind}, {label}", per_step[kind, label]) for kind, label in cases]
        names = {"ecos": "Ecos (C++ engine, ecospy), nothing recorded", "libcosim": "libcosim (libcosimpy)"}
        for tool, label in names.items():
            rows.append((label, tools[tool]))
        rows.append(("direct physics, Python loop, no FMI", direct))
        for label, stat in rows:
            if isinstance(stat, str):
                print(f"{label:<58}not measured: {stat}")
            else:
                print(f"{label:<58}{stat.us():<26}{h / stat.median:>10.1f}")
        print()
        print("   ratios of the robot-track master step (median; of the minima in brackets)")

        def ratio(a: common.Stat, b, invert=False) -> str:
            if isinstance(b, str):
                return "n/a"
            x, y = (b, a) if invert else (a, b)
            return f"{x.median / y.median:6.2f} (min {x.low / y.low:5.2f})"

        print(
            f"   {'settings':<40}{'master/Ecos':>20}{'libcosim/master':>22}"
            f"{'master/direct':>20}{'master/trivial':>20}"
        )
        for label, _, _ in SETTINGS:
            robot_step = per_step["robot track", label]
            print(
                f"   {label:<40}{ratio(robot_step, tools['ecos']):>20}"
                f"{ratio(robot_step, tools['libcosim'], invert=True):>22}{ratio(robot_step, direct):>20}"
                f"{ratio(robot_step, per_step['trivial ring', label]):>20}"
            )
        if fmi3:
            print()
            print("   FMI 3.0 against FMI 2.0: the robot track's master step on the twins, same rounds")
            print(f"   {'settings':<40}{'FMI 3.0 µs':>14}{'FMI 2.0 µs':>14}{'FMI 3.0 / FMI 2.0':>24}")
            for label, _, _ in SETTINGS:
                three, two = per_step["robot track, FMI 3.0", label], per_step["robot track", label]
                print(f"   {label:<40}{three.median * 1e6:>14.2f}{two.median * 1e6:>14.2f}"
                      f"{ratio(three, two):>24}")  # fmt: skip
            same = all(np.array_equal(samples[-1]["result"][c], samples[-1]["result3"][c])
                       for c in samples[-1]["result"].columns)  # fmt: skip
            print(f"   the FMI 3.0 rows of the last round {'equal' if same else 'DIFFER FROM'} the FMI 2.0 "
                  "rows bit for bit")  # fmt: skip

        if c_loop:
            print()
            print("   the C loop against the Python loop (orchestrator.engine.stepper): the robot track, "
                  "same rounds")  # fmt: skip
            print(f"   {'settings':<40}{'C loop µs':>14}{'Python loop µs':>16}{'C / Python':>22}")
            for label, _, _ in SETTINGS:
                fast, slow = per_step["robot track", label], per_step[python_loop, label]
                print(f"   {label:<40}{fast.median * 1e6:>14.2f}{slow.median * 1e6:>16.2f}"
                      f"{ratio(fast, slow):>22}")  # fmt: skip
            same = samples[-1]["result"].rows.tobytes() == samples[-1]["result_python"].rows.tobytes()
            print(
                f"   the two loops' rows of the last round {'are' if same else 'are NOT'} equal bit for bit"
            )

        if ssp_native is not None:
            print()
            print("   the native C twins: the master's step, and Ecos and libcosim on the same native FMUs")
            print(f"   {'settings':<40}{'native µs':>12}{'pythonfmu µs':>14}{'Ecos native µs':>16}"
                  f"{'native/Ecos':>20}{'libcosim/native':>20}")  # fmt: skip
            for label, _, _ in SETTINGS:
                fast, slow = per_step[native, label], per_step["robot track", label]
                ecos, cosim = tools["ecos", "native"], tools["libcosim", "native"]
                ecos_us = "n/a" if isinstance(ecos, str) else f"{ecos.median * 1e6:.2f}"
                print(f"   {label:<40}{fast.median * 1e6:>12.2f}{slow.median * 1e6:>14.2f}{ecos_us:>16}"
                      f"{ratio(fast, ecos):>20}{ratio(fast, cosim, invert=True):>20}")  # fmt: skip
            again = whole[native, SETTINGS[0][0]]
            print(f"   a whole {n * h:g} s run of a reused native Simulator, output every step: "
                  f"{again.median * 1e3:.2f} ms (min {again.low * 1e3:.2f})")  # fmt: skip
            same = samples[-1]["result"].rows.tobytes() == samples[-1]["result_native"].rows.tobytes()
            verdict_native = "are" if same else "are NOT"
            print(f"   the native rows of the last round {verdict_native} the pythonfmu rows bit for bit")

        if clocked:
            print_clocked(samples, n)
            for simulator in clocked.values():
                simulator.close()

        if loader is not None:
            print()
            print("   robotrack's loader against PythonFMU's plain binary (orchestrator.builder.loader): the")
            print("   robot track, same rounds")
            print(f"   {'settings':<40}{'loader µs':>14}{'plain µs':>16}{'loader / plain':>22}")
            for label, _, _ in SETTINGS:
                fast, slow = per_step["robot track", label], per_step[plain, label]
                print(f"   {label:<40}{fast.median * 1e6:>14.2f}{slow.median * 1e6:>16.2f}"
                      f"{ratio(fast, slow):>22}")  # fmt: skip
            same = samples[-1]["result"].rows.tobytes() == samples[-1]["result_plain"].rows.tobytes()
            print(f"   the rows of the last round {'are' if same else 'are NOT'} equal bit for bit")

        print()
        print(
            "2. fixed cost of a run (wall time of a 10-step run minus 10 steps) and a whole run, robot track"
        )
        gs = per_step["robot track", SETTINGS[0][0]].median
        oneshot_short = common.Stat.of([s["simulate", SHORT_STEPS] for s in samples])
        oneshot_whole = common.Stat.of([s["simulate", n] for s in samples])
        print(
            f"   {'one-shot simulate(), fixed cost':<43}"
            f"{(oneshot_short.median - SHORT_STEPS * gs) * 1e3:8.2f} ms"
        )
        if Simulator is not None:
            first = common.Stat.of([s["first"] for s in samples])
            print(
                f"   {'Simulator, first run (construction + run)':<43}"
                f"{(first.median - SHORT_STEPS * gs) * 1e3:8.2f} ms"
            )
        repeated = short["robot track", SETTINGS[0][0]]
        label = "Simulator.run, repeated" if Simulator is not None else "simulate() again"
        print(f"   {label + ', fixed cost':<43}{(repeated.median - SHORT_STEPS * gs) * 1e3:8.2f} ms")
        print(f"   a whole {n * h:g} s run, one-shot simulate()      {oneshot_whole.median * 1e3:8.1f} ms "
              f"(min {oneshot_whole.low * 1e3:.1f})")  # fmt: skip
        again = whole["robot track", SETTINGS[0][0]]
        print(
            f"   a whole {n * h:g} s run, {label:<27}{again.median * 1e3:8.1f} ms (min {again.low * 1e3:.1f})"
        )
        print("   (output every step; the 100-step setting's whole run: "
              f"{whole['robot track', SETTINGS[1][0]].median * 1e3:.1f} ms)")  # fmt: skip

        print()
        print("3. memory: growth of the resident set over many 10 ms runs in one process (a child each)")
        for kind, runs in (("simulator", args.runs), ("simulate", args.runs_oneshot)):
            if kind == "simulator" and Simulator is None:
                print("   reused Simulator: none in this commit")
                continue
            got = child("memory", kind, str(runs))
            label = "reused Simulator.run" if kind == "simulator" else "one-shot simulate()"
            if "error" in got:
                print(f"   {label}: not measured: {got['error']}")
            else:
                print(
                    f"   {label:<24}{runs:>6} runs: {got['growth'] / 1e6:7.2f} MB, "
                    f"{got['growth'] / runs / 1e3:7.2f} kB per run ({got['per_run'] * 1e3:.2f} ms per run)"
                )

        if args.long_run > 0:
            print()
            steps = round(args.long_run / h)
            print(
                f"4. a long run: {args.long_run:g} s simulated ({steps} steps), "
                "every output every step, to CSV"
            )
            got = child("long", repr(args.long_run), str(tmp / "long.csv"))
            if "error" in got:
                print(f"   not measured: {got['error']}")
            else:
                print(
                    f"   {got['how']}: wall {got['wall']:.1f} s "
                    f"({got['wall'] / steps * 1e6:.2f} µs per step, CSV included), "
                    f"peak RSS {got['peak_rss'] / 1e6:.0f} MB, CSV {got['csv_bytes'] / 1e6:.0f} MB"
                )
        print()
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
