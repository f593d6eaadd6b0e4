"""The paper, end to end, as one command: ``robotrack reproduce [--out DIR]``.

It runs what Tao et al. did, on this project's FMUs, and writes ``DIR/report.md`` and
``DIR/report.html`` (the same blocks rendered twice) with the figures in ``DIR/figures/``:

1. parameter determination: ``a1`` from Table I with eq. (4); the breakaway test along the
   track in both directions and the constant-speed test, as simulated experiments
   (:mod:`orchestrator.analysis`);
2. root cause: the loop ``C(s) K G(s)``, its closed-loop poles, natural frequencies and damping
   ratios, continuous and sampled (ZOH), original and retuned gains, both gain conventions; the
   root locus over KP and KD; the tuning limits the paper names;
3. the experiments of Table III (ORG, KD doubled, the acceleration smoother), each over five
   motions of several lengths and both directions, on the rigid plant (encoder, as the servo
   sees it), on the rigid plant with the breakaway test's friction profile, and on the compliant
   belt/arm plant (end-effector, as the paper's laser saw it): residual vibration, commanded
   motion time and its increase, settling time, throughput at 120 wafers/h; the repeatability of
   the final position;
4. the paper's figures that have a model counterpart: root locus (Fig. 8), the constant-speed
   torque (Fig. 5), the breakaway friction along the track (Fig. 4), the acceleration before and
   after smoothing (Fig. 10), and the residual vibrations overlaid;
5. the paper's open question, a systematic design of the smoother (issue 7): the optimizer of
   ``robotrack optimize`` (:func:`orchestrator.sweep.optimize`, by default its ``--quick``
   search) on the first motion, and its optimum against the paper's tau = 0.05 s on the paper's
   own metrics (residual vibration on the encoder, nominal and worst case over the plant
   variants; commanded motion time and its increase; throughput loss), with the ZV/ZVD shaped
   and the smoothed commands side by side.

Every model number in the report is computed while the report is made; the paper's numbers
come from :data:`orchestrator.analysis.PAPER` and :data:`PAPER_TABLE_III`. Files are written
atomically (a temporary sibling renamed into place); ``report.html`` is written last.
"""

from __future__ import annotations

import contextlib
import functools
import html
import math
import os
import re
import sys
import tempfile
import threading
import time as clock
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from fmus.trajectory_generator import scurve_durations, scurve_state

from . import __version__, shaping, sweep
from . import analysis as an
from .build import default_build_dir
from .master import Result, simulate
from .metrics import (
    DEFAULT_SETTLING_BAND,
    DEFAULT_WINDOW,
    MoveMetrics,
    residual_vibration,
    settling_time,
)
from .metrics import move_metrics as _move_metrics
from .results import save_figure, write_text
from .system import BUILTIN_MODELS, Component, Experiment, System, default_system

INCH = an.INCH
MM = 1e3
LB_IN = an.LB_IN
PAPER = an.PAPER
COUNT = PAPER.travel_per_count * 1e-3 * INCH  # m, the paper's track travel per encoder count

#: paper, Table III: (track 1, track 2) maximum vibration amplitude [mm] and improvement [%]
PAPER_TABLE_III = {
    "ORG": ((1.35, 0.79), (0.0, 0.0)),
    "New PID": ((1.02, 0.62), (24.4, 21.5)),
    "AC smoother": ((0.71, 0.44), (47.4, 44.3)),
}
PAPER_MOTION_TIME_INCREASE = 3.45  # %, "a 3.45 percent increment in the commanded motion completion time"
PAPER_THROUGHPUT_LOSS = 0.19  # %, "a throughput loss of about 0.19 percent"
PAPER_THROUGHPUT_SECONDS = 7.1  # s/h, "or 7.1 s/h, assuming the tool throughput is 120 wafers/h"
PAPER_WAFERS_PER_HOUR = 120.0
PAPER_REPEATABILITY = (24.0, 53.0)  # %, "24-53 percent improvements in range and 3-sigma value"
PAPER_PID_IMPROVEMENT = 23.0  # %, "approximately 23 percent improvement"
PAPER_SMOOTHER_IMPROVEMENT = 45.0  # %, "about 45 percent improvement"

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


@dataclass(frozen=True)
class Motion:
    """A point-to-point move: start position and signed distance [m]."""

    start: float
    distance: float

    @property
    def label(self) -> str:
        end = self.start + self.distance
        return f"{self.start / INCH:g} -> {end / INCH:g} in ({self.distance / INCH:+g} in)"


#: five motions on the 17.5 in track: end to end both ways (the paper's identification move),
#: and three shorter ones, two of which do not reach the velocity limit
FIVE_MOTIONS = (
    Motion(0.0, 17.5 * INCH),
    Motion(17.5 * INCH, -17.5 * INCH),
    Motion(2.5 * INCH, 12.0 * INCH),
    Motion(15.0 * INCH, -8.0 * INCH),
    Motion(4.0 * INCH, 6.0 * INCH),
)


def friction_profile() -> dict[str, float]:
    """TrackPlant's friction parameters of the virtual track that the breakaway test measures.

    The static and Coulomb friction are the paper's average of 0.56 lb.in forward and 0.76
    backward, 0.66 lb.in; the direction and location dependence is
    :data:`orchestrator.analysis.FIGURE_4_FRICTION` (asymmetry ``(b - f)/(b + f)`` = 0.15, a
    ripple of 0.12 for the paper's 0.855 lb.in backward peak, an assumed period of 5 in), the
    same as the identification log's (:mod:`orchestrator.record`).
    """
    average = (PAPER.friction_forward + PAPER.friction_backward) / 2 * LB_IN
    return {"static_friction": average, "coulomb_friction": average, **an.FIGURE_4_FRICTION}


@dataclass(frozen=True)
class Configuration:
    """What ``robotrack reproduce`` runs. :data:`FULL` is the command's, :data:`QUICK` the tests'."""

    motions: tuple[Motion, ...] = FIVE_MOTIONS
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
    optimizer_uncertainty: float = shaping.DEFAULT_UNCERTAINTY  # a1, a2, friction +-20 %: 9 plants
    optimizer_tolerances: tuple = shaping.DEFAULT_EXTRA_TOLERANCES  # extra completion tolerances, counts
    optimizer_workers: int | None = None  # None: a local Dask cluster, one process per CPU; 0: no Dask

    @property
    def breakaway_positions(self) -> tuple[float, ...]:
        count = int(math.floor(self.track_length / self.breakaway_spacing + 1e-9)) + 1
        return tuple(i * self.breakaway_spacing for i in range(count))


FULL = Configuration()
QUICK = Configuration(
    # the first motion and the window are FULL's (the paper's 17.5 in move, 1 s): section 5's
    # optimizer runs on that move, and its tau = 0.05 s figures are Table III's first move's
    motions=(FIVE_MOTIONS[0], Motion(6.0 * INCH, -3.0 * INCH)),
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
)
OPTIMIZER_SEARCHES = ("quick", "full", "off")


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
    """The rigid plant (paper's model), the rigid plant with the friction profile, the compliant plant."""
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
    motion: Motion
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
    motion: Motion,
    measured: str = "encoder",
    window: float = 1.0,
    settling_band: float = DEFAULT_SETTLING_BAND,
) -> MoveRun:
    """The paper's metrics of one move from a co-simulation result.

    ``measured`` is ``"encoder"`` (``servo.encoder_counts`` times the travel per count) or a
    column of ``result`` (e.g. ``plant.end_effector_position``). A move whose command never
    completes has no residual vibration, settling time or final positions (None); a measured
    position that never stays in the band has no settling time (None).
    """
    move = result.parameters["trajectory"]
    travel = result.parameters["servo"]["travel_per_count"]
    encoder = result["servo.encoder_counts"] * travel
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


def move_system(plant: Plant, case: Case, motion: Motion, lead: float) -> System:
    """The default system on one motion, case and plant (the plant starts where the move starts)."""
    system = default_system(
        start_position=motion.start, distance=motion.distance, smoother_time_constant=case.smoother
    ).with_parameters({"servo.kd": case.kd})
    parameters = {**plant.component.parameters, "theta_start": motion.start / lead}
    return system.with_component(replace(plant.component, parameters=parameters))


def move_stop_time(motion: Motion, case: Case, config: Configuration, sample_time: float = 1e-3) -> float:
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
    chain: an.Chain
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
    return (grid + _REFINED_PER_ROUND * rounds) * len(shaping.plant_variants(config.optimizer_uncertainty))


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
    )


def reproduce(
    config: Configuration = FULL, build_dir: Path | None = None, progress: Progress | None = None
) -> Reproduction:
    """Run every experiment of the report and return the data (nothing is written).

    Parameters
    ----------
    config
        What to run (:data:`FULL` for the command, :data:`QUICK` for a short check).
    build_dir
        Where the FMUs are (built if needed); default ``$ROBOTRACK_BUILD_DIR`` or ``build/fmus``.
    progress
        Called with a label after each co-simulation.
    """
    started = clock.perf_counter()
    build_dir = default_build_dir() if build_dir is None else build_dir
    tick = progress or (lambda label: None)
    chain, _ = an.chain_from_system(default_system(), build_dir)
    parameters = an.system_parameters(default_system(), build_dir)
    data = Reproduction(config, chain, parameters, started=clock.time())
    lead = parameters["plant"]["lead"]

    compliant = [p for p in plants(config) if p.key == "compliant"]
    if compliant:
        with_compliant = default_system().with_component(compliant[0].component)
        data.compliant_parameters = an.system_parameters(with_compliant, build_dir)["plant"]
    profile = Component("plant", "TrackPlant", friction_profile())
    data.breakaway = an.breakaway_test(config.breakaway_positions, profile, config.ramp_rate, build_dir, tick)
    starts = {1: 0.5 * INCH, -1: config.track_length - 0.5 * INCH}
    data.constant_speed = an.constant_speed_test(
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
                motion = Motion(config.repeat_target - distance, distance)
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
    data.elapsed = clock.perf_counter() - started
    return data


def run_optimizer(data: Reproduction, build_dir: Path, tick: Progress) -> None:
    """Section 5's work: :func:`orchestrator.sweep.optimize` on the first motion, then the command
    of each shaper's best candidate (sets ``data.study`` and ``data.shaped_commands``).

    The optimizer's table goes to a temporary folder, so that every number is computed now; the
    progress ticks once per row it appends (one flushed line per co-simulation).
    """
    config = data.config
    if config.optimizer not in OPTIMIZER_SEARCHES:
        raise ValueError(f"optimizer = {config.optimizer!r}; allowed: {', '.join(OPTIMIZER_SEARCHES)}")
    motion = config.motions[0]
    with tempfile.TemporaryDirectory(prefix="robotrack-reproduce-") as folder:
        scenario = _move_scenario(motion, data.plant_parameters["plant"]["lead"], Path(folder))
        table = Path(folder) / "optimize.csv"
        with _table_progress(table, tick):
            try:
                data.study = sweep.optimize(
                    table,
                    scenario=scenario,
                    uncertainty=config.optimizer_uncertainty,
                    tolerances=config.optimizer_tolerances,
                    quick=config.optimizer == "quick",
                    refinements=config.optimizer_refinements,
                    workers=config.optimizer_workers,
                    build_dir=build_dir,
                )
            except sweep.SweepError as error:
                data.optimizer_error = str(error)
    for shaper in SHAPED_COMMANDS:
        best = None if data.study is None else best_of_shaper(data.study, shaper)
        if best is not None:
            data.shaped_commands[shaper] = (best, _command(motion, 0.0, config, build_dir, best.candidate))
        tick(f"command of {motion.label}, {best.candidate.label() if best else f'no {shaper} candidate'}")


def _move_scenario(motion: Motion, lead: float, folder: Path) -> Path | None:
    """A scenario of the default system on ``motion`` (None if it is the default system's move)."""
    move = default_system().component("trajectory").parameters
    if motion.start == move.get("start_position", 0.0) and motion.distance == move["distance"]:
        return None
    path = folder / "move.toml"
    path.write_text(
        "[components.trajectory.parameters]\n"
        f"start_position = {motion.start!r}\n"
        f"distance = {motion.distance!r}\n\n"
        "[components.plant.parameters]\n"
        f"theta_start = {motion.start / lead!r}\n"
    )
    return path


@contextlib.contextmanager
def _table_progress(table: Path, tick: Progress, interval: float = 0.2):
    """Call ``tick`` once per row appended to a sweep table while the block runs (a thread)."""
    stop = threading.Event()
    seen = [0]

    def catch_up():
        try:
            rows = max(0, table.read_bytes().count(b"\n") - 1)  # complete lines, less the header
        except FileNotFoundError:
            rows = 0
        while seen[0] < rows:
            seen[0] += 1
            tick(f"optimizer: {seen[0]} co-simulations")

    def watch():
        while not stop.wait(interval):
            catch_up()

    thread = threading.Thread(target=watch, name="reproduce-optimizer-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        catch_up()


def best_of_shaper(study: shaping.Study, shaper: str, suffix: str = "") -> shaping.Summary | None:
    """A shaper's best candidate within the study's bound, else its least worst-case vibration."""
    summaries = study.summaries[suffix]
    best = shaping.choose(summaries, study.objective, study.bound, shaper, study.rank_by)
    if best is None:
        best = shaping.choose(summaries, "vibration", math.inf, shaper, study.rank_by)
    return best


def _simulate_move(plant, case, motion, lead, config, build_dir) -> Result:
    system = move_system(plant, case, motion, lead)
    return simulate(system, Experiment(stop_time=move_stop_time(motion, case, config)), build_dir=build_dir)


def _command(
    motion: Motion, tau: float, config: Configuration, build_dir, candidate: shaping.Candidate | None = None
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
    return simulate(system, Experiment(stop_time=stop), build_dir=build_dir)


def command_completion(command: Result, tolerance: float) -> float | None:
    """Motion time of a recorded command for a completion tolerance [m] (SPEC section 4), from
    the move start: :func:`orchestrator.sweep.command_completion_time`."""
    move = command.parameters["trajectory"]
    completion = sweep.command_completion_time(
        command.time,
        command["trajectory.position"],
        move["start_position"] + move["distance"],
        tolerance,
        move["move_start"],
        move["sample_time"],
    )
    return None if completion is None else completion - move["move_start"]


# --- numbers for the report ----------------------------------------------------------------------


def _mean(values) -> float | None:
    values = list(values)
    return None if not values or any(v is None for v in values) else float(np.mean(values))


def _lb_in(torque: float | None) -> float | None:
    """A torque [N.m] in lb.in; None stays None (nothing measured)."""
    return None if torque is None else torque / LB_IN


def fmt(value: float | None, digits: int = 3, missing: str = "n/a") -> str:
    """A number with ``digits`` significant digits (fixed notation where it reads well)."""
    if value is None:
        return missing
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    magnitude = math.floor(math.log10(abs(value)))
    decimals = max(0, digits - 1 - magnitude)
    if decimals > 8 or magnitude > 6:
        return f"{value:.{digits - 1}e}"
    return f"{value:.{decimals}f}"


def quote(value: float | None) -> str:
    """A figure of the paper as it prints it."""
    return "n/a" if value is None else f"{value:g}"


def difference(model: float | None, paper: float | None, digits: int = 3, relative: bool = True) -> str:
    """``model - paper``, and relative to the paper in percent."""
    if model is None or paper is None:
        return "n/a"
    text = f"{'+' if model - paper >= 0 else ''}{fmt(model - paper, digits)}"
    if relative and paper != 0:
        text += f" ({100 * (model / paper - 1):+.1f} %)"
    return text


def improvement(value: float | None, baseline: float | None) -> float | None:
    """Improvement in percent: ``100 (1 - value / baseline)``."""
    if value is None or not baseline:
        return None
    return 100.0 * (1.0 - value / baseline)


def verdict(model: float | None, paper: float, tolerance: float, direction: bool = True) -> str:
    """'reproduced' within the tolerance, else (``direction``) whether at least the sign agrees."""
    if model is None:
        return "not measurable"
    if abs(model - paper) <= tolerance:
        return "reproduced"
    if direction and model * paper > 0:
        return "direction reproduced, size not"
    return "not reproduced"


# --- report blocks -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Table:
    """A table of the report. ``detail`` tables carry no paper value (per-motion data)."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    detail: bool = False


Block = tuple  # ("h1" | "h2" | "h3" | "p" | "list" | "code" | "image" | "table", payload)


def parameter_estimates(data: Reproduction) -> dict:
    """The breakaway and constant-speed results reduced as the paper reduced them (lb.in, rad/s)."""
    forward = [p for p in data.breakaway if p.direction > 0 and p.torque is not None]
    backward = [p for p in data.breakaway if p.direction < 0 and p.torque is not None]
    f_avg = _lb_in(_mean(abs(p.torque) for p in forward))
    b_avg = _lb_in(_mean(abs(p.torque) for p in backward))
    all_avg = _mean((f_avg, b_avg))
    f_enc = _lb_in(_mean(abs(p.encoder_torque) for p in forward if p.encoder_torque is not None))
    b_enc = _lb_in(_mean(abs(p.encoder_torque) for p in backward if p.encoder_torque is not None))
    profile = friction_profile()
    set_f = profile["static_friction"] * (1 - profile["friction_asymmetry"]) / LB_IN
    set_b = profile["static_friction"] * (1 + profile["friction_asymmetry"]) / LB_IN
    model_a2 = data.plant_parameters["plant"]["damping"] / LB_IN
    cs = {r.direction: r for r in data.constant_speed}

    def a2(run: an.ConstantSpeedRun, friction: float | None) -> float | None:
        """The paper's a2 of a run less ``friction`` [lb.in]; None without a friction."""
        if friction is None:
            return None
        return an.damping_from_constant_speed(abs(run.mean_torque) / LB_IN, friction, run.speed)

    a2_paperway = {d: a2(r, all_avg) for d, r in cs.items()}
    a2_direction = {d: a2(r, f_avg if d > 0 else b_avg) for d, r in cs.items()}
    paper_speed = PAPER.test_speed / PAPER.encoder_resolution
    a2_paper_data = an.damping_from_constant_speed(PAPER.test_torque, PAPER.friction_average, paper_speed)
    a2_paper_peak = an.damping_from_constant_speed(PAPER.test_torque, PAPER.friction_peak, paper_speed)
    implied = {d: abs(r.mean_torque) / LB_IN - model_a2 * r.speed for d, r in cs.items()}  # local friction
    sensitivity = 0.01 / cs[1].speed  # a2 change per 0.01 lb.in of friction error
    return {
        "forward": forward,
        "backward": backward,
        "f_avg": f_avg,
        "b_avg": b_avg,
        "all_avg": all_avg,
        "f_enc": f_enc,
        "b_enc": b_enc,
        "set_f": set_f,
        "set_b": set_b,
        "model_a2": model_a2,
        "a2_paperway": a2_paperway,
        "a2_direction": a2_direction,
        "a2_paper_data": a2_paper_data,
        "a2_paper_peak": a2_paper_peak,
        "implied": implied,
        "sensitivity": sensitivity,
    }


def _parameters_section(data: Reproduction) -> list[Block]:
    gap = an.inertia_gap()
    a1 = gap.computed
    blocks: list[Block] = [("h2", "1. Parameters (paper, section 'Parameter determination')")]
    travel_from_table = (an.TABLE_I.r2 * an.TABLE_I.r0 / an.TABLE_I.r1) / PAPER.encoder_resolution * 1e3
    dac_from_range = 20.0 / 2**16
    encoder_from_lines = 4000.0 / (2.0 * math.pi)
    e = parameter_estimates(data)
    forward, f_avg, b_avg, all_avg = e["forward"], e["f_avg"], e["b_avg"], e["all_avg"]
    f_enc, b_enc, set_f, set_b = e["f_enc"], e["b_enc"], e["set_f"], e["set_b"]
    model_a2, a2_paperway, a2_direction = e["model_a2"], e["a2_paperway"], e["a2_direction"]
    a2_paper_data, a2_paper_peak, implied = e["a2_paper_data"], e["a2_paper_peak"], e["implied"]
    profile, sensitivity = friction_profile(), e["sensitivity"]
    window = data.config.constant_speed_window
    spacing = data.config.breakaway_spacing / INCH
    rows = [
        (
            "a1 from Table I with eq. (4) [lb.in.s^2]",
            quote(PAPER.a1_direct),
            fmt(a1, 4),
            difference(a1, PAPER.a1_direct),
            "Table I does not give the printed a1; see the gap below",
        ),
        (
            "a1, system identification [lb.in.s^2]",
            quote(PAPER.a1_identified),
            fmt(data.chain.inertia / LB_IN, 4),
            difference(data.chain.inertia / LB_IN, PAPER.a1_identified),
            "the model uses the identified a1 (SPEC section 2)",
        ),
        (
            "travel per count, r2 r0/r1 / 636.62 [mil]",
            quote(PAPER.travel_per_count),
            fmt(travel_from_table, 5),
            difference(travel_from_table, PAPER.travel_per_count, 2),
            "follows from Table I",
        ),
        (
            "encoder, 1000 lines x 4 / 2 pi [count/rad]",
            quote(PAPER.encoder_resolution),
            fmt(encoder_from_lines, 5),
            difference(encoder_from_lines, PAPER.encoder_resolution, 2),
            "follows",
        ),
        (
            "DAC gain, 20 V / 2^16 [V/count]",
            quote(PAPER.dac_gain),
            fmt(dac_from_range, 4),
            difference(dac_from_range, PAPER.dac_gain, 2),
            f"the paper rounds {fmt(dac_from_range, 3)} to {quote(PAPER.dac_gain)}; the model uses "
            f"{quote(PAPER.dac_gain)}",
        ),
        (
            "loop constant K = DAC x amplifier x Kt x encoder",
            "not printed",
            fmt(data.chain.loop_gain, 5),
            "n/a",
            "computed from the chain's FMU parameters",
        ),
        (
            f"static friction forward, breakaway test every {spacing:g} in [lb.in]",
            quote(PAPER.friction_forward),
            fmt(f_avg),
            difference(f_avg, PAPER.friction_forward),
            f"the virtual track is set from the paper's averages ({fmt(set_f)} set, "
            f"{difference(f_avg, set_f)} measured): {len(forward)} points do not average the location ripple "
            "out exactly",
        ),
        (
            "static friction backward [lb.in]",
            quote(PAPER.friction_backward),
            fmt(b_avg),
            difference(b_avg, PAPER.friction_backward),
            f"as forward ({fmt(set_b)} set)",
        ),
        (
            "static friction, overall average m_f [lb.in]",
            quote(PAPER.friction_average),
            fmt(all_avg),
            difference(all_avg, PAPER.friction_average),
            "as forward",
        ),
        (
            "breakaway detected on the encoder instead, fwd / bwd [lb.in]",
            "not stated",
            f"{fmt(f_enc)} / {fmt(b_enc)}",
            f"{difference(f_enc, f_avg)} / {difference(b_enc, b_avg)} against the speed-detected values",
            "the ramp goes on until the first count: an encoder-based test overstates the friction",
        ),
        (
            f"a2 forward, constant speed, minus m_f = {fmt(all_avg)} [lb.in.s/rad]",
            quote(PAPER.a2_forward),
            fmt(a2_paperway[1]),
            difference(a2_paperway[1], PAPER.a2_forward),
            f"the model's true a2 is {fmt(model_a2)}; it needs the local friction over counts "
            f"{window[0]:g}-{window[1]:g}, {fmt(implied[1])} lb.in, not the average; 0.01 lb.in of friction "
            f"error moves a2 by {fmt(sensitivity, 2)}",
        ),
        (
            "a2 backward, same [lb.in.s/rad]",
            quote(PAPER.a2_backward),
            fmt(a2_paperway[-1]),
            difference(a2_paperway[-1], PAPER.a2_backward),
            f"as forward: true {fmt(model_a2)}, local friction {fmt(implied[-1])} lb.in",
        ),
        (
            "a2 forward / backward, minus the direction's own average",
            "not done",
            f"{fmt(a2_direction[1])} / {fmt(a2_direction[-1])}",
            "n/a",
            "still biased: the friction over the window is not the direction's average",
        ),
        (
            f"a2 from the paper's own numbers, ({quote(PAPER.test_torque)} - "
            f"{quote(PAPER.friction_average)}) / "
            f"({quote(PAPER.test_speed)}/{quote(PAPER.encoder_resolution)})",
            quote(PAPER.a2_forward),
            fmt(a2_paper_data),
            difference(a2_paper_data, PAPER.a2_forward),
            f"the printed {quote(PAPER.a2_forward)} does not follow from the printed torque, friction and "
            "speed",
        ),
        (
            f"a2 from the paper's numbers with {quote(PAPER.friction_peak)} lb.in friction",
            quote(PAPER.a2_with_peak_friction),
            fmt(a2_paper_peak),
            difference(a2_paper_peak, PAPER.a2_with_peak_friction),
            "follows: the paper's point that a2 is dominated by the friction's bias",
        ),
    ]
    blocks.append(
        (
            "table",
            Table(
                "Table 1: parameters, paper vs this model",
                ("quantity", "paper", "this model", "difference", "reason"),
                tuple(rows),
            ),
        )
    )
    blocks.append(("h3", f"Why Table I does not give a1 = {quote(PAPER.a1_direct)}"))
    blocks.append(
        (
            "p",
            (
                f"Eq. (4) on Table I (m = {an.TABLE_I.weight:g} lb turned into mass with g = "
                f"{an.GRAVITY_IN:g} in/s^2) gives a1 = {fmt(gap.computed, 4)} lb.in.s^2, "
                f"{100 * (gap.computed / gap.printed - 1):+.1f} % against the printed {fmt(gap.printed)}. No "
                "single slip in Table I explains it exactly; what would close it alone: a weight of "
                f"{fmt(gap.weight_needed)} lb instead of {an.TABLE_I.weight:g} (the belt, the carriage and "
                "cables not counted in 'robot plus platform'); a pulley radius r2 of "
                f"{fmt(gap.r2_needed, 4)} in instead of {an.TABLE_I.r2:g} (the belt's pitch line lies "
                f"outside the pulley); or {fmt(gap.rotor_inertia_needed, 3)} lb.in.s^2 more on the motor "
                "shaft (the motor's rotor, which Table I does not list). Leaving out the reduction "
                f"(r0/r1)^2 of I1 + I2 gives {fmt(gap.pulleys_unreduced, 4)}: closer, but not the printed "
                f"value. The identified a1 = {quote(PAPER.a1_identified)} lies between, and the model uses "
                "it."
            ),
        )
    )
    blocks.append(
        ("image", ("Breakaway friction along the track (the paper's Figure 4)", "figures/breakaway.png"))
    )
    blocks.append(
        (
            "p",
            (
                "Breakaway test: the servo chain with KP = KD = 0 and a command held "
                f"{an.BREAKAWAY_OFFSET:g} counts away is a pure integrator, so the torque rises by "
                f"{fmt(data.config.ramp_rate * data.chain.sample_time, 2)} N.m every sample "
                f"({fmt(data.config.ramp_rate, 2)} N.m/s); the breakaway torque is the torque held over the "
                f"first step after which the plant's speed is not zero, at {len(forward)} points per "
                "direction. The virtual track's friction is set from the paper's figures (asymmetry "
                f"{fmt(profile['friction_asymmetry'])}, ripple {fmt(profile['friction_ripple'])} with period "
                f"{fmt(profile['friction_ripple_period'] / INCH)} in, an assumption for Figure 4's shape), "
                "so this checks the procedure, not the paper's track."
            ),
        )
    )
    blocks.append(
        (
            "image",
            ("Motor torque in the constant-speed test (the paper's Figure 5)", "figures/constant_speed.png"),
        )
    )
    return blocks


def _analysis_rows(chain: an.Chain) -> dict:
    loops = {}
    for convention in ("galil", "textbook"):
        for gains in (an.ORIGINAL, an.RETUNED):
            for sampled in (False, True):
                g = replace(gains, convention=convention)
                loops[convention, gains.kd, sampled] = an.closed_loop(g, chain, sampled)
    return loops


def analysis_section(chain: an.Chain, following: dict | None = None, travel: float = COUNT) -> list[Block]:
    """Section 2 of the report: the root-cause analysis, from the chain's constants alone.

    ``following`` maps case labels to the co-simulated peak following error [m] (optional);
    ``travel`` is the track travel per encoder count [m].
    """
    loops = _analysis_rows(chain)
    T = chain.sample_time
    blocks: list[Block] = [("h2", "2. Root cause (paper, section 'Root-cause analysis')")]
    blocks.append(
        (
            "p",
            (
                f"Loop L = C K G with G(s) = 1/(s (a1 s + a2)), a1 = {fmt(chain.inertia, 5)} kg.m^2, a2 = "
                f"{fmt(chain.damping, 4)} N.m.s/rad, K = {fmt(chain.dac_gain, 3)} V/count x "
                f"{fmt(chain.amplifier_gain, 4)} A/V x {fmt(chain.torque_constant, 5)} N.m/A x "
                f"{fmt(chain.encoder_resolution, 5)} count/rad = {fmt(chain.loop_gain, 5)}; galil C = 4 KP + "
                f"4 KD s + (KI/2)/T / s, textbook C = KP + KD s + KI/s; sampled at T = {fmt(T * 1e3, 3)} ms "
                "with the plant behind a zero-order hold. A real Galil's KD register value KD_reg "
                "corresponds to KD = KD_reg x T here."
            ),
        )
    )
    rows = []
    for convention in ("galil", "textbook"):
        for gains in (an.ORIGINAL, an.RETUNED):
            for sampled in (False, True):
                loop = loops[convention, gains.kd, sampled]
                paper = PAPER.damping_ratio if gains is an.ORIGINAL else None
                domain = f"sampled {fmt(T * 1e3, 2)} ms (ZOH)" if sampled else "continuous"
                if paper is None:
                    reason = "the paper gives no damping ratio for the new gains"
                elif abs(loop.damping_ratio - paper) <= DAMPING_TOLERANCE:
                    reason = f"agrees within {DAMPING_TOLERANCE:g}: this convention reproduces the root cause"
                else:
                    reason = "this reading of the gains does not give the paper's damping ratio"
                rows.append(
                    (
                        f"{convention}, KD {gains.kd:g}, {domain}",
                        "n/a" if paper is None else fmt(paper, 2),
                        fmt(loop.damping_ratio, 3),
                        difference(loop.damping_ratio, paper, 2, relative=False),
                        fmt(loop.natural_frequency, 4),
                        reason,
                    )
                )
    blocks.append(
        (
            "table",
            Table(
                "Table 2: damping ratio of the dominant closed-loop poles",
                (
                    "gains, domain",
                    "paper zeta",
                    "this model zeta",
                    "difference",
                    "this model wn [rad/s]",
                    "reason",
                ),
                tuple(rows),
            ),
        )
    )
    galil_c, galil_s = loops["galil", an.ORIGINAL.kd, False], loops["galil", an.ORIGINAL.kd, True]
    text_c = loops["textbook", an.ORIGINAL.kd, False]
    implied = an.sample_time_for_damping(PAPER.damping_ratio, an.ORIGINAL, chain)
    brackets = min(galil_c.damping_ratio, galil_s.damping_ratio) <= PAPER.damping_ratio
    brackets &= PAPER.damping_ratio <= max(galil_c.damping_ratio, galil_s.damping_ratio)
    blocks.append(
        (
            "p",
            (
                f"Which convention: **galil** gives zeta = {fmt(galil_c.damping_ratio)} (continuous) and "
                f"{fmt(galil_s.damping_ratio)} (sampled) for the original gains, "
                f"{'bracketing' if brackets else 'against'} the paper's {PAPER.damping_ratio:g}; the "
                f"textbook reading gives {fmt(text_c.damping_ratio)}, "
                f"{fmt(text_c.damping_ratio / galil_c.damping_ratio, 2)} of the galil value. "
                + (
                    ""
                    if implied is None
                    else f"The sampled galil loop has zeta = {PAPER.damping_ratio:g} at T = "
                    f"{fmt(implied * 1e3)} ms: the paper's figure fits a continuous analysis or a faster "
                    f"sample, not exactly T = {fmt(T * 1e3)} ms."
                )
            ),
        )
    )
    poles_rows = []
    for (convention, kd, sampled), loop in loops.items():
        poles_rows.append(
            (
                f"{convention}, KD {kd:g}, {'sampled' if sampled else 'continuous'}",
                ", ".join(_complex(p) for p in loop.poles),
                ", ".join(fmt(z, 3) for z in loop.damping_ratios),
            )
        )
    blocks.append(
        (
            "table",
            Table(
                "Detail: closed-loop poles (s, or z when sampled)",
                ("gains, domain", "poles", "damping ratios"),
                tuple(poles_rows),
                detail=True,
            ),
        )
    )
    blocks.append(("image", ("Root locus over KP and KD (the paper's Figure 8)", "figures/root_locus.png")))
    blocks.append(("image", ("Step response of the linear closed loop", "figures/step_response.png")))
    blocks.extend(_limits_section(chain, following, travel))
    return blocks


def _complex(z: complex) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-12 * max(1.0, abs(z)):
        return fmt(z.real, 4)
    return f"{fmt(z.real, 4)} {'+' if z.imag >= 0 else '-'} {fmt(abs(z.imag), 4)}j"


@functools.lru_cache(maxsize=8)
def tuning_limits(chain: an.Chain) -> dict:
    """What the root locus allows: KP and KD for zeta 0.707, and their costs (see the report)."""
    kp_grid = np.geomspace(an.ORIGINAL.kp, an.ORIGINAL.kp / 1000.0, 300)
    zetas, growth = an.damping_scan("kp", kp_grid, an.ORIGINAL, chain)
    best = int(np.argmax(zetas))
    unstable = np.flatnonzero(growth >= 0.0)
    kd_critical = an.gain_for_damping(an.CRITICAL_DAMPING, "kd", an.ORIGINAL, chain)
    kd_critical_sampled = an.gain_for_damping(an.CRITICAL_DAMPING, "kd", an.ORIGINAL, chain, sampled=True)
    kp_with_retuned = an.gain_for_damping(an.CRITICAL_DAMPING, "kp", an.RETUNED, chain)
    return {
        "kp_best": float(kp_grid[best]),
        "zeta_best": float(zetas[best]),
        "kp_unstable": None if unstable.size == 0 else float(kp_grid[unstable[0]]),
        "kd_critical": kd_critical,
        "kd_critical_sampled": kd_critical_sampled,
        "kp_with_retuned": kp_with_retuned,
    }


def _scurve_counts(motion: Motion, sample_time: float, travel: float, n: int) -> np.ndarray:
    """The sampled S-curve of ``motion`` in encoder counts (the default limits), n samples."""
    move = default_system().component("trajectory").parameters
    durations = scurve_durations(
        motion.distance, move["max_velocity"], move["max_acceleration"], move["max_jerk"]
    )
    return (
        np.array(
            [
                scurve_state(k * sample_time, motion.distance, *durations, move["max_jerk"])[0]
                for k in range(n)
            ]
        )
        / travel
    )


def _limits_section(chain: an.Chain, following: dict | None, travel: float) -> list[Block]:
    limits = tuning_limits(chain)
    T = chain.sample_time
    full_scale = 2**15  # DAC counts, +-10 V
    motion = FIVE_MOTIONS[0]
    command = _scurve_counts(motion, T, travel, round(1.2 / T))
    peak = {}
    for label, gains in (("original", an.ORIGINAL), ("kp_best", replace(an.ORIGINAL, kp=limits["kp_best"]))):
        peak[label] = float(np.max(np.abs(an.following_error(gains, command, chain)))) * travel
    rows = []
    kick = {
        label: an.derivative_gain(g, T) for label, g in (("original", an.ORIGINAL), ("retuned", an.RETUNED))
    }
    ratio = an.closed_loop(an.RETUNED, chain).damping_ratio / an.closed_loop(an.ORIGINAL, chain).damping_ratio
    kd_c = limits["kd_critical"]
    o, r, z = an.ORIGINAL, an.RETUNED, fmt(an.CRITICAL_DAMPING, 3)
    rows.append(
        (
            f"lowering KP alone (KD {o.kd:g}): best damping ratio",
            f"cannot reach {z} under the constraints",
            f"{fmt(limits['zeta_best'])} at KP {fmt(limits['kp_best'])}",
            "n/a",
            f"with KI {o.ki:g} the integral pole joins the pair as KP falls"
            + ("" if limits["kp_unstable"] is None else f"; unstable below KP {fmt(limits['kp_unstable'])}"),
        )
    )
    rows.append(
        (
            f"peak following error on the {motion.distance / INCH:g} in move, KP {o.kp:g} -> KP "
            f"{fmt(limits['kp_best'])} [mm]",
            "tracking error limit (no value)",
            f"{fmt(peak['original'] * MM)} -> {fmt(peak['kp_best'] * MM)}",
            f"x {fmt(peak['kp_best'] / peak['original'], 3)}",
            "linear sampled loop, no friction: the error grows about as 1/KP"
            + ("" if not following else f"; co-simulated ORG peak {fmt(following['ORG'] * MM)} mm"),
        )
    )
    rows.append(
        (
            f"KD for zeta {z} (KP {o.kp:g}): continuous / sampled",
            "critical damping impossible",
            f"{fmt(kd_c)} / {fmt(limits['kd_critical_sampled'])}",
            "n/a" if kd_c is None else f"x {fmt(kd_c / an.ORIGINAL.kd, 3)} the original KD",
            "what the root locus allows",
        )
    )
    if kd_c is not None:
        critical = replace(an.ORIGINAL, kd=kd_c)
        for label, gains in (
            (f"KD {o.kd:g}", o),
            (f"KD {r.kd:g}", r),
            (f"KD {fmt(kd_c)}", critical),
        ):
            d = an.derivative_gain(gains, T)
            noise = an.quantization_noise(gains, T)
            rows.append(
                (
                    f"{label}: DAC step per encoder count (4 KD/T), RMS quantisation noise",
                    "electrical noise limit (no value)",
                    f"{fmt(d, 4)} counts ({fmt(100 * d / full_scale, 3)} % of full scale, "
                    f"{fmt(d * chain.torque_per_count, 3)} N.m); RMS "
                    f"{fmt(noise * chain.torque_per_count, 3)} N.m",
                    "n/a" if gains is o else f"x {fmt(d / kick['original'], 3)}",
                    "a one-count flicker kicks the DAC by this much for one sample",
                )
            )
    if limits["kp_with_retuned"] is not None:
        rows.append(
            (
                f"KP for zeta {z} with KD {r.kd:g}",
                "n/a",
                fmt(limits["kp_with_retuned"]),
                f"x {fmt(limits['kp_with_retuned'] / an.ORIGINAL.kp, 3)} the original KP",
                f"both levers together still need KP below {o.kp:g} (larger following error)",
            )
        )
    kick_critical = None if kd_c is None else 100 * an.derivative_gain(replace(o, kd=kd_c), T) / full_scale
    return [
        ("h3", "Tuning limits as the root locus shows them"),
        (
            "table",
            Table(
                "Table 3: tuning limits",
                ("quantity", "paper", "this model", "difference", "reason"),
                tuple(rows),
            ),
        ),
        (
            "p",
            (
                "The paper: 'decreasing KP subjects to the tracking error limit and increasing KD subjects "
                "to electrical noise'. The root locus puts numbers on both: lowering KP alone "
                + (f"never reaches {z}; " if limits["zeta_best"] < an.CRITICAL_DAMPING else f"reaches {z}; ")
                + (
                    ""
                    if kd_c is None
                    else f"raising KD to {fmt(kd_c)} does, but then a single encoder count flicker steps the "
                    f"DAC by {fmt(kick_critical, 3)} % of its range. "
                )
                + f"Doubling KD, the paper's choice, multiplies the damping ratio by {fmt(ratio, 3)} and the "
                f"derivative noise by {fmt(kick['retuned'] / kick['original'], 3)}."
            ),
        ),
    ]


def _case_means(data: Reproduction, plant: str) -> dict:
    means = {}
    for case in data.config.cases:
        runs = data.select(plant, case.label)
        means[case.label] = {
            "vibration": _mean(r.vibration for r in runs),
            "motion_time": _mean(r.metrics.motion_time for r in runs),
            "settling": _mean(r.settling for r in runs),
            "unsettled": sum(1 for r in runs if r.settling is None),
            "following": max((r.peak_following_error for r in runs), default=None),
        }
    return means


def experiments_section(data: Reproduction) -> list[Block]:
    """Section 3: Table III, motion time and throughput, repeatability."""
    config = data.config
    variants = plants(config)
    means = {p.key: _case_means(data, p.key) for p in variants}
    n = len(config.motions)
    move, servo = data.plant_parameters["trajectory"], data.plant_parameters["servo"]
    blocks: list[Block] = [("h2", "3. Experiments (paper, section 'Experimental test results')")]
    blocks.append(
        (
            "p",
            (
                f"Each case runs over {n} motions ({'; '.join(m.label for m in config.motions)}) at "
                f"{move['max_velocity'] / INCH:g} in/s, {move['max_acceleration'] / INCH:g} in/s^2, "
                f"{move['max_jerk'] / INCH:g} in/s^3, KP {servo['kp']:g}, KI {servo['ki']:g}, "
                f"{servo['gain_convention']}, T = {servo['sample_time'] * 1e3:g} ms, and the numbers are "
                f"averages over the {n}, as the paper's Table III. Residual vibration: the peak-to-peak of "
                f"the measured position over {config.window:g} s from motion completion (the command within "
                "one encoder count of the target, SPEC section 5). The smoothed command completes later, so "
                "its window starts later too, as in the paper's definition."
            ),
        )
    )
    rows = []
    base = {p.key: means[p.key][config.cases[0].label]["vibration"] for p in variants}
    for case in config.cases:
        (p1, p2), (i1, i2) = PAPER_TABLE_III.get(case.label, ((None, None), (None, None)))
        for plant in variants:
            value = means[plant.key][case.label]["vibration"]
            if plant.key == "compliant":
                reason = "arm and belt modes are assumptions (not identified), none tuned to the paper"
            else:
                reason = "rigid track: no arm or belt mode; the paper measured the end-effector"
            rows.append(
                (
                    case.label,
                    plant.label,
                    f"{quote(p1)} / {quote(p2)}",
                    fmt(None if value is None else value * MM),
                    f"{difference(_mm(value), p1)} / {difference(_mm(value), p2)}",
                    f"{quote(i1)} / {quote(i2)}",
                    fmt(improvement(value, base[plant.key]), 3),
                    reason,
                )
            )
    blocks.append(
        (
            "table",
            Table(
                "Table 4: Table III side by side, average residual vibration",
                (
                    "case",
                    "this model: plant, measured on",
                    "paper track 1 / 2 [mm]",
                    "this model [mm]",
                    "difference to track 1 / 2",
                    "paper improvement track 1 / 2 [%]",
                    "this model improvement [%]",
                    "reason",
                ),
                tuple(rows),
            ),
        )
    )
    blocks.append(
        (
            "table",
            Table("Detail: every move", DETAIL_COLUMNS, tuple(detail_row(r) for r in data.runs), detail=True),
        )
    )
    blocks.append(("image", ("Commanded vs measured position", "figures/commanded_vs_measured.png")))
    blocks.append(("image", ("Residual vibration of the three cases", "figures/residual_vibration.png")))
    blocks.extend(_motion_time_section(data, means))
    blocks.extend(_repeatability_section(data))
    return blocks


DETAIL_COLUMNS = (
    "plant",
    "case",
    "motion",
    "commanded motion time [s]",
    "residual vibration [mm]",
    "settling time [s]",
    "peak following error [mm]",
)


def detail_row(run: MoveRun) -> tuple[str, ...]:
    """One move as a row of the detail table; a move that never completes or settles says so."""
    vibration = "n/a (never completed)" if run.metrics.completion_time is None else fmt(_mm(run.vibration), 3)
    return (
        run.plant,
        run.case,
        run.motion.label,
        fmt(run.metrics.motion_time, 4, "never completed"),
        vibration,
        _settle(run.settling) if run.metrics.completion_time is not None else "n/a",
        fmt(run.peak_following_error * MM, 3),
    )


def _mm(value: float | None) -> float | None:
    return None if value is None else value * MM


def _settle(value: float | None) -> str:
    return "did not settle in the record" if value is None else fmt(value, 3)


def _motion_time_section(data: Reproduction, means: dict) -> list[Block]:
    config = data.config
    org = next(c for c in config.cases if c.smoother == 0.0)
    smoother = next((c for c in config.cases if c.smoother > 0), None)
    blocks: list[Block] = [("h3", "Commanded motion time, settling and throughput")]
    if smoother is None:
        return blocks
    rigid = means["rigid"]
    t0, t1 = rigid[org.label]["motion_time"], rigid[smoother.label]["motion_time"]
    first = [r for r in data.runs if r.plant == "rigid" and r.motion == config.motions[0]]
    f0 = next(r.metrics.motion_time for r in first if r.case == org.label)
    f1 = next(r.metrics.motion_time for r in first if r.case == smoother.label)
    increase = None if t0 is None or t1 is None else 100 * (t1 / t0 - 1)
    increase_first = None if f0 is None or f1 is None else 100 * (f1 / f0 - 1)
    added = None if t0 is None or t1 is None else t1 - t0
    seconds, percent = (
        (None, None)
        if added is None
        else throughput_loss(added, config.wafers_per_hour, config.moves_per_wafer)
    )
    paper_added = PAPER_THROUGHPUT_SECONDS / PAPER_WAFERS_PER_HOUR
    paper_percent_of_seconds = 100 * PAPER_THROUGHPUT_SECONDS / 3600
    implied_motion = paper_added / (PAPER_MOTION_TIME_INCREASE / 100)
    tol = data.plant_parameters["servo"]["travel_per_count"]
    rows = [
        (
            f"commanded motion time, ORG, mean of {len(config.motions)} [s]",
            "not stated",
            fmt(t0, 4),
            "n/a",
            "the S-curve plus its last sample within one count",
        ),
        ("commanded motion time, smoother, mean [s]", "not stated", fmt(t1, 4), "n/a", "see the tail below"),
        (
            "increase of the mean commanded motion time [%]",
            quote(PAPER_MOTION_TIME_INCREASE),
            fmt(increase, 3),
            difference(increase, PAPER_MOTION_TIME_INCREASE, 3, relative=False),
            f"the smoother's exponential tail to within one count ({fmt(tol * MM, 3)} mm) of the target",
        ),
        (
            f"increase on {config.motions[0].label} [%]",
            quote(PAPER_MOTION_TIME_INCREASE),
            fmt(increase_first, 3),
            difference(increase_first, PAPER_MOTION_TIME_INCREASE, 3, relative=False),
            "the paper's 'typical track motion' is not stated",
        ),
        (
            "added time per move [s]",
            f"{fmt(paper_added, 3)} ({quote(PAPER_THROUGHPUT_SECONDS)} s/h / {quote(PAPER_WAFERS_PER_HOUR)})",
            fmt(added, 3),
            difference(added, paper_added, 3),
            "the tail, not the filter's mean delay, sets the completion",
        ),
        (
            f"throughput loss at {config.wafers_per_hour:g} wafers/h, {config.moves_per_wafer} move(s) per "
            "wafer [s/h]",
            quote(PAPER_THROUGHPUT_SECONDS),
            fmt(seconds, 3),
            difference(seconds, PAPER_THROUGHPUT_SECONDS, 3),
            "follows from the added time",
        ),
        (
            "throughput loss [%]",
            quote(PAPER_THROUGHPUT_LOSS),
            fmt(percent, 3),
            difference(percent, PAPER_THROUGHPUT_LOSS, 3, relative=False),
            f"the paper's own 7.1 s/h is {fmt(paper_percent_of_seconds, 3)} % of an hour",
        ),
        (
            "track motion per wafer implied by the paper's figures [s]",
            "not stated",
            fmt(implied_motion, 4),
            "n/a",
            f"({quote(PAPER_THROUGHPUT_SECONDS)} s/h / {quote(PAPER_WAFERS_PER_HOUR)} wafers/h) / "
            f"{quote(PAPER_MOTION_TIME_INCREASE)} %",
        ),
    ]
    for plant in [p for p in plants(config)]:
        m = means[plant.key]
        total0 = _total(m[org.label])
        total1 = _total(m[smoother.label])
        rows.append(
            (
                f"motion time + settling (band +-{config.settling_band * MM:g} mm), ORG -> smoother [s], "
                f"{plant.label}",
                "the actual completion is less with the smoother",
                f"{fmt(total0, 4, 'did not settle')} -> {fmt(total1, 4, 'did not settle')}",
                "n/a" if total0 is None or total1 is None else difference(total1, total0, 3),
                _settling_reason(total0, total1),
            )
        )
    blocks.append(
        (
            "table",
            Table(
                "Table 5: motion time, settling and throughput",
                ("quantity", "paper", "this model", "difference", "reason"),
                tuple(rows),
            ),
        )
    )
    blocks.extend(_tail_section(data, smoother))
    return blocks


def _total(m: dict) -> float | None:
    if m["motion_time"] is None or m["settling"] is None:
        return None
    return m["motion_time"] + m["settling"]


def _settling_reason(before: float | None, after: float | None) -> str:
    if before is None and after is not None:
        return "reproduced: ORG does not settle within the record, the smoother does"
    if before is None or after is None:
        return "not measurable: a case did not settle within the record"
    if after < before:
        return "reproduced: the shorter settling outweighs the longer command"
    return "not reproduced: here the vibration is small enough to settle at once, the tail dominates"


def _tail_section(data: Reproduction, smoother: Case) -> list[Block]:
    config = data.config
    raw, smoothed = data.commands[0.0], data.commands[smoother.smoother]
    move = smoothed.parameters["trajectory"]
    tj, _, _ = scurve_durations(
        move["distance"], move["max_velocity"], move["max_acceleration"], move["max_jerk"]
    )
    peak_acceleration = move["max_jerk"] * tj
    count = data.plant_parameters["servo"]["travel_per_count"]
    rows = []
    for tolerance in config.tolerances:
        t0 = command_completion(raw, tolerance * count)
        t1 = command_completion(smoothed, tolerance * count)
        inc = None if t0 is None or t1 is None else 100 * (t1 / t0 - 1)
        try:
            predicted = smoother_tail(
                peak_acceleration, smoother.smoother, tolerance * count, move["max_jerk"]
            )
        except ValueError:
            predicted = None
        rows.append(
            (
                f"{tolerance:g} count{'' if tolerance == 1 else 's'} ({fmt(tolerance * count * MM, 3)} mm)",
                quote(PAPER_MOTION_TIME_INCREASE),
                fmt(inc, 3),
                difference(inc, PAPER_MOTION_TIME_INCREASE, 3, relative=False),
                f"{fmt(None if t0 is None or t1 is None else t1 - t0, 3)} s added; tail formula "
                + ("n/a (a tau^2 within the tolerance)" if predicted is None else f"{fmt(predicted, 3)} s"),
            )
        )
    duration = config.motions[0]
    t_raw = command_completion(raw, count)
    floor = 100 * smoother.smoother / t_raw if t_raw else None
    one_count = command_completion(smoothed, count) - t_raw if t_raw else None
    needed = None if one_count is None else one_count / (PAPER_MOTION_TIME_INCREASE / 100)
    return [
        (
            "table",
            Table(
                f"Table 6: the smoother's motion time increase vs the completion tolerance, {duration.label}",
                (
                    "completion tolerance",
                    "paper increase [%]",
                    "this model increase [%]",
                    "difference",
                    "reason",
                ),
                tuple(rows),
            ),
        ),
        (
            "p",
            (
                f"Why +{quote(PAPER_MOTION_TIME_INCREASE)} % is not reproduced. The unity-gain first-order "
                f"filter (tau = {smoother.smoother:g} s) delays the command by exactly tau on average, but "
                "it reaches the target only exponentially: at the S-curve's end it lags by about a tau^2 = "
                f"{fmt(peak_acceleration * smoother.smoother**2 * MM, 3)} mm (a = "
                f"{fmt(peak_acceleration / INCH, 3)} in/s^2), and that lag decays as exp(-t/tau), so to one "
                "encoder count it adds tau ln(a tau^2 / count) + (6 count / j)^(1/3) = "
                f"{fmt(smoother_tail(peak_acceleration, smoother.smoother, count, move['max_jerk']), 3)} s "
                f"(measured: {fmt(one_count, 3)} s), whatever the distance once the acceleration limit is "
                "reached. No tolerance brings the increase on this move below the mean delay, tau / T = "
                f"{fmt(floor, 3)} %. With the one-count criterion the increase is "
                f"{quote(PAPER_MOTION_TIME_INCREASE)} % only for a move of {fmt(needed, 3)} s; the paper's "
                f"own {quote(PAPER_THROUGHPUT_SECONDS)} s/h at {quote(PAPER_WAFERS_PER_HOUR)} wafers/h means "
                f"{fmt(PAPER_THROUGHPUT_SECONDS / PAPER_WAFERS_PER_HOUR, 3)} s added per wafer, "
                f"{fmt(PAPER_THROUGHPUT_SECONDS / PAPER_WAFERS_PER_HOUR / smoother.smoother, 3)} tau: its "
                "completion criterion was probably much looser than one count (an in-position window), or "
                "its 'typical motion' much longer, or both. Nothing here is tuned to match."
            ),
        ),
        ("image", ("Motion time increase vs completion tolerance", "figures/motion_time.png")),
        (
            "image",
            (
                "Commanded acceleration before and after smoothing (the paper's Figure 10)",
                "figures/acceleration_smoother.png",
            ),
        ),
    ]


def repeatability_comparisons(data: Reproduction) -> list[dict]:
    """Each retuned case against ORG: range and 3-sigma and their improvements [%], per plant and instant."""
    config = data.config
    comparisons = []
    for plant in plants(config):
        if plant.key == "friction":
            continue
        for instant in ("at completion", "after the window"):
            stats = {
                c.label: repeatability(data.select(plant.key, c.label, data.repeat_runs), instant)
                for c in config.cases
            }
            org = stats[config.cases[0].label]
            for case in config.cases[1:]:
                if org is None or stats[case.label] is None:
                    continue
                better = (
                    improvement(stats[case.label].range, org.range),
                    improvement(stats[case.label].three_sigma, org.three_sigma),
                )
                inside = all(
                    PAPER_REPEATABILITY[0] <= v <= PAPER_REPEATABILITY[1] for v in better if v is not None
                )
                comparisons.append(
                    {
                        "plant": plant,
                        "instant": instant,
                        "case": case.label,
                        "org": org,
                        "stats": stats[case.label],
                        "better": better,
                        "inside": inside,
                    }
                )
    return comparisons


def _repeatability_section(data: Reproduction) -> list[Block]:
    config = data.config
    rows = []
    for c in repeatability_comparisons(data):
        org, stats, (better_range, better_sigma) = c["org"], c["stats"], c["better"]
        where = "true position" if c["plant"].measured == "encoder" else "end-effector"
        rows.append(
            (
                f"{c['case']} vs {config.cases[0].label}, {where} {c['instant']}, {c['plant'].key}",
                f"{PAPER_REPEATABILITY[0]:g}-{PAPER_REPEATABILITY[1]:g}",
                f"range {fmt(org.range * MM, 3)} -> {fmt(stats.range * MM, 3)} mm ({fmt(better_range, 3)} "
                f"%); 3-sigma {fmt(org.three_sigma * MM, 3)} -> {fmt(stats.three_sigma * MM, 3)} mm "
                f"({fmt(better_sigma, 3)} %)",
                "inside the paper's range" if c["inside"] else "outside the paper's range",
                "the rigid track stops within a count; the vibration at the instant decides the scatter"
                if c["plant"].measured == "encoder"
                else "the arm's slow ring sets the scatter",
            )
        )
    n = len(config.repeat_distances)
    return [
        ("h3", "Repeatability"),
        (
            "p",
            (
                f"{n} moves to {config.repeat_target / INCH:g} in from {n} start points on one side "
                f"({', '.join(fmt(d / INCH, 3) for d in config.repeat_distances)} in away, the approach "
                "direction kept, as a repeatability test does); the final position is taken at motion "
                f"completion (when the robot would hand off) and {config.window:g} s later. The paper's "
                "laser fixture instant is not stated."
            ),
        ),
        (
            "table",
            Table(
                "Table 7: repeatability, improvement in range and 3-sigma",
                ("comparison", "paper improvement [%]", "this model", "difference", "reason"),
                tuple(rows),
            ),
        ),
    ]


def _claims_section(data: Reproduction) -> list[Block]:
    config = data.config
    loops = _analysis_rows(data.chain)
    means = {p.key: _case_means(data, p.key) for p in plants(config)}
    o = an.ORIGINAL
    zc, zs = loops["galil", o.kd, False].damping_ratio, loops["galil", o.kd, True].damping_ratio
    zt = loops["textbook", o.kd, False].damping_ratio
    paper_zeta = PAPER.damping_ratio
    items = [
        f"Root cause, zeta about {quote(paper_zeta)} with the original gains: galil {fmt(zc)} / {fmt(zs)} "
        f"(continuous / sampled) - {verdict(zc, paper_zeta, DAMPING_TOLERANCE, False)} / "
        f"{verdict(zs, paper_zeta, DAMPING_TOLERANCE, False)}; textbook {fmt(zt)} - "
        f"{verdict(zt, paper_zeta, DAMPING_TOLERANCE, False)}."
    ]
    limits = tuning_limits(data.chain)
    kd = limits["kd_critical"]
    kick = None if kd is None else 100 * an.derivative_gain(replace(o, kd=kd), data.chain.sample_time) / 2**15
    items.append(
        "Critical damping out of reach of the PID under its constraints: lowering KP alone reaches zeta "
        f"{fmt(limits['zeta_best'])} at best"
        + (
            ""
            if kd is None
            else f"; KD {fmt(kd)} reaches {fmt(an.CRITICAL_DAMPING)} with a DAC kick of "
            f"{fmt(kick)} % of full scale per encoder count"
        )
        + (" - consistent." if limits["zeta_best"] < an.CRITICAL_DAMPING else " - not consistent.")
    )
    labels = [c.label for c in config.cases]
    for key, plant_means in means.items():
        base = plant_means[labels[0]]["vibration"]
        found = []
        for label, paper in (("New PID", PAPER_PID_IMPROVEMENT), ("AC smoother", PAPER_SMOOTHER_IMPROVEMENT)):
            if label in plant_means:
                value = improvement(plant_means[label]["vibration"], base)
                found.append(
                    f"{label} {fmt(value, 3)} % against about {quote(paper)} % - "
                    f"{verdict(value, paper, IMPROVEMENT_TOLERANCE)}"
                )
        value = _mm(plant_means[labels[0]]["vibration"])
        paper_org = PAPER_TABLE_III[labels[0]][0] if labels[0] in PAPER_TABLE_III else (None, None)
        items.append(
            f"Vibration, {key} plant: {'; '.join(found)}. ORG amplitude {fmt(value)} mm against "
            f"{quote(paper_org[0])} / {quote(paper_org[1])} mm - "
            + (
                "not reproduced (a rigid track has no arm or belt mode)."
                if key != "compliant"
                else "same order, from assumed stiffnesses: not a reproduction."
            )
        )
    smoother = next((c for c in config.cases if c.smoother > 0), None)
    if smoother is not None and "rigid" in means:
        t0, t1 = means["rigid"][labels[0]]["motion_time"], means["rigid"][smoother.label]["motion_time"]
        increase = None if t0 is None or t1 is None else 100 * (t1 / t0 - 1)
        items.append(
            f"Commanded motion time +{quote(PAPER_MOTION_TIME_INCREASE)} % with the smoother: "
            f"{fmt(increase, 3)} % with a one-count completion tolerance - "
            f"{verdict(increase, PAPER_MOTION_TIME_INCREASE, MOTION_TIME_TOLERANCE, False)} (Tables 5 and 6: "
            "the smoother's exponential tail, and the paper's unstated criterion)."
        )
        for key, plant_means in means.items():
            total0, total1 = _total(plant_means[labels[0]]), _total(plant_means[smoother.label])
            items.append(
                f"Actual completion shorter with the smoother, {key} plant: "
                f"{_settling_reason(total0, total1)}."
            )
    comparisons = repeatability_comparisons(data)
    inside = sum(c["inside"] for c in comparisons)
    items.append(
        f"Repeatability improved by {PAPER_REPEATABILITY[0]:g}-{PAPER_REPEATABILITY[1]:g} %: inside that "
        f"range in {inside} of {len(comparisons)} comparisons (Table 7); the improvement depends on the "
        "instant of the measurement, which the paper does not state."
    )
    a1 = an.inertia_from_table()
    items.append(
        f"a1 = {quote(PAPER.a1_direct)} from Table I: eq. (4) gives {fmt(a1, 4)} - "
        f"{verdict(a1, PAPER.a1_direct, 0.02 * PAPER.a1_direct, False)} (Table 1)."
    )
    e = parameter_estimates(data)
    errors = [100 * (v / e["model_a2"] - 1) for v in e["a2_paperway"].values() if v is not None]
    if len(errors) < len(e["a2_paperway"]):
        verdict_a2 = "not measurable: a direction of the breakaway test did not break away."
    elif max(abs(v) for v in errors) > 50:
        verdict_a2 = "reproduced."
    else:
        verdict_a2 = "not reproduced: the bias is small here."
    items.append(
        "a2 from the constant-speed test far from the identified value: on the virtual track, whose true a2 "
        f"is {fmt(e['model_a2'])}, the paper's procedure gives {fmt(e['a2_paperway'][1])} forward and "
        f"{fmt(e['a2_paperway'][-1])} backward ({', '.join(f'{v:+.0f} %' for v in errors)}): the friction's "
        "bias dominates a2, as the paper says - " + verdict_a2
    )
    return [
        ("h2", "4. Which claims the model reproduces"),
        (
            "p",
            f"Rule: reproduced within {IMPROVEMENT_TOLERANCE:g} percentage points (vibration improvements), "
            f"{DAMPING_TOLERANCE:g} (damping ratio), {MOTION_TIME_TOLERANCE:g} point (motion time increase) "
            "or 2 % (a1); for the improvements, 'direction reproduced' when at least the sign agrees.",
        ),
        ("list", items),
    ]


OPTIMIZER_COLUMNS = (
    "quantity",
    "paper (tau = 0.05 s)",
    "this model: tau = 0.05 s",
    "this model: optimum",
    "difference (optimum - tau = 0.05 s)",
    "reason",
)
OPTIMIZER_TABLE = "Table 8:"


def _of(summary: shaping.Summary | None, name: str) -> float | None:
    return None if summary is None else getattr(summary, name)


def _percent(fraction: float | None) -> float | None:
    return None if fraction is None else 100.0 * fraction


def _relative(new: float | None, old: float | None) -> str:
    if new is None or old is None or old == 0:
        return "n/a"
    return f"{100 * (new / old - 1):+.1f} %"


def _compared(new: float | None, old: float | None) -> str:
    """A vibration ``new`` against ``old``: 'better than', 'as good as' or 'worse than'."""
    if new is None or old is None:
        return "not comparable with"
    return "better than" if new < old else ("as good as" if new == old else "worse than")


def _search_text(config: Configuration, study: shaping.Study) -> str:
    """What the optimizer ran, in words."""
    search = "`robotrack optimize --quick`'s" if config.optimizer == "quick" else "`robotrack optimize`'s"
    rounds = (
        (1 if config.optimizer == "quick" else 2)
        if config.optimizer_refinements is None
        else config.optimizer_refinements
    )
    n = len(study.variants)
    plants_text = (
        "on the nominal plant only"
        if n == 1
        else f"each on the nominal plant and the {n - 1} corners of a1, a2 and friction "
        f"+-{100 * study.uncertainty:g} %"
    )
    return (
        f"{search} search: the grid around the closed loop's mode and "
        f"{rounds} refinement round{'' if rounds == 1 else 's'}, {len(study.summaries[''])} candidates "
        f"{plants_text}; {study.runs} co-simulations ({study.failed} failed) in {study.elapsed:.1f} s on "
        f"{study.where}"
    )


def _added(summary: shaping.Summary | None) -> float | None:
    """Added commanded time per move over the raw S-curve [s]."""
    if summary is None or summary.motion_time is None or summary.motion_time_increase is None:
        return None
    return summary.motion_time - summary.motion_time / (1.0 + summary.motion_time_increase)


def optimizer_table(data: Reproduction) -> Table:
    """Table 8: the optimum against the paper's tau = 0.05 s, on the paper's metrics (motion 0)."""
    config, study = data.config, data.study
    motion = config.motions[0]
    paper, optimum = study.paper(""), study.optimum("")
    count = data.plant_parameters["servo"]["travel_per_count"]
    (p1, p2), _ = PAPER_TABLE_III["AC smoother"]
    n = len(study.variants)
    over = (
        "the nominal plant only in this configuration"
        if n == 1
        else f"worst case over the {n} plant variants"
    )

    def mm(summary, name):
        return _mm(_of(summary, name))

    def vibration_row(quantity, name, paper_text, reason):
        a, b = mm(paper, name), mm(optimum, name)
        return (quantity, paper_text, fmt(a, 3), fmt(b, 3), difference(b, a, 3), reason)

    t_paper, t_optimum = _of(paper, "motion_time"), _of(optimum, "motion_time")
    raw = None if t_paper is None or paper.motion_time_increase is None else t_paper - _added(paper)
    i_paper, i_optimum = (
        _percent(_of(paper, "motion_time_increase")),
        _percent(_of(optimum, "motion_time_increase")),
    )
    a_paper, a_optimum = _added(paper), _added(optimum)
    loss_paper = (
        (None, None)
        if a_paper is None
        else throughput_loss(a_paper, config.wafers_per_hour, config.moves_per_wafer)
    )
    loss_optimum = (
        (None, None)
        if a_optimum is None
        else throughput_loss(a_optimum, config.wafers_per_hour, config.moves_per_wafer)
    )
    paper_added = PAPER_THROUGHPUT_SECONDS / PAPER_WAFERS_PER_HOUR
    rows = [
        (
            "command shaper",
            "first-order smoother, tau = 0.05 s, chosen by hand",
            paper.candidate.label() if paper else "n/a (not evaluated)",
            optimum.candidate.label() if optimum else "n/a (none within the bound)",
            "n/a",
            f"the least worst-case residual vibration within +{100 * study.bound:g} % commanded motion time "
            f"({len(study.summaries[''])} candidates; smoother, ZV, ZVD)",
        ),
        vibration_row(
            "residual vibration peak-to-peak on the encoder, nominal plant [mm]",
            "vibration",
            f"{quote(p1)} / {quote(p2)} (Table III, track 1 / 2)",
            f"over {DEFAULT_WINDOW:g} s from completion (SPEC section 5), quantised: 1 count = "
            f"{fmt(count * MM, 3)} mm; the paper's laser read the end-effector (Table 4)",
        ),
        vibration_row(
            f"residual vibration peak-to-peak on the encoder, {over} [mm]",
            "worst_vibration",
            "not stated",
            "what the optimizer minimises"
            + (
                ""
                if n == 1
                else f": the largest over the nominal plant and the corners of a1, a2 and friction "
                f"+-{100 * study.uncertainty:g} %"
            ),
        ),
        vibration_row(
            f"residual vibration peak-to-peak of the plant's continuous position, {over} [mm]",
            "worst_plant_vibration",
            "not stated",
            "not quantised: breaks the encoder's ties",
        ),
        (
            "commanded motion time [s]",
            "not stated",
            fmt(t_paper, 4),
            fmt(t_optimum, 4),
            difference(t_optimum, t_paper, 3),
            "the command alone: the same on every plant variant; complete within one encoder count of "
            "the target (SPEC section 5), as in Table 5",
        ),
        (
            f"commanded motion time increase over the raw S-curve ({fmt(raw, 4)} s) [%]",
            quote(PAPER_MOTION_TIME_INCREASE),
            fmt(i_paper, 3),
            fmt(i_optimum, 3),
            difference(i_optimum, i_paper, 3, relative=False),
            f"the optimizer's bound is the paper's +{quote(PAPER_MOTION_TIME_INCREASE)} %; the smoother's "
            "exponential tail costs tau = 0.05 s far more (Table 6)",
        ),
        (
            "added time per move [s]",
            f"{fmt(paper_added, 3)} ({quote(PAPER_THROUGHPUT_SECONDS)} s/h / {quote(PAPER_WAFERS_PER_HOUR)})",
            fmt(a_paper, 3),
            fmt(a_optimum, 3),
            difference(a_optimum, a_paper, 3),
            "commanded motion time less the raw S-curve's",
        ),
        (
            f"throughput loss at {config.wafers_per_hour:g} wafers/h, {config.moves_per_wafer} move(s) per "
            "wafer [s/h]",
            quote(PAPER_THROUGHPUT_SECONDS),
            fmt(loss_paper[0], 3),
            fmt(loss_optimum[0], 3),
            difference(loss_optimum[0], loss_paper[0], 3),
            "follows from the added time",
        ),
        (
            "throughput loss [%]",
            quote(PAPER_THROUGHPUT_LOSS),
            fmt(loss_paper[1], 3),
            fmt(loss_optimum[1], 3),
            difference(loss_optimum[1], loss_paper[1], 3, relative=False),
            "of an hour",
        ),
    ]
    for suffix, description in study.tolerances.items():
        if not suffix:
            continue
        counts = suffix.removeprefix("_tol")
        paper_n, optimum_n = study.paper(suffix), study.optimum(suffix)
        label = optimum_n.candidate.label() if optimum_n else "none within the bound"
        a, b = mm(paper_n, "worst_vibration"), mm(optimum_n, "worst_vibration")
        rows.append(
            (
                f"within {counts} counts: residual vibration on the encoder, {over} [mm] (optimum at "
                f"this tolerance: {label})",
                "not stated",
                fmt(a, 3),
                fmt(b, 3),
                difference(b, a, 3),
                "a looser completion starts the window while the command still approaches: the approach "
                "enters the peak-to-peak",
            )
        )
        a = _percent(_of(paper_n, "motion_time_increase"))
        b = _percent(_of(optimum_n, "motion_time_increase"))
        rows.append(
            (
                f"within {counts} counts: commanded motion time increase [%]",
                "not stated",
                fmt(a, 3),
                fmt(b, 3),
                difference(b, a, 3, relative=False),
                f"completion {description}",
            )
        )
    return Table(
        f"{OPTIMIZER_TABLE} the optimum against the paper's tau = 0.05 s on {motion.label}, on the "
        "paper's metrics",
        OPTIMIZER_COLUMNS,
        tuple(rows),
    )


SHAPED_COLUMNS = (
    "command",
    "role",
    "commanded motion time, trajectory alone [s]",
    "commanded motion time, co-simulated [s]",
    "increase [%]",
    "residual vibration nominal / worst [mm]",
    "worst, plant position [mm]",
)


def shaped_command_rows(data: Reproduction) -> list[tuple[shaping.Summary, Result, str]]:
    """The commands section 5 compares: raw S-curve, tau = 0.05 s and each shaper's best."""
    study = data.study
    summaries, optimum = study.summaries[""], study.optimum("")
    chosen = []
    raw = shaping.reference(summaries, shaping.Candidate("none"))
    if raw is not None and 0.0 in data.commands:
        chosen.append((raw, data.commands[0.0], "no shaping"))
    paper = study.paper("")
    if paper is not None and shaping.PAPER_TAU in data.commands:
        chosen.append((paper, data.commands[shaping.PAPER_TAU], "the paper's"))
    for shaper, (summary, command) in data.shaped_commands.items():
        if summary.candidate in {c[0].candidate for c in chosen}:
            continue
        if optimum is not None and summary.candidate == optimum.candidate:
            role = "OPTIMUM"
        elif shaping.feasible(summary, study.objective, study.bound, study.rank_by):
            role = f"best {shaper} within the bound"
        else:
            role = f"{shaper} of least vibration, outside the bound"
        chosen.append((summary, command, role))
    return chosen


def optimizer_section(data: Reproduction) -> list[Block]:
    """Section 5: the optimizer's answer to the paper's open question, against tau = 0.05 s."""
    config, study = data.config, data.study
    blocks: list[Block] = [("h2", "5. The paper's open question: the optimal shaper against tau = 0.05 s")]
    intro = (
        "The paper chose tau = 0.05 s by hand and calls a systematic design of the smoother an interesting "
        "research topic. `robotrack optimize` answers it (docs/sweeps.md): it searches the first-order "
        "smoother, ZV and ZVD input shapers for the least worst-case residual vibration within a bound on "
        "the commanded motion time increase, robust over the plant's uncertainty. "
    )
    if study is None:
        why = (
            f"the optimizer failed: {data.optimizer_error}"
            if data.optimizer_error
            else f"not run in this configuration (optimizer = {config.optimizer!r}); `robotrack reproduce "
            "--optimizer quick` or `robotrack optimize --quick` gives it"
        )
        blocks.append(("p", intro + f"Here: {why}."))
        return blocks
    motion = config.motions[0]
    blocks.append(
        (
            "p",
            intro + f"Here it ran through its Python API (`orchestrator.sweep.optimize`) on {motion.label}, "
            f"original gains, at each candidate: {_search_text(config, study)}. Closed loop's mode (python-"
            f"control): {study.mode.frequency:.2f} rad/s, zeta {study.mode.damping:.4f} sampled. Its table "
            "went to a temporary folder: every number below was computed for this report.",
        )
    )
    blocks.append(("table", optimizer_table(data)))
    paper, optimum = study.paper(""), study.optimum("")
    if paper is not None and optimum is not None and paper.complete:
        seconds = [
            throughput_loss(_added(s), config.wafers_per_hour, config.moves_per_wafer)[0]
            for s in (paper, optimum)
        ]
        summary = (
            f"On the paper's own metrics, the optimum ({optimum.candidate.label()}) against tau = 0.05 s: "
            f"residual vibration on the encoder {fmt(_mm(paper.vibration), 3)} -> "
            f"{fmt(_mm(optimum.vibration), 3)} mm on the nominal plant "
            f"({_relative(optimum.vibration, paper.vibration)}) and {fmt(_mm(paper.worst_vibration), 3)} -> "
            f"{fmt(_mm(optimum.worst_vibration), 3)} mm in the worst case "
            f"({_relative(optimum.worst_vibration, paper.worst_vibration)}); commanded motion time "
            f"{fmt(paper.motion_time, 4)} -> {fmt(optimum.motion_time, 4)} s "
            f"({_relative(optimum.motion_time, paper.motion_time)}), an increase over the raw S-curve of "
            f"{100 * optimum.motion_time_increase:+.2f} % instead of {100 * paper.motion_time_increase:+.2f} "
            f"% (the paper: +{quote(PAPER_MOTION_TIME_INCREASE)} %); throughput loss at "
            f"{config.wafers_per_hour:g} wafers/h {fmt(seconds[1], 3)} instead of {fmt(seconds[0], 3)} s/h "
            f"(the paper: {quote(PAPER_THROUGHPUT_SECONDS)} s/h). In short, in the worst case over the "
            f"plants the optimum is {_compared(optimum.worst_vibration, paper.worst_vibration)} tau = 0.05 s "
            "on the encoder and "
            f"{_compared(optimum.worst_plant_vibration, paper.worst_plant_vibration)} it on the plant's "
            f"continuous position, with a command {fmt(paper.motion_time - optimum.motion_time, 3)} s "
            "shorter. The encoder resolves one count, "
            f"{fmt(data.plant_parameters['servo']['travel_per_count'] * MM, 3)} mm: below three counts its "
            "vibration is a count of counts, hence the plant's continuous position beside it."
        )
        if len(study.variants) == 1 or config.optimizer_refinements == 0:
            summary += (
                " This configuration runs a tiny search (no refinement"
                + (", the nominal plant only" if len(study.variants) == 1 else "")
                + "): its optimum shows the method, not the answer; `robotrack reproduce` runs the quick "
                "search, `--optimizer full` the full one."
            )
        blocks.append(("p", summary))
    elif optimum is None:
        blocks.append(("p", "No candidate satisfies the bound: see the trade-off below for what each costs."))
    rows = []
    for summary, command, role in shaped_command_rows(data):
        alone = command_completion(command, data.plant_parameters["servo"]["travel_per_count"])
        rows.append(
            (
                summary.candidate.label(),
                role,
                fmt(alone, 4, "never completed"),
                fmt(summary.motion_time, 4),
                fmt(_percent(summary.motion_time_increase), 3),
                f"{fmt(_mm(summary.vibration), 3)} / {fmt(_mm(summary.worst_vibration), 3)}",
                fmt(_mm(summary.worst_plant_vibration), 3),
            )
        )
    blocks.append(
        (
            "table",
            Table(
                f"Detail: the shaped and the smoothed commands on {motion.label}",
                SHAPED_COLUMNS,
                tuple(rows),
                detail=True,
            ),
        )
    )
    blocks.append(
        (
            "image",
            (
                f"The shaped (ZV, ZVD) and the smoothed commands on {motion.label}",
                "figures/shaped_command.png",
            ),
        )
    )
    blocks.append(("p", "The optimizer's own report (`Study.report`, as `robotrack optimize` prints it):"))
    blocks.append(("code", "\n".join(study.report())))
    blocks.append(
        (
            "image",
            (
                "The trade-off: worst-case residual vibration against the motion time increase",
                "figures/optimize.png",
            ),
        )
    )
    return blocks


def report_blocks(data: Reproduction) -> list[Block]:
    """The whole report as blocks (rendered to Markdown and HTML alike)."""
    import control
    import fmpy

    when = datetime.fromtimestamp(data.started, tz=UTC).strftime("%Y-%m-%d %H:%M UTC")
    following = {
        c.label: max((r.peak_following_error for r in data.select("rigid", c.label)), default=None)
        for c in data.config.cases
    }
    blocks: list[Block] = [
        ("h1", "Industrial robot track: the paper reproduced"),
        (
            "p",
            (
                "Tao, Zhang, Ma, Yun, 'Industrial robot track modeling and vibration suppression', "
                f"reproduced on robotrack {__version__}'s FMUs by `robotrack reproduce` on {when}, in "
                f"{data.elapsed:.1f} s (python-control {control.__version__}, fmpy {fmpy.__version__}, numpy "
                f"{np.__version__}). Every number in a 'this model' column was computed while this report "
                "was made; the 'paper' columns quote the paper. Paper units (lb.in, in) where the paper "
                "uses them, mm for vibrations."
            ),
        ),
    ]
    blocks += _parameters_section(data)
    blocks += analysis_section(data.chain, following, data.plant_parameters["servo"]["travel_per_count"])
    blocks += experiments_section(data)
    if "compliant" not in {p.key for p in plants(data.config)}:
        blocks.append(
            ("p", "The compliant belt/arm plant is not built in: the rigid model's amplitudes stand alone.")
        )
    else:
        modes = compliant_modes(data.compliant_parameters)
        org = _mean(r.vibration for r in data.select("rigid", data.config.cases[0].label))
        counts = None if org is None else org / data.plant_parameters["servo"]["travel_per_count"]
        blocks.append(("h3", "The rigid model's amplitudes and the compliant plant"))
        blocks.append(
            (
                "p",
                (
                    "The rigid model cannot give the paper's absolute amplitudes: the paper's laser "
                    "measured the robot's end-effector, which swings on the arm and belt, while a rigid "
                    f"track only shows the servo's own ringing at the encoder ({fmt(counts, 3)} counts "
                    "peak-to-peak on average for ORG). The compliant plant adds an arm mode and a belt mode "
                    f"with assumed stiffnesses (arm {fmt(modes['arm'][0], 3)} Hz at damping ratio "
                    f"{fmt(modes['arm'][1], 2)} on a held platform, belt {fmt(modes['belt'][0], 3)} Hz at "
                    f"{fmt(modes['belt'][1], 2)} with the motor held; not identified, not tuned): its "
                    "end-effector rows in Table 4 are what such a plant gives, not a reproduction of the "
                    "paper's track."
                ),
            )
        )
    blocks += _claims_section(data)
    blocks += optimizer_section(data)
    return blocks


# --- rendering -----------------------------------------------------------------------------------


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown (headings, paragraphs, lists, code, images, pipe tables)."""
    out = []
    for kind, payload in blocks:
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + payload)
        elif kind == "p":
            out.append(payload)
        elif kind == "list":
            out.append("\n".join(f"- {item}" for item in payload))
        elif kind == "code":
            out.append(f"```\n{payload}\n```")
        elif kind == "image":
            alt, src = payload
            out.append(f"![{alt}]({src})")
        elif kind == "table":
            table: Table = payload
            lines = [
                f"**{table.title}**",
                "",
                "| " + " | ".join(_cell(c) for c in table.columns) + " |",
                "|" + "|".join("---" for _ in table.columns) + "|",
            ]
            lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in table.rows]
            out.append("\n".join(lines))
        else:
            raise ValueError(f"unknown block kind {kind!r}")
    return "\n\n".join(out) + "\n"


def _inline(text: str) -> str:
    text = html.escape(text, quote=False)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)


_STYLE = (
    "body{font-family:sans-serif;max-width:75em;margin:2em auto;padding:0 1em;line-height:1.4}"
    "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:90%}"
    "th,td{border:1px solid #bbb;padding:0.25em 0.5em;vertical-align:top;text-align:left}"
    "th{background:#eee}caption{font-weight:bold;text-align:left;padding:0.3em 0}"
    "img{max-width:100%}figure{margin:1em 0}"
)


def render_html(blocks: Sequence[Block], title: str = "robotrack reproduce") -> str:
    """The same blocks as a standalone HTML page."""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
    ]
    for kind, payload in blocks:
        if kind in ("h1", "h2", "h3"):
            out.append(f"<{kind}>{_inline(payload)}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{_inline(payload)}</p>")
        elif kind == "list":
            out.append("<ul>" + "".join(f"<li>{_inline(item)}</li>" for item in payload) + "</ul>")
        elif kind == "code":
            out.append(f"<pre><code>{html.escape(payload)}</code></pre>")
        elif kind == "image":
            alt, src = payload
            out.append(
                f'<figure><img src="{html.escape(src)}" alt="{html.escape(alt)}">'
                f"<figcaption>{html.escape(alt)}</figcaption></figure>"
            )
        elif kind == "table":
            table: Table = payload
            head = "".join(f"<th>{_inline(c)}</th>" for c in table.columns)
            body = "".join(
                "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>" for row in table.rows
            )
            out.append(
                f"<table><caption>{_inline(table.title)}</caption><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
            )
        else:
            raise ValueError(f"unknown block kind {kind!r}")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


# --- figures -------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLOURS = {"ORG": "tab:red", "New PID": "tab:blue", "AC smoother": "tab:green"}


def write_figures(data: Reproduction, folder: Path) -> dict[str, Path]:
    """Draw every figure of the report into ``folder`` (atomically); return name -> path."""
    plt = _pyplot()
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, draw in (
        ("root_locus", _figure_root_locus),
        ("step_response", _figure_step_response),
        ("commanded_vs_measured", _figure_moves),
        ("residual_vibration", _figure_residual),
        ("acceleration_smoother", _figure_smoother),
        ("breakaway", _figure_breakaway),
        ("constant_speed", _figure_constant_speed),
        ("motion_time", _figure_motion_time),
    ):
        figure = draw(plt, data)
        paths[name] = save_figure(figure, folder / f"{name}.png")
        plt.close(figure)
    if data.study is not None:
        figure = _figure_shaped_commands(plt, data)
        paths["shaped_command"] = save_figure(figure, folder / "shaped_command.png")
        plt.close(figure)
        paths["optimize"] = data.study.plot(folder / "optimize.png")
    return paths


SHAPER_COLOURS = {"none": "black", "smoother": "tab:blue", "zv": "tab:orange", "zvd": "tab:green"}


def _figure_shaped_commands(plt, data: Reproduction):
    figure, axes = plt.subplots(3, 1, figsize=(10, 10), constrained_layout=True, sharex=True)
    motion = data.config.motions[0]
    target = motion.start + motion.distance
    count = data.plant_parameters["servo"]["travel_per_count"]
    ends = []
    for summary, command, role in shaped_command_rows(data):
        candidate = summary.candidate
        paper = role == "the paper's"
        colour = "tab:red" if paper else SHAPER_COLOURS.get(candidate.shaper, "grey")
        end = command_completion(command, count)
        if end is not None:
            ends.append(end + command.parameters["trajectory"]["move_start"])
        label = f"{candidate.label()} ({role}): {fmt(end, 4, 'never completes')} s"
        t = command.time
        for axis, values, scale in (
            (axes[0], command["trajectory.acceleration"], 1 / INCH),
            (axes[1], command["trajectory.velocity"], 1 / INCH),
            (axes[2], command["trajectory.position"] - target, MM),
        ):
            axis.plot(t, values * scale, color=colour, lw=1.8 if role == "OPTIMUM" else 1.1, label=label)
    axes[2].axhspan(-count * MM, count * MM, color="0.85")
    axes[2].set_ylim(-0.5, 0.1)
    if ends:
        axes[0].set_xlim(-0.02, max(ends) + 0.1)
    axes[0].set(ylabel="a [in/s^2]", title=f"Commands on {motion.label}: shaped (ZV, ZVD) and smoothed")
    axes[1].set(ylabel="v [in/s]")
    axes[2].set(
        xlabel="time [s]",
        ylabel="x - target [mm]",
        title="The approach to the target (grey: within one encoder count)",
    )
    for axis in axes:
        axis.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    return figure


def _figure_root_locus(plt, data: Reproduction):
    chain, n = data.chain, data.config.locus_points
    figure, axes = plt.subplots(1, 2, figsize=(12, 5.5), constrained_layout=True)
    wn = an.closed_loop(an.ORIGINAL, chain).natural_frequency
    for axis, vary, values in (
        (axes[0], "kp", np.geomspace(1.0, 3200.0, n)),
        (axes[1], "kd", np.geomspace(0.01, 20.0, n)),
    ):
        loci = [
            (an.ORIGINAL, False, "-", "k", "continuous"),
            (an.ORIGINAL, True, ":", "0.4", "sampled, ln(z)/T"),
        ]
        if vary == "kp":
            loci.append((an.RETUNED, False, "--", "tab:blue", "continuous, KD 1.92"))
        for gains, sampled, style, colour, label in loci:
            locus = an.root_locus(vary, values, gains, chain, sampled)
            s = an.s_plane(locus.loci, chain.sample_time if sampled else None)
            for k in range(s.shape[1]):
                axis.plot(
                    s[:, k].real, s[:, k].imag, style, color=colour, lw=1, label=label if k == 0 else None
                )
        for gains, marker, colour, label in (
            (an.ORIGINAL, "s", "red", "original"),
            (an.RETUNED, "D", "blue", "KD doubled"),
        ):
            poles = an.closed_loop(gains, chain).poles
            axis.plot(
                poles.real,
                poles.imag,
                marker,
                color=colour,
                ms=8,
                mfc="none",
                mew=2,
                label=f"{label} (KP {gains.kp:g}, KD {gains.kd:g})",
            )
        radius = 3.0 * wn
        for zeta, ls in ((PAPER.damping_ratio, "--"), (an.CRITICAL_DAMPING, "-.")):
            angle = math.acos(zeta)
            axis.plot(
                [0, -radius * math.cos(angle)],
                [0, radius * math.sin(angle)],
                ls,
                color="tab:orange",
                lw=1,
                label=f"zeta = {zeta:.3g}",
            )
            axis.plot(
                [0, -radius * math.cos(angle)], [0, -radius * math.sin(angle)], ls, color="tab:orange", lw=1
            )
        axis.set(
            xlim=(-2.2 * wn, 0.4 * wn),
            ylim=(-2.2 * wn, 2.2 * wn),
            xlabel="Re(s) [1/s]",
            ylabel="Im(s) [rad/s]",
            title=f"root locus over {vary.upper()} ({values[0]:g} to {values[-1]:g}), galil",
        )
        axis.axhline(0, color="0.8", lw=0.5)
        axis.axvline(0, color="0.8", lw=0.5)
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8, loc="lower left")
    return figure


def _figure_step_response(plt, data: Reproduction):
    import control

    chain = data.chain
    figure, axis = plt.subplots(figsize=(9, 5), constrained_layout=True)
    time = np.arange(0, 0.2, chain.sample_time)
    limits = tuning_limits(chain)
    cases = [
        (an.ORIGINAL, "galil KD 0.96 (original)"),
        (an.RETUNED, "galil KD 1.92 (retuned)"),
        (replace(an.ORIGINAL, convention="textbook"), "textbook KD 0.96"),
    ]
    if limits["kd_critical_sampled"] is not None:
        cases.append(
            (
                replace(an.ORIGINAL, kd=limits["kd_critical_sampled"]),
                f"galil KD {fmt(limits['kd_critical_sampled'])} (zeta 0.707)",
            )
        )
    for gains, label in cases:
        loop = control.feedback(an.loop_transfer_function(gains, chain, sampled=True), 1)
        response = control.step_response(loop, T=time)
        zeta = an.closed_loop(gains, chain, sampled=True).damping_ratio
        axis.step(
            response.time, np.squeeze(response.outputs), where="post", label=f"{label}: zeta {zeta:.3f}"
        )
    axis.set(
        xlabel="time [s]",
        ylabel="encoder counts per count commanded",
        title=f"Closed-loop step response, linear sampled model (T = {chain.sample_time * 1e3:g} ms)",
    )
    axis.grid(True, alpha=0.3)
    axis.legend()
    return figure


def _case_labels(data):
    return [c.label for c in data.config.cases]


def _figure_moves(plt, data: Reproduction):
    figure, (top, middle, bottom) = plt.subplots(3, 1, figsize=(11, 11), constrained_layout=True)
    motion = data.config.motions[0]
    ends = []
    for label in _case_labels(data):
        result = data.figure_results.get(("rigid", label))
        if result is None:
            continue
        travel = result.parameters["servo"]["travel_per_count"]
        target = motion.start + motion.distance
        colour = COLOURS.get(label)
        measured = result["servo.encoder_counts"] * travel
        top.plot(
            result.time,
            result["trajectory.position"] * MM,
            "--",
            color=colour,
            lw=1,
            label=f"{label}: command",
        )
        top.plot(
            result.time[1:], measured[1:] * MM, color=colour, lw=1.3, label=f"{label}: measured (encoder)"
        )
        middle.plot(result.time, (result["trajectory.position"] - target) * MM, "--", color=colour, lw=1)
        middle.plot(result.time[1:], (measured[1:] - target) * MM, color=colour, lw=1.3, label=label)
        bottom.plot(
            result.time[1:], result["servo.error_counts"][1:] * travel * MM, color=colour, lw=1, label=label
        )
        run = next(r for r in data.runs if r.plant == "rigid" and r.case == label and r.motion == motion)
        if run.metrics.completion_time is not None:
            ends.append(run.metrics.completion_time)
    if ends:
        middle.set_xlim(min(ends) - 0.25, max(ends) + 0.4)
        middle.set_ylim(-1.0, 1.0)
        bottom.set_xlim(top.get_xlim()[0], max(ends) + 0.4)
        top.set_xlim(bottom.get_xlim())
    top.set(
        ylabel="track position [mm]",
        title=f"Commanded (dashed) vs measured position, {motion.label}, rigid plant",
    )
    middle.set(ylabel="position - target [mm]", title="The approach to the target (dashed: command)")
    bottom.set(xlabel="time [s]", ylabel="following error [mm]", title="Following error (command - encoder)")
    for axis in (top, middle, bottom):
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
    middle.set_xlabel("time [s]")
    return figure


def _figure_residual(plt, data: Reproduction):
    variants = [p for p in plants(data.config) if p.key != "friction"]
    figure, axes = plt.subplots(
        len(variants), 1, figsize=(11, 4 * len(variants)), constrained_layout=True, squeeze=False
    )
    window = data.config.window
    for axis, plant in zip(axes[:, 0], variants, strict=True):
        for label in _case_labels(data):
            result = data.figure_results.get((plant.key, label))
            if result is None:
                continue
            run = next(
                r
                for r in data.runs
                if r.plant == plant.key and r.case == label and r.motion == data.config.motions[0]
            )
            if run.metrics.completion_time is None:
                continue
            move = result.parameters["trajectory"]
            target = move["start_position"] + move["distance"]
            travel = result.parameters["servo"]["travel_per_count"]
            signal = (
                result["servo.encoder_counts"] * travel
                if plant.measured == "encoder"
                else result[plant.measured]
            )
            after = (result.time >= run.metrics.completion_time) & (
                result.time <= run.metrics.completion_time + window + 1e-9
            )
            axis.plot(
                result.time[after] - run.metrics.completion_time,
                (signal[after] - target) * MM,
                color=COLOURS.get(label),
                lw=1.2,
                label=f"{label}: {fmt(_mm(run.vibration), 3)} mm peak-to-peak",
            )
        axis.set(
            xlabel="time after motion completion [s]",
            ylabel="measured - target [mm]",
            xlim=(0, window),
            title=f"Residual vibration, {data.config.motions[0].label}, {plant.label}",
        )
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
    return figure


def _figure_smoother(plt, data: Reproduction):
    smoothed_tau = max(data.commands)
    figure, axes = plt.subplots(4, 1, figsize=(10, 10), constrained_layout=True, sharex=True)
    for tau, style in ((0.0, "-"), (smoothed_tau, "-")):
        command = data.commands[tau]
        t = command.time
        acceleration = command["trajectory.acceleration"]
        jerk = np.diff(acceleration, prepend=acceleration[0]) / np.diff(t, prepend=t[0] - (t[1] - t[0]))
        label = "S-curve (no smoother)" if tau == 0 else f"with the smoother, tau = {tau:g} s"
        colour = "tab:red" if tau == 0 else "tab:green"
        for axis, values, unit in zip(
            axes,
            (jerk, acceleration, command["trajectory.velocity"], command["trajectory.position"]),
            ("j [in/s^3]", "a [in/s^2]", "v [in/s]", "x [in]"),
            strict=True,
        ):
            axis.plot(t, values / INCH, style, color=colour, lw=1.2, label=label)
            axis.set_ylabel(unit)
            axis.grid(True, alpha=0.3)
    end = command_completion(data.commands[smoothed_tau], data.plant_parameters["servo"]["travel_per_count"])
    if end is not None:
        axes[0].set_xlim(-0.02, end + 0.2)
    axes[0].set_title(
        "Third-order trajectory generator and the acceleration smoother (the paper's Figure 10)"
    )
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    return figure


def _figure_breakaway(plt, data: Reproduction):
    figure, axis = plt.subplots(figsize=(10, 5), constrained_layout=True)
    for direction, colour, label, paper in (
        (1, "tab:blue", "forward", PAPER.friction_forward),
        (-1, "tab:red", "backward", PAPER.friction_backward),
    ):
        points = [p for p in data.breakaway if p.direction == direction and p.torque is not None]
        x = [p.position / INCH for p in points]
        y = [abs(p.torque) / LB_IN for p in points]
        if y:
            axis.plot(x, y, "o-", color=colour, label=f"{label}: breakaway torque (mean {np.mean(y):.3f})")
            axis.axhline(np.mean(y), color=colour, lw=1, ls=":")
        axis.axhline(paper, color=colour, lw=1, ls="--", label=f"{label}: paper's average {paper:g}")
    axis.set(
        xlabel="track location [in]",
        ylabel="static friction [lb.in]",
        title="Breakaway test along the track, simulated through the FMUs (the paper's Figure 4)",
    )
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    return figure


def _figure_constant_speed(plt, data: Reproduction):
    figure, axis = plt.subplots(figsize=(10, 5), constrained_layout=True)
    for run, colour in zip(data.constant_speed, ("tab:blue", "tab:red"), strict=False):
        result = run.result
        travel = result.parameters["servo"]["travel_per_count"]
        origin = round(result.parameters["trajectory"]["start_position"] / travel)
        counts = run.direction * (result["servo.encoder_counts"][1:] - origin)
        torque = run.direction * result["servo.torque"][1:] / LB_IN  # driving torque, both directions
        name = "forward" if run.direction > 0 else "backward"
        axis.plot(counts, torque, color=colour, lw=0.3, alpha=0.4)
        smooth = np.convolve(torque, np.ones(50) / 50, mode="same")  # 50 ms running mean
        axis.plot(
            counts,
            smooth,
            color=colour,
            lw=1.5,
            label=f"{name}: 50 ms running mean; {abs(run.mean_torque) / LB_IN:.3f} lb.in over the window",
        )
    window = data.config.constant_speed_window
    axis.axvspan(*window, color="0.85", label=f"averaging window {window[0]:g}-{window[1]:g} counts")
    axis.set(
        xlabel="encoder counts from the start",
        ylabel="motor torque in the direction of motion [lb.in]",
        title=f"Constant-speed test at {data.config.constant_speed:g} counts/s (the paper's Figure 5)",
    )
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    return figure


def _figure_motion_time(plt, data: Reproduction):
    figure, axis = plt.subplots(figsize=(9, 5), constrained_layout=True)
    raw, smoothed = data.commands[0.0], data.commands[max(data.commands)]
    count = data.plant_parameters["servo"]["travel_per_count"]
    tolerances = np.geomspace(1, max(data.config.tolerances), 40)
    increase = []
    for tolerance in tolerances:
        t0, t1 = command_completion(raw, tolerance * count), command_completion(smoothed, tolerance * count)
        increase.append(np.nan if t0 is None or t1 is None else 100 * (t1 / t0 - 1))
    axis.semilogx(
        tolerances * count * MM, increase, "o-", ms=3, label=f"this model, {data.config.motions[0].label}"
    )
    axis.axhline(PAPER_MOTION_TIME_INCREASE, color="tab:red", ls="--", label="paper: +3.45 %")
    t_raw = command_completion(raw, count)
    if t_raw:
        tau = max(data.commands)
        axis.axhline(
            100 * tau / t_raw, color="0.4", ls=":", label=f"mean delay tau / T = {100 * tau / t_raw:.2f} %"
        )
    axis.set(
        xlabel="completion tolerance [mm]",
        ylabel="commanded motion time increase [%]",
        title="The smoother's motion time increase depends on the completion tolerance",
    )
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    return figure


# --- writing the report and the command ----------------------------------------------------------


def check_output_folder(out: Path) -> str:
    """'' if ``out`` can take the report, else the message the user sees."""
    if out.exists() and not out.is_dir():
        return f"--out {out}: is a file, not a folder; give a folder for report.md, report.html and figures/"
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                return f"--out {out}: {parent} is a file, so the folder cannot be created"
            if not out.exists() and not os.access(parent, os.W_OK | os.X_OK):
                return f"--out {out}: cannot create it, {parent} is not writable"
            break
    if out.exists() and not os.access(out, os.W_OK | os.X_OK):
        return f"--out {out}: the folder is not writable"
    return ""


def write_report(data: Reproduction, out: Path) -> dict[str, Path]:
    """Write the figures, ``report.md`` and (last) ``report.html`` into ``out``; return their paths."""
    problem = check_output_folder(out)
    if problem:
        raise ValueError(problem)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_figures(data, out / "figures")
    blocks = report_blocks(data)
    paths["report.md"] = write_text(out / "report.md", render_markdown(blocks))
    paths["report.html"] = write_text(
        out / "report.html", render_html(blocks, "robotrack reproduce: the paper")
    )
    return paths


MAIN_TABLES = ("Table 2:", "Table 4:", "Table 5:", OPTIMIZER_TABLE)


def main_tables(blocks: Sequence[Block]) -> str:
    """The damping ratios, Table III side by side, the motion time table and (if the optimizer ran)
    the optimum against tau = 0.05 s, as Markdown."""
    chosen = [b for b in blocks if b[0] == "table" and b[1].title.startswith(MAIN_TABLES)]
    return render_markdown(chosen)


def _command_reproduce(args) -> int:
    out = Path(args.out)
    problem = check_output_folder(out)
    if problem:
        print(f"robotrack reproduce: error: {problem}", file=sys.stderr)
        return 2
    config = FULL if args.optimizer is None else replace(FULL, optimizer=args.optimizer)
    from tqdm import tqdm

    bar = tqdm(total=simulation_count(config), desc="reproduce", unit="run", disable=None, file=sys.stderr)
    lock = threading.Lock()  # the optimizer's progress ticks from a thread

    def tick(label: str):
        with lock:
            if bar.n >= bar.total:  # the optimizer's refinement rounds are an estimate
                bar.total = bar.n + 1
            bar.set_postfix_str(label[:60], refresh=False)
            bar.update(1)

    try:
        data = reproduce(config, progress=tick)
        bar.total = bar.n
        bar.set_postfix_str("figures and report")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            print(f"robotrack reproduce: error: --out {out}: {error.strerror}", file=sys.stderr)
            return 2
        paths = write_report(data, out)
    finally:
        bar.close()
    print(main_tables(report_blocks(data)))
    print(
        f"report: {paths['report.md']} and {paths['report.html']} ({len(paths) - 2} figures in "
        f"{out / 'figures'}), {data.elapsed:.1f} s of experiments"
    )
    return 0


def add_commands(subparsers) -> None:
    """Register ``robotrack reproduce`` (orchestrator.cli's COMMAND_MODULES)."""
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
    parser.set_defaults(handler=_command_reproduce)
