"""The tuning page: ``robotrack tune``, the co-simulation live behind a page in the browser.

Drag the smoother's time constant or KD and watch the residual vibration change, on the real
FMUs: :mod:`.model` turns the page's settings into a run, its metrics and the closed loop's
poles; :mod:`.app` is the page (HoloViz Panel with Bokeh plots); :mod:`.command` serves it.
This module holds only what the command line needs, so that ``robotrack --help`` imports
nothing heavy.
"""

from ..commands import lazy

DEFAULT_PORT = 5006
DEFAULT_HOST = "127.0.0.1"


def add_commands(subparsers) -> None:
    """Register ``robotrack tune``."""
    parser = subparsers.add_parser(
        "tune",
        help="an interactive tuning page in the browser, the co-simulation live behind it",
        description="Serve a local page with the controller, shaper, move and plant as controls and the "
        "move's plots, the paper's metrics against its original gains, and the closed loop's damping; every "
        "change runs the FMUs again. The page has no authentication: it listens on 127.0.0.1 unless told "
        "otherwise.",
    )
    parser.add_argument(
        "scenario", nargs="?", help="TOML scenario file to start from (default: the paper's move)"
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT}; 0: any free one)"
    )
    parser.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=f"address to listen on (default {DEFAULT_HOST}: this machine only)",
    )
    parser.add_argument("--no-browser", action="store_true", help="do not open a browser")
    parser.add_argument(
        "--native",
        action="store_true",
        help="run the built-in models' native C twins (compiled with the machine's C compiler): the same "
        "numbers, many times faster",
    )
    parser.set_defaults(handler=lazy(f"{__name__}.command", "command_tune"))
