"""Cost of one plant-FMU communication step through FMPy, in one process, side by side.

Prints µs per ``doStep`` (h = 0.1 s, RK4 with one internal step) through FMPy's Python
wrapper and through the bound C function that the co-simulation master calls, plus the cost
of a set-inputs + doStep + get-outputs round trip.  Run: ``python benchmarks/fmu_step.py``.
"""

from __future__ import annotations

import ctypes
import tempfile
import time

from _fmpy_raw import open_fmu2

from fmus.build import build_fmu


def main(n: int = 50_000) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu(tmp, 2)
        fmu, vr = open_fmu2(str(path), "b")
        h = 0.1

        t0 = time.perf_counter()
        for k in range(n):
            fmu.doStep(k * h, h)
        wrapped = (time.perf_counter() - t0) / n * 1e6

        do_step = fmu._functions["fmi2DoStep"]
        comp = fmu.component
        t0 = time.perf_counter()
        for k in range(n):
            do_step(comp, k * h, h, 1)
        raw = (time.perf_counter() - t0) / n * 1e6

        set_real, get_real = fmu._functions["fmi2SetReal"], fmu._functions["fmi2GetReal"]
        in_vr = (ctypes.c_uint * 3)(*(vr[x] for x in ("tau_X", "tau_Y", "tau_N")))
        out_names = ("x", "y", "psi", "u", "v", "r")
        out_vr = (ctypes.c_uint * 6)(*(vr[x] for x in out_names))
        in_val, out_val = (ctypes.c_double * 3)(), (ctypes.c_double * 6)()
        t0 = time.perf_counter()
        for k in range(n):
            in_val[0] = 1e5
            set_real(comp, in_vr, 3, in_val)
            do_step(comp, k * h, h, 1)
            get_real(comp, out_vr, 6, out_val)
        trip = (time.perf_counter() - t0) / n * 1e6
        fmu.terminate()
        fmu.freeInstance()
    print(f"doStep via FMPy wrapper        : {wrapped:7.2f} us")
    print(f"doStep via bound C function    : {raw:7.2f} us")
    print(f"set 3 + doStep + get 6 (bound) : {trip:7.2f} us")
    print(f"wrapper / bound ratio          : {wrapped / raw:7.2f}")


if __name__ == "__main__":
    main()
