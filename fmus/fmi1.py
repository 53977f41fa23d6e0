"""FMI 1.0 Co-Simulation (stand-alone) API of the plant FMU (C text) on the shared model core.

FMI 1.0 names every function ``<modelIdentifier>_fmiXxx`` and uses the types of FMPy's
``fmi1Functions.h`` (``fmi1Real``, ``fmi1Boolean`` = char, ...).  Parameters are set between
``fmiInstantiateSlave`` and ``fmiInitializeSlave``, which checks them and starts step mode.
"""

from __future__ import annotations

FMI1_API = r"""
/* ------------------------------------------------------------------------------------------
   FMI 1.0 Co-Simulation API
   ------------------------------------------------------------------------------------------ */
#define F1(name) ShipPlant_##name
#define EXPORT1 __attribute__((visibility("default")))

typedef struct {
    ShipData d;
    int mode;
    int logging;
    char *name;
    fmi1CallbackFunctions cb;
    char msg[512];
} Instance1;

static fmi1Status fail1(Instance1 *in, const char *msg)
{
    char buf[1100];
    if (in->cb.logger) {
        escape_percent(msg, buf, sizeof(buf));
        in->cb.logger(in, in->name, fmi1Error, "logStatusError", buf);
    }
    return fmi1Error;
}

#define CHECKED1(call) do { Instance1 *in = (Instance1 *)c; if (!live_has(in)) return fmi1Error; \
    return (call) ? fmi1OK : fail1(in, in->msg); } while (0)

EXPORT1 const char *F1(fmiGetTypesPlatform)(void) { return "standard32"; }
EXPORT1 const char *F1(fmiGetVersion)(void) { return "1.0"; }

EXPORT1 fmi1Component F1(fmiInstantiateSlave)(fmi1String instanceName, fmi1String fmuGUID,
                                              fmi1String fmuLocation, fmi1String mimeType,
                                              fmi1Real timeout, fmi1Boolean visible,
                                              fmi1Boolean interactive,
                                              fmi1CallbackFunctions functions,
                                              fmi1Boolean loggingOn)
{
    Instance1 *in;
    (void)fmuLocation; (void)mimeType; (void)timeout; (void)visible; (void)interactive;
    if (!instanceName) instanceName = "";
    if (!fmuGUID || strcmp(fmuGUID, GUID) != 0) {
        if (functions.logger)
            functions.logger(NULL, instanceName, fmi1Error, "logStatusError",
                             "wrong GUID, expected " GUID);
        return NULL;
    }
    in = (Instance1 *)calloc(1, sizeof(Instance1));
    if (!in) return NULL;
    in->name = (char *)malloc(strlen(instanceName) + 1);
    if (!in->name) { free(in); return NULL; }
    strcpy(in->name, instanceName);
    in->cb = functions;
    in->logging = loggingOn;
    in->mode = MODE_INSTANTIATED;
    core_reset(&in->d);
    if (!live_add(in)) { free(in->name); free(in); return NULL; }
    return in;
}

EXPORT1 fmi1Status F1(fmiInitializeSlave)(fmi1Component c, fmi1Real tStart,
                                          fmi1Boolean StopTimeDefined, fmi1Real tStop)
{
    Instance1 *in = (Instance1 *)c;
    (void)StopTimeDefined; (void)tStop;
    if (!live_has(in)) return fmi1Error;
    if (in->mode != MODE_INSTANTIATED) {
        snprintf(in->msg, sizeof(in->msg), "fmiInitializeSlave may not be called in %s",
                 MODE_NAME[in->mode]);
        return fail1(in, in->msg);
    }
    if (!isfinite(tStart)) return fail1(in, "tStart is not finite");
    if (!core_check_parameters(in->d.v, in->msg, sizeof(in->msg))) {
        in->mode = MODE_ERROR;
        return fail1(in, in->msg);
    }
    in->d.time = tStart;
    core_states_from_parameters(&in->d);
    in->mode = MODE_STEP;
    return fmi1OK;
}

EXPORT1 fmi1Status F1(fmiTerminateSlave)(fmi1Component c)
{
    Instance1 *in = (Instance1 *)c;
    if (!live_has(in)) return fmi1Error;
    in->mode = MODE_TERMINATED;
    return fmi1OK;
}

EXPORT1 fmi1Status F1(fmiResetSlave)(fmi1Component c)
{
    Instance1 *in = (Instance1 *)c;
    if (!live_has(in)) return fmi1Error;
    core_reset(&in->d);
    in->mode = MODE_INSTANTIATED;
    return fmi1OK;
}

EXPORT1 void F1(fmiFreeSlaveInstance)(fmi1Component c)
{
    Instance1 *in = (Instance1 *)c;
    if (!live_remove(in)) return;  /* NULL, freed before, or not ours */
    free(in->name);
    free(in);
}

EXPORT1 fmi1Status F1(fmiSetDebugLogging)(fmi1Component c, fmi1Boolean loggingOn)
{
    Instance1 *in = (Instance1 *)c;
    if (!live_has(in)) return fmi1Error;
    in->logging = loggingOn;
    return fmi1OK;
}

static void put_bool1(void *dst, size_t i, double x) { ((fmi1Boolean *)dst)[i] = x != 0.0; }
static double take_bool1(const void *src, size_t i)
{
    return ((const fmi1Boolean *)src)[i] ? 1.0 : 0.0;
}

EXPORT1 fmi1Status F1(fmiGetReal)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr,
                                  fmi1Real value[])
{
    CHECKED1(core_get(&in->d, in->mode, vr, nvr, 'R', value, put_double, in->msg,
                      sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiGetInteger)(fmi1Component c, const fmi1ValueReference vr[],
                                     size_t nvr, fmi1Integer value[])
{
    CHECKED1(core_get(&in->d, in->mode, vr, nvr, 'I', value, put_int, in->msg,
                      sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiGetBoolean)(fmi1Component c, const fmi1ValueReference vr[],
                                     size_t nvr, fmi1Boolean value[])
{
    CHECKED1(core_get(&in->d, in->mode, vr, nvr, 'B', value, put_bool1, in->msg,
                      sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiGetString)(fmi1Component c, const fmi1ValueReference vr[],
                                    size_t nvr, fmi1String value[])
{
    Instance1 *in = (Instance1 *)c;
    (void)vr; (void)value;
    if (!live_has(in)) return fmi1Error;
    return nvr == 0 ? fmi1OK : fail1(in, "this FMU has no String variables");
}

EXPORT1 fmi1Status F1(fmiSetReal)(fmi1Component c, const fmi1ValueReference vr[], size_t nvr,
                                  const fmi1Real value[])
{
    CHECKED1(core_set(&in->d, in->mode, vr, nvr, 'R', value, take_double, in->msg,
                      sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiSetInteger)(fmi1Component c, const fmi1ValueReference vr[],
                                     size_t nvr, const fmi1Integer value[])
{
    CHECKED1(core_set(&in->d, in->mode, vr, nvr, 'I', value, take_int, in->msg,
                      sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiSetBoolean)(fmi1Component c, const fmi1ValueReference vr[],
                                     size_t nvr, const fmi1Boolean value[])
{
    CHECKED1(core_set(&in->d, in->mode, vr, nvr, 'B', value, take_bool1, in->msg,
                      sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiSetString)(fmi1Component c, const fmi1ValueReference vr[],
                                    size_t nvr, const fmi1String value[])
{
    Instance1 *in = (Instance1 *)c;
    (void)vr; (void)value;
    if (!live_has(in)) return fmi1Error;
    return nvr == 0 ? fmi1OK : fail1(in, "this FMU has no String variables");
}

EXPORT1 fmi1Status F1(fmiSetRealInputDerivatives)(fmi1Component c,
                                                  const fmi1ValueReference vr[], size_t nvr,
                                                  const fmi1Integer order[],
                                                  const fmi1Real value[])
{
    Instance1 *in = (Instance1 *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!live_has(in)) return fmi1Error;
    return fail1(in, "fmiSetRealInputDerivatives is not supported (canInterpolateInputs=false)");
}

EXPORT1 fmi1Status F1(fmiGetRealOutputDerivatives)(fmi1Component c,
                                                   const fmi1ValueReference vr[], size_t nvr,
                                                   const fmi1Integer order[],
                                                   fmi1Real value[])
{
    Instance1 *in = (Instance1 *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!live_has(in)) return fmi1Error;
    return fail1(in, "fmiGetRealOutputDerivatives is not supported "
                     "(maxOutputDerivativeOrder=0)");
}

EXPORT1 fmi1Status F1(fmiCancelStep)(fmi1Component c)
{
    Instance1 *in = (Instance1 *)c;
    if (!live_has(in)) return fmi1Error;
    return fail1(in, "fmiCancelStep: steps are never asynchronous in this FMU");
}

EXPORT1 fmi1Status F1(fmiDoStep)(fmi1Component c, fmi1Real currentCommunicationPoint,
                                 fmi1Real communicationStepSize, fmi1Boolean newStep)
{
    (void)newStep;
    CHECKED1(core_do_step(&in->d, &in->mode, currentCommunicationPoint, communicationStepSize,
                          "fmiDoStep", in->msg, sizeof(in->msg)));
}

EXPORT1 fmi1Status F1(fmiGetStatus)(fmi1Component c, const fmi1StatusKind s, fmi1Status *value)
{
    Instance1 *in = (Instance1 *)c;
    (void)s;
    if (!live_has(in) || !value) return fmi1Error;
    *value = in->mode == MODE_ERROR ? fmi1Error : fmi1OK;
    return fmi1OK;
}

EXPORT1 fmi1Status F1(fmiGetRealStatus)(fmi1Component c, const fmi1StatusKind s,
                                        fmi1Real *value)
{
    Instance1 *in = (Instance1 *)c;
    if (!live_has(in) || !value) return fmi1Error;
    if (s == fmi1LastSuccessfulTime) {
        *value = in->d.time;
        return fmi1OK;
    }
    return fail1(in, "fmiGetRealStatus: only fmiLastSuccessfulTime is available");
}

EXPORT1 fmi1Status F1(fmiGetIntegerStatus)(fmi1Component c, const fmi1StatusKind s,
                                           fmi1Integer *value)
{
    Instance1 *in = (Instance1 *)c;
    (void)s; (void)value;
    if (!live_has(in)) return fmi1Error;
    return fail1(in, "fmiGetIntegerStatus: no integer status is defined");
}

EXPORT1 fmi1Status F1(fmiGetBooleanStatus)(fmi1Component c, const fmi1StatusKind s,
                                           fmi1Boolean *value)
{
    Instance1 *in = (Instance1 *)c;
    (void)s; (void)value;
    if (!live_has(in)) return fmi1Error;
    return fail1(in, "fmiGetBooleanStatus: no boolean status is defined");
}

EXPORT1 fmi1Status F1(fmiGetStringStatus)(fmi1Component c, const fmi1StatusKind s,
                                          fmi1String *value)
{
    Instance1 *in = (Instance1 *)c;
    (void)s; (void)value;
    if (!live_has(in)) return fmi1Error;
    return fail1(in, "fmiGetStringStatus: no string status is defined");
}
"""
