"""Port maps: the guidance/controller side speaks logical ship ports, a small TOML file maps
them onto a given FMU's variables (format: ``docs/ports.md``).

Logical ports (SI units, radians, {n} = North-East, {b} = body):

* inputs  ``X, Y, N``  — generalized force in {b} [N, N, N·m];
* outputs ``x, y, psi`` — pose in {n} [m, m, rad]; ``u, v, r`` — velocity in {b}
  [m/s, m/s, rad/s].

Each mapped variable may carry ``scale`` and ``offset`` with ``SI = scale * fmu + offset``
(``scale = 0.017453292519943295`` for degrees, ``1000`` for kN).  ``frame = "ned"`` forces
are the body forces rotated by ``psi``: ``[F_north, F_east] = R(psi) [X, Y]``, ``N`` as is.
Without a ``[velocity]`` section the velocities are estimated from the pose by a backward
difference over the last communication step, rotated into {b}:
``[u, v] = R(psi_k)^T (p_k - p_{k-1}) / h`` and ``r = wrap(psi_k - psi_{k-1}) / h``
(at ``t0`` they are the ``initial_velocity`` given to :class:`ShipPlant`, zero by default),
or, with ``[observer] kind = "kalman"``, by the Kalman filter of docs/equations.md §16.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cosim.errors import UserError
from cosim.fmu import settable
from cosim.lazy import moved
from guidance.observer import ACCELERATION_NOISE, KINDS, POSE_NOISE, ObserverSpec

DEFAULT_PORTS = Path(__file__).parent / "ports" / "shipplant.toml"
FORCES = ("X", "Y", "N")
POSE = ("x", "y", "psi")
#: ``[limits]``: what the ship's actuators deliver at most, in {b}: |X|, |Y| [N], |N| [N.m]
#: and their rates [N/s, N.m/s] (the project's plant takes the same names as columns)
LIMIT_KEYS = ("X_max", "Y_max", "N_max", "X_rate_max", "Y_rate_max", "N_rate_max")
VELOCITY = ("u", "v", "r")
#: the optional ``[initial]`` section: the FMU parameters that set the initial pose and surge
INITIAL = ("x", "y", "psi", "u")
UNITS = {"X": "N", "Y": "N", "N": "N.m", "x": "m", "y": "m", "psi": "rad",
         "u": "m/s", "v": "m/s", "r": "rad/s"}




class PortMapError(UserError):
    """A port map is malformed or does not fit the FMU; names file, section and key."""


@dataclass(frozen=True)
class Port:
    """One logical port mapped to an FMU variable with ``SI = scale * fmu + offset``;
    ``unit`` is the unit the port map states for it (checked against the FMU's), ``given``
    which of scale and offset the port map wrote (the others come from the FMU's unit)."""

    name: str
    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None
    given: tuple[bool, bool] = (False, False)


@dataclass(frozen=True)
class PortMap:
    """A parsed port map."""

    forces: dict[str, Port]
    forces_frame: str
    pose: dict[str, Port]
    velocity: dict[str, Port] | None
    velocity_frame: str
    start: dict[str, float] = field(default_factory=dict)
    feedthrough: bool | None = None
    source: str = "<port map>"
    #: ``[initial]``: the parameters that set the initial ``x, y, psi`` (and ``u``), if any
    initial: dict[str, Port] | None = None
    #: ``[plant]``: a plant of several FMUs (:func:`cosim.plant_system.from_section`)
    plant: Mapping[str, Any] | None = None
    #: ``[environment]``: the variables the scenario's current goes to, if any
    environment: dict[str, Port] | None = None
    #: ``[environment] convention``: the current's direction is where it flows ``towards``
    #: (the scenario's own convention) or where it comes ``from``
    convention: str = "towards"
    #: ``[design]``: the ship's design model for the controller's defaults (``M``, ``D``:
    #: three numbers each, kg/kg.m2 and kg/s/kg.m2/s) and its ``length`` and ``beam`` [m]
    design: Mapping[str, Any] | None = None
    #: ``[allocation]`` instead of ``[forces]``: FMU inputs ``f = A [X, Y, N] + f0``
    #: (:class:`~guidance.adapters.LinearAllocation`), as ``(inputs, A, f0)``
    allocation: tuple[tuple[str, ...], tuple[tuple[float, float, float], ...],
                      tuple[float, ...]] | None = None
    #: ``[observer]``: how a ship without ``[velocity]`` gets its velocity from the pose
    #: (:class:`~guidance.observer.ObserverSpec`; the backward difference without one)
    observer: ObserverSpec | None = None
    #: ``[applied]``: the FMU outputs of the force the ship actually applies (after its
    #: allocator's rate and magnitude limits), if it reports one; its frame
    applied: dict[str, Port] | None = None
    applied_frame: str = "body"
    #: ``[limits]``: the ship's actuator limits as its maker states them (:data:`LIMIT_KEYS`,
    #: each given one > 0); the ship enforces them, the project draws and reports against them
    limits: dict[str, float] | None = None

    def current_start(self, speed: float, direction: float) -> dict[str, float]:
        """The FMU start values of the scenario's current (``speed`` m/s flowing towards
        ``direction`` rad from north) through ``[environment]``; empty without it."""
        env = self.environment or {}
        out: dict[str, float] = {}
        if "current_speed" in env:
            p = env["current_speed"]
            out[p.name] = (speed - p.offset) / p.scale
        if "current_direction" in env:
            p = env["current_direction"]
            d = direction if self.convention == "towards" else direction + math.pi
            out[p.name] = (math.remainder(d, 2 * math.pi) - p.offset) / p.scale
        # the velocity of the water, north and east (whatever the convention of a direction)
        for k, v in (("current_north", speed * math.cos(direction)),
                     ("current_east", speed * math.sin(direction))):
            if k in env:
                out[env[k].name] = (v - env[k].offset) / env[k].scale
        return out

    def calm_start(self) -> dict[str, float]:
        """The FMU start values of calm water through ``[environment]``: no current and, where
        the map names the ship's ``wave_height``, no waves (``identify``'s conditions)."""
        out = self.current_start(0.0, 0.0)
        env = self.environment or {}
        if "wave_height" in env:
            p = env["wave_height"]
            out[p.name] = -p.offset / p.scale
        return out

    def initial_start(self, x: float, y: float, psi: float, u: float) -> dict[str, float]:
        """The FMU start values that put the ship at ``(x, y)`` heading ``psi`` at surge
        ``u`` (SI), through ``[initial]``'s scale and offset (``FMU = (SI - offset) /
        scale``); empty without an ``[initial]`` section."""
        if not self.initial:
            return {}
        si = {"x": x, "y": y, "psi": psi, "u": u}
        return {p.name: (si[k] - p.offset) / p.scale for k, p in self.initial.items()}

    @classmethod
    def load(cls, path: str | Path) -> PortMap:
        """Read a port map TOML file."""
        p = Path(path)
        if p.is_dir():
            raise PortMapError(f"port map {p}: is a directory, not a TOML file")
        from cosim.files import read_regular_text

        try:
            data = tomllib.loads(read_regular_text(p, limit=16 * 1024**2))
        except FileNotFoundError:
            raise PortMapError(f"port map {p} does not exist") from None
        except UnicodeDecodeError as e:
            raise PortMapError(f"{p}: not a UTF-8 text file ({e.reason} at byte "
                               f"{e.start})") from None
        except OSError as e:
            raise PortMapError(f"port map {p}: cannot be read ({e.strerror})") from None
        except tomllib.TOMLDecodeError as e:
            raise PortMapError(f"{p}: not valid TOML: {e}") from None
        except RecursionError:
            raise PortMapError(f"{p}: not a port map (its TOML is nested too deeply)") from None
        return cls.from_dict(data, str(p))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<port map>") -> PortMap:
        """Build from the TOML structure; every problem names ``source``, section and key."""
        known = {"forces", "pose", "velocity", "start", "options", "initial", "plant",
                 "environment", "allocation", "design", "observer", "applied", "limits"}
        for k in data:
            if k not in known:
                raise PortMapError(f"{source}: unknown section [{k}] (sections: "
                                   f"{', '.join(sorted(known))})")

        alloc = _allocation(data, source)
        if alloc is not None and "forces" in data:
            raise PortMapError(f"{source}: [forces] and [allocation] both map the forces; "
                               "keep one")
        forces, ff = (({}, "body") if alloc is not None
                      else _section(data, source, "forces", FORCES, True))
        pose, _ = _section(data, source, "pose", POSE, False)
        vel, vf = (_section(data, source, "velocity", VELOCITY, True) if "velocity" in data
                   else (None, "body"))
        applied, af = _applied(data, source, ff)
        plant = data.get("plant")
        if plant is not None and not isinstance(plant, Mapping):
            raise PortMapError(f"{source}: [plant] must be a table (keys: instances, "
                               "connections, start)")
        env, conv = _environment(data, source)
        init = _initial(data, source)
        _distinct(source, [("forces", forces)], alloc)
        _distinct(source, [("pose", pose), ("velocity", vel or {}), ("applied", applied or {})])
        _distinct(source, [("initial", init or {}), ("environment", env or {})])
        design = _design(data, source)
        return cls(forces, ff, pose, vel, vf, _start(data, source), _feedthrough(data, source),
                   source, init, plant, env, conv, design, alloc,
                   _observer(data, source, vel is not None, design), applied, af,
                   _limits(data, source))


def _keyed(data: Mapping[str, Any], source: str, name: str, keys: tuple[str, ...]
           ) -> Mapping[str, Any] | None:
    """The section ``[name]`` if there is one, checked to be a table of ``keys`` only."""
    sec = data.get(name)
    if sec is None:
        return None
    if not isinstance(sec, Mapping):
        raise PortMapError(f"{source}: [{name}] must be a table (keys: {', '.join(keys)})")
    for k in sec:
        if k not in keys:
            raise PortMapError(f"{source}: [{name}] unknown key {k!r} (keys: "
                               f"{', '.join(keys)})")
    return sec


def _limits(data: Mapping[str, Any], source: str) -> dict[str, float] | None:
    """``[limits]``: any of :data:`LIMIT_KEYS`, each a finite number > 0 in SI units, {b}."""
    sec = _keyed(data, source, "limits", LIMIT_KEYS)
    if sec is None:
        return None
    out: dict[str, float] = {}
    for k, v in sec.items():
        if not _finite(v) or not v > 0:
            unit = ("N.m" if k[0] == "N" else "N") + ("/s" if "rate" in k else "")
            raise PortMapError(f"{source}: [limits] {k} = {v!r}: a number > 0 in {unit}")
        out[k] = float(v)
    return out


def _applied(data: Mapping[str, Any], source: str, forces_frame: str
             ) -> tuple[dict[str, Port] | None, str]:
    """``[applied]``: ``X, Y, N`` name the FMU outputs of the force the ship applies, in
    ``frame`` (by default the frame of ``[forces]``)."""
    if "applied" not in data:
        return None, "body"
    sec = data["applied"]
    ports_, fr = _section(data, source, "applied", FORCES, True)
    return ports_, fr if "frame" in sec else forces_frame


def _distinct(source: str, sections: list[tuple[str, Mapping[str, Port]]],
              alloc: Any = None) -> None:
    """No FMU variable behind two logical ports of one direction: two inputs on one variable
    would overwrite each other, two outputs on one would read one value as two quantities."""
    seen: dict[str, str] = {}
    named = [(f"[{sec}] {k}", p.name) for sec, ports_ in sections for k, p in ports_.items()]
    named += [(f"[allocation] inputs[{i}]", n) for i, n in enumerate((alloc or ((),))[0])]
    for where, name in named:
        if name in seen:
            raise PortMapError(f"{source}: {where} = {name!r}: {seen[name]} already maps that "
                               "FMU variable (each variable can be one port only)")
        seen[name] = where


def _finite(x: Any) -> bool:
    """Whether a TOML value is a finite number (not a Boolean, a string or nan/inf)."""
    return not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x)


def _allocation(data: Mapping[str, Any], source: str
                ) -> tuple[tuple[str, ...], tuple[tuple[float, float, float], ...],
                           tuple[float, ...]] | None:
    """``[allocation]``: ``inputs = [...]`` (FMU inputs), ``matrix = [[a_X, a_Y, a_N], ...]``
    (a row per input, in the FMU's own units) and optional ``offsets``."""
    sec = data.get("allocation")
    if sec is None:
        return None
    keys = ("inputs", "matrix", "offsets")
    if not isinstance(sec, Mapping) or set(sec) - set(keys):
        raise PortMapError(f"{source}: [allocation] takes {', '.join(keys)}")
    ins, mat = sec.get("inputs"), sec.get("matrix")
    if not isinstance(ins, list) or not ins or not all(isinstance(x, str) for x in ins):
        raise PortMapError(f"{source}: [allocation] inputs must be a list of FMU input names")
    if (not isinstance(mat, list) or len(mat) != len(ins)
            or not all(isinstance(r, list) and len(r) == 3 for r in mat)):
        raise PortMapError(f"{source}: [allocation] matrix must have {len(ins)} rows (one per "
                           "input) of three numbers (X, Y, N)")
    off = sec.get("offsets", [0.0] * len(ins))
    for what, vals in (("matrix", [x for r in mat for x in r]), ("offsets", off)):
        if not isinstance(vals, list) or not all(_finite(x) for x in vals):
            raise PortMapError(f"{source}: [allocation] {what} holds something that is not a "
                               "finite number")
    if len(off) != len(ins):
        raise PortMapError(f"{source}: [allocation] offsets must have {len(ins)} numbers")
    return (tuple(ins), tuple((float(a), float(b), float(c)) for a, b, c in mat),
            tuple(float(x) for x in off))


def _design(data: Mapping[str, Any], source: str) -> dict[str, Any] | None:
    """``[design]``: ``M = [M11, M22, M33]`` and ``D = [D11, D22, D33]`` of the design model
    ``M nu_dot = tau - D nu`` (docs/equations.md §5), ``length`` and ``beam``; all optional."""
    sec = data.get("design")
    if sec is None:
        return None
    if not isinstance(sec, Mapping):
        raise PortMapError(f"{source}: [design] must be a table (keys: M, D, length, beam)")
    out: dict[str, Any] = {}
    for k, v in sec.items():
        if k in ("M", "D"):
            if (not isinstance(v, list) or len(v) != 3
                    or any(not _finite(x) or x < 0 or (k == "M" and x == 0) for x in v)):
                raise PortMapError(f"{source}: [design] {k} = {v!r}: three finite numbers "
                                   f"({'positive' if k == 'M' else 'not negative'}) for surge, "
                                   "sway and yaw")
            out[k] = tuple(float(x) for x in v)
        elif k in ("length", "beam"):
            if not _finite(v) or not v > 0:
                raise PortMapError(f"{source}: [design] {k} = {v!r}: a length in metres > 0")
            out[k] = float(v)
        else:
            raise PortMapError(f"{source}: [design] unknown key {k!r} (keys: M, D, length, "
                               "beam)")
    return out


def _observer(data: Mapping[str, Any], source: str, has_velocity: bool,
              design: Mapping[str, Any] | None) -> ObserverSpec | None:
    """``[observer]`` (docs/ports.md, "Velocity estimated from the pose"): ``kind``, and for
    ``kalman`` optionally ``pose_noise`` and ``acceleration_noise`` (three numbers > 0 each:
    x, y, psi and surge, sway, yaw) and ``use_design`` (true or false)."""
    if "observer" not in data:
        return None
    if has_velocity:
        raise PortMapError(f"{source}: [observer] estimates the velocity of a ship without "
                           "[velocity]; this port map has one (keep one)")
    sec = _keyed(data, source, "observer",
                 ("kind", "pose_noise", "acceleration_noise", "use_design")) or {}
    kind = sec.get("kind", "backward")
    if kind not in KINDS:
        raise PortMapError(f"{source}: [observer] kind = {kind!r}: one of "
                           f"{', '.join(map(repr, KINDS))}")
    use = sec.get("use_design", False)
    if not isinstance(use, bool):
        raise PortMapError(f"{source}: [observer] use_design = {use!r}: true or false")
    pose = _deviations(sec, "pose_noise", POSE_NOISE, source)
    acc = _deviations(sec, "acceleration_noise", ACCELERATION_NOISE, source)
    if use and not (design and "M" in design and "D" in design):
        raise PortMapError(f"{source}: [observer] use_design = true needs the [design] "
                           "model's M and D")
    return ObserverSpec(kind, pose, acc, use)


def _deviations(sec: Mapping[str, Any], key: str, default: tuple[float, float, float],
                source: str) -> tuple[float, float, float]:
    """``[observer] key``: three standard deviations > 0 (``default`` when absent)."""
    v = sec.get(key, list(default))
    if not isinstance(v, list) or len(v) != 3 or not all(_finite(x) and x > 0 for x in v):
        raise PortMapError(f"{source}: [observer] {key} = {v!r}: three finite numbers > 0 "
                           "(standard deviations of x, y, psi or surge, sway, yaw)")
    return float(v[0]), float(v[1]), float(v[2])


ENVIRONMENT = ("current_speed", "current_direction", "current_north", "current_east",
               "wave_height")


def _environment(data: Mapping[str, Any], source: str) -> tuple[dict[str, Port] | None, str]:
    """``[environment]``: ``current_speed`` and ``current_direction`` (or ``current_north``
    and ``current_east``), ``wave_height`` (the significant wave height, which only
    ``identify`` sets: to 0), each a variable's name or ``{ name, unit, scale, offset }``,
    and ``convention = "towards" | "from"``."""
    sec = data.get("environment")
    if sec is None:
        return None, "towards"
    if not isinstance(sec, Mapping):
        raise PortMapError(f"{source}: [environment] must be a table (keys: "
                           f"{', '.join(ENVIRONMENT)}, convention)")
    out: dict[str, Port] = {}
    conv = "towards"
    for k, v in sec.items():
        if k == "convention":
            if v not in ("towards", "from"):
                raise PortMapError(f"{source}: [environment] convention = {v!r}: must be "
                                   "'towards' (where the current flows) or 'from'")
            conv = v
        elif k in ENVIRONMENT:
            out[k] = _port(source, "environment", k, v)
        else:
            raise PortMapError(f"{source}: [environment] unknown key {k!r} (keys: "
                               f"{', '.join(ENVIRONMENT)}, convention)")
    return out, conv


def _initial(data: Mapping[str, Any], source: str) -> dict[str, Port] | None:
    """``[initial]``: ``x, y, psi`` required, ``u`` optional, each a parameter's name or
    ``{ name, scale, offset }``."""
    sec = _keyed(data, source, "initial", INITIAL)
    if sec is None:
        return None
    out: dict[str, Port] = {}
    for k, v in sec.items():
        out[k] = _port(source, "initial", k, v)
    for k in ("x", "y", "psi"):
        if k not in out:
            raise PortMapError(f"{source}: [initial] is missing {k!r}")
    return out


def _section(data: Mapping[str, Any], source: str, name: str, keys: tuple[str, ...],
             frame: bool) -> tuple[dict[str, Port], str]:
    """The ports of section ``[name]`` and its frame (``body`` unless it says ``ned``)."""
    sec = data.get(name)
    if not isinstance(sec, Mapping):
        raise PortMapError(f"{source}: missing section [{name}] with keys {', '.join(keys)}")
    fr = "body"
    ports: dict[str, Port] = {}
    for k, v in sec.items():
        if k == "frame" and frame:
            if v not in ("body", "ned"):
                raise PortMapError(f"{source}: [{name}] frame = {v!r}: must be 'body' or 'ned'")
            fr = v
        elif k in keys:
            ports[k] = _port(source, name, k, v)
        else:
            raise PortMapError(f"{source}: [{name}] unknown key {k!r} (keys: "
                               f"{', '.join(keys)}{', frame' if frame else ''})")
    for k in keys:
        if k not in ports:
            raise PortMapError(f"{source}: [{name}] is missing {k!r}")
    return ports, fr


def _start(data: Mapping[str, Any], source: str) -> dict[str, float]:
    start = data.get("start", {})
    if not isinstance(start, Mapping):
        raise PortMapError(f"{source}: [start] must be a table of name = value")
    for k, v in start.items():
        if not _finite(v):
            raise PortMapError(f"{source}: [start] {k!r} = {v!r} is not a finite number")
    return dict(start)


def _feedthrough(data: Mapping[str, Any], source: str) -> bool | None:
    opts = data.get("options", {})
    if not isinstance(opts, Mapping):
        raise PortMapError(f"{source}: [options] must be a table (keys: feedthrough), not "
                           f"{opts!r}")
    for k in opts:
        if k != "feedthrough":
            raise PortMapError(f"{source}: [options] unknown key {k!r} (keys: feedthrough)")
    ft = opts.get("feedthrough")
    if ft is not None and not isinstance(ft, bool):
        raise PortMapError(f"{source}: [options] feedthrough must be true or false")
    return ft


def _port(source: str, section: str, key: str, v: Any) -> Port:
    if isinstance(v, str):
        return Port(v)
    if isinstance(v, Mapping):
        extra = set(v) - {"name", "scale", "offset", "unit"}
        if "name" not in v or extra or not isinstance(v["name"], str):
            raise PortMapError(f"{source}: [{section}] {key}: write a variable name or "
                               "{ name = ..., unit = ..., scale = ..., offset = ... }")
        unit = v.get("unit")
        if unit is not None and not isinstance(unit, str):
            raise PortMapError(f"{source}: [{section}] {key}: unit = {unit!r} must be a "
                               "string such as \"kN\"")
        scale, offset = v.get("scale", 1.0), v.get("offset", 0.0)
        for what, x in (("scale", scale), ("offset", offset)):
            if not _finite(x):
                raise PortMapError(f"{source}: [{section}] {key}: {what} = {x!r} is not a "
                                   "finite number")
        if scale == 0:
            raise PortMapError(f"{source}: [{section}] {key}: scale must not be zero")
        return Port(str(v["name"]), float(scale), float(offset), unit,
                    ("scale" in v, "offset" in v))
    raise PortMapError(f"{source}: [{section}] {key} = {v!r}: expected a variable name")


def _check_initial(pm: PortMap, by_name: Mapping[str, Any], fname: str) -> None:
    """Every ``[initial]`` and ``[environment]`` entry names a Real parameter (or input) of
    the FMU."""
    for sec, ports_ in (("initial", pm.initial or {}), ("environment", pm.environment or {})):
        for k, p in ports_.items():
            var = by_name.get(p.name)
            if var is None or not settable(var) or \
                    var.type not in ("Real", "Float64", "Float32"):
                raise PortMapError(f"{pm.source}: [{sec}] {k} = {p.name!r}: FMU {fname} has "
                                   f"no Real parameter {p.name!r}")


def check_map(pm: PortMap, md: Any, fname: str, starts: Mapping[str, float]) -> None:
    """Every mapped port names a Real variable of the right causality of the FMU, and every
    start value a parameter or input of it; else a :class:`PortMapError` naming them."""
    real = ("Real", "Float64", "Float32")
    ins = [v.name for v in md.modelVariables if v.causality == "input" and v.type in real]
    outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type in real]
    wanted = [(f"[forces] {k} = {p.name!r}", p.name) for k, p in pm.forces.items()]
    wanted += [(f"[allocation] inputs {n!r}", n) for n in (pm.allocation or ((),))[0]]
    for where, name in wanted:
        if name not in ins:
            raise PortMapError(f"{pm.source}: {where}: FMU {fname} has no Real input {name!r} "
                               f"(inputs: {', '.join(ins) or 'none'})")
    for sec, ports_ in (("pose", pm.pose), ("velocity", pm.velocity or {}),
                        ("applied", pm.applied or {})):
        for k, p in ports_.items():
            if p.name not in outs:
                raise PortMapError(f"{pm.source}: [{sec}] {k} = {p.name!r}: FMU {fname} "
                                   f"has no Real output {p.name!r} (outputs: "
                                   f"{', '.join(sorted(outs)) or 'none'})")
    by_name = {v.name: v for v in md.modelVariables}
    _check_initial(pm, by_name, fname)
    for k in starts:
        where = f"{pm.source}: [start] {k!r}" if k in pm.start else f"column fmu:{k}"
        if k not in by_name:
            raise PortMapError(f"{where}: FMU {fname} has no such variable")
        if not settable(by_name[k]):
            raise PortMapError(f"{where}: {k} is an {by_name[k].causality} of FMU {fname} "
                               "and cannot be given a start value (only parameters and inputs)")


def with_units(pm: PortMap, md: Any, fmu_path: str | Path,
               declared: Mapping[str, Any] | None = None) -> PortMap:
    """``pm`` with every port's scale and offset checked against the unit its FMU variable
    declares (the FMU's unit definitions, else an OSP sidecar, :mod:`guidance.units`) and
    filled in from it where the map gives none; a unit of another kind, a stated unit that
    is not the FMU's or a contradicting scale is a :class:`PortMapError` naming both."""
    from cosim.units import conversion, declared_units

    if declared is None:
        declared = declared_units(md, fmu_path)

    def fix(section: str, ports_: Mapping[str, Port], kinds: Mapping[str, str]
            ) -> dict[str, Port]:
        out = {}
        for k, p in ports_.items():
            c = conversion(f"{pm.source}: [{section}] {k} = {p.name!r}", kinds[k], p.name,
                           declared.get(p.name), p.scale if p.given[0] else None,
                           p.offset if p.given[1] else None, p.unit, UNITS[kinds[k]])
            out[k] = replace(p, scale=c.scale, offset=c.offset, unit=c.unit or p.unit)
        return out

    same = {k: k for k in (*FORCES, *POSE, *VELOCITY)}
    env_kinds = {"current_speed": "u", "current_direction": "psi", "current_north": "u",
                 "current_east": "u", "wave_height": "x"}
    return replace(pm, forces=fix("forces", pm.forces, same), pose=fix("pose", pm.pose, same),
                   velocity=fix("velocity", pm.velocity, same) if pm.velocity else None,
                   applied=fix("applied", pm.applied, same) if pm.applied else None,
                   initial=fix("initial", pm.initial, same) if pm.initial else None,
                   environment=(fix("environment", pm.environment, env_kinds)
                                if pm.environment else None))


#: what moved to guidance.plant, still importable from here
__getattr__ = moved(__name__, {n: "guidance.plant" for n in (  # PEP 562: no import cycle
    "ShipPlant", "PlantError", "MAX_SPEED", "MAX_RATE", "MAX_DISTANCE", "STUCK_AFTER")})

