"""The figures of a move (orchestrator.measure.plots): every marked line in a legend, a unit on every axis,
curves that coincide drawn once, and the residual vibration taken apart where the reader sees it.

Looking at the figures is the other half of the check: docs/comparison.png and docs/compliant.png
are the figures of `robotrack run` and `robotrack run scenarios/compliant_original.toml`.
"""

import re

import numpy as np
import pytest
from matplotlib.collections import Collection
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from orchestrator import Experiment, default_system, simulate
from orchestrator.measure.metrics import result_metrics
from orchestrator.measure.plots import comparison_figure, moves_figure, plot_comparison
from orchestrator.system.description import Component
from orchestrator.system.track import TABLE_III

UNIT = re.compile(r"\[[^\]]+\]")
CASES = (("original", 0.96, 0.0), ("new PID (KD x2)", 1.92, 0.0), ("smoother 0.05 s", 0.96, 0.05))


@pytest.fixture(scope="module")
def cases(build_dir):
    """The default comparison's runs: {"TrackPlant": [...], "CompliantTrackPlant": [...]}."""
    runs = {}
    for model in ("TrackPlant", "CompliantTrackPlant"):
        system = default_system().with_component(Component("plant", model))
        runs[model] = []
        for label, kd, tau in CASES:
            case = system.with_parameters({"servo.kd": kd, "trajectory.smoother_time_constant": tau})
            result = simulate(case, Experiment(stop_time=2.5))
            runs[model].append((label, result, result_metrics(result)))
    return runs


def drawn(axis) -> list:
    """The artists of ``axis`` that show data: lines, patches (spans, bars), collections."""
    return [
        a
        for a in [*axis.lines, *axis.patches, *axis.collections]
        if isinstance(a, Line2D | Patch | Collection)
    ]


def check_legends_and_units(figure, categorical_x=()) -> int:
    """Every drawn artist is labelled and in its axis's legend; every axis has a unit. Returns
    the number of axes checked."""
    for axis in figure.axes:
        legend = axis.get_legend()
        assert legend is not None, f"{axis.get_title()!r} has no legend"
        entries = {text.get_text() for text in legend.get_texts()}
        bars = {artist for container in axis.containers for artist in container}
        for container in axis.containers:
            assert container.get_label() in entries, container.get_label()
        for artist in drawn(axis):
            if artist in bars:
                continue
            label = artist.get_label()
            assert not label.startswith("_"), f"{axis.get_title()!r}: an unlabelled {type(artist).__name__}"
            assert label in entries, f"{axis.get_title()!r}: {label!r} is not in the legend"
        assert UNIT.search(axis.get_ylabel()), (
            f"{axis.get_title()!r}: y axis {axis.get_ylabel()!r} has no unit"
        )
        if axis not in categorical_x:
            assert UNIT.search(axis.get_xlabel()), f"{axis.get_title()!r}: x axis {axis.get_xlabel()!r}"
    return len(figure.axes)


def legend_texts(axis) -> list[str]:
    return [text.get_text() for text in axis.get_legend().get_texts()]


def test_the_comparison_figure_shows_both_plants_and_the_paper(cases):
    paper = [TABLE_III[key][0][0] * 1e-3 for key in ("ORG", "New PID", "AC smoother")]  # paper, Table III
    figure = comparison_figure(cases["TrackPlant"], cases["CompliantTrackPlant"], paper)
    arrival, bars, *residual = figure.axes
    assert check_legends_and_units(figure, categorical_x=(bars,)) == 2 + 6
    # the original and KD x2 share one command: drawn once, one entry naming both
    commands = [t for t in legend_texts(arrival) if t.startswith("command: ")]
    assert commands == ["command: original, new PID (KD x2) (one command)", "command: smoother 0.05 s"]
    completions = [t for t in legend_texts(arrival) if t.startswith("motion completion")]
    assert completions == [
        "motion completion, original and new PID (KD x2): 0.883 s",
        "motion completion, smoother 0.05 s: 1.189 s",
    ]
    # the bars: four measures per case, the paper's Table III among them, labelled with their values
    labels = [c.get_label() for c in bars.containers]
    assert labels[-1] == "paper, Table III, track 1 (laser on the end-effector)"
    np.testing.assert_allclose([p.get_height() for p in bars.containers[-1]], [1.35, 1.02, 0.71], rtol=1e-12)
    titles = [a.get_title() for a in residual]
    assert titles[:3] == [f"{c[0]}, compliant plant: end-effector" for c in CASES]
    assert titles[3:] == [f"{c[0]}, rigid track: encoder" for c in CASES]
    for axis in residual:
        texts = legend_texts(axis)
        assert any(
            t.startswith("band: peak-to-peak ") and t.endswith(" mm (the paper's metric)") for t in texts
        )
        assert any(t.startswith("final value ") for t in texts)
        assert any(t.startswith("about the final value: ") for t in texts)
    # one y range per row, so that the reduction shows at a glance
    assert len({a.get_ylim() for a in residual[:3]}) == 1 and len({a.get_ylim() for a in residual[3:]}) == 1
    end_effector = legend_texts(residual[0])
    assert [t for t in end_effector if t.startswith("about")][0].endswith("damping ratio 0.025"), end_effector


def test_the_figure_of_a_compliant_run_shows_the_end_effector_beside_the_encoder(cases):
    label, result, metrics = cases["CompliantTrackPlant"][0]
    figure = moves_figure([("compliant_original", result, metrics)], title="compliant_original")
    assert check_legends_and_units(figure) == 4 + 2
    position, arrival, error, torque, encoder, end_effector = figure.axes
    assert "compliant_original: end-effector" in legend_texts(arrival)
    assert "compliant_original: command - end-effector" in legend_texts(error)
    assert encoder.get_title() == "compliant_original: encoder"
    assert end_effector.get_title() == "compliant_original: end-effector"
    assert any(t.startswith("band: peak-to-peak 1.150 mm") for t in legend_texts(end_effector))


def test_the_figure_of_a_rigid_run_has_no_end_effector_panel(cases):
    figure = moves_figure(cases["TrackPlant"][:1])
    assert check_legends_and_units(figure) == 4 + 1
    assert figure.axes[-1].get_title() == "original: encoder"
    assert figure.axes[-1].get_xscale() == "symlog", "the encoder's first tens of milliseconds magnified"


def test_figures_are_written_as_png(cases, tmp_path):
    path = plot_comparison(cases["TrackPlant"], cases["CompliantTrackPlant"], tmp_path / "c.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["c.png"]


# --- issue 33, item 5: what a reader could not read ----------------------------------------------------


def inside_the_figure(figure, artist) -> bool:
    """True if ``artist`` (a title, a legend) is drawn whole inside the figure's canvas."""
    renderer = figure.canvas.get_renderer()
    box, canvas = artist.get_window_extent(renderer), figure.bbox
    return box.x0 >= canvas.x0 - 0.5 and box.x1 <= canvas.x1 + 0.5 and box.y0 >= canvas.y0 - 0.5


def test_in_the_comparisons_arrival_the_cases_that_nearly_coincide_are_drawn_apart(cases):
    """The original's and KD x2's end-effector differ by less than a line's width at the arm mode:
    one is drawn wide and light under the other, thin and dashed, so both show."""
    figure = comparison_figure(cases["TrackPlant"], cases["CompliantTrackPlant"])
    arrival = figure.axes[0]
    lines = {line.get_label(): line for line in arrival.lines}
    original, retuned = lines["original: end-effector"], lines["new PID (KD x2): end-effector"]
    styles = [(line.get_linestyle(), line.get_linewidth()) for line in (original, retuned)]
    assert styles == [("-", 3.0), ("--", 1.2)]
    assert original.get_alpha() < 1 and retuned.get_alpha() is None


def test_a_trace_that_hardly_moves_is_drawn_flat_not_stretched_over_the_panel(cases):
    """The true track with its shaper: the encoder stays on one count; the panel keeps a floor of a
    few counts instead of filling 0.0085 to 0.0089 mm."""
    from orchestrator.measure.plots import MIN_RESIDUAL_RANGE

    system = default_system(shaper="zv", shaper_frequency=125.0, shaper_damping=0.145)
    result = simulate(system, Experiment(stop_time=2.0))
    metrics = result_metrics(result)
    assert metrics.residual_vibration == 0.0, "the zv shaper on the paper's track: no count of vibration"
    encoder = moves_figure([("zv", result, metrics)]).axes[-1]
    low, high = encoder.get_ylim()
    assert high - low >= MIN_RESIDUAL_RANGE > 0.05, (low, high)
    label, result, metrics = cases["CompliantTrackPlant"][0]
    end_effector = moves_figure([(label, result, metrics)]).axes[-1]
    np.testing.assert_allclose(end_effector.get_ylim(), (-0.5907 - 0.2875, 0.5593 + 0.2875), atol=1e-3,
                               err_msg="a band wider than the floor: its own range and margin")  # fmt: skip


def test_the_cycle_figure_names_each_case_by_its_command_and_keeps_its_legends_off_the_traces(
    build_dir, tmp_path, monkeypatch, capsys
):
    """robotrack run on a cycle: the shaped case was named after the scenario ("wafer_cycle"), and the
    position panel's legend covered the traces."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    import orchestrator.measure.cycle_plots as cycle_plots
    from orchestrator.cli import main

    drawn_cases, figures = [], []
    original = cycle_plots.plot_cycle

    def keep(cases, path, title=""):
        drawn_cases.extend(label for label, _, _ in cases)
        monkeypatch.setattr(cycle_plots, "save_figure", lambda figure, p: figures.append(figure) or p)
        return original(cases, path, title)

    monkeypatch.setattr(cycle_plots, "plot_cycle", keep)
    scenario = tmp_path / "two_moves.toml"
    scenario.write_text(
        "[components.trajectory.parameters]\nsmoother_time_constant = 0.02\n"
        "[cycle]\nmoves = [{ target = 0.05, dwell = 0.2 }, { target = 0.0, dwell = 0.2 }]\n"
    )
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(scenario)]) == 0
    assert "  results/two_moves.png  (new)" in capsys.readouterr().out
    assert drawn_cases == ["smoother (tau 0.02 s)", "unshaped"]
    (figure,) = figures
    assert figure.get_suptitle() == "two_moves: 2 moves per cycle"
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    renderer = canvas.get_renderer()
    for axis in figure.axes:
        legend = axis.get_legend().get_window_extent(renderer)
        panel = axis.get_window_extent(renderer)
        assert legend.y1 < panel.y0, f"{axis.get_title()!r}: its legend is under it, not on its traces"
        assert legend.y0 >= figure.bbox.y0, "and inside the figure"
