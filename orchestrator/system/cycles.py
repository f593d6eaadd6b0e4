"""A cycle of moves: a wafer-handling sequence run as one co-simulation.

A :class:`Cycle` is a list of :class:`CycleMove` (an absolute target on the track, optional
velocity, acceleration and jerk limits, a dwell after the move), repeated ``repeats`` times, with
the rule that says when a move is complete (``completion_rule``): ``"command"`` (the default,
SPEC section 4: the command's S-curve has ended within one encoder count of the target) or
``"in_position"`` (also the measured position within ``in_position_window`` of the target for
``in_position_time``, a motion controller's in-position check). The TrajectoryGenerator FMU runs
it (its ``move_count``, ``cycle_count`` and ``move_*[i]`` parameters: ``fmus/trajectory_generator.py``
states the semantics); this module turns a cycle into those parameters (:meth:`Cycle.parameters`),
into a system (:func:`with_cycle`: the in-position rule also connects ``plant.position ->
trajectory.measured_position``, which orders the loop servo -> trajectory -> plant) and back
(:func:`cycle_of`), and reads the ``[cycle]`` table of a scenario file (:func:`cycle_from_table`)::

    [cycle]
    repeats = 3                      # the list runs three times
    completion_rule = "in_position"  # or "command" (the default)
    in_position_window = 1e-4        # m (default 0.1 mm)
    in_position_time = 0.02          # s (default 20 ms)
    # measurement = "plant.position" # the output the check reads (default: the encoder side)
    # start_position = 0.0           # m; default: the last move's target (every cycle the same)
    moves = [
        { target = 0.4445, dwell = 2.0 },                       # m, s
        { target = 0.0889, dwell = 2.0, max_velocity = 0.5 },   # m/s; limits default to the
    ]                                                           # trajectory's max_velocity, ...

Every value is SI and checked here, before anything is built or run (:meth:`Cycle.check`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

from fmus.track_plant import DEFAULT_LEAD
from fmus.trajectory_generator import (
    COMPLETION_RULES,
    DEFAULT_IN_POSITION_TIME,
    DEFAULT_IN_POSITION_WINDOW,
    MAX_MOVES,
    TrajectoryGenerator,
    indexed,
)

from ..errors import ScenarioError
from .description import Connection, System, Value, default_system

#: the connection that the in-position check needs (from the plant's encoder-side position)
MEASUREMENT = Connection("plant.position", "trajectory.measured_position")
_LIMITS = ("max_velocity", "max_acceleration", "max_jerk")
_MOVE_KEYS = ("target", "dwell", *_LIMITS)
_CYCLE_KEYS = (
    "moves",
    "repeats",
    "start_position",
    "completion_rule",
    "in_position_window",
    "in_position_time",
    "measurement",
)


def _finite(where: str, value, minimum: float | None = None, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        allowed = (
            "a finite number" if minimum is None else f"a finite number {'>' if strict else '>='} {minimum!r}"
        )
        raise ScenarioError(f"{where} = {value!r} is not a finite number: it must be {allowed}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ScenarioError(
            f"{where} = {value!r} is out of range: it must be {'>' if strict else '>='} {minimum!r}"
        )
    return float(value)


@dataclass(frozen=True)
class CycleMove:
    """One move of a cycle: to ``target`` [m], within the limits [m/s, m/s^2, m/s^3] (None: the
    trajectory generator's own), then ``dwell`` [s] at rest (the wafer's pick or place)."""

    target: float
    dwell: float = 0.0
    max_velocity: float | None = None
    max_acceleration: float | None = None
    max_jerk: float | None = None


@dataclass(frozen=True)
class Cycle:
    """A sequence of moves run ``repeats`` times; see the module docstring."""

    moves: tuple[CycleMove, ...]
    repeats: int = 1
    start_position: float | None = None  # m; None: the last move's target
    completion_rule: str = "command"
    in_position_window: float = DEFAULT_IN_POSITION_WINDOW  # m
    in_position_time: float = DEFAULT_IN_POSITION_TIME  # s
    #: the output that the in-position check reads, "instance.variable" (a connection, not a parameter)
    measurement: str = MEASUREMENT.source

    def __post_init__(self):
        object.__setattr__(self, "moves", tuple(self.moves))

    @property
    def start(self) -> float:
        """Where the track rests before the first move [m]."""
        return self.moves[-1].target if self.start_position is None else self.start_position

    @property
    def move_count(self) -> int:
        """Moves in the whole sequence (the list times ``repeats``)."""
        return len(self.moves) * self.repeats

    def check(self, where: str = "cycle") -> Cycle:
        """Raise :class:`ScenarioError` naming the first bad field, its value and what is allowed."""
        if not 1 <= len(self.moves) <= MAX_MOVES:
            raise ScenarioError(
                f"{where}.moves has {len(self.moves)} moves: a cycle has 1 to {MAX_MOVES} (the "
                "TrajectoryGenerator's move slots)"
            )
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or self.repeats < 1:
            raise ScenarioError(f"{where}.repeats = {self.repeats!r} must be an integer >= 1")
        if self.start_position is not None:
            _finite(f"{where}.start_position", self.start_position)
        if self.completion_rule not in COMPLETION_RULES:
            raise ScenarioError(
                f"{where}.completion_rule = {self.completion_rule!r} is not one of "
                f"{', '.join(repr(r) for r in COMPLETION_RULES)}"
            )
        instance, dot, variable = str(self.measurement).partition(".")
        if not isinstance(self.measurement, str) or not (instance and dot and variable):
            raise ScenarioError(
                f"{where}.measurement = {self.measurement!r} must read 'instance.output', e.g. "
                "'plant.end_effector_position'"
            )
        _finite(f"{where}.in_position_window", self.in_position_window, 0.0)
        _finite(f"{where}.in_position_time", self.in_position_time, 0.0)
        for i, move in enumerate(self.moves, start=1):
            _finite(f"{where}.moves[{i}].target", move.target)
            _finite(f"{where}.moves[{i}].dwell", move.dwell, 0.0)
            for name in _LIMITS:
                if getattr(move, name) is not None:
                    _finite(f"{where}.moves[{i}].{name}", getattr(move, name), 0.0, strict=True)
        return self

    def parameters(self) -> dict[str, Value]:
        """The TrajectoryGenerator parameters of this cycle (every slot it uses; SI)."""
        self.check()
        values: dict[str, Value] = {
            "start_position": self.start,
            "move_count": len(self.moves),
            "cycle_count": self.repeats,
            "completion_rule": self.completion_rule,
            "in_position_window": self.in_position_window,
            "in_position_time": self.in_position_time,
        }
        for i, move in enumerate(self.moves, start=1):
            values[indexed("move_target", i)] = move.target
            values[indexed("move_dwell", i)] = move.dwell
            for name in _LIMITS:
                values[indexed(f"move_{name}", i)] = (
                    0.0 if getattr(move, name) is None else getattr(move, name)
                )
        return values

    def label(self) -> str:
        """``"10 moves x 3"``, in words for a summary."""
        return f"{len(self.moves)} moves x {self.repeats}"


def cycle_from_table(table: Mapping, where: str = "cycle") -> Cycle:
    """A :class:`Cycle` from a scenario's ``[cycle]`` table (checked); ``where`` names it in errors."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where} must be a table")
    unknown = set(table) - set(_CYCLE_KEYS)
    if unknown:
        raise ScenarioError(
            f"{where} has unknown key(s) {sorted(unknown)}; allowed: {', '.join(_CYCLE_KEYS)}"
        )
    moves = table.get("moves")
    if not isinstance(moves, list) or not moves:
        raise ScenarioError(
            f"{where}.moves must be a non-empty list of tables {{ target = ..., dwell = ... }}"
        )
    parsed = []
    for i, move in enumerate(moves, start=1):
        if not isinstance(move, Mapping):
            raise ScenarioError(f"{where}.moves[{i}] must be a table, e.g. {{ target = 0.1, dwell = 1.0 }}")
        unknown = set(move) - set(_MOVE_KEYS)
        if unknown or "target" not in move:
            raise ScenarioError(
                f"{where}.moves[{i}] needs 'target' and allows {', '.join(_MOVE_KEYS)}; got {sorted(move)}"
            )
        parsed.append(CycleMove(**move))
    options = {key: table[key] for key in _CYCLE_KEYS[1:] if key in table}
    return Cycle(tuple(parsed), **options).check(where)


def with_cycle(system: System, cycle: Cycle, trajectory: str = "trajectory", plant: str = "plant") -> System:
    """``system`` running ``cycle``: its trajectory instance's parameters, the plant at rest on the
    cycle's start (``theta_start``, from the plant's ``lead``; set only for a start other than 0,
    which leaves a swapped-in plant without ``theta_start`` valid), and for the in-position rule
    the connection of ``cycle.measurement`` (default the plant's position) to the generator's
    ``measured_position``."""
    cycle.check()
    system = system.with_parameters({f"{trajectory}.{k}": v for k, v in cycle.parameters().items()})
    if plant in system.names() and cycle.start != 0.0:
        lead = system.component(plant).parameters.get("lead", DEFAULT_LEAD)
        system = system.with_parameters({f"{plant}.theta_start": cycle.start / lead})
    if cycle.completion_rule == "in_position":
        measurement = Connection(cycle.measurement, f"{trajectory}.measured_position")
        others = tuple(c for c in system.connections if c.target != measurement.target)
        system = replace(system, connections=(*others, measurement))
    return system


def cycle_system(cycle: Cycle, **trajectory: Value) -> System:
    """The default system (servo, plant, the paper's original gains) running ``cycle``; keyword
    arguments set the trajectory generator's other parameters (shaper, limits...)."""
    return with_cycle(default_system(**trajectory), cycle)


def is_cycle(parameters: Mapping[str, Value]) -> bool:
    """Whether a trajectory generator's parameters (as run) describe a cycle (``move_count >= 1``)."""
    return int(parameters.get("move_count", 0) or 0) > 0


def cycle_of(parameters: Mapping[str, Value]) -> Cycle:
    """The :class:`Cycle` that a trajectory generator's parameters (as run) describe."""
    count = int(parameters["move_count"])
    if count < 1:
        raise ScenarioError("the trajectory generator runs one move (move_count = 0), not a cycle")
    moves = []
    for i in range(1, count + 1):
        limits = {name: parameters.get(indexed(f"move_{name}", i), 0.0) or None for name in _LIMITS}
        moves.append(
            CycleMove(
                parameters[indexed("move_target", i)], parameters.get(indexed("move_dwell", i), 0.0), **limits
            )
        )
    return Cycle(
        tuple(moves),
        int(parameters.get("cycle_count", 1)),
        float(parameters.get("start_position", 0.0)),
        str(parameters.get("completion_rule", "command")),
        float(parameters.get("in_position_window", DEFAULT_IN_POSITION_WINDOW)),
        float(parameters.get("in_position_time", DEFAULT_IN_POSITION_TIME)),
    )


@dataclass(frozen=True)
class CommandSchedule:
    """The commanded cycle alone (no plant): when each move's command begins and completes [s]."""

    starts: tuple[float, ...]
    completions: tuple[float, ...]  # by the "command" rule, absolute
    end: float  # the last completion plus its dwell


def command_schedule(parameters: Mapping[str, Value], start_time: float = 0.0, horizon: float = 3600.0):
    """Run the TrajectoryGenerator slave class in this process on a cycle under the "command" rule
    (which needs no measurement) and return its :class:`CommandSchedule`.

    This is the shortest the cycle can take whatever the plant does: under the in-position rule
    each move completes at the same sample or later. ``horizon`` [s] bounds the run.
    """
    slave = TrajectoryGenerator(instance_name="schedule")
    for name, value in parameters.items():
        setattr(slave, name, value)
    slave.completion_rule = "command"
    slave.setup_experiment(start_time, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    T = slave.sample_time
    starts, completions = [float(slave.move_start)], []
    total = slave.move_count * slave.cycle_count
    k = 0
    index = 0
    while not slave.done:
        if k * T > horizon:
            raise ScenarioError(f"the cycle's command does not complete within {horizon:g} s")
        slave.do_step(start_time + k * T, T)
        k += 1
        t = start_time + k * T
        while len(completions) < slave.completed_moves:
            completions.append(t)
        current = (slave.cycle - 1) * slave.move_count + slave.move - 1
        while index < current:
            index += 1
            starts.append(t)
    last_dwell = getattr(slave, indexed("move_dwell", slave.move_count))
    end = completions[-1] + math.ceil(last_dwell / T - 1e-9) * T
    if len(completions) != total or len(starts) != total:
        raise RuntimeError(
            f"the schedule has {len(starts)} starts, {len(completions)} completions of {total}"
        )
    return CommandSchedule(tuple(starts), tuple(completions), end)


def cycle_stop_time(
    system: System, trajectory: str = "trajectory", margin: float = 1.0, per_move: float = 0.5
) -> float:
    """A stop time [s] by which ``system``'s cycle is expected to be complete, on the 1 ms grid.

    The command alone (:func:`command_schedule`), plus, under the in-position rule, ``per_move``
    seconds for each move to settle into the window (an allowance: the plant decides), plus
    ``margin``. A record that ends before the cycle is complete says so in its metrics.
    """
    parameters = dict(system.component(trajectory).parameters)
    schedule = command_schedule(parameters)
    cycle = cycle_of({"move_count": 0, **_defaults(), **parameters})
    extra = (
        cycle.move_count * (per_move + cycle.in_position_time)
        if cycle.completion_rule == "in_position"
        else 0.0
    )
    return math.ceil((schedule.end + extra + margin) * 1e3 - 1e-6) / 1e3


def _defaults() -> dict:
    """The trajectory generator's parameter defaults (what a system leaves unset)."""
    slave = TrajectoryGenerator(instance_name="defaults")
    return {v.name: getattr(slave, v.name) for v in slave.vars.values() if v.causality.name == "parameter"}
