"""FMI 3.0 Co-Simulation API of the plant FMU (C text), and stubs for the rest of the standard.

The implemented functions share the model core of :mod:`fmus.generate`.  Every other function of
``fmi3FunctionTypes.h`` (Model Exchange, Scheduled Execution, clocks, other integer widths,
...) is generated as a stub from that header, so its signature is the standard's, that logs
"not supported" and returns ``fmi3Error``: an FMI 3.0 importer can bind every symbol.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from cosim.errors import UsageError
from fmus.fmistate import lifecycle_api, state_api

FMI3_API = r"""
/* ------------------------------------------------------------------------------------------
   FMI 3.0 Co-Simulation API
   ------------------------------------------------------------------------------------------ */
typedef struct {
    ShipData d;
    int mode;
    int logging;
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    char msg[512];
} Instance3;

static fmi3Status fail3(Instance3 *in, const char *msg)
{
    if (in->logger) in->logger(in->env, fmi3Error, "logStatusError", msg);
    return fmi3Error;
}

@LIFE_API@

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!instanceName) instanceName = "";
    if (eventModeUsed) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                                   "this FMU has no event mode (hasEventMode=false)");
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, GUID) != 0) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                                   "wrong instantiationToken");
        return NULL;
    }
    Instance3 *in = new_instance3(instanceName, loggingOn);
    if (!in) return NULL;
    in->env = instanceEnvironment;
    in->logger = logMessage;
    return in;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance3 *in = (Instance3 *)instance;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!live_has(in)) return fmi3Error;
    MODES3(MODE_INSTANTIATED);
    if (!isfinite(startTime)) return fail3(in, "startTime is not finite");
    in->d.time = startTime;
    in->mode = MODE_INIT;
    core_states_from_parameters(&in->d);
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    Instance3 *in = (Instance3 *)instance;
    if (!live_has(in)) return fmi3Error;
    MODES3(MODE_STEP);
    return fmi3OK;
}

static void put_int32(void *dst, size_t i, double x) { ((fmi3Int32 *)dst)[i] = (fmi3Int32)x; }
static double take_int32(const void *src, size_t i)
{
    return (double)((const fmi3Int32 *)src)[i];
}
static void put_bool3(void *dst, size_t i, double x) { ((fmi3Boolean *)dst)[i] = x != 0.0; }
static double take_bool3(const void *src, size_t i)
{
    return ((const fmi3Boolean *)src)[i] ? 1.0 : 0.0;
}

#define CHECKED3(call) do { Instance3 *in = (Instance3 *)instance; \
    if (!live_has(in)) return fmi3Error; \
    return (call) ? fmi3OK : fail3(in, in->msg); } while (0)
/* scalar variables only: nValues must equal nValueReferences */
#define SCALARS3(n, nv) ((n) == (nv) || (snprintf(in->msg, sizeof(in->msg), \
    "nValues must equal nValueReferences (no arrays)"), 0))

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    CHECKED3(SCALARS3(nValueReferences, nValues) &&
             core_get(&in->d, in->mode, valueReferences, nValueReferences, 'R', values,
                      put_double, in->msg, sizeof(in->msg)));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    CHECKED3(SCALARS3(nValueReferences, nValues) &&
             core_get(&in->d, in->mode, valueReferences, nValueReferences, 'I', values,
                      put_int32, in->msg, sizeof(in->msg)));
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    CHECKED3(SCALARS3(nValueReferences, nValues) &&
             core_get(&in->d, in->mode, valueReferences, nValueReferences, 'B', values,
                      put_bool3, in->msg, sizeof(in->msg)));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    CHECKED3(SCALARS3(nValueReferences, nValues) &&
             core_set(&in->d, in->mode, valueReferences, nValueReferences, 'R', values,
                      take_double, in->msg, sizeof(in->msg)));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    CHECKED3(SCALARS3(nValueReferences, nValues) &&
             core_set(&in->d, in->mode, valueReferences, nValueReferences, 'I', values,
                      take_int32, in->msg, sizeof(in->msg)));
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    CHECKED3(SCALARS3(nValueReferences, nValues) &&
             core_set(&in->d, in->mode, valueReferences, nValueReferences, 'B', values,
                      take_bool3, in->msg, sizeof(in->msg)));
}

@STATE_API@

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance3 *in = (Instance3 *)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!live_has(in)) return fmi3Error;
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    if (!core_do_step(&in->d, &in->mode, currentCommunicationPoint, communicationStepSize,
                      __func__, in->msg, sizeof(in->msg))) {
        if (lastSuccessfulTime) *lastSuccessfulTime = in->d.time;
        return fail3(in, in->msg);
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = in->d.time;
    return fmi3OK;
}
"""

#: functions written above; every other one in the header becomes a stub
FMI3_API = FMI3_API.replace("@STATE_API@", state_api(3)).replace("@LIFE_API@",
                                                                 lifecycle_api(3))
IMPLEMENTED = frozenset(re.findall(r"^\S.*?\b(fmi3\w+)\(", FMI3_API, flags=re.M))


def header_dir() -> Path:
    """The FMI headers that FMPy ships (``fmi2Functions.h``, ``fmi3Functions.h``, ...)."""
    import fmpy

    return Path(os.path.dirname(fmpy.__file__)) / "c-code"


def fmi3_stubs() -> str:
    """C stubs for every FMI 3.0 function type of the header that is not implemented."""
    text = (header_dir() / "fmi3FunctionTypes.h").read_text()
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    out = [
        "/* Stubs generated from fmi3FunctionTypes.h: not supported by this FMU. */",
        "#pragma GCC diagnostic push",
        '#pragma GCC diagnostic ignored "-Wunused-parameter"',
    ]
    pattern = re.compile(r"typedef\s+([\w\s\*]+?)\s*\b(fmi3\w+)TYPE\s*\((.*?)\)\s*;", re.S)
    for ret, name, args in pattern.findall(text):
        if name in IMPLEMENTED or name.startswith("fmi3") is False:
            continue
        ret = " ".join(ret.split())
        args = " ".join(args.split())
        out.append(f"{ret} {name}({args})")
        out.append("{")
        if args.startswith("fmi3Instance instance"):
            out.append("    Instance3 *in = (Instance3 *)instance;")
            out.append(f'    if (live_has(in)) fail3(in, "{name} is not supported by this FMU");')
        if ret == "fmi3Status":
            out.append("    return fmi3Error;")
        elif ret == "fmi3Instance":
            out.append(f'    if (logMessage) logMessage(instanceEnvironment, fmi3Error, '
                       f'"logStatusError", "{name}: this FMU supports Co-Simulation only");')
            out.append("    return NULL;")
        elif ret != "void":
            raise UsageError(f"unexpected return type {ret!r} of {name}")
        out.append("}")
    out.append("#pragma GCC diagnostic pop")
    return "\n".join(out) + "\n"
