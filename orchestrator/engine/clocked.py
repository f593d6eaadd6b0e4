"""The master's loop for FMI 3.0 clocks: the run stops at every tick of every input clock.

A run with ``clocks=True`` (:class:`orchestrator.engine.master.Simulator`) instantiates each FMI
3.0 FMU that declares input clocks with event mode (``eventModeUsed``); after initialization
each one tells its clocks' intervals (``fmi3GetIntervalDecimal``: robotrack's servo and
trajectory generator have one periodic clock, whose interval is their ``sample_time``), and
ticks at ``t_j = start + j * interval``, ``j`` an integer counter.

The points of the run are the communication points ``start + k * h`` and every tick; two that
lie within a billionth of the smallest step of each other are one. From one point to the next
every instance steps (``doStep``) in the Gauss-Seidel order: the continuous plant to the tick,
a clocked FMU holding its outputs. At a point:

1. when it is a communication point, the row is recorded (every ``output_every``-th): the
   outputs *before* the point's ticks, as an FMI 2.0 master's row at the end of a step;
2. then each instance whose clock ticks there, in the Gauss-Seidel order, enters event mode,
   takes its inputs (the newest: a tick earlier in the same point feeds a later one), has its
   clocks activated, updates its discrete states (again while it asks for it, up to
   :data:`MAX_UPDATES` times), enters step mode and passes its outputs on.

No tick at the stop time: the run ends there. A step between two points is exactly ``h`` when
both are consecutive communication points, exactly a clock's interval when both are
consecutive ticks of that clock, else the difference of their times. So at ``h = T`` the loop is
the FMI 2.0 loop's: a tick of robotrack's clocked FMUs is their FMI 2.0 step over one sample
time (the servo samples its inputs and sets its outputs for ``[t_k, t_k + T)``, the trajectory
generator checks ``t_k`` and publishes the sample of ``t_(k+1)``), and the rows are the FMI 2.0
rows bit for bit. At a coarser step (5 ms) the plant still steps from tick to tick: the rows
are the 1 ms loop's at every fifth instant. At a finer step (0.5 ms) the outputs hold between
ticks; the trajectory generator's column then shows the sample of the next tick from the tick
on, where the FMI 2.0 FMU, which samples inside its step, shows it from the sample instant on.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from ..errors import ScenarioError, SimulationError
from ..system.description import Experiment, System
from .fmilog import readable
from .interrupt import CHECK_EVERY, interrupted, requested
from .stepper import ASKED, compile_calls

#: two points closer than this fraction of the smallest step (h or an interval) are one
TOLERANCE = 1e-9
#: fmi3UpdateDiscreteStates calls at one tick before the FMU is said to never settle
MAX_UPDATES = 100


def check_clocks(clocks, system: System, models) -> frozenset[str]:
    """The components whose clocks a run ticks (``clocks=True``): every FMI 3.0 FMU with input
    clocks and an event mode; a ScenarioError for a value that is not a bool, or no such FMU."""
    if not isinstance(clocks, bool):
        raise ScenarioError(f"clocks = {clocks!r}: allowed: True (tick the FMI 3.0 clocks), False")
    if not clocks:
        return frozenset()
    clocked = frozenset(
        name for name, info in models.items() if info.fmi_version.startswith("3") and info.clocks
    )
    without = sorted(name for name in clocked if not models[name].has_event_mode)
    if without:
        raise ScenarioError(
            f"clocks = True: {', '.join(without)} declare clocks but no event mode (hasEventMode): "
            "robotrack's master ticks clocks in event mode"
        )
    if not clocked:
        kinds = ", ".join(f"{name} (FMI {models[name].fmi_version})" for name in system.names())
        raise ScenarioError(
            f"clocks = True: no FMU of the system has an input clock ({kinds}); the built-in models' "
            "clocked twins are the native FMI 3.0 ones (fmi_version=3, native=True)"
        )
    return clocked


def check_clocked_experiment(
    experiment: Experiment, multiples: Mapping[str, int], real_time=None, live=None, tuning=()
) -> None:
    """A clocked run steps every instance from point to point in the Gauss-Seidel order, unpaced."""
    paced = [name for name, value in (("real_time", real_time), ("live", live), ("tuning", tuning)) if value]
    if paced:
        raise ScenarioError(
            f"{', '.join(paced)} with clocks = True: not done (a paced or retuned run steps macro step "
            "by macro step, a clocked one from tick to tick); run it without clocks"
        )
    if experiment.algorithm != "gauss-seidel":
        raise ScenarioError(
            f"experiment: algorithm = {experiment.algorithm!r} with clocks = True: a clocked run steps in "
            "the Gauss-Seidel order (each tick takes the newest outputs); use 'gauss-seidel'"
        )
    slow = {name: m for name, m in multiples.items() if m != 1}
    if slow:
        listed = ", ".join(f"{name} step_multiple = {m}" for name, m in slow.items())
        raise ScenarioError(
            f"{listed} with clocks = True: a clocked run steps every component to every tick; "
            "remove the step multiple"
        )


def clock_schedule(clocked: Sequence, start: float) -> list[float]:
    """Each clocked instance's interval [s], read after initialization; an FMU whose clocks have
    different intervals is refused (robotrack's master ticks an FMU's clocks together)."""
    intervals = []
    for instance in clocked:
        told = instance.clock_intervals(start)
        if len(set(told.values())) > 1:
            listed = ", ".join(f"{name} {value!r} s" for name, value in told.items())
            raise SimulationError(
                f"its input clocks have different intervals ({listed}); robotrack's master ticks the "
                "clocks of one FMU together",
                instance.name, "fmi3GetIntervalDecimal", start, "not supported", readable(instance.log),
            )  # fmt: skip
        intervals.append(next(iter(told.values())))
    return intervals


def run_clocked(
    sequence: Sequence,
    plan: Callable,
    start: float,
    h: float,
    n: int,
    every: int,
    now,
    rows,
    check: Callable,
    progress: Callable[[int, int], None] | None,
) -> str:
    """The macro steps of a clocked run, after initialization and the first row (module
    docstring); which loop made them: "C" or "Python".

    ``sequence``: the instances in the Gauss-Seidel order, their calls planned; ``plan(due,
    record)``: a step's calls; ``now``: the ctypes time of the planned doStep calls; ``rows``:
    the run's rows; ``check(status, function, arguments, time)``: a call that did not return OK.
    """
    clocked = [i for i, instance in enumerate(sequence) if instance.clocked]
    intervals = clock_schedule([sequence[i] for i in clocked], start)
    ticks = {i: (sequence[i].plan_tick(False), sequence[i].plan_tick(True)) for i in clocked}
    loop = _Loop(sequence, plan, ticks, start, now, rows, check)
    interval = intervals[0]
    multiple = round(h / interval)
    if (
        all(t == interval for t in intervals)
        and multiple >= 1
        and abs(h - multiple * interval) <= TOLERANCE * interval
        and loop.compiled()
    ):
        loop.in_c(interval, n, multiple, every, progress)
        return "C"
    loop.in_python(clocked, intervals, h, n, every, progress)
    return "Python"


class _Loop:
    """The calls of a clocked run: its ticks, its steps, in Python or in C."""

    def __init__(self, sequence, plan, ticks, start, now, rows, check):
        self.sequence, self.plan, self.ticks = sequence, plan, ticks
        self.start, self.now, self.rows, self.check = start, now, rows, check
        self.everyone = tuple(range(len(sequence)))
        self.owner = {}  # the arguments of each tick call -> its instance
        for i, (first, later) in ticks.items():
            for before, update, after, _ in (first, later):
                for _, arguments in (*before, update, *after):
                    self.owner[id(arguments)] = sequence[i]
        self.flags = {id(later[1][1]): later[3] for later in (t[1] for t in ticks.values())}

    def run(self, calls, time: float) -> None:
        """Planned calls: a step's, or a tick's."""
        for function, arguments in calls:
            if status := function(*arguments):
                self.failed(status, function, arguments, time)

    def failed(self, status: int, function, arguments, time: float) -> None:
        instance = self.owner.get(id(arguments))
        if instance is None:
            self.check(status, function, arguments, time)  # a step's call
        else:
            instance.check(status, function.__name__, time)

    def updated(self, instance, update, arguments, flags, time: float) -> None:
        """After an fmi3UpdateDiscreteStates that returned OK: again while the FMU asks for it."""
        for _ in range(MAX_UPDATES):
            if flags[1].value:
                raise SimulationError(
                    "the FMU asked to terminate the simulation (terminateSimulation)",
                    instance.name, "fmi3UpdateDiscreteStates", time, "terminate", readable(instance.log),
                )  # fmt: skip
            if not flags[0].value:
                return
            if status := update(*arguments):
                instance.check(status, update.__name__, time)
        raise SimulationError(
            f"the FMU still asks for an update of its discrete states after {MAX_UPDATES} updates at "
            "one instant (discreteStatesNeedUpdate)",
            instance.name, "fmi3UpdateDiscreteStates", time, "no fixed point", readable(instance.log),
        )  # fmt: skip

    def tick(self, i: int, first: bool, time: float) -> None:
        instance = self.sequence[i]
        before, (update, arguments), after, flags = self.ticks[i][0 if first else 1]
        self.run(before, time)
        if status := update(*arguments):
            instance.check(status, update.__name__, time)
        self.updated(instance, update, arguments, flags, time)
        self.run(after, time)

    def tick_calls(self) -> list:
        """The later ticks of every clocked instance as planned calls, in the Gauss-Seidel order."""
        calls = []
        for i in self.ticks:
            before, update, after, _ = self.ticks[i][1]
            calls += [*before, update, *after]
        return calls

    def compiled(self) -> bool:
        """Compile a base step's calls for the C loop (plain and recording); False where it cannot."""
        ticks = self.tick_calls()
        self.tables = tuple(compile_calls(ticks + self.plan(self.everyone, r)) for r in (False, True))
        return all(table is not None for table in self.tables)

    def in_c(self, interval: float, n: int, multiple: int, every: int, progress) -> None:
        """Every communication step ``multiple`` sample times: the run is made of base steps of
        one interval ``T``, each the ticks at ``t_j = start + j T`` and a step of every instance
        to ``t_(j+1)``, recorded every ``multiple * every`` base steps; in C after the first."""
        start, now, rows = self.start, self.now, self.rows
        total, period = n * multiple, multiple * every  # base steps; base steps a row
        for instance in self.sequence:
            instance.size.value = interval
        now.value = start
        for i in self.ticks:  # the first ticks: in the event mode that initialization ends in
            self.tick(i, True, start)
        self.run(self.plan(self.everyone, period == 1), start)
        if period == 1:
            rows.record()
        plain, recording = self.tables

        def stopped(j, calls, index, status):  # the C loop stopped at a call that did not return OK, or asked
            time = start + j * interval
            function, arguments = calls[index]
            if status == ASKED:  # an update that asks for another, or to terminate
                instance = self.owner[id(arguments)]
                self.updated(instance, function, arguments, self.flags[id(arguments)], time)
            else:
                self.failed(status, function, arguments, time)  # raises, but for a warning
            self.run(calls[index + 1 :], time)

        def steps(table, first: int, last: int, record: bool) -> None:  # base steps first <= j < last
            table.run_through(now, start, interval, first, last, rows, record, stopped)

        j = 1
        while j < total:
            if requested():  # Ctrl-C: stop between two base steps
                raise interrupted()
            end = min(total, (j // CHECK_EVERY + 1) * CHECK_EVERY)
            if progress is not None:
                end = min(end, (j // (1000 * multiple) + 1) * 1000 * multiple)
            if period == 1:  # every base step recorded: one table, in pieces that fit in the rows' block
                while j < end:
                    last = min(end, j + rows.room())
                    steps(recording, j, last, True)
                    j = last
            else:
                end = min(end, (j // period + 1) * period)
                recorded = end % period == 0
                steps(plain, j, end - 1 if recorded else end, False)
                if recorded:
                    steps(recording, end - 1, end, True)
            if progress is not None and end % (1000 * multiple) == 0:
                progress(end // multiple, n)
            j = end
        if requested():
            raise interrupted()

    def in_python(self, clocked, intervals, h: float, n: int, every: int, progress) -> None:
        """Any communication step: the points are the communication points and every tick."""
        sequence, start, now, rows = self.sequence, self.start, self.now, self.rows
        tolerance = TOLERANCE * min(h, *intervals)
        nxt = {i: 1 for i in clocked}  # the index of each clock's next tick (tick 0 is at the start)
        for i in clocked:
            self.tick(i, True, start)
        k, time = 0, start  # the communication points passed; the time of the last point
        last_grid, last_ticks = True, dict.fromkeys(clocked, 0)  # what the last point was
        points = 0
        while k < n:
            points += 1
            if points % CHECK_EVERY == 0 and requested():  # Ctrl-C: stop between two points
                raise interrupted()
            grid = start + (k + 1) * h
            candidates = {i: start + nxt[i] * t for i, t in zip(clocked, intervals, strict=True)}
            target = min(grid, *candidates.values())
            on_grid = grid - target <= tolerance
            due = [i for i in clocked if candidates[i] - target <= tolerance]
            point = candidates[due[0]] if due else grid  # a tick's time, as the C loop's
            if on_grid and last_grid:
                size = h
            else:
                size = next(
                    (intervals[clocked.index(i)] for i in due if last_ticks.get(i) == nxt[i] - 1),
                    point - time,
                )
            if not size > 0:
                raise ScenarioError(f"experiment: a clocked step of {size!r} s at t = {time!r} s")
            now.value = time
            for instance in sequence:
                instance.size.value = size
            record = on_grid and (k + 1) % every == 0
            self.run(self.plan(self.everyone, record), time)
            if record:
                rows.record()
            if on_grid:
                k += 1
                if progress is not None and k % 1000 == 0:
                    progress(k, n)
                if k == n:
                    break  # no tick at the stop time
            for i in due:  # in the Gauss-Seidel order
                self.tick(i, False, point)
                nxt[i] += 1
            time, last_grid, last_ticks = point, on_grid, {i: nxt[i] - 1 for i in due}
        if requested():
            raise interrupted()
