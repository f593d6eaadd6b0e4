/*
 * CompliantTrackPlant in C: the twin of fmus/compliant_track_plant.py, bit for bit (the same
 * operations in the same order; every sum of the Python's list arithmetic, _matmul, _matvec,
 * _dot and the sum() of _balance and _norm, adds left to right from 0.0 as sum() does from the
 * int 0; the C library's sqrt, log2, ceil and pow that Python's math and float calls; compiled
 * without fused multiply-add or fast-math).
 *
 * The robot track with a compliant belt and arm: three bodies on the track axis (the motor side
 * on the motor angle theta [rad], the platform at x_p [m], the arm's moving mass at x_e [m]);
 * the belt stretch d_b = lead * theta - x_p, the arm deflection d_a = x_p - x_e [m]:
 *
 *     F_b = k_b * d_b + c_b * d_b'                                       belt tension [N]
 *     F_a = k_a * d_a + c_a * d_a'                                       arm spring force [N]
 *     J * theta'' = M - a2 * theta' - s * m_f - lead * F_b               s = sign(theta')
 *     m_p * x_p'' = F_b - F_a
 *     m_a * x_e'' = F_a
 *
 * Stiction: when theta' = 0 the motor stays stuck while |P| <= max(static_friction,
 * coulomb_friction), P = M - lead * F_b; it breaks away in the direction of P at the first instant
 * |P| exceeds that bound. Stuck, theta' = 0 and the motor's equation drops out. No friction
 * asymmetry and no ripple: the Python model has neither.
 *
 * Integration, exact for a torque held over the step: in one mode the state
 * z = (theta, theta', d_b, d_b', d_a, d_a') obeys z' = A z + b u (u = M - s m_f; stuck, the rows of
 * theta and theta' are zero), solved over a cell of length delta by
 * [[Phi, Gamma], [0, 1]] = expm([[A, b], [0, 0]] * delta): matrix_exponential (balancing by powers
 * of two, scaling and squaring to a norm <= 1/2, Taylor series to 2^-60), cached per step size
 * (_propagators: functools.lru_cache(maxsize=32) keyed by (track, h), here an LRU of 32 entries in
 * the instance's struct). The step has n = ceil(h * nu) cells, nu the balanced infinity-norm of A.
 * A cell whose end shows a crossing, or whose event function shows an interior extremum, is
 * searched on the power series z(t) = sum_k c_k t^k (20 terms) by bisection (80 halvings): the
 * stop theta' = 0 while sliding, the breakaway (the stiction rule on the series' state) while
 * stuck. More than 10000 events in one step is a failure.
 *
 * Units: SI (N.m, kg.m^2, kg, N/m, N.s/m, rad, m, s).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "model.h"
#include "slave_support.h"
#include "compliant_track_plant_variables.h" /* generated: CompliantTrackPlantVariables, ..._VARIABLES */

#define N 6                  /* the state z = (theta, theta', d_b, d_b', d_a, d_a') */
#define DIM 7                /* the largest matrix matrix_exponential takes: [[A, b], [0, 0]] */
#define TAYLOR_TERMS 20      /* _TAYLOR_TERMS: series terms in a cell, nu * t <= 1 */
#define BISECTIONS 80        /* _BISECTIONS: halvings of a cell in the event search */
#define MAX_EVENTS 10000     /* _MAX_EVENTS: mode changes allowed in one step */
#define MAX_CELLS 1000000     /* MAX_CELLS: beyond, the parameters are out of any physical range */
#define PROPAGATOR_CACHE 32  /* functools.lru_cache(maxsize=32) of _propagators */

/* Mirrors CompliantTrack: the parameters, SI. */
typedef struct {
    double motor_inertia;    /* kg.m^2 */
    double platform_mass;    /* kg */
    double arm_mass;         /* kg */
    double belt_stiffness;   /* N/m */
    double belt_damping;     /* N.s/m */
    double arm_stiffness;    /* N/m */
    double arm_damping;      /* N.s/m */
    double damping;          /* N.m.s/rad, a2 on the motor shaft */
    double coulomb_friction; /* N.m */
    double static_friction;  /* N.m */
    double lead;             /* m/rad */
} CompliantTrack;

/* Mirrors _System: the linear pieces of the compliant track on z. */
typedef struct {
    double motor_row[N];         /* theta'' sliding, less the torque terms [1/s^2, 1/s, rad/(m s^2), ...] */
    double motor_gain;           /* 1/J [1/(kg.m^2)] */
    double slip[N][N];           /* A sliding */
    double slip_input[N];        /* b sliding */
    double stick[N][N];          /* A stuck */
    double coulomb;              /* N.m */
    double breakaway;            /* max(static_friction, coulomb_friction) [N.m] */
    int frictionless;            /* breakaway == 0.0 */
    double lead;                 /* m/rad */
    double force_per_root_energy; /* sqrt(2) * (sqrt(k_b) + c_b / sqrt(m_p)) [N/sqrt(J)] */
    double masses[2];            /* (m_p, m_a) [kg] */
    double stiffnesses[2];       /* (k_b, k_a) [N/m] */
    double rate_bound;           /* nu [1/s] */
} System;

/* One entry of the _propagators cache: its key (track, h), its value, and its last use. */
typedef struct {
    CompliantTrack track;
    double h;            /* s */
    double cells;        /* the Python int ceil(h * nu), >= 1 (an integer-valued double) */
    double delta;        /* h / cells [s] */
    double phi_slip[N][N];
    double gamma_slip[N];
    double phi_stick[N][N];
    int64_t used;        /* the cache's clock at its last use: the least recent one is replaced */
} Propagators;

typedef struct {
    CompliantTrackPlantVariables v; /* internal_state = (): every piece of state is a variable */
    /* The module-level caches the results come from (pure functions of their keys): */
    int has_system;                 /* _system's, for the last track (one entry: a pure function) */
    CompliantTrack system_track;
    System system;
    int n_propagators;              /* _propagators' lru_cache(maxsize=32) */
    int64_t clock;
    Propagators propagators[PROPAGATOR_CACHE];
} CompliantTrackPlant;

/* A Python exception raised in the physics: its type and its str(). */
typedef struct {
    const char *type; /* NULL: none */
    char text[512];
} Raised;

/* Python's raise: the exception's type and message, for RobotrackSlave.do_step's words. */
static void raise_error(Raised *raised, const char *type, const char *text) {
    raised->type = type;
    snprintf(raised->text, sizeof raised->text, "%s", text);
}

/* Mirrors math.ceil of a float (an int: PyLong_FromDouble): OverflowError for +-inf, ValueError for
   nan, with CPython's messages. The int is returned as an integer-valued double. */
static int python_ceil(double x, double *out, Raised *raised) {
    double c = ceil(x);
    if (isinf(c)) {
        raise_error(raised, "OverflowError", "cannot convert float infinity to integer");
        return 0;
    }
    if (isnan(c)) {
        raise_error(raised, "ValueError", "cannot convert float NaN to integer");
        return 0;
    }
    *out = c;
    return 1;
}

/* --- small dense linear algebra -------------------------------------------------------------- */

/* Mirrors _matmul for square n x n matrices: each entry sum(x * y ...) from 0, left to right. */
static void matmul(int n, double a[][DIM], double b[][DIM], double out[][DIM]) {
    double product[DIM][DIM];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += a[i][k] * b[k][j];
            product[i][j] = s;
        }
    }
    for (int i = 0; i < n; i++) memcpy(out[i], product[i], (size_t)n * sizeof(double));
}

/* Mirrors _matvec for the 6 x 6 matrices of the model. */
static void matvec(const double (*a)[N], const double *v, double *out) {
    double result[N];
    for (int i = 0; i < N; i++) {
        double s = 0.0;
        for (int k = 0; k < N; k++) s += a[i][k] * v[k];
        result[i] = s;
    }
    memcpy(out, result, sizeof result);
}

/* Mirrors _dot. */
static double dot(const double u[N], const double v[N]) {
    double s = 0.0;
    for (int k = 0; k < N; k++) s += u[k] * v[k];
    return s;
}

/* Mirrors _balance: Parlett-Reinsch balancing by powers of two, in place on b (D^-1 A D), d the
   diagonal of D. */
static void balance(int n, double b[][DIM], double d[DIM]) {
    for (int i = 0; i < n; i++) d[i] = 1.0;
    for (int iteration = 0; iteration < 100; iteration++) {
        int done = 1;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0;
            for (int j = 0; j < n; j++) {
                if (j != i) c += fabs(b[j][i]);
            }
            for (int j = 0; j < n; j++) {
                if (j != i) r += fabs(b[i][j]);
            }
            if (c == 0.0 || r == 0.0 || !isfinite(c + r)) continue; /* an overflowed entry */
            double f = 1.0, total = c + r;
            while (c < r / 2.0) f = f * 2.0, c = c * 4.0;
            while (c > r * 2.0) f = f / 2.0, c = c / 4.0;
            if ((c + r) / f < 0.95 * total) {
                done = 0;
                d[i] *= f;
                for (int j = 0; j < n; j++) {
                    b[i][j] /= f;
                    b[j][i] *= f;
                }
            }
        }
        if (done) break;
    }
}

/* Mirrors _norm: the largest row sum of |a_ij| (max() keeps the first of equal values). */
static double norm(int n, double a[][DIM]) {
    double largest = 0.0;
    for (int i = 0; i < n; i++) {
        double s = 0.0;
        for (int j = 0; j < n; j++) s += fabs(a[i][j]);
        if (i == 0 || s > largest) largest = s;
    }
    return largest;
}

/* Mirrors matrix_exponential: balancing, scaling by 2^-s to an infinity-norm <= 1/2, Taylor
   series until a term's norm is <= 2^-60, s squarings, the balancing undone. */
static int matrix_exponential(int n, double a[][DIM], double out[][DIM], Raised *raised) {
    double d[DIM], b[DIM][DIM];
    for (int i = 0; i < n; i++) memcpy(b[i], a[i], (size_t)n * sizeof(double));
    balance(n, b, d);
    double b_norm = norm(n, b);
    double squarings = 0.0; /* a Python int */
    if (b_norm > 0.5) {
        double ceiling;
        if (!python_ceil(log2(b_norm / 0.5), &ceiling, raised)) return 0;
        squarings = ceiling > 0.0 ? ceiling : 0.0; /* max(0, ...) */
    }
    double scale = pow(2.0, -squarings);
    double x[DIM][DIM], result[DIM][DIM], term[DIM][DIM];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            x[i][j] = b[i][j] * scale;
            result[i][j] = term[i][j] = i == j ? 1.0 : 0.0;
        }
    }
    for (int k = 1; k < 40; k++) {
        matmul(n, term, x, term);
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) {
                term[i][j] = term[i][j] / (double)k;
                result[i][j] = result[i][j] + term[i][j];
            }
        }
        if (norm(n, term) <= 0x1p-60) break;
    }
    for (double s = 0.0; s < squarings; s += 1.0) matmul(n, result, result, result);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            if (d[j] == 0.0) { /* d is a product of powers of two: only an underflow makes it 0 */
                raise_error(raised, "ZeroDivisionError", "float division by zero");
                return 0;
            }
            out[i][j] = result[i][j] * d[i] / d[j];
        }
    }
    return 1;
}

/* --- the model ------------------------------------------------------------------------------ */

/* Mirrors _System.__init__. */
static void system_init(System *s, const CompliantTrack *track) {
    double j = track->motor_inertia, mp = track->platform_mass, ma = track->arm_mass, lead = track->lead;
    double kb = track->belt_stiffness, cb = track->belt_damping, ka = track->arm_stiffness;
    double ca = track->arm_damping, a2 = track->damping;
    /* theta'' = (u - a2 theta' - lead F_b) / J; d_b'' = lead theta'' - x_p''; d_a'' = x_p'' - x_e'' */
    const double motor[N] = {0.0, -a2 / j, -lead * kb / j, -lead * cb / j, 0.0, 0.0};
    const double platform[N] = {0.0, 0.0, kb / mp, cb / mp, -ka / mp, -ca / mp}; /* (F_b - F_a) / m_p */
    const double arm[N] = {0.0, 0.0, 0.0, 0.0, ka / ma, ca / ma};                /* F_a / m_a */
    double belt[N], deflection[N], stuck_belt[N];
    for (int i = 0; i < N; i++) {
        belt[i] = lead * motor[i] - platform[i];
        deflection[i] = platform[i] - arm[i];
        stuck_belt[i] = -platform[i]; /* theta'' = 0: d_b'' = -x_p'' */
    }
    const double rate[N][N] = {{0.0, 1.0, 0.0, 0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 1.0, 0.0, 0.0},
                               {0.0, 0.0, 0.0, 0.0, 0.0, 1.0}}; /* theta', d_b', d_a' */
    memcpy(s->motor_row, motor, sizeof motor);
    s->motor_gain = 1.0 / j;
    memcpy(s->slip[0], rate[0], sizeof rate[0]);
    memcpy(s->slip[1], motor, sizeof motor);
    memcpy(s->slip[2], rate[1], sizeof rate[1]);
    memcpy(s->slip[3], belt, sizeof belt);
    memcpy(s->slip[4], rate[2], sizeof rate[2]);
    memcpy(s->slip[5], deflection, sizeof deflection);
    const double input[N] = {0.0, 1.0 / j, 0.0, lead / j, 0.0, 0.0};
    memcpy(s->slip_input, input, sizeof input);
    memset(s->stick[0], 0, sizeof s->stick[0]);
    memset(s->stick[1], 0, sizeof s->stick[1]);
    memcpy(s->stick[2], rate[1], sizeof rate[1]);
    memcpy(s->stick[3], stuck_belt, sizeof stuck_belt);
    memcpy(s->stick[4], s->slip[4], sizeof s->slip[4]);
    memcpy(s->stick[5], deflection, sizeof deflection);
    s->coulomb = track->coulomb_friction;
    s->breakaway = track->coulomb_friction > track->static_friction ? track->coulomb_friction
                                                                    : track->static_friction;
    s->frictionless = s->breakaway == 0.0;
    s->lead = lead;
    /* Stuck, |F_b| <= sqrt(2 E) * (sqrt(k_b) + c_b / sqrt(m_p)), E the platform-arm energy. */
    s->force_per_root_energy = sqrt(2.0) * (sqrt(kb) + cb / sqrt(mp));
    s->masses[0] = mp, s->masses[1] = ma;
    s->stiffnesses[0] = kb, s->stiffnesses[1] = ka;
    double balanced[DIM][DIM], d[DIM];
    for (int i = 0; i < N; i++) memcpy(balanced[i], s->slip[i], sizeof s->slip[i]);
    balance(N, balanced, d);
    double slip_norm = norm(N, balanced);
    for (int i = 0; i < N; i++) memcpy(balanced[i], s->stick[i], sizeof s->stick[i]);
    balance(N, balanced, d);
    double stick_norm = norm(N, balanced);
    s->rate_bound = stick_norm > slip_norm ? stick_norm : slip_norm;
}

/* Mirrors _System.motor_acceleration: theta'' sliding under the torque net_torque [N.m]. */
static double motor_acceleration(const System *s, const double z[N], double net_torque) {
    return dot(s->motor_row, z) + s->motor_gain * net_torque;
}

/* Mirrors _System.mode: +1 or -1 sliding in that direction, 0.0 stuck. */
static double system_mode(const System *s, const double z[N], double torque) {
    if (s->frictionless || z[1] > 0.0) return 1.0;
    if (z[1] < 0.0) return -1.0;
    if (motor_acceleration(s, z, torque - s->breakaway) > 0.0) return 1.0;
    if (motor_acceleration(s, z, torque + s->breakaway) < 0.0) return -1.0;
    return 0.0;
}

/* Mirrors _System.derivative: z' in the mode. */
static void derivative(const System *s, const double z[N], double mode, double torque, double out[N]) {
    if (mode == 0.0) {
        matvec(s->stick, z, out);
        return;
    }
    matvec(s->slip, z, out);
    double net = torque - mode * s->coulomb;
    out[1] = motor_acceleration(s, z, net);
    out[3] += s->slip_input[3] * net;
}

/* Mirrors _System.stays_stuck: no breakaway possible before the platform-arm energy grows. */
static int stays_stuck(const System *s, const double z[N], double torque) {
    double mp = s->masses[0], ma = s->masses[1], kb = s->stiffnesses[0], ka = s->stiffnesses[1];
    double vp = -z[3]; /* theta' = 0: d_b' = -x_p' */
    double ve = vp - z[5];
    double energy = 0.5 * (mp * vp * vp + ma * ve * ve + kb * z[2] * z[2] + ka * z[4] * z[4]);
    double force = s->force_per_root_energy * sqrt(energy) * (1.0 + 1e-9) + 1e-300;
    return fabs(torque) + s->lead * force < s->breakaway * (1.0 - 1e-9);
}

/* Mirrors CompliantTrack.__eq__ (the dataclass's: field by field, ==), as the caches compare keys. */
static int same_track(const CompliantTrack *a, const CompliantTrack *b) {
    return a->motor_inertia == b->motor_inertia && a->platform_mass == b->platform_mass &&
           a->arm_mass == b->arm_mass && a->belt_stiffness == b->belt_stiffness &&
           a->belt_damping == b->belt_damping && a->arm_stiffness == b->arm_stiffness &&
           a->arm_damping == b->arm_damping && a->damping == b->damping &&
           a->coulomb_friction == b->coulomb_friction && a->static_friction == b->static_friction &&
           a->lead == b->lead;
}

/* Mirrors _system (functools.lru_cache keyed by the track, compared with == as the dataclass
   does): a pure function of the track, so one entry gives the values of the Python's sixteen. */
static const System *cached_system(CompliantTrackPlant *m, const CompliantTrack *track) {
    if (!m->has_system || !same_track(&m->system_track, track)) {
        system_init(&m->system, track);
        m->system_track = *track;
        m->has_system = 1;
    }
    return &m->system;
}

/* Mirrors _propagators: (cells, delta, Phi_slip, Gamma_slip, Phi_stick) for steps of h, exact
   over one cell, into entry (nothing stored on an exception). */
static int propagators(const System *system, double h, Propagators *entry, Raised *raised) {
    double cells;
    if (!python_ceil(h * system->rate_bound, &cells, raised)) return 0;
    cells = cells > 1.0 ? cells : 1.0; /* max(1, ...) */
    if (cells > MAX_CELLS) {
        char rate[64], step[64], text[512];
        snprintf(text, sizeof text,
                 "the model's fastest mode (%s 1/s) needs more than %d cells in a step of %s s: its parameters "
                 "are out of any physical range",
                 repr_float(system->rate_bound, rate, sizeof rate), MAX_CELLS, repr_float(h, step, sizeof step));
        raise_error(raised, "ValueError", text);
        return 0;
    }
    double delta = h / cells;
    double augmented[DIM][DIM], slip[DIM][DIM], stick[DIM][DIM], stick_in[DIM][DIM];
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) augmented[i][j] = system->slip[i][j] * delta;
        augmented[i][N] = system->slip_input[i] * delta;
    }
    for (int j = 0; j < DIM; j++) augmented[N][j] = 0.0 * delta;
    if (!matrix_exponential(DIM, augmented, slip, raised)) return 0;
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) stick_in[i][j] = system->stick[i][j] * delta;
    }
    if (!matrix_exponential(N, stick_in, stick, raised)) return 0;
    entry->cells = cells;
    entry->delta = delta;
    for (int i = 0; i < N; i++) {
        memcpy(entry->phi_slip[i], slip[i], sizeof entry->phi_slip[i]);
        entry->gamma_slip[i] = slip[i][N];
        memcpy(entry->phi_stick[i], stick[i], sizeof entry->phi_stick[i]);
    }
    return 1;
}

/* Mirrors the lru_cache(maxsize=32) of _propagators: keyed by (track, h) with ==; a hit is used
   again, a miss computed and stored in place of the least recently used entry once full. */
static const Propagators *cached_propagators(CompliantTrackPlant *m, const System *system,
                                             const CompliantTrack *track, double h, Raised *raised) {
    for (int i = 0; i < m->n_propagators; i++) {
        Propagators *entry = &m->propagators[i];
        if (entry->h == h && same_track(&entry->track, track)) {
            entry->used = ++m->clock;
            return entry;
        }
    }
    Propagators computed;
    if (!propagators(system, h, &computed, raised)) return NULL;
    computed.track = *track;
    computed.h = h;
    computed.used = ++m->clock;
    int place = m->n_propagators;
    if (place < PROPAGATOR_CACHE) {
        m->n_propagators++;
    } else {
        place = 0;
        for (int i = 1; i < PROPAGATOR_CACHE; i++) {
            if (m->propagators[i].used < m->propagators[place].used) place = i;
        }
    }
    m->propagators[place] = computed;
    return &m->propagators[place];
}

/* Mirrors _Series: the exact solution in one mode as its power series, z(t) = sum_k c_k t^k. */
typedef struct {
    double c[TAYLOR_TERMS + 1][N];
} Series;

/* Mirrors _Series.__init__. */
static void series_init(Series *series, const System *s, const double z[N], double mode, double torque) {
    const double(*matrix)[N] = mode == 0.0 ? s->stick : s->slip;
    memcpy(series->c[0], z, sizeof series->c[0]);
    derivative(s, z, mode, torque, series->c[1]);
    for (int k = 2; k <= TAYLOR_TERMS; k++) {
        double product[N];
        matvec(matrix, series->c[k - 1], product);
        for (int i = 0; i < N; i++) series->c[k][i] = product[i] / (double)k;
    }
}

/* Mirrors _Series.state: z(t) by Horner's scheme. */
static void series_state(const Series *series, double t, double out[N]) {
    double result[N];
    memcpy(result, series->c[TAYLOR_TERMS], sizeof result);
    for (int k = TAYLOR_TERMS - 1; k >= 0; k--) {
        for (int i = 0; i < N; i++) result[i] = series->c[k][i] + t * result[i];
    }
    memcpy(out, result, sizeof result);
}

/* Mirrors _polynomial: sum_k p_k t^k by Horner's scheme. */
static double polynomial(const double *p, int terms, double t) {
    double result = 0.0;
    for (int k = terms - 1; k >= 0; k--) result = result * t + p[k];
    return result;
}

/* The predicates that the Python passes to _bisect and _first_event as lambdas. */
typedef enum {
    EXTREMUM,  /* (_polynomial(slope, t) > 0.0) == (s1 > 0.0): past the slope's sign change */
    BREAKAWAY, /* system.mode(series.state(t), torque) != 0.0 */
    STOP,      /* _polynomial(speed, t) <= 0.0 */
} CrossingKind;

typedef struct {
    CrossingKind kind;
    const double *polynomial; /* EXTREMUM: the slope; STOP: the speed */
    int terms;
    int rising;               /* EXTREMUM: s1 > 0.0 */
    const System *system;     /* BREAKAWAY */
    const Series *series;
    double torque;
} Crossing;

/* Mirrors the lambdas of _first_event and _event_in_series: whether the event has happened by t. */
static int crossed(const Crossing *crossing, double t) {
    switch (crossing->kind) {
    case EXTREMUM: return (polynomial(crossing->polynomial, crossing->terms, t) > 0.0) == crossing->rising;
    case BREAKAWAY: {
        double z[N];
        series_state(crossing->series, t, z);
        return system_mode(crossing->system, z, crossing->torque) != 0.0;
    }
    default: return polynomial(crossing->polynomial, crossing->terms, t) <= 0.0;
    }
}

/* Mirrors _bisect: the first instant in (lo, hi] where crossing holds. */
static double bisect(const Crossing *crossing, double lo, double hi) {
    for (int i = 0; i < BISECTIONS; i++) {
        double mid = 0.5 * (lo + hi);
        if (!(lo < mid && mid < hi)) break;
        if (crossed(crossing, mid)) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    return hi;
}

/* Mirrors _first_event: the first instant in (0, length] where crossing holds (1, in *t_event),
   value the event polynomial (TAYLOR_TERMS + 1 coefficients); 0 for None. */
static int first_event(const double value[TAYLOR_TERMS + 1], const Crossing *crossing, double length,
                       double *t_event) {
    double slope[TAYLOR_TERMS];
    for (int k = 1; k <= TAYLOR_TERMS; k++) slope[k - 1] = (double)k * value[k];
    double candidates[2];
    int n = 0;
    double s0 = polynomial(slope, TAYLOR_TERMS, 0.0), s1 = polynomial(slope, TAYLOR_TERMS, length);
    if (s0 * s1 < 0.0) {
        const Crossing extremum = {
            .kind = EXTREMUM, .polynomial = slope, .terms = TAYLOR_TERMS, .rising = s1 > 0.0};
        candidates[n++] = bisect(&extremum, 0.0, length);
    }
    candidates[n++] = length;
    double lo = 0.0;
    for (int i = 0; i < n; i++) {
        if (crossed(crossing, candidates[i])) {
            *t_event = bisect(crossing, lo, candidates[i]);
            return 1;
        }
        lo = candidates[i];
    }
    return 0;
}

/* Mirrors _event_in_series. */
static int event_in_series(const System *s, const Series *series, double mode, double torque, double length,
                           double *t_event) {
    double value[TAYLOR_TERMS + 1];
    if (mode == 0.0) {
        /* The breakaway is decided by the stiction rule itself on the series' state. */
        for (int k = 0; k <= TAYLOR_TERMS; k++) value[k] = dot(s->motor_row, series->c[k]);
        const Crossing breakaway = {.kind = BREAKAWAY, .system = s, .series = series, .torque = torque};
        return first_event(value, &breakaway, length, t_event);
    }
    for (int k = 0; k <= TAYLOR_TERMS; k++) value[k] = mode * series->c[k][1];
    const Crossing stop = {.kind = STOP, .polynomial = value, .terms = TAYLOR_TERMS + 1};
    return first_event(value, &stop, length, t_event);
}

/* Mirrors _suspect: whether the cell from z to z_end may hold an event. */
static int suspect(const System *s, const double z[N], const double z_end[N], double mode, double torque) {
    if (mode == 0.0) {
        if (system_mode(s, z_end, torque) != 0.0) return 1;
        double rate[N], rate_end[N];
        matvec(s->stick, z, rate);
        matvec(s->stick, z_end, rate_end);
        return dot(s->motor_row, rate) * dot(s->motor_row, rate_end) < 0.0;
    }
    if (mode * z_end[1] <= 0.0) return 1;
    double net = torque - mode * s->coulomb;
    return mode * motor_acceleration(s, z, net) < 0.0 && 0.0 < mode * motor_acceleration(s, z_end, net);
}

/* Mirrors step_compliant_track: state = (theta, omega, load_position, load_velocity,
   end_effector_position, end_effector_velocity) [rad, rad/s, m, m/s, m, m/s] advanced exactly over
   h [s] with torque [N.m] held. 0 on an exception (raised says which; state untouched). */
static int step_compliant_track(CompliantTrackPlant *m, double state[N], double torque, double h,
                                const CompliantTrack *track, Raised *raised) {
    double theta = state[0], omega = state[1], xp = state[2], vp = state[3], xe = state[4], ve = state[5];
    double lead = track->lead;
    if (!(h > 0.0)) return 1;
    const System *system = cached_system(m, track);
    const Propagators *p = cached_propagators(m, system, track, h, raised);
    if (!p) return 0;
    double z[N] = {theta, omega, lead * theta - xp, lead * omega - vp, xp - xe, vp - ve};
    double mode = system_mode(system, z, torque);
    int quiet = mode == 0.0 && stays_stuck(system, z, torque);
    int64_t cell = 0; /* < cells, a Python int: exact as a double below 2^53 */
    double offset = 0.0;
    int events = 0;
    while ((double)cell < p->cells) {
        double z_end[N];
        int has_end = 0; /* z_end is not None */
        if (offset == 0.0) {
            if (mode == 0.0) {
                matvec(p->phi_stick, z, z_end);
                z_end[0] = z[0], z_end[1] = 0.0;
            } else {
                double net = torque - mode * system->coulomb;
                double moved[N];
                matvec(p->phi_slip, z, moved);
                for (int i = 0; i < N; i++) z_end[i] = moved[i] + p->gamma_slip[i] * net;
            }
            has_end = 1;
            if (quiet || system->frictionless || !suspect(system, z, z_end, mode, torque)) {
                memcpy(z, z_end, sizeof z);
                cell++;
                continue;
            }
        }
        double length = p->delta - offset;
        Series series;
        series_init(&series, system, z, mode, torque);
        double t_event;
        if (!event_in_series(system, &series, mode, torque, length, &t_event)) {
            if (has_end) {
                memcpy(z, z_end, sizeof z);
            } else {
                series_state(&series, length, z);
            }
            if (mode == 0.0) z[0] = series.c[0][0], z[1] = 0.0;
            cell++, offset = 0.0;
            continue;
        }
        series_state(&series, t_event, z);
        if (mode == 0.0) z[0] = series.c[0][0];
        z[1] = 0.0; /* stopped, or still stuck: the stiction rule decides what comes next */
        mode = system_mode(system, z, torque);
        quiet = mode == 0.0 && stays_stuck(system, z, torque);
        offset += t_event;
        if (offset >= p->delta) cell++, offset = 0.0;
        events += 1;
        if (events > MAX_EVENTS) {
            char text[160], step[64];
            snprintf(text, sizeof text,
                     "more than %d stick/slip events in one step of %s s: the motor chatters", MAX_EVENTS,
                     repr_float(h, step, sizeof step));
            raise_error(raised, "RuntimeError", text);
            return 0;
        }
    }
    double stretch = z[2], stretch_rate = z[3], deflection = z[4], deflection_rate = z[5];
    theta = z[0], omega = z[1];
    xp = lead * theta - stretch, vp = lead * omega - stretch_rate;
    state[0] = theta, state[1] = omega, state[2] = xp, state[3] = vp;
    state[4] = xp - deflection, state[5] = vp - deflection_rate;
    return 1;
}

/* --- the slave --------------------------------------------------------------------------------- */

/* Mirrors CompliantTrackPlant.__init__ (the start values: generated; the caches empty). */
static void defaults(void *model) {
    CompliantTrackPlant *m = model;
    compliant_track_plant_defaults(&m->v);
    m->has_system = 0;
    m->n_propagators = 0;
    m->clock = 0;
}

/* pythonfmu's Fmi2Slave.setup_experiment (not overridden): nothing here depends on the start time. */
static void setup_experiment(void *model, double start_time) { (void)model, (void)start_time; }

/* Mirrors CompliantTrackPlant.problems. */
static void problems(const void *model, Problems *out) {
    const CompliantTrackPlantVariables *v = &((const CompliantTrackPlant *)model)->v;
    check_parameter(out, "motor_inertia", v->motor_inertia, 0.0, 0, INFINITY);
    check_parameter(out, "platform_mass", v->platform_mass, 0.0, 0, INFINITY);
    check_parameter(out, "arm_mass", v->arm_mass, 0.0, 0, INFINITY);
    check_parameter(out, "belt_stiffness", v->belt_stiffness, 0.0, 0, INFINITY);
    check_parameter(out, "belt_damping", v->belt_damping, 0.0, 1, INFINITY);
    check_parameter(out, "arm_stiffness", v->arm_stiffness, 0.0, 0, INFINITY);
    check_parameter(out, "arm_damping", v->arm_damping, 0.0, 1, INFINITY);
    check_parameter(out, "damping", v->damping, 0.0, 1, INFINITY);
    check_parameter(out, "coulomb_friction", v->coulomb_friction, 0.0, 1, INFINITY);
    check_parameter(out, "static_friction", v->static_friction, 0.0, 1, INFINITY);
    check_parameter(out, "lead", v->lead, 0.0, 0, INFINITY);
    check_parameter(out, "theta_start", v->theta_start, -INFINITY, 1, INFINITY);
    check_parameter(out, "omega_start", v->omega_start, -INFINITY, 1, INFINITY);
}

/* Mirrors CompliantTrackPlant._update_outputs. */
static void update_outputs(CompliantTrackPlantVariables *v) {
    v->position = v->lead * v->theta;
    v->velocity = v->lead * v->omega;
    v->belt_stretch = v->position - v->load_position;
}

/* Mirrors CompliantTrackPlant.start: all three bodies at the motor's position and speed. */
static ModelStatus start(void *model, Context *context) {
    (void)context;
    CompliantTrackPlantVariables *v = &((CompliantTrackPlant *)model)->v;
    v->theta = v->theta_start;
    v->omega = v->omega_start;
    v->load_position = v->end_effector_position = v->lead * v->theta;
    v->load_velocity = v->end_effector_velocity = v->lead * v->omega;
    update_outputs(v);
    return MODEL_OK;
}

/* Mirrors CompliantTrackPlant._track. */
static CompliantTrack track_of(const CompliantTrackPlantVariables *v) {
    CompliantTrack track = {v->motor_inertia, v->platform_mass, v->arm_mass, v->belt_stiffness,
                            v->belt_damping, v->arm_stiffness, v->arm_damping, v->damping,
                            v->coulomb_friction, v->static_friction, v->lead};
    return track;
}

/* Mirrors CompliantTrackPlant.step (and RobotrackSlave.do_step's words for an exception). */
static ModelStatus step(void *model, Context *context, double current_time, double step_size) {
    CompliantTrackPlant *m = model;
    CompliantTrackPlantVariables *v = &m->v;
    char t[64];
    if (!isfinite(v->torque)) {
        char torque[64];
        model_fail(context, "input torque = %s at t = %s s is not a finite number",
                   repr_float(v->torque, torque, sizeof torque), repr_float(current_time, t, sizeof t));
        return MODEL_FAILED;
    }
    double state[N] = {v->theta, v->omega, v->load_position, v->load_velocity, v->end_effector_position,
                       v->end_effector_velocity};
    CompliantTrack track = track_of(v);
    Raised raised = {.type = NULL};
    if (!step_compliant_track(m, state, v->torque, step_size, &track, &raised)) {
        repr_float(current_time, t, sizeof t);
        if (strcmp(raised.type, "RuntimeError") == 0) {
            model_fail(context, "at t = %s s: %s; a smaller communication step resolves the events", t,
                       raised.text);
        } else {
            model_fail(context, "at t = %s s: %s: %s", t, raised.type, raised.text);
        }
        return MODEL_FAILED;
    }
    int finite = 1;
    for (int i = 0; i < N; i++) finite = finite && isfinite(state[i]);
    if (!finite) {
        char values[N][64];
        for (int i = 0; i < N; i++) repr_float(state[i], values[i], sizeof values[i]);
        model_fail(context,
                   "at t = %s s: the state is no longer finite (%s, %s, %s, %s, %s, %s): the parameters "
                   "overflow the model's matrices",
                   repr_float(current_time, t, sizeof t), values[0], values[1], values[2], values[3], values[4],
                   values[5]);
        return MODEL_FAILED;
    }
    v->theta = state[0], v->omega = state[1], v->load_position = state[2], v->load_velocity = state[3];
    v->end_effector_position = state[4], v->end_effector_velocity = state[5];
    update_outputs(v);
    return MODEL_OK;
}

const Model MODEL = {
    .identifier = "CompliantTrackPlant",
    .size = sizeof(CompliantTrackPlant),
    .variables = COMPLIANT_TRACK_PLANT_VARIABLES,
    .n_variables = sizeof COMPLIANT_TRACK_PLANT_VARIABLES / sizeof COMPLIANT_TRACK_PLANT_VARIABLES[0],
    .defaults = defaults,
    .setup_experiment = setup_experiment,
    .problems = problems,
    .start = start,
    .step = step,
};
