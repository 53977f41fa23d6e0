"""Plain FMPy access to an FMU with the logger's messages captured (for the FMU's own tests)."""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave


class RawFMU:
    """An instantiated FMU (FMI 2 or 3) whose logged messages land in ``messages``."""

    def __init__(self, path: Path, name: str = "ship") -> None:
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.version = 2 if self.md.fmiVersion.startswith("2") else 3
        mi = self.md.coSimulation.modelIdentifier
        if self.version == 2:
            self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                                 modelIdentifier=mi, instanceName=name)
            cb = fmi2CallbackFunctions()
            self._logger = fmi2CallbackLoggerTYPE(self._log2)
            cb.logger = self._logger
            cb.allocateMemory = defaultCallbacks.allocateMemory
            cb.freeMemory = defaultCallbacks.freeMemory
            self.fmu.instantiate(callbacks=cb)
        else:
            self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                                 modelIdentifier=mi, instanceName=name)
            self.fmu.instantiate(logMessage=self._log3)

    def _log2(self, env, name, status, category, message) -> None:
        self.messages.append(message.decode())

    def _log3(self, env, status, category, message) -> None:
        self.messages.append(message.decode())

    def set(self, values: Mapping[str, float]) -> None:
        for k, x in values.items():
            t = self.types[k]
            if t in ("Real", "Float64"):
                (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)(
                    [self.vr[k]], [float(x)])
            elif t in ("Integer", "Int32"):
                (self.fmu.setInteger if self.version == 2 else self.fmu.setInt32)(
                    [self.vr[k]], [int(x)])
            else:
                self.fmu.setBoolean([self.vr[k]], [bool(x)])

    def get(self, names: list[str]) -> list[float]:
        f = self.fmu.getReal if self.version == 2 else self.fmu.getFloat64
        return list(f([self.vr[n] for n in names]))

    def init(self, params: Mapping[str, float] | None = None) -> None:
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if params:
            self.set(params)
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self) -> None:
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)
