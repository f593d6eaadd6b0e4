"""The report's sections on the experiments: Table III on the three plants, the commanded motion
time and throughput, the smoother's tail, the repeatability, and the list of the paper's claims."""

from __future__ import annotations

from dataclasses import replace

from fmus.trajectory_generator import scurve_durations

from ..measure.loop import (
    ORIGINAL,
    derivative_gain,
)
from ..system.track import (
    CRITICAL_DAMPING,
    INCH,
    PAPER,
)
from .analysis import (
    inertia_from_table,
)
from .experiments import (
    DAMPING_TOLERANCE,
    IMPROVEMENT_TOLERANCE,
    MM,
    MOTION_TIME_TOLERANCE,
    PAPER_MOTION_TIME_INCREASE,
    PAPER_PID_IMPROVEMENT,
    PAPER_REPEATABILITY,
    PAPER_SMOOTHER_IMPROVEMENT,
    PAPER_TABLE_III,
    PAPER_THROUGHPUT_LOSS,
    PAPER_THROUGHPUT_SECONDS,
    PAPER_WAFERS_PER_HOUR,
    Case,
    MoveRun,
    Reproduction,
    command_completion,
    plants,
    repeatability,
    smoother_tail,
    throughput_loss,
)
from .sections_cycle import cycle_blocks, cycle_rows
from .sections_model import _analysis_rows, parameter_estimates, tuning_limits
from .text import Block, Table, _mean, difference, fmt, improvement, quote, verdict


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
    rows += cycle_rows(data)  # the throughput on the wafer-handling cycle (.sections_cycle)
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
    blocks.extend(cycle_blocks(data))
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
        ("image", ("Move time increase vs completion tolerance", "figures/motion_time.png")),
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
    o = ORIGINAL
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
    kick = None if kd is None else 100 * derivative_gain(replace(o, kd=kd), data.chain.sample_time) / 2**15
    items.append(
        "Critical damping out of reach of the PID under its constraints: lowering KP alone reaches zeta "
        f"{fmt(limits['zeta_best'])} at best"
        + (
            ""
            if kd is None
            else f"; KD {fmt(kd)} reaches {fmt(CRITICAL_DAMPING)} with a DAC kick of "
            f"{fmt(kick)} % of full scale per encoder count"
        )
        + (" - consistent." if limits["zeta_best"] < CRITICAL_DAMPING else " - not consistent.")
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
    a1 = inertia_from_table()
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
