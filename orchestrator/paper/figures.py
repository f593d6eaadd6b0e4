"""The report's figures: root locus (Fig. 8), step response, the moves and their residual vibration,
the smoother (Fig. 10), the breakaway friction (Fig. 4), the constant-speed torque (Fig. 5), the
motion time, and the shaped commands. Drawn with matplotlib's object API (no backend is chosen
here: the command line chooses a non-interactive one)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..measure.figures import save_figure, subplots
from ..measure.loop import (
    closed_loop,
    loop_transfer_function,
    root_locus,
    s_plane,
)
from ..measure.metrics import measured_position
from ..system.track import (
    CRITICAL_DAMPING,
    INCH,
    LB_IN,
    PAPER,
)
from .experiments import (
    MM,
    PAPER_MOTION_TIME_INCREASE,
    Reproduction,
    base_gains,
    command_completion,
    plants,
)
from .sections_experiments import _mm
from .sections_model import tuning_limits
from .sections_optimizer import shaped_command_rows
from .text import fmt

# --- figures -------------------------------------------------------------------------------------


class _Figures:
    """What the figure functions ask of pyplot, from matplotlib's object API (:func:`subplots`)."""

    subplots = staticmethod(subplots)

    @staticmethod
    def close(figure) -> None:
        """Nothing to do: no figure is registered anywhere."""


def _pyplot():
    return _Figures


COLOURS = {"ORG": "tab:red", "New PID": "tab:blue", "AC smoother": "tab:green"}


def write_figures(data: Reproduction, folder: Path) -> dict[str, Path]:
    """Draw every figure of the report into ``folder`` (atomically); return name -> path."""
    plt = _pyplot()
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, draw in (
        ("root_locus", _figure_root_locus),
        ("step_response", _figure_step_response),
        ("commanded_vs_measured", _figure_moves),
        ("residual_vibration", _figure_residual),
        ("acceleration_smoother", _figure_smoother),
        ("breakaway", _figure_breakaway),
        ("constant_speed", _figure_constant_speed),
        ("motion_time", _figure_motion_time),
    ):
        figure = draw(plt, data)
        paths[name] = save_figure(figure, folder / f"{name}.png")
        plt.close(figure)
    if data.study is not None:
        figure = _figure_shaped_commands(plt, data)
        paths["shaped_command"] = save_figure(figure, folder / "shaped_command.png")
        plt.close(figure)
        paths["optimize"] = data.study.plot(folder / "optimize.png")
    if data.cycle_runs:
        from .sections_cycle import plot_cycle_runs

        paths["wafer_cycle"] = plot_cycle_runs(data, folder / "wafer_cycle.png")
    return paths


SHAPER_COLOURS = {"none": "black", "smoother": "tab:blue", "zv": "tab:orange", "zvd": "tab:green"}


def _figure_shaped_commands(plt, data: Reproduction):
    figure, axes = plt.subplots(3, 1, figsize=(10, 10), constrained_layout=True, sharex=True)
    motion = data.config.motions[0]
    target = motion.start + motion.distance
    count = data.plant_parameters["servo"]["travel_per_count"]
    ends = []
    for summary, command, role in shaped_command_rows(data):
        candidate = summary.candidate
        paper = role == "the paper's"
        colour = "tab:red" if paper else SHAPER_COLOURS.get(candidate.shaper, "grey")
        end = command_completion(command, count)
        if end is not None:
            ends.append(end + command.parameters["trajectory"]["move_start"])
        label = f"{candidate.label()} ({role}): {fmt(end, 4, 'never completes')} s"
        t = command.time
        for axis, values, scale in (
            (axes[0], command["trajectory.acceleration"], 1 / INCH),
            (axes[1], command["trajectory.velocity"], 1 / INCH),
            (axes[2], command["trajectory.position"] - target, MM),
        ):
            axis.plot(t, values * scale, color=colour, lw=1.8 if role == "OPTIMUM" else 1.1, label=label)
    axes[2].axhspan(-count * MM, count * MM, color="0.85")
    axes[2].set_ylim(-0.5, 0.1)
    if ends:
        axes[0].set_xlim(-0.02, max(ends) + 0.1)
    axes[0].set(ylabel="a [in/s^2]", title=f"Commands on {motion.label}: shaped (ZV, ZVD) and smoothed")
    axes[1].set(ylabel="v [in/s]")
    axes[2].set(
        xlabel="time [s]",
        ylabel="x - target [mm]",
        title="The approach to the target (grey: within one encoder count)",
    )
    for axis in axes:
        axis.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    return figure


def _figure_root_locus(plt, data: Reproduction):
    chain, n = data.chain, data.config.locus_points
    original = base_gains(data.config)
    retuned = replace(original, kd=2.0 * original.kd)
    figure, axes = plt.subplots(1, 2, figsize=(12, 5.5), constrained_layout=True)
    wn = closed_loop(original, chain).natural_frequency
    for axis, vary, values in (
        (axes[0], "kp", np.geomspace(1.0, 3200.0, n)),
        (axes[1], "kd", np.geomspace(0.01, 20.0, n)),
    ):
        loci = [
            (original, False, "-", "k", "continuous"),
            (original, True, ":", "0.4", "sampled, ln(z)/T"),
        ]
        if vary == "kp":
            loci.append((retuned, False, "--", "tab:blue", f"continuous, KD {retuned.kd:g}"))
        for gains, sampled, style, colour, label in loci:
            locus = root_locus(vary, values, gains, chain, sampled)
            s = s_plane(locus.loci, chain.sample_time if sampled else None)
            for k in range(s.shape[1]):
                axis.plot(
                    s[:, k].real, s[:, k].imag, style, color=colour, lw=1, label=label if k == 0 else None
                )
        for gains, marker, colour, label in (
            (original, "s", "red", "original"),
            (retuned, "D", "blue", "KD doubled"),
        ):
            poles = closed_loop(gains, chain).poles
            axis.plot(
                poles.real,
                poles.imag,
                marker,
                color=colour,
                ms=8,
                mfc="none",
                mew=2,
                label=f"{label} (KP {gains.kp:g}, KD {gains.kd:g})",
            )
        radius = 3.0 * wn
        for zeta, ls in ((PAPER.damping_ratio, "--"), (CRITICAL_DAMPING, "-.")):
            angle = math.acos(zeta)
            axis.plot(
                [0, -radius * math.cos(angle)],
                [0, radius * math.sin(angle)],
                ls,
                color="tab:orange",
                lw=1,
                label=f"zeta = {zeta:.3g}",
            )
            axis.plot(
                [0, -radius * math.cos(angle)], [0, -radius * math.sin(angle)], ls, color="tab:orange", lw=1
            )
        axis.set(
            xlim=(-2.2 * wn, 0.4 * wn),
            ylim=(-2.2 * wn, 2.2 * wn),
            xlabel="Re(s) [1/s]",
            ylabel="Im(s) [rad/s]",
            title=f"root locus over {vary.upper()} ({values[0]:g} to {values[-1]:g}), galil",
        )
        axis.axhline(0, color="0.8", lw=0.5)
        axis.axvline(0, color="0.8", lw=0.5)
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8, loc="lower left")
    return figure


def _figure_step_response(plt, data: Reproduction):
    import control

    chain = data.chain
    original = base_gains(data.config)
    retuned = replace(original, kd=2.0 * original.kd)
    figure, axis = plt.subplots(figsize=(9, 5), constrained_layout=True)
    time = np.arange(0, 0.2, chain.sample_time)
    limits = tuning_limits(chain, original)
    cases = [
        (original, f"{original.convention} KD {original.kd:g} (original)"),
        (retuned, f"{retuned.convention} KD {retuned.kd:g} (retuned)"),
        (replace(original, convention="textbook"), f"textbook KD {original.kd:g}"),
    ]
    if limits["kd_critical_sampled"] is not None:
        cases.append(
            (
                replace(original, kd=limits["kd_critical_sampled"]),
                f"galil KD {fmt(limits['kd_critical_sampled'])} (zeta 0.707)",
            )
        )
    for gains, label in cases:
        loop = control.feedback(loop_transfer_function(gains, chain, sampled=True), 1)
        response = control.step_response(loop, T=time)
        zeta = closed_loop(gains, chain, sampled=True).damping_ratio
        axis.step(
            response.time, np.squeeze(response.outputs), where="post", label=f"{label}: zeta {zeta:.3f}"
        )
    axis.set(
        xlabel="time [s]",
        ylabel="encoder counts per count commanded",
        title=f"Closed-loop step response, linear sampled model (T = {chain.sample_time * 1e3:g} ms)",
    )
    axis.grid(True, alpha=0.3)
    axis.legend()
    return figure


def _case_labels(data):
    return [c.label for c in data.config.cases]


def _figure_moves(plt, data: Reproduction):
    figure, (top, middle, bottom) = plt.subplots(3, 1, figsize=(11, 11), constrained_layout=True)
    motion = data.config.motions[0]
    ends = []
    for label in _case_labels(data):
        result = data.figure_results.get(("rigid", label))
        if result is None:
            continue
        travel = result.parameters["servo"]["travel_per_count"]
        target = motion.start + motion.distance
        colour = COLOURS.get(label)
        measured = measured_position(result)
        top.plot(
            result.time,
            result["trajectory.position"] * MM,
            "--",
            color=colour,
            lw=1,
            label=f"{label}: command",
        )
        top.plot(
            result.time[1:], measured[1:] * MM, color=colour, lw=1.3, label=f"{label}: measured (encoder)"
        )
        middle.plot(result.time, (result["trajectory.position"] - target) * MM, "--", color=colour, lw=1)
        middle.plot(result.time[1:], (measured[1:] - target) * MM, color=colour, lw=1.3, label=label)
        bottom.plot(
            result.time[1:], result["servo.error_counts"][1:] * travel * MM, color=colour, lw=1, label=label
        )
        run = next(r for r in data.runs if r.plant == "rigid" and r.case == label and r.motion == motion)
        if run.metrics.completion_time is not None:
            ends.append(run.metrics.completion_time)
    if ends:
        middle.set_xlim(min(ends) - 0.25, max(ends) + 0.4)
        middle.set_ylim(-1.0, 1.0)
        bottom.set_xlim(top.get_xlim()[0], max(ends) + 0.4)
        top.set_xlim(bottom.get_xlim())
    top.set(
        ylabel="track position [mm]",
        title=f"Commanded (dashed) vs measured position, {motion.label}, rigid plant",
    )
    middle.set(ylabel="position - target [mm]", title="The approach to the target (dashed: command)")
    bottom.set(xlabel="time [s]", ylabel="following error [mm]", title="Following error (command - encoder)")
    for axis in (top, middle, bottom):
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
    middle.set_xlabel("time [s]")
    return figure


def _figure_residual(plt, data: Reproduction):
    variants = [p for p in plants(data.config) if p.key != "friction"]
    figure, axes = plt.subplots(
        len(variants), 1, figsize=(11, 4 * len(variants)), constrained_layout=True, squeeze=False
    )
    window = data.config.window
    for axis, plant in zip(axes[:, 0], variants, strict=True):
        for label in _case_labels(data):
            result = data.figure_results.get((plant.key, label))
            if result is None:
                continue
            run = next(
                r
                for r in data.runs
                if r.plant == plant.key and r.case == label and r.motion == data.config.motions[0]
            )
            if run.metrics.completion_time is None:
                continue
            move = result.parameters["trajectory"]
            target = move["start_position"] + move["distance"]
            signal = measured_position(result) if plant.measured == "encoder" else result[plant.measured]
            after = (result.time >= run.metrics.completion_time) & (
                result.time <= run.metrics.completion_time + window + 1e-9
            )
            axis.plot(
                result.time[after] - run.metrics.completion_time,
                (signal[after] - target) * MM,
                color=COLOURS.get(label),
                lw=1.2,
                label=f"{label}: {fmt(_mm(run.vibration), 3)} mm peak-to-peak",
            )
        axis.set(
            xlabel="time after motion completion [s]",
            ylabel="measured - target [mm]",
            xlim=(0, window),
            title=f"Residual vibration, {data.config.motions[0].label}, {plant.label}",
        )
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
    return figure


def _figure_smoother(plt, data: Reproduction):
    smoothed_tau = max(data.commands)
    figure, axes = plt.subplots(4, 1, figsize=(10, 10), constrained_layout=True, sharex=True)
    for tau, style in ((0.0, "-"), (smoothed_tau, "-")):
        command = data.commands[tau]
        t = command.time
        acceleration = command["trajectory.acceleration"]
        jerk = np.diff(acceleration, prepend=acceleration[0]) / np.diff(t, prepend=t[0] - (t[1] - t[0]))
        label = "S-curve (no smoother)" if tau == 0 else f"with the smoother, tau = {tau:g} s"
        colour = "tab:red" if tau == 0 else "tab:green"
        for axis, values, unit in zip(
            axes,
            (jerk, acceleration, command["trajectory.velocity"], command["trajectory.position"]),
            ("j [in/s^3]", "a [in/s^2]", "v [in/s]", "x [in]"),
            strict=True,
        ):
            axis.plot(t, values / INCH, style, color=colour, lw=1.2, label=label)
            axis.set_ylabel(unit)
            axis.grid(True, alpha=0.3)
    end = command_completion(data.commands[smoothed_tau], data.plant_parameters["servo"]["travel_per_count"])
    if end is not None:
        axes[0].set_xlim(-0.02, end + 0.2)
    axes[0].set_title(
        "Third-order trajectory generator and the acceleration smoother (the paper's Figure 10)"
    )
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    return figure


def _figure_breakaway(plt, data: Reproduction):
    figure, axis = plt.subplots(figsize=(10, 5), constrained_layout=True)
    for direction, colour, label, paper in (
        (1, "tab:blue", "forward", PAPER.friction_forward),
        (-1, "tab:red", "backward", PAPER.friction_backward),
    ):
        points = [p for p in data.breakaway if p.direction == direction and p.torque is not None]
        x = [p.position / INCH for p in points]
        y = [abs(p.torque) / LB_IN for p in points]
        if y:
            axis.plot(x, y, "o-", color=colour, label=f"{label}: breakaway torque (mean {np.mean(y):.3f})")
            axis.axhline(np.mean(y), color=colour, lw=1, ls=":")
        axis.axhline(paper, color=colour, lw=1, ls="--", label=f"{label}: paper's average {paper:g}")
    axis.set(
        xlabel="track location [in]",
        ylabel="static friction [lb.in]",
        title="Breakaway test along the track, simulated through the FMUs (the paper's Figure 4)",
    )
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    return figure


def _figure_constant_speed(plt, data: Reproduction):
    figure, axis = plt.subplots(figsize=(10, 5), constrained_layout=True)
    for run, colour in zip(data.constant_speed, ("tab:blue", "tab:red"), strict=False):
        result = run.result
        travel = result.parameters["servo"]["travel_per_count"]
        origin = round(result.parameters["trajectory"]["start_position"] / travel)
        counts = run.direction * (result["servo.encoder_counts"][1:] - origin)
        torque = run.direction * result["servo.torque"][1:] / LB_IN  # driving torque, both directions
        name = "forward" if run.direction > 0 else "backward"
        axis.plot(counts, torque, color=colour, lw=0.3, alpha=0.4)
        smooth = np.convolve(torque, np.ones(50) / 50, mode="same")  # 50 ms running mean
        axis.plot(
            counts,
            smooth,
            color=colour,
            lw=1.5,
            label=f"{name}: 50 ms running mean; {abs(run.mean_torque) / LB_IN:.3f} lb.in over the window",
        )
    window = data.config.constant_speed_window
    axis.axvspan(*window, color="0.85", label=f"averaging window {window[0]:g}-{window[1]:g} counts")
    axis.set(
        xlabel="encoder counts from the start",
        ylabel="motor torque in the direction of motion [lb.in]",
        title=f"Constant-speed test at {data.config.constant_speed:g} counts/s (the paper's Figure 5)",
    )
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    return figure


def _figure_motion_time(plt, data: Reproduction):
    figure, axis = plt.subplots(figsize=(9, 5), constrained_layout=True)
    raw, smoothed = data.commands[0.0], data.commands[max(data.commands)]
    count = data.plant_parameters["servo"]["travel_per_count"]
    tolerances = np.geomspace(1, max(data.config.tolerances), 40)
    increase = []
    for tolerance in tolerances:
        t0, t1 = command_completion(raw, tolerance * count), command_completion(smoothed, tolerance * count)
        increase.append(np.nan if t0 is None or t1 is None else 100 * (t1 / t0 - 1))
    axis.semilogx(
        tolerances * count * MM, increase, "o-", ms=3, label=f"this model, {data.config.motions[0].label}"
    )
    axis.axhline(PAPER_MOTION_TIME_INCREASE, color="tab:red", ls="--", label="paper: +3.45 %")
    t_raw = command_completion(raw, count)
    if t_raw:
        tau = max(data.commands)
        axis.axhline(
            100 * tau / t_raw, color="0.4", ls=":", label=f"mean delay tau / T = {100 * tau / t_raw:.2f} %"
        )
    axis.set(
        xlabel="completion tolerance [mm]",
        ylabel="commanded motion time increase [%]",
        title="The smoother's motion time increase depends on the completion tolerance",
    )
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    return figure


# --- writing the report and the command ----------------------------------------------------------
