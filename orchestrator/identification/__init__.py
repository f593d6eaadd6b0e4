"""Identification: the paper's section 4 as tools, ``robotrack identify`` and ``robotrack record``.

- :mod:`.logs`: the logs (CSV of time, motor torque, motor angle, command), checked, split into
  moves; units and the paper's start values;
- :mod:`.model`: eq. (3) driven by a log, the paper's error index, the direct measurement of a2;
- :mod:`.reconstruct`: the servo's torque between the samples of a decimated log (the paper's
  250 Hz logger on the 1 kHz servo), rebuilt from its law;
- :mod:`.uncertainty`: the noise model of the residual, for honest standard errors;
- :mod:`.bootstrap`: the estimator's bias on a decimated log, measured by replaying the closed loop
  at the fit, and removed;
- :mod:`.estimate`: the estimator (the method, its bias and its justification are in its
  docstring and docs/identification.md) and its figure;
- :mod:`.command`: ``robotrack identify``;
- :mod:`.record`: ``robotrack record``, synthetic logs from the FMUs in closed loop.

This module holds only what the command line needs, so that ``robotrack --help`` imports
nothing heavy.
"""

from pathlib import Path

from fmus.servo_chain import ENCODER_RESOLUTION

from ..commands import lazy

FRICTION_MODELS = ("coulomb", "directional")
#: "reconstructed": the torque between log samples rebuilt from the servo's law (the default);
#: "output-error": the logged torque held between samples, as the paper's fit did
METHODS = ("reconstructed", "output-error")
#: what the logger takes of the servo's torque: the sample at its instant, or the interval's mean
LOGGED_TORQUES = ("sample", "mean")
DEFAULT_LOG = Path("results") / "log.csv"


def add_commands(subparsers) -> None:
    """Register ``robotrack identify`` and ``robotrack record``."""
    parser = subparsers.add_parser(
        "identify",
        help="estimate a1, a2, m_f of eq. (3) from a log of motor torque and motor angle (paper, section 4)",
        description=(
            "Output-error fit of the rigid track model a1*theta'' + a2*theta' = M_m - m_f*sign(theta') "
            "(with stiction) to logged motor torque and motor angle, started from the paper's direct "
            "measurement, with the torque between log samples rebuilt from the servo's law (--method); "
            "prints the estimate, its uncertainty and the error index EI on the motor speed."
        ),
    )
    parser.add_argument("logs", nargs="+", metavar="LOG.csv", help="log(s) to identify from, fitted together")
    parser.add_argument(
        "--initial",
        metavar="a1=V,a2=V,m_f=V",
        help="start values (default: the paper's direct measurement 0.0291, 0.0255, 0.66 lb.in "
        "units), in the --torque-unit system",
    )
    parser.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAME=V",
        help="hold a parameter instead of estimating it, e.g. m_f=0 (no friction); repeatable",
    )
    parser.add_argument(
        "--friction",
        choices=FRICTION_MODELS,
        default="coulomb",
        help="coulomb: one m_f, the paper's eq. (3); directional: m_f*(1 - sign(speed)*asym)",
    )
    parser.add_argument(
        "--validate",
        action="extend",
        nargs="+",
        default=[],
        metavar="OTHER.csv",
        help="logs to validate the fitted model on (EI)",
    )
    parser.add_argument(
        "--plot", metavar="FIG.png", help="model output against measured output (png, pdf, svg)"
    )
    parser.add_argument(
        "--output-file", metavar="FIT.csv", help="the first log with the model's output beside it"
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="reconstructed",
        help="reconstructed (default): drive the model with the torque over each log interval rebuilt "
        "from the logged sample and the servo's law (unbiased on a log that takes one servo sample in n; "
        "needs the commanded angle); output-error: the logged torque held between samples (the paper's)",
    )
    parser.add_argument(
        "--logged-torque",
        choices=LOGGED_TORQUES,
        default="sample",
        help="what the logger takes of the servo's torque: its value at the log instant (default; a "
        "controller's data record, the paper's 250 Hz log) or the mean over the log interval",
    )
    parser.add_argument(
        "--replicas",
        type=int,
        default=None,
        metavar="N",
        help="closed-loop replicas of the bootstrap that measures the estimator's bias at the fit and "
        "removes it (reconstructed method; default: 10 where the torque is rebuilt from one servo sample "
        "in n, else 0; 0: no correction); each costs about one more fit",
    )
    parser.add_argument(
        "--servo",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="the servo chain that made the torque, ServoChain's parameters in SI (default: the log's "
        "header, '# servo.kp = 320' lines, else the paper's galil kp=320, kd=0.96, ki=1.5, "
        "sample_time=0.001, 16-bit DAC 0.0003 V, 10/7 A/V, 16.8/16 lb.in/A); a Galil KD register value "
        "KD_reg is kd=KD_reg*sample_time; repeatable",
    )
    parser.add_argument(
        "--command-column",
        default="command",
        help="name of the commanded motor angle column, same unit as the angle (default: command)",
    )
    parser.add_argument(
        "--scenario-out",
        metavar="TRACK.toml",
        help="write the identified track as a scenario that run, sweep, optimize, tune and reproduce "
        "take: the plant (a1, a2, the friction model), the servo (--servo, else the log's header, else "
        "the paper's), the standard errors and where they come from (docs/your-track.md)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-jackknife", action="store_true", help="skip the leave-one-move-out refits")
    parser.add_argument("--time-column", default="time", help="name of the time column [s] (default: time)")
    parser.add_argument(
        "--torque-column", default="torque", help="name of the motor torque column (default: torque)"
    )
    parser.add_argument(
        "--theta-column", default="theta", help="name of the motor angle column (default: theta)"
    )
    parser.add_argument(
        "--torque-unit",
        choices=("N.m", "lb.in"),
        default="N.m",
        help="unit of the torque column, and of --initial/--fix (lb.in: lb.in.s^2, lb.in.s/rad)",
    )
    parser.add_argument(
        "--angle-unit",
        choices=("rad", "count"),
        default="rad",
        help="unit of the angle column: rad, or encoder counts (see --counts-per-rad)",
    )
    parser.add_argument(
        "--counts-per-rad",
        type=float,
        default=ENCODER_RESOLUTION,
        help=f"encoder counts per motor radian (default: {ENCODER_RESOLUTION})",
    )
    parser.set_defaults(handler=lazy(f"{__name__}.command", "command_identify"))
    _add_record(subparsers)


def _add_record(subparsers) -> None:
    """Register ``robotrack record``."""
    parser = subparsers.add_parser(
        "record",
        help="write a synthetic identification log: S-curve moves on the FMUs in closed loop, at 250 Hz",
        description=(
            "Run a sequence of S-curve moves (both directions) through the FMUs in closed loop and log "
            "time, motor torque, motor angle and commanded angle as a motion controller's data logger does: "
            "encoder quantisation, torque noise, friction varying with direction and place (paper, Figure 4)."
        ),
    )
    parser.add_argument("--out", default=str(DEFAULT_LOG), help=f"the log, CSV (default: {DEFAULT_LOG})")
    parser.add_argument(
        "--move",
        action="append",
        metavar="DISTANCE:MAX_VELOCITY[:DWELL]",
        help="a move in m, m/s, s (dwell 0.5 s); repeatable; write a backward one as --move=-0.3:0.5; "
        "default: eight moves of 4 to 17.5 in at 2.9 (the paper's 5000 count/s) to 30 in/s, both directions",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="plant.PARAM=VALUE",
        help="a TrackPlant or ServoChain parameter (SI), e.g. plant.damping=1e-3; repeatable",
    )
    parser.add_argument(
        "--log-rate", type=float, default=250.0, help="logger rate [Hz] (default: 250, the paper's)"
    )
    parser.add_argument(
        "--torque-noise",
        type=float,
        default=0.03,
        help="torque noise, a fraction of the RMS torque (default: 0.03)",
    )
    parser.add_argument(
        "--torque-gain",
        type=float,
        default=1.0,
        help="logged torque / true torque, a calibration error (default: 1)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the torque noise and of where within an encoder count the track starts (default: 0)",
    )
    parser.add_argument(
        "--average-torque",
        action="store_true",
        help="log the torque averaged over each log interval (default: the torque at the log instant)",
    )
    parser.add_argument(
        "--torque-unit", choices=("N.m", "lb.in"), default="N.m", help="unit of the torque column"
    )
    parser.set_defaults(handler=lazy(f"{__name__}.record", "command_record"))
