"""The throughput on a wafer-handling cycle: what the report's throughput rows are computed on.

The paper's throughput argument ("a 3.45 percent increment in the commanded motion completion
time ... a throughput loss of about 0.19 percent ... or 7.1 s/h, assuming the tool throughput is
120 wafers/h. However, the actual motion completion time is less due to shorter settling time")
is about a track that moves station to station all day. :data:`WAFER_CYCLE` is such a day's
cycle: ten moves between six stations of the 17.5 in track, each followed by a 2 s dwell (the
arm's pick or place; an assumption, the paper states no cycle), ending where it begins. Each case
(:data:`CYCLE_CASES`: unshaped with the original and the retuned gains, the paper's smoother, and
section 5's optimum) runs twice:

- under the **command** rule (SPEC section 4: a move is complete when its command is within one
  encoder count of the target), the paper's "theoretically": the command alone decides, computed
  in-process by :func:`orchestrator.system.cycles.command_schedule`;
- under the **in-position** rule (the measured position within +-0.1 mm for 20 ms, as a motion
  controller checks it), the paper's "actual" completion: co-simulated, the controller's state
  running on from move to move.

The throughput loss of a shaper is :func:`orchestrator.measure.metrics.throughput_loss` against the
unshaped cycle with the same gains: ``3600 (1 - unshaped / shaped)`` s/h for a track that cycles
all hour; also the paper's own convention, the added time per move at 120 wafers/h and one move
per wafer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from ..engine.master import Result
from ..engine.simulators import run_kept
from ..measure.metrics import CycleMetrics, result_cycle_metrics, throughput_loss
from ..sweep.shaping import Candidate
from ..system.cycles import Cycle, CycleMove, command_schedule, cycle_stop_time, cycle_system
from ..system.description import Experiment
from ..system.track import INCH, PAPER

#: the stations of the 17.5 in track [in]: load port A, the aligner, three process chambers, load port B
STATIONS = {"load port A": 0.0, "aligner": 3.5, "chamber 1": 7.0, "chamber 2": 10.5, "chamber 3": 14.0,
            "load port B": 17.5}  # fmt: skip
#: the ten moves' targets [in], the cycle ending where it begins (load port A)
WAFER_ROUTE = (3.5, 10.5, 17.5, 7.0, 14.0, 0.0, 14.0, 3.5, 17.5, 0.0)
DWELL = 2.0  # s at each station, the arm's pick or place (an assumption)
WAFER_CYCLE = Cycle(
    tuple(CycleMove(x * INCH, DWELL) for x in WAFER_ROUTE),
    repeats=1,
    completion_rule="in_position",
)
#: (label, servo kd, shaper candidate); "optimum" is section 5's, added when the optimizer ran
CYCLE_CASES = (
    ("ORG, unshaped", 0.96, Candidate("none")),
    ("New PID (KD x2), unshaped", 1.92, Candidate("none")),
    ("AC smoother tau = 0.05 s", 0.96, Candidate("smoother", PAPER.smoother_time_constant)),
)


@dataclass(frozen=True)
class CycleRun:
    """One case on the cycle: its cycle time by the command rule, and co-simulated in position."""

    label: str
    kd: float
    candidate: Candidate
    command_cycle_time: float  # s, the command alone (the "command" rule)
    metrics: CycleMetrics  # the in-position co-simulation's
    result: Result

    @property
    def cycle_time(self) -> float | None:
        return self.metrics.cycle_time


def cycle_cases(study) -> list[tuple[str, float, Candidate]]:
    """The cases to run: :data:`CYCLE_CASES`, and section 5's optimum if the optimizer found one."""
    cases = list(CYCLE_CASES)
    optimum = None if study is None else study.optimum()
    if optimum is not None and optimum.candidate.shaper != "none":
        cases.append((f"optimum: {optimum.candidate.label()}", 0.96, optimum.candidate))
    return cases


def run_cycle(cycle: Cycle, kd: float, candidate: Candidate, label: str, build_dir: Path | None) -> CycleRun:
    """One case: the command rule's cycle time in-process, and the in-position co-simulation."""
    system = cycle_system(cycle, **candidate.values()).with_parameters({"servo.kd": kd})
    command = command_schedule(system.component("trajectory").parameters)
    stop = cycle_stop_time(system, per_move=0.2, margin=1.05)
    result = run_kept(system, Experiment(stop_time=stop), build_dir=build_dir)
    metrics = result_cycle_metrics(result)
    return CycleRun(label, kd, candidate, command.end - command.starts[0], metrics, result)


def run_cycles(data, build_dir: Path | None, tick: Callable[[str], None]) -> None:
    """The report's cycle experiments (sets ``data.cycle_runs``); one tick per co-simulation."""
    cycle = data.config.cycle
    if cycle is None:
        return
    for label, kd, candidate in cycle_cases(data.study):
        data.cycle_runs.append(run_cycle(cycle, kd, candidate, label, build_dir))
        tick(f"cycle: {label}")


def losses(runs: list[CycleRun], run: CycleRun) -> dict[str, tuple[float, float] | None]:
    """``run``'s throughput loss ``(s/h, %)`` against the unshaped cycle with the same gains, by
    the command rule and in position (None where a cycle did not complete)."""
    base = next((r for r in runs if r.kd == run.kd and r.candidate.shaper == "none"), None)
    found: dict[str, tuple[float, float] | None] = {"command": None, "in_position": None}
    if base is None:
        return found
    found["command"] = throughput_loss(run.command_cycle_time, base.command_cycle_time)
    if run.cycle_time is not None and base.cycle_time is not None:
        found["in_position"] = throughput_loss(run.cycle_time, base.cycle_time)
    return found


def per_wafer(
    runs: list[CycleRun], run: CycleRun, wafers_per_hour: float, moves_per_wafer: int
) -> float | None:
    """The paper's convention: the time ``run`` adds per move (in position, over the cycle) times the
    moves per hour of ``wafers_per_hour`` at ``moves_per_wafer`` [s/h]."""
    base = next((r for r in runs if r.kd == run.kd and r.candidate.shaper == "none"), None)
    if base is None or run.cycle_time is None or base.cycle_time is None:
        return None
    added = (run.cycle_time - base.cycle_time) / run.metrics.moves_per_cycle
    return added * wafers_per_hour * moves_per_wafer


def quick_cycle() -> Cycle:
    """The tests' short cycle: three moves with short dwells, in position."""
    return replace(
        WAFER_CYCLE,
        moves=(CycleMove(6.0 * INCH, 0.1), CycleMove(2.0 * INCH, 0.1), CycleMove(0.0, 0.1)),
    )
