"""Shared by the benchmarks: an FMI 2.0 FMU opened with plain FMPy, initialized at t = 0."""

from __future__ import annotations

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def open_fmu2(path: str, name: str) -> tuple[FMU2Slave, dict[str, int]]:
    """The initialized FMU and its value references by variable name."""
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}
