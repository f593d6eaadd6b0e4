"""The figures of a move of the robot track: what ``robotrack run`` draws.

- :func:`plot_moves`: one or more runs: the commanded position, the arrival at the target (the
  last millimetres, where the command, the encoder and the end-effector differ), the following
  error and the motor torque; below, the residual vibration of each measured position (the
  encoder; the end-effector of a CompliantTrackPlant), one panel per run;
- :func:`plot_comparison`: the default comparison: the residual vibrations of the three cases
  side by side with the paper's Table III, the end-effector of the compliant plant (what the paper
  measured) and the encoder of the rigid track (the paper's model), each taken apart.

A residual-vibration panel shows what the paper's peak-to-peak is made of
(:func:`orchestrator.measure.vibration.decompose`): the band (shaded, its edges marked), the final value
(dashed), the approach (grey: until the signal first reaches its final value), the turning
points of the oscillation about it, and in its legend the oscillation's frequency, amplitude and
damping ratio. The encoder's panels have a time axis that is linear to 0.1 s and logarithmic
after it: the encoder's events are over within tens of milliseconds, and the whole window counts.
Curves that coincide are drawn once (one legend entry naming every case they belong to); every
marked line is in a legend; every axis has its unit. Lengths are shown in mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from math import lcm
from pathlib import Path

import numpy as np

from .figures import MM, save_figure
from .metrics import move_instances
from .vibration import ENCODER, END_EFFECTOR, decompose, measured_signals

#: the encoder panels' time axis: linear up to this instant after completion [s], then logarithmic
LINEAR_UNTIL = 0.1
#: the arrival panel: from this long before the first completion to this long after the last [s]
ARRIVAL = (0.12, 0.25)
_STYLE = {ENCODER: "-", END_EFFECTOR: "--"}
#: a panel of one measured position: each case its own line (wide and light under, thin over), so that
#: cases whose curves nearly coincide (the original gains and KD x2 at the arm's mode) both show
_CASE_STYLES = ({"ls": "-", "lw": 3.0, "alpha": 0.45}, {"ls": "--", "lw": 1.2}, {"ls": "-.", "lw": 1.0})
#: the least y range of a residual panel [mm]: a few encoder counts (0.0147 mm each), so that a
#: trace that hardly moves shows as flat instead of filling the panel
MIN_RESIDUAL_RANGE = 0.06


def _signed(value: float) -> str:
    """``value`` [m] in mm to 3 decimals with its sign; one that rounds to zero is 0.000, not -0.000."""
    text = f"{value * MM:+.3f}"
    return "0.000" if float(text) == 0 else text


def _figure(figsize: tuple[float, float]):
    """A constrained-layout figure of matplotlib's object API (see :func:`.figures.subplots`)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _target(result) -> float:
    move = result.parameters[move_instances(result)[0]]
    return move["start_position"] + move["distance"]


def _command(result) -> np.ndarray:
    return result[f"{move_instances(result)[0]}.position"]


def _colours(cases) -> dict[str, str]:
    return {label: f"C{i}" for i, (label, _, _) in enumerate(cases)}


def _distinct_commands(cases) -> list[tuple[list[str], object]]:
    """The commands of the cases, each once: (the labels of the cases that share it, a result)."""
    distinct: list[tuple[list[str], object]] = []
    for label, result, _ in cases:
        for labels, other in distinct:
            if np.array_equal(other.time, result.time) and np.array_equal(_command(other), _command(result)):
                labels.append(label)
                break
        else:
            distinct.append(([label], result))
    return distinct


def _command_colour(labels, colours) -> str:
    return colours[labels[0]] if len(labels) == 1 else "black"


def _shared(labels) -> str:
    return ", ".join(labels) + (" (one command)" if len(labels) > 1 else "")


def _completion_lines(axes, cases, colours) -> None:
    """A dotted line at each case's motion completion in each of ``axes``; cases that complete
    at the same instant share one line and one legend entry."""
    instants: dict[float, list[str]] = {}
    for label, _, metrics in cases:
        if metrics.completion_time is not None:
            instants.setdefault(metrics.completion_time, []).append(label)
    for instant, labels in instants.items():
        for axis in axes:
            axis.axvline(instant, color=_command_colour(labels, colours), lw=0.8, ls=":",
                         label=f"motion completion, {' and '.join(labels)}: {instant:.3f} s")  # fmt: skip


def _position_panel(axis, cases, colours) -> None:
    """The commanded position of the whole move, each distinct command once, and the encoders."""
    for labels, result in _distinct_commands(cases):
        axis.plot(
            result.time,
            _command(result) * MM,
            color=_command_colour(labels, colours),
            lw=4,
            alpha=0.3,
            label=f"command: {_shared(labels)}",
        )
    for label, result, _ in cases:
        encoder = measured_signals(result)[ENCODER][0]
        axis.plot(result.time, encoder * MM, color=colours[label], lw=0.9, label=f"{label}: encoder")
    axis.set(xlabel="time [s]", ylabel="track position [mm]", title="Position (within 1 mm: see the arrival)")


def _arrival_panel(axis, cases, colours, signals=(ENCODER, END_EFFECTOR)) -> None:
    """The last millimetres: each distinct command (wide) and the measured positions against the
    target, around motion completion."""
    completions = [m.completion_time for _, _, m in cases if m.completion_time is not None]
    if not completions:
        axis.text(0.5, 0.5, "motion not completed", transform=axis.transAxes, ha="center")
        return
    start, stop = min(completions) - ARRIVAL[0], max(completions) + ARRIVAL[1]
    for labels, result in _distinct_commands(cases):
        near = (result.time >= start) & (result.time <= stop)
        axis.plot(
            result.time[near],
            (_command(result)[near] - _target(result)) * MM,
            lw=4,
            alpha=0.3,
            color=_command_colour(labels, colours),
            label=f"command: {_shared(labels)}",
        )
    extent = [-0.5, 0.5]  # mm: the y range, at least this, to show the measured positions once arrived
    for n, (label, result, metrics) in enumerate(cases):
        near = (result.time >= start) & (result.time <= stop)
        arrived = result.time >= (metrics.completion_time or stop) - ARRIVAL[0] / 6
        for name, (position, _) in measured_signals(result).items():
            if name not in signals:
                continue
            deviation = (position - _target(result)) * MM
            style = (
                _CASE_STYLES[n % len(_CASE_STYLES)] if len(signals) == 1 else {"lw": 1, "ls": _STYLE[name]}
            )
            axis.plot(
                result.time[near],
                deviation[near],
                color=colours[label],
                label=f"{label}: {name}",
                **style,
            )
            inside = deviation[near & arrived]
            extent = [min(extent[0], inside.min()), max(extent[1], inside.max())]
    axis.axhline(0.0, color="black", lw=0.6, label="target")
    axis.set_xlim(start, stop)
    margin = 0.15 * (extent[1] - extent[0])
    axis.set_ylim(extent[0] - margin, extent[1] + margin)
    axis.set(
        xlabel="time [s]",
        ylabel="position - target [mm]",
        title="Arrival (the last millimetres)",
    )


def _residual_panel(axis, label, result, metrics, name, colour) -> tuple[float, float] | None:
    """The residual vibration of one measured position, taken apart (see the module docstring);
    the band [mm], or None."""
    position, resolution = measured_signals(result)[name]
    axis.set(xlabel="time after motion completion [s]", ylabel=f"{name} - target [mm]")
    axis.set_title(f"{label}: {name}", fontsize=10)
    if metrics.completion_time is None:
        axis.text(0.5, 0.5, "motion not completed", transform=axis.transAxes, ha="center")
        return None
    target, window = _target(result), metrics.window
    t = result.time - metrics.completion_time
    shown = (t >= -1e-9) & (t <= window + 1e-9)
    axis.plot(t[shown], (position[shown] - target) * MM, color=colour, lw=1.1, label=f"{name} - target")
    if name == ENCODER:
        axis.set_xscale("symlog", linthresh=LINEAR_UNTIL, linscale=1.5)
        ticks = [x for x in (0, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5) if x <= window] + [window]
        axis.set_xticks(sorted(set(ticks)), [f"{x:g}" for x in sorted(set(ticks))])
        axis.set_xlabel(f"time after motion completion [s] (linear to {LINEAR_UNTIL:g} s, then logarithmic)")
    axis.set_xlim(0.0, window)
    parts = decompose(result.time, position, target, metrics.completion_time, window, resolution)
    if parts is None:
        axis.text(0.5, 0.5, "the record ends inside the window", transform=axis.transAxes, ha="center")
        return None
    low, high = parts.minimum * MM, parts.maximum * MM
    axis.axhspan(
        low,
        high,
        color=colour,
        alpha=0.12,
        lw=0,
        label=f"band: peak-to-peak {parts.peak_to_peak * MM:.3f} mm (the paper's metric)",
    )
    axis.plot(
        [parts.maximum_time, parts.minimum_time],
        [high, low],
        "D",
        color=colour,
        ms=4,
        label=f"maximum {_signed(parts.maximum)} mm at {parts.maximum_time:.3f} s, minimum "
        f"{_signed(parts.minimum)} mm at {parts.minimum_time:.3f} s",
    )
    axis.axhline(
        parts.final * MM, color="black", lw=0.9, ls="--", label=f"final value {_signed(parts.final)} mm"
    )
    if parts.reached is not None and parts.reached > 0:
        axis.axvspan(
            0.0,
            parts.reached,
            color="0.5",
            alpha=0.2,
            lw=0,
            label=f"approach, until the final value is reached at {parts.reached:.3f} s: "
            f"{parts.approach * MM:.3f} mm of the band",
        )
    about = f"about the final value: {parts.oscillation * MM:.3f} mm; {parts.oscillation_text()}"
    if parts.turning_points:
        times, values = zip(*parts.turning_points, strict=True)
        axis.plot(times, np.array(values) * MM, "o", color=colour, ms=3.5, mfc="white", label=about)
    else:
        axis.plot([], [], " ", label=about)
    return low, high


def _shared_limits(axes, bands) -> None:
    """One y range for a row of residual panels: every band, with a margin, so its edges show."""
    bands = [b for b in bands if b is not None]
    if not bands:
        return
    low, high = min(b[0] for b in bands), max(b[1] for b in bands)
    if high - low < MIN_RESIDUAL_RANGE:  # centred on the band, at least the least range
        middle = 0.5 * (low + high)
        low, high = middle - MIN_RESIDUAL_RANGE / 2, middle + MIN_RESIDUAL_RANGE / 2
    margin = 0.25 * (high - low)
    for axis in axes:
        axis.set_ylim(low - margin, high + margin)


def _finish(figure, axes, title: str, inside: Sequence = ()):
    """Grids, and each legend under its panel, off the data (``inside``: in the panel)."""
    for axis in axes:
        axis.grid(True, alpha=0.3)
        if axis in inside:
            axis.legend(fontsize=7, loc="best")
        else:
            axis.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    if title:
        figure.suptitle(title)
    return figure


def plot_moves(cases: Sequence[tuple[str, object, object]], path: str | Path, title: str = "") -> Path:
    """Save :func:`moves_figure` as ``path`` (PNG unless its suffix says otherwise)."""
    return save_figure(moves_figure(cases, title), path)


def moves_figure(cases: Sequence[tuple[str, object, object]], title: str = ""):
    """The figure of one or more moves of the robot track (a matplotlib Figure).

    ``cases`` holds ``(label, result, metrics)``: a :class:`orchestrator.engine.master.Result` and its
    :class:`orchestrator.measure.metrics.MoveMetrics`. The top row: the position, the arrival, the
    following error (command minus encoder, and minus the end-effector where the plant has one),
    the motor torque. Below, one row per measured position, one panel per case: its residual
    vibration taken apart.
    """
    colours = _colours(cases)
    names: list[str] = []
    for _, result, _ in cases:
        names += [n for n in measured_signals(result) if n not in names]
    columns = lcm(4, len(cases))
    figure = _figure((max(17.0, 6.0 * len(cases)), 4.4 + 4.6 * len(names)))
    grid = figure.add_gridspec(1 + len(names), columns)
    top = [figure.add_subplot(grid[0, i * columns // 4 : (i + 1) * columns // 4]) for i in range(4)]
    ax_position, ax_arrival, ax_error, ax_torque = top
    _position_panel(ax_position, cases, colours)
    _arrival_panel(ax_arrival, cases, colours)
    for label, result, _ in cases:
        _, servo = move_instances(result)
        colour = colours[label]
        signals = measured_signals(result)
        ax_error.plot(
            result.time,
            (_command(result) - signals[ENCODER][0]) * MM,
            color=colour,
            lw=1,
            label=f"{label}: command - encoder",
        )
        if END_EFFECTOR in signals:
            ax_error.plot(
                result.time,
                (_command(result) - signals[END_EFFECTOR][0]) * MM,
                color=colour,
                lw=0.8,
                ls=_STYLE[END_EFFECTOR],
                label=f"{label}: command - end-effector",
            )
        ax_torque.plot(result.time, result[f"{servo}.torque"], color=colour, lw=0.8, label=label)
    _completion_lines([ax_position, ax_arrival, ax_error, ax_torque], cases, colours)
    ax_error.set(xlabel="time [s]", ylabel="following error [mm]", title="Following error")
    ax_torque.set(xlabel="time [s]", ylabel="motor torque [N.m]", title="Motor torque (servo output)")
    residual = []
    width = columns // len(cases)
    for row, name in enumerate(names, start=1):
        axes, bands = [], []
        for i, (label, result, metrics) in enumerate(cases):
            axis = figure.add_subplot(grid[row, i * width : (i + 1) * width])
            if name not in measured_signals(result):
                axis.set_axis_off()
                continue
            bands.append(_residual_panel(axis, label, result, metrics, name, colours[label]))
            axes.append(axis)
        _shared_limits(axes, bands)
        residual += axes
    return _finish(figure, [*top, *residual], title)


def plot_comparison(
    rigid: Sequence[tuple[str, object, object]],
    compliant: Sequence[tuple[str, object, object]],
    path: str | Path,
    paper: Sequence[float | None] | None = None,
    title: str = "",
) -> Path:
    """Save :func:`comparison_figure` as ``path``."""
    return save_figure(comparison_figure(rigid, compliant, paper, title), path)


def comparison_figure(
    rigid: Sequence[tuple[str, object, object]],
    compliant: Sequence[tuple[str, object, object]],
    paper: Sequence[float | None] | None = None,
    title: str = "",
):
    """The default comparison: the same cases on the rigid track (the paper's model, measured by
    its encoder) and on the compliant plant (its end-effector: what the paper measured).

    Top: the arrival at the target of the compliant plant's end-effector (and the commands), and
    the residual vibrations side by side: the rigid track's encoder, the compliant plant's
    encoder and end-effector, and ``paper`` (the paper's Table III, track 1, one value per case,
    in m). Below: the end-effector's residual vibration of each case, then the rigid track's
    encoder's, each taken apart.
    """
    colours = _colours(rigid)
    n = len(rigid)
    figure = _figure((5.6 * max(n, 3), 15.5))
    grid = figure.add_gridspec(3, n, height_ratios=(1.0, 1.15, 1.15))
    ax_arrival = figure.add_subplot(grid[0, 0])
    ax_bars = figure.add_subplot(grid[0, 1:])
    _arrival_panel(ax_arrival, compliant, colours, signals=(END_EFFECTOR,))
    ax_arrival.set_title("Arrival: the compliant plant's end-effector")
    _completion_lines([ax_arrival], compliant, colours)

    def peak_to_peak(case, name):
        _, result, metrics = case
        if metrics.completion_time is None:
            return None
        position, resolution = measured_signals(result)[name]
        parts = decompose(
            result.time, position, _target(result), metrics.completion_time, metrics.window, resolution
        )
        return None if parts is None else parts.peak_to_peak

    measures = [
        ("encoder, rigid track (the paper's model)", [peak_to_peak(c, ENCODER) for c in rigid], "0.45"),
        ("encoder, compliant plant", [peak_to_peak(c, ENCODER) for c in compliant], "0.7"),
        ("end-effector, compliant plant", [peak_to_peak(c, END_EFFECTOR) for c in compliant], "tab:purple"),
    ]
    if paper is not None:
        measures.append(("paper, Table III, track 1 (laser on the end-effector)", list(paper), "tab:red"))
    width = 0.8 / len(measures)
    for j, (name, values, colour) in enumerate(measures):
        x = np.arange(n) + (j - (len(measures) - 1) / 2) * width
        bars = ax_bars.bar(
            x, [np.nan if v is None else v * MM for v in values], width * 0.95, color=colour, label=name
        )
        ax_bars.bar_label(bars, labels=["n/a" if v is None else f"{v * MM:.3f}" for v in values], fontsize=8)
    ax_bars.set_xticks(np.arange(n), [label for label, _, _ in rigid])
    ax_bars.set(
        ylabel="residual vibration, peak-to-peak [mm]",
        xlabel="case",
        title=f"Residual vibration: peak-to-peak over {rigid[0][2].window:g} s from motion completion",
    )
    residual = []
    for row, (cases, name, plant) in enumerate(
        ((compliant, END_EFFECTOR, "compliant plant"), (rigid, ENCODER, "rigid track")), start=1
    ):
        axes = [figure.add_subplot(grid[row, i]) for i in range(len(cases))]
        bands = [
            _residual_panel(axis, f"{label}, {plant}", result, metrics, name, colours[label])
            for axis, (label, result, metrics) in zip(axes, cases, strict=True)
        ]
        _shared_limits(axes, bands)
        residual += axes
    return _finish(figure, [ax_arrival, ax_bars, *residual], title, inside=[ax_bars])
