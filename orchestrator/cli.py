"""The ``robotrack`` command line.

    robotrack [--build-dir DIR] COMMAND ...
    robotrack build [--native] [--fmi-version 2|3] [--out DIR]
    robotrack run [SCENARIO.toml] [--set INSTANCE.PARAM=VALUE ...] [--stop-time S] [--step-size S]
                  [--algorithm gauss-seidel|jacobi] [--fmi-version 2|3] [--native] [--clocks]
                  [--out-dir DIR] [--output-file FILE.csv] [--plot FILE.png] [--build-dir DIR]
                  [--real-time [FACTOR] [--opcua [ENDPOINT]] [--opcua-rate HZ]]

``robotrack run`` with no scenario and no ``--set`` runs the default comparison: the paper's
17.5 in move with the original PID and no smoother, with KD doubled, and with the
acceleration smoother (tau = 0.05 s), on the rigid track and on the compliant plant. Values are
SI at every port; the summary shows the paper's units (mm, in) beside them.

The built-in FMUs are kept in one build folder per user (:func:`orchestrator.builder.build.default_build_dir`:
``$ROBOTRACK_BUILD_DIR``, else the user cache, ``~/.cache/robotrack/fmus`` on Linux); ``--build-dir``
(before any command, or after ``run``) names another one for this command.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from pathlib import Path

from . import __version__
from .commands import lazy
from .engine.interrupt import stopping_on_sigint
from .errors import BuildError, Interrupted, RobotrackError, SimulationError, exit_code

#: orchestrator.builder.build.BUILD_DIR_VARIABLE (not imported: robotrack --help imports nothing heavy)
BUILD_DIR_VARIABLE = "ROBOTRACK_BUILD_DIR"

#: the tool packages: each one's ``add_commands(subparsers)`` adds its sub-commands, whose handlers
#: import the tool when the command runs (``orchestrator.commands.lazy``) and return the exit code
TOOL_PACKAGES = ("paper", "studies", "identification", "interop", "tune")
#: what --native says, wherever a command takes it
NATIVE_HELP = (
    "the built-in models' native C twins (fmus/native/, compiled with the machine's C compiler): the same "
    "variables and rows, bit for bit, with no Python in the FMUs"
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="robotrack", description="Robot track FMI co-simulation.")
    parser.add_argument("--version", action="version", version=f"robotrack {__version__}")
    build_dir_help = (
        f"the folder of the built FMUs for this command (default: ${BUILD_DIR_VARIABLE}, else the user "
        "cache: ~/.cache/robotrack/fmus on Linux, $XDG_CACHE_HOME/robotrack/fmus if set)"
    )
    parser.add_argument("--build-dir", metavar="DIR", help=build_dir_help)
    commands = parser.add_subparsers(dest="command", required=True)

    build = commands.add_parser(
        "build", help="build the FMUs into the build folder, or as plain files into --out DIR"
    )
    build.add_argument(
        "--out",
        metavar="DIR",
        help="write DIR/<Model>.fmu, to hand to other tools (default: make the build folder current, "
        "see robotrack --help)",
    )
    build.add_argument(
        "--fmi-version",
        choices=["2", "3"],
        default="2",
        help="2: the FMI 2.0 FMUs (default); 3: their FMI 3.0 twins, built with pythonfmu3 from the same "
        "physics (kept in the same build folder, beside the FMI 2.0 ones)",
    )
    build.add_argument("--native", action="store_true", help=NATIVE_HELP)
    build.set_defaults(handler=lazy(f"{__package__}.run", "command_build"))

    run = commands.add_parser("run", help="co-simulate a scenario, or the default comparison")
    run.add_argument("scenario", nargs="?", help="TOML scenario file (default: the built-in robot track)")
    run.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                     help="override a parameter (SI), e.g. servo.kd=1.92; repeatable")  # fmt: skip
    run.add_argument("--stop-time", type=float, help="stop time [s]")
    run.add_argument("--step-size", type=float, help="communication step [s]")
    run.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], help="coupling scheme")
    run.add_argument(
        "--fmi-version",
        choices=["2", "3"],
        help="the FMI version of the built-in models: 2 (default) or 3, their FMI 3.0 twins (same physics, "
        "the same results bit for bit); a component that names an .fmu file runs that file, either version",
    )
    run.add_argument("--native", action="store_true", help=NATIVE_HELP)
    run.add_argument(
        "--clocks",
        action="store_true",
        help="tick the FMI 3.0 clocks: the servo and the trajectory generator as native FMI 3.0 FMUs with a "
        "periodic clock of their sample time (implies --fmi-version 3 --native), the master stopping at "
        "every tick whatever --step-size: the sampled-data loop at any communication step (gauss-seidel)",
    )
    run.add_argument(
        "--out-dir",
        metavar="DIR",
        help="folder of the results (default: results, in the working folder): a scenario's "
        "<scenario>.csv and <scenario>.png, the comparison's comparison_<plant>_<case>.csv and "
        "comparison.png, or run.csv for --set alone; the command lists every file it writes and says which "
        "it replaced",
    )
    run.add_argument(
        "--output-file",
        metavar="FILE.csv",
        help="the CSV file instead (the comparison: the stem of its CSV files: x.csv gives "
        "x_rigid_original.csv, ...)",
    )
    run.add_argument(
        "--plot",
        metavar="FILE.png",
        help="PNG file with the move's plots (the comparison: its figure; a scenario's is drawn by default, "
        "beside its CSV file)",
    )
    run.add_argument("--build-dir", metavar="DIR", default=argparse.SUPPRESS, help=build_dir_help)
    run.add_argument(
        "--real-time",
        nargs="?",
        const=1.0,
        type=float,
        metavar="FACTOR",
        help="pace the run to the wall clock: simulated time t is reached t/FACTOR after the start (default "
        "1: real time; 10: ten times faster); prints the achieved factor and the lateness of the "
        "communication points; a run that falls behind catches up, no step is skipped (the rows are the "
        "unpaced run's); one co-simulation (without a scenario: the default system, not the comparison). "
        "Give FACTOR or the scenario first: 'run SCENARIO.toml --real-time'",
    )
    run.add_argument(  # the default is orchestrator.live.DEFAULT_ENDPOINT (not imported: --help stays light)
        "--opcua",
        nargs="?",
        const="opc.tcp://127.0.0.1:4840/robotrack",
        metavar="ENDPOINT",
        help="serve the paced run over OPC UA (default endpoint opc.tcp://127.0.0.1:4840/robotrack, "
        "loopback; port 0: any free one): every output as a node instance.variable with its unit, the "
        "servo's kp, kd, ki writable, set at the next communication point (docs/real-time.md); needs "
        "--real-time",
    )
    run.add_argument(
        "--opcua-rate",
        type=float,
        metavar="HZ",
        help="publications of the OPC UA values per second of wall time (default 50)",
    )
    run.set_defaults(handler=lazy(f"{__package__}.run", "command_run"))
    for name in TOOL_PACKAGES:
        importlib.import_module(f"{__package__}.{name}").add_commands(commands)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"robotrack: warning: {message}", file=sys.stderr)


def _build_dir(args) -> str | None:
    """The absolute ``--build-dir`` of the command line, or None; refused if it is a file."""
    if getattr(args, "build_dir", None) is None:
        return None
    folder = Path(args.build_dir).expanduser().absolute()
    if folder.exists() and not folder.is_dir():
        raise BuildError(
            f"--build-dir {args.build_dir!r} is a file; it must be a folder (created if missing)"
        )
    return str(folder)


def _interrupted(error: KeyboardInterrupt) -> str:
    """The last line of a command stopped by Ctrl-C: where it stopped, what it kept."""
    where = ""
    if isinstance(error, Interrupted) and error.time is not None:
        where = f" at t = {error.time:.6g} s (simulated)"
    kept = getattr(error, "kept", "") or "nothing half-written"
    return f"interrupted (Ctrl-C){where}: {kept}"


BROKEN_PIPE = 128 + 13
"""The exit status when stdout's reader went away: a shell's status for a process ended by SIGPIPE."""


def _silence_stdout() -> None:
    """Point stdout at the null device, so that no later flush meets the closed pipe again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Run one command; every error it refuses or meets is one line on stderr,
    ``robotrack COMMAND: error: ...``, and the exit status of :func:`orchestrator.errors.exit_code`
    (2: refused before any work, 1: failed during the work, 130: Ctrl-C)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    command = " ".join(filter(None, (args.command, getattr(args, "format", None))))
    prefix = f"{parser.prog} {command}:"
    previous = os.environ.get(BUILD_DIR_VARIABLE)
    try:
        build_dir = _build_dir(args)
        if build_dir is not None:  # for every tool, and the processes it starts (Dask workers)
            os.environ[BUILD_DIR_VARIABLE] = build_dir
        with warnings.catch_warnings(), stopping_on_sigint():
            # what a run's settings do (a step that is not sample_time / n, ...): one line each
            warnings.simplefilter("default", UserWarning)
            warnings.showwarning = _show_warning
            return args.handler(args)
    except SimulationError as error:
        print(f"{prefix} simulation failed: {error}", file=sys.stderr)
        return exit_code(error)
    except RobotrackError as error:
        print(f"{prefix} error: {error}", file=sys.stderr)
        return exit_code(error)
    except KeyboardInterrupt as error:  # Interrupted, and Ctrl-C outside stopping_on_sigint
        print(f"{prefix} {_interrupted(error)}", file=sys.stderr)
        return exit_code(error)
    except BrokenPipeError:  # the reader of stdout stopped (robotrack run | head): stop, as Unix tools do
        _silence_stdout()
        return BROKEN_PIPE
    except OSError as error:  # the file system during the work: a disk full, a file taken away
        where = f": {error.filename}" if error.filename else ""
        print(f"{prefix} error: {error.strerror or error}{where}", file=sys.stderr)
        return exit_code(error)
    except MemoryError:
        print(f"{prefix} error: out of memory (a shorter run, or fewer outputs recorded)", file=sys.stderr)
        return 1
    finally:
        if previous is None:
            os.environ.pop(BUILD_DIR_VARIABLE, None)
        else:
            os.environ[BUILD_DIR_VARIABLE] = previous


def _release() -> None:
    """What the exit hooks that ``os._exit`` skips would do: close the simulators kept for the
    command's runs (:mod:`orchestrator.engine.simulators`) and delete every FMU extracted for it into the
    temporary folder (:func:`orchestrator.engine.master.delete_extracted`). Modules the command did not
    import have nothing to release."""
    simulators = sys.modules.get(f"{__package__}.engine.simulators")
    if simulators is not None:
        simulators.close_all()
    master = sys.modules.get(f"{__package__}.engine.master")
    if master is not None:
        master.delete_extracted()


def console() -> None:
    """The ``robotrack`` console script: :func:`main`, then a hard exit.

    pythonfmu's binary can crash during interpreter finalisation, after every result is
    written (SPEC section 6; seen here once in about 25 runs as a heap-corruption abort).
    The kept simulators are closed and the extracted FMUs deleted (:func:`_release`), output is
    flushed and the process leaves with ``os._exit``, skipping the finalisation, so that the
    exit code is the command's own.
    """
    code = main()
    try:
        _release()
    except Exception as error:  # the command's work is done and said: its exit code stands
        print(f"robotrack: warning: the command's FMUs were not all released: {error}", file=sys.stderr)
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        code = BROKEN_PIPE
    try:
        sys.stderr.flush()
    except OSError:
        pass
    os._exit(code)


if __name__ == "__main__":
    console()
