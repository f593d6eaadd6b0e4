"""Real-time runs: a run paced to the wall clock, the lateness of its communication points, and
the tunable parameters set while it goes on (by a live link, or on a schedule).

Pacing (``Simulator.run(real_time=FACTOR)``, ``robotrack run --real-time FACTOR``). The wall clock
starts when the first row (the start time) is recorded, after initialization. Communication
point ``k`` (``t_k = start + k*h``) is due ``k*h / FACTOR`` of wall time later. The master makes
the macro step that ends on it, records its row and, if it is early, sleeps until it is due; it
is *reached* when that is done. A point that is computed late is not waited for: the next steps
follow at once until the run is back on time. So a run that falls behind catches up, and no
step is ever skipped or shortened: the rows are those of the unpaced run, bit for bit (the same
calls with the same arguments; only the waits between them are new).

Lateness of a point: the wall time at which it was reached minus its due time. It is never
negative (an early point is held until it is due): for a point computed in time it is how late
the operating system woke the sleeping master (on Linux tens of microseconds, the timer slack);
for one computed late, how late the computation was. :class:`Lateness` summarises a run: the
median, the 99th percentile and the maximum, and how many points were later than one step of
wall time (``h / FACTOR``: the next point was already due when it was reached). The achieved
factor is the simulated time over the wall time to the last point.

The master's loop: an unpaced run is the loop as it was (macro steps in C, in pieces of
:data:`orchestrator.engine.interrupt.CHECK_EVERY`). A paced run makes the same loop's pieces one
macro step long, with :meth:`Pacer.reached` between two: the wait, the lateness, the parameters
to set, the values to publish. Ctrl-C is looked at between every two steps.

Tuning during a run: a parameter declared tunable in its FMU's model description (FMI
``variability="tunable"``: the servo's kp, kd, ki) may be set at a communication point, from a
live link (:class:`Link`: the OPC UA server of :mod:`orchestrator.live`) or from a schedule
(``Simulator.run(tuning=[(time, "servo.kd", 1.92), ...])``, which replays a live session without
one). It is set before the next macro step: the FMU takes it at its next ``doStep``. Each change
is a :class:`Change` with its time, kept in the run's result (``result.changes``).

Memory: a paced run keeps one lateness (8 bytes) per communication point, 29 MB an hour at 1 ms.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..errors import ScenarioError
from ..system.description import ModelInfo, System


def check_real_time(value, name: str = "real_time") -> float | None:
    """``value`` as a pacing factor (simulated seconds per wall second), or None for an unpaced run;
    anything but a finite number > 0 is refused, naming ``name``."""
    if value is None:
        return None
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not math.isfinite(value) or value <= 0:
        raise ScenarioError(
            f"{name} = {value!r}: the pacing factor must be a finite number > 0 (simulated seconds per "
            "second of wall time: 1 is real time, 10 ten times faster), or None for an unpaced run"
        )
    return float(value)


@dataclass(frozen=True)
class Change:
    """A tunable parameter set during a run: at the communication point ``time`` [s], before the
    macro step that starts there; ``previous`` is the value it replaced."""

    time: float
    name: str  # "instance.parameter"
    value: float
    previous: float
    source: str  # who asked: "schedule", or the live link's name ("OPC UA")

    def __str__(self) -> str:
        was = f"(was {self.previous!r})"
        return f"t = {self.time:.6g} s: {self.name} = {self.value!r} {was}, set by {self.source}"


@dataclass(frozen=True)
class Lateness:
    """How a paced run kept to the wall clock (see the module docstring); times in seconds."""

    factor: float  # asked for
    achieved: float  # simulated time / wall time to the last point
    points: int  # communication points after the start
    step: float  # one step of wall time, h / factor
    median: float
    p99: float
    maximum: float
    late: int  # points later than one step

    def lines(self) -> list[str]:
        """The summary a command prints, four lines."""
        ms = 1e3
        return [
            f"real time: factor {self.factor:g} asked, {self.achieved:.4g} achieved ({self.points} "
            f"communication points, one step = {self.step * ms:.4g} ms of wall time)",
            f"  lateness (each point's wall time after it was due): median {self.median * ms:.3f} ms, "
            f"99th percentile {self.p99 * ms:.3f} ms, maximum {self.maximum * ms:.3f} ms",
            f"  later than one step: {self.late} of {self.points} points "
            f"({100.0 * self.late / max(self.points, 1):.2f} %)",
            "  a late point is not waited for: the run catches up and never skips a step (the rows are "
            "the unpaced run's)",
        ]


class Link(Protocol):
    """What a live link gives a paced run (:mod:`orchestrator.live` has the OPC UA one)."""

    name: str  # who a Change came from, e.g. "OPC UA"
    rate: float  # publications per second of wall time, at most

    def open(self, outputs: Mapping[str, tuple[str, str | None]], tunable: Mapping) -> None:
        """The run starts: its recorded columns after ``time`` (``"instance.variable"`` -> (FMI type,
        unit)) and its tunable parameters (``"instance.parameter"`` -> :class:`Tunable`)."""

    def publish(self, time: float, values: Sequence) -> None:
        """The recorded values at communication point ``time``, in the order of ``open``'s outputs."""

    def requests(self) -> list[tuple[str, float]]:
        """The parameter values asked for since the last call, taken (checked with :func:`check_tuning`)."""

    def applied(self, change: Change) -> None:
        """A value asked for was set."""

    def close(self) -> None:
        """The run ended (done, failed or interrupted)."""


@dataclass(frozen=True)
class Tunable:
    """A tunable parameter of a run: its unit, its lower bound (the model description's min) and
    its value when the run starts."""

    name: str
    unit: str | None
    minimum: float | None
    value: float


def tunable_parameters(system: System, models: Mapping[str, ModelInfo], used: Mapping) -> dict[str, Tunable]:
    """Every Real parameter of ``system`` declared tunable, ``"instance.parameter"`` -> :class:`Tunable`
    (``used``: the values of the run, :func:`orchestrator.system.description.parameter_values`)."""
    found = {}
    for component in system.components:
        for port in models[component.name].ports.values():
            if port.tunable and port.type == "Real":
                name = f"{component.name}.{port.name}"
                found[name] = Tunable(name, port.unit, port.minimum, float(used[component.name][port.name]))
    return found


def check_tuning(name: str, value, tunable: Mapping[str, Tunable]) -> str:
    """Why ``value`` cannot be set to the tunable parameter ``name`` during the run ('' if it can)."""
    if name not in tunable:
        known = ", ".join(sorted(tunable)) or "none"
        return f"{name} is not a tunable parameter of this run; tunable: {known}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"{name} = {value!r} is not a finite number"
    minimum = tunable[name].minimum
    if minimum is not None and value < minimum:
        return f"{name} = {value!r} is out of range: it must be >= {minimum!r}"
    return ""


def check_schedule(
    schedule: Iterable, tunable: Mapping[str, Tunable], start: float, stop: float
) -> list[tuple[float, str, float]]:
    """``tuning=`` of a run as ``(time, name, value)`` sorted by time, every entry checked: a
    tunable parameter, an allowed value, a time in [start, stop)."""
    entries = []
    for entry in schedule:
        try:
            at, name, value = entry
        except (TypeError, ValueError):
            raise ScenarioError(f"tuning: {entry!r} is not (time, 'instance.parameter', value)") from None
        problem = check_tuning(name, value, tunable)
        if not problem and not (isinstance(at, (int, float)) and start <= at < stop):
            problem = f"its time {at!r} s is not within the run, [{start!r}, {stop!r}) s"
        if problem:
            raise ScenarioError(f"tuning: {entry!r}: {problem}")
        entries.append((float(at), name, float(value)))
    return sorted(entries, key=lambda entry: entry[0])


class Pacer:
    """What a run does at its communication points beyond stepping: the wait (``factor``, None
    for an unpaced run), the lateness, the scheduled and live parameter changes, the publications.

    ``apply(name, value, k)`` sets a parameter before macro step ``k``; ``snapshot()`` returns the
    values just recorded (the columns after ``time``).
    """

    def __init__(
        self,
        factor: float | None,
        start: float,
        h: float,
        n: int,
        *,
        link: Link | None = None,
        schedule: Sequence[tuple[float, str, float]] = (),
        tunable: Mapping[str, Tunable],
        apply: Callable[[str, float, int], None],
        snapshot: Callable[[], Sequence],
    ):
        self.factor, self.start, self.h, self.n = factor, start, h, n
        self.link, self.apply, self.snapshot = link, apply, snapshot
        self.values = {name: t.value for name, t in tunable.items()}  # in effect
        self.tunable = tunable
        # a scheduled change at time t: before the first macro step that starts at or after t
        self.schedule = [(min(n, math.ceil((at - start) / h - 1e-9)), name, value)
                         for at, name, value in schedule]  # fmt: skip
        self.changes: list[Change] = []
        self.lateness = np.zeros(n if factor is not None else 0)
        self.count = 0  # points reached
        self.wall0 = self.last = 0.0
        self.every = math.inf if link is None else 1.0 / link.rate  # wall time between publications
        self.next_publication = 0.0

    def begin(self) -> None:
        """The start time's row is recorded: the wall clock starts, the changes due at 0 are made."""
        self.wall0 = self.last = self.next_publication = time.perf_counter()
        self._changes(0)
        if self.link is not None:
            self.link.publish(self.start, self.snapshot())
            self.next_publication = self.wall0 + self.every

    def reached(self, k: int, recorded: bool = True) -> None:
        """Macro steps up to ``k`` are made (and point ``k`` recorded if ``recorded``): wait until it
        is due, take its lateness, set what is asked for before step ``k``, publish."""
        if self.factor is not None:
            due = self.wall0 + k * self.h / self.factor
            now = time.perf_counter()
            if now < due:
                time.sleep(due - now)
                now = time.perf_counter()
            self.lateness[k - 1] = now - due
            self.count, self.last = k, now
        if k < self.n:
            self._changes(k)
        link = self.link
        if link is not None and recorded and self.last >= self.next_publication:
            link.publish(self.start + k * self.h, self.snapshot())
            self.next_publication = self.last + self.every

    def finish(self, time: float | None) -> None:
        """The run is done: the last recorded values (at ``time``) to the link."""
        if self.link is not None and time is not None:
            self.link.publish(time, self.snapshot())

    def _changes(self, k: int) -> None:
        while self.schedule and self.schedule[0][0] <= k:
            _, name, value = self.schedule.pop(0)
            self._set(name, value, k, "schedule")
        if self.link is not None:
            for name, value in self.link.requests():
                problem = check_tuning(name, value, self.tunable)
                if problem:  # a link checks what it takes; one that did not is a defect
                    raise ScenarioError(f"{self.link.name}: {problem}")
                self.link.applied(self._set(name, float(value), k, self.link.name))

    def _set(self, name: str, value: float, k: int, source: str) -> Change:
        self.apply(name, value, k)
        change = Change(self.start + k * self.h, name, value, self.values[name], source)
        self.values[name] = value
        self.changes.append(change)
        return change

    def summary(self) -> Lateness | None:
        """The lateness of the points reached so far (None for an unpaced run, or before any point)."""
        if self.factor is None or self.count == 0:
            return None
        lateness = self.lateness[: self.count]
        wall = self.last - self.wall0
        return Lateness(
            factor=self.factor,
            achieved=self.count * self.h / wall if wall > 0 else math.inf,
            points=self.count,
            step=self.h / self.factor,
            median=float(np.median(lateness)),
            p99=float(np.percentile(lateness, 99)),
            maximum=float(lateness.max()),
            late=int(np.count_nonzero(lateness > self.h / self.factor)),
        )


def pacer_of(simulator, system: System, experiment, used: Mapping, real_time, live: Link | None,
             tuning) -> Pacer | None:  # fmt: skip
    """The :class:`Pacer` of a run of ``simulator`` (an :class:`orchestrator.engine.master.Simulator`),
    None for a run with no pacing, no live link and no tuning (the loop as it always was); every
    argument checked first."""
    factor = check_real_time(real_time)
    if live is not None and factor is None:
        raise ScenarioError("live: a live link needs a paced run (real_time=FACTOR, e.g. 1)")
    if factor is None and live is None and not tuning:
        return None
    start, h = float(experiment.start_time), float(experiment.step_size)
    tunable = tunable_parameters(system, simulator._models, used)
    schedule = check_schedule(tuning, tunable, start, float(experiment.stop_time))
    stage = np.frombuffer(simulator._layout.stage, dtype=simulator._layout.record, count=1)

    def apply(name: str, value: float, k: int) -> None:
        instance, _, parameter = name.partition(".")
        simulator._instances[instance].set_parameters({parameter: value}, start + k * h)

    return Pacer(factor, start, h, experiment.n_steps, link=live, schedule=schedule, tunable=tunable,
                 apply=apply, snapshot=lambda: stage[0].tolist())  # fmt: skip
