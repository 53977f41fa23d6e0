"""The closed loop (Fig. 2.3, docs/equations.md §6): VS + safety filter -> LOS -> controller
-> plant.

The VS does not read the own-ship (trajectory tracking); the plant has no direct feedthrough
from force to pose and velocity, so Gauss–Seidel resolves the loop within each step in the
order VS, LOS, controller, plant.
"""

from __future__ import annotations

from cosim.slave import Slave
from cosim.system import System, SystemBuilder
from guidance.tracking import (
    CTRL_IN,
    OS_SOURCES,
    VS_SOURCES,
    BacksteppingController,
    LOSGuidance,
)


def ship_loop(vs: Slave, plant: Slave, los: LOSGuidance | None = None,
              ctrl: BacksteppingController | None = None) -> System:
    """Wire a VS, a ship plant with logical ports (``guidance.ports.ShipPlant``), the LOS
    guidance and the controller into a checked :class:`~cosim.system.System`.  As a block
    (``SystemBuilder.add(loop, "own")``) it exports ``os_x, os_y, os_psi, os_u, os_v, os_r``,
    ``vs_x, vs_y`` and ``tau_X, tau_Y, tau_N``."""
    los = los or LOSGuidance()
    ctrl = ctrl or BacksteppingController()
    b = SystemBuilder()
    for s in (vs, los, ctrl, plant):
        b.add(s)
    for port, src in VS_SOURCES.items():
        b.connect(f"{vs.name}.{src}", f"{los.name}.{port}")
        if port in CTRL_IN:
            b.connect(f"{vs.name}.{src}", f"{ctrl.name}.{port}")
    for port, src in OS_SOURCES.items():
        b.connect(f"{plant.name}.{src}", f"{los.name}.{port}")
        b.connect(f"{plant.name}.{src}", f"{ctrl.name}.{port}")
    for port in ("x_e", "y_e", "chi_d", "chi_d_dot", "chi_d_ddot"):
        b.connect(f"{los.name}.{port}", f"{ctrl.name}.{port}")
    for f in ("X", "Y", "N"):
        b.connect(f"{ctrl.name}.{f}", f"{plant.name}.{f}")
    # as a block: the ship's pose and velocity, the VS position, the commanded forces
    for port in ("x", "y", "psi", "u", "v", "r"):
        b.export_output(f"os_{port}", f"{plant.name}.{port}")
    for port in ("x", "y"):
        b.export_output(f"vs_{port}", f"{vs.name}.{port}")
    for f in ("X", "Y", "N"):
        b.export_output(f"tau_{f}", f"{ctrl.name}.{f}")
    return b.build()
