"""Per-doStep cost of each robot-track FMU through fmpy, beside the FMI call floor and the physics.

For each FMU (TrajectoryGenerator, ServoChain, TrackPlant) and for the trivial pythonfmu FMU
(``benchmarks/trivial_slave.py``, which copies its input to its output: the floor that any
pythonfmu FMU pays per step under fmpy), one run of ``--stop-time`` at h = 1 ms measures:

- **set+doStep+get**: the step as a master does it through fmpy's ``FMU2Slave``: one
  ``fmi2SetReal`` of all the inputs, ``fmi2DoStep``, one ``fmi2Get<Type>`` per output type
  (value-reference and value arrays allocated once, as in ``orchestrator.engine.master``);
- **doStep alone**: the time inside the ``fmi2DoStep`` calls of that same loop, timed around
  each call, the cost of an empty ``perf_counter`` pair (measured here) subtracted;
- **direct physics**: the slave's physics function called in a Python loop on the same inputs,
  no FMI: ``scurve_state`` (trajectory), ``servo_sample`` (servo), ``step_rigid_track``
  (plant).

The inputs are those the FMU sees in the closed loop: the servo's command and angle and the
plant's torque recorded from the default system's sampled-data loop (``common.closed_loop``),
so that each FMU takes its usual branches (moving, stopping, stuck). Each FMU is instantiated
and initialised afresh, with the default system's parameters, before each timed loop; its
outputs are checked against the direct loop's. Figures are the median over ``--repeat``
repeats, with the range, in microseconds per step; the ratios are ratios of medians.

Run: ``python benchmarks/bench_fmus.py [--repeat N] [--stop-time S]``.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from time import perf_counter
from typing import NamedTuple

import common
from fmpy import extract
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2Integer,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
)

from fmus.servo_chain import servo_sample
from fmus.track_plant import step_rigid_track
from fmus.trajectory_generator import scurve_durations, scurve_state
from orchestrator.system.description import default_system, model_info

_CTYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}


class Case(NamedTuple):
    """How one FMU is driven and checked, in terms of the direct loop's recorded columns."""

    inputs: tuple[str, ...]  # the FMU's inputs, set in one fmi2SetReal
    columns: tuple[str, ...]  # the recorded columns that feed them, in the same order
    output: str  # the output checked after each step
    expected: str  # the recorded column it must equal


CASES = {
    common.TRIVIAL_MODEL: Case(("u",), ("torque",), "y", "torque"),
    "TrajectoryGenerator": Case((), (), "position", "trajectory_position"),
    "ServoChain": Case(("position_command", "theta"), ("command", "theta_in"), "torque", "torque"),
    "TrackPlant": Case(("torque",), ("torque",), "theta", "theta"),
}


class Driven:
    """One FMU driven through fmpy's FMU2Slave the way a master drives it."""

    def __init__(self, model: str, path: Path, parameters: dict, unzip_dir: str):
        self.model = model
        self.info = model_info(path)
        self.parameters = parameters
        self.fmu = FMU2Slave(
            guid=self.info.guid,
            unzipDirectory=extract(str(path), unzipdir=unzip_dir),
            modelIdentifier=self.info.model_identifier,
            instanceName=model,
        )
        ports = self.info.ports
        inputs, checked = CASES[model].inputs, CASES[model].output
        self.n_in = len(inputs)
        self.in_vr = (fmi2ValueReference * self.n_in)(*(ports[name].value_reference for name in inputs))
        self.in_values = (fmi2Real * self.n_in)()
        self.gets = []  # (fmi2Get<Type>, vr array, count, value array), one per output type
        for t in ("Real", "Integer", "Boolean"):
            outputs = [p for p in ports.values() if p.causality == "output" and p.type == t]
            if outputs:
                vr = (fmi2ValueReference * len(outputs))(*(p.value_reference for p in outputs))
                values = (_CTYPES[t] * len(outputs))()
                self.gets.append((getattr(self.fmu, "fmi2Get" + t), vr, len(outputs), values))
                if ports[checked] in outputs:
                    self.checked = (values, outputs.index(ports[checked]))
        self.calls = (1 if self.n_in else 0) + 1 + len(self.gets)

    def start(self, stop_time: float) -> None:
        """Instantiate and initialise with the parameters (not timed)."""
        fmu = self.fmu
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        fmu.enterInitializationMode()
        for name, value in self.parameters.items():
            port = self.info.ports[name]
            getattr(fmu, "set" + port.type)([port.value_reference], [value])
        fmu.exitInitializationMode()

    def stop(self) -> None:
        self.fmu.terminate()
        self.fmu.fmi2FreeInstance(self.fmu.component)


def run_full(d: Driven, rows: list, h: float) -> float:
    """Set inputs, doStep, get outputs for each row; return the elapsed time."""
    fmu = d.fmu
    c, set_real, do_step = fmu.component, fmu.fmi2SetReal, fmu.fmi2DoStep
    in_vr, n_in, in_values, gets = d.in_vr, d.n_in, d.in_values, d.gets
    start = perf_counter()
    for k, row in enumerate(rows):
        if n_in:
            in_values[:] = row
            set_real(c, in_vr, n_in, in_values)
        do_step(c, k * h, h, fmi2True)
        for get, vr, m, values in gets:
            get(c, vr, m, values)
    return perf_counter() - start


def run_timing_do_step(d: Driven, rows: list, h: float) -> float:
    """The same loop as :func:`run_full`; return the time spent inside the doStep calls."""
    fmu = d.fmu
    c, set_real, do_step = fmu.component, fmu.fmi2SetReal, fmu.fmi2DoStep
    in_vr, n_in, in_values, gets = d.in_vr, d.n_in, d.in_values, d.gets
    inside = 0.0
    for k, row in enumerate(rows):
        if n_in:
            in_values[:] = row
            set_real(c, in_vr, n_in, in_values)
        t0 = perf_counter()
        do_step(c, k * h, h, fmi2True)
        inside += perf_counter() - t0
        for get, vr, m, values in gets:
            get(c, vr, m, values)
    return inside


def timer_pair_cost(n: int) -> float:
    """Total cost of ``n`` empty ``t0 = perf_counter(); inside += perf_counter() - t0`` pairs."""
    inside = 0.0
    for _ in range(n):
        t0 = perf_counter()
        inside += perf_counter() - t0
    return inside


def run_checked(d: Driven, rows: list, h: float) -> list:
    """The loop of :func:`run_full`, recording the checked output after each step (not timed)."""
    fmu = d.fmu
    values, index = d.checked
    out = []
    for k, row in enumerate(rows):
        if d.n_in:
            d.in_values[:] = row
            fmu.fmi2SetReal(fmu.component, d.in_vr, d.n_in, d.in_values)
        fmu.fmi2DoStep(fmu.component, k * h, h, fmi2True)
        for get, vr, m, buffer in d.gets:
            get(fmu.component, vr, m, buffer)
        out.append(values[index])
    return out


def direct_trajectory(p: dict, n: int, h: float) -> float:
    """``scurve_state`` at each new sample instant t_{k+1}, as the FMU's step k takes it."""
    distance, jerk, move_start = p["distance"], p["max_jerk"], p["move_start"]
    tj, ta, tv = scurve_durations(distance, p["max_velocity"], p["max_acceleration"], jerk)
    start = perf_counter()
    for k in range(n):
        scurve_state((k + 1) * h - move_start, distance, tj, ta, tv, jerk)
    return perf_counter() - start


def direct_servo(p: dict, commands: list, thetas: list) -> float:
    """``servo_sample`` on the recorded inputs, its controller state carried along."""
    servo = tuple(p[name] for name in common.SERVO_ARGUMENTS)
    previous_error = integral = 0.0
    start = perf_counter()
    for command, theta in zip(commands, thetas, strict=True):
        _, previous_error, integral, _ = servo_sample(command, theta, previous_error, integral, *servo)
    return perf_counter() - start


def direct_plant(p: dict, torques: list, h: float) -> float:
    """``step_rigid_track`` over each step with the recorded torque held."""
    plant = tuple(p[name] for name in ("inertia", "damping", "coulomb_friction", "static_friction"))
    theta, omega = p["theta_start"], p["omega_start"]
    start = perf_counter()
    for torque in torques:
        theta, omega = step_rigid_track(theta, omega, torque, h, *plant)
    return perf_counter() - start


def main() -> int:
    parser = common.argument_parser(__doc__.splitlines()[0], repeat=15, stop_time=2.0)
    args = parser.parse_args()
    n = common.steps_of(parser, args, minimum=10)
    h, stop_time = common.STEP, n * common.STEP
    print("bench_fmus: cost of one doStep of each FMU through fmpy's FMU2Slave")
    print("\n".join(common.environment()))

    system = default_system()
    parameters = common.slave_parameters(system)
    by_model = {c.fmu: c for c in system.components}
    recorded = common.closed_loop(parameters, n, record=True)
    order = (common.TRIVIAL_MODEL, "TrajectoryGenerator", "ServoChain", "TrackPlant")
    direct = {
        "TrajectoryGenerator": lambda: direct_trajectory(parameters["trajectory"], n, h),
        "ServoChain": lambda: direct_servo(parameters["servo"], recorded["command"], recorded["theta_in"]),
        "TrackPlant": lambda: direct_plant(parameters["plant"], recorded["torque"], h),
    }

    with tempfile.TemporaryDirectory(prefix="robotrack_bench_") as tmp:
        paths = common.build(Path(tmp) / "fmus")
        print(f"FMUs:      built into {Path(tmp) / 'fmus'} with orchestrator.builder.build")
        driven = {}
        try:
            for model in order:
                values = dict(by_model[model].parameters) if model in by_model else {}
                driven[model] = Driven(model, paths[model], values, tempfile.mkdtemp(dir=tmp))
            rows = {  # the inputs of each step, one tuple per step
                model: list(zip(*(recorded[c] for c in CASES[model].columns), strict=True))
                if CASES[model].columns
                else [()] * n
                for model in order
            }

            # Check that each FMU computes what the direct loop computed, on the same inputs.
            checks = {}
            for model in order:
                d = driven[model]
                d.start(stop_time)
                got = run_checked(d, rows[model], h)
                d.stop()
                expected = recorded[CASES[model].expected]
                checks[model] = common.agreement(got, expected)

            def one_round() -> dict:
                sample = {"timer": timer_pair_cost(n)}
                for model in order:
                    d = driven[model]
                    d.start(stop_time)
                    sample[model, "full"] = run_full(d, rows[model], h)
                    d.stop()
                    d.start(stop_time)
                    sample[model, "doStep"] = run_timing_do_step(d, rows[model], h)
                    d.stop()
                    if model in direct:
                        sample[model, "direct"] = direct[model]()
                return sample

            one_round()  # warm-up: first calls, caches, the slaves' module imports
            samples = [one_round() for _ in range(args.repeat)]
        finally:
            for d in driven.values():
                d.fmu.freeLibrary()

    timer = common.Stat.of([s["timer"] / n for s in samples])
    stats = {}
    for model in order:
        stats[model, "full"] = common.Stat.of([s[model, "full"] / n for s in samples])
        stats[model, "doStep"] = common.Stat.of([(s[model, "doStep"] - s["timer"]) / n for s in samples])
        if model in direct:
            stats[model, "direct"] = common.Stat.of([s[model, "direct"] / n for s in samples])

    print(
        f"run:       {n} steps of h = {h * 1e3:g} ms per loop, {args.repeat} timed repeats after one "
        "warm-up round;"
    )
    print(
        f"           an empty perf_counter pair costs {timer.us(0).strip()} µs, "
        "subtracted from 'doStep alone'"
    )
    print()
    print("µs per step: median (min-max) over the repeats")
    header = (
        f"{'FMU':<20}{'calls':>6}  {'set+doStep+get':<24}{'doStep alone':<24}{'direct physics':<24}"
        f"{'full/':>7}{'doStep/':>9}{'full/':>8}"
    )
    print(header)
    print(f"{'':<26}  {'':<24}{'':<24}{'':<24}{'trivial':>7}{'trivial':>9}{'direct':>8}")
    trivial = common.TRIVIAL_MODEL
    for model in order:
        full, alone = stats[model, "full"], stats[model, "doStep"]
        physics = stats.get((model, "direct"))
        ratio_full = full.median / stats[trivial, "full"].median
        ratio_alone = alone.median / stats[trivial, "doStep"].median
        ratio_direct = f"{full.median / physics.median:8.1f}" if physics else f"{'-':>8}"
        print(
            f"{model:<20}{driven[model].calls:>6}  {full.us():<24}{alone.us():<24}"
            f"{physics.us() if physics else '       - (copies u to y)':<24}"
            f"{ratio_full:7.2f}{ratio_alone:9.2f}{ratio_direct}"
        )
    print()
    print("calls: FMI calls per step in set+doStep+get (one set of all inputs, doStep, one get per type)")
    print("check: the FMU's output against the direct loop's on the same inputs (max |difference|):")
    for model in order:
        quantity, column = CASES[model].output, CASES[model].expected
        difference, verdict = checks[model]
        print(f"  {model:<20} {quantity:<9} vs {column:<20} {difference:.3g}  {verdict}")
    return 0 if all(verdict.startswith("agrees") for _, verdict in checks.values()) else 1


if __name__ == "__main__":
    code = main()
    # pythonfmu binaries may crash at process exit after all is written (SPEC section 6):
    # flush, then exit hard.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
