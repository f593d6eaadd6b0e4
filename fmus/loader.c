/*
 * The binary of robotrack's pythonfmu FMUs: it finds a Python for PythonFMU's binary, then hands
 * every FMI call to it.
 *
 * PythonFMU's binary (binaries/<platform>/<Model>.pythonfmu.so in the FMU) runs the slave in
 * Python, but it does not link libpython: it needs Python's symbols in the process's global scope
 * before it is loaded, and so do Python's own extension modules (math, ...). A Python host has
 * them; a C or C++ host (the Ecos command line, fmusim, a GUI tool) has not, and there the plain
 * binary cannot load or crashes. This loader is the FMU's binary (binaries/<platform>/<Model>.so,
 * the name the model description gives). At the first instantiation it makes a Python's symbols
 * global, in this order, then loads PythonFMU's binary beside it and forwards every call:
 *
 *   1. an interpreter already in the process (a Python host: fmpy, libcosimpy, a python3 linked
 *      statically, or any library of the process named libpython3*): used as it is, nothing
 *      loaded, never a second interpreter in one process;
 *   2. the shared library named by the environment variable ROBOTRACK_LIBPYTHON; when it is set,
 *      it is the only library tried;
 *   3. the shared library of the Python that built the FMU, recorded in resources/libpython.txt;
 *   4. libpython3.X.so.1.0 of each supported Python (3.14 down to 3.11) on the loader's path
 *      (LD_LIBRARY_PATH, the ld.so cache, the system's library folders).
 *
 * A library it loads (2 to 4) must have its standard library beside it (lib/python3.X/os.py up to
 * two folders above it) unless PYTHONHOME is set; the loader then starts that Python itself
 * without signal handlers (Ctrl-C stays the host's), its home set to that folder, releases the
 * GIL, and never finalizes it (PythonFMU's binary starts Python only where none was started).
 * The slave's Python code (pythonfmu's package included) is in the FMU's resources/.
 *
 * No Python found, or one that cannot start the slave: fmi2Instantiate (fmi3Instantiate...)
 * returns NULL after one message through the host's logger that lists what was tried and how to
 * point the FMU at a Python. Every other function given a NULL instance returns an error, never
 * crashes (a host that ignores the NULL, such as Ecos, then fails its next call).
 *
 * FMI 3.0 only: PythonFMU3's fmi3EnterInitializationMode drops the start time. The loader gives it
 * to the slave first, as the value of the independent variable "time" (value reference 0), which
 * the slave (fmus/fmi3/facade.py) takes as the start time while it is being initialized.
 *
 * Built by orchestrator.builder.build with the system's C compiler against the FMI headers of the
 * installed fmpy package (fmpy/c-code), once per FMI version:
 *     cc -shared -fPIC -O2 -fvisibility=hidden -DROBOTRACK_FMI_VERSION=2 -I <fmpy>/c-code loader.c -ldl
 * It uses no Python header and has no Python symbol: every Python function it calls is looked up
 * with dlsym in the library it found. Linux only (dlopen, dl_iterate_phdr).
 *
 * State: the library handle and function addresses below belong to this loaded binary (one
 * PythonFMU binary per FMU file, loaded at the first instantiation, unloaded with the loader);
 * an instance is PythonFMU's own, passed through unchanged.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#if ROBOTRACK_FMI_VERSION == 2
#include "fmi2Functions.h"
#elif ROBOTRACK_FMI_VERSION == 3
#include "fmi3Functions.h"
#else
#error "compile with -DROBOTRACK_FMI_VERSION=2 or 3"
#endif

#define LIBRARY_VARIABLE "ROBOTRACK_LIBPYTHON"
#define RECORD_FILE "libpython.txt" /* in resources/: the library of the Python that built the FMU */
#define INNER_SUFFIX ".pythonfmu.so" /* <Model>.so -> <Model>.pythonfmu.so, PythonFMU's binary */

static const char *const PYTHON_VERSIONS[] = {"3.14", "3.13", "3.12", "3.11"};

/* --- what was tried, for the one message ----------------------------------------------------- */

typedef struct {
    char text[8192];
    size_t length;
} Report;

static void note(Report *report, const char *format, ...) {
    va_list args;
    va_start(args, format);
    if (report->length < sizeof report->text) {
        int n = vsnprintf(report->text + report->length, sizeof report->text - report->length, format, args);
        if (n > 0) report->length += (size_t)n;
        if (report->length >= sizeof report->text) report->length = sizeof report->text - 1;
    }
    va_end(args);
}

/* --- the process's Python ------------------------------------------------------------------ */

typedef int IsInitializedFunction(void);
typedef void InitializeExFunction(int);
typedef void *SaveThreadFunction(void);
typedef const char *GetVersionFunction(void);
typedef void SetPythonHomeFunction(const wchar_t *);
typedef wchar_t *DecodeLocaleFunction(const char *, size_t *);

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static void *inner;                 /* PythonFMU's binary, once loaded */
static int python_loaded_here;      /* 1 if this loader loaded and started the Python */
static char python_used[4096];      /* which Python: for the messages */
static wchar_t python_home[4096];   /* Py_SetPythonHome keeps the pointer: it must live on */

static int search_loaded_python(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    const char *name = info->dlpi_name;
    const char *base = name ? strrchr(name, '/') : NULL;
    base = base ? base + 1 : name;
    if (base && strncmp(base, "libpython3", 10) == 0) {
        snprintf((char *)data, 4096, "%s", name);
        return 1;
    }
    return 0;
}

/* 1 if an interpreter is in the process already: its symbols are then global (made so if they
   were not), and nothing is loaded. */
static int python_in_process(Report *report) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        snprintf(python_used, sizeof python_used, "the Python interpreter of this process");
        return 1;
    }
    char loaded[4096] = "";
    if (dl_iterate_phdr(search_loaded_python, loaded) && loaded[0]) {
        if (dlopen(loaded, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL)) {
            snprintf(python_used, sizeof python_used, "%s, already loaded in this process", loaded);
            return 1;
        }
        note(report, "%s is loaded in this process but could not be made global: %s; ", loaded, dlerror());
    }
    return 0;
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* The folder whose lib/python<version>/os.py is the standard library of the library in `folder`
   (that folder itself, or up to two above it: <prefix>/lib, <prefix>/lib/<multiarch>). */
static int find_home(const char *library_path, const char *version, char *home, size_t size) {
    char folder[4096];
    snprintf(folder, sizeof folder, "%s", library_path);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(folder, '/');
        if (!slash || slash == folder) return 0;
        *slash = '\0'; /* folder: the library's folder, then its parents */
        char landmark[4200];
        snprintf(landmark, sizeof landmark, "%s/python%s/os.py", folder, version);
        if (is_file(landmark)) {
            char *prefix = strrchr(folder, '/');
            if (!prefix || prefix == folder) return 0;
            *prefix = '\0';
            snprintf(home, size, "%s", folder);
            return 1;
        }
    }
    return 0;
}

/* Load the shared library `name` with its symbols global and start its Python; 1 on success. */
static int try_library(const char *name, const char *origin, Report *report) {
    void *library = dlopen(name, RTLD_NOW | RTLD_GLOBAL);
    if (!library) {
        note(report, "%s (%s): %s; ", name, origin, dlerror());
        return 0;
    }
    IsInitializedFunction *is_initialized = (IsInitializedFunction *)dlsym(library, "Py_IsInitialized");
    InitializeExFunction *initialize = (InitializeExFunction *)dlsym(library, "Py_InitializeEx");
    SaveThreadFunction *save_thread = (SaveThreadFunction *)dlsym(library, "PyEval_SaveThread");
    GetVersionFunction *get_version = (GetVersionFunction *)dlsym(library, "Py_GetVersion");
    if (!is_initialized || !initialize || !save_thread || !get_version) {
        note(report, "%s (%s): not a Python 3 library (no Py_InitializeEx); ", name, origin);
        dlclose(library);
        return 0;
    }
    Dl_info info;
    const char *path = dladdr((void *)is_initialized, &info) && info.dli_fname ? info.dli_fname : name;
    char version[16] = "";
    const char *full = get_version();
    size_t n = strcspn(full, " ");
    snprintf(version, sizeof version, "%.*s", (int)(n < sizeof version ? n : sizeof version - 1), full);
    char major_minor[16];
    const char *dot = strchr(version, '.');
    dot = dot ? strchr(dot + 1, '.') : NULL;
    snprintf(major_minor, sizeof major_minor, "%.*s", dot ? (int)(dot - version) : (int)strlen(version), version);
    char home[4096] = "";
    const char *configured_home = getenv("PYTHONHOME");
    if (!(configured_home && configured_home[0]) && !find_home(path, major_minor, home, sizeof home)) {
        note(report, "%s (%s): Python %s, but its standard library (lib/python%s/os.py) is not beside it "
             "(set PYTHONHOME to its prefix); ", path, origin, version, major_minor);
        dlclose(library);
        return 0;
    }
    if (!is_initialized()) {
        SetPythonHomeFunction *set_home = (SetPythonHomeFunction *)dlsym(library, "Py_SetPythonHome");
        DecodeLocaleFunction *decode = (DecodeLocaleFunction *)dlsym(library, "Py_DecodeLocale");
        if (home[0] && set_home) {
            wchar_t *wide = decode ? decode(home, NULL) : NULL;
            if (wide) {
                wcsncpy(python_home, wide, sizeof python_home / sizeof python_home[0] - 1);
            } else {
                mbstowcs(python_home, home, sizeof python_home / sizeof python_home[0] - 1);
            }
            set_home(python_home);
        }
        initialize(0); /* no signal handlers: the host keeps Ctrl-C */
        save_thread(); /* release the GIL: PythonFMU takes it for each call */
    }
    python_loaded_here = 1;
    snprintf(python_used, sizeof python_used, "Python %s from %s (%s)", version, path, origin);
    return 1;
}

/* The folder of this binary, and its file name. */
static int own_location(char *folder, size_t size, const char **file) {
    static char path[4096];
    Dl_info info;
    if (!dladdr((void *)own_location, &info) || !info.dli_fname) return 0;
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    if (!slash) return 0;
    *slash = '\0';
    snprintf(folder, size, "%s", path);
    *file = slash + 1;
    return 1;
}

static int find_python(const char *binaries, Report *report) {
    if (python_in_process(report)) return 1;
    const char *variable = getenv(LIBRARY_VARIABLE);
    if (variable && variable[0]) {
        if (try_library(variable, "$" LIBRARY_VARIABLE, report)) return 1;
        note(report, "when " LIBRARY_VARIABLE " is set, no other library is tried; ");
        return 0;
    }
    char record[4200], recorded[4096] = "";
    snprintf(record, sizeof record, "%s/../../resources/" RECORD_FILE, binaries);
    FILE *file = fopen(record, "r");
    if (file) {
        if (fgets(recorded, sizeof recorded, file)) recorded[strcspn(recorded, "\r\n")] = '\0';
        fclose(file);
    }
    if (recorded[0]) {
        if (try_library(recorded, "the Python that built the FMU, resources/" RECORD_FILE, report)) return 1;
    } else {
        note(report, "the Python that built the FMU: none recorded (resources/" RECORD_FILE "); ");
    }
    for (size_t i = 0; i < sizeof PYTHON_VERSIONS / sizeof PYTHON_VERSIONS[0]; i++) {
        char name[64];
        snprintf(name, sizeof name, "libpython%s.so.1.0", PYTHON_VERSIONS[i]);
        if (try_library(name, "on the loader's path", report)) return 1;
    }
    return 0;
}

static int load_functions(void *library);

/* When the host unloads this binary, PythonFMU's goes with it, as it did when it was the FMU's
   binary itself (a Python this loader started stays: it is never finalized). */
__attribute__((destructor)) static void unload(void) {
    if (inner) dlclose(inner);
    inner = NULL;
}

/* Make PythonFMU's binary ready to be called: 1 if it is; else 0, with what was tried. */
static int ready(Report *report) {
    pthread_mutex_lock(&load_lock);
    int ok = inner != NULL;
    if (!ok) {
        char binaries[4096];
        const char *file = NULL;
        if (!own_location(binaries, sizeof binaries, &file)) {
            note(report, "the loader could not find its own file (dladdr); ");
        } else if (find_python(binaries, report)) {
            char path[4200];
            size_t stem = strlen(file) > 3 ? strlen(file) - 3 : strlen(file); /* without ".so" */
            snprintf(path, sizeof path, "%s/%.*s" INNER_SUFFIX, binaries, (int)stem, file);
            void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (!library) {
                note(report, "with %s, PythonFMU's binary %s could not be loaded: %s; ", python_used, path,
                     dlerror());
            } else {
                load_functions(library);
                inner = library;
                ok = 1;
            }
        }
    }
    pthread_mutex_unlock(&load_lock);
    return ok;
}

#define HOW_TO_POINT                                                                                          \
    "To point the FMU at a Python 3 (3.11 or newer, with its standard library), set " LIBRARY_VARIABLE      \
    " to its shared library in the host's environment (e.g. " LIBRARY_VARIABLE                                \
    "=/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0), or install one where the loader looks (Debian and "   \
    "Ubuntu: apt-get install libpython3.11)."

static void no_python_message(const char *instance, const Report *report, char *out, size_t size) {
    snprintf(out, size,
             "%s: no Python to run this FMU (a robotrack pythonfmu FMU needs a Python 3 shared library). "
             "Tried: %.*s. " HOW_TO_POINT,
             instance ? instance : "?", report->length > 2 ? (int)report->length - 2 : 0, report->text);
}

static void slave_failed_message(const char *instance, char *out, size_t size) {
    snprintf(out, size,
             "%s: %s could not start the slave (PythonFMU's messages, if any, are above). " HOW_TO_POINT,
             instance ? instance : "?", python_used);
}

/* --- FMI 2.0 ------------------------------------------------------------------------------- */
#if ROBOTRACK_FMI_VERSION == 2

#define VALUES(X, T) \
    X(fmi2Set##T, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2##T value[]), (c, vr, nvr, value))

/* The functions handed to PythonFMU's as they are: X(name, parameters, arguments). */
#define FORWARDED(X) \
    X(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]), \
      (c, loggingOn, n, categories)) \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, \
                            fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime), \
      (c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime)) \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c)) \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c)) \
    X(fmi2Terminate, (fmi2Component c), (c)) \
    X(fmi2Reset, (fmi2Component c), (c)) \
    VALUES(X, Real) VALUES(X, Integer) VALUES(X, Boolean) VALUES(X, String) \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state), (c, state)) \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state), (c, state)) \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state), (c, state)) \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size), (c, state, size)) \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size), \
      (c, state, bytes, size)) \
    X(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state), \
      (c, bytes, size, state)) \
    X(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference unknown[], size_t nUnknown, \
                                     const fmi2ValueReference known[], size_t nKnown, const fmi2Real dvKnown[], \
                                     fmi2Real dvUnknown[]), \
      (c, unknown, nUnknown, known, nKnown, dvKnown, dvUnknown)) \
    X(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                    const fmi2Integer order[], const fmi2Real value[]), \
      (c, vr, nvr, order, value)) \
    X(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                     const fmi2Integer order[], fmi2Real value[]), \
      (c, vr, nvr, order, value)) \
    X(fmi2DoStep, (fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize, \
                   fmi2Boolean noSetFMUStatePriorToCurrentPoint), \
      (c, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint)) \
    X(fmi2CancelStep, (fmi2Component c), (c)) \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *value), (c, s, value)) \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *value), (c, s, value)) \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *value), (c, s, value)) \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value), (c, s, value)) \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *value), (c, s, value))

#define POINTER(name, parameters, arguments) name##TYPE *name;
#define GETTERS(X) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString)
#define GETTER_POINTER(name) name##TYPE *name;
static struct {
    fmi2InstantiateTYPE *fmi2Instantiate;
    fmi2FreeInstanceTYPE *fmi2FreeInstance;
    GETTERS(GETTER_POINTER)
    FORWARDED(POINTER)
} forward;

static int load_functions(void *library) {
    forward.fmi2Instantiate = (fmi2InstantiateTYPE *)dlsym(library, "fmi2Instantiate");
    forward.fmi2FreeInstance = (fmi2FreeInstanceTYPE *)dlsym(library, "fmi2FreeInstance");
#define RESOLVE_GETTER(name) forward.name = (name##TYPE *)dlsym(library, #name);
    GETTERS(RESOLVE_GETTER)
#define RESOLVE(name, parameters, arguments) forward.name = (name##TYPE *)dlsym(library, #name);
    FORWARDED(RESOLVE)
    return 1;
}

#define FORWARD(name, parameters, arguments) \
    FMI2_Export fmi2Status name parameters { \
        if (!c || !forward.name) return fmi2Error; \
        return forward.name arguments; \
    }
FORWARDED(FORWARD)

/* A getter: without an instance (no Python: instantiate returned NULL) the values are set to what
   FMI gives a failed output, NaN, 0, false or "", for a host that reads them anyway (Ecos ignores
   every status: it records NaN instead of reading freed or random memory). */
#define GETTER(T, failed) \
    FMI2_Export fmi2Status fmi2Get##T(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2##T value[]) { \
        if (c && forward.fmi2Get##T) return forward.fmi2Get##T(c, vr, nvr, value); \
        for (size_t i = 0; value && i < nvr; i++) value[i] = failed; \
        return fmi2Error; \
    }
GETTER(Real, NAN)
GETTER(Integer, 0)
GETTER(Boolean, fmi2False)
GETTER(String, "")

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

/* A message as a host's printf-style logger prints it: every '%' doubled. */
static void escape_percent(const char *text, char *out, size_t size) {
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < size; i++) {
        out[j++] = text[i];
        if (text[i] == '%') out[j++] = '%';
    }
    out[j] = '\0';
}

static void log_fmi2(const fmi2CallbackFunctions *functions, fmi2String instance, fmi2Status status,
                 const char *category, const char *message) {
    char escaped[2 * 8192 + 4096];
    escape_percent(message, escaped, sizeof escaped);
    if (functions && functions->logger) {
        functions->logger(functions->componentEnvironment, instance, status, category, escaped);
    } else {
        fprintf(stderr, "%s\n", message);
    }
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                          fmi2Boolean loggingOn) {
    Report report = {.length = 0};
    char message[sizeof report.text + 2048];
    if (!ready(&report) || !forward.fmi2Instantiate) {
        no_python_message(instanceName, &report, message, sizeof message);
        log_fmi2(functions, instanceName, fmi2Error, "logStatusError", message);
        return NULL;
    }
    fmi2Component c =
        forward.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn);
    if (!c && python_loaded_here) {
        slave_failed_message(instanceName, message, sizeof message);
        log_fmi2(functions, instanceName, fmi2Error, "logStatusError", message);
    }
    return c;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    if (c && forward.fmi2FreeInstance) forward.fmi2FreeInstance(c);
}

/* --- FMI 3.0 ------------------------------------------------------------------------------- */
#else

#define TIME_REFERENCE 0 /* the value reference of "time", the independent variable (fmus/fmi3/facade.py) */

#define VALUES(X, T) \
    X(fmi3Set##T, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3##T values[], size_t n), \
      (c, vr, nvr, values, n))

#define STATUS_OF_INSTANCE(X, name) X(name, (fmi3Instance c), (c))

/* The functions handed to PythonFMU3's as they are: X(name, parameters, arguments). */
#define FORWARDED(X) \
    X(fmi3SetDebugLogging, (fmi3Instance c, fmi3Boolean loggingOn, size_t n, const fmi3String categories[]), \
      (c, loggingOn, n, categories)) \
    STATUS_OF_INSTANCE(X, fmi3ExitInitializationMode) \
    STATUS_OF_INSTANCE(X, fmi3EnterEventMode) \
    STATUS_OF_INSTANCE(X, fmi3Terminate) \
    STATUS_OF_INSTANCE(X, fmi3Reset) \
    VALUES(X, Float32) VALUES(X, Float64) VALUES(X, Int8) VALUES(X, UInt8) VALUES(X, Int16) \
    VALUES(X, UInt16) VALUES(X, Int32) VALUES(X, UInt32) VALUES(X, Int64) VALUES(X, UInt64) \
    VALUES(X, Boolean) VALUES(X, String) \
    X(fmi3SetBinary, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[], \
                      const fmi3Binary values[], size_t n), (c, vr, nvr, sizes, values, n)) \
    X(fmi3SetClock, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]), \
      (c, vr, nvr, values)) \
    X(fmi3GetNumberOfVariableDependencies, (fmi3Instance c, fmi3ValueReference vr, size_t *n), (c, vr, n)) \
    X(fmi3GetVariableDependencies, (fmi3Instance c, fmi3ValueReference dependent, size_t elementOfDependent[], \
                                    fmi3ValueReference independents[], size_t elementsOfIndependents[], \
                                    fmi3DependencyKind kinds[], size_t n), \
      (c, dependent, elementOfDependent, independents, elementsOfIndependents, kinds, n)) \
    X(fmi3GetFMUState, (fmi3Instance c, fmi3FMUState *state), (c, state)) \
    X(fmi3SetFMUState, (fmi3Instance c, fmi3FMUState state), (c, state)) \
    X(fmi3FreeFMUState, (fmi3Instance c, fmi3FMUState *state), (c, state)) \
    X(fmi3SerializedFMUStateSize, (fmi3Instance c, fmi3FMUState state, size_t *size), (c, state, size)) \
    X(fmi3SerializeFMUState, (fmi3Instance c, fmi3FMUState state, fmi3Byte bytes[], size_t size), \
      (c, state, bytes, size)) \
    X(fmi3DeserializeFMUState, (fmi3Instance c, const fmi3Byte bytes[], size_t size, fmi3FMUState *state), \
      (c, bytes, size, state)) \
    X(fmi3GetDirectionalDerivative, (fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns, \
                                     const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], \
                                     size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), \
      (c, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity)) \
    X(fmi3GetAdjointDerivative, (fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns, \
                                 const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], \
                                 size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity), \
      (c, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity)) \
    STATUS_OF_INSTANCE(X, fmi3EnterConfigurationMode) \
    STATUS_OF_INSTANCE(X, fmi3ExitConfigurationMode) \
    X(fmi3GetIntervalDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                               fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]), \
      (c, vr, nvr, intervals, qualifiers)) \
    X(fmi3GetIntervalFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[], \
                                fmi3IntervalQualifier qualifiers[]), \
      (c, vr, nvr, counters, resolutions, qualifiers)) \
    X(fmi3GetShiftDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]), \
      (c, vr, nvr, shifts)) \
    X(fmi3GetShiftFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                             fmi3UInt64 counters[], fmi3UInt64 resolutions[]), \
      (c, vr, nvr, counters, resolutions)) \
    X(fmi3SetIntervalDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                               const fmi3Float64 intervals[]), (c, vr, nvr, intervals)) \
    X(fmi3SetIntervalFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), \
      (c, vr, nvr, counters, resolutions)) \
    X(fmi3SetShiftDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                            const fmi3Float64 shifts[]), (c, vr, nvr, shifts)) \
    X(fmi3SetShiftFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                             const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), \
      (c, vr, nvr, counters, resolutions)) \
    STATUS_OF_INSTANCE(X, fmi3EvaluateDiscreteStates) \
    X(fmi3UpdateDiscreteStates, (fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate, \
                                 fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsChanged, \
                                 fmi3Boolean *valuesChanged, fmi3Boolean *nextEventTimeDefined, \
                                 fmi3Float64 *nextEventTime), \
      (c, discreteStatesNeedUpdate, terminateSimulation, nominalsChanged, valuesChanged, nextEventTimeDefined, \
       nextEventTime)) \
    STATUS_OF_INSTANCE(X, fmi3EnterContinuousTimeMode) \
    X(fmi3CompletedIntegratorStep, (fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint, \
                                    fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation), \
      (c, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation)) \
    X(fmi3SetTime, (fmi3Instance c, fmi3Float64 time), (c, time)) \
    X(fmi3SetContinuousStates, (fmi3Instance c, const fmi3Float64 states[], size_t n), (c, states, n)) \
    X(fmi3GetContinuousStateDerivatives, (fmi3Instance c, fmi3Float64 derivatives[], size_t n), \
      (c, derivatives, n)) \
    X(fmi3GetEventIndicators, (fmi3Instance c, fmi3Float64 indicators[], size_t n), (c, indicators, n)) \
    X(fmi3GetContinuousStates, (fmi3Instance c, fmi3Float64 states[], size_t n), (c, states, n)) \
    X(fmi3GetNominalsOfContinuousStates, (fmi3Instance c, fmi3Float64 nominals[], size_t n), (c, nominals, n)) \
    X(fmi3GetNumberOfEventIndicators, (fmi3Instance c, size_t *n), (c, n)) \
    X(fmi3GetNumberOfContinuousStates, (fmi3Instance c, size_t *n), (c, n)) \
    STATUS_OF_INSTANCE(X, fmi3EnterStepMode) \
    X(fmi3GetOutputDerivatives, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                 const fmi3Int32 orders[], fmi3Float64 values[], size_t n), \
      (c, vr, nvr, orders, values, n)) \
    X(fmi3DoStep, (fmi3Instance c, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize, \
                   fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded, \
                   fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime), \
      (c, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint, \
       eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime)) \
    X(fmi3ActivateModelPartition, (fmi3Instance c, fmi3ValueReference clock, fmi3Float64 activationTime), \
      (c, clock, activationTime))

#define POINTER(name, parameters, arguments) name##TYPE *name;
#define GETTERS(X) X(fmi3GetFloat32) X(fmi3GetFloat64) X(fmi3GetInt8) X(fmi3GetUInt8) X(fmi3GetInt16) \
    X(fmi3GetUInt16) X(fmi3GetInt32) X(fmi3GetUInt32) X(fmi3GetInt64) X(fmi3GetUInt64) X(fmi3GetBoolean) \
    X(fmi3GetString) X(fmi3GetBinary) X(fmi3GetClock)
#define GETTER_POINTER(name) name##TYPE *name;
static struct {
    fmi3InstantiateCoSimulationTYPE *fmi3InstantiateCoSimulation;
    fmi3FreeInstanceTYPE *fmi3FreeInstance;
    fmi3EnterInitializationModeTYPE *fmi3EnterInitializationMode;
    GETTERS(GETTER_POINTER)
    FORWARDED(POINTER)
} forward;

static int load_functions(void *library) {
    forward.fmi3InstantiateCoSimulation =
        (fmi3InstantiateCoSimulationTYPE *)dlsym(library, "fmi3InstantiateCoSimulation");
    forward.fmi3FreeInstance = (fmi3FreeInstanceTYPE *)dlsym(library, "fmi3FreeInstance");
    forward.fmi3EnterInitializationMode =
        (fmi3EnterInitializationModeTYPE *)dlsym(library, "fmi3EnterInitializationMode");
#define RESOLVE_GETTER(name) forward.name = (name##TYPE *)dlsym(library, #name);
    GETTERS(RESOLVE_GETTER)
#define RESOLVE(name, parameters, arguments) forward.name = (name##TYPE *)dlsym(library, #name);
    FORWARDED(RESOLVE)
    return 1;
}

#define FORWARD(name, parameters, arguments) \
    FMI3_Export fmi3Status name parameters { \
        if (!c || !forward.name) return fmi3Error; \
        return forward.name arguments; \
    }
FORWARDED(FORWARD)

/* A getter: without an instance the values are set to what FMI gives a failed output (NaN, 0,
   false, "", an empty binary), for a host that reads them anyway (as in FMI 2.0 above). */
#define GETTER(T, failed) \
    FMI3_Export fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3##T values[], \
                                      size_t n) { \
        if (c && forward.fmi3Get##T) return forward.fmi3Get##T(c, vr, nvr, values, n); \
        for (size_t i = 0; values && i < n; i++) values[i] = failed; \
        return fmi3Error; \
    }
GETTER(Float32, NAN)
GETTER(Float64, NAN)
GETTER(Int8, 0)
GETTER(UInt8, 0)
GETTER(Int16, 0)
GETTER(UInt16, 0)
GETTER(Int32, 0)
GETTER(UInt32, 0)
GETTER(Int64, 0)
GETTER(UInt64, 0)
GETTER(Boolean, fmi3False)
GETTER(String, "")

FMI3_Export fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                                     fmi3Binary values[], size_t n) {
    if (c && forward.fmi3GetBinary) return forward.fmi3GetBinary(c, vr, nvr, sizes, values, n);
    for (size_t i = 0; sizes && values && i < n; i++) sizes[i] = 0, values[i] = NULL;
    return fmi3Error;
}

FMI3_Export fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    fmi3Clock values[]) {
    if (c && forward.fmi3GetClock) return forward.fmi3GetClock(c, vr, nvr, values);
    for (size_t i = 0; values && i < nvr; i++) values[i] = fmi3ClockInactive;
    return fmi3Error;
}

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

static void log_fmi3(fmi3LogMessageCallback logMessage, fmi3InstanceEnvironment environment, fmi3Status status,
                 const char *category, const char *message) {
    if (logMessage) {
        logMessage(environment, status, category, message);
    } else {
        fprintf(stderr, "%s\n", message);
    }
}

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    Report report = {.length = 0};
    char message[sizeof report.text + 2048];
    if (!ready(&report) || !forward.fmi3InstantiateCoSimulation) {
        no_python_message(instanceName, &report, message, sizeof message);
        log_fmi3(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
        return NULL;
    }
    fmi3Instance c = forward.fmi3InstantiateCoSimulation(
        instanceName, instantiationToken, resourcePath, visible, loggingOn, eventModeUsed, earlyReturnAllowed,
        requiredIntermediateVariables, nRequiredIntermediateVariables, instanceEnvironment, logMessage,
        intermediateUpdate);
    if (!c && python_loaded_here) {
        slave_failed_message(instanceName, message, sizeof message);
        log_fmi3(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
    }
    return c;
}

/* Model Exchange and Scheduled Execution: not an interface of these FMUs (PythonFMU3's binary
   throws a C++ exception out of a C function for them, which ends the process). */
FMI3_Export fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    char message[512];
    snprintf(message, sizeof message, "%s: this FMU is for co-simulation only (no Model Exchange)",
             instanceName ? instanceName : "?");
    log_fmi3(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
    return NULL;
}

FMI3_Export fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    char message[512];
    snprintf(message, sizeof message, "%s: this FMU is for co-simulation only (no Scheduled Execution)",
             instanceName ? instanceName : "?");
    log_fmi3(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
    return NULL;
}

FMI3_Export void fmi3FreeInstance(fmi3Instance c) {
    if (c && forward.fmi3FreeInstance) forward.fmi3FreeInstance(c);
}

/* The start time first, as "time" (PythonFMU3's fmi3EnterInitializationMode does not pass it on). */
FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                                   fmi3Float64 tolerance, fmi3Float64 startTime,
                                                   fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    if (!c || !forward.fmi3EnterInitializationMode || !forward.fmi3SetFloat64) return fmi3Error;
    const fmi3ValueReference time = TIME_REFERENCE;
    fmi3Status status = forward.fmi3SetFloat64(c, &time, 1, &startTime, 1);
    if (status > fmi3Warning) return status;
    fmi3Status entered =
        forward.fmi3EnterInitializationMode(c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    return entered > status ? entered : status;
}

#endif
