"""The report's sections on the model: parameter determination (paper, section 3), the root
cause (section 5: the loop's poles, damping ratios and root locus) and the tuning limits."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from fmus.trajectory_generator import scurve_durations, scurve_state

from ..measure.loop import (
    ORIGINAL,
    Chain,
    Gains,
    closed_loop,
    damping_scan,
    derivative_gain,
    following_error,
    gain_for_damping,
    quantization_noise,
    sample_time_for_damping,
)
from ..system.description import default_system
from ..system.moves import Move
from ..system.track import (
    CRITICAL_DAMPING,
    GRAVITY_IN,
    INCH,
    LB_IN,
    PAPER,
    TABLE_I,
    damping_from_constant_speed,
)
from .analysis import (
    BREAKAWAY_OFFSET,
    ConstantSpeedRun,
    inertia_gap,
)
from .experiments import COUNT, DAMPING_TOLERANCE, FIVE_MOTIONS, MM, Reproduction, friction_profile
from .text import Block, Table, _lb_in, _mean, difference, fmt, quote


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

    def a2(run: ConstantSpeedRun, friction: float | None) -> float | None:
        """The paper's a2 of a run less ``friction`` [lb.in]; None without a friction."""
        if friction is None:
            return None
        return damping_from_constant_speed(abs(run.mean_torque) / LB_IN, friction, run.speed)

    a2_paperway = {d: a2(r, all_avg) for d, r in cs.items()}
    a2_direction = {d: a2(r, f_avg if d > 0 else b_avg) for d, r in cs.items()}
    paper_speed = PAPER.test_speed / PAPER.encoder_resolution
    a2_paper_data = damping_from_constant_speed(PAPER.test_torque, PAPER.friction_average, paper_speed)
    a2_paper_peak = damping_from_constant_speed(PAPER.test_torque, PAPER.friction_peak, paper_speed)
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
    gap = inertia_gap()
    a1 = gap.computed
    blocks: list[Block] = [("h2", "1. Parameters (paper, section 'Parameter determination')")]
    travel_from_table = (TABLE_I.r2 * TABLE_I.r0 / TABLE_I.r1) / PAPER.encoder_resolution * 1e3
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
                f"Eq. (4) on Table I (m = {TABLE_I.weight:g} lb turned into mass with g = "
                f"{GRAVITY_IN:g} in/s^2) gives a1 = {fmt(gap.computed, 4)} lb.in.s^2, "
                f"{100 * (gap.computed / gap.printed - 1):+.1f} % against the printed {fmt(gap.printed)}. No "
                "single slip in Table I explains it exactly; what would close it alone: a weight of "
                f"{fmt(gap.weight_needed)} lb instead of {TABLE_I.weight:g} (the belt, the carriage and "
                "cables not counted in 'robot plus platform'); a pulley radius r2 of "
                f"{fmt(gap.r2_needed, 4)} in instead of {TABLE_I.r2:g} (the belt's pitch line lies "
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
                f"{BREAKAWAY_OFFSET:g} counts away is a pure integrator, so the torque rises by "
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


def _retuned(original: Gains) -> Gains:
    """The paper's new PID: KD doubled."""
    return replace(original, kd=2.0 * original.kd)


def _analysis_rows(chain: Chain, original: Gains = ORIGINAL) -> dict:
    retuned = _retuned(original)
    loops = {}
    for convention in ("galil", "textbook"):
        for gains in (original, retuned):
            for sampled in (False, True):
                g = replace(gains, convention=convention)
                loops[convention, gains.kd, sampled] = closed_loop(g, chain, sampled)
    return loops


def analysis_section(
    chain: Chain, following: dict | None = None, travel: float = COUNT, original: Gains = ORIGINAL
) -> list[Block]:
    """Section 2 of the report: the root-cause analysis, from the chain's constants alone.

    ``following`` maps case labels to the co-simulated peak following error [m] (optional);
    ``travel`` is the track travel per encoder count [m]; ``original``: the gains of ORG (the
    paper's, or your own track's), the new PID doubling its KD.
    """
    retuned = _retuned(original)
    loops = _analysis_rows(chain, original)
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
        for gains in (original, retuned):
            for sampled in (False, True):
                loop = loops[convention, gains.kd, sampled]
                paper = PAPER.damping_ratio if gains is original else None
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
    galil_c, galil_s = loops["galil", original.kd, False], loops["galil", original.kd, True]
    text_c = loops["textbook", original.kd, False]
    implied = sample_time_for_damping(PAPER.damping_ratio, original, chain)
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
    blocks.extend(_limits_section(chain, following, travel, original))
    return blocks


def _complex(z: complex) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-12 * max(1.0, abs(z)):
        return fmt(z.real, 4)
    return f"{fmt(z.real, 4)} {'+' if z.imag >= 0 else '-'} {fmt(abs(z.imag), 4)}j"


@functools.lru_cache(maxsize=8)
def tuning_limits(chain: Chain, original: Gains = ORIGINAL) -> dict:
    """What the root locus allows: KP and KD for zeta 0.707, and their costs (see the report)."""
    retuned = _retuned(original)
    kp_grid = np.geomspace(original.kp, original.kp / 1000.0, 300)
    zetas, growth = damping_scan("kp", kp_grid, original, chain)
    best = int(np.argmax(zetas))
    unstable = np.flatnonzero(growth >= 0.0)
    kd_critical = gain_for_damping(CRITICAL_DAMPING, "kd", original, chain)
    kd_critical_sampled = gain_for_damping(CRITICAL_DAMPING, "kd", original, chain, sampled=True)
    kp_with_retuned = gain_for_damping(CRITICAL_DAMPING, "kp", retuned, chain)
    return {
        "kp_best": float(kp_grid[best]),
        "zeta_best": float(zetas[best]),
        "kp_unstable": None if unstable.size == 0 else float(kp_grid[unstable[0]]),
        "kd_critical": kd_critical,
        "kd_critical_sampled": kd_critical_sampled,
        "kp_with_retuned": kp_with_retuned,
    }


def _scurve_counts(motion: Move, sample_time: float, travel: float, n: int) -> np.ndarray:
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


def _limits_section(
    chain: Chain, following: dict | None, travel: float, original: Gains = ORIGINAL
) -> list[Block]:
    retuned = _retuned(original)
    limits = tuning_limits(chain, original)
    T = chain.sample_time
    full_scale = 2**15  # DAC counts, +-10 V
    motion = FIVE_MOTIONS[0]
    command = _scurve_counts(motion, T, travel, round(1.2 / T))
    peak = {}
    for label, gains in (("original", original), ("kp_best", replace(original, kp=limits["kp_best"]))):
        peak[label] = float(np.max(np.abs(following_error(gains, command, chain)))) * travel
    rows = []
    kick = {label: derivative_gain(g, T) for label, g in (("original", original), ("retuned", retuned))}
    ratio = closed_loop(retuned, chain).damping_ratio / closed_loop(original, chain).damping_ratio
    kd_c = limits["kd_critical"]
    o, r, z = original, retuned, fmt(CRITICAL_DAMPING, 3)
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
            "n/a" if kd_c is None else f"x {fmt(kd_c / original.kd, 3)} the original KD",
            "what the root locus allows",
        )
    )
    if kd_c is not None:
        critical = replace(original, kd=kd_c)
        for label, gains in (
            (f"KD {o.kd:g}", o),
            (f"KD {r.kd:g}", r),
            (f"KD {fmt(kd_c)}", critical),
        ):
            d = derivative_gain(gains, T)
            noise = quantization_noise(gains, T)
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
                f"x {fmt(limits['kp_with_retuned'] / original.kp, 3)} the original KP",
                f"both levers together still need KP below {o.kp:g} (larger following error)",
            )
        )
    kick_critical = None if kd_c is None else 100 * derivative_gain(replace(o, kd=kd_c), T) / full_scale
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
                + (f"never reaches {z}; " if limits["zeta_best"] < CRITICAL_DAMPING else f"reaches {z}; ")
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
