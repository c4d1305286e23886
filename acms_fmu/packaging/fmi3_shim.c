/* The FMI 3.0 co-simulation binary of an acms-fmu FMU: FMI 3.0 in front of the FMI 2.0
 * layer (fmi2_shim.c, compiled into this binary, its fmi2* functions internal), which is in
 * front of pythonfmu's library (PYTHONFMU_LIBRARY beside this binary). The FMU's Python
 * slaves are the FMI 2.0 FMU's, unchanged; this file adds only what FMI 3.0 says otherwise:
 *   - array variables: an FMI 3.0 variable of n elements is the FMI 2.0 layer's n
 *     consecutive scalar value references; its value reference is its first element's
 *     (ACMS_FMI3_VARIABLES below, written by the build). A get or set expands the value
 *     references to the elements and checks nValues against them;
 *   - Float64, Int32 and Boolean are the FMI 2.0 Real, Integer and Boolean (fmi3Boolean is
 *     a byte, fmi2Boolean an int: converted); every other type has no variable here and a
 *     call naming a value reference is refused;
 *   - the resource path (a directory, FMI 3.0) becomes the file: URI FMI 2.0 takes; the
 *     instantiation token is the GUID the FMI 2.0 layer compares;
 *   - fmi3EnterInitializationMode is fmi2SetupExperiment then fmi2EnterInitializationMode;
 *     fmi3DoStep is fmi2DoStep with its out-arguments filled (no events, no early return;
 *     lastSuccessfulTime the step's end, or the FMU's time when it is refused);
 *   - the log callback: FMI 3.0's takes the message as text (FMI 2.0's as a printf format,
 *     '%' escaped by the FMI 2.0 layer: formatted back here).
 * Everything the FMI 2.0 layer does holds here too (arguments checked, a logged error is
 * the call's status, fmi2Fatal latched, FMU states as checked handles). What FMI 3.0 adds and
 * this FMU does not offer (Model Exchange, Scheduled Execution, event mode, intermediate
 * update, clocks, configuration mode, derivatives, dependencies) is refused with fmi3Error
 * (an instantiation with NULL) and a log line.
 *
 * The independent variable (time, ACMS_FMI3_TIME_VR, kind 'T') is this layer's: FMI 3.0
 * (sec. 2.4.7.4) makes it the startTime of fmi3EnterInitializationMode, then the
 * lastSuccessfulTime of each fmi3DoStep; it is kept with an FMU state (serialized: 8 bytes
 * before the FMI 2.0 layer's) and can be read, not set.
 *
 * Compiled with -DACMS_FMU_GUID='"{...}"' (the instantiationToken) and -include of a header
 * that defines ACMS_FMI3_VARIABLES: { {first value reference, elements, 'R'|'I'|'B'|'T'}, ... }
 * sorted by value reference, and ACMS_FMI3_TIME_VR.
 */
#define ACMS_FMI3
#include "fmi2_shim.c"

#include <math.h>
#include <stdbool.h>

#if !defined(ACMS_FMI3_VARIABLES) || !defined(ACMS_FMI3_TIME_VR)
#error "compile with -include <header defining ACMS_FMI3_VARIABLES and ACMS_FMI3_TIME_VR>"
#endif

/* --- FMI 3.0 types (fmi3PlatformTypes.h, fmi3FunctionTypes.h) --------------------------- */
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef char fmi3Char;
typedef const fmi3Char *fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte *fmi3Binary;
typedef bool fmi3Clock;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef int fmi3DependencyKind;   /* an enum in fmi3FunctionTypes.h: never written here */
typedef int fmi3IntervalQualifier; /* ditto */
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);
typedef void *fmi3IntermediateUpdateCallback; /* never called: no intermediate update */
typedef void *fmi3ClockUpdateCallback;
typedef void *fmi3LockPreemptionCallback;
typedef void *fmi3UnlockPreemptionCallback;

#define EXPORT3 __attribute__((visibility("default")))

/* --- the FMU's variables ------------------------------------------------------------------ */
typedef struct {
    fmi2ValueReference first; /* the FMI 3.0 value reference, and its first FMI 2.0 element */
    unsigned count;           /* elements (1: a scalar) */
    char kind;                /* 'R' Float64, 'I' Int32, 'B' Boolean, 'T' the independent variable (Float64) */
} Variable;

static const Variable VARIABLES[] = ACMS_FMI3_VARIABLES;
#define N_VARIABLES (sizeof VARIABLES / sizeof VARIABLES[0])

static const Variable *variable(fmi3ValueReference vr)
{
    size_t lo = 0, hi = N_VARIABLES;
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (VARIABLES[mid].first == vr)
            return &VARIABLES[mid];
        if (VARIABLES[mid].first < vr)
            lo = mid + 1;
        else
            hi = mid;
    }
    return NULL;
}

static const char *kind_name(char kind)
{
    return kind == 'R' ? "Float64" : kind == 'I' ? "Int32" : kind == 'B' ? "Boolean" : "independent (time)";
}

/* --- instances ------------------------------------------------------------------------------ */
#define INSTANCE3_MAGIC 0x41434d33u /* "ACM3" */

typedef struct {
    uint32_t magic;
    fmi2Component inner;             /* the FMI 2.0 layer's instance */
    fmi2CallbackFunctions callbacks; /* given to it: log2to3, this instance as environment */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;      /* may be NULL: nothing is logged then */
    char *name;
    fmi2ValueReference *elements;    /* a get or set's FMI 2.0 value references (grown as needed) */
    size_t capacity;
    fmi2Boolean *booleans;           /* ditto, its Boolean values */
    size_t boolean_capacity;
    double time;                     /* the independent variable, s */
} Instance3;

static void log3(Instance3 *inst, fmi3Status status, const char *category, const char *message)
{
    if (inst && inst->log)
        inst->log(inst->env, status, category, message);
}

/* the FMI 2.0 layer's logger for an FMI 3.0 host: its message is a format (FMI 2.0) */
static void log2to3(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                    fmi2String message, ...)
{
    (void)instance;
    Instance3 *inst = (Instance3 *)env;
    if (!inst || !inst->log || !message)
        return;
    char text[4096];
    va_list args;
    va_start(args, message);
    int n = vsnprintf(text, sizeof text, message, args);
    va_end(args);
    char *longer = NULL;
    if (n >= (int)sizeof text && (longer = malloc((size_t)n + 1))) {
        va_start(args, message);
        vsnprintf(longer, (size_t)n + 1, message, args);
        va_end(args);
    }
    inst->log(inst->env, status > fmi2Fatal ? fmi3Error : (fmi3Status)status, category ? category : "",
              longer ? longer : text);
    free(longer);
}

static void log3f(Instance3 *inst, fmi3Status status, const char *fmt, ...)
{
    char message[1536];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    log3(inst, status, CATEGORY[status], message);
}

static fmi3Status status3(fmi2Status status)
{
    return status > fmi2Fatal ? fmi3Error : (fmi3Status)status;
}

static Instance3 *begin3(fmi3Instance c)
{
    Instance3 *inst = (Instance3 *)c;
    return inst && inst->magic == INSTANCE3_MAGIC ? inst : NULL;
}

#define BEGIN3(c)                                                                                  \
    Instance3 *inst = begin3(c);                                                                   \
    if (!inst)                                                                                     \
        return fmi3Error; /* no instance to log to */

#define REFUSE3(...)                                                                               \
    do {                                                                                           \
        log3f(inst, fmi3Error, __VA_ARGS__);                                                       \
        return fmi3Error;                                                                          \
    } while (0)

/* The FMI 2.0 value references of vr[0..nvr) (each an FMI 3.0 variable of this kind), and
 * their number in *total; NULL (logged) when one is not such a variable or nValues differs. */
static const fmi2ValueReference *expand(Instance3 *inst, const char *call, char kind, const fmi3ValueReference vr[],
                                        size_t nvr, size_t nValues, size_t *total)
{
    size_t n = 0;
    for (size_t i = 0; i < nvr; i++) {
        const Variable *v = variable(vr[i]);
        if (!v) {
            log3f(inst, fmi3Error, "%s: value reference %u is not a variable of this FMU", call, vr[i]);
            return NULL;
        }
        if (v->kind != kind) {
            log3f(inst, fmi3Error, "%s: value reference %u is of type %s", call, vr[i], kind_name(v->kind));
            return NULL;
        }
        n += v->count;
    }
    if (n != nValues) {
        log3f(inst, fmi3Error, "%s: nValues is %zu, the %zu value references hold %zu values", call, nValues, nvr, n);
        return NULL;
    }
    static const fmi2ValueReference none[1] = {0};
    if (n == 0) { /* nothing asked: not a refusal */
        *total = 0;
        return none;
    }
    if (n > inst->capacity) {
        fmi2ValueReference *grown = realloc(inst->elements, n * sizeof *grown);
        if (!grown) {
            log3f(inst, fmi3Error, "%s: out of memory", call);
            return NULL;
        }
        inst->elements = grown;
        inst->capacity = n;
    }
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        const Variable *v = variable(vr[i]);
        for (unsigned j = 0; j < v->count; j++)
            inst->elements[k++] = v->first + j;
    }
    *total = n;
    return inst->elements;
}

static fmi2Boolean *boolean_buffer(Instance3 *inst, size_t n)
{
    if (n > inst->boolean_capacity) {
        fmi2Boolean *grown = realloc(inst->booleans, n * sizeof *grown);
        if (!grown)
            return NULL;
        inst->booleans = grown;
        inst->boolean_capacity = n;
    }
    return inst->booleans;
}

/* --- FMI 3.0 common functions ---------------------------------------------------------- */
EXPORT3 const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT3 fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                                       const fmi3String categories[])
{
    BEGIN3(c)
    return status3(fmi2SetDebugLogging(inst->inner, loggingOn ? fmi2True : fmi2False, nCategories, categories));
}

/* "file://" and the directory, '%' escaped (the FMI 2.0 layer decodes %XX) */
static char *file_uri(const char *directory)
{
    size_t n = strlen(directory);
    char *uri = malloc(3 * n + 8), *q = uri;
    if (!uri)
        return NULL;
    q += sprintf(q, "file://");
    for (const char *p = directory; *p; p++) {
        if (*p == '%')
            q += sprintf(q, "%%25");
        else
            *q++ = *p;
    }
    *q = 0;
    return uri;
}

static void log_refused_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage, const char *fmt, ...)
{
    if (!logMessage)
        return;
    char message[9216];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    logMessage(env, fmi3Error, "logStatusError", message);
}

EXPORT3 fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                                 const fmi3ValueReference requiredIntermediateVariables[],
                                                 size_t nRequiredIntermediateVariables,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage,
                                                 fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
#define REFUSE_INSTANCE3(...)                                                                      \
    do {                                                                                           \
        log_refused_instance(instanceEnvironment, logMessage, __VA_ARGS__);                        \
        return NULL;                                                                               \
    } while (0)
    if (!instanceName || !*instanceName || !is_utf8(instanceName))
        REFUSE_INSTANCE3("fmi3InstantiateCoSimulation: the instance name is NULL, empty or not UTF-8");
    if (!instantiationToken || !is_utf8(instantiationToken) || strcmp(instantiationToken, ACMS_FMU_GUID) != 0)
        REFUSE_INSTANCE3("fmi3InstantiateCoSimulation: wrong instantiationToken %s, this FMU's is %s",
                         instantiationToken && is_utf8(instantiationToken) ? instantiationToken : "(NULL or not UTF-8)",
                         ACMS_FMU_GUID);
    if (eventModeUsed)
        REFUSE_INSTANCE3("fmi3InstantiateCoSimulation: event mode requested, this FMU has none (hasEventMode false)");
    if (nRequiredIntermediateVariables > 0)
        REFUSE_INSTANCE3("fmi3InstantiateCoSimulation: %zu intermediate variables requested, this FMU offers no "
                         "intermediate update", nRequiredIntermediateVariables);
    if (!resourcePath || !is_utf8(resourcePath) || resourcePath[0] != '/')
        REFUSE_INSTANCE3("fmi3InstantiateCoSimulation: the resource path %s is not an absolute path",
                         resourcePath && is_utf8(resourcePath) ? resourcePath : "(NULL or not UTF-8)");
    Instance3 *inst = calloc(1, sizeof *inst);
    char *uri = file_uri(resourcePath);
    if (inst)
        inst->name = strdup(instanceName);
    if (!inst || !uri || !inst->name) {
        free(uri);
        if (inst)
            free(inst->name);
        free(inst);
        REFUSE_INSTANCE3("fmi3InstantiateCoSimulation: out of memory");
    }
#undef REFUSE_INSTANCE3
    inst->magic = INSTANCE3_MAGIC;
    inst->env = instanceEnvironment;
    inst->log = logMessage;
    inst->callbacks.logger = log2to3;
    inst->callbacks.componentEnvironment = inst;
    inst->inner = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, uri, &inst->callbacks,
                                  visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    free(uri);
    if (!inst->inner) { /* logged by the FMI 2.0 layer or pythonfmu */
        inst->magic = 0;
        free(inst->name);
        free(inst);
        return NULL;
    }
    return inst;
}

EXPORT3 fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                  fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                  fmi3InstanceEnvironment instanceEnvironment,
                                                  fmi3LogMessageCallback logMessage)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    log_refused_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateModelExchange: this FMU offers co-simulation only");
    return NULL;
}

EXPORT3 fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                       fmi3String resourcePath, fmi3Boolean visible,
                                                       fmi3Boolean loggingOn,
                                                       fmi3InstanceEnvironment instanceEnvironment,
                                                       fmi3LogMessageCallback logMessage,
                                                       fmi3ClockUpdateCallback clockUpdate,
                                                       fmi3LockPreemptionCallback lockPreemption,
                                                       fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    log_refused_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateScheduledExecution: this FMU offers co-simulation only");
    return NULL;
}

EXPORT3 void fmi3FreeInstance(fmi3Instance c)
{
    Instance3 *inst = begin3(c);
    if (!inst)
        return;
    fmi2FreeInstance(inst->inner);
    inst->magic = 0;
    free(inst->elements);
    free(inst->booleans);
    free(inst->name);
    free(inst);
}

EXPORT3 fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                               fmi3Float64 startTime, fmi3Boolean stopTimeDefined,
                                               fmi3Float64 stopTime)
{
    BEGIN3(c)
    fmi2Status status = fmi2SetupExperiment(inst->inner, toleranceDefined ? fmi2True : fmi2False, tolerance,
                                            startTime, stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (status >= fmi2Error)
        return status3(status);
    fmi2Status entered = fmi2EnterInitializationMode(inst->inner);
    if (entered < fmi2Error)
        inst->time = startTime;
    return status3(entered > status ? entered : status);
}

#define FORWARD3(fn, fn2)                                                                          \
    EXPORT3 fmi3Status fn(fmi3Instance c)                                                          \
    {                                                                                              \
        BEGIN3(c)                                                                                  \
        return status3(fn2(inst->inner));                                                          \
    }
FORWARD3(fmi3ExitInitializationMode, fmi2ExitInitializationMode)
FORWARD3(fmi3Terminate, fmi2Terminate)
FORWARD3(fmi3Reset, fmi2Reset)

#define NOT_OFFERED(fn, why, ...)                                                                  \
    EXPORT3 fmi3Status fn(fmi3Instance c, ##__VA_ARGS__)                                           \
    {                                                                                              \
        BEGIN3(c)                                                                                  \
        REFUSE3(#fn ": " why);                                                                     \
    }
NOT_OFFERED(fmi3EnterEventMode, "this FMU has no event mode (hasEventMode false)")
NOT_OFFERED(fmi3EnterStepMode, "not in event mode (this FMU has none: it is in step mode after initialization)")
NOT_OFFERED(fmi3EnterConfigurationMode, "this FMU has no structural parameters")
NOT_OFFERED(fmi3ExitConfigurationMode, "this FMU has no structural parameters")
NOT_OFFERED(fmi3EvaluateDiscreteStates, "this FMU has no event mode")
NOT_OFFERED(fmi3UpdateDiscreteStates, "this FMU has no event mode", fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *d,
            fmi3Boolean *e, fmi3Boolean *f, fmi3Float64 *g)

/* --- values ------------------------------------------------------------------------------ */
#define ARRAYS3(call, vr, nvr, values, nValues)                                                    \
    if (((nvr) > 0 && !(vr)) || ((nValues) > 0 && !(values)))                                      \
        REFUSE3(call ": NULL value reference or value array (%zu value references, %zu values)",   \
                (size_t)(nvr), (size_t)(nValues));

#define VALUES3(fn, kind, type, call2)                                                             \
    EXPORT3 fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, type values[], \
                          size_t nValues)                                                          \
    {                                                                                              \
        BEGIN3(c)                                                                                  \
        ARRAYS3(#fn, vr, nvr, values, nValues)                                                     \
        size_t n = 0;                                                                              \
        const fmi2ValueReference *elements = expand(inst, #fn, kind, vr, nvr, nValues, &n);        \
        if (!elements)                                                                             \
            return fmi3Error;                                                                      \
        return status3(call2(inst->inner, elements, n, values));                                   \
    }
/* fmi3GetFloat64: as VALUES3, and the independent variable read here (one variable at a time
 * when it is asked for) */
EXPORT3 fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                                  size_t nValues)
{
    BEGIN3(c)
    ARRAYS3("fmi3GetFloat64", vr, nvr, values, nValues)
    int with_time = 0;
    for (size_t i = 0; i < nvr && !with_time; i++)
        with_time = vr[i] == ACMS_FMI3_TIME_VR;
    size_t n = 0;
    if (!with_time) {
        const fmi2ValueReference *elements = expand(inst, "fmi3GetFloat64", 'R', vr, nvr, nValues, &n);
        return elements ? status3(fmi2GetReal(inst->inner, elements, n, values)) : fmi3Error;
    }
    size_t k = 0;
    fmi2Status worst = fmi2OK;
    for (size_t i = 0; i < nvr; i++) {
        const Variable *v = variable(vr[i]);
        size_t count = v ? v->count : 0;
        if (k + count > nValues)
            REFUSE3("fmi3GetFloat64: nValues is %zu, fewer than the %zu value references hold", nValues, nvr);
        if (vr[i] == ACMS_FMI3_TIME_VR) {
            values[k++] = inst->time;
            continue;
        }
        const fmi2ValueReference *elements = expand(inst, "fmi3GetFloat64", 'R', &vr[i], 1, count, &n);
        if (!elements)
            return fmi3Error;
        fmi2Status status = fmi2GetReal(inst->inner, elements, n, values + k);
        if (status > worst)
            worst = status;
        if (status >= fmi2Error)
            return status3(status);
        k += n;
    }
    if (k != nValues)
        REFUSE3("fmi3GetFloat64: nValues is %zu, the %zu value references hold %zu values", nValues, nvr, k);
    return status3(worst);
}
VALUES3(fmi3SetFloat64, 'R', const fmi3Float64, fmi2SetReal)
VALUES3(fmi3GetInt32, 'I', fmi3Int32, fmi2GetInteger)
VALUES3(fmi3SetInt32, 'I', const fmi3Int32, fmi2SetInteger)

/* the FMI 2.0 value references of a Boolean get or set (see expand) and a buffer of as many
 * fmi2Boolean in *buffer; NULL (logged) when refused */
static const fmi2ValueReference *boolean_elements(Instance3 *inst, const char *call, const fmi3ValueReference vr[],
                                                  size_t nvr, size_t nValues, size_t *n, fmi2Boolean **buffer)
{
    const fmi2ValueReference *elements = expand(inst, call, 'B', vr, nvr, nValues, n);
    if (!elements)
        return NULL;
    if (!(*buffer = boolean_buffer(inst, *n)) && *n) {
        log3f(inst, fmi3Error, "%s: out of memory", call);
        return NULL;
    }
    return elements;
}

/* the start of fmi3Get/SetBoolean: the instance, the arrays checked, and the n 2.0 elements
   and their value buffer b */
#define BOOLEANS3(call)                                                                            \
    BEGIN3(c)                                                                                      \
    ARRAYS3(call, vr, nvr, values, nValues)                                                        \
    size_t n = 0;                                                                                  \
    fmi2Boolean *b = NULL;                                                                         \
    const fmi2ValueReference *elements = boolean_elements(inst, call, vr, nvr, nValues, &n, &b);   \
    if (!elements)                                                                                 \
        return fmi3Error;

EXPORT3 fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                                  size_t nValues)
{
    BOOLEANS3("fmi3GetBoolean")
    fmi2Status status = fmi2GetBoolean(inst->inner, elements, n, b);
    for (size_t i = 0; i < n; i++)
        values[i] = status < fmi2Error && b[i] != fmi2False;
    return status3(status);
}

EXPORT3 fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Boolean values[], size_t nValues)
{
    BOOLEANS3("fmi3SetBoolean")
    for (size_t i = 0; i < n; i++) /* read as bytes: a host's byte other than 0 or 1 is true */
        b[i] = ((const uint8_t *)values)[i] ? fmi2True : fmi2False;
    return status3(fmi2SetBoolean(inst->inner, elements, n, b));
}

/* the types this FMU has no variable of: a value reference given is refused */
static fmi3Status no_variables(Instance3 *inst, const char *call, const char *type, const fmi3ValueReference vr[],
                               size_t nvr)
{
    if (nvr == 0)
        return fmi3OK;
    if (!vr)
        REFUSE3("%s: NULL value references (%zu)", call, nvr);
    const Variable *v = variable(vr[0]);
    if (v)
        REFUSE3("%s: value reference %u is of type %s, not %s", call, vr[0], kind_name(v->kind), type);
    REFUSE3("%s: value reference %u is not a variable of this FMU (it has no %s variables)", call, vr[0], type);
}

#define NO_VALUES3(fn, type, ctype)                                                                \
    EXPORT3 fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, ctype values[], \
                          size_t nValues)                                                          \
    {                                                                                              \
        (void)values, (void)nValues;                                                               \
        BEGIN3(c)                                                                                  \
        return no_variables(inst, #fn, type, vr, nvr);                                             \
    }
#define NO_VALUE_TYPE(name, ctype)                                                                 \
    NO_VALUES3(fmi3Get##name, #name, ctype)                                                        \
    NO_VALUES3(fmi3Set##name, #name, const ctype)
NO_VALUE_TYPE(Float32, fmi3Float32)
NO_VALUE_TYPE(Int8, fmi3Int8)
NO_VALUE_TYPE(UInt8, fmi3UInt8)
NO_VALUE_TYPE(Int16, fmi3Int16)
NO_VALUE_TYPE(UInt16, fmi3UInt16)
NO_VALUE_TYPE(UInt32, fmi3UInt32)
NO_VALUE_TYPE(Int64, fmi3Int64)
NO_VALUE_TYPE(UInt64, fmi3UInt64)
NO_VALUE_TYPE(String, fmi3String)

EXPORT3 fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                                 fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    BEGIN3(c)
    return no_variables(inst, "fmi3GetBinary", "Binary", vr, nvr);
}

EXPORT3 fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                                 const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    BEGIN3(c)
    return no_variables(inst, "fmi3SetBinary", "Binary", vr, nvr);
}

EXPORT3 fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{
    (void)values;
    BEGIN3(c)
    return no_variables(inst, "fmi3GetClock", "Clock", vr, nvr);
}

EXPORT3 fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{
    (void)values;
    BEGIN3(c)
    return no_variables(inst, "fmi3SetClock", "Clock", vr, nvr);
}

#define NO_CLOCKS(fn, ...)                                                                         \
    EXPORT3 fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, __VA_ARGS__)  \
    {                                                                                              \
        BEGIN3(c)                                                                                  \
        return no_variables(inst, #fn, "Clock", vr, nvr);                                          \
    }
NO_CLOCKS(fmi3GetIntervalDecimal, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetIntervalFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
          fmi3IntervalQualifier qualifiers[])
NO_CLOCKS(fmi3GetShiftDecimal, fmi3Float64 shifts[])
NO_CLOCKS(fmi3GetShiftFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetIntervalDecimal, const fmi3Float64 intervals[])
NO_CLOCKS(fmi3SetIntervalFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_CLOCKS(fmi3SetShiftDecimal, const fmi3Float64 shifts[])
NO_CLOCKS(fmi3SetShiftFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])

NOT_OFFERED(fmi3GetNumberOfVariableDependencies, "not provided (the model structure lists no dependencies)",
            fmi3ValueReference valueReference, size_t *nDependencies)
NOT_OFFERED(fmi3GetVariableDependencies, "not provided (the model structure lists no dependencies)",
            fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
            size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies)
NOT_OFFERED(fmi3GetDirectionalDerivative, "not provided (providesDirectionalDerivatives is false)",
            const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
            const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
NOT_OFFERED(fmi3GetAdjointDerivative, "not provided (providesAdjointDerivatives is false)",
            const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
            const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
NOT_OFFERED(fmi3GetOutputDerivatives, "not provided (maxOutputDerivativeOrder is 0)",
            const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
            size_t nValues)

/* --- FMU states: the FMI 2.0 layer's checked handles ------------------------------------- */
EXPORT3 fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    BEGIN3(c)
    fmi2Status status = fmi2GetFMUstate(inst->inner, FMUState);
    if (status < fmi2Error) /* a handle of the FMI 2.0 layer's, checked by it */
        ((State *)*FMUState)->time = inst->time;
    return status3(status);
}

EXPORT3 fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState)
{
    BEGIN3(c)
    fmi2Status status = fmi2SetFMUstate(inst->inner, FMUState);
    if (status < fmi2Error)
        inst->time = ((State *)FMUState)->time;
    return status3(status);
}

EXPORT3 fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    BEGIN3(c)
    return status3(fmi2FreeFMUstate(inst->inner, FMUState));
}

/* a serialized state: the independent variable (a double, 8 bytes), then the FMI 2.0 layer's bytes */
#define TIME_BYTES sizeof(double)

EXPORT3 fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size)
{
    BEGIN3(c)
    fmi2Status status = fmi2SerializedFMUstateSize(inst->inner, FMUState, size);
    if (status < fmi2Error)
        *size += TIME_BYTES;
    return status3(status);
}

EXPORT3 fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                         size_t size)
{
    BEGIN3(c)
    if (!serializedState || size < TIME_BYTES)
        REFUSE3("fmi3SerializeFMUState: %s buffer of %zu bytes", serializedState ? "a" : "a NULL", size);
    fmi2Status status = fmi2SerializeFMUstate(inst->inner, FMUState, (fmi2Byte *)serializedState + TIME_BYTES,
                                              size - TIME_BYTES);
    if (status < fmi2Error)
        memcpy(serializedState, &((State *)FMUState)->time, TIME_BYTES);
    return status3(status);
}

EXPORT3 fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[], size_t size,
                                           fmi3FMUState *FMUState)
{
    BEGIN3(c)
    double time;
    if (!serializedState || size < TIME_BYTES)
        REFUSE3("fmi3DeserializeFMUState: %s state of %zu bytes", serializedState ? "a" : "a NULL", size);
    memcpy(&time, serializedState, TIME_BYTES);
    if (!isfinite(time))
        REFUSE3("fmi3DeserializeFMUState: the state's time is not finite");
    fmi2Status status = fmi2DeSerializeFMUstate(inst->inner, (const fmi2Byte *)serializedState + TIME_BYTES,
                                                size - TIME_BYTES, FMUState);
    if (status < fmi2Error)
        ((State *)*FMUState)->time = time;
    return status3(status);
}

/* --- co-simulation ------------------------------------------------------------------------ */
EXPORT3 fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                              fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                              fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                              fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    BEGIN3(c)
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        REFUSE3("fmi3DoStep: NULL pointer for eventHandlingNeeded, terminateSimulation, earlyReturn or "
                "lastSuccessfulTime");
    fmi2Status status = fmi2DoStep(inst->inner, currentCommunicationPoint, communicationStepSize,
                                   noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    /* a refused step leaves the state where it was (acms_fmu/fmu/base.py): at the FMU's time */
    if (status <= fmi2Warning)
        inst->time = currentCommunicationPoint + communicationStepSize;
    *lastSuccessfulTime = inst->time;
    return status3(status);
}

EXPORT3 fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                              fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    BEGIN3(c)
    REFUSE3("fmi3ActivateModelPartition: this FMU offers co-simulation only");
}

/* --- Model Exchange: not offered (refused at instantiation; no instance reaches these) --- */
#define NO_ME3(fn, ...) NOT_OFFERED(fn, "this FMU offers co-simulation only", ##__VA_ARGS__)
NO_ME3(fmi3EnterContinuousTimeMode)
NO_ME3(fmi3CompletedIntegratorStep, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *enterEventMode,
       fmi3Boolean *terminateSimulation)
NO_ME3(fmi3SetTime, fmi3Float64 time)
NO_ME3(fmi3SetContinuousStates, const fmi3Float64 continuousStates[], size_t nContinuousStates)
NO_ME3(fmi3GetContinuousStateDerivatives, fmi3Float64 derivatives[], size_t nContinuousStates)
NO_ME3(fmi3GetEventIndicators, fmi3Float64 eventIndicators[], size_t nEventIndicators)
NO_ME3(fmi3GetContinuousStates, fmi3Float64 continuousStates[], size_t nContinuousStates)
NO_ME3(fmi3GetNominalsOfContinuousStates, fmi3Float64 nominals[], size_t nContinuousStates)
NO_ME3(fmi3GetNumberOfEventIndicators, size_t *nEventIndicators)
NO_ME3(fmi3GetNumberOfContinuousStates, size_t *nContinuousStates)
