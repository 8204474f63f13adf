/*
 * dps_pybridge.c - the Python side of the FMU's calls (see dps_bridge.h).
 *
 * Compiled against the build Python's headers, not linked to libpython: the gateway loads it
 * only once a Python C API is in the global scope. It drives the model object the way
 * pythonfmu's binary did (PySlaveInstance.cpp), so any pythonfmu Fmi2Slave subclass works:
 *
 *  - fmi2Instantiate puts the resources folder on sys.path (once: entries are reference-counted
 *    across instances and removed when the last instance of that folder is freed), imports the
 *    module named in resources/slavemodule.txt (once per process: sys.modules), takes the
 *    concrete Fmi2Slave subclass named like the modelIdentifier (else the module's only one)
 *    and calls cls(instance_name=..., resources=..., visible=...). fmi2Reset builds a new object
 *    with the same arguments.
 *  - Every call holds the GIL (PyGILState_Ensure/Release), drains instance.log_queue to the
 *    host afterwards, and turns any exception into fmi2Error with the message
 *    "<instance>: <fmi2Call>: <ExceptionType>: <message>" and the innermost traceback frames.
 *    do_step returning False is fmi2Discard (the gateway makes it fmi2Error if an error was
 *    logged), as in pythonfmu.
 *  - The fastest path, looked up once per model object: io_buffers() -> (refs, values), two
 *    one-dimensional writable buffers of equal length (uint32 'I', float64 'd') that the
 *    bridge holds while that object is the instance. fmi2GetReal, fmi2SetReal and first-order
 *    fmi2SetRealInputDerivatives of at most that many references copy the host's arrays into
 *    them and call get_real_io(n), set_real_io(n) or set_real_input_derivatives_io(n) (the
 *    values copied back after a get): no view of the host's memory is made. Longer calls take
 *    the paths below.
 *  - Optional fast paths, looked up once per model object: get_real_into(vrs, out) and
 *    set_real_from(vrs, values) receive memoryviews of the host's arrays (vrs: read-only,
 *    format 'I'; out: writable 'd'; values: read-only 'd'), made with PyMemoryView_FromMemory
 *    and released right after the call: the model must not keep them (np.frombuffer views of
 *    them included).
 *  - Input derivatives: set_real_input_derivatives(vrs, orders, values), with three lists
 *    (ints, ints, floats); get_real_output_derivatives(vrs, orders) -> floats. Without them the
 *    calls are fmi2Error. A call whose orders are all 1 goes to the optional fast path
 *    set_real_input_derivatives_from(vrs, values), with memoryviews as set_real_from.
 *
 * It has no constructors, destructors or atexit handlers, and never finalises Python.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "dps_bridge.h"

#define BR_EXPORT __attribute__((visibility("default")))
#define BR_HELPERS "_dps_pybridge_v1"

struct DpsSlave {
    PyObject *cls;       /* the model class */
    PyObject *instance;  /* the model object */
    PyObject *kwargs;    /* the constructor's arguments, for fmi2Reset */
    PyObject *resources; /* the resources folder as put on sys.path */
    int getRealInto, setRealFrom, inputDerivatives, inputDerivativesFrom, outputDerivatives;
    /* The model object's own buffers for the array calls (io_buffers(): value references 'I'
     * and values 'd', ioCap of each), held while that object is the instance: the host's
     * arrays are copied into and out of them, so such a call makes no views. ioCap 0: none. */
    Py_buffer ioRefs, ioValues;
    size_t ioCap;
    char *name; /* the host's instance name, for messages */
    DpsLogFn log;
    void *logContext;
};

/* Start-up outcome: 0 not tried, 1 running (ours or the host's), -1 failed (not retried). */
static int s_started;
static char s_startError[2048];

/* Python helpers kept in sys.modules[BR_HELPERS], shared by every copy of the bridge. */
static const char *const br_helper_source =
    "import importlib, inspect, sys, traceback\n"
    "_paths = {}\n"
    "def acquire_path(path):\n"
    "    entry = _paths.get(path)\n"
    "    if entry is None:\n"
    "        added = path not in sys.path\n"
    "        if added:\n"
    "            sys.path.insert(0, path)\n"
    "        _paths[path] = entry = [0, added]\n"
    "    entry[0] += 1\n"
    "def release_path(path):\n"
    "    entry = _paths.get(path)\n"
    "    if entry is None:\n"
    "        return\n"
    "    entry[0] -= 1\n"
    "    if entry[0] <= 0:\n"
    "        del _paths[path]\n"
    "        if entry[1] and path in sys.path:\n"
    "            sys.path.remove(path)\n"
    "def find_class(module_name, identifier):\n"
    "    module = importlib.import_module(module_name)\n"
    "    from pythonfmu.fmi2slave import Fmi2Slave\n"
    "    def usable(c):\n"
    "        return isinstance(c, type) and issubclass(c, Fmi2Slave) and not inspect.isabstract(c)\n"
    "    named = getattr(module, identifier, None)\n"
    "    if usable(named) and named.__name__ == identifier:\n"
    "        return named\n"
    "    found = [c for c in vars(module).values() if usable(c) and c.__module__ == module.__name__]\n"
    "    if len(found) == 1:\n"
    "        return found[0]\n"
    "    names = ', '.join(sorted(c.__name__ for c in found)) or 'none'\n"
    "    raise LookupError(f'module {module_name!r} has no concrete Fmi2Slave subclass named '\n"
    "                      f'{identifier!r} and not exactly one other (found: {names})')\n"
    "def describe(exc):\n"
    "    try:\n"
    "        text = f'{type(exc).__name__}: {exc}'\n"
    "    except Exception:\n"
    "        text = f'{type(exc).__name__}: <unprintable>'\n"
    "    frames = traceback.format_tb(exc.__traceback__)[-4:]\n"
    "    if frames:\n"
    "        text += '\\nTraceback (innermost frames):\\n' + ''.join(frames).rstrip()\n"
    "    return text\n";

/* ------------------------------------------------------------------------ */
/* Helpers.                                                                  */
/* ------------------------------------------------------------------------ */

/* Python runs and is not shutting down (in a Python host it finalises at its exit). */
static int br_alive(void)
{
    if (!Py_IsInitialized()) {
        return 0;
    }
#if PY_VERSION_HEX >= 0x030D0000
    return !Py_IsFinalizing();
#else
    return !_Py_IsFinalizing();
#endif
}

__attribute__((format(printf, 4, 5))) static void br_log(DpsSlave *s, fmi2Status status, const char *call,
                                                          const char *fmt, ...)
{
    /* Sized to fit: a message may carry a traceback of any length. */
    va_list args;
    char *message;
    va_start(args, fmt);
    message = dps_vformat(s->name, call, fmt, args);
    va_end(args);
    if (message == NULL) {
        s->log(s->logContext, status, NULL, "(a message could not be formatted: out of memory)");
        return;
    }
    s->log(s->logContext, status, NULL, message);
    free(message);
}

/* UTF-8 bytes of a str (new reference), keeping surrogate-escaped bytes; NULL on failure. */
static PyObject *br_encode(PyObject *text)
{
    PyObject *bytes = PyUnicode_AsEncodedString(text, "utf-8", "surrogateescape");
    if (bytes == NULL) {
        PyErr_Clear();
        bytes = PyUnicode_AsEncodedString(text, "utf-8", "backslashreplace");
    }
    if (bytes == NULL) {
        PyErr_Clear();
    }
    return bytes;
}

/* The helper module (borrowed reference), created on first use; NULL with an exception set. */
static PyObject *br_helpers(void)
{
    PyObject *modules = PyImport_GetModuleDict(); /* borrowed */
    PyObject *module = PyDict_GetItemString(modules, BR_HELPERS); /* borrowed */
    PyObject *dict, *code, *result;

    if (module != NULL) {
        return module;
    }
    module = PyModule_New(BR_HELPERS);
    if (module == NULL) {
        return NULL;
    }
    dict = PyModule_GetDict(module); /* borrowed */
    if (PyDict_SetItemString(dict, "__builtins__", PyEval_GetBuiltins()) != 0) {
        Py_DECREF(module);
        return NULL;
    }
    code = Py_CompileString(br_helper_source, "<dps_pybridge>", Py_file_input);
    if (code == NULL) {
        Py_DECREF(module);
        return NULL;
    }
    result = PyEval_EvalCode(code, dict, dict);
    Py_DECREF(code);
    if (result == NULL) {
        Py_DECREF(module);
        return NULL;
    }
    Py_DECREF(result);
    if (PyDict_SetItemString(modules, BR_HELPERS, module) != 0) {
        Py_DECREF(module);
        return NULL;
    }
    Py_DECREF(module); /* sys.modules keeps it */
    return module;
}

/* helpers.<name>(arg); new reference or NULL with an exception set. */
static PyObject *br_helper_call(const char *name, PyObject *arg1, PyObject *arg2)
{
    PyObject *helpers = br_helpers();
    PyObject *fn, *result;
    if (helpers == NULL) {
        return NULL;
    }
    fn = PyObject_GetAttrString(helpers, name);
    if (fn == NULL) {
        return NULL;
    }
    result = arg2 != NULL ? PyObject_CallFunctionObjArgs(fn, arg1, arg2, NULL)
                          : PyObject_CallFunctionObjArgs(fn, arg1, NULL);
    Py_DECREF(fn);
    return result;
}

/* Take the pending exception (normalised, with its traceback); NULL when none. */
static PyObject *br_take_exception(void)
{
#if PY_VERSION_HEX >= 0x030C0000
    return PyErr_GetRaisedException();
#else
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    PyErr_Fetch(&type, &value, &tb);
    if (type == NULL) {
        return NULL;
    }
    PyErr_NormalizeException(&type, &value, &tb);
    if (value != NULL && tb != NULL) {
        PyException_SetTraceback(value, tb);
    }
    Py_XDECREF(type);
    Py_XDECREF(tb);
    if (value == NULL) {
        Py_INCREF(Py_None);
        value = Py_None;
    }
    return value;
#endif
}

/* Report an exception (stolen) of `call` as fmi2Error: "<instance>: <call>: <Type>: <message>". */
static void br_report(DpsSlave *s, const char *call, PyObject *exc)
{
    PyObject *text = exc != NULL ? br_helper_call("describe", exc, NULL) : NULL;
    PyObject *bytes = NULL;

    if (text == NULL) {
        PyErr_Clear();
        if (exc != NULL) {
            text = PyUnicode_FromFormat("%s: (the exception could not be formatted)", Py_TYPE(exc)->tp_name);
            if (text == NULL) {
                PyErr_Clear();
            }
        }
    }
    if (text != NULL && PyUnicode_Check(text)) {
        bytes = br_encode(text);
    }
    br_log(s, fmi2Error, call, "%s", bytes != NULL ? PyBytes_AS_STRING(bytes) : "unknown Python error");
    Py_XDECREF(bytes);
    Py_XDECREF(text);
    Py_XDECREF(exc);
}

/* Pass instance.log_queue to the host and empty it. Called with no exception pending. */
static void br_drain(DpsSlave *s)
{
    PyObject *queue, *items;
    Py_ssize_t n;

    if (s->instance == NULL) {
        return;
    }
    queue = PyObject_GetAttrString(s->instance, "log_queue");
    if (queue == NULL) {
        PyErr_Clear();
        return;
    }
    if (!PyList_Check(queue) || (n = PyList_GET_SIZE(queue)) == 0) {
        Py_DECREF(queue);
        return;
    }
    /* Take the messages out first: the host's logger may call back into Python. */
    items = PyList_GetSlice(queue, 0, n);
    if (items == NULL || PyList_SetSlice(queue, 0, n, NULL) != 0) {
        PyErr_Clear();
        Py_XDECREF(items);
        Py_DECREF(queue);
        return;
    }
    Py_DECREF(queue);
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *item = PyList_GET_ITEM(items, i); /* borrowed */
        PyObject *status = PyObject_GetAttrString(item, "status");
        PyObject *category = PyObject_GetAttrString(item, "category");
        PyObject *msg = PyObject_GetAttrString(item, "msg");
        PyObject *msgText = msg != NULL ? PyObject_Str(msg) : NULL;
        PyObject *msgBytes = msgText != NULL ? br_encode(msgText) : NULL;
        PyObject *catBytes = NULL;
        long code = status != NULL ? PyLong_AsLong(status) : -1;
        if (code < fmi2OK || code > fmi2Fatal) {
            code = fmi2Error; /* not an fmi2Status: the model made a mistake, say so loudly */
        }
        if (category != NULL && PyUnicode_Check(category)) {
            catBytes = br_encode(category);
        }
        PyErr_Clear();
        s->log(s->logContext, (fmi2Status)code, catBytes != NULL ? PyBytes_AS_STRING(catBytes) : NULL,
               msgBytes != NULL ? PyBytes_AS_STRING(msgBytes) : "(a log message that could not be read)");
        Py_XDECREF(catBytes);
        Py_XDECREF(msgBytes);
        Py_XDECREF(msgText);
        Py_XDECREF(msg);
        Py_XDECREF(category);
        Py_XDECREF(status);
    }
    Py_DECREF(items);
}

/* Take the GIL for a call; 0 when Python is gone (then nothing may be touched). */
static int br_enter(DpsSlave *s, const char *call, PyGILState_STATE *gil)
{
    if (!br_alive()) {
        br_log(s, fmi2Error, call, "the Python interpreter is not running (the host is shutting down)");
        return 0;
    }
    *gil = PyGILState_Ensure();
    return 1;
}

/*
 * End of a call: on failure (ok == 0) the pending exception becomes fmi2Error; then the log
 * queue is drained (the model's messages first, the exception's after), and the GIL released.
 */
static fmi2Status br_leave(DpsSlave *s, const char *call, int ok, PyGILState_STATE gil)
{
    PyObject *exc = NULL;
    if (!ok) {
        exc = br_take_exception();
    } else if (PyErr_Occurred()) {
        PyErr_Clear(); /* a result was produced; a stray exception must not leak into the host */
    }
    br_drain(s);
    if (!ok) {
        if (exc == NULL) {
            br_log(s, fmi2Error, call, "failed without a Python exception");
        } else {
            br_report(s, call, exc);
        }
    }
    PyGILState_Release(gil);
    return ok ? fmi2OK : fmi2Error;
}

/* A list of the value references (new reference). */
static PyObject *br_vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    PyObject *list = PyList_New((Py_ssize_t)nvr);
    if (list == NULL) {
        return NULL;
    }
    for (size_t i = 0; i < nvr; ++i) {
        PyObject *item = PyLong_FromUnsignedLong(vr[i]);
        if (item == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, item); /* steals */
    }
    return list;
}

/* An interned method name, made once (with the GIL held) for the per-step calls. */
static PyObject *br_name(PyObject **slot, const char *text)
{
    if (*slot == NULL) {
        *slot = PyUnicode_InternFromString(text);
    }
    return *slot;
}

static PyObject *s_nameRelease, *s_nameGetRealInto, *s_nameSetRealFrom, *s_nameSetRatesFrom;
static PyObject *s_nameGetRealIo, *s_nameSetRealIo, *s_nameSetRatesIo;

/* Copy n items of `size` bytes (a host may pass NULL arrays with n = 0). */
static void br_copy(void *to, const void *from, size_t n, size_t size)
{
    if (n > 0) {
        memcpy(to, from, n * size);
    }
}

/* instance.<name>(n) through vectorcall, for the io calls; new reference or NULL with an
 * exception set. */
static PyObject *br_call_n(PyObject *instance, PyObject *name, size_t n)
{
    PyObject *count = name != NULL ? PyLong_FromSize_t(n) : NULL;
    PyObject *args[2] = {instance, count};
    PyObject *r = NULL;
    if (count != NULL) {
        r = PyObject_VectorcallMethod(name, args, 2 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
        Py_DECREF(count);
    }
    return r;
}

/* instance.<name>(a, b) through vectorcall; new reference or NULL with an exception set. */
static PyObject *br_call2(PyObject *instance, PyObject *name, PyObject *a, PyObject *b)
{
    PyObject *args[3] = {instance, a, b};
    if (name == NULL) {
        return NULL;
    }
    return PyObject_VectorcallMethod(name, args, 3 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

/* The shape and strides of a one-dimensional view; the caller keeps it until the view is
 * released (the memoryview copies them, but its buffer record keeps pointers). */
typedef struct {
    Py_ssize_t shape;
    Py_ssize_t strides;
} BrDims;

/* A one-dimensional memoryview of a C array with item format `format` (a string literal: the
 * view refers to it), made in one step with no cast call; new reference. *base is NULL. */
static PyObject *br_view(const void *data, size_t count, size_t itemSize, const char *format, int writable,
                         PyObject **base, BrDims *dims)
{
    Py_buffer info;
    *base = NULL;
    dims->shape = (Py_ssize_t)count;
    dims->strides = (Py_ssize_t)itemSize;
    memset(&info, 0, sizeof info);
    info.buf = (void *)data;
    info.obj = NULL;
    info.len = (Py_ssize_t)(count * itemSize);
    info.itemsize = (Py_ssize_t)itemSize;
    info.readonly = !writable;
    info.ndim = 1;
    info.format = (char *)format;
    info.shape = &dims->shape;
    info.strides = &dims->strides;
    return PyMemoryView_FromBuffer(&info);
}

/* Release a view and its base after the call, so Python can no longer reach the host's memory. */
static void br_release_view(PyObject *view, PyObject *base)
{
    PyObject *objects[2] = {view, base};
    /* Keep the call's own exception, if any, across the release calls. */
#if PY_VERSION_HEX >= 0x030C0000
    PyObject *exc = PyErr_GetRaisedException();
#else
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
#endif
    for (int i = 0; i < 2; ++i) {
        if (objects[i] != NULL) {
            PyObject *name = br_name(&s_nameRelease, "release");
            PyObject *r = name != NULL ? PyObject_CallMethodNoArgs(objects[i], name) : NULL;
            Py_XDECREF(r);
            PyErr_Clear();
            Py_DECREF(objects[i]);
        }
    }
#if PY_VERSION_HEX >= 0x030C0000
    if (exc != NULL) {
        PyErr_SetRaisedException(exc);
    }
#else
    PyErr_Restore(type, value, tb);
#endif
}

/* instance.<name>(vrs, values) with both as memoryviews of the host's arrays (the runtime's
 * fast paths: values writable for a get), released after the call; the result (new
 * reference) or NULL with the exception set. */
static PyObject *br_call_views(DpsSlave *s, PyObject *name, const fmi2ValueReference vr[], size_t nvr,
                               const fmi2Real values[], int writable)
{
    PyObject *vrBase, *valBase = NULL, *r = NULL;
    BrDims vrDims, valDims;
    PyObject *vrs = br_view(vr, nvr, sizeof vr[0], "I", 0, &vrBase, &vrDims);
    PyObject *vals = vrs != NULL ? br_view(values, nvr, sizeof values[0], "d", writable, &valBase, &valDims) : NULL;
    if (vals != NULL) {
        r = br_call2(s->instance, name, vrs, vals);
        br_release_view(vals, valBase);
    }
    if (vrs != NULL) {
        br_release_view(vrs, vrBase);
    }
    return r;
}

static int br_has(PyObject *instance, const char *name)
{
    int has = PyObject_HasAttrString(instance, name);
    PyErr_Clear();
    return has;
}

/* Let go of the model object's io buffers (with the GIL held). */
static void br_io_release(DpsSlave *s)
{
    if (s->ioCap > 0) {
        PyBuffer_Release(&s->ioRefs);
        PyBuffer_Release(&s->ioValues);
        s->ioCap = 0;
    }
}

/* One buffer of io_buffers(): one-dimensional, C-contiguous, writable, items of `format` and
 * `size` bytes; 0 (and nothing held) otherwise. */
static int br_io_take(PyObject *array, Py_buffer *view, const char *format, Py_ssize_t size)
{
    if (PyObject_GetBuffer(array, view, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) != 0) {
        PyErr_Clear();
        return 0;
    }
    if (view->ndim != 1 || view->itemsize != size || view->format == NULL || strcmp(view->format, format) != 0) {
        PyBuffer_Release(view);
        return 0;
    }
    return 1;
}

/* Take the model object's io buffers when it offers both, of one length; else none (the calls
 * take their memoryview or list paths). */
static void br_io_attach(DpsSlave *s)
{
    PyObject *pair;
    br_io_release(s);
    if (!br_has(s->instance, "io_buffers") || !br_has(s->instance, "get_real_io") ||
        !br_has(s->instance, "set_real_io") || !br_has(s->instance, "set_real_input_derivatives_io")) {
        return;
    }
    pair = PyObject_CallMethod(s->instance, "io_buffers", NULL);
    if (pair != NULL && PyTuple_Check(pair) && PyTuple_GET_SIZE(pair) == 2) {
        if (br_io_take(PyTuple_GET_ITEM(pair, 0), &s->ioRefs, "I", (Py_ssize_t)sizeof(fmi2ValueReference))) {
            if (br_io_take(PyTuple_GET_ITEM(pair, 1), &s->ioValues, "d", (Py_ssize_t)sizeof(fmi2Real))) {
                if (s->ioRefs.shape[0] == s->ioValues.shape[0] && s->ioRefs.shape[0] > 0) {
                    s->ioCap = (size_t)s->ioRefs.shape[0];
                } else {
                    PyBuffer_Release(&s->ioValues);
                    PyBuffer_Release(&s->ioRefs);
                }
            } else {
                PyBuffer_Release(&s->ioRefs);
            }
        }
    }
    Py_XDECREF(pair);
    PyErr_Clear();
}

static void br_refresh_capabilities(DpsSlave *s)
{
    br_io_attach(s);
    s->getRealInto = br_has(s->instance, "get_real_into");
    s->setRealFrom = br_has(s->instance, "set_real_from");
    s->inputDerivatives = br_has(s->instance, "set_real_input_derivatives");
    s->inputDerivativesFrom = br_has(s->instance, "set_real_input_derivatives_from");
    s->outputDerivatives = br_has(s->instance, "get_real_output_derivatives");
}

/* A sequence result of length nvr as a fast sequence (new reference); NULL with an exception. */
static PyObject *br_result_sequence(PyObject *result, size_t nvr, const char *method)
{
    PyObject *seq = PySequence_Fast(result, "");
    if (seq == NULL) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s returned %.100s, not a sequence of values", method, Py_TYPE(result)->tp_name);
        return NULL;
    }
    if ((size_t)PySequence_Fast_GET_SIZE(seq) != nvr) {
        PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu value references", method,
                     PySequence_Fast_GET_SIZE(seq), nvr);
        Py_DECREF(seq);
        return NULL;
    }
    return seq;
}

/* ------------------------------------------------------------------------ */
/* Start-up.                                                                 */
/* ------------------------------------------------------------------------ */

static int br_status_failed(PyStatus status, const char *what, char *err, size_t errSize)
{
    if (!PyStatus_Exception(status)) {
        return 0;
    }
    snprintf(s_startError, sizeof s_startError, "starting the Python interpreter failed at %s: %s%s%s", what,
             status.func ? status.func : "", status.func ? ": " : "",
             status.err_msg ? status.err_msg : (PyStatus_IsExit(status) ? "it asked to exit" : "unknown error"));
    snprintf(err, errSize, "%s", s_startError);
    return 1;
}

static int br_start(const DpsStartOptions *options, char *err, size_t errSize)
{
    PyPreConfig preconfig;
    PyConfig config;
    PyStatus status;
    char program[PATH_MAX + 32];

    if (s_started == -1) {
        snprintf(err, errSize, "%s", s_startError);
        return -1;
    }
    if (Py_IsInitialized()) {
        s_started = 1; /* the host's interpreter, or one started by another copy of the FMU */
        return 0;
    }
    s_started = -1; /* until it worked: a half-started interpreter must not be started again */
    if (options->standalone) {
        PyPreConfig_InitIsolatedConfig(&preconfig);
    } else {
        PyPreConfig_InitPythonConfig(&preconfig);
    }
    status = Py_PreInitialize(&preconfig);
    if (br_status_failed(status, "pre-initialisation", err, errSize)) {
        return -1;
    }
    if (options->standalone) {
        /* No user site, no PYTHON* variables, no script folder: only what the FMU carries. */
        PyConfig_InitIsolatedConfig(&config);
    } else {
        PyConfig_InitPythonConfig(&config);
    }
    config.parse_argv = 0;
    config.install_signal_handlers = 0; /* the host owns SIGINT */
    if (options->standalone) {
        /* No site: sys.path is the FMU's search path exactly (no site-packages of the prefix, no
           .pth files), and nothing about the paths is printed on the host's stderr. */
        config.site_import = 0;
        config.pathconfig_warnings = 0;
    }
    if (options->home != NULL) {
        status = PyConfig_SetBytesString(&config, &config.home, options->home);
        if (br_status_failed(status, "setting its home", err, errSize)) {
            PyConfig_Clear(&config);
            return -1;
        }
        /* sys.executable: that Python's own, not whichever python3 comes first on PATH. A
           bundle has no executable: the name inside it keeps Python from searching PATH. */
        snprintf(program, sizeof program, "%s/bin/python%d.%d", options->home, PY_MAJOR_VERSION, PY_MINOR_VERSION);
        if (options->standalone || access(program, X_OK) == 0) {
            status = PyConfig_SetBytesString(&config, &config.program_name, program);
            if (br_status_failed(status, "setting its program name", err, errSize)) {
                PyConfig_Clear(&config);
                return -1;
            }
        }
    }
    if (options->standalone) {
        config.module_search_paths_set = 1;
        for (size_t i = 0; i < options->nPaths; ++i) {
            wchar_t *wide = Py_DecodeLocale(options->paths[i], NULL);
            if (wide == NULL) {
                snprintf(s_startError, sizeof s_startError, "the module search path %s cannot be decoded",
                         options->paths[i]);
                snprintf(err, errSize, "%s", s_startError);
                PyConfig_Clear(&config);
                return -1;
            }
            status = PyWideStringList_Append(&config.module_search_paths, wide);
            PyMem_RawFree(wide);
            if (br_status_failed(status, "setting its module search path", err, errSize)) {
                PyConfig_Clear(&config);
                return -1;
            }
        }
    }
    status = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (br_status_failed(status, "initialisation", err, errSize)) {
        return -1;
    }
    /* Never finalised; release the GIL so that any thread can take it with PyGILState_Ensure. */
    (void)PyEval_SaveThread();
    s_started = 1;
    return 0;
}

/* ------------------------------------------------------------------------ */
/* Instances.                                                                */
/* ------------------------------------------------------------------------ */

/* The first line of resources/slavemodule.txt (malloc'd), or NULL with a Python exception set. */
static char *br_module_name(const char *resources)
{
    size_t n = strlen(resources) + sizeof "/slavemodule.txt";
    char *path = malloc(n);
    char line[512];
    FILE *fh;
    char *name;

    if (path == NULL) {
        PyErr_NoMemory();
        return NULL;
    }
    snprintf(path, n, "%s/slavemodule.txt", resources);
    fh = fopen(path, "r");
    if (fh == NULL) {
        PyErr_Format(PyExc_FileNotFoundError, "%s is missing, so the model's module is unknown", path);
        free(path);
        return NULL;
    }
    if (fgets(line, sizeof line, fh) == NULL) {
        line[0] = '\0';
    }
    fclose(fh);
    line[strcspn(line, "\r\n")] = '\0';
    if (line[0] == '\0') {
        PyErr_Format(PyExc_ValueError, "%s names no module", path);
        free(path);
        return NULL;
    }
    free(path);
    name = strdup(line);
    if (name == NULL) {
        PyErr_NoMemory();
    }
    return name;
}

/* Is the object behind a weak reference still alive? */
static int br_weakly_alive(PyObject *ref)
{
#if PY_VERSION_HEX >= 0x030D0000
    PyObject *obj = NULL;
    int alive = PyWeakref_GetRef(ref, &obj) == 1;
    Py_XDECREF(obj);
    PyErr_Clear();
    return alive;
#else
    return PyWeakref_GetObject(ref) != Py_None;
#endif
}

/*
 * Drop our reference to a model object and make sure it is gone. A pythonfmu model is usually
 * its own reference cycle (its variables' getters close over it), so it outlives the last
 * reference until a full collection; collect then, or dead instances pile up between
 * collections and the heap's high-water mark grows with every instantiate/free cycle.
 * (PyGC_Collect does nothing when the host disabled the collector.)
 */
static void br_release_model(PyObject *instance)
{
    PyObject *ref = PyWeakref_NewRef(instance, NULL);
    if (ref == NULL) {
        PyErr_Clear();
    }
    Py_DECREF(instance);
    if (ref != NULL) {
        if (br_weakly_alive(ref)) {
            (void)PyGC_Collect();
        }
        Py_DECREF(ref);
    }
}

static void br_slave_free(DpsSlave *s)
{
    if (s->resources != NULL) {
        PyObject *r = br_helper_call("release_path", s->resources, NULL);
        Py_XDECREF(r);
        PyErr_Clear();
    }
    Py_CLEAR(s->cls);
    Py_CLEAR(s->kwargs);
    Py_CLEAR(s->resources);
    br_io_release(s);
    if (s->instance != NULL) {
        PyObject *instance = s->instance;
        s->instance = NULL;
        br_release_model(instance);
    }
}

static DpsSlave *br_instantiate(const DpsInstanceArgs *args)
{
    const char *call = "fmi2Instantiate";
    DpsSlave *s = calloc(1, sizeof *s);
    PyGILState_STATE gil;
    PyObject *name = NULL, *visible = NULL, *identifier = NULL, *moduleName = NULL, *empty = NULL;
    PyObject *r;
    char *module = NULL;
    int ok = 0;

    if (s == NULL) {
        args->log(args->logContext, fmi2Error, NULL, "fmi2Instantiate: out of memory");
        return NULL;
    }
    s->log = args->log;
    s->logContext = args->logContext;
    s->name = strdup(args->instanceName);
    if (s->name == NULL) {
        args->log(args->logContext, fmi2Error, NULL, "fmi2Instantiate: out of memory");
        free(s);
        return NULL;
    }
    if (!br_enter(s, call, &gil)) {
        free(s->name);
        free(s);
        return NULL;
    }
    /* Any bytes are a valid instance name: undecodable ones travel as lone surrogates. */
    name = PyUnicode_DecodeUTF8(args->instanceName, (Py_ssize_t)strlen(args->instanceName), "surrogateescape");
    s->resources = name != NULL ? PyUnicode_DecodeFSDefault(args->resources) : NULL;
    if (s->resources == NULL) {
        goto done;
    }
    r = br_helper_call("acquire_path", s->resources, NULL);
    if (r == NULL) {
        Py_CLEAR(s->resources); /* not acquired: nothing to release */
        goto done;
    }
    Py_DECREF(r);
    module = br_module_name(args->resources);
    if (module == NULL) {
        goto done;
    }
    moduleName = PyUnicode_FromString(module);
    identifier = moduleName != NULL ? PyUnicode_DecodeFSDefault(args->modelIdentifier) : NULL;
    if (identifier == NULL) {
        goto done;
    }
    s->cls = br_helper_call("find_class", moduleName, identifier);
    if (s->cls == NULL) {
        goto done;
    }
    visible = PyBool_FromLong(args->visible);
    s->kwargs = Py_BuildValue("{sOsOsO}", "instance_name", name, "resources", s->resources, "visible", visible);
    empty = s->kwargs != NULL ? PyTuple_New(0) : NULL;
    if (empty == NULL) {
        goto done;
    }
    s->instance = PyObject_Call(s->cls, empty, s->kwargs);
    if (s->instance == NULL) {
        goto done;
    }
    br_refresh_capabilities(s);
    ok = 1;

done:
    Py_XDECREF(empty);
    Py_XDECREF(visible);
    Py_XDECREF(identifier);
    Py_XDECREF(moduleName);
    Py_XDECREF(name);
    free(module);
    if (!ok) {
        PyObject *exc = br_take_exception();
        br_drain(s);
        br_report(s, call, exc);
        br_slave_free(s);
        PyGILState_Release(gil);
        free(s->name);
        free(s);
        return NULL;
    }
    br_drain(s);
    PyGILState_Release(gil);
    return s;
}

static void br_free_instance(DpsSlave *s)
{
    if (s == NULL) {
        return;
    }
    if (br_alive()) {
        PyGILState_STATE gil = PyGILState_Ensure();
        br_slave_free(s);
        PyGILState_Release(gil);
    } /* else the host's Python is gone, and so are the objects: leave them */
    free(s->name);
    free(s);
}

static fmi2Status br_reset(DpsSlave *s)
{
    const char *call = "fmi2Reset";
    PyGILState_STATE gil;
    PyObject *empty, *fresh = NULL;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    /* A new object with the same arguments; the old one stays if that fails. */
    empty = PyTuple_New(0);
    if (empty != NULL) {
        fresh = PyObject_Call(s->cls, empty, s->kwargs);
        Py_DECREF(empty);
    }
    if (fresh != NULL) {
        PyObject *old = s->instance;
        br_drain(s); /* the old object's last messages */
        s->instance = fresh;
        br_release_model(old);
        br_refresh_capabilities(s);
    }
    return br_leave(s, call, fresh != NULL, gil);
}

/* instance.<method>() with no arguments and no result. */
static fmi2Status br_call0(DpsSlave *s, const char *call, const char *method)
{
    PyGILState_STATE gil;
    PyObject *r;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = PyObject_CallMethod(s->instance, method, NULL);
    Py_XDECREF(r);
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_setup_experiment(DpsSlave *s, int toleranceDefined, double tolerance, double startTime,
                                      int stopTimeDefined, double stopTime)
{
    const char *call = "fmi2SetupExperiment";
    PyGILState_STATE gil;
    PyObject *stop, *tol, *r = NULL;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : Py_NewRef(Py_None);
    tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : Py_NewRef(Py_None);
    if (stop != NULL && tol != NULL) {
        r = PyObject_CallMethod(s->instance, "setup_experiment", "dOO", startTime, stop, tol);
    }
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    Py_XDECREF(r);
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_enter_init(DpsSlave *s)
{
    return br_call0(s, "fmi2EnterInitializationMode", "enter_initialization_mode");
}

static fmi2Status br_exit_init(DpsSlave *s)
{
    return br_call0(s, "fmi2ExitInitializationMode", "exit_initialization_mode");
}

static fmi2Status br_terminate(DpsSlave *s)
{
    return br_call0(s, "fmi2Terminate", "terminate");
}

static fmi2Status br_do_step(DpsSlave *s, double currentTime, double stepSize)
{
    const char *call = "fmi2DoStep";
    PyGILState_STATE gil;
    PyObject *r;
    int truth = -1;
    fmi2Status status;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = PyObject_CallMethod(s->instance, "do_step", "dd", currentTime, stepSize);
    if (r != NULL) {
        truth = PyObject_IsTrue(r);
        Py_DECREF(r);
    }
    status = br_leave(s, call, truth >= 0, gil);
    /* do_step returned False: fmi2Discard, as pythonfmu (the gateway adds any logged error). */
    return status == fmi2OK && truth == 0 ? fmi2Discard : status;
}

/* ------------------------------------------------------------------------ */
/* Values.                                                                   */
/* ------------------------------------------------------------------------ */

static fmi2Status br_get_real(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    const char *call = "fmi2GetReal";
    PyGILState_STATE gil;
    int ok = 0;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    if (s->ioCap > 0 && nvr <= s->ioCap) {
        /* Through the model's own buffers: the references in, the values out. */
        PyObject *r;
        br_copy(s->ioRefs.buf, vr, nvr, sizeof vr[0]);
        r = br_call_n(s->instance, br_name(&s_nameGetRealIo, "get_real_io"), nvr);
        ok = r != NULL;
        if (ok) {
            br_copy(value, s->ioValues.buf, nvr, sizeof value[0]);
        }
        Py_XDECREF(r);
    } else if (s->getRealInto) {
        PyObject *r = br_call_views(s, br_name(&s_nameGetRealInto, "get_real_into"), vr, nvr, value, 1);
        ok = r != NULL;
        Py_XDECREF(r);
    } else {
        PyObject *vrs = br_vr_list(vr, nvr);
        PyObject *r = vrs != NULL ? PyObject_CallMethod(s->instance, "get_real", "(O)", vrs) : NULL;
        PyObject *seq = r != NULL ? br_result_sequence(r, nvr, "get_real") : NULL;
        if (seq != NULL) {
            ok = 1;
            for (size_t i = 0; i < nvr; ++i) {
                double v = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i));
                if (v == -1.0 && PyErr_Occurred()) {
                    ok = 0;
                    break;
                }
                value[i] = v;
            }
        }
        Py_XDECREF(seq);
        Py_XDECREF(r);
        Py_XDECREF(vrs);
    }
    return br_leave(s, call, ok, gil);
}

/* A new list of the values as Python ints made by box (PyLong_FromLong, or PyBool_FromLong for
 * fmi2Boolean, which is an int too); NULL with the exception set. */
static PyObject *br_int_list(const fmi2Integer values[], size_t n, PyObject *(*box)(long))
{
    PyObject *list = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; list != NULL && i < n; ++i) {
        PyObject *item = box(values[i]);
        if (item == NULL) {
            Py_CLEAR(list);
        } else {
            PyList_SET_ITEM(list, (Py_ssize_t)i, item);
        }
    }
    return list;
}

/* A new list of the values as Python floats; NULL with the exception set. */
static PyObject *br_real_list(const fmi2Real values[], size_t n)
{
    PyObject *list = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; list != NULL && i < n; ++i) {
        PyObject *item = PyFloat_FromDouble(values[i]);
        if (item == NULL) {
            Py_CLEAR(list);
        } else {
            PyList_SET_ITEM(list, (Py_ssize_t)i, item);
        }
    }
    return list;
}

/* instance.<method>(vrs, vals) with the GIL held; takes vals (a new reference, or NULL after a
 * failure, when nothing is called). Returns the result (new reference) or NULL. */
static PyObject *br_set_list(DpsSlave *s, const char *method, const fmi2ValueReference vr[], size_t nvr,
                             PyObject *vals)
{
    PyObject *vrs = vals != NULL ? br_vr_list(vr, nvr) : NULL;
    PyObject *r = vrs != NULL ? PyObject_CallMethod(s->instance, method, "OO", vrs, vals) : NULL;
    Py_XDECREF(vrs);
    Py_XDECREF(vals);
    return r;
}

static fmi2Status br_set_real(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    const char *call = "fmi2SetReal";
    PyGILState_STATE gil;
    PyObject *r = NULL;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    if (s->ioCap > 0 && nvr <= s->ioCap) {
        br_copy(s->ioRefs.buf, vr, nvr, sizeof vr[0]);
        br_copy(s->ioValues.buf, value, nvr, sizeof value[0]);
        r = br_call_n(s->instance, br_name(&s_nameSetRealIo, "set_real_io"), nvr);
    } else if (s->setRealFrom) {
        r = br_call_views(s, br_name(&s_nameSetRealFrom, "set_real_from"), vr, nvr, value, 0);
    } else {
        r = br_set_list(s, "set_real", vr, nvr, br_real_list(value, nvr));
    }
    Py_XDECREF(r);
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_get_integer(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    const char *call = "fmi2GetInteger";
    PyGILState_STATE gil;
    PyObject *vrs, *r, *seq;
    int ok = 0;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    vrs = br_vr_list(vr, nvr);
    r = vrs != NULL ? PyObject_CallMethod(s->instance, "get_integer", "(O)", vrs) : NULL;
    seq = r != NULL ? br_result_sequence(r, nvr, "get_integer") : NULL;
    if (seq != NULL) {
        ok = 1;
        for (size_t i = 0; i < nvr; ++i) {
            long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i));
            if (v == -1 && PyErr_Occurred()) {
                ok = 0;
                break;
            }
            if (v < INT_MIN || v > INT_MAX) {
                PyErr_Format(PyExc_OverflowError, "get_integer: %ld (value reference %u) does not fit fmi2Integer",
                             v, vr[i]);
                ok = 0;
                break;
            }
            value[i] = (fmi2Integer)v;
        }
    }
    Py_XDECREF(seq);
    Py_XDECREF(r);
    Py_XDECREF(vrs);
    return br_leave(s, call, ok, gil);
}

static fmi2Status br_set_integer(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    const char *call = "fmi2SetInteger";
    PyGILState_STATE gil;
    PyObject *r;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = br_set_list(s, "set_integer", vr, nvr, br_int_list(value, nvr, PyLong_FromLong));
    Py_XDECREF(r);
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_get_boolean(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    const char *call = "fmi2GetBoolean";
    PyGILState_STATE gil;
    PyObject *vrs, *r, *seq;
    int ok = 0;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    vrs = br_vr_list(vr, nvr);
    r = vrs != NULL ? PyObject_CallMethod(s->instance, "get_boolean", "(O)", vrs) : NULL;
    seq = r != NULL ? br_result_sequence(r, nvr, "get_boolean") : NULL;
    if (seq != NULL) {
        ok = 1;
        for (size_t i = 0; i < nvr; ++i) {
            int truth = PyObject_IsTrue(PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i));
            if (truth < 0) {
                ok = 0;
                break;
            }
            value[i] = truth ? fmi2True : fmi2False;
        }
    }
    Py_XDECREF(seq);
    Py_XDECREF(r);
    Py_XDECREF(vrs);
    return br_leave(s, call, ok, gil);
}

static fmi2Status br_set_boolean(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    const char *call = "fmi2SetBoolean";
    PyGILState_STATE gil;
    PyObject *r;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = br_set_list(s, "set_boolean", vr, nvr, br_int_list(value, nvr, PyBool_FromLong));
    Py_XDECREF(r);
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_get_string(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, fmi2String value[],
                                char **block)
{
    const char *call = "fmi2GetString";
    PyGILState_STATE gil;
    PyObject *vrs, *r, *seq;
    int ok = 0;
    *block = NULL;
    for (size_t i = 0; i < nvr; ++i) {
        value[i] = "";
    }
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    vrs = br_vr_list(vr, nvr);
    r = vrs != NULL ? PyObject_CallMethod(s->instance, "get_string", "(O)", vrs) : NULL;
    seq = r != NULL ? br_result_sequence(r, nvr, "get_string") : NULL;
    if (seq != NULL) {
        size_t total = 0;
        ok = 1;
        /* Pass 1: check every value and size the block. */
        for (size_t i = 0; ok && i < nvr; ++i) {
            PyObject *item = PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i);
            Py_ssize_t n;
            const char *text;
            if (!PyUnicode_Check(item)) {
                PyErr_Format(PyExc_TypeError, "get_string returned %.100s for value reference %u, not a str",
                             Py_TYPE(item)->tp_name, vr[i]);
                ok = 0;
                break;
            }
            text = PyUnicode_AsUTF8AndSize(item, &n);
            if (text == NULL) {
                ok = 0;
                break;
            }
            if (memchr(text, '\0', (size_t)n) != NULL) {
                PyErr_Format(PyExc_ValueError, "the string of value reference %u contains a NUL character", vr[i]);
                ok = 0;
                break;
            }
            total += (size_t)n + 1;
        }
        if (ok) {
            char *out = malloc(total > 0 ? total : 1);
            size_t used = 0;
            if (out == NULL) {
                PyErr_NoMemory();
                ok = 0;
            } else {
                for (size_t i = 0; i < nvr; ++i) {
                    Py_ssize_t n;
                    const char *text = PyUnicode_AsUTF8AndSize(PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i), &n);
                    memcpy(out + used, text, (size_t)n + 1);
                    value[i] = out + used;
                    used += (size_t)n + 1;
                }
                *block = out;
            }
        }
    }
    Py_XDECREF(seq);
    Py_XDECREF(r);
    Py_XDECREF(vrs);
    return br_leave(s, call, ok, gil);
}

static fmi2Status br_set_string(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    const char *call = "fmi2SetString";
    PyGILState_STATE gil;
    PyObject *vrs, *vals, *r = NULL;
    int built;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    vrs = br_vr_list(vr, nvr);
    vals = vrs != NULL ? PyList_New((Py_ssize_t)nvr) : NULL;
    built = vals != NULL;
    for (size_t i = 0; built && i < nvr; ++i) {
        PyObject *item;
        if (value[i] == NULL) {
            PyErr_Format(PyExc_ValueError, "value[%zu] (value reference %u) is NULL, not a string", i, vr[i]);
            built = 0;
            break;
        }
        item = PyUnicode_DecodeUTF8(value[i], (Py_ssize_t)strlen(value[i]), "strict");
        if (item == NULL) {
            PyErr_Clear();
            PyErr_Format(PyExc_UnicodeError, "value[%zu] (value reference %u) is not valid UTF-8 (FMI 2.0 strings are UTF-8)",
                         i, vr[i]);
            built = 0;
            break;
        }
        PyList_SET_ITEM(vals, (Py_ssize_t)i, item);
    }
    if (built) {
        r = PyObject_CallMethod(s->instance, "set_string", "OO", vrs, vals);
    }
    Py_XDECREF(r);
    Py_XDECREF(vals);
    Py_XDECREF(vrs);
    return br_leave(s, call, r != NULL, gil);
}

/* ------------------------------------------------------------------------ */
/* FMU state.                                                                */
/* ------------------------------------------------------------------------ */

static fmi2Status br_get_state(DpsSlave *s, void **state)
{
    const char *call = "fmi2GetFMUstate";
    PyGILState_STATE gil;
    PyObject *r;
    *state = NULL;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = PyObject_CallMethod(s->instance, "_get_fmu_state", NULL);
    *state = r; /* the gateway's record owns this reference */
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_set_state(DpsSlave *s, void *state)
{
    const char *call = "fmi2SetFMUstate";
    PyGILState_STATE gil;
    PyObject *r;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = PyObject_CallMethod(s->instance, "_set_fmu_state", "(O)", (PyObject *)state);
    Py_XDECREF(r);
    return br_leave(s, call, r != NULL, gil);
}

static void br_free_state(void *state)
{
    if (state != NULL && br_alive()) {
        PyGILState_STATE gil = PyGILState_Ensure();
        Py_DECREF((PyObject *)state);
        PyGILState_Release(gil);
    }
}

static fmi2Status br_serialize_state(DpsSlave *s, void *state, unsigned char **bytes, size_t *size)
{
    const char *call = "fmi2SerializeFMUstate";
    PyGILState_STATE gil;
    PyObject *r;
    int ok = 0;
    *bytes = NULL;
    *size = 0;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    r = PyObject_CallMethod(s->instance, "_fmu_state_to_bytes", "(O)", (PyObject *)state);
    if (r != NULL) {
        Py_buffer view;
        if (PyObject_GetBuffer(r, &view, PyBUF_SIMPLE) == 0) {
            *bytes = malloc(view.len > 0 ? (size_t)view.len : 1);
            if (*bytes == NULL) {
                PyErr_NoMemory();
            } else {
                memcpy(*bytes, view.buf, (size_t)view.len);
                *size = (size_t)view.len;
                ok = 1;
            }
            PyBuffer_Release(&view);
        } else {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "_fmu_state_to_bytes returned %.100s, not bytes", Py_TYPE(r)->tp_name);
        }
        Py_DECREF(r);
    }
    return br_leave(s, call, ok, gil);
}

static fmi2Status br_deserialize_state(DpsSlave *s, const unsigned char *bytes, size_t size, void **state)
{
    const char *call = "fmi2DeSerializeFMUstate";
    PyGILState_STATE gil;
    PyObject *data, *r = NULL;
    *state = NULL;
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    data = PyBytes_FromStringAndSize((const char *)bytes, (Py_ssize_t)size);
    if (data != NULL) {
        r = PyObject_CallMethod(s->instance, "_fmu_state_from_bytes", "(O)", data);
        Py_DECREF(data);
    }
    *state = r;
    return br_leave(s, call, r != NULL, gil);
}

/* ------------------------------------------------------------------------ */
/* Derivatives.                                                              */
/* ------------------------------------------------------------------------ */

static fmi2Status br_set_input_derivatives(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr,
                                           const fmi2Integer order[], const fmi2Real value[])
{
    const char *call = "fmi2SetRealInputDerivatives";
    PyGILState_STATE gil;
    PyObject *vrs, *orders, *vals, *r = NULL;
    if (!s->inputDerivatives) {
        br_log(s, fmi2Error, call, "this model does not accept input derivatives (it has no set_real_input_derivatives)");
        return fmi2Error;
    }
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    if (s->inputDerivativesFrom || s->ioCap > 0) {
        /* First derivatives only (the usual call): through the model's own buffers, or the
         * host's arrays as views; no lists. Any other order takes the general path, whose
         * method names it. */
        size_t i = 0;
        while (i < nvr && order[i] == 1) {
            ++i;
        }
        if (i == nvr && s->ioCap > 0 && nvr <= s->ioCap) {
            br_copy(s->ioRefs.buf, vr, nvr, sizeof vr[0]);
            br_copy(s->ioValues.buf, value, nvr, sizeof value[0]);
            r = br_call_n(s->instance, br_name(&s_nameSetRatesIo, "set_real_input_derivatives_io"), nvr);
            Py_XDECREF(r);
            return br_leave(s, call, r != NULL, gil);
        }
        if (i == nvr && s->inputDerivativesFrom) {
            r = br_call_views(s, br_name(&s_nameSetRatesFrom, "set_real_input_derivatives_from"), vr, nvr,
                              value, 0);
            Py_XDECREF(r);
            return br_leave(s, call, r != NULL, gil);
        }
    }
    vrs = br_vr_list(vr, nvr);
    orders = vrs != NULL ? br_int_list(order, nvr, PyLong_FromLong) : NULL;
    vals = orders != NULL ? br_real_list(value, nvr) : NULL;
    if (vals != NULL) {
        r = PyObject_CallMethod(s->instance, "set_real_input_derivatives", "OOO", vrs, orders, vals);
    }
    Py_XDECREF(r);
    Py_XDECREF(vals);
    Py_XDECREF(orders);
    Py_XDECREF(vrs);
    return br_leave(s, call, r != NULL, gil);
}

static fmi2Status br_get_output_derivatives(DpsSlave *s, const fmi2ValueReference vr[], size_t nvr,
                                            const fmi2Integer order[], fmi2Real value[])
{
    const char *call = "fmi2GetRealOutputDerivatives";
    PyGILState_STATE gil;
    PyObject *vrs, *orders, *r = NULL, *seq = NULL;
    int ok = 0;
    if (!s->outputDerivatives) {
        br_log(s, fmi2Error, call, "not supported: this model provides no output derivatives");
        return fmi2Error;
    }
    if (!br_enter(s, call, &gil)) {
        return fmi2Error;
    }
    vrs = br_vr_list(vr, nvr);
    orders = vrs != NULL ? br_int_list(order, nvr, PyLong_FromLong) : NULL;
    if (orders != NULL) {
        r = PyObject_CallMethod(s->instance, "get_real_output_derivatives", "OO", vrs, orders);
    }
    seq = r != NULL ? br_result_sequence(r, nvr, "get_real_output_derivatives") : NULL;
    if (seq != NULL) {
        ok = 1;
        for (size_t i = 0; i < nvr; ++i) {
            double v = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i));
            if (v == -1.0 && PyErr_Occurred()) {
                ok = 0;
                break;
            }
            value[i] = v;
        }
    }
    Py_XDECREF(seq);
    Py_XDECREF(r);
    Py_XDECREF(orders);
    Py_XDECREF(vrs);
    return br_leave(s, call, ok, gil);
}

/* ------------------------------------------------------------------------ */
/* The one export.                                                           */
/* ------------------------------------------------------------------------ */

static const DpsBridgeApi br_api = {
    .abi = DPS_BRIDGE_ABI,
    .pythonVersion = PY_VERSION_HEX,
    .start = br_start,
    .instantiate = br_instantiate,
    .freeInstance = br_free_instance,
    .reset = br_reset,
    .setupExperiment = br_setup_experiment,
    .enterInitializationMode = br_enter_init,
    .exitInitializationMode = br_exit_init,
    .terminate = br_terminate,
    .doStep = br_do_step,
    .getReal = br_get_real,
    .setReal = br_set_real,
    .getInteger = br_get_integer,
    .setInteger = br_set_integer,
    .getBoolean = br_get_boolean,
    .setBoolean = br_set_boolean,
    .getString = br_get_string,
    .setString = br_set_string,
    .getState = br_get_state,
    .setState = br_set_state,
    .freeState = br_free_state,
    .serializeState = br_serialize_state,
    .deserializeState = br_deserialize_state,
    .setRealInputDerivatives = br_set_input_derivatives,
    .getRealOutputDerivatives = br_get_output_derivatives,
};

BR_EXPORT const DpsBridgeApi *dps_bridge_api(void)
{
    return &br_api;
}
