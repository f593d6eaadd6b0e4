"""``robotrack build`` and ``robotrack run``: what the two core commands do.

``robotrack run`` with no scenario and no ``--set`` runs the default comparison: the paper's
17.5 in move with the original PID and no smoother, with KD doubled, and with the
acceleration smoother (tau = 0.05 s), each on the rigid track (TrackPlant, the paper's model,
measured by its encoder) and on the compliant plant (CompliantTrackPlant, whose end-effector is
what the paper measured with its laser). Values are SI at every port; the summary shows the
paper's units (mm, in) beside them, and what each residual vibration is made of
(:mod:`orchestrator.measure.vibration`). The parser is :mod:`orchestrator.cli`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

from fmus import MODELS
from fmus.compliant_track_plant import ARM_FREQUENCY, BELT_FREQUENCY

from . import checks
from .builder import loader
from .builder.build import build_all, default_build_dir
from .builder.catalogue import builder, is_builtin
from .engine.master import simulate
from .errors import Interrupted, SimulationError, UsageError
from .files import OutputFiles, write_csv
from .measure.figures import MM
from .measure.metrics import MoveMetrics, move_instances, result_metrics
from .measure.plots import plot_comparison, plot_moves
from .measure.vibration import ENCODER, END_EFFECTOR, decompose, measured_signals
from .system.description import Component, Experiment, default_system, parse_assignments
from .system.scenario import load_scenario
from .system.track import TABLE_III

DEFAULT_OUTPUT = Path("results")
MIL = 25.4e-6  # m
#: the default comparison (paper, Table III): label, file name, servo gains, smoother time
#: constant, and the paper's name of the case in Table III
COMPARISON = (
    ("original", "original", {"kd": 0.96}, 0.0, "ORG"),
    ("new PID (KD x2)", "new_pid", {"kd": 1.92}, 0.0, "New PID"),
    ("smoother 0.05 s", "smoother", {"kd": 0.96}, 0.05, "AC smoother"),
)
#: the plants of the default comparison: label, file name, model
PLANTS = (
    ("rigid track (TrackPlant, the paper's model)", "rigid", "TrackPlant"),
    ("compliant plant (CompliantTrackPlant: belt and arm)", "compliant", "CompliantTrackPlant"),
)
COMPARISON_STOP_TIME = 2.5  # s: the move (~0.9-1.2 s) and the 1 s residual-vibration window


def _progress_bar(total_steps: int, label: str):
    from tqdm import tqdm

    bar = tqdm(total=total_steps, desc=label, unit="step", unit_scale=True, leave=False, disable=None)

    def update(done: int, total: int):
        bar.update(done - bar.n)

    return bar, update


@dataclass(frozen=True)
class Fmus:
    """Where a command's built-in models come from: the build folder, their FMI version
    (``robotrack run --fmi-version``), whether they are the native C twins (``--native``) and
    whether the run ticks their FMI 3.0 clocks (``--clocks``)."""

    folder: Path
    version: int = 2
    native: bool = False
    clocks: bool = False

    def __str__(self) -> str:
        return str(self.folder)


@dataclass(frozen=True)
class Pace:
    """A paced run of ``robotrack run --real-time``: its factor and its live link (``--opcua``), if any."""

    factor: float
    live: object | None = None  # an orchestrator.live.opcua.OpcUaServer, started


def _run_one(system, experiment, label, fmus: Fmus, csv=None, pace: Pace | None = None):
    bar, update = _progress_bar(experiment.n_steps, label)
    paced = {} if pace is None else {"real_time": pace.factor, "live": pace.live}
    try:
        result = simulate(system, experiment, build_dir=fmus.folder, progress=update, csv=csv,
                          fmi_version=fmus.version, native=fmus.native, clocks=fmus.clocks,
                          **paced)  # fmt: skip
    except (SimulationError, Interrupted) as error:
        if pace is not None and error.result is not None and error.result.lateness is not None:
            bar.close()
            print("\n".join(error.result.lateness.lines()))
        raise
    finally:
        bar.close()
    if result.lateness is not None:
        print("\n".join(result.lateness.lines()))
    return result


def _pace(args) -> Pace | None:
    """``--real-time``, ``--opcua`` and ``--opcua-rate``, checked before any work; the OPC UA server is
    started here (a bad endpoint or a port in use is refused before the run). None: unpaced."""
    from .engine.realtime import check_real_time

    factor = check_real_time(args.real_time, "--real-time")
    if args.opcua is None:
        if args.opcua_rate is not None:
            raise UsageError(f"--opcua-rate {args.opcua_rate:g}: there is no --opcua server to publish for")
        return None if factor is None else Pace(factor)
    if factor is None:
        raise UsageError(
            f"--opcua {args.opcua}: a live server needs a paced run; add --real-time [FACTOR] (1: real time)"
        )
    from .live import DEFAULT_RATE
    from .live.opcua import OpcUaServer, check_endpoint, check_rate

    check_endpoint(args.opcua, "--opcua")
    rate = DEFAULT_RATE if args.opcua_rate is None else check_rate(args.opcua_rate, "--opcua-rate")
    server = OpcUaServer(args.opcua, rate, say=lambda line: print(line, flush=True))
    url = server.start()
    print(
        f"OPC UA: serving {url} (values at up to {rate:g} Hz; Ctrl-C stops the run and the server)",
        flush=True,
    )
    return Pace(factor, server)


def _seconds(x: float | None) -> str:
    return "not reached" if x is None else f"{x:.3f} s"


def _vibration(value: float | None) -> str:
    if value is None:
        return "n/a (record ends inside the window)"
    return f"{value * MM:.4f} mm ({value / MIL:.2f} mil)"


def _describe(metrics: MoveMetrics) -> list[str]:
    settle = (
        "did not settle in the record" if metrics.settling_time is None else _seconds(metrics.settling_time)
    )
    return [
        f"commanded motion time   {_seconds(metrics.motion_time)}",
        f"residual vibration      {_vibration(metrics.residual_vibration)}, peak-to-peak over "
        f"{metrics.window:g} s from completion",
        f"settling time           {settle} (band +-{metrics.settling_band * MM:g} mm, after completion)",
        f"final error             {metrics.final_error * MM:+.4f} mm",
    ]


def _parts(result, metrics: MoveMetrics, signal: str):
    """:func:`orchestrator.measure.vibration.decompose` of one measured position of a move, or None."""
    if metrics.completion_time is None:
        return None
    trajectory, _ = move_instances(result)
    move = result.parameters[trajectory]
    position, resolution = measured_signals(result)[signal]
    target = move["start_position"] + move["distance"]
    return decompose(result.time, position, target, metrics.completion_time, metrics.window, resolution)


#: how to read the two lines of :func:`_made_of`, printed once above them
MADE_OF = (
    "how to read a residual vibration: band = its maximum and minimum about the target; approach = the part\n"
    "of the band from before the measurement first reaches its final value; the rest is overshoot and\n"
    "oscillation about the final value (frequency, amplitude: half the largest swing, damping ratio)"
)


def _signed(value: float) -> str:
    """``value`` [m] in mm with its sign; a value that rounds to zero is 0.0000, never -0.0000."""
    text = f"{value * MM:+.4f}"
    return "0.0000" if float(text) == 0 else text


def _made_of(parts) -> list[str]:
    """What a residual vibration is made of, two lines (``parts``: a ResidualVibration)."""
    if parts is None:
        return []
    return [
        f"band {_signed(parts.maximum)} mm ({parts.maximum_time:.3f} s) to {_signed(parts.minimum)} mm "
        f"({parts.minimum_time:.3f} s), final value {_signed(parts.final)} mm",
        f"approach {parts.approach * MM:.4f} mm, about the final value {parts.oscillation * MM:.4f} mm: "
        f"{parts.oscillation_text()}",
    ]


def _change(value: float | None, reference: float | None, completed: tuple[bool, bool]) -> str:
    """``value`` against ``reference`` in %; a missing one says why."""
    for which, done, whose in ((value, completed[0], ""), (reference, completed[1], "the original's ")):
        if which is None:
            return (
                f"n/a ({whose}motion not completed)"
                if not done
                else f"n/a ({whose}record ends inside the window)"
            )
    if reference == 0:
        return "n/a (the original's is 0)"
    return f"{100.0 * (value / reference - 1):+.1f} %"


def _against(metrics: MoveMetrics, baseline: MoveMetrics) -> str:
    """A case's residual vibration and commanded motion time against the original's, in %; each
    missing one says why."""
    completed = (metrics.completion_time is not None, baseline.completion_time is not None)

    def change(name: str) -> str:
        return _change(getattr(metrics, name), getattr(baseline, name), completed)

    return f"residual vibration {change('residual_vibration')}, commanded motion time {change('motion_time')}"


def _ensure_fmus(systems, fmus: Fmus) -> None:
    """Build the built-in models of the systems where needed, and say what was done."""
    names = sorted({c.fmu for system in systems for c in system.components if is_builtin(c.fmu)})
    if not names:
        return
    built: list[str] = []
    builder(fmus.version, fmus.native)(fmus.folder, names, on_build=lambda name, path: built.append(name))
    kind = ", ".join(
        ([] if fmus.version == 2 else ["FMI 3.0"])
        + (["native"] if fmus.native else [])
        + (["clocks ticked at every sample instant"] if fmus.clocks else [])
    )
    kind = f" ({kind})" if kind else ""
    if built:
        print(f"FMUs{kind}: built {', '.join(built)} in {fmus} (their sources changed, or first use)")
    else:
        print(f"FMUs{kind}: {', '.join(names)} up to date in {fmus}")


def command_build(args) -> int:
    out = checks.output_folder(args.out, "--out")
    version = int(args.fmi_version)
    if args.native and args.out:
        from .builder.native import build_native_fmu

        paths = {model: build_native_fmu(model, out, version) for model in MODELS}
    elif args.fmi_version == "3" and args.out:
        from .builder.build3 import build_all as build_all_fmi3  # needs pythonfmu3, only for this

        paths = build_all_fmi3(out)
    elif args.out:
        paths = build_all(out)
    else:
        built: list[str] = []
        ensure = builder(version, args.native)
        paths = ensure(default_build_dir(), on_build=lambda name, path: built.append(name))
        print(
            f"built: {', '.join(built) or 'none (all up to date)'}; the build folder: {default_build_dir()}"
        )
    for name, path in paths.items():
        print(f"{name:22s} {path}  {loader.describe(loader.binary_kind(path))}")
    if any(loader.binary_kind(path) == loader.PLAIN for path in paths.values()):
        print(
            f"the loader was not built: {loader.loader_binary(int(args.fmi_version))[1]}; these FMUs load in "
            "a Python host only, elsewhere with LD_PRELOAD=libpython3.X.so.1.0 (docs/third-party.md)"
        )
    return 0


def _output_dir(args) -> Path:
    out = Path(args.out_dir) if args.out_dir else DEFAULT_OUTPUT
    if args.out_dir or not args.output_file:  # the folder is written to
        checks.output_folder(out, "--out-dir")
    return out


def _check_run(args, experiment: Experiment, output: Path, comparison: bool) -> bool:
    """Refuse what cannot be written or kept, before any work; True if the rows are to be streamed
    to ``output`` (a run too long to keep in memory: no summary, no plot)."""
    checks.output_file(args.output_file, "--output-file")
    checks.output_file(args.plot, "--plot")
    if args.output_file is None:
        checks.output_file(output, "--out-dir")
    if not comparison and args.plot is None:
        checks.output_file(_figure(args, output), "--output-file" if args.output_file else "--out-dir")
    rows = experiment.n_steps // experiment.output_every + 1  # checks the experiment's numbers
    what = f"--stop-time {args.stop_time:g} s" if args.stop_time is not None else "the run"
    cases = len(COMPARISON) * len(PLANTS) if comparison else 1
    stream = checks.streamed(rows, output, what, files=cases)
    if stream and args.plot:
        raise UsageError(
            f"--plot: {what} has {rows:.3g} rows, more than the {checks.MEMORY_ROWS} a plot keeps in memory; "
            "leave --plot out (the rows are streamed to the CSV file), or shorten the run"
        )
    return stream


def command_run(args) -> int:
    fmus = _fmus(args)  # before the OPC UA server starts: refusals first
    pace = _pace(args)
    try:
        return _command_run(args, pace, fmus)
    finally:
        if pace is not None and pace.live is not None:
            pace.live.stop()


def _fmus(args) -> Fmus:
    """The FMUs of ``robotrack run``: ``--fmi-version``, ``--native``, ``--clocks`` (which implies
    the native FMI 3.0 FMUs)."""
    version = int(args.fmi_version or (3 if args.clocks else 2))
    if args.clocks and version != 3:
        raise UsageError(
            "--clocks with --fmi-version 2: FMI 2.0 has no clocks; the clocked servo and trajectory "
            "generator are the native FMI 3.0 FMUs (--clocks alone takes them)"
        )
    return Fmus(default_build_dir(), version, args.native or args.clocks, args.clocks)


def _command_run(args, pace: Pace | None, build_dir: Fmus) -> int:
    comparison = args.scenario is None and not args.set and pace is None
    out_dir = _output_dir(args)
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
    output = (
        Path(args.output_file) if args.output_file else out_dir / f"{_results_name(args, comparison)}.csv"
    )
    stream = _check_run(args, experiment, output, comparison)
    if comparison:
        compare = _stream_comparison if stream else _run_comparison
        return compare(system, experiment, args, build_dir, out_dir)
    system = system.with_parameters(parse_assignments(args.set))
    files = OutputFiles()
    label = Path(args.scenario).stem if args.scenario else "default system"
    _ensure_fmus([system], build_dir)
    if _cycle_instance(system) is not None:
        return _run_cycle(system, experiment, label, output, args.plot, build_dir, pace)
    replaced = " (replaced the previous file)" if output.exists() else ""
    try:
        result = _run_one(system, experiment, label, build_dir, csv=files.add(output) if stream else None,
                          pace=pace)  # fmt: skip
    except (SimulationError, Interrupted) as error:
        kept = _keep_rows(error.result, output, stream)
        what = "before the failure" if isinstance(error, SimulationError) else "so far"
        note = f"kept the {kept} rows computed {what} in {output}{replaced}" if kept else "no rows to keep"
        if isinstance(error, Interrupted):
            error.kept = f"{note} (of {experiment.stop_time:g} s)"
        elif kept:
            print(note, file=sys.stderr)
        raise
    if stream:
        print(f"{label}: {experiment.n_steps} steps of {experiment.step_size:g} s, {result.csv_rows} rows "
              f"streamed to {output} (too many to keep in memory: no summary)")  # fmt: skip
        _print_files(files)
        return 0
    write_csv(files.add(output), result.rows)
    print(f"{label}: {experiment.n_steps} steps of {experiment.step_size:g} s ({experiment.algorithm}, "
          f"order {' -> '.join(result.order)})")  # fmt: skip
    if _is_robot_track(result):
        metrics = result_metrics(result)
        for line in _describe(metrics):
            print("  " + line)
        print("\n".join("  " + line for line in MADE_OF.split("\n")))
        for text in _made_of(_parts(result, metrics, ENCODER)):
            print("    " + text)
        if END_EFFECTOR in measured_signals(result):
            parts = _parts(result, metrics, END_EFFECTOR)
            vibration = None if parts is None else parts.peak_to_peak
            print(f"  end-effector vibration  {_vibration(vibration)} peak-to-peak (the plant's "
                  "end_effector_position, what the paper measured)")  # fmt: skip
            for text in _made_of(parts):
                print("    " + text)
        figure = _figure(args, output)
        if figure is not None:
            plot_moves([(label, result, metrics)], files.add(figure), title=label)
    elif args.plot:
        print("--plot: the system has no trajectory/servo instances to plot as a move", file=sys.stderr)
    _print_files(files)
    return 0


def _results_name(args, comparison: bool) -> str:
    """The stem of a run's files in the results folder: the scenario's name (results/<scenario>.csv
    and .png), so that two scenarios never overwrite each other's results; "comparison" for the
    default comparison; "run" for the default system changed by --set alone."""
    if comparison:
        return "comparison"
    return Path(args.scenario).stem if args.scenario else "run"


def _figure(args, output: Path) -> Path | None:
    """The figure of a run: --plot, else, for a scenario, beside its CSV file under the same name."""
    if args.plot:
        return Path(args.plot)
    return output.with_suffix(".png") if args.scenario else None


def _keep_rows(result, output: Path, streamed: bool) -> int:
    """Write the rows of a run that stopped early (a streamed run's file holds them already)."""
    if result is None:
        return 0
    if streamed:
        return result.csv_rows
    if len(result.rows):
        write_csv(output, result.rows)
    return len(result.rows)


def _print_files(files: OutputFiles) -> None:
    lines = files.summary()
    print(f"results: {lines[0]}")
    for line in lines[1:]:
        print(line)


def _is_robot_track(result) -> bool:
    return move_instances(result) is not None


def _case_heading(label: str, gains: dict, tau: float) -> str:
    smoother = "no smoother" if tau == 0 else f"acceleration smoother tau {tau:g} s"
    return f"{label}: KD {gains['kd']:g} s, {smoother}"


def _stream_comparison(system, experiment, args, build_dir: Fmus, out_dir) -> int:
    """The comparison of a run too long to keep in memory: each case's rows streamed to its CSV
    file, no metrics, no figure (they need the rows)."""
    files = OutputFiles()
    output = Path(args.output_file) if args.output_file else out_dir / "comparison.csv"
    plants = {key: system.with_component(Component("plant", model)) for _, key, model in PLANTS}
    _ensure_fmus(plants.values(), build_dir)
    print(
        f"the comparison over {experiment.stop_time:g} s: {experiment.n_steps} steps per case, too many rows "
        "to keep in memory: each case is streamed to its CSV file, no metrics, no figure"
    )
    for label, slug, gains, tau, _ in COMPARISON:
        parameters = {**{f"servo.{k}": v for k, v in gains.items()}, "trajectory.smoother_time_constant": tau}
        for _, key, _ in PLANTS:
            path = files.add(output.with_name(f"{output.stem}_{key}_{slug}{output.suffix or '.csv'}"))
            try:
                result = _run_one(plants[key].with_parameters(parameters), experiment, f"{label}, {key}",
                                  build_dir, csv=path)  # fmt: skip
            except (SimulationError, Interrupted) as error:
                rows = 0 if error.result is None else error.result.csv_rows
                done = [str(p) for p, _ in files.entries[:-1]]
                if isinstance(error, Interrupted):
                    error.kept = f"kept the {rows} rows computed so far in {path}" if rows else "no rows"
                    error.kept += f"; finished before: {', '.join(done) or 'none'}"
                raise
            print(f"  {_case_heading(label, gains, tau)}, {key}: {result.csv_rows} rows in {path}")
    _print_files(files)
    return 0


def _run_comparison(system, experiment, args, build_dir: Fmus, out_dir) -> int:
    files = OutputFiles()  # every path is checked by _check_run
    output = Path(args.output_file) if args.output_file else out_dir / "comparison.csv"
    plot = Path(args.plot) if args.plot else output.with_suffix(".png")
    move = system.component("trajectory").parameters
    servo = system.component("servo").parameters
    print(
        f"robot track, {move['distance'] / 0.0254:g} in move (max {move['max_velocity'] / 0.0254:g} in/s, "
        f"{move['max_acceleration'] / 0.0254:g} in/s^2, {move['max_jerk'] / 0.0254:g} in/s^3), servo at "
        f"{servo['sample_time'] * 1e3:g} ms, KP {servo['kp']:g}, KI {servo['ki']:g} (galil convention); "
        f"each case on two plants"
    )
    print(MADE_OF)
    plants = {key: system.with_component(Component("plant", model)) for _, key, model in PLANTS}
    _ensure_fmus(plants.values(), build_dir)
    runs: dict[str, list] = {key: [] for _, key, _ in PLANTS}
    for label, slug, gains, tau, paper in COMPARISON:
        print(f"\n{_case_heading(label, gains, tau)}")
        parameters = {**{f"servo.{k}": v for k, v in gains.items()}, "trajectory.smoother_time_constant": tau}
        for plant_label, key, _ in PLANTS:
            result = _run_one(
                plants[key].with_parameters(parameters), experiment, f"{label}, {key}", build_dir
            )
            metrics = result_metrics(result)
            write_csv(files.add(output.with_name(f"{output.stem}_{key}_{slug}{output.suffix or '.csv'}")),
                      result.rows)  # fmt: skip
            runs[key].append((label, result, metrics))
            if key == "rigid":
                print(f"  commanded motion time   {_seconds(metrics.motion_time)}")
            for signal in measured_signals(result):
                parts = _parts(result, metrics, signal)
                vibration = None if parts is None else parts.peak_to_peak
                paper_note = ""
                if signal == END_EFFECTOR:
                    paper_note = f" (paper, Table III, track 1, laser: {TABLE_III[paper][0][0]:g} mm)"
                where = plant_label.split(" (")[0]
                print(f"  {where}, {signal}: {_vibration(vibration)} peak-to-peak{paper_note}")
                for text in _made_of(parts):
                    print("      " + text)
    print(
        f"\nagainst the original: the residual vibration (peak-to-peak over {runs['rigid'][0][2].window:g} s "
        "from completion) and the commanded motion time:"
    )
    for i, (label, _, _, _, paper) in enumerate(COMPARISON[1:], start=1):
        rigid, compliant = runs["rigid"][i][2], runs["compliant"][i]
        ee = [_parts(r, m, END_EFFECTOR) for _, r, m in (compliant, runs["compliant"][0])]
        ee_change = _change(
            *(None if p is None else p.peak_to_peak for p in ee),
            (compliant[2].completion_time is not None, runs["compliant"][0][2].completion_time is not None),
        )
        print(
            f"  {label:18s} {_against(rigid, runs['rigid'][0][2])} (rigid track)\n  {'':18s} end-effector "
            f"{ee_change} (compliant plant; paper, Table III, track 1: -{TABLE_III[paper][1][0]:g} %)"
        )
    plot_comparison(
        runs["rigid"],
        runs["compliant"],
        files.add(plot),
        paper=[TABLE_III[case[4]][0][0] / MM for case in COMPARISON],
        title=f"The paper's {move['distance'] / 0.0254:g} in move: residual vibration of the rigid track's "
        "encoder and of the compliant plant's end-effector",
    )
    print()
    _print_files(files)
    print(
        "note: the rigid track (the paper's model) has no arm or belt mode; the paper measured the\n"
        f"end-effector. The compliant plant's modes (arm {ARM_FREQUENCY:g} Hz with the platform held, belt "
        f"{BELT_FREQUENCY:g} Hz\nwith the motor held) are assumptions, not identified values, and none was "
        "tuned to the paper's\namplitudes (docs/models.md, 'The compliant-belt plant')."
    )
    return 0


# --- a cycle of moves (orchestrator.system.cycles) ---------------------------------------------------


def _cycle_instance(system) -> str | None:
    """The instance of ``system`` that runs a cycle of moves (a built-in TrajectoryGenerator with
    ``move_count >= 1``), or None."""
    from .system.cycles import is_cycle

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
    from .system.cycles import cycle_of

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


def _run_cycle(system, experiment, label, output, plot, build_dir: Fmus, pace: Pace | None = None) -> int:
    """``robotrack run`` on a cycle: the scenario's cycle and, unless it is unshaped already, the
    same cycle unshaped (``shaper = "none"``), for the throughput loss of the shaper. A paced run
    (``pace``) paces the scenario's cycle; the unshaped one, a reference, runs unpaced after it."""
    from .measure.cycle_plots import plot_cycle
    from .measure.metrics import result_cycle_metrics, throughput_loss
    from .system.track import PAPER

    trajectory = _cycle_instance(system)
    parameters = system.component(trajectory).parameters
    cases = [(label, system, output)]
    if parameters.get("shaper", "smoother") != "none":
        unshaped = system.with_parameters({f"{trajectory}.shaper": "none"})
        cases.append(
            ("unshaped", unshaped, output.with_name(f"{output.stem}_unshaped{output.suffix or '.csv'}"))
        )
    files = OutputFiles()
    runs = []
    for i, (name, case, csv) in enumerate(cases):
        try:
            result = _run_one(case, experiment, name, build_dir, pace=pace if i == 0 else None)
        except (SimulationError, Interrupted) as error:
            kept = _keep_rows(error.result, csv, False)
            if isinstance(error, Interrupted):
                error.kept = f"kept the {kept} rows computed so far in {csv}" if kept else "no rows to keep"
            raise
        if i == 0 and pace is not None and len(cases) == 2:
            print("the unshaped cycle, the reference of the throughput loss, runs unpaced")
        write_csv(files.add(csv), result.rows)
        metrics = result_cycle_metrics(result, trajectory=trajectory)
        shaping = _shaping(result.parameters[trajectory])
        # the figure names each case by its command, the scenario being the title
        runs.append(("unshaped" if shaping.startswith("none") else shaping, result, metrics))
        print(f"{name}: {experiment.n_steps} steps of {experiment.step_size:g} s ({experiment.algorithm}, "
              f"order {' -> '.join(result.order)})")  # fmt: skip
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
    plot_cycle(runs, files.add(figure), title=f"{label}: {runs[0][2].moves_per_cycle} moves per cycle")
    _print_files(files)
    return 0


def _end_effector_vibration(result, trajectory: str) -> float | None:
    """The largest residual vibration of the last cycle's moves on the plant's end-effector, if it
    has one (CompliantTrackPlant)."""
    from .measure.metrics import result_cycle_metrics

    if "plant.end_effector_position" not in result.columns:
        return None
    metrics = result_cycle_metrics(result, trajectory=trajectory, measured="plant.end_effector_position")
    values = [m.residual_vibration for m in metrics.of_cycle(metrics.moves[-1].cycle)]
    values = [v for v in values if v is not None]
    return max(values) if values else None
