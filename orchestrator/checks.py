"""What every command checks before it starts any work: numbers, text files, output paths, run size.

Each check raises :class:`~orchestrator.errors.UsageError` (exit status 2) with one line that
names the option or file, its value and what is allowed, so that a command refuses bad input
before it builds, runs or writes anything (docs/errors.md lists the messages).

An output path is checked the way it will be written: the file (or folder) itself must not be a
folder (a file), the nearest folder that exists above it must be a folder, and a file can be
created there. That last check creates and removes an empty hidden file: file permissions alone
do not say it (root, read-only mounts, ACLs).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

from .errors import RobotrackError, UsageError

#: rows that ``robotrack run`` keeps in memory for its summary and plot (~1000 s at 1 ms, some
#: 400 MB); a longer run streams its rows to the CSV file instead
MEMORY_ROWS = 1_000_000
#: bytes of one CSV row, an upper estimate for the default system (15 columns at full precision)
CSV_ROW_BYTES = 400


def number(
    value: float | int | None,
    option: str,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
    unit: str = "",
) -> float | int | None:
    """``value`` of ``option`` if it is finite (and > 0, >= minimum, <= maximum); None passes."""
    if value is None:
        return None
    shown = f"{option} {value!r}{' ' + unit if unit else ''}"
    if not math.isfinite(value):
        raise UsageError(f"{shown}: must be a finite number")
    if positive and value <= 0:
        raise UsageError(f"{shown}: must be > 0")
    if minimum is not None and value < minimum:
        raise UsageError(f"{shown}: must be >= {minimum:g}")
    if maximum is not None and value > maximum:
        raise UsageError(f"{shown}: must be <= {maximum:g}")
    return value


def read_text(path: str | Path, kind: str, error: type[RobotrackError] = UsageError) -> str:
    """The text of a UTF-8 file; ``kind`` ("scenario file") names it in the one-line ``error``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{kind} {path} does not exist") from None
    except IsADirectoryError:
        raise error(f"{kind} {path} is a folder; expected a file") from None
    except OSError as failure:
        raise error(f"{kind} {path} cannot be read: {failure.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as failure:
        raise error(
            f"{kind} {path} is not a text file (UTF-8): byte 0x{data[failure.start]:02x} at offset "
            f"{failure.start} (a binary file?)"
        ) from None


def _nearest_folder(path: Path) -> Path:
    """The nearest existing path above ``path`` (the folder it would be created in)."""
    for parent in path.absolute().parents:
        if parent.exists():
            return parent
    return Path(path.absolute().anchor)


def _can_create_in(folder: Path, option: str, shown: str) -> None:
    if not folder.is_dir():
        raise UsageError(f"{option} {shown}: {folder} is a file, so the folder cannot be created")
    try:
        handle, probe = tempfile.mkstemp(prefix=".robotrack-probe-", dir=folder)
    except OSError as error:
        raise UsageError(f"{option} {shown}: cannot write in {folder} ({error.strerror})") from None
    os.close(handle)
    os.unlink(probe)


def output_file(path: str | Path | None, option: str) -> Path | None:
    """``path``, if a file can be written there (its folders are created when it is written)."""
    if path is None:
        return None
    path = Path(path)
    shown = repr(str(path))
    if path.is_dir():
        raise UsageError(f"{option} {shown}: is a folder; give a file name")
    if not path.name or path.name in (".", ".."):
        raise UsageError(f"{option} {shown}: give a file name")
    folder = path.parent if path.parent.exists() else _nearest_folder(path)
    _can_create_in(folder, option, shown)
    return path


def output_folder(path: str | Path | None, option: str) -> Path | None:
    """``path``, if it is a folder that can be written, or can be created."""
    if path is None:
        return None
    path = Path(path)
    shown = repr(str(path))
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {shown} is a file; it must be a folder (created if missing)")
    _can_create_in(path if path.exists() else _nearest_folder(path), option, shown)
    return path


def _size(n: float) -> str:
    for unit, scale in (("EB", 1e18), ("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def streamed(rows: int, output: Path, what: str, files: int = 1) -> bool:
    """True if a run's ``rows`` are better streamed to its file than kept (more than
    :data:`MEMORY_ROWS`); refuses ``files`` such runs whose CSV files cannot fit on the disk of
    ``output`` (``what``: the settings that make the run, for the message)."""
    folder = _nearest_folder(output) if not output.parent.exists() else output.parent
    need, free = rows * files * CSV_ROW_BYTES, shutil.disk_usage(folder).free
    if need > free:
        count = f"{files} runs of {rows:.3g} rows" if files > 1 else f"{rows:.3g} rows"
        raise UsageError(
            f"{what}: {count}, about {_size(need)} as CSV, more than the {_size(free)} free in {folder}; "
            "shorten the run, or record less often (output_interval in the scenario's [experiment])"
        )
    return rows > MEMORY_ROWS
