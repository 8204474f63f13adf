/*
 * fmi2_gateway.c - FMI 2.0 Co-Simulation gateway in front of pythonfmu.
 *
 * This library becomes binaries/linux64/<modelIdentifier>.so of an FMU built
 * with pythonfmu; pythonfmu's own binary is moved next to it, to
 * binaries/linux64/pythonfmu/libpythonfmu-export.so, and is loaded on the
 * first fmi2Instantiate.  Every FMI call is forwarded to pythonfmu, and the
 * gateway fixes the following pythonfmu behaviour:
 *
 *  - Status: pythonfmu turns every Python exception into fmi2Fatal and has no
 *    way to return fmi2Error.  The gateway records the worst status logged
 *    during a call and returns max(pythonfmu's status, worst logged status),
 *    so Python code that logs an error (Fmi2Slave.log(msg, Fmi2Status.error))
 *    makes the call return fmi2Error, a logged warning gives fmi2Warning.
 *  - Logging: pythonfmu hands each message to the logger as the printf
 *    format string and only forwards messages while debug logging is on.
 *    The gateway keeps pythonfmu's debug logging permanently on, treats the
 *    incoming text literally, and forwards it to the host as "%s", message:
 *    always for status >= fmi2Warning, and for fmi2OK only when the host
 *    enabled debug logging (loggingOn / fmi2SetDebugLogging, which the
 *    gateway handles itself).
 *  - Resource location: pythonfmu only strips a literal "file://" prefix and
 *    only decodes "%20" (and crashes on anything else).  The gateway accepts
 *    file:///p, file:/p, file://localhost/p and plain absolute paths, checks
 *    the directory exists, and passes pythonfmu "file://" + path with only
 *    spaces encoded.
 *
 * Plain C11 + POSIX (dladdr/dlopen need _GNU_SOURCE on glibc).
 * Build: cc -std=c11 -O2 -fPIC -shared -fvisibility=hidden -Wall -Wextra
 *           -Werror -I<fmpy/c-code> fmi2_gateway.c -o <MI>.so -ldl -pthread
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <errno.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "fmi2Functions.h"

/* Marker so tooling can recognise a gateway binary (see orchestrator/gateway.py). */
__attribute__((used)) static const char gateway_marker[] = "FMI2_PYTHONFMU_GATEWAY_V1";

#define GATEWAY_INNER_RELPATH "pythonfmu/libpythonfmu-export.so"
#define GATEWAY_MSG_MAX 2048

/* ------------------------------------------------------------------------ */
/* The inner (pythonfmu) API, resolved with dlsym.                          */
/* ------------------------------------------------------------------------ */

#define GATEWAY_INNER_FUNCTIONS(X)                                                                 \
    X(fmi2SetDebugLogging)                                                                         \
    X(fmi2Instantiate)                                                                             \
    X(fmi2FreeInstance)                                                                            \
    X(fmi2SetupExperiment)                                                                         \
    X(fmi2EnterInitializationMode)                                                                 \
    X(fmi2ExitInitializationMode)                                                                  \
    X(fmi2Terminate)                                                                               \
    X(fmi2Reset)                                                                                   \
    X(fmi2GetReal)                                                                                 \
    X(fmi2GetInteger)                                                                              \
    X(fmi2GetBoolean)                                                                              \
    X(fmi2GetString)                                                                               \
    X(fmi2SetReal)                                                                                 \
    X(fmi2SetInteger)                                                                              \
    X(fmi2SetBoolean)                                                                              \
    X(fmi2SetString)                                                                               \
    X(fmi2GetFMUstate)                                                                             \
    X(fmi2SetFMUstate)                                                                             \
    X(fmi2FreeFMUstate)                                                                            \
    X(fmi2SerializedFMUstateSize)                                                                  \
    X(fmi2SerializeFMUstate)                                                                       \
    X(fmi2DeSerializeFMUstate)                                                                     \
    X(fmi2GetDirectionalDerivative)                                                                \
    X(fmi2SetRealInputDerivatives)                                                                 \
    X(fmi2GetRealOutputDerivatives)                                                                \
    X(fmi2DoStep)                                                                                  \
    X(fmi2CancelStep)                                                                              \
    X(fmi2GetStatus)                                                                               \
    X(fmi2GetRealStatus)                                                                           \
    X(fmi2GetIntegerStatus)                                                                        \
    X(fmi2GetBooleanStatus)                                                                        \
    X(fmi2GetStringStatus)

typedef struct {
#define GATEWAY_DECLARE_MEMBER(name) name##TYPE *name;
    GATEWAY_INNER_FUNCTIONS(GATEWAY_DECLARE_MEMBER)
#undef GATEWAY_DECLARE_MEMBER
} GatewayInnerApi;

static pthread_mutex_t s_load_mutex = PTHREAD_MUTEX_INITIALIZER;
static int s_load_state = 0; /* 0: not tried, 1: loaded, -1: failed (not retried) */
static char s_load_error[GATEWAY_MSG_MAX];
static GatewayInnerApi s_inner;

/* ------------------------------------------------------------------------ */
/* Per-instance state.                                                       */
/* ------------------------------------------------------------------------ */

typedef struct {
    fmi2Component inner;                  /* pythonfmu's component */
    fmi2CallbackFunctions host;           /* copy of the host's callbacks */
    fmi2CallbackFunctions innerCallbacks; /* what pythonfmu gets; lives as long as the instance */
    char *instanceName;                   /* the host's instance name */
    int debugLogging;                     /* host's loggingOn / fmi2SetDebugLogging */
    size_t nCategories;                   /* 0: all categories */
    char **categories;
    fmi2Status worst;                     /* worst status logged during the current call */
} GatewayInstance;

static const char *gateway_default_category(fmi2Status status)
{
    switch (status) {
    case fmi2Warning:
        return "logStatusWarning";
    case fmi2Discard:
        return "logStatusDiscard";
    case fmi2Error:
        return "logStatusError";
    case fmi2Fatal:
        return "logStatusFatal";
    default:
        return "logAll";
    }
}

static int gateway_category_enabled(const GatewayInstance *gw, const char *category)
{
    size_t i;
    if (!gw->debugLogging) {
        return 0;
    }
    if (gw->nCategories == 0) {
        return 1;
    }
    for (i = 0; i < gw->nCategories; ++i) {
        if (strcmp(gw->categories[i], "logAll") == 0 || strcmp(gw->categories[i], category) == 0) {
            return 1;
        }
    }
    return 0;
}

/* Record the status and pass the (literal) message on to the host. */
static void gateway_emit(GatewayInstance *gw, fmi2Status status, const char *category, const char *message)
{
    if ((int)status > (int)gw->worst && (int)status <= (int)fmi2Fatal) {
        gw->worst = status;
    }
    if (category == NULL || category[0] == '\0') {
        category = gateway_default_category(status);
    }
    if (message == NULL) {
        message = "";
    }
    if (gw->host.logger == NULL) {
        return;
    }
    if (status == fmi2OK && !gateway_category_enabled(gw, category)) {
        return;
    }
    gw->host.logger(gw->host.componentEnvironment, gw->instanceName, status, category, "%s", message);
}

/* The gateway's own messages (these are real format strings, written here). */
__attribute__((format(printf, 3, 4))) static void gateway_log(GatewayInstance *gw, fmi2Status status,
                                                               const char *fmt, ...)
{
    char buffer[GATEWAY_MSG_MAX];
    va_list args;
    va_start(args, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, args);
    va_end(args);
    gateway_emit(gw, status, NULL, buffer);
}

/*
 * Logger handed to pythonfmu.  pythonfmu passes the message text itself as
 * the "format" argument, so it is treated as literal text and the variadic
 * arguments are ignored.
 */
static void gateway_logger(fmi2ComponentEnvironment componentEnvironment, fmi2String instanceName,
                           fmi2Status status, fmi2String category, fmi2String message, ...)
{
    GatewayInstance *gw = (GatewayInstance *)componentEnvironment;
    (void)instanceName;
    if (gw == NULL) {
        return;
    }
    gateway_emit(gw, status, category, message);
}

/* stepFinished is only relevant for asynchronous doStep; re-target it at the host's environment. */
static void gateway_step_finished(fmi2ComponentEnvironment componentEnvironment, fmi2Status status)
{
    GatewayInstance *gw = (GatewayInstance *)componentEnvironment;
    if (gw != NULL && gw->host.stepFinished != NULL) {
        gw->host.stepFinished(gw->host.componentEnvironment, status);
    }
}

static void gateway_clear_categories(GatewayInstance *gw)
{
    size_t i;
    for (i = 0; i < gw->nCategories; ++i) {
        free(gw->categories[i]);
    }
    free(gw->categories);
    gw->categories = NULL;
    gw->nCategories = 0;
}

static void gateway_instance_free(GatewayInstance *gw)
{
    if (gw == NULL) {
        return;
    }
    gateway_clear_categories(gw);
    free(gw->instanceName);
    free(gw);
}

/* Start of a forwarded call: NULL for an unusable component. */
static GatewayInstance *gateway_begin(fmi2Component c)
{
    GatewayInstance *gw = (GatewayInstance *)c;
    if (gw == NULL || gw->inner == NULL) {
        return NULL;
    }
    gw->worst = fmi2OK;
    return gw;
}

/* End of a forwarded call: the worse of the inner status and anything logged. */
static fmi2Status gateway_end(GatewayInstance *gw, fmi2Status status)
{
    if (status == fmi2Pending) {
        return status;
    }
    return (int)gw->worst > (int)status ? gw->worst : status;
}

/* ------------------------------------------------------------------------ */
/* Loading pythonfmu.                                                        */
/* ------------------------------------------------------------------------ */

static void gateway_set_load_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

/*
 * Make the Python C API visible to pythonfmu in any host.
 *
 * pythonfmu's binary calls the C API but does not link libpython, so a C host that dlopens the
 * FMU (RTLD_LOCAL, as FMIL, OMSimulator and libcosim do) has no _Py_NoneStruct. A Python host
 * (fmpy) already has the API in its global scope: nothing to do. Otherwise the build recorded
 * the libpython it was made with in resources/dps_python.txt ("libpython=…", "home=…"); it is
 * opened RTLD_GLOBAL so pythonfmu and numpy's extension modules resolve against it, and, when
 * no interpreter runs yet and PYTHONHOME is unset, the Python home is set to its prefix (so
 * the result does not depend on which python3 comes first on PATH). Called with s_load_mutex
 * held; returns nonzero on success (errors go to s_load_error).
 */
static int gateway_preload_python_hook(const char *resourcesDir)
{
    char file[4096];
    char line[4096];
    char libpython[4096] = "";
    char home[4096] = "";
    FILE *fh;
    void *handle;
    int (*isInitialized)(void);

    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) {
        return 1;
    }
    if (resourcesDir == NULL ||
        snprintf(file, sizeof file, "%s/dps_python.txt", resourcesDir) >= (int)sizeof file) {
        gateway_set_load_error("gateway: the resource folder path is too long");
        return 0;
    }
    fh = fopen(file, "r");
    if (fh == NULL) {
        gateway_set_load_error("gateway: this FMU runs Python, but %s is missing, so the Python it "
                               "was built with is unknown; rebuild it with `dps-cosim build`", file);
        return 0;
    }
    while (fgets(line, sizeof line, fh) != NULL) {
        line[strcspn(line, "\r\n")] = '\0';
        if (strncmp(line, "libpython=", 10) == 0) {
            snprintf(libpython, sizeof libpython, "%s", line + 10);
        } else if (strncmp(line, "home=", 5) == 0) {
            snprintf(home, sizeof home, "%s", line + 5);
        }
    }
    fclose(fh);
    if (libpython[0] == '\0') {
        gateway_set_load_error("gateway: %s names no libpython", file);
        return 0;
    }
    dlerror();
    handle = dlopen(libpython, RTLD_NOW | RTLD_GLOBAL);
    if (handle == NULL) {
        const char *err = dlerror();
        gateway_set_load_error(
            "gateway: this FMU runs Python and needs the Python it was built with, %s (%s). "
            "On another machine install that Python version with numpy and scipy (pip install "
            "dps-cosim) and rebuild the FMU with `dps-cosim build`, or package an environment "
            "with `pythonfmu deploy`",
            libpython, err ? err : "dlopen failed");
        return 0;
    }
    memcpy(&isInitialized, &(void *){dlsym(handle, "Py_IsInitialized")}, sizeof isInitialized);
    if (isInitialized != NULL && !isInitialized() && getenv("PYTHONHOME") == NULL && home[0] != '\0') {
        setenv("PYTHONHOME", home, 0);
    }
    return 1;
}

static void gateway_set_load_error(const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    vsnprintf(s_load_error, sizeof s_load_error, fmt, args);
    va_end(args);
}

static int gateway_do_load(const char *resourcesDir)
{
    Dl_info info;
    const char *slash;
    char *path;
    size_t dirLength;
    void *handle;
    const char *err;

    memset(&info, 0, sizeof info);
    if (dladdr((const void *)&s_load_state, &info) == 0 || info.dli_fname == NULL) {
        err = dlerror();
        gateway_set_load_error("gateway: dladdr could not locate the gateway library: %s",
                               err ? err : "unknown error");
        return 0;
    }
    slash = strrchr(info.dli_fname, '/');
    if (slash == NULL) {
        gateway_set_load_error("gateway: cannot determine the directory of the gateway library '%s'",
                               info.dli_fname);
        return 0;
    }
    dirLength = (size_t)(slash - info.dli_fname);
    path = malloc(dirLength + 1 + sizeof GATEWAY_INNER_RELPATH);
    if (path == NULL) {
        gateway_set_load_error("gateway: out of memory");
        return 0;
    }
    memcpy(path, info.dli_fname, dirLength);
    path[dirLength] = '/';
    memcpy(path + dirLength + 1, GATEWAY_INNER_RELPATH, sizeof GATEWAY_INNER_RELPATH);

    if (!gateway_preload_python_hook(resourcesDir)) {
        free(path);
        return 0;
    }

    dlerror();
    /* Never dlclose'd: pythonfmu runs a thread and keeps interpreter state. */
    handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        err = dlerror();
        gateway_set_load_error("gateway: dlopen of pythonfmu binary '%s' failed: %s", path,
                               err ? err : "unknown error");
        free(path);
        return 0;
    }

#define GATEWAY_RESOLVE(name)                                                                      \
    do {                                                                                           \
        void *sym_;                                                                                \
        dlerror();                                                                                 \
        sym_ = dlsym(handle, #name);                                                               \
        if (sym_ == NULL) {                                                                        \
            err = dlerror();                                                                       \
            gateway_set_load_error("gateway: symbol %s not found in '%s': %s", #name, path,        \
                                   err ? err : "NULL symbol");                                     \
            free(path);                                                                            \
            return 0;                                                                              \
        }                                                                                          \
        memcpy(&s_inner.name, &sym_, sizeof sym_);                                                 \
    } while (0);
    GATEWAY_INNER_FUNCTIONS(GATEWAY_RESOLVE)
#undef GATEWAY_RESOLVE

    free(path);
    return 1;
}

/* Load pythonfmu once per process; the outcome (also a failure) is kept. */
static int gateway_load_inner(const char *resourcesDir)
{
    int ok;
    pthread_mutex_lock(&s_load_mutex);
    if (s_load_state == 0) {
        s_load_state = gateway_do_load(resourcesDir) ? 1 : -1;
    }
    ok = s_load_state == 1;
    pthread_mutex_unlock(&s_load_mutex);
    return ok;
}

/* ------------------------------------------------------------------------ */
/* Resource location.                                                        */
/* ------------------------------------------------------------------------ */

static int gateway_hex_value(char ch)
{
    if (ch >= '0' && ch <= '9') {
        return ch - '0';
    }
    if (ch >= 'a' && ch <= 'f') {
        return ch - 'a' + 10;
    }
    if (ch >= 'A' && ch <= 'F') {
        return ch - 'A' + 10;
    }
    return -1;
}

/* Decode all %XX escapes; NULL on a malformed escape or an encoded NUL. */
static char *gateway_percent_decode(const char *text)
{
    size_t length = strlen(text);
    char *out = malloc(length + 1);
    size_t i;
    size_t j = 0;
    if (out == NULL) {
        return NULL;
    }
    for (i = 0; i < length; ++i) {
        if (text[i] == '%') {
            int hi = i + 1 < length ? gateway_hex_value(text[i + 1]) : -1;
            int lo = i + 2 < length ? gateway_hex_value(text[i + 2]) : -1;
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                free(out);
                return NULL;
            }
            out[j++] = (char)(hi * 16 + lo);
            i += 2;
        } else {
            out[j++] = text[i];
        }
    }
    out[j] = '\0';
    return out;
}

/*
 * Turn the host's fmuResourceLocation into a local directory path.
 * Accepted: file:///p, file:/p, file://localhost/p (scheme and host are
 * case-insensitive; all percent-escapes decoded) and a plain absolute path
 * /p (taken literally, not decoded: it is a path, not a URI).  Logs and
 * returns NULL for anything else.
 */
static char *gateway_resource_path(GatewayInstance *gw, const char *location)
{
    const char *encoded;
    char *path;

    if (location == NULL) {
        gateway_log(gw, fmi2Error, "gateway: fmuResourceLocation is NULL");
        return NULL;
    }
    if (location[0] == '/') {
        path = strdup(location);
        if (path == NULL) {
            gateway_log(gw, fmi2Error, "gateway: out of memory");
        }
        return path;
    }
    if (strncasecmp(location, "file:", 5) != 0) {
        gateway_log(gw, fmi2Error,
                    "gateway: fmuResourceLocation '%s' is neither a file: URI nor an absolute path",
                    location);
        return NULL;
    }
    encoded = location + 5;
    if (encoded[0] == '/' && encoded[1] == '/') {
        const char *authority = encoded + 2;
        const char *pathStart = strchr(authority, '/');
        size_t authorityLength;
        if (pathStart == NULL) {
            gateway_log(gw, fmi2Error, "gateway: fmuResourceLocation '%s' has no path", location);
            return NULL;
        }
        authorityLength = (size_t)(pathStart - authority);
        if (authorityLength != 0 &&
            !(authorityLength == 9 && strncasecmp(authority, "localhost", 9) == 0)) {
            gateway_log(gw, fmi2Error,
                        "gateway: fmuResourceLocation '%s' names a remote host; only local files are supported",
                        location);
            return NULL;
        }
        encoded = pathStart;
    } else if (encoded[0] != '/') {
        gateway_log(gw, fmi2Error, "gateway: fmuResourceLocation '%s' is not an absolute file: URI",
                    location);
        return NULL;
    }
    path = gateway_percent_decode(encoded);
    if (path == NULL) {
        gateway_log(gw, fmi2Error,
                    "gateway: fmuResourceLocation '%s' contains an invalid percent-escape", location);
    }
    return path;
}

/* The URI handed to pythonfmu: "file://" + path, only spaces encoded as %20. */
static char *gateway_inner_uri(GatewayInstance *gw, const char *location)
{
    char *path = gateway_resource_path(gw, location);
    struct stat st;
    char *uri;
    size_t i;
    size_t j;

    if (path == NULL) {
        return NULL;
    }
    if (strstr(path, "%20") != NULL) {
        /* pythonfmu would decode it to a space: there is no way to pass this path through. */
        gateway_log(gw, fmi2Error,
                    "gateway: resource directory '%s' contains a literal \"%%20\", which pythonfmu cannot handle",
                    path);
        free(path);
        return NULL;
    }
    if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode)) {
        const char *reason = "not a directory";
        if (stat(path, &st) != 0) {
            reason = strerror(errno);
        }
        gateway_log(gw, fmi2Error, "gateway: resource location '%s' (directory '%s') is unusable: %s",
                    location, path, reason);
        free(path);
        return NULL;
    }
    uri = malloc(7 + 3 * strlen(path) + 1);
    if (uri == NULL) {
        gateway_log(gw, fmi2Error, "gateway: out of memory");
        free(path);
        return NULL;
    }
    memcpy(uri, "file://", 7);
    j = 7;
    for (i = 0; path[i] != '\0'; ++i) {
        if (path[i] == ' ') {
            memcpy(uri + j, "%20", 3);
            j += 3;
        } else {
            uri[j++] = path[i];
        }
    }
    uri[j] = '\0';
    free(path);
    return uri;
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 API.                                                              */
/* ------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    GatewayInstance *gw = gateway_begin(c);
    char **copy = NULL;
    size_t i;

    if (gw == NULL) {
        return fmi2Error;
    }
    if (nCategories > 0) {
        if (categories == NULL) {
            gateway_log(gw, fmi2Error, "gateway: fmi2SetDebugLogging: categories is NULL but nCategories=%zu",
                        nCategories);
            return fmi2Error;
        }
        copy = calloc(nCategories, sizeof *copy);
        if (copy == NULL) {
            gateway_log(gw, fmi2Error, "gateway: out of memory");
            return fmi2Error;
        }
        for (i = 0; i < nCategories; ++i) {
            copy[i] = strdup(categories[i] ? categories[i] : "");
            if (copy[i] == NULL) {
                while (i > 0) {
                    free(copy[--i]);
                }
                free(copy);
                gateway_log(gw, fmi2Error, "gateway: out of memory");
                return fmi2Error;
            }
        }
    }
    gateway_clear_categories(gw);
    gw->categories = copy;
    gw->nCategories = nCategories;
    gw->debugLogging = loggingOn ? 1 : 0;
    return gateway_end(gw, fmi2OK);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    GatewayInstance *gw;
    char *uri;
    fmi2Status status;

    if (functions == NULL) {
        return NULL; /* nowhere to report anything */
    }
    gw = calloc(1, sizeof *gw);
    if (gw == NULL) {
        if (functions->logger != NULL) {
            functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                              "logStatusError", "%s", "gateway: out of memory");
        }
        return NULL;
    }
    gw->host = *functions;
    gw->debugLogging = loggingOn ? 1 : 0;
    gw->worst = fmi2OK;
    gw->instanceName = strdup(instanceName ? instanceName : "");
    if (gw->instanceName == NULL) {
        gw->instanceName = (char *)""; /* only for the message below; never freed */
        gateway_log(gw, fmi2Error, "gateway: out of memory");
        free(gw);
        return NULL;
    }
    if (instanceName == NULL || fmuGUID == NULL) {
        gateway_log(gw, fmi2Error, "gateway: fmi2Instantiate: %s is NULL",
                    instanceName == NULL ? "instanceName" : "fmuGUID");
        gateway_instance_free(gw);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        gateway_log(gw, fmi2Error, "gateway: only fmi2CoSimulation is supported (fmuType=%d)", (int)fmuType);
        gateway_instance_free(gw);
        return NULL;
    }

    uri = gateway_inner_uri(gw, fmuResourceLocation);
    if (uri == NULL) {
        gateway_instance_free(gw);
        return NULL;
    }
    {
        char *resourcesDir = gateway_resource_path(gw, fmuResourceLocation);
        int loaded = gateway_load_inner(resourcesDir);
        free(resourcesDir);
        if (!loaded) {
            gateway_log(gw, fmi2Fatal, "%s", s_load_error);
            free(uri);
            gateway_instance_free(gw);
            return NULL;
        }
    }

    gw->innerCallbacks.logger = gateway_logger;
    gw->innerCallbacks.allocateMemory = functions->allocateMemory;
    gw->innerCallbacks.freeMemory = functions->freeMemory;
    gw->innerCallbacks.stepFinished = functions->stepFinished != NULL ? gateway_step_finished : NULL;
    gw->innerCallbacks.componentEnvironment = gw;

    gw->inner = s_inner.fmi2Instantiate(instanceName, fmuType, fmuGUID, uri, &gw->innerCallbacks, visible,
                                        fmi2True);
    free(uri);
    if (gw->inner == NULL) {
        gateway_log(gw, fmi2Error, "gateway: pythonfmu's fmi2Instantiate failed for instance '%s'",
                    gw->instanceName);
        gateway_instance_free(gw);
        return NULL;
    }
    /* pythonfmu only forwards its log queue while debug logging is on; the gateway filters instead. */
    status = s_inner.fmi2SetDebugLogging(gw->inner, fmi2True, 0, NULL);
    if (status != fmi2OK) {
        gateway_log(gw, fmi2Warning,
                    "gateway: enabling pythonfmu's debug logging failed (status %d); messages may be lost",
                    (int)status);
    }
    return gw;
}

void fmi2FreeInstance(fmi2Component c)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return;
    }
    s_inner.fmi2FreeInstance(gw->inner);
    gw->inner = NULL;
    gateway_instance_free(gw);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SetupExperiment(gw->inner, toleranceDefined, tolerance, startTime,
                                                       stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2EnterInitializationMode(gw->inner));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2ExitInitializationMode(gw->inner));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2Terminate(gw->inner));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2Reset(gw->inner));
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetReal(gw->inner, vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetInteger(gw->inner, vr, nvr, value));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetBoolean(gw->inner, vr, nvr, value));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetString(gw->inner, vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SetReal(gw->inner, vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SetInteger(gw->inner, vr, nvr, value));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SetBoolean(gw->inner, vr, nvr, value));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SetString(gw->inner, vr, nvr, value));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetFMUstate(gw->inner, FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SetFMUstate(gw->inner, FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2FreeFMUstate(gw->inner, FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SerializedFMUstateSize(gw->inner, FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2SerializeFMUstate(gw->inner, FMUstate, serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2DeSerializeFMUstate(gw->inner, serializedState, size, FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetDirectionalDerivative(gw->inner, vUnknown_ref, nUnknown, vKnown_ref,
                                                                nKnown, dvKnown, dvUnknown));
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    /*
     * pythonfmu has no input derivatives. The project's Python glue registers an Integer
     * variable "dps_input_mode" as its first variable (value reference 0): while it is 1,
     * fmi2SetReal on an input sets that input's first time derivative instead of its value.
     * Only first derivatives exist there; the Python side refuses inputs it cannot ramp.
     */
    for (size_t i = 0; i < nvr; ++i) {
        if (order == NULL || order[i] != 1) {
            gateway_log(gw, fmi2Error,
                        "fmi2SetRealInputDerivatives: only first derivatives (order 1) are "
                        "supported, got order %d for value reference %u",
                        order == NULL ? -1 : (int)order[i], vr == NULL ? 0u : (unsigned)vr[i]);
            return gateway_end(gw, fmi2Error);
        }
    }
    const fmi2ValueReference mode_vr = 0;
    fmi2Integer on = 1;
    fmi2Integer off = 0;
    fmi2Status status = s_inner.fmi2SetInteger(gw->inner, &mode_vr, 1, &on);
    if (status <= fmi2Warning && gw->worst <= fmi2Warning) {
        fmi2Status set = s_inner.fmi2SetReal(gw->inner, vr, nvr, value);
        status = set > status ? set : status;
    }
    fmi2Status reset = s_inner.fmi2SetInteger(gw->inner, &mode_vr, 1, &off);
    status = reset > status ? reset : status;
    return gateway_end(gw, status);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetRealOutputDerivatives(gw->inner, vr, nvr, order, value));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2DoStep(gw->inner, currentCommunicationPoint, communicationStepSize,
                                              noSetFMUStatePriorToCurrentPoint));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2CancelStep(gw->inner));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetStatus(gw->inner, s, value));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetRealStatus(gw->inner, s, value));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetIntegerStatus(gw->inner, s, value));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetBooleanStatus(gw->inner, s, value));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    GatewayInstance *gw = gateway_begin(c);
    if (gw == NULL) {
        return fmi2Error;
    }
    return gateway_end(gw, s_inner.fmi2GetStringStatus(gw->inner, s, value));
}
