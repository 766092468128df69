/* The FMU's binary: exports the FMI 2.0 Co-Simulation functions and holds no Python symbol.
 *
 * At the first fmi2Instantiate it makes the Python C API available in the process (when no
 * Python is there, it dlopens the libpython recorded at build time with RTLD_GLOBAL), then
 * dlopens the Python-side library shipped beside it (<this file without .so>_py.so, compiled
 * against Python.h with undefined Python symbols) and forwards every call to its table.
 * See docs/native.md. Build-time defines: FMU_LIBPYTHON (path), FMU_LIBPYTHON_NAME (soname),
 * FMU_PY_VERSION ("3.11"). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_api.h"

#ifndef FMU_LIBPYTHON
#define FMU_LIBPYTHON ""
#endif
#ifndef FMU_LIBPYTHON_NAME
#define FMU_LIBPYTHON_NAME ""
#endif
#ifndef FMU_PY_VERSION
#define FMU_PY_VERSION ""
#endif

#define EXPORT __attribute__((visibility("default")))

static const fmu_native_table *T;  /* set once, never unset (the library is NODELETE) */
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;

static int python_usable(char *err, size_t n) {
    const char *(*version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (!version) return 0;
    const char *v = version();
    size_t k = strlen(FMU_PY_VERSION);
    if (k && (strncmp(v, FMU_PY_VERSION, k) != 0 || (v[k] != '.' && v[k] != ' '))) {
        snprintf(err, n, "this FMU was built for Python %s but the process runs Python %.20s",
                 FMU_PY_VERSION, v);
        return -1;
    }
    return 1;
}

static int load_libpython(char *err, size_t n) {
    const char *candidates[3] = {getenv("FMU_LIBPYTHON"), FMU_LIBPYTHON, FMU_LIBPYTHON_NAME};
    char tried[1024] = "";
    for (int i = 0; i < 3; i++) {
        const char *path = candidates[i];
        if (!path || !*path) continue;
        if (dlopen(path, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE)) return 0;
        size_t used = strlen(tried);
        snprintf(tried + used, sizeof tried - used, "%s%s (%s)", used ? "; " : "", path, dlerror());
    }
    snprintf(err, n, "no Python in the process and libpython cannot be loaded: tried %s. "
             "Set FMU_LIBPYTHON to the path of libpython%s", *tried ? tried : "nothing",
             FMU_PY_VERSION);
    return -1;
}

static const fmu_native_table *load(char *err, size_t n) {
    pthread_mutex_lock(&load_lock);
    if (T) goto done;
    int usable = python_usable(err, n);
    if (usable < 0) goto done;
    if (usable == 0 && (load_libpython(err, n) < 0 || python_usable(err, n) < 0)) goto done;
    Dl_info self;
    if (!dladdr((void *)&load, &self) || !self.dli_fname) {
        snprintf(err, n, "cannot find the path of the FMU binary (dladdr)");
        goto done;
    }
    size_t len = strlen(self.dli_fname);
    char *inner = malloc(len + 8);
    if (!inner) { snprintf(err, n, "out of memory"); goto done; }
    memcpy(inner, self.dli_fname, len + 1);
    if (len > 3 && strcmp(inner + len - 3, ".so") == 0) inner[len - 3] = 0;
    strcat(inner, "_py.so");
    void *h = dlopen(inner, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!h) {
        snprintf(err, n, "cannot load the Python side of the FMU: %s", dlerror());
    } else {
        const fmu_native_table *(*get)(void) = (const fmu_native_table *(*)(void))dlsym(h, "fmu_native_table_get");
        const fmu_native_table *t = get ? get() : NULL;
        if (!t || t->abi != FMU_NATIVE_ABI)
            snprintf(err, n, "%s is not the Python side of this loader (ABI)", inner);
        else
            T = t;
    }
    free(inner);
done:
    pthread_mutex_unlock(&load_lock);
    return T;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources, const fmi2CallbackFunctions *cb,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    char err[2048] = "";
    const fmu_native_table *t = load(err, sizeof err);
    if (!t) {
        if (cb && cb->logger)
            cb->logger(cb->componentEnvironment, name ? name : "", fmi2Error, "logStatusError",
                       "%s", err);
        else
            fprintf(stderr, "fmi2Instantiate: %s\n", err);
        return NULL;
    }
    return t->instantiate(name, type, guid, resources, cb, visible, loggingOn, NULL, 0);
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    if (T) T->freeInstance(c);
}

/* Every other function: forward, or fmi2Error when nothing was ever instantiated. */
#define FORWARD(name, ret, params, args, dflt) \
    EXPORT ret name params { return T ? T->name args : (dflt); }
FMI2_FUNCTIONS(FORWARD)
