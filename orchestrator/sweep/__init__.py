"""Many runs of one system: parameter sweeps on Dask, and the search for the optimal shaper.

- :mod:`.design`: the sweep specification (TOML), the design of experiments, the points;
- :mod:`.runner`: one point (what a Dask worker runs), the resumable table, the execution, a
  whole sweep;
- :mod:`.table`: the table's columns, their units, reading and writing it;
- :mod:`.cycles`: a point and a study on a cycle of moves (its throughput);
- :mod:`.shaping`: the command shapers on the analysis side (the closed loop's dominant mode,
  candidates, plant variants, the trade-off and its figure);
- :mod:`.optimize`: the robust search for the shaper, on a move or on a cycle.

The top of the core's rooms (docs/architecture.md): the commands ``robotrack sweep`` and
``robotrack optimize`` are the studies tool's (:mod:`orchestrator.studies`), and the paper's
report runs the optimizer too. This module holds the defaults, which the command line shows, so
that ``robotrack --help`` imports nothing heavy. docs/sweeps.md is the guide.
"""

import os

from ..system.track import PAPER

DEFAULT_POINT_TIMEOUT = 300.0  # s of wall time per point before it is recorded as failed
#: the paper's accepted commanded motion time increase for tau = 0.05 s, % ("a typical track motion")
DEFAULT_MAX_INCREASE = PAPER.motion_time_increase
#: relative uncertainty of a1, a2 and the friction torques
DEFAULT_UNCERTAINTY = 0.2
#: extra completion tolerances of the trade-off, encoder counts (besides the trajectory's own, 1 count)
DEFAULT_EXTRA_TOLERANCES = (10.0,)
#: the residual vibration that ranks the candidates
RANK_BY = ("encoder", "plant")


def default_workers() -> int:
    """The number of CPUs this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
