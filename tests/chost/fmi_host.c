/*
 * A minimal FMI 2.0 co-simulation host in C, used by the tests to show that the FMUs run in a
 * process where no Python runs: it unzips each FMU (the unzip program, run with fork/execvp and
 * no shell, so no path is ever interpreted as a command), dlopens its binary
 * with RTLD_LOCAL as FMIL, OMSimulator and libcosim do, and runs the full call sequence with a
 * Gauss-Seidel master like the project's (no input derivatives), checking every status.
 *
 * It reads a plan written by the test (one directive per line):
 *   fmu NAME FMU_PATH UNZIP_DIR MODEL_IDENTIFIER GUID
 *   param NAME VR r|i|s VALUE...        (set in initialisation mode)
 *   link GROUP SRC VR DST VR            (GROUP: positions, sensing, actuation)
 *   record COLUMN NAME VR
 *   run START STOP STEP
 *   out CSV_PATH
 *   maps PATH                           (optional: a copy of /proc/self/maps after the run,
 *                                        before the instances are freed)
 *   first NAME                          (optional: instantiate NAME first; default plant)
 * FMU NAMEs must be "plant" and "agents".
 */
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MAXN 512

typedef struct {
    char name[4096];
    char path[4096];
    char dir[4096];
    char mi[4096];
    char guid[4096];
    void *lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInit;
    fmi2ExitInitializationModeTYPE *exitInit;
    fmi2TerminateTYPE *terminate;
    fmi2DoStepTYPE *doStep;
    fmi2GetRealTYPE *getReal;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetStringTYPE *setString;
    fmi2GetVersionTYPE *getVersion;
    fmi2GetTypesPlatformTYPE *getTypesPlatform;
} Fmu;

typedef struct { int fmu; unsigned vr; char type; char value[1024]; } Param;
typedef struct { int group; int src; unsigned srcVr; int dst; unsigned dstVr; } Link;
typedef struct { char column[4096]; int fmu; unsigned vr; } Record;

static Fmu fmus[2];
static Param params[MAXN];
static Link links[MAXN];
static Record records[MAXN];
static int nParams, nLinks, nRecords;

static void die(const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    fprintf(stderr, "fmi_host: ");
    vfprintf(stderr, fmt, args);
    fprintf(stderr, "\n");
    va_end(args);
    exit(2);
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    char text[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    fprintf(stderr, "[%s] %s (%s): %s\n", instance, category ? category : "", status == fmi2OK ? "ok"
            : status == fmi2Warning ? "warning" : status == fmi2Error ? "error" : "fatal", text);
}

static void check(fmi2Status s, const Fmu *f, const char *call)
{
    if (s > fmi2Warning) {
        die("%s: %s returned status %d", f->name, call, (int)s);
    }
}

static int fmuIndex(const char *name)
{
    if (strcmp(name, "plant") == 0) return 0;
    if (strcmp(name, "agents") == 0) return 1;
    die("unknown FMU name '%s'", name);
    return -1;
}

static int groupIndex(const char *name)
{
    if (strcmp(name, "positions") == 0) return 0;
    if (strcmp(name, "sensing") == 0) return 1;
    if (strcmp(name, "actuation") == 0) return 2;
    die("unknown link group '%s'", name);
    return -1;
}

static void *sym(Fmu *f, const char *name)
{
    void *p = dlsym(f->lib, name);
    if (p == NULL) die("%s: symbol %s missing: %s", f->name, name, dlerror());
    return p;
}

/* unzip -q -o ARCHIVE -d DIR as a child process: the paths are arguments, never shell text.
 * "--" is not needed: unzip takes the archive as the first operand after its options. */
static void unzip(const Fmu *f)
{
    char *const argv[] = {"unzip", "-q", "-o", (char *)f->path, "-d", (char *)f->dir, NULL};
    int status = 0;
    pid_t pid = fork();
    if (pid < 0) die("%s: fork failed: %s", f->name, strerror(errno));
    if (pid == 0) {
        execvp(argv[0], argv);
        fprintf(stderr, "fmi_host: cannot run unzip: %s\n", strerror(errno));
        _exit(127);
    }
    while (waitpid(pid, &status, 0) < 0) {
        if (errno != EINTR) die("%s: waitpid failed: %s", f->name, strerror(errno));
    }
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
        die("%s: unzip of '%s' into '%s' failed (status %d)", f->name, f->path, f->dir, status);
}

static void load(Fmu *f)
{
    char so[8192];
    unzip(f);
    snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", f->dir, f->mi);
    f->lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (f->lib == NULL) die("%s: dlopen failed: %s", f->name, dlerror());
#define GET(field, name) memcpy(&f->field, &(void *){sym(f, name)}, sizeof f->field)
    GET(instantiate, "fmi2Instantiate");
    GET(freeInstance, "fmi2FreeInstance");
    GET(setupExperiment, "fmi2SetupExperiment");
    GET(enterInit, "fmi2EnterInitializationMode");
    GET(exitInit, "fmi2ExitInitializationMode");
    GET(terminate, "fmi2Terminate");
    GET(doStep, "fmi2DoStep");
    GET(getReal, "fmi2GetReal");
    GET(setReal, "fmi2SetReal");
    GET(setInteger, "fmi2SetInteger");
    GET(setString, "fmi2SetString");
    GET(getVersion, "fmi2GetVersion");
    GET(getTypesPlatform, "fmi2GetTypesPlatform");
#undef GET
    if (strcmp(f->getVersion(), "2.0") != 0) die("%s: fmi2GetVersion is '%s'", f->name, f->getVersion());
    if (strcmp(f->getTypesPlatform(), "default") != 0) die("%s: types platform '%s'", f->name, f->getTypesPlatform());
}

static void transfer(int group)
{
    for (int i = 0; i < nLinks; ++i) {
        if (links[i].group != group) continue;
        fmi2Real v;
        Fmu *src = &fmus[links[i].src];
        Fmu *dst = &fmus[links[i].dst];
        check(src->getReal(src->c, &links[i].srcVr, 1, &v), src, "fmi2GetReal");
        check(dst->setReal(dst->c, &links[i].dstVr, 1, &v), dst, "fmi2SetReal");
    }
}

static void exchange(void)
{
    transfer(0);
    transfer(1);
    transfer(2);
}

static void record(FILE *out, double t)
{
    fprintf(out, "%.17g", t);
    for (int i = 0; i < nRecords; ++i) {
        fmi2Real v;
        Fmu *f = &fmus[records[i].fmu];
        check(f->getReal(f->c, &records[i].vr, 1, &v), f, "fmi2GetReal");
        fprintf(out, ",%.17g", v);
    }
    fprintf(out, "\n");
}

int main(int argc, char **argv)
{
    if (argc != 2) die("usage: fmi_host PLAN");
    FILE *plan = fopen(argv[1], "r");
    if (plan == NULL) die("cannot open plan %s", argv[1]);
    char line[8192], a[4096], b[4096], c[4096], d[4096], e[4096];
    double start = 0, stop = 0, step = 0;
    char outPath[4096] = "";
    char mapsPath[4096] = "";
    int first = 0;
    while (fgets(line, sizeof line, plan) != NULL) {
        line[strcspn(line, "\n")] = '\0';
        if (sscanf(line, "fmu %31s %4095s %4095s %255s %255s", a, b, c, d, e) == 5) {
            Fmu *f = &fmus[fmuIndex(a)];
            snprintf(f->name, sizeof f->name, "%s", a);
            snprintf(f->path, sizeof f->path, "%s", b);
            snprintf(f->dir, sizeof f->dir, "%s", c);
            snprintf(f->mi, sizeof f->mi, "%s", d);
            snprintf(f->guid, sizeof f->guid, "%s", e);
        } else if (strncmp(line, "param ", 6) == 0) {
            Param *p = &params[nParams++];
            int used = 0;
            char type;
            if (sscanf(line, "param %31s %u %c %n", a, &p->vr, &type, &used) < 3) die("bad line: %s", line);
            p->fmu = fmuIndex(a);
            p->type = type;
            snprintf(p->value, sizeof p->value, "%s", line + used);
        } else if (sscanf(line, "link %31s %31s %4095s %31s %4095s", a, b, c, d, e) == 5) {
            Link *l = &links[nLinks++];
            l->group = groupIndex(a);
            l->src = fmuIndex(b);
            l->srcVr = (unsigned)strtoul(c, NULL, 10);
            l->dst = fmuIndex(d);
            l->dstVr = (unsigned)strtoul(e, NULL, 10);
        } else if (sscanf(line, "record %127s %31s %4095s", a, b, c) == 3) {
            Record *r = &records[nRecords++];
            snprintf(r->column, sizeof r->column, "%s", a);
            r->fmu = fmuIndex(b);
            r->vr = (unsigned)strtoul(c, NULL, 10);
        } else if (sscanf(line, "run %lf %lf %lf", &start, &stop, &step) == 3) {
        } else if (sscanf(line, "out %4095s", outPath) == 1) {
        } else if (sscanf(line, "maps %4095s", mapsPath) == 1) {
        } else if (sscanf(line, "first %31s", a) == 1) {
            first = fmuIndex(a);
        } else if (line[0] != '\0') {
            die("bad line: %s", line);
        }
        if (nParams >= MAXN || nLinks >= MAXN || nRecords >= MAXN) die("plan too long");
    }
    fclose(plan);
    if (step <= 0 || outPath[0] == '\0') die("plan needs run and out");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (int k = 0; k < 2; ++k) {
        Fmu *f = &fmus[(first + k) % 2];
        char uri[8192];
        load(f);
        snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
        f->c = f->instantiate(f->name, fmi2CoSimulation, f->guid, uri, &callbacks, fmi2False, fmi2True);
        if (f->c == NULL) die("%s: fmi2Instantiate returned NULL", f->name);
        check(f->setupExperiment(f->c, fmi2False, 0.0, start, fmi2True, stop), f, "fmi2SetupExperiment");
        check(f->enterInit(f->c), f, "fmi2EnterInitializationMode");
    }
    for (int i = 0; i < nParams; ++i) {
        Param *p = &params[i];
        Fmu *f = &fmus[p->fmu];
        if (p->type == 'r') {
            fmi2Real v = strtod(p->value, NULL);
            check(f->setReal(f->c, &p->vr, 1, &v), f, "fmi2SetReal");
        } else if (p->type == 'i') {
            fmi2Integer v = (fmi2Integer)strtol(p->value, NULL, 10);
            check(f->setInteger(f->c, &p->vr, 1, &v), f, "fmi2SetInteger");
        } else {
            fmi2String v = p->value;
            check(f->setString(f->c, &p->vr, 1, &v), f, "fmi2SetString");
        }
    }
    exchange();
    exchange();
    for (int i = 0; i < 2; ++i) check(fmus[i].exitInit(fmus[i].c), &fmus[i], "fmi2ExitInitializationMode");
    exchange();

    FILE *out = fopen(outPath, "w");
    if (out == NULL) die("cannot write %s", outPath);
    fprintf(out, "time");
    for (int i = 0; i < nRecords; ++i) fprintf(out, ",%s", records[i].column);
    fprintf(out, "\n");
    long n = (long)((stop - start) / step + 0.5);
    record(out, start);
    for (long k = 0; k < n; ++k) {
        double t = start + (double)k * step; /* t = t0 + k h */
        check(fmus[0].doStep(fmus[0].c, t, step, fmi2True), &fmus[0], "fmi2DoStep");
        transfer(1);
        check(fmus[1].doStep(fmus[1].c, t, step, fmi2True), &fmus[1], "fmi2DoStep");
        exchange();
        record(out, start + (double)(k + 1) * step);
    }
    fclose(out);
    if (mapsPath[0] != '\0') {
        /* What this process has mapped, while both instances are alive. */
        FILE *in = fopen("/proc/self/maps", "r");
        FILE *copy = fopen(mapsPath, "w");
        size_t got;
        if (in == NULL || copy == NULL) die("cannot copy /proc/self/maps to %s", mapsPath);
        while ((got = fread(line, 1, sizeof line, in)) > 0) fwrite(line, 1, got, copy);
        fclose(in);
        fclose(copy);
    }
    for (int i = 0; i < 2; ++i) {
        check(fmus[i].terminate(fmus[i].c), &fmus[i], "fmi2Terminate");
        fmus[i].freeInstance(fmus[i].c);
    }
    printf("fmi_host: %ld steps done\n", n);
    return 0;
}
