"""Files written whole or not at all: CSV in fmpy's conventions, text, the files a command wrote.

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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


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


#: rows turned into text at a time by write_csv (each cell is a string first: ~1.8 kB a row)
CSV_WRITE_ROWS = 65536


def write_csv(path: str | Path, rows: np.ndarray) -> Path:
    """Write a structured array as CSV (fmpy's format, :func:`csv_text` byte for byte), atomically,
    :data:`CSV_WRITE_ROWS` rows at a time."""
    with replacing(path) as partial, open(partial, "w", encoding="utf-8") as file:
        file.write(csv_header(rows.dtype.names) + "\n")
        for first in range(0, len(rows), CSV_WRITE_ROWS):
            file.write("\n".join(csv_lines(rows[first : first + CSV_WRITE_ROWS])) + "\n")
    return Path(path)


@dataclass
class OutputFiles:
    """The files a command writes, each noted before it is written: new, or replacing a file that
    was there (which a user may have wanted to keep), for the summary the command prints."""

    entries: list[tuple[Path, bool]] = field(default_factory=list)

    def add(self, path: str | Path) -> Path:
        """Note ``path`` (call it before writing the file) and return it."""
        path = Path(path)
        self.entries.append((path, path.exists()))
        return path

    def summary(self) -> list[str]:
        """One line per file, then a count: ``new`` or ``replaced``."""
        replaced = sum(1 for _, was in self.entries if was)
        lines = [f"  {path}  ({'replaced' if was else 'new'})" for path, was in self.entries]
        count = (
            f"{len(self.entries)} file(s) written: {len(self.entries) - replaced} new, {replaced} replaced"
        )
        return [count + (" (the previous results are gone)" if replaced else ""), *lines]
