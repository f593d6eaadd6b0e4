"""What the tuning page computes, without the page: settings -> a system, a run, its metrics, its poles.

:class:`Settings` holds everything a user can change on the page, in SI; :func:`evaluate` turns
them into the co-simulation of the real FMUs (:func:`orchestrator.simulate`; the page keeps the
FMUs loaded in an :class:`Evaluator`, one :class:`orchestrator.Simulator` per plant), the paper's metrics
(:mod:`orchestrator.measure.metrics`) and the closed loop's poles and damping ratio
(:mod:`orchestrator.measure.loop`, python-control). :func:`scenario_toml` writes the settings as a
scenario that ``robotrack run`` accepts, so that a page result can be reproduced on the command
line. Nothing here knows about Panel or Bokeh.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from fmus.servo_chain import DEFAULT_GAINS, GAIN_CONVENTIONS, SAMPLE_TIME
from fmus.trajectory_generator import DEFAULT_SHAPER_DAMPING, DEFAULT_SHAPER_FREQUENCY, SHAPERS

from ..engine.master import Result, Simulator, simulate
from ..errors import RobotrackError
from ..measure.loop import chain_from_system, closed_loop
from ..measure.metrics import MoveMetrics, result_metrics
from ..system.description import ALGORITHMS, Component, Experiment, System, default_system
from ..system.track import INCH, PAPER

PLANTS = {"rigid": "TrackPlant", "compliant": "CompliantTrackPlant"}
#: the compliant plant's end-effector, what the paper's laser measured
END_EFFECTOR = "plant.end_effector_position"
#: the record after the move: the residual-vibration window (1 s) and a margin
AFTER_MOVE = 1.2  # s


@dataclass(frozen=True)
class Settings:
    """Everything the page sets, SI (the move in m, m/s, m/s^2, m/s^3; times in s).

    The defaults are the paper's: its end-to-end move and original gains, no shaping, the rigid
    plant, the servo's sample time as the communication step.
    """

    kp: float = DEFAULT_GAINS["kp"]
    kd: float = DEFAULT_GAINS["kd"]
    ki: float = DEFAULT_GAINS["ki"]
    gain_convention: str = "galil"
    shaper: str = "none"
    smoother_time_constant: float = PAPER.smoother_time_constant
    shaper_frequency: float = DEFAULT_SHAPER_FREQUENCY
    shaper_damping: float = DEFAULT_SHAPER_DAMPING
    distance: float = 17.5 * INCH
    max_velocity: float = 30.0 * INCH
    max_acceleration: float = 100.0 * INCH
    max_jerk: float = 20000.0 * INCH
    plant: str = "rigid"
    step_size: float = SAMPLE_TIME
    algorithm: str = "gauss-seidel"
    #: TrackPlant's and ServoChain's other parameters, as (name, value) pairs: a scenario's (your own
    #: track's, from robotrack identify --scenario-out); the rigid plant's apply to TrackPlant only
    plant_parameters: tuple[tuple[str, float], ...] = ()
    servo_parameters: tuple[tuple[str, object], ...] = ()

    def problems(self) -> list[str]:
        """What the page refuses before running (the FMUs check the rest and say why)."""
        problems = []
        for name, allowed in (
            ("gain_convention", GAIN_CONVENTIONS),
            ("shaper", SHAPERS),
            ("plant", tuple(PLANTS)),
            ("algorithm", ALGORITHMS),
        ):
            if getattr(self, name) not in allowed:
                problems.append(f"{name} = {getattr(self, name)!r}: allowed {', '.join(allowed)}")
        for field in fields(self):
            value = getattr(self, field.name)
            if field.type == "float" and not (isinstance(value, (int, float)) and math.isfinite(value)):
                problems.append(f"{field.name} = {value!r}: a finite number is needed")
        return problems

    def baseline(self) -> Settings:
        """The pinned baseline: the paper's original gains and no shaping, on the same move and plant."""
        return replace(
            self,
            kp=DEFAULT_GAINS["kp"],
            kd=DEFAULT_GAINS["kd"],
            ki=DEFAULT_GAINS["ki"],
            gain_convention="galil",
            shaper="none",
        )


def system_of(settings: Settings) -> System:
    """The robot track of ``settings``: the default system with its gains, shaper, move and plant."""
    trajectory = {
        "distance": settings.distance,
        "max_velocity": settings.max_velocity,
        "max_acceleration": settings.max_acceleration,
        "max_jerk": settings.max_jerk,
        "shaper": settings.shaper,
        "smoother_time_constant": settings.smoother_time_constant,
        "shaper_frequency": settings.shaper_frequency,
        "shaper_damping": settings.shaper_damping,
    }
    system = default_system(**trajectory).with_parameters(
        {
            **{f"servo.{name}": value for name, value in settings.servo_parameters},
            "servo.kp": settings.kp,
            "servo.kd": settings.kd,
            "servo.ki": settings.ki,
            "servo.gain_convention": settings.gain_convention,
        }
    )
    plant = dict(settings.plant_parameters) if settings.plant == "rigid" else {}
    return system.with_component(Component("plant", PLANTS[settings.plant], plant))


def experiment_of(settings: Settings) -> Experiment:
    """The move's record: until the command completes (the S-curve, plus the shaper's delay) and
    the residual-vibration window, in whole steps."""
    from fmus.trajectory_generator import scurve_durations, shaper_impulses

    tj, ta, tv = scurve_durations(
        settings.distance, settings.max_velocity, settings.max_acceleration, settings.max_jerk
    )
    move = 4 * tj + 2 * ta + tv
    if settings.shaper == "smoother":
        move += 12.0 * settings.smoother_time_constant  # the first-order tail, down to one count
    elif (
        settings.shaper in ("zv", "zvd")
        and 0 <= settings.shaper_damping < 1
        and settings.shaper_frequency > 0
    ):
        move += max(shaper_impulses(settings.shaper, settings.shaper_frequency, settings.shaper_damping)[1])
    stop = math.ceil((move + AFTER_MOVE) / settings.step_size) * settings.step_size
    return Experiment(stop_time=stop, step_size=settings.step_size, algorithm=settings.algorithm)


@dataclass(frozen=True)
class Poles:
    """The closed loop's poles (python-control), sampled at T, and the dominant pair's damping."""

    poles: np.ndarray  # z-plane
    damping_ratio: float
    natural_frequency: float  # rad/s


@dataclass(frozen=True)
class Evaluation:
    """One run of the page's settings: the result, its metrics, the loop's poles."""

    settings: Settings
    result: Result
    metrics: MoveMetrics  # measured by the encoder
    end_effector: MoveMetrics | None  # measured at the compliant plant's end-effector, else None
    poles: Poles
    elapsed: float  # s of wall time

    @property
    def end_effector_vibration(self) -> float | None:
        """The end-effector's residual vibration [m] (the compliant plant), else None."""
        return None if self.end_effector is None else self.end_effector.residual_vibration

    @property
    def vibration(self) -> float | None:
        """The residual vibration the page leads with: the end-effector's on the compliant plant
        (what the paper's laser measured), else the encoder's (SPEC section 5)."""
        if self.end_effector_vibration is not None:
            return self.end_effector_vibration
        return self.metrics.residual_vibration


def poles_of(settings: Settings) -> Poles:
    from ..measure.loop import Gains

    chain, _ = chain_from_system(system_of(settings))
    gains = Gains(settings.kp, settings.kd, settings.ki, settings.gain_convention)
    loop = closed_loop(gains, chain, sampled=True)
    return Poles(loop.poles, loop.damping_ratio, loop.natural_frequency)


def evaluate(settings: Settings) -> Evaluation:
    """Run ``settings`` on the FMUs, once; raises a :class:`orchestrator.errors.RobotrackError`
    whose message says what the system validation or the FMU refused."""
    _check(settings)
    started = time.perf_counter()
    return _evaluation(settings, simulate(system_of(settings), experiment_of(settings)), started)


class Evaluator:
    """:func:`evaluate` for many settings: the FMUs stay loaded between runs (one
    :class:`orchestrator.Simulator` per plant, each run with the settings' parameters and
    record), the same results as :func:`evaluate`. One run at a time; :meth:`close` frees them.
    """

    def __init__(self, native: bool = False):
        self._native = native  # the built-in models' native C twins
        self._simulators: dict[str, Simulator] = {}
        self._lock = threading.Lock()
        self._closed = False

    def evaluate(self, settings: Settings) -> Evaluation:
        _check(settings)
        started = time.perf_counter()
        system, experiment = system_of(settings), experiment_of(settings)
        with self._lock:
            if self._closed:
                raise RuntimeError("this Evaluator is closed")
            simulator = self._simulators.get(settings.plant)
            if simulator is None:
                simulator = Simulator(system, experiment, native=self._native)
                self._simulators[settings.plant] = simulator
            parameters = {
                f"{name}.{key}": value
                for name in ("trajectory", "servo", "plant")
                for key, value in system.component(name).parameters.items()
            }
            result = simulator.run(parameters, experiment=experiment)
        return _evaluation(settings, result, started)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            simulators, self._simulators = list(self._simulators.values()), {}
        for simulator in simulators:
            simulator.close()


def _check(settings: Settings) -> None:
    problems = settings.problems()
    if problems:
        raise SettingsError("; ".join(problems))


def _evaluation(settings: Settings, result: Result, started: float) -> Evaluation:
    metrics = result_metrics(result)
    effector = None
    if END_EFFECTOR in result.columns:
        effector = result_metrics(result, measured=END_EFFECTOR)
    return Evaluation(settings, result, metrics, effector, poles_of(settings), time.perf_counter() - started)


class SettingsError(RobotrackError, ValueError):
    """A setting the page cannot run; the message names it and what is allowed."""

    exit_status = 2


def scenario_toml(settings: Settings) -> str:
    """The settings as a scenario file that ``robotrack run`` accepts (the same system and record)."""
    experiment = experiment_of(settings)
    system = system_of(settings)
    lines = [
        "# robotrack tune: the page's settings (SI); run with: robotrack run THIS.toml",
        "[experiment]",
        f"stop_time = {experiment.stop_time!r}",
        f"step_size = {experiment.step_size!r}",
        f'algorithm = "{experiment.algorithm}"',
        "",
        "[components.plant]",
        f'fmu = "{PLANTS[settings.plant]}"',
    ]
    plant = system.component("plant").parameters
    if plant:
        lines += ["", "[components.plant.parameters]"]
        lines += [f"{key} = {value!r}" for key, value in plant.items()]
    for name in ("trajectory", "servo"):
        lines += ["", f"[components.{name}.parameters]"]
        for key, value in system.component(name).parameters.items():
            lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value!r}")
    return "\n".join(lines) + "\n"


def settings_dict(settings: Settings) -> dict:
    return asdict(settings)
