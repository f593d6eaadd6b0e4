"""``robotrack identify``: options, the printed report, the model output written beside the log."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fmus.servo_chain import ENCODER_RESOLUTION

from .. import checks
from ..errors import LogError
from ..files import write_csv
from ..system.track import LB_IN
from .estimate import Fit, _parameter_names, check_values, identify, model_input, plot_fit
from .logs import (
    PAPER_EI_RANGE,
    PAPER_IDENTIFIED,
    QUANTITIES,
    SYMBOLS,
    Log,
    find_moves,
    interval_speed,
    log_settings,
    read_log,
)
from .model import cruise_measurements, direct_damping, simulate_log, speed_error_index
from .reconstruct import SERVO_PARAMETERS, parse_servo
from .scenario import write_scenario

# --- the command line -------------------------------------------------------------------------

PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def parse_assignments(text: str, option: str, torque_unit: str) -> dict[str, float]:
    """``"a1=0.0291,a2=0.0255"`` -> SI values by name; the values are in ``torque_unit``'s system."""
    values = {}
    scale_index = 2 if torque_unit == "lb.in" else None
    for item in (part.strip() for part in text.split(",")):
        key, equals, number = item.partition("=")
        key = key.strip()
        name = SYMBOLS.get(key, key)
        if not equals or name not in QUANTITIES:
            known = ", ".join(q[3] for q in QUANTITIES.values())
            raise LogError(f"{option} {item!r}: expected NAME=VALUE with NAME one of {known}, e.g. a1=0.0291")
        try:
            value = float(number)
        except ValueError:
            raise LogError(f"{option} {item!r}: {number.strip()!r} is not a number") from None
        factor = QUANTITIES[name][scale_index] if scale_index is not None else 1.0
        values[name] = value * factor
    check_values(values, option)
    return values


def _percent(error: float | None, value: float) -> str:
    if error is None or not math.isfinite(error):
        return "n/a"
    return f"+-{100.0 * error / abs(value):.2g} %" if value else f"+-{error:.3g}"


def _describe_log(log: Log) -> str:
    moves = find_moves(log)
    forward = sum(1 for m in moves if m.direction > 0)
    return (
        f"{log.name}: {len(log.time)} samples at {1.0 / log.interval:.4g} Hz over "
        f"{log.time[-1] - log.time[0]:.3f} s, {len(moves)} moves ({forward} forward, "
        f"{len(moves) - forward} backward)"
    )


def report(fit: Fit, logs: Sequence[Log], validations: Sequence[Log], friction: str) -> dict:
    """Everything the command shows, as plain data (SI values, with the paper's units beside)."""
    estimate = {}
    for name, value in fit.parameters.items():
        if name not in fit.free and name not in fit.fixed:
            continue
        si, paper, factor, symbol = QUANTITIES[name]
        jack = fit.jackknife_error.get(name) if fit.jackknife_error else None
        estimate[symbol] = {
            "name": name,
            "value": value,
            "unit": si,
            "paper_value": value / factor,
            "paper_unit": paper,
            "estimated": name in fit.free,
            "standard_error": fit.standard_error.get(name),
            "white_standard_error": fit.white_standard_error.get(name),
            "jackknife_error": jack,
            "initial": fit.initial[name],
        }
    cruise = []
    friction_used = fit.parameters["friction"]
    for log in logs:
        for c in cruise_measurements(log):
            cruise.append(
                {
                    "log": log.name,
                    "direction": "forward" if c.direction > 0 else "backward",
                    "mean_torque": c.mean_torque,
                    "mean_speed": c.mean_speed,
                    "samples": c.samples,
                    "interval": log.interval,
                    "damping_at_initial_friction": c.damping(fit.initial["friction"]),
                    "damping_at_identified_friction": c.damping(friction_used),
                    "damping_per_friction": -1.0 / abs(c.mean_speed),
                }
            )
    slope = None
    if "damping" in fit.free and "friction" in fit.free:
        i, j = fit.free.index("damping"), fit.free.index("friction")
        slope = float(fit.correlation[i, j] * fit.standard_error["damping"] / fit.standard_error["friction"])
    torque = (
        "the torque over each interval reconstructed from the logged sample and the servo's law"
        if fit.method == "reconstructed"
        else "the logged torque held between samples"
    )
    rebuilt = [
        {"log": log.name, "decimation": r.decimation, "inconsistent": r.inconsistent}
        for log, r in zip(logs, fit.reconstructions or (), strict=False)
    ]
    validation_inputs = [model_input(log, fit.method, fit.servo, fit.logged_torque)[0] for log in validations]
    return {
        "model": f"eq. (3) with {friction} friction, output error on the motor speed, driven by {torque}",
        "method": fit.method,
        "logged_torque": fit.logged_torque,
        "servo": {name: getattr(fit.servo, name) for name in SERVO_PARAMETERS},
        "reconstruction": rebuilt,
        "bootstrap": _bootstrap_report(fit),
        "noise_model": {
            "input_noise": fit.noise.input_noise,
            "angle_noise": fit.noise.angle_noise,
            "angle_noise_counts": fit.noise.angle_noise * fit.servo.encoder_resolution,
        },
        "logs": [_describe_log(log) for log in logs],
        "validation_logs": [_describe_log(log) for log in validations],
        "estimate": estimate,
        "correlation": {
            f"{QUANTITIES[a][3]}-{QUANTITIES[b][3]}": float(fit.correlation[i, j])
            for i, a in enumerate(fit.free)
            for j, b in enumerate(fit.free)
            if i < j
        },
        "ei": dict(fit.ei),
        "ei_validation": {log.name: speed_error_index(log, fit.parameters) for log in validation_inputs},
        "ei_angle": dict(fit.ei_angle),
        "paper_ei_range": list(PAPER_EI_RANGE),
        "paper_identified": {QUANTITIES[n][3]: v / LB_IN for n, v in PAPER_IDENTIFIED.items()},
        "direct_measurement": cruise,
        "damping_per_friction_in_fit": slope,
        "moves": fit.moves,
        "evaluations": fit.evaluations,
        "elapsed_s": fit.elapsed,
        "optimizer": fit.message,
    }


def _bootstrap_report(fit: Fit) -> dict | None:
    """The bootstrap's bias correction, per estimated parameter (None: not run)."""
    boot = fit.bootstrap
    if boot is None:
        return None
    return {
        "replicas": boot.replicas,
        "failed": boot.failed,
        "corrected": boot.replicas >= 2,
        "logged_torque_noise": list(boot.noise),
        "bias": {QUANTITIES[n][3]: float(b) for n, b in zip(fit.free, boot.bias, strict=True)},
        "bias_standard_error": {
            QUANTITIES[n][3]: float(v) ** 0.5 for n, v in zip(fit.free, boot.variance, strict=True)
        },
        "uncorrected": {QUANTITIES[n][3]: float(boot.uncorrected[n]) for n in fit.free},
    }


def _print_bootstrap(boot: dict) -> None:
    if not boot["corrected"]:
        print(
            f"  bootstrap: {boot['failed']} of {boot['replicas'] + boot['failed']} replicas refused by the "
            "reconstruction: no bias correction (the estimate is the fit's)"
        )
        return
    parts = []
    for symbol, bias in boot["bias"].items():
        fit = boot["uncorrected"][symbol]
        error = boot["bias_standard_error"][symbol]
        scale = 100.0 / abs(fit) if fit else math.nan
        parts.append(f"{symbol} {bias * scale:+.2g} % (+-{error * scale:.2g} %)")
    refused = f", {boot['failed']} refused" if boot["failed"] else ""
    noise = ", ".join(f"{v:.3g}" for v in boot["logged_torque_noise"])
    print(
        "  the estimator's bias at the fit, by a parametric bootstrap of the closed loop "
        f"({boot['replicas']} replicas{refused}, logged torque noise {noise} N.m): {', '.join(parts)}; "
        "removed from the estimate, its uncertainty added to the std. error"
    )


def _print_report(data: dict) -> None:
    print(f"robotrack identify: {data['model']}")
    for line in data["logs"]:
        print(f"  identification log {line}")
    for line in data["validation_logs"]:
        print(f"  validation log {line}")
    servo = data["servo"]
    for r in data["reconstruction"]:
        if r["decimation"] == 1:
            print(f"  {r['log']}: the torque needs no reconstruction (logged at the servo rate or averaged)")
            continue
        print(
            f"  {r['log']}: the torque reconstructed for the {r['decimation'] - 1} of {r['decimation']} "
            f"servo samples the logger skips (servo {servo['gain_convention']} kp {servo['kp']:g}, kd "
            f"{servo['kd']:g} s, ki {servo['ki']:g}, T {servo['sample_time']:g} s); "
            f"{100 * r['inconsistent']:.2g} % of the moving samples break the servo's law"
        )
    jack = f"jackknife ({data['moves']} moves)"
    print(
        f"\n{'estimate':>18s}{'paper units':>23s}{'std. error':>24s} {'white-residual':>15s} {jack:>20s}"
        "  start"
    )
    for symbol, e in data["estimate"].items():
        unit, paper = (u if u != "1" else "" for u in (e["unit"], e["paper_unit"]))
        start = e["initial"] / QUANTITIES[e["name"]][2]
        value, standard, jackknife = e["value"], e["standard_error"], e["jackknife_error"]
        if e["estimated"]:
            white = _percent(e["white_standard_error"], value)
            errors = f"{_percent(standard, value):>10s} {white:>15s} {_percent(jackknife, value):>20s}"
        else:
            errors = f"{'(held)':>10s} {'':>15s} {'':>20s}"
        print(
            f"  {symbol:4s}{value:>12.5e} {unit:11s}{e['paper_value']:>11.5g} {paper:13s}{errors}"
            f"  {start:.4g}"
        )
    if data["correlation"]:
        pairs = ", ".join(f"{pair} {value:+.2f}" for pair, value in data["correlation"].items())
        print(f"  correlation of the estimates: {pairs}")
    noise = data["noise_model"]
    print(
        f"  std. error from the residual's noise model: torque error {noise['input_noise']:.3g} N.m per "
        f"interval, angle {noise['angle_noise_counts']:.3g} count; the white-residual one, for comparison, "
        "understates it"
    )
    if data["bootstrap"] is not None:
        _print_bootstrap(data["bootstrap"])
    a1, a2 = data["paper_identified"]["a1"], data["paper_identified"]["a2"]
    print(f"  paper (PEM, one 17.5 in backward move): a1 = {a1:g} lb.in.s^2, a2 = {a2:g} lb.in.s/rad")
    low, high = data["paper_ei_range"]
    print(f"\nerror index EI on the motor speed (paper, Table II: {low} to {high})")
    for name, value in data["ei"].items():
        angle = data["ei_angle"][name]
        print(
            f"  {value:.4f}  {name} (identification; EI of the angle, which depends on its zero: {angle:.3g})"
        )
    for name, value in data["ei_validation"].items():
        print(f"  {value:.4f}  {name} (validation)")
    if data["direct_measurement"]:
        m_f = data["estimate"]["m_f"]
        initial, fitted = m_f["initial"] / LB_IN, m_f["paper_value"]
        print("\ndirect measurement (paper, section 3: a2 = (mean torque - m_f) / speed, at constant speed)")
        a2_at = "a2 at m_f"
        print(f"  {'':9s}{'speed':>8s}{'stretch':>9s}{'torque':>9s}{a2_at:>11s}{a2_at:>11s}  d a2 / d m_f")
        print(f"  {'':9s}{'[rad/s]':>8s}{'[s]':>9s}{'[lb.in]':>9s}{initial:>11.4g}{fitted:>11.4g}  [s/rad]")
        for c in data["direct_measurement"]:
            speed, stretch, torque = abs(c["mean_speed"]), c["samples"] * c["interval"], abs(c["mean_torque"])
            a2_initial = c["damping_at_initial_friction"] / LB_IN
            a2_fitted = c["damping_at_identified_friction"] / LB_IN
            print(
                f"  {c['direction']:9s}{speed:8.2f}{stretch:9.2f}{torque / LB_IN:9.4f}{a2_initial:11.5f}"
                f"{a2_fitted:11.5f}  {c['damping_per_friction']:.4f}"
            )
        speed = 5000 / ENCODER_RESOLUTION
        at_066, at_0855 = direct_damping(0.901, speed, 0.66), direct_damping(0.901, speed, 0.855)
        print(
            f"  the paper's numbers: (0.901 - 0.66) lb.in / {speed:.3f} rad/s = {at_066:.4f} (paper: 0.032); "
            f"with 0.855 lb.in (12.2 in, backward) {at_0855:.5f} (paper: ~0.0058)"
        )
    slope = data["damping_per_friction_in_fit"]
    if slope is not None:
        print(
            f"  in the fit, a2 trades against m_f at d a2 / d m_f = {slope:.4f} s/rad (a1 re-fitted); "
            "--fix m_f=VALUE holds m_f to show it"
        )
    print(
        f"\nidentification: {data['elapsed_s']:.2f} s, {data['evaluations']} simulations of the log"
        f" (scipy least_squares, trf: {data['optimizer']})"
    )


def servo_items(paths: Sequence[str], given: Sequence[str]) -> tuple[list[str], str]:
    """The ``--servo`` items: the logs' headers (``# servo.NAME = VALUE``), then ``given`` over
    them; and where the servo comes from, for the scenario's comment."""
    header: dict[str, tuple[str, str]] = {}
    named = {item.partition("=")[0].strip() for item in given}  # these the header does not decide
    for path in paths:
        for key, value in log_settings(path).items():
            name = key.removeprefix("servo.")
            if not key.startswith("servo.") or name == "encoder_resolution":  # that one: --counts-per-rad
                continue
            if name in header and header[name][0] != value and name not in named:
                raise LogError(
                    f"logs {header[name][1]} and {path} disagree on the servo's {name} ({header[name][0]} "
                    f"and {value} in their headers): identify logs of one servo together, or give --servo "
                    f"{name}=VALUE"
                )
            header[name] = (value, path)
    items = [f"{name}={value}" for name, (value, _) in header.items() if name not in named]
    sources = []
    if header:
        gains = [
            f"{n} {header[n][0]}" for n in ("gain_convention", "kp", "kd", "ki", "sample_time") if n in header
        ]
        sources.append(f"the log's header ({', '.join(gains) or 'no gains'}; {len(header)} parameters)")
    if given:
        sources.append(f"--servo {' '.join(given)}")
    return items + list(given), " over ".join(reversed(sources)) or "the paper's (no --servo, no header)"


def command_identify(args) -> int:
    checks.output_file(args.plot, "--plot")
    checks.output_file(args.output_file, "--output-file")
    checks.output_file(args.scenario_out, "--scenario-out")
    if args.scenario_out and Path(args.scenario_out).suffix.lower() != ".toml":
        raise LogError(f"--scenario-out {args.scenario_out!r}: a scenario is a TOML file; name it NAME.toml")
    initial = parse_assignments(args.initial, "--initial", args.torque_unit) if args.initial else {}
    fixed = {}
    for text in args.fix:
        fixed.update(parse_assignments(text, "--fix", args.torque_unit))
    _parameter_names(args.friction)
    if args.plot and Path(args.plot).suffix.lower() not in PLOT_SUFFIXES:
        raise LogError(f"--plot {args.plot}: the figure's suffix must be one of {', '.join(PLOT_SUFFIXES)}")
    options = {
        "time_column": args.time_column,
        "torque_column": args.torque_column,
        "theta_column": args.theta_column,
        "torque_unit": args.torque_unit,
        "angle_unit": args.angle_unit,
        "counts_per_rad": args.counts_per_rad,
    }
    items, servo_source = servo_items(args.logs, args.servo)
    servo = parse_servo(items, encoder_resolution=args.counts_per_rad)
    logs = [read_log(path, command_column=args.command_column, **options) for path in args.logs]
    validations = [read_log(path, command_column=args.command_column, **options) for path in args.validate]
    method = {"method": args.method, "servo": servo, "logged_torque": args.logged_torque}
    inputs = [model_input(log, **method)[0] for log in validations]  # refused before any fitting
    fit = identify(
        logs, initial, friction=args.friction, fixed=fixed, jackknife=not args.no_jackknife,
        replicas=args.replicas, **method,
    )  # fmt: skip
    data = report(fit, logs, validations, args.friction)
    if args.plot:
        roles = [("identification", log) for log in fit.inputs] + [("validation", log) for log in inputs]
        data["plot"] = str(plot_fit(fit, roles, args.plot))
    if args.output_file:
        data["output_file"] = str(write_model_output(args.output_file, fit.inputs[0], fit))
    if args.scenario_out:
        data["scenario"] = str(write_scenario(args.scenario_out, fit, logs, args.friction, servo_source))
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    _print_report(data)
    if args.plot:
        print(f"plot: {data['plot']}")
    if args.output_file:
        print(f"model output: {data['output_file']}")
    if args.scenario_out:
        print(
            f"scenario: {data['scenario']} (the identified plant, the servo from {servo_source}, the "
            f"standard errors and where they come from); run it with: robotrack run {data['scenario']}"
        )
    return 0


def write_model_output(path: str | Path, log: Log, fit: Fit) -> Path:
    """The log with the model's angle and the measured and model speed per interval, as CSV.

    ``log`` as the model saw it (``fit.inputs``): its torque column is the model's input.
    """
    rows = np.zeros(
        len(log.time) - 1,
        dtype=[(n, np.float64) for n in ("time", "torque", "theta", "model_theta", "speed", "model_speed")],
    )
    theta = simulate_log(log, fit.parameters)
    rows["time"], rows["torque"], rows["theta"] = log.time[:-1], log.torque[:-1], log.theta[:-1]
    rows["model_theta"], rows["speed"], rows["model_speed"] = (
        theta[:-1],
        log.speed,
        interval_speed(log.time, theta),
    )
    return write_csv(path, rows)
