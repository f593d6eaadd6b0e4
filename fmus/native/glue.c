/*
 * The FMI glue's shared part (glue.h): the C twin of RobotrackSlave's life cycle
 * (fmus/slave_support.py) and of pythonfmu's variable access and FMU state.
 */
#include "glue.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char *copy_text(const char *text) {
    size_t n = strlen(text) + 1;
    char *copy = malloc(n);
    if (copy) memcpy(copy, text, n);
    return copy;
}

/* pythonfmu's Fmi2Slave.log: the category of a status, logAll where there is none of its own. */
const char *status_category(int status) {
    switch (status) {
    case 1: return "logStatusWarning";
    case 2: return "logStatusDiscard";
    case 3: return "logStatusError";
    case 4: return "logStatusFatal";
    default: return "logAll";
    }
}

/* An error is always sent; other messages when logging is on and, if categories were set, for
   those categories only (pythonfmu's PyLogger sends only with debug logging on). */
static void send(const Context *context, int status, const char *message) {
    const char *category = status_category(status);
    if (status < 3) {
        if (!context->logging_on) return;
        if (context->n_categories > 0) {
            int listed = 0;
            for (int i = 0; i < context->n_categories; i++) {
                listed = listed || strcmp(context->categories[i], category) == 0 ||
                         strcmp(context->categories[i], "logAll") == 0;
            }
            if (!listed) return;
        }
    }
    context->log(context, status, category, message);
}

void model_log(Context *context, int status, const char *format, ...) {
    char message[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    send(context, status, message);
}

/* Mirrors RobotrackSlave.fail: "<instance>: <message>" as an error. */
void model_fail(Context *context, const char *format, ...) {
    char message[4096], line[4608];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    snprintf(line, sizeof line, "%s: %s", context->instance_name, message);
    send(context, 3, line);
}

const char *model_instance_name(const Context *context) { return context->instance_name; }

/* The table is in value-reference order (FMI 2.0: 0, 1, ...; FMI 3.0: one more): a reference is
   an index, checked against the entry. */
const Variable *variable_of(unsigned int reference, int fmi_version) {
    size_t i = fmi_version == 2 ? reference : (size_t)reference - 1;
    if (fmi_version != 2 && reference == 0) return NULL;
    if (i >= MODEL.n_variables) return NULL;
    const Variable *v = &MODEL.variables[i];
    return (fmi_version == 2 ? v->fmi2_reference : v->fmi3_reference) == reference ? v : NULL;
}

double *real_at(Instance *instance, const Variable *variable) {
    return (double *)((char *)instance->model + variable->offset);
}

int *int_at(Instance *instance, const Variable *variable) {
    return (int *)((char *)instance->model + variable->offset);
}

char **string_at(Instance *instance, const Variable *variable) {
    return (char **)((char *)instance->model + variable->offset);
}

int set_string(Instance *instance, const Variable *variable, const char *value) {
    char *copy = copy_text(value ? value : "");
    if (!copy) return 0;
    char **place = string_at(instance, variable);
    free(*place);
    *place = copy;
    return 1;
}

/* The start values (the model's defaults set its strings to literals: the instance owns copies). */
static void defaults(Instance *instance) {
    memset(instance->model, 0, MODEL.size);
    MODEL.defaults(instance->model);
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) {
            char **place = string_at(instance, v);
            *place = copy_text(*place ? *place : "");
        }
    }
    instance->initializing = instance->failed = 0;
    instance->time = instance->start_time = 0.0;
    instance->start_checked = 0;
    instance->clock_active = instance->interval_told = instance->told_missed = 0; /* event_mode stays */
    instance->ticks = 0;
}

static void free_strings(void *model) {
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) {
            char **place = (char **)((char *)model + v->offset);
            free(*place);
            *place = NULL;
        }
    }
}

Instance *instance_new(const char *name, void *environment, void *logger, LogFunction *log, int logging_on) {
    Instance *instance = calloc(1, sizeof *instance);
    if (!instance) return NULL;
    instance->context.instance_name = copy_text(name ? name : "");
    instance->context.environment = environment;
    instance->context.logger = logger;
    instance->context.log = log;
    instance->context.logging_on = logging_on;
    instance->model = calloc(1, MODEL.size);
    if (!instance->context.instance_name || !instance->model) {
        instance_free(instance);
        return NULL;
    }
    defaults(instance);
    return instance;
}

void instance_set_debug_logging(Instance *instance, int on, size_t n, const char *const categories[]) {
    Context *context = &instance->context;
    for (int i = 0; i < context->n_categories; i++) free(context->categories[i]);
    free(context->categories);
    context->categories = NULL;
    context->n_categories = 0;
    context->logging_on = on;
    if (n > 0 && categories) {
        context->categories = calloc(n, sizeof *context->categories);
        for (size_t i = 0; context->categories && i < n; i++) {
            context->categories[context->n_categories++] = copy_text(categories[i] ? categories[i] : "");
        }
    }
}

void instance_free(Instance *instance) {
    if (!instance) return;
    if (instance->model) free_strings(instance->model);
    free(instance->model);
    instance_set_debug_logging(instance, 0, 0, NULL);
    free(instance->context.instance_name);
    free(instance);
}

/* fmi2Reset: the slave's __init__ again (pythonfmu makes a new slave). */
void instance_reset(Instance *instance) {
    free_strings(instance->model);
    defaults(instance);
}

void instance_failed(Instance *instance) {
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_REAL && v->causality == CAUSALITY_OUTPUT) *real_at(instance, v) = NAN;
    }
    instance->failed = 1;
}

/* Mirrors RobotrackSlave._initial. */
void instance_initial(Instance *instance) {
    if (!instance->initializing || instance->failed) return;
    Problems problems = {.count = 0};
    MODEL.problems(instance->model, &problems);
    if (problems.count == 0) MODEL.start(instance->model, &instance->context);
}

int instance_setup_experiment(Instance *instance, double start_time) {
    instance->start_time = start_time;
    instance->time = start_time;
    MODEL.setup_experiment(instance->model, start_time);
    return 0;
}

int instance_enter_initialization(Instance *instance) {
    instance->initializing = 1;
    return 0;
}

/* Mirrors RobotrackSlave.exit_initialization_mode: every problem an error, then start. */
int instance_exit_initialization(Instance *instance) {
    instance->initializing = 0;
    Problems problems = {.count = 0};
    MODEL.problems(instance->model, &problems);
    if (problems.count > 0) {
        for (int i = 0; i < problems.count; i++) model_fail(&instance->context, "%s", problems.text[i]);
        instance_failed(instance);
        return 4;
    }
    if (MODEL.start(instance->model, &instance->context) != MODEL_OK) {
        instance_failed(instance);
        return 4;
    }
    return 0;
}

/* Mirrors RobotrackSlave.do_step: latched after a failure (Discard), a failure Fatal. */
int instance_step(Instance *instance, double current_time, double step_size) {
    if (instance->failed) return 2;
    if (MODEL.step(instance->model, &instance->context, current_time, step_size) != MODEL_OK) {
        instance_failed(instance);
        return 4;
    }
    return 0;
}

/* --- FMU state ------------------------------------------------------------------------------ */

/* A state: the model's struct, then the instance's time (FMI 3.0's independent variable: the
   facade saves it with its core's state). */
#define STATE_SIZE (MODEL.size + sizeof(double))

void *state_get(const Instance *instance) {
    void *copy = malloc(STATE_SIZE);
    if (!copy) return NULL;
    memcpy(copy, instance->model, MODEL.size);
    memcpy((char *)copy + MODEL.size, &instance->time, sizeof(double));
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) {
            char **place = (char **)((char *)copy + v->offset);
            *place = copy_text(*place ? *place : "");
        }
    }
    return copy;
}

void state_set(Instance *instance, const void *state) {
    free_strings(instance->model);
    memcpy(instance->model, state, MODEL.size);
    memcpy(&instance->time, (const char *)state + MODEL.size, sizeof(double));
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) {
            char **place = string_at(instance, v);
            *place = copy_text(*place ? *place : "");
        }
    }
}

void state_free(void *state) {
    if (!state) return;
    free_strings(state);
    free(state);
}

/* Serialized: the state's bytes, then each string with its terminating zero, in table order. */
size_t state_serialized_size(const void *state) {
    size_t size = STATE_SIZE;
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) size += strlen(*(char *const *)((const char *)state + v->offset)) + 1;
    }
    return size;
}

void state_serialize(const void *state, unsigned char *bytes) {
    memcpy(bytes, state, STATE_SIZE);
    size_t at = STATE_SIZE;
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) {
            const char *text = *(char *const *)((const char *)state + v->offset);
            size_t n = strlen(text) + 1;
            memcpy(bytes + at, text, n);
            memset(bytes + v->offset, 0, sizeof(char *)); /* no pointer in the bytes */
            at += n;
        }
    }
}

void *state_deserialize(const unsigned char *bytes, size_t size) {
    if (size < STATE_SIZE) return NULL;
    void *state = malloc(STATE_SIZE);
    if (!state) return NULL;
    memcpy(state, bytes, STATE_SIZE);
    size_t at = STATE_SIZE;
    for (size_t i = 0; i < MODEL.n_variables; i++) {
        const Variable *v = &MODEL.variables[i];
        if (v->kind == KIND_STRING) {
            const char *text = (const char *)bytes + at;
            size_t n = strnlen(text, size - at);
            char **place = (char **)((char *)state + v->offset);
            *place = NULL;
            if (at + n >= size) {
                free_strings(state);
                free(state);
                return NULL;
            }
            *place = copy_text(text);
            at += n + 1;
        }
    }
    return state;
}
