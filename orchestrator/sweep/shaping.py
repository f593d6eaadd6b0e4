"""Command shaping on the analysis side: the closed loop's dominant mode, and the shapers for it.

The impulse trains themselves (ZV, ZVD) and their placement on the sample grid live in the
FMU's source, ``fmus/trajectory_generator.py`` (:func:`shaper_impulses`, :func:`sampled_taps`):
one implementation of each equation, imported here. This module adds what the FMU cannot do
with the standard library alone: the closed loop's dominant mode, from the loop transfer
function of :mod:`orchestrator.measure.loop` (python-control).

The closed loop is the linear part of the robot track's servo loop (SPEC sections 1-3): the
rigid plant of the paper's eq. (6), ``theta/M = 1/(s*(a1*s + a2))``, driven through the DAC,
amplifier and motor constant (torque per DAC count ``dac_gain * amplifier_gain *
torque_constant``), read by the encoder (``encoder_resolution`` counts per radian), closed by
the PID of the servo's gain convention::

    galil:     D(z) = 4*KP + 4*(KD/T)*(1 - 1/z) + (KI/2) * z/(z - 1)
    textbook:  D(z) =   KP +   (KD/T)*(1 - 1/z) + KI*T  * z/(z - 1)

The sampled loop discretises the plant with a zero-order hold at ``T`` (the servo holds its
torque over the sample) and has no extra delay (the servo's output at ``t_k`` follows its inputs
at ``t_k``, SPEC section 6). The continuous loop replaces ``D(z)`` by its continuous
counterpart, ``4*KP + 4*KD*s + (KI/2)/(T*s)`` under galil. Coulomb friction and the
quantisers are left out: they are not linear. python-control's ``damp`` gives each pole's
natural frequency and damping ratio (for a sampled pole ``z``, those of ``s = ln(z)/T``); the
dominant mode is the underdamped pair with the smallest damping ratio
(:func:`orchestrator.measure.loop.underdamped_poles`, the one definition of both modules).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from fmus.trajectory_generator import (
    DEFAULT_SHAPER_DAMPING,
    DEFAULT_SHAPER_FREQUENCY,
    SHAPERS,
    sampled_taps,
    shaper_impulses,
)

from ..measure import loop as linear
from ..system.description import System, default_system
from ..system.track import PAPER
from . import DEFAULT_EXTRA_TOLERANCES, DEFAULT_MAX_INCREASE, DEFAULT_UNCERTAINTY, RANK_BY  # noqa: F401

__all__ = [
    "SHAPERS",
    "ClosedLoopMode",
    "closed_loop_mode",
    "sampled_taps",
    "shaper_delay",
    "shaper_impulses",
]


@dataclass(frozen=True)
class ClosedLoopMode:
    """The dominant (least damped) underdamped pole pair of the closed loop.

    ``frequency`` is the undamped natural frequency wn [rad/s] and ``damping`` the damping ratio,
    as python-control's ``damp`` gives them; ``poles`` are all closed-loop poles (z-plane if
    ``sampled``, s-plane otherwise).
    """

    frequency: float
    damping: float
    sampled: bool
    poles: tuple[complex, ...]

    @property
    def damped_frequency(self) -> float:
        """wd = wn * sqrt(1 - zeta^2) [rad/s]."""
        return self.frequency * math.sqrt(1.0 - self.damping**2)


def closed_loop_mode(system: System | None = None, sampled: bool = True) -> ClosedLoopMode:
    """The closed loop's dominant mode (least damped underdamped pair), from python-control.

    A ``ValueError`` if the loop has no underdamped pair
    (:func:`orchestrator.measure.loop.underdamped_poles`).

    For the default system (KP 320, KD 0.96, KI 1.5, galil, T = 1 ms): 116.58 rad/s and
    0.1429 sampled, 114.34 rad/s and 0.1701 continuous (SPEC section 3).
    """
    chain, gains = linear.chain_from_system(default_system() if system is None else system)
    loop = linear.closed_loop(gains, chain, sampled=sampled)
    if not loop.underdamped.size:
        raise ValueError(
            "the closed loop has no underdamped pole pair (damping ratio < 1): no oscillatory mode "
            f"to shape for; its poles: {', '.join(f'{p:.6g}' for p in loop.poles)}"
        )
    return ClosedLoopMode(
        loop.natural_frequency,
        loop.damping_ratio,
        sampled,
        tuple(complex(pole) for pole in loop.poles),
    )


def shapeable(frequency: float, damping: float) -> bool:
    """Whether ZV and ZVD have an impulse train for the mode ``(frequency, damping)``: an
    underdamped mode, ``frequency > 0`` and ``0 <= damping < 1`` (the TrajectoryGenerator's range)."""
    return frequency > 0 and 0 <= damping < 1


def shaper_delay(shaper: str, frequency: float = 0.0, damping: float = 0.0) -> float:
    """How long a shaper's impulse train lasts [s]: its last impulse time (0 for the others).

    ZV and ZVD need an underdamped mode (:func:`shapeable`); another is a ``ValueError``.
    """
    if shaper not in ("zv", "zvd"):
        return 0.0
    if not frequency > 0:
        raise ValueError(
            f"shaper_frequency = {frequency!r} rad/s: a {shaper.upper()} shaper needs a frequency > 0"
        )
    if not 0 <= damping < 1:
        raise ValueError(
            f"shaper_damping = {damping!r}: a {shaper.upper()} shaper needs 0 <= shaper_damping < 1 "
            "(an underdamped mode)"
        )
    return shaper_impulses(shaper, frequency, damping)[1][-1]


# --- the optimal shaper: candidates, plant variants, trade-off -------------------------------------

PAPER_TAU = PAPER.smoother_time_constant  # s
_GRID_RATIOS = (0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2)  # of the identified wn
_GRID_DAMPINGS = (0.0, 0.5, 1.0, 1.5, 2.0)  # of the identified zeta
_GRID_TAUS = (0.002, 0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1)  # s
_QUICK_RATIOS = (0.9, 1.0, 1.1)
_QUICK_DAMPINGS = (0.5, 1.0)
_QUICK_TAUS = (0.01, 0.02, 0.05, 0.1)


@dataclass(frozen=True)
class Candidate:
    """A shaper of the trajectory generator and its parameters (SI; frequency wn in rad/s).

    The parameters a shaper does not use are kept at the generator's defaults, so that each
    candidate sets all four.
    """

    shaper: str
    smoother_time_constant: float = 0.0
    shaper_frequency: float = DEFAULT_SHAPER_FREQUENCY
    shaper_damping: float = DEFAULT_SHAPER_DAMPING

    def values(self) -> dict:
        """The trajectory parameters it sets, by name."""
        return {
            "shaper": self.shaper,
            "smoother_time_constant": self.smoother_time_constant,
            "shaper_frequency": self.shaper_frequency,
            "shaper_damping": self.shaper_damping,
        }

    def label(self) -> str:
        if self.shaper == "smoother":
            return f"smoother tau {self.smoother_time_constant * 1e3:.3g} ms"
        if self.shaper in ("zv", "zvd"):
            return f"{self.shaper.upper()} {self.shaper_frequency:.1f} rad/s, zeta {self.shaper_damping:.3f}"
        return "none (raw S-curve)"


@dataclass(frozen=True)
class PlantVariant:
    """Multipliers of the plant's a1 (inertia), a2 (damping) and friction torques (both)."""

    inertia: float = 1.0
    damping: float = 1.0
    friction: float = 1.0

    @property
    def nominal(self) -> bool:
        return self.inertia == self.damping == self.friction == 1.0

    def label(self) -> str:
        if self.nominal:
            return "nominal"
        parts = [
            (name, value)
            for name, value in (("a1", self.inertia), ("a2", self.damping), ("friction", self.friction))
            if value != 1.0
        ]
        return ", ".join(f"{name} {100 * (value - 1):+.0f} %" for name, value in parts)


@dataclass(frozen=True)
class Uncertainty:
    """The relative half-widths of the box of plant variants on a1, a2 and the friction, and where
    they come from (``source``: "" for a fixed fraction, else e.g. "2 standard errors of the
    identification in mytrack.toml")."""

    inertia: float
    damping: float
    friction: float
    source: str = ""

    @classmethod
    def uniform(cls, fraction: float) -> Uncertainty:
        return cls(fraction, fraction, fraction)

    @property
    def widths(self) -> tuple[float, float, float]:
        return (self.inertia, self.damping, self.friction)

    def describe(self) -> str:
        """``"a1, a2 and friction +-20 %"``, or each parameter's own with the source."""
        if not self.source and self.inertia == self.damping == self.friction:
            return f"a1, a2 and friction +-{100 * self.inertia:g} %"
        names = ("a1", "a2", "friction")
        parts = ", ".join(f"{n} +-{100 * w:.2g} %" for n, w in zip(names, self.widths, strict=True))
        return f"{parts}{f' ({self.source})' if self.source else ''}"


def as_uncertainty(uncertainty: float | Uncertainty) -> Uncertainty:
    """An :class:`Uncertainty` from a fraction (the same on a1, a2 and friction) or itself."""
    return uncertainty if isinstance(uncertainty, Uncertainty) else Uncertainty.uniform(float(uncertainty))


def plant_variants(uncertainty: float | Uncertainty = DEFAULT_UNCERTAINTY) -> list[PlantVariant]:
    """The nominal plant and the corners of the box ``(1 +- width)`` on a1, a2 and friction: 8 for
    three widths > 0, fewer when a width is 0 (that parameter is not varied), none for no width."""
    variants = [PlantVariant()]
    levels = [(1.0 - w, 1.0 + w) if w > 0 else (1.0,) for w in as_uncertainty(uncertainty).widths]
    if any(len(level) > 1 for level in levels):
        variants += [PlantVariant(*corner) for corner in itertools.product(*levels)]
    return variants


def candidate_grid(mode: ClosedLoopMode, quick: bool = False) -> list[Candidate]:
    """The first, coarse set of candidates around the identified mode ``(wn, zeta)``.

    No shaping; the smoother over a range of tau (the paper's 0.05 s among them); ZV and ZVD
    at frequencies of 0.8..1.2 wn and damping ratios of 0..2 zeta (fewer with ``quick``), those
    that have an impulse train (:func:`shapeable`: a damping ratio below 1).
    """
    ratios, dampings, taus = (
        (_QUICK_RATIOS, _QUICK_DAMPINGS, _QUICK_TAUS) if quick else (_GRID_RATIOS, _GRID_DAMPINGS, _GRID_TAUS)
    )
    wn, zeta = mode.frequency, mode.damping
    candidates = [Candidate("none"), *(Candidate("smoother", tau) for tau in taus)]
    for shaper in ("zv", "zvd"):
        candidates += [
            Candidate(shaper, 0.0, wn * r, zeta * d)
            for r, d in itertools.product(ratios, dampings)
            if shapeable(wn * r, zeta * d)
        ]
    return candidates


def refine_around(
    candidate: Candidate, mode: ClosedLoopMode, round_: int, quick: bool = False
) -> list[Candidate]:
    """Neighbours of ``candidate`` at half the previous spacing (round 1, 2, ...)."""
    shrink = 0.5**round_
    if candidate.shaper == "smoother":
        step = (0.5 if quick else 0.25) * shrink
        tau = candidate.smoother_time_constant
        return [Candidate("smoother", tau * (1 + s)) for s in (-step, step)]
    if candidate.shaper not in ("zv", "zvd"):
        return []
    # half the grid's spacing in round 1: frequency 0.1 wn (quick) or 0.05 wn; the damping ratio
    # is spaced 0.5 zeta in both grids (_QUICK_DAMPINGS, _GRID_DAMPINGS)
    ratio_step = (0.1 if quick else 0.05) * shrink * mode.frequency
    damping_step = 0.5 * shrink * mode.damping
    neighbours = []
    for i, j in itertools.product((-1, 0, 1), repeat=2):
        if i == j == 0:
            continue
        frequency = candidate.shaper_frequency + i * ratio_step
        damping = candidate.shaper_damping + j * damping_step
        if shapeable(frequency, damping):
            neighbours.append(Candidate(candidate.shaper, 0.0, frequency, damping))
    return neighbours


@dataclass(frozen=True)
class Summary:
    """One candidate at one completion tolerance, over the plant variants (SI: s, m)."""

    candidate: Candidate
    motion_time: float | None  # commanded, nominal
    motion_time_increase: float | None  # fraction of the raw S-curve's
    vibration: float | None  # residual vibration (encoder), nominal plant
    worst_vibration: float | None  # the largest over the variants
    worst_plant_vibration: float | None  # of the continuous plant position, the largest
    failures: int  # variants that failed or gave no metric

    @property
    def complete(self) -> bool:
        return (
            self.failures == 0 and self.worst_vibration is not None and self.motion_time_increase is not None
        )

    def worst(self, rank_by: str = "encoder") -> float:
        """The worst-case residual vibration that ranks: the encoder's (SPEC section 5) or the
        plant's continuous position ("plant"); infinite if missing."""
        value = self.worst_vibration if rank_by == "encoder" else self.worst_plant_vibration
        return math.inf if value is None else value

    def key(self, rank_by: str = "encoder") -> tuple:
        """Ranking by vibration: the ranking measure's worst case, then the other's, then time."""
        other = "plant" if rank_by == "encoder" else "encoder"
        return (self.worst(rank_by), self.worst(other), self.motion_time_increase)


def summarize(rows: Sequence[tuple[Candidate, PlantVariant, Mapping]], suffix: str = "") -> list[Summary]:
    """Group the rows ``(candidate, variant, table row)`` by candidate, at the tolerance ``suffix``
    ("" for the trajectory's own, "_tol10" for 10 counts)."""
    grouped: dict[Candidate, list] = {}
    for candidate, variant, row in rows:
        grouped.setdefault(candidate, []).append((variant, row))
    summaries = []
    for candidate, entries in grouped.items():
        ok = [
            (v, r)
            for v, r in entries
            if r.get("status") == "ok" and r.get(f"residual_vibration{suffix}") is not None
        ]
        nominal = next((r for v, r in ok if v.nominal), None)
        failures = len(entries) - len(ok)
        worst = max((r[f"residual_vibration{suffix}"] for _, r in ok), default=None)
        plant = [
            r[f"residual_vibration_plant{suffix}"]
            for _, r in ok
            if r.get(f"residual_vibration_plant{suffix}") is not None
        ]
        summaries.append(
            Summary(
                candidate,
                None if nominal is None else nominal[f"motion_time{suffix}"],
                None if nominal is None else nominal[f"motion_time_increase{suffix}"],
                None if nominal is None else nominal[f"residual_vibration{suffix}"],
                worst,
                max(plant) if plant else None,
                failures,
            )
        )
    return summaries


#: the two measures of residual vibration a study can rank by


def feasible(summary: Summary, objective: str, bound: float, rank_by: str = "encoder") -> bool:
    """Within the bound: on the motion time increase (objective "vibration") or on the worst-case
    residual vibration, measured as ``rank_by`` says (objective "time")."""
    if not summary.complete:
        return False
    if objective == "vibration":
        return summary.motion_time_increase <= bound + 1e-12
    return summary.worst(rank_by) <= bound + 1e-15


def choose(
    summaries: Sequence[Summary],
    objective: str,
    bound: float,
    shaper: str | None = None,
    rank_by: str = "encoder",
) -> Summary | None:
    """The optimum: the least worst-case vibration with the increase within ``bound`` (objective
    "vibration"), or the least increase with the worst-case vibration within ``bound`` ("time").
    Only among ``shaper`` candidates if given. The vibration is the encoder's (ties broken by the
    plant's continuous position) or, with ``rank_by = "plant"``, the other way round."""
    pool = [
        s
        for s in summaries
        if feasible(s, objective, bound, rank_by) and (shaper is None or s.candidate.shaper == shaper)
    ]
    if not pool:
        return None
    if objective == "vibration":
        return min(pool, key=lambda s: s.key(rank_by))
    return min(pool, key=lambda s: (s.motion_time_increase, *s.key(rank_by)[:2]))


def pareto(summaries: Sequence[Summary], rank_by: str = "encoder") -> list[Summary]:
    """The non-dominated candidates in (motion time increase, worst-case vibration ranked as in
    :func:`choose`), by increasing motion time."""
    pool = sorted(
        (s for s in summaries if s.complete), key=lambda s: (s.motion_time_increase, s.key(rank_by))
    )
    front, best = [], None
    for s in pool:
        vibration = s.key(rank_by)[:2]
        if best is None or vibration < best:
            front.append(s)
            best = vibration
    return front


def reference(summaries: Sequence[Summary], candidate: Candidate) -> Summary | None:
    """The summary of one candidate (e.g. the paper's tau = 0.05 s), if it was evaluated."""
    return next((s for s in summaries if s.candidate == candidate), None)


@dataclass
class Study:
    """What ``robotrack optimize`` found: the summaries at each tolerance, and how to show them.

    ``tolerances`` maps a column suffix ("" or "_tolN") to its description; ``summaries`` maps
    the same suffixes to the candidates' :class:`Summary`.
    """

    mode: ClosedLoopMode
    continuous: ClosedLoopMode
    variants: list[PlantVariant]
    uncertainty: float | Uncertainty
    objective: str
    bound: float
    tolerances: dict[str, str]
    summaries: dict[str, list[Summary]]
    runs: int = 0
    computed: int = 0
    failed: int = 0
    elapsed: float = 0.0
    where: str = ""
    failures: list[str] = field(default_factory=list)
    rank_by: str = "encoder"
    reused: int = 0  # candidates found complete in the table, from earlier runs

    def optimum(self, suffix: str = "") -> Summary | None:
        return choose(self.summaries[suffix], self.objective, self.bound, rank_by=self.rank_by)

    def paper(self, suffix: str = "") -> Summary | None:
        return reference(self.summaries[suffix], Candidate("smoother", PAPER_TAU))

    def _bound_text(self) -> str:
        if self.objective == "vibration":
            return (
                f"minimise the worst-case residual vibration subject to a commanded motion time increase "
                f"<= {100 * self.bound:g} %"
            )
        if self.rank_by == "plant":
            return (
                "minimise the commanded motion time subject to a worst-case residual vibration of the "
                f"plant's position <= {self.bound * 1e3:g} mm"
            )
        return (
            "minimise the commanded motion time subject to a worst-case residual vibration "
            f"<= {self.bound * 1e3:g} mm"
        )

    def report(self) -> list[str]:
        """The printed report: the mode, the setting, per tolerance the trade-off table and the
        optimum against the paper's tau = 0.05 s."""
        n_candidates = len(self.summaries[""])
        n = len(self.variants)
        variants = (
            "the nominal plant only"
            if n == 1
            else f"the nominal plant and the {n - 1} corners ({n} co-simulations per candidate; worst case = "
            "the largest over them)"
        )
        mode, continuous = self.mode, self.continuous
        lines = [
            f"closed loop (python-control, linear part): dominant mode wn = {mode.frequency:.2f} rad/s, "
            f"zeta = {mode.damping:.4f} sampled (ZOH); continuous {continuous.frequency:.2f} rad/s, "
            f"zeta = {continuous.damping:.4f}",
            f"plant uncertainty: {as_uncertainty(self.uncertainty).describe()}: {variants}",
            f"objective: {self._bound_text()}; "
            + (
                "ranked by the encoder's vibration (SPEC section 5; quantised, 1 count = 0.0147 mm), ties "
                "broken by the plant's continuous position"
                if self.rank_by == "encoder"
                else "ranked by the plant's continuous position, ties broken by the encoder's vibration"
            ),
            f"evaluated: {n_candidates} candidates ({self.reused} of them found in the table, from earlier "
            f"runs), {self.runs} co-simulations ({self.failed} failed; "
            + (
                f"{self.computed} run now in {self.elapsed:.0f} s on {self.where}, the others read from "
                "the table)"
                if self.computed
                else f"nothing run now: every one read from the table, {self.elapsed:.0f} s)"
            ),
        ]
        lines += [f"  failed: {message}" for message in self.failures[:5]]
        for suffix, description in self.tolerances.items():
            lines += ["", f"trade-off, motion completion {description}:"]
            lines += self.table(suffix)
            lines += self.comparison(suffix)
        return lines

    def table(self, suffix: str) -> list[str]:
        """The trade-off table: the non-dominated candidates, the best of each shaper within the
        bound, no shaping, and the paper's tau = 0.05 s."""
        summaries = self.summaries[suffix]
        optimum = self.optimum(suffix)
        marks: dict[Candidate, list[str]] = {}
        for s in pareto(summaries, self.rank_by):
            marks.setdefault(s.candidate, []).append("front")
        for shaper in ("smoother", "zv", "zvd"):
            best = choose(summaries, self.objective, self.bound, shaper, self.rank_by)
            if best is not None:
                marks.setdefault(best.candidate, []).append(f"best {shaper}")
        for candidate, mark in (
            (Candidate("none"), "no shaping"),
            (Candidate("smoother", PAPER_TAU), "paper"),
        ):
            if reference(summaries, candidate) is not None:
                marks.setdefault(candidate, []).append(mark)
        if optimum is not None:
            marks.setdefault(optimum.candidate, []).append("OPTIMUM")
        shown = [s for s in summaries if s.candidate in marks and s.complete]
        shown.sort(key=lambda s: (s.motion_time_increase, s.key(self.rank_by)))
        lines = [
            f"  {'shaper and parameters':34s} {'motion':>8s} {'increase':>9s}  "
            f"{'residual vibration [mm]':^31s}".rstrip(),
            f"  {'':34s} {'time [s]':>8s} {'[%]':>9s}  {'nominal':>9s} {'worst':>9s} {'worst plant':>11s}",
        ]
        for s in shown:
            vibration = f"{s.vibration * 1e3:9.4f} {s.worst_vibration * 1e3:9.4f}"
            lines.append(
                f"  {s.candidate.label():34s} {s.motion_time:8.3f} {100 * s.motion_time_increase:+9.2f}  "
                f"{vibration} {_mm(s.worst_plant_vibration):>11s}  {', '.join(marks[s.candidate])}"
            )
        return lines

    def comparison(self, suffix: str) -> list[str]:
        """The optimum against the paper's tau = 0.05 s, on the paper's metrics."""
        optimum, paper = self.optimum(suffix), self.paper(suffix)
        if optimum is None:
            return ["  no candidate satisfies the bound: loosen it (see the table for what each costs)"]
        lines = [f"  optimum: {optimum.candidate.label()}"]
        if paper is None or not paper.complete:
            return lines
        lines += [
            "  against the paper's tau = 0.05 s: residual vibration "
            f"{_change(optimum.vibration, paper.vibration)} nominal "
            f"({paper.vibration * 1e3:.4f} -> {optimum.vibration * 1e3:.4f} mm), "
            f"{_change(optimum.worst_vibration, paper.worst_vibration)} worst case "
            f"({paper.worst_vibration * 1e3:.4f} -> {optimum.worst_vibration * 1e3:.4f} mm); the plant's "
            f"continuous position, worst case: {_mm(paper.worst_plant_vibration)} -> "
            f"{_mm(optimum.worst_plant_vibration)} mm",
            f"  commanded motion time {paper.motion_time:.3f} -> {optimum.motion_time:.3f} s "
            f"({_change(optimum.motion_time, paper.motion_time)}); increase over the raw S-curve "
            f"{100 * paper.motion_time_increase:+.2f} % -> {100 * optimum.motion_time_increase:+.2f} %",
        ]
        return lines

    def plot(self, path: str | Path) -> Path:
        """Residual vibration (worst case) against the motion time increase, one panel per
        tolerance; the paper's tau = 0.05 s and the optimum marked."""
        from ..measure.figures import save_figure, subplots

        panels = list(self.tolerances.items())
        figure, axes = subplots(
            1, len(panels), figsize=(6.5 * len(panels), 5.2), constrained_layout=True, squeeze=False
        )
        colours = {"none": "black", "smoother": "tab:blue", "zv": "tab:orange", "zvd": "tab:green"}

        measure = "encoder" if self.rank_by == "encoder" else "plant position"

        def y(s: Summary) -> float:
            return s.worst(self.rank_by) * 1e3

        for axis, (suffix, description) in zip(axes[0], panels, strict=True):
            summaries = [s for s in self.summaries[suffix] if s.complete]
            for shaper, colour in colours.items():
                chosen = [s for s in summaries if s.candidate.shaper == shaper]
                if chosen:
                    axis.scatter(
                        [100 * s.motion_time_increase for s in chosen],
                        [y(s) for s in chosen],
                        s=14,
                        color=colour,
                        alpha=0.6,
                        label=shaper if shaper != "none" else "no shaping",
                    )
            front = pareto(summaries, self.rank_by)
            axis.step(
                [100 * s.motion_time_increase for s in front],
                [y(s) for s in front],
                where="post",
                color="grey",
                lw=1,
                label="non-dominated",
            )
            paper, optimum = self.paper(suffix), self.optimum(suffix)
            if paper is not None and paper.complete:
                axis.scatter(
                    [100 * paper.motion_time_increase],
                    [y(paper)],
                    marker="*",
                    s=220,
                    color="tab:red",
                    zorder=5,
                    label="paper: smoother tau = 0.05 s",
                )
            if optimum is not None:
                axis.scatter(
                    [100 * optimum.motion_time_increase],
                    [y(optimum)],
                    marker="o",
                    s=140,
                    facecolors="none",
                    edgecolors="tab:purple",
                    linewidths=2,
                    zorder=6,
                    label=f"optimum: {optimum.candidate.label()}",
                )
            if self.objective == "vibration":
                axis.axvline(
                    100 * self.bound,
                    color="tab:purple",
                    ls="--",
                    lw=1,
                    label=f"bound: +{100 * self.bound:g} %",
                )
            else:
                axis.axhline(
                    self.bound * 1e3,
                    color="tab:purple",
                    ls="--",
                    lw=1,
                    label=f"bound: {self.bound * 1e3:g} mm",
                )
            axis.set(
                xlabel="commanded motion time increase over the raw S-curve [%]",
                ylabel=f"residual vibration ({measure}), worst case over the plants [mm]",
                title=f"motion completion {description.split(' (')[0]}",
                xscale="symlog",
            )
            axis.set_xlim(left=0.0)
            axis.set_xticks([0, 1, 2, 5, 10, 20, 50, 100], ["0", "1", "2", "5", "10", "20", "50", "100"])
            axis.grid(True, alpha=0.3)
            axis.legend(fontsize=8)
        figure.suptitle(
            "Command shaping on the robot track: the trade-off, robust over"
            + ("\n" if as_uncertainty(self.uncertainty).source else " ")
            + as_uncertainty(self.uncertainty).describe()
        )
        saved = save_figure(figure, path)
        return saved


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.4f}"


def _change(new: float, old: float) -> str:
    if old == 0:
        return "n/a (reference is 0)"
    return f"{100 * (new / old - 1):+.1f} %"
