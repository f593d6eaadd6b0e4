"""Figures: matplotlib's object API, figures saved atomically, lengths shown in mm.

The figures of a move (:mod:`.plots`), of a cycle (:mod:`.cycle_plots`) and of every tool are
drawn on :func:`subplots` and written by :func:`save_figure`, which replaces a file only with a
complete one (:func:`orchestrator.files.replacing`).
"""

from __future__ import annotations

from pathlib import Path

from ..files import replacing

MM = 1e3  # mm per m


def subplots(nrows: int = 1, ncols: int = 1, figsize=None, constrained_layout: bool = True, **options):
    """A new matplotlib figure and its axes, as ``pyplot.subplots`` gives them, without pyplot.

    Matplotlib's object API: no global figure registry and no backend to choose (saving a PNG
    uses the Agg renderer), so library code never switches an application's backend and figures
    can be drawn on several threads at once.
    """
    from matplotlib.figure import Figure

    figure = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return figure, figure.subplots(nrows, ncols, **options)


def save_figure(figure, path: str | Path) -> Path:
    """Save a matplotlib figure atomically (PNG unless the suffix says otherwise)."""
    path = Path(path)
    with replacing(path) as partial:
        figure.savefig(partial, format=path.suffix.lstrip(".") or "png", dpi=120)
    return path
