/*
 * fmi2_host: a small FMI 2.0 co-simulation master in C, the "non-Python host" of
 * tests/test_third_party.py. It loads each FMU's shared library with dlopen, calls the FMI C
 * API directly and steps the components Gauss-Seidel in the given order (each one takes the
 * newest outputs of its sources, then steps), at a fixed step h with t = k*h from an integer
 * counter. It writes the recorded variables as CSV.
 *
 * Built by the test with the system compiler against the FMI 2.0 headers that fmpy ships:
 *     cc -I <fmpy>/c-code fmi2_host.c -ldl -o fmi2_host
 * Run as any C host runs (robotrack's FMUs find their Python themselves, fmus/loader.c):
 *     ./fmi2_host CONFIG OUTPUT.csv [--exit-normally]
 *
 * CONFIG, one item a line (names without spaces; values in C's strtod/strtol syntax):
 *     fmu NAME UNZIPDIR MODEL_IDENTIFIER GUID
 *     real NAME VR VALUE | integer NAME VR VALUE | boolean NAME VR 0/1 | string NAME VR VALUE
 *     connect real|integer SOURCE_NAME SOURCE_VR TARGET_NAME TARGET_VR
 *     record real|integer NAME VR LABEL
 *     order NAME...
 *     experiment STEP_SIZE N_STEPS
 *     points FILE          (optional: the communication points t_0 .. t_n, one a line, for a
 *                           variable step; they replace the experiment's grid)
 *
 * After the CSV is written and closed, the instances are terminated and freed, and the
 * program leaves with _exit(0): the embedded Python interpreter of pythonfmu can abort in its
 * exit handlers (SPEC section 6). --exit-normally returns from main instead, to observe that.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MAX_FMUS 16
#define MAX_ITEMS 256
#define MAX_TEXT 1024

typedef struct {
    char name[MAX_TEXT];
    void *library;
    fmi2Component component;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2GetIntegerTYPE *getInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2DoStepTYPE *doStep;
} Fmu;

typedef struct { int fmu; char type; fmi2ValueReference vr; char text[MAX_TEXT]; } Start;
typedef struct { char type; int source; fmi2ValueReference source_vr; int target; fmi2ValueReference target_vr; } Link;
typedef struct { char type; int fmu; fmi2ValueReference vr; char label[MAX_TEXT]; } Record;

static Fmu fmus[MAX_FMUS];
static int n_fmus = 0;
static Start starts[MAX_ITEMS];
static int n_starts = 0;
static Link links[MAX_ITEMS];
static int n_links = 0;
static Record records[MAX_ITEMS];
static int n_records = 0;
static int order[MAX_FMUS];
static int n_order = 0;
static double *points = NULL; /* variable communication points, or NULL for t = k*h */

static void fail(const char *format, ...);

/* Read the communication points of a variable-step run; return how many steps they make. */
static long read_points(const char *path) {
    FILE *file = fopen(path, "r");
    long n = 0, size = 1024;
    double value;
    if (!file) fail("cannot open %s", path);
    points = malloc(size * sizeof *points);
    while (fscanf(file, "%lf", &value) == 1) {
        if (n == size) points = realloc(points, (size *= 2) * sizeof *points);
        if (!points) fail("out of memory");
        if (n > 0 && !(value > points[n - 1])) fail("%s: the points must increase", path);
        points[n++] = value;
    }
    fclose(file);
    if (n < 2 || points[0] != 0.0) fail("%s: at least two points, the first 0", path);
    return n - 1;
}

static void fail(const char *format, ...) {
    va_list args;
    va_start(args, format);
    fprintf(stderr, "fmi2_host: ");
    vfprintf(stderr, format, args);
    fprintf(stderr, "\n");
    va_end(args);
    fflush(stderr);
    _exit(2);
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    (void)category;
    fprintf(stderr, "[%s] status %d: %s\n", instance ? instance : "?", (int)status, message ? message : "");
}

static int find_fmu(const char *name) {
    for (int i = 0; i < n_fmus; i++) {
        if (strcmp(fmus[i].name, name) == 0) return i;
    }
    fail("unknown FMU instance '%s'", name);
    return -1;
}

static void *symbol(Fmu *fmu, const char *name) {
    void *address = dlsym(fmu->library, name);
    if (!address) fail("%s: no symbol %s: %s", fmu->name, name, dlerror());
    return address;
}

static void check(fmi2Status status, const Fmu *fmu, const char *call, double time) {
    if (status != fmi2OK) fail("%s: %s at t = %.17g s returned status %d", fmu->name, call, time, (int)status);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void load(const char *name, const char *unzipdir, const char *identifier, const char *guid, double stop) {
    if (n_fmus == MAX_FMUS) fail("too many FMUs");
    Fmu *fmu = &fmus[n_fmus++];
    char path[3 * MAX_TEXT], resources[3 * MAX_TEXT];
    snprintf(fmu->name, sizeof fmu->name, "%s", name);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", unzipdir, identifier);
    fmu->library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!fmu->library) fail("cannot load %s: %s", path, dlerror());
    fmu->instantiate = (fmi2InstantiateTYPE *)symbol(fmu, "fmi2Instantiate");
    fmu->setupExperiment = (fmi2SetupExperimentTYPE *)symbol(fmu, "fmi2SetupExperiment");
    fmu->enterInitializationMode = (fmi2EnterInitializationModeTYPE *)symbol(fmu, "fmi2EnterInitializationMode");
    fmu->exitInitializationMode = (fmi2ExitInitializationModeTYPE *)symbol(fmu, "fmi2ExitInitializationMode");
    fmu->terminate = (fmi2TerminateTYPE *)symbol(fmu, "fmi2Terminate");
    fmu->freeInstance = (fmi2FreeInstanceTYPE *)symbol(fmu, "fmi2FreeInstance");
    fmu->setReal = (fmi2SetRealTYPE *)symbol(fmu, "fmi2SetReal");
    fmu->getReal = (fmi2GetRealTYPE *)symbol(fmu, "fmi2GetReal");
    fmu->setInteger = (fmi2SetIntegerTYPE *)symbol(fmu, "fmi2SetInteger");
    fmu->getInteger = (fmi2GetIntegerTYPE *)symbol(fmu, "fmi2GetInteger");
    fmu->setBoolean = (fmi2SetBooleanTYPE *)symbol(fmu, "fmi2SetBoolean");
    fmu->setString = (fmi2SetStringTYPE *)symbol(fmu, "fmi2SetString");
    fmu->doStep = (fmi2DoStepTYPE *)symbol(fmu, "fmi2DoStep");
    snprintf(resources, sizeof resources, "file://%s/resources", unzipdir);
    fmu->component = fmu->instantiate(name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2True);
    if (!fmu->component) fail("%s: fmi2Instantiate returned NULL", name);
    check(fmu->setupExperiment(fmu->component, fmi2False, 0.0, 0.0, fmi2True, stop), fmu, "fmi2SetupExperiment", 0.0);
}

/* Copy every connection that ends at FMU `target` from its source's current output. */
static void set_inputs(int target, double time) {
    for (int i = 0; i < n_links; i++) {
        const Link *link = &links[i];
        if (link->target != target) continue;
        Fmu *source = &fmus[link->source], *dest = &fmus[link->target];
        if (link->type == 'r') {
            fmi2Real value;
            check(source->getReal(source->component, &link->source_vr, 1, &value), source, "fmi2GetReal", time);
            check(dest->setReal(dest->component, &link->target_vr, 1, &value), dest, "fmi2SetReal", time);
        } else {
            fmi2Integer value;
            check(source->getInteger(source->component, &link->source_vr, 1, &value), source, "fmi2GetInteger", time);
            check(dest->setInteger(dest->component, &link->target_vr, 1, &value), dest, "fmi2SetInteger", time);
        }
    }
}

static void record(FILE *out, double time) {
    fprintf(out, "%.17g", time);
    for (int i = 0; i < n_records; i++) {
        Fmu *fmu = &fmus[records[i].fmu];
        if (records[i].type == 'r') {
            fmi2Real value;
            check(fmu->getReal(fmu->component, &records[i].vr, 1, &value), fmu, "fmi2GetReal", time);
            fprintf(out, ",%.17g", value);
        } else {
            fmi2Integer value;
            check(fmu->getInteger(fmu->component, &records[i].vr, 1, &value), fmu, "fmi2GetInteger", time);
            fprintf(out, ",%d", (int)value);
        }
    }
    fprintf(out, "\n");
}

int main(int argc, char **argv) {
    if (argc < 3) fail("usage: fmi2_host CONFIG OUTPUT.csv [--exit-normally]");
    int exit_normally = argc > 3 && strcmp(argv[3], "--exit-normally") == 0;
    FILE *config = fopen(argv[1], "r");
    if (!config) fail("cannot open %s", argv[1]);
    double h = 0.0;
    long n_steps = 0;
    char line[4 * MAX_TEXT];
    /* first pass: the experiment (the stop time is needed at instantiation) */
    while (fgets(line, sizeof line, config)) {
        char file[MAX_TEXT];
        sscanf(line, "experiment %lf %ld", &h, &n_steps);
        if (sscanf(line, "points %1023s", file) == 1) n_steps = read_points(file);
    }
    if ((h <= 0.0 && !points) || n_steps <= 0) fail("%s: no valid 'experiment STEP_SIZE N_STEPS' line", argv[1]);
    double stop = points ? points[n_steps] : n_steps * h;
    rewind(config);
    while (fgets(line, sizeof line, config)) {
        char a[MAX_TEXT], b[MAX_TEXT], c[MAX_TEXT], d[MAX_TEXT], e[MAX_TEXT];
        unsigned vr, vr2;
        if (sscanf(line, "fmu %1023s %1023s %1023s %1023s", a, b, c, d) == 4) {
            load(a, b, c, d, stop);
        } else if (sscanf(line, "connect %1023s %1023s %u %1023s %u", a, b, &vr, c, &vr2) == 5) {
            if (n_links == MAX_ITEMS) fail("too many connections");
            links[n_links++] = (Link){a[0], find_fmu(b), vr, find_fmu(c), vr2};
        } else if (sscanf(line, "record %1023s %1023s %u %1023s", a, b, &vr, c) == 4) {
            if (n_records == MAX_ITEMS) fail("too many records");
            Record *r = &records[n_records++];
            r->type = a[0];
            r->fmu = find_fmu(b);
            r->vr = vr;
            snprintf(r->label, sizeof r->label, "%s", c);
        } else if (strncmp(line, "order", 5) == 0) {
            char *token = strtok(line + 5, " \t\r\n");
            while (token && n_order < MAX_FMUS) {
                order[n_order++] = find_fmu(token);
                token = strtok(NULL, " \t\r\n");
            }
        } else if (sscanf(line, "%1023s %1023s %u %1023s", a, b, &vr, e) == 4 &&
                   (!strcmp(a, "real") || !strcmp(a, "integer") || !strcmp(a, "boolean") || !strcmp(a, "string"))) {
            if (n_starts == MAX_ITEMS) fail("too many start values");
            Start *s = &starts[n_starts++];
            s->type = a[0];
            s->fmu = find_fmu(b);
            s->vr = vr;
            snprintf(s->text, sizeof s->text, "%s", e);
        }
    }
    fclose(config);
    if (n_order != n_fmus) fail("the 'order' line must list each of the %d FMUs once", n_fmus);

    for (int i = 0; i < n_fmus; i++) {
        Fmu *fmu = &fmus[i];
        check(fmu->enterInitializationMode(fmu->component), fmu, "fmi2EnterInitializationMode", 0.0);
        for (int j = 0; j < n_starts; j++) {
            const Start *s = &starts[j];
            if (s->fmu != i) continue;
            fmi2Status status;
            if (s->type == 'r') {
                fmi2Real value = strtod(s->text, NULL);
                status = fmu->setReal(fmu->component, &s->vr, 1, &value);
            } else if (s->type == 'i') {
                fmi2Integer value = (fmi2Integer)strtol(s->text, NULL, 10);
                status = fmu->setInteger(fmu->component, &s->vr, 1, &value);
            } else if (s->type == 'b') {
                fmi2Boolean value = strtol(s->text, NULL, 10) ? fmi2True : fmi2False;
                status = fmu->setBoolean(fmu->component, &s->vr, 1, &value);
            } else {
                fmi2String value = s->text;
                status = fmu->setString(fmu->component, &s->vr, 1, &value);
            }
            check(status, fmu, "fmi2Set (start value)", 0.0);
        }
    }
    for (int i = 0; i < n_order; i++) {
        set_inputs(order[i], 0.0);
        check(fmus[order[i]].exitInitializationMode(fmus[order[i]].component), &fmus[order[i]],
              "fmi2ExitInitializationMode", 0.0);
    }

    FILE *out = fopen(argv[2], "w");
    if (!out) fail("cannot write %s", argv[2]);
    fprintf(out, "time");
    for (int i = 0; i < n_records; i++) fprintf(out, ",%s", records[i].label);
    fprintf(out, "\n");
    record(out, 0.0);
    for (long k = 0; k < n_steps; k++) {
        double t = points ? points[k] : k * h;
        double end = points ? points[k + 1] : (k + 1) * h;
        double step = points ? end - t : h;
        for (int i = 0; i < n_order; i++) {
            Fmu *fmu = &fmus[order[i]];
            set_inputs(order[i], t);
            check(fmu->doStep(fmu->component, t, step, fmi2True), fmu, "fmi2DoStep", t);
        }
        record(out, end);
    }
    if (fclose(out) != 0) fail("cannot close %s", argv[2]);

    for (int i = 0; i < n_fmus; i++) {
        check(fmus[i].terminate(fmus[i].component), &fmus[i], "fmi2Terminate", stop);
        fmus[i].freeInstance(fmus[i].component);
    }
    printf("fmi2_host: %ld steps to %.17g s, %d FMUs, results in %s\n", n_steps, stop, n_fmus, argv[2]);
    free(points);
    fflush(stdout);
    if (exit_normally) return 0;
    _exit(0);
}
