"""The report of ``robotrack reproduce``: its blocks, rendered to Markdown and HTML, and the files.

The report is a list of blocks (:data:`.text.Block`: headings, paragraphs, lists, code, images,
tables); :func:`render_markdown` writes them as Markdown, and the HTML page is that Markdown
rendered by markdown-it-py (CommonMark with tables), in a page with a small style sheet. Files
are written atomically; ``report.html`` is written last.
"""

from __future__ import annotations

import html
import sys
from collections.abc import Sequence
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .. import __version__, checks
from ..engine.interrupt import deferred
from ..errors import UsageError
from ..files import write_text
from .experiments import (
    FULL,
    Reproduction,
    base_gains,
    compliant_modes,
    plants,
    reproduce,
    simulation_count,
)
from .figures import write_figures
from .own_track import configuration, own_track, own_track_blocks, parse_measured
from .sections_experiments import _claims_section, experiments_section
from .sections_model import _parameters_section, analysis_section
from .sections_optimizer import OPTIMIZER_TABLE, optimizer_section
from .text import Block, Table, _mean, fmt


def report_blocks(data: Reproduction) -> list[Block]:
    """The whole report as blocks (rendered to Markdown and HTML alike)."""
    import control
    import fmpy

    when = datetime.fromtimestamp(data.started, tz=UTC).strftime("%Y-%m-%d %H:%M UTC")
    following = {
        c.label: max((r.peak_following_error for r in data.select("rigid", c.label)), default=None)
        for c in data.config.cases
    }
    if data.config.track is not None:  # your own track (robotrack reproduce --scenario)
        travel = data.plant_parameters["servo"]["travel_per_count"]
        analysis = analysis_section(data.chain, following, travel, base_gains(data.config))
        sections = [analysis, experiments_section(data)]
        return own_track_blocks(data, [*sections, optimizer_section(data)])
    blocks: list[Block] = [
        ("h1", "Industrial robot track: the paper reproduced"),
        (
            "p",
            (
                "Tao, Zhang, Ma, Yun, 'Industrial robot track modeling and vibration suppression', "
                f"reproduced on robotrack {__version__}'s FMUs by `robotrack reproduce` on {when}, in "
                f"{data.elapsed:.1f} s (python-control {control.__version__}, fmpy {fmpy.__version__}, numpy "
                f"{np.__version__}). Every number in a 'this model' column was computed while this report "
                "was made; the 'paper' columns quote the paper. Paper units (lb.in, in) where the paper "
                "uses them, mm for vibrations."
            ),
        ),
    ]
    blocks += _parameters_section(data)
    blocks += analysis_section(data.chain, following, data.plant_parameters["servo"]["travel_per_count"])
    blocks += experiments_section(data)
    if "compliant" not in {p.key for p in plants(data.config)}:
        blocks.append(
            ("p", "The compliant belt/arm plant is not built in: the rigid model's amplitudes stand alone.")
        )
    else:
        modes = compliant_modes(data.compliant_parameters)
        org = _mean(r.vibration for r in data.select("rigid", data.config.cases[0].label))
        counts = None if org is None else org / data.plant_parameters["servo"]["travel_per_count"]
        blocks.append(("h3", "The rigid model's amplitudes and the compliant plant"))
        blocks.append(
            (
                "p",
                (
                    "The rigid model cannot give the paper's absolute amplitudes: the paper's laser "
                    "measured the robot's end-effector, which swings on the arm and belt, while a rigid "
                    f"track only shows the servo's own ringing at the encoder ({fmt(counts, 3)} counts "
                    "peak-to-peak on average for ORG). The compliant plant adds an arm mode and a belt mode "
                    f"with assumed stiffnesses (arm {fmt(modes['arm'][0], 3)} Hz at damping ratio "
                    f"{fmt(modes['arm'][1], 2)} on a held platform, belt {fmt(modes['belt'][0], 3)} Hz at "
                    f"{fmt(modes['belt'][1], 2)} with the motor held; not identified, not tuned): its "
                    "end-effector rows in Table 4 are what such a plant gives, not a reproduction of the "
                    "paper's track."
                ),
            )
        )
    blocks += _claims_section(data)
    blocks += optimizer_section(data)
    return blocks


# --- rendering -----------------------------------------------------------------------------------


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown (headings, paragraphs, lists, code, images, pipe tables)."""
    out = []
    for kind, payload in blocks:
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + payload)
        elif kind == "p":
            out.append(payload)
        elif kind == "list":
            out.append("\n".join(f"- {item}" for item in payload))
        elif kind == "code":
            out.append(f"```\n{payload}\n```")
        elif kind == "image":
            alt, src = payload
            out.append(f"![{alt}]({src})")
        elif kind == "table":
            table: Table = payload
            lines = [
                f"**{table.title}**",
                "",
                "| " + " | ".join(_cell(c) for c in table.columns) + " |",
                "|" + "|".join("---" for _ in table.columns) + "|",
            ]
            lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in table.rows]
            out.append("\n".join(lines))
        else:
            raise ValueError(f"unknown block kind {kind!r}")
    return "\n\n".join(out) + "\n"


#: the page fits its window (1300 pixels and less): long cells wrap; a table or a block of a
#: command's output wider than the text scrolls inside itself, never the page
_STYLE = (
    "body{font-family:sans-serif;max-width:75em;margin:2em auto;padding:0 1em;line-height:1.4}"
    "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:90%;display:block;max-width:100%;"
    "overflow-x:auto}"
    "th,td{border:1px solid #bbb;padding:0.25em 0.5em;vertical-align:top;text-align:left;"
    "overflow-wrap:break-word}"
    "th{background:#eee}img{max-width:100%}"
    "pre{max-width:100%;overflow-x:auto;background:#f6f6f6;padding:0.5em}p,li{overflow-wrap:break-word}"
)


def render_html(blocks: Sequence[Block], title: str = "robotrack reproduce") -> str:
    """The same blocks as a standalone HTML page: their Markdown rendered by markdown-it-py.

    CommonMark with tables; raw HTML in the text is escaped, not passed through.
    """
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(render_markdown(blocks))
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
        f"{body}</body></html>\n"
    )


def check_output_folder(out: Path) -> str:
    """'' if ``out`` can take the report, else the message the user sees."""
    if out.exists() and not out.is_dir():
        return f"--out {out}: is a file, not a folder; give a folder for report.md, report.html and figures/"
    try:
        checks.output_folder(out, "--out")
    except UsageError as error:
        return str(error)
    return ""


def write_report(data: Reproduction, out: Path) -> dict[str, Path]:
    """Write the figures, ``report.md`` and (last) ``report.html`` into ``out``; return their paths."""
    problem = check_output_folder(out)
    if problem:
        raise UsageError(problem)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_figures(data, out / "figures")
    blocks = report_blocks(data)
    paths["report.md"] = write_text(out / "report.md", render_markdown(blocks))
    title = "the paper" if data.config.track is None else f"your track, {data.config.track.name}"
    paths["report.html"] = write_text(
        out / "report.html", render_html(blocks, f"robotrack reproduce: {title}")
    )
    return paths


MAIN_TABLES = ("Table 2:", "Table 4:", "Table 5:", OPTIMIZER_TABLE)


def main_tables(blocks: Sequence[Block]) -> str:
    """The damping ratios, Table III side by side, the motion time table and (if the optimizer ran)
    the optimum against tau = 0.05 s, as Markdown."""
    chosen = [b for b in blocks if b[0] == "table" and b[1].title.startswith(MAIN_TABLES)]
    return render_markdown(chosen)


def command_reproduce(args) -> int:
    out = Path(args.out)
    problem = check_output_folder(out)
    if problem:
        raise UsageError(problem)
    config = FULL if args.optimizer is None else replace(FULL, optimizer=args.optimizer)
    measured = parse_measured(args.measured)
    if measured and not args.scenario:
        raise UsageError("--measured: your track's measurements go with --scenario TRACK.toml (your track)")
    if args.scenario:
        config = configuration(own_track(args.scenario, measured), config)
    from tqdm import tqdm

    bar = tqdm(total=simulation_count(config), desc="reproduce", unit="run", disable=None, file=sys.stderr)

    def tick(label: str):
        if bar.n >= bar.total:  # the optimizer's refinement rounds are an estimate
            bar.total = bar.n + 1
        bar.set_postfix_str(label[:60], refresh=False)
        bar.update(1)

    paths = None
    try:
        data = reproduce(config, progress=tick, native=args.native)
        bar.total = bar.n
        bar.set_postfix_str("figures and report")
        with deferred():  # Ctrl-C waits until the report is whole
            paths = write_report(data, out)
    except KeyboardInterrupt as error:  # orchestrator.errors.Interrupted, from Ctrl-C
        written = "was written whole" if paths else f"was not written ({out} is as it was)"
        error.time = None  # one experiment's simulated time: not where the report stopped
        error.kept = f"the report {written}"
        raise
    finally:
        bar.close()
    print(main_tables(report_blocks(data)))
    print(
        f"report: {paths['report.md']} and {paths['report.html']} ({len(paths) - 2} figures in "
        f"{out / 'figures'}), {data.elapsed:.1f} s of experiments"
    )
    return 0
