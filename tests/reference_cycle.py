"""A cycle of moves as ``fmus/trajectory_generator.py``'s docstring states it, written without the
slave: the reference of the generator's cycle tests and of the cycle's closed loop.

The rules, as a reader of the docstring would write them: the raw command is the S-curve of the
active move from the previous target, kept as absolute positions (the slave keeps deviations
from the target and evaluates old samples from the closed form); the smoother is the recursion
and a shaper the convolution over that array. At each sample ``k`` the move is checked: its
S-curve ended, the shaped command within the completion tolerance of the target, and for the
in-position rule the measurement within the window at ``1 + ceil(in_position_time / T)``
consecutive checks. A completion found at ``k`` counts from ``k + 1``; the next move's S-curve
begins ``ceil(dwell / T)`` samples later. The S-curve itself is the project's
``scurve_state`` (checked against closed forms in tests/test_trajectory_generator.py).
"""

import math

from fmus.trajectory_generator import scurve_durations, scurve_state

LIMITS = (0.762, 2.54, 508.0)  # the generator's defaults: 30 in/s, 100 in/s^2, 20000 in/s^3
COUNT = 0.57755 * 25.4e-6  # m: one encoder count, the default completion tolerance


class CycleCommand:
    """The command of a cycle sample by sample: call :meth:`sample` for k = 0, 1, ..., each
    followed by :meth:`check` of the same k.

    ``moves``: ``(target [m], dwell [s], limits or None)``, limits ``(v, a, j)`` with 0 for the
    generator's own; ``taps``: ``[(delay, weight)]`` of a ZV/ZVD shaper, or ``tau`` [s] for the
    smoother.
    """

    def __init__(self, moves, repeats, start, T=1e-3, tau=0.0, taps=None, rule="command", window=1e-4,
                 settle=0.02, tolerance=COUNT):  # fmt: skip
        self.sequence = [moves[m % len(moves)] for m in range(len(moves) * repeats)]
        self.start, self.T, self.tau, self.taps, self.rule = start, T, tau, taps, rule
        self.window, self.tolerance = window, tolerance
        self.needed = 1 + math.ceil(settle / T - 1e-9)
        self.move, self.upcoming = self._plan(0, 0.0, start), None  # upcoming: (first sample, move)
        self.completed, self.done, self.pending, self.inside = 0, False, False, 0
        self.raw, self.y = [], start

    def _plan(self, m, origin, source):
        target, dwell, limits = self.sequence[m]
        limits = tuple(x or default for x, default in zip(limits or (0.0,) * 3, LIMITS, strict=True))
        tj, ta, tv = scurve_durations(target - source, *limits)
        return {"origin": origin, "source": source, "target": target, "dwell": dwell, "jerk": limits[2],
                "durations": (tj, ta, tv), "length": 4 * tj + 2 * ta + tv}  # fmt: skip

    @property
    def target(self) -> float:
        return self.move["target"]

    def sample(self, k: int) -> float:
        """The shaped command at sample k (k in order from 0)."""
        T = self.T
        if self.pending:
            self.pending = False
            self.completed += 1
            if self.completed == len(self.sequence):
                self.done = True
            else:
                first = k + math.ceil(self.move["dwell"] / T - 1e-9)
                self.upcoming = (first, self._plan(self.completed, first * T, self.move["target"]))
        if self.upcoming is not None and k >= self.upcoming[0]:
            self.move, self.upcoming = self.upcoming[1], None
            self.inside = 0
        move = self.move
        distance = move["target"] - move["source"]
        p = scurve_state(k * T - move["origin"], distance, *move["durations"], move["jerk"])[0]
        self.raw.append(move["source"] + p)
        if self.taps:
            self.r = sum(w * (self.raw[k - d] if k - d >= 0 else self.start) for d, w in self.taps)
        elif self.tau > 0:
            decay = math.exp(-T / self.tau)
            self.y = self.r = decay * self.y + (1 - decay) * self.raw[k]
        else:
            self.r = self.raw[k]
        return self.r

    def check(self, k: int, measured: float | None = None) -> None:
        """The completion check at sample k, after :meth:`sample` of k."""
        if self.done or self.upcoming is not None:
            return
        ended = k * self.T - self.move["origin"] >= self.move["length"]
        complete = ended and abs(self.r - self.target) <= self.tolerance
        if self.rule == "in_position":
            inside = complete and abs(measured - self.target) <= self.window
            self.inside = self.inside + 1 if inside else 0
            complete = self.inside >= self.needed
        self.pending = complete
