/*
 * TrackPlant in C: the twin of fmus/track_plant.py, bit for bit (the same operations in the same
 * order, the C library's exp, expm1, log1p and sin that Python's math calls; compiled without
 * fused multiply-add or fast-math).
 *
 * The rigid robot track on the motor shaft (Tao et al., eq. 3, SPEC section 1):
 *
 *     inertia * theta'' + damping * theta' = torque + M_f
 *     M_f = -coulomb_friction * sign(theta')                      while moving
 *     theta' = 0 and |torque| <= static_friction  ->  the track stays at rest (stiction)
 *
 * integrated exactly over any step with the torque held: while the direction s is fixed, with
 * F = torque - s * coulomb_friction and tau = inertia / damping,
 *
 *     omega(t) = omega0 * exp(-t/tau) + (F / inertia) * phi1(t)
 *     theta(t) = theta0 + omega0 * phi1(t) + (F / inertia) * phi2(t)
 *     phi1(t)  = tau * (1 - exp(-t/tau)),  phi2(t) = tau * (t - phi1(t))
 *
 * and a stop inside the step (t* = tau * log1p(-omega0 * damping / F)) splits it: the track
 * stops exactly, then stiction decides. Friction asymmetry and ripple as the Python docstring
 * says. Units: SI (N.m, kg.m^2, N.m.s/rad, rad, m).
 */
#include <math.h>

#include "model.h"
#include "slave_support.h"
#include "track_plant_variables.h" /* generated: TrackPlantVariables, TRACK_PLANT_VARIABLES */

#define PI 3.141592653589793 /* math.pi */
#define SERIES_LIMIT 1e-3 /* _SERIES_LIMIT: below this t/tau, phi1 and phi2 by their series */

typedef struct {
    TrackPlantVariables v; /* no internal state: internal_state = () */
} TrackPlant;

typedef struct {
    double decay, phi1, phi2;
} Phi;

/* Mirrors _phi: (exp(-t/tau), phi1(t), phi2(t)), exact as damping -> 0. */
static Phi phi(double t, double inertia, double damping) {
    double x = t * damping / inertia;
    Phi p;
    if (x < SERIES_LIMIT) {
        p.phi1 = t * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x / 24.0)));
        p.phi2 = t * t * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x / 120.0)));
        p.decay = exp(-x);
        return p;
    }
    double tau = inertia / damping;
    p.decay = exp(-x);
    p.phi1 = -tau * expm1(-x);
    p.phi2 = tau * (t - p.phi1);
    return p;
}

/* Mirrors _time_to_stop: the time for the velocity to reach zero under a constant net torque
   opposing the motion. */
static double time_to_stop(double omega, double net_torque, double inertia, double damping) {
    if (damping == 0.0) return -omega * inertia / net_torque;
    return inertia / damping * log1p(-omega * damping / net_torque);
}

/* Mirrors step_rigid_track: (theta, omega) advanced exactly over h with the torque held. */
static void step_rigid_track(double *theta_io, double *omega_io, double torque, double h, double inertia,
                             double damping, double coulomb_friction, double static_friction, double asymmetry) {
    double theta = *theta_io, omega = *omega_io;
    double remaining = h;
    for (int piece = 0; piece < 4; piece++) { /* moving -> stop -> break away: at most three */
        double direction, net;
        if (remaining <= 0.0) break;
        if (omega == 0.0) {
            direction = torque > 0.0 ? 1.0 : -1.0;
            double scale = 1.0 - direction * asymmetry;
            if (fabs(torque) <= static_friction * scale) break; /* stiction holds the track */
            net = torque - direction * coulomb_friction * scale;
            if (net * direction <= 0.0) break; /* breakaway cannot sustain sliding: stays */
        } else {
            direction = omega > 0.0 ? 1.0 : -1.0;
            net = torque - direction * coulomb_friction * (1.0 - direction * asymmetry);
            if (net * direction < 0.0) {
                double t_stop = time_to_stop(omega, net, inertia, damping);
                if (t_stop <= remaining) {
                    Phi p = phi(t_stop, inertia, damping);
                    theta = theta + omega * p.phi1 + net / inertia * p.phi2;
                    omega = 0.0;
                    remaining -= t_stop;
                    continue;
                }
            }
        }
        Phi p = phi(remaining, inertia, damping);
        double theta_end = theta + omega * p.phi1 + net / inertia * p.phi2;
        double omega_end = omega * p.decay + net / inertia * p.phi1;
        if (omega_end * direction < 0.0) omega_end = 0.0; /* rounding at a stop on the step's end */
        *theta_io = theta_end;
        *omega_io = omega_end;
        return;
    }
    *theta_io = theta;
    *omega_io = omega;
}

/* Mirrors TrackPlant.__init__ (the start values: generated). */
static void defaults(void *model) { track_plant_defaults(&((TrackPlant *)model)->v); }

static void setup_experiment(void *model, double start_time) { (void)model, (void)start_time; }

/* Mirrors TrackPlant.problems. */
static void problems(const void *model, Problems *out) {
    const TrackPlantVariables *v = &((const TrackPlant *)model)->v;
    check_parameter(out, "inertia", v->inertia, 0.0, 0, INFINITY);
    check_parameter(out, "damping", v->damping, 0.0, 1, INFINITY);
    check_parameter(out, "coulomb_friction", v->coulomb_friction, 0.0, 1, INFINITY);
    check_parameter(out, "static_friction", v->static_friction, 0.0, 1, INFINITY);
    check_parameter(out, "lead", v->lead, 0.0, 0, INFINITY);
    check_parameter(out, "friction_asymmetry", v->friction_asymmetry, 0.0, 1, 1.0);
    check_parameter(out, "friction_ripple", v->friction_ripple, 0.0, 1, 1.0);
    check_parameter(out, "friction_ripple_period", v->friction_ripple_period, 0.0, 0, INFINITY);
    check_parameter(out, "theta_start", v->theta_start, -INFINITY, 1, INFINITY);
    check_parameter(out, "omega_start", v->omega_start, -INFINITY, 1, INFINITY);
}

/* Mirrors TrackPlant._update_outputs. */
static void update_outputs(TrackPlantVariables *v) {
    v->position = v->lead * v->theta;
    v->velocity = v->lead * v->omega;
}

/* Mirrors TrackPlant.start. */
static ModelStatus start(void *model, Context *context) {
    (void)context;
    TrackPlantVariables *v = &((TrackPlant *)model)->v;
    v->theta = v->theta_start;
    v->omega = v->omega_start;
    update_outputs(v);
    return MODEL_OK;
}

/* Mirrors TrackPlant.step. */
static ModelStatus step(void *model, Context *context, double current_time, double step_size) {
    TrackPlantVariables *v = &((TrackPlant *)model)->v;
    if (!isfinite(v->torque)) {
        char torque[64], t[64];
        model_fail(context, "input torque = %s at t = %s s is not a finite number",
                   repr_float(v->torque, torque, sizeof torque), repr_float(current_time, t, sizeof t));
        return MODEL_FAILED;
    }
    double ripple = 1.0;
    if (v->friction_ripple != 0.0) {
        double phase = 2.0 * PI * v->position / v->friction_ripple_period;
        ripple += v->friction_ripple * sin(phase);
    }
    step_rigid_track(&v->theta, &v->omega, v->torque, step_size, v->inertia, v->damping,
                     v->coulomb_friction * ripple, v->static_friction * ripple, v->friction_asymmetry);
    update_outputs(v);
    return MODEL_OK;
}

const Model MODEL = {
    .identifier = "TrackPlant",
    .size = sizeof(TrackPlant),
    .variables = TRACK_PLANT_VARIABLES,
    .n_variables = sizeof TRACK_PLANT_VARIABLES / sizeof TRACK_PLANT_VARIABLES[0],
    .defaults = defaults,
    .setup_experiment = setup_experiment,
    .problems = problems,
    .start = start,
    .step = step,
};
