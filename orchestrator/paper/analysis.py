"""Parameter determination as the paper did it (section 3), and the analyses of its root cause.

- the inertia ``a1`` from Table I with eq. (4), the weight ``m`` turned into mass with
  g = 386.09 in/s^2 (SPEC section 1)::

      a1 = I0 + (I1 + I2) (r0/r1)^2 + (m/g) r2^2 (r0/r1)^2

- the breakaway test: the motor torque is ramped slowly until the track moves, at points along
  the track and in both directions; the static friction of a direction is the average. Here it
  is a simulated experiment through the FMUs: the servo chain with ``kp = kd = 0`` and a
  command held a fixed distance away is an integrator, so its DAC output (and the torque) rises
  by the same step every sample; the breakaway torque is the torque held over the first step
  after which the plant's speed is not zero;
- the constant-speed test: a slow move (5000 counts/s in the paper), the motor torque averaged
  over a stretch at constant speed (10000 to 12000 counts), minus the static friction, over the
  speed, gives ``a2`` (eq. 3 with ``theta'' = 0``,
  :func:`orchestrator.system.track.damping_from_constant_speed`).

The loop's linear model (poles, damping, root locus) is :mod:`orchestrator.measure.loop`.

Units: SI (kg.m^2, N.m.s/rad, N.m, rad, m, s); counts are dimensionless. The paper's units
(lb.in, in) only where a function says so (Table I, the paper's own figures).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..engine.master import Result
from ..engine.simulators import run_kept
from ..measure.loop import DEFAULT_CHAIN, Chain, chain_from_system, system_parameters
from ..system.description import Component, Experiment, System, default_system
from ..system.track import GRAVITY_IN, INCH, PAPER, TABLE_I, TableI

BREAKAWAY_OFFSET = 10000.0  # counts between the command and the track in the breakaway test


# --- parameter determination: arithmetic ---------------------------------------------------------


def inertia_from_table(table: TableI = TABLE_I, gravity: float = GRAVITY_IN) -> float:
    """``a1`` from Table I with eq. (4), in lb.in.s^2.

    Parameters
    ----------
    table
        The paper's Table I.
    gravity
        Standard gravity in in/s^2, to turn the weight (lb) into mass (lb.s^2/in).

    Returns
    -------
    float
        ``I0 + (I1 + I2)(r0/r1)^2 + (m/g) r2^2 (r0/r1)^2`` [lb.in.s^2].
    """
    ratio = (table.r0 / table.r1) ** 2
    return table.i0 + (table.i1 + table.i2) * ratio + table.weight / gravity * table.r2**2 * ratio


@dataclass(frozen=True)
class InertiaGap:
    """What Table I gives against what the paper prints, and what would close the gap alone."""

    computed: float  # lb.in.s^2, eq. (4) on Table I
    printed: float  # lb.in.s^2, the paper's a1
    weight_needed: float  # lb: the weight m that alone gives the printed a1
    r2_needed: float  # in: the radius r2 that alone gives it
    pulleys_unreduced: float  # lb.in.s^2: eq. (4) with I1 + I2 not reduced by (r0/r1)^2
    rotor_inertia_needed: float  # lb.in.s^2: the extra inertia on the motor shaft that closes it

    @property
    def relative(self) -> float:
        """(printed - computed) / computed."""
        return self.printed / self.computed - 1.0


def inertia_gap(table: TableI = TABLE_I, printed: float = PAPER.a1_direct) -> InertiaGap:
    """Quantify the gap between eq. (4) on Table I and the paper's printed ``a1`` (lb.in.s^2)."""
    computed = inertia_from_table(table)
    ratio = (table.r0 / table.r1) ** 2
    load = computed - table.i0 - (table.i1 + table.i2) * ratio  # the (m/g) r2^2 (r0/r1)^2 term
    needed_load = load + printed - computed
    return InertiaGap(
        computed=computed,
        printed=printed,
        weight_needed=table.weight * needed_load / load,
        r2_needed=table.r2 * math.sqrt(needed_load / load),
        pulleys_unreduced=table.i0 + table.i1 + table.i2 + load,
        rotor_inertia_needed=printed - computed,
    )


# --- parameter determination: simulated experiments through the FMUs ----------------------------

Progress = Callable[[str], None]


@dataclass(frozen=True)
class BreakawayPoint:
    """One breakaway measurement: torques in N.m (signed), position in m, direction +1 / -1."""

    position: float
    direction: int
    torque: float | None  # held over the first step after which the speed is not zero
    encoder_torque: float | None  # at the first sample at which the encoder count has changed
    time: float | None  # s from the start of the ramp


def breakaway_system(
    position: float,
    direction: int,
    plant: Component,
    ramp_rate: float,
    offset_counts: float = BREAKAWAY_OFFSET,
    chain: Chain = DEFAULT_CHAIN,
    travel_per_count: float | None = None,
    lead: float | None = None,
) -> System:
    """The breakaway test's system: the servo as a torque ramp of ``ramp_rate`` [N.m/s].

    The command is held ``offset_counts`` encoder counts away from the track at ``position``;
    with ``kp = kd = 0`` the galil integral term adds ``ki/2 * offset`` DAC counts per sample,
    which gives ``ki = 2 * ramp_rate * T / (torque_per_count * offset)``.
    """
    if direction not in (1, -1):
        raise ValueError(f"direction = {direction!r}: expected +1 or -1")
    if not ramp_rate > 0:
        raise ValueError(f"ramp_rate = {ramp_rate!r} N.m/s must be > 0")
    travel = travel_per_count if travel_per_count is not None else _count()
    lead = lead if lead is not None else travel * chain.encoder_resolution
    start = round(position / travel) * travel  # on a count: the error is exactly the offset
    ki = 2.0 * ramp_rate * chain.sample_time / (chain.torque_per_count * offset_counts)
    system = default_system(
        start_position=start + direction * offset_counts * travel, distance=0.0, sample_time=chain.sample_time
    ).with_parameters(
        {
            "servo.kp": 0.0,
            "servo.kd": 0.0,
            "servo.ki": ki,
            "servo.gain_convention": "galil",
            "servo.sample_time": chain.sample_time,
        }
    )
    return system.with_component(replace(plant, parameters={**plant.parameters, "theta_start": start / lead}))


def _count() -> float:
    return PAPER.travel_per_count * 1e-3 * INCH


def breakaway_test(
    positions: Sequence[float],
    plant: Component,
    ramp_rate: float = 0.1,
    build_dir: Path | None = None,
    progress: Progress | None = None,
) -> list[BreakawayPoint]:
    """Run the breakaway test at each position [m] in both directions through the FMUs.

    Parameters
    ----------
    positions
        Track positions of the test points [m].
    plant
        The plant component (``TrackPlant`` with its friction parameters).
    ramp_rate
        Torque ramp [N.m/s]; the breakaway torque is resolved to ``ramp_rate * T``.
    build_dir, progress
        Where the FMUs are; called with a label after each simulation.

    Returns
    -------
    list of BreakawayPoint
        Forward points first, then backward, in the order of ``positions``.
    """
    probe = breakaway_system(0.0, 1, plant, ramp_rate)
    parameters = system_parameters(probe, build_dir)
    chain, _ = chain_from_system(probe, build_dir)
    travel, lead = parameters["servo"]["travel_per_count"], parameters["plant"]["lead"]
    largest = max(parameters["plant"]["static_friction"], parameters["plant"]["coulomb_friction"])
    scale = (1.0 + parameters["plant"].get("friction_asymmetry", 0.0)) * (
        1.0 + parameters["plant"].get("friction_ripple", 0.0)
    )
    T = chain.sample_time
    stop = math.ceil(1.25 * largest * scale / ramp_rate / T + 20) * T  # past the largest breakaway
    points = []
    for direction in (1, -1):
        for position in positions:
            system = breakaway_system(
                position, direction, plant, ramp_rate, chain=chain, travel_per_count=travel, lead=lead
            )
            result = run_kept(system, Experiment(stop_time=stop, step_size=T), build_dir=build_dir)
            points.append(_breakaway_point(result, position, direction))
            if progress is not None:
                progress(
                    f"breakaway {'forward' if direction > 0 else 'backward'} at {position / INCH:.1f} in"
                )
    return points


def _breakaway_point(result: Result, position: float, direction: int) -> BreakawayPoint:
    moving = np.flatnonzero(result["plant.omega"] != 0.0)
    counts = result["servo.encoder_counts"]
    # row 0 holds the servo's output before its first sample; the rest track the encoder
    changed = np.flatnonzero(counts[1:] != counts[1]) + 1
    torque = time = encoder_torque = None
    if moving.size:
        torque, time = float(result["servo.torque"][moving[0]]), float(result.time[moving[0]])
    if changed.size:
        encoder_torque = float(result["servo.torque"][changed[0]])
    return BreakawayPoint(position, direction, torque, encoder_torque, time)


@dataclass(frozen=True)
class ConstantSpeedRun:
    """The constant-speed test in one direction: averages over the counting window."""

    direction: int
    mean_torque: float  # N.m, signed
    torque_std: float  # N.m
    speed: float  # rad/s, measured over the window from the encoder, magnitude
    nominal_speed: float  # rad/s, the commanded cruise speed
    result: Result  # the whole run, for the plot
    window: tuple  # counts from the start


def constant_speed_system(
    direction: int,
    start: float,
    plant: Component,
    speed_counts: float = PAPER.test_speed,
    acceleration_counts: float = PAPER.test_acceleration_end,
    window: tuple = PAPER.test_window,
    travel_per_count: float | None = None,
    lead: float | None = None,
    max_jerk: float = 20000.0 * INCH,
) -> tuple[System, float]:
    """The constant-speed test's system and its stop time [s].

    The S-curve cruises at ``speed_counts`` counts/s; its acceleration phase covers
    ``acceleration_counts`` (``a = v^2 / (2 * acceleration_counts)``), and its travel reaches
    past the end of the window by the deceleration, so that the window is at constant speed.
    """
    travel = travel_per_count if travel_per_count is not None else _count()
    lead = lead if lead is not None else travel * PAPER.encoder_resolution
    velocity = speed_counts * travel
    acceleration = velocity**2 / (2.0 * acceleration_counts * travel)
    distance = (window[1] + acceleration_counts + 0.1 * speed_counts) * travel
    start = round(start / travel) * travel
    system = default_system(
        start_position=start,
        distance=direction * distance,
        max_velocity=velocity,
        max_acceleration=acceleration,
        max_jerk=max_jerk,
    )
    system = system.with_component(
        replace(plant, parameters={**plant.parameters, "theta_start": start / lead})
    )
    stop = (
        velocity / acceleration + acceleration / max_jerk + (window[1] - acceleration_counts) / speed_counts
    )
    return system, round(stop + 0.2, 3)


def constant_speed_test(
    start: dict[int, float],
    plant: Component,
    speed_counts: float = PAPER.test_speed,
    acceleration_counts: float = PAPER.test_acceleration_end,
    window: tuple = PAPER.test_window,
    build_dir: Path | None = None,
    progress: Progress | None = None,
) -> list[ConstantSpeedRun]:
    """Run the constant-speed test forward and backward through the FMUs.

    ``start`` maps the direction (+1, -1) to the start position [m]. The motor torque
    (``servo.torque``) is averaged over the samples whose encoder count, measured from the
    start in the direction of motion, is within ``window``.
    """
    probe = system_parameters(default_system().with_component(plant), build_dir)
    travel, lead = probe["servo"]["travel_per_count"], probe["plant"]["lead"]
    runs = []
    for direction in (1, -1):
        system, stop = constant_speed_system(
            direction, start[direction], plant, speed_counts, acceleration_counts, window, travel, lead
        )
        parameters = system_parameters(system, build_dir)
        result = run_kept(system, Experiment(stop_time=stop), build_dir=build_dir)
        travel = parameters["servo"]["travel_per_count"]
        origin = round(parameters["trajectory"]["start_position"] / travel)
        counts = direction * (result["servo.encoder_counts"].astype(float) - origin)
        inside = (counts >= window[0]) & (counts <= window[1])
        inside[0] = False  # the servo's output before its first sample
        rows = np.flatnonzero(inside)
        if rows.size < 2:
            raise ValueError(f"constant-speed test: the run never covered counts {window}")
        torque = result["servo.torque"][rows]
        elapsed = result.time[rows[-1]] - result.time[rows[0]]
        speed = (counts[rows[-1]] - counts[rows[0]]) / elapsed / parameters["servo"]["encoder_resolution"]
        nominal = speed_counts / parameters["servo"]["encoder_resolution"]
        runs.append(
            ConstantSpeedRun(
                direction,
                float(np.mean(torque)),
                float(np.std(torque)),
                float(speed),
                nominal,
                result,
                tuple(window),
            )
        )
        if progress is not None:
            progress(f"constant speed {'forward' if direction > 0 else 'backward'}")
    return runs
