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

from . import __version__
from .commands import lazy
from .errors import RobotrackError, SimulationError, exit_code

#: the tool packages: each one's ``add_commands(subparsers)`` adds its sub-commands, whose handlers
#: import the tool when the command runs (``orchestrator.commands.lazy``) and return the exit code
TOOL_PACKAGES = ("paper", "studies", "identification", "interop", "tune")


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
    build.set_defaults(handler=lazy(f"{__package__}.run", "command_build"))

    run = commands.add_parser("run", help="co-simulate a scenario, or the default comparison")
    run.add_argument("scenario", nargs="?", help="TOML scenario file (default: the built-in robot track)")
    run.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                     help="override a parameter (SI), e.g. servo.kd=1.92; repeatable")  # fmt: skip
    run.add_argument("--stop-time", type=float, help="stop time [s]")
    run.add_argument("--step-size", type=float, help="communication step [s]")
    run.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], help="coupling scheme")
    run.add_argument("--output-file", help="CSV file (default results/run.csv, or results/comparison_*.csv)")
    run.add_argument("--plot", help="PNG file with the move's plots")
    run.set_defaults(handler=lazy(f"{__package__}.run", "command_run"))
    for name in TOOL_PACKAGES:
        importlib.import_module(f"{__package__}.{name}").add_commands(commands)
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
    except SimulationError as error:
        print(f"robotrack: simulation failed: {error}", file=sys.stderr)
        return exit_code(error)
    except RobotrackError as error:
        print(f"robotrack: error: {error}", file=sys.stderr)
        return exit_code(error)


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
