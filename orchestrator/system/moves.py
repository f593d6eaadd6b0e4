"""A move of the track: the one description of a point-to-point motion, for every tool.

A :class:`Move` goes from ``start`` by the signed ``distance`` (SI, m) as the trajectory
generator's S-curve, at most ``max_velocity`` (None: the generator's own limit), then rests for
``dwell`` seconds. The paper's experiments, the identification logs and a cycle of moves are
lists of them.
"""

from __future__ import annotations

from dataclasses import dataclass

from .track import INCH


@dataclass(frozen=True)
class Move:
    """One S-curve move: ``distance`` [m] from ``start`` [m], ``max_velocity`` [m/s], ``dwell`` [s]."""

    distance: float
    max_velocity: float | None = None
    dwell: float = 0.0
    start: float = 0.0

    @property
    def end(self) -> float:
        """Where the move ends [m]."""
        return self.start + self.distance

    @property
    def label(self) -> str:
        """``"2.5 -> 14.5 in (+12 in)"``: the paper's units."""
        return f"{self.start / INCH:g} -> {self.end / INCH:g} in ({self.distance / INCH:+g} in)"

    def trajectory_parameters(self) -> dict[str, float]:
        """The TrajectoryGenerator parameters of this move (SI)."""
        parameters = {"start_position": self.start, "distance": self.distance}
        if self.max_velocity is not None:
            parameters["max_velocity"] = self.max_velocity
        return parameters
