"""The paper: Tao et al.'s argument, end to end, as one command: ``robotrack reproduce [--out DIR]``.

It runs what the paper did, on this project's FMUs, and writes ``DIR/report.md`` and
``DIR/report.html`` (the same blocks rendered twice) with the figures in ``DIR/figures/``:

1. parameter determination: ``a1`` from Table I with eq. (4); the breakaway test along the
   track in both directions and the constant-speed test, as simulated experiments
   (:mod:`.analysis`);
2. root cause: the loop ``C(s) K G(s)``, its closed-loop poles, natural frequencies and damping
   ratios, continuous and sampled (ZOH), original and retuned gains, both gain conventions; the
   root locus over KP and KD; the tuning limits the paper names (:mod:`orchestrator.measure.loop`);
3. the experiments of Table III (ORG, KD doubled, the acceleration smoother), each over five
   motions of several lengths and both directions, on the rigid plant (encoder, as the servo
   sees it), on the rigid plant with the breakaway test's friction profile, and on the compliant
   belt/arm plant (end-effector, as the paper's laser saw it): residual vibration, commanded
   motion time and its increase, settling time, throughput at 120 wafers/h; the throughput on a
   wafer-handling cycle of ten moves, by the command rule and in position
   (:mod:`.cycle_experiments`); the repeatability of the final position (:mod:`.experiments`);
4. the paper's figures that have a model counterpart (:mod:`.figures`);
5. the paper's open question, a systematic design of the smoother: the optimizer of
   ``robotrack optimize`` (:func:`orchestrator.sweep.optimize.optimize`, by default its
   ``--quick`` search) on the first motion, and its optimum against the paper's tau = 0.05 s on
   the paper's own metrics (:mod:`.sections_optimizer`).

Every model number in the report is computed while the report is made; the paper's numbers come
from :mod:`orchestrator.system.track`. The sections are :mod:`.sections_model`,
:mod:`.sections_experiments` and :mod:`.sections_optimizer`; :mod:`.report` renders and writes
them. This module holds only what the command line needs, so that ``robotrack --help`` imports
nothing heavy.
"""

from ..commands import lazy

#: the optimizer's search in section 5
OPTIMIZER_SEARCHES = ("quick", "full", "off")


def add_commands(subparsers) -> None:
    """Register ``robotrack reproduce``."""
    parser = subparsers.add_parser(
        "reproduce",
        help="reproduce the paper: parameters, root cause, Table III, as a report",
        description="Run the paper's parameter tests, root-cause analysis and vibration experiments on the "
        "FMUs and write DIR/report.md, DIR/report.html and DIR/figures/*.png.",
    )
    parser.add_argument(
        "--out", default="results/reproduce", metavar="DIR", help="output folder (default results/reproduce)"
    )
    parser.add_argument(
        "--optimizer",
        choices=OPTIMIZER_SEARCHES,
        default=None,
        help="section 5, the optimal shaper against tau = 0.05 s: robotrack optimize's quick search "
        "(default, about 40 s on two cores), its full search (about 4 min), or off",
    )
    parser.add_argument(
        "--scenario",
        metavar="TRACK.toml",
        help="the report on your own track: the scenario's plant and servo (robotrack identify "
        "--scenario-out) instead of the paper's; the paper's columns left out (docs/your-track.md)",
    )
    parser.add_argument(
        "--measured",
        action="append",
        default=[],
        metavar="CASE=MM",
        help="with --scenario: your track's measured residual vibration of a case, mm, in place of the "
        "paper's Table III; CASE one of ORG, new-pid (KD doubled), smoother (tau 0.05 s); repeatable",
    )
    parser.add_argument(
        "--native",
        action="store_true",
        help="run the built-in models' native C twins (compiled with the machine's C compiler): the same "
        "numbers, many times faster",
    )
    parser.set_defaults(handler=lazy(f"{__name__}.report", "command_reproduce"))
