"""The report's section on the paper's open question: the optimal shaper (``robotrack optimize``)
against the paper's tau = 0.05 s on the paper's own metrics."""

from __future__ import annotations

from ..engine.master import Result
from ..measure.metrics import (
    DEFAULT_WINDOW,
)
from ..sweep import shaping
from .experiments import (
    MM,
    PAPER_MOTION_TIME_INCREASE,
    PAPER_TABLE_III,
    PAPER_THROUGHPUT_LOSS,
    PAPER_THROUGHPUT_SECONDS,
    PAPER_WAFERS_PER_HOUR,
    Configuration,
    Reproduction,
    command_completion,
    throughput_loss,
)
from .sections_experiments import _mm
from .text import Block, Table, difference, fmt, quote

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
        else f"each on the nominal plant and the {n - 1} corners of "
        f"{shaping.as_uncertainty(study.uncertainty).describe()}"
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
                else ": the largest over the nominal plant and the corners of "
                f"{shaping.as_uncertainty(study.uncertainty).describe()}"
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
            intro
            + "Here it ran through its Python API (`orchestrator.sweep.optimize.optimize`) "
            + f"on {motion.label}, "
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
