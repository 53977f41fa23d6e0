"""The FMU-state functions of the FMI 2.0 and 3.0 interfaces (get, set, free, the serialized
size, serialize, deserialize), rendered from one template per version: the two standards name
the types and functions differently (``fmi2FMUstate`` / ``fmi3FMUState``, ``fmi2Component`` /
``fmi3Instance``, ``DeSerialize`` / ``Deserialize``) and do the same.  Each calls the shared
core (``core_state_*`` in ``fmus/generate.py``)."""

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

_NAMES = {
    2: {"S": "fmi2Status", "p": "fmi2", "ST": "FMUstate", "H": "fmi2Component c", "h": "c",
        "T": "fmi2FMUstate", "V": "FMUstate", "I": "Instance2", "CK": "CHECKED2",
        "fail": "fail2", "DE": "DeSerialize"},
    3: {"S": "fmi3Status", "p": "fmi3", "ST": "FMUState", "H": "fmi3Instance instance",
        "h": "instance", "T": "fmi3FMUState", "V": "FMUState", "I": "Instance3",
        "CK": "CHECKED3", "fail": "fail3", "DE": "Deserialize"},
}


def state_api(fmi_version: int) -> str:
    """The C text of the six FMU-state functions for FMI ``fmi_version`` (2 or 3)."""
    return _TEMPLATE.format(**_NAMES[fmi_version])
