"""Results on disk: CSV in fmpy's conventions, and the plots.

CSV: a header of quoted column names (``"time","plant.theta",...``), one row per recorded
instant, every value at full precision (the shortest representation that reads back to the
same double), SI units: the layout of ``fmpy.util.write_csv``, except that Booleans are
written 0/1 (fmpy writes True/False, which its own ``read_csv`` cannot read back). Files are
written to a temporary name and renamed, so a failure never leaves a half-written file.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

MM = 1e3  # mm per m


def _process_umask() -> int:
    """The process's umask, read without changing it where the system allows (Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    umask = os.umask(0)  # elsewhere: at import, before any thread of ours runs
    os.umask(umask)
    return umask


#: read once: os.umask() sets it to read it, which races with other threads' file creation
_UMASK = _process_umask()


def atomic_path(path: Path):
    """A temporary sibling of ``path``; rename it onto ``path`` when complete."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(handle)
    os.chmod(name, 0o666 & ~_UMASK)  # mkstemp makes it private; the result is an ordinary file
    return Path(name)


@contextmanager
def replacing(path: str | Path):
    """Yield a temporary sibling of ``path`` to write; it replaces ``path`` only if the block ends
    without an exception, and never stays behind: no half-written file, ever."""
    path = Path(path)
    partial = atomic_path(path)
    try:
        yield partial
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> Path:
    """Write a UTF-8 text file atomically."""
    with replacing(path) as partial:
        partial.write_text(text, encoding="utf-8")
    return Path(path)


def csv_header(columns: Sequence[str]) -> str:
    """The header line: the quoted column names."""
    return ",".join(f'"{name}"' for name in columns)


def csv_lines(rows: np.ndarray):
    """The CSV lines of a structured array's rows: floats shortest-exact (``repr``), Booleans 0/1."""
    columns = []
    for name in rows.dtype.names:
        values = rows[name]
        if values.dtype == np.bool_:
            columns.append(np.where(values, "1", "0").tolist())
        elif np.issubdtype(values.dtype, np.floating):
            columns.append(list(map(repr, values.tolist())))
        else:
            columns.append(list(map(str, values.tolist())))
    return map(",".join, zip(*columns, strict=True))


def csv_text(rows: np.ndarray) -> str:
    """A structured array as CSV text (fmpy's format)."""
    return "\n".join([csv_header(rows.dtype.names), *csv_lines(rows)]) + "\n"


class CsvStream:
    """A CSV file written as the rows come (:func:`csv_text`'s layout, byte for byte), to a
    temporary sibling of ``path`` that is renamed onto it by ``close(keep=True)``."""

    def __init__(self, path: Path, columns: Sequence[str]):
        self.path = path
        self.partial = atomic_path(path)
        self.file = open(self.partial, "w", encoding="utf-8")  # noqa: SIM115 - closed by close()
        self.file.write(csv_header(columns) + "\n")

    def write(self, rows: np.ndarray) -> None:
        if len(rows):
            self.file.write("\n".join(csv_lines(rows)) + "\n")

    def close(self, keep: bool) -> Path | None:
        """Close the file; rename it into place (``keep``) or delete it."""
        self.file.close()
        if keep:
            self.partial.replace(self.path)
            return self.path
        self.partial.unlink(missing_ok=True)
        return None


def write_csv(path: str | Path, rows: np.ndarray) -> Path:
    """Write a structured array as CSV (fmpy's format), atomically."""
    return write_text(path, csv_text(rows))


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


def plot_moves(cases: Sequence[tuple[str, object, object]], path: str | Path, title: str = "") -> Path:
    """Plot one or more moves of the robot track side by side and save the figure.

    ``cases`` holds ``(label, result, metrics)``: a :class:`orchestrator.master.Result` and its
    :class:`orchestrator.metrics.MoveMetrics`. Panels: commanded vs measured position, following
    error, motor torque, and the residual vibration around the target after motion completion.
    """
    figure, axes = subplots(2, 2, figsize=(12, 8))
    (ax_position, ax_error), (ax_torque, ax_residual) = axes
    from .metrics import move_instances

    for label, result, metrics in cases:
        t = result.time
        trajectory, servo = move_instances(result)
        travel = result.parameters[servo]["travel_per_count"]
        move = result.parameters[trajectory]
        target = move["start_position"] + move["distance"]
        measured = result[f"{servo}.encoder_counts"] * travel
        (line,) = ax_position.plot(
            t, result[f"{trajectory}.position"] * MM, "--", lw=1, label=f"{label}: command"
        )
        ax_position.plot(t, measured * MM, color=line.get_color(), lw=1.5, label=f"{label}: measured")
        ax_error.plot(
            t, result[f"{servo}.error_counts"] * travel * MM, color=line.get_color(), lw=1, label=label
        )
        ax_torque.plot(t, result[f"{servo}.torque"], color=line.get_color(), lw=1, label=label)
        if metrics.completion_time is not None:
            after = t >= metrics.completion_time
            vibration = (
                "n/a" if metrics.residual_vibration is None else f"{metrics.residual_vibration * MM:.3f} mm"
            )
            ax_residual.plot(
                t[after] - metrics.completion_time,
                (measured[after] - target) * MM,
                color=line.get_color(),
                lw=1.2,
                label=f"{label}: {vibration} p-p",
            )
            for axis in (ax_position, ax_error, ax_torque):
                axis.axvline(metrics.completion_time, color=line.get_color(), lw=0.6, ls=":")
    ax_position.set(xlabel="time [s]", ylabel="track position [mm]", title="Commanded vs measured position")
    ax_error.set(
        xlabel="time [s]", ylabel="following error [mm]", title="Following error (command - encoder)"
    )
    ax_torque.set(xlabel="time [s]", ylabel="motor torque [N.m]", title="Motor torque (servo output)")
    window = cases[0][2].window
    ax_residual.set(
        xlabel="time after motion completion [s]",
        ylabel="measured - target [mm]",
        title=f"Residual vibration ({window:g} s window from motion completion)",
        xlim=(0, window),
    )
    for axis in axes.flat:
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8)
    if title:
        figure.suptitle(title)
    return save_figure(figure, path)
