"""Collision-avoidance designs as plug-ins (docs/plugins.md): a *nominal* turns the situation
into a commanded course and speed; the case's barrier filters what the virtual vessel makes of
it (docs/equations.md §13), or ``barrier = none`` runs it unfiltered.

A plug-in is a subclass of :class:`Nominal` with a ``name`` (what a scenario's ``nominal``
column says), a ``period`` (seconds between calls; the command is held in between) and a
:meth:`Nominal.command`.  ``shipcosim run|sweep --plugin FILE.py|MODULE`` registers every
subclass defined there; installed packages register through the entry-point group
:data:`ENTRY_POINTS`.  A scenario file only ever names a registered nominal, never a module
path, so a file someone sends you cannot run code.

The built-in nominals (``los``, ``heading``, ``colreg``, ``sbmpc``) are registered the same
way (:mod:`guidance.nominals`, :mod:`guidance.sbmpc`).
"""

from __future__ import annotations

import importlib
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, fields
from pathlib import Path as FsPath
from types import ModuleType
from typing import Any, ClassVar, TypeVar

from cosim.errors import RunError, UnknownNameError, UserError

#: the entry-point group installed packages register their nominals in
ENTRY_POINTS = "shipcosim.nominals"
#: the origin of the built-in nominals
BUILTIN = "shipcosim (built in)"
#: the modules that hold the built-in nominals, registered on first lookup
BUILTIN_MODULES = ("guidance.nominals", "guidance.sbmpc")


# ================================================================================ the data
@dataclass(frozen=True, slots=True)
class ShipState:
    """The own ship as measured at ``t``: pose in {n} (x north, y east [m], heading ``psi``
    [rad]), body velocities ``u, v`` [m/s], ``r`` [rad/s], and the course and speed over
    ground they make."""

    x: float
    y: float
    psi: float
    u: float
    v: float
    r: float
    course: float
    speed: float


@dataclass(frozen=True, slots=True)
class VesselState:
    """The virtual vessel at ``t``: position [m], course [rad], speed [m/s] and its velocity
    in {n} (``x_dot, y_dot``, the same speed and course)."""

    x: float
    y: float
    course: float
    speed: float
    x_dot: float
    y_dot: float


@dataclass(frozen=True, slots=True)
class PathState:
    """The path and where the VS is on it: ``start``, ``end`` [m], the path's ``course``
    [rad], the VS's ``along``-track distance from the start and signed ``cross``-track offset
    (positive to starboard of the path, ``N^T (q - start)``) [m], and ``los_course`` [rad],
    the course the VS's LOS law steers back to the path with (docs/equations.md §3)."""

    start: tuple[float, float]
    end: tuple[float, float]
    course: float
    along: float
    cross: float
    los_course: float


@dataclass(frozen=True, slots=True)
class TargetState:
    """A target ship as measured at ``t``: position [m], course [rad], speed [m/s], its
    velocity in {n}, its safety radius ``r`` [m] (with the case's ``os_margin``), its
    encounter class at the start of the case (docs/equations.md §9b) and ``keep_out``, the
    circle ``(x, y, r)`` the case's barrier keeps the VS out of (for the modified obstacle,
    the shifted and grown circle; docs/equations.md §9c)."""

    name: str
    x: float
    y: float
    course: float
    speed: float
    x_dot: float
    y_dot: float
    r: float
    encounter: str
    keep_out: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class StaticObstacle:
    """A static circular obstacle: centre [m], safety radius ``r`` [m] and ``keep_out`` as
    for a target."""

    x: float
    y: float
    r: float
    keep_out: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Situation:
    """What a nominal sees at ``t`` [s] (immutable): the desired speed ``u_d``, the own ship,
    the VS, the path, the targets and the static obstacles."""

    t: float
    u_d: float
    own: ShipState
    vs: VesselState
    path: PathState
    targets: tuple[TargetState, ...]
    static: tuple[StaticObstacle, ...]


@dataclass(frozen=True, slots=True)
class Command:
    """What a nominal asks for: a ``course`` [rad, from north] and a ``speed`` [m/s]."""

    course: float
    speed: float


_D = TypeVar("_D")


def maker(cls: type[_D]) -> Callable[..., _D]:
    """``cls(*values)`` for one of this module's frozen, slotted dataclasses, without its
    generated ``__init__``: that sets each field through ``object.__setattr__`` (about
    0.25 µs a field, and a situation has some sixty), where the slots' own setters give the
    same instance, equal and as immutable, in a third of the time (docs/native.md).  Every
    field is given, in declaration order."""
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    # the generated names start with "_": no field's name (the parameters) can shadow them
    env: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    env |= {f"_s{i}": getattr(cls, n).__set__ for i, n in enumerate(names)}
    body = "".join(f"    _s{i}(_o, {n})\n" for i, n in enumerate(names))
    exec(f"def make({', '.join(names)}):\n    _o = _new(_cls)\n{body}    return _o\n", env)
    return env["make"]


#: what the virtual vessel builds a situation with (:func:`maker`)
make_ship, make_vessel, make_path, make_target, make_static, make_situation = (
    maker(ShipState), maker(VesselState), maker(PathState), maker(TargetState),
    maker(StaticObstacle), maker(Situation))


class CaseParams(Mapping[str, Any]):
    """A case's parameters by name, read-only: ``case.u_d`` or ``case["u_d"]``.  Every
    typed scenario column (docs/scenarios.md) under its column name, with ``id``, ``dt``,
    ``start``, ``end``, ``r`` (the safety radius of the case's first obstacle or target,
    with ``os_margin``) and ``targets`` (name -> safety radius)."""

    def __init__(self, values: Mapping[str, Any]) -> None:
        self._values = dict(values)

    def __getitem__(self, key: str) -> Any:
        try:
            return self._values[key]
        except KeyError:
            raise UnknownNameError(f"the case has no parameter {key!r} (it has: "
                                   f"{', '.join(sorted(self._values))})") from None

    def __getattr__(self, key: str) -> Any:
        if key.startswith("_"):
            raise AttributeError(key)
        return self[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"CaseParams({self._values!r})"


class Nominal:
    """Base of every nominal (docs/plugins.md).  Subclasses set :attr:`name`, may set
    :attr:`period` and :attr:`budget`, and implement :meth:`command`; ``__init__`` receives
    the case's parameters (:class:`CaseParams`).  :meth:`reset` is called when a run starts
    (a nominal object may be run more than once)."""

    #: what a scenario's ``nominal`` column says
    name: ClassVar[str] = ""
    #: seconds between calls; the command is held in between (0: at every step); an
    #: instance may set its own
    period: float = 1.0
    #: seconds of wall time one call may take; a slower call stops the run
    budget: float = 1.0

    def __init__(self, case: CaseParams) -> None:
        self.case = case

    def reset(self) -> None:
        """Forget what earlier runs left (called at the start of each run)."""

    def command(self, s: Situation) -> Command:
        """The commanded course and speed at ``s.t``."""
        raise NotImplementedError


class PluginError(RunError):
    """A plug-in nominal failed while a run ran (it raised, returned something that is not a
    finite :class:`Command`, or was slower than its budget); the message names it."""


class PluginLoadError(UserError):
    """A ``--plugin`` cannot be loaded, or registers a name that is taken."""


# ============================================================================== the registry
@dataclass(frozen=True)
class Registered:
    """A registered nominal: its class and where it came from (a file, a module, an entry
    point, or the project itself)."""

    cls: type[Nominal]
    origin: str


_REGISTRY: dict[str, Registered] = {}
_LOADED: dict[str, list[str]] = {}  # plug-in spec -> the names it registered
_lock = threading.Lock()
_builtins_done = False
_entry_points_done = False


def register(cls: type[Nominal], origin: str) -> None:
    """Register ``cls`` under ``cls.name``; a name taken by another class is one line naming
    both origins."""
    name = cls.name
    if not isinstance(name, str) or not name:
        raise PluginLoadError(f"{origin}: nominal class {cls.__name__} needs a 'name'")
    if not all(c.isalnum() or c in "_-" for c in name):
        raise PluginLoadError(f"{origin}: nominal name {name!r} of {cls.__name__}: letters, "
                              "digits, '_' and '-' only")
    period, budget = getattr(cls, "period", None), getattr(cls, "budget", None)
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period >= 0):
        raise PluginLoadError(f"{origin}: nominal {name!r}: period must be a number >= 0 [s], "
                              f"not {period!r}")
    if not (isinstance(budget, (int, float)) and math.isfinite(budget) and budget > 0):
        raise PluginLoadError(f"{origin}: nominal {name!r}: budget must be a number > 0 [s], "
                              f"not {budget!r}")
    with _lock:
        old = _REGISTRY.get(name)
        if old is not None and old.cls is not cls:
            if old.cls.__qualname__ == cls.__qualname__ and old.origin == origin:
                _REGISTRY[name] = Registered(cls, origin)  # the same file loaded again
                return
            raise PluginLoadError(f"{origin}: nominal {name!r} is already registered by "
                                  f"{old.origin}")
        _REGISTRY[name] = Registered(cls, origin)


def _builtins() -> None:
    global _builtins_done
    if not _builtins_done:
        _builtins_done = True
        for m in BUILTIN_MODULES:
            _register_module(importlib.import_module(m), BUILTIN)


def _entry_points() -> None:
    global _entry_points_done
    if _entry_points_done:
        return
    _entry_points_done = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINTS):
        origin = f"entry point {ep.name} = {ep.value}"
        try:
            obj = ep.load()
        except Exception as e:  # a broken installed package: named, never a traceback
            raise PluginLoadError(f"{origin}: cannot be loaded: "
                                  f"{type(e).__name__}: {e}") from None
        if isinstance(obj, ModuleType):
            _register_module(obj, origin)
        elif isinstance(obj, type) and issubclass(obj, Nominal):
            register(obj, origin)
        else:
            raise PluginLoadError(f"{origin}: is neither a module nor a Nominal subclass")


def _register_module(mod: ModuleType, origin: str) -> list[str]:
    names = []
    for obj in list(vars(mod).values()):
        if (isinstance(obj, type) and issubclass(obj, Nominal) and obj is not Nominal
                and obj.__module__ == mod.__name__ and obj.__dict__.get("name")):
            register(obj, origin)
            names.append(obj.name)
    return names


def load_plugin(spec: str) -> list[str]:
    """Load ``spec``, a Python file (``*.py``) or an importable module name, and register every
    :class:`Nominal` subclass it defines; the names registered.  Loading the same spec again
    does nothing."""
    _builtins()
    if spec in _LOADED:
        return _LOADED[spec]
    if _is_file(spec):
        mod = _load_file(FsPath(spec))
        origin = f"plugin {spec}"
    else:
        try:
            mod = importlib.import_module(spec)
        except ModuleNotFoundError as e:
            if e.name is not None and spec.startswith(e.name):
                raise PluginLoadError(f"--plugin {spec}: no such file or module") from None
            raise PluginLoadError(f"--plugin {spec}: importing it failed: {e}") from None
        except Exception as e:
            raise PluginLoadError(f"--plugin {spec}: importing it failed: "
                                  f"{type(e).__name__}: {e}") from None
        origin = f"plugin module {spec}"
    names = _register_module(mod, origin)
    if not names:
        raise PluginLoadError(f"--plugin {spec}: defines no Nominal subclass with a name")
    _LOADED[spec] = names
    return names


def _load_file(path: FsPath) -> ModuleType:
    if not path.is_file():
        raise PluginLoadError(f"--plugin {path}: no such file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise PluginLoadError(f"--plugin {path}: cannot be read: {e}") from None
    return _load_text(str(path), text)


def _load_text(label: str, text: str) -> ModuleType:
    """Execute a plug-in file's ``text`` as a module; ``label`` is its path as given."""
    import hashlib

    modname = "shipcosim_plugin_" + hashlib.sha256(
        (label + "\0" + text).encode()).hexdigest()[:16]
    if modname in sys.modules:
        return sys.modules[modname]
    mod = ModuleType(modname)
    mod.__file__ = label
    sys.modules[modname] = mod  # dataclasses and pickling look the module up by name
    try:
        exec(compile(text, label, "exec"), mod.__dict__)
    except BaseException as e:
        del sys.modules[modname]
        if not isinstance(e, Exception):
            raise
        raise PluginLoadError(f"--plugin {label}{_line_in(e, label)}: "
                              f"{type(e).__name__}: {e}") from None
    return mod


def sources(specs: Iterable[str]) -> tuple[tuple[str, str | None], ...]:
    """The plug-ins ``specs`` as data a worker elsewhere can load (:func:`load_sources`):
    a file's path and text, a module's name and ``None``; each is loaded here first, so a
    broken one fails before anything runs."""
    out: list[tuple[str, str | None]] = []
    for spec in specs:
        load_plugin(spec)
        if _is_file(spec):
            out.append((spec, FsPath(spec).read_text(encoding="utf-8")))
        else:
            out.append((spec, None))
    return tuple(out)


def load_sources(srcs: Iterable[tuple[str, str | None]]) -> None:
    """Register the plug-ins of :func:`sources` in this process (a Dask worker)."""
    _builtins()
    for spec, text in srcs:
        if spec in _LOADED:
            continue
        if text is None:
            load_plugin(spec)
        else:
            _LOADED[spec] = _register_module(_load_text(spec, text), f"plugin {spec}")


def _is_file(spec: str) -> bool:
    return spec.endswith(".py") or "/" in spec or FsPath(spec).exists()


def _line_in(e: BaseException, label: str) -> str:
    if isinstance(e, SyntaxError) and e.lineno:
        return f": line {e.lineno}"
    tb, line = e.__traceback__, None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == label:
            line = tb.tb_lineno
        tb = tb.tb_next
    return f": line {line}" if line else ""


def load_plugins(specs: Iterable[str]) -> None:
    """:func:`load_plugin` for each of ``specs``."""
    for s in specs:
        load_plugin(s)


def registered() -> dict[str, Registered]:
    """Every registered nominal by name: the built-ins, the entry points, the loaded
    plug-ins."""
    _builtins()
    _entry_points()
    with _lock:
        return dict(_REGISTRY)


def lookup(name: str) -> Registered:
    """The nominal registered as ``name``; an unknown name lists the known ones."""
    reg = registered()
    if name not in reg:
        raise UnknownNameError(f"nominal {name!r} is not registered (known: "
                               f"{', '.join(sorted(reg))}; a plug-in registers with --plugin "
                               f"FILE.py or the entry-point group {ENTRY_POINTS})")
    return reg[name]


# ============================================================================ calling one
class _OverBudget(BaseException):
    """Raised in the main thread by the alarm when a call overruns its budget (a
    BaseException, so that a plug-in's ``except Exception`` cannot swallow it)."""


def _alarm(signum: int, frame: object) -> None:
    raise _OverBudget


def call(nominal: Nominal, s: Situation) -> Command:
    """``nominal.command(s)``, checked: an exception, a result that is not a
    :class:`Command` of finite numbers, or a call slower than ``nominal.budget`` (in the
    main thread it is interrupted when the budget runs out; elsewhere it is measured) is a
    :class:`PluginError` naming the nominal and ``t``."""
    budget = float(nominal.budget)
    timed = threading.main_thread() is threading.current_thread() and _TIMER
    old = None
    t0 = time.perf_counter()
    try:
        if timed:
            old = _set_handler(signal.SIGALRM, _alarm)
            signal.setitimer(signal.ITIMER_REAL, budget)
        out = nominal.command(s)
    except _OverBudget:
        raise PluginError(f"{_where(nominal, s)}: a call took longer than its budget of "
                          f"{budget:g} s (stopped)") from None
    except Exception as e:
        raise PluginError(f"{_where(nominal, s)}: raised {type(e).__name__}: {e}") from None
    finally:
        if timed:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            _set_handler(signal.SIGALRM, old if old is not None else signal.SIG_DFL)
    took = time.perf_counter() - t0
    if took > budget:
        raise PluginError(f"{_where(nominal, s)}: a call took {took:.3g} s, over its budget "
                          f"of {budget:g} s")
    if not isinstance(out, Command):
        raise PluginError(f"{_where(nominal, s)}: returned {type(out).__name__}, not a Command")
    try:
        finite = math.isfinite(out.course) and math.isfinite(out.speed)
    except TypeError:
        finite = False
    if not finite:
        raise PluginError(f"{_where(nominal, s)}: returned a command that is not finite "
                          f"(course {out.course}, speed {out.speed})")
    return out


#: whether a call can be interrupted when its budget runs out (an interval timer)
_TIMER = hasattr(signal, "setitimer")
try:  # signal.signal looks every handler it returns up among its enums (an exception per
    # call for a function: some 20 µs, a plug-in call's worth); the C function under it
    # sets and returns the same handlers without that
    from _signal import signal as _set_handler
except ImportError:  # not CPython
    _set_handler = signal.signal


def _where(nominal: Nominal, s: Situation) -> str:
    return f"nominal {type(nominal).name!r} ({_origin(nominal)}) at t = {s.t:.6g} s"


def _origin(nominal: Nominal) -> str:
    reg = _REGISTRY.get(type(nominal).name)
    return reg.origin if reg is not None and reg.cls is type(nominal) else type(
        nominal).__module__
