"""``robotrack reproduce``: the experiments' metrics on known answers, the report and the command.

The report is generated once (module fixture) on the short configuration ``QUICK`` through the
command line, its Markdown tables are parsed back, and their model numbers compared with the
numbers computed from the same run.
"""

import contextlib
import io
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.engine.master import Result
from orchestrator.measure import loop
from orchestrator.measure.metrics import DEFAULT_WINDOW
from orchestrator.paper import (
    analysis,
    experiments,
    sections_experiments,
    sections_model,
    sections_optimizer,
    text,
)
from orchestrator.paper import report as paper_report
from orchestrator.system.moves import Move

T = 1e-3
INCH = 0.0254
LB_IN = 0.1129848290276167  # N.m per lb.in (SPEC section 2)
COUNT = 0.57755e-3 * 0.0254  # m per encoder count (SPEC section 2)
ON_TARGET = 6817  # counts: the target lies on an encoder count
TARGET = ON_TARGET * COUNT  # m, about 0.1 m


def synthetic_result(done, counts, end_effector=None, duration=3.0):
    """A Result with the columns and parameters measure_move reads, sampled every 1 ms."""
    time = np.arange(round(duration / T) + 1) * T
    dtype = [
        ("time", float),
        ("trajectory.done", bool),
        ("servo.encoder_counts", np.int32),
        ("servo.error_counts", float),
        ("plant.end_effector_position", float),
    ]
    rows = np.zeros(len(time), dtype=dtype)
    rows["time"] = time
    rows["trajectory.done"] = done(time)
    rows["servo.encoder_counts"] = counts(time)
    rows["servo.error_counts"] = np.where(time < 0.5, 3.0, 0.0)
    rows["plant.end_effector_position"] = TARGET if end_effector is None else end_effector(time)
    parameters = {
        "trajectory": {"start_position": 0.0, "distance": TARGET, "move_start": 0.0},
        "servo": {"travel_per_count": COUNT},
    }
    return Result(rows, parameters=parameters)


MOTION = Move(TARGET, start=0.0)


def test_a_pure_sine_after_completion_gives_its_peak_to_peak_and_never_settles():
    # done from t = 1 s; the encoder rings 10 counts at 5 Hz around the target: samples every 1 ms
    # hit the crests (t - 1 = 0.05 + 0.1 n), so the peak-to-peak is exactly 20 counts. 10 counts is
    # 0.147 mm, outside the 0.1 mm band, and the record ends on a crest (2.95 s): no settling time.
    def ring(t):
        return ON_TARGET + np.rint(np.where(t >= 1.0, 10.0 * np.sin(2 * np.pi * 5 * (t - 1.0)), 0.0))

    def swing(t):
        return TARGET + 5e-4 * np.sin(2 * np.pi * 5 * t)

    result = synthetic_result(lambda t: t >= 1.0, ring, swing, duration=2.95)
    run = experiments.measure_move(result, "rigid", "ORG", MOTION)
    np.testing.assert_allclose(run.metrics.motion_time, 1.0, rtol=1e-12)
    np.testing.assert_allclose(run.vibration, 20 * COUNT, rtol=1e-9)
    assert run.settling is None
    assert sections_experiments.detail_row(run)[5] == "did not settle in the record"
    np.testing.assert_allclose(run.peak_following_error, 3 * COUNT, rtol=1e-12)
    end_effector = experiments.measure_move(result, "compliant", "ORG", MOTION, "plant.end_effector_position")
    np.testing.assert_allclose(end_effector.vibration, 1e-3, rtol=1e-9, err_msg="2 x 0.5 mm")
    np.testing.assert_allclose(end_effector.at_completion, 0.0, atol=1e-15, err_msg="sin(2 pi 5 * 1) = 0")


def test_a_command_that_never_completes_is_reported_as_such():
    result = synthetic_result(lambda t: np.zeros_like(t, dtype=bool), lambda t: np.full(len(t), ON_TARGET))
    run = experiments.measure_move(result, "rigid", "AC smoother", MOTION)
    assert run.metrics.motion_time is None and run.vibration is None and run.settling is None
    assert run.at_completion is None and run.after_window is None
    row = sections_experiments.detail_row(run)
    assert row[3] == "never completed" and row[4] == "n/a (never completed)" and row[5] == "n/a"
    assert experiments.repeatability([run], "at completion") is None


def test_settling_time_of_a_step_into_the_band():
    # 20 counts (0.29 mm) off until t = 1.2 s, then on the target: settles 0.2 s after completion at 1 s
    result = synthetic_result(lambda t: t >= 1.0, lambda t: np.where(t < 1.2, ON_TARGET + 20, ON_TARGET))
    run = experiments.measure_move(result, "rigid", "ORG", MOTION)
    np.testing.assert_allclose(run.settling, 0.2, rtol=1e-9)
    np.testing.assert_allclose(run.vibration, 20 * COUNT, rtol=1e-9)
    np.testing.assert_allclose(run.at_completion, 20 * COUNT, rtol=1e-9)
    np.testing.assert_allclose(run.after_window, 0.0, atol=1e-15)


def test_repeatability_range_and_three_sigma():
    stats = experiments.Repeatability("rigid", "ORG", "at completion", (0.0, 1e-3, 2e-3))
    np.testing.assert_allclose(stats.range, 2e-3, rtol=1e-12)
    np.testing.assert_allclose(stats.three_sigma, 3e-3, rtol=1e-12, err_msg="sample std of (0, 1, 2) is 1")


def test_throughput_loss_of_the_papers_figures():
    # paper: 7.1 s/h at 120 wafers/h is 7.1 / 120 = 0.0592 s per wafer, 7.1 / 3600 = 0.197 % of an hour
    seconds, percent = experiments.throughput_loss(7.1 / 120, 120.0)
    np.testing.assert_allclose((seconds, percent), (7.1, 100 * 7.1 / 3600), rtol=1e-12)
    np.testing.assert_allclose(experiments.throughput_loss(0.1, 120.0, 2)[0], 24.0, rtol=1e-12)


def test_smoother_tail_formula():
    # a = 100 in/s^2, tau = 0.05 s, one count: 0.05 ln(2.54 * 0.0025 / 1.4670e-5) = 0.3035 s, plus the
    # raw S-curve's last jerk segment (6 * 1.4670e-5 / 508)^(1/3) = 0.00557 s
    tail = experiments.smoother_tail(2.54, 0.05, COUNT, 508.0)
    np.testing.assert_allclose(
        tail, 0.05 * math.log(2.54 * 0.0025 / COUNT) + (6 * COUNT / 508) ** (1 / 3), rtol=1e-12
    )
    np.testing.assert_allclose(tail, 0.309, atol=1e-3)
    with pytest.raises(ValueError, match="is within the tolerance"):
        experiments.smoother_tail(2.54, 0.05, 0.01, 508.0)


def test_the_figure_4_friction_is_defined_once_from_the_papers_figures():
    from orchestrator.system.track import FIGURE_4_FRICTION

    profile = experiments.friction_profile()
    for name, value in FIGURE_4_FRICTION.items():  # the identification log's and the report's
        np.testing.assert_array_equal(profile[name], value, err_msg=name)
    # TrackPlant's friction (fmus/track_plant.py): m_f (1 - s asymmetry) (1 + ripple sin(2 pi x / P))
    # for the direction s; over whole periods the sine averages out
    m_f = profile["static_friction"] / LB_IN
    asymmetry, ripple = profile["friction_asymmetry"], profile["friction_ripple"]
    period = profile["friction_ripple_period"]

    def backward(x):
        return m_f * (1 + asymmetry) * (1 + ripple * np.sin(2 * np.pi * x / period))

    # paper, 'Parameter determination': 0.56 lb.in forward, 0.76 backward on average, 0.66
    # overall, to their last digit
    np.testing.assert_allclose(
        [m_f * (1 - asymmetry), m_f * (1 + asymmetry), m_f], [0.56, 0.76, 0.66], atol=0.005
    )
    # paper: backward "as big as 0.855" lb.in, the largest along the 17.5 in track (at 12.2 in; the
    # period is an assumption, which puts the maxima elsewhere); the asymmetry and the ripple
    # rounded to 0.01 move it by up to m_f (1.12 + 1.15) 0.005
    track = np.linspace(0.0, 17.5 * INCH, 17501)
    np.testing.assert_allclose(
        backward(track).max(), 0.855, atol=m_f * 2.27 * 0.005, err_msg="the backward peak"
    )


def test_parameter_estimates_when_a_direction_never_breaks_away():
    # a breakaway test whose backward ramp ended before the track moved: no backward friction
    points = [
        analysis.BreakawayPoint(0.0, 1, 0.0632, 0.0641, 0.63),
        analysis.BreakawayPoint(0.2, 1, 0.0634, None, 0.63),
        analysis.BreakawayPoint(0.0, -1, None, None, None),
        analysis.BreakawayPoint(0.2, -1, None, None, None),
    ]
    runs = [
        analysis.ConstantSpeedRun(d, d * 0.0798, 0.002, 7.85, 7.85, None, (10000.0, 12000.0)) for d in (1, -1)
    ]
    data = experiments.Reproduction(
        experiments.QUICK,
        loop.DEFAULT_CHAIN,
        {"plant": {"damping": loop.DEFAULT_CHAIN.damping}},
        points,
        runs,
    )
    e = sections_model.parameter_estimates(data)
    np.testing.assert_allclose([e["f_avg"], e["f_enc"]], [0.0633 / LB_IN, 0.0641 / LB_IN], rtol=1e-12)
    assert e["b_avg"] is None and e["b_enc"] is None and e["all_avg"] is None, e
    assert e["a2_paperway"] == {1: None, -1: None} and e["a2_direction"][-1] is None, e
    np.testing.assert_allclose(
        e["a2_direction"][1], (0.0798 - 0.0633) / LB_IN / 7.85, rtol=1e-12, err_msg="forward, its own"
    )
    rows = {
        row[0]: row
        for block in sections_model._parameters_section(data)
        if block[0] == "table"
        for row in block[1].rows
    }
    assert rows["static friction backward [lb.in]"][2:4] == ("n/a", "n/a"), rows


def test_formatting_helpers():
    assert text.fmt(None) == "n/a" and text.fmt(None, missing="never") == "never"
    assert text.fmt(114.338) == "114" and text.fmt(0.1701) == "0.170" and text.fmt(0.000791) == "0.000791"
    assert text.difference(0.17, 0.16, 2, relative=False) == "+0.010"
    assert text.difference(0.5, 1.0) == "-0.500 (-50.0 %)" and text.difference(None, 1.0) == "n/a"
    assert text.improvement(0.5, 1.0) == 50.0 and text.improvement(None, 1.0) is None
    assert text.verdict(20.0, 23.0, 10.0) == "reproduced"
    assert text.verdict(90.0, 45.0, 10.0) == "direction reproduced, size not"
    assert text.verdict(0.08, 0.16, 0.03, direction=False) == "not reproduced"
    assert text.quote(0.79) == "0.79"


def test_rendering_escapes_and_keeps_every_block():
    table = text.Table(
        "Table 9: x",
        ("quantity", "paper", "this model", "difference", "reason"),
        (("a|b", "1", "<2>", "+1", "**bold** `code`"),),
    )
    blocks = [
        ("h1", "T"),
        ("p", "a < b"),
        ("list", ["one"]),
        ("image", ("alt", "figures/x.png")),
        ("table", table),
    ]
    markdown = paper_report.render_markdown(blocks)
    assert "| a\\|b | 1 | <2> | +1 | **bold** `code` |" in markdown and "![alt](figures/x.png)" in markdown
    page = paper_report.render_html(blocks)
    assert "<p>a &lt; b</p>" in page and "<td>&lt;2&gt;</td>" in page and "<td>a|b</td>" in page
    assert "<strong>bold</strong> <code>code</code>" in page and '<img src="figures/x.png" alt="alt"' in page
    with pytest.raises(ValueError, match="unknown block kind 'h9'"):
        paper_report.render_markdown([("h9", "x")])


def test_bad_output_folders_are_refused_with_a_clear_message(tmp_path, capsys):
    a_file = tmp_path / "report.txt"
    a_file.write_text("not a folder")
    assert main(["reproduce", "--out", str(a_file)]) == 2
    assert f"--out {a_file}: is a file, not a folder" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(a_file / "sub")]) == 2
    assert f"{a_file} is a file, so the folder cannot be created" in capsys.readouterr().err
    assert a_file.read_text() == "not a folder"
    with pytest.raises(ValueError, match="is a file, not a folder"):
        paper_report.write_report(None, a_file)


# --- the report, made once on the short configuration --------------------------------------------


@pytest.fixture(scope="module")
def report(build_dir, tmp_path_factory):
    """Run ``robotrack reproduce --out DIR`` on QUICK; return (folder, stdout, the data)."""
    out = tmp_path_factory.mktemp("report") / "reproduce"
    captured = {}
    original = experiments.reproduce

    def recording(config, build_dir=None, progress=None, **options):  # native=...: as the command passes it
        captured["data"] = original(config, build_dir, progress, **options)
        return captured["data"]

    stdout = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(stdout):
        patch.setattr(paper_report, "FULL", experiments.QUICK)
        patch.setattr(paper_report, "reproduce", recording)
        code = main(["reproduce", "--out", str(out)])
    assert code == 0
    return out, stdout.getvalue(), captured["data"]


def parse_tables(markdown: str) -> dict[str, list[dict[str, str]]]:
    """Every '**title**' followed by a pipe table, as title -> rows of {column: cell}."""
    lines = markdown.splitlines()
    tables = {}
    for i, line in enumerate(lines):
        title = re.fullmatch(r"\*\*(.+)\*\*", line)
        if not title or i + 2 >= len(lines) or not lines[i + 2].startswith("|"):
            continue
        block = []
        for row in lines[i + 2 :]:
            if not row.startswith("|"):
                break
            block.append([c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", row)[1:-1]])
        header, separator, *rows = block
        assert all(set(c) == {"-"} for c in separator), title.group(1)
        assert all(len(r) == len(header) for r in rows), f"{title.group(1)}: ragged rows"
        tables[title.group(1)] = [dict(zip(header, r, strict=True)) for r in rows]
    return tables


def table(tables, prefix):
    (title,) = [t for t in tables if t.startswith(prefix)]
    return tables[title]


def test_report_files_are_written_atomically(report):
    out, _, _ = report
    assert (out / "report.md").stat().st_size > 5000 and (out / "report.html").stat().st_size > 5000
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figures == sorted(
        f"{name}.png"
        for name in (
            "root_locus",
            "step_response",
            "commanded_vs_measured",
            "residual_vibration",
            "acceleration_smoother",
            "breakaway",
            "constant_speed",
            "motion_time",
            "shaped_command",
            "optimize",
            "wafer_cycle",
        )
    )
    assert all((out / "figures" / name).stat().st_size > 10_000 for name in figures)
    assert not list(out.rglob("*.part")), "no temporary file is left behind"


def test_every_comparison_table_has_paper_model_difference_and_reason(report):
    out, _, _ = report
    tables = parse_tables((out / "report.md").read_text())
    titles = [t for t in tables if t.startswith("Table ")]
    assert [t.split(":")[0] for t in titles] == [f"Table {i}" for i in range(1, 9)]
    for title in titles:
        columns = list(tables[title][0])
        for word in ("paper", "this model", "difference", "reason"):
            assert any(word in c for c in columns), f"{title}: no '{word}' column in {columns}"
        model = [c for c in columns if c.startswith("this model")]
        assert all(row[c] for row in tables[title] for c in model), f"{title}: empty model cell"
    assert any(t.startswith("Detail: every move") for t in tables)


def test_the_tables_hold_the_numbers_computed_in_the_run(report):
    out, _, data = report
    tables = parse_tables((out / "report.md").read_text())
    parameters = {row["quantity"]: row for row in table(tables, "Table 1:")}
    assert parameters["a1 from Table I with eq. (4) [lb.in.s^2]"]["this model"] == text.fmt(
        analysis.inertia_from_table(), 4
    )
    assert parameters["a1 from Table I with eq. (4) [lb.in.s^2]"]["paper"] == "0.0291"  # paper, eq. (4)

    damping = {row["gains, domain"]: row for row in table(tables, "Table 2:")}
    assert len(damping) == 8
    expected = loop.closed_loop(loop.ORIGINAL, data.chain).damping_ratio
    assert damping["galil, KD 0.96, continuous"]["this model zeta"] == text.fmt(expected, 3)
    assert damping["galil, KD 0.96, continuous"]["paper zeta"] == "0.16"  # paper, root-cause analysis

    vibration = table(tables, "Table 4:")
    assert len(vibration) == len(data.config.cases) * len(experiments.plants(data.config))
    rigid_org = [
        r
        for r in vibration
        if r["case"] == "ORG" and r["this model: plant, measured on"].startswith("rigid (")
    ]
    mean = np.mean([r.vibration for r in data.select("rigid", "ORG")])
    assert rigid_org[0]["this model [mm]"] == text.fmt(mean * 1e3)
    assert rigid_org[0]["paper track 1 / 2 [mm]"] == "1.35 / 0.79"  # paper, Table III

    times = {row["quantity"]: row for row in table(tables, "Table 5:")}
    org = np.mean([r.metrics.motion_time for r in data.select("rigid", "ORG")])
    smoothed = np.mean([r.metrics.motion_time for r in data.select("rigid", "AC smoother")])
    assert times["increase of the mean commanded motion time [%]"]["this model"] == text.fmt(
        100 * (smoothed / org - 1), 3
    )
    assert times["increase of the mean commanded motion time [%]"]["paper"] == "3.45"


def test_the_command_sweep_agrees_with_the_co_simulated_completion(report):
    _, _, data = report
    first = data.config.motions[0]
    for case in data.config.cases:
        run = next(r for r in data.runs if r.plant == "rigid" and r.case == case.label and r.motion == first)
        swept = experiments.command_completion(data.commands[case.smoother], COUNT)
        np.testing.assert_allclose(swept, run.metrics.motion_time, rtol=1e-12, err_msg=case.label)


def test_the_analysis_tables_follow_the_chain_they_are_given():
    # no figure is typed in: another plant damping gives other damping ratios in Table 2
    heavier = replace(loop.DEFAULT_CHAIN, damping=20 * loop.DEFAULT_CHAIN.damping)
    blocks = sections_model.analysis_section(heavier)
    rows = next(b[1] for b in blocks if b[0] == "table" and b[1].title.startswith("Table 2:")).rows
    galil = next(r for r in rows if r[0] == "galil, KD 0.96, continuous")
    assert galil[2] == text.fmt(loop.closed_loop(loop.ORIGINAL, heavier).damping_ratio, 3)
    assert galil[2] != text.fmt(loop.closed_loop(loop.ORIGINAL).damping_ratio, 3)


def test_html_holds_the_same_tables_and_figures(report):
    out, _, _ = report
    markdown, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    assert page.count("<table>") == len(parse_tables(markdown))
    sources = re.findall(r'<img src="([^"]+)"', page)
    assert len(sources) == 11 and all((out / s).is_file() for s in sources)
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")


def test_the_html_report_fits_a_1300_pixel_wide_window(report):
    """Issue 33, item 9: the report scrolled sideways in a 1300-pixel window (a block of the
    optimizer's output, 1921 pixels wide): now a wide block scrolls inside itself, never the page."""
    from browser import chromium

    out, _, _ = report
    with chromium() as browser:
        for width in (1300, 1000):
            page = browser.new_page(viewport={"width": width, "height": 900})
            page.goto((out / "report.html").resolve().as_uri())
            scroll, client = page.evaluate(
                "() => [document.documentElement.scrollWidth, document.documentElement.clientWidth]"
            )
            assert (scroll, client) == (width, width), f"{width} px: the page is {scroll} px wide"
            images = page.evaluate("() => [...document.images].map(i => i.getBoundingClientRect().right)")
            assert len(images) == 11 and max(images) <= width, images
            page.close()


def test_the_command_prints_the_main_tables(report):
    out, stdout, _ = report
    for title in (
        "Table 2: damping ratio",
        "Table 4: Table III side by side",
        "Table 5: motion time",
        "Table 8: the optimum against the paper's tau = 0.05 s",
    ):
        assert title in stdout
    assert f"report: {out / 'report.md'} and {out / 'report.html'}" in stdout


def test_simulation_count_matches_the_progress_ticks(report, build_dir):
    _, _, data = report
    ticks = []
    config = replace(
        experiments.QUICK,
        motions=experiments.QUICK.motions[:1],
        repeat_distances=experiments.QUICK.repeat_distances[:1],
        compliant=False,
        breakaway_spacing=16 * 0.0254,
    )
    experiments.reproduce(config, Path(build_dir), ticks.append)
    assert len(ticks) == experiments.simulation_count(config) and experiments.simulation_count(
        data.config
    ) > len(ticks)


# --- section 5: the optimizer's optimum against tau = 0.05 s ---------------------------------------


def number(cell: str) -> float:
    """The leading number of a cell: '0.0293', '-0.0293 (-100.0 %)', '34.7'."""
    return float(cell.split()[0])


def row_starting(rows, prefix):
    (row,) = [r for r in rows if r["quantity"].startswith(prefix)]
    return row


def test_the_optimizer_table_compares_the_optimum_with_tau_0_05(report):
    out, _, data = report
    tables = parse_tables((out / "report.md").read_text())
    rows = table(tables, "Table 8:")
    assert list(rows[0]) == list(sections_optimizer.OPTIMIZER_COLUMNS)
    assert list(rows[0])[1:5] == [
        "paper (tau = 0.05 s)",
        "this model: tau = 0.05 s",
        "this model: optimum",
        "difference (optimum - tau = 0.05 s)",
    ]
    study = data.study
    tau, optimum = study.paper(""), study.optimum("")
    assert tau is not None and optimum is not None and study.runs == 17 and study.failed == 0
    shaper = row_starting(rows, "command shaper")
    assert shaper["this model: tau = 0.05 s"] == "smoother tau 50 ms"
    assert shaper["this model: optimum"] == optimum.candidate.label()

    # the optimum within the optimizer's bound, the paper's +3.45 %; the paper's figures quoted
    increase = row_starting(rows, "commanded motion time increase")
    assert increase["paper (tau = 0.05 s)"] == "3.45"
    assert study.bound == 0.0345 and number(increase["this model: optimum"]) <= 3.45
    assert row_starting(rows, "throughput loss at 120")["paper (tau = 0.05 s)"] == "7.1"
    assert row_starting(rows, "throughput loss [%]")["paper (tau = 0.05 s)"] == "0.19"
    nominal = row_starting(rows, "residual vibration peak-to-peak on the encoder, nominal")
    assert nominal["paper (tau = 0.05 s)"] == "0.71 / 0.44 (Table III, track 1 / 2)"

    # tau = 0.05 s is Table III's AC smoother on the first motion, rigid plant: same figures
    first = data.config.motions[0]
    assert first == experiments.FIVE_MOTIONS[0] and data.config.window == DEFAULT_WINDOW
    every = [
        r for r in table(tables, "Detail: every move") if r["plant"] == "rigid" and r["motion"] == first.label
    ]
    smoothed = next(r for r in every if r["case"] == "AC smoother")
    org = next(r for r in every if r["case"] == "ORG")
    motion_time = row_starting(rows, "commanded motion time [s]")
    assert motion_time["this model: tau = 0.05 s"] == smoothed["commanded motion time [s]"]
    assert nominal["this model: tau = 0.05 s"] == smoothed["residual vibration [mm]"]
    on_first = {r["quantity"]: r for r in table(tables, "Table 5:")}[f"increase on {first.label} [%]"]
    assert increase["this model: tau = 0.05 s"] == on_first["this model"]
    raw = float(re.search(r"raw S-curve \(([0-9.]+) s\)", increase["quantity"]).group(1))
    assert raw == number(org["commanded motion time [s]"])
    runs = {r.case: r for r in data.runs if r.plant == "rigid" and r.motion == first}
    np.testing.assert_allclose(tau.motion_time, runs["AC smoother"].metrics.motion_time, rtol=1e-12)
    np.testing.assert_allclose(tau.vibration, runs["AC smoother"].vibration, rtol=1e-12)
    added = runs["AC smoother"].metrics.motion_time - runs["ORG"].metrics.motion_time
    np.testing.assert_allclose(
        number(row_starting(rows, "added time")["this model: tau = 0.05 s"]), added, rtol=5e-3
    )
    seconds = row_starting(rows, "throughput loss at 120")
    np.testing.assert_allclose(number(seconds["this model: tau = 0.05 s"]), 120 * added, rtol=5e-3)
    np.testing.assert_allclose(
        number(seconds["this model: optimum"]), 120 * (optimum.motion_time - raw), rtol=5e-3, atol=1e-3
    )

    # the optimum's cells are the study's numbers; worst case >= nominal; difference = optimum - tau
    assert nominal["this model: optimum"] == text.fmt(optimum.vibration * 1e3, 3)
    worst = row_starting(rows, "residual vibration peak-to-peak on the encoder, the nominal plant only")
    for column in ("this model: tau = 0.05 s", "this model: optimum"):
        assert number(worst[column]) >= number(nominal[column])
    for row in rows[1:]:
        try:
            a, b = number(row["this model: tau = 0.05 s"]), number(row["this model: optimum"])
        except ValueError:
            continue
        difference = number(row["difference (optimum - tau = 0.05 s)"])
        assert abs(difference - (b - a)) <= 0.01 * (abs(a) + abs(b)) + 1e-12, row["quantity"]
        assert row["reason"], row["quantity"]


def test_the_shaped_commands_complete_when_the_optimizer_says(report):
    out, _, data = report
    tables = parse_tables((out / "report.md").read_text())
    rows = table(tables, "Detail: the shaped and the smoothed commands")
    assert [r["command"].split()[0] for r in rows] == ["none", "smoother", "smoother", "ZV", "ZVD"]
    assert [r["role"] for r in rows].count("OPTIMUM") == 1
    for r in rows:  # the trajectory FMU alone and the optimizer's co-simulation agree
        assert (
            r["commanded motion time, trajectory alone [s]"] == r["commanded motion time, co-simulated [s]"]
        )
    for shaper, (summary, command) in data.shaped_commands.items():
        swept = experiments.command_completion(command, COUNT)
        np.testing.assert_allclose(swept, summary.motion_time, rtol=1e-12, err_msg=shaper)


def test_without_the_optimizer_the_section_says_so(report):
    _, _, data = report
    off = replace(data, config=replace(data.config, optimizer="off"), study=None)
    markdown = paper_report.render_markdown(paper_report.report_blocks(off))
    assert "## 5. The paper's open question" in markdown
    assert "not run in this configuration (optimizer = 'off')" in markdown
    assert "Table 8:" not in markdown and "figures/optimize.png" not in markdown
    # without the optimizer: not its 17 candidates, its 3 shaped commands, nor the optimum on the cycle
    assert experiments.simulation_count(off.config) == experiments.simulation_count(data.config) - 17 - 3 - 1


# --- the throughput on the wafer-handling cycle ------------------------------------------------------------


def test_the_cycle_rows_of_table_5_hold_the_cycle_runs_numbers(report):
    from orchestrator.measure.metrics import throughput_loss
    from orchestrator.paper.cycle_experiments import losses

    out, _, data = report
    rows = {row["quantity"]: row for row in table(parse_tables((out / "report.md").read_text()), "Table 5:")}
    runs = data.cycle_runs
    assert [r.label for r in runs[:3]] == [
        "ORG, unshaped",
        "New PID (KD x2), unshaped",
        "AC smoother tau = 0.05 s",
    ]
    assert all(r.metrics.complete for r in runs), "every case's cycle completes in its record"
    unshaped, smoother = runs[0], runs[2]
    seconds, percent = throughput_loss(smoother.cycle_time, unshaped.cycle_time)
    assert losses(runs, smoother)["in_position"] == (seconds, percent)
    cycle = [q for q in rows if q.startswith("the wafer cycle") and "in position (" in q]
    (in_position,) = [q for q in cycle if q.endswith("tau = 0.05 s [s/h]")]
    assert rows[in_position]["paper"] == "7.1"
    np.testing.assert_allclose(number(rows[in_position]["this model"]), seconds, rtol=5e-3)
    (command,) = [q for q in rows if "the command rule: throughput loss of tau = 0.05 s [%]" in q]
    expected = throughput_loss(smoother.command_cycle_time, unshaped.command_cycle_time)[1]
    assert rows[command]["paper"] == "0.19"
    np.testing.assert_allclose(number(rows[command]["this model"]), expected, rtol=5e-3)
    # the command rule's cycle is the co-simulated commands' schedule: in position is never shorter
    assert all(r.cycle_time >= r.command_cycle_time - 1e-9 for r in runs)


def test_the_wafer_cycle_scenario_is_the_reports_cycle(build_dir):
    from orchestrator import load_scenario
    from orchestrator.paper.cycle_experiments import WAFER_CYCLE
    from orchestrator.system.cycles import cycle_of

    system, _ = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "wafer_cycle.toml")
    scenario = cycle_of({"move_count": 0, **system.component("trajectory").parameters})
    # the targets in m in the file, in inches in the code (3.5 in = 0.0889 m): equal to rounding
    np.testing.assert_allclose(
        [m.target for m in scenario.moves], [m.target for m in WAFER_CYCLE.moves], atol=1e-15
    )
    assert [m.dwell for m in scenario.moves] == [m.dwell for m in WAFER_CYCLE.moves]
    assert scenario.start == WAFER_CYCLE.start == 0.0
    for name in ("completion_rule", "in_position_window", "in_position_time"):
        assert getattr(scenario, name) == getattr(WAFER_CYCLE, name), name
