/*
 * ServoChain in C: the twin of fmus/servo_chain.py, bit for bit (the same operations in the same
 * order; IEEE doubles; compiled without fused multiply-add or fast-math).
 *
 * PID + DAC + current amplifier + motor constant + encoder, sampled (SPEC section 3). At each
 * sample instant t_k = start + k * sample_time (k from a 64-bit counter, never from adding up
 * time):
 *
 *     y_k = nint(theta(t_k) * encoder_resolution)                 encoder counts
 *     r_k = position_command(t_k) / travel_per_count               real-valued, not rounded
 *     e_k = r_k - y_k,  e_{-1} = 0
 *     "galil":    u_k = 4*kp*e_k + 4*(kd/T)*(e_k - e_{k-1}) + I_k,   I_k = clamp(I_{k-1} + (ki/2)*e_k)
 *     "textbook": u_k =   kp*e_k +   (kd/T)*(e_k - e_{k-1}) + I_k,   I_k = clamp(I_{k-1} + ki*T*e_k)
 *     dac_k  = nint(clip(u_k, -2^(dac_bits-1), 2^(dac_bits-1) - 1))
 *     measured_position = y_k * travel_per_count                  the encoder's track position [m]
 *
 * clamp limits the integral term to +-integrator_limit DAC counts (anti-windup); nint is the
 * nearest integer, halves away from zero. The law's coefficients (pid_coefficients, servo_law)
 * are worked out in start and kept in the internal state (_law), with the gains they came from
 * (_gains). kp, kd and ki are tunable: a step that finds one changed checks the three as at
 * initialization and works (p, d, i) out again before its first sample (retune).
 *
 * Co-simulation (SPEC section 6), any communication step h: a doStep from t to t + h takes, in
 * order, every sample instant t_k in [t, t + h) (two instants within instant_tolerance are one),
 * each with the inputs held as set before the doStep. encoder_counts, error_counts,
 * measured_position and dac_counts are those of the last sample taken; the drive outputs are the
 * mean of what the DAC held over the step (each sample's count from its instant to the next, the
 * count in effect at t until the step's first instant):
 *
 *     mean_dac = (sum over the step's segments of dac * duration) / h
 *     voltage = mean_dac * dac_gain,  current = voltage * amplifier_gain,  torque = current * torque_constant
 *
 * exactly the held count when one count was in effect over the whole step. A step longer than a
 * sample time is said once per instance in the log (a warning).
 *
 * Failure: a non-finite input at a sample instant, a bad parameter at the end of initialization,
 * or a finite input whose count overflows (Python's math.floor raising on inf or NaN) is logged
 * and fails the instance (model_fail).
 *
 * Units: SI at every port (m, rad, N.m, V, A); counts are dimensionless.
 */
#include <math.h>
#include <string.h>

#include "model.h"
#include "slave_support.h"
#include "servo_chain_variables.h" /* generated: ServoChainVariables, SERVO_CHAIN_VARIABLES */

static const char *const GAIN_CONVENTIONS[] = {"galil", "textbook"};
#define N_GAIN_CONVENTIONS (sizeof GAIN_CONVENTIONS / sizeof GAIN_CONVENTIONS[0])

/* servo_law's tuple: what servo_update takes of the parameters. */
typedef struct {
    double p_gain;             /* DAC counts per count of error */
    double d_gain;             /* DAC counts per count of error change per sample */
    double i_gain;             /* DAC counts per count of error per sample */
    double integrator_limit;   /* DAC counts */
    double dac_low, dac_high;  /* DAC counts: Python ints, exact as doubles (|n| <= 2^31) */
    double encoder_resolution; /* count/rad */
    double travel_per_count;   /* m/count */
} Law;

typedef struct {
    ServoChainVariables v;
    long long _next_sample; /* k of the next sample instant */
    double _start_time;     /* s: setup_experiment's start time */
    double _previous_error; /* e_{k-1}, counts */
    double _integral;       /* I_{k-1}, DAC counts */
    int _told_macro_step;   /* the warning of a step over the sample time was logged */
    Law _law;               /* servo_law of the parameters, from start; (p, d, i) again by retune */
    double _gains[3];       /* kp [1], kd [s], ki [1]: the gains _law was worked out from */
    /* The Python attribute encoder_counts is an unbounded int: its value, exactly (an integer
       valued double), for measured_position; v.encoder_counts is what pythonfmu's getInteger
       makes of it (see fmi2_integer). Not a Python attribute of its own. */
    double _encoder_counts;
} ServoChain;

/* Python exceptions the law can raise (math.floor of an infinity or a NaN). */
typedef enum { RAISED_NONE = 0, RAISED_OVERFLOW, RAISED_VALUE } Raised;

static const char *raised_text(Raised raised) {
    return raised == RAISED_OVERFLOW ? "OverflowError: cannot convert float infinity to integer"
                                     : "ValueError: cannot convert float NaN to integer";
}

/* Mirrors pid_coefficients: (p, d, i) of the law u_k = p e_k + d (e_k - e_{k-1}) + I_k,
   I_k = clamp(I_{k-1} + i e_k); galil (4 KP, 4 KD/T, KI/2), textbook (KP, KD/T, KI T). Returns 0
   for an unknown convention (Python's ValueError). */
static int pid_coefficients(const char *gain_convention, double kp, double kd, double ki, double sample_time,
                            Law *law) {
    if (strcmp(gain_convention, "galil") == 0) {
        law->p_gain = 4.0 * kp;
        law->d_gain = 4.0 * kd / sample_time;
        law->i_gain = 0.5 * ki;
        return 1;
    }
    if (strcmp(gain_convention, "textbook") == 0) {
        law->p_gain = kp;
        law->d_gain = kd / sample_time;
        law->i_gain = ki * sample_time;
        return 1;
    }
    return 0;
}

/* Mirrors nearest_integer: halves rounded away from zero, by the exact fractional part
   |x| - floor(|x|) (floor(|x| + 0.5) is wrong next to a half). The result is the Python int as a
   double, exact: whole + 1 is exact below 2^53, and from 2^52 on the fraction is 0. math.floor
   raises on an infinity (OverflowError) and a NaN (ValueError): *n is then left as it was. */
static Raised nearest_integer(double x, double *n) {
    double magnitude = fabs(x);
    if (isnan(magnitude)) return RAISED_VALUE;
    if (isinf(magnitude)) return RAISED_OVERFLOW;
    double whole = floor(magnitude);
    double rounded = whole + (magnitude - whole >= 0.5 ? 1.0 : 0.0);
    *n = x < 0 ? 0.0 - rounded : rounded; /* 0.0 - 0.0 is +0.0: a Python int has no -0 */
    return RAISED_NONE;
}

/* pythonfmu's getInteger of a Python int n: static_cast<fmi2Integer>(PyLong_AsLong(n)), n modulo
   2^32 (two's complement); PyLong_AsLong gives -1 for an n beyond a 64-bit long. */
static int fmi2_integer(double n) {
    if (!(n >= -9223372036854775808.0 && n < 9223372036854775808.0)) return -1;
    unsigned long long bits = (unsigned long long)(long long)n;
    return (int)(unsigned int)bits; /* modulo 2^32, as GCC and the cast in pythonfmu do */
}

/* Mirrors servo_law: the parameters as servo_update takes them, worked out once for a run. */
static int servo_law(const ServoChainVariables *v, Law *law) {
    if (!pid_coefficients(v->gain_convention, v->kp, v->kd, v->ki, v->sample_time, law)) return 0;
    double half = ldexp(1.0, v->dac_bits - 1); /* 2 ** (dac_bits - 1), exact (dac_bits in [2, 32]) */
    law->integrator_limit = v->integrator_limit;
    law->dac_low = -half;
    law->dac_high = half - 1.0;
    law->encoder_resolution = v->encoder_resolution;
    law->travel_per_count = v->travel_per_count;
    return 1;
}

/* servo_update's result: y_k (an exact integer), e_k, I_k, the DAC count. */
typedef struct {
    double encoder_counts; /* counts */
    double error;          /* counts */
    double integral;       /* DAC counts */
    int dac_counts;        /* counts, within [dac_low, dac_high] */
} Sample;

/* Mirrors servo_update: one sample of the PID + DAC chain with the law of servo_law. */
static Raised servo_update(double position_command, double theta, double previous_error, double integral,
                           const Law *law, Sample *out) {
    double encoder_counts, dac;
    Raised raised = nearest_integer(theta * law->encoder_resolution, &encoder_counts);
    if (raised) return raised;
    double error = position_command / law->travel_per_count - encoder_counts;
    double limit = law->integrator_limit;
    integral = integral + law->i_gain * error; /* clamped to +-limit (a NaN passes, as in Python) */
    integral = integral < -limit ? -limit : integral > limit ? limit : integral;
    double u = law->p_gain * error + law->d_gain * (error - previous_error) + integral;
    raised = nearest_integer(u < law->dac_low ? law->dac_low : u > law->dac_high ? law->dac_high : u, &dac);
    if (raised) return raised;
    out->encoder_counts = encoder_counts;
    out->error = error;
    out->integral = integral;
    out->dac_counts = (int)dac;
    return RAISED_NONE;
}

/* Mirrors ServoChain.__init__ (the start values: generated; the internal state as it sets it). */
static void defaults(void *model) {
    ServoChain *s = model;
    servo_chain_defaults(&s->v);
    s->_next_sample = 0;
    s->_start_time = 0.0;
    s->_previous_error = 0.0;
    s->_integral = 0.0;
    s->_told_macro_step = 0;
    memset(&s->_law, 0, sizeof s->_law); /* () */
    memset(s->_gains, 0, sizeof s->_gains); /* () */
    s->_encoder_counts = 0.0;
}

/* Mirrors ServoChain.setup_experiment. */
static void setup_experiment(void *model, double start_time) { ((ServoChain *)model)->_start_time = start_time; }

/* Mirrors ServoChain.problems. */
static void problems(const void *model, Problems *out) {
    const ServoChainVariables *v = &((const ServoChain *)model)->v;
    check_parameter(out, "sample_time", v->sample_time, 0.0, 0, INFINITY);
    check_parameter(out, "kp", v->kp, 0.0, 1, INFINITY);
    check_parameter(out, "kd", v->kd, 0.0, 1, INFINITY);
    check_parameter(out, "ki", v->ki, 0.0, 1, INFINITY);
    check_parameter(out, "integrator_limit", v->integrator_limit, 0.0, 1, INFINITY);
    check_parameter(out, "dac_gain", v->dac_gain, 0.0, 0, INFINITY);
    check_parameter(out, "amplifier_gain", v->amplifier_gain, 0.0, 0, INFINITY);
    check_parameter(out, "torque_constant", v->torque_constant, 0.0, 0, INFINITY);
    check_parameter(out, "encoder_resolution", v->encoder_resolution, 0.0, 0, INFINITY);
    check_parameter(out, "travel_per_count", v->travel_per_count, 0.0, 0, INFINITY);
    check_choice(out, "gain_convention", v->gain_convention, GAIN_CONVENTIONS, N_GAIN_CONVENTIONS);
    if (!(2 <= v->dac_bits && v->dac_bits <= 32)) {
        char bits[32];
        add_problem(out, "parameter dac_bits = %s is out of range: it must be in [2, 32]",
                    repr_int(v->dac_bits, bits, sizeof bits));
    }
}

/* Mirrors ServoChain.start. */
static ModelStatus start(void *model, Context *context) {
    ServoChain *s = model;
    ServoChainVariables *v = &s->v;
    if (!servo_law(v, &s->_law)) { /* unreachable after problems: pid_coefficients' ValueError */
        char convention[MAX_MESSAGE];
        model_fail(context, "at initialization: ValueError: gain convention %s: expected one of %s, %s",
                   repr_str(v->gain_convention, convention, sizeof convention), GAIN_CONVENTIONS[0],
                   GAIN_CONVENTIONS[1]);
        return MODEL_FAILED;
    }
    s->_gains[0] = v->kp, s->_gains[1] = v->kd, s->_gains[2] = v->ki;
    s->_next_sample = 0;
    s->_previous_error = 0.0;
    s->_integral = 0.0;
    v->torque = v->voltage = v->current = v->error_counts = v->measured_position = 0.0;
    v->encoder_counts = v->dac_counts = 0;
    s->_encoder_counts = 0.0;
    return MODEL_OK;
}

/* Mirrors ServoChain.retune: a tunable gain changed since the law was worked out; the gains
   checked as at initialization (each bad one said, "at t = ... s: ..."), then (p, d, i) again. */
static ModelStatus retune(ServoChain *s, Context *context, double current_time) {
    ServoChainVariables *v = &s->v;
    static const char *const names[] = {"kp", "kd", "ki"};
    const double gains[] = {v->kp, v->kd, v->ki};
    Problems problems = {.count = 0};
    for (int i = 0; i < 3; i++) check_parameter(&problems, names[i], gains[i], 0.0, 1, INFINITY);
    if (problems.count > 0) {
        char t[64];
        repr_float(current_time, t, sizeof t);
        for (int i = 0; i < problems.count; i++) model_fail(context, "at t = %s s: %s", t, problems.text[i]);
        return MODEL_FAILED;
    }
    pid_coefficients(v->gain_convention, v->kp, v->kd, v->ki, v->sample_time, &s->_law); /* checked at start */
    s->_gains[0] = v->kp, s->_gains[1] = v->kd, s->_gains[2] = v->ki;
    return MODEL_OK;
}

/* Mirrors ServoChain.step. */
static ModelStatus step(void *model, Context *context, double current_time, double step_size) {
    ServoChain *s = model;
    ServoChainVariables *v = &s->v;
    if (v->kp != s->_gains[0] || v->kd != s->_gains[1] || v->ki != s->_gains[2]) {
        if (retune(s, context, current_time) != MODEL_OK) return MODEL_FAILED;
    }
    double T = v->sample_time;
    double end = current_time + step_size;
    double tolerance = instant_tolerance(T, current_time, end);
    double instant = s->_start_time + (double)s->_next_sample * T;
    int held = v->dac_counts; /* the count in effect when the step begins */
    double mean;
    if (instant >= end - tolerance) {
        mean = held; /* no sample instant in [t, t + h): the DAC held its count over the step */
    } else {
        if (!(isfinite(v->position_command) && isfinite(v->theta))) {
            char command[64], theta[64], t[64];
            model_fail(context,
                       "input position_command = %s m, theta = %s rad at t = %s s: inputs must be finite numbers",
                       repr_float(v->position_command, command, sizeof command),
                       repr_float(v->theta, theta, sizeof theta), repr_float(current_time, t, sizeof t));
            return MODEL_FAILED;
        }
        if (!s->_told_macro_step && step_size > T + tolerance) {
            char h[64], sample_time[64];
            s->_told_macro_step = 1;
            model_log(context, 1,
                      "%s: communication step %s s > sample_time %s s: each step takes every sample instant in "
                      "it with the inputs held, so the loop's feedback is sampled every communication step, "
                      "not every sample; torque, current and voltage are the mean of what the samples "
                      "applied over the step (said once per instance)",
                      model_instance_name(context), repr_float(step_size, h, sizeof h),
                      repr_float(T, sample_time, sizeof sample_time));
        }
        /* the step's segments: the count in effect from `since`, up to each sample instant */
        double impulse = 0.0, since = current_time; /* impulse: DAC count-seconds */
        int seen = 0, have_seen = 0, differ = 0;    /* seen: None until a segment is counted */
        while (instant < end - tolerance) {
            Sample sample;
            Raised raised = servo_update(v->position_command, v->theta, s->_previous_error, s->_integral,
                                         &s->_law, &sample);
            if (raised) { /* RobotrackSlave.do_step's words for an exception of the step */
                char t[64];
                model_fail(context, "at t = %s s: %s", repr_float(current_time, t, sizeof t),
                           raised_text(raised));
                return MODEL_FAILED;
            }
            double begin = instant > current_time ? instant : current_time;
            if (begin - since > tolerance) { /* the count before this instant applied for a while */
                impulse += held * (begin - since);
                differ = differ || (have_seen && seen != held);
                seen = held, have_seen = 1;
            }
            since = begin, held = sample.dac_counts;
            s->_next_sample += 1;
            s->_previous_error = sample.error, s->_integral = sample.integral;
            s->_encoder_counts = sample.encoder_counts;
            v->encoder_counts = fmi2_integer(sample.encoder_counts);
            v->error_counts = sample.error;
            v->dac_counts = sample.dac_counts;
            instant = s->_start_time + (double)s->_next_sample * T;
        }
        impulse += held * (end - since); /* the last sample's count, to the end of the step */
        differ = differ || (have_seen && seen != held);
        mean = differ ? impulse / step_size : held; /* one count throughout: exactly it */
    }
    v->voltage = mean * v->dac_gain;
    v->current = v->voltage * v->amplifier_gain;
    v->torque = v->current * v->torque_constant;
    v->measured_position = s->_encoder_counts * v->travel_per_count;
    return MODEL_OK;
}

/* The interval of the input clock of the FMI 3.0 twin (fmi3Functions.c): the sample time. */
static double clock_interval(const void *model) { return ((const ServoChain *)model)->v.sample_time; }

const Model MODEL = {
    .identifier = "ServoChain",
    .size = sizeof(ServoChain),
    .variables = SERVO_CHAIN_VARIABLES,
    .n_variables = sizeof SERVO_CHAIN_VARIABLES / sizeof SERVO_CHAIN_VARIABLES[0],
    .defaults = defaults,
    .setup_experiment = setup_experiment,
    .problems = problems,
    .start = start,
    .step = step,
    .clock_interval = clock_interval,
};
