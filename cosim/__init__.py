"""The generic co-simulation engine: the slave protocol, FMU slaves (FMI 1.0, 2.0, 3.0), the
checked system builder, and the fixed-step execution with its algorithms and observers.  It
imports no other package of this project and needs only numpy, pandas and FMPy.

Its public face (``docs/master.md``): ``from cosim import SystemBuilder, Execution, FMUSlave``;
the names load on first use."""

from typing import TYPE_CHECKING

from cosim.lazy import public

__all__, __getattr__, __dir__ = public(__name__, {
    "ShipCosimError": "cosim.errors",
    "UserError": "cosim.errors",
    "RunError": "cosim.errors",
    "UsageError": "cosim.errors",
    "UnknownNameError": "cosim.errors",
    "Slave": "cosim.slave",
    "PythonSlave": "cosim.slave",
    "Variable": "cosim.slave",
    "Ports": "cosim.slave",
    "SlaveError": "cosim.slave",
    "SlaveStateError": "cosim.slave",
    "FMUSlave": "cosim.fmu",
    "FMUError": "cosim.fmu",
    "read_description": "cosim.fmu",
    "SystemBuilder": "cosim.system",
    "System": "cosim.system",
    "Connection": "cosim.system",
    "WiringError": "cosim.system",
    "AlgebraicLoopError": "cosim.system",
    "Block": "cosim.block",
    "Algorithm": "cosim.algorithms",
    "GaussSeidel": "cosim.algorithms",
    "Jacobi": "cosim.algorithms",
    "Observer": "cosim.observers",
    "Recorder": "cosim.observers",
    "StopCondition": "cosim.observers",
    "Progress": "cosim.observers",
    "Execution": "cosim.execution",
    "RunResult": "cosim.execution",
    "SimulationError": "cosim.execution",
    "FMUSystem": "cosim.fmu_system",
    "Structure": "cosim.plant_system",
    "load_structure": "cosim.plant_system",
    "StructureError": "cosim.plant_system",
})

if TYPE_CHECKING:
    from cosim.algorithms import Algorithm as Algorithm
    from cosim.algorithms import GaussSeidel as GaussSeidel
    from cosim.algorithms import Jacobi as Jacobi
    from cosim.block import Block as Block
    from cosim.errors import RunError as RunError
    from cosim.errors import ShipCosimError as ShipCosimError
    from cosim.errors import UnknownNameError as UnknownNameError
    from cosim.errors import UsageError as UsageError
    from cosim.errors import UserError as UserError
    from cosim.execution import Execution as Execution
    from cosim.execution import RunResult as RunResult
    from cosim.execution import SimulationError as SimulationError
    from cosim.fmu import FMUError as FMUError
    from cosim.fmu import FMUSlave as FMUSlave
    from cosim.fmu import read_description as read_description
    from cosim.fmu_system import FMUSystem as FMUSystem
    from cosim.observers import Observer as Observer
    from cosim.observers import Progress as Progress
    from cosim.observers import Recorder as Recorder
    from cosim.observers import StopCondition as StopCondition
    from cosim.plant_system import Structure as Structure
    from cosim.plant_system import StructureError as StructureError
    from cosim.plant_system import load_structure as load_structure
    from cosim.slave import Ports as Ports
    from cosim.slave import PythonSlave as PythonSlave
    from cosim.slave import Slave as Slave
    from cosim.slave import SlaveError as SlaveError
    from cosim.slave import SlaveStateError as SlaveStateError
    from cosim.slave import Variable as Variable
    from cosim.system import AlgebraicLoopError as AlgebraicLoopError
    from cosim.system import Connection as Connection
    from cosim.system import System as System
    from cosim.system import SystemBuilder as SystemBuilder
    from cosim.system import WiringError as WiringError
