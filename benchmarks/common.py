"""What the two benchmarks share: the build, the report header, statistics, the direct loop.

The direct loop (:func:`closed_loop`) is the robot track's sampled-data loop with the slaves'
physics functions called in plain Python, no FMI: at each step ``k`` (``t_k = k*h``, ``h`` the
sample time of both the servo and the trajectory)::

    servo:       servo_sample(position(t_k), theta(t_k), ...) -> dac_k,
                 torque = dac_k * dac_gain * amplifier_gain * torque_constant
    plant:       step_rigid_track(theta, omega, torque, h, ...), position/velocity = lead * ...
    trajectory:  scurve_state(t_{k+1} - move_start, ...) and the smoother recursion -> position(t_{k+1})

which is the order (servo -> plant -> trajectory) and the arithmetic of the Gauss-Seidel
master at ``h = T``. The trajectory's smoother is written out here (it lives in the slave's
``_take_sample``, not in a function), so the benchmarks check every time that this loop and
the FMUs agree (:func:`agreement`): a change to a slave that is not made here shows up there.
The parameter values are the default system's (:func:`orchestrator.system.description.default_system`)
over the slaves' own defaults, read from the slave classes run in-process.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

import orchestrator
from fmus.servo_chain import ServoChain, servo_sample
from fmus.track_plant import TrackPlant, step_rigid_track
from fmus.trajectory_generator import TrajectoryGenerator, scurve_durations, scurve_state
from orchestrator import __version__ as robotrack_version
from orchestrator.builder.build import build_fmu, ensure_built
from orchestrator.system.description import System

#: the orchestrator package measured (the installed one, or another tree on PYTHONPATH)
PACKAGE = Path(orchestrator.__file__).resolve().parent
#: communication step of every benchmark [s]: the servo's and the trajectory's sample time
STEP = 1e-3
#: the robot track's FMUs, in the master's Gauss-Seidel order
ROBOT_MODELS = ("ServoChain", "TrackPlant", "TrajectoryGenerator")
TRIVIAL_MODEL = "TrivialSlave"
TRIVIAL_SOURCE = Path(__file__).resolve().with_name("trivial_slave.py")
SLAVE_CLASSES = {
    "TrajectoryGenerator": TrajectoryGenerator,
    "ServoChain": ServoChain,
    "TrackPlant": TrackPlant,
}
#: the parameters that servo_sample takes after its inputs and state, in its order
SERVO_ARGUMENTS = (
    "sample_time", "kp", "kd", "ki", "gain_convention", "integrator_limit", "dac_bits",
    "encoder_resolution", "travel_per_count",
)  # fmt: skip
_TIME_TOLERANCE = 1e-9  # the trajectory slave's, fraction of the sample time


def build(out_dir: Path) -> dict[str, Path]:
    """Build the three robot-track FMUs and the trivial FMU into ``out_dir``; name -> FMU path."""
    paths = ensure_built(out_dir, list(ROBOT_MODELS))
    paths[TRIVIAL_MODEL] = build_fmu(TRIVIAL_SOURCE, out_dir)
    return paths


def argument_parser(description: str, repeat: int, stop_time: float) -> argparse.ArgumentParser:
    """The options both benchmarks take: ``--repeat`` and ``--stop-time``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(
        "--repeat", type=int, default=repeat, help=f"timed repeats of each case (default {repeat})"
    )
    parser.add_argument(
        "--stop-time",
        type=float,
        default=stop_time,
        help=f"simulated time per run [s], in steps of {STEP * 1e3:g} ms (default {stop_time:g})",
    )
    return parser


def steps_of(parser: argparse.ArgumentParser, args: argparse.Namespace, minimum: int) -> int:
    """Check ``--repeat`` and ``--stop-time`` and return the number of steps of ``STEP``."""
    if args.repeat < 1:
        parser.error(f"--repeat {args.repeat} must be at least 1")
    n = round(args.stop_time / STEP)
    if not math.isfinite(args.stop_time) or abs(n * STEP - args.stop_time) > 1e-9 * max(1.0, args.stop_time):
        parser.error(f"--stop-time {args.stop_time!r} must be a whole number of {STEP!r} s steps")
    if n < minimum:
        parser.error(
            f"--stop-time {args.stop_time!r} must be at least {minimum * STEP!r} s ({minimum} steps)"
        )
    return n


def environment() -> list[str]:
    """Lines describing the machine, the interpreter and the library versions."""
    cpu = platform.processor() or platform.machine()
    try:
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]  # fmt: skip
        cpu = names[0] if names else cpu
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=PACKAGE,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "none (not committed yet)"
    versions = ", ".join(f"{name} {metadata.version(name)}" for name in ("fmpy", "pythonfmu", "numpy"))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    return [
        f"date:      {datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds')}",
        f"command:   python {' '.join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])}",
        f"python:    {platform.python_implementation()} {sys.version.split()[0]} ({sys.executable})",
        f"platform:  {platform.platform()}",
        f"cpu:       {cpu}, {os.cpu_count()} logical CPUs ({usable} usable), load average {load}",
        f"libraries: {versions}, robotrack {robotrack_version} (git {commit}, {PACKAGE})",
        "clock:     time.perf_counter, resolution "
        f"{time.get_clock_info('perf_counter').resolution:g} s; garbage collector on",
    ]


def agreement(got: Sequence[float], expected: Sequence[float], rtol: float = 1e-12) -> tuple[float, str]:
    """Max absolute difference of two sequences, and "agrees" if within ``rtol`` of the largest value."""
    got, expected = np.asarray(got, dtype=float), np.asarray(expected, dtype=float)
    difference = float(np.max(np.abs(got - expected)))
    scale = float(np.max(np.abs(expected)))
    return difference, ("agrees" if difference <= rtol * scale else "DIFFERS") + f" (rtol {rtol:g})"


@dataclass(frozen=True)
class Stat:
    """Median and range of repeated measurements (seconds or any unit)."""

    median: float
    low: float
    high: float
    n: int

    @classmethod
    def of(cls, samples: Sequence[float]) -> Stat:
        return cls(statistics.median(samples), min(samples), max(samples), len(samples))

    def us(self, width: int = 8) -> str:
        """``median (min-max)`` in microseconds."""
        return f"{self.median * 1e6:{width}.2f} ({self.low * 1e6:.2f}-{self.high * 1e6:.2f})"


def slave_parameters(system: System) -> dict[str, dict[str, object]]:
    """Each component's parameters as its slave runs them: the system's over the slave defaults."""
    values = {}
    for component in system.components:
        slave = SLAVE_CLASSES[component.fmu](instance_name=component.name)
        for name, value in component.parameters.items():
            setattr(slave, name, value)
        if hasattr(slave, "setup_experiment"):
            slave.setup_experiment(0.0, None, None)
        slave.exit_initialization_mode()  # validates, as the FMU does
        values[component.name] = {
            v.name: getattr(slave, v.name) for v in slave.vars.values() if v.causality.name == "parameter"
        }
    return values


def closed_loop(parameters: Mapping[str, Mapping[str, object]], n_steps: int, record: bool = False):
    """Run the sampled-data loop for ``n_steps`` of ``STEP`` without FMI (see the module docstring).

    Returns the final ``(theta, omega)``, or with ``record`` a dict of per-step lists: the
    servo's inputs ``command`` and ``theta_in`` at ``t_k``, the plant's input ``torque``, and
    ``theta`` and ``trajectory_position`` at ``t_{k+1}``.
    """
    tr, sv, pl = parameters["trajectory"], parameters["servo"], parameters["plant"]
    T = STEP
    if tr["sample_time"] != T or sv["sample_time"] != T:
        raise ValueError(f"the direct loop runs at h = sample_time = {T!r} s for both servo and trajectory")
    # trajectory
    distance, start_position, move_start = tr["distance"], tr["start_position"], tr["move_start"]
    jerk, tau, tolerance = tr["max_jerk"], tr["smoother_time_constant"], tr["completion_tolerance"]
    tj, ta, tv = scurve_durations(distance, tr["max_velocity"], tr["max_acceleration"], jerk)
    done_from = move_start - _TIME_TOLERANCE * T
    # servo
    servo = tuple(sv[name] for name in SERVO_ARGUMENTS)  # servo_sample's arguments after the state
    dac_gain, amplifier_gain, torque_constant = sv["dac_gain"], sv["amplifier_gain"], sv["torque_constant"]
    # plant
    inertia, damping, coulomb, static, lead = (
        pl["inertia"], pl["damping"], pl["coulomb_friction"], pl["static_friction"], pl["lead"]
    )  # fmt: skip

    def trajectory_sample(k, filtered, done):
        t = k * T
        p, v, a = scurve_state(t - move_start, distance, tj, ta, tv, jerk)
        raw = (p - distance, v, a)
        if tau == 0.0:
            filtered = list(raw)
            position = start_position + p
        else:
            decay = math.exp(-T / tau)
            filtered = [decay * filtered[i] + (1.0 - decay) * raw[i] for i in range(3)]
            position = start_position + (distance + filtered[0])
        if not done and t >= done_from:
            done = abs(filtered[0]) <= tolerance
        return filtered, position, done

    theta, omega = float(pl["theta_start"]), float(pl["omega_start"])
    previous_error = integral = 0.0
    filtered, command, done = trajectory_sample(0, [-distance, 0.0, 0.0], False)
    log = {name: [] for name in ("command", "theta_in", "torque", "theta", "trajectory_position")}
    for k in range(n_steps):
        if record:
            log["command"].append(command)
            log["theta_in"].append(theta)
        _, previous_error, integral, dac = servo_sample(command, theta, previous_error, integral, *servo)
        torque = dac * dac_gain * amplifier_gain * torque_constant
        theta, omega = step_rigid_track(theta, omega, torque, T, inertia, damping, coulomb, static)
        _position, _velocity = lead * theta, lead * omega  # the plant's outputs, as it computes them
        filtered, command, done = trajectory_sample(k + 1, filtered, done)
        if record:
            log["torque"].append(torque)
            log["theta"].append(theta)
            log["trajectory_position"].append(command)
    return log if record else (theta, omega)
