/*
 * fmi_script: a C host (no Python in the process) that runs FMI calls named on its command
 * line against an extracted FMU, for the tests of the FMU runtime's start-up in C hosts.
 *
 *   fmi_script UNZIP_DIR MODEL_IDENTIFIER GUID COMMAND...
 *
 * Commands (each prints "<command> -> <status>" and, for getters, " = <value>"):
 *   inst NAME         fmi2Instantiate (prints "inst -> NULL" when it fails)
 *   setup | enter | exit | term | reset | free
 *   step T H          fmi2DoStep(T, H)
 *   getr VR | geti VR | gets VR
 *   setr VR X | seti VR N | sets VR TEXT
 * Log messages are printed as "LOG <status> <message>"; a command that needs an instance when
 * there is none prints "<command> -> skipped (no instance)". Exits 0, or 2 on a usage error.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void log_message(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    char text[16384];
    va_list args;
    (void)env;
    (void)instance;
    (void)category;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    printf("LOG %d %s\n", (int)status, text);
    fflush(stdout);
}

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (p == NULL) {
        fprintf(stderr, "fmi_script: symbol %s missing: %s\n", name, dlerror());
        exit(2);
    }
    return p;
}

#define FN(type, name) type *name##_ = NULL; memcpy(&name##_, &(void *){sym(lib, #name)}, sizeof name##_)

int main(int argc, char **argv)
{
    char so[8192];
    char uri[8192];
    void *lib;
    fmi2Component c = NULL;
    fmi2CallbackFunctions callbacks = {log_message, calloc, free, NULL, NULL};

    if (argc < 4) {
        fprintf(stderr, "usage: fmi_script UNZIP_DIR MODEL_IDENTIFIER GUID COMMAND...\n");
        return 2;
    }
    snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "fmi_script: dlopen failed: %s\n", dlerror());
        return 2;
    }
    FN(fmi2InstantiateTYPE, fmi2Instantiate);
    FN(fmi2FreeInstanceTYPE, fmi2FreeInstance);
    FN(fmi2SetupExperimentTYPE, fmi2SetupExperiment);
    FN(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode);
    FN(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode);
    FN(fmi2TerminateTYPE, fmi2Terminate);
    FN(fmi2ResetTYPE, fmi2Reset);
    FN(fmi2DoStepTYPE, fmi2DoStep);
    FN(fmi2GetRealTYPE, fmi2GetReal);
    FN(fmi2SetRealTYPE, fmi2SetReal);
    FN(fmi2GetIntegerTYPE, fmi2GetInteger);
    FN(fmi2SetIntegerTYPE, fmi2SetInteger);
    FN(fmi2GetStringTYPE, fmi2GetString);
    FN(fmi2SetStringTYPE, fmi2SetString);

    for (int i = 4; i < argc; ++i) {
        const char *cmd = argv[i];
        const char *a = i + 1 < argc ? argv[i + 1] : "";
        const char *b = i + 2 < argc ? argv[i + 2] : "";
        fmi2Status s = fmi2OK;
        if (strcmp(cmd, "inst") == 0) {
            c = fmi2Instantiate_(a, fmi2CoSimulation, argv[3], uri, &callbacks, fmi2False, fmi2True);
            printf("inst -> %s\n", c ? "OK" : "NULL");
            i += 1;
            continue;
        }
        if (c == NULL) {
            printf("%s -> skipped (no instance)\n", cmd);
            continue;
        }
        if (strcmp(cmd, "setup") == 0) {
            s = fmi2SetupExperiment_(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        } else if (strcmp(cmd, "enter") == 0) {
            s = fmi2EnterInitializationMode_(c);
        } else if (strcmp(cmd, "exit") == 0) {
            s = fmi2ExitInitializationMode_(c);
        } else if (strcmp(cmd, "term") == 0) {
            s = fmi2Terminate_(c);
        } else if (strcmp(cmd, "reset") == 0) {
            s = fmi2Reset_(c);
        } else if (strcmp(cmd, "free") == 0) {
            fmi2FreeInstance_(c);
            printf("free -> done\n");
            c = NULL;
            continue;
        } else if (strcmp(cmd, "step") == 0) {
            s = fmi2DoStep_(c, strtod(a, NULL), strtod(b, NULL), fmi2True);
            i += 2;
        } else if (strcmp(cmd, "getr") == 0 || strcmp(cmd, "geti") == 0 || strcmp(cmd, "gets") == 0) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(a, NULL, 10);
            i += 1;
            if (cmd[3] == 'r') {
                fmi2Real v = 0;
                s = fmi2GetReal_(c, &vr, 1, &v);
                printf("%s %s -> %d = %.17g\n", cmd, a, (int)s, v);
            } else if (cmd[3] == 'i') {
                fmi2Integer v = 0;
                s = fmi2GetInteger_(c, &vr, 1, &v);
                printf("%s %s -> %d = %d\n", cmd, a, (int)s, (int)v);
            } else {
                fmi2String v = NULL;
                s = fmi2GetString_(c, &vr, 1, &v);
                printf("%s %s -> %d = %s\n", cmd, a, (int)s, v ? v : "(null)");
            }
            fflush(stdout);
            continue;
        } else if (strcmp(cmd, "setr") == 0 || strcmp(cmd, "seti") == 0 || strcmp(cmd, "sets") == 0) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(a, NULL, 10);
            i += 2;
            if (cmd[3] == 'r') {
                fmi2Real v = strtod(b, NULL);
                s = fmi2SetReal_(c, &vr, 1, &v);
            } else if (cmd[3] == 'i') {
                fmi2Integer v = (fmi2Integer)strtol(b, NULL, 10);
                s = fmi2SetInteger_(c, &vr, 1, &v);
            } else {
                fmi2String v = b;
                s = fmi2SetString_(c, &vr, 1, &v);
            }
        } else {
            fprintf(stderr, "fmi_script: unknown command %s\n", cmd);
            return 2;
        }
        printf("%s -> %d\n", cmd, (int)s);
        fflush(stdout);
    }
    return 0;
}
