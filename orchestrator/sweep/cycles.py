"""Sweeps and the optimal shaper on a cycle of moves: the throughput, not one move.

A sweep or ``robotrack optimize`` whose base scenario runs a cycle (a ``[cycle]`` table,
:mod:`orchestrator.system.cycles`) measures each point on the whole cycle (:data:`CYCLE_METRICS`, SI):

- ``cycle_time``: the last complete cycle's time, and ``moves_per_hour`` from it;
- ``motion_time``, ``in_position_time``: the means over the last cycle's moves (commanded motion,
  and to the generator's completion by its rule);
- ``residual_vibration`` (encoder), ``residual_vibration_plant`` (the plant's continuous
  position), ``residual_vibration_end_effector`` (CompliantTrackPlant's), ``settling_time``: the
  largest over the last cycle's moves (each over the window from its command's completion, cut
  at the next move's start);
- ``completion_time``: when the last move completed.

With ``stop_time = "auto"`` a point runs to the command-rule schedule of its cycle plus an
allowance for the in-position check (:func:`orchestrator.system.cycles.cycle_stop_time`), and once more
with four times the allowance if its cycle did not complete; a cycle that still does not
complete, or does not within a given stop time, is a failed point with that message.

:func:`orchestrator.sweep.optimize.optimize_cycle` is ``robotrack optimize`` on a cycle: the
candidate shapers of :mod:`.shaping` (none, the smoother over tau, ZV and ZVD around the closed
loop's mode) on every plant variant, ranked by the worst-case cycle time over the variants (the
least throughput the track can count on), optionally within a bound on the worst-case residual
vibration; the loss of each against the unshaped cycle (``shaper = "none"``, always a candidate)
on the same plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..engine.simulators import run_kept
from ..errors import SweepError
from ..measure.figures import MM
from ..measure.metrics import DEFAULT_WINDOW, result_cycle_metrics, throughput_loss
from ..system.cycles import cycle_stop_time, is_cycle
from ..system.description import Experiment, System
from . import shaping

#: the metric columns of a point whose base runs a cycle
CYCLE_METRICS = (
    "cycle_time",
    "moves_per_hour",
    "motion_time",
    "in_position_time",
    "residual_vibration",
    "residual_vibration_plant",
    "residual_vibration_end_effector",
    "settling_time",
    "completion_time",
)
_RETRY_ALLOWANCE = 4.0  # times the in-position allowance, for the second run of a point under "auto"


def runs_a_cycle(system: System, trajectory: str = "trajectory") -> bool:
    """Whether ``system``'s trajectory instance is the built-in generator running a cycle."""
    component = next((c for c in system.components if c.name == trajectory), None)
    return component is not None and component.fmu == "TrajectoryGenerator" and is_cycle(component.parameters)


def _worst(values) -> float | None:
    values = [v for v in values if v is not None]
    return max(values) if values else None


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def cycle_point_metrics(result, window: float = DEFAULT_WINDOW) -> dict:
    """The :data:`CYCLE_METRICS` of one point's result (see the module docstring)."""
    metrics = result_cycle_metrics(result, window=window)
    last = metrics.of_cycle(max(m.cycle for m in metrics.moves))
    row = dict.fromkeys(CYCLE_METRICS)
    row.update(
        cycle_time=metrics.cycle_time,
        moves_per_hour=metrics.moves_per_hour,
        motion_time=_mean(m.motion_time for m in last),
        in_position_time=_mean(m.in_position_time for m in last),
        residual_vibration=_worst(m.residual_vibration for m in last),
        settling_time=_worst(m.settling_time for m in last),
    )
    for column, output in (
        ("residual_vibration_plant", "plant.position"),
        ("residual_vibration_end_effector", "plant.end_effector_position"),
    ):
        if output in result.columns:
            other = result_cycle_metrics(result, measured=output, window=window)
            row[column] = _worst(m.residual_vibration for m in other.of_cycle(last[0].cycle))
    completions = [m.start + m.in_position_time for m in metrics.moves if m.in_position_time is not None]
    row["completion_time"] = completions[-1] if metrics.complete else None
    return row


def evaluate_cycle(system: System, settings: Mapping, task: Mapping, progress: Callable) -> dict:
    """Run one point whose system runs a cycle; its ``stop_time`` and :data:`CYCLE_METRICS`.

    Raises :class:`SweepError` if the cycle does not complete (the point is then recorded failed).
    """
    settings = dict(settings)
    auto = settings["stop_time"] == "auto"
    attempts = (1.0, _RETRY_ALLOWANCE) if auto else (None,)
    step = float(settings["step_size"])
    start = float(settings["start_time"])
    for allowance in attempts:
        if allowance is not None:
            stop = cycle_stop_time(system, per_move=0.2 * allowance, margin=task["window"] + 0.05)
            settings["stop_time"] = start + math.ceil((stop - start) / step - 1e-9) * step
        experiment = Experiment(**settings)
        result = run_kept(system, experiment, build_dir=Path(task["build_dir"]), progress=progress,
                          native=bool(task.get("native", False)))  # fmt: skip
        row = cycle_point_metrics(result, task["window"])
        if row["completion_time"] is not None:
            return {"stop_time": experiment.stop_time, **row}
    metrics = result_cycle_metrics(result, window=task["window"])
    raise SweepError(
        f"the cycle did not complete by stop_time = {experiment.stop_time:g} s ({metrics.completed_moves} "
        f"of {len(metrics.moves)} moves complete)"
    )


# --- the optimal shaper on a cycle -------------------------------------------------------------------


@dataclass(frozen=True)
class CycleSummary:
    """One candidate over the plant variants (SI: s, m); ``loss`` against the unshaped cycle on the
    same plant variant, as :func:`orchestrator.measure.metrics.throughput_loss`'s fraction."""

    candidate: shaping.Candidate
    cycle_time: float | None  # nominal plant
    worst_cycle_time: float | None  # the largest over the variants
    loss: float | None  # nominal, fraction of the hour (1 - unshaped / shaped)
    worst_loss: float | None  # the largest over the variants
    vibration: float | None  # nominal, the largest over the last cycle's moves (encoder)
    worst_vibration: float | None
    in_position_time: float | None  # nominal, mean per move
    failures: int

    @property
    def complete(self) -> bool:
        return self.failures == 0 and self.worst_cycle_time is not None

    def key(self) -> tuple:
        return (self.worst_cycle_time, self.cycle_time, self.worst_vibration or 0.0)


def summarize_cycles(
    rows: Sequence[tuple[shaping.Candidate, shaping.PlantVariant, Mapping]],
) -> list[CycleSummary]:
    """Group ``(candidate, variant, table row)`` by candidate; the loss against the ``none``
    candidate's row of the same variant."""
    unshaped = {v: r for c, v, r in rows if c.shaper == "none" and r.get("status") == "ok"}
    grouped: dict = {}
    for candidate, variant, row in rows:
        grouped.setdefault(candidate, []).append((variant, row))
    summaries = []
    for candidate, entries in grouped.items():
        ok = [(v, r) for v, r in entries if r.get("status") == "ok" and r.get("cycle_time") is not None]
        nominal = next((r for v, r in ok if v.nominal), None)
        losses = {}
        for v, r in ok:
            if v in unshaped and unshaped[v].get("cycle_time"):
                losses[v] = 1.0 - unshaped[v]["cycle_time"] / r["cycle_time"]
        nominal_variant = next((v for v, _ in ok if v.nominal), None)
        summaries.append(
            CycleSummary(
                candidate,
                None if nominal is None else nominal["cycle_time"],
                _worst(r["cycle_time"] for _, r in ok),
                losses.get(nominal_variant),
                _worst(losses.values()),
                None if nominal is None else nominal["residual_vibration"],
                _worst(r["residual_vibration"] for _, r in ok),
                None if nominal is None else nominal["in_position_time"],
                len(entries) - len(ok),
            )
        )
    return summaries


def choose_cycle(
    summaries: Sequence[CycleSummary], bound: float | None = None, shaper: str | None = None
) -> CycleSummary | None:
    """The least worst-case cycle time (ties: nominal cycle time, worst vibration), among the
    complete candidates (of ``shaper``) whose worst-case vibration is within ``bound`` [m]."""
    pool = [
        s
        for s in summaries
        if s.complete
        and (shaper is None or s.candidate.shaper == shaper)
        and (bound is None or (s.worst_vibration is not None and s.worst_vibration <= bound + 1e-15))
    ]
    return min(pool, key=CycleSummary.key) if pool else None


@dataclass
class CycleStudy:
    """What ``robotrack optimize`` found on a cycle; :meth:`report` and :meth:`plot` show it."""

    mode: shaping.ClosedLoopMode
    variants: list
    uncertainty: float | shaping.Uncertainty
    bound: float | None
    summaries: list[CycleSummary]
    label: str  # the cycle, in words
    moves_per_cycle: int
    runs: int = 0
    computed: int = 0
    failed: int = 0
    elapsed: float = 0.0
    where: str = ""
    failures: list[str] = field(default_factory=list)

    def optimum(self) -> CycleSummary | None:
        return choose_cycle(self.summaries, self.bound)

    def of(self, candidate: shaping.Candidate) -> CycleSummary | None:
        return next((s for s in self.summaries if s.candidate == candidate), None)

    def report(self) -> list[str]:
        n = len(self.variants)
        bound = "" if self.bound is None else f", the worst-case residual vibration <= {self.bound * MM:g} mm"
        lines = [
            f"cycle: {self.label}; closed loop (python-control): dominant mode wn = "
            f"{self.mode.frequency:.2f} rad/s, zeta = {self.mode.damping:.4f} sampled",
            f"plant uncertainty: {shaping.as_uncertainty(self.uncertainty).describe()}: "
            + ("the nominal plant only" if n == 1 else f"the nominal plant and the {n - 1} corners"),
            f"objective: the least worst-case cycle time over the plants (the throughput the track can count "
            f"on){bound}",
            f"evaluated: {len(self.summaries)} candidates, {self.runs} co-simulations ({self.failed} failed; "
            f"{self.computed} run now, the others read from the table) in {self.elapsed:.0f} s on "
            f"{self.where}",
        ]
        lines += [f"  failed: {message}" for message in self.failures[:5]]
        lines += ["", *self.table(), *self.comparison()]
        return lines

    def table(self) -> list[str]:
        marks: dict = {}
        for shaper in ("none", "smoother", "zv", "zvd"):
            best = choose_cycle(self.summaries, self.bound, shaper)
            if best is not None:
                marks.setdefault(best.candidate, []).append(
                    "no shaping" if shaper == "none" else f"best {shaper}"
                )
        paper = shaping.Candidate("smoother", shaping.PAPER_TAU)
        if self.of(paper) is not None:
            marks.setdefault(paper, []).append("paper")
        optimum = self.optimum()
        if optimum is not None:
            marks.setdefault(optimum.candidate, []).append("OPTIMUM")
        shown = sorted(
            (s for s in self.summaries if s.candidate in marks and s.complete), key=CycleSummary.key
        )
        lines = [
            f"  {'shaper and parameters':34s} {'cycle [s]':>9s} {'worst':>8s} {'moves/h':>8s} "
            f"{'loss [s/h]':>10s} {'worst':>7s} {'in pos. [s]':>11s} {'vib. [mm]':>9s} {'worst':>7s}",
        ]
        for s in shown:
            lines.append(
                f"  {s.candidate.label():34s} {s.cycle_time:9.3f} {s.worst_cycle_time:8.3f} "
                f"{3600 * self.moves_per_cycle / s.cycle_time:8.1f} {_hours(s.loss):>10s} "
                f"{_hours(s.worst_loss):>7s} "
                f"{s.in_position_time:11.3f} {_mm(s.vibration):>9s} {_mm(s.worst_vibration):>7s}  "
                f"{', '.join(marks[s.candidate])}"
            )
        return lines

    def comparison(self) -> list[str]:
        optimum = self.optimum()
        if optimum is None:
            return ["  no candidate completes the cycle on every plant within the bound"]
        lines = [f"  optimum: {optimum.candidate.label()}"]
        for name, candidate in (
            ("the unshaped cycle", shaping.Candidate("none")),
            ("the paper's tau = 0.05 s", shaping.Candidate("smoother", shaping.PAPER_TAU)),
        ):
            other = self.of(candidate)
            if other is None or not other.complete or other.candidate == optimum.candidate:
                continue
            seconds, percent = throughput_loss(optimum.cycle_time, other.cycle_time)
            lines.append(
                f"  against {name}: cycle {other.cycle_time:.3f} -> {optimum.cycle_time:.3f} s (nominal), "
                f"{seconds:+.1f} s/h ({percent:+.2f} %); worst case {other.worst_cycle_time:.3f} -> "
                f"{optimum.worst_cycle_time:.3f} s"
            )
        return lines

    def plot(self, path: str | Path) -> Path:
        """Worst-case throughput loss against the worst-case residual vibration, one point per
        candidate; the paper's tau = 0.05 s and the optimum marked."""
        from ..measure.figures import save_figure, subplots

        figure, axis = subplots(1, 1, figsize=(8, 5.5))
        colours = {"none": "black", "smoother": "tab:blue", "zv": "tab:orange", "zvd": "tab:green"}
        complete = [s for s in self.summaries if s.complete and s.worst_loss is not None]
        for shaper, colour in colours.items():
            chosen = [s for s in complete if s.candidate.shaper == shaper]
            if chosen:
                axis.scatter(
                    [100 * s.worst_loss for s in chosen],
                    [s.worst_vibration * MM for s in chosen],
                    s=16,
                    color=colour,
                    alpha=0.7,
                    label=shaper if shaper != "none" else "no shaping",
                )
        paper, optimum = self.of(shaping.Candidate("smoother", shaping.PAPER_TAU)), self.optimum()
        if paper is not None and paper.complete and paper.worst_loss is not None:
            axis.scatter([100 * paper.worst_loss], [paper.worst_vibration * MM], marker="*", s=220,
                         color="tab:red", zorder=5, label="paper: smoother tau = 0.05 s")  # fmt: skip
        if optimum is not None and optimum.worst_loss is not None:
            axis.scatter([100 * optimum.worst_loss], [optimum.worst_vibration * MM], marker="o", s=140,
                         facecolors="none", edgecolors="tab:purple", linewidths=2, zorder=6,
                         label=f"optimum: {optimum.candidate.label()}")  # fmt: skip
        if self.bound is not None:
            axis.axhline(self.bound * MM, color="tab:purple", ls="--", lw=1, label="bound")
        axis.set(
            xlabel="throughput loss against the unshaped cycle, worst case over the plants [% of the hour]",
            ylabel="residual vibration, largest of the last cycle's moves, worst case [mm]",
            title=f"Command shaping on a cycle ({self.label})",
        )
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
        return save_figure(figure, path)


def _hours(fraction: float | None) -> str:
    return "-" if fraction is None else f"{3600 * fraction:.1f}"


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value * MM:.4f}"
