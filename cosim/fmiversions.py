"""What differs between FMI 1.0, 2.0 and 3.0 Co-Simulation, one strategy per version (as
FMPy's ``fmi1``/``fmi2``/``fmi3`` modules are one binding per version): the function prefix,
the variable types and their C types, where the binary lies, how an instance is made and
initialized, and the shape of the array and step calls.  :class:`~cosim.fmu.FMUSlave` holds
one of them and never asks which version it runs (docs/master.md, "FMU slaves").
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Mapping
from functools import partial
from typing import Any, Protocol

#: the FMI 1.0 functions FMPy 0.3.x declares as returning a string: an error status would be
#: read as a pointer (a crash) and hidden; the standard's return type is fmiStatus, an int
_FMI1_STATUS_FUNCTIONS = ("fmi1InitializeSlave", "fmi1DoStep", "fmi1CancelStep",
                          "fmi1GetStatus", "fmi1GetRealStatus", "fmi1GetIntegerStatus",
                          "fmi1GetBooleanStatus", "fmi1GetStringStatus",
                          "fmi1SetRealInputDerivatives", "fmi1GetRealOutputDerivatives")

#: ``(values, n)`` into an FMI array get or set of one instance: its status
ArrayCall = Callable[[Any, int, Any], int]


class Host(Protocol):
    """What a version's initialization needs of the slave it initializes."""

    name: str
    start: dict[str, float]

    def _log(self, *args: Any) -> None: ...

    def _checked(self, call: str, fn: Callable[..., Any], *args: Any) -> Any: ...

    def _set_start(self, values: Mapping[str, float]) -> None: ...

    def _fail(self, call: str, status: int | None, n0: int, extra: str = "") -> Exception: ...


class FMIVersion:
    """One FMI version's calls (a strategy): subclasses say what differs."""

    version = 0
    #: the prefix of the C function names FMPy binds
    prefix = ""
    #: each numeric variable type: the get/set call's type suffix and the C type of a value
    kinds: dict[str, tuple[str, Any]] = {}
    #: the type of the master's doubles (its one-call path)
    real = "Real"
    #: whether the model description declares direct feedthrough (FMI 1.0 does not)
    declares_feedthrough = True

    def platform(self) -> str:
        """The folder of this platform's binary under ``binaries/``."""
        import fmpy

        return str(fmpy.platform)

    def initialize(self, host: Host, kw: dict[str, Any], t0: float) -> Any:
        """A new FMPy instance of the FMU (``host._fmu`` from the moment it exists, so that
        a failure on the way is cleaned up), instantiated, given ``host.start`` and
        initialized at ``t0``; every call checked through ``host._checked``."""
        raise NotImplementedError

    def array(self, fn: Any, comp: Any) -> ArrayCall:
        """``fn`` (a get or set of values) bound to the instance ``comp``."""
        return partial(fn, comp)

    def step(self, fn: Any, comp: Any) -> Callable[[float, float], int]:
        """``fn`` (the DoStep function) bound to ``comp``: ``step(t, h)`` -> status."""
        return lambda t, h: fn(comp, t, h, 1)


class FMI1(FMIVersion):
    version, prefix = 1, "fmi1"
    kinds = {"Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
             "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_char)}
    # FMI 1.0 Co-Simulation outputs are defined at communication points only
    declares_feedthrough = False

    def initialize(self, host: Host, kw: dict[str, Any], t0: float) -> Any:
        from fmpy.fmi1 import FMU1Slave, fmi1CallbackFunctions, fmi1CallbackLoggerTYPE
        from fmpy.fmi1 import defaultCallbacks as defaults1  # noqa: N813

        fmu = host._fmu = FMU1Slave(**kw)  # type: ignore[attr-defined]
        for fn in _FMI1_STATUS_FUNCTIONS:
            fmu._functions[fn].restype = ctypes.c_int
        cb = fmi1CallbackFunctions()
        host._logger_ref = fmi1CallbackLoggerTYPE(host._log)  # type: ignore[attr-defined]
        cb.logger = host._logger_ref  # type: ignore[attr-defined]
        cb.allocateMemory, cb.freeMemory = defaults1.allocateMemory, defaults1.freeMemory
        cb.stepFinished = None
        host._checked("fmiInstantiateSlave", fmu.instantiate,
                      "application/x-fmu-sharedlibrary", 0, 0, 0, cb)
        if not fmu.component:
            raise host._fail("fmiInstantiateSlave", None, 0)
        host._set_start(host.start)
        host._checked("fmiInitializeSlave", fmu.initialize, t0)
        return fmu


class FMI2(FMIVersion):
    version, prefix = 2, "fmi2"
    kinds = {"Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
             "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_int)}

    def initialize(self, host: Host, kw: dict[str, Any], t0: float) -> Any:
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import defaultCallbacks as defaults2  # noqa: N813

        fmu = host._fmu = FMU2Slave(**kw)  # type: ignore[attr-defined]
        cb = fmi2CallbackFunctions()
        host._logger_ref = fmi2CallbackLoggerTYPE(host._log)  # type: ignore[attr-defined]
        cb.logger = host._logger_ref  # type: ignore[attr-defined]
        cb.allocateMemory, cb.freeMemory = defaults2.allocateMemory, defaults2.freeMemory
        host._cb = cb  # type: ignore[attr-defined]  # kept alive while the instance lives
        host._checked("fmi2Instantiate", fmu.instantiate, False, cb, True)
        host._checked("fmi2SetupExperiment", fmu.setupExperiment, None, t0)
        host._checked("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        host._set_start(host.start)
        host._checked("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        return fmu


class FMI3(FMIVersion):
    version, prefix, real = 3, "fmi3", "Float64"
    kinds = {
        "Float64": ("Float64", ctypes.c_double), "Float32": ("Float32", ctypes.c_float),
        "Int8": ("Int8", ctypes.c_int8), "UInt8": ("UInt8", ctypes.c_uint8),
        "Int16": ("Int16", ctypes.c_int16), "UInt16": ("UInt16", ctypes.c_uint16),
        "Int32": ("Int32", ctypes.c_int32), "UInt32": ("UInt32", ctypes.c_uint32),
        "Int64": ("Int64", ctypes.c_int64), "UInt64": ("UInt64", ctypes.c_uint64),
        "Enumeration": ("Int64", ctypes.c_int64), "Boolean": ("Boolean", ctypes.c_bool)}

    def platform(self) -> str:
        import fmpy

        return str(fmpy.platform_tuple)

    def initialize(self, host: Host, kw: dict[str, Any], t0: float) -> Any:
        from fmpy.fmi3 import FMU3Slave

        fmu = host._fmu = FMU3Slave(**kw)  # type: ignore[attr-defined]
        host._checked("fmi3InstantiateCoSimulation", fmu.instantiate, False, True, False,
                      False, host._log)
        host._checked("fmi3EnterInitializationMode", fmu.enterInitializationMode, None, t0)
        host._set_start(host.start)
        host._checked("fmi3ExitInitializationMode", fmu.exitInitializationMode)
        return fmu

    def array(self, fn: Any, comp: Any) -> ArrayCall:
        # FMI 3.0 also takes the number of values (one per variable: no arrays here)
        return lambda vr, n, val: fn(comp, vr, n, val, n)

    def step(self, fn: Any, comp: Any) -> Callable[[float, float], int]:
        # eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime
        out = (ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double())
        r1, r2, r3, r4 = (ctypes.byref(x) for x in out)
        return lambda t, h: fn(comp, t, h, True, r1, r2, r3, r4)


#: the strategies by major version
VERSIONS: dict[int, FMIVersion] = {1: FMI1(), 2: FMI2(), 3: FMI3()}


def of(fmi_version: str) -> FMIVersion:
    """The strategy of a model description's ``fmiVersion`` (``"2.0"``, ``"3.0"``, ...)."""
    return VERSIONS[int(fmi_version.split(".")[0])]
