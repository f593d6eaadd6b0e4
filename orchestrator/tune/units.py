"""The tuning page's systems of units: one on the whole page at a time, SI or the paper's inches.

The page's settings and every run are SI (:mod:`.model`, the scenario it downloads, the command
line); a :class:`UnitSystem` only says how the page shows them: the move's controls, the plotted
positions, the small lengths (following error, residual vibration, final error) and the torque.
SI shows the track in mm and its controls in m, m/s, ...; the paper's system shows the track in
in, the small lengths in mil (0.001 in, the paper's unit of travel per encoder count) and the
torque in lb.in.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..system.track import INCH, LB_IN


@dataclass(frozen=True)
class Unit:
    """A unit of one quantity: its symbol and its size in SI (``scale`` SI units per one of it)."""

    symbol: str
    scale: float
    digits: int  # decimals shown for a metric in this unit

    def shown(self, si: float) -> float:
        """``si`` in this unit, rounded to 10 significant digits (what a control shows)."""
        return float(f"{si / self.scale:.10g}")

    def text(self, si: float | None) -> str:
        return "n/a" if si is None else f"{si / self.scale:.{self.digits}f} {self.symbol}"


@dataclass(frozen=True)
class UnitSystem:
    """How the page shows lengths and torques."""

    name: str
    move: Unit  # the move's controls: distance [move], velocity [move/s], ...
    position: Unit  # the plotted track position
    small: Unit  # following error, residual vibration, final error
    torque: Unit


UNIT_SYSTEMS = {
    "SI": UnitSystem("SI", Unit("m", 1.0, 4), Unit("mm", 1e-3, 2), Unit("mm", 1e-3, 4), Unit("N.m", 1.0, 4)),
    "inch (the paper's)": UnitSystem(
        "inch (the paper's)",
        Unit("in", INCH, 3),
        Unit("in", INCH, 3),
        Unit("mil", 1e-3 * INCH, 2),
        Unit("lb.in", LB_IN, 3),
    ),
}
DEFAULT_UNITS = "SI"

#: the move's controls: setting name, label, the power of time in the unit (distance m, velocity m/s, ...)
MOVE_CONTROLS = (
    ("distance", "distance", 0),
    ("max_velocity", "max velocity", 1),
    ("max_acceleration", "max acceleration", 2),
    ("max_jerk", "max jerk", 3),
)


def per_time(symbol: str, power: int) -> str:
    """``m``, ``m/s``, ``m/s^2``, ``m/s^3``."""
    return symbol if power == 0 else f"{symbol}/s" if power == 1 else f"{symbol}/s^{power}"
