"""The report's throughput on the wafer-handling cycle (:mod:`.cycle_experiments`): its rows in
Table 5, beside the paper's 7.1 s/h and 0.19 %, the cycle's detail table and its figure."""

from __future__ import annotations

from .cycle_experiments import CycleRun, losses, per_wafer
from .experiments import (
    MM,
    PAPER_THROUGHPUT_LOSS,
    PAPER_THROUGHPUT_SECONDS,
    PAPER_WAFERS_PER_HOUR,
    Reproduction,
)
from .text import Block, Table, difference, fmt, quote

CYCLE_FIGURE = "figures/wafer_cycle.png"


def _wait(run: CycleRun) -> float | None:
    """The mean time a move of ``run`` waits in position after its command completes [s]."""
    waits = [
        m.in_position_time - m.motion_time for m in run.metrics.moves if m.in_position_time and m.motion_time
    ]
    return sum(waits) / len(waits) if waits else None


def _cycle_words(data: Reproduction) -> str:
    cycle = data.config.cycle
    return f"the wafer cycle ({len(cycle.moves)} moves, {cycle.moves[0].dwell:g} s dwell)"


def cycle_rows(data: Reproduction) -> list[tuple[str, ...]]:
    """Table 5's rows on the cycle: the paper's smoother and section 5's optimum, by the command
    rule and in position, against the unshaped cycle with the original gains."""
    runs = data.cycle_runs
    smoother = next((r for r in runs if r.candidate.shaper == "smoother"), None)
    if smoother is None:
        return []
    unshaped = next(r for r in runs if r.kd == smoother.kd and r.candidate.shaper == "none")
    words = _cycle_words(data)
    cycle = data.config.cycle
    window = f"+-{cycle.in_position_window * MM:g} mm for {cycle.in_position_time * 1e3:g} ms"
    rows = []
    for run in [smoother] + [r for r in runs if r.label.startswith("optimum")]:
        loss = losses(runs, run)
        name = "tau = 0.05 s" if run is smoother else run.candidate.label()
        paper_s = quote(PAPER_THROUGHPUT_SECONDS) if run is smoother else "not stated"
        paper_p = quote(PAPER_THROUGHPUT_LOSS) if run is smoother else "not stated"
        reference = PAPER_THROUGHPUT_SECONDS if run is smoother else None
        reference_p = PAPER_THROUGHPUT_LOSS if run is smoother else None
        command, in_position = loss["command"], loss["in_position"]
        wait0, wait1 = _wait(unshaped), _wait(run)
        lengthened = (
            "the smoother's tail to one count" if run is smoother else "the shaper's delay, its last tap"
        )
        rows += [
            (
                f"{words}, the command rule: throughput loss of {name} [s/h]",
                paper_s,
                fmt(None if command is None else command[0], 3),
                difference(None if command is None else command[0], reference, 3),
                f"the paper's 'theoretically': each move's command lengthened ({lengthened}), the dwells "
                "unchanged; a loss in s/h of a track that cycles all hour",
            ),
            (
                f"{words}, the command rule: throughput loss of {name} [%]",
                paper_p,
                fmt(None if command is None else command[1], 3),
                difference(None if command is None else command[1], reference_p, 3, relative=False),
                "36 s/h per % of the hour",
            ),
            (
                f"{words}, in position ({window}): throughput loss of {name} [s/h]",
                paper_s,
                fmt(None if in_position is None else in_position[0], 3),
                difference(None if in_position is None else in_position[0], reference, 3),
                f"the paper's 'actual': a move waits in the window {fmt(wait0, 3)} s after its command "
                f"unshaped, {fmt(wait1, 3)} s shaped (mean, at least the {fmt(cycle.in_position_time, 2)} s "
                "check and a sample); the rigid loop's ringing is small, so little settling is saved "
                "against the command's added time",
            ),
            (
                f"{words}, in position: throughput loss of {name} [%]",
                paper_p,
                fmt(None if in_position is None else in_position[1], 3),
                difference(None if in_position is None else in_position[1], reference_p, 3, relative=False),
                "the cycle's dwells (an assumption) set the share of the hour",
            ),
        ]
        if run is smoother:
            added = per_wafer(runs, run, data.config.wafers_per_hour, data.config.moves_per_wafer)
            rows.append(
                (
                    f"{words}, in position: the time {name} adds per move, at "
                    f"{data.config.wafers_per_hour:g} wafers/h and {data.config.moves_per_wafer} move(s) per "
                    "wafer [s/h]",
                    f"{quote(PAPER_THROUGHPUT_SECONDS)} ({quote(PAPER_WAFERS_PER_HOUR)} wafers/h)",
                    fmt(added, 3),
                    difference(added, PAPER_THROUGHPUT_SECONDS, 3),
                    "the paper's own convention (added time x wafer rate), on the cycle's moves",
                )
            )
    return rows


def cycle_blocks(data: Reproduction) -> list[Block]:
    """The paragraph on the cycle, its detail table and figure (nothing if it did not run)."""
    runs = data.cycle_runs
    if not runs:
        return []
    cycle = data.config.cycle
    rows = []
    for run in runs:
        loss = losses(runs, run)
        m = run.metrics
        vibration = max(
            (x.residual_vibration for x in m.moves if x.residual_vibration is not None), default=None
        )
        rows.append(
            (
                run.label,
                fmt(run.command_cycle_time, 5),
                fmt(run.cycle_time, 5),
                fmt(m.moves_per_hour, 4),
                "-"
                if loss["command"] is None or run.candidate.shaper == "none"
                else fmt(loss["command"][0], 3),
                "-"
                if loss["in_position"] is None or run.candidate.shaper == "none"
                else f"{fmt(loss['in_position'][0], 3)} ({fmt(loss['in_position'][1], 3)} %)",
                fmt(_wait(run), 3),
                fmt(None if vibration is None else vibration * MM, 3),
            )
        )
    route = " -> ".join(f"{x.target / 0.0254:g}" for x in cycle.moves)
    return [
        (
            "p",
            (
                f"Throughput on a cycle. Table 5's cycle rows come from {_cycle_words(data)}: the track "
                f"starts at rest at {cycle.start / 0.0254:g} in and visits {route} in (the stations of a "
                "wafer-handling track: load ports, an aligner, process chambers; an assumption, the paper "
                "states no cycle), the controller's state running on from move to move. Each case runs "
                "under the command rule (the move is complete when its command is within one count of the "
                "target: the command alone decides) and in position (also the measured position within "
                f"+-{cycle.in_position_window * MM:g} mm of the target for {cycle.in_position_time * 1e3:g} "
                "ms, as a motion controller's in-position check; co-simulated). The loss is against the "
                "unshaped cycle with the same gains."
            ),
        ),
        (
            "table",
            Table(
                "Detail: the wafer cycle, per case",
                (
                    "case",
                    "cycle, command rule [s]",
                    "cycle, in position [s]",
                    "moves/h in position",
                    "loss, command rule [s/h]",
                    "loss in position [s/h] (%)",
                    "mean wait in the window [s]",
                    "largest residual vibration [mm]",
                ),
                tuple(rows),
                detail=True,
            ),
        ),
        ("image", ("The wafer cycle in position", CYCLE_FIGURE)),
    ]


def plot_cycle_runs(data: Reproduction, path):
    """The cycle's figure: every case's in-position co-simulation."""
    from ..measure.cycle_plots import plot_cycle

    cases = [(r.label, r.result, r.metrics) for r in data.cycle_runs]
    return plot_cycle(cases, path, title=f"{_cycle_words(data).capitalize()}, in position")
