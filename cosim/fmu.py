"""FMU slaves on FMPy: FMI 1.0, 2.0 and 3.0 Co-Simulation.

Value references are resolved once at construction; the inner loop calls the bound C
functions with preallocated ctypes arrays.  Every FMI status is checked: anything worse than
a warning becomes an :class:`FMUError` naming the FMU instance, the call and the messages the
FMU logged during it.

Every numeric variable goes through the call of its own type (FMI 3.0 Float32, the integer
types and Boolean; FMI 2.0/1.0 Integer and Boolean), converted to and from the master's
doubles; an FMU of Float64 (Real) variables only keeps one call per direction.

Direct feedthrough is read from ``ModelStructure`` (FMI 2.0/3.0): an output depends on an input
when the input is among its ``dependencies``; an output without the attribute depends on
every input, as the standard says.  FMI 1.0 Co-Simulation has no such information and its
outputs are defined at communication points only, so FMI 1.0 slaves count as having no
feedthrough.  ``feedthrough=False`` overrides the model description for FMUs known to have
none that do not say so.
"""

from __future__ import annotations

import ctypes
import tempfile
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

from cosim.errors import FMULoadError, RunError, UnknownNameError
from cosim.fmiversions import of as fmi_of
from cosim.interrupt import deferred, remove_tree
from cosim.slave import Slave, Variable


def _gil_held(fmu: Any) -> tuple[dict[str, Any], ctypes.PyDLL | None]:
    """FMPy's bound FMI functions of ``fmu``, the same C functions called through
    :class:`ctypes.PyDLL` (which keeps the GIL during the call) where the library can be
    opened so; FMPy's own functions otherwise.  The FMU's callbacks into Python (the logger,
    a PythonFMU) run in the calling thread, which holds the GIL already.  Also returns that
    second opening of the library, for :func:`_unload` once the instance is freed (it holds
    the library loaded: each run would leave its unpacked copy mapped in the process)."""
    funcs = fmu._functions
    name = getattr(getattr(fmu, "dll", None), "_name", None)
    if not name:
        return funcs, None
    try:
        lib = ctypes.PyDLL(name)
    except OSError:
        return funcs, None
    out = dict(funcs)
    for k, fn in funcs.items():
        try:
            g = getattr(lib, fn.__name__)
        except (AttributeError, TypeError):
            continue
        g.argtypes, g.restype = fn.argtypes, fn.restype
        out[k] = g
    return out, lib


def _unload(lib: ctypes.PyDLL | None) -> None:
    """Let go of :func:`_gil_held`'s opening of an FMU's library, after FMPy let go of its own
    (its ``freeInstance``): the library is then unloaded, not left mapped from the unpacked
    folder that is removed (a worker running thousands of cases held thousands of copies)."""
    if lib is not None:
        from fmpy import freeLibrary

        freeLibrary(lib._handle)


def settable(var: Any) -> bool:
    """Whether a variable takes a start value: a parameter or an input (FMI 1.0: also an
    internal variable of variability ``parameter``, FMI 1.0's parameters)."""
    return var.causality in ("parameter", "input", None) or (
        var.causality == "internal" and getattr(var, "variability", None) == "parameter")


class _Group:
    """The variables of one FMI type among a slave's inputs or outputs: their value
    references, a value buffer of the type's C type, and their indices in ``u`` or ``y``."""

    def __init__(self, kind: str, ctype: Any, vrs: list[int], idx: list[int]) -> None:
        self.kind, self.ctype, self.idx = kind, ctype, tuple(idx)
        self.n = len(idx)
        self.vr = (ctypes.c_uint * self.n)(*vrs)
        self.val = (ctype * self.n)()
        self.integer = ctype not in (ctypes.c_double, ctypes.c_float)
        self.boolean = kind == "Boolean"
        self.get: Any = None
        self.set: Any = None
        #: the calls' names in an error message (formatted once, not at every call)
        self.get_what = self.set_what = ""


def _groups(kinds: dict[str, tuple[str, Any]], variables: list[Any]) -> list[_Group]:
    by: dict[str, tuple[Any, list[int], list[int]]] = {}
    for i, v in enumerate(variables):
        kind, ctype = kinds[v.type]
        g = by.setdefault(kind, (ctype, [], []))
        g[1].append(v.valueReference)
        g[2].append(i)
    return [_Group(k, c, vrs, idx) for k, (c, vrs, idx) in by.items()]


_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class FMUError(RunError):
    """An FMI call failed: names the FMU instance, the call, its status and logged text."""


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= 300 else text[:297] + "..."


def read_description(path: str | Path) -> Any:
    """FMPy's model description of the Co-Simulation FMU at ``path``, checked for what the
    master needs: a readable zip with a valid ``modelDescription.xml`` of FMI 1.0, 2.0 or
    3.0, a Co-Simulation interface and a binary for this platform.  Anything else is an
    :class:`~cosim.errors.FMULoadError` naming the file."""
    p = Path(path)
    if p.is_dir():
        raise FMULoadError(f"FMU {p}: is a directory, not an .fmu file")
    if not p.is_file():
        if p.exists():  # a FIFO, socket or device: never opened (it could block)
            raise FMULoadError(f"FMU {p}: not a regular file")
        raise FMULoadError(f"FMU {p}: no such file")
    try:
        with zipfile.ZipFile(p) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError) as e:
        raise FMULoadError(f"FMU {p}: not an FMU (zip) archive ({_one_line(e)})") from None
    if "modelDescription.xml" not in names:
        raise FMULoadError(f"FMU {p}: the archive has no modelDescription.xml")
    try:
        md = read_model_description(str(p))
    except Exception as e:
        raise FMULoadError(f"FMU {p}: invalid modelDescription.xml: {_one_line(e)}") from None
    if md.fmiVersion.split(".")[0] not in ("1", "2", "3"):
        raise FMULoadError(f"FMU {p}: FMI version {md.fmiVersion} is not supported "
                           "(1.0, 2.0 or 3.0)")
    if md.coSimulation is None:
        raise FMULoadError(f"FMU {p}: has no Co-Simulation interface (Model Exchange only); "
                           "this master steps Co-Simulation FMUs")
    _check_binary(p, md, names)
    return md


def _declare(v: Any, causality: str) -> Variable:
    """A slave variable from FMPy's description of an FMU variable (unit from the variable or
    its declared type; a start value only where it is a number)."""
    unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None) or ""
    try:
        start = None if v.start is None else float(v.start)
    except (TypeError, ValueError):
        start = None
    return Variable(v.name, causality, unit, start, v.description or "")  # type: ignore[arg-type]


def _check_binary(p: Path, md: Any, names: list[str]) -> None:
    import fmpy

    plat = fmi_of(md.fmiVersion).platform()
    mi = md.coSimulation.modelIdentifier
    want = f"binaries/{plat}/{mi}{fmpy.sharedLibraryExtension}"
    if want not in names:
        have = sorted({n.split("/")[1] for n in names
                       if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
        raise FMULoadError(f"FMU {p}: no binary for this platform ({want} is missing; the FMU "
                           f"has binaries for: {', '.join(have) or 'none'})")


#: at most this many log messages of an FMU are kept (a broken plant can log thousands)
LOG_CAP = 1000


class FMUSlave(Slave):
    """A Co-Simulation FMU as a slave.

    Parameters
    ----------
    path: the ``.fmu`` file.
    name: the slave (and FMU instance) name.
    start: values set before initialization, by FMU variable name (parameters, inputs).
    feedthrough: ``None`` to read it from the model description, ``False`` to assume none.
    outputs: restrict the slave's outputs to these FMU variables (default: all Real outputs).
    model_description: FMPy's parsed model description of ``path``, if already read.
    """

    def __init__(self, path: str | Path, name: str,
                 start: Mapping[str, float] | None = None,
                 feedthrough: bool | None = None,
                 outputs: Sequence[str] | None = None,
                 model_description: Any = None) -> None:
        self.path = Path(path)
        self._lib: ctypes.PyDLL | None = None  # (see _gil_held)
        self.md = model_description or read_description(self.path)
        #: the FMI version's calls (:mod:`cosim.fmiversions`)
        self.fmi = fmi_of(self.md.fmiVersion)
        self.fmi_version = self.fmi.version
        self.by_name = {v.name: v for v in self.md.modelVariables}
        self.start: dict[str, float] = {}
        self._add_start(start or {})
        kinds = self.fmi.kinds
        in_vars = [v for v in self.md.modelVariables
                   if v.causality == "input" and v.type in kinds]
        out_vars = [v for v in self.md.modelVariables
                    if v.causality == "output" and v.type in kinds]
        if outputs is not None:
            missing = [o for o in outputs if o not in {v.name for v in out_vars}]
            if missing:
                raise UnknownNameError(f"FMU {self.path.name} has no numeric output {missing[0]!r}")
            out_vars = [v for v in out_vars if v.name in outputs]
        params = [v for v in self.md.modelVariables if v.causality == "parameter"]
        super().__init__(name, [_declare(v, c) for c, vs in (
            ("input", in_vars), ("output", out_vars), ("parameter", params)) for v in vs])
        self._ft_override = feedthrough
        self._ft_pairs = self._read_feedthrough(in_vars, out_vars)
        self._ft_out = frozenset(o for _, o in self._ft_pairs)
        self._buffers(in_vars, out_vars)
        self.messages: list[str] = []
        self.dropped = 0
        self._fmu: Any = None
        self._dir: str | None = None

    def _add_start(self, values: Mapping[str, float]) -> None:
        for k in values:
            if k not in self.by_name:
                raise UnknownNameError(f"FMU {self.path.name} has no variable {k!r} (in 'start')")
            if not settable(self.by_name[k]):
                raise FMULoadError(f"FMU {self.path}: variable {k!r} is an "
                                   f"{self.by_name[k].causality} and cannot be given a start "
                                   "value (only parameters and inputs)")
        self.start.update(values)

    def add_start(self, values: Mapping[str, float]) -> None:
        """More start values (by FMU variable name), before :meth:`setup`."""
        self._require("created", "add_start")
        self._add_start(values)

    def _buffers(self, in_vars: list[Any], out_vars: list[Any]) -> None:
        """The preallocated ctypes arrays of the inner loop's value references and values:
        one array of doubles when every input and output is Float64 (FMI 2.0 Real), else a
        group per FMI type, each read and written with its own call (:class:`_Group`)."""
        double = ("Float64", "Real")
        self._in_groups = _groups(self.fmi.kinds, in_vars)
        self._out_groups = _groups(self.fmi.kinds, out_vars)
        self._typed = any(g.kind not in double for g in (*self._in_groups, *self._out_groups))
        if self._typed:
            in_vars = [v for v in in_vars if v.type in double]
            out_vars = [v for v in out_vars if v.type in double]
        self._in_vr = (ctypes.c_uint * max(len(in_vars), 1))(
            *(v.valueReference for v in in_vars))
        self._out_vr = (ctypes.c_uint * max(len(out_vars), 1))(
            *(v.valueReference for v in out_vars))
        self._in_val = (ctypes.c_double * max(len(in_vars), 1))()
        self._out_val = (ctypes.c_double * max(len(out_vars), 1))()
        ft_idx = [i for i, v in enumerate(out_vars) if v.name in self._ft_out]
        self._ft_vr = (ctypes.c_uint * max(len(ft_idx), 1))(
            *(out_vars[i].valueReference for i in ft_idx))
        self._ft_val = (ctypes.c_double * max(len(ft_idx), 1))()
        self._ft_idx = tuple(ft_idx)

    @staticmethod
    def variable_names(path: str | Path) -> frozenset[str]:
        """The names of all variables of the FMU at ``path``."""
        return frozenset(v.name for v in read_description(path).modelVariables)

    # ------------------------------------------------------------------ structure
    def _read_feedthrough(self, in_vars: list[Any], out_vars: list[Any]
                          ) -> frozenset[tuple[str, str]]:
        """The ``(input, output)`` pairs of ``ModelStructure``: an output depends on the
        inputs among its ``dependencies``, on every input when it declares none."""
        if self._ft_override is False or not self.fmi.declares_feedthrough:
            return frozenset()
        ins = {v.name for v in in_vars}
        deps: dict[str, set[str]] = {v.name: set(ins) for v in out_vars}
        for u in self.md.outputs:
            if u.variable is None or u.variable.name not in deps:
                continue
            if u.dependencies is not None:
                deps[u.variable.name] = {d.name for d in u.dependencies} & ins
        return frozenset((i, o) for o, d in deps.items() for i in d)

    @property
    def feedthrough_pairs(self) -> frozenset[tuple[str, str]]:
        return self._ft_pairs

    # ------------------------------------------------------------------ FMI plumbing
    def _fail(self, call: str, status: int | None, n0: int, extra: str = "") -> FMUError:
        logged = "; ".join(self.messages[n0:]) or "(the FMU logged nothing)"
        st = f" returned {_STATUS.get(status, status)}" if status is not None else " failed"
        return FMUError(f"FMU {self.path.name} (instance {self.name!r}): {call}{st}: "
                        f"{logged}{extra}")

    def _checked(self, call: str, fn: Callable[..., Any], *args: Any) -> Any:
        n0 = len(self.messages)
        try:
            return fn(*args)
        except FMICallException as e:
            raise self._fail(call, getattr(e, "status", None), n0) from None
        except Exception as e:  # instantiate failures raise plain Exception in FMPy
            raise self._fail(call, None, n0, f" ({e})") from None

    def _log(self, *args: Any) -> None:
        """The FMU's log callback: kept (the first :data:`LOG_CAP` messages; the others
        counted in :attr:`dropped`) for the case's ``fmu.log``, never printed."""
        if len(self.messages) >= LOG_CAP:
            self.dropped += 1
            return
        message = args[-1]
        self.messages.append(message.decode(errors="replace") if message else "")

    def _setup(self, t0: float) -> None:
        # the folder is recorded before anything is unpacked into it, so that an interruption
        # at any point leaves nothing behind once terminate() has run
        with deferred():
            self._dir = tempfile.mkdtemp(prefix="shipcosim-fmu-")
        extract(str(self.path), unzipdir=self._dir)
        kw = {"guid": self.md.guid, "unzipDirectory": self._dir,
              "modelIdentifier": self.md.coSimulation.modelIdentifier,
              "instanceName": self.name}
        self.fmi.initialize(self, kw, t0)
        self._prefix = self.fmi.prefix
        self._bind_hot_functions()
        # inputs start at their start values (or what the FMU holds); outputs at t0
        for i, var in enumerate(self.inputs):
            if var.name in self.start:
                self.u[i] = float(self.start[var.name])
            elif self.u[i] != self.u[i]:
                self.u[i] = self._get_one(var.name)
        self._read_outputs()

    def _bind_hot_functions(self) -> None:
        """The C functions of the inner loop, bound to the instance in the shape of the
        version's calls.  They are called holding the GIL (:func:`_gil_held`): a call that
        releases it lets any other Python thread in (a Dask worker's event loop), which made
        each run 5-17 % slower."""
        _unload(self._lib)  # (bound once per instance; a second binding lets the first go)
        (f, self._lib), fmi, prefix = _gil_held(self._fmu), self.fmi, self.fmi.prefix
        self._comp = comp = self._fmu.component
        self._get_f, self._set_f = f[f"{prefix}Get{fmi.real}"], f[f"{prefix}Set{fmi.real}"]
        self._step_f = f[f"{prefix}DoStep"]
        self._get, self._set = fmi.array(self._get_f, comp), fmi.array(self._set_f, comp)
        self._step = fmi.step(self._step_f, comp)
        for g in (*self._in_groups, *self._out_groups):
            g.get = fmi.array(f[f"{prefix}Get{g.kind}"], comp)
            g.set = fmi.array(f[f"{prefix}Set{g.kind}"], comp)
            g.get_what, g.set_what = f"{prefix}Get{g.kind}(outputs)", f"{prefix}Set{g.kind}(inputs)"
        self._get_what = f"{prefix}Get(outputs)"

    def _call(self, what: str, fn: Callable[..., int], *args: Any) -> None:
        """One FMI call of the inner loop: a status above ``Warning`` is an
        :class:`FMUError` naming the call (``what``) and what the FMU logged during it."""
        n0 = len(self.messages)
        st = fn(*args)
        if st > 1:
            raise self._fail(what, st, n0)

    def fmi2_fast(self) -> tuple[int, ...] | None:
        """For a compiled caller of this slave's inner loop (docs/native.md): the addresses of
        the instance, of ``fmi2SetReal``, ``fmi2DoStep`` and ``fmi2GetReal`` (the functions
        this slave calls, GIL held), of the preallocated value-reference and value arrays of
        the inputs and of the outputs, with their lengths.  ``None`` unless the slave is set
        up and is FMI 2.0 with Real inputs and outputs only (the other cases keep the
        Python path).  The caller copies ``u`` into the input values before the set call and
        the output values into ``y`` after the get call, as :meth:`_do_step` does, and reports
        a status above ``fmi2Warning`` through :meth:`call_error`."""
        if self.fmi.version != 2 or self._typed or self.state != "ready" or not self.inputs:
            return None

        def addr(f: Any) -> int:
            return int(ctypes.cast(f, ctypes.c_void_p).value or 0)
        comp = self._comp if isinstance(self._comp, int) else ctypes.cast(
            self._comp, ctypes.c_void_p).value
        return (int(comp or 0), addr(self._set_f), addr(self._step_f), addr(self._get_f),
                ctypes.addressof(self._in_vr), ctypes.addressof(self._in_val), len(self.inputs),
                ctypes.addressof(self._out_vr), ctypes.addressof(self._out_val),
                len(self.outputs))

    def call_error(self, call: str, status: int, n0: int, t: float, h: float) -> FMUError:
        """The error :meth:`_do_step` raises when ``call`` (``"set"``, ``"step"`` or
        ``"get"``) returned ``status``; ``n0`` the number of messages logged before the
        step."""
        what = {"set": f"{self._prefix}Set(inputs {self.u})",
                "step": f"{self._prefix}DoStep(t={t:g}, h={h:g})",
                "get": f"{self._prefix}Get(outputs)"}[call]
        return self._fail(what, status, n0)

    def _kind(self, var: Any) -> tuple[str, Any]:
        kinds = self.fmi.kinds
        if var.type not in kinds:
            raise FMUError(f"FMU {self.path.name}: variable {var.name} has type {var.type}, "
                           "which is not a number")
        return kinds[var.type]

    def _get_one(self, name: str) -> float:
        """One variable's value through the call of its own type."""
        var = self.by_name[name]
        kind, ctype = self._kind(var)
        vr = (ctypes.c_uint * 1)(var.valueReference)
        val = (ctype * 1)()
        fn = self.fmi.array(self._fmu._functions[f"{self._prefix}Get{kind}"], self._comp)
        self._call(f"{self._prefix}Get{kind} {name}", fn, vr, 1, val)
        x = val[0]
        return float(ord(x) if isinstance(x, bytes) else x)

    def _set_start(self, values: Mapping[str, float]) -> None:
        """Start values through the setter of each variable's own type (FMPy's)."""
        for k, x in values.items():
            var = self.by_name[k]
            kind, ctype = self._kind(var)
            f = self._fmu
            if kind == "Boolean":
                arg: Any = bool(x)
            elif ctype in (ctypes.c_double, ctypes.c_float):
                arg = float(x)
            else:
                arg = int(round(x))
            fn = getattr(f, f"set{kind}")
            self._checked(f"set {k} = {x!r}", fn, [var.valueReference], [arg])

    def _read_outputs(self) -> None:
        if self._typed:
            self._read_typed()
            return
        n = len(self.outputs)
        if n:
            self._call(self._get_what, self._get, self._out_vr, n, self._out_val)
            self.y[:] = self._out_val[:n]

    def _read_typed(self) -> None:
        """Every output group through its own call (Float32, integers, Booleans)."""
        y = self.y
        for g in self._out_groups:
            self._call(g.get_what, g.get, g.vr, g.n, g.val)
            val = g.val
            for j, i in enumerate(g.idx):
                x = val[j]
                y[i] = float(ord(x) if isinstance(x, bytes) else x)

    def _write_typed(self) -> None:
        """Every input group through its own call: a Float32 rounded to single precision by
        C, an integer to the nearest one, a Boolean true where the signal is not 0."""
        u = self.u
        for g in self._in_groups:
            val = g.val
            for j, i in enumerate(g.idx):
                x = u[i]
                if g.boolean:
                    val[j] = (b"\x01" if x else b"\x00") if g.ctype is ctypes.c_char else bool(x)
                elif g.integer:
                    val[j] = round(x)
                else:
                    val[j] = x
            self._call(g.set_what, g.set, g.vr, g.n, g.val)

    def _write_inputs(self) -> None:
        if self._typed:
            self._write_typed()
            return
        n = len(self.inputs)
        if not n:
            return
        self._in_val[:n] = self.u  # type: ignore[assignment]  # a ctypes double array
        n0 = len(self.messages)
        st = self._set(self._in_vr, n, self._in_val)
        if st > 1:  # checked here: the message names the inputs, written only on failure
            raise self._fail(f"{self._prefix}Set(inputs {self.u})", st, n0)

    # ------------------------------------------------------------------ the loop
    def _publish(self, t: float) -> None:
        self._write_inputs()
        if self._typed:
            if self._ft_out:
                self._read_typed()
            return
        nft = len(self._ft_idx)
        if nft:
            self._call(self._get_what, self._get, self._ft_vr, nft, self._ft_val)
            y, val = self.y, self._ft_val
            for j, i in enumerate(self._ft_idx):
                y[i] = val[j]

    def _do_step(self, t: float, h: float) -> None:
        self._write_inputs()
        n0 = len(self.messages)
        st = self._step(t, h)
        if st > 1:  # checked here: the message names t and h, written only on failure
            raise self._fail(f"{self._prefix}DoStep(t={t:g}, h={h:g})", st, n0)
        self._read_outputs()

    def _terminate(self) -> None:
        try:
            if self._fmu is not None:
                try:
                    self._fmu.terminate()
                except Exception:
                    pass
                try:
                    self._fmu.freeInstance()
                finally:
                    self._fmu = None
                    lib, self._lib = self._lib, None
                    _unload(lib)
        finally:
            if self._dir:
                remove_tree(self._dir)
                self._dir = None
