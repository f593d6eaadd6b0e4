"""The ``robotrack`` command line.

    robotrack build [--out DIR]
    robotrack run [SCENARIO.toml] [--set INSTANCE.PARAM=VALUE ...] [--stop-time S] [--step-size S]
                  [--algorithm gauss-seidel|jacobi] [--output-file FILE.csv] [--plot FILE.png]

``robotrack run`` with no scenario and no ``--set`` runs the default comparison: the paper's
17.5 in move with the original PID and no smoother, with KD doubled, and with the
acceleration smoother (tau = 0.05 s). Values are SI at every port; the summary shows the
paper's units (mm, in) beside them.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from dataclasses import replace
from pathlib import Path

from . import __version__
from .build import BuildError, build_all, default_build_dir
from .master import SimulationError, simulate
from .metrics import MoveMetrics, residual_vibration, result_metrics
from .results import MM, plot_moves, write_csv
from .system import Experiment, ScenarioError, default_system, load_scenario, parse_assignments

DEFAULT_OUTPUT = Path("results")
#: modules that add their own sub-commands: each defines add_commands(subparsers); a handler
#: set with set_defaults(handler=...) returns the exit code
COMMAND_MODULES = ("reproduce", "identify", "export", "sweep")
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


def _command_build(args) -> int:
    out = Path(args.out) if args.out else default_build_dir()
    if out.exists() and not out.is_dir():
        raise BuildError(f"--out {str(out)!r} is a file; it must be a folder (created if missing)")
    if args.fmi_version == "3":
        from .fmi3 import build_all as build_all_fmi3  # needs pythonfmu3, only for this

        out = out if args.out else out.with_name(out.name + "3")
        paths = build_all_fmi3(out)
    else:
        paths = build_all(out)
    for name, path in paths.items():
        print(f"{name:22s} {path}")
    return 0


def _command_run(args) -> int:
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
    needed = (
        "trajectory.done",
        "servo.encoder_counts",
        "servo.error_counts",
        "servo.torque",
        "trajectory.position",
    )
    return all(name in result.columns for name in needed)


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="robotrack", description="Robot track FMI co-simulation.")
    parser.add_argument("--version", action="version", version=f"robotrack {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)

    build = commands.add_parser("build", help="build the FMUs (default folder build/fmus)")
    build.add_argument("--out", help="destination folder (default: $ROBOTRACK_BUILD_DIR or build/fmus)")
    build.add_argument(
        "--fmi-version",
        choices=["2", "3"],
        default="2",
        help="2: the FMI 2.0 FMUs (default); 3: the three components as FMI 3.0 FMUs with pythonfmu3, "
        "from the same physics (default folder build/fmus3)",
    )
    build.set_defaults(handler=_command_build)

    run = commands.add_parser("run", help="co-simulate a scenario, or the default comparison")
    run.add_argument("scenario", nargs="?", help="TOML scenario file (default: the built-in robot track)")
    run.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                     help="override a parameter (SI), e.g. servo.kd=1.92; repeatable")  # fmt: skip
    run.add_argument("--stop-time", type=float, help="stop time [s]")
    run.add_argument("--step-size", type=float, help="communication step [s]")
    run.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], help="coupling scheme")
    run.add_argument("--output-file", help="CSV file (default results/run.csv, or results/comparison_*.csv)")
    run.add_argument("--plot", help="PNG file with the move's plots")
    run.set_defaults(handler=_command_run)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"{__package__}.{name}")
        except ModuleNotFoundError as error:
            if error.name != f"{__package__}.{name}":
                raise
            continue  # that tool is not part of this checkout
        module.add_commands(commands)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"robotrack: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            # what a run's settings do (a step that is not sample_time / n, ...): one line each
            warnings.simplefilter("default", UserWarning)
            warnings.showwarning = _show_warning
            return args.handler(args)
    except (ScenarioError, BuildError) as error:
        print(f"robotrack: error: {error}", file=sys.stderr)
        return 2
    except SimulationError as error:
        print(f"robotrack: simulation failed: {error}", file=sys.stderr)
        return 1


def console() -> None:
    """The ``robotrack`` console script: :func:`main`, then a hard exit.

    pythonfmu's binary can crash during interpreter finalisation, after every result is
    written (SPEC section 6; seen here once in about 25 runs as a heap-corruption abort).
    Output is flushed and the process leaves with ``os._exit``, skipping the finalisation,
    so that the exit code is the command's own.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    console()
