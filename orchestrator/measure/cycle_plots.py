"""The figure of a cycle of moves: what ``robotrack run`` draws for a scenario with a ``[cycle]``.

One or more co-simulations of the same cycle (the scenario's shaper and the unshaped cycle, say),
each with its :class:`orchestrator.measure.metrics.CycleMetrics`, labelled by its command. Panels:
the commanded and measured position over the whole record; each move of the last cycle after its
command's completion (measured - target), with the in-position window; each move's commanded
motion time and in-position time in the last cycle; the time of each cycle. Each legend is under
its panel, off the traces.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .figures import MM, save_figure, subplots
from .metrics import CycleMetrics, measured_position, move_instances

SETTLING_VIEW = 0.3  # s after each move's commanded completion, in the second panel


def plot_cycle(cases: Sequence[tuple[str, object, CycleMetrics]], path: str | Path, title: str = "") -> Path:
    """Plot the cycle of each ``(label, result, metrics)`` case and save the figure at ``path``."""
    figure, axes = subplots(2, 2, figsize=(13, 10))
    (ax_position, ax_error), (ax_moves, ax_cycles) = axes
    width = 0.8 / max(1, len(cases))
    for n, (label, result, metrics) in enumerate(cases):
        trajectory, servo = move_instances(result)
        parameters = result.parameters[trajectory]
        t = result.time
        measured = measured_position(result, servo)
        (line,) = ax_position.plot(
            t, result[f"{trajectory}.position"] * MM, "--", lw=0.8, label=f"{label}: command"
        )
        colour = line.get_color()
        ax_position.plot(t, measured * MM, color=colour, lw=1.2, label=f"{label}: measured (encoder)")
        last = metrics.of_cycle(max(m.cycle for m in metrics.moves))
        for k, m in enumerate(last):
            if m.motion_time is None:
                continue
            done = m.start + m.motion_time
            after = (t >= done) & (t <= done + SETTLING_VIEW)
            ax_error.plot(
                t[after] - done,
                (measured[after] - m.target) * MM,
                color=colour,
                lw=0.8,
                alpha=0.8,
                label=f"{label}: the {len(last)} moves" if k == 0 else None,
            )
        x = np.arange(1, len(last) + 1) + (n - (len(cases) - 1) / 2) * width
        motion = [np.nan if m.motion_time is None else m.motion_time for m in last]
        in_position = [np.nan if m.in_position_time is None else m.in_position_time for m in last]
        ax_moves.bar(x, in_position, width, color=colour, alpha=0.45, label=f"{label}: in position")
        ax_moves.bar(x, motion, width, color=colour, label=f"{label}: commanded motion")
        times = [np.nan if c is None else c for c in metrics.cycle_times]
        rate = metrics.moves_per_hour
        ax_cycles.plot(
            np.arange(1, len(times) + 1),
            times,
            "o-",
            color=colour,
            label=f"{label}: {rate:.0f} moves/h" if rate is not None else f"{label}: incomplete",
        )
    window = float(parameters.get("in_position_window", 0.0))
    if parameters.get("completion_rule") == "in_position" and window > 0:
        for sign in (-1, 1):
            ax_error.axhline(sign * window * MM, color="black", lw=0.8, ls=":")
        panel = f"Each move after its command completes (dotted: +-{window * MM:g} mm)"
    else:
        panel = "Each move after its command completes"
    ax_position.set(xlabel="time [s]", ylabel="track position [mm]", title="Commanded vs measured position")
    ax_error.set(
        xlabel="time after the move's commanded completion, last cycle [s]",
        ylabel="measured (encoder) - target [mm]",
        title=panel,
        xlim=(0.0, SETTLING_VIEW),
    )
    ax_moves.set(
        xlabel="move of the last cycle",
        ylabel="time from the move's start [s]",
        title="Commanded motion time (dark) and in-position time (light)",
    )
    ax_cycles.set(xlabel="cycle", ylabel="cycle time [s]", title="Cycle times (throughput: the last one)")
    ax_cycles.set_xticks(range(1, len(cases[0][2].cycle_times) + 1))
    for axis in axes.flat:  # each legend under its panel, off the traces (as in the figure of a move)
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False, ncols=2)
    if title:
        figure.suptitle(title)
    return save_figure(figure, path)
