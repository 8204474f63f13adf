/*
 * fmi2_gateway.c - the FMI 2.0 co-simulation binary of the project's FMUs.
 *
 * This library is binaries/linux64/<modelIdentifier>.so. It replaces pythonfmu's C++ binary
 * entirely: the Python side of every call is done by the bridge (dps_pybridge.c), which the
 * gateway loads once a Python C API is in the process. See dps_bridge.h for the layout, the
 * resource file that says which Python to use, and the bridge's calls.
 *
 * What the gateway owns, in plain C11 + POSIX (no Python headers, no NEEDED libpython):
 *
 *  - The FMI 2.0 co-simulation state machine, with the Reference FMUs' masks (their
 *    fmi2Functions.c): every call checks that it is allowed in the instance's state; a call
 *    that is not returns fmi2Error and logs "<instance>: fmi2X is not allowed in state S".
 *    After any call returns fmi2Error the instance is in state Error, whose allowed calls are
 *    those of the Reference FMUs' post-error state (Terminated): the getters, the FMU-state
 *    calls (fmi2SetFMUstate is the rollback), fmi2Reset, fmi2SetDebugLogging and
 *    fmi2FreeInstance. After fmi2Fatal only fmi2FreeInstance is accepted.
 *  - A mutex-protected registry of live instances: a component that is not one (NULL, freed,
 *    foreign) gets fmi2Error without its memory being touched, and fmi2FreeInstance ignores it.
 *    A per-instance registry of live FMU states does the same for FMU-state pointers. The
 *    fmi2Component and fmi2FMUstate values handed out are handles, not the records' addresses:
 *    addresses inside inaccessible address space this library reserves and never releases. So
 *    no handle is handed out twice in the process's life, by this library or by any other copy
 *    of the gateway (another FMU, another extraction, this one loaded again): a stale or
 *    foreign one is never taken for an instance or state of this library.
 *  - The resource location: file:///p, file:/p, file://localhost/p (scheme and host
 *    case-insensitive, every %XX decoded) and plain absolute paths; the folder must exist.
 *  - Logging: messages reach the host literally, as "%s"; status >= fmi2Warning always, fmi2OK
 *    only while debug logging is on for its category (loggingOn / fmi2SetDebugLogging). A call
 *    returns the worst of its own result and of everything logged during it.
 *  - fmi2GetString's values stay valid until the instance's next call.
 *
 * Build: cc -std=c11 -O2 -fPIC -shared -fvisibility=hidden -Wall -Wextra -Werror
 *           -I<fmpy/c-code> fmi2_gateway.c -o <MI>.so -ldl -pthread
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "dps_bridge.h"
#include "fmi2Functions.h"

/* Marker so tooling can recognise a gateway binary (see orchestrator/gateway.py). */
__attribute__((used)) static const char gateway_marker[] = "FMI2_DPS_GATEWAY_V2";

#define GW_TRIED_MAX 8192
#define GW_INSTANCE_MAGIC 0x44505347u /* "DPSG": set while the instance is live */

#if defined(__x86_64__)
#define GW_MULTIARCH "x86_64-linux-gnu"
#elif defined(__aarch64__)
#define GW_MULTIARCH "aarch64-linux-gnu"
#elif defined(__i386__)
#define GW_MULTIARCH "i386-linux-gnu"
#else
#define GW_MULTIARCH ""
#endif

/* ------------------------------------------------------------------------ */
/* The state machine.                                                        */
/* ------------------------------------------------------------------------ */

typedef enum {
    StInstantiated = 1 << 0,
    StInitializationMode = 1 << 1,
    StStepComplete = 1 << 2,
    StStepFailed = 1 << 3,   /* fmi2DoStep returned fmi2Discard */
    StStepCanceled = 1 << 4, /* never entered: fmi2DoStep never returns fmi2Pending */
    StTerminated = 1 << 5,
    StError = 1 << 6, /* after fmi2Error: the Reference FMUs' post-error state */
    StFatal = 1 << 7, /* after fmi2Fatal */
} GwState;

#define GW_STATE_COUNT 8

static const char *const gw_state_names[GW_STATE_COUNT] = {
    "Instantiated", "InitializationMode", "StepComplete", "StepFailed",
    "StepCanceled", "Terminated",         "Error",        "Fatal",
};

/*
 * The Reference FMUs' co-simulation masks. Their post-error state is Terminated, so Error is
 * allowed wherever Terminated is. StepInProgress does not exist here (no asynchronous steps).
 */
#define GW_LIVE                                                                                    \
    (StInstantiated | StInitializationMode | StStepComplete | StStepFailed | StStepCanceled |     \
     StTerminated | StError)
#define MASK_SetDebugLogging GW_LIVE
#define MASK_SetupExperiment StInstantiated
#define MASK_EnterInitializationMode StInstantiated
#define MASK_ExitInitializationMode StInitializationMode
#define MASK_Terminate (StStepComplete | StStepFailed)
#define MASK_Reset GW_LIVE
#define MASK_Get                                                                                   \
    (StInitializationMode | StStepComplete | StStepFailed | StStepCanceled | StTerminated | StError)
#define MASK_SetReal (StInstantiated | StInitializationMode | StStepComplete)
#define MASK_Set (StInstantiated | StInitializationMode | StStepComplete)
#define MASK_FMUstate GW_LIVE
#define MASK_GetDirectionalDerivative MASK_Get
#define MASK_SetRealInputDerivatives (StInstantiated | StInitializationMode | StStepComplete)
#define MASK_GetRealOutputDerivatives (StStepComplete | StStepFailed | StStepCanceled | StTerminated | StError)
#define MASK_DoStep StStepComplete
#define MASK_CancelStep 0
#define MASK_GetStatus (StStepComplete | StStepFailed | StTerminated | StError)

static const char *gw_state_name(int state)
{
    for (int i = 0; i < GW_STATE_COUNT; ++i) {
        if (state == (1 << i)) {
            return gw_state_names[i];
        }
    }
    return "unknown";
}

static int gw_state_index(int state)
{
    for (int i = 0; i < GW_STATE_COUNT; ++i) {
        if (state == (1 << i)) {
            return i;
        }
    }
    return -1;
}

/* ------------------------------------------------------------------------ */
/* Instances and FMU states.                                                 */
/* ------------------------------------------------------------------------ */

typedef struct GwFmuState {
    struct GwFmuState *next;
    void *handle;              /* what the host holds: the fmi2FMUstate value (gw_new_handle) */
    void *py;                  /* the Python state object (a reference the record owns) */
    int machine;               /* the instance's GwState when the state was taken */
    double lastSuccessfulTime; /* fmi2GetRealStatus(fmi2LastSuccessfulTime) then */
    int wantsToTerminate;      /* fmi2GetBooleanStatus(fmi2Terminated) then */
    unsigned char *blob;       /* the serialized form, once asked for (header + Python bytes) */
    size_t blobSize;
} GwFmuState;

typedef struct {
    uint32_t magic;
    void *handle;               /* what the host holds: the fmi2Component value (gw_new_handle) */
    fmi2CallbackFunctions host; /* copy of the host's callbacks */
    char *instanceName;         /* the host's instance name, as given */
    int debugLogging;           /* loggingOn / fmi2SetDebugLogging */
    size_t nCategories;         /* 0: all categories */
    char **categories;
    fmi2Status worst; /* worst status logged during the current call */
    int state;        /* GwState */
    const DpsBridgeApi *api;
    DpsSlave *slave;
    GwFmuState *states; /* live FMU states of this instance */
    char *strings;      /* fmi2GetString's values, freed at the next call */
    double lastSuccessfulTime;
    int wantsToTerminate;
} GatewayInstance;

static pthread_mutex_t s_registry_mutex = PTHREAD_MUTEX_INITIALIZER;
static GatewayInstance **s_live;
static size_t s_nLive;
static size_t s_capLive;
/* Address space handles are taken from: 4096 handles per block, 16 bytes apart. */
#define GW_HANDLE_BLOCK ((size_t)1 << 16)
#define GW_HANDLE_STRIDE 16u
static uintptr_t s_handleNext, s_handleEnd; /* the current block, under s_registry_mutex */

/*
 * A new handle for an instance or an FMU state, or NULL when no address space is left: the
 * next address of a PROT_NONE block this library mapped and never unmaps. A counter that starts
 * again at each load would give two gateways in one process (the plant's and the agents', or
 * one FMU extracted twice, or unloaded and loaded again) the same handles, so that one took
 * the other's states and instances for its own. An address of a live mapping is unique in the
 * process, and this one is never malloc's either. Only compared, never dereferenced.
 */
static void *gw_new_handle(void)
{
    void *handle = NULL;
    pthread_mutex_lock(&s_registry_mutex);
    if (s_handleNext == s_handleEnd) {
        void *block = mmap(NULL, GW_HANDLE_BLOCK, PROT_NONE,
                           MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
        if (block != MAP_FAILED) {
            s_handleNext = (uintptr_t)block;
            s_handleEnd = s_handleNext + GW_HANDLE_BLOCK;
        }
    }
    if (s_handleNext != s_handleEnd) {
        handle = (void *)s_handleNext;
        s_handleNext += GW_HANDLE_STRIDE;
    }
    pthread_mutex_unlock(&s_registry_mutex);
    return handle;
}

static int gw_registry_add(GatewayInstance *gw)
{
    int ok = 1;
    pthread_mutex_lock(&s_registry_mutex);
    if (s_nLive == s_capLive) {
        size_t cap = s_capLive ? 2 * s_capLive : 16;
        GatewayInstance **grown = realloc(s_live, cap * sizeof *grown);
        if (grown == NULL) {
            ok = 0;
        } else {
            s_live = grown;
            s_capLive = cap;
        }
    }
    if (ok) {
        s_live[s_nLive++] = gw;
    }
    pthread_mutex_unlock(&s_registry_mutex);
    return ok;
}

/* The live instance whose handle c is, or NULL; compares values only, so any c is safe. */
static GatewayInstance *gw_registry_find(fmi2Component c, int remove)
{
    GatewayInstance *found = NULL;
    if (c == NULL) {
        return NULL;
    }
    pthread_mutex_lock(&s_registry_mutex);
    for (size_t i = 0; i < s_nLive; ++i) {
        if (s_live[i]->handle == c) {
            found = s_live[i];
            if (remove) {
                s_live[i] = s_live[--s_nLive];
            }
            break;
        }
    }
    pthread_mutex_unlock(&s_registry_mutex);
    return found;
}

/* ------------------------------------------------------------------------ */
/* Logging.                                                                  */
/* ------------------------------------------------------------------------ */

static const char *gw_default_category(fmi2Status status)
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

static int gw_category_enabled(const GatewayInstance *gw, const char *category)
{
    if (!gw->debugLogging) {
        return 0;
    }
    if (gw->nCategories == 0) {
        return 1;
    }
    for (size_t i = 0; i < gw->nCategories; ++i) {
        if (strcmp(gw->categories[i], "logAll") == 0 || strcmp(gw->categories[i], category) == 0) {
            return 1;
        }
    }
    return 0;
}

/* Record the status and pass the (literal) message on to the host. */
static void gw_emit(GatewayInstance *gw, fmi2Status status, const char *category, const char *message)
{
    if ((int)status < (int)fmi2OK || (int)status > (int)fmi2Fatal) {
        status = fmi2Error; /* a model that logs a status FMI does not know made a mistake */
    }
    if ((int)status > (int)gw->worst) {
        gw->worst = status;
    }
    if (category == NULL || category[0] == '\0') {
        category = gw_default_category(status);
    }
    if (message == NULL) {
        message = "";
    }
    if (gw->host.logger == NULL) {
        return;
    }
    if (status == fmi2OK && !gw_category_enabled(gw, category)) {
        return;
    }
    gw->host.logger(gw->host.componentEnvironment, gw->instanceName, status, category, "%s", message);
}

/* The gateway's own messages: "<instance>: <text>" (these are real formats, written here). */
/* "<instance>: [<what>: ]<formatted>", sized to fit: the instance name and the list of what
 * was tried have no fixed bound. */
static void gw_vlog(GatewayInstance *gw, fmi2Status status, const char *what, const char *fmt, va_list args)
{
    char *message = dps_vformat(gw->instanceName, what, fmt, args);
    if (message == NULL) {
        gw_emit(gw, status, NULL, "(a message could not be formatted: out of memory)");
        return;
    }
    gw_emit(gw, status, NULL, message);
    free(message);
}

__attribute__((format(printf, 3, 4))) static void gw_log(GatewayInstance *gw, fmi2Status status,
                                                          const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    gw_vlog(gw, status, NULL, fmt, args);
    va_end(args);
}

/* The bridge's logger (DpsLogFn). */
static void gw_bridge_log(void *context, fmi2Status status, const char *category, const char *message)
{
    gw_emit((GatewayInstance *)context, status, category, message);
}

/* ------------------------------------------------------------------------ */
/* Call bracket.                                                             */
/* ------------------------------------------------------------------------ */

/* Append "A, B or C" (the states in mask) to buffer. */
static void gw_describe_mask(int mask, char *buffer, size_t size)
{
    size_t used = 0;
    int count = 0;
    int total = 0;
    buffer[0] = '\0';
    for (int i = 0; i < GW_STATE_COUNT; ++i) {
        total += (mask >> i) & 1;
    }
    for (int i = 0; i < GW_STATE_COUNT && used < size; ++i) {
        if (!(mask & (1 << i))) {
            continue;
        }
        ++count;
        const char *sep = count == 1 ? "" : count == total ? " or " : ", ";
        int n = snprintf(buffer + used, size - used, "%s%s", sep, gw_state_names[i]);
        if (n < 0) {
            break;
        }
        used += (size_t)n;
    }
}

/*
 * Start of a call on c: the live instance, or NULL when c is not one (the caller returns
 * fmi2Error) or the call is not allowed in its state (logged here; the instance goes to Error).
 * Frees the previous call's fmi2GetString values.
 */
static GatewayInstance *gw_begin(fmi2Component c, const char *call, int mask)
{
    GatewayInstance *gw = gw_registry_find(c, 0);
    if (gw == NULL || gw->magic != GW_INSTANCE_MAGIC) {
        return NULL;
    }
    free(gw->strings);
    gw->strings = NULL;
    gw->worst = fmi2OK;
    if (!(gw->state & mask)) {
        char allowed[256];
        gw_describe_mask(mask, allowed, sizeof allowed);
        if (mask == 0) {
            gw_log(gw, fmi2Error,
                   "%s is not allowed in state %s: it is only for a pending asynchronous step, and "
                   "fmi2DoStep here never returns fmi2Pending",
                   call, gw_state_name(gw->state));
        } else {
            gw_log(gw, fmi2Error, "%s is not allowed in state %s (only in %s)", call, gw_state_name(gw->state),
                   allowed);
        }
        if (gw->state != StFatal) {
            gw->state = StError;
        }
        return NULL;
    }
    return gw;
}

/* The worse of a result and of anything logged so far in the current call. */
static fmi2Status gw_worst(const GatewayInstance *gw, fmi2Status status)
{
    return (int)gw->worst > (int)status ? gw->worst : status;
}

/* End of a call: the worse of the result and anything logged; fmi2Error/fmi2Fatal change state. */
static fmi2Status gw_end(GatewayInstance *gw, fmi2Status status)
{
    if ((int)gw->worst > (int)status) {
        status = gw->worst;
    }
    if (status == fmi2Fatal) {
        gw->state = StFatal;
    } else if (status == fmi2Error) {
        gw->state = StError;
    }
    return status;
}

/* Log an error of the current call and end it. */
__attribute__((format(printf, 3, 4))) static fmi2Status gw_fail(GatewayInstance *gw, const char *call,
                                                                 const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    gw_vlog(gw, fmi2Error, call, fmt, args); /* whole: no fixed-size buffer in between */
    va_end(args);
    return gw_end(gw, fmi2Error);
}

/* NULL checks of the value arrays; returns 0 (after logging) when the call must fail. */
static int gw_arrays_ok(GatewayInstance *gw, const char *call, const void *vr, size_t nvr, const void *value)
{
    if (nvr > 0 && vr == NULL) {
        gw_log(gw, fmi2Error, "%s: vr is NULL but nvr = %zu", call, nvr);
        return 0;
    }
    if (nvr > 0 && value == NULL) {
        gw_log(gw, fmi2Error, "%s: value is NULL but nvr = %zu", call, nvr);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Resource location.                                                        */
/* ------------------------------------------------------------------------ */

static int gw_hex_value(char ch)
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
static char *gw_percent_decode(const char *text)
{
    size_t length = strlen(text);
    char *out = malloc(length + 1);
    size_t j = 0;
    if (out == NULL) {
        return NULL;
    }
    for (size_t i = 0; i < length; ++i) {
        if (text[i] == '%') {
            int hi = i + 1 < length ? gw_hex_value(text[i + 1]) : -1;
            int lo = i + 2 < length ? gw_hex_value(text[i + 2]) : -1;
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
 * The host's fmuResourceLocation as an existing local folder, or NULL (logged).
 * Accepted: file:///p, file:/p, file://localhost/p (scheme and host case-insensitive, every
 * percent-escape decoded) and a plain absolute path /p (taken literally: a path, not a URI).
 */
static char *gw_resource_path(GatewayInstance *gw, const char *location)
{
    const char *encoded;
    char *path;
    struct stat st;

    if (location == NULL) {
        gw_log(gw, fmi2Error, "fmi2Instantiate: fmuResourceLocation is NULL; the resource folder is needed");
        return NULL;
    }
    if (location[0] == '/') {
        path = strdup(location);
    } else {
        if (strncasecmp(location, "file:", 5) != 0) {
            gw_log(gw, fmi2Error,
                   "fmi2Instantiate: fmuResourceLocation '%s' is neither a file: URI nor an absolute path",
                   location);
            return NULL;
        }
        encoded = location + 5;
        if (encoded[0] == '/' && encoded[1] == '/') {
            const char *authority = encoded + 2;
            const char *pathStart = strchr(authority, '/');
            size_t authorityLength;
            if (pathStart == NULL) {
                gw_log(gw, fmi2Error, "fmi2Instantiate: fmuResourceLocation '%s' has no path", location);
                return NULL;
            }
            authorityLength = (size_t)(pathStart - authority);
            if (authorityLength != 0 &&
                !(authorityLength == 9 && strncasecmp(authority, "localhost", 9) == 0)) {
                gw_log(gw, fmi2Error,
                       "fmi2Instantiate: fmuResourceLocation '%s' names a remote host; only local "
                       "resource folders are supported",
                       location);
                return NULL;
            }
            encoded = pathStart;
        } else if (encoded[0] != '/') {
            gw_log(gw, fmi2Error, "fmi2Instantiate: fmuResourceLocation '%s' is not an absolute file: URI",
                   location);
            return NULL;
        }
        path = gw_percent_decode(encoded);
        if (path == NULL) {
            gw_log(gw, fmi2Error, "fmi2Instantiate: fmuResourceLocation '%s' contains an invalid percent-escape",
                   location);
            return NULL;
        }
    }
    if (path == NULL) {
        gw_log(gw, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    /* Strip trailing slashes (but keep "/"), so the folder has one spelling on sys.path. */
    for (size_t n = strlen(path); n > 1 && path[n - 1] == '/'; --n) {
        path[n - 1] = '\0';
    }
    if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode)) {
        const char *reason = stat(path, &st) != 0 ? strerror(errno) : "not a directory";
        gw_log(gw, fmi2Error, "fmi2Instantiate: resource location '%s' (folder '%s') is unusable: %s", location,
               path, reason);
        free(path);
        return NULL;
    }
    return path;
}

/* ------------------------------------------------------------------------ */
/* Finding a Python C API and loading the bridge.                            */
/* ------------------------------------------------------------------------ */

typedef struct {
    int major, minor;
    int standalone;
    char libpython[PATH_MAX];
    char home[PATH_MAX];
    char **paths;
    size_t nPaths;
    char **preloads;
    size_t nPreloads;
} GwPythonFile;

typedef const char *GwGetVersionFn(void);
typedef int GwIsInitializedFn(void);

static pthread_mutex_t s_load_mutex = PTHREAD_MUTEX_INITIALIZER;
/*
 * The bridge, while this copy of the gateway has instances (and instantiations in progress):
 * it is unloaded when the last one is freed, so that a host that extracts the FMU afresh for
 * every run does not collect one bridge per extraction. Nothing in Python points into it (it
 * defines no types, functions or capsules). libpython is never unloaded.
 */
static const DpsBridgeApi *s_api;
static void *s_bridge;
static int s_bridgeUsers;

__attribute__((format(printf, 3, 4))) static void gw_format(char *buffer, size_t size, const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    vsnprintf(buffer, size, fmt, args);
    va_end(args);
}

/* Append one "tried" line: "\n  - what: why". */
static void gw_tried(char *tried, const char *what, const char *why)
{
    size_t used = strlen(tried);
    if (used < GW_TRIED_MAX) {
        snprintf(tried + used, GW_TRIED_MAX - used, "\n  - %s: %s", what, why);
    }
}

static void gw_resolve(const char *resources, const char *value, char *out, size_t size);

static void gw_free_list(char ***list, size_t *n)
{
    for (size_t i = 0; i < *n; ++i) {
        free((*list)[i]);
    }
    free(*list);
    *list = NULL;
    *n = 0;
}

static void gw_python_file_free(GwPythonFile *file)
{
    gw_free_list(&file->paths, &file->nPaths);
    gw_free_list(&file->preloads, &file->nPreloads);
}

/* Append a copy of value to a list; 0 when out of memory. */
static int gw_list_append(char ***list, size_t *n, const char *value)
{
    char **grown = realloc(*list, (*n + 1) * sizeof *grown);
    char *entry;
    if (grown == NULL) {
        return 0;
    }
    *list = grown;
    entry = strdup(value);
    if (entry == NULL) {
        return 0;
    }
    (*list)[(*n)++] = entry;
    return 1;
}

/* Make every entry of a list absolute against resources/; 0 when out of memory. */
static int gw_resolve_list(const char *resources, char **list, size_t n)
{
    for (size_t i = 0; i < n; ++i) {
        char resolved[PATH_MAX];
        char *copy;
        gw_resolve(resources, list[i], resolved, sizeof resolved);
        copy = strdup(resolved);
        if (copy == NULL) {
            return 0;
        }
        free(list[i]);
        list[i] = copy;
    }
    return 1;
}

/* "p" made absolute against resources/ (standalone files name paths inside the FMU). */
static void gw_resolve(const char *resources, const char *value, char *out, size_t size)
{
    if (value[0] == '/') {
        gw_format(out, size, "%s", value);
    } else {
        gw_format(out, size, "%s/%s", resources, value);
    }
}

/* Read resources/dps_python.txt; 0 with a message in err when it is missing or incomplete. */
static int gw_read_python_file(const char *resources, GwPythonFile *file, char *err, size_t errSize)
{
    char path[PATH_MAX + 32];
    char line[PATH_MAX + 64];
    char version[64] = "";
    char libpython[PATH_MAX] = "";
    char home[PATH_MAX] = "";
    FILE *fh;

    memset(file, 0, sizeof *file);
    gw_format(path, sizeof path, "%s/dps_python.txt", resources);
    fh = fopen(path, "r");
    if (fh == NULL) {
        gw_format(err, errSize,
                  "%s is missing (%s), so the Python this FMU was built for is unknown; rebuild it with "
                  "`dps-cosim build`",
                  path, strerror(errno));
        return 0;
    }
    while (fgets(line, sizeof line, fh) != NULL) {
        line[strcspn(line, "\r\n")] = '\0';
        if (strncmp(line, "version=", 8) == 0) {
            gw_format(version, sizeof version, "%s", line + 8);
        } else if (strncmp(line, "libpython=", 10) == 0) {
            gw_format(libpython, sizeof libpython, "%s", line + 10);
        } else if (strncmp(line, "home=", 5) == 0) {
            gw_format(home, sizeof home, "%s", line + 5);
        } else if (strncmp(line, "standalone=", 11) == 0) {
            file->standalone = strcmp(line + 11, "1") == 0;
        } else if (strncmp(line, "path=", 5) == 0 || strncmp(line, "preload=", 8) == 0) {
            int isPath = strncmp(line, "path=", 5) == 0;
            if (!(isPath ? gw_list_append(&file->paths, &file->nPaths, line + 5)
                         : gw_list_append(&file->preloads, &file->nPreloads, line + 8))) {
                fclose(fh);
                gw_python_file_free(file);
                gw_format(err, errSize, "out of memory reading %s", path);
                return 0;
            }
        }
    }
    fclose(fh);
    if (sscanf(version, "%d.%d", &file->major, &file->minor) != 2) {
        gw_python_file_free(file);
        gw_format(err, errSize, "%s names no Python version (version=MAJOR.MINOR); rebuild the FMU", path);
        return 0;
    }
    if (file->standalone) {
        gw_resolve(resources, libpython, file->libpython, sizeof file->libpython);
        if (home[0] != '\0') {
            gw_resolve(resources, home, file->home, sizeof file->home);
        }
        if (!gw_resolve_list(resources, file->paths, file->nPaths) ||
            !gw_resolve_list(resources, file->preloads, file->nPreloads)) {
            gw_python_file_free(file);
            gw_format(err, errSize, "out of memory reading %s", path);
            return 0;
        }
    } else {
        gw_format(file->libpython, sizeof file->libpython, "%s", libpython);
        gw_format(file->home, sizeof file->home, "%s", home);
    }
    return 1;
}

/* major.minor of a Py_GetVersion() string ("3.11.7 (main, ...)"); 0 when unreadable. */
static int gw_parse_version(const char *text, int *major, int *minor)
{
    return text != NULL && sscanf(text, "%d.%d", major, minor) == 2;
}

/* The version text of a Py_GetVersion function, first word only. */
static void gw_version_word(GwGetVersionFn *getVersion, char *out, size_t size)
{
    const char *text = getVersion != NULL ? getVersion() : NULL;
    size_t n;
    if (text == NULL) {
        gw_format(out, size, "unknown");
        return;
    }
    n = strcspn(text, " ");
    gw_format(out, size, "%.*s", (int)(n < 60 ? n : 60), text);
}

/* Python's prefix for a libpython path: strip /lib or /lib/<multiarch>; "" when neither. */
static void gw_prefix_of_library(const char *library, char *out, size_t size)
{
    char dir[PATH_MAX];
    char *slash;
    out[0] = '\0';
    gw_format(dir, sizeof dir, "%s", library);
    slash = strrchr(dir, '/');
    if (slash == NULL) {
        return;
    }
    *slash = '\0';
    if (GW_MULTIARCH[0] != '\0') {
        size_t n = strlen(dir);
        size_t m = strlen("/lib/" GW_MULTIARCH);
        if (n >= m && strcmp(dir + n - m, "/lib/" GW_MULTIARCH) == 0) {
            dir[n - m] = '\0';
            gw_format(out, size, "%s", dir[0] ? dir : "/");
            return;
        }
    }
    {
        size_t n = strlen(dir);
        if (n >= 4 && strcmp(dir + n - 4, "/lib") == 0) {
            dir[n - 4] = '\0';
            gw_format(out, size, "%s", dir[0] ? dir : "/");
        }
    }
}

/*
 * Open one libpython candidate: it must exist, load, and be Python major.minor. It is opened
 * RTLD_LOCAL first, so a wrong version never joins the global scope, then promoted to
 * RTLD_GLOBAL (and RTLD_NODELETE: an interpreter is never unloaded). NULL with the reason.
 */
static void *gw_try_libpython(const char *path, int major, int minor, char *why, size_t whySize)
{
    struct stat st;
    void *local;
    void *global;
    void *sym;
    GwGetVersionFn *getVersion;
    int gotMajor, gotMinor;
    char version[64];

    if (stat(path, &st) != 0) {
        gw_format(why, whySize, "%s", strerror(errno));
        return NULL;
    }
    dlerror();
    local = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (local == NULL) {
        const char *e = dlerror();
        gw_format(why, whySize, "dlopen failed: %s", e ? e : "unknown error");
        return NULL;
    }
    sym = dlsym(local, "Py_GetVersion");
    memcpy(&getVersion, &sym, sizeof getVersion);
    if (getVersion == NULL) {
        dlclose(local);
        gw_format(why, whySize, "not a libpython (no Py_GetVersion)");
        return NULL;
    }
    gw_version_word(getVersion, version, sizeof version);
    if (!gw_parse_version(getVersion(), &gotMajor, &gotMinor) || gotMajor != major || gotMinor != minor) {
        dlclose(local);
        gw_format(why, whySize, "is Python %s, but this FMU needs Python %d.%d", version, major, minor);
        return NULL;
    }
    dlerror();
    global = dlopen(path, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD | RTLD_NODELETE);
    dlclose(local);
    if (global == NULL) {
        const char *e = dlerror();
        gw_format(why, whySize, "could not be made global: %s", e ? e : "unknown error");
        return NULL;
    }
    return global;
}

typedef struct {
    char path[PATH_MAX];
    char home[PATH_MAX];
} GwCandidate;

typedef struct {
    GwCandidate items[24];
    size_t n;
} GwCandidates;

static void gw_add_candidate(GwCandidates *list, const char *path, const char *home)
{
    if (list->n < sizeof list->items / sizeof list->items[0]) {
        gw_format(list->items[list->n].path, PATH_MAX, "%s", path);
        gw_format(list->items[list->n].home, PATH_MAX, "%s", home ? home : "");
        list->n++;
    }
}

/* The libpython candidates of a python executable (its realpath's prefix). */
static void gw_candidates_of_executable(const char *exe, int major, int minor, GwCandidates *list,
                                        char *tried)
{
    char real[PATH_MAX];
    char prefix[PATH_MAX];
    char path[PATH_MAX + 64];
    char *slash;

    if (realpath(exe, real) == NULL) {
        char why[256];
        gw_format(why, sizeof why, "python executable: %s", strerror(errno));
        gw_tried(tried, exe, why);
        return;
    }
    gw_format(prefix, sizeof prefix, "%s", real);
    /* <prefix>/bin/python3.X → <prefix> */
    for (int up = 0; up < 2; ++up) {
        slash = strrchr(prefix, '/');
        if (slash == NULL) {
            gw_tried(tried, exe, "python executable: cannot derive its prefix");
            return;
        }
        *slash = '\0';
    }
    if (prefix[0] == '\0') {
        gw_format(prefix, sizeof prefix, "/");
    }
    gw_format(path, sizeof path, "%s/lib/libpython%d.%d.so.1.0", prefix, major, minor);
    gw_add_candidate(list, path, prefix);
    gw_format(path, sizeof path, "%s/lib/libpython%d.%d.so", prefix, major, minor);
    gw_add_candidate(list, path, prefix);
    if (GW_MULTIARCH[0] != '\0') {
        gw_format(path, sizeof path, "%s/lib/%s/libpython%d.%d.so.1.0", prefix, GW_MULTIARCH, major, minor);
        gw_add_candidate(list, path, prefix);
    }
}

/* $DPS_PYTHON, then python3.X on PATH, as libpython candidates. */
static void gw_fallback_candidates(int major, int minor, GwCandidates *list, char *tried)
{
    const char *env = getenv("DPS_PYTHON");
    const char *pathVar = getenv("PATH");
    char exeName[32];
    int foundOnPath = 0;

    if (env != NULL && env[0] != '\0') {
        const char *base = strrchr(env, '/');
        base = base ? base + 1 : env;
        if (strncmp(base, "libpython", 9) == 0) {
            char prefix[PATH_MAX];
            gw_prefix_of_library(env, prefix, sizeof prefix);
            gw_add_candidate(list, env, prefix);
        } else {
            gw_candidates_of_executable(env, major, minor, list, tried);
        }
    } else {
        gw_tried(tried, "$DPS_PYTHON", "not set");
    }
    gw_format(exeName, sizeof exeName, "python%d.%d", major, minor);
    if (pathVar != NULL) {
        const char *start = pathVar;
        while (*start != '\0') {
            const char *end = strchr(start, ':');
            size_t n = end ? (size_t)(end - start) : strlen(start);
            char exe[PATH_MAX];
            if (n > 0 && n < PATH_MAX - 40) {
                gw_format(exe, sizeof exe, "%.*s/%s", (int)n, start, exeName);
                if (access(exe, X_OK) == 0) {
                    gw_candidates_of_executable(exe, major, minor, list, tried);
                    foundOnPath = 1;
                }
            }
            if (end == NULL) {
                break;
            }
            start = end + 1;
        }
    }
    if (!foundOnPath) {
        char why[64];
        gw_format(why, sizeof why, "no %s on PATH", exeName);
        gw_tried(tried, "$PATH", why);
    }
}

/*
 * A standalone FMU's preloads: the libraries its libpython and extension modules need beyond
 * glibc and the C++ runtime, opened by path in order (each after those it needs), so that the
 * dynamic loader resolves their names to the FMU's copies and searches nowhere else. A library
 * the process already holds (by its SONAME, the file name) is left to the process: a second
 * copy would not be used. Never unloaded. 0 with the reason in why.
 */
static int gw_preload(const GwPythonFile *file, char *why, size_t whySize)
{
    for (size_t i = 0; i < file->nPreloads; ++i) {
        const char *path = file->preloads[i];
        const char *base = strrchr(path, '/');
        void *handle;
        base = base ? base + 1 : path;
        handle = dlopen(base, RTLD_NOW | RTLD_NOLOAD);
        if (handle != NULL) {
            dlclose(handle);
            continue;
        }
        dlerror();
        handle = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
        if (handle == NULL) {
            const char *e = dlerror();
            gw_format(why, whySize, "its bundled library %s cannot be loaded: %s", path, e ? e : "unknown error");
            return 0;
        }
    }
    return 1;
}

typedef struct {
    char path[PATH_MAX];
} GwLoadedLib;

static int gw_find_libpython_cb(struct dl_phdr_info *info, size_t size, void *data)
{
    GwLoadedLib *out = data;
    const char *base;
    (void)size;
    if (info->dlpi_name == NULL || info->dlpi_name[0] == '\0') {
        return 0;
    }
    base = strrchr(info->dlpi_name, '/');
    base = base ? base + 1 : info->dlpi_name;
    if (strncmp(base, "libpython", 9) == 0 && strstr(base, ".so") != NULL) {
        gw_format(out->path, sizeof out->path, "%s", info->dlpi_name);
        return 1;
    }
    return 0;
}

/* The folder of this library (binaries/linux64) and its modelIdentifier; 0 on failure. */
static int gw_self(char *dir, size_t dirSize, char *identifier, size_t idSize)
{
    Dl_info info;
    char real[PATH_MAX];
    const char *slash;
    const char *base;
    size_t n;

    memset(&info, 0, sizeof info);
    if (dladdr((const void *)&gw_self, &info) == 0 || info.dli_fname == NULL) {
        return 0;
    }
    if (realpath(info.dli_fname, real) == NULL) {
        gw_format(real, sizeof real, "%s", info.dli_fname);
    }
    slash = strrchr(real, '/');
    if (slash == NULL) {
        return 0;
    }
    gw_format(dir, dirSize, "%.*s", (int)(slash - real), real);
    base = slash + 1;
    n = strlen(base);
    if (n > 3 && strcmp(base + n - 3, ".so") == 0) {
        n -= 3;
    }
    gw_format(identifier, idSize, "%.*s", (int)n, base);
    return 1;
}

static char s_identifier[256];

/*
 * Make a Python C API available (the host's, or a libpython opened RTLD_GLOBAL), load the bridge
 * and start the interpreter if none runs. The result is kept once it succeeded; a failure is
 * retried at the next fmi2Instantiate. Returns the API, or NULL with the reason in err.
 */
static const DpsBridgeApi *gw_load(const char *resources, char *err, size_t errSize)
{
    GwPythonFile file;
    char dir[PATH_MAX];
    char bridgePath[PATH_MAX + 64];
    char home[PATH_MAX] = "";
    char version[64];
    void *sym;
    GwIsInitializedFn *isInitialized = NULL;
    GwGetVersionFn *getVersion = NULL;
    char *tried;
    void *bridge;
    DpsBridgeApiFn *apiFn;
    const DpsBridgeApi *api;
    DpsStartOptions options;
    int hostPython = 0;

    pthread_mutex_lock(&s_load_mutex);
    if (s_api != NULL) {
        s_bridgeUsers++;
        pthread_mutex_unlock(&s_load_mutex);
        return s_api;
    }
    if (!gw_self(dir, sizeof dir, s_identifier, sizeof s_identifier)) {
        gw_format(err, errSize, "dladdr could not locate the gateway library itself");
        pthread_mutex_unlock(&s_load_mutex);
        return NULL;
    }
    if (!gw_read_python_file(resources, &file, err, errSize)) {
        pthread_mutex_unlock(&s_load_mutex);
        return NULL;
    }
    tried = calloc(1, GW_TRIED_MAX);
    if (tried == NULL) {
        gw_format(err, errSize, "out of memory");
        gw_python_file_free(&file);
        pthread_mutex_unlock(&s_load_mutex);
        return NULL;
    }

    /* 1. A Python already in the process: the host's (fmpy), or a libpython someone loaded. */
    sym = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    memcpy(&isInitialized, &sym, sizeof isInitialized);
    sym = dlsym(RTLD_DEFAULT, "Py_GetVersion");
    memcpy(&getVersion, &sym, sizeof getVersion);
    if (isInitialized == NULL) {
        GwLoadedLib loaded = {{0}};
        if (dl_iterate_phdr(gw_find_libpython_cb, &loaded) != 0) {
            void *handle = dlopen(loaded.path, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD | RTLD_NODELETE);
            if (handle != NULL) {
                sym = dlsym(handle, "Py_IsInitialized");
                memcpy(&isInitialized, &sym, sizeof isInitialized);
                sym = dlsym(handle, "Py_GetVersion");
                memcpy(&getVersion, &sym, sizeof getVersion);
            }
        }
    }
    if (isInitialized != NULL) {
        int major, minor;
        Dl_info info;
        hostPython = 1;
        gw_version_word(getVersion, version, sizeof version);
        if (getVersion == NULL || !gw_parse_version(getVersion(), &major, &minor) || major != file.major ||
            minor != file.minor) {
            if (file.standalone) {
                /* Its bundle is never loaded next to the host's Python: one interpreter a process. */
                gw_format(err, errSize,
                          "this FMU carries Python %d.%d for hosts without Python, but this process already "
                          "runs Python %s, and a process can hold only one Python: the model must run in this "
                          "one, which is another version. Run the FMU in a Python %d.%d host or in a host "
                          "without Python (it then starts its own), or rebuild it with this Python",
                          file.major, file.minor, version, file.major, file.minor);
            } else {
                gw_format(err, errSize,
                          "this FMU was built for Python %d.%d, but this process already runs Python %s; "
                          "a process can hold only one Python, so run the FMU in a Python %d.%d host "
                          "(or a host without Python), or rebuild it with this Python",
                          file.major, file.minor, version, file.major, file.minor);
            }
            goto fail;
        }
        /* Loaded but not started (rare): start it with the home that fits that library. */
        memset(&info, 0, sizeof info);
        if (!isInitialized() && dladdr((const void *)sym, &info) != 0 && info.dli_fname != NULL) {
            char a[PATH_MAX], b[PATH_MAX];
            if (realpath(info.dli_fname, a) != NULL && realpath(file.libpython, b) != NULL && strcmp(a, b) == 0) {
                gw_format(home, sizeof home, "%s", file.home);
            } else {
                gw_prefix_of_library(info.dli_fname, home, sizeof home);
            }
        }
    } else {
        /* 2. A C host: the recorded libpython, else a compatible one. */
        GwCandidates *list = calloc(1, sizeof *list);
        void *handle = NULL;
        if (list == NULL) {
            gw_format(err, errSize, "out of memory");
            goto fail;
        }
        if (file.standalone) {
            char why[PATH_MAX + 512];
            if (!gw_preload(&file, why, sizeof why)) {
                gw_format(err, errSize, "this FMU carries its own Python %d.%d, but %s", file.major, file.minor,
                          why);
                free(list);
                goto fail;
            }
        }
        if (file.libpython[0] != '\0') {
            gw_add_candidate(list, file.libpython, file.home);
        } else {
            gw_tried(tried, "resources/dps_python.txt", "names no libpython");
        }
        /* The recorded one first; only when it fails are the fallbacks looked for. */
        for (int round = 0; round < 2 && handle == NULL; ++round) {
            if (round == 1) {
                if (file.standalone) {
                    break; /* a standalone FMU uses its own bundle or nothing */
                }
                list->n = 0;
                gw_fallback_candidates(file.major, file.minor, list, tried);
            }
            for (size_t i = 0; i < list->n && handle == NULL; ++i) {
                char why[512];
                handle = gw_try_libpython(list->items[i].path, file.major, file.minor, why, sizeof why);
                if (handle != NULL) {
                    gw_format(home, sizeof home, "%s", list->items[i].home);
                } else {
                    gw_tried(tried, list->items[i].path, why);
                }
            }
        }
        free(list);
        if (handle == NULL) {
            gw_format(err, errSize,
                      "this FMU runs Python and needs Python %d.%d%s%s, but found no usable libpython. "
                      "Tried:%s\nOn another machine install Python %d.%d with numpy and scipy and rebuild the "
                      "FMU there (`dps-cosim build`; `pythonfmu deploy` installs resources/requirements.txt), "
                      "or point DPS_PYTHON at a Python %d.%d (its executable or its libpython)",
                      file.major, file.minor, file.standalone ? " from its bundle" : ", built with ",
                      file.standalone ? "" : file.libpython, tried, file.major, file.minor, file.major,
                      file.minor);
            goto fail;
        }
        sym = dlsym(handle, "Py_GetVersion");
        memcpy(&getVersion, &sym, sizeof getVersion);
    }

    /* 3. The bridge: its Python symbols resolve from the global scope now. */
    gw_format(bridgePath, sizeof bridgePath, "%s/%s", dir, DPS_BRIDGE_RELPATH);
    dlerror();
    bridge = dlopen(bridgePath, RTLD_NOW | RTLD_LOCAL);
    if (bridge == NULL) {
        const char *e = dlerror();
        gw_format(err, errSize, "the Python bridge %s cannot be loaded: %s; rebuild the FMU with `dps-cosim build`",
                  bridgePath, e ? e : "unknown error");
        goto fail;
    }
    sym = dlsym(bridge, DPS_BRIDGE_SYMBOL);
    memcpy(&apiFn, &sym, sizeof apiFn);
    api = apiFn != NULL ? apiFn() : NULL;
    if (api == NULL || api->abi != DPS_BRIDGE_ABI) {
        gw_format(err, errSize, "the Python bridge %s is not one this gateway can use (%s, ABI %d, need %d); rebuild the FMU",
                  bridgePath, apiFn == NULL ? "no " DPS_BRIDGE_SYMBOL : "wrong ABI", api ? api->abi : -1,
                  DPS_BRIDGE_ABI);
        dlclose(bridge);
        goto fail;
    }
    {
        int major, minor;
        int bridgeMajor = (int)((api->pythonVersion >> 24) & 0xff);
        int bridgeMinor = (int)((api->pythonVersion >> 16) & 0xff);
        gw_version_word(getVersion, version, sizeof version);
        if (!gw_parse_version(getVersion ? getVersion() : NULL, &major, &minor) || major != bridgeMajor ||
            minor != bridgeMinor) {
            gw_format(err, errSize, "the Python bridge %s was built for Python %d.%d, but the Python here is %s; rebuild the FMU",
                      bridgePath, bridgeMajor, bridgeMinor, version);
            dlclose(bridge);
            goto fail;
        }
    }

    /* 4. Start the interpreter when none runs (never finalised), then release the GIL. */
    memset(&options, 0, sizeof options);
    options.standalone = file.standalone && !hostPython;
    options.home = home[0] != '\0' && (options.standalone || getenv("PYTHONHOME") == NULL) ? home : NULL;
    options.paths = (const char *const *)file.paths;
    options.nPaths = file.nPaths;
    if (api->start(&options, err, errSize) != 0) {
        /* Keep it loaded: it remembers that the start failed, which must not be retried. */
        (void)dlopen(bridgePath, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
        dlclose(bridge);
        goto fail;
    }
    s_api = api;
    s_bridge = bridge;
    s_bridgeUsers = 1;
    free(tried);
    gw_python_file_free(&file);
    pthread_mutex_unlock(&s_load_mutex);
    return api;

fail:
    free(tried);
    gw_python_file_free(&file);
    pthread_mutex_unlock(&s_load_mutex);
    return NULL;
}

/* One user of the bridge less (an instance freed, or an instantiation that failed). */
static void gw_release_bridge(void)
{
    pthread_mutex_lock(&s_load_mutex);
    if (s_bridgeUsers > 0 && --s_bridgeUsers == 0 && s_bridge != NULL) {
        dlclose(s_bridge);
        s_bridge = NULL;
        s_api = NULL;
    }
    pthread_mutex_unlock(&s_load_mutex);
}

/* ------------------------------------------------------------------------ */
/* FMU states.                                                               */
/* ------------------------------------------------------------------------ */

/* The serialized form: this header (native byte order), then the model's own bytes. */
#define GW_BLOB_MAGIC "DPS-FMUS"
#define GW_BLOB_VERSION 1u
#define GW_BLOB_HEADER 40

/* The live FMU state of this instance whose handle `state` is, or NULL; compares values only. */
static GwFmuState *gw_find_state(GatewayInstance *gw, const void *state)
{
    if (state == NULL) {
        return NULL;
    }
    for (GwFmuState *s = gw->states; s != NULL; s = s->next) {
        if ((const void *)s->handle == state) {
            return s;
        }
    }
    return NULL;
}

static void gw_unlink_state(GatewayInstance *gw, GwFmuState *state)
{
    for (GwFmuState **p = &gw->states; *p != NULL; p = &(*p)->next) {
        if (*p == state) {
            *p = state->next;
            return;
        }
    }
}

static void gw_free_state(GatewayInstance *gw, GwFmuState *state)
{
    if (state->py != NULL) {
        gw->api->freeState(state->py);
    }
    free(state->blob);
    free(state);
}

/* Compute state->blob (header + the model's bytes) once. */
static fmi2Status gw_serialize(GatewayInstance *gw, GwFmuState *state)
{
    unsigned char *bytes = NULL;
    size_t size = 0;
    fmi2Status status;
    uint32_t u32;
    uint64_t u64;
    unsigned char *blob;

    if (state->blob != NULL) {
        return fmi2OK;
    }
    status = gw->api->serializeState(gw->slave, state->py, &bytes, &size);
    if (status > fmi2Warning) {
        free(bytes);
        return status;
    }
    blob = malloc(GW_BLOB_HEADER + size);
    if (blob == NULL) {
        free(bytes);
        gw_log(gw, fmi2Error, "fmi2SerializeFMUstate: out of memory for %zu bytes", size);
        return fmi2Error;
    }
    memset(blob, 0, GW_BLOB_HEADER);
    memcpy(blob, GW_BLOB_MAGIC, 8);
    u32 = GW_BLOB_VERSION;
    memcpy(blob + 8, &u32, 4);
    u32 = (uint32_t)gw_state_index(state->machine);
    memcpy(blob + 12, &u32, 4);
    memcpy(blob + 16, &state->lastSuccessfulTime, 8);
    u32 = (uint32_t)state->wantsToTerminate;
    memcpy(blob + 24, &u32, 4);
    u64 = (uint64_t)size;
    memcpy(blob + 32, &u64, 8);
    if (size > 0) {
        memcpy(blob + GW_BLOB_HEADER, bytes, size);
    }
    free(bytes);
    state->blob = blob;
    state->blobSize = GW_BLOB_HEADER + size;
    return status;
}

/* ------------------------------------------------------------------------ */
/* Instance life cycle.                                                      */
/* ------------------------------------------------------------------------ */

static void gw_clear_categories(GatewayInstance *gw)
{
    for (size_t i = 0; i < gw->nCategories; ++i) {
        free(gw->categories[i]);
    }
    free(gw->categories);
    gw->categories = NULL;
    gw->nCategories = 0;
}

/* Free everything of an instance that is no longer in the registry. */
static void gw_instance_free(GatewayInstance *gw)
{
    while (gw->states != NULL) {
        GwFmuState *next = gw->states->next;
        gw_free_state(gw, gw->states);
        gw->states = next;
    }
    if (gw->slave != NULL) {
        gw->api->freeInstance(gw->slave);
        gw->slave = NULL;
    }
    gw->magic = 0;
    gw_clear_categories(gw);
    free(gw->strings);
    free(gw->instanceName);
    free(gw);
}

const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    GatewayInstance *gw;
    char *resources;
    char err[GW_TRIED_MAX + 2048];
    DpsInstanceArgs args;

    if (functions == NULL) {
        return NULL; /* nowhere to report anything */
    }
    gw = calloc(1, sizeof *gw);
    if (gw == NULL) {
        if (functions->logger != NULL) {
            functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                              "logStatusError", "%s", "fmi2Instantiate: out of memory");
        }
        return NULL;
    }
    gw->host = *functions;
    gw->debugLogging = loggingOn ? 1 : 0;
    gw->worst = fmi2OK;
    gw->instanceName = strdup(instanceName ? instanceName : "");
    if (gw->instanceName == NULL) {
        if (functions->logger != NULL) {
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError", "%s",
                              "fmi2Instantiate: out of memory");
        }
        free(gw);
        return NULL;
    }
    if (instanceName == NULL || fmuGUID == NULL) {
        gw_log(gw, fmi2Error, "fmi2Instantiate: %s is NULL", instanceName == NULL ? "instanceName" : "fmuGUID");
        gw_instance_free(gw);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        gw_log(gw, fmi2Error, "fmi2Instantiate: this FMU supports only fmi2CoSimulation (fmuType = %d)", (int)fmuType);
        gw_instance_free(gw);
        return NULL;
    }
    resources = gw_resource_path(gw, fmuResourceLocation);
    if (resources == NULL) {
        gw_instance_free(gw);
        return NULL;
    }
    gw->api = gw_load(resources, err, sizeof err);
    if (gw->api == NULL) {
        gw_log(gw, fmi2Error, "fmi2Instantiate: %s", err);
        free(resources);
        gw_instance_free(gw);
        return NULL;
    }
    args.instanceName = gw->instanceName;
    args.resources = resources;
    args.modelIdentifier = s_identifier;
    args.visible = visible ? 1 : 0;
    args.log = gw_bridge_log;
    args.logContext = gw;
    gw->slave = gw->api->instantiate(&args);
    free(resources);
    if (gw->slave == NULL || gw->worst >= fmi2Error) {
        if (gw->worst < fmi2Error) {
            gw_log(gw, fmi2Error, "fmi2Instantiate: the model could not be created");
        }
        gw_instance_free(gw);
        gw_release_bridge();
        return NULL;
    }
    gw->state = StInstantiated;
    gw->magic = GW_INSTANCE_MAGIC;
    gw->handle = gw_new_handle();
    if (gw->handle == NULL || !gw_registry_add(gw)) {
        gw_log(gw, fmi2Error, "fmi2Instantiate: out of memory");
        gw_instance_free(gw);
        gw_release_bridge();
        return NULL;
    }
    return gw->handle;
}

void fmi2FreeInstance(fmi2Component c)
{
    /* Removed from the registry first: a second fmi2FreeInstance finds nothing to free. */
    GatewayInstance *gw = gw_registry_find(c, 1);
    if (gw == NULL) {
        return;
    }
    gw_instance_free(gw); /* which frees its strings too */
    gw_release_bridge();
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    const char *call = "fmi2SetDebugLogging";
    GatewayInstance *gw = gw_begin(c, call, MASK_SetDebugLogging);
    char **copy = NULL;

    if (gw == NULL) {
        return fmi2Error;
    }
    if (nCategories > 0) {
        if (categories == NULL) {
            return gw_fail(gw, call, "categories is NULL but nCategories = %zu", nCategories);
        }
        copy = calloc(nCategories, sizeof *copy);
        if (copy == NULL) {
            return gw_fail(gw, call, "out of memory");
        }
        for (size_t i = 0; i < nCategories; ++i) {
            copy[i] = strdup(categories[i] ? categories[i] : "");
            if (copy[i] == NULL) {
                for (size_t j = 0; j < i; ++j) {
                    free(copy[j]);
                }
                free(copy);
                return gw_fail(gw, call, "out of memory");
            }
        }
    }
    gw_clear_categories(gw);
    gw->categories = copy;
    gw->nCategories = nCategories;
    gw->debugLogging = loggingOn ? 1 : 0;
    return gw_end(gw, fmi2OK);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    GatewayInstance *gw = gw_begin(c, "fmi2SetupExperiment", MASK_SetupExperiment);
    fmi2Status status;
    if (gw == NULL) {
        return fmi2Error;
    }
    status = gw->api->setupExperiment(gw->slave, toleranceDefined ? 1 : 0, tolerance, startTime,
                                      stopTimeDefined ? 1 : 0, stopTime);
    if (status <= fmi2Warning) {
        gw->lastSuccessfulTime = startTime;
    }
    return gw_end(gw, status);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    GatewayInstance *gw = gw_begin(c, "fmi2EnterInitializationMode", MASK_EnterInitializationMode);
    fmi2Status status;
    if (gw == NULL) {
        return fmi2Error;
    }
    status = gw_end(gw, gw->api->enterInitializationMode(gw->slave));
    if (status <= fmi2Discard) {
        gw->state = StInitializationMode;
    }
    return status;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    GatewayInstance *gw = gw_begin(c, "fmi2ExitInitializationMode", MASK_ExitInitializationMode);
    fmi2Status status;
    if (gw == NULL) {
        return fmi2Error;
    }
    status = gw_end(gw, gw->api->exitInitializationMode(gw->slave));
    if (status <= fmi2Discard) {
        gw->state = StStepComplete;
    }
    return status;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    GatewayInstance *gw = gw_begin(c, "fmi2Terminate", MASK_Terminate);
    fmi2Status status;
    if (gw == NULL) {
        return fmi2Error;
    }
    status = gw_end(gw, gw->api->terminate(gw->slave));
    if (status <= fmi2Discard) {
        gw->state = StTerminated;
    }
    return status;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    GatewayInstance *gw = gw_begin(c, "fmi2Reset", MASK_Reset);
    fmi2Status status;
    if (gw == NULL) {
        return fmi2Error;
    }
    status = gw_end(gw, gw->api->reset(gw->slave));
    if (status <= fmi2Discard) {
        gw->state = StInstantiated;
        gw->lastSuccessfulTime = 0.0;
        gw->wantsToTerminate = 0;
    }
    return status;
}

/* ------------------------------------------------------------------------ */
/* Values.                                                                   */
/* ------------------------------------------------------------------------ */

#define GW_GETSET(NAME, MASK, TYPE, BRIDGE_CALL)                                                   \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, TYPE value[])      \
    {                                                                                              \
        GatewayInstance *gw = gw_begin(c, #NAME, MASK);                                            \
        if (gw == NULL) {                                                                          \
            return fmi2Error;                                                                      \
        }                                                                                          \
        if (!gw_arrays_ok(gw, #NAME, vr, nvr, value)) {                                            \
            return gw_end(gw, fmi2Error);                                                          \
        }                                                                                          \
        if (nvr == 0) {                                                                            \
            return gw_end(gw, fmi2OK);                                                             \
        }                                                                                          \
        return gw_end(gw, gw->api->BRIDGE_CALL(gw->slave, vr, nvr, value));                        \
    }

GW_GETSET(fmi2GetReal, MASK_Get, fmi2Real, getReal)
GW_GETSET(fmi2GetInteger, MASK_Get, fmi2Integer, getInteger)
GW_GETSET(fmi2GetBoolean, MASK_Get, fmi2Boolean, getBoolean)
GW_GETSET(fmi2SetReal, MASK_SetReal, const fmi2Real, setReal)
GW_GETSET(fmi2SetInteger, MASK_Set, const fmi2Integer, setInteger)
GW_GETSET(fmi2SetBoolean, MASK_Set, const fmi2Boolean, setBoolean)
GW_GETSET(fmi2SetString, MASK_Set, const fmi2String, setString)

#undef GW_GETSET

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    const char *call = "fmi2GetString";
    GatewayInstance *gw = gw_begin(c, call, MASK_Get);
    fmi2Status status;
    if (gw == NULL) {
        return fmi2Error;
    }
    if (!gw_arrays_ok(gw, call, vr, nvr, value)) {
        return gw_end(gw, fmi2Error);
    }
    if (nvr == 0) {
        return gw_end(gw, fmi2OK);
    }
    /* The values point into gw->strings until the next call (gw_begin frees it). */
    status = gw->api->getString(gw->slave, vr, nvr, value, &gw->strings);
    return gw_end(gw, status);
}

/* ------------------------------------------------------------------------ */
/* FMU state.                                                                */
/* ------------------------------------------------------------------------ */

/* The end of fmi2GetFMUstate and fmi2DeSerializeFMUstate: keep the model's state py (owned
 * from here: freed on every failure) in `state`, or in a new record with a new handle when
 * state is NULL, with the instance's machine state, last time and termination wish it goes
 * back to; *out gets its handle. A status worse than a warning, or no py, keeps nothing. */
static fmi2Status gw_keep_state(GatewayInstance *gw, const char *call, fmi2Status status, void *py,
                                GwFmuState *state, int machine, double lastTime, int wantsToTerminate,
                                fmi2FMUstate *out)
{
    if (status > fmi2Warning || py == NULL) {
        if (py != NULL) {
            gw->api->freeState(py); /* a result that came with an error is not a state */
        }
        return gw_end(gw, status > fmi2Warning ? status : fmi2Error);
    }
    if (state == NULL) {
        state = calloc(1, sizeof *state);
        if (state == NULL) {
            gw->api->freeState(py);
            return gw_fail(gw, call, "out of memory");
        }
        state->handle = gw_new_handle();
        if (state->handle == NULL) {
            gw->api->freeState(py);
            free(state);
            return gw_fail(gw, call, "out of memory (no address space for a handle)");
        }
        state->next = gw->states;
        gw->states = state;
    } else {
        gw->api->freeState(state->py);
        free(state->blob);
        state->blob = NULL;
        state->blobSize = 0;
    }
    state->py = py;
    state->machine = machine;
    state->lastSuccessfulTime = lastTime;
    state->wantsToTerminate = wantsToTerminate;
    *out = state->handle;
    return gw_end(gw, status);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    const char *call = "fmi2GetFMUstate";
    GatewayInstance *gw = gw_begin(c, call, MASK_FMUstate);
    GwFmuState *state = NULL;
    void *py = NULL;
    fmi2Status status;

    if (gw == NULL) {
        return fmi2Error;
    }
    if (FMUstate == NULL) {
        return gw_fail(gw, call, "FMUstate is NULL");
    }
    if (*FMUstate != NULL) {
        /* FMI 2.0: a non-NULL *FMUstate is a state of this instance to be overwritten. */
        state = gw_find_state(gw, *FMUstate);
        if (state == NULL) {
            return gw_fail(gw, call,
                           "*FMUstate = %p is not a live FMU state of this instance (freed already, or "
                           "another instance's); pass NULL for a new state",
                           *FMUstate);
        }
    }
    /* A model that logged an error made no state, whatever it returned. */
    status = gw_worst(gw, gw->api->getState(gw->slave, &py));
    return gw_keep_state(gw, call, status, py, state, gw->state, gw->lastSuccessfulTime, gw->wantsToTerminate,
                         FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    const char *call = "fmi2SetFMUstate";
    GatewayInstance *gw = gw_begin(c, call, MASK_FMUstate);
    GwFmuState *state;
    fmi2Status status;

    if (gw == NULL) {
        return fmi2Error;
    }
    state = gw_find_state(gw, FMUstate);
    if (state == NULL) {
        return gw_fail(gw, call, "FMUstate = %p is not a live FMU state of this instance (%s)", FMUstate,
                       FMUstate == NULL ? "NULL" : "freed already, or another instance's");
    }
    status = gw_end(gw, gw->api->setState(gw->slave, state->py));
    if (status <= fmi2Warning) {
        /* The state machine is part of the FMU state (as in the Reference FMUs). */
        gw->state = state->machine;
        gw->lastSuccessfulTime = state->lastSuccessfulTime;
        gw->wantsToTerminate = state->wantsToTerminate;
    }
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    const char *call = "fmi2FreeFMUstate";
    GatewayInstance *gw = gw_begin(c, call, MASK_FMUstate);
    GwFmuState *state;

    if (gw == NULL) {
        return fmi2Error;
    }
    if (FMUstate == NULL) {
        return gw_fail(gw, call, "FMUstate is NULL");
    }
    if (*FMUstate == NULL) {
        return gw_end(gw, fmi2OK); /* FMI 2.0: a NULL state is ignored */
    }
    state = gw_find_state(gw, *FMUstate);
    if (state == NULL) {
        return gw_fail(gw, call, "*FMUstate = %p is not a live FMU state of this instance (freed already, or another instance's)",
                       *FMUstate);
    }
    gw_unlink_state(gw, state);
    gw_free_state(gw, state);
    *FMUstate = NULL;
    return gw_end(gw, fmi2OK);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    const char *call = "fmi2SerializedFMUstateSize";
    GatewayInstance *gw = gw_begin(c, call, MASK_FMUstate);
    GwFmuState *state;
    fmi2Status status;

    if (gw == NULL) {
        return fmi2Error;
    }
    if (size == NULL) {
        return gw_fail(gw, call, "size is NULL");
    }
    state = gw_find_state(gw, FMUstate);
    if (state == NULL) {
        return gw_fail(gw, call, "FMUstate = %p is not a live FMU state of this instance", FMUstate);
    }
    status = gw_serialize(gw, state);
    if (status <= fmi2Warning) {
        *size = state->blobSize;
    }
    return gw_end(gw, status);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    const char *call = "fmi2SerializeFMUstate";
    GatewayInstance *gw = gw_begin(c, call, MASK_FMUstate);
    GwFmuState *state;
    fmi2Status status;

    if (gw == NULL) {
        return fmi2Error;
    }
    state = gw_find_state(gw, FMUstate);
    if (state == NULL) {
        return gw_fail(gw, call, "FMUstate = %p is not a live FMU state of this instance", FMUstate);
    }
    if (serializedState == NULL) {
        return gw_fail(gw, call, "serializedState is NULL");
    }
    status = gw_serialize(gw, state);
    if (status > fmi2Warning) {
        return gw_end(gw, status);
    }
    if (size < state->blobSize) {
        return gw_fail(gw, call, "the buffer of %zu bytes is too small: the state takes %zu (fmi2SerializedFMUstateSize)",
                       size, state->blobSize);
    }
    memcpy(serializedState, state->blob, state->blobSize);
    return gw_end(gw, status);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    const char *call = "fmi2DeSerializeFMUstate";
    GatewayInstance *gw = gw_begin(c, call, MASK_FMUstate);
    GwFmuState *state = NULL;
    const unsigned char *bytes = (const unsigned char *)serializedState;
    uint32_t version, machineIndex, wants;
    uint64_t payload;
    double lastTime;
    void *py = NULL;
    fmi2Status status;

    if (gw == NULL) {
        return fmi2Error;
    }
    if (FMUstate == NULL) {
        return gw_fail(gw, call, "FMUstate is NULL");
    }
    if (serializedState == NULL && size > 0) {
        return gw_fail(gw, call, "serializedState is NULL but size = %zu", size);
    }
    if (*FMUstate != NULL) {
        state = gw_find_state(gw, *FMUstate);
        if (state == NULL) {
            return gw_fail(gw, call, "*FMUstate = %p is not a live FMU state of this instance; pass NULL for a new state",
                           *FMUstate);
        }
    }
    if (size < GW_BLOB_HEADER || memcmp(bytes, GW_BLOB_MAGIC, 8) != 0) {
        return gw_fail(gw, call, "%zu bytes are not a serialized FMU state of this FMU (%s)", size,
                       size < GW_BLOB_HEADER ? "too short for its header" : "no header");
    }
    memcpy(&version, bytes + 8, 4);
    memcpy(&machineIndex, bytes + 12, 4);
    memcpy(&lastTime, bytes + 16, 8);
    memcpy(&wants, bytes + 24, 4);
    memcpy(&payload, bytes + 32, 8);
    if (version != GW_BLOB_VERSION) {
        return gw_fail(gw, call, "the serialized FMU state has format version %u; this FMU reads %u", version,
                       GW_BLOB_VERSION);
    }
    if (machineIndex >= GW_STATE_COUNT || (1 << machineIndex) == StFatal) {
        return gw_fail(gw, call, "the serialized FMU state is corrupt (instance state %u)", machineIndex);
    }
    if (payload != (uint64_t)(size - GW_BLOB_HEADER)) {
        return gw_fail(gw, call, "the serialized FMU state is truncated or padded: %zu bytes of model state, its header says %llu",
                       size - GW_BLOB_HEADER, (unsigned long long)payload);
    }
    status = gw_worst(gw, gw->api->deserializeState(gw->slave, bytes + GW_BLOB_HEADER, size - GW_BLOB_HEADER, &py));
    return gw_keep_state(gw, call, status, py, state, 1 << machineIndex, lastTime, wants != 0, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    const char *call = "fmi2GetDirectionalDerivative";
    GatewayInstance *gw = gw_begin(c, call, MASK_GetDirectionalDerivative);
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (gw == NULL) {
        return fmi2Error;
    }
    return gw_fail(gw, call, "not supported: this FMU provides no directional derivatives "
                             "(providesDirectionalDerivative = false)");
}

/* ------------------------------------------------------------------------ */
/* Co-simulation.                                                            */
/* ------------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    const char *call = "fmi2SetRealInputDerivatives";
    GatewayInstance *gw = gw_begin(c, call, MASK_SetRealInputDerivatives);
    if (gw == NULL) {
        return fmi2Error;
    }
    if (!gw_arrays_ok(gw, call, vr, nvr, value)) {
        return gw_end(gw, fmi2Error);
    }
    if (nvr > 0 && order == NULL) {
        return gw_fail(gw, call, "order is NULL but nvr = %zu", nvr);
    }
    if (nvr == 0) {
        return gw_end(gw, fmi2OK);
    }
    return gw_end(gw, gw->api->setRealInputDerivatives(gw->slave, vr, nvr, order, value));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    const char *call = "fmi2GetRealOutputDerivatives";
    GatewayInstance *gw = gw_begin(c, call, MASK_GetRealOutputDerivatives);
    if (gw == NULL) {
        return fmi2Error;
    }
    if (!gw_arrays_ok(gw, call, vr, nvr, value)) {
        return gw_end(gw, fmi2Error);
    }
    if (nvr > 0 && order == NULL) {
        return gw_fail(gw, call, "order is NULL but nvr = %zu", nvr);
    }
    if (nvr == 0) {
        return gw_end(gw, fmi2OK);
    }
    return gw_end(gw, gw->api->getRealOutputDerivatives(gw->slave, vr, nvr, order, value));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    GatewayInstance *gw = gw_begin(c, "fmi2DoStep", MASK_DoStep);
    fmi2Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (gw == NULL) {
        return fmi2Error;
    }
    status = gw_end(gw, gw->api->doStep(gw->slave, currentCommunicationPoint, communicationStepSize));
    if (status <= fmi2Warning) {
        gw->lastSuccessfulTime = currentCommunicationPoint + communicationStepSize;
    } else if (status == fmi2Discard) {
        /* As pythonfmu: do_step returned False without an error; the step did not complete. */
        gw->state = StStepFailed;
        gw->lastSuccessfulTime = currentCommunicationPoint;
        gw->wantsToTerminate = 1;
    }
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    GatewayInstance *gw = gw_begin(c, "fmi2CancelStep", MASK_CancelStep);
    (void)gw; /* never allowed: gw_begin has logged and refused */
    return fmi2Error;
}

/* Common part of the status inquiries: the instance, or NULL after refusing the call. */
static GatewayInstance *gw_status_begin(fmi2Component c, const char *call, const void *value, fmi2Status *early)
{
    GatewayInstance *gw = gw_begin(c, call, MASK_GetStatus);
    *early = fmi2Error;
    if (gw == NULL) {
        return NULL;
    }
    if (value == NULL) {
        *early = gw_fail(gw, call, "value is NULL");
        return NULL;
    }
    return gw;
}

static fmi2Status gw_status_unsupported(GatewayInstance *gw, const char *call, fmi2StatusKind s)
{
    gw_log(gw, fmi2Discard, "%s: status kind %d is not available (this FMU has no asynchronous steps)", call,
           (int)s);
    return gw_end(gw, fmi2Discard);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    fmi2Status early;
    GatewayInstance *gw = gw_status_begin(c, "fmi2GetStatus", value, &early);
    if (gw == NULL) {
        return early;
    }
    return gw_status_unsupported(gw, "fmi2GetStatus", s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    fmi2Status early;
    GatewayInstance *gw = gw_status_begin(c, "fmi2GetRealStatus", value, &early);
    if (gw == NULL) {
        return early;
    }
    if (s == fmi2LastSuccessfulTime) {
        *value = gw->lastSuccessfulTime;
        return gw_end(gw, fmi2OK);
    }
    return gw_status_unsupported(gw, "fmi2GetRealStatus", s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    fmi2Status early;
    GatewayInstance *gw = gw_status_begin(c, "fmi2GetIntegerStatus", value, &early);
    if (gw == NULL) {
        return early;
    }
    return gw_status_unsupported(gw, "fmi2GetIntegerStatus", s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    fmi2Status early;
    GatewayInstance *gw = gw_status_begin(c, "fmi2GetBooleanStatus", value, &early);
    if (gw == NULL) {
        return early;
    }
    if (s == fmi2Terminated) {
        *value = gw->wantsToTerminate ? fmi2True : fmi2False;
        return gw_end(gw, fmi2OK);
    }
    return gw_status_unsupported(gw, "fmi2GetBooleanStatus", s);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    fmi2Status early;
    GatewayInstance *gw = gw_status_begin(c, "fmi2GetStringStatus", value, &early);
    if (gw == NULL) {
        return early;
    }
    return gw_status_unsupported(gw, "fmi2GetStringStatus", s);
}
