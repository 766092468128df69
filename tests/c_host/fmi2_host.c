/* A small FMI 2.0 Co-Simulation host: dlopen, instantiate, run, print the outputs, free.
 *
 *   fmi2_host START STOP STEP ORDER  BINARY GUID RESOURCE_URI VRS  [BINARY GUID RESOURCE_URI VRS]...
 *
 * One instance per (BINARY ...) group, stepped in lockstep from START to STOP with STEP;
 * VRS: comma-separated value references of Real outputs. After the run each instance
 * prints "OUT <k> <t> v1 v2 ..." (%.17g), then the instances are terminated and freed in
 * ORDER ("fwd" or "rev") and the libraries dlclosed. Nothing is preloaded: the FMU must
 * bring what it needs. Exit status 0 only when every call returned fmi2OK. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *C;
typedef int S;
typedef void (*Logger)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    Logger logger;
    void *(*alloc)(size_t, size_t);
    void (*free)(void *);
    void *stepFinished;
    void *env;
} Callbacks;

static void logger(void *env, const char *name, int status, const char *cat, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "[%s|%d|%s] ", name, status, cat ? cat : "");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

typedef struct {
    void *lib;
    C c;
    unsigned vr[256];
    size_t nvr;
    C (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*freeInstance)(C);
    S (*setup)(C, int, double, double, int, double);
    S (*enter)(C), (*exit_)(C), (*terminate)(C);
    S (*doStep)(C, double, double, int);
    S (*getReal)(C, const unsigned *, size_t, double *);
} Fmu;

#define SYM(f, name) if (!(*(void **)&(f) = dlsym(f_->lib, name))) { fprintf(stderr, "no %s\n", name); return 2; }

static Callbacks cb = {logger, calloc, free, NULL, NULL};

int main(int argc, char **argv) {
    if (argc < 9 || (argc - 5) % 4) {
        fprintf(stderr, "usage: %s START STOP STEP fwd|rev BINARY GUID URI VRS [...]\n", argv[0]);
        return 2;
    }
    double t0 = atof(argv[1]), t1 = atof(argv[2]), h = atof(argv[3]);
    int rev = strcmp(argv[4], "rev") == 0, n = (argc - 5) / 4, bad = 0;
    Fmu *fmus = calloc(n, sizeof *fmus);
    for (int k = 0; k < n; k++) {
        Fmu *f_ = &fmus[k];
        char **a = argv + 5 + 4 * k;
        f_->lib = dlopen(a[0], RTLD_NOW | RTLD_LOCAL);
        if (!f_->lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
        SYM(f_->instantiate, "fmi2Instantiate") SYM(f_->freeInstance, "fmi2FreeInstance")
        SYM(f_->setup, "fmi2SetupExperiment") SYM(f_->enter, "fmi2EnterInitializationMode")
        SYM(f_->exit_, "fmi2ExitInitializationMode") SYM(f_->terminate, "fmi2Terminate")
        SYM(f_->doStep, "fmi2DoStep") SYM(f_->getReal, "fmi2GetReal")
        for (char *tok = strtok(a[3], ","); tok && f_->nvr < 256; tok = strtok(NULL, ","))
            f_->vr[f_->nvr++] = (unsigned)strtoul(tok, NULL, 10);
        char name[32];
        snprintf(name, sizeof name, "host%d", k);
        f_->c = f_->instantiate(name, 1, a[1], a[2], &cb, 0, 0);
        if (!f_->c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
        bad |= f_->setup(f_->c, 0, 0.0, t0, 1, t1) != 0;
        bad |= f_->enter(f_->c) != 0;
        bad |= f_->exit_(f_->c) != 0;
    }
    long steps = (long)((t1 - t0) / h + 0.5);
    double t = t0;
    for (long s = 0; s < steps && !bad; s++) {
        for (int k = 0; k < n; k++) bad |= fmus[k].doStep(fmus[k].c, t, h, 1) != 0;
        t = t0 + (s + 1) * h;
    }
    for (int k = 0; k < n; k++) {
        double v[256];
        bad |= fmus[k].getReal(fmus[k].c, fmus[k].vr, fmus[k].nvr, v) != 0;
        printf("OUT %d %.17g", k, t);
        for (size_t i = 0; i < fmus[k].nvr; i++) printf(" %.17g", v[i]);
        printf("\n");
    }
    for (int j = 0; j < n; j++) {
        Fmu *f_ = &fmus[rev ? n - 1 - j : j];
        bad |= f_->terminate(f_->c) != 0;
        f_->freeInstance(f_->c);
    }
    for (int j = 0; j < n; j++) dlclose(fmus[rev ? n - 1 - j : j].lib);
    free(fmus);
    fflush(stdout);
    return bad ? 1 : 0;
}
