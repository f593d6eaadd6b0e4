/*
 * What the FMI 2.0 and FMI 3.0 glue share: an instance of a model (its struct, the context the
 * model's functions log through, the failure latch), the variables' access by value reference,
 * and the FMU state (a copy of the model's struct, its strings copied too).
 */
#ifndef ROBOTRACK_NATIVE_GLUE_H
#define ROBOTRACK_NATIVE_GLUE_H

#include <stddef.h>

#include "model.h"

/* The host's logger, as each FMI version's glue calls it. */
typedef void LogFunction(const Context *context, int status, const char *category, const char *message);

struct Context {
    char *instance_name;
    void *environment; /* the host's: passed back to its logger */
    void *logger;      /* the host's logger function (the version's type) */
    LogFunction *log;  /* calls it */
    int logging_on;
    int n_categories;
    char **categories;
};

typedef struct {
    Context context;
    void *model;      /* MODEL.size bytes: the variables first, then the internal state */
    int initializing; /* RobotrackSlave._initializing */
    int failed;       /* RobotrackSlave._failure: latched */
    double time;      /* FMI 3.0's independent variable: the start time, then each step's end */
    double start_time;
    int start_checked; /* FMI 3.0 (the facade): the first step's time was compared with start_time */
    int event_mode;    /* FMI 3.0: instantiated with eventModeUsed, and the model has a clock */
    int event_mode_used; /* FMI 3.0: instantiated with eventModeUsed (with a clock or not) */
    int clock_active;  /* FMI 3.0: the clock was set in this event mode, not yet ticked */
    int interval_told; /* FMI 3.0: fmi3GetIntervalDecimal has reported the interval once */
    long long ticks;   /* FMI 3.0: the clock's ticks so far (the next is at start_time + ticks * interval) */
    int told_missed;   /* FMI 3.0: a step past a tick that was not activated has been said */
} Instance;

Instance *instance_new(const char *name, void *environment, void *logger, LogFunction *log, int logging_on);
void instance_free(Instance *instance);
void instance_reset(Instance *instance);
void instance_set_debug_logging(Instance *instance, int on, size_t n, const char *const categories[]);

/* The variable of a value reference for the glue's FMI version (2 or 3), or NULL. */
const Variable *variable_of(unsigned int reference, int fmi_version);

/* RobotrackSlave._initial: in initialization mode, the outputs from the parameters set so far. */
void instance_initial(Instance *instance);

/* Every Real output to NaN and the failure latched (after a model_fail). */
void instance_failed(Instance *instance);

/* The life cycle: 0 OK, else the FMI status (3 Error, 4 Fatal, 2 Discard). */
int instance_setup_experiment(Instance *instance, double start_time);
int instance_enter_initialization(Instance *instance);
int instance_exit_initialization(Instance *instance);
int instance_step(Instance *instance, double current_time, double step_size);

/* Values: the double, int or char * at a variable's place in the model. */
double *real_at(Instance *instance, const Variable *variable);
int *int_at(Instance *instance, const Variable *variable);
char **string_at(Instance *instance, const Variable *variable);
int set_string(Instance *instance, const Variable *variable, const char *value);

/* FMU state: a copy of the model's struct (strings copied). */
void *state_get(const Instance *instance);
void state_set(Instance *instance, const void *state);
void state_free(void *state);
size_t state_serialized_size(const void *state);
void state_serialize(const void *state, unsigned char *bytes);
void *state_deserialize(const unsigned char *bytes, size_t size);

/* The status names and log categories pythonfmu uses: logStatusWarning, ..., logAll. */
const char *status_category(int status);

#endif
