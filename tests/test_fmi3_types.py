"""FMI 3.0 variables that are not Float64 (issue 13): a minimal FMU in the style of the
Modelica Reference-FMUs' ``Feedthrough`` (Float32, Int32 and Boolean inputs fed through to
outputs), built here with gcc, read and written through their own calls."""

from __future__ import annotations

import struct
import subprocess
import zipfile
from pathlib import Path

import pytest

from cosim.fmu import FMUSlave

MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Feedthrough32"
    instantiationToken="{8c4e810f-3df3-4a00-8276-176fa3c9f000}">
  <CoSimulation modelIdentifier="Feedthrough32" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float32 name="k" valueReference="1" causality="parameter" variability="fixed" start="1"/>
    <Float32 name="Float32_in" valueReference="2" causality="input" start="0"/>
    <Float32 name="Float32_out" valueReference="3" causality="output"/>
    <Int32 name="Int32_in" valueReference="4" causality="input" start="0"/>
    <Int32 name="Int32_out" valueReference="5" causality="output"/>
    <Boolean name="Boolean_in" valueReference="6" causality="input" start="false"/>
    <Boolean name="Boolean_out" valueReference="7" causality="output"/>
    <Float64 name="Float64_in" valueReference="8" causality="input" start="0"/>
    <Float64 name="Float64_out" valueReference="9" causality="output"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies="2"/>
    <Output valueReference="5" dependencies="4"/>
    <Output valueReference="7" dependencies="6"/>
    <Output valueReference="9" dependencies="8"/>
  </ModelStructure>
</fmiModelDescription>
"""

#: the model: out = in for each type (Float32 times the parameter k); variables by reference
C_MODEL = r"""
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <stddef.h>
typedef struct { double t; float k, f_in; int32_t i_in; bool b_in; double d_in; } M;
#define OK 0
#define ERR 3
void *fmi3InstantiateCoSimulation(const char *n, const char *tok, const char *res, bool vis,
    bool log, bool ev, bool early, const void *req, size_t nreq, void *env, void *logm,
    void *upd) {
  M *m = calloc(1, sizeof(M)); m->k = 1.0f; return m; }
void fmi3FreeInstance(void *m) { free(m); }
int fmi3EnterInitializationMode(void *m, bool tol, double t, double t0, bool st, double t1) {
  ((M *)m)->t = t0; return OK; }
int fmi3ExitInitializationMode(void *m) { return OK; }
int fmi3Terminate(void *m) { return OK; }
int fmi3DoStep(void *m, double t, double h, bool nep, bool *ev, bool *term, bool *early,
    double *last) { ((M *)m)->t = t + h; *ev = *term = *early = false; *last = t + h;
  return OK; }
int fmi3GetFloat32(void *p, const uint32_t *vr, size_t n, float *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) {
    if (vr[i] == 1) v[i] = m->k; else if (vr[i] == 2) v[i] = m->f_in;
    else if (vr[i] == 3) v[i] = m->k * m->f_in; else return ERR; } return OK; }
int fmi3SetFloat32(void *p, const uint32_t *vr, size_t n, const float *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) {
    if (vr[i] == 1) m->k = v[i]; else if (vr[i] == 2) m->f_in = v[i]; else return ERR; }
  return OK; }
int fmi3GetInt32(void *p, const uint32_t *vr, size_t n, int32_t *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) {
    if (vr[i] == 4 || vr[i] == 5) v[i] = m->i_in; else return ERR; } return OK; }
int fmi3SetInt32(void *p, const uint32_t *vr, size_t n, const int32_t *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) { if (vr[i] == 4) m->i_in = v[i]; else return ERR; }
  return OK; }
int fmi3GetBoolean(void *p, const uint32_t *vr, size_t n, bool *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) {
    if (vr[i] == 6 || vr[i] == 7) v[i] = m->b_in; else return ERR; } return OK; }
int fmi3SetBoolean(void *p, const uint32_t *vr, size_t n, const bool *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) { if (vr[i] == 6) m->b_in = v[i]; else return ERR; }
  return OK; }
int fmi3GetFloat64(void *p, const uint32_t *vr, size_t n, double *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) {
    if (vr[i] == 0) v[i] = m->t; else if (vr[i] == 8 || vr[i] == 9) v[i] = m->d_in;
    else return ERR; } return OK; }
int fmi3SetFloat64(void *p, const uint32_t *vr, size_t n, const double *v, size_t nv) {
  M *m = p; for (size_t i = 0; i < n; i++) { if (vr[i] == 8) m->d_in = v[i]; else return ERR; }
  return OK; }
const char *fmi3GetVersion(void) { return "3.0"; }
"""


def _exported(fmu: Path, tmp: Path) -> list[str]:
    """The FMI 3 functions the project's own FMI 3 FMU exports: the set FMPy binds."""
    with zipfile.ZipFile(fmu) as z:
        so = next(n for n in z.namelist() if n.endswith(".so"))
        (tmp / "own.so").write_bytes(z.read(so))
    out = subprocess.run(["nm", "-D", "--defined-only", str(tmp / "own.so")], check=True,
                         capture_output=True, text=True).stdout
    return sorted({ln.split()[-1] for ln in out.splitlines() if " fmi3" in ln})


@pytest.fixture(scope="module")
def feedthrough32(tmp_path_factory: pytest.TempPathFactory, fmu3: Path) -> Path:
    import fmpy

    d = tmp_path_factory.mktemp("ft32")
    done = {"fmi3InstantiateCoSimulation", "fmi3FreeInstance", "fmi3EnterInitializationMode",
            "fmi3ExitInitializationMode", "fmi3Terminate", "fmi3DoStep", "fmi3GetVersion",
            *(f"fmi3{a}{t}" for a in ("Get", "Set")
              for t in ("Float32", "Int32", "Boolean", "Float64"))}
    stubs = "".join(f"int {n}(void) {{ return 3; }}\n" for n in _exported(fmu3, d)
                    if n not in done)
    (d / "m.c").write_text(C_MODEL + stubs, encoding="utf-8")
    so = d / "Feedthrough32.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-o", str(so), str(d / "m.c")],
                   check=True, capture_output=True)
    fmu = d / "Feedthrough32.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", MD)
        z.write(so, f"binaries/{fmpy.platform_tuple}/Feedthrough32.so")
    return fmu


def _f32(x: float) -> float:
    return struct.unpack("f", struct.pack("f", x))[0]


def test_float32_integer_and_boolean_variables_round_trip(feedthrough32: Path) -> None:
    """Each input through its own type's setter, each output back through its getter: a
    Float32 at single precision (times its Float32 parameter, set as a start value), an
    Int32 rounded to the nearest integer, a Boolean true for any non-zero signal; Float64
    unchanged.  Read as Float64 instead, the FMU refuses the call (the earlier failure)."""
    s = FMUSlave(feedthrough32, "ft", start={"k": 2.0})
    assert [v.name for v in s.inputs] == ["Float32_in", "Int32_in", "Boolean_in", "Float64_in"]
    s.setup(0.0)
    try:
        s.set_many({"Float32_in": 0.1, "Int32_in": 2.6, "Boolean_in": 3.0, "Float64_in": 0.1})
        s.publish(0.0)
        assert s.get("Float32_out") == _f32(2.0) * _f32(0.1) != 0.2
        assert s.get("Int32_out") == 3.0 and s.get("Boolean_out") == 1.0
        assert s.get("Float64_out") == 0.1
        s.set_many({"Int32_in": -7.4, "Boolean_in": 0.0})
        s.do_step(0.0, 0.5)
        assert s.get("Int32_out") == -7.0 and s.get("Boolean_out") == 0.0
        assert s.get("Float32_out") == pytest.approx(0.2, rel=1e-7)
        with pytest.raises(Exception, match="fmi3GetFloat64"):  # the wrong call is refused
            s._fmu.getFloat64([3])
    finally:
        s.terminate()
