"""Sweep designs: the specification (TOML), the design of experiments, the points.

A sweep is a design of experiments over any parameters of a base system: a full grid, random
points or a Latin hypercube. :func:`load_sweep` reads its specification, :func:`design_values`
draws the factor values, :func:`make_points` turns them into validated :class:`Point` records,
each with the plain-data task a worker runs (:func:`orchestrator.sweep.runner.evaluate`) and
the digest that identifies its result.

Sweep specification (TOML)::


    [sweep]
    design = "grid"            # "grid" (full factorial), "random", or "lhs" (Latin hypercube)
    scenario = "../compliant_original.toml"   # optional base scenario (relative to this file);
                               # default: orchestrator.system.description.default_system()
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

import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fmus import MODELS

from ..builder.build import default_build_dir, module_name
from ..builder.catalogue import resolve_fmus
from ..engine.simulators import native_default
from ..errors import ScenarioError
from ..measure.metrics import DEFAULT_WINDOW
from ..system.description import Experiment, System, default_system, model_info, read_toml, validate
from ..system.scenario import load_scenario
from . import DEFAULT_POINT_TIMEOUT

DESIGNS = ("grid", "random", "lhs")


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
    native: bool | None = None,
) -> list[Point]:
    """Turn the design (or the given factor values) into :class:`Point` records, each validated.

    ``values``: ``{factor name: value}`` per point (default: the spec's design); the points are
    numbered from ``first_index``. The built-in FMUs are built into ``build_dir`` here, before
    any point runs. ``timeout``: each point's wall-time limit [s]. ``native``: run the built-in
    models' native C twins (the same rows; not part of a point's identity; None: as the current
    :func:`orchestrator.engine.simulators.native_fmus` block says).
    """
    native = native_default() if native is None else native
    values = design_values(spec) if values is None else values
    system, experiment = base_case(spec)
    paths = resolve_fmus(system, build_dir, native=native)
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
            "native": bool(native),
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
    """A point's factor values for a message: floats to 6 significant digits (the point's index
    names it exactly), the others as written."""
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v!r}" for k, v in values.items())
