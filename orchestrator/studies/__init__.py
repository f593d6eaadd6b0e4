"""Studies: ``robotrack sweep`` and ``robotrack optimize``, the command line of the core's sweep.

The sweeps of the co-simulation on Dask and the search for the optimal shaper are
:mod:`orchestrator.sweep` (the paper's report runs the optimizer too); :mod:`.command` checks the
arguments and prints. docs/sweeps.md is the guide. This module holds only what the command line
needs to describe the commands, so that ``robotrack --help`` imports nothing heavy.
"""

from ..commands import lazy
from ..sweep import (
    DEFAULT_EXTRA_TOLERANCES,
    DEFAULT_MAX_INCREASE,
    DEFAULT_POINT_TIMEOUT,
    DEFAULT_UNCERTAINTY,
    RANK_BY,
    default_workers,
)


def native(parser) -> None:
    """The --native option of a command that runs many co-simulations."""
    parser.add_argument(
        "--native",
        action="store_true",
        help="run the built-in models' native C twins (compiled with the machine's C compiler): the same "
        "rows, bit for bit, many times faster",
    )


def add_commands(subparsers) -> None:
    """Register ``robotrack sweep`` and ``robotrack optimize``."""

    def execution(parser):
        parser.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="a running Dask distributed scheduler, e.g. tcp://10.0.0.1:8786 (default: a "
            "local cluster of processes)",
        )
        parser.add_argument(
            "--workers",
            type=int,
            metavar="N",
            help=f"local worker processes (default: one per CPU, {default_workers()} here; 0 = "
            "no Dask, points run one by one in this process)",
        )
        parser.add_argument(
            "--timeout",
            type=float,
            default=DEFAULT_POINT_TIMEOUT,
            metavar="S",
            help=f"wall-time limit per point, s (default {DEFAULT_POINT_TIMEOUT:g}); a point "
            "over it is recorded as failed",
        )

    sweep = subparsers.add_parser(
        "sweep",
        help="run a design of experiments over the system's parameters, on Dask",
        description="Run a grid, random or Latin-hypercube sweep (SPEC.toml, see docs/sweeps.md); one "
        "co-simulation per point; resumable; a failing point is recorded, not fatal.",
    )
    sweep.add_argument("spec", metavar="SPEC.toml", help="the sweep specification")
    sweep.add_argument(
        "--out", metavar="RESULTS.csv", help="the table (default results/<SPEC>.csv); resumed if it exists"
    )
    sweep.add_argument(
        "--retry-failed", action="store_true", help="compute the failed points of the table again"
    )
    execution(sweep)
    native(sweep)
    sweep.set_defaults(handler=lazy(f"{__name__}.command", "command_sweep"))

    optimize = subparsers.add_parser(
        "optimize",
        help="choose the command shaper (smoother, ZV, ZVD) and its parameters, robustly",
        description="Minimise the residual vibration (worst case over an uncertain plant) subject to a bound "
        "on the commanded motion time increase (--max-increase, default the paper's "
        f"{DEFAULT_MAX_INCREASE:g} %), or the motion time subject to a bound on the vibration "
        "(--max-vibration). Starts from the closed loop's dominant mode (python-control). Prints the "
        "trade-off and draws it with the paper's tau = 0.05 s marked. On a --scenario that runs a cycle of "
        "moves (a [cycle] table): the least worst-case cycle time, i.e. the throughput, with --max-vibration "
        "bounding the worst-case residual vibration of its moves.",
    )
    optimize.add_argument(
        "--max-increase",
        type=float,
        metavar="PCT",
        help="bound on the commanded motion time increase, %% of the raw S-curve's "
        f"(default {DEFAULT_MAX_INCREASE:g}, the paper's figure)",
    )
    optimize.add_argument(
        "--max-vibration",
        type=float,
        metavar="MM",
        help="instead: bound on the worst-case residual vibration, mm; minimise the time",
    )
    optimize.add_argument(
        "--uncertainty",
        type=float,
        default=None,
        metavar="FRACTION",
        help="relative uncertainty of a1, a2 and the friction torques; the nominal plant and the 8 corners "
        "(default: for a --scenario from robotrack identify --scenario-out, 2 standard errors of each "
        f"identified parameter; else {DEFAULT_UNCERTAINTY:g}, +-20 %%)",
    )
    optimize.add_argument(
        "--tolerance-counts",
        type=float,
        nargs="+",
        default=list(DEFAULT_EXTRA_TOLERANCES),
        metavar="N",
        help="extra completion tolerances, encoder counts, for the trade-off "
        f"(default {' '.join(f'{x:g}' for x in DEFAULT_EXTRA_TOLERANCES)})",
    )
    optimize.add_argument(
        "--scenario", metavar="SCENARIO.toml", help="base scenario (default: the default system)"
    )
    optimize.add_argument(
        "--rank-by",
        choices=RANK_BY,
        default="encoder",
        help="the residual vibration that ranks: the encoder's (SPEC section 5, quantised to 0.0147 mm; "
        "default) or the plant's continuous position; the other breaks ties",
    )
    optimize.add_argument(
        "--quick", action="store_true", help="a coarse search (about a minute on two cores)"
    )
    optimize.add_argument(
        "--refinements",
        type=int,
        default=None,
        metavar="N",
        help="local refinement rounds after the grid (default 2, 1 with --quick)",
    )
    optimize.add_argument(
        "--out",
        default="results/optimize",
        metavar="PATH",
        help="PATH.csv (every co-simulation, resumable) and PATH.png (default results/optimize)",
    )
    execution(optimize)
    native(optimize)
    optimize.set_defaults(handler=lazy(f"{__name__}.command", "command_optimize"))
