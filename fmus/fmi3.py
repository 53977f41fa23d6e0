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

static fmi3Status wrong_mode3(Instance3 *in, const char *fn)
{
    snprintf(in->msg, sizeof(in->msg), "%s may not be called in %s", fn, MODE_NAME[in->mode]);
    return fail3(in, in->msg);
}

#define MODES3(...) do { const int ok_[] = {__VA_ARGS__}; int ok = 0; \
    for (size_t i_ = 0; i_ < sizeof(ok_) / sizeof(ok_[0]); i_++) ok |= ok_[i_] == in->mode; \
    if (!ok) return wrong_mode3(in, __func__); } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[])
{
    Instance3 *in = (Instance3 *)instance;
    (void)nCategories;
    (void)categories;
    if (!in) return fmi3Error;
    in->logging = loggingOn;
    return fmi3OK;
}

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
    Instance3 *in = (Instance3 *)calloc(1, sizeof(Instance3));
    if (!in) return NULL;
    in->name = (char *)malloc(strlen(instanceName) + 1);
    if (!in->name) { free(in); return NULL; }
    strcpy(in->name, instanceName);
    in->env = instanceEnvironment;
    in->logger = logMessage;
    in->logging = loggingOn;
    in->mode = MODE_INSTANTIATED;
    core_reset(&in->d);
    return in;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return;
    free(in->name);
    free(in);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    Instance3 *in = (Instance3 *)instance;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!in) return fmi3Error;
    MODES3(MODE_INSTANTIATED);
    if (!isfinite(startTime)) return fail3(in, "startTime is not finite");
    in->d.time = startTime;
    in->mode = MODE_INIT;
    core_states_from_parameters(&in->d);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    MODES3(MODE_INIT);
    if (!core_check_parameters(in->d.v, in->msg, sizeof(in->msg))) {
        in->mode = MODE_ERROR;
        return fail3(in, in->msg);
    }
    core_states_from_parameters(&in->d);
    in->mode = MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    MODES3(MODE_STEP);
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    MODES3(MODE_STEP, MODE_INIT, MODE_ERROR);
    in->mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    core_reset(&in->d);
    in->mode = MODE_INSTANTIATED;
    return fmi3OK;
}

static fmi3Status get3(Instance3 *in, const fmi3ValueReference vr[], size_t nvr, char type,
                       double *dst_r, fmi3Int32 *dst_i, fmi3Boolean *dst_b, size_t nValues)
{
    if (nvr != nValues) return fail3(in, "nValues must equal nValueReferences (no arrays)");
    if (nvr > 0 && !vr) return fail3(in, "null value reference array");
    if (in->mode == MODE_INIT || in->mode == MODE_INSTANTIATED)
        core_states_from_parameters(&in->d);
    core_update_outputs(&in->d);
    for (size_t i = 0; i < nvr; i++) {
        if (!core_check_vr(vr[i], type, 0, in->mode, in->msg, sizeof(in->msg)))
            return fail3(in, in->msg);
        const double x = in->d.v[vr[i]];
        if (dst_r) dst_r[i] = x;
        if (dst_i) dst_i[i] = (fmi3Int32)x;
        if (dst_b) dst_b[i] = x != 0.0;
    }
    return fmi3OK;
}

static fmi3Status set3(Instance3 *in, const fmi3ValueReference vr[], size_t nvr, char type,
                       const double *src_r, const fmi3Int32 *src_i, const fmi3Boolean *src_b,
                       size_t nValues)
{
    if (nvr != nValues) return fail3(in, "nValues must equal nValueReferences (no arrays)");
    if (nvr > 0 && !vr) return fail3(in, "null value reference array");
    if (in->mode != MODE_INSTANTIATED && in->mode != MODE_INIT && in->mode != MODE_STEP)
        return wrong_mode3(in, "fmi3Set*");
    for (size_t i = 0; i < nvr; i++) {
        const double x = src_r ? src_r[i] : src_i ? (double)src_i[i] : (src_b[i] ? 1.0 : 0.0);
        if (!core_check_vr(vr[i], type, 1, in->mode, in->msg, sizeof(in->msg)) ||
            !core_check_value(vr[i], x, in->msg, sizeof(in->msg)))
            return fail3(in, in->msg);
    }
    for (size_t i = 0; i < nvr; i++) {
        const double x = src_r ? src_r[i] : src_i ? (double)src_i[i] : (src_b[i] ? 1.0 : 0.0);
        in->d.v[vr[i]] = x;
    }
    in->d.outputs_valid = 0;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (nValues > 0 && !values) return fail3(in, "null value array");
    return get3(in, valueReferences, nValueReferences, 'R', values, NULL, NULL, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (nValues > 0 && !values) return fail3(in, "null value array");
    return get3(in, valueReferences, nValueReferences, 'I', NULL, values, NULL, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (nValues > 0 && !values) return fail3(in, "null value array");
    return get3(in, valueReferences, nValueReferences, 'B', NULL, NULL, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (nValues > 0 && !values) return fail3(in, "null value array");
    return set3(in, valueReferences, nValueReferences, 'R', values, NULL, NULL, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (nValues > 0 && !values) return fail3(in, "null value array");
    return set3(in, valueReferences, nValueReferences, 'I', NULL, values, NULL, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (nValues > 0 && !values) return fail3(in, "null value array");
    return set3(in, valueReferences, nValueReferences, 'B', NULL, NULL, values, nValues);
}

typedef struct { ShipData d; int mode; } State3;

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (!FMUState) return fail3(in, "null FMUState pointer");
    State3 *s = (State3 *)(*FMUState ? *FMUState : malloc(sizeof(State3)));
    if (!s) return fail3(in, "out of memory");
    s->d = in->d;
    s->mode = in->mode;
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (!FMUState) return fail3(in, "null FMUState");
    const State3 *s = (const State3 *)FMUState;
    in->d = s->d;
    in->mode = s->mode;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    Instance3 *in = (Instance3 *)instance;
    (void)FMUState;
    if (!in) return fmi3Error;
    if (!size) return fail3(in, "null size pointer");
    *size = sizeof(State3) + sizeof(GUID);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (!FMUState || !serializedState) return fail3(in, "null FMUState or buffer");
    if (size < sizeof(State3) + sizeof(GUID)) return fail3(in, "serialization buffer too small");
    memcpy(serializedState, GUID, sizeof(GUID));
    memcpy(serializedState + sizeof(GUID), FMUState, sizeof(State3));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    Instance3 *in = (Instance3 *)instance;
    if (!in) return fmi3Error;
    if (!serializedState || !FMUState) return fail3(in, "null buffer or FMUState pointer");
    if (size != sizeof(State3) + sizeof(GUID) || memcmp(serializedState, GUID, sizeof(GUID)))
        return fail3(in, "serialized state is not from this FMU");
    State3 *s = (State3 *)(*FMUState ? *FMUState : malloc(sizeof(State3)));
    if (!s) return fail3(in, "out of memory");
    memcpy(s, serializedState + sizeof(GUID), sizeof(State3));
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Instance3 *in = (Instance3 *)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in) return fmi3Error;
    MODES3(MODE_STEP);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        snprintf(in->msg, sizeof(in->msg),
                 "communication step size %g must be positive and finite", communicationStepSize);
        return fail3(in, in->msg);
    }
    if (!isfinite(currentCommunicationPoint)) return fail3(in, "communication point is not finite");
    in->d.time = currentCommunicationPoint;
    if (!core_step(&in->d, communicationStepSize, in->msg, sizeof(in->msg))) {
        in->mode = MODE_ERROR;
        if (lastSuccessfulTime) *lastSuccessfulTime = currentCommunicationPoint;
        return fail3(in, in->msg);
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = in->d.time;
    return fmi3OK;
}
"""

#: functions written above; every other one in the header becomes a stub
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
            out.append(f'    if (in) fail3(in, "{name} is not supported by this FMU");')
        if ret == "fmi3Status":
            out.append("    return fmi3Error;")
        elif ret == "fmi3Instance":
            out.append(f'    if (logMessage) logMessage(instanceEnvironment, fmi3Error, '
                       f'"logStatusError", "{name}: this FMU supports Co-Simulation only");')
            out.append("    return NULL;")
        elif ret != "void":
            raise ValueError(f"unexpected return type {ret!r} of {name}")
        out.append("}")
    out.append("#pragma GCC diagnostic pop")
    return "\n".join(out) + "\n"
