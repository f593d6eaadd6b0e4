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
