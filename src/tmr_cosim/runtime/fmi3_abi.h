/* The FMI 3.0 binary interface as this project needs it: the platform types, the status and
 * kind enumerations and the callback types of the standard (FMI 3.0, section 2.2), written out
 * for this project.  Every exported function is defined, with exactly the standard's
 * signature, by the code that includes this header (an FMU exports all of them: importers
 * such as fmpy bind every one when they load the library). */
#ifndef TMR_FMI3_ABI_H
#define TMR_FMI3_ABI_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef char fmi3Char;
typedef const fmi3Char *fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte *fmi3Binary;
typedef bool fmi3Clock;

#define fmi3True true
#define fmi3False false
#define TMR_FMI3_VERSION "3.0"

typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef enum {
    fmi3Independent, fmi3Constant, fmi3Fixed, fmi3Tunable, fmi3Discrete, fmi3Dependent
} fmi3DependencyKind;
typedef enum {
    fmi3IntervalNotYetKnown, fmi3IntervalUnchanged, fmi3IntervalChanged
} fmi3IntervalQualifier;

typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String category,
                                       fmi3String message);
typedef void (*fmi3IntermediateUpdateCallback)(
    fmi3InstanceEnvironment, fmi3Float64 intermediateUpdateTime,
    fmi3Boolean intermediateVariableSetRequested, fmi3Boolean intermediateVariableGetAllowed,
    fmi3Boolean intermediateStepFinished, fmi3Boolean canReturnEarly,
    fmi3Boolean *earlyReturnRequested, fmi3Float64 *earlyReturnTime);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);

#define FMI3_EXPORT __attribute__((visibility("default")))

/* The getters and setters of the numeric types, for code that defines them by type:
 * X(TypeName, CType) for Float32 ... UInt64 and Boolean. */
#define FMI3_NUMERIC_TYPES(X) \
    X(Float32, fmi3Float32) X(Float64, fmi3Float64) X(Int8, fmi3Int8) X(UInt8, fmi3UInt8) \
    X(Int16, fmi3Int16) X(UInt16, fmi3UInt16) X(Int32, fmi3Int32) X(UInt32, fmi3UInt32) \
    X(Int64, fmi3Int64) X(UInt64, fmi3UInt64) X(Boolean, fmi3Boolean)

#endif
