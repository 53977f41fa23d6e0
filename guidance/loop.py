"""The closed loop (Fig. 2.3, docs/equations.md §6): VS + safety filter -> LOS -> controller
-> plant.

The VS does not read the own-ship (trajectory tracking); the plant has no direct feedthrough
from force to pose and velocity, so Gauss–Seidel resolves the loop within each step in the
order VS, LOS, controller, plant.
"""

from __future__ import annotations

from cosim.slave import Slave
from cosim.system import System, SystemBuilder
from guidance.shipfilter import ShipFilter
from guidance.tracking import (
    CTRL_IN,
    OS_SOURCES,
    VS_SOURCES,
    BacksteppingController,
    LOSGuidance,
)


def ship_loop(vs: Slave, plant: Slave, los: LOSGuidance | None = None,
              ctrl: BacksteppingController | None = None,
              ship_filter: ShipFilter | None = None) -> System:
    """Wire a VS, a ship plant with logical ports (``guidance.plant.ShipPlant``), the LOS
    guidance and the controller into a checked :class:`~cosim.system.System`.  As a block
    (``SystemBuilder.add(loop, "own")``) it exports ``os_x, os_y, os_psi, os_u, os_v, os_r``,
    ``vs_x, vs_y`` and ``tau_X, tau_Y, tau_N`` (the controller's force).  A ``ship_filter``
    (docs/equations.md §12) sits between the controller and the plant."""
    los = los or LOSGuidance()
    ctrl = ctrl or BacksteppingController()
    b = SystemBuilder()
    for s in (vs, los, ctrl, plant) + ((ship_filter,) if ship_filter is not None else ()):
        b.add(s)
    for port, src in VS_SOURCES.items():
        b.connect(f"{vs.name}.{src}", f"{los.name}.{port}")
        if port in CTRL_IN:
            b.connect(f"{vs.name}.{src}", f"{ctrl.name}.{port}")
    for port, src in OS_SOURCES.items():
        b.connect(f"{plant.name}.{src}", f"{los.name}.{port}")
        b.connect(f"{plant.name}.{src}", f"{ctrl.name}.{port}")
        if f"own_{src}" in vs.input_index:  # a plug-in nominal reads the own ship
            b.connect(f"{plant.name}.{src}", f"{vs.name}.own_{src}")
    for port in ("x_e", "y_e", "chi_d", "chi_d_dot", "chi_d_ddot"):
        b.connect(f"{los.name}.{port}", f"{ctrl.name}.{port}")
    _forces(b, ctrl, plant, ship_filter)
    # as a block: the ship's pose and velocity, the VS position, the commanded forces
    for port in ("x", "y", "psi", "u", "v", "r"):
        b.export_output(f"os_{port}", f"{plant.name}.{port}")
    for port in ("x", "y"):
        b.export_output(f"vs_{port}", f"{vs.name}.{port}")
    for f in ("X", "Y", "N"):
        b.export_output(f"tau_{f}", f"{ctrl.name}.{f}")
    return b.build()


def _forces(b: SystemBuilder, ctrl: Slave, plant: Slave, ship_filter: ShipFilter | None) -> None:
    """The controller's force into the plant, through the ship filter if there is one (it
    also reads the plant's pose and velocity)."""
    if ship_filter is None:
        for f in ("X", "Y", "N"):
            b.connect(f"{ctrl.name}.{f}", f"{plant.name}.{f}")
        return
    fn = ship_filter.name
    for f in ("X", "Y", "N"):
        b.connect(f"{ctrl.name}.{f}", f"{fn}.{f}_c")
        b.connect(f"{fn}.{f}", f"{plant.name}.{f}")
    for port in ("x", "y", "psi", "u", "v", "r"):
        b.connect(f"{plant.name}.{port}", f"{fn}.{port}")
