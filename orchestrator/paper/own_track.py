"""``robotrack reproduce --scenario TRACK.toml``: the paper's analysis on your own track.

The same experiments as the paper's report (:mod:`.experiments`), with the scenario's plant and
servo (``robotrack identify --scenario-out`` writes such a scenario, docs/your-track.md) in place
of the paper's: the root cause on your loop, the three cases of Table III on your track (ORG =
your KD, KD doubled, the acceleration smoother at the paper's tau = 0.05 s) over the five motions,
the motion time and throughput, the repeatability, and the optimal shaper (robust over the
identification's standard errors). The paper's columns quote another track, so they are left out;
your own measured residual vibrations (``--measured ORG=MM`` ...) take the place of its Table III
where given. Left out as well, and the report says so: the paper's Table I and parameter tests on
its virtual track (your track's parameters are the identification's, shown with their standard
errors and provenance instead), the compliant belt/arm plant (its modes are assumptions about the
paper's track), the wafer cycle and the list of the paper's claims.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

from fmus.servo_chain import DEFAULT_GAINS

from .. import __version__
from ..errors import UsageError
from ..system.description import Component
from ..system.identified import Identification, read_identification
from ..system.scenario import load_scenario
from ..system.track import LB_IN, PAPER
from .experiments import MM, Case, Configuration, Reproduction
from .text import Block, Table, difference, fmt, improvement

#: ``--measured`` names of the three cases, and their labels in the report
MEASURED_CASES = {"ORG": "ORG", "new-pid": "New PID", "smoother": "AC smoother"}
#: a column quoting the paper (left out on your track)
_PAPER_COLUMNS = ("paper", "difference", "reason")


@dataclass(frozen=True)
class OwnTrack:
    """Your track: the scenario's path and name, its plant component and servo parameters, its
    identification (None if it has none), and your measured residual vibrations [m] by case label."""

    path: Path
    name: str
    plant: Component
    servo: Mapping[str, object]
    identification: Identification | None = None
    measured: Mapping[str, float] = field(default_factory=dict)


def parse_measured(items: Sequence[str]) -> dict[str, float]:
    """``["ORG=1.2", "smoother=0.5"]`` (mm) -> {case label: residual vibration [m]}."""
    measured = {}
    for item in items:
        key, equals, text = item.partition("=")
        key = key.strip()
        if not equals or key not in MEASURED_CASES:
            raise UsageError(
                f"--measured {item!r}: expected CASE=MM with CASE one of {', '.join(MEASURED_CASES)}, "
                "e.g. ORG=1.35 (your track's residual vibration of that case, mm)"
            )
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--measured {item!r}: {text.strip()!r} is not a number of mm") from None
        if not (math.isfinite(value) and value >= 0):
            raise UsageError(f"--measured {item!r}: must be a finite number of mm >= 0")
        measured[MEASURED_CASES[key]] = value / MM
    return measured


def own_track(path: str | Path, measured: Mapping[str, float] | None = None) -> OwnTrack:
    """Your track from a scenario file (refused, naming it, unless its plant is a TrackPlant)."""
    path = Path(path)
    system, _ = load_scenario(path)
    plant = system.component("plant")
    if plant.fmu != "TrackPlant":
        raise UsageError(
            f"--scenario {path}: its plant is {plant.fmu}; the report on your track takes the rigid "
            "TrackPlant that robotrack identify --scenario-out writes"
        )
    servo = dict(system.component("servo").parameters)
    return OwnTrack(path.resolve(), path.stem, plant, servo, read_identification(path), dict(measured or {}))


def configuration(track: OwnTrack, config: Configuration) -> Configuration:
    """``config`` on your track: the three cases from your KD, your plant alone, no cycle; the
    optimizer robust over the identification's uncertainty (its default for such a scenario)."""
    kd = float(track.servo.get("kd", DEFAULT_GAINS["kd"]))
    cases = (
        Case("ORG", kd, 0.0),
        Case("New PID", 2.0 * kd, 0.0),
        Case("AC smoother", kd, PAPER.smoother_time_constant),
    )
    return replace(config, track=track, cases=cases, compliant=False, cycle=None, optimizer_uncertainty=None)


def _identified_section(data: Reproduction) -> list[Block]:
    """Section 1 on your track: the identified parameters with their standard errors, the logs."""
    track: OwnTrack = data.config.track
    plant = data.plant_parameters["plant"]
    identification = track.identification
    errors = identification.standard_error if identification else {}
    rows = []
    for name, symbol, paper_unit, scale in (
        ("inertia", "a1", "lb.in.s^2", LB_IN),
        ("damping", "a2", "lb.in.s/rad", LB_IN),
        ("coulomb_friction", "m_f", "lb.in", LB_IN),
        ("friction_asymmetry", "asymmetry", "1", 1.0),
    ):
        value, error = plant[name], errors.get(name)
        relative = "" if not error or not value else f" ({100 * error / value:.2g} %)"
        rows.append(
            (
                symbol,
                f"{value:.6g}",
                f"{value / scale:.5g} {paper_unit if paper_unit != '1' else ''}".strip(),
                "not estimated" if error is None else f"{error:.3g}{relative}",
            )
        )
    blocks: list[Block] = [
        ("h2", "1. Your track's parameters (identified)"),
        (
            "table",
            Table(
                f"Table 1: the plant of {track.name} (SI, the paper's units beside)",
                ("parameter", "value (SI)", "paper units", "standard error (SI)"),
                tuple(rows),
            ),
        ),
    ]
    if identification is None:
        blocks.append(("p", f"{track.name} has no [identification] table: its values are as written there."))
        return blocks
    logs = [
        f"`{log.path}`: {log.samples} samples at {log.rate:.4g} Hz, EI {log.ei:.4f}, SHA-256 "
        f"`{log.sha256[:16]}...`"
        for log in identification.logs
    ]
    blocks.append(
        (
            "p",
            (
                f"Identified by {identification.tool} on {identification.date} (method "
                f"{identification.method}, {identification.friction_model} friction) from the log(s) below; "
                "EI on the motor speed (the paper's Table II had 0.047 to 0.196 on its track). The parameter "
                "tests of the paper's section 3 (breakaway, constant speed) run on the identified plant "
                "and are drawn in the figures; the paper's Table I is its own track's and is left out."
            ),
        )
    )
    blocks.append(("list", logs))
    return blocks


def _strip(block: Block, measured: Mapping[str, float]) -> Block | None:
    """A table without the columns that quote the paper; Table 4's with your measurements instead."""
    kind, payload = block
    if kind != "table":
        return block
    table: Table = payload
    columns, rows = list(table.columns), [list(r) for r in table.rows]
    if table.title.startswith("Table 4") and measured and "case" in columns:
        case, model = columns.index("case"), columns.index("this model [mm]")
        base = measured.get("ORG")
        for row in rows:
            value = measured.get(row[case])
            row.append(fmt(None if value is None else value * MM, 3))
            try:
                simulated = float(row[model])
            except ValueError:
                simulated = None
            row.append(difference(simulated, None if value is None else value * MM))
            row.append(fmt(improvement(value, base), 3))
        columns += ["your measurement [mm]", "this model - yours", "your improvement [%]"]
    keep = [i for i, c in enumerate(columns) if not c.lower().startswith(_PAPER_COLUMNS) and "paper" not in c]
    rows = [r for r in rows if "paper" not in str(r[0])]  # a quantity of the paper's track
    if len(keep) < 2:
        return None
    return (
        "table",
        replace(
            table,
            columns=tuple(columns[i] for i in keep),
            rows=tuple(tuple(r[i] for i in keep) for r in rows),
        ),
    )


def own_track_blocks(data: Reproduction, sections: Sequence[list[Block]]) -> list[Block]:
    """The report on your track: its header, section 1 (the identification), then ``sections``
    (the root cause, the experiments, the optimizer) with the paper's columns left out."""
    import control
    import fmpy

    track: OwnTrack = data.config.track
    when = datetime.fromtimestamp(data.started, tz=UTC).strftime("%Y-%m-%d %H:%M UTC")
    kd = data.config.cases[0].kd
    measured = (
        "Your measured residual vibrations (--measured) stand beside the model's in Table 4."
        if track.measured
        else "No measurements of your own were given (--measured ORG=MM, new-pid=MM, smoother=MM): Table 4 "
        "has the model's numbers only."
    )
    blocks: list[Block] = [
        ("h1", f"Your track, {track.name}: the paper's analysis on it"),
        (
            "p",
            (
                "The method of Tao, Zhang, Ma, Yun ('Industrial robot track modeling and vibration "
                f"suppression') applied to the track of `{track.name}.toml` by `robotrack reproduce "
                f"--scenario` on {when}, robotrack {__version__}, in {data.elapsed:.1f} s (python-control "
                f"{control.__version__}, fmpy {fmpy.__version__}). The plant and the servo are the "
                f"scenario's; the paper's three cases run on them: ORG is your KD {kd:g} s, New PID doubles "
                f"it ({2 * kd:g} s), AC smoother adds the paper's tau = {PAPER.smoother_time_constant:g} s. "
                "Every number was computed while this report was made."
            ),
        ),
        (
            "p",
            (
                "What differs from the paper's report: the columns that quote the paper are left out (the "
                f"paper measured another track). {measured} Left out too: the paper's Table I, its virtual "
                "track's friction, the compliant belt/arm plant (its modes are assumptions about the paper's "
                "track), the wafer cycle and the list of the paper's claims. The text between the tables is "
                "the report's own and speaks of the paper where it explains a method."
            ),
        ),
    ]
    blocks += _identified_section(data)
    for section in sections:
        blocks += [b for b in (_strip(block, track.measured) for block in section) if b is not None]
    return blocks
