"""CompliantTrackPlant: the robot track with a compliant belt and arm, as an FMI 2.0 co-simulation slave.

A drop-in replacement for TrackPlant (same input ``torque``, same outputs ``theta``, ``omega``,
``position``, ``velocity`` on the motor side) that drops the paper's rigid-body assumption (Tao
et al., eq. 3 assumes "the belt spring impact is ignored"). Three bodies on the track axis:

- the motor side: rotor and pulleys, inertia ``J = I0 + (I1 + I2)(r0/r1)^2`` on the motor angle
  ``theta`` (paper, Table I: 0.002082 lb.in.s^2), with the viscous damping ``a2`` and the
  Coulomb/static friction of TrackPlant on the motor shaft (where the paper measured them);
- the platform with the robot's base, mass ``m_p``, at ``x_p`` (``load_position``), pulled by
  the belt: stiffness ``k_b`` and damping ``c_b`` referred to the track, acting on the belt
  stretch ``d_b = lead * theta - x_p`` (``belt_stretch``, > 0 when the motor side leads);
- the robot arm's effective moving mass ``m_a`` at ``x_e`` (``end_effector_position``), on a
  spring ``k_a`` and damper ``c_a`` acting on the arm deflection ``d_a = x_p - x_e``.

Outputs: ``theta`` [rad], ``omega`` [rad/s], ``position = lead * theta`` and ``velocity = lead *
omega`` (what the encoder sees) [m, m/s], ``load_position``, ``load_velocity``,
``end_effector_position``, ``end_effector_velocity`` [m, m/s] and ``belt_stretch`` [m]. The two
velocities of the load side are outputs so that every piece of state is a registered variable.

Equations (friction while moving; ``s = sign(theta')``, ``lead`` = track travel per motor radian)::

    F_b = k_b * d_b + c_b * d_b'                                       belt tension [N]
    F_a = k_a * d_a + c_a * d_a'                                       arm spring force [N]
    J * theta'' = M - a2 * theta' - s * m_f - lead * F_b
    m_p * x_p'' = F_b - F_a
    m_a * x_e'' = F_a

Stiction, as in TrackPlant but with the belt's reaction in the balance: when ``theta' = 0`` the
motor stays stuck while ``|P| <= max(static_friction, coulomb_friction)``, ``P = M - lead * F_b``
being the torque on the shaft other than friction; it breaks away, in the direction of ``P``,
at the first instant ``|P|`` exceeds that bound (stuck, the platform and the arm still swing on
the belt, so ``P`` varies within a step). Stuck, theta' = 0 and the motor's equation drops out.
With ``coulomb_friction > static_friction`` the bound is the Coulomb value: as in TrackPlant, a
breakaway that could not sustain sliding does not happen.

Rigid limit. With ``k_b, k_a -> oo`` all three move as one and the model is eq. 3 with
``a1 = J + (m_p + m_a) * lead^2``. The defaults make that sum equal to the identified
``a1 = 0.028 lb.in.s^2`` (SPEC section 2), so that the rigid limit is the default TrackPlant.
With well-damped stiff springs the difference from TrackPlant is the static deflection,
O(1/k); with lightly damped ones it shrinks only as O(1/sqrt(k)): every torque step rings the
light motor side (``J / lead^2`` = 2.70 kg against 33.6 kg) through zero speed, and friction
acts on that stick/slip chatter for a time that scales with the ringing's decay, 1/sqrt(k).

Default parameters and the assumptions behind them (the paper gives neither a stiffness nor a
mass split; none of these values is tuned to reproduce the paper's Table III amplitudes, and
none may be):

- ``motor_inertia`` = (I0 + (I1 + I2)(r0/r1)^2) * 0.1129848290276167 = 2.35220e-4 kg.m^2;
- the translating mass is ``(a1 - J) / lead^2`` = 33.575 kg (the paper's m = 68 lb is 30.84 kg;
  the identified a1 lumps what the direct estimate misses, and it is the a1 the servo sees);
- ``arm_mass`` = 5 kg, an assumption: the SCARA's effective moving mass in its first mode along
  the track axis; ``platform_mass`` = 33.575 - 5 = 28.575 kg (platform and robot base);
- arm: ``arm_stiffness = m_a * (2*pi*10 Hz)^2`` = 19739 N/m and damping ratio 0.02,
  ``arm_damping = 2 * 0.02 * sqrt(k_a * m_a)`` = 12.566 N.s/m (10 Hz on a held platform);
- belt: ``belt_stiffness = (m_p + m_a) * (2*pi*50 Hz)^2`` = 3.3137e6 N/m and damping ratio
  0.05, ``belt_damping = 2 * 0.05 * sqrt(k_b * (m_p + m_a))`` = 1054.8 N.s/m (50 Hz for the
  whole translating mass on the belt with the motor shaft held).

The resulting modes: motor shaft free, an arm mode at 10.77 Hz (damping ratio 0.0218) and a
belt mode at 184.6 Hz (0.186; the reflected motor mass ``J / lead^2`` = 2.70 kg is small, so
the motor swings against the platform), plus the rigid-body motion; motor shaft stuck, 9.969 Hz
(0.0199) and 54.36 Hz (0.0547). With the defaults, a step of the motor torque rings the motor
side at 185 Hz, which can take the motor speed through zero just after a breakaway: those are
real stick/slip events of this model, located like any other. With the motor stuck and the
dampers removed, the platform-arm pair has
``omega^2 = (B -+ sqrt(B^2 - 4 m_p m_a k_b k_a)) / (2 m_p m_a)``,
``B = m_a (k_b + k_a) + m_p k_a``.

Integration scheme (exact for a torque held over the step). While the mode (sliding with a
fixed ``s``, or stuck) does not change, the state ``z = (theta, theta', d_b, d_b', d_a, d_a')``
obeys a linear system with a constant input, ``z' = A z + b u`` (``u = M - s m_f``; stuck,
``A`` has zero rows for theta and theta' and ``b = 0``). Its exact solution over a cell of
length ``delta`` is ``z(delta) = Phi z(0) + Gamma u`` with ``[[Phi, Gamma], [0, 1]] =
expm([[A, b], [0, 0]] * delta)``, computed here in pure Python: diagonal balancing by powers of
two (exact), scaling and squaring to a norm <= 1/2, and the Taylor series to 2^-60 (truncation
below 1e-21 relative); it is cached per step size. The state is relative (stretch, deflection),
so theta does not enter A: a stuck track at rest stays bit for bit, and absolute positions do not
swamp the stretches. The step is divided into ``n = ceil(h * nu)`` cells, ``nu`` the balanced
infinity-norm of A (a bound on |eigenvalue|, 1777 1/s with the defaults: 2 cells per 1 ms step),
so that each cell is shorter than 1/(2*pi) of the fastest period.

Mode changes. Sliding, the event is ``theta' = 0``; stuck, ``|P| > max(static, coulomb)``. A cell
is examined closely when the event function has crossed at its end or its slope shows an
interior extremum; there the exact solution is the convergent power series
``z(t) = z0 + sum_k t^k A^(k-1) (A z0 + b u) / k!`` (20 terms, ``nu * t <= 1``), and the first
crossing is located by bisection on that series to 1e-28 s or to adjacent floating-point
numbers. At a stop theta' is set to exactly 0.0 and the stiction rule decides: stay stuck,
or slide on (possibly in the other direction). The breakaway search evaluates the stiction rule
itself on the series' state, and the sliding model's first acceleration is computed by the same
expression with the (smaller or equal) Coulomb torque, so a breakaway always starts sliding
forwards, never backwards through rounding. Nothing is smeared: no regularised sign, no fixed
sub-steps. Stuck, the mechanical energy of the platform and the arm cannot grow, which bounds
``|F_b|`` for the rest of the step: when that bound cannot reach the breakaway torque, the cells
are not examined. The one approximation: the event function is taken to have at most one
extremum per cell. A zero crossing there and back between two cell ends, with the slopes at both
ends of the same sign, needs two extrema within 1/(2*pi) of the fastest period, and would be
missed.

Error (measured, tests/test_compliant_track_plant.py): one step against the same interval in 2,
7 or 100 sub-steps agrees to 1.5e-13 relative (test tolerance 1e-11), through start-up chatter,
stops, sticking, reversals and a breakaway under a swinging arm; the undamped, frictionless
system conserves its energy to 9.5e-13 relative over 2000 steps; the cell propagators agree with
scipy.linalg.expm to 2e-14 (entries against the size of their row and column).

Units: SI throughout (N.m, kg.m^2, kg, N/m, N.s/m, rad, m). The units are written into
modelDescription.xml at build time, from ``CompliantTrackPlant.units``.

Runtime: standard library only (the FMU runs in whatever Python its host has).
"""

import functools
import math
from dataclasses import dataclass

from pythonfmu import DefaultExperiment, Fmi2Variability, Real

from fmus.slave_support import INCH, LB_IN, RobotrackSlave, check_parameter

CONTINUOUS = Fmi2Variability.continuous

# The paper's Table I and identified a1 (SPEC section 2), and the lead as TrackPlant has it.
DEFAULT_INERTIA = 0.028 * LB_IN  # a1 = 0.028 lb.in.s^2, the rigid-limit total on the motor
DEFAULT_DAMPING = 0.0057 * LB_IN  # a2 = 0.0057 lb.in.s/rad
DEFAULT_FRICTION = 0.66 * LB_IN  # m_f = 0.66 lb.in, Coulomb taken equal to static
DEFAULT_LEAD = 636.62 * 0.57755e-3 * INCH  # encoder count/rad x travel per count [m/rad]
DEFAULT_MOTOR_INERTIA = (
    0.00187 + (0.00125 + 0.00125) * (0.4425 / 1.52) ** 2
) * LB_IN  # I0 + (I1+I2)(r0/r1)^2
TRANSLATING_MASS = (DEFAULT_INERTIA - DEFAULT_MOTOR_INERTIA) / DEFAULT_LEAD**2  # kg, from a1

# Assumptions (module docstring): not from the paper, and not tuned to its results.
DEFAULT_ARM_MASS = 5.0  # kg, the arm's effective moving mass
DEFAULT_PLATFORM_MASS = TRANSLATING_MASS - DEFAULT_ARM_MASS  # kg, platform and robot base
ARM_FREQUENCY, ARM_DAMPING_RATIO = 10.0, 0.02  # Hz, with the platform held
BELT_FREQUENCY, BELT_DAMPING_RATIO = 50.0, 0.05  # Hz, translating mass on the belt, motor held
DEFAULT_ARM_STIFFNESS = DEFAULT_ARM_MASS * (2.0 * math.pi * ARM_FREQUENCY) ** 2
DEFAULT_ARM_DAMPING = 2.0 * ARM_DAMPING_RATIO * math.sqrt(DEFAULT_ARM_STIFFNESS * DEFAULT_ARM_MASS)
DEFAULT_BELT_STIFFNESS = TRANSLATING_MASS * (2.0 * math.pi * BELT_FREQUENCY) ** 2
DEFAULT_BELT_DAMPING = 2.0 * BELT_DAMPING_RATIO * math.sqrt(DEFAULT_BELT_STIFFNESS * TRANSLATING_MASS)

_TAYLOR_TERMS = 20  # series terms in a cell, nu * t <= 1: truncation below 1/21! ~ 2e-20
_BISECTIONS = 80  # halvings of a cell (<= 1 ms) in the event search: below 1e-27 s
_MAX_EVENTS = 10000  # mode changes allowed in one step before it is refused (chattering)


@dataclass(frozen=True)
class CompliantTrack:
    """Parameters of the compliant track, SI (the slave's parameters of the same names)."""

    motor_inertia: float = DEFAULT_MOTOR_INERTIA  # kg.m^2
    platform_mass: float = DEFAULT_PLATFORM_MASS  # kg
    arm_mass: float = DEFAULT_ARM_MASS  # kg
    belt_stiffness: float = DEFAULT_BELT_STIFFNESS  # N/m
    belt_damping: float = DEFAULT_BELT_DAMPING  # N.s/m
    arm_stiffness: float = DEFAULT_ARM_STIFFNESS  # N/m
    arm_damping: float = DEFAULT_ARM_DAMPING  # N.s/m
    damping: float = DEFAULT_DAMPING  # N.m.s/rad, a2 on the motor shaft
    coulomb_friction: float = DEFAULT_FRICTION  # N.m
    static_friction: float = DEFAULT_FRICTION  # N.m
    lead: float = DEFAULT_LEAD  # m/rad

    @property
    def rigid_inertia(self) -> float:
        """The rigid-limit inertia on the motor shaft, J + (m_p + m_a) * lead^2 [kg.m^2] (eq. 4)."""
        return self.motor_inertia + (self.platform_mass + self.arm_mass) * self.lead**2


# --- small dense linear algebra, standard library only -----------------------------------------


def _matmul(a: list, b: list) -> list:
    columns = list(zip(*b, strict=True))
    return [[sum(x * y for x, y in zip(row, column, strict=True)) for column in columns] for row in a]


def _matvec(a: list, v: list) -> list:
    return [sum(x * y for x, y in zip(row, v, strict=True)) for row in a]


def _dot(u: list, v: list) -> float:
    return sum(x * y for x, y in zip(u, v, strict=True))


def _balance(a: list) -> tuple:
    """Parlett-Reinsch balancing by powers of two: return (d, D^-1 A D) with D = diag(d), exact."""
    n = len(a)
    b = [row[:] for row in a]
    d = [1.0] * n
    for _ in range(100):
        done = True
        for i in range(n):
            c = sum(abs(b[j][i]) for j in range(n) if j != i)
            r = sum(abs(b[i][j]) for j in range(n) if j != i)
            if c == 0.0 or r == 0.0 or not math.isfinite(c + r):
                continue  # an overflowed entry (extreme parameters): scaling by 2 would never end
            f, total = 1.0, c + r
            while c < r / 2.0:
                f, c = f * 2.0, c * 4.0
            while c > r * 2.0:
                f, c = f / 2.0, c / 4.0
            if (c + r) / f < 0.95 * total:
                done = False
                d[i] *= f
                for j in range(n):
                    b[i][j] /= f
                    b[j][i] *= f
        if done:
            break
    return d, b


def _norm(a: list) -> float:
    return max(sum(abs(x) for x in row) for row in a)


def matrix_exponential(a: list) -> list:
    """Matrix exponential of a small square matrix (lists of rows), pure Python.

    Balancing by powers of two, scaling by 2^-s to an infinity-norm <= 1/2, Taylor series until a
    term falls below 2^-60 of the norm bound, then s squarings; undo the balancing (exact).
    """
    n = len(a)
    d, b = _balance(a)
    norm = _norm(b)
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scale = 2.0**-squarings
    x = [[v * scale for v in row] for row in b]
    result = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    term = [row[:] for row in result]
    for k in range(1, 40):
        term = [[v / k for v in row] for row in _matmul(term, x)]
        result = [
            [r + t for r, t in zip(rrow, trow, strict=True)] for rrow, trow in zip(result, term, strict=True)
        ]
        if _norm(term) <= 2.0**-60:
            break
    for _ in range(squarings):
        result = _matmul(result, result)
    return [[result[i][j] * d[i] / d[j] for j in range(n)] for i in range(n)]


# --- the model -----------------------------------------------------------------------------------


class _System:
    """The linear pieces of the compliant track, on z = (theta, theta', d_b, d_b', d_a, d_a')."""

    def __init__(self, track: CompliantTrack):
        j, mp, ma, lead = track.motor_inertia, track.platform_mass, track.arm_mass, track.lead
        kb, cb, ka, ca, a2 = (
            track.belt_stiffness,
            track.belt_damping,
            track.arm_stiffness,
            track.arm_damping,
            track.damping,
        )
        # theta'' = (u - a2 theta' - lead F_b) / J; d_b'' = lead theta'' - x_p''; d_a'' = x_p'' - x_e''
        motor = [0.0, -a2 / j, -lead * kb / j, -lead * cb / j, 0.0, 0.0]
        platform = [0.0, 0.0, kb / mp, cb / mp, -ka / mp, -ca / mp]  # x_p'' = (F_b - F_a) / m_p
        arm = [0.0, 0.0, 0.0, 0.0, ka / ma, ca / ma]  # x_e'' = F_a / m_a
        belt = [lead * m - p for m, p in zip(motor, platform, strict=True)]
        deflection = [p - e for p, e in zip(platform, arm, strict=True)]
        self.motor_row = motor
        self.motor_gain = 1.0 / j  # b for theta''
        self.slip = [[0.0, 1.0, 0.0, 0.0, 0.0, 0.0], motor, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0], belt]
        self.slip += [[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], deflection]
        self.slip_input = [0.0, 1.0 / j, 0.0, lead / j, 0.0, 0.0]
        stuck_belt = [-p for p in platform]  # theta'' = 0: d_b'' = -x_p''
        zero = [0.0] * 6
        self.stick = [zero, zero, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0], stuck_belt, self.slip[4], deflection]
        self.coulomb = track.coulomb_friction
        self.breakaway = max(track.static_friction, track.coulomb_friction)
        self.frictionless = self.breakaway == 0.0
        self.lead = lead
        # Stuck, |F_b| <= sqrt(2 E) * (sqrt(k_b) + c_b / sqrt(m_p)), E the platform-arm energy.
        self.force_per_root_energy = math.sqrt(2.0) * (math.sqrt(kb) + cb / math.sqrt(mp))
        self.masses, self.stiffnesses = (mp, ma), (kb, ka)
        self.rate_bound = max(_norm(_balance(self.slip)[1]), _norm(_balance(self.stick)[1]))

    def motor_acceleration(self, z: list, net_torque: float) -> float:
        """theta'' sliding, for the torque ``net_torque`` = M - (friction): one formula for all uses."""
        return _dot(self.motor_row, z) + self.motor_gain * net_torque

    def mode(self, z: list, torque: float) -> float:
        """+1 or -1 sliding in that direction, 0.0 stuck (the stiction rule when theta' = 0)."""
        if self.frictionless or z[1] > 0.0:
            return 1.0
        if z[1] < 0.0:
            return -1.0
        if self.motor_acceleration(z, torque - self.breakaway) > 0.0:
            return 1.0
        if self.motor_acceleration(z, torque + self.breakaway) < 0.0:
            return -1.0
        return 0.0

    def derivative(self, z: list, mode: float, torque: float) -> list:
        if mode == 0.0:
            return _matvec(self.stick, z)
        rate = _matvec(self.slip, z)
        net = torque - mode * self.coulomb
        rate[1] = self.motor_acceleration(z, net)
        rate[3] += self.slip_input[3] * net
        return rate

    def stays_stuck(self, z: list, torque: float) -> bool:
        """True if no breakaway is possible before the platform-arm energy grows (it cannot)."""
        (mp, ma), (kb, ka) = self.masses, self.stiffnesses
        vp = -z[3]  # theta' = 0: d_b' = -x_p'
        ve = vp - z[5]
        energy = 0.5 * (mp * vp * vp + ma * ve * ve + kb * z[2] * z[2] + ka * z[4] * z[4])
        force = self.force_per_root_energy * math.sqrt(energy) * (1.0 + 1e-9) + 1e-300
        return abs(torque) + self.lead * force < self.breakaway * (1.0 - 1e-9)


@functools.lru_cache(maxsize=16)
def _system(track: CompliantTrack) -> _System:
    return _System(track)


#: the most cells a step may take (2 per 1 ms step with the defaults): beyond, the parameters are
#: out of any physical range (a mode of 1e9 1/s), and the step would never end
MAX_CELLS = 1_000_000


@functools.lru_cache(maxsize=32)
def _propagators(track: CompliantTrack, h: float) -> tuple:
    """(cells, delta, Phi_slip, Gamma_slip, Phi_stick) for steps of h: exact over one cell."""
    system = _system(track)
    cells = max(1, math.ceil(h * system.rate_bound))
    if cells > MAX_CELLS:
        raise ValueError(
            f"the model's fastest mode ({system.rate_bound!r} 1/s) needs more than {MAX_CELLS} cells in a "
            f"step of {h!r} s: its parameters are out of any physical range"
        )
    delta = h / cells
    augmented = [row + [g] for row, g in zip(system.slip, system.slip_input, strict=True)] + [[0.0] * 7]
    slip = matrix_exponential([[v * delta for v in row] for row in augmented])
    stick = matrix_exponential([[v * delta for v in row] for row in system.stick])
    return cells, delta, [row[:6] for row in slip[:6]], [row[6] for row in slip[:6]], stick


class _Series:
    """The exact solution in one mode as its power series: z(t) = sum_k c_k t^k."""

    def __init__(self, system: _System, z: list, mode: float, torque: float):
        matrix = system.stick if mode == 0.0 else system.slip
        coefficients = [z, system.derivative(z, mode, torque)]
        for k in range(2, _TAYLOR_TERMS + 1):
            coefficients.append([v / k for v in _matvec(matrix, coefficients[-1])])
        self.coefficients = coefficients

    def state(self, t: float) -> list:
        result = list(self.coefficients[-1])
        for c in reversed(self.coefficients[:-1]):
            result = [ci + t * r for ci, r in zip(c, result, strict=True)]
        return result

    def scalar(self, weights: list) -> list:
        """Coefficients of the polynomial weights . z(t)."""
        return [_dot(weights, c) for c in self.coefficients]


def _polynomial(p: list, t: float) -> float:
    result = 0.0
    for c in reversed(p):
        result = result * t + c
    return result


def _bisect(crossed, lo: float, hi: float) -> float:
    """The first instant in (lo, hi] where ``crossed`` holds, crossed(lo) False and crossed(hi) True."""
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            break
        if crossed(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _first_event(value: list, crossed, length: float):
    """First instant in (0, length] where ``crossed`` holds, ``value`` the event polynomial.

    Under the cell's premise (at most one extremum of the event function), the candidates are the
    interior extremum, if any, and the cell's end; the crossing lies before the first candidate
    where ``crossed`` holds, after the previous one.
    """
    slope = [k * c for k, c in enumerate(value)][1:]
    candidates = []
    s0, s1 = _polynomial(slope, 0.0), _polynomial(slope, length)
    if s0 * s1 < 0.0:
        candidates.append(_bisect(lambda t: (_polynomial(slope, t) > 0.0) == (s1 > 0.0), 0.0, length))
    candidates.append(length)
    lo = 0.0
    for candidate in candidates:
        if crossed(candidate):
            return _bisect(crossed, lo, candidate)
        lo = candidate
    return None


def _event_in_series(system: _System, series: _Series, mode: float, torque: float, length: float):
    if mode == 0.0:
        # The breakaway is decided by the stiction rule itself on the series' state, so that the
        # instant found is one where sliding starts forwards (never through rounding backwards).
        motor = series.scalar(system.motor_row)  # theta'' sliding, less the torque terms
        return _first_event(motor, lambda t: system.mode(series.state(t), torque) != 0.0, length)
    speed = [mode * c[1] for c in series.coefficients]
    return _first_event(speed, lambda t: _polynomial(speed, t) <= 0.0, length)


def _suspect(system: _System, z: list, z_end: list, mode: float, torque: float) -> bool:
    """Whether the cell from z to z_end may hold an event (crossed at its end, or an extremum)."""
    if mode == 0.0:
        if system.mode(z_end, torque) != 0.0:
            return True
        return (
            _dot(system.motor_row, _matvec(system.stick, z))
            * _dot(system.motor_row, _matvec(system.stick, z_end))
            < 0.0
        )
    if mode * z_end[1] <= 0.0:
        return True
    net = torque - mode * system.coulomb
    return mode * system.motor_acceleration(z, net) < 0.0 < mode * system.motor_acceleration(z_end, net)


def step_compliant_track(state: tuple, torque: float, h: float, track: CompliantTrack) -> tuple:
    """Advance the compliant track exactly over ``h`` seconds with ``torque`` held.

    Parameters
    ----------
    state : tuple of float
        ``(theta, omega, load_position, load_velocity, end_effector_position,
        end_effector_velocity)`` at the start of the step [rad, rad/s, m, m/s, m, m/s].
    torque : float
        Motor torque [N.m], constant over the step.
    h : float
        Step length [s], >= 0.
    track : CompliantTrack
        The parameters.

    Returns
    -------
    tuple of float
        The state at the end of the step, in the same order. ``omega`` is exactly 0.0 when the
        motor is stuck.

    Raises
    ------
    RuntimeError
        If the motor changes between sliding and sticking more than 10000 times in the step.
    """
    theta, omega, xp, vp, xe, ve = state
    lead = track.lead
    if not h > 0.0:
        return tuple(state)
    system = _system(track)
    cells, delta, phi_slip, gamma_slip, phi_stick = _propagators(track, h)
    z = [theta, omega, lead * theta - xp, lead * omega - vp, xp - xe, vp - ve]
    mode = system.mode(z, torque)
    quiet = mode == 0.0 and system.stays_stuck(z, torque)
    cell, offset, events = 0, 0.0, 0
    while cell < cells:
        z_end = None
        if offset == 0.0:
            if mode == 0.0:
                z_end = _matvec(phi_stick, z)
                z_end[0], z_end[1] = z[0], 0.0
            else:
                net = torque - mode * system.coulomb
                z_end = [p + g * net for p, g in zip(_matvec(phi_slip, z), gamma_slip, strict=True)]
            if quiet or system.frictionless or not _suspect(system, z, z_end, mode, torque):
                z, cell = z_end, cell + 1
                continue
        length = delta - offset
        series = _Series(system, z, mode, torque)
        t_event = _event_in_series(system, series, mode, torque, length)
        if t_event is None:
            z = z_end if z_end is not None else series.state(length)
            if mode == 0.0:
                z[0], z[1] = series.coefficients[0][0], 0.0
            cell, offset = cell + 1, 0.0
            continue
        z = series.state(t_event)
        if mode == 0.0:
            z[0] = series.coefficients[0][0]
        z[1] = 0.0  # stopped, or still stuck: the stiction rule decides what comes next
        mode = system.mode(z, torque)
        quiet = mode == 0.0 and system.stays_stuck(z, torque)
        offset += t_event
        if offset >= delta:
            cell, offset = cell + 1, 0.0
        events += 1
        if events > _MAX_EVENTS:
            raise RuntimeError(
                f"more than {_MAX_EVENTS} stick/slip events in one step of {h!r} s: the motor chatters"
            )
    theta, omega, stretch, stretch_rate, deflection, deflection_rate = z
    xp, vp = lead * theta - stretch, lead * omega - stretch_rate
    return theta, omega, xp, vp, xp - deflection, vp - deflection_rate


def mechanical_energy(state: tuple, track: CompliantTrack) -> float:
    """Kinetic energy of the three bodies plus the energy in the belt and the arm springs [J]."""
    theta, omega, xp, vp, xe, ve = state
    stretch, deflection = track.lead * theta - xp, xp - xe
    kinetic = track.motor_inertia * omega**2 + track.platform_mass * vp**2 + track.arm_mass * ve**2
    return 0.5 * (kinetic + track.belt_stiffness * stretch**2 + track.arm_stiffness * deflection**2)


class CompliantTrackPlant(RobotrackSlave):
    """Robot track with belt and arm compliance: motor, platform and end-effector, with stiction."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = "Robot track with a compliant belt and arm (three masses), exact integration"

    # Read by the build (orchestrator.builder.build) to write modelDescription.xml.
    units = {
        "motor_inertia": ("kg.m2", "lb.in.s2"),
        "platform_mass": ("kg", None),
        "arm_mass": ("kg", None),
        "belt_stiffness": ("N/m", "lb/in"),
        "belt_damping": ("N.s/m", None),
        "arm_stiffness": ("N/m", "lb/in"),
        "arm_damping": ("N.s/m", None),
        "damping": ("N.m.s/rad", "lb.in.s/rad"),
        "coulomb_friction": ("N.m", "lb.in"),
        "static_friction": ("N.m", "lb.in"),
        "lead": ("m/rad", "in/rad"),
        "theta_start": ("rad", None),
        "omega_start": ("rad/s", None),
        "torque": ("N.m", "lb.in"),
        "theta": ("rad", None),
        "omega": ("rad/s", None),
        "position": ("m", "in"),
        "velocity": ("m/s", "in/s"),
        "load_position": ("m", "in"),
        "load_velocity": ("m/s", "in/s"),
        "end_effector_position": ("m", "in"),
        "end_effector_velocity": ("m/s", "in/s"),
        "belt_stretch": ("m", "mil"),
    }
    # Outputs depend on the state only: none depends on the input torque at the same instant.
    output_dependencies = {
        name: []
        for name in (
            "theta",
            "omega",
            "position",
            "velocity",
            "load_position",
            "load_velocity",
            "end_effector_position",
            "end_effector_velocity",
            "belt_stretch",
        )
    }
    # At the start all three bodies are at the motor's position and speed, springs relaxed.
    initial_dependencies = {
        "theta": ["theta_start"],
        "omega": ["omega_start"],
        "position": ["theta_start", "lead"],
        "velocity": ["omega_start", "lead"],
        "load_position": ["theta_start", "lead"],
        "load_velocity": ["omega_start", "lead"],
        "end_effector_position": ["theta_start", "lead"],
        "end_effector_velocity": ["omega_start", "lead"],
        "belt_stretch": [],
    }
    # Every piece of state is a registered variable (the two velocities are outputs).
    internal_state = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.motor_inertia = DEFAULT_MOTOR_INERTIA
        self.platform_mass = DEFAULT_PLATFORM_MASS
        self.arm_mass = DEFAULT_ARM_MASS
        self.belt_stiffness = DEFAULT_BELT_STIFFNESS
        self.belt_damping = DEFAULT_BELT_DAMPING
        self.arm_stiffness = DEFAULT_ARM_STIFFNESS
        self.arm_damping = DEFAULT_ARM_DAMPING
        self.damping = DEFAULT_DAMPING
        self.coulomb_friction = DEFAULT_FRICTION
        self.static_friction = DEFAULT_FRICTION
        self.lead = DEFAULT_LEAD
        self.theta_start = 0.0
        self.omega_start = 0.0
        self.torque = 0.0
        self.theta = 0.0
        self.omega = 0.0
        self.position = 0.0
        self.velocity = 0.0
        self.load_position = 0.0
        self.load_velocity = 0.0
        self.end_effector_position = 0.0
        self.end_effector_velocity = 0.0
        self.belt_stretch = 0.0

        self.parameter(
            Real,
            "motor_inertia",
            "Rotor and pulleys on the motor shaft, I0 + (I1+I2)(r0/r1)^2 (paper, Table I)",
        )
        self.parameter(
            Real, "platform_mass", "Platform and robot base (assumed: a1-derived translating mass - arm_mass)"
        )
        self.parameter(
            Real, "arm_mass", "Effective moving mass of the robot arm along the track axis (assumed 5 kg)"
        )
        self.parameter(
            Real, "belt_stiffness", "Belt stiffness referred to the track (assumed: 50 Hz, motor held)"
        )
        self.parameter(
            Real, "belt_damping", "Belt damping referred to the track (assumed: damping ratio 0.05)"
        )
        self.parameter(
            Real, "arm_stiffness", "Arm stiffness along the track (assumed: 10 Hz on a held platform)"
        )
        self.parameter(Real, "arm_damping", "Arm damping along the track (assumed: damping ratio 0.02)")
        self.parameter(Real, "damping", "Viscous damping a2 on the motor shaft (paper: 0.0057 lb.in.s/rad)")
        self.parameter(
            Real,
            "coulomb_friction",
            "Sliding (Coulomb) friction torque m_f on the motor shaft (paper: 0.66 lb.in)",
        )
        self.parameter(
            Real,
            "static_friction",
            "Breakaway (static) friction torque on the motor shaft (paper: 0.66 lb.in)",
        )
        self.parameter(Real, "lead", "Track travel per motor radian, r2*r0/r1 (paper: 0.367682 in/rad)")
        self.parameter(
            Real, "theta_start", "Motor angle at the start time (all bodies there, springs relaxed)"
        )
        self.parameter(Real, "omega_start", "Motor speed at the start time (all bodies at that speed)")
        self.input(Real, "torque", "Motor torque M_m, held over each step")
        self.output(Real, "theta", "Motor angle", CONTINUOUS)
        self.output(Real, "omega", "Motor speed", CONTINUOUS)
        self.output(Real, "position", "Track position seen by the encoder, lead * theta", CONTINUOUS)
        self.output(Real, "velocity", "Track velocity seen by the encoder, lead * omega", CONTINUOUS)
        self.output(Real, "load_position", "Platform position on the track", CONTINUOUS)
        self.output(Real, "load_velocity", "Platform velocity on the track", CONTINUOUS)
        self.output(
            Real, "end_effector_position", "Robot end-effector position along the track axis", CONTINUOUS
        )
        self.output(
            Real, "end_effector_velocity", "Robot end-effector velocity along the track axis", CONTINUOUS
        )
        self.output(
            Real,
            "belt_stretch",
            "Belt stretch lead * theta - load_position (> 0 when the motor side leads)",
            CONTINUOUS,
        )

    def problems(self):
        return [
            check_parameter("motor_inertia", self.motor_inertia, 0.0, inclusive=False),
            check_parameter("platform_mass", self.platform_mass, 0.0, inclusive=False),
            check_parameter("arm_mass", self.arm_mass, 0.0, inclusive=False),
            check_parameter("belt_stiffness", self.belt_stiffness, 0.0, inclusive=False),
            check_parameter("belt_damping", self.belt_damping, 0.0, inclusive=True),
            check_parameter("arm_stiffness", self.arm_stiffness, 0.0, inclusive=False),
            check_parameter("arm_damping", self.arm_damping, 0.0, inclusive=True),
            check_parameter("damping", self.damping, 0.0, inclusive=True),
            check_parameter("coulomb_friction", self.coulomb_friction, 0.0, inclusive=True),
            check_parameter("static_friction", self.static_friction, 0.0, inclusive=True),
            check_parameter("lead", self.lead, 0.0, inclusive=False),
            check_parameter("theta_start", self.theta_start, -math.inf, inclusive=True),
            check_parameter("omega_start", self.omega_start, -math.inf, inclusive=True),
        ]

    def start(self):
        self.theta = float(self.theta_start)
        self.omega = float(self.omega_start)
        self.load_position = self.end_effector_position = self.lead * self.theta
        self.load_velocity = self.end_effector_velocity = self.lead * self.omega
        self._update_outputs()

    def _track(self) -> CompliantTrack:
        return CompliantTrack(
            float(self.motor_inertia),
            float(self.platform_mass),
            float(self.arm_mass),
            float(self.belt_stiffness),
            float(self.belt_damping),
            float(self.arm_stiffness),
            float(self.arm_damping),
            float(self.damping),
            float(self.coulomb_friction),
            float(self.static_friction),
            float(self.lead),
        )

    def _update_outputs(self):
        self.position = self.lead * self.theta
        self.velocity = self.lead * self.omega
        self.belt_stretch = self.position - self.load_position

    def step(self, current_time, step_size):
        if not math.isfinite(self.torque):
            self.fail(f"input torque = {self.torque!r} at t = {current_time!r} s is not a finite number")
        state = (
            self.theta,
            self.omega,
            self.load_position,
            self.load_velocity,
            self.end_effector_position,
            self.end_effector_velocity,
        )
        try:
            state = step_compliant_track(state, self.torque, step_size, self._track())
        except RuntimeError as error:
            self.fail(f"at t = {current_time!r} s: {error}; a smaller communication step resolves the events")
        if not all(math.isfinite(x) for x in state):
            self.fail(
                f"at t = {current_time!r} s: the state is no longer finite ({', '.join(map(repr, state))}): "
                "the parameters overflow the model's matrices"
            )
        (
            self.theta,
            self.omega,
            self.load_position,
            self.load_velocity,
            self.end_effector_position,
            self.end_effector_velocity,
        ) = state
        self._update_outputs()
        return True
