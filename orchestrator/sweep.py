"""Parameter sweeps of the co-simulation on Dask, and the search for the optimal command shaper.

``robotrack sweep SPEC.toml`` runs a design of experiments (a full grid, random points or a
Latin hypercube) over any parameters of the system, one co-simulation per point, and writes
one table row per point: the point's factor values, its status, and the metrics of SPEC
section 5. ``robotrack optimize`` uses the same machinery to choose the shaper of the
trajectory generator (first-order smoother, ZV, ZVD) and its parameters, robustly over an
uncertain plant (:mod:`orchestrator.shaping` holds the design side: candidates, trade-off,
figure).

Execution. By default the points run on a Dask ``LocalCluster`` of worker *processes*, one
thread each: every pythonfmu FMU in a process shares that process's interpreter, so the
parallelism is across processes. ``--scheduler ADDRESS`` uses a running distributed scheduler
instead (its workers need robotrack installed, and the build folder and any scenario file at
the same paths, e.g. on a shared file system). ``--workers 0`` runs the points one after the
other in this process, without Dask. The FMUs are built (or found current) once, before any
point is submitted, into one build folder that every worker uses; a worker that finds them
missing builds them under a file lock.

The table (CSV, stdlib ``csv``, floats at full precision: the shortest text that reads back to
the same double) is appended to, one flushed line per finished point, in the order the points
finish; when every point is done it is rewritten sorted by the point index. A point is known by
its ``point_id``, a digest of everything that determines its result, and nothing else (not its
index: two points with the same content are one point, computed once): the parameter values,
the base scenario's text, the experiment, the metric settings and the
build identity of every FMU (:func:`orchestrator.build.module_name`: the slave's source, the
build module, the pythonfmu version). Run again after an interruption, a sweep reads
the table, keeps the finished points (a half-written last line is dropped) and computes only the
others; a table written by another sweep, or by other FMU sources, is refused rather than
mixed. A point that fails (a refused parameter, an FMI error, a crashed worker, its time limit)
is recorded with ``status = error`` and its message, and the sweep goes on; ``--retry-failed``
computes the failed points again. On a local cluster each worker holds one point at a time, so
a point that crashes its worker process takes no other point with it; the nanny restarts the
worker, the point is tried once more and then recorded as failed (``KilledWorker``). A point's
wall-time limit (``--timeout``) is checked every 1000 steps; if no point at all finishes for
the largest limit plus 120 s, the sweep stops with an error (the table is kept: resume it).

Metrics of each point (SPEC section 5; SI: s, m), at the trajectory's own
``completion_tolerance`` (its ``done`` output) and, with the suffix ``_tolN``, at a completion
tolerance of N encoder counts found from the recorded command (the closed loop does not depend
on the tolerance, so one co-simulation gives them all):

- ``motion_time``: commanded motion time, from ``move_start`` to completion;
- ``unshaped_motion_time``: the same for the raw sampled S-curve of that point (``shaper =
  "none"``, computed in-process from the slave class); ``motion_time_increase`` =
  ``motion_time / unshaped_motion_time - 1`` (a fraction, 0.0345 = +3.45 %);
- ``residual_vibration``: peak-to-peak of the measured position (encoder counts x travel per
  count) over the window from completion; ``residual_vibration_plant``: the same of the plant's
  continuous ``position`` (not quantised); ``residual_vibration_end_effector``: of the plant's
  ``end_effector_position`` where it has one (CompliantTrackPlant), else empty;
- ``settling_time`` (band +-0.1 mm after completion), ``final_error``, ``completion_time``.

Sweep specification (TOML)::

    [sweep]
    design = "grid"            # "grid" (full factorial), "random", or "lhs" (Latin hypercube)
    scenario = "../compliant_original.toml"   # optional base scenario (relative to this file);
                               # default: the default system of orchestrator.system.default_system()
    # points = 64              # random / lhs only: how many points (a grid refuses it)
    # seed = 0                 # random / lhs only: the same seed gives the same points (resume!)

    [experiment]               # overrides of the base scenario's experiment
    stop_time = "auto"         # or seconds; "auto": the point's commanded completion (at the
                               # latest tolerance) + the window + 0.05 s
    step_size = 0.001

    [metrics]
    window = 1.0               # s, residual vibration window (SPEC section 5)
    extra_tolerances = [10]    # encoder counts: also the metrics at these completion tolerances

    [parameters]               # set on every point, INSTANCE.PARAMETER = value
    "trajectory.shaper" = "zv"

    [factors."trajectory.shaper_frequency"]   # a factor: one table column
    min = 100.0                # a range (random/lhs: uniform in it; grid: `count` values, which
    max = 130.0                # random and lhs refuse)
    count = 4
    scale = "linear"           # or "log"

    [factors."servo.kd"]
    values = [0.96, 1.92]      # explicit levels (random/lhs pick among them)

    [factors.friction]         # a label for a factor that sets several parameters at once
    set = ["plant.coulomb_friction", "plant.static_friction"]
    relative = true            # the value multiplies each parameter's base value
    values = [0.8, 1.2]

This is the example of ``docs/sweeps.md`` (saved as ``scenarios/sweeps/example.toml``). Every
point is checked against the FMUs' model descriptions before anything runs (unknown
parameters, wrong types, steps that do not fit a sample time): a bad specification fails at
once, with the point and parameter named.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import itertools
import json
import logging
import math
import os
import socket
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, astuple, dataclass, field, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fmus import MODELS
from fmus.trajectory_generator import TrajectoryGenerator, scurve_durations, shaper_impulses

from .build import default_build_dir, ensure_built, module_name
from .catalogue import resolve_fmus
from .master import simulate
from .metrics import DEFAULT_WINDOW, completion_time, residual_vibration, result_metrics, settling_time
from .results import MM, replacing
from .system import (
    Experiment,
    ScenarioError,
    System,
    default_system,
    load_scenario,
    model_info,
    read_toml,
    validate,
)

DESIGNS = ("grid", "random", "lhs")
DEFAULT_POINT_TIMEOUT = 300.0  # s of wall time per point before it is recorded as failed
AUTO_STOP_MARGIN = 0.05  # s after the residual-vibration window, for stop_time = "auto"
_TIME_TOLERANCE = 1e-9  # fraction of a sample time within which two instants are equal
_HORIZON = 120.0  # s from the start: a command that has not completed by then is an error under "auto"

#: metrics at the primary tolerance (the trajectory's completion_tolerance); the same but
#: final_error are repeated with the suffix _tolN for each extra tolerance of N counts
METRICS = (
    "motion_time",
    "motion_time_increase",
    "unshaped_motion_time",
    "residual_vibration",
    "residual_vibration_plant",
    "residual_vibration_end_effector",
    "settling_time",
    "final_error",
    "completion_time",
)
_PER_TOLERANCE = tuple(m for m in METRICS if m != "final_error")
_LEADING = ("index", "point_id")
_STATUS = ("status", "error")
_TRAILING = ("stop_time", "wall_time", "worker")
_TEXT_COLUMNS = ("point_id", "status", "error", "worker")  # read back as text, never as numbers


class SweepError(RuntimeError):
    """A sweep that cannot run or resume; the message says why."""


class PointTimeout(RuntimeError):
    """A point exceeded its wall-time limit."""


# --- the specification ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Factor:
    """One factor of the design: a table column and the parameters it sets.

    Either ``values`` (explicit levels) or a range ``low``..``high`` (``count`` values on a grid,
    uniform in it for random and Latin-hypercube designs; ``scale`` "linear" or "log"). With
    ``relative`` the value multiplies each target parameter's base value.
    """

    name: str
    targets: tuple[str, ...]
    values: tuple | None = None
    low: float | None = None
    high: float | None = None
    count: int | None = None
    scale: str = "linear"
    relative: bool = False

    def levels(self) -> list:
        """The grid levels: the explicit values, or ``count`` values over the range."""
        if self.values is not None:
            return list(self.values)
        if self.count == 1:
            return [self.low]
        if self.scale == "log":
            return np.geomspace(self.low, self.high, self.count).tolist()
        return np.linspace(self.low, self.high, self.count).tolist()

    def at(self, u: float):
        """The factor's value at ``u`` in [0, 1): uniform over the range, or over the levels."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        if self.scale == "log":
            return float(self.low * (self.high / self.low) ** u)
        return float(self.low + (self.high - self.low) * u)


@dataclass(frozen=True)
class SweepSpec:
    """A design of experiments over a base system (see the module docstring for the TOML form)."""

    factors: tuple[Factor, ...]
    design: str = "grid"
    points: int | None = None
    seed: int = 0
    scenario: Path | None = None
    experiment: Mapping = field(default_factory=dict)  # overrides of the base experiment
    parameters: Mapping = field(default_factory=dict)  # set on every point
    window: float = DEFAULT_WINDOW
    extra_tolerances: tuple[float, ...] = ()  # encoder counts

    def __post_init__(self):
        object.__setattr__(self, "experiment", MappingProxyType(dict(self.experiment)))
        object.__setattr__(self, "parameters", MappingProxyType(dict(self.parameters)))


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its factor values and every parameter it sets.

    ``task`` is what a worker receives (plain data: it crosses process boundaries).
    """

    index: int
    values: Mapping
    overrides: Mapping
    task: Mapping

    @property
    def point_id(self) -> str:
        return self.task["point_id"]


def _fail(where: str, message: str):
    raise ScenarioError(f"{where}: {message}")


def _number(where: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(where, f"{value!r} must be a finite number")
    if positive and value <= 0:
        _fail(where, f"{value!r} must be > 0")
    return float(value)


def _target(where: str, name) -> str:
    instance, dot, parameter = str(name).partition(".")
    if not isinstance(name, str) or not dot or not instance or not parameter:
        _fail(where, f"{name!r} must read 'instance.parameter', e.g. 'servo.kd'")
    return name


def parse_factor(name: str, table: Mapping, where: str) -> Factor:
    """A :class:`Factor` from its TOML table; ``where`` names it in error messages."""
    if not isinstance(table, Mapping):
        _fail(where, "must be a table")
    allowed = {"values", "min", "max", "count", "scale", "set", "relative"}
    unknown = set(table) - allowed
    if unknown:
        _fail(where, f"unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    targets = table.get("set", [name])
    if isinstance(targets, str):
        targets = [targets]
    if not isinstance(targets, list) or not targets:
        _fail(f"{where}.set", "must be a non-empty list of 'instance.parameter'")
    targets = tuple(_target(f"{where}.set" if "set" in table else where, t) for t in targets)
    relative = table.get("relative", False)
    if not isinstance(relative, bool):
        _fail(f"{where}.relative", f"{relative!r} must be true or false")
    scale = table.get("scale", "linear")
    if scale not in ("linear", "log"):
        _fail(f"{where}.scale", f"{scale!r}; allowed: 'linear', 'log'")
    if "values" in table:
        if {"min", "max", "count"} & set(table):
            _fail(where, "give either 'values' or a range ('min', 'max', 'count'), not both")
        values = table["values"]
        if not isinstance(values, list) or not values:
            _fail(f"{where}.values", "must be a non-empty list")
        for value in values:
            if not isinstance(value, (bool, int, float, str)):
                _fail(f"{where}.values", f"{value!r} is not a number, a string or a boolean")
            if relative:
                _number(f"{where}.values", value)
        return Factor(name, targets, values=tuple(values), relative=relative)
    if "min" not in table or "max" not in table:
        _fail(where, "needs 'values' or both 'min' and 'max'")
    low, high = _number(f"{where}.min", table["min"]), _number(f"{where}.max", table["max"])
    if high < low:
        _fail(where, f"max = {high!r} is below min = {low!r}")
    if scale == "log" and low <= 0:
        _fail(f"{where}.min", f"{low!r} must be > 0 on a log scale")
    count = table.get("count")
    if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
        _fail(f"{where}.count", f"{count!r} must be a positive integer")
    return Factor(name, targets, low=low, high=high, count=count, scale=scale, relative=relative)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep specification (TOML); relative paths are taken from the file's folder."""
    path = Path(path)
    data = read_toml(path, "sweep file")
    unknown = set(data) - {"sweep", "experiment", "metrics", "parameters", "factors"}
    if unknown:
        _fail(
            str(path),
            f"unknown top-level key(s) {sorted(unknown)}; allowed: sweep, experiment, "
            "metrics, parameters, factors",
        )
    sweep = data.get("sweep", {})
    unknown = set(sweep) - {"design", "points", "seed", "scenario"}
    if unknown:
        _fail(
            f"{path}: [sweep]", f"unknown key(s) {sorted(unknown)}; allowed: design, points, seed, scenario"
        )
    design = sweep.get("design", "grid")
    if design not in DESIGNS:
        _fail(f"{path}: sweep.design", f"{design!r}; allowed: {', '.join(DESIGNS)}")
    if design == "grid":
        for key in ("points", "seed"):
            if key in sweep:
                _fail(
                    f"{path}: sweep.{key}",
                    "a grid design does not use it (it runs every combination of the factors' levels); "
                    "allowed in [sweep] for a grid design: design, scenario ('points' and 'seed' are "
                    "for the random and lhs designs)",
                )
    points = sweep.get("points")
    if design != "grid" and (isinstance(points, bool) or not isinstance(points, int) or points < 1):
        _fail(
            f"{path}: sweep.points",
            f"{points!r}: a {design} design needs a positive integer number of points",
        )
    seed = sweep.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        _fail(f"{path}: sweep.seed", f"{seed!r} must be a non-negative integer")
    scenario = sweep.get("scenario")
    if scenario is not None:
        scenario = (path.parent / scenario).resolve()
        if not scenario.is_file():
            _fail(f"{path}: sweep.scenario", f"{scenario} does not exist")
    metrics = data.get("metrics", {})
    unknown = set(metrics) - {"window", "extra_tolerances"}
    if unknown:
        _fail(f"{path}: [metrics]", f"unknown key(s) {sorted(unknown)}; allowed: window, extra_tolerances")
    window = _number(f"{path}: metrics.window", metrics.get("window", DEFAULT_WINDOW), positive=True)
    extra = metrics.get("extra_tolerances", [])
    if not isinstance(extra, list):
        _fail(f"{path}: metrics.extra_tolerances", "must be a list of encoder counts")
    extra = tuple(_number(f"{path}: metrics.extra_tolerances", x, positive=True) for x in extra)
    parameters = data.get("parameters", {})
    for key in parameters:
        _target(f"{path}: parameters", key)
    factors = data.get("factors", {})
    if not isinstance(factors, Mapping) or not factors:
        _fail(str(path), 'needs at least one [factors."instance.parameter"] table')
    parsed = tuple(parse_factor(name, table, f"{path}: factors.{name}") for name, table in factors.items())
    for factor in parsed:
        if design == "grid" and factor.values is None and factor.count is None:
            _fail(f"{path}: factors.{factor.name}", "a grid design needs 'count' (or 'values') for a range")
        if design != "grid" and factor.count is not None:
            _fail(
                f"{path}: factors.{factor.name}.count",
                f"a {design} design does not use it (it draws uniformly in the range); allowed for a "
                f"range in a {design} design: min, max, scale, set, relative ('count' is for the grid "
                "design)",
            )
    experiment = dict(data.get("experiment", {}))
    allowed = {"start_time", "stop_time", "step_size", "output_interval", "algorithm", "order"}
    if set(experiment) - allowed:
        _fail(
            f"{path}: [experiment]",
            f"unknown key(s) {sorted(set(experiment) - allowed)}; allowed: {sorted(allowed)}",
        )
    if experiment.get("stop_time") not in (None, "auto"):
        _number(f"{path}: experiment.stop_time", experiment["stop_time"], positive=True)
    return SweepSpec(parsed, design, points, seed, scenario, experiment, parameters, window, extra)


# --- the design ------------------------------------------------------------------------------------


def unit_samples(spec: SweepSpec) -> np.ndarray:
    """The random or Latin-hypercube design in the unit cube, ``points x factors``."""
    d = len(spec.factors)
    if spec.design == "random":
        return np.random.default_rng(spec.seed).random((spec.points, d))
    from scipy.stats import qmc

    return qmc.LatinHypercube(d=d, seed=np.random.default_rng(spec.seed)).random(spec.points)


def design_values(spec: SweepSpec) -> list[dict]:
    """The design's points as ``{factor name: value}``, in their index order."""
    names = [f.name for f in spec.factors]
    if spec.design == "grid":
        return [
            dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(f.levels() for f in spec.factors))
        ]
    return [{f.name: f.at(u) for f, u in zip(spec.factors, row, strict=True)} for row in unit_samples(spec)]


def base_case(spec: SweepSpec) -> tuple[System, Experiment]:
    """The base system and experiment of a sweep: its scenario (or the default system), the
    spec's experiment overrides and fixed parameters applied (``stop_time = "auto"`` kept out)."""
    if spec.scenario is None:
        system, experiment = default_system(), Experiment()
    else:
        system, experiment = load_scenario(spec.scenario)
    overrides = {k: v for k, v in spec.experiment.items() if not (k == "stop_time" and v == "auto")}
    if "order" in overrides:
        overrides["order"] = tuple(overrides["order"])
    experiment = replace(experiment, **overrides)
    return system.with_parameters(dict(spec.parameters)), experiment


def build_identity() -> dict[str, str]:
    """Each model's build identity (its slave module name, a digest of the sources that build it)."""
    return {name: module_name(source) for name, source in MODELS.items()}


def make_points(
    spec: SweepSpec,
    values: Sequence[Mapping] | None = None,
    build_dir: Path | None = None,
    timeout: float = DEFAULT_POINT_TIMEOUT,
    first_index: int = 0,
) -> list[Point]:
    """Turn the design (or the given factor values) into :class:`Point` records, each validated.

    ``values``: ``{factor name: value}`` per point (default: the spec's design); the points are
    numbered from ``first_index``. The built-in FMUs are built into ``build_dir`` here, before
    any point runs. ``timeout``: each point's wall-time limit [s].
    """
    values = design_values(spec) if values is None else values
    system, experiment = base_case(spec)
    paths = resolve_fmus(system, build_dir)
    models = {name: model_info(path) for name, path in paths.items()}
    scenario_text = spec.scenario.read_text() if spec.scenario else None
    identity = build_identity()
    auto = spec.experiment.get("stop_time") == "auto"
    experiment_data = {k: v for k, v in asdict(experiment).items()}
    if auto:
        experiment_data["stop_time"] = "auto"
    points = []
    for i, point_values in enumerate(values):
        overrides = {}
        for factor in spec.factors:
            value = point_values[factor.name]
            for target in factor.targets:
                if factor.relative:
                    value_of = _base_value(system, models, target)
                    overrides[target] = value * value_of
                else:
                    overrides[target] = value
        case = system.with_parameters(overrides)
        check = experiment if not auto else replace(experiment, stop_time=experiment.start_time + 1.0)
        try:
            validate(case, check, {c.name: models[c.name] for c in case.components})
        except ScenarioError as error:
            raise ScenarioError(
                f"sweep point {first_index + i} ({_describe_values(point_values)}): {error}"
            ) from None
        identity_data = {
            "overrides": {k: overrides[k] for k in sorted(overrides)},
            "parameters": {k: spec.parameters[k] for k in sorted(spec.parameters)},
            "scenario": scenario_text,
            "experiment": experiment_data,
            "window": spec.window,
            "extra_tolerances": list(spec.extra_tolerances),
            "build": identity,
        }
        digest = hashlib.sha256(json.dumps(identity_data, sort_keys=True, default=str).encode()).hexdigest()
        task = {
            "index": first_index + i,
            "point_id": digest[:16],
            "values": dict(point_values),
            "overrides": {**spec.parameters, **overrides},
            "scenario": None if spec.scenario is None else str(spec.scenario),
            "experiment": experiment_data,
            "window": spec.window,
            "extra_tolerances": list(spec.extra_tolerances),
            "build_dir": str(Path(default_build_dir() if build_dir is None else build_dir).resolve()),
            "timeout": timeout,
        }
        points.append(Point(first_index + i, dict(point_values), overrides, task))
    return points


def _base_value(system: System, models, target: str) -> float:
    instance, _, parameter = target.partition(".")
    component = system.component(instance)
    if parameter in component.parameters:
        return float(component.parameters[parameter])
    port = models[instance].ports.get(parameter)
    if port is None or port.causality != "parameter" or port.start is None:
        raise ScenarioError(f"relative factor on {target}: {parameter} is not a parameter with a start value")
    return float(port.start)


def _describe_values(values: Mapping) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items())


# --- one point (runs in a worker) ----------------------------------------------------------------

_worker_builds: set[tuple[str, ...]] = set()


def _ensure_worker_build(build_dir: str, names: list[str]) -> None:
    """Build the named FMUs into ``build_dir`` if missing or stale, once per process, under a lock
    (workers on one machine may share the folder)."""
    if (build_dir, *names) in _worker_builds:
        return
    folder = Path(build_dir)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".robotrack-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            ensure_built(folder, names)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    _worker_builds.add((build_dir, *names))


def trajectory_parameters(system: System, instance: str = "trajectory") -> dict | None:
    """The parameters that ``system`` sets on its trajectory instance, or None if that instance
    is not the built-in TrajectoryGenerator (whose slave class can then replay the command)."""
    component = next((c for c in system.components if c.name == instance), None)
    if component is None or component.fmu != "TrajectoryGenerator":
        return None
    return dict(component.parameters)


def command_completion_time(
    time: np.ndarray,
    position: np.ndarray,
    target: float,
    tolerance: float,
    move_start: float,
    sample_time: float,
) -> float | None:
    """Motion completion of a sampled command (SPEC section 4), absolute [s].

    The first sample, at or after ``move_start``, after which the command stays within
    ``tolerance`` [m] of ``target`` to the end of the record; None if it does not end within it.
    The one definition of the sweep's, the optimizer's and the report's completions from a command.
    """
    time = np.asarray(time)
    eligible = time >= move_start - _TIME_TOLERANCE * sample_time
    within = np.abs(np.asarray(position) - target) <= tolerance
    return completion_time(time, eligible & within)


def _command_settles(slave: TrajectoryGenerator) -> float:
    """An instant [s] after which the command of ``slave`` moves only towards its target.

    The raw S-curve has ended and every tap of a ZV/ZVD train has passed it: the command is on
    the target from then on, or (the smoother) its deviation decays by ``e^(-T/tau)`` a sample.
    """
    durations = scurve_durations(slave.distance, slave.max_velocity, slave.max_acceleration, slave.max_jerk)
    delay = 0.0
    if slave.shaper in ("zv", "zvd"):
        delay = shaper_impulses(slave.shaper, slave.shaper_frequency, slave.shaper_damping)[1][-1]
    return slave.move_start + sum(durations) + delay + 2.0 * slave.sample_time


def command_completions(
    parameters: Mapping,
    tolerances: Sequence[float | None],
    start_time: float = 0.0,
    horizon: float = _HORIZON,
) -> list[float | None]:
    """Commanded completion times (absolute, s) of the trajectory with ``parameters``.

    The slave class runs in-process, sample by sample, from ``start_time`` for at most
    ``horizon`` seconds. ``None`` in ``tolerances`` means the slave's own ``done`` (its
    ``completion_tolerance``); a number [m] is a tolerance on the position, with the rule of
    :func:`command_completion_time`. A completion is known once the command can no longer leave
    the band (past :func:`_command_settles`); None if that is not so within the horizon.
    """
    slave = TrajectoryGenerator(instance_name="command")
    for name, value in parameters.items():
        setattr(slave, name, value)
    slave.setup_experiment(start_time, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    target = slave.start_position + slave.distance
    T = slave.sample_time
    settled = _command_settles(slave)
    times, positions, done = [], [], []
    k = 0
    while k * T <= horizon * (1 + _TIME_TOLERANCE):
        t = start_time + k * T
        times.append(t)
        positions.append(slave.position)
        done.append(slave.done)
        deviation = abs(slave.position - target)
        if t >= settled and all(slave.done if tol is None else deviation <= tol for tol in tolerances):
            break
        slave.do_step(t, T)
        k += 1
    else:
        return [None] * len(tolerances)
    return [
        completion_time(np.array(times), np.array(done))
        if tolerance is None
        else command_completion_time(times, positions, target, tolerance, slave.move_start, T)
        for tolerance in tolerances
    ]


def _completion_from_command(result, tolerance: float, trajectory: str = "trajectory") -> float | None:
    """Motion completion for a position tolerance [m], from the recorded command (absolute, s)."""
    move = result.parameters[trajectory]
    return command_completion_time(
        result.time,
        result[f"{trajectory}.position"],
        move["start_position"] + move["distance"],
        tolerance,
        move["move_start"],
        move["sample_time"],
    )


def point_metrics(result, window: float, extra_tolerances: Sequence[float], unshaped: Sequence) -> dict:
    """The metrics of one point's result (see the module docstring); ``unshaped`` holds the raw
    S-curve's completion times, primary tolerance first, then each extra tolerance."""
    row = {}
    primary = result_metrics(result, window=window)
    move = result.parameters["trajectory"]
    travel = result.parameters["servo"]["travel_per_count"]
    measured = result["servo.encoder_counts"] * travel
    target = move["start_position"] + move["distance"]
    row["final_error"] = primary.final_error
    cases = [("", primary.completion_time)]
    cases += [(f"_tol{n:g}", _completion_from_command(result, n * travel)) for n in extra_tolerances]
    for (suffix, completion), raw in zip(cases, unshaped, strict=True):
        values = dict.fromkeys(_PER_TOLERANCE)
        values["completion_time"] = completion
        if raw is not None:
            values["unshaped_motion_time"] = raw - move["move_start"]
        if completion is not None:
            values["motion_time"] = completion - move["move_start"]
            values["residual_vibration"] = residual_vibration(result.time, measured, completion, window)
            for column, output in (
                ("residual_vibration_plant", "plant.position"),
                ("residual_vibration_end_effector", "plant.end_effector_position"),
            ):
                if output in result.columns:
                    values[column] = residual_vibration(result.time, result[output], completion, window)
            values["settling_time"] = settling_time(result.time, measured, target, completion)
            if values["unshaped_motion_time"]:
                values["motion_time_increase"] = values["motion_time"] / values["unshaped_motion_time"] - 1.0
        row.update({f"{name}{suffix}": value for name, value in values.items()})
    return row


def metric_columns(extra_tolerances: Sequence[float]) -> list[str]:
    """The metric columns of a table with these extra tolerances."""
    return list(METRICS) + [f"{m}_tol{n:g}" for n in extra_tolerances for m in _PER_TOLERANCE]


def evaluate(task: Mapping) -> dict:
    """Run one point and return its table row; never raises for a failing point.

    This is what a Dask worker runs. ``task`` is :attr:`Point.task`.
    """
    started = time.perf_counter()
    row = {"index": task["index"], "point_id": task["point_id"], **task["values"]}
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    extra = list(task["extra_tolerances"])
    try:
        if task["scenario"] is None:
            system = default_system()
        else:
            system, _ = load_scenario(task["scenario"])
        system = system.with_parameters(task["overrides"])
        _ensure_worker_build(task["build_dir"], sorted({c.fmu for c in system.components if c.fmu in MODELS}))
        settings = dict(task["experiment"])
        if "order" in settings and settings["order"] is not None:
            settings["order"] = tuple(settings["order"])
        move = trajectory_parameters(system)
        unshaped = [None] * (1 + len(extra))
        if move is not None:
            travel = float(system.component("servo").parameters.get("travel_per_count", _default_travel()))
            tolerances = [None] + [n * travel for n in extra]
            start = float(settings["start_time"])
            unshaped = command_completions({**move, "shaper": "none"}, tolerances, start)
            if settings["stop_time"] == "auto":
                shaped = command_completions(move, tolerances, start)
                if any(t is None for t in shaped):
                    raise SweepError(
                        f"stop_time = 'auto': the command does not complete within {_HORIZON:g} s"
                    )
                stop = max(shaped) + task["window"] + AUTO_STOP_MARGIN
                step = float(settings["step_size"])
                settings["stop_time"] = start + math.ceil((stop - start) / step - 1e-9) * step
        elif settings["stop_time"] == "auto":
            raise SweepError("stop_time = 'auto' needs the built-in TrajectoryGenerator as 'trajectory'")
        experiment = Experiment(**settings)
        row["stop_time"] = experiment.stop_time
        deadline = started + float(task["timeout"])

        def watchdog(done: int, total: int):
            if time.perf_counter() > deadline:
                raise PointTimeout(
                    f"the point exceeded its time limit of {task['timeout']:g} s at step {done} of {total}"
                )

        result = simulate(system, experiment, build_dir=Path(task["build_dir"]), progress=watchdog)
        row.update(point_metrics(result, task["window"], extra, unshaped))
        row.update(status="ok", error="")
    except Exception as error:  # a failing point is recorded, never fatal
        row.update(status="error", error=_one_line(error))
    row["wall_time"] = time.perf_counter() - started
    return row


def _default_travel() -> float:
    from fmus.servo_chain import ServoChain

    return ServoChain(instance_name="defaults").travel_per_count


def _one_line(error: BaseException) -> str:
    text = f"{type(error).__name__}: {error}"
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


def failed_row(task: Mapping, error: BaseException | str) -> dict:
    """The row of a point whose task did not return (a crashed worker, a lost connection)."""
    message = error if isinstance(error, str) else _one_line(error)
    return {
        "index": task["index"],
        "point_id": task["point_id"],
        **task["values"],
        "status": "error",
        "error": message,
    }


# --- the table ----------------------------------------------------------------------------------------


def table_columns(factor_names: Sequence[str], extra_tolerances: Sequence[float]) -> list[str]:
    """Every column of a sweep table, in order."""
    return [*_LEADING, *factor_names, *_STATUS, *metric_columns(extra_tolerances), *_TRAILING]


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse(text: str, column: str = ""):
    if column in _TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


def _by_index(rows: Iterable[Mapping]) -> list[Mapping]:
    """Rows sorted by their index; rows without one (an empty cell) last, in their order."""
    return sorted(rows, key=lambda r: (r.get("index") is None, r.get("index") or 0))


def read_table(path: str | Path) -> list[dict]:
    """The rows of a sweep table, values parsed (numbers, booleans, strings; empty = None).

    A half-written last line (an interrupted write) is left out.
    """
    text = Path(path).read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(text.splitlines())
    return [{key: _parse(value, key) for key, value in row.items()} for row in reader]


def _read_header(path: Path) -> list[str] | None:
    with path.open(newline="") as handle:
        return next(csv.reader(handle), None)


def write_table(path: Path, columns: Sequence[str], rows: Iterable[Mapping]) -> Path:
    """Write a whole table atomically."""
    with replacing(path) as partial, partial.open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_format(row.get(c)) for c in columns])
    return path


# --- execution -----------------------------------------------------------------------------------------


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None = None, timeout: float = 60.0) -> Iterator:
    """A Dask client on a ``LocalCluster`` of ``workers`` processes (one thread each), or
    connected to the distributed scheduler at ``scheduler``. Closed, with its workers, on exit."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler, timeout=timeout) as client:
            client.wait_for_workers(1, timeout=timeout)
            yield client
        return
    # One task per worker at a time: a point that crashes its worker takes no neighbour with it;
    # a point that has crashed two workers is recorded as failed (KilledWorker), not tried again.
    # The workers' statistical profiler (a stack sample every 10 ms, for the dashboard) is off.
    settings = {
        "distributed.scheduler.worker-saturation": 1.0,
        "distributed.scheduler.allowed-failures": 1,
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(settings):
        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # no dashboard; its HTTP server would still try port 8787 and warn if taken
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
                timeout=timeout,
            ) as cluster,
            Client(cluster, timeout=timeout) as client,
        ):
            yield client


def _run_serial(tasks: Iterable[Mapping]) -> Iterator[dict]:
    for task in tasks:
        yield evaluate(task)


def _run_dask(tasks: Sequence[Mapping], client, stall_timeout: float) -> Iterator[dict]:
    """Submit the tasks with a bounded number in flight; yield rows as points finish."""
    from distributed import wait

    threads = max(1, sum(client.nthreads().values()))
    queue = iter(tasks)
    pending = {}

    def submit(task):
        future = client.submit(evaluate, task, key=f"robotrack-point-{task['point_id']}", pure=False)
        pending[future] = task

    for task in itertools.islice(queue, 2 * threads):
        submit(task)
    while pending:
        try:
            finished, _ = wait(list(pending), timeout=stall_timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            raise SweepError(
                f"no point finished within {stall_timeout:g} s; the cluster may be stuck. "
                "The table holds every finished point: run the sweep again to resume."
            ) from None
        for future in finished:
            task = pending.pop(future)
            try:
                row = future.result()
            except Exception as error:  # KilledWorker and the like: the worker, not the point
                row = failed_row(task, error)
            future.release()
            yield row
            next_task = next(queue, None)
            if next_task is not None:
                submit(next_task)


def default_workers() -> int:
    """The number of CPUs this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_points(
    points: Sequence[Point],
    table: str | Path,
    columns: Sequence[str],
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    keep_other: bool = False,
    label: str = "sweep",
    client=None,
    stall_timeout: float | None = None,
) -> dict[str, dict]:
    """Run the points that the table does not hold yet; return every point's row by point_id.

    Parameters
    ----------
    points
        From :func:`make_points`.
    table
        The CSV table: created, or resumed (its finished points are not computed again).
    columns
        The table's columns (:func:`table_columns`); a table with other columns is refused.
    workers, scheduler
        A local cluster of ``workers`` processes (default: one per CPU), or the distributed
        scheduler at ``scheduler``; ``workers = 0`` runs the points in this process without
        Dask. ``client``: an existing Dask client to use instead.
    retry_failed
        Compute the points recorded as failed again.
    keep_other
        Keep rows of points that are not in ``points`` (the optimiser's later stages share one
        table); else such rows mean another sweep wrote the table, and it is refused.
    stall_timeout
        With Dask: give up if no point finishes for this long (default: the largest point
        time limit plus 120 s).
    """
    from tqdm import tqdm

    table = Path(table)
    columns = list(columns)
    wanted: dict[str, Point] = {}
    for point in points:  # a point listed twice (the same content) is one point: its first index
        wanted.setdefault(point.point_id, point)
    rows: dict[str, dict] = {}
    if table.exists():
        header = _read_header(table)
        if header is not None and header != columns:
            raise SweepError(
                f"{table} holds a table with other columns (another sweep, or other factors or "
                "metrics): give another --out or remove it"
            )
        for row in read_table(table):
            rows[str(row["point_id"])] = row
        foreign = [key for key in rows if key not in wanted]
        if foreign and not keep_other:
            raise SweepError(
                f"{table} holds {len(foreign)} point(s) that are not points of this sweep (the "
                "specification, the base scenario or the FMU sources changed since it was written): "
                "give another --out or remove it"
            )
        if retry_failed:
            rows = {key: row for key, row in rows.items() if row.get("status") != "error"}
    # rewrite: drops a half-written line and any failed rows to retry, keeps the order
    write_table(table, columns, _by_index(rows.values()))
    todo = [p.task for p in wanted.values() if p.point_id not in rows]
    workers = default_workers() if workers is None else workers
    if stall_timeout is None:
        stall_timeout = max([float(t["timeout"]) for t in todo], default=0.0) + 120.0
    bar = tqdm(total=len(wanted), initial=len(wanted) - len(todo), desc=label, unit="point", disable=None)
    try:
        with table.open("a", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            with contextlib.ExitStack() as stack:
                if not todo:
                    results: Iterator[dict] = iter(())
                elif client is not None:
                    results = _run_dask(todo, client, stall_timeout)
                elif workers == 0 and scheduler is None:
                    results = _run_serial(todo)
                else:
                    dask = stack.enter_context(dask_client(min(workers, len(todo)), scheduler))
                    results = _run_dask(todo, dask, stall_timeout)
                for row in results:
                    writer.writerow([_format(row.get(c)) for c in columns])
                    handle.flush()
                    rows[row["point_id"]] = {c: _parse(_format(row.get(c)), c) for c in columns}
                    bar.update(1)
    finally:
        bar.close()
    write_table(table, columns, _by_index(rows.values()))
    return {key: rows[key] for key in wanted}


# --- the sweep command ---------------------------------------------------------------------------------


def run_sweep(
    spec: SweepSpec,
    table: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    build_dir: Path | None = None,
    timeout: float = DEFAULT_POINT_TIMEOUT,
) -> list[dict]:
    """Run a whole sweep (resuming ``table``); the rows in the design's order."""
    points = make_points(spec, build_dir=build_dir, timeout=timeout)
    columns = table_columns([f.name for f in spec.factors], spec.extra_tolerances)
    rows = run_points(points, table, columns, workers, scheduler, retry_failed)
    return [rows[p.point_id] for p in points]


def _check_execution(args) -> str:
    """The message for bad --workers or --timeout values, or ''."""
    if args.workers is not None and args.workers < 0:
        return f"--workers {args.workers} must be 0 (no Dask) or more"
    if not (args.timeout > 0 and math.isfinite(args.timeout)):
        return f"--timeout {args.timeout!r} must be a positive number of seconds"
    return ""


def _command_sweep(args) -> int:
    problem = _check_execution(args)
    if problem:
        print(f"robotrack: error: {problem}", file=sys.stderr)
        return 2
    spec = load_sweep(args.spec)
    out = Path(args.out) if args.out else Path("results") / f"{Path(args.spec).stem}.csv"
    started = time.perf_counter()
    try:
        rows = run_sweep(spec, out, args.workers, args.scheduler, args.retry_failed, timeout=args.timeout)
    except SweepError as error:
        print(f"robotrack: error: {error}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - started
    failed = [r for r in rows if r["status"] == "error"]
    workers = default_workers() if args.workers is None else args.workers
    where = args.scheduler or (f"{workers} local worker process(es)" if workers else "this process, no Dask")
    print(
        f"{len(rows)} points ({spec.design} design over {', '.join(f.name for f in spec.factors)}), "
        f"{len(rows) - len(failed)} ok, {len(failed)} failed; {elapsed:.1f} s on {where}"
    )
    for row in failed[:10]:
        print(f"  point {row['index']} failed: {row['error']}")
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more (see the table's error column)")
    ok = [r for r in rows if r["status"] == "ok" and r["residual_vibration"] is not None]
    if ok:
        best = min(ok, key=lambda r: (r["residual_vibration"], r["motion_time"]))
        values = ", ".join(f"{f.name} = {best[f.name]!r}" for f in spec.factors)
        print(
            f"least residual vibration: {best['residual_vibration'] * MM:.4f} mm at {values} "
            f"(commanded motion time {best['motion_time']:.3f} s)"
        )
    print(f"table: {out}")
    return 1 if failed and len(failed) == len(rows) else 0


# --- the optimiser -----------------------------------------------------------------------------------

#: the optimiser's table columns: the candidate's trajectory parameters and the plant variant's
#: multipliers (relative factors on a1, a2 and both friction torques)
OPTIMIZE_FACTORS = (
    Factor("shaper", ("trajectory.shaper",), values=("none", "smoother", "zv", "zvd")),
    Factor("smoother_time_constant", ("trajectory.smoother_time_constant",), values=(0.0,)),
    Factor("shaper_frequency", ("trajectory.shaper_frequency",), values=(0.0,)),
    Factor("shaper_damping", ("trajectory.shaper_damping",), values=(0.0,)),
    Factor("inertia", ("plant.inertia",), values=(1.0,), relative=True),
    Factor("damping", ("plant.damping",), values=(1.0,), relative=True),
    Factor("friction", ("plant.coulomb_friction", "plant.static_friction"), values=(1.0,), relative=True),
)


def optimize(
    table: str | Path,
    scenario: Path | None = None,
    objective: str = "vibration",
    bound: float | None = None,
    uncertainty: float | None = None,
    tolerances: Sequence[float] | None = None,
    quick: bool = False,
    refinements: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    timeout: float = DEFAULT_POINT_TIMEOUT,
    build_dir: Path | None = None,
    client=None,
    rank_by: str = "encoder",
):
    """Search the shaper and its parameters; return a :class:`orchestrator.shaping.Study`.

    The closed loop's dominant mode (python-control) centres a grid of candidates (no shaping,
    the smoother over tau, ZV and ZVD over frequency and damping ratio); each candidate runs on
    every plant variant (the nominal plant and the corners of +-``uncertainty`` on a1, a2 and
    friction), with ``stop_time = "auto"``. Then ``refinements`` rounds evaluate the
    neighbours, at half the spacing, of each shaper's best candidate within the bound at each
    tolerance. ``objective`` "vibration": least worst-case residual vibration with the motion
    time increase at most ``bound`` (a fraction; default the paper's 3.45 %); "time": least
    increase with the worst-case vibration at most ``bound`` [m]. The vibration ranks as the
    encoder measures it (SPEC section 5), ties broken by the plant's continuous position, or
    (``rank_by = "plant"``) the other way round. Every co-simulation goes to ``table``
    (resumable: a second run computes nothing it has). A candidate that the table already holds
    on every plant variant of this study (an earlier run's, with another bound or ranking) is
    evaluated from it, so the answer is the best of everything computed for this study, not only
    of what this run's search visits.
    """
    from . import shaping

    if objective not in ("vibration", "time"):
        raise ValueError(f"objective = {objective!r}; allowed: 'vibration', 'time'")
    if rank_by not in shaping.RANK_BY:
        raise ValueError(f"rank_by = {rank_by!r}; allowed: {', '.join(shaping.RANK_BY)}")
    if bound is None:
        if objective == "time":
            raise ValueError("objective 'time' needs a bound on the residual vibration [m]")
        bound = shaping.DEFAULT_MAX_INCREASE / 100.0
    uncertainty = shaping.DEFAULT_UNCERTAINTY if uncertainty is None else uncertainty
    tolerances = tuple(shaping.DEFAULT_EXTRA_TOLERANCES if tolerances is None else tolerances)
    refinements = (1 if quick else 2) if refinements is None else refinements
    started = time.perf_counter()
    spec = SweepSpec(
        OPTIMIZE_FACTORS, scenario=scenario, experiment={"stop_time": "auto"}, extra_tolerances=tolerances
    )
    system, _ = base_case(spec)
    mode = shaping.closed_loop_mode(system)
    continuous = shaping.closed_loop_mode(system, sampled=False)
    variants = shaping.plant_variants(uncertainty)
    columns = table_columns([f.name for f in OPTIMIZE_FACTORS], tolerances)
    suffixes = {"": "by the trajectory's done output (its completion_tolerance, by default 1 encoder count)"}
    suffixes |= {f"_tol{n:g}": f"within {n:g} encoder counts (from the recorded command)" for n in tolerances}
    evaluated: dict = {}  # Candidate -> [(variant, row)]
    computed = [0]  # co-simulations run now (the others were found in the table)
    workers = default_workers() if workers is None else workers
    where = scheduler or (f"{workers} local worker process(es)" if workers else "this process, without Dask")

    def points_of(candidates):
        """The (candidate, variant) pairs and their points: a point the table holds keeps its
        index there, the others are numbered on from the table's largest."""
        pairs = [(c, v) for c in candidates for v in variants]
        values = [
            {**c.values(), "inertia": v.inertia, "damping": v.damping, "friction": v.friction}
            for c, v in pairs
        ]
        known = _readable_table(table, columns)
        indices = {str(r["point_id"]): r["index"] for r in known if isinstance(r.get("index"), int)}
        following = itertools.count(1 + max(indices.values(), default=-1))
        points = []
        for point in make_points(spec, values, build_dir, timeout):
            if point.point_id not in indices:
                indices[point.point_id] = next(following)
            index = indices[point.point_id]
            points.append(replace(point, index=index, task={**point.task, "index": index}))
        return pairs, points, known

    def reuse():
        """Every candidate that the table holds on every plant variant of this study (an earlier
        run's, with other options): evaluated, so that the answer is the best of all of them."""
        known = {str(r["point_id"]): r for r in _readable_table(table, columns)}
        found = {_candidate(r) for r in known.values()} - {None}
        if not found:
            return 0
        pairs, points, _ = points_of(sorted(found, key=astuple))
        complete = set(found)
        for (candidate, _), point in zip(pairs, points, strict=True):
            if point.point_id not in known:
                complete.discard(candidate)
        for (candidate, variant), point in zip(pairs, points, strict=True):
            if candidate in complete:
                evaluated.setdefault(candidate, []).append((variant, known[point.point_id]))
        return len(complete)

    def run(candidates, client):
        new = list(dict.fromkeys(c for c in candidates if c not in evaluated))
        if not new:
            return
        pairs, points, known = points_of(new)
        known = {str(r["point_id"]) for r in known}
        computed[0] += len({p.point_id for p in points} - known)
        rows = run_points(
            points,
            table,
            columns,
            workers,
            scheduler,
            keep_other=True,
            client=client,
            label=f"optimize, {len(new)} candidates",
        )
        for (candidate, variant), point in zip(pairs, points, strict=True):
            evaluated.setdefault(candidate, []).append((variant, rows[point.point_id]))

    def flat():
        return [(c, v, r) for c, entries in evaluated.items() for v, r in entries]

    reused = reuse()
    with contextlib.ExitStack() as stack:
        if client is None and (workers or scheduler):
            client = stack.enter_context(dask_client(workers, scheduler))
        run(shaping.candidate_grid(mode, quick), client)
        for round_ in range(1, refinements + 1):
            seeds = []
            for suffix in suffixes:
                summaries = shaping.summarize(flat(), suffix)
                for shaper in ("smoother", "zv", "zvd"):
                    best = shaping.choose(summaries, objective, bound, shaper, rank_by)
                    if best is not None:
                        seeds.append(best.candidate)
            run(
                [
                    n
                    for seed in dict.fromkeys(seeds)
                    for n in shaping.refine_around(seed, mode, round_, quick)
                ],
                client,
            )
    rows = flat()
    failures = [f"{c.label()}, {v.label()}: {r['error']}" for c, v, r in rows if r.get("status") != "ok"]
    return shaping.Study(
        mode,
        continuous,
        variants,
        uncertainty,
        objective,
        bound,
        suffixes,
        {suffix: shaping.summarize(rows, suffix) for suffix in suffixes},
        runs=len(rows),
        computed=computed[0],
        failed=len(failures),
        elapsed=time.perf_counter() - started,
        where=where,
        failures=failures,
        rank_by=rank_by,
        reused=reused,
    )


def _readable_table(table: str | Path, columns: Sequence[str]) -> list[dict]:
    """The rows of ``table`` if it exists with these columns, else none (run_points refuses a
    table with other columns)."""
    table = Path(table)
    if not table.exists() or _read_header(table) != list(columns):
        return []
    return read_table(table)


def _candidate(row: Mapping):
    """The optimizer's candidate of a table row, or None if the row names none."""
    from .shaping import Candidate

    names = ("smoother_time_constant", "shaper_frequency", "shaper_damping")
    if row.get("shaper") not in ("none", "smoother", "zv", "zvd"):
        return None
    if not all(isinstance(row.get(n), (int, float)) and not isinstance(row.get(n), bool) for n in names):
        return None
    return Candidate(row["shaper"], *(float(row[n]) for n in names))


# --- the optimize command --------------------------------------------------------------------------


def _command_optimize(args) -> int:
    from . import shaping

    problem = _check_execution(args)
    if problem:
        print(f"robotrack: error: {problem}", file=sys.stderr)
        return 2
    if args.refinements is not None and args.refinements < 0:
        print(f"robotrack: error: --refinements {args.refinements} must be 0 or more", file=sys.stderr)
        return 2
    if args.max_increase is not None and args.max_vibration is not None:
        print("robotrack: error: give --max-increase or --max-vibration, not both", file=sys.stderr)
        return 2
    objective = "time" if args.max_vibration is not None else "vibration"
    bound = (
        args.max_vibration / MM
        if objective == "time"
        else ((args.max_increase if args.max_increase is not None else shaping.DEFAULT_MAX_INCREASE) / 100.0)
    )
    if not all(n > 0 and math.isfinite(n) for n in args.tolerance_counts):
        print(
            f"robotrack: error: --tolerance-counts {args.tolerance_counts} must be positive", file=sys.stderr
        )
        return 2
    if args.uncertainty < 0 or args.uncertainty >= 1:
        print(f"robotrack: error: --uncertainty {args.uncertainty!r} must be in [0, 1)", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        study = optimize(
            scenario=Path(args.scenario).resolve() if args.scenario else None,
            table=out.with_suffix(".csv"),
            objective=objective,
            bound=bound,
            uncertainty=args.uncertainty,
            tolerances=tuple(args.tolerance_counts),
            quick=args.quick,
            refinements=args.refinements,
            workers=args.workers,
            scheduler=args.scheduler,
            timeout=args.timeout,
            rank_by=args.rank_by,
        )
    except SweepError as error:
        print(f"robotrack: error: {error}", file=sys.stderr)
        return 2
    for line in study.report():
        print(line)
    print(f"figure: {study.plot(out.with_suffix('.png'))}")
    print(f"table:  {out.with_suffix('.csv')}")
    return 0


def add_commands(subparsers) -> None:
    """Register ``robotrack sweep`` and ``robotrack optimize``."""
    from . import shaping

    def execution(parser):
        parser.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="a running Dask distributed scheduler, e.g. tcp://10.0.0.1:8786 (default: a "
            "local cluster of processes)",
        )
        parser.add_argument(
            "--workers",
            type=int,
            metavar="N",
            help=f"local worker processes (default: one per CPU, {default_workers()} here; 0 = "
            "no Dask, points run one by one in this process)",
        )
        parser.add_argument(
            "--timeout",
            type=float,
            default=DEFAULT_POINT_TIMEOUT,
            metavar="S",
            help=f"wall-time limit per point, s (default {DEFAULT_POINT_TIMEOUT:g}); a point "
            "over it is recorded as failed",
        )

    sweep = subparsers.add_parser(
        "sweep",
        help="run a design of experiments over the system's parameters, on Dask",
        description="Run a grid, random or Latin-hypercube sweep (SPEC.toml, see docs/sweeps.md); one "
        "co-simulation per point; resumable; a failing point is recorded, not fatal.",
    )
    sweep.add_argument("spec", metavar="SPEC.toml", help="the sweep specification")
    sweep.add_argument(
        "--out", metavar="RESULTS.csv", help="the table (default results/<SPEC>.csv); resumed if it exists"
    )
    sweep.add_argument(
        "--retry-failed", action="store_true", help="compute the failed points of the table again"
    )
    execution(sweep)
    sweep.set_defaults(handler=_command_sweep)

    optimize = subparsers.add_parser(
        "optimize",
        help="choose the command shaper (smoother, ZV, ZVD) and its parameters, robustly",
        description="Minimise the residual vibration (worst case over an uncertain plant) subject to a bound "
        "on the commanded motion time increase (--max-increase, default the paper's "
        f"{shaping.DEFAULT_MAX_INCREASE:g} %%), or the motion time subject to a bound on the vibration "
        "(--max-vibration). Starts from the closed loop's dominant mode (python-control). Prints the "
        "trade-off and draws it with the paper's tau = 0.05 s marked.",
    )
    optimize.add_argument(
        "--max-increase",
        type=float,
        metavar="PCT",
        help="bound on the commanded motion time increase, %% of the raw S-curve's "
        f"(default {shaping.DEFAULT_MAX_INCREASE:g}, the paper's figure)",
    )
    optimize.add_argument(
        "--max-vibration",
        type=float,
        metavar="MM",
        help="instead: bound on the worst-case residual vibration, mm; minimise the time",
    )
    optimize.add_argument(
        "--uncertainty",
        type=float,
        default=shaping.DEFAULT_UNCERTAINTY,
        metavar="FRACTION",
        help="relative uncertainty of a1, a2 and the friction torques (default "
        f"{shaping.DEFAULT_UNCERTAINTY:g}: +-20 %%); the nominal plant and the 8 corners",
    )
    optimize.add_argument(
        "--tolerance-counts",
        type=float,
        nargs="+",
        default=list(shaping.DEFAULT_EXTRA_TOLERANCES),
        metavar="N",
        help="extra completion tolerances, encoder counts, for the trade-off "
        f"(default {' '.join(f'{x:g}' for x in shaping.DEFAULT_EXTRA_TOLERANCES)})",
    )
    optimize.add_argument(
        "--scenario", metavar="SCENARIO.toml", help="base scenario (default: the default system)"
    )
    optimize.add_argument(
        "--rank-by",
        choices=shaping.RANK_BY,
        default="encoder",
        help="the residual vibration that ranks: the encoder's (SPEC section 5, quantised to 0.0147 mm; "
        "default) or the plant's continuous position; the other breaks ties",
    )
    optimize.add_argument(
        "--quick", action="store_true", help="a coarse search (about a minute on two cores)"
    )
    optimize.add_argument(
        "--refinements",
        type=int,
        default=None,
        metavar="N",
        help="local refinement rounds after the grid (default 2, 1 with --quick)",
    )
    optimize.add_argument(
        "--out",
        default="results/optimize",
        metavar="PATH",
        help="PATH.csv (every co-simulation, resumable) and PATH.png (default results/optimize)",
    )
    execution(optimize)
    optimize.set_defaults(handler=_command_optimize)


__all__ = [
    "DESIGNS",
    "Factor",
    "Point",
    "PointTimeout",
    "SweepError",
    "SweepSpec",
    "add_commands",
    "optimize",
    "command_completion_time",
    "command_completions",
    "dask_client",
    "design_values",
    "evaluate",
    "load_sweep",
    "make_points",
    "metric_columns",
    "read_table",
    "run_points",
    "run_sweep",
    "table_columns",
]
