/* The FMI 2.0 co-simulation binary of an acms-fmu FMU: a thin layer in front of
 * pythonfmu's export library, compiled by `acms build-fmus` (acms_fmu/packaging/shim.py).
 *
 * pythonfmu 0.7's native layer returns fmi2OK for a call its Python side refuses (it only
 * logs an fmi2Error line), and crashes on arguments it does not check (NULL pointers,
 * strings that are not UTF-8, a missing resource location, a NULL or freed FMU state).
 * This layer is the FMU's binary (binaries/linux64/<model>.so); pythonfmu's library lies
 * beside it as PYTHONFMU_LIBRARY and is opened with dlopen at the first fmi2Instantiate.
 * Every fmi2* call here
 *   - checks its arguments first and refuses bad ones with fmi2Error (fmi2Instantiate:
 *     NULL), with a log line through the host's logger;
 *   - forwards to pythonfmu with a logger of its own in between, which records the worst
 *     status logged during the call: the call returns that status when it is worse than
 *     pythonfmu's (fmi2Discard outside fmi2DoStep counts as fmi2Error);
 *   - after an fmi2Fatal, returns fmi2Fatal for every call but fmi2FreeInstance (FMI 2.0,
 *     sec. 2.1.3: the instance is unusable).
 * FMU states are handed out as our own handles, kept in a list per instance: a NULL,
 * freed or foreign state is refused without being dereferenced.
 *
 * Compiled with -DACMS_FMU_GUID='"{...}"' (the GUID of modelDescription.xml). No FMI
 * headers needed: the FMI 2.0 types are declared below as the standard defines them.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#ifndef ACMS_FMU_GUID
#error "compile with -DACMS_FMU_GUID='\"{guid}\"'"
#endif
#define PYTHONFMU_LIBRARY "pythonfmu-export.so"

/* --- FMI 2.0 types (fmi2TypesPlatform.h, fmi2FunctionTypes.h) ------------------------- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#ifdef ACMS_FMI3
/* included by fmi3_shim.c: the FMI 2.0 functions are that layer's internals, not exported */
#define EXPORT static __attribute__((unused))
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* --- pythonfmu's functions, looked up once -------------------------------------------- */
typedef fmi2Component (*InstantiateFn)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                       fmi2Boolean, fmi2Boolean);
typedef void (*FreeInstanceFn)(fmi2Component);
typedef fmi2Status (*VoidFn)(fmi2Component);
typedef fmi2Status (*SetupFn)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*GetRealFn)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*GetIntegerFn)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Integer *);
typedef fmi2Status (*GetStringFn)(fmi2Component, const fmi2ValueReference *, size_t, fmi2String *);
typedef fmi2Status (*SetRealFn)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*SetIntegerFn)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *);
typedef fmi2Status (*SetStringFn)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2String *);
typedef fmi2Status (*StateFn)(fmi2Component, fmi2FMUstate *);
typedef fmi2Status (*SetStateFn)(fmi2Component, fmi2FMUstate);
typedef fmi2Status (*StateSizeFn)(fmi2Component, fmi2FMUstate, size_t *);
typedef fmi2Status (*SerializeFn)(fmi2Component, fmi2FMUstate, fmi2Byte *, size_t);
typedef fmi2Status (*DeserializeFn)(fmi2Component, const fmi2Byte *, size_t, fmi2FMUstate *);
typedef fmi2Status (*DoStepFn)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef fmi2Status (*StatusFn)(fmi2Component, fmi2StatusKind, fmi2Status *);
typedef fmi2Status (*RealStatusFn)(fmi2Component, fmi2StatusKind, fmi2Real *);
typedef fmi2Status (*IntegerStatusFn)(fmi2Component, fmi2StatusKind, fmi2Integer *);
typedef fmi2Status (*StringStatusFn)(fmi2Component, fmi2StatusKind, fmi2String *);

static struct {
    int loaded;
    char error[8192];
    InstantiateFn instantiate;
    FreeInstanceFn free_instance;
    SetupFn setup_experiment;
    VoidFn enter_initialization, exit_initialization, terminate, reset, cancel_step;
    GetRealFn get_real;
    GetIntegerFn get_integer, get_boolean;
    GetStringFn get_string;
    SetRealFn set_real;
    SetIntegerFn set_integer, set_boolean;
    SetStringFn set_string;
    StateFn get_state, free_state;
    SetStateFn set_state;
    StateSizeFn state_size;
    SerializeFn serialize;
    DeserializeFn deserialize;
    DoStepFn do_step;
    StatusFn get_status;
    RealStatusFn get_real_status;
    IntegerStatusFn get_integer_status, get_boolean_status;
    StringStatusFn get_string_status;
} py;

/* pythonfmu's library, from the directory of this binary; 0 with py.error set when not */
static int load_pythonfmu(void)
{
    if (py.loaded)
        return 1;
    Dl_info self;
    if (!dladdr((void *)&load_pythonfmu, &self) || !self.dli_fname) {
        snprintf(py.error, sizeof py.error, "cannot locate the FMU's binary (dladdr)");
        return 0;
    }
    char path[4096];
    const char *slash = strrchr(self.dli_fname, '/');
    int dir = slash ? (int)(slash - self.dli_fname) : 1;
    snprintf(path, sizeof path, "%.*s/%s", dir, slash ? self.dli_fname : ".", PYTHONFMU_LIBRARY);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        const char *why = dlerror();
        snprintf(py.error, sizeof py.error, "cannot load pythonfmu's library %s: %s", path, why ? why : "");
        return 0;
    }
#define LOOKUP(field, name)                                                                        \
    if (!(*(void **)&py.field = dlsym(lib, name))) {                                               \
        snprintf(py.error, sizeof py.error, "pythonfmu's library %s lacks %s", path, name);      \
        return 0;                                                                                  \
    }
    LOOKUP(instantiate, "fmi2Instantiate")
    LOOKUP(free_instance, "fmi2FreeInstance")
    LOOKUP(setup_experiment, "fmi2SetupExperiment")
    LOOKUP(enter_initialization, "fmi2EnterInitializationMode")
    LOOKUP(exit_initialization, "fmi2ExitInitializationMode")
    LOOKUP(terminate, "fmi2Terminate")
    LOOKUP(reset, "fmi2Reset")
    LOOKUP(cancel_step, "fmi2CancelStep")
    LOOKUP(get_real, "fmi2GetReal")
    LOOKUP(get_integer, "fmi2GetInteger")
    LOOKUP(get_boolean, "fmi2GetBoolean")
    LOOKUP(get_string, "fmi2GetString")
    LOOKUP(set_real, "fmi2SetReal")
    LOOKUP(set_integer, "fmi2SetInteger")
    LOOKUP(set_boolean, "fmi2SetBoolean")
    LOOKUP(set_string, "fmi2SetString")
    LOOKUP(get_state, "fmi2GetFMUstate")
    LOOKUP(free_state, "fmi2FreeFMUstate")
    LOOKUP(set_state, "fmi2SetFMUstate")
    LOOKUP(state_size, "fmi2SerializedFMUstateSize")
    LOOKUP(serialize, "fmi2SerializeFMUstate")
    LOOKUP(deserialize, "fmi2DeSerializeFMUstate")
    LOOKUP(do_step, "fmi2DoStep")
    LOOKUP(get_status, "fmi2GetStatus")
    LOOKUP(get_real_status, "fmi2GetRealStatus")
    LOOKUP(get_integer_status, "fmi2GetIntegerStatus")
    LOOKUP(get_boolean_status, "fmi2GetBooleanStatus")
    LOOKUP(get_string_status, "fmi2GetStringStatus")
#undef LOOKUP
    py.loaded = 1;
    return 1;
}

/* --- instances and states --------------------------------------------------------------- */
#define INSTANCE_MAGIC 0x41434d53u /* "ACMS" */
#define STATE_MAGIC 0x53544154u    /* "STAT" */

typedef struct State {
    uint32_t magic;
    fmi2FMUstate inner;
    struct State *next;
    double time; /* the FMI 3.0 layer's independent variable when the state was taken (fmi3_shim.c) */
} State;

/* --- values served from the slave's own array ---------------------------------------
 * A pythonfmu call costs a few microseconds of argument lists and conversions each way;
 * a co-simulation step of the closed loop makes five gets and sets. The slave
 * (acms_fmu/fmu/base.py, VectorSlave) keeps every value by value reference in one
 * array of doubles and hands this layer, once it is stepping, a description of it
 * (acms_fmu_direct_values, called from its Python through ctypes during one of its own
 * calls). fmi2GetReal and fmi2SetReal then read and write that array here when every
 * value reference of the call allows it, and go to Python otherwise (refusals, logging,
 * any mode but stepping, outputs computed on demand). Same doubles, so the same bits. */
#define DIRECT_MAGIC 0x44495232u /* "DIR2": this layout */
enum { DIRECT_NO = 0, DIRECT_YES = 1, DIRECT_FRESH = 2 };
/* the step callback's answer: stepped, or not (fmi2Discard, or worse as logged); or'ed with
 * DIRECT_LOGGED when the slave queued log messages (pythonfmu passes them on at its next call) */
enum { DIRECT_STEPPED = 0, DIRECT_REFUSED = 1, DIRECT_LOGGED = 4 };
typedef struct {
    uint32_t magic;
    uint32_t n;                /* values (value references 0 .. n-1) */
    double *values;            /* the slave's array, by value reference */
    const uint8_t *get;        /* per value reference: DIRECT_NO (Python), DIRECT_YES, or DIRECT_FRESH
                                  (direct once the slave's outputs are fresh, flags[1]) */
    const uint8_t *set;        /* per value reference: 1 when a set may write it here (a Real input) */
    volatile int32_t *flags;   /* [0] the slave is stepping (direct access allowed); [1] its outputs
                                  are fresh; a direct set clears [1] (they follow the inputs) */
    int32_t (*refresh)(void);  /* Python (ctypes): make the outputs fresh; 0 when they are */
    int32_t (*step)(double, double); /* Python (ctypes): the slave's do_step(t, h), DIRECT_* above */
} DirectValues;

typedef struct {
    uint32_t magic;
    fmi2Component inner;
    fmi2CallbackFunctions host;    /* the host's callbacks */
    fmi2CallbackFunctions wrapped; /* given to pythonfmu: our logger, this instance as environment */
    char *name;
    int logging_on;                /* the host's fmi2SetDebugLogging; pythonfmu always logs to us */
    size_t n_categories;
    char **categories;
    fmi2Status worst;              /* the worst status logged during the current call */
    int fatal;
    State *states;
    DirectValues direct;           /* the slave's values, when it handed them (acms_fmu_direct_values) */
    int direct_on;
} Instance;

/* the instance whose call is running on this thread (the slave's Python hands its values to it) */
static __thread Instance *calling;

static int is_utf8(const char *s)
{
    const unsigned char *p = (const unsigned char *)s;
    while (*p) {
        int n;
        uint32_t cp;
        if (*p < 0x80) { p++; continue; }
        else if ((*p & 0xe0) == 0xc0) { n = 1; cp = *p & 0x1f; }
        else if ((*p & 0xf0) == 0xe0) { n = 2; cp = *p & 0x0f; }
        else if ((*p & 0xf8) == 0xf0) { n = 3; cp = *p & 0x07; }
        else return 0;
        p++;
        for (int i = 0; i < n; i++, p++) {
            if ((*p & 0xc0) != 0x80)
                return 0;
            cp = (cp << 6) | (*p & 0x3f);
        }
        if ((n == 1 && cp < 0x80) || (n == 2 && cp < 0x800) || (n == 3 && cp < 0x10000) || cp > 0x10ffff ||
            (cp >= 0xd800 && cp <= 0xdfff))
            return 0; /* overlong, out of range or a surrogate */
    }
    return 1;
}

/* The host's logger with a message that is literal text: '%' doubled, as FMI's
 * printf-style message argument needs (pythonfmu passes its messages as the format). */
static void host_log(const fmi2CallbackFunctions *host, fmi2String instance, fmi2Status status, fmi2String category,
                     const char *message)
{
    if (!host || !host->logger)
        return;
    if (!strchr(message, '%')) {
        host->logger(host->componentEnvironment, instance, status, category, message);
        return;
    }
    size_t n = strlen(message);
    char *escaped = malloc(2 * n + 1);
    if (!escaped)
        return;
    char *q = escaped;
    for (const char *p = message; *p; p++) {
        *q++ = *p;
        if (*p == '%')
            *q++ = '%';
    }
    *q = 0;
    host->logger(host->componentEnvironment, instance, status, category, escaped);
    free(escaped);
}

static const char *CATEGORY[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                 "logStatusFatal", "logStatusPending"};

/* a message of this layer, at the status the call returns */
static void shim_log(Instance *inst, fmi2Status status, const char *fmt, ...)
{
    char message[1536];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    if (inst)
        host_log(&inst->host, inst->name, status, CATEGORY[status], message);
}

/* pythonfmu's messages: recorded for the call's status, passed on when the host asked for
 * them (its fmi2SetDebugLogging) or when they are not OK */
static void wrapped_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                           fmi2String message, ...)
{
    Instance *inst = (Instance *)env;
    if (!inst || inst->magic != INSTANCE_MAGIC || !message)
        return;
    if (status > fmi2Pending)
        status = fmi2Fatal;
    if (status != fmi2Pending && status > inst->worst)
        inst->worst = status;
    int wanted = status >= fmi2Warning;
    if (!wanted && inst->logging_on) {
        wanted = inst->n_categories == 0;
        for (size_t i = 0; !wanted && i < inst->n_categories; i++)
            wanted = category && strcmp(category, inst->categories[i]) == 0;
    }
    if (wanted)
        host_log(&inst->host, instance ? instance : inst->name, status, category, message);
}

static Instance *begin(fmi2Component c, fmi2Status *refused)
{
    Instance *inst = (Instance *)c;
    if (!inst || inst->magic != INSTANCE_MAGIC) {
        *refused = fmi2Error; /* no instance to log to */
        return NULL;
    }
    if (inst->fatal) {
        *refused = fmi2Fatal;
        return NULL;
    }
    inst->worst = fmi2OK;
    calling = inst;
    return inst;
}

/* The slave's values, handed by its Python during one of its calls; 0 when taken, -1 when
 * no call of this layer is running on this thread or the layout is not this one's. */
__attribute__((visibility("default"))) int acms_fmu_direct_values(const DirectValues *direct)
{
    Instance *inst = calling;
    if (!inst || inst->magic != INSTANCE_MAGIC || !direct || direct->magic != DIRECT_MAGIC || !direct->values ||
        !direct->get || !direct->set || !direct->flags || !direct->refresh || !direct->step)
        return -1;
    inst->direct = *direct;
    inst->direct_on = 1;
    return 0;
}

/* fmi2GetReal served from the slave's array: 1 when done, 0 when Python must answer */
static int direct_get(Instance *inst, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    const DirectValues *d = &inst->direct;
    if (!inst->direct_on || !d->flags[0])
        return 0;
    int fresh = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= d->n || d->get[vr[i]] == DIRECT_NO)
            return 0;
        fresh |= d->get[vr[i]] == DIRECT_FRESH;
    }
    if (fresh && !d->flags[1] && (d->refresh() != 0 || !d->flags[1]))
        return 0; /* the outputs cannot be computed: Python says why */
    for (size_t i = 0; i < nvr; i++)
        value[i] = d->values[vr[i]];
    return 1;
}

/* fmi2SetReal into the slave's array: 1 when done, 0 when Python must answer */
static int direct_set(Instance *inst, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    const DirectValues *d = &inst->direct;
    if (!inst->direct_on || !d->flags[0])
        return 0;
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= d->n || !d->set[vr[i]])
            return 0;
    for (size_t i = 0; i < nvr; i++)
        d->values[vr[i]] = value[i];
    d->flags[1] = 0;
    return 1;
}

/* the call's status: pythonfmu's, or worse when its Python side logged worse */
static fmi2Status finish(Instance *inst, fmi2Status status, int is_step)
{
    if (status > fmi2Pending)
        status = fmi2Fatal;
    fmi2Status worst = inst->worst;
    if (worst == fmi2Discard && !is_step)
        worst = fmi2Error; /* fmi2Discard is doStep's status only */
    if (worst > status)
        status = worst;
    if (status == fmi2Fatal)
        inst->fatal = 1;
    return status;
}

#define BEGIN(c)                                                                                   \
    fmi2Status refused_;                                                                           \
    Instance *inst = begin(c, &refused_);                                                          \
    if (!inst)                                                                                     \
        return refused_;

#define REFUSE(...)                                                                                \
    do {                                                                                           \
        shim_log(inst, fmi2Error, __VA_ARGS__);                                                    \
        return fmi2Error;                                                                          \
    } while (0)

#define ARRAYS(call, vr, nvr, value)                                                               \
    if ((nvr) > 0 && (!(vr) || !(value)))                                                          \
        REFUSE(call ": NULL value reference or value array for %zu values", (size_t)(nvr));

/* --- FMI 2.0 common functions ---------------------------------------------------------- */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

/* the directory of a file: URI (file:///p, file:/p, file://localhost/p, %XX decoded), or NULL */
static char *resource_directory(const char *uri)
{
    const char *p;
    if (strncmp(uri, "file://localhost/", 17) == 0)
        p = uri + 16;
    else if (strncmp(uri, "file:///", 8) == 0)
        p = uri + 7;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/')
        p = uri + 5;
    else
        return NULL;
    char *out = malloc(strlen(p) + 1), *q = out;
    if (!out)
        return NULL;
    for (; *p; p++) {
        if (*p == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end || v == 0) {
                free(out);
                return NULL;
            }
            *q++ = (char)v;
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = 0;
    struct stat st;
    if (stat(out, &st) != 0 || !S_ISDIR(st.st_mode)) {
        free(out);
        return NULL;
    }
    return out;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    if (!functions || !functions->logger)
        return NULL; /* FMI 2.0 requires a logger: nothing to report through */
    const fmi2CallbackFunctions *host = functions;
    const char *name = instanceName && is_utf8(instanceName) ? instanceName : "?";
#define REFUSE_INSTANCE(...)                                                                       \
    do {                                                                                           \
        char message_[9216];                                                                       \
        snprintf(message_, sizeof message_, __VA_ARGS__);                                          \
        host_log(host, name, fmi2Error, "logStatusError", message_);                              \
        return NULL;                                                                               \
    } while (0)
    if (!instanceName || !*instanceName || !is_utf8(instanceName))
        REFUSE_INSTANCE("fmi2Instantiate: the instance name is NULL, empty or not UTF-8");
    if (fmuType != fmi2CoSimulation)
        REFUSE_INSTANCE("fmi2Instantiate: this FMU offers co-simulation only (fmuType %d)", (int)fmuType);
    if (!fmuGUID || !is_utf8(fmuGUID) || strcmp(fmuGUID, ACMS_FMU_GUID) != 0)
        REFUSE_INSTANCE("fmi2Instantiate: wrong GUID %s, this FMU's is %s",
                        fmuGUID && is_utf8(fmuGUID) ? fmuGUID : "(NULL or not UTF-8)", ACMS_FMU_GUID);
    if (!fmuResourceLocation || !is_utf8(fmuResourceLocation))
        REFUSE_INSTANCE("fmi2Instantiate: the resource location is NULL or not UTF-8");
    char *directory = resource_directory(fmuResourceLocation);
    if (!directory)
        REFUSE_INSTANCE("fmi2Instantiate: the resource location %.1024s is not a file: URI of a directory",
                        fmuResourceLocation);
    if (!load_pythonfmu()) {
        free(directory);
        REFUSE_INSTANCE("fmi2Instantiate: %s", py.error);
    }
    Instance *inst = calloc(1, sizeof *inst);
    size_t uri_size = strlen(directory) + 8;
    char *uri = malloc(uri_size);
    if (inst)
        inst->name = strdup(instanceName);
    if (!inst || !uri || !inst->name) {
        free(directory);
        free(uri);
        if (inst)
            free(inst->name);
        free(inst);
        REFUSE_INSTANCE("fmi2Instantiate: out of memory");
    }
    snprintf(uri, uri_size, "file://%s", directory); /* pythonfmu strips "file://" and nothing else */
    free(directory);
    inst->magic = INSTANCE_MAGIC;
    inst->host = *functions;
    inst->wrapped = *functions;
    inst->wrapped.logger = wrapped_logger;
    inst->wrapped.componentEnvironment = inst;
    inst->logging_on = loggingOn == fmi2True;
    inst->inner = py.instantiate(instanceName, fmuType, fmuGUID, uri, &inst->wrapped, visible, fmi2True);
    free(uri);
    if (!inst->inner) {
        inst->magic = 0;
        free(inst->name);
        free(inst);
        return NULL; /* pythonfmu has logged why */
    }
    return inst;
#undef REFUSE_INSTANCE
}

static void free_states(Instance *inst)
{
    while (inst->states) {
        State *s = inst->states;
        inst->states = s->next;
        if (!inst->fatal)
            py.free_state(inst->inner, &s->inner);
        s->magic = 0;
        free(s);
    }
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (!inst || inst->magic != INSTANCE_MAGIC)
        return;
    free_states(inst);
    inst->direct_on = 0;
    if (calling == inst)
        calling = NULL;
    py.free_instance(inst->inner);
    inst->magic = 0;
    for (size_t i = 0; i < inst->n_categories; i++)
        free(inst->categories[i]);
    free(inst->categories);
    free(inst->name);
    free(inst);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[])
{
    BEGIN(c)
    ARRAYS("fmi2SetDebugLogging", categories, nCategories, categories)
    for (size_t i = 0; i < nCategories; i++)
        if (!categories[i] || !is_utf8(categories[i]))
            REFUSE("fmi2SetDebugLogging: category %zu is NULL or not UTF-8", i);
    char **copy = nCategories ? calloc(nCategories, sizeof *copy) : NULL;
    if (nCategories && !copy)
        REFUSE("fmi2SetDebugLogging: out of memory");
    for (size_t i = 0; i < nCategories; i++)
        copy[i] = strdup(categories[i]);
    for (size_t i = 0; i < inst->n_categories; i++)
        free(inst->categories[i]);
    free(inst->categories);
    inst->categories = copy;
    inst->n_categories = nCategories;
    inst->logging_on = loggingOn == fmi2True;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN(c)
    return finish(inst, py.setup_experiment(inst->inner, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                            stopTime), 0);
}

#define FORWARD_VOID(fn, field)                                                                    \
    EXPORT fmi2Status fn(fmi2Component c)                                                          \
    {                                                                                              \
        BEGIN(c)                                                                                   \
        return finish(inst, py.field(inst->inner), 0);                                             \
    }
FORWARD_VOID(fmi2EnterInitializationMode, enter_initialization)
FORWARD_VOID(fmi2ExitInitializationMode, exit_initialization)
FORWARD_VOID(fmi2Terminate, terminate)

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN(c)
    inst->direct_on = 0; /* pythonfmu makes a new slave: the old one's values go with it */
    return finish(inst, py.reset(inst->inner), 0);
}
FORWARD_VOID(fmi2CancelStep, cancel_step)

/* --- values ------------------------------------------------------------------------------ */
#define FORWARD_VALUES(fn, field, type)                                                            \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, type value[]) \
    {                                                                                              \
        BEGIN(c)                                                                                   \
        ARRAYS(#fn, vr, nvr, value)                                                                \
        return finish(inst, py.field(inst->inner, vr, nvr, value), 0);                             \
    }
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    BEGIN(c)
    ARRAYS("fmi2GetReal", vr, nvr, value)
    if (nvr > 0 && direct_get(inst, vr, nvr, value))
        return fmi2OK;
    return finish(inst, py.get_real(inst->inner, vr, nvr, value), 0);
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    BEGIN(c)
    ARRAYS("fmi2SetReal", vr, nvr, value)
    if (nvr > 0 && direct_set(inst, vr, nvr, value))
        return fmi2OK;
    return finish(inst, py.set_real(inst->inner, vr, nvr, value), 0);
}
FORWARD_VALUES(fmi2GetInteger, get_integer, fmi2Integer)
FORWARD_VALUES(fmi2GetBoolean, get_boolean, fmi2Boolean)
FORWARD_VALUES(fmi2GetString, get_string, fmi2String)
FORWARD_VALUES(fmi2SetInteger, set_integer, const fmi2Integer)
FORWARD_VALUES(fmi2SetBoolean, set_boolean, const fmi2Boolean)

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    BEGIN(c)
    ARRAYS("fmi2SetString", vr, nvr, value)
    for (size_t i = 0; i < nvr; i++)
        if (!value[i] || !is_utf8(value[i]))
            REFUSE("fmi2SetString: value %zu (value reference %u) is NULL or not UTF-8", i, vr[i]);
    return finish(inst, py.set_string(inst->inner, vr, nvr, value), 0);
}

/* --- co-simulation ------------------------------------------------------------------------ */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                             fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    BEGIN(c)
    if (inst->direct_on) { /* the slave's do_step called once, without pythonfmu's argument handling */
        int32_t answer = inst->direct.step(currentCommunicationPoint, communicationStepSize);
        if (answer & DIRECT_LOGGED) { /* a call of pythonfmu's with no values passes the messages on */
            fmi2ValueReference none = 0;
            fmi2String nothing = NULL;
            py.get_string(inst->inner, &none, 0, &nothing);
        }
        return finish(inst, answer & DIRECT_REFUSED ? fmi2Discard : fmi2OK, 1);
    }
    return finish(inst, py.do_step(inst->inner, currentCommunicationPoint, communicationStepSize,
                                   noSetFMUStatePriorToCurrentPoint), 1);
}

#define FORWARD_STATUS(fn, field, type)                                                            \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2StatusKind s, type *value)                     \
    {                                                                                              \
        BEGIN(c)                                                                                   \
        if (!value)                                                                                \
            REFUSE(#fn ": NULL value pointer");                                                    \
        return finish(inst, py.field(inst->inner, s, value), 0);                                   \
    }
FORWARD_STATUS(fmi2GetStatus, get_status, fmi2Status)
FORWARD_STATUS(fmi2GetRealStatus, get_real_status, fmi2Real)
FORWARD_STATUS(fmi2GetIntegerStatus, get_integer_status, fmi2Integer)
FORWARD_STATUS(fmi2GetBooleanStatus, get_boolean_status, fmi2Boolean)
FORWARD_STATUS(fmi2GetStringStatus, get_string_status, fmi2String)

/* capabilities the model description does not declare: refused */
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real df[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)df;
    BEGIN(c)
    REFUSE("fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative is false)");
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    BEGIN(c)
    REFUSE("fmi2SetRealInputDerivatives: not provided (canInterpolateInputs is false)");
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    BEGIN(c)
    REFUSE("fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder is 0)");
}

/* --- FMU states ------------------------------------------------------------------------------ */
static State *find_state(Instance *inst, fmi2FMUstate handle, State ***link)
{
    for (State **p = &inst->states; *p; p = &(*p)->next)
        if ((void *)*p == handle) {
            if (link)
                *link = p;
            return *p;
        }
    return NULL;
}

static State *new_state(Instance *inst)
{
    State *s = calloc(1, sizeof *s);
    if (s) {
        s->magic = STATE_MAGIC;
        s->next = inst->states;
        inst->states = s;
    }
    return s;
}

static void drop_state(Instance *inst, State *s)
{
    State **link;
    if (find_state(inst, s, &link))
        *link = s->next;
    s->magic = 0;
    free(s);
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(c)
    if (!FMUstate)
        REFUSE("fmi2GetFMUstate: NULL state pointer");
    State *s = NULL;
    if (*FMUstate) {
        s = find_state(inst, *FMUstate, NULL);
        if (!s)
            REFUSE("fmi2GetFMUstate: *FMUstate is neither NULL nor a state of this instance");
        if (s->inner) { /* overwritten: pythonfmu makes a new one */
            py.free_state(inst->inner, &s->inner);
            s->inner = NULL;
        }
    } else if (!(s = new_state(inst))) {
        REFUSE("fmi2GetFMUstate: out of memory");
    }
    fmi2Status status = finish(inst, py.get_state(inst->inner, &s->inner), 0);
    if (status >= fmi2Error || !s->inner) {
        drop_state(inst, s);
        *FMUstate = NULL;
        return status > fmi2Error ? status : fmi2Error;
    }
    *FMUstate = s;
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN(c)
    State *s = FMUstate ? find_state(inst, FMUstate, NULL) : NULL;
    if (!s)
        REFUSE("fmi2SetFMUstate: %s", FMUstate ? "not a state of this instance (foreign or freed)" : "NULL state");
    return finish(inst, py.set_state(inst->inner, s->inner), 0);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(c)
    if (!FMUstate || !*FMUstate)
        return fmi2OK; /* FMI 2.0: nothing to free */
    State *s = find_state(inst, *FMUstate, NULL);
    if (!s)
        REFUSE("fmi2FreeFMUstate: not a state of this instance (foreign or freed)");
    fmi2Status status = finish(inst, py.free_state(inst->inner, &s->inner), 0);
    drop_state(inst, s);
    *FMUstate = NULL;
    return status;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN(c)
    State *s = FMUstate ? find_state(inst, FMUstate, NULL) : NULL;
    if (!s || !size)
        REFUSE("fmi2SerializedFMUstateSize: %s", !size ? "NULL size pointer" : "not a state of this instance");
    return finish(inst, py.state_size(inst->inner, s->inner, size), 0);
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                        size_t size)
{
    BEGIN(c)
    State *s = FMUstate ? find_state(inst, FMUstate, NULL) : NULL;
    if (!s)
        REFUSE("fmi2SerializeFMUstate: not a state of this instance");
    if (!serializedState && size > 0)
        REFUSE("fmi2SerializeFMUstate: NULL buffer for %zu bytes", size);
    size_t needed = 0;
    fmi2Status status = finish(inst, py.state_size(inst->inner, s->inner, &needed), 0);
    if (status >= fmi2Error)
        return status;
    if (size < needed)
        REFUSE("fmi2SerializeFMUstate: buffer of %zu bytes, the state needs %zu", size, needed);
    return finish(inst, py.serialize(inst->inner, s->inner, serializedState, size), 0);
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                          fmi2FMUstate *FMUstate)
{
    BEGIN(c)
    if (!FMUstate || (!serializedState && size > 0))
        REFUSE("fmi2DeSerializeFMUstate: NULL %s", !FMUstate ? "state pointer" : "bytes");
    if (*FMUstate) { /* FMI 2.0: a new state is created; an old one given here is the host's to free */
        if (!find_state(inst, *FMUstate, NULL))
            REFUSE("fmi2DeSerializeFMUstate: *FMUstate is neither NULL nor a state of this instance");
    }
    State *s = new_state(inst);
    if (!s)
        REFUSE("fmi2DeSerializeFMUstate: out of memory");
    static const fmi2Byte empty[1] = {0};
    fmi2Status status = finish(inst, py.deserialize(inst->inner, size ? serializedState : empty, size, &s->inner), 0);
    if (status >= fmi2Error || !s->inner) {
        drop_state(inst, s);
        return status > fmi2Error ? status : fmi2Error;
    }
    *FMUstate = s;
    return status;
}

/* --- Model Exchange: not offered (refused at fmi2Instantiate; no instance reaches these) --- */
#define NO_ME(fn, ...)                                                                             \
    EXPORT fmi2Status fn(fmi2Component c, __VA_ARGS__)                                             \
    {                                                                                              \
        BEGIN(c)                                                                                   \
        REFUSE(#fn ": this FMU offers co-simulation only");                                        \
    }
#define NO_ME_VOID(fn)                                                                             \
    EXPORT fmi2Status fn(fmi2Component c)                                                          \
    {                                                                                              \
        BEGIN(c)                                                                                   \
        REFUSE(#fn ": this FMU offers co-simulation only");                                        \
    }
NO_ME_VOID(fmi2EnterEventMode)
NO_ME_VOID(fmi2EnterContinuousTimeMode)
NO_ME(fmi2NewDiscreteStates, void *eventInfo)
NO_ME(fmi2CompletedIntegratorStep, fmi2Boolean noSetFMUStatePriorToCurrentPoint, fmi2Boolean *enterEventMode,
      fmi2Boolean *terminateSimulation)
NO_ME(fmi2SetTime, fmi2Real time)
NO_ME(fmi2SetContinuousStates, const fmi2Real x[], size_t nx)
NO_ME(fmi2GetDerivatives, fmi2Real derivatives[], size_t nx)
NO_ME(fmi2GetEventIndicators, fmi2Real eventIndicators[], size_t ni)
NO_ME(fmi2GetContinuousStates, fmi2Real x[], size_t nx)
NO_ME(fmi2GetNominalsOfContinuousStates, fmi2Real x_nominal[], size_t nx)
