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
