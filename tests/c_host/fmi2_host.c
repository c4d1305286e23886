/* A minimal FMI 2.0 co-simulation host, loading an FMU binary as C FMI tools do
 * (FMU Compliance Checker, fmusim): dlopen with RTLD_NOW | RTLD_LOCAL, no Python in the
 * process. Used by tests/test_fmu_c_host.py.
 *
 * usage: fmi2_host BINARY RESOURCE_URI GUID STEP N_STEPS [set VR VALUE]... [get VR]...
 *
 * "set" values are applied in Initialization Mode (parameters and inputs); after N_STEPS
 * steps of STEP seconds each "get" value is printed as "VR VALUE" on stdout. Every FMI
 * call must return fmi2OK: otherwise the host names the call on stderr and exits 2.
 * fmi2Instantiate returning NULL exits 3. Log messages go to stderr.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VARS 256

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    fprintf(stderr, "[%s] status=%d category=%s: %s\n", instance ? instance : "", (int)status,
            category ? category : "", message ? message : "");
}

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(4);
    }
    return f;
}

static void check(fmi2Status status, const char *call)
{
    if (status != fmi2OK) {
        fprintf(stderr, "%s returned %d\n", call, (int)status);
        exit(2);
    }
}

int main(int argc, char **argv)
{
    if (argc < 6) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID STEP N_STEPS [set VR VALUE]... [get VR]...\n", argv[0]);
        return 64;
    }
    const char *binary = argv[1], *resources = argv[2], *guid = argv[3];
    double step = atof(argv[4]);
    long n_steps = atol(argv[5]);
    fmi2ValueReference set_vr[MAX_VARS], get_vr[MAX_VARS];
    fmi2Real set_value[MAX_VARS], got[MAX_VARS];
    size_t n_set = 0, n_get = 0;
    for (int i = 6; i < argc; i++) {
        if (strcmp(argv[i], "set") == 0 && i + 2 < argc && n_set < MAX_VARS) {
            set_vr[n_set] = (fmi2ValueReference)atol(argv[i + 1]);
            set_value[n_set++] = atof(argv[i + 2]);
            i += 2;
        } else if (strcmp(argv[i], "get") == 0 && i + 1 < argc && n_get < MAX_VARS) {
            get_vr[n_get++] = (fmi2ValueReference)atol(argv[++i]);
        } else {
            fprintf(stderr, "bad argument %s\n", argv[i]);
            return 64;
        }
    }

    void *lib = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 5;
    }
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)symbol(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)symbol(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)symbol(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = (fmi2ExitInitializationModeTYPE *)symbol(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)symbol(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)symbol(lib, "fmi2GetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)symbol(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)symbol(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)symbol(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("host", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate returned NULL\n");
        dlclose(lib);
        return 3;
    }
    check(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    check(enter(c), "fmi2EnterInitializationMode");
    if (n_set) check(set_real(c, set_vr, n_set, set_value), "fmi2SetReal");
    check(exit_init(c), "fmi2ExitInitializationMode");
    for (long k = 0; k < n_steps; k++) check(do_step(c, k * step, step, fmi2True), "fmi2DoStep");
    if (n_get) check(get_real(c, get_vr, n_get, got), "fmi2GetReal");
    for (size_t i = 0; i < n_get; i++) printf("%u %.17g\n", (unsigned)get_vr[i], got[i]);
    fflush(stdout);
    check(terminate(c), "fmi2Terminate");
    free_instance(c);
    dlclose(lib);
    return 0;
}
