"""TrackPlant: the rigid robot track on the motor shaft, as an FMI 2.0 co-simulation slave.

Equation (Tao et al., eq. 3, SPEC section 1), on the motor angle ``theta``::

    inertia * theta'' + damping * theta' = torque + M_f
    M_f = -coulomb_friction * sign(theta')                      while moving
    theta' = 0 and |torque| <= static_friction  ->  the track stays at rest (stiction)

Outputs: ``theta`` [rad], ``omega`` [rad/s], and the track ``position = lead * theta`` [m],
``velocity = lead * omega`` [m/s], ``lead`` being the track travel per motor radian.

Integration scheme (exact for a torque held over the step). While the direction of motion
``s`` is fixed, the net torque ``F = torque - s * coulomb_friction`` is constant and, with
``tau = inertia / damping``::

    omega(t) = omega0 * exp(-t/tau) + (F / inertia) * phi1(t)
    theta(t) = theta0 + omega0 * phi1(t) + (F / inertia) * phi2(t)
    phi1(t)  = tau * (1 - exp(-t/tau))          (-> t        as damping -> 0)
    phi2(t)  = tau * (t - phi1(t))              (-> t**2 / 2 as damping -> 0)

If ``F`` opposes the motion, the velocity reaches zero at
``t* = tau * log1p(-omega0 * damping / F)`` (``-omega0 * inertia / F`` without damping). When
``t*`` falls inside the step, the step is split there: the track stops exactly, and the rest of
the step starts from rest, where the stiction rule decides whether it stays or breaks away
(possibly in the other direction). Nothing is smeared: no regularised sign function, no
sub-stepping.

Friction along the track (the paper's Figure 4: breakaway torque varies with the location and
the direction, 0.56 lb.in forward and 0.76 backward on average). Both friction torques are
scaled by ``(1 - s * friction_asymmetry)`` for the direction s of (impending) motion, exactly
within the step, and by ``1 + friction_ripple * sin(2*pi*position / friction_ripple_period)``,
evaluated at the position where the step starts and held over the step (the one approximation:
the track moves less than a millimetre per millisecond step against a ripple period of tens of
millimetres). Both default to 0: a uniform friction, exactly as the paper's model.

Units: SI throughout (N.m, kg.m^2, N.m.s/rad, rad, m). The units are written into
modelDescription.xml at build time, from ``TrackPlant.units``.

Runtime: standard library only (the FMU runs in whatever Python its host has).
"""

import math

from pythonfmu import DefaultExperiment, Fmi2Variability, Real

from fmus.slave_support import INCH, LB_IN, RobotrackSlave, check_parameter

CONTINUOUS = Fmi2Variability.continuous

# Defaults: the paper's system identification (SPEC section 2).
DEFAULT_INERTIA = 0.028 * LB_IN  # a1 = 0.028 lb.in.s^2
DEFAULT_DAMPING = 0.0057 * LB_IN  # a2 = 0.0057 lb.in.s/rad
DEFAULT_FRICTION = 0.66 * LB_IN  # m_f = 0.66 lb.in, Coulomb taken equal to static
DEFAULT_LEAD = 636.62 * 0.57755e-3 * INCH  # encoder count/rad x travel per count [m/rad]

_SERIES_LIMIT = 1e-3  # below this t/tau, phi1 and phi2 are evaluated by their series


def _phi(t: float, inertia: float, damping: float) -> tuple:
    """Return (exp(-t/tau), phi1(t), phi2(t)) for tau = inertia / damping, exact as damping -> 0."""
    x = t * damping / inertia
    if x < _SERIES_LIMIT:
        # phi1 = t (1 - x/2 + x^2/6 - x^3/24), phi2 = t^2 (1/2 - x/6 + x^2/24 - x^3/120):
        # the truncation error is below x^4/120 ~ 1e-14 relative.
        phi1 = t * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x / 24.0)))
        phi2 = t * t * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x / 120.0)))
        return math.exp(-x), phi1, phi2
    tau = inertia / damping
    decay = math.exp(-x)
    phi1 = -tau * math.expm1(-x)
    return decay, phi1, tau * (t - phi1)


def _time_to_stop(omega: float, net_torque: float, inertia: float, damping: float) -> float:
    """Time for the velocity to reach zero under a constant net torque opposing the motion."""
    if damping == 0.0:
        return -omega * inertia / net_torque
    return inertia / damping * math.log1p(-omega * damping / net_torque)


def step_rigid_track(
    theta: float,
    omega: float,
    torque: float,
    h: float,
    inertia: float,
    damping: float,
    coulomb_friction: float,
    static_friction: float,
    asymmetry: float = 0.0,
) -> tuple:
    """Advance the rigid track exactly over ``h`` seconds with ``torque`` held.

    Parameters
    ----------
    theta, omega : float
        Motor angle [rad] and speed [rad/s] at the start of the step.
    torque : float
        Motor torque [N.m], constant over the step.
    h : float
        Step length [s], >= 0.
    inertia, damping : float
        a1 [kg.m^2] (> 0) and a2 [N.m.s/rad] (>= 0).
    coulomb_friction, static_friction : float
        Sliding and breakaway friction torques [N.m], >= 0.
    asymmetry : float
        Direction dependence of both friction torques, in [0, 1): forward (positive) motion
        sees ``friction * (1 - asymmetry)``, backward ``friction * (1 + asymmetry)``.

    Returns
    -------
    tuple of float
        ``(theta, omega)`` at the end of the step. ``omega`` is exactly 0.0 when the track is at
        rest (stuck, or stopped at the very end of the step).
    """
    remaining = h
    # At most three pieces: moving -> stop -> break away (reversal); the loop guard is generous.
    for _ in range(4):
        if remaining <= 0.0:
            break
        if omega == 0.0:
            direction = 1.0 if torque > 0.0 else -1.0
            scale = 1.0 - direction * asymmetry
            if abs(torque) <= static_friction * scale:
                break  # stiction holds the track for the rest of the step
            net = torque - direction * coulomb_friction * scale
            if net * direction <= 0.0:
                break  # breakaway torque cannot sustain sliding (coulomb > static): stays
        else:
            direction = 1.0 if omega > 0.0 else -1.0
            net = torque - direction * coulomb_friction * (1.0 - direction * asymmetry)
            if net * direction < 0.0:
                t_stop = _time_to_stop(omega, net, inertia, damping)
                if t_stop <= remaining:
                    _, phi1, phi2 = _phi(t_stop, inertia, damping)
                    theta = theta + omega * phi1 + net / inertia * phi2
                    omega = 0.0
                    remaining -= t_stop
                    continue
        decay, phi1, phi2 = _phi(remaining, inertia, damping)
        theta_end = theta + omega * phi1 + net / inertia * phi2
        omega_end = omega * decay + net / inertia * phi1
        if omega_end * direction < 0.0:
            omega_end = 0.0  # rounding at a stop that falls on the step's end
        return theta_end, omega_end
    return theta, omega


class TrackPlant(RobotrackSlave):
    """Rigid robot track on the motor shaft: a1*theta'' + a2*theta' = M + M_f, with stiction."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = "Rigid robot track driven by a DC motor (Tao et al., eq. 3), exact integration"

    # Read by the build (orchestrator.builder.build) to write modelDescription.xml.
    units = {
        "inertia": ("kg.m2", "lb.in.s2"),
        "damping": ("N.m.s/rad", "lb.in.s/rad"),
        "coulomb_friction": ("N.m", "lb.in"),
        "static_friction": ("N.m", "lb.in"),
        "lead": ("m/rad", "in/rad"),
        "friction_asymmetry": ("1", None),
        "friction_ripple": ("1", None),
        "friction_ripple_period": ("m", "in"),
        "theta_start": ("rad", None),
        "omega_start": ("rad/s", None),
        "torque": ("N.m", "lb.in"),
        "theta": ("rad", None),
        "omega": ("rad/s", None),
        "position": ("m", "in"),
        "velocity": ("m/s", "in/s"),
    }
    # Outputs depend on the state only: none depends on the input torque at the same instant.
    output_dependencies = {"theta": [], "omega": [], "position": [], "velocity": []}
    initial_dependencies = {
        "theta": ["theta_start"],
        "omega": ["omega_start"],
        "position": ["theta_start", "lead"],
        "velocity": ["omega_start", "lead"],
    }
    internal_state = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.inertia = DEFAULT_INERTIA
        self.damping = DEFAULT_DAMPING
        self.coulomb_friction = DEFAULT_FRICTION
        self.static_friction = DEFAULT_FRICTION
        self.lead = DEFAULT_LEAD
        self.friction_asymmetry = 0.0
        self.friction_ripple = 0.0
        self.friction_ripple_period = 1.0 * INCH
        self.theta_start = 0.0
        self.omega_start = 0.0
        self.torque = 0.0
        self.theta = 0.0
        self.omega = 0.0
        self.position = 0.0
        self.velocity = 0.0

        self.parameter(Real, "inertia", "Lumped inertia a1 on the motor shaft (paper: 0.028 lb.in.s^2)")
        self.parameter(Real, "damping", "Viscous damping a2 on the motor shaft (paper: 0.0057 lb.in.s/rad)")
        self.parameter(Real, "coulomb_friction", "Sliding (Coulomb) friction torque m_f (paper: 0.66 lb.in)")
        self.parameter(Real, "static_friction", "Breakaway (static) friction torque (paper: 0.66 lb.in)")
        self.parameter(Real, "lead", "Track travel per motor radian, r2*r0/r1 (paper: 0.367682 in/rad)")
        self.parameter(
            Real,
            "friction_asymmetry",
            "Direction dependence of friction: forward x (1 - a), backward x (1 + a); paper: ~0.15",
        )
        self.parameter(
            Real, "friction_ripple", "Relative variation of friction along the track (0 = uniform)"
        )
        self.parameter(
            Real, "friction_ripple_period", "Track travel over which the friction variation repeats"
        )
        self.parameter(Real, "theta_start", "Motor angle at the start time")
        self.parameter(Real, "omega_start", "Motor speed at the start time")
        self.input(Real, "torque", "Motor torque M_m, held over each step")
        self.output(Real, "theta", "Motor angle", CONTINUOUS)
        self.output(Real, "omega", "Motor speed", CONTINUOUS)
        self.output(Real, "position", "Track position, lead * theta", CONTINUOUS)
        self.output(Real, "velocity", "Track velocity, lead * omega", CONTINUOUS)

    def problems(self):
        problems = [
            check_parameter("inertia", self.inertia, 0.0, inclusive=False),
            check_parameter("damping", self.damping, 0.0, inclusive=True),
            check_parameter("coulomb_friction", self.coulomb_friction, 0.0, inclusive=True),
            check_parameter("static_friction", self.static_friction, 0.0, inclusive=True),
            check_parameter("lead", self.lead, 0.0, inclusive=False),
            check_parameter("friction_asymmetry", self.friction_asymmetry, 0.0, inclusive=True, below=1.0),
            check_parameter("friction_ripple", self.friction_ripple, 0.0, inclusive=True, below=1.0),
            check_parameter("friction_ripple_period", self.friction_ripple_period, 0.0, inclusive=False),
            check_parameter("theta_start", self.theta_start, -math.inf, inclusive=True),
            check_parameter("omega_start", self.omega_start, -math.inf, inclusive=True),
        ]
        return problems

    def start(self):
        self.theta = float(self.theta_start)
        self.omega = float(self.omega_start)
        self._update_outputs()

    def _update_outputs(self):
        self.position = self.lead * self.theta
        self.velocity = self.lead * self.omega

    def step(self, current_time, step_size):
        if not math.isfinite(self.torque):
            self.fail(f"input torque = {self.torque!r} at t = {current_time!r} s is not a finite number")
        ripple = 1.0
        if self.friction_ripple != 0.0:
            phase = 2.0 * math.pi * self.position / self.friction_ripple_period
            ripple += self.friction_ripple * math.sin(phase)
        self.theta, self.omega = step_rigid_track(
            self.theta,
            self.omega,
            self.torque,
            step_size,
            self.inertia,
            self.damping,
            self.coulomb_friction * ripple,
            self.static_friction * ripple,
            self.friction_asymmetry,
        )
        self._update_outputs()
        return True
