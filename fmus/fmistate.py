"""The functions the FMI 2.0 and 3.0 interfaces share, rendered from one template per version:
the FMU-state functions (get, set, free, the serialized size, serialize, deserialize) and the
lifecycle the two standards spell alike (the mode check, free, debug logging, leaving
initialization, terminate, reset).  The standards name the types and functions differently
(``fmi2FMUstate`` / ``fmi3FMUState``, ``fmi2Component`` / ``fmi3Instance``, ``DeSerialize`` /
``Deserialize``) and do the same.  Each calls the shared core (``core_*`` in
``fmus/generate.py``)."""

from __future__ import annotations

_TEMPLATE = r"""
{S} {p}Get{ST}({H}, {T} *{V})
{{
    {CK}(core_state_get(&in->d, in->mode, {V}, in->msg, sizeof(in->msg)));
}}

{S} {p}Set{ST}({H}, {T} {V})
{{
    {CK}(core_state_set(&in->d, &in->mode, {V}, in->msg, sizeof(in->msg)));
}}

{S} {p}Free{ST}({H}, {T} *{V})
{{
    {I} *in = ({I} *){h};
    if (!live_has(in)) return {p}Error;
    if ({V}) {{
        free(*{V});
        *{V} = NULL;
    }}
    return {p}OK;
}}

{S} {p}Serialized{ST}Size({H}, {T} {V}, size_t *size)
{{
    {I} *in = ({I} *){h};
    (void){V};
    if (!live_has(in)) return {p}Error;
    if (!size) return {fail}(in, "null size pointer");
    *size = STATE_BYTES;
    return {p}OK;
}}

{S} {p}Serialize{ST}({H}, {T} {V}, {p}Byte serializedState[],
                     size_t size)
{{
    {CK}(core_state_serialize({V}, (unsigned char *)serializedState, size, in->msg,
                              sizeof(in->msg)));
}}

{S} {p}{DE}{ST}({H}, const {p}Byte serializedState[],
                     size_t size, {T} *{V})
{{
    {CK}(core_state_deserialize((const unsigned char *)serializedState, size, {V},
                                in->msg, sizeof(in->msg)));
}}
"""

_LIFECYCLE = r"""
static {S} wrong_mode{n}({I} *in, const char *fn)
{{
    snprintf(in->msg, sizeof(in->msg), "%s may not be called in %s", fn, MODE_NAME[in->mode]);
    return {fail}(in, in->msg);
}}

#define {M}(...) do {{ const int ok_[] = {{__VA_ARGS__}}; int ok = 0; \
    for (size_t i_ = 0; i_ < sizeof(ok_) / sizeof(ok_[0]); i_++) ok |= ok_[i_] == in->mode; \
    if (!ok) return wrong_mode{n}(in, __func__); }} while (0)

/* A new instance named name, registered as live, in the instantiated mode; NULL when out of
   memory.  The caller sets the version's own fields (callbacks, environment). */
static {I} *new_instance{n}(const char *name, int logging)
{{
    {I} *in = ({I} *)calloc(1, sizeof({I}));
    if (!in) return NULL;
    in->name = (char *)malloc(strlen(name) + 1);
    if (!in->name) {{ free(in); return NULL; }}
    strcpy(in->name, name);
    in->logging = logging;
    in->mode = MODE_INSTANTIATED;
    core_reset(&in->d);
    if (!live_add(in)) {{ free(in->name); free(in); return NULL; }}
    return in;
}}

void {p}FreeInstance({H})
{{
    {I} *in = ({I} *){h};
    if (!live_remove(in)) return;  /* NULL, freed before, or not ours */
    free(in->name);
    free(in);
}}

{S} {p}SetDebugLogging({H}, {p}Boolean loggingOn, size_t nCategories,
                               const {p}String categories[])
{{
    {I} *in = ({I} *){h};
    (void)nCategories;
    (void)categories;
    if (!live_has(in)) return {p}Error;
    in->logging = loggingOn;
    return {p}OK;
}}

{S} {p}ExitInitializationMode({H})
{{
    {I} *in = ({I} *){h};
    if (!live_has(in)) return {p}Error;
    {M}(MODE_INIT);
    if (!core_check_parameters(in->d.v, in->msg, sizeof(in->msg))) {{
        in->mode = MODE_ERROR;
        return {fail}(in, in->msg);
    }}
    core_states_from_parameters(&in->d);
    in->mode = MODE_STEP;
    return {p}OK;
}}

{S} {p}Terminate({H})
{{
    {I} *in = ({I} *){h};
    if (!live_has(in)) return {p}Error;
    {M}(MODE_STEP, MODE_INIT, MODE_ERROR);
    in->mode = MODE_TERMINATED;
    return {p}OK;
}}

{S} {p}Reset({H})
{{
    {I} *in = ({I} *){h};
    if (!live_has(in)) return {p}Error;
    core_reset(&in->d);
    in->mode = MODE_INSTANTIATED;
    return {p}OK;
}}
"""

_NAMES = {
    2: {"S": "fmi2Status", "p": "fmi2", "ST": "FMUstate", "H": "fmi2Component c", "h": "c",
        "T": "fmi2FMUstate", "V": "FMUstate", "I": "Instance2", "CK": "CHECKED2",
        "fail": "fail2", "DE": "DeSerialize", "n": "2", "M": "MODES"},
    3: {"S": "fmi3Status", "p": "fmi3", "ST": "FMUState", "H": "fmi3Instance instance",
        "h": "instance", "T": "fmi3FMUState", "V": "FMUState", "I": "Instance3",
        "CK": "CHECKED3", "fail": "fail3", "DE": "Deserialize", "n": "3", "M": "MODES3"},
}


def state_api(fmi_version: int) -> str:
    """The C text of the six FMU-state functions for FMI ``fmi_version`` (2 or 3)."""
    return _TEMPLATE.format(**_NAMES[fmi_version])


def lifecycle_api(fmi_version: int) -> str:
    """The C text of the lifecycle functions FMI ``fmi_version`` (2 or 3) spells as the other
    does: the mode check (``wrong_mode``, its macro), a new instance's common part, free,
    debug logging, leaving initialization, terminate and reset."""
    return _LIFECYCLE.format(**_NAMES[fmi_version])
