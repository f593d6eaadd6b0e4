/*
 * TrajectoryGenerator in C: the twin of fmus/trajectory_generator.py, bit for bit (the same
 * operations in the same order; IEEE doubles; the C library's sqrt, exp, pow, floor and ceil that
 * Python's math and ** call; compiled without fused multiply-add or fast-math).
 *
 * S-curve (SPEC section 4). A symmetric 7-segment rest-to-rest profile over |distance| [m],
 * limited by max_velocity v [m/s], max_acceleration a [m/s^2] and max_jerk j [m/s^3]: jerk +j
 * for Tj, 0 for Ta, -j for Tj, a cruise of Tv, then the mirror image. With x = Tj + Ta the peak
 * velocity is j*Tj*x. The durations follow from the first limit reached:
 *
 *     v reached:             Tj = min(a/j, sqrt(v/j)), Ta = v/(j*Tj) - Tj, Tv = (d - v*(2*Tj + Ta))/v
 *     a reached but not v:   Tj = a/j, x = (-Tj + sqrt(Tj^2 + 4*d/a))/2, Ta = x - Tj, Tv = 0
 *     neither:               Tj = (d/(2*j))**(1/3), Ta = Tv = 0
 *
 * Within a segment p = p0 + v0*t + a0*t^2/2 + jerk*t^3/6; the second half by symmetry,
 * p(t) = d - p(T_total - t), so that the profile ends exactly on the target.
 *
 * Sampling at t_k = start + k*sample_time (k a 64-bit counter), the time into the move taken as
 * (start_time - move_start) + k*sample_time. Shaping ("shaper"):
 *
 *     "smoother"  y_k = a*y_{k-1} + (1 - a)*u_k,  a = exp(-T/tau), on the deviation from the
 *                 target, the velocity and the acceleration (tau = smoother_time_constant, 0: off)
 *     "zv"        impulses (1, K)/(1 + K) at (0, h)
 *     "zvd"       impulses (1, 2K, K^2)/(1 + K)^2 at (0, h, 2h)
 *                 K = exp(-zeta*pi/sqrt(1 - zeta^2)), h = pi/(wn*sqrt(1 - zeta^2))
 *     "none"      the raw sampled S-curve
 *
 * An impulse at (n + f)*T is split, (1 - f) at sample n, f at n + 1 (sampled_taps); the shaped
 * sample k is sum_i w_i * x_{k - n_i}, evaluated from the closed form (x at rest for k - n_i < 0).
 *
 * Cycles (move_count >= 1): the moves go to move_target[i] with their limits (0: the generator's),
 * rest move_dwell[i] after each, cycle_count times. A move is complete by completion_rule:
 * "command" (its S-curve ended and the command within completion_tolerance of its target) or
 * "in_position" (that, and measured_position within in_position_window of the target at
 * 1 + ceil(in_position_time/T) consecutive sample instants). The check at t_k shows from t_{k+1};
 * the next move begins ceil(move_dwell/T) samples later.
 *
 * Any communication step (SPEC section 6): a doStep to t + h takes, in time order, the check of
 * each sample instant in [t, t + h) and the samples in (t, t + h]; two instants within
 * instant_tolerance are one.
 *
 * The Python slave keeps lists; here they are fixed-size arrays with their counts:
 *   _filtered, _durations: 3;
 *   _taps: at most MAX_TAPS = 5 (ZVD: the impulse at 0 on sample 0, the two others split over two
 *     samples each; ZV: 3);
 *   _moves: the moves still within reach: each begins at least one sample after the one before,
 *     and a sample lets go of those that begin before the sample its last tap reaches (D samples
 *     back, D = 0 without taps), so at most D + 1 moves (2 without taps) just after one is added
 *     and before that sample lets the old ones go; and at most move_count * cycle_count. D is not
 *     bounded (a shaper tuned for a slow mode reaches far back), so the slots are MAX_KEPT_MOVES =
 *     256: a run with D <= 255 or with at most 256 moves never needs more; a run that does (more
 *     than 256 moves beginning within D samples: moves of a sample or two) fails with a message,
 *     where the Python slave goes on (the one behaviour of the twin that is not the slave's).
 *
 * The Python exceptions a step or the start can raise after the parameter checks (a limit near
 * the smallest double: j*Tj or wn*sqrt(1 - zeta^2) underflowing to 0; a time in samples that
 * overflows to inf; t**3 overflowing) are mirrored with their type and words (Raised).
 *
 * Units: SI at every port (m, m/s, m/s^2, m/s^3, s, rad/s).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"
#include "slave_support.h"
#include "trajectory_generator_variables.h" /* generated: TrajectoryGeneratorVariables, ..._VARIABLES */

#define PI 3.141592653589793   /* math.pi */
#define TIME_TOLERANCE 1e-9    /* _TIME_TOLERANCE: fraction of the sample time within which two instants are one */
#define MAX_MOVES 16           /* MAX_MOVES: the move_* parameter arrays' length */
#define MAX_TAPS 5             /* the most taps sampled_taps returns (ZVD) */
#define MAX_IMPULSES 3         /* ZVD's */
#define MAX_KEPT_MOVES 256     /* slots for _moves (see the top of the file) */

static const char *const SHAPERS[] = {"smoother", "zv", "zvd", "none"};
static const char *const COMPLETION_RULES[] = {"command", "in_position"};
static const char *const MOVE_LIMITS[] = {"move_max_velocity", "move_max_acceleration", "move_max_jerk",
                                          "move_dwell"};

/* The generated arrays are MAX_MOVES long (C99: a negative array size if not). */
typedef char assert_move_arrays[sizeof ((TrajectoryGeneratorVariables *)0)->move_target ==
                                        MAX_MOVES * sizeof(double) ? 1 : -1];

/* planned_move's list: one move of a cycle. */
typedef struct {
    long long index; /* its number in the sequence, from 0 */
    double first;    /* the first sample at which it is the active move: a Python int, an integer in a
                        double (exact below 2^53; above, rounded, still beyond any sample reached) */
    double origin;   /* [s] the instant its S-curve begins */
    double distance; /* [m] signed, from the previous target */
    double target;   /* [m] absolute */
    double tj, ta, tv; /* [s] scurve_durations */
    double jerk;     /* [m/s^3] */
} Move;

typedef struct {
    TrajectoryGeneratorVariables v;
    /* internal_state, as the Python slave names it */
    long long _sample;              /* index of the last sample taken */
    double _start_time;             /* [s] */
    double _filtered[3];            /* deviation from the target [m], velocity [m/s], acceleration [m/s^2] */
    double _durations[3];           /* Tj, Ta, Tv [s] of the single move */
    int _n_taps;
    double _tap_delay[MAX_TAPS];    /* [samples] Python ints: integers in doubles, exact (up to ~1e308) */
    double _tap_weight[MAX_TAPS];
    long long _checked;             /* the next check is of sample _checked */
    int _n_moves;
    Move _moves[MAX_KEPT_MOVES];    /* the moves within reach of the taps and the checks, in order */
    long long _in_window;           /* consecutive in-position checks */
    int _pending_complete;          /* a completion found by the last check, shown from the next sample */
    int _told_macro_step;           /* the long-step message was logged */
} TrajectoryGenerator;

/* --- Python's arithmetic where it raises --------------------------------------------------------- */

/* A Python exception of the slave's code: its type and its words (type NULL: no Python exception
   but a limit of this twin, said in the message). */
typedef struct {
    const char *type;
    char message[224];
} Raised;

static int raise_error(Raised *raised, const char *type, const char *message) {
    raised->type = type;
    snprintf(raised->message, sizeof raised->message, "%s", message);
    return 1;
}

/* Python's a / b on floats: ZeroDivisionError for b == 0. */
static int py_divide(double a, double b, double *quotient, Raised *raised) {
    if (b == 0.0) return raise_error(raised, "ZeroDivisionError", "float division by zero");
    *quotient = a / b;
    return 0;
}

/* What math.floor and math.ceil raise converting an infinity or a NaN to an int. */
static int py_integral(double x, Raised *raised) {
    if (isinf(x)) return raise_error(raised, "OverflowError", "cannot convert float infinity to integer");
    if (isnan(x)) return raise_error(raised, "ValueError", "cannot convert float NaN to integer");
    return 0;
}

/* math.floor(x): the int as an integer-valued double (exact). */
static int py_floor(double x, double *n, Raised *raised) {
    if (py_integral(x, raised)) return 1;
    *n = floor(x);
    return 0;
}

/* math.ceil(x): the int as an integer-valued double (exact). */
static int py_ceil(double x, double *n, Raised *raised) {
    if (py_integral(x, raised)) return 1;
    *n = ceil(x);
    return 0;
}

/* Python's min(a, b) and max(a, b): the first argument unless the second compares smaller (larger). */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

/* Mirrors CPython's float ** float (float_pow) for the exponents used here (3 and 1/3: finite,
   > 0): the special cases, then the C library's pow, an overflow (errno ERANGE, or an infinite
   result) raised as OverflowError with errno's words. */
static int py_pow(double base, double exponent, double *result, Raised *raised) {
    int odd = fmod(fabs(exponent), 2.0) == 1.0; /* DOUBLE_IS_ODD_INTEGER */
    int negate = 0;
    if (isnan(base)) {
        *result = base;
        return 0;
    }
    if (isinf(base) || base == 0.0) {
        *result = odd ? base : fabs(base);
        return 0;
    }
    if (base < 0.0) { /* an integer exponent here (a fractional one would give a complex) */
        base = -base;
        negate = odd;
    }
    if (base == 1.0) {
        *result = negate ? -1.0 : 1.0;
        return 0;
    }
    errno = 0;
    double x = pow(base, exponent);
    if (errno == 0 && isinf(x)) errno = ERANGE; /* _Py_ADJUST_ERANGE1 */
    else if (errno == ERANGE && x == 0.0) errno = 0;
    if (negate) x = -x;
    if (errno != 0) { /* PyErr_SetFromErrno: the exception's args (errno, strerror(errno)) */
        int error = errno;
        raised->type = error == ERANGE ? "OverflowError" : "ValueError";
        snprintf(raised->message, sizeof raised->message, "(%d, '%s')", error, strerror(error));
        return 1;
    }
    *result = x;
    return 0;
}

/* --- the S-curve ---------------------------------------------------------------------------------- */

/* Mirrors scurve_durations: (Tj, Ta, Tv) [s] for the unsigned travel |distance| [m] under positive
   limits. Raises ZeroDivisionError where j*Tj underflows to 0 (a limit near the smallest double). */
static int scurve_durations(double distance, double max_velocity, double max_acceleration, double max_jerk,
                            double durations[3], Raised *raised) {
    double d = fabs(distance), v = max_velocity, a = max_acceleration, j = max_jerk;
    if (d == 0.0) {
        durations[0] = durations[1] = durations[2] = 0.0;
        return 0;
    }
    double tj = py_min(a / j, sqrt(v / j));
    double quotient;
    if (py_divide(v, j * tj, &quotient, raised)) return 1;
    double ta = py_max(0.0, quotient - tj); /* 0 when a is not reached (clamps a -1e-18 residue) */
    if (v * (2.0 * tj + ta) <= d) {
        durations[0] = tj, durations[1] = ta, durations[2] = (d - v * (2.0 * tj + ta)) / v;
        return 0;
    }
    tj = a / j;
    double x = 0.5 * (-tj + sqrt(tj * tj + 4.0 * d / a));
    if (x >= tj) {
        durations[0] = tj, durations[1] = x - tj, durations[2] = 0.0;
        return 0;
    }
    if (py_pow(d / (2.0 * j), 1.0 / 3.0, &durations[0], raised)) return 1;
    durations[1] = durations[2] = 0.0;
    return 0;
}

/* Mirrors _first_half: position, velocity, acceleration of the acceleration half (and cruise) at
   t >= 0 [s]. */
static int first_half(double t, double tj, double ta, double jerk, double state[3], Raised *raised) {
    double cube;
    /* Segment 1: jerk +j. */
    if (t <= tj) {
        if (py_pow(t, 3.0, &cube, raised)) return 1;
        state[0] = jerk * cube / 6.0, state[1] = 0.5 * jerk * t * t, state[2] = jerk * t;
        return 0;
    }
    double a1 = jerk * tj;
    double v1 = 0.5 * jerk * tj * tj;
    if (py_pow(tj, 3.0, &cube, raised)) return 1;
    double p1 = jerk * cube / 6.0;
    /* Segment 2: constant acceleration. */
    if (t <= tj + ta) {
        double s = t - tj;
        state[0] = p1 + v1 * s + 0.5 * a1 * s * s, state[1] = v1 + a1 * s, state[2] = a1;
        return 0;
    }
    double v2 = v1 + a1 * ta;
    double p2 = p1 + v1 * ta + 0.5 * a1 * ta * ta;
    /* Segment 3: jerk -j. */
    if (t <= 2.0 * tj + ta) {
        double s = t - tj - ta;
        if (py_pow(s, 3.0, &cube, raised)) return 1;
        state[0] = p2 + v2 * s + 0.5 * a1 * s * s - jerk * cube / 6.0;
        state[1] = v2 + a1 * s - 0.5 * jerk * s * s;
        state[2] = a1 - jerk * s;
        return 0;
    }
    /* Cruise. */
    double s = t - 2.0 * tj - ta;
    double vmax = v2 + 0.5 * a1 * tj;
    if (py_pow(tj, 3.0, &cube, raised)) return 1;
    double p3 = p2 + v2 * tj + 0.5 * a1 * tj * tj - jerk * cube / 6.0;
    state[0] = p3 + vmax * s, state[1] = vmax, state[2] = 0.0;
    return 0;
}

/* Mirrors scurve_state: the exact S-curve (position [m] from the start, velocity, acceleration) at
   t [s] from the move's start, for the signed distance [m]; at rest before and after. */
static int scurve_state(double t, double distance, double tj, double ta, double tv, double max_jerk,
                        double state[3], Raised *raised) {
    double sign = distance >= 0.0 ? 1.0 : -1.0;
    double d = fabs(distance);
    double total = 4.0 * tj + 2.0 * ta + tv;
    if (t <= 0.0 || d == 0.0) {
        state[0] = state[1] = state[2] = 0.0;
        return 0;
    }
    if (t >= total) {
        state[0] = distance, state[1] = 0.0, state[2] = 0.0;
        return 0;
    }
    double half = 2.0 * tj + ta + 0.5 * tv;
    double p[3];
    if (t <= half) {
        if (first_half(t, tj, ta, max_jerk, p, raised)) return 1;
    } else {
        if (first_half(total - t, tj, ta, max_jerk, p, raised)) return 1;
        p[0] = d - p[0], p[2] = -p[2];
    }
    state[0] = sign * p[0], state[1] = sign * p[1], state[2] = sign * p[2];
    return 0;
}

/* --- the input shapers ---------------------------------------------------------------------------- */

/* Mirrors shaper_impulses for "zv" (zvd = 0) and "zvd" (zvd = 1): the amplitudes and times [s] of
   the impulses; frequency wn [rad/s] > 0, 0 <= damping < 1. Raises ZeroDivisionError where
   wn*sqrt(1 - zeta^2) underflows to 0. */
static int shaper_impulses(int zvd, double frequency, double damping, double amplitudes[MAX_IMPULSES],
                           double times[MAX_IMPULSES], int *count, Raised *raised) {
    double root = sqrt(1.0 - damping * damping);
    double k = exp(-damping * PI / root);
    double half; /* half the damped period */
    if (py_divide(PI, frequency * root, &half, raised)) return 1;
    if (!zvd) {
        amplitudes[0] = 1.0 / (1.0 + k), amplitudes[1] = k / (1.0 + k);
        times[0] = 0.0, times[1] = half;
        *count = 2;
        return 0;
    }
    double norm = (1.0 + k) * (1.0 + k);
    amplitudes[0] = 1.0 / norm, amplitudes[1] = 2.0 * k / norm, amplitudes[2] = k * k / norm;
    times[0] = 0.0, times[1] = half, times[2] = 2.0 * half;
    *count = 3;
    return 0;
}

/* weights[n] = weights.get(n, 0.0) + amount, in a dict of (key, sum) pairs kept in insertion order. */
static void add_weight(double keys[], double sums[], int *n, double key, double amount) {
    for (int i = 0; i < *n; i++) {
        if (keys[i] == key) {
            sums[i] = sums[i] + amount;
            return;
        }
    }
    keys[*n] = key, sums[*n] = 0.0 + amount;
    *n += 1;
}

/* Mirrors sampled_taps: the impulse train on the sample grid, sorted [delay in samples, weight]
   pairs (the weights that are 0 left out). Raises OverflowError where a time in samples is inf. */
static int sampled_taps(const double amplitudes[], const double times[], int count, double sample_time,
                        double delay[MAX_TAPS], double weight[MAX_TAPS], int *n_taps, Raised *raised) {
    double keys[2 * MAX_IMPULSES], sums[2 * MAX_IMPULSES];
    int n = 0;
    for (int i = 0; i < count; i++) {
        double x = times[i] / sample_time;
        double whole;
        if (py_floor(x + TIME_TOLERANCE, &whole, raised)) return 1;
        double f = x - whole;
        if (f <= TIME_TOLERANCE) {
            add_weight(keys, sums, &n, whole, amplitudes[i]);
        } else { /* f > 0: x < 2^52, so whole + 1 is exact */
            add_weight(keys, sums, &n, whole, (1.0 - f) * amplitudes[i]);
            add_weight(keys, sums, &n, whole + 1.0, f * amplitudes[i]);
        }
    }
    for (int i = 1; i < n; i++) { /* sorted(weights.items()): by delay, each delay once */
        double key = keys[i], sum = sums[i];
        int j = i;
        for (; j > 0 && keys[j - 1] > key; j--) keys[j] = keys[j - 1], sums[j] = sums[j - 1];
        keys[j] = key, sums[j] = sum;
    }
    *n_taps = 0;
    for (int i = 0; i < n; i++) {
        if (sums[i] == 0.0) continue;
        if (*n_taps == MAX_TAPS) return raise_error(raised, NULL, "more taps than MAX_TAPS (a defect)");
        delay[*n_taps] = keys[i], weight[*n_taps] = sums[i];
        *n_taps += 1;
    }
    return 0;
}

/* sample - delay for a tap (Python ints): -1 for any negative result (only its sign is used). */
static long long tap_sample(long long sample, double delay) {
    return delay > (double)sample ? -1 : sample - (long long)delay;
}

/* Mirrors shaped_sample: the shaped single move at sample index `sample`: (deviation from target
   [m], velocity, acceleration). */
static int shaped_sample(long long sample, const double delay[], const double weight[], int n_taps,
                         double start_time, double sample_time, double move_start, double distance,
                         const double durations[3], double max_jerk, double shaped[3], Raised *raised) {
    double deviation = 0.0, velocity = 0.0, acceleration = 0.0;
    for (int i = 0; i < n_taps; i++) {
        long long j = tap_sample(sample, delay[i]);
        double s[3] = {0.0, 0.0, 0.0};
        if (j >= 0) { /* the time into the move from integers: no rounding of a large start time in it */
            double into = (start_time - move_start) + (double)j * sample_time;
            if (scurve_state(into, distance, durations[0], durations[1], durations[2], max_jerk, s, raised))
                return 1;
        }
        deviation += weight[i] * (s[0] - distance);
        velocity += weight[i] * s[1];
        acceleration += weight[i] * s[2];
    }
    shaped[0] = deviation, shaped[1] = velocity, shaped[2] = acceleration;
    return 0;
}

/* --- a cycle of moves ----------------------------------------------------------------------------- */

/* Mirrors planned_move: the move `index` from start [m] to target [m] with limits (velocity,
   acceleration, jerk), active from sample `first`, its S-curve from `origin` [s]. */
static int planned_move(long long index, double first, double origin, double start, double target,
                        const double limits[3], Move *move, Raised *raised) {
    double durations[3];
    double distance = target - start;
    if (scurve_durations(distance, limits[0], limits[1], limits[2], durations, raised)) return 1;
    move->index = index, move->first = first, move->origin = origin, move->distance = distance;
    move->target = target, move->tj = durations[0], move->ta = durations[1], move->tv = durations[2];
    move->jerk = limits[2];
    return 0;
}

/* Mirrors move_ended: whether the move's S-curve has ended at the instant t [s]. */
static int move_ended(const Move *move, double t) {
    return t - move->origin >= 4.0 * move->tj + 2.0 * move->ta + move->tv;
}

/* The active move at sample j: the last of the moves whose first sample is at or before j (the
   first move if none is), as cycle_raw_sample and _check look it up. */
static const Move *active_move(const Move moves[], int n_moves, long long j) {
    const Move *move = &moves[0];
    for (int i = 0; i < n_moves; i++) {
        if (moves[i].first > (double)j) break;
        move = &moves[i];
    }
    return move;
}

/* Mirrors cycle_raw_sample: the raw command of a cycle at sample j: (deviation from target [m],
   velocity, acceleration); at rest on start_position before sample 0. */
static int cycle_raw_sample(long long j, const Move moves[], int n_moves, double start_time, double sample_time,
                            double start_position, double target, double raw[3], Raised *raised) {
    if (j < 0) {
        raw[0] = start_position - target, raw[1] = 0.0, raw[2] = 0.0;
        return 0;
    }
    const Move *move = active_move(moves, n_moves, j);
    double s[3];
    if (scurve_state(start_time + (double)j * sample_time - move->origin, move->distance, move->tj, move->ta,
                     move->tv, move->jerk, s, raised))
        return 1;
    raw[0] = (s[0] - move->distance) + (move->target - target), raw[1] = s[1], raw[2] = s[2];
    return 0;
}

/* Mirrors TrajectoryGenerator._plan: the move `index` (from 0) of the sequence, from start [m]. */
static int plan(const TrajectoryGenerator *g, long long index, double first, double origin, double start,
                Move *move, Raised *raised) {
    const TrajectoryGeneratorVariables *v = &g->v;
    int slot = (int)(index % v->move_count); /* the element [slot + 1] of the arrays */
    double limits[3] = {
        v->move_max_velocity[slot] != 0.0 ? v->move_max_velocity[slot] : v->max_velocity, /* x or y */
        v->move_max_acceleration[slot] != 0.0 ? v->move_max_acceleration[slot] : v->max_acceleration,
        v->move_max_jerk[slot] != 0.0 ? v->move_max_jerk[slot] : v->max_jerk,
    };
    return planned_move(index, first, origin, start, v->move_target[slot], limits, move, raised);
}

/* Mirrors TrajectoryGenerator._raw. */
static int raw_sample(const TrajectoryGenerator *g, long long j, double raw[3], Raised *raised) {
    return cycle_raw_sample(j, g->_moves, g->_n_moves, g->_start_time, g->v.sample_time, g->v.start_position,
                            g->v.target, raw, raised);
}

/* The tau of the first-order smoother: 0 (off) under "none", and for the input shapers unused. */
static double smoother_tau(const TrajectoryGeneratorVariables *v) {
    return strcmp(v->shaper, "none") == 0 ? 0.0 : v->smoother_time_constant;
}

/* Mirrors TrajectoryGenerator._take_cycle_sample: show a completion found at the previous sample
   (plan the next move), switch to a move that begins here, then shape the raw command. */
static int take_cycle_sample(TrajectoryGenerator *g, Raised *raised) {
    TrajectoryGeneratorVariables *v = &g->v;
    long long i = g->_sample;
    double T = v->sample_time;
    if (g->_pending_complete) {
        g->_pending_complete = 0;
        v->completed_moves += 1;
        v->move_complete = 1;
        const Move *latest = &g->_moves[g->_n_moves - 1];
        long long index = latest->index;
        if (index + 1 == (long long)v->move_count * v->cycle_count) {
            v->done = 1;
        } else {
            double dwell = v->move_dwell[index % v->move_count];
            double wait;
            if (py_ceil(dwell / T - TIME_TOLERANCE, &wait, raised)) return 1;
            double first = (double)i + wait; /* float(i + ceil(...)): one rounding, as Python's */
            Move upcoming;
            if (plan(g, index + 1, first, g->_start_time + first * T, latest->target, &upcoming, raised)) return 1;
            if (g->_n_moves == MAX_KEPT_MOVES) {
                char delay[64];
                snprintf(raised->message, sizeof raised->message,
                         "the native twin keeps at most %d moves within reach of the shaper's taps (the last "
                         "one %s samples back): more began within them",
                         MAX_KEPT_MOVES, repr_float(g->_n_taps ? g->_tap_delay[g->_n_taps - 1] : 0.0, delay,
                                                    sizeof delay));
                raised->type = NULL;
                return 1;
            }
            g->_moves[g->_n_moves++] = upcoming;
        }
    }
    const Move *upcoming = &g->_moves[g->_n_moves - 1];
    if (v->move_complete && upcoming->index == v->completed_moves && upcoming->first <= (double)i) {
        /* the next move begins: the smoother's deviation is taken from its target from now on */
        g->_filtered[0] = g->_filtered[0] + (v->target - upcoming->target);
        v->target = upcoming->target;
        v->move_complete = 0;
        g->_in_window = 0;
        v->move = (int)(upcoming->index % v->move_count + 1);
        v->cycle = (int)(upcoming->index / v->move_count + 1);
    }
    if (g->_n_taps > 0) {
        double deviation = 0.0, velocity = 0.0, acceleration = 0.0;
        for (int k = 0; k < g->_n_taps; k++) {
            double raw[3];
            if (raw_sample(g, tap_sample(i, g->_tap_delay[k]), raw, raised)) return 1;
            deviation += g->_tap_weight[k] * raw[0];
            velocity += g->_tap_weight[k] * raw[1];
            acceleration += g->_tap_weight[k] * raw[2];
        }
        g->_filtered[0] = deviation, g->_filtered[1] = velocity, g->_filtered[2] = acceleration;
    } else {
        double raw[3];
        if (raw_sample(g, i, raw, raised)) return 1;
        double tau = smoother_tau(v);
        if (tau == 0.0) {
            memcpy(g->_filtered, raw, sizeof raw);
        } else {
            double decay = exp(-T / tau);
            for (int k = 0; k < 3; k++) g->_filtered[k] = decay * g->_filtered[k] + (1.0 - decay) * raw[k];
        }
    }
    v->position = v->target + g->_filtered[0];
    v->velocity = g->_filtered[1], v->acceleration = g->_filtered[2];
    /* the moves that no later sample reaches, through the taps or the checks, are let go; the
       delays are exact integers, (double)(i + 1) - delay exact while it matters (first >= 0) */
    double oldest = (double)(i + 1) - (g->_n_taps ? g->_tap_delay[g->_n_taps - 1] : 0.0);
    int keep = 0;
    while (keep + 1 < g->_n_moves && g->_moves[keep + 1].first <= oldest) keep++;
    if (keep) {
        memmove(g->_moves, g->_moves + keep, (size_t)(g->_n_moves - keep) * sizeof(Move));
        g->_n_moves -= keep;
    }
    return 0;
}

/* Mirrors TrajectoryGenerator._take_sample: the single move's S-curve at sample _sample, shaped. */
static int take_sample(TrajectoryGenerator *g, Raised *raised) {
    TrajectoryGeneratorVariables *v = &g->v;
    double T = v->sample_time;
    /* the time into the move, from the sample counter: (start - move_start) is exact when the two
       are close, so a run that starts at a large time samples the S-curve as one from 0 does */
    double into = (g->_start_time - v->move_start) + (double)g->_sample * T;
    if (g->_n_taps > 0) {
        double shaped[3];
        if (shaped_sample(g->_sample, g->_tap_delay, g->_tap_weight, g->_n_taps, g->_start_time, T,
                          v->move_start, v->distance, g->_durations, v->max_jerk, shaped, raised))
            return 1;
        memcpy(g->_filtered, shaped, sizeof shaped);
        v->position = v->start_position + (v->distance + g->_filtered[0]);
    } else {
        double s[3];
        if (scurve_state(into, v->distance, g->_durations[0], g->_durations[1], g->_durations[2], v->max_jerk, s,
                         raised))
            return 1;
        double raw[3] = {s[0] - v->distance, s[1], s[2]};
        double tau = smoother_tau(v);
        if (tau == 0.0) {
            memcpy(g->_filtered, raw, sizeof raw);
            v->position = v->start_position + s[0]; /* exactly the sampled S-curve */
        } else {
            double decay = exp(-T / tau);
            double gain = 1.0 - decay; /* y_k = a*y_{k-1} + (1 - a)*u_k, written out */
            for (int k = 0; k < 3; k++) g->_filtered[k] = decay * g->_filtered[k] + gain * raw[k];
            v->position = v->start_position + (v->distance + g->_filtered[0]);
        }
    }
    v->velocity = g->_filtered[1], v->acceleration = g->_filtered[2];
    if (!v->done && into >= -TIME_TOLERANCE * T) v->done = fabs(g->_filtered[0]) <= v->completion_tolerance;
    v->move_complete = v->done;
    v->completed_moves = v->done;
    return 0;
}

typedef enum { CHECKED = 0, CHECK_RAISED = 1, CHECK_FAILED = 2 } CheckStatus;

/* Mirrors TrajectoryGenerator._check: the completion check at sample instant k (the command of
   sample k, the measured position as set before this doStep); a completion shows from k + 1. */
static CheckStatus check(TrajectoryGenerator *g, Context *context, long long k, Raised *raised) {
    TrajectoryGeneratorVariables *v = &g->v;
    if (v->done || v->move_complete) return CHECKED; /* dwelling, or every move is complete */
    const Move *move = active_move(g->_moves, g->_n_moves, k);
    double t = g->_start_time + (double)k * v->sample_time;
    int complete = move_ended(move, t) && fabs(v->position - v->target) <= v->completion_tolerance;
    if (strcmp(v->completion_rule, "in_position") == 0) {
        double measured = v->measured_position;
        if (!isfinite(measured)) {
            char m[64], at[64];
            model_fail(context,
                       "input measured_position = %s m at t = %s s (the in-position check): it must be a "
                       "finite number",
                       repr_float(measured, m, sizeof m), repr_float(t, at, sizeof at));
            return CHECK_FAILED;
        }
        int inside = complete && fabs(measured - v->target) <= v->in_position_window;
        g->_in_window = inside ? g->_in_window + 1 : 0;
        double settle;
        if (py_ceil(v->in_position_time / v->sample_time - TIME_TOLERANCE, &settle, raised)) return CHECK_RAISED;
        complete = (double)g->_in_window > settle;
    }
    g->_pending_complete = complete;
    return CHECKED;
}

/* --- the model's functions (model.h) -------------------------------------------------------------- */

/* Mirrors TrajectoryGenerator.__init__ (the start values: generated; the internal state: zeros). */
static void defaults(void *model) {
    TrajectoryGenerator *g = model;
    trajectory_generator_defaults(&g->v);
    g->_sample = 0, g->_start_time = 0.0, g->_checked = 0, g->_in_window = 0;
    g->_n_taps = 0, g->_n_moves = 0, g->_pending_complete = 0, g->_told_macro_step = 0;
    for (int k = 0; k < 3; k++) g->_filtered[k] = g->_durations[k] = 0.0;
}

/* Mirrors TrajectoryGenerator.setup_experiment. */
static void setup_experiment(void *model, double start_time) {
    ((TrajectoryGenerator *)model)->_start_time = start_time;
}

/* check_parameter with below = inf, as most calls have it. */
static void check_number(Problems *out, const char *name, double value, double minimum, int inclusive) {
    check_parameter(out, name, value, minimum, inclusive, INFINITY);
}

/* The problem check_parameter added, if it added one, else NULL. */
static char *added(Problems *out, int before) { return out->count > before ? out->text[out->count - 1] : NULL; }

/* Mirrors TrajectoryGenerator._cycle_problems: a cycle's parameters, its slots only. */
static void cycle_problems(const TrajectoryGeneratorVariables *v, Problems *out) {
    char text[64];
    int count = v->move_count;
    if (!(0 <= count && count <= MAX_MOVES)) {
        add_problem(out,
                    "parameter move_count = %s is out of range: it must be an integer in [0, %d] (0: the one "
                    "move of distance)",
                    repr_int(count, text, sizeof text), MAX_MOVES);
        return;
    }
    if (count == 0) return;
    check_choice(out, "completion_rule", v->completion_rule, COMPLETION_RULES, 2);
    check_number(out, "in_position_window", v->in_position_window, 0.0, 1);
    check_number(out, "in_position_time", v->in_position_time, 0.0, 1);
    if (v->cycle_count < 1) {
        add_problem(out, "parameter cycle_count = %s is out of range: it must be an integer >= 1",
                    repr_int(v->cycle_count, text, sizeof text));
    }
    for (int i = 0; i < count; i++) {
        char name[64];
        snprintf(name, sizeof name, "move_target[%d]", i + 1);
        check_number(out, name, v->move_target[i], -INFINITY, 1);
        const double values[4] = {v->move_max_velocity[i], v->move_max_acceleration[i], v->move_max_jerk[i],
                                  v->move_dwell[i]};
        for (int a = 0; a < 4; a++) {
            snprintf(name, sizeof name, "%s[%d]", MOVE_LIMITS[a], i + 1);
            int before = out->count;
            check_number(out, name, values[a], 0.0, 1);
            char *problem = added(out, before);
            if (problem && a != 3) { /* array[5:]: the generator's max_velocity, ... */
                size_t used = strlen(problem);
                snprintf(problem + used, MAX_MESSAGE - used, " (0: the generator's %s)", MOVE_LIMITS[a] + 5);
            }
        }
    }
}

/* Mirrors TrajectoryGenerator.problems. */
static void problems(const void *model, Problems *out) {
    const TrajectoryGeneratorVariables *v = &((const TrajectoryGenerator *)model)->v;
    check_number(out, "start_position", v->start_position, -INFINITY, 1);
    check_number(out, "distance", v->distance, -INFINITY, 1);
    check_number(out, "max_velocity", v->max_velocity, 0.0, 0);
    check_number(out, "max_acceleration", v->max_acceleration, 0.0, 0);
    check_number(out, "max_jerk", v->max_jerk, 0.0, 0);
    check_number(out, "smoother_time_constant", v->smoother_time_constant, 0.0, 1);
    check_number(out, "sample_time", v->sample_time, 0.0, 0);
    check_number(out, "move_start", v->move_start, -INFINITY, 1);
    check_number(out, "completion_tolerance", v->completion_tolerance, 0.0, 1);
    check_choice(out, "shaper", v->shaper, SHAPERS, 4);
    if (strcmp(v->shaper, "zv") == 0 || strcmp(v->shaper, "zvd") == 0) {
        check_number(out, "shaper_frequency", v->shaper_frequency, 0.0, 0);
        int before = out->count;
        check_parameter(out, "shaper_damping", v->shaper_damping, 0.0, 1, 1.0);
        char *damping = added(out, before);
        const char *suffix = "it must be < 1.0";
        size_t used = damping ? strlen(damping) : 0, n = strlen(suffix);
        if (damping && used >= n && strcmp(damping + used - n, suffix) == 0) {
            snprintf(damping + used, MAX_MESSAGE - used, " (an underdamped mode)");
        }
    }
    cycle_problems(v, out);
}

/* Mirrors TrajectoryGenerator.start, raising as it does. */
static int start_raising(TrajectoryGenerator *g, Raised *raised) {
    TrajectoryGeneratorVariables *v = &g->v;
    double durations[3];
    if (scurve_durations(v->distance, v->max_velocity, v->max_acceleration, v->max_jerk, durations, raised)) return 1;
    memcpy(g->_durations, durations, sizeof durations);
    g->_n_taps = 0;
    int zv = strcmp(v->shaper, "zv") == 0, zvd = strcmp(v->shaper, "zvd") == 0;
    if (zv || zvd) {
        double amplitudes[MAX_IMPULSES], times[MAX_IMPULSES];
        int count;
        if (shaper_impulses(zvd, v->shaper_frequency, v->shaper_damping, amplitudes, times, &count, raised)) return 1;
        if (sampled_taps(amplitudes, times, count, v->sample_time, g->_tap_delay, g->_tap_weight, &g->_n_taps,
                         raised))
            return 1;
    }
    g->_sample = 0;
    g->_checked = 0;
    g->_in_window = 0;
    g->_pending_complete = 0;
    v->done = v->move_complete = 0;
    v->move = v->cycle = 1;
    v->completed_moves = 0;
    if (v->move_count == 0) {
        /* The smoother has been at rest on the start position before the start time. */
        g->_filtered[0] = -v->distance, g->_filtered[1] = 0.0, g->_filtered[2] = 0.0;
        g->_n_moves = 0;
        v->target = v->start_position + v->distance;
        return take_sample(g, raised);
    }
    if (plan(g, 0, 0.0, v->move_start, v->start_position, &g->_moves[0], raised)) return 1;
    g->_n_moves = 1;
    v->target = g->_moves[0].target;
    g->_filtered[0] = v->start_position - v->target, g->_filtered[1] = 0.0, g->_filtered[2] = 0.0;
    return take_cycle_sample(g, raised);
}

/* RobotrackSlave.exit_initialization_mode's words for an exception of start. */
static ModelStatus start(void *model, Context *context) {
    Raised raised = {NULL, ""};
    if (!start_raising(model, &raised)) return MODEL_OK;
    if (raised.type) {
        model_fail(context, "at initialization: %s: %s", raised.type, raised.message);
    } else {
        model_fail(context, "at initialization: %s", raised.message);
    }
    return MODEL_FAILED;
}

/* RobotrackSlave.do_step's words for an exception of the step. */
static ModelStatus step_raised(Context *context, double current_time, const Raised *raised) {
    char t[64];
    repr_float(current_time, t, sizeof t);
    if (raised->type) {
        model_fail(context, "at t = %s s: %s: %s", t, raised->type, raised->message);
    } else {
        model_fail(context, "at t = %s s: %s", t, raised->message);
    }
    return MODEL_FAILED;
}

/* Mirrors TrajectoryGenerator.step. */
static ModelStatus step(void *model, Context *context, double current_time, double step_size) {
    TrajectoryGenerator *g = model;
    TrajectoryGeneratorVariables *v = &g->v;
    Raised raised = {NULL, ""};
    double T = v->sample_time;
    double end = current_time + step_size;
    double tolerance = instant_tolerance(T, current_time, end);
    /* Advance to the last sample instant at or before the end of the step. */
    double last;
    if (py_floor((end - g->_start_time + tolerance) / T, &last, &raised)) {
        return step_raised(context, current_time, &raised);
    }
    if (v->move_count == 0) {
        while ((double)g->_sample < last) {
            g->_sample += 1;
            if (take_sample(g, &raised)) return step_raised(context, current_time, &raised);
        }
        return MODEL_OK;
    }
    if (strcmp(v->completion_rule, "in_position") == 0 && !g->_told_macro_step &&
        step_size > T * (1.0 + TIME_TOLERANCE)) {
        char h[64], sample_time[64];
        g->_told_macro_step = 1;
        model_log(context, 1,
                  "%s: communication step %s s > sample_time %s s: each in-position check of the step sees "
                  "measured_position as it was at the step's start (said once per instance)",
                  model_instance_name(context), repr_float(step_size, h, sizeof h),
                  repr_float(T, sample_time, sizeof sample_time));
    }
    /* In time order: the check of each sample instant in [t, t + h), the samples in (t, t + h]. */
    for (;;) {
        if (g->_checked <= g->_sample) {
            if (g->_start_time + (double)g->_sample * T >= end - tolerance) break;
            CheckStatus status = check(g, context, g->_sample, &raised);
            if (status == CHECK_FAILED) return MODEL_FAILED;
            if (status == CHECK_RAISED) return step_raised(context, current_time, &raised);
            g->_checked = g->_sample + 1;
        } else if ((double)g->_sample < last) {
            g->_sample += 1;
            if (take_cycle_sample(g, &raised)) return step_raised(context, current_time, &raised);
        } else {
            break;
        }
    }
    return MODEL_OK;
}

/* The interval of the input clock of the FMI 3.0 twin (fmi3Functions.c): the sample time. */
static double clock_interval(const void *model) { return ((const TrajectoryGenerator *)model)->v.sample_time; }

const Model MODEL = {
    .identifier = "TrajectoryGenerator",
    .size = sizeof(TrajectoryGenerator),
    .variables = TRAJECTORY_GENERATOR_VARIABLES,
    .n_variables = sizeof TRAJECTORY_GENERATOR_VARIABLES / sizeof TRAJECTORY_GENERATOR_VARIABLES[0],
    .defaults = defaults,
    .setup_experiment = setup_experiment,
    .problems = problems,
    .start = start,
    .step = step,
    .clock_interval = clock_interval,
};
