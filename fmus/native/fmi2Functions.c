/*
 * The FMI 2.0 co-simulation functions of every native model (Reference-FMUs' src/fmi2Functions.c
 * in shape): each call checks the instance and the value references, then hands over to the
 * shared life cycle (glue.c) and the model (model.h). What pythonfmu's binary does for the Python
 * slaves, with the same statuses: a failure is fmi2Fatal, a step after one fmi2Discard, an
 * unknown value reference fmi2Error.
 *
 * FMI headers: fmpy's (fmpy/c-code), given to the compiler at build time.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "glue.h"

/* The host's logger takes a printf format: every '%' of the message doubled. */
static void log_to_host(const Context *context, int status, const char *category, const char *message) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)context->logger;
    if (!logger) return;
    size_t n = strlen(message);
    char *escaped = malloc(2 * n + 1);
    if (!escaped) return;
    size_t j = 0;
    for (size_t i = 0; i < n; i++) {
        escaped[j++] = message[i];
        if (message[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    logger(context->environment, context->instance_name, (fmi2Status)status, category, escaped);
    free(escaped);
}

#define INSTANCE(c) ((Instance *)(c))
#define CHECK(c) \
    if (!(c)) return fmi2Error

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                          fmi2Boolean loggingOn) {
    (void)fmuGUID, (void)fmuResourceLocation, (void)visible;
    if (!functions) return NULL;
    Instance *instance = instance_new(instanceName, functions->componentEnvironment, (void *)functions->logger,
                                      log_to_host, loggingOn);
    if (!instance) return NULL;
    if (fmuType != fmi2CoSimulation) {
        model_fail(&instance->context, "this FMU is for co-simulation only (no Model Exchange)");
        instance_free(instance);
        return NULL;
    }
    return instance;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) { instance_free(INSTANCE(c)); }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                           const fmi2String categories[]) {
    CHECK(c);
    instance_set_debug_logging(INSTANCE(c), loggingOn, nCategories, categories);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    CHECK(c);
    return (fmi2Status)instance_setup_experiment(INSTANCE(c), startTime);
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)instance_enter_initialization(INSTANCE(c));
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)instance_exit_initialization(INSTANCE(c));
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK(c);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    CHECK(c);
    instance_reset(INSTANCE(c));
    return fmi2OK;
}

/* The variable of each value reference, of the given kind; NULL if one is not. */
static int lookup(const fmi2ValueReference vr[], size_t nvr, Kind kind, const Variable **found) {
    for (size_t i = 0; i < nvr; i++) {
        found[i] = variable_of(vr[i], 2);
        if (!found[i] || found[i]->kind != kind) return 0;
    }
    return 1;
}

#define LOOKUP(kind)                                                  \
    CHECK(c);                                                         \
    if (nvr > 0 && !vr) return fmi2Error;                             \
    const Variable *stack[64];                                        \
    const Variable **variables = nvr <= 64 ? stack : malloc(nvr * sizeof *variables); \
    if (!variables) return fmi2Error;                                 \
    int known = lookup(vr, nvr, kind, variables);

#define DONE                                      \
    if (variables != stack) free((void *)variables); \
    return known ? fmi2OK : fmi2Error

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    LOOKUP(KIND_REAL)
    if (known) {
        instance_initial(INSTANCE(c));
        for (size_t i = 0; i < nvr; i++) value[i] = *real_at(INSTANCE(c), variables[i]);
    }
    DONE;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[]) {
    LOOKUP(KIND_INTEGER)
    if (known) {
        instance_initial(INSTANCE(c));
        for (size_t i = 0; i < nvr; i++) value[i] = *int_at(INSTANCE(c), variables[i]);
    }
    DONE;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[]) {
    LOOKUP(KIND_BOOLEAN)
    if (known) {
        instance_initial(INSTANCE(c));
        for (size_t i = 0; i < nvr; i++) value[i] = *int_at(INSTANCE(c), variables[i]) ? fmi2True : fmi2False;
    }
    DONE;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[]) {
    LOOKUP(KIND_STRING)
    if (known) {
        for (size_t i = 0; i < nvr; i++) value[i] = *string_at(INSTANCE(c), variables[i]);
    }
    DONE;
}

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[]) {
    LOOKUP(KIND_REAL)
    if (known) {
        for (size_t i = 0; i < nvr; i++) *real_at(INSTANCE(c), variables[i]) = value[i];
    }
    DONE;
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[]) {
    LOOKUP(KIND_INTEGER)
    if (known) {
        for (size_t i = 0; i < nvr; i++) *int_at(INSTANCE(c), variables[i]) = value[i];
    }
    DONE;
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[]) {
    LOOKUP(KIND_BOOLEAN)
    if (known) {
        for (size_t i = 0; i < nvr; i++) *int_at(INSTANCE(c), variables[i]) = value[i] != fmi2False;
    }
    DONE;
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[]) {
    LOOKUP(KIND_STRING)
    for (size_t i = 0; known && i < nvr; i++) known = set_string(INSTANCE(c), variables[i], value[i]);
    DONE;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c);
    if (!FMUstate) return fmi2Error;
    void *state = state_get(INSTANCE(c));
    if (!state) return fmi2Error;
    state_free(*FMUstate);
    *FMUstate = state;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK(c);
    if (!FMUstate) return fmi2Error;
    state_set(INSTANCE(c), FMUstate);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c);
    if (!FMUstate) return fmi2Error;
    state_free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    CHECK(c);
    if (!FMUstate || !size) return fmi2Error;
    *size = state_serialized_size(FMUstate);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size) {
    CHECK(c);
    if (!FMUstate || !serializedState || size < state_serialized_size(FMUstate)) return fmi2Error;
    state_serialize(FMUstate, (unsigned char *)serializedState);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate) {
    CHECK(c);
    if (!serializedState || !FMUstate) return fmi2Error;
    void *state = state_deserialize((const unsigned char *)serializedState, size);
    if (!state) return fmi2Error;
    *FMUstate = state;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)c, (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return fmi2Error; /* providesDirectionalDerivative is false */
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    (void)c, (void)vr, (void)nvr, (void)order, (void)value;
    return fmi2Error; /* canInterpolateInputs is false */
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    (void)c, (void)vr, (void)nvr, (void)order, (void)value;
    return fmi2Error; /* maxOutputDerivativeOrder is 0 */
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    return (fmi2Status)instance_step(INSTANCE(c), currentCommunicationPoint, communicationStepSize);
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) {
    (void)c;
    return fmi2Error; /* doStep never runs asynchronously */
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
