/*
 * The native models' interface: between the FMI glue (fmi2Functions.c, fmi3Functions.c), which
 * knows FMI, and one model (track_plant.c, servo_chain.c, ...), which knows physics. It is what
 * fmus/slave_support.py's RobotrackSlave is to a Python slave, and the C twins keep its life
 * cycle exactly:
 *
 * - instantiation: Model.defaults sets every variable to the Python slave's start value and the
 *   internal state to what the slave's __init__ sets (fmi2Reset does it again);
 * - initialization mode: parameters and inputs are set; an output read in it is computed from the
 *   parameters set so far (Model.start, when Model.problems finds none: RobotrackSlave._initial);
 * - exit initialization mode: Model.problems lists every bad parameter; if any, each is logged
 *   as an error and the instance fails; else Model.start sets the state;
 * - step mode: Model.step advances from t by h;
 * - failure (model_fail): the message is logged as an error ("<instance>: <message>"), every Real
 *   output is set to NaN, the call returns fmi2Fatal and every later step fmi2Discard;
 * - FMI 3.0 with event mode, a model that has a clock (Model.clock_interval): the importer ticks
 *   the clock at t_k = start + k * interval; the tick is the step Model.step(t_k, interval) the
 *   FMI 2.0 loop makes at h = T, and a doStep between ticks changes no output.
 *
 * A model's struct begins with its variables, the struct <Model>Variables that the build
 * generates from the Python slave (<model>_variables.h: one field per registered variable, in the
 * slave's order, with its start value), followed by the internal state of the slave's
 * internal_state. The glue reads and writes the variables through the generated table (offsets
 * into the struct), owns the String variables (char *, copied on every set), and saves the FMU
 * state as a copy of the whole struct.
 *
 * Units: SI, as at the FMUs' ports. No global state: everything lives in the instance's struct.
 */
#ifndef ROBOTRACK_NATIVE_MODEL_H
#define ROBOTRACK_NATIVE_MODEL_H

#include <stddef.h>

#if defined(__GNUC__) || defined(__clang__)
#define PRINTF_LIKE(string, first) __attribute__((format(printf, string, first)))
#else
#define PRINTF_LIKE(string, first)
#endif

typedef enum { KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KIND_STRING } Kind;
typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT } Causality;

/* One registered variable: its value is a double (Real), an int (Integer; Boolean 0 or 1) or a
   char * (String) at `offset` in the model's struct. */
typedef struct {
    const char *name;
    unsigned int fmi2_reference; /* the FMI 2.0 FMU's value reference (pythonfmu's order) */
    unsigned int fmi3_reference; /* the FMI 3.0 twin's (the facade's "time" is 0: one more) */
    Kind kind;
    Causality causality;
    size_t offset;
} Variable;

/* The glue's context of a call: the instance's name and its logger. */
typedef struct Context Context;

/* RobotrackSlave.log: a message through the host's logger with an FMI status (0 OK,
   1 Warning, 3 Error), category logStatus<Status> (logAll for OK), as pythonfmu sends it. */
void model_log(Context *context, int status, const char *format, ...) PRINTF_LIKE(3, 4);

/* RobotrackSlave.fail: "<instance>: <message>" logged as an error. The model function returns
   MODEL_FAILED after it; the glue sets the Real outputs to NaN and latches the failure. */
void model_fail(Context *context, const char *format, ...) PRINTF_LIKE(2, 3);

const char *model_instance_name(const Context *context);

/* The messages of Model.problems (RobotrackSlave.problems' list, without the empty ones). */
#define MAX_PROBLEMS 256
#define MAX_MESSAGE 512
typedef struct {
    int count;
    char text[MAX_PROBLEMS][MAX_MESSAGE];
} Problems;

void add_problem(Problems *problems, const char *format, ...) PRINTF_LIKE(2, 3);

typedef enum { MODEL_OK = 0, MODEL_FAILED = 1 } ModelStatus;

typedef struct {
    const char *identifier;
    size_t size;                 /* of the model's struct */
    const Variable *variables;   /* the generated table, in value-reference order */
    size_t n_variables;
    void (*defaults)(void *model);                                 /* __init__ */
    void (*setup_experiment)(void *model, double start_time);      /* setup_experiment */
    void (*problems)(const void *model, Problems *problems);       /* problems */
    ModelStatus (*start)(void *model, Context *context);           /* start */
    ModelStatus (*step)(void *model, Context *context, double current_time, double step_size); /* step */
    /* FMI 3.0 clocks (fmi3Functions.c): a model that samples on a grid gives its interval, the
       period of its input clock (NULL: no clock). In event mode each tick at t_k is the model's
       step(t_k, interval), and a doStep between ticks leaves its outputs as they are. */
    double (*clock_interval)(const void *model);
} Model;

/* The model of this binary (each model file defines it). */
extern const Model MODEL;

#endif
