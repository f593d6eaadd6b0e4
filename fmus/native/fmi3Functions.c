/*
 * The FMI 3.0 co-simulation functions of every native model: the twin of the PythonFMU3 FMUs
 * (fmus/fmi3/facade.py over the FMI 2.0 slave), over the same life cycle as the FMI 2.0 glue
 * (glue.c). The variables are the FMI 2.0 ones, one value reference up: 0 is "time", the
 * independent variable (the start time at initialization, then the end of each step). Float64,
 * Int32, Boolean and String values; every other type, Model Exchange and Scheduled Execution are
 * not these FMUs' (fmi3Error).
 *
 * Clocks. A model that samples on a grid (Model.clock_interval: the servo, the trajectory
 * generator) has an input clock, the last value reference (after every variable), periodic with
 * the interval of its sample time (intervalVariability "fixed": fmi3GetIntervalDecimal tells it
 * after initialization). Instantiated with eventModeUsed, the FMU is in event mode after
 * fmi3ExitInitializationMode; the importer ticks the clock at each t_k = start + k * interval
 * (fmi3SetClock in event mode, then fmi3UpdateDiscreteStates), and the tick is the model's step
 * from t_k over one interval: the servo samples its inputs and updates its outputs, the
 * trajectory generator takes its checks of t_k and publishes the sample of t_(k+1), the step the
 * FMI 2.0 loop makes at h = T. A doStep between ticks changes no output (they hold). Without
 * event mode the FMU behaves as the FMI 2.0 one at any communication step.
 *
 * FMI headers: fmpy's (fmpy/c-code), given to the compiler at build time.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "glue.h"
#include "slave_support.h"

#define TIME_REFERENCE 0u

static void log_to_host(const Context *context, int status, const char *category, const char *message) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)context->logger;
    if (logger) logger(context->environment, (fmi3Status)status, category, message);
}

#define INSTANCE(c) ((Instance *)(c))
#define CHECK(c) \
    if (!(c)) return fmi3Error

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

FMI3_Export fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                                           const fmi3String categories[]) {
    CHECK(c);
    instance_set_debug_logging(INSTANCE(c), loggingOn, nCategories, categories);
    return fmi3OK;
}

FMI3_Export fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU is for co-simulation only");
    (void)instanceName;
    return NULL;
}

/* The value reference of the input clock (a model with Model.clock_interval): after every variable.
   A build with ROBOTRACK_CLOCKS=0 has no clock and no event mode (its model description neither). */
#ifndef ROBOTRACK_CLOCKS
#define ROBOTRACK_CLOCKS 1
#endif
#define CLOCK_REFERENCE ((fmi3ValueReference)(MODEL.n_variables + 1))
#define HAS_CLOCK (ROBOTRACK_CLOCKS && MODEL.clock_interval != NULL)

/* An error the importer made, said through its logger (FMI 3.0: an fmi3Error comes with a message). */
static fmi3Status refuse(Instance *instance, const char *function, const char *why) {
    model_log(&instance->context, 3, "%s: %s: %s", instance->context.instance_name, function, why);
    return fmi3Error;
}

#define NO_EVENT_MODE "instantiated without eventModeUsed: no event mode"

/* Event mode's calls: an instance with a clock takes them; one instantiated with eventModeUsed
   but without a clock has nothing to do in them (OK); one instantiated without is refused. */
#define IN_EVENT_MODE(instance, function)                                              \
    if (!(instance)->event_mode) {                                                     \
        return (instance)->event_mode_used ? fmi3OK : refuse(instance, function, NO_EVENT_MODE); \
    }

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables, (void)nRequiredIntermediateVariables, (void)intermediateUpdate;
    Instance *instance = instance_new(instanceName, instanceEnvironment, (void *)logMessage, log_to_host, loggingOn);
    if (instance) {
        instance->event_mode = eventModeUsed && HAS_CLOCK;
        instance->event_mode_used = eventModeUsed;
    }
    if (instance && eventModeUsed && !HAS_CLOCK) {
        model_log(&instance->context, 1,
                  "%s: instantiated with eventModeUsed, but this FMU has no event mode (hasEventMode is false): "
                  "it has no clock and no discrete state to update, so its event mode does nothing and every "
                  "doStep is as without event mode",
                  instance->context.instance_name);
    }
    return instance;
}

FMI3_Export fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU is for co-simulation only");
    return NULL;
}

FMI3_Export void fmi3FreeInstance(fmi3Instance c) { instance_free(INSTANCE(c)); }

/* The facade: the core's start time is the start time (PythonFMU3's binary drops it: the FMUs'
   loader passes it as "time"; here it is given). */
FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                                   fmi3Float64 tolerance, fmi3Float64 startTime,
                                                   fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    CHECK(c);
    instance_setup_experiment(INSTANCE(c), startTime);
    INSTANCE(c)->start_checked = 0;
    return (fmi3Status)instance_enter_initialization(INSTANCE(c));
}

FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    CHECK(c);
    return (fmi3Status)instance_exit_initialization(INSTANCE(c));
}

FMI3_Export fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    CHECK(c);
    IN_EVENT_MODE(INSTANCE(c), "fmi3EnterEventMode");
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3Terminate(fmi3Instance c) {
    CHECK(c);
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3Reset(fmi3Instance c) {
    CHECK(c);
    instance_reset(INSTANCE(c));
    return fmi3OK;
}

/* The variables of value references of one kind ("time" is Float64): 0 if one is not, said
   through the logger (the first such value reference, and what it is). */
static int lookup(Instance *instance, const char *function, const fmi3ValueReference vr[], size_t nvr,
                  size_t nValues, Kind kind, const Variable **found) {
    static const char *const KINDS[] = {"Float64", "Int32", "Boolean", "String"};
    if (nvr != nValues) { /* scalars only */
        refuse(instance, function, "nValues differs from nValueReferences: these FMUs have scalar variables only");
        return 0;
    }
    for (size_t i = 0; i < nvr; i++) {
        found[i] = NULL;
        if (kind == KIND_REAL && vr[i] == TIME_REFERENCE) continue;
        found[i] = variable_of(vr[i], 3);
        if (!found[i] || found[i]->kind != kind) {
            char why[256];
            if (HAS_CLOCK && vr[i] == CLOCK_REFERENCE) {
                snprintf(why, sizeof why, "value reference %u is sample_clock, a Clock (fmi3GetClock, fmi3SetClock)",
                         (unsigned)vr[i]);
            } else if (found[i]) {
                snprintf(why, sizeof why, "value reference %u is %s, not a %s variable", (unsigned)vr[i],
                         found[i]->name, KINDS[kind]);
            } else {
                snprintf(why, sizeof why, "value reference %u is no variable of this FMU", (unsigned)vr[i]);
            }
            refuse(instance, function, why);
            return 0;
        }
    }
    return 1;
}

#define LOOKUP(kind)                                                                   \
    CHECK(c);                                                                          \
    if (nvr > 0 && !vr) return fmi3Error;                                              \
    const Variable *stack[64];                                                         \
    const Variable **variables = nvr <= 64 ? stack : malloc(nvr * sizeof *variables);  \
    if (!variables) return fmi3Error;                                                  \
    int known = lookup(INSTANCE(c), __func__, vr, nvr, nValues, kind, variables);

#define DONE                                         \
    if (variables != stack) free((void *)variables); \
    return known ? fmi3OK : fmi3Error

FMI3_Export fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 values[], size_t nValues) {
    LOOKUP(KIND_REAL)
    if (known) {
        instance_initial(INSTANCE(c));
        for (size_t i = 0; i < nvr; i++)
            values[i] = variables[i] ? *real_at(INSTANCE(c), variables[i]) : INSTANCE(c)->time;
    }
    DONE;
}

FMI3_Export fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                                    size_t nValues) {
    LOOKUP(KIND_INTEGER)
    if (known) {
        instance_initial(INSTANCE(c));
        for (size_t i = 0; i < nvr; i++) values[i] = *int_at(INSTANCE(c), variables[i]);
    }
    DONE;
}

FMI3_Export fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Boolean values[], size_t nValues) {
    LOOKUP(KIND_BOOLEAN)
    if (known) {
        instance_initial(INSTANCE(c));
        for (size_t i = 0; i < nvr; i++) values[i] = *int_at(INSTANCE(c), variables[i]) != 0;
    }
    DONE;
}

FMI3_Export fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3String values[],
                                     size_t nValues) {
    LOOKUP(KIND_STRING)
    if (known) {
        for (size_t i = 0; i < nvr; i++) values[i] = *string_at(INSTANCE(c), variables[i]);
    }
    DONE;
}

FMI3_Export fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 values[], size_t nValues) {
    LOOKUP(KIND_REAL)
    for (size_t i = 0; known && i < nvr; i++) {
        if (variables[i]) {
            *real_at(INSTANCE(c), variables[i]) = values[i];
        } else {
            INSTANCE(c)->time = values[i]; /* the facade's time has a setter */
        }
    }
    DONE;
}

FMI3_Export fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 values[], size_t nValues) {
    LOOKUP(KIND_INTEGER)
    for (size_t i = 0; known && i < nvr; i++) *int_at(INSTANCE(c), variables[i]) = values[i];
    DONE;
}

FMI3_Export fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Boolean values[], size_t nValues) {
    LOOKUP(KIND_BOOLEAN)
    for (size_t i = 0; known && i < nvr; i++) *int_at(INSTANCE(c), variables[i]) = values[i] ? 1 : 0;
    DONE;
}

FMI3_Export fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                     const fmi3String values[], size_t nValues) {
    LOOKUP(KIND_STRING)
    for (size_t i = 0; known && i < nvr; i++) known = set_string(INSTANCE(c), variables[i], values[i]);
    DONE;
}

/* The value types these FMUs have none of. */
#define NONE_OF(T)                                                                                              \
    FMI3_Export fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3##T values[], \
                                      size_t nValues) {                                                         \
        (void)c, (void)vr, (void)nvr, (void)values, (void)nValues;                                              \
        return fmi3Error;                                                                                       \
    }                                                                                                           \
    FMI3_Export fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,                \
                                      const fmi3##T values[], size_t nValues) {                                 \
        (void)c, (void)vr, (void)nvr, (void)values, (void)nValues;                                              \
        return fmi3Error;                                                                                       \
    }
NONE_OF(Float32)
NONE_OF(Int8)
NONE_OF(UInt8)
NONE_OF(Int16)
NONE_OF(UInt16)
NONE_OF(UInt32)
NONE_OF(Int64)
NONE_OF(UInt64)

FMI3_Export fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                                     fmi3Binary values[], size_t nValues) {
    (void)c, (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                     const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)c, (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    CHECK(c);
    for (size_t i = 0; i < nvr; i++) {
        if (!HAS_CLOCK || vr[i] != CLOCK_REFERENCE) return fmi3Error;
        values[i] = INSTANCE(c)->clock_active ? fmi3ClockActive : fmi3ClockInactive;
    }
    return fmi3OK;
}

/* The importer activates the input clock in event mode; the tick is made by fmi3UpdateDiscreteStates. */
FMI3_Export fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Clock values[]) {
    CHECK(c);
    if (!HAS_CLOCK) return refuse(INSTANCE(c), "fmi3SetClock", "this FMU has no clock");
    if (!INSTANCE(c)->event_mode) return refuse(INSTANCE(c), "fmi3SetClock", NO_EVENT_MODE);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != CLOCK_REFERENCE) return refuse(INSTANCE(c), "fmi3SetClock", "a value reference that is not sample_clock's");
        INSTANCE(c)->clock_active = INSTANCE(c)->clock_active || values[i];
    }
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)c, (void)vr, (void)n;
    return fmi3Error; /* the model description lists the dependencies */
}

FMI3_Export fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                                   size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                                   size_t elementIndicesOfIndependents[],
                                                   fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)c, (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    CHECK(c);
    if (!FMUState) return fmi3Error;
    void *state = state_get(INSTANCE(c));
    if (!state) return fmi3Error;
    state_free(*FMUState);
    *FMUState = state;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState) {
    CHECK(c);
    if (!FMUState) return fmi3Error;
    state_set(INSTANCE(c), FMUState);
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    CHECK(c);
    if (!FMUState) return fmi3Error;
    state_free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size) {
    CHECK(c);
    if (!FMUState || !size) return fmi3Error;
    *size = state_serialized_size(FMUState);
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                             size_t size) {
    CHECK(c);
    if (!FMUState || !serializedState || size < state_serialized_size(FMUState)) return fmi3Error;
    state_serialize(FMUState, serializedState);
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[], size_t size,
                                               fmi3FMUState *FMUState) {
    CHECK(c);
    if (!serializedState || !FMUState) return fmi3Error;
    void *state = state_deserialize(serializedState, size);
    if (!state) return fmi3Error;
    *FMUState = state;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)c, (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                                size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                                const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                                size_t nSensitivity) {
    (void)c, (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    (void)c;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    (void)c;
    return fmi3Error;
}

/* intervalVariability "fixed": the interval, the sample time, changed at its first report. */
FMI3_Export fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                              fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    CHECK(c);
    for (size_t i = 0; i < nvr; i++) {
        if (!HAS_CLOCK || vr[i] != CLOCK_REFERENCE) return fmi3Error;
        intervals[i] = MODEL.clock_interval(INSTANCE(c)->model);
        qualifiers[i] = INSTANCE(c)->interval_told ? fmi3IntervalUnchanged : fmi3IntervalChanged;
    }
    INSTANCE(c)->interval_told = 1;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                               fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                               fmi3IntervalQualifier qualifiers[]) {
    (void)c, (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                           fmi3Float64 shifts[]) {
    (void)c, (void)vr, (void)nvr, (void)shifts;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                            fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)c, (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                              const fmi3Float64 intervals[]) {
    (void)c, (void)vr, (void)nvr, (void)intervals;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                               const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)c, (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                           const fmi3Float64 shifts[]) {
    (void)c, (void)vr, (void)nvr, (void)shifts;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                            const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)c, (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    (void)c;
    return fmi3Error;
}

/* A tick of the input clock, if it was set: the model's step from now over one interval (its
   checks and samples of the FMI 2.0 step at h = T); the outputs are then the tick's. */
FMI3_Export fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                                fmi3Boolean *terminateSimulation,
                                                fmi3Boolean *nominalsOfContinuousStatesChanged,
                                                fmi3Boolean *valuesOfContinuousStatesChanged,
                                                fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    CHECK(c);
    Instance *instance = INSTANCE(c);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False; /* an input clock: the importer's to time */
    if (nextEventTime) *nextEventTime = 0.0;
    IN_EVENT_MODE(instance, "fmi3UpdateDiscreteStates");
    if (!instance->clock_active) return fmi3OK;
    instance->clock_active = 0;
    instance->start_checked = 1;
    instance->ticks += 1;
    int status = instance_step(instance, instance->time, MODEL.clock_interval(instance->model));
    return (fmi3Status)status;
}

FMI3_Export fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    (void)c;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)c, (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)c, (void)time;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[],
                                               size_t nContinuousStates) {
    (void)c, (void)continuousStates, (void)nContinuousStates;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                                         size_t nContinuousStates) {
    (void)c, (void)derivatives, (void)nContinuousStates;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[],
                                              size_t nEventIndicators) {
    (void)c, (void)eventIndicators, (void)nEventIndicators;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[],
                                               size_t nContinuousStates) {
    (void)c, (void)continuousStates, (void)nContinuousStates;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[],
                                                         size_t nContinuousStates) {
    (void)c, (void)nominals, (void)nContinuousStates;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    (void)c, (void)nEventIndicators;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    (void)c, (void)nContinuousStates;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    CHECK(c);
    IN_EVENT_MODE(INSTANCE(c), "fmi3EnterStepMode");
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                                const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)c, (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    return fmi3Error;
}

/* The facade's do_step: the first step must start at the start time; "time" is then its end. In
   event mode (a clocked model), a step only advances the time: the outputs change at ticks. */
FMI3_Export fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                                  fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                  fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                                  fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    Instance *instance = INSTANCE(c);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (instance->event_mode) {
        if (instance->failed) return fmi3Discard;
        double interval = MODEL.clock_interval(instance->model);
        double end = currentCommunicationPoint + communicationStepSize;
        double tick = instance->start_time + (double)instance->ticks * interval;
        fmi3Status status = fmi3OK;
        if (!instance->told_missed && end > tick + instant_tolerance(interval, currentCommunicationPoint, end)) {
            char from[64], to[64], at[64];
            instance->told_missed = 1;
            status = fmi3Warning;
            model_log(&instance->context, 1,
                      "%s: the step from t = %s s to %s s passes the tick of sample_clock at t = %s s, which "
                      "was not activated (fmi3SetClock in event mode, then fmi3UpdateDiscreteStates): the outputs "
                      "hold the last tick's values; an importer that does not tick input clocks should "
                      "instantiate without event mode, where every step samples (said once per instance)",
                      instance->context.instance_name, repr_float(currentCommunicationPoint, from, sizeof from),
                      repr_float(end, to, sizeof to), repr_float(tick, at, sizeof at));
        }
        instance->time = end;
        if (lastSuccessfulTime) *lastSuccessfulTime = instance->time;
        return status;
    }
    if (!instance->start_checked && !instance->failed) {
        instance->start_checked = 1;
        if (currentCommunicationPoint != instance->start_time) {
            char t[64], start[64];
            model_fail(&instance->context,
                       "the first doStep starts at t = %s s, not at the start time the FMU was initialized "
                       "with, %s s (FMI 3.0: the first step starts at startTime)",
                       repr_float(currentCommunicationPoint, t, sizeof t),
                       repr_float(instance->start_time, start, sizeof start));
            instance_failed(instance);
            if (lastSuccessfulTime) *lastSuccessfulTime = currentCommunicationPoint;
            return fmi3Fatal;
        }
    }
    int status = instance_step(instance, currentCommunicationPoint, communicationStepSize);
    if (status == 0) instance->time = currentCommunicationPoint + communicationStepSize;
    if (lastSuccessfulTime) *lastSuccessfulTime = instance->time;
    return (fmi3Status)status;
}

FMI3_Export fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                                  fmi3Float64 activationTime) {
    (void)c, (void)clockReference, (void)activationTime;
    return fmi3Error;
}
