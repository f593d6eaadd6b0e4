"""``robotrack build`` and ``robotrack run``: what the two core commands do.

``robotrack run`` with no scenario and no ``--set`` runs the default comparison: the paper's
17.5 in move with the original PID and no smoother, with KD doubled, and with the
acceleration smoother (tau = 0.05 s). Values are SI at every port; the summary shows the
paper's units (mm, in) beside them. The parser is :mod:`orchestrator.cli`.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from .build import build_all, default_build_dir
from .errors import BuildError, SimulationError
from .master import simulate
from .metrics import MoveMetrics, move_instances, residual_vibration, result_metrics
from .results import MM, plot_moves, write_csv
from .system import Experiment, default_system, load_scenario, parse_assignments

DEFAULT_OUTPUT = Path("results")
#: the default comparison (paper, Table III): label, servo gains, smoother time constant
COMPARISON = (
    ("original", {"kd": 0.96}, 0.0),
    ("new PID (KD x2)", {"kd": 1.92}, 0.0),
    ("smoother 0.05 s", {"kd": 0.96}, 0.05),
)
COMPARISON_STOP_TIME = 2.5  # s: the move (~0.9-1.2 s) and the 1 s residual-vibration window


def _progress_bar(total_steps: int, label: str):
    from tqdm import tqdm

    bar = tqdm(total=total_steps, desc=label, unit="step", unit_scale=True, leave=False, disable=None)

    def update(done: int, total: int):
        bar.update(done - bar.n)

    return bar, update


def _run_one(system, experiment, label, build_dir):
    bar, update = _progress_bar(experiment.n_steps, label)
    try:
        return simulate(system, experiment, build_dir=build_dir, progress=update)
    finally:
        bar.close()


def _describe(metrics: MoveMetrics) -> list[str]:
    def seconds(x):
        return "not reached" if x is None else f"{x:.3f} s"

    vibration = (
        "n/a (record ends inside the window)"
        if metrics.residual_vibration is None
        else f"{metrics.residual_vibration * MM:.4f} mm ({metrics.residual_vibration / 25.4e-6:.2f} mil)"
    )
    settle = (
        "did not settle in the record" if metrics.settling_time is None else seconds(metrics.settling_time)
    )
    return [
        f"commanded motion time   {seconds(metrics.motion_time)}",
        f"residual vibration      {vibration}, peak-to-peak over {metrics.window:g} s from completion",
        f"settling time           {settle} (band +-{metrics.settling_band * MM:g} mm, after completion)",
        f"final error             {metrics.final_error * MM:+.4f} mm",
    ]


def _against(metrics: MoveMetrics, baseline: MoveMetrics) -> str:
    """A case's residual vibration and commanded motion time against the original's, in %; each
    missing one says why."""

    def change(name: str) -> str:
        value, reference = getattr(metrics, name), getattr(baseline, name)
        for case, which in ((metrics, value), (baseline, reference)):
            if which is None:
                whose = "" if case is metrics else "the original's "
                if case.completion_time is None:
                    return f"n/a ({whose}motion not completed)"
                return f"n/a ({whose}record ends inside the window)"
        if reference == 0:
            return "n/a (the original's is 0)"
        return f"{100.0 * (value / reference - 1):+.1f} %"

    return f"residual vibration {change('residual_vibration')}, commanded motion time {change('motion_time')}"


def command_build(args) -> int:
    out = Path(args.out) if args.out else default_build_dir()
    if out.exists() and not out.is_dir():
        raise BuildError(f"--out {str(out)!r} is a file; it must be a folder (created if missing)")
    if args.fmi_version == "3":
        from .interop.fmi3 import build_all as build_all_fmi3  # needs pythonfmu3, only for this

        out = out if args.out else out.with_name(out.name + "3")
        paths = build_all_fmi3(out)
    else:
        paths = build_all(out)
    for name, path in paths.items():
        print(f"{name:22s} {path}")
    return 0


def command_run(args) -> int:
    build_dir = default_build_dir()
    comparison = args.scenario is None and not args.set
    if args.scenario:
        system, experiment = load_scenario(args.scenario)
    else:
        system = default_system()
        experiment = Experiment(stop_time=COMPARISON_STOP_TIME if comparison else Experiment().stop_time)
    overrides = {
        "stop_time": args.stop_time,
        "step_size": args.step_size,
        "algorithm": args.algorithm,
    }
    experiment = replace(experiment, **{k: v for k, v in overrides.items() if v is not None})
    if comparison:
        return _run_comparison(system, experiment, args, build_dir)
    system = system.with_parameters(parse_assignments(args.set))
    output = Path(args.output_file) if args.output_file else DEFAULT_OUTPUT / "run.csv"
    label = Path(args.scenario).stem if args.scenario else "default system"
    if _cycle_instance(system) is not None:
        return _run_cycle(system, experiment, label, output, args.plot, build_dir)
    try:
        result = _run_one(system, experiment, label, build_dir)
    except SimulationError as error:
        if error.result is not None and len(error.result.rows):
            write_csv(output, error.result.rows)
            print(
                f"kept the {len(error.result.rows)} rows computed before the failure in {output}",
                file=sys.stderr,
            )
        raise
    write_csv(output, result.rows)
    print(f"{label}: {experiment.n_steps} steps of {experiment.step_size:g} s ({experiment.algorithm}, "
          f"order {' -> '.join(result.order)})")  # fmt: skip
    if _is_robot_track(result):
        metrics = result_metrics(result)
        for line in _describe(metrics):
            print("  " + line)
        end_effector = "plant.end_effector_position"
        if end_effector in result.columns and metrics.completion_time is not None:
            vibration = residual_vibration(result.time, result[end_effector], metrics.completion_time)
            if vibration is not None:
                print(f"  end-effector vibration  {vibration * MM:.4f} mm peak-to-peak (the plant's "
                      f"{end_effector.split('.')[1]}, what the paper measured)")  # fmt: skip
        if args.plot:
            print(f"plot: {plot_moves([(label, result, metrics)], args.plot, title=label)}")
    elif args.plot:
        print("--plot: the system has no trajectory/servo instances to plot as a move", file=sys.stderr)
    print(f"results: {output}")
    return 0


def _is_robot_track(result) -> bool:
    return move_instances(result) is not None


def _run_comparison(system, experiment, args, build_dir) -> int:
    output = Path(args.output_file) if args.output_file else DEFAULT_OUTPUT / "comparison.csv"
    plot = Path(args.plot) if args.plot else output.with_suffix(".png")
    move = system.component("trajectory").parameters
    print(
        f"robot track, {move['distance'] / 0.0254:g} in move (max {move['max_velocity'] / 0.0254:g} in/s, "
        f"{move['max_acceleration'] / 0.0254:g} in/s^2, {move['max_jerk'] / 0.0254:g} in/s^3), servo at "
        f"{system.component('servo').parameters['sample_time'] * 1e3:g} ms, KP 320 KI 1.5 (galil convention)"
    )
    cases = []
    for label, gains, tau in COMPARISON:
        case = system.with_parameters(
            {**{f"servo.{k}": v for k, v in gains.items()}, "trajectory.smoother_time_constant": tau}
        )
        result = _run_one(case, experiment, label, build_dir)
        metrics = result_metrics(result)
        slug = label.split()[0].lower()
        csv = write_csv(output.with_name(f"{output.stem}_{slug}{output.suffix or '.csv'}"), result.rows)
        print(f"\n{label} (KD {gains['kd']:g}, tau {tau:g} s): {csv}")
        for line in _describe(metrics):
            print("  " + line)
        cases.append((label, result, metrics))
    baseline = cases[0][2]
    print("\nagainst the original:")
    for label, _, metrics in cases[1:]:
        print(f"  {label:18s} {_against(metrics, baseline)}")
    print(f"\nplot: {plot_moves(cases, plot, title='Robot track: original vs retuned PID vs smoother')}")
    print(
        "note: a rigid track model; the paper measured the end-effector (Table III: 1.35 / 1.02 / 0.71 mm on"
        " track 1), which includes the arm and belt modes this plant does not have."
    )
    return 0


# --- a cycle of moves (orchestrator.cycles) ----------------------------------------------------------


def _cycle_instance(system) -> str | None:
    """The instance of ``system`` that runs a cycle of moves (a built-in TrajectoryGenerator with
    ``move_count >= 1``), or None."""
    from .cycles import is_cycle

    for component in system.components:
        if component.fmu == "TrajectoryGenerator" and is_cycle(component.parameters):
            return component.name
    return None


def _shaping(parameters) -> str:
    shaper = parameters.get("shaper", "smoother")
    if shaper == "smoother":
        tau = parameters.get("smoother_time_constant", 0.05)
        return f"smoother (tau {tau:g} s)" if tau > 0 else "none (smoother tau 0)"
    if shaper in ("zv", "zvd"):
        return (
            f"{shaper.upper()} ({parameters.get('shaper_frequency', 116.58):g} rad/s, zeta "
            f"{parameters.get('shaper_damping', 0.1429):g})"
        )
    return "none (raw S-curve)"


def describe_cycle(metrics, parameters) -> list[str]:
    """The printed summary of a cycle's metrics: its last cycle move by move, every cycle's time,
    the throughput."""
    from .cycles import cycle_of

    cycle = cycle_of(parameters)

    def seconds(x, digits=3):
        return f"{'-':>7s}" if x is None else f"{x:7.{digits}f}"

    def mm(x):
        return f"{'-':>8s}" if x is None else f"{x * MM:8.4f}"

    rule = (
        f"in position (+-{cycle.in_position_window * MM:g} mm for {cycle.in_position_time:g} s, measured)"
        if cycle.completion_rule == "in_position"
        else "the command (within the completion tolerance, S-curve ended)"
    )
    lines = [
        f"cycle: {cycle.label()}, a move is complete when {rule}; shaper {_shaping(parameters)}",
        f"  the last cycle, move by move (times from the move's start; vibration and settling from the "
        f"command's completion, settling band +-{metrics.settling_band * MM:g} mm):",
        "  move  target [in]  motion [s]  in position [s]  residual vib. [mm]  settling [s]  dwell [s]",
        "                                                  (encoder)           (encoder)",
    ]
    last = max(m.cycle for m in metrics.moves)
    for m in metrics.of_cycle(last):
        settle = (
            "   never" if m.settling_time is None and m.motion_time is not None else seconds(m.settling_time)
        )
        lines.append(
            f"  {m.move:4d}  {m.target / 0.0254:11.3f}  {seconds(m.motion_time):>10s}  "
            f"{seconds(m.in_position_time):>15s}  {mm(m.residual_vibration):>18s}  {settle:>12s}  "
            f"{cycle.moves[m.move - 1].dwell:9.3f}"
        )
    times = ", ".join("incomplete" if t is None else f"{t:.3f}" for t in metrics.cycle_times)
    lines.append(f"  cycle times [s]: {times}")
    if metrics.cycle_time is None:
        lines.append(
            f"  throughput: n/a, no cycle completed in the record ({metrics.completed_moves} of "
            f"{len(metrics.moves)} moves complete): raise the stop time"
        )
    else:
        lines.append(
            f"  throughput (the last complete cycle): {metrics.moves_per_hour:.1f} moves/h, "
            f"{metrics.cycles_per_hour:.2f} cycles/h"
        )
        if not metrics.complete:
            lines.append(
                f"  note: the record ends with {metrics.completed_moves} of {len(metrics.moves)} moves "
                "complete: raise the stop time"
            )
    return lines


def _run_cycle(system, experiment, label, output, plot, build_dir) -> int:
    """``robotrack run`` on a cycle: the scenario's cycle and, unless it is unshaped already, the
    same cycle unshaped (``shaper = "none"``), for the throughput loss of the shaper."""
    from .cycle_plots import plot_cycle
    from .metrics import result_cycle_metrics, throughput_loss
    from .track import PAPER

    trajectory = _cycle_instance(system)
    parameters = system.component(trajectory).parameters
    cases = [(label, system, output)]
    if parameters.get("shaper", "smoother") != "none":
        unshaped = system.with_parameters({f"{trajectory}.shaper": "none"})
        cases.append(
            ("unshaped", unshaped, output.with_name(f"{output.stem}_unshaped{output.suffix or '.csv'}"))
        )
    runs = []
    for name, case, csv in cases:
        result = _run_one(case, experiment, name, build_dir)
        write_csv(csv, result.rows)
        metrics = result_cycle_metrics(result, trajectory=trajectory)
        runs.append((name, result, metrics))
        print(f"{name}: {experiment.n_steps} steps of {experiment.step_size:g} s ({experiment.algorithm}, "
              f"order {' -> '.join(result.order)}): {csv}")  # fmt: skip
        for line in describe_cycle(metrics, result.parameters[trajectory]):
            print("  " + line)
        end_effector = _end_effector_vibration(result, trajectory)
        if end_effector is not None:
            print(f"    end-effector: the largest residual vibration of the last cycle's moves "
                  f"{end_effector * MM:.4f} mm (the plant's end_effector_position)")  # fmt: skip
    if len(runs) == 2:
        shaped, raw = runs[0][2].cycle_time, runs[1][2].cycle_time
        if shaped is None or raw is None:
            print("throughput loss of the shaper: n/a (a cycle did not complete in the record)")
        else:
            seconds, percent = throughput_loss(shaped, raw)
            print(
                f"throughput loss of the shaper against the unshaped cycle: {seconds:.1f} s/h, "
                f"{percent:.2f} % "
                f"(cycle {raw:.3f} -> {shaped:.3f} s; the paper: {PAPER.throughput_seconds:g} s/h, "
                f"{PAPER.throughput_loss:g} % for its tau = 0.05 s on a typical motion)"
            )
    figure = Path(plot) if plot else output.with_suffix(".png")
    print(f"plot: {plot_cycle(runs, figure, title=f'{label}: {runs[0][2].moves_per_cycle} moves per cycle')}")
    print(f"results: {output}")
    return 0


def _end_effector_vibration(result, trajectory: str) -> float | None:
    """The largest residual vibration of the last cycle's moves on the plant's end-effector, if it
    has one (CompliantTrackPlant)."""
    from .metrics import result_cycle_metrics

    if "plant.end_effector_position" not in result.columns:
        return None
    metrics = result_cycle_metrics(result, trajectory=trajectory, measured="plant.end_effector_position")
    values = [m.residual_vibration for m in metrics.of_cycle(metrics.moves[-1].cycle)]
    values = [v for v in values if v is not None]
    return max(values) if values else None
