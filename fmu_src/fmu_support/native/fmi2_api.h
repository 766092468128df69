/* The FMI 2.0 types and function signatures the native layer needs (Co-Simulation and
 * the common functions), written from the FMI 2.0.x standard, chapter 2.1. */
#ifndef FMU_NATIVE_FMI2_API_H
#define FMU_NATIVE_FMI2_API_H

#include <stddef.h>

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

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    const fmi2CallbackLogger logger;
    const fmi2CallbackAllocateMemory allocateMemory;
    const fmi2CallbackFreeMemory freeMemory;
    const fmi2StepFinished stepFinished;
    const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* X(name, return type, parameters, arguments, value returned without an implementation) */
#define FMI2_FUNCTIONS(X) \
    X(fmi2SetDebugLogging, fmi2Status, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), (c, on, n, cats), fmi2Error) \
    X(fmi2SetupExperiment, fmi2Status, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start, fmi2Boolean stopDef, fmi2Real stop), (c, tolDef, tol, start, stopDef, stop), fmi2Error) \
    X(fmi2EnterInitializationMode, fmi2Status, (fmi2Component c), (c), fmi2Error) \
    X(fmi2ExitInitializationMode, fmi2Status, (fmi2Component c), (c), fmi2Error) \
    X(fmi2Terminate, fmi2Status, (fmi2Component c), (c), fmi2Error) \
    X(fmi2Reset, fmi2Status, (fmi2Component c), (c), fmi2Error) \
    X(fmi2GetReal, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2GetInteger, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2GetBoolean, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2GetString, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2SetReal, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2SetInteger, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2SetBoolean, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2SetString, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v), fmi2Error) \
    X(fmi2GetFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate *s), (c, s), fmi2Error) \
    X(fmi2SetFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate s), (c, s), fmi2Error) \
    X(fmi2FreeFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate *s), (c, s), fmi2Error) \
    X(fmi2SerializedFMUstateSize, fmi2Status, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size), fmi2Error) \
    X(fmi2SerializeFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (c, s, b, size), fmi2Error) \
    X(fmi2DeSerializeFMUstate, fmi2Status, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s), (c, b, size, s), fmi2Error) \
    X(fmi2GetDirectionalDerivative, fmi2Status, (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), (c, u, nu, z, nz, dv, dz), fmi2Error) \
    X(fmi2SetRealInputDerivatives, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v), fmi2Error) \
    X(fmi2GetRealOutputDerivatives, fmi2Status, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v), fmi2Error) \
    X(fmi2DoStep, fmi2Status, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior), fmi2Error) \
    X(fmi2CancelStep, fmi2Status, (fmi2Component c), (c), fmi2Error) \
    X(fmi2GetStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v), fmi2Error) \
    X(fmi2GetRealStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v), fmi2Error) \
    X(fmi2GetIntegerStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v), fmi2Error) \
    X(fmi2GetBooleanStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v), fmi2Error) \
    X(fmi2GetStringStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v), fmi2Error)

/* The table the Python-side library hands the loader (fmu_native_table). */
typedef struct {
    int abi;  /* FMU_NATIVE_ABI */
    fmi2Component (*instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                 const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean, char *, size_t);
    void (*freeInstance)(fmi2Component);
#define FMU_NATIVE_MEMBER(name, ret, params, args, dflt) ret (*name) params;
    FMI2_FUNCTIONS(FMU_NATIVE_MEMBER)
#undef FMU_NATIVE_MEMBER
} fmu_native_table;

#define FMU_NATIVE_ABI 1

#endif
