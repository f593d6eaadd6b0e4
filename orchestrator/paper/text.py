"""How the report writes numbers and what its blocks are (shared by the sections and the renderer)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..system.track import (
    LB_IN,
)

# --- numbers for the report ----------------------------------------------------------------------


def _mean(values) -> float | None:
    values = list(values)
    return None if not values or any(v is None for v in values) else float(np.mean(values))


def _lb_in(torque: float | None) -> float | None:
    """A torque [N.m] in lb.in; None stays None (nothing measured)."""
    return None if torque is None else torque / LB_IN


def fmt(value: float | None, digits: int = 3, missing: str = "n/a") -> str:
    """A number with ``digits`` significant digits (fixed notation where it reads well)."""
    if value is None:
        return missing
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    magnitude = math.floor(math.log10(abs(value)))
    decimals = max(0, digits - 1 - magnitude)
    if decimals > 8 or magnitude > 6:
        return f"{value:.{digits - 1}e}"
    return f"{value:.{decimals}f}"


def quote(value: float | None) -> str:
    """A figure of the paper as it prints it."""
    return "n/a" if value is None else f"{value:g}"


def difference(model: float | None, paper: float | None, digits: int = 3, relative: bool = True) -> str:
    """``model - paper``, and relative to the paper in percent."""
    if model is None or paper is None:
        return "n/a"
    text = f"{'+' if model - paper >= 0 else ''}{fmt(model - paper, digits)}"
    if relative and paper != 0:
        text += f" ({100 * (model / paper - 1):+.1f} %)"
    return text


def improvement(value: float | None, baseline: float | None) -> float | None:
    """Improvement in percent: ``100 (1 - value / baseline)``."""
    if value is None or not baseline:
        return None
    return 100.0 * (1.0 - value / baseline)


def verdict(model: float | None, paper: float, tolerance: float, direction: bool = True) -> str:
    """'reproduced' within the tolerance, else (``direction``) whether at least the sign agrees."""
    if model is None:
        return "not measurable"
    if abs(model - paper) <= tolerance:
        return "reproduced"
    if direction and model * paper > 0:
        return "direction reproduced, size not"
    return "not reproduced"


# --- report blocks -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Table:
    """A table of the report. ``detail`` tables carry no paper value (per-motion data)."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    detail: bool = False


Block = tuple  # ("h1" | "h2" | "h3" | "p" | "list" | "code" | "image" | "table", payload)
