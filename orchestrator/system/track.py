"""The robot track's numbers: units, and the figures the paper prints, in one table each.

Everything here is a published figure with its source (Tao et al., "Industrial robot track
modeling and vibration suppression"), or a unit; the tools take the paper's numbers from here
and nowhere else. SI values for the FMUs come from ``fmus/`` (their defaults); the paper's units
(lb.in, in, mil) are the paper's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from fmus.slave_support import INCH, LB_IN, MIL  # noqa: F401 (re-exported: the units, once)

GRAVITY_IN = 386.09  # in/s^2, weight to mass (SPEC section 1)
CRITICAL_DAMPING = 1.0 / math.sqrt(2.0)  # the paper's "critical damping ratio region: 0.707"


@dataclass(frozen=True)
class TableI:
    """The paper's Table I (physical parameters of the robot track), in the paper's units."""

    weight: float = 68.0  # m [lb], robot plus platform
    r0: float = 0.4425  # in, motor pulley
    r1: float = 1.52  # in, pulley 1
    r2: float = 1.263  # in, pulley 2 (track belt)
    i0: float = 0.00187  # lb.in.s^2, motor pulley (and rotor)
    i1: float = 0.00125  # lb.in.s^2
    i2: float = 0.00125  # lb.in.s^2


@dataclass(frozen=True)
class PaperFigures:
    """The figures the paper prints, in its units, each with its source."""

    a1_direct: float = 0.0291  # lb.in.s^2, "Overall inertial a1", from Table I with eq. (4)
    a1_identified: float = 0.028  # lb.in.s^2, system identification (PEM)
    a2_identified: float = 0.0057  # lb.in.s/rad, system identification
    a2_forward: float = 0.032  # lb.in.s/rad, constant-speed test
    a2_backward: float = 0.019  # lb.in.s/rad, "The a2 for backward motion is about 0.019"
    friction_forward: float = 0.56  # lb.in, breakaway test, average forward
    friction_backward: float = 0.76  # lb.in, average backward
    friction_average: float = 0.66  # lb.in, m_f
    friction_peak: float = 0.855  # lb.in, backward at 12.2 in, "as big as 0.855"
    friction_peak_location: float = 12.2  # in
    a2_with_peak_friction: float = 0.0058  # lb.in.s/rad, "results in a a2 value about 0.0058"
    test_speed: float = 5000.0  # counts/s, constant-speed test
    test_acceleration_end: float = 7000.0  # counts, "The acceleration phase ends after 7,000"
    test_window: tuple = (10000.0, 12000.0)  # counts, torque averaged "between 10,000 and 12,000"
    test_torque: float = 0.901  # lb.in, M_m, the average motor torque
    test_damping_torque: float = 0.241  # lb.in, "M = M_m + M_f = 0.241"
    travel_per_count: float = 0.57755  # mil/count
    encoder_resolution: float = 636.62  # count/rad, "1000 lines x4"
    dac_gain: float = 0.0003  # V/count, 16 bit over +-10 V
    damping_ratio: float = 0.16  # "The damping ratio is about 0.16", original gains
    error_index_range: tuple = (0.047, 0.196)  # Table II, EI of four validation cases
    smoother_time_constant: float = 0.05  # s, "Currently it is set to 0.05 s"
    motion_time_increase: float = (
        3.45  # %, "a 3.45 percent increment in the commanded motion completion time"
    )
    throughput_loss: float = 0.19  # %, "a throughput loss of about 0.19 percent"
    throughput_seconds: float = 7.1  # s/h, "or 7.1 s/h, assuming the tool throughput is 120 wafers/h"
    wafers_per_hour: float = 120.0
    repeatability: tuple = (24.0, 53.0)  # %, "24-53 percent improvements in range and 3-sigma value"
    pid_improvement: float = 23.0  # %, "approximately 23 percent improvement"
    smoother_improvement: float = 45.0  # %, "about 45 percent improvement"


PAPER = PaperFigures()
#: Table III, "Average improvements on vibration amplitude": case -> ((track 1, track 2) max vibration
#: amplitude [mm], (track 1, track 2) improvement [%]), averages of five motions
TABLE_III = MappingProxyType(
    {
        "ORG": ((1.35, 0.79), (0.0, 0.0)),
        "New PID": ((1.02, 0.62), (24.4, 21.5)),
        "AC smoother": ((0.71, 0.44), (47.4, 44.3)),
    }
)
TABLE_I = TableI()


#: TrackPlant's friction of the paper's Figure 4 (the breakaway torque along the track, both
#: directions), from the figures the paper prints, to their two digits: the direction split of
#: 0.56 / 0.76 lb.in is an asymmetry (b - f)/(b + f) = 0.20 / 1.32 = 0.15; the location
#: dependence is a sine, ``1 + ripple sin(2 pi x / period)``, of amplitude 0.855 / 0.76 - 1 = 0.12
#: (the backward peak, "as big as 0.855" lb.in at 12.2 in, against the backward average). The
#: sine and its period, 5 in, are an assumption: Figure 4's profile is not in the text (its points
#: are one inch apart). With this period the backward maxima, 0.850 lb.in, lie at 1.25, 6.25,
#: 11.25 and 16.25 in, the paper's one at 12.2 in. The identification log
#: (:mod:`orchestrator.record`) and the report (:mod:`orchestrator.reproduce`) both use this one.
FIGURE_4_FRICTION = MappingProxyType(
    {"friction_asymmetry": 0.15, "friction_ripple": 0.12, "friction_ripple_period": 5.0 * INCH}
)


def damping_from_constant_speed(torque: float, friction: float, speed: float) -> float:
    """``a2 = (M_m - m_f) / theta'`` (eq. 3 at zero acceleration), any consistent units.

    Parameters
    ----------
    torque
        Average motor torque over the constant-speed stretch (magnitude).
    friction
        Static (= Coulomb) friction torque subtracted (magnitude).
    speed
        Motor speed over the stretch [rad/s] (magnitude).
    """
    if not speed > 0.0:
        raise ValueError(f"speed = {speed!r} rad/s must be > 0")
    return (torque - friction) / speed
