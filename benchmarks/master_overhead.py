"""Master overhead per step: the bare plant FMU through the master vs a hand-written loop.

Both run in one process, side by side, on the same FMU (h = 0.1 s, RK4): the hand-written loop
calls FMPy's bound C functions (set 3 inputs, doStep, get 6 outputs) and stores the outputs in
a preallocated array; the master runs the same FMU through :class:`guidance.plant.ShipPlant` and
records the same six signals.  Prints µs per step for each and their ratio.
Run: ``python benchmarks/master_overhead.py``.
"""

from __future__ import annotations

import ctypes
import tempfile
import time

import numpy as np
from _fmpy_raw import open_fmu2

from cosim.execution import Execution
from cosim.system import SystemBuilder
from fmus.build import build_fmu
from guidance.plant import ShipPlant

N = 50_000
H = 0.1


def hand_loop(path: str) -> float:
    fmu, vr = open_fmu2(path, "hand")
    set_real, get_real = fmu._functions["fmi2SetReal"], fmu._functions["fmi2GetReal"]
    do_step = fmu._functions["fmi2DoStep"]
    comp = fmu.component
    in_vr = (ctypes.c_uint * 3)(*(vr[x] for x in ("tau_X", "tau_Y", "tau_N")))
    out_vr = (ctypes.c_uint * 6)(*(vr[x] for x in ("x", "y", "psi", "u", "v", "r")))
    in_val, out_val = (ctypes.c_double * 3)(1e5, 0.0, 1e6), (ctypes.c_double * 6)()
    rec = np.empty((N + 1, 6))
    t0 = time.perf_counter()
    get_real(comp, out_vr, 6, out_val)
    rec[0] = out_val[:6]
    for k in range(N):
        set_real(comp, in_vr, 3, in_val)
        if do_step(comp, k * H, H, 1) > 1:
            raise RuntimeError("doStep failed")
        get_real(comp, out_vr, 6, out_val)
        rec[k + 1] = out_val[:6]
    wall = time.perf_counter() - t0
    fmu.terminate()
    fmu.freeInstance()
    return wall / N * 1e6


def master(path: str) -> float:
    b = SystemBuilder()
    p = b.add(ShipPlant(path))
    p.set_many({"X": 1e5, "N": 1e6})
    ex = Execution(b.build(), H, record=[f"plant.{s}" for s in ("x", "y", "psi", "u", "v", "r")])
    res = ex.run(N * H)
    return res.wall_s / N * 1e6


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = str(build_fmu(tmp, 2))
        hand_loop(path), master(path)  # warm up
        h = min(hand_loop(path) for _ in range(3))
        m = min(master(path) for _ in range(3))
    print(f"hand-written FMPy loop : {h:7.2f} us/step")
    print(f"master (ShipPlant)     : {m:7.2f} us/step")
    print(f"overhead ratio         : {m / h:7.2f}  (master - hand = {m - h:.2f} us/step)")


if __name__ == "__main__":
    main()
