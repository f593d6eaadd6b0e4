"""What the command line of every tool shares: handlers imported when their command runs, and the
arguments that name a system.

The command line (:mod:`orchestrator.cli`) asks each tool package to add its commands
(``add_commands(subparsers)`` in the package's ``__init__``, which imports nothing heavy); a
command's handler is :func:`lazy`: its module, with numpy, scipy, python-control or Dask, is
imported only when that command runs, so that ``robotrack --help`` answers at once.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy(module: str, function: str) -> Callable:
    """A handler that imports ``module`` and calls its ``function(args)`` when the command runs."""

    def handler(args):
        return getattr(importlib.import_module(module), function)(args)

    handler.__qualname__ = f"{module}.{function}"
    return handler


def system_arguments(parser, step_help: str | None = None, stop_help: str = "stop time [s]") -> None:
    """The arguments that choose a system: a scenario file, ``--set`` overrides, step and stop time."""
    parser.add_argument("scenario", nargs="?", help="TOML scenario file (default: the built-in robot track)")
    parser.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                        help="override a parameter (SI), e.g. servo.kd=1.92; repeatable")  # fmt: skip
    if step_help is not None:
        parser.add_argument("--step-size", type=float, help=step_help)
    parser.add_argument("--stop-time", type=float, help=stop_help)
