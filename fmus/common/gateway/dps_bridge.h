/*
 * dps_bridge.h - the interface between the FMU's gateway and its Python bridge.
 *
 * An FMU built by dps-cosim carries two shared libraries, both compiled by the build with gcc:
 *
 *   binaries/linux64/<modelIdentifier>.so    the gateway (fmi2_gateway.c): plain C11 + POSIX,
 *                                            no Python headers, no NEEDED libpython. It exports
 *                                            only the fmi2* functions and owns the FMI 2.0
 *                                            co-simulation state machine, the registries of live
 *                                            instances and FMU states, the resource URI, the
 *                                            logging, and finding a Python C API for the bridge.
 *   binaries/linux64/dps/libdps_pybridge.so  the bridge (dps_pybridge.c): compiled against the
 *                                            build Python's headers but NOT linked to libpython;
 *                                            its Python symbols resolve from the global scope
 *                                            (the host's Python, or the libpython the gateway
 *                                            opened RTLD_GLOBAL). It drives the pythonfmu model
 *                                            object as pythonfmu's own binary did. It exports one
 *                                            symbol, dps_bridge_api.
 *
 * The bridge lives under binaries/ because it is platform code like the gateway, in a folder of
 * its own so that no tool mistakes it for the FMU's binary.
 *
 * Python start-up: resources/dps_python.txt
 * -----------------------------------------
 * One "key=value" per line, written by the build (orchestrator/fmu/gateway.py, and
 * orchestrator/fmu/standalone.py for a standalone FMU); unknown keys are ignored, so later
 * versions can add some:
 *
 *   version=3.11        major.minor of the Python the bridge was compiled for (required)
 *   libpython=PATH      the libpython to open in a host without Python
 *   home=PATH           that Python's home (sys.prefix) for an interpreter we start
 *   standalone=0|1      1: the FMU carries its own interpreter (see below); default 0
 *   path=PATH           standalone only, repeatable: the module search path, in order
 *   preload=PATH        standalone only, repeatable: a library opened before libpython, in order
 *
 * Default FMUs (standalone=0; paths absolute, those of the build machine):
 *   - In a process that already has a Python (Py_IsInitialized is found in the global scope,
 *     e.g. fmpy), or that has a libpython loaded at all (found with dl_iterate_phdr), that Python
 *     is used and no other libpython is ever loaded. Its major.minor (Py_GetVersion) must equal
 *     `version`; otherwise fmi2Instantiate fails with a message naming both.
 *   - Otherwise (a C host) the gateway opens `libpython` RTLD_NOW | RTLD_GLOBAL. When that file
 *     is missing or unusable it looks for a compatible one (same major.minor): first
 *     $DPS_PYTHON (a libpython, or a python executable whose libpython is derived from it:
 *     <prefix>/lib/libpython3.X.so.1.0 and .so next to realpath(exe)/../lib, and Debian's
 *     <prefix>/lib/<multiarch>/libpython3.X.so.1.0), then python3.X on PATH the same way. The
 *     failure message lists every path tried and why each failed. The interpreter is started
 *     with PyConfig_InitPythonConfig, home = `home` (or the derived prefix) unless PYTHONHOME is
 *     set, and without Python's signal handlers (the host owns SIGINT).
 *
 * Standalone FMUs (standalone=1; libpython, home, path and preload relative to resources/,
 *   e.g. libpython=python/lib/libpython3.11.so.1.0, home=python, path=python/lib/python311.zip,
 *   preload=python/lib/libz.so.1, ...):
 *   - In a C host the gateway first opens each preload by path (RTLD_LOCAL, in order, each after
 *     those it needs; one whose file name, its SONAME, the process already holds is skipped), so
 *     that the libraries libpython and the extension modules need resolve to the FMU's copies.
 *     Then it opens that libpython (nothing else: no fallback) and the bridge starts it with an
 *     isolated configuration (PyConfig_InitIsolatedConfig: no user site, no PYTHON* environment
 *     variables, safe_path), no site module, no path warnings, home, program name
 *     <home>/bin/pythonX.Y (so PATH is not searched) and module_search_paths from the file, so
 *     everything it imports is inside the FMU.
 *   - In a Python host the host's interpreter runs the model, as for default FMUs; a different
 *     major.minor is refused at fmi2Instantiate with a message that says the FMU carries another
 *     Python. The bundle's libpython is never loaded next to it.
 *
 * Once started by us the interpreter is never finalised (no Py_Finalize at unload or at exit:
 * finalising under the feet of the host's exit handlers was pythonfmu's use-after-free), and
 * the GIL is released right after start-up (PyEval_SaveThread), so any host thread can take it
 * with PyGILState_Ensure. The gateway and the bridge have no constructors, destructors or
 * atexit handlers. libpython, once opened, is never unloaded; the bridge is unloaded when the
 * last instance of its gateway is freed (it leaves nothing in Python that points into it), so
 * a host that extracts the FMU afresh for every run does not collect one bridge per run.
 *
 * The calls
 * ---------
 * Every function returns an fmi2Status and reports through the instance's log function, which
 * the gateway forwards to the host; the gateway returns the worst of the two. All of them take
 * and release the GIL themselves. Value arrays are the host's, passed through; the bridge
 * checks nothing the gateway has already checked (state, NULL arrays with n > 0, n == 0).
 */
#ifndef DPS_BRIDGE_H
#define DPS_BRIDGE_H

#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* Bumped whenever DpsBridgeApi changes; the gateway refuses a bridge with another value. */
#define DPS_BRIDGE_ABI 1

/* Where the gateway finds the bridge, relative to its own folder (binaries/linux64/). */
#define DPS_BRIDGE_RELPATH "dps/libdps_pybridge.so"

/* Name of the one symbol the bridge exports. */
#define DPS_BRIDGE_SYMBOL "dps_bridge_api"

/* The instance's logger: the message is literal text, not a format. */
typedef void (*DpsLogFn)(void *context, fmi2Status status, const char *category, const char *message);

typedef struct {
    int standalone;            /* 1: isolated configuration (a bundled interpreter) */
    const char *home;          /* Python home, or NULL to leave it to Python */
    const char *const *paths;  /* standalone: the module search path (absolute paths) */
    size_t nPaths;
} DpsStartOptions;

typedef struct {
    const char *instanceName;    /* the host's bytes (any encoding; decoded with surrogateescape) */
    const char *resources;       /* absolute path of the resources folder */
    const char *modelIdentifier; /* the gateway's file name without ".so" */
    int visible;
    DpsLogFn log;
    void *logContext;
} DpsInstanceArgs;

/* The bridge's per-instance data (opaque to the gateway). */
typedef struct DpsSlave DpsSlave;

typedef struct {
    int abi;                     /* DPS_BRIDGE_ABI */
    unsigned long pythonVersion; /* PY_VERSION_HEX of the headers the bridge was built with */

    /*
     * Start the interpreter when none runs, then release the GIL; a no-op when one runs.
     * Returns 0, or -1 with a message in err. A failed start is not retried.
     */
    int (*start)(const DpsStartOptions *options, char *err, size_t errSize);

    /* NULL on failure (after logging why through args->log). */
    DpsSlave *(*instantiate)(const DpsInstanceArgs *args);
    void (*freeInstance)(DpsSlave *slave);
    fmi2Status (*reset)(DpsSlave *slave);

    fmi2Status (*setupExperiment)(DpsSlave *slave, int toleranceDefined, double tolerance,
                                  double startTime, int stopTimeDefined, double stopTime);
    fmi2Status (*enterInitializationMode)(DpsSlave *slave);
    fmi2Status (*exitInitializationMode)(DpsSlave *slave);
    fmi2Status (*terminate)(DpsSlave *slave);
    /* fmi2OK, fmi2Discard when do_step returned False, fmi2Error on an exception. */
    fmi2Status (*doStep)(DpsSlave *slave, double currentTime, double stepSize);

    fmi2Status (*getReal)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]);
    fmi2Status (*setReal)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]);
    fmi2Status (*getInteger)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]);
    fmi2Status (*setInteger)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr,
                             const fmi2Integer value[]);
    fmi2Status (*getBoolean)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]);
    fmi2Status (*setBoolean)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr,
                             const fmi2Boolean value[]);
    /*
     * value[i] point into one malloc'd block returned in *block (NULL when nothing was
     * allocated); the caller frees it, which the gateway does at the instance's next call.
     */
    fmi2Status (*getString)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr, fmi2String value[],
                            char **block);
    fmi2Status (*setString)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr,
                            const fmi2String value[]);

    /* FMU states are Python objects (new references) held by the gateway's state records. */
    fmi2Status (*getState)(DpsSlave *slave, void **state);
    fmi2Status (*setState)(DpsSlave *slave, void *state);
    void (*freeState)(void *state);
    /* *bytes is malloc'd (the caller frees it). */
    fmi2Status (*serializeState)(DpsSlave *slave, void *state, unsigned char **bytes, size_t *size);
    fmi2Status (*deserializeState)(DpsSlave *slave, const unsigned char *bytes, size_t size, void **state);

    fmi2Status (*setRealInputDerivatives)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr,
                                          const fmi2Integer order[], const fmi2Real value[]);
    fmi2Status (*getRealOutputDerivatives)(DpsSlave *slave, const fmi2ValueReference vr[], size_t nvr,
                                           const fmi2Integer order[], fmi2Real value[]);
} DpsBridgeApi;

typedef const DpsBridgeApi *DpsBridgeApiFn(void);

/* "<who>: <what>: <formatted>" (or "<who>: <formatted>" when what is NULL) in a buffer sized
 * to fit, which the caller frees; NULL when it cannot be made. Both libraries' loggers use it:
 * names, tracebacks and the lists of what was tried have no fixed bound. */
static inline char *dps_vformat(const char *who, const char *what, const char *fmt, va_list args)
{
    size_t head = strlen(who) + 2 + (what != NULL ? strlen(what) + 2 : 0);
    va_list copy;
    int length;
    char *message;
    va_copy(copy, args);
    length = vsnprintf(NULL, 0, fmt, copy);
    va_end(copy);
    message = length >= 0 ? malloc(head + (size_t)length + 1) : NULL;
    if (message == NULL) {
        return NULL;
    }
    snprintf(message, head + 1, what != NULL ? "%s: %s: " : "%s: ", who, what);
    vsnprintf(message + head, (size_t)length + 1, fmt, args);
    return message;
}

#endif /* DPS_BRIDGE_H */
