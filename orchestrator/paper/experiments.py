"""The paper's experiments, run on this project's FMUs: what ``robotrack reproduce`` measures.

Parameter determination (the breakaway and constant-speed tests, :mod:`.analysis`), the
experiments of Table III (ORG, KD doubled, the acceleration smoother) over five motions of
several lengths and both directions on the rigid plant, the rigid plant with the Figure 4
friction and the compliant plant, and the optimal shaper of the paper's open question (the
studies tool's :func:`orchestrator.sweep.optimize.optimize`). :func:`reproduce` gathers it all
in a :class:`Reproduction`, which the report's sections (:mod:`.sections_model`,
:mod:`.sections_experiments`, :mod:`.sections_optimizer`) and figures (:mod:`.figures`) read.
"""

from __future__ import annotations

import math
import tempfile
import time as clock
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fmus.trajectory_generator import scurve_durations

from ..builder.build import default_build_dir
from ..engine.master import Result
from ..engine.simulators import native_fmus, run_kept
from ..errors import SweepError
from ..measure.loop import (
    ORIGINAL,
    Chain,
    Gains,
    chain_from_system,
    system_parameters,
)
from ..measure.metrics import (
    DEFAULT_SETTLING_BAND,
    MoveMetrics,
    measured_position,
    residual_vibration,
    result_command_completion,
    settling_time,
)
from ..measure.metrics import move_metrics as _move_metrics
from ..sweep import shaping
from ..sweep.optimize import optimize
from ..system.cycles import Cycle
from ..system.description import BUILTIN_MODELS, Component, Experiment, System, default_system
from ..system.moves import Move
from ..system.track import (
    FIGURE_4_FRICTION,
    INCH,
    LB_IN,
    PAPER,
    TABLE_III,
)
from . import OPTIMIZER_SEARCHES
from .analysis import (
    breakaway_test,
    constant_speed_test,
)
from .cycle_experiments import CYCLE_CASES, WAFER_CYCLE, quick_cycle, run_cycles

MM = 1e3
COUNT = PAPER.travel_per_count * 1e-3 * INCH  # m, the paper's track travel per encoder count

#: paper, Table III: (track 1, track 2) maximum vibration amplitude [mm] and improvement [%]
PAPER_TABLE_III = TABLE_III
PAPER_MOTION_TIME_INCREASE = PAPER.motion_time_increase  # %
PAPER_THROUGHPUT_LOSS = PAPER.throughput_loss  # %
PAPER_THROUGHPUT_SECONDS = PAPER.throughput_seconds  # s/h
PAPER_WAFERS_PER_HOUR = PAPER.wafers_per_hour
PAPER_REPEATABILITY = PAPER.repeatability  # %
PAPER_PID_IMPROVEMENT = PAPER.pid_improvement  # %
PAPER_SMOOTHER_IMPROVEMENT = PAPER.smoother_improvement  # %

#: the verdict rule of the claims list, stated in the report
IMPROVEMENT_TOLERANCE = 10.0  # percentage points
DAMPING_TOLERANCE = 0.03
MOTION_TIME_TOLERANCE = 1.0  # percentage point


@dataclass(frozen=True)
class Case:
    """A row of Table III: the derivative gain and the smoother's time constant."""

    label: str
    kd: float  # s
    smoother: float  # s, 0 = off


CASES = (Case("ORG", 0.96, 0.0), Case("New PID", 1.92, 0.0), Case("AC smoother", 0.96, 0.05))


#: five motions on the 17.5 in track: end to end both ways (the paper's identification move),
#: and three shorter ones, two of which do not reach the velocity limit
FIVE_MOTIONS = (
    Move(17.5 * INCH, start=0.0),
    Move(-17.5 * INCH, start=17.5 * INCH),
    Move(12.0 * INCH, start=2.5 * INCH),
    Move(-8.0 * INCH, start=15.0 * INCH),
    Move(6.0 * INCH, start=4.0 * INCH),
)


def friction_profile() -> dict[str, float]:
    """TrackPlant's friction parameters of the virtual track that the breakaway test measures.

    The static and Coulomb friction are the paper's average of 0.56 lb.in forward and 0.76
    backward, 0.66 lb.in; the direction and location dependence is
    :data:`orchestrator.system.track.FIGURE_4_FRICTION` (asymmetry ``(b - f)/(b + f)`` = 0.15, a
    ripple of 0.12 for the paper's 0.855 lb.in backward peak, an assumed period of 5 in), the
    same as the identification log's (:mod:`orchestrator.record`).
    """
    average = (PAPER.friction_forward + PAPER.friction_backward) / 2 * LB_IN
    return {"static_friction": average, "coulomb_friction": average, **FIGURE_4_FRICTION}


@dataclass(frozen=True)
class Configuration:
    """What ``robotrack reproduce`` runs. :data:`FULL` is the command's, :data:`QUICK` the tests'."""

    motions: tuple[Move, ...] = FIVE_MOTIONS
    cases: tuple[Case, ...] = CASES
    track_length: float = 17.5 * INCH  # m
    breakaway_spacing: float = 1.0 * INCH  # m, "one point per inch"
    ramp_rate: float = 0.1  # N.m/s
    constant_speed: float = PAPER.test_speed  # counts/s
    constant_speed_acceleration: float = PAPER.test_acceleration_end  # counts
    constant_speed_window: tuple = PAPER.test_window  # counts
    repeat_target: float = 12.0 * INCH  # m
    repeat_distances: tuple = tuple(d * INCH for d in (3, 4, 5, 6, 7, 8, 9, 10, 11))  # m, same direction
    window: float = 1.0  # s, residual vibration window
    record_after: float = 2.5  # s recorded after the expected completion (settling)
    settling_band: float = DEFAULT_SETTLING_BAND  # m
    tolerances: tuple = (1, 2, 5, 10, 30, 100, 300, 1000)  # counts, completion tolerance sweep
    wafers_per_hour: float = PAPER_WAFERS_PER_HOUR
    moves_per_wafer: int = 1
    compliant: bool = True  # the compliant belt/arm plant, when it is built in
    locus_points: int = 400
    #: the optimizer of section 5 (robotrack optimize) on the first motion: its search "quick"
    #: (``--quick``) or "full", or "off"; the rest as its options (None: the optimizer's default)
    optimizer: str = "quick"
    optimizer_refinements: int | None = None  # rounds after the grid (default 1 quick, 2 full)
    #: a1, a2, friction +-20 %: 9 plants; None: the optimizer's default (a scenario's identified one)
    optimizer_uncertainty: float | None = shaping.DEFAULT_UNCERTAINTY
    optimizer_tolerances: tuple = shaping.DEFAULT_EXTRA_TOLERANCES  # extra completion tolerances, counts
    optimizer_workers: int | None = None  # None: a local Dask cluster, one process per CPU; 0: no Dask
    #: the throughput's wafer-handling cycle (.cycle_experiments), run in position; None: not run
    cycle: Cycle | None = WAFER_CYCLE
    #: your own track (:mod:`.own_track`: ``robotrack reproduce --scenario``): its plant and servo
    #: replace the paper's; None: the paper's track
    track: object | None = None

    @property
    def breakaway_positions(self) -> tuple[float, ...]:
        count = int(math.floor(self.track_length / self.breakaway_spacing + 1e-9)) + 1
        return tuple(i * self.breakaway_spacing for i in range(count))


FULL = Configuration()
QUICK = Configuration(
    # the first motion and the window are FULL's (the paper's 17.5 in move, 1 s): section 5's
    # optimizer runs on that move, and its tau = 0.05 s figures are Table III's first move's
    motions=(FIVE_MOTIONS[0], Move(-3.0 * INCH, start=6.0 * INCH)),
    breakaway_spacing=8.0 * INCH,
    track_length=16.0 * INCH,
    repeat_target=8.0 * INCH,
    repeat_distances=(2.0 * INCH, 3.0 * INCH, 4.0 * INCH),
    record_after=0.5,
    tolerances=(1, 10, 100),
    locus_points=60,
    # a tiny real run of the optimizer: its quick grid (17 candidates), no refinement, the nominal
    # plant only, the one-count completion only, in this process
    optimizer_refinements=0,
    optimizer_uncertainty=0.0,
    optimizer_tolerances=(),
    optimizer_workers=0,
    cycle=quick_cycle(),
)


# --- the experiments -----------------------------------------------------------------------------

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Plant:
    """A plant variant of the experiments: its component and the column it is measured on."""

    key: str
    label: str
    component: Component
    measured: str  # "encoder" or a plant output column (the end-effector)


def plants(config: Configuration) -> tuple[Plant, ...]:
    """The rigid plant (paper's model), the rigid plant with the friction profile, the compliant plant;
    on your own track (``config.track``) its identified plant alone."""
    if config.track is not None:
        label = f"your track ({config.track.name}), encoder"
        return (Plant("rigid", label, config.track.plant, "encoder"),)
    variants = [
        Plant("rigid", "rigid (paper's model), encoder", Component("plant", "TrackPlant", {}), "encoder"),
        Plant(
            "friction",
            "rigid, friction by direction and location, encoder",
            Component("plant", "TrackPlant", friction_profile()),
            "encoder",
        ),
    ]
    if config.compliant and "CompliantTrackPlant" in BUILTIN_MODELS:
        variants.append(
            Plant(
                "compliant",
                "compliant belt/arm, end-effector",
                Component("plant", "CompliantTrackPlant", {}),
                "plant.end_effector_position",
            )
        )
    return tuple(variants)


@dataclass(frozen=True)
class MoveRun:
    """One co-simulated move and what the paper measures on it (SI: m, s)."""

    plant: str
    case: str
    motion: Move
    metrics: MoveMetrics  # on the encoder (the servo's measured position)
    vibration: float | None  # residual vibration on the plant's measured column
    settling: float | None  # settling time on the measured column, None = never
    peak_following_error: float  # m, max |command - encoder|
    at_completion: float | None  # measured column - target at motion completion
    after_window: float | None  # measured column - target one window after completion


def measure_move(
    result: Result,
    plant: str,
    case: str,
    motion: Move,
    measured: str = "encoder",
    window: float = 1.0,
    settling_band: float = DEFAULT_SETTLING_BAND,
) -> MoveRun:
    """The paper's metrics of one move from a co-simulation result.

    ``measured`` is ``"encoder"`` (the servo's :func:`~orchestrator.measure.metrics.measured_position`) or a
    column of ``result`` (e.g. ``plant.end_effector_position``). A move whose command never
    completes has no residual vibration, settling time or final positions (None); a measured
    position that never stays in the band has no settling time (None).
    """
    move = result.parameters["trajectory"]
    encoder = measured_position(result)
    target = move["start_position"] + move["distance"]
    metrics = _move_metrics(
        result.time, result["trajectory.done"], encoder, target, move["move_start"], window, settling_band
    )
    signal = encoder if measured == "encoder" else result[measured]
    vibration = settle = at_completion = after = None
    if metrics.completion_time is not None:
        vibration = residual_vibration(result.time, signal, metrics.completion_time, window)
        settle = settling_time(result.time, signal, target, metrics.completion_time, settling_band)
        at_completion = _value_at(result.time, signal, metrics.completion_time) - target
        later = _value_at(result.time, signal, metrics.completion_time + window)
        after = None if later is None else later - target
    travel = result.parameters["servo"]["travel_per_count"]
    error = np.abs(result["servo.error_counts"][1:]) * travel  # row 0: before the first sample
    return MoveRun(
        plant,
        case,
        motion,
        metrics,
        vibration,
        settle,
        float(np.max(error, initial=0.0)),
        at_completion,
        after,
    )


def _value_at(time: np.ndarray, signal: np.ndarray, instant: float) -> float | None:
    index = int(np.searchsorted(time, instant - 1e-9 * max(1.0, abs(instant))))
    return None if index >= len(time) else float(signal[index])


def base_system(config: Configuration) -> System:
    """The default system, with your own track's plant and servo (``config.track``) if given."""
    system = default_system()
    if config.track is None:
        return system
    servo = {f"servo.{name}": value for name, value in config.track.servo.items()}
    return system.with_component(config.track.plant).with_parameters(servo)


def base_gains(config: Configuration) -> Gains:
    """The gains of ORG: the paper's, or your own track's servo (``config.track``)."""
    if config.track is None:
        return ORIGINAL
    servo = config.track.servo
    values = {name: float(servo.get(name, getattr(ORIGINAL, name))) for name in ("kp", "kd", "ki")}
    return Gains(**values, convention=str(servo.get("gain_convention", ORIGINAL.convention)))


def move_system(
    plant: Plant, case: Case, motion: Move, lead: float, servo: Mapping[str, object] | None = None
) -> System:
    """The default system on one motion, case and plant (the plant starts where the move starts);
    ``servo``: the servo's parameters (your own track's), KD the case's."""
    system = default_system(
        start_position=motion.start, distance=motion.distance, smoother_time_constant=case.smoother
    ).with_parameters({**{f"servo.{k}": v for k, v in (servo or {}).items()}, "servo.kd": case.kd})
    parameters = {**plant.component.parameters, "theta_start": motion.start / lead}
    return system.with_component(replace(plant.component, parameters=parameters))


def move_stop_time(motion: Move, case: Case, config: Configuration, sample_time: float = 1e-3) -> float:
    """Stop time: the S-curve, ten smoother time constants, and ``record_after`` (whole samples)."""
    move = default_system().component("trajectory").parameters
    tj, ta, tv = scurve_durations(
        motion.distance, move["max_velocity"], move["max_acceleration"], move["max_jerk"]
    )
    stop = 4 * tj + 2 * ta + tv + 10 * case.smoother + max(config.record_after, config.window) + 0.05
    return math.ceil(stop / sample_time) * sample_time


@dataclass(frozen=True)
class Repeatability:
    """Range and 3-sigma of the final positions [m] over repeated moves to one target."""

    plant: str
    case: str
    instant: str  # "at completion" or "after the window"
    values: tuple[float, ...]

    @property
    def range(self) -> float:
        return float(np.ptp(self.values))

    @property
    def three_sigma(self) -> float:
        return 3.0 * float(np.std(self.values, ddof=1)) if len(self.values) > 1 else 0.0


def repeatability(runs: Sequence[MoveRun], instant: str) -> Repeatability | None:
    """:class:`Repeatability` of moves of one plant and case; None if a move never completed."""
    values = [r.at_completion if instant == "at completion" else r.after_window for r in runs]
    if not runs or any(v is None for v in values):
        return None
    return Repeatability(runs[0].plant, runs[0].case, instant, tuple(values))


def throughput_loss(
    added_time: float, wafers_per_hour: float, moves_per_wafer: int = 1
) -> tuple[float, float]:
    """Throughput loss of ``added_time`` [s] per move: (seconds per hour, percent of the hour)."""
    seconds = wafers_per_hour * moves_per_wafer * added_time
    return seconds, 100.0 * seconds / 3600.0


def smoother_tail(peak_acceleration: float, tau: float, tolerance: float, max_jerk: float) -> float:
    """The smoother's added motion time to a completion tolerance, from its exponential tail [s].

    The first-order filter lags a deceleration ``a`` that lasts much longer than ``tau`` by
    ``a tau^2`` at the S-curve's end (``int_0^oo e^(-u/tau)/tau * a u^2/2 du``), and that lag
    decays as ``e^(-t/tau)``: it is within ``tolerance`` after ``tau ln(a tau^2 / tolerance)``.
    The un-smoothed S-curve is within the tolerance ``(6 tolerance / j)^(1/3)`` before its end
    (the last jerk segment). Valid for ``a tau^2 > tolerance``.
    """
    lag = peak_acceleration * tau**2
    if lag <= tolerance:
        raise ValueError(f"lag a*tau^2 = {lag!r} m is within the tolerance {tolerance!r} m: no tail")
    return tau * math.log(lag / tolerance) + (6.0 * tolerance / max_jerk) ** (1.0 / 3.0)


@dataclass
class Reproduction:
    """Everything the report shows, computed (SI inside; the report converts)."""

    config: Configuration
    chain: Chain
    plant_parameters: dict
    breakaway: list = field(default_factory=list)
    constant_speed: list = field(default_factory=list)
    runs: list = field(default_factory=list)  # MoveRun
    repeat_runs: list = field(default_factory=list)  # MoveRun
    figure_results: dict = field(default_factory=dict)  # (plant, case) -> Result of motion 0
    compliant_parameters: dict = field(default_factory=dict)  # the compliant plant's, if it runs
    commands: dict = field(default_factory=dict)  # smoother tau -> (time, position) of motion 0
    study: shaping.Study | None = None  # the optimizer's, on motion 0 (None: not run)
    optimizer_error: str = ""  # why the optimizer gave no study, if it ran and failed
    shaped_commands: dict = field(default_factory=dict)  # shaper -> (Summary, command Result), motion 0
    cycle_runs: list = field(default_factory=list)  # cycle_experiments.CycleRun, per case
    started: float = 0.0
    elapsed: float = 0.0

    def select(self, plant: str, case: str, runs: list | None = None) -> list[MoveRun]:
        return [r for r in (self.runs if runs is None else runs) if r.plant == plant and r.case == case]


def compliant_modes(plant: dict) -> dict[str, tuple[float, float]]:
    """The compliant plant's design modes from its parameters: name -> (frequency [Hz], damping ratio).

    The arm on a held platform, ``sqrt(k_a/m_a)``; the whole translating mass on the belt with the
    motor held, ``sqrt(k_b/(m_p + m_a))`` (the way ``fmus/compliant_track_plant.py`` sets them).
    """
    arm_mass, moving = plant["arm_mass"], plant["platform_mass"] + plant["arm_mass"]
    modes = {}
    for name, k, c, m in (
        ("arm", plant["arm_stiffness"], plant["arm_damping"], arm_mass),
        ("belt", plant["belt_stiffness"], plant["belt_damping"], moving),
    ):
        modes[name] = (math.sqrt(k / m) / (2 * math.pi), c / (2 * math.sqrt(k * m)))
    return modes


#: shapers whose best candidate's command section 5 draws (the raw S-curve and tau = 0.05 s are
#: section 3's commands)
SHAPED_COMMANDS = ("smoother", "zv", "zvd")
#: candidates a refinement round adds, for the progress bar's estimate: one seed per shaper
#: (the completion tolerances agreeing), 2 smoother + 8 ZV + 8 ZVD neighbours
_REFINED_PER_ROUND = 18


def optimizer_runs(config: Configuration) -> int:
    """The optimizer's co-simulations: exact for its grid, an estimate for each refinement round."""
    if config.optimizer == "off":
        return 0
    quick = config.optimizer == "quick"
    grid = len(shaping.candidate_grid(shaping.ClosedLoopMode(1.0, 0.1, True, ()), quick))
    rounds = (1 if quick else 2) if config.optimizer_refinements is None else config.optimizer_refinements
    # the variants: 9 for any box with three widths (a scenario's identified one included)
    uncertainty = (
        shaping.DEFAULT_UNCERTAINTY if config.optimizer_uncertainty is None else config.optimizer_uncertainty
    )
    return (grid + _REFINED_PER_ROUND * rounds) * len(shaping.plant_variants(uncertainty))


def simulation_count(config: Configuration) -> int:
    """The number of co-simulations :func:`reproduce` runs (for the progress bar).

    Exact, except for the optimizer's refinement rounds (:func:`optimizer_runs`), whose
    candidates depend on what the grid finds: with ``optimizer_refinements = 0`` (as in
    :data:`QUICK`) the count is exact.
    """
    n_plants = len(plants(config))
    repeat_plants = len([p for p in plants(config) if p.key != "friction"])
    return (
        2 * len(config.breakaway_positions)
        + 2
        + n_plants * len(config.cases) * len(config.motions)
        + repeat_plants * len(config.cases) * len(config.repeat_distances)
        + 2
        + (0 if config.optimizer == "off" else optimizer_runs(config) + len(SHAPED_COMMANDS))
        + (0 if config.cycle is None else len(CYCLE_CASES) + (config.optimizer != "off"))
    )


def reproduce(
    config: Configuration = FULL,
    build_dir: Path | None = None,
    progress: Progress | None = None,
    native: bool = False,
) -> Reproduction:
    """Run every experiment of the report and return the data (nothing is written); ``native``
    runs every co-simulation on the built-in models' native C twins (the same numbers).

    Parameters
    ----------
    config
        What to run (:data:`FULL` for the command, :data:`QUICK` for a short check).
    build_dir
        Where the FMUs are (built if needed); default ``$ROBOTRACK_BUILD_DIR``, else the user
        cache (``~/.cache/robotrack/fmus``).
    progress
        Called with a label after each co-simulation.
    native
        Run the built-in models' native C twins.
    """
    with native_fmus(native):
        return _reproduce(config, build_dir, progress)


def _reproduce(config: Configuration, build_dir: Path | None, progress: Progress | None) -> Reproduction:
    started = clock.perf_counter()
    build_dir = default_build_dir() if build_dir is None else build_dir
    tick = progress or (lambda label: None)
    chain, _ = chain_from_system(base_system(config), build_dir)
    parameters = system_parameters(base_system(config), build_dir)
    data = Reproduction(config, chain, parameters, started=clock.time())
    lead = parameters["plant"]["lead"]

    compliant = [p for p in plants(config) if p.key == "compliant"]
    if compliant:
        with_compliant = default_system().with_component(compliant[0].component)
        data.compliant_parameters = system_parameters(with_compliant, build_dir)["plant"]
    # the parameter tests on the paper's virtual track, or on your own identified one
    profile = (
        Component("plant", "TrackPlant", friction_profile()) if config.track is None else config.track.plant
    )
    data.breakaway = breakaway_test(config.breakaway_positions, profile, config.ramp_rate, build_dir, tick)
    starts = {1: 0.5 * INCH, -1: config.track_length - 0.5 * INCH}
    data.constant_speed = constant_speed_test(
        starts,
        profile,
        config.constant_speed,
        config.constant_speed_acceleration,
        config.constant_speed_window,
        build_dir,
        tick,
    )

    for plant in plants(config):
        for index, motion in enumerate(config.motions):
            for case in config.cases:
                result = _simulate_move(plant, case, motion, lead, config, build_dir)
                data.runs.append(
                    measure_move(
                        result,
                        plant.key,
                        case.label,
                        motion,
                        plant.measured,
                        config.window,
                        config.settling_band,
                    )
                )
                if index == 0:
                    data.figure_results[plant.key, case.label] = result
                tick(f"{plant.key}: {case.label}, {motion.label}")

    for plant in plants(config):
        if plant.key == "friction":
            continue
        for case in config.cases:
            for distance in config.repeat_distances:
                motion = Move(distance, start=config.repeat_target - distance)
                result = _simulate_move(plant, case, motion, lead, config, build_dir)
                measured = "plant.position" if plant.measured == "encoder" else plant.measured
                data.repeat_runs.append(
                    measure_move(
                        result, plant.key, case.label, motion, measured, config.window, config.settling_band
                    )
                )
                tick(f"repeatability {plant.key}: {case.label}, {motion.label}")

    smoothed = max(c.smoother for c in config.cases)
    for tau in (0.0, smoothed):
        data.commands[tau] = _command(config.motions[0], tau, config, build_dir)
        tick(f"command of {config.motions[0].label}, tau {tau:g} s")

    if config.optimizer != "off":
        run_optimizer(data, build_dir, tick)
    run_cycles(data, build_dir, tick)
    data.elapsed = clock.perf_counter() - started
    return data


def run_optimizer(data: Reproduction, build_dir: Path, tick: Progress) -> None:
    """Section 5's work: :func:`orchestrator.sweep.optimize.optimize` on the first motion, then
    the command of each shaper's best candidate (sets ``data.study`` and ``data.shaped_commands``).

    The optimizer's table goes to a temporary folder, so that every number is computed now; the
    progress ticks once per co-simulation it runs.
    """
    config = data.config
    if config.optimizer not in OPTIMIZER_SEARCHES:
        raise ValueError(f"optimizer = {config.optimizer!r}; allowed: {', '.join(OPTIMIZER_SEARCHES)}")
    motion = config.motions[0]
    runs = [0]

    def progress(row):
        runs[0] += 1
        tick(f"optimizer: {runs[0]} co-simulations")

    with tempfile.TemporaryDirectory(prefix="robotrack-reproduce-") as folder:
        try:
            data.study = optimize(
                Path(folder) / "optimize.csv",
                scenario=None if config.track is None else config.track.path,
                parameters=_move_parameters(motion, data.plant_parameters["plant"]["lead"]),
                uncertainty=config.optimizer_uncertainty,
                tolerances=config.optimizer_tolerances,
                quick=config.optimizer == "quick",
                refinements=config.optimizer_refinements,
                workers=config.optimizer_workers,
                build_dir=build_dir,
                progress=progress,
            )
        except SweepError as error:
            data.optimizer_error = str(error)
    for shaper in SHAPED_COMMANDS:
        best = None if data.study is None else best_of_shaper(data.study, shaper)
        if best is not None:
            data.shaped_commands[shaper] = (best, _command(motion, 0.0, config, build_dir, best.candidate))
        tick(f"command of {motion.label}, {best.candidate.label() if best else f'no {shaper} candidate'}")


def _move_parameters(motion: Move, lead: float) -> dict:
    """The parameters that put the default system on ``motion`` (none if it is its own move)."""
    move = default_system().component("trajectory").parameters
    if motion.start == move.get("start_position", 0.0) and motion.distance == move["distance"]:
        return {}
    return {
        "trajectory.start_position": motion.start,
        "trajectory.distance": motion.distance,
        "plant.theta_start": motion.start / lead,
    }


def best_of_shaper(study: shaping.Study, shaper: str, suffix: str = "") -> shaping.Summary | None:
    """A shaper's best candidate within the study's bound, else its least worst-case vibration."""
    summaries = study.summaries[suffix]
    best = shaping.choose(summaries, study.objective, study.bound, shaper, study.rank_by)
    if best is None:
        best = shaping.choose(summaries, "vibration", math.inf, shaper, study.rank_by)
    return best


def _simulate_move(plant, case, motion, lead, config, build_dir) -> Result:
    system = move_system(plant, case, motion, lead, None if config.track is None else config.track.servo)
    return run_kept(system, Experiment(stop_time=move_stop_time(motion, case, config)), build_dir=build_dir)


def _command(
    motion: Move, tau: float, config: Configuration, build_dir, candidate: shaping.Candidate | None = None
) -> Result:
    """The trajectory generator alone on ``motion`` (completion tolerance 0: the raw record), with
    the smoother at ``tau`` or, if given, the shaper of an optimizer's ``candidate``."""
    move = dict(default_system().component("trajectory").parameters)
    move.update(
        start_position=motion.start,
        distance=motion.distance,
        smoother_time_constant=tau,
        completion_tolerance=0.0,
    )
    stop = move_stop_time(motion, Case("", 0.0, tau), config)
    if candidate is not None:
        move.update(candidate.values())
        delay = shaping.shaper_delay(candidate.shaper, candidate.shaper_frequency, candidate.shaper_damping)
        stop = move_stop_time(motion, Case("", 0.0, candidate.smoother_time_constant), config) + delay
        stop = math.ceil(stop / 1e-3 - 1e-9) * 1e-3
    system = System((Component("trajectory", "TrajectoryGenerator", move),), ())
    return run_kept(system, Experiment(stop_time=stop), build_dir=build_dir)


def command_completion(command: Result, tolerance: float) -> float | None:
    """Move time of a recorded command for a completion tolerance [m] (SPEC section 4), from
    the move start: :func:`orchestrator.measure.metrics.result_command_completion`."""
    completion = result_command_completion(command, tolerance)
    return None if completion is None else completion - command.parameters["trajectory"]["move_start"]
