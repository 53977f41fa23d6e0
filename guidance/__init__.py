"""Guidance: the path, virtual vessels with CBF safety filters, LOS guidance and the tracking
controller, the ship-level filter, targets and the adapters a third-party ship needs.  Public
face: ``from guidance import Path, SynergisticVS, LOSGuidance, ship_loop``; the names load on
first use."""

from typing import TYPE_CHECKING

from cosim.lazy import public

__all__, __getattr__, __dir__ = public(__name__, {
    "VSParams": "guidance.params",
    "TrackingParams": "guidance.params",
    "U_D": "guidance.params",
    "OMEGA_SAT": "guidance.params",
    "Path": "guidance.path",
    "Obstacle": "guidance.vessels",
    "VirtualVessel": "guidance.vessels",
    "ParticleVS": "guidance.vessels",
    "SynergisticVS": "guidance.vessels",
    "ModifiedObstacleVS": "guidance.modified",
    "SpeedUnicycleVS": "guidance.modified",
    "PotentialVS": "guidance.potential",
    "stop_conditions": "guidance.stops",
    "run_alone": "guidance.stops",
    "Target": "guidance.targets",
    "KinematicTarget": "guidance.targets",
    "LOSGuidance": "guidance.tracking",
    "BacksteppingController": "guidance.tracking",
    "ControllerParams": "guidance.tracking",
    "ShipFilter": "guidance.shipfilter",
    "ColregNominal": "guidance.colreg",
    "ColregTuning": "guidance.colreg",
    "classify": "guidance.colreg",
    "ship_loop": "guidance.loop",
    "PortMap": "guidance.ports",
    "ShipPlant": "guidance.plant",
    "PortMapError": "guidance.ports",
    "solve_1d": "guidance.qp",
    "solve_2d": "guidance.qp",
    "QPResult": "guidance.qp",
    "Nominal": "guidance.plugin",
    "Situation": "guidance.plugin",
    "Command": "guidance.plugin",
    "SBMPC": "guidance.sbmpc",
})

if TYPE_CHECKING:
    from guidance.colreg import ColregNominal as ColregNominal
    from guidance.colreg import ColregTuning as ColregTuning
    from guidance.colreg import classify as classify
    from guidance.loop import (
        ship_loop as ship_loop,
    )
    from guidance.modified import ModifiedObstacleVS as ModifiedObstacleVS
    from guidance.modified import SpeedUnicycleVS as SpeedUnicycleVS
    from guidance.params import OMEGA_SAT as OMEGA_SAT
    from guidance.params import U_D as U_D
    from guidance.params import TrackingParams as TrackingParams
    from guidance.params import VSParams as VSParams
    from guidance.path import (
        Path as Path,
    )
    from guidance.plant import ShipPlant as ShipPlant
    from guidance.plugin import Command as Command
    from guidance.plugin import Nominal as Nominal
    from guidance.plugin import Situation as Situation
    from guidance.ports import PortMap as PortMap
    from guidance.ports import PortMapError as PortMapError
    from guidance.potential import PotentialVS as PotentialVS
    from guidance.qp import QPResult as QPResult
    from guidance.qp import solve_1d as solve_1d
    from guidance.qp import solve_2d as solve_2d
    from guidance.sbmpc import SBMPC as SBMPC
    from guidance.shipfilter import (
        ShipFilter as ShipFilter,
    )
    from guidance.stops import run_alone as run_alone
    from guidance.stops import stop_conditions as stop_conditions
    from guidance.targets import KinematicTarget as KinematicTarget
    from guidance.targets import Target as Target
    from guidance.tracking import BacksteppingController as BacksteppingController
    from guidance.tracking import ControllerParams as ControllerParams
    from guidance.tracking import LOSGuidance as LOSGuidance
    from guidance.vessels import Obstacle as Obstacle
    from guidance.vessels import ParticleVS as ParticleVS
    from guidance.vessels import SynergisticVS as SynergisticVS
    from guidance.vessels import VirtualVessel as VirtualVessel
