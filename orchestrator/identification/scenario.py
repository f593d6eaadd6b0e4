"""``robotrack identify --scenario-out TRACK.toml``: the identified track as a scenario.

The scenario sets what the identification found and what the log was made with, in the
parameters of the FMUs (SI), so that ``robotrack run``, ``sweep``, ``optimize``, ``tune`` and
``reproduce`` run the user's track instead of the paper's:

- ``[components.plant]``: TrackPlant with a1 (``inertia``), a2 (``damping``), m_f
  (``coulomb_friction`` = ``static_friction``: eq. (3) has one friction torque, the Coulomb
  friction equal to the static), the friction model identified (``friction_asymmetry``: 0 for
  the Coulomb model, the estimate for the directional one) and ``friction_ripple = 0`` (the
  model has no variation along the track);
- ``[components.servo]``: ServoChain with the servo chain that made the logged torque (its gains,
  convention, sample time, DAC, amplifier, torque constant and encoder), from ``--servo``, else
  the log's header (``# servo.kp = 320.0`` lines, which ``robotrack record`` writes), else the
  paper's;
- ``[identification]`` (:mod:`orchestrator.system.identified`): the provenance (tool and version, date,
  method, friction model, each log's path, SHA-256, samples, rate and EI) and the standard errors
  (the noise model's, SI), which ``robotrack optimize`` turns into its plant variants.

Comments at the top repeat the estimates in the paper's units with their standard errors, the
correlations and the EI, for the reader; nothing reads them. The file is written atomically.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path

from .. import __version__
from ..files import write_text
from ..system.identified import PLANT_PARAMETERS, TABLE
from .estimate import Fit
from .logs import QUANTITIES, Log
from .reconstruct import SERVO_PARAMETERS


def sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, hexadecimal."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _value(value) -> str:
    """A TOML value: a string quoted (JSON's escapes are TOML's), a number exact (``repr``)."""
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{value!r} has no TOML form here")
    return repr(value)


def _inline(values: Mapping[str, object]) -> str:
    return "{ " + ", ".join(f"{name} = {_value(v)}" for name, v in values.items()) + " }"


def plant_parameters(fit: Fit) -> dict[str, float]:
    """TrackPlant's parameters (SI) of the identified model."""
    p = fit.parameters
    return {
        "inertia": float(p["inertia"]),
        "damping": float(p["damping"]),
        "coulomb_friction": float(p["friction"]),
        "static_friction": float(p["friction"]),
        "friction_asymmetry": float(p.get("asymmetry", 0.0)),
        "friction_ripple": 0.0,
    }


def servo_parameters(fit: Fit) -> dict[str, object]:
    """ServoChain's parameters (SI) of the servo that made the logged torque."""
    values = {}
    for name in SERVO_PARAMETERS:
        value = getattr(fit.servo, name)
        exact = isinstance(value, (str, int)) and not isinstance(value, bool)  # the convention, dac_bits
        values[name] = value if exact else float(value)
    return values


def scenario_text(
    fit: Fit,
    logs: Sequence[Log],
    friction: str,
    servo_source: str,
    date: datetime | None = None,
) -> str:
    """The scenario file's text (TOML) for an identification ``fit`` of ``logs``."""
    date = date or datetime.now(tz=UTC)
    stamp = date.strftime("%Y-%m-%dT%H:%M:%SZ")
    plant, servo = plant_parameters(fit), servo_parameters(fit)
    lines = [
        f"# Your track, identified by robotrack {__version__} (robotrack identify, {stamp}) from",
        *(f"#   {log.name}" for log in logs),
        "# robotrack run, sweep, optimize, tune and reproduce take it as a scenario; it starts from the",
        "# default system (the paper's 17.5 in move): set your own move in [components.trajectory].",
        "#",
        f"# The model: eq. (3), {friction} friction, method {fit.method}. The estimates, their standard",
        "# errors (the residual's noise model) and the paper's identified values:",
    ]
    for name in fit.free:
        si, paper, factor, symbol = QUANTITIES[name]
        value, error = fit.parameters[name], fit.standard_error.get(name)
        relative = "" if not error or not value else f" (+-{100 * error / abs(value):.2g} %)"
        paper_value = f"{value / factor:.5g} {paper}" if paper != "1" else f"{value:.5g}"
        lines.append(
            f"#   {symbol:4s} = {value:.6e} {si if si != '1' else '':10s} = {paper_value:24s} std. error "
            f"{error:.3g}{relative}"
        )
    for name, value in fit.fixed.items():
        if name in QUANTITIES and name not in fit.free:
            lines.append(f"#   {QUANTITIES[name][3]:4s} = {value:.6e} held (not estimated)")
    pairs = [
        f"{QUANTITIES[a][3]}-{QUANTITIES[b][3]} {fit.correlation[i, j]:+.2f}"
        for i, a in enumerate(fit.free)
        for j, b in enumerate(fit.free)
        if i < j
    ]
    if pairs:
        lines.append(f"#   correlation: {', '.join(pairs)}")
    boot = fit.bootstrap
    if boot is not None and boot.replicas >= 2:
        lines += [
            "#   (less the bias that a parametric bootstrap of the closed loop measured,",
            f"#   {boot.replicas} replicas; its uncertainty is in the std. errors)",
        ]
    lines += [f"#   EI on the motor speed {fit.ei[log.name]:.4f} ({log.name})" for log in logs]
    lines += [
        "#   (paper, section 4: a1 = 0.028 lb.in.s^2, a2 = 0.0057 lb.in.s/rad, m_f = 0.66 lb.in; Table II EI",
        "#   0.047 to 0.196)",
        "# The servo chain that made the logged torque, from",
        f"#   {servo_source}",
        "# A Galil controller's KD register value KD_reg is kd = KD_reg * sample_time (the galil",
        "# convention takes KD in seconds).",
        "# What the plant does not identify (the track's travel per encoder count, its compliance) is",
        "# the default's.",
        "",
        "[components.plant]",
        'fmu = "TrackPlant"',
        f"parameters = {_inline(plant)}",
        "",
        "[components.servo]",
        f"parameters = {_inline(servo)}",
        "",
        f"[{TABLE}]",
        f"tool = {_value(f'robotrack {__version__}')}",
        f"date = {_value(stamp)}",
        f"method = {_value(fit.method)}",
        f"friction_model = {_value(friction)}",
        "logs = [",
    ]
    for log in logs:
        record = {
            "path": log.name,
            "sha256": sha256(log.name),
            "samples": len(log.time),
            "rate": round(1.0 / log.interval, 9),
            "ei": float(fit.ei.get(log.name, math.nan)),
        }
        lines.append(f"  {_inline(record)},")
    lines += ["]", "", f"[{TABLE}.standard_error]  # SI, by the plant parameter"]
    for name in fit.free:
        error = fit.standard_error.get(name)
        if error is not None and math.isfinite(error):
            lines.append(f"{PLANT_PARAMETERS[name]} = {_value(float(error))}")
    return "\n".join(lines) + "\n"


def write_scenario(path: str | Path, fit: Fit, logs: Sequence[Log], friction: str, servo_source: str) -> Path:
    """Write the scenario of ``fit`` to ``path``, atomically (never a half-written file)."""
    return write_text(path, scenario_text(fit, logs, friction, servo_source))
