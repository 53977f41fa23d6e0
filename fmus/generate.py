"""Render the plant of :mod:`fmus.model` into FMI 2.0 / 3.0 Co-Simulation sources.

One typed variable table (:func:`variables`) renders ``modelDescription.xml``, the C value
reference tables and the equations.  The C has three parts: the model core (equations,
integrators, checks; FMI-version independent), the API of the chosen FMI version, and — for
FMI 3.0 — stubs for the optional functions this FMU does not support, generated from the
function-type header that FMPy ships so that every signature is the standard's.
"""

from __future__ import annotations

import ast
import hashlib
import re
import xml.sax.saxutils as sx
from dataclasses import dataclass
from pathlib import Path

from fmus import model
from fmus.fmistate import lifecycle_api, state_api
from fmus.model import ModelError

MODEL_NAME = "ShipPlant"
MODEL_IDENTIFIER = "ShipPlant"
GENERATOR = "shipcosim fmus.generate"


@dataclass(frozen=True)
class Entry:
    """A variable with its value reference."""

    vr: int
    var: model.Var


def variables() -> list[Entry]:
    """All variables in model-description order; value reference = position (0 is time)."""
    time = model.Var("time", "independent", 0.0, "s", "simulation time")  # type: ignore[arg-type]
    allv = [time, *model.PARAMETERS, *model.INPUTS, *model.OUTPUTS, *model.ACTUATOR_OUTPUTS]
    return [Entry(i, v) for i, v in enumerate(allv)]


def _cnum(x: float) -> str:
    return repr(float(x))


def _used(expr: str) -> set[str]:
    return {n.id for n in ast.walk(ast.parse(expr, mode="eval")) if isinstance(n, ast.Name)}


def guid() -> str:
    """A token derived from the model definition: changes whenever the interface changes."""
    text = repr([(e.vr, e.var) for e in variables()]) + repr(model.EQUATIONS)
    h = hashlib.sha1(text.encode()).hexdigest()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


# ---------------------------------------------------------------------------------------------
# modelDescription.xml
# ---------------------------------------------------------------------------------------------
def _q(s: str) -> str:
    return sx.quoteattr(s)


def _base_unit(name: str) -> str:
    """The SI ``<BaseUnit>`` of a unit name (its exponents; our units are all SI, factor 1),
    so that a tool reading the FMU knows what ``N.m`` or ``rad/s`` is."""
    from cosim.units import BASE, parse

    u = parse(name)
    if u is None or u.factor != 1.0:
        raise ModelError(f"unit {name!r} is not an SI unit cosim.units knows")
    attrs = " ".join(f'{b}="{e}"' for b, e in zip(BASE, u.dims) if e)
    return f"<BaseUnit {attrs}/>" if attrs else "<BaseUnit/>"


def _units(entries: list[Entry]) -> list[str]:
    return sorted({e.var.unit for e in entries if e.var.unit})


def _feedthrough_inputs() -> dict[str, list[str]]:
    """For each output, the inputs it depends on directly (within one communication point)."""
    deps: dict[str, set[str]] = {}
    inputs = {v.name for v in model.INPUTS}
    for name, expr in model.EQUATIONS:
        d: set[str] = set()
        for n in _used(expr):
            if n in inputs:
                d.add(n)
            elif n in deps:
                d |= deps[n]
        deps[name] = d
    out = {v.name: sorted(deps.get(v.name, set())) for v in model.OUTPUTS}
    return out | {v.name: [] for v in model.ACTUATOR_OUTPUTS}  # they describe the last step


_DESCRIPTION = ("3-DOF own-ship maneuvering model with current, Munk moment, linear + quadratic "
                "damping")


def model_description(fmi_version: int) -> str:
    """``modelDescription.xml`` for FMI ``fmi_version`` (1, 2 or 3)."""
    ents = variables()
    if fmi_version == 1:
        return _model_description1(ents, _DESCRIPTION)
    out = ['<?xml version="1.0" encoding="UTF-8"?>', *_md_header(fmi_version)]
    out.append("  <UnitDefinitions>")
    for u in _units(ents):
        out.append(f"    <Unit name={_q(u)}>{_base_unit(u)}</Unit>")
    out.append("  </UnitDefinitions>")
    out.append("  <LogCategories>")
    out.append('    <Category name="logStatusError" description="errors"/>')
    out.append('    <Category name="logStatusWarning" description="warnings"/>')
    out.append("  </LogCategories>")
    out.append('  <DefaultExperiment startTime="0" stopTime="100" stepSize="0.1"/>')
    out.append("  <ModelVariables>")
    for e in ents:
        out.append(_var2(e) if fmi_version == 2 else _var3(e))
    out.append("  </ModelVariables>")
    out += _md_structure(fmi_version, ents)
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


def _md_header(fmi_version: int) -> list[str]:
    """The root element and the Co-Simulation capabilities of FMI 2.0 or 3.0."""
    desc = _DESCRIPTION
    if fmi_version == 2:
        return [
            f'<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_NAME}" guid="{guid()}" '
            f'description={_q(desc)} generationTool="{GENERATOR}" '
            'variableNamingConvention="flat" numberOfEventIndicators="0">',
            f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" '
            'canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true" '
            'canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true" '
            'canInterpolateInputs="false" maxOutputDerivativeOrder="0">',
            '    <SourceFiles><File name="ShipPlant.c"/></SourceFiles>',
            "  </CoSimulation>"]
    return [
        f'<fmiModelDescription fmiVersion="3.0" modelName="{MODEL_NAME}" '
        f'instantiationToken="{guid()}" description={_q(desc)} '
        f'generationTool="{GENERATOR}" variableNamingConvention="flat">',
        f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" '
        'canHandleVariableCommunicationStepSize="true" canGetAndSetFMUState="true" '
        'canSerializeFMUState="true" providesIntermediateUpdate="false" '
        'canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false" '
        'maxOutputDerivativeOrder="0"/>']


def _md_structure(fmi_version: int, ents: list[Entry]) -> list[str]:
    """``ModelStructure``: the outputs with their direct-feedthrough dependencies."""
    index = {e.var.name: i + 1 for i, e in enumerate(ents)}  # FMI 2 indices are 1-based
    vr = {e.var.name: e.vr for e in ents}
    fdeps = _feedthrough_inputs()
    outputs = [v.name for v in (*model.OUTPUTS, *model.ACTUATOR_OUTPUTS)]
    out = ["  <ModelStructure>"]
    if fmi_version == 2:
        out.append("    <Outputs>")
        for n in outputs:
            d = " ".join(str(index[i]) for i in fdeps[n])
            kinds = " ".join("dependent" for _ in fdeps[n])
            extra = f' dependenciesKind="{kinds}"' if d else ""
            out.append(f'      <Unknown index="{index[n]}" dependencies="{d}"{extra}/>')
        out.append("    </Outputs>")
        out.append("    <InitialUnknowns>")
        for n in outputs:
            out.append(f'      <Unknown index="{index[n]}"/>')
        out.append("    </InitialUnknowns>")
    else:
        for n in outputs:
            d = " ".join(str(vr[i]) for i in fdeps[n])
            kinds = " ".join("dependent" for _ in fdeps[n])
            extra = f' dependenciesKind="{kinds}"' if d else ""
            out.append(f'    <Output valueReference="{vr[n]}" dependencies="{d}"{extra}/>')
        for n in outputs:
            out.append(f'    <InitialUnknown valueReference="{vr[n]}"/>')
    out.append("  </ModelStructure>")
    return out


def _model_description1(ents: list[Entry], desc: str) -> str:
    """FMI 1.0 Co-Simulation (stand-alone): parameters are ``variability="parameter"``, the
    time variable is left out (FMI 1.0 has none)."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="1.0" modelName="{MODEL_NAME}" '
           f'modelIdentifier="{MODEL_IDENTIFIER}" guid="{guid()}" description={_q(desc)} '
           f'generationTool="{GENERATOR}" variableNamingConvention="flat" '
           'numberOfContinuousStates="0" numberOfEventIndicators="0">',
           "  <UnitDefinitions>"]
    out += [f"    <BaseUnit unit={_q(u)}/>" for u in _units(ents)]
    out += ["  </UnitDefinitions>",
            '  <DefaultExperiment startTime="0" stopTime="100"/>',
            "  <ModelVariables>"]
    for e in ents:
        v = e.var
        if v.causality == "independent":
            continue
        head = (f'    <ScalarVariable name={_q(v.name)} valueReference="{e.vr}" '
                f'description={_q(v.description)}')
        unit = f" unit={_q(v.unit)}" if v.unit and v.type == "Real" else ""
        if v.causality == "parameter":
            if v.type == "Real":
                body = f"<Real{unit} start={_q(_cnum(v.start))} fixed=\"true\"/>"
            elif v.type == "Integer":
                body = f'<Integer start="{int(v.start)}" fixed="true"/>'
            else:
                body = f'<Boolean start="{"true" if v.start else "false"}" fixed="true"/>'
            out.append(head + ' variability="parameter" causality="internal">' + body
                       + "</ScalarVariable>")
        elif v.causality == "input":
            out.append(head + f' causality="input"><Real{unit} start={_q(_cnum(v.start))}/>'
                       "</ScalarVariable>")
        else:
            out.append(head + f' causality="output"><Real{unit}/></ScalarVariable>')
    out += ["  </ModelVariables>",
            "  <Implementation>",
            "    <CoSimulation_StandAlone>",
            '      <Capabilities canHandleVariableCommunicationStepSize="true" '
            'canHandleEvents="false" canRejectSteps="false" canInterpolateInputs="false" '
            'maxOutputDerivativeOrder="0" canRunAsynchronuously="false" '
            'canSignalEvents="false" canBeInstantiatedOnlyOncePerProcess="false" '
            'canNotUseMemoryManagementFunctions="true"/>',
            "    </CoSimulation_StandAlone>",
            "  </Implementation>",
            "</fmiModelDescription>"]
    return "\n".join(out) + "\n"


def _var2(e: Entry) -> str:
    v = e.var
    head = (f'    <ScalarVariable name={_q(v.name)} valueReference="{e.vr}" '
            f'description={_q(v.description)}')
    unit = f" unit={_q(v.unit)}" if v.unit and v.type == "Real" else ""
    if v.causality == "independent":
        return (head + ' causality="independent" variability="continuous">'
                '<Real unit="s"/></ScalarVariable>')
    if v.causality == "parameter":
        head += ' causality="parameter" variability="fixed" initial="exact">'
        if v.type == "Real":
            body = f"<Real{unit} start={_q(_cnum(v.start))}/>"
        elif v.type == "Integer":
            body = f'<Integer start="{int(v.start)}"/>'
        else:
            body = f'<Boolean start="{"true" if v.start else "false"}"/>'
    elif v.causality == "input":
        head += ' causality="input" variability="continuous">'
        body = f"<Real{unit} start={_q(_cnum(v.start))}/>"
    else:
        head += ' causality="output" variability="continuous" initial="calculated">'
        body = f"<Real{unit}/>"
    return head + body + "</ScalarVariable>"


def _var3(e: Entry) -> str:
    v = e.var
    common = f'name={_q(v.name)} valueReference="{e.vr}" description={_q(v.description)}'
    unit = f" unit={_q(v.unit)}" if v.unit and v.type == "Real" else ""
    if v.causality == "independent":
        return f'    <Float64 {common} causality="independent" variability="continuous" unit="s"/>'
    if v.causality == "parameter":
        tag = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}[v.type]
        if v.type == "Boolean":
            start = "true" if v.start else "false"
        elif v.type == "Integer":
            start = str(int(v.start))
        else:
            start = _cnum(v.start)
        return (f'    <{tag} {common} causality="parameter" variability="fixed" '
                f'initial="exact"{unit} start="{start}"/>')
    if v.causality == "input":
        return (f'    <Float64 {common} causality="input" variability="continuous"{unit} '
                f'start="{_cnum(v.start)}"/>')
    return (f'    <Float64 {common} causality="output" variability="continuous" '
            f'initial="calculated"{unit}/>')


# ---------------------------------------------------------------------------------------------
# C source
# ---------------------------------------------------------------------------------------------
def _core_c() -> str:
    ents = variables()
    nv = len(ents)
    lines: list[str] = []
    a = lines.append
    a(f"#define NV {nv}")
    a(f"#define NS {len(model.STATES)}")
    a("static const char *const VNAME[NV] = {" + ", ".join(f'"{e.var.name}"' for e in ents) + "};")
    tcode = {"Real": "'R'", "Integer": "'I'", "Boolean": "'B'"}
    a("static const char VTYPE[NV] = {" + ", ".join(tcode[e.var.type] for e in ents) + "};")
    ccode = {"independent": "'t'", "parameter": "'p'", "input": "'i'", "output": "'o'"}
    a("static const char VCAUS[NV] = {" + ", ".join(ccode[e.var.causality] for e in ents) + "};")
    a("static const double VSTART[NV] = {" + ", ".join(_cnum(e.var.start) for e in ents) + "};")
    for e in ents:
        a(f"#define VR_{e.var.name} {e.vr}")
    a("static const int STATE_VR[NS] = {" + ", ".join(f"VR_{s}" for s in model.STATES) + "};")
    a("static const int STATE_START_VR[NS] = {"
      + ", ".join(f"VR_{model.STATE_START[s]}" for s in model.STATES) + "};")
    a("")
    return "\n".join(lines) + "\n" + _c_parameter_checks() + _c_rhs()


def _c_parameter_checks() -> str:
    """``core_check_parameters``: the checks of the parameter table, in C."""
    lines: list[str] = []
    a = lines.append
    a("/* Returns the name of the first non-physical parameter and writes why into msg. */")
    a("static int core_check_parameters(const double *v, char *msg, size_t n)")
    a("{")
    for p in model.PARAMETERS:
        if p.check:
            cond = p.check
            for q in sorted({x.name for x in model.PARAMETERS}, key=len, reverse=True):
                cond = re.sub(rf"\b{q}\b", f"v[VR_{q}]", cond)
            a(f"    if (!(isfinite(v[VR_{p.name}]) && ({cond}))) {{")
            a(f'        snprintf(msg, n, "parameter {p.name} = %g {p.check_text} ({p.check})",')
            a(f"                 v[VR_{p.name}]);")
            a("        return 0;")
            a("    }")
    a("    for (int i = 0; i < NV; i++) {")
    a("        if (VCAUS[i] == 'p' && !isfinite(v[i])) {")
    a('            snprintf(msg, n, "parameter %s = %g is not finite", VNAME[i], v[i]);')
    a("            return 0;")
    a("        }")
    a("    }")
    a("    return 1;")
    a("}")
    a("")
    return "\n".join(lines) + "\n"


def _c_rhs() -> str:
    """``core_rhs``: the state derivatives and algebraic outputs of docs/equations.md §1."""
    lines: list[str] = []
    a = lines.append
    used = set().union(*(_used(e) for _, e in model.EQUATIONS))
    alg = [v.name for v in model.OUTPUTS if v.name not in model.STATES]
    a("/* docs/equations.md §1, thesis (6.13): state derivatives ds and, if out != NULL, the")
    a("   algebraic outputs written into v by value reference.  Generated from fmus/model.py. */")
    a("static void core_rhs(const double *V_, const double *S_, double *DS_, double *OUT_)")
    a("{")
    for i, st in enumerate(model.STATES):
        if st in used:
            a(f"    const double {st} = S_[{i}];")
    for p in model.PARAMETERS:
        if p.name in used:
            a(f"    const double {p.name} = V_[VR_{p.name}];")
    for inp in model.INPUTS:
        if inp.name in used:
            a(f"    const double {inp.name} = V_[VR_{inp.name}];")
    for name, expr in model.EQUATIONS:
        a(f"    const double {name} = {expr};")
    for i, st in enumerate(model.STATES):
        a(f"    DS_[{i}] = {model.DERIVATIVES[st]};")
    a("    if (OUT_) {")
    for n in alg:
        a(f"        OUT_[VR_{n}] = {n};")
    a("    }")
    a("}")
    return "\n".join(lines) + "\n"


_CORE_COMMON = r"""
/* ------------------------------------------------------------------------------------------
   Live instances.  Every API call checks its instance pointer here first, so a call with a
   freed, foreign or NULL pointer (freeInstance twice, doStep after freeInstance) returns an
   error instead of touching freed memory.  Guarded by a mutex: instances may live in
   different threads.
   ------------------------------------------------------------------------------------------ */
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;
static const void **live_ptr = NULL;
static size_t live_n = 0, live_cap = 0;

static int live_add(const void *p)
{
    int ok = 1;
    pthread_mutex_lock(&live_lock);
    if (live_n == live_cap) {
        size_t cap = live_cap ? 2 * live_cap : 16;
        const void **q = (const void **)realloc((void *)live_ptr, cap * sizeof(*q));
        if (q) { live_ptr = q; live_cap = cap; } else ok = 0;
    }
    if (ok) live_ptr[live_n++] = p;
    pthread_mutex_unlock(&live_lock);
    return ok;
}

/* The slot of p in the registry, or live_n when p is not there (call with the lock held). */
static size_t live_find(const void *p)
{
    size_t i = 0;
    while (i < live_n && live_ptr[i] != p) i++;
    return i;
}

static int live_has(const void *p)
{
    int found;
    if (!p) return 0;
    pthread_mutex_lock(&live_lock);
    found = live_find(p) < live_n;
    pthread_mutex_unlock(&live_lock);
    return found;
}

/* Removes p; returns 0 (and frees nothing) when p is not a live instance. */
static int live_remove(const void *p)
{
    int found;
    size_t i;
    if (!p) return 0;
    pthread_mutex_lock(&live_lock);
    i = live_find(p);
    found = i < live_n;
    if (found) live_ptr[i] = live_ptr[--live_n];
    pthread_mutex_unlock(&live_lock);
    return found;
}

/* ------------------------------------------------------------------------------------------
   Model core shared by every FMI version: no global state, everything lives in ShipData.
   ------------------------------------------------------------------------------------------ */
typedef struct {
    double v[NV];   /* every variable by value reference (Integer/Boolean stored as double) */
    double s[NS];   /* states x, y, psi, u, v, r */
    double time;
    int outputs_valid;
    int stepped;    /* a step was taken: v[VR_X_applied..] hold its applied force */
} ShipData;

static void core_reset(ShipData *d)
{
    memcpy(d->v, VSTART, sizeof(d->v));
    for (int i = 0; i < NS; i++) d->s[i] = d->v[STATE_START_VR[i]];
    d->time = 0.0;
    d->outputs_valid = 0;
    d->stepped = 0;
}

static void core_states_from_parameters(ShipData *d)
{
    for (int i = 0; i < NS; i++) d->s[i] = d->v[STATE_START_VR[i]];
    d->outputs_valid = 0;
}

static void core_update_outputs(ShipData *d)
{
    double ds[NS];
    if (d->outputs_valid) return;
    for (int i = 0; i < NS; i++) d->v[STATE_VR[i]] = d->s[i];
    core_rhs(d->v, d->s, ds, d->v);
    d->v[VR_time] = d->time;
    d->outputs_valid = 1;
}

/* The number of sub-steps ceil(h/h_int) (one when h_int = 0), computed in double so that it
   cannot overflow; 0 when it exceeds MAX_SUBSTEPS. */
static int core_substeps(const ShipData *d, double h)
{
    const double h_int = d->v[VR_h_int];
    const double n = h_int == 0.0 ? 1.0 : ceil(h / h_int - 1e-9);
    if (!(n <= MAX_SUBSTEPS)) return 0;
    return n < 1.0 ? 1 : (int)n;
}

/* Fixed-step integration over a communication step h: n = ceil(h/h_int) equal sub-steps
   (one when h_int = 0, the default) of
   classic RK4 (integrator = 0) or explicit Euler (integrator = 1), inputs held constant.
   Returns 0 and a message if the state becomes non-finite. */
static int core_step(ShipData *d, double h, char *msg, size_t nmsg)
{
    const int n = core_substeps(d, h);
    const int euler = d->v[VR_integrator] == 1.0;
    double x[NS], k1[NS], k2[NS], k3[NS], k4[NS], t[NS];
    const double dt = h / n;
    memcpy(x, d->s, sizeof(x));
    for (int k = 0; k < n; k++) {
        core_rhs(d->v, x, k1, NULL);
        if (euler) {
            for (int i = 0; i < NS; i++) x[i] = x[i] + dt * k1[i];
            continue;
        }
        for (int i = 0; i < NS; i++) t[i] = x[i] + 0.5 * dt * k1[i];
        core_rhs(d->v, t, k2, NULL);
        for (int i = 0; i < NS; i++) t[i] = x[i] + 0.5 * dt * k2[i];
        core_rhs(d->v, t, k3, NULL);
        for (int i = 0; i < NS; i++) t[i] = x[i] + dt * k3[i];
        core_rhs(d->v, t, k4, NULL);
        for (int i = 0; i < NS; i++)
            x[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (int i = 0; i < NS; i++) {
        if (!isfinite(x[i])) {
            snprintf(msg, nmsg, "state %s became non-finite (%g) in the step from t = %g "
                     "with h = %g", VNAME[STATE_VR[i]], x[i], d->time, h);
            return 0;
        }
    }
    /* the outputs at the new state must be finite too (a finite state can still overflow an
       acceleration): computed here once, the next get reads them */
    double s_old[NS];
    memcpy(s_old, d->s, sizeof(s_old));
    memcpy(d->s, x, sizeof(x));
    d->outputs_valid = 0;
    core_update_outputs(d);
    for (int i = 0; i < NV; i++) {
        if (VCAUS[i] == 'o' && !isfinite(d->v[i])) {
            snprintf(msg, nmsg, "output %s became non-finite (%g) in the step from t = %g "
                     "with h = %g", VNAME[i], d->v[i], d->time, h);
            memcpy(d->s, s_old, sizeof(s_old));
            d->outputs_valid = 0;
            return 0;
        }
    }
    d->time += h;
    d->v[VR_time] = d->time;
    return 1;
}

/* Checks a set of variable values; returns 0 and a message when it may not be set. */
enum { MODE_INSTANTIATED, MODE_INIT, MODE_STEP, MODE_TERMINATED, MODE_ERROR };
static const char *const MODE_NAME[] = {"instantiated", "initialization mode", "step mode",
                                        "terminated", "error"};

static int core_check_vr(unsigned int vr, char type, int setting, int mode, char *msg, size_t n)
{
    if (vr >= NV) {
        snprintf(msg, n, "unknown value reference %u", vr);
        return 0;
    }
    if (VTYPE[vr] != type) {
        snprintf(msg, n, "variable %s (value reference %u) is not of type %s", VNAME[vr], vr,
                 type == 'R' ? "Real/Float64" : type == 'I' ? "Integer/Int32" : "Boolean");
        return 0;
    }
    if (setting) {
        if (VCAUS[vr] == 'o' || VCAUS[vr] == 't') {
            snprintf(msg, n, "variable %s is an output and cannot be set", VNAME[vr]);
            return 0;
        }
        if (VCAUS[vr] == 'p' && mode != MODE_INSTANTIATED && mode != MODE_INIT) {
            snprintf(msg, n, "parameter %s is fixed and cannot be set in %s", VNAME[vr],
                     MODE_NAME[mode]);
            return 0;
        }
    }
    return 1;
}

static int core_check_value(unsigned int vr, double value, char *msg, size_t n)
{
    if (!isfinite(value)) {
        snprintf(msg, n, "%s %s = %g is not finite", VCAUS[vr] == 'p' ? "parameter" : "input",
                 VNAME[vr], value);
        return 0;
    }
    return 1;
}

/* The values of vr[0..nvr) one by one through get(i, x); 0 and a message on error. */
static int core_get(ShipData *d, int mode, const unsigned int vr[], size_t nvr, char type,
                    void *dst, void (*put)(void *, size_t, double), char *msg, size_t n)
{
    if (nvr > 0 && (!vr || !dst)) {
        snprintf(msg, n, "null value reference or value array");
        return 0;
    }
    if (mode == MODE_INIT || mode == MODE_INSTANTIATED) core_states_from_parameters(d);
    core_update_outputs(d);
    for (size_t i = 0; i < nvr; i++) {
        if (!core_check_vr(vr[i], type, 0, mode, msg, n)) return 0;
        put(dst, i, d->v[vr[i]]);
    }
    return 1;
}

/* Sets vr[0..nvr) from take(src, i); checks everything first: a rejected call changes
   nothing. */
static int core_set(ShipData *d, int mode, const unsigned int vr[], size_t nvr, char type,
                    const void *src, double (*take)(const void *, size_t), char *msg, size_t n)
{
    if (nvr > 0 && (!vr || !src)) {
        snprintf(msg, n, "null value reference or value array");
        return 0;
    }
    if (mode != MODE_INSTANTIATED && mode != MODE_INIT && mode != MODE_STEP) {
        snprintf(msg, n, "values may not be set in %s", MODE_NAME[mode]);
        return 0;
    }
    for (size_t i = 0; i < nvr; i++)
        if (!core_check_vr(vr[i], type, 1, mode, msg, n) ||
            !core_check_value(vr[i], take(src, i), msg, n))
            return 0;
    for (size_t i = 0; i < nvr; i++) d->v[vr[i]] = take(src, i);
    d->outputs_valid = 0;
    return 1;
}

static void put_double(void *dst, size_t i, double x) { ((double *)dst)[i] = x; }
static double take_double(const void *src, size_t i) { return ((const double *)src)[i]; }

/* One communication step from t; on failure the mode becomes MODE_ERROR where the state is
   lost (a non-finite state), and stays where only the arguments were wrong. */
static int core_do_step(ShipData *d, int *mode, double t, double h, const char *fn, char *msg,
                        size_t n)
{
    if (*mode != MODE_STEP) {
        snprintf(msg, n, "%s may not be called in %s", fn, MODE_NAME[*mode]);
        return 0;
    }
    if (!(h > 0.0) || !isfinite(h)) {
        snprintf(msg, n, "communication step size %g must be positive and finite", h);
        return 0;
    }
    if (!isfinite(t)) {
        snprintf(msg, n, "communication point %g is not finite", t);
        return 0;
    }
    if (!core_substeps(d, h)) {
        snprintf(msg, n, "communication step h = %g with h_int = %g needs %.3g sub-steps, more "
                 "than the limit of %d: raise h_int", h, d->v[VR_h_int], h / d->v[VR_h_int],
                 MAX_SUBSTEPS);
        return 0;
    }
    d->time = t;
    /* docs/equations.md §11: the actuators apply the requested force within their rate limits
       (from the force applied over the last step) and magnitude limits (0: none), held over
       the step; the inputs keep the requested values */
    static const int TAU_VR[3] = {VR_tau_X, VR_tau_Y, VR_tau_N};
    static const int APPLIED_VR[3] = {VR_X_applied, VR_Y_applied, VR_N_applied};
    static const int MAX_VR[3] = {VR_X_max, VR_Y_max, VR_N_max};
    static const int RATE_VR[3] = {VR_X_rate_max, VR_Y_rate_max, VR_N_rate_max};
    double req[3];
    int cut = 0;
    for (int j = 0; j < 3; j++) {
        double a = req[j] = d->v[TAU_VR[j]];
        const double rate = d->v[RATE_VR[j]], mx = d->v[MAX_VR[j]];
        if (rate > 0.0 && d->stepped) {
            const double last = d->v[APPLIED_VR[j]];
            a = fmin(fmax(a, last - rate * h), last + rate * h);
        }
        if (mx > 0.0) a = fmin(fmax(a, -mx), mx);
        if (a != req[j]) cut = 1;
        d->v[TAU_VR[j]] = a;
    }
    const int ok = core_step(d, h, msg, n);
    for (int j = 0; j < 3; j++) {
        d->v[APPLIED_VR[j]] = d->v[TAU_VR[j]];
        d->v[TAU_VR[j]] = req[j];
    }
    d->v[VR_saturated] = cut ? 1.0 : 0.0;
    if (cut) d->outputs_valid = 0;  /* the outputs at the requested force, as before a step */
    if (!ok) {
        *mode = MODE_ERROR;
        return 0;
    }
    d->stepped = 1;
    return 1;
}

"""


_CORE_STATE = r"""
/* FMU state: a heap copy of ShipData and the mode; serialized behind the GUID. */
typedef struct { unsigned int magic; int mode; ShipData d; } ShipState;
#define STATE_MAGIC 0x53485053u /* "SHPS" */
#define STATE_BYTES (sizeof(ShipState) + sizeof(GUID))

/* The state object *state names, or a new one when it names none (NULL on no memory). */
static ShipState *state_slot(void **state, char *msg, size_t n)
{
    ShipState *s = (ShipState *)(*state ? *state : malloc(sizeof(ShipState)));
    if (!s) snprintf(msg, n, "out of memory");
    return s;
}

/* Whether *s is a state this FMU could have produced: magic, mode, flags, time, every value
   finite, Integer/Boolean values whole, parameters physical once initialized.  Else 0 and
   a message; nothing is changed. */
static int core_state_valid(const ShipState *s, char *msg, size_t n)
{
    if (s->magic != STATE_MAGIC) {
        snprintf(msg, n, "FMU state: not a state of this FMU (bad magic number)");
        return 0;
    }
    if (s->mode < MODE_INSTANTIATED || s->mode > MODE_ERROR) {
        snprintf(msg, n, "FMU state: mode %d is out of range", s->mode);
        return 0;
    }
    if (s->d.outputs_valid != 0 && s->d.outputs_valid != 1) {
        snprintf(msg, n, "FMU state: outputs_valid = %d is out of range", s->d.outputs_valid);
        return 0;
    }
    if (!isfinite(s->d.time)) {
        snprintf(msg, n, "FMU state: time %g is not finite", s->d.time);
        return 0;
    }
    for (int i = 0; i < NS; i++) {
        if (!isfinite(s->d.s[i])) {
            snprintf(msg, n, "FMU state: state %s = %g is not finite", VNAME[STATE_VR[i]],
                     s->d.s[i]);
            return 0;
        }
    }
    for (int i = 0; i < NV; i++) {
        const double x = s->d.v[i];
        if ((VCAUS[i] == 'p' || VCAUS[i] == 'i') && !isfinite(x)) {
            snprintf(msg, n, "FMU state: %s = %g is not finite", VNAME[i], x);
            return 0;
        }
        if ((VTYPE[i] == 'I' && (x != floor(x) || fabs(x) > 2147483647.0)) ||
            (VTYPE[i] == 'B' && x != 0.0 && x != 1.0)) {
            snprintf(msg, n, "FMU state: %s = %g is not a valid %s", VNAME[i], x,
                     VTYPE[i] == 'I' ? "Integer" : "Boolean");
            return 0;
        }
    }
    if (s->mode == MODE_STEP || s->mode == MODE_TERMINATED) {
        char why[400];
        if (!core_check_parameters(s->d.v, why, sizeof(why))) {
            snprintf(msg, n, "FMU state: %s", why);
            return 0;
        }
    }
    return 1;
}

static int core_state_get(const ShipData *d, int mode, void **state, char *msg, size_t n)
{
    ShipState *s;
    if (!state) {
        snprintf(msg, n, "null FMU state pointer");
        return 0;
    }
    if (!(s = state_slot(state, msg, n))) return 0;
    s->magic = STATE_MAGIC;
    s->d = *d;
    s->mode = mode;
    *state = s;
    return 1;
}

static int core_state_set(ShipData *d, int *mode, const void *state, char *msg, size_t n)
{
    if (!state) {
        snprintf(msg, n, "null FMU state");
        return 0;
    }
    if (!core_state_valid((const ShipState *)state, msg, n)) return 0;
    *d = ((const ShipState *)state)->d;
    *mode = ((const ShipState *)state)->mode;
    d->outputs_valid = 0; /* recomputed from the restored states */
    return 1;
}

static int core_state_serialize(const void *state, unsigned char *buf, size_t size, char *msg,
                                size_t n)
{
    if (!state || !buf) {
        snprintf(msg, n, "null FMU state or buffer");
        return 0;
    }
    if (size < STATE_BYTES) {
        snprintf(msg, n, "serialization buffer too small (%zu < %zu bytes)", size,
                 (size_t)STATE_BYTES);
        return 0;
    }
    memcpy(buf, GUID, sizeof(GUID));
    memcpy(buf + sizeof(GUID), state, sizeof(ShipState));
    return 1;
}

static int core_state_deserialize(const unsigned char *buf, size_t size, void **state,
                                  char *msg, size_t n)
{
    ShipState *s;
    if (!buf || !state) {
        snprintf(msg, n, "null buffer or FMU state pointer");
        return 0;
    }
    if (size != STATE_BYTES || memcmp(buf, GUID, sizeof(GUID)) != 0) {
        snprintf(msg, n, "serialized state is not from this FMU");
        return 0;
    }
    {
        ShipState tmp;
        memcpy(&tmp, buf + sizeof(GUID), sizeof(ShipState));
        if (!core_state_valid(&tmp, msg, n)) return 0;
        if (!(s = state_slot(state, msg, n))) return 0;
        *s = tmp;
    }
    *state = s;
    return 1;
}
"""


_CORE_FMI12 = r"""
/* Shared by the FMI 1.0 and 2.0 APIs (their Integer is a C int; their logger is printf-like).
   The message is passed as the format string with every '%' doubled: an importer that
   formats it (as the standard asks) and one that does not (as ctypes callbacks) both show
   the same text. */
static void escape_percent(const char *msg, char *out, size_t n)
{
    size_t j = 0;
    for (size_t i = 0; msg[i] && j + 2 < n; i++) {
        if (msg[i] == '%') out[j++] = '%';
        out[j++] = msg[i];
    }
    out[j] = '\0';
}

static void put_int(void *dst, size_t i, double x) { ((int *)dst)[i] = (int)x; }
static double take_int(const void *src, size_t i) { return (double)((const int *)src)[i]; }
"""


_FMI2_API = r"""
/* ------------------------------------------------------------------------------------------
   FMI 2.0 Co-Simulation API
   ------------------------------------------------------------------------------------------ */
typedef struct {
    ShipData d;
    int mode;
    int logging;
    char *name;
    fmi2CallbackFunctions cb;
    char msg[512];
} Instance2;

static void log_msg2(Instance2 *in, fmi2Status status, const char *category, const char *msg)
{
    char buf[1100];
    if (!in->cb.logger || (status < fmi2Error && !in->logging)) return;
    escape_percent(msg, buf, sizeof(buf));
    in->cb.logger(in->cb.componentEnvironment, in->name, status, category, buf);
}

static fmi2Status fail2(Instance2 *in, const char *msg)
{
    log_msg2(in, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

@LIFE_API@

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    if (!instanceName) instanceName = "";
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError",
                              "this FMU supports Co-Simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "wrong GUID, expected " GUID);
        return NULL;
    }
    Instance2 *in = new_instance2(instanceName, loggingOn);
    if (!in) return NULL;
    in->cb = *functions;
    return in;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance2 *in = (Instance2 *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!live_has(in)) return fmi2Error;
    MODES(MODE_INSTANTIATED);
    if (!isfinite(startTime)) return fail2(in, "startTime is not finite");
    in->d.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance2 *in = (Instance2 *)c;
    if (!live_has(in)) return fmi2Error;
    MODES(MODE_INSTANTIATED);
    in->mode = MODE_INIT;
    core_states_from_parameters(&in->d);
    return fmi2OK;
}

static void put_bool2(void *dst, size_t i, double x) { ((fmi2Boolean *)dst)[i] = x != 0.0; }
static double take_bool2(const void *src, size_t i)
{
    return ((const fmi2Boolean *)src)[i] ? 1.0 : 0.0;
}

#define CHECKED2(call) do { Instance2 *in = (Instance2 *)c; if (!live_has(in)) return fmi2Error; \
    return (call) ? fmi2OK : fail2(in, in->msg); } while (0)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    CHECKED2(core_get(&in->d, in->mode, vr, nvr, 'R', value, put_double, in->msg,
                      sizeof(in->msg)));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    CHECKED2(core_get(&in->d, in->mode, vr, nvr, 'I', value, put_int, in->msg,
                      sizeof(in->msg)));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    CHECKED2(core_get(&in->d, in->mode, vr, nvr, 'B', value, put_bool2, in->msg,
                      sizeof(in->msg)));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Instance2 *in = (Instance2 *)c;
    (void)vr;
    (void)value;
    if (!live_has(in)) return fmi2Error;
    return nvr == 0 ? fmi2OK : fail2(in, "this FMU has no String variables");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    CHECKED2(core_set(&in->d, in->mode, vr, nvr, 'R', value, take_double, in->msg,
                      sizeof(in->msg)));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    CHECKED2(core_set(&in->d, in->mode, vr, nvr, 'I', value, take_int, in->msg,
                      sizeof(in->msg)));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    CHECKED2(core_set(&in->d, in->mode, vr, nvr, 'B', value, take_bool2, in->msg,
                      sizeof(in->msg)));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    Instance2 *in = (Instance2 *)c;
    (void)vr;
    (void)value;
    if (!live_has(in)) return fmi2Error;
    return nvr == 0 ? fmi2OK : fail2(in, "this FMU has no String variables");
}

@STATE_API@

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    Instance2 *in = (Instance2 *)c;
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    if (!live_has(in)) return fmi2Error;
    return fail2(in, "fmi2GetDirectionalDerivative is not supported "
                     "(providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    Instance2 *in = (Instance2 *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!live_has(in)) return fmi2Error;
    return fail2(in, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    Instance2 *in = (Instance2 *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!live_has(in)) return fmi2Error;
    return fail2(in, "fmi2GetRealOutputDerivatives is not supported "
                     "(maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECKED2(core_do_step(&in->d, &in->mode, currentCommunicationPoint, communicationStepSize,
                          __func__, in->msg, sizeof(in->msg)));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    Instance2 *in = (Instance2 *)c;
    if (!live_has(in)) return fmi2Error;
    return fail2(in, "fmi2CancelStep: steps are never asynchronous in this FMU");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Instance2 *in = (Instance2 *)c;
    (void)s;
    if (!live_has(in) || !value) return fmi2Error;
    *value = in->mode == MODE_ERROR ? fmi2Error : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance2 *in = (Instance2 *)c;
    if (!live_has(in) || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = in->d.time;
        return fmi2OK;
    }
    return fail2(in, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    Instance2 *in = (Instance2 *)c;
    (void)s; (void)value;
    if (!live_has(in)) return fmi2Error;
    return fail2(in, "fmi2GetIntegerStatus: no integer status is defined");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance2 *in = (Instance2 *)c;
    if (!live_has(in) || !value) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = in->mode == MODE_TERMINATED;
        return fmi2OK;
    }
    return fail2(in, "fmi2GetBooleanStatus: only fmi2Terminated is available");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Instance2 *in = (Instance2 *)c;
    (void)s; (void)value;
    if (!live_has(in)) return fmi2Error;
    return fail2(in, "fmi2GetStringStatus: no string status is defined");
}
"""


def c_source(fmi_version: int) -> str:
    """The complete C source of the FMU for FMI ``fmi_version`` (1, 2 or 3)."""
    head = [
        f"/* Generated by {GENERATOR} from fmus/model.py: do not edit. */",
        "#include <math.h>",
        "#include <pthread.h>",
        "#include <stdio.h>",
        "#include <stdlib.h>",
        "#include <string.h>",
    ]
    head.append({1: '#include "fmi1Functions.h"', 2: '#include "fmi2Functions.h"',
                 3: '#include "fmi3Functions.h"'}[fmi_version])
    head.append(f'#define GUID "{guid()}"')
    head.append(f"#define MAX_SUBSTEPS {model.MAX_SUBSTEPS}")
    parts = ["\n".join(head), _core_c(), _CORE_COMMON]
    if fmi_version != 1:  # FMI 1.0 has no FMU state
        parts.append(_CORE_STATE)
    if fmi_version != 3:
        parts.append(_CORE_FMI12)
    if fmi_version == 1:
        from fmus.fmi1 import FMI1_API

        parts.append(FMI1_API)
    elif fmi_version == 2:
        parts.append(_FMI2_API.replace("@STATE_API@", state_api(2))
                     .replace("@LIFE_API@", lifecycle_api(2)))
    else:
        from fmus.fmi3 import FMI3_API, fmi3_stubs

        parts.append(FMI3_API)
        parts.append(fmi3_stubs())
    return "\n".join(parts)


def write_sources(dest: Path, fmi_version: int) -> tuple[Path, Path]:
    """Write ``modelDescription.xml`` and ``ShipPlant.c`` into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    md = dest / "modelDescription.xml"
    md.write_text(model_description(fmi_version))
    c = dest / "ShipPlant.c"
    c.write_text(c_source(fmi_version))
    return md, c
