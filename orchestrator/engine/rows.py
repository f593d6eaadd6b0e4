"""A run's rows: the :class:`Result` a run returns, and the block the macro steps fill.

The master (:mod:`orchestrator.engine.master`) copies the stage buffer (the values a recorded
step read) into the next row of a block, in memory, or flushed to a CSV file every
:data:`CSV_CHUNK_ROWS` rows for a streamed run (``csv=``); the C loop writes rows into the same
block (:meth:`Rows.slot`, :meth:`Rows.advance`). At the end the block becomes the Result's
structured array, ``time`` first, computed from the row's index (``start + i * every * h``).
A run whose rows cannot fit in the machine's memory is refused before any FMU call.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from ..files import CsvStream
from ..system.description import Experiment
from .realtime import Change, Lateness

#: rows held in memory at a time by a run streamed to a CSV file
CSV_CHUNK_ROWS = 4096
#: C's memmove without ctypes.memmove's argument conversions (a third of its cost per call)
_MEMMOVE = ctypes.PYFUNCTYPE(None)(ctypes.cast(ctypes.memmove, ctypes.c_void_p).value)


@dataclass
class Result:
    """A co-simulation result: ``rows`` is a structured array, ``time`` first.

    ``result["plant.theta"]`` is a column; ``units`` maps columns to their units. A run
    streamed to a CSV file (``csv=``) keeps no rows: ``rows`` is empty (its columns are those of
    the file), ``csv`` is the file and ``csv_rows`` the number of rows written to it.
    """

    rows: np.ndarray
    units: Mapping[str, str | None] = field(default_factory=dict)
    order: tuple[str, ...] = ()
    algorithm: str = ""
    parameters: Mapping[str, Mapping[str, object]] = field(default_factory=dict)  # every parameter used
    csv: Path | None = None
    csv_rows: int = 0
    #: a paced run's lateness (:mod:`orchestrator.engine.realtime`), None for an unpaced one
    lateness: Lateness | None = None
    #: the tunable parameters set during the run, in order (``tuning=``, or a live link)
    changes: tuple[Change, ...] = ()

    def __getitem__(self, column: str) -> np.ndarray:
        return self.rows[column]

    @property
    def time(self) -> np.ndarray:
        return self.rows["time"]

    @property
    def columns(self) -> tuple[str, ...]:
        return self.rows.dtype.names


def _memory() -> int | None:
    """This machine's physical memory [bytes], where the system says."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def _too_big(rows: int, row_bytes: int) -> ScenarioError:
    """The error for a run whose rows cannot be kept in memory, naming the ways out."""
    memory = _memory()
    return ScenarioError(
        f"experiment: {rows} rows to keep in memory ({rows * row_bytes / 1e9:.3g} GB) do not fit in this "
        f"machine's ({'?' if memory is None else f'{memory / 1e9:.3g}'} GB); stream them to a file "
        "(simulate(..., csv=path), Simulator.run(csv=path)), record fewer (output_interval, "
        "output=[...]) or shorten the run"
    )


class Rows:
    """The rows of one run: a block of stage-buffer copies, in memory or flushed to a CSV file."""

    def __init__(self, simulator, experiment: Experiment, order, parameters, csv):
        self.simulator = simulator
        self.start, self.h, self.every = (
            float(experiment.start_time),
            float(experiment.step_size),
            experiment.output_every,
        )
        self.order, self.algorithm, self.parameters = tuple(order), experiment.algorithm, parameters
        total = experiment.n_steps // self.every + 1
        held = total if csv is None else min(total, CSV_CHUNK_ROWS)
        row_bytes = simulator._layout.record.itemsize + simulator._dtype.itemsize  # the block, the Result
        memory = _memory()
        if csv is None and memory is not None and total * row_bytes > memory:
            raise _too_big(total, row_bytes)  # refused before any FMU call of the run
        try:
            self.block = np.zeros(held, simulator._layout.record)
        except MemoryError:
            raise _too_big(total, row_bytes) from None
        self.writer = None if csv is None else CsvStream(Path(csv), simulator.columns)
        self.count = self.flushed = 0
        self.stage = ctypes.c_void_p(ctypes.addressof(simulator._layout.stage))
        self.size = ctypes.c_size_t(self.block.dtype.itemsize)
        self.row = ctypes.c_void_p(self.block.ctypes.data)  # where the next row goes

    def record(self) -> None:
        """Copy the stage buffer (the values just read) into the next row."""
        _MEMMOVE(self.row, self.stage, self.size)
        self.row.value += self.size.value
        self.count += 1
        if self.count == len(self.block) and self.writer is not None:
            self._flush()

    def slot(self) -> tuple[int, int, int]:
        """Where the C loop copies rows from and to: the stage, the next row, the row's size."""
        return self.stage.value, self.row.value, self.size.value

    def room(self) -> int:
        """The rows that fit in the block before it is full."""
        return len(self.block) - self.count

    def advance(self, count: int) -> None:
        """Count ``count`` rows that the C loop wrote from the next row on."""
        self.row.value += count * self.size.value
        self.count += count
        if self.count == len(self.block) and self.writer is not None:
            self._flush()

    def _flush(self) -> None:
        self.writer.write(self.rows())
        self.flushed += self.count
        self.count = 0
        self.row.value = self.block.ctypes.data

    def last_time(self) -> float | None:
        """The time of the last row recorded, or None."""
        recorded = self.flushed + self.count
        return None if recorded == 0 else self.start + (recorded - 1) * self.every * self.h

    def rows(self) -> np.ndarray:
        """The rows in the block as the result's structured array."""
        count, first = self.count, self.flushed
        rows = np.zeros(count, self.simulator._dtype)
        rows["time"] = self.start + (np.arange(first, first + count) * self.every) * self.h
        if first == 0 and count:
            rows["time"][0] = self.start
        for k, (name, port) in enumerate(self.simulator._recorded):
            values = self.block[f"c{k}"][:count]
            rows[f"{name}.{port.name}"] = values != 0 if port.type == "Boolean" else values
        return rows

    def result(self, keep: bool) -> Result:
        """The run's Result; a CSV file is completed (``keep``, and rows were recorded) or removed."""
        if self.writer is None:
            rows, path, written = self.rows(), None, 0
        else:
            self.writer.write(self.rows())
            written = self.flushed + self.count
            path = self.writer.close(keep and written > 0)
            rows = np.zeros(0, self.simulator._dtype)
        return Result(rows, self.simulator._units, self.order, self.algorithm, self.parameters, path, written)
