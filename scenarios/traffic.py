"""DNV traffic situations as scenario cases (``docs/dnv.md``): the JSON files of the Ship
Traffic Generator (``trafficgen``) in the ``maritime-schema`` format read, checked and turned
into a scenario file and its targets file, one case per situation.

Both generations seen in the wild are read: current trafficgen output (``schemaVersion``
0.2.0: ``position`` only in the ``waypoints``, ``{lat, lon}``; the speed of each leg in
``leg.sog``; ``static.dimensions.length``) and older files (``version`` 0.8.x: the ships'
``initial.position``, ``initial.sog`` and ``initial.cog``; ``static.length``).  Every
problem is one line that names the file and the JSON path.

Positions go into the local frame of the case: ``x`` north and ``y`` east in metres from the
own ship's first waypoint, the origin, by the WGS84 geodesic (``pyproj.Geod``): a point at
geodesic distance ``d`` and forward azimuth ``a`` from the origin is ``(d cos a, d sin a)``
(the azimuthal equidistant projection centred on the origin), so distances and bearings
from the origin are those of the ellipsoid exactly.  Speeds are knots (1852 m per hour).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.errors import UserError
from cosim.files import NotRegularFileError, read_regular
from guidance.targets import Target

#: one knot [m/s]
KNOT = 1852.0 / 3600.0
#: the default ``--margin`` [m]: added to half the sum of the two ships' lengths
DEFAULT_MARGIN = 100.0
#: a situation file larger than this is not one [bytes]
MAX_BYTES = 16 * 1024**2
#: trafficgen's titles name each target's encounter in order; the classes of
#: docs/equations.md §9b they stand for (the own ship gives way when it overtakes: OT-GW)
TITLE_CLASSES = {"HO": "head_on", "CR-GW": "crossing_give_way",
                 "CR-SO": "crossing_stand_on", "OT-GW": "overtaking", "OT-SO": "overtaken"}
#: the route an older file's ship follows without waypoints: its initial course for this far
#: [m] (what maritime-schema's own models assume)
ROUTE_WITHOUT_WAYPOINTS = 10_000.0


class TrafficError(UserError):
    """A traffic situation file is invalid: the message names the file and the JSON path."""


@dataclass(frozen=True)
class Ship:
    """One ship of a situation: its route (``(lat, lon)`` per waypoint), the speed over
    ground of each leg [m/s], its length and beam [m] and type."""

    route: tuple[tuple[float, float], ...]
    speeds: tuple[float, ...]
    length: float
    beam: float | None
    kind: str | None


@dataclass(frozen=True)
class Situation:
    """A traffic situation read from ``source``: its title, the own ship and the targets."""

    source: Path
    title: str
    own: Ship
    targets: tuple[Ship, ...]

    def expected(self) -> list[str | None]:
        """The encounter of each target as trafficgen's title names it (``None`` where the
        title does not say)."""
        words = [w.strip() for w in self.title.split(",")] if self.title else []
        out = [TITLE_CLASSES.get(w) for w in words]
        return out if len(out) == len(self.targets) else [None] * len(self.targets)


# ------------------------------------------------------------------------------ reading
def read_situation(path: str | Path) -> Situation:
    """The situation in ``path``, checked (module docstring)."""
    p = Path(path)
    try:
        data = read_regular(p, MAX_BYTES)
    except NotRegularFileError as e:
        raise TrafficError(f"{p}: {e.strerror} (at most {MAX_BYTES // 1024**2} MiB: a "
                           "traffic situation file)" if p.is_file() else
                           f"{p}: not a regular file") from None
    except IsADirectoryError:
        raise TrafficError(f"{p}: is a directory, not a traffic situation file") from None
    except FileNotFoundError:
        raise TrafficError(f"{p}: no such file") from None
    except OSError as e:
        raise TrafficError(f"{p}: cannot be read ({e.strerror or e})") from None
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as e:
        raise TrafficError(f"{p}: not a UTF-8 text file ({e.reason} at byte {e.start})") \
            from None
    except (json.JSONDecodeError, TrafficError) as e:
        raise TrafficError(f"{p}: not JSON ({e})") from None
    except RecursionError:
        raise TrafficError(f"{p}: nested too deeply to be a traffic situation") from None
    j = _Json(p)
    root = j.obj(doc, "$")
    title = root.get("title", "")
    if not isinstance(title, str):
        raise j.error("$.title", "must be a string")
    own = _ship(j, j.obj(root.get("ownShip"), "$.ownShip"), "$.ownShip")
    targets = root.get("targetShips", [])
    if not isinstance(targets, list) or not targets:
        raise j.error("$.targetShips", "must be a non-empty array of ships")
    return Situation(p, title, own, tuple(_ship(j, j.obj(t, f"$.targetShips[{k}]"),
                                                f"$.targetShips[{k}]")
                                          for k, t in enumerate(targets)))


def _no_constant(name: str) -> None:
    raise TrafficError(f"{name} is not a JSON number")


class _Json:
    """Typed access to a parsed file, each error naming the file and the JSON path."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, where: str, what: str) -> TrafficError:
        return TrafficError(f"{self.path}: {where}: {what}")

    def obj(self, v: Any, where: str) -> Mapping[str, Any]:
        if not isinstance(v, dict):
            raise self.error(where, "missing, or not an object" if v is None else
                             f"must be an object, not {_kind(v)}")
        return v

    def num(self, v: Any, where: str, lo: float | None = None, hi: float | None = None,
            positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(where, "missing" if v is None else
                             f"must be a number, not {_kind(v)} {json.dumps(v)[:40]}")
        x = float(v)
        if not math.isfinite(x):
            raise self.error(where, f"{x} is not a finite number")
        if (lo is not None and x < lo) or (hi is not None and x > hi) or \
                (positive and not x > 0):
            rng = "> 0" if positive else f"[{lo:g}, {hi:g}]"
            raise self.error(where, f"{x:g} is outside its range ({rng})")
        return x


def _kind(v: Any) -> str:
    return {str: "a string", list: "an array", dict: "an object", bool: "a boolean"}.get(
        type(v), "null" if v is None else type(v).__name__)


def _position(j: _Json, v: Any, where: str) -> tuple[float, float]:
    pos = j.obj(v, where)
    lat_key = "lat" if "lat" in pos else "latitude"
    lon_key = "lon" if "lon" in pos else "longitude"
    return (j.num(pos.get(lat_key), f"{where}.{lat_key}", -90.0, 90.0),
            j.num(pos.get(lon_key), f"{where}.{lon_key}", -180.0, 180.0))


def _ship(j: _Json, ship: Mapping[str, Any], where: str) -> Ship:
    static = j.obj(ship.get("static"), f"{where}.static")
    dims = static.get("dimensions")
    base = f"{where}.static"
    if dims is not None:
        base += ".dimensions"
        dims = j.obj(dims, base)
    else:
        dims = static
    length = j.num(dims.get("length"), f"{base}.length", positive=True)
    width = dims.get("width")
    beam = None if width is None else j.num(width, f"{base}.width", positive=True)
    kind = static.get("shipType")
    wps = ship.get("waypoints")
    if wps is None:
        route, speeds = _from_initial(j, ship, where)
    else:
        if not isinstance(wps, list) or len(wps) < 2:
            raise j.error(f"{where}.waypoints", "must be an array of at least two waypoints")
        if len(wps) > 2:
            raise j.error(f"{where}.waypoints", f"{len(wps)} waypoints: a route of more than "
                          "two (legs) is not supported yet; give the first and the last")
        route, speeds = _from_waypoints(j, ship, wps, where)
    return Ship(route, speeds, length, beam, kind if isinstance(kind, str) else None)


def _from_waypoints(j: _Json, ship: Mapping[str, Any], wps: list[Any], where: str
                    ) -> tuple[tuple[tuple[float, float], ...], tuple[float, ...]]:
    route, speeds = [], []
    for k, w in enumerate(wps):
        w = j.obj(w, f"{where}.waypoints[{k}]")
        route.append(_position(j, w.get("position"), f"{where}.waypoints[{k}].position"))
        if k < len(wps) - 1:  # the leg from waypoint k to k + 1
            leg = w.get("leg")
            if leg is not None:
                sog = j.obj(leg, f"{where}.waypoints[{k}].leg").get("sog")
                speeds.append(j.num(sog, f"{where}.waypoints[{k}].leg.sog", 0.0, 100.0)
                              * KNOT)
                continue
            initial = ship.get("initial")
            if k == 0 and isinstance(initial, dict) and "sog" in initial:
                speeds.append(j.num(initial["sog"], f"{where}.initial.sog", 0.0, 100.0) * KNOT)
                continue
            raise j.error(f"{where}.waypoints[{k}].leg.sog", "missing (the leg's speed)")
    return tuple(route), tuple(speeds)


def _from_initial(j: _Json, ship: Mapping[str, Any], where: str
                  ) -> tuple[tuple[tuple[float, float], ...], tuple[float, ...]]:
    """An older file's ship without waypoints: from its initial position along its initial
    course over ground (:data:`ROUTE_WITHOUT_WAYPOINTS`)."""
    from pyproj import Geod

    init = j.obj(ship.get("initial"), f"{where}.initial")
    lat, lon = _position(j, init.get("position"), f"{where}.initial.position")
    sog = j.num(init.get("sog"), f"{where}.initial.sog", 0.0, 100.0) * KNOT
    cog = j.num(init.get("cog"), f"{where}.initial.cog", 0.0, 360.0)
    lon2, lat2, _ = Geod(ellps="WGS84").fwd(lon, lat, cog, ROUTE_WITHOUT_WAYPOINTS)
    return ((lat, lon), (float(lat2), float(lon2))), (sog,)


# ------------------------------------------------------------------------------ the frame
def local(origin: tuple[float, float], points: Sequence[tuple[float, float]]
          ) -> list[tuple[float, float]]:
    """``(x north, y east)`` [m] of WGS84 ``(lat, lon)`` points in the frame centred on
    ``origin``: geodesic distance and azimuth from the origin (module docstring)."""
    from pyproj import Geod

    geod = Geod(ellps="WGS84")
    out = []
    for lat, lon in points:
        if (lat, lon) == origin:
            out.append((0.0, 0.0))
            continue
        az, _, d = geod.inv(origin[1], origin[0], lon, lat)
        a = math.radians(az)
        out.append((d * math.cos(a), d * math.sin(a)))
    return out


def geographic(origin: tuple[float, float], points: Sequence[tuple[float, float]]
               ) -> list[tuple[float, float]]:
    """``(lat, lon)`` of local ``(x, y)`` points: the inverse of :func:`local`."""
    from pyproj import Geod

    geod = Geod(ellps="WGS84")
    out = []
    for x, y in points:
        d, az = math.hypot(x, y), math.degrees(math.atan2(y, x))
        lon, lat, _ = geod.fwd(origin[1], origin[0], az, d)
        out.append((float(lat), float(lon)))
    return out


# ------------------------------------------------------------------------------ to a case
@dataclass(frozen=True)
class Imported:
    """A situation as a case: its id, the own path, the targets, the design's columns, the
    origin and the own ship's dimensions, and each target's expected encounter."""

    id: str
    start: tuple[float, float]
    end: tuple[float, float]
    u_d: float
    targets: tuple[Target, ...]
    vessel: tuple[str, str, str]
    origin: tuple[float, float]
    own_dimensions: tuple[float, float]
    expected: tuple[str | None, ...]


def to_case(sit: Situation, vessel: tuple[str, str, str], margin: float = DEFAULT_MARGIN
            ) -> Imported:
    """The case of ``sit``: the own path from its first to its last waypoint at its first
    leg's speed, each target kinematic from its first waypoint along its leg at the leg's
    speed, radius ``(L_own + L_target) / 2 + margin``."""
    from scenarios.scenario import check_id

    rid = sit.source.stem
    why = check_id(rid)
    if why is not None:
        raise TrafficError(f"{sit.source}: the file's stem {rid!r} is the case id and {why}")
    own = sit.own
    origin = own.route[0]
    start, end = local(origin, [own.route[0], own.route[-1]])
    if math.hypot(end[0] - start[0], end[1] - start[1]) < 1.0:
        raise TrafficError(f"{sit.source}: $.ownShip.waypoints: the route's first and last "
                           "waypoints coincide (no path to follow)")
    if not own.speeds[0] > 0:
        raise TrafficError(f"{sit.source}: $.ownShip: the first leg's speed is 0 (the own "
                           "ship must be under way)")
    targets = []
    for k, t in enumerate(sit.targets):
        (x0, y0), (x1, y1) = local(origin, [t.route[0], t.route[-1]])
        course = math.atan2(y1 - y0, x1 - x0) if (x1, y1) != (x0, y0) else 0.0
        targets.append(Target(f"T{k + 1}", x0, y0, course % (2 * math.pi), t.speeds[0],
                              (own.length + t.length) / 2.0 + margin))
    return Imported(rid, start, end, own.speeds[0], tuple(targets), vessel, origin,
                    (own.length, own.beam if own.beam is not None else own.length / 10.0),
                    tuple(sit.expected()))


def situation_files(sources: Iterable[str | Path]) -> list[Path]:
    """The situation files named by ``sources``: files as given, folders as their ``*.json``
    files in name order."""
    out: list[Path] = []
    for s in sources:
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.glob("*.json") if q.is_file())
            if not found:
                raise TrafficError(f"{p}: a folder without traffic situation files (*.json)")
            out += found
        elif p.exists() or p.is_symlink():
            out.append(p)
        else:
            raise TrafficError(f"{p}: no such file or folder")
    return out


# ------------------------------------------------------------------------------ the files
#: the scenario columns an imported case writes, after the required ones
_EXTRA = ("u_d", "origin_lat", "origin_lon", "own_length", "own_beam")


def scenario_text(cases: Sequence[Imported], dt: float = 0.1) -> str:
    """The scenario file of ``cases`` (no static obstacle; the own ship's speed, the origin
    and the own ship's dimensions as columns)."""
    lines = ["id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
             "obstacle_r,dt," + ",".join(_EXTRA)]
    for c in cases:
        nums = ",".join(repr(float(v)) for v in (*c.start, *c.end))
        extra = ",".join(repr(float(v)) for v in (c.u_d, *c.origin, *c.own_dimensions))
        lines.append(f"{c.id},{','.join(c.vessel)},{nums},,,,{dt!r},{extra}")
    return "\n".join(lines) + "\n"


def targets_text(cases: Sequence[Imported]) -> str:
    """The targets file of ``cases``, each target's expected encounter in ``expected``."""
    lines = ["id,target,x,y,course,speed,r,model,t_start,expected"]
    for c in cases:
        for t, e in zip(c.targets, c.expected):
            nums = ",".join(repr(float(v)) for v in (t.x, t.y, t.course, t.speed, t.r))
            lines.append(f"{c.id},{t.name},{nums},{t.model},{float(t.t_start)!r},{e or ''}")
    return "\n".join(lines) + "\n"


def import_situations(sources: Iterable[str | Path], design: str = "colreg",
                      margin: float = DEFAULT_MARGIN) -> list[Imported]:
    """Every situation of ``sources`` (files, or folders of ``*.json``) as a case; one case
    id per file stem, each once."""
    from scenarios.imazu import DESIGNS

    if design not in DESIGNS:
        raise TrafficError(f"--design {design!r}: choose one of {', '.join(DESIGNS)}")
    if not (math.isfinite(margin) and margin >= 0):
        raise TrafficError(f"--margin {margin!r}: must be a number of metres >= 0")
    vessel = DESIGNS[design][0]
    cases: list[Imported] = []
    seen: dict[str, Path] = {}
    for f in situation_files(sources):
        c = to_case(read_situation(f), vessel, margin)
        if c.id in seen:
            raise TrafficError(f"{f}: the case id {c.id!r} (the file's stem) is also that of "
                               f"{seen[c.id]}")
        seen[c.id] = f
        cases.append(c)
    return cases


def write(cases: Sequence[Imported], out: str | Path, force: bool = False,
          inputs: Sequence[str | Path] = ()) -> tuple[Path, Path]:
    """``out`` (``FILE.csv``) and ``FILE.targets.csv``, each written atomically after the
    scenario format's own rules read them back; an existing file is replaced only with
    ``force``, an input never."""
    from cosim.files import atomic_write
    from scenarios.targets import companion

    csv = Path(out)
    if csv.suffix.lower() != ".csv":
        raise TrafficError(f"--out {csv}: must name a .csv file (the targets file is written "
                           "beside it)")
    texts = {csv: scenario_text(cases), companion(csv): targets_text(cases)}
    _validate(texts)
    ins = {Path(p).resolve() for p in inputs}
    for f in texts:
        if f.resolve() in ins:
            raise TrafficError(f"--out {csv}: writing {f.name} would replace the input {f}")
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise TrafficError(f"--out {csv}: {f} exists and is not a regular file")
        if f.exists() and not force:
            raise TrafficError(f"--out {csv}: {f} exists; pass --force to replace it, or "
                               "choose another --out")
    try:
        csv.parent.mkdir(parents=True, exist_ok=True)
        written = [atomic_write(f, _writer(t)) for f, t in texts.items()]
    except OSError as e:
        raise TrafficError(f"--out {csv}: cannot write ({e.strerror})") from None
    return written[0], written[1]


def _writer(text: str) -> Callable[[Path], object]:
    return lambda p: p.write_text(text, encoding="utf-8")


def _validate(texts: Mapping[Path, str]) -> None:
    """Read the files back with :func:`scenarios.scenario.load` in a scratch folder: what
    ``run`` would refuse is one line here, before anything is written."""
    import tempfile

    from scenarios.scenario import load

    with tempfile.TemporaryDirectory(prefix="shipcosim-import-") as tmp:
        paths = [Path(tmp) / f.name for f in texts]
        for p, t in zip(paths, texts.values()):
            p.write_text(t, encoding="utf-8")
        try:
            load(paths[0], paths[1])
        except UserError as e:
            raise TrafficError("the imported situations would not run: "
                               + str(e).replace(f"{tmp}/", "")) from None


def load_situations(sources: Iterable[str | Path], design: str = "colreg",
                    margin: float = DEFAULT_MARGIN) -> tuple[Path, Path, Any]:
    """The situations as ``run`` takes them: imported into a scratch folder exactly as
    ``shipcosim import trafficgen`` would write them; returns the scenario file, its targets
    file and the folder (a ``TemporaryDirectory``, removed when it is dropped)."""
    import tempfile

    cases = import_situations(sources, design, margin)
    tmp = tempfile.TemporaryDirectory(prefix="shipcosim-situations-")
    csv = Path(tmp.name) / "situations.csv"
    a, b = write(cases, csv)
    return a, b, tmp


def is_situation_source(path: str | Path) -> bool:
    """Whether ``run`` was given traffic situations (a ``.json`` file or a folder of them)
    rather than a scenario CSV."""
    p = Path(path)
    return p.suffix.lower() == ".json" or (p.is_dir() and any(p.glob("*.json")))


# ------------------------------------------------------------------------------ export
#: the title abbreviation of each class (the inverse of :data:`TITLE_CLASSES`)
CLASS_TITLES = {v: k for k, v in TITLE_CLASSES.items()}


def situation_of(sc: Any, margin: float = DEFAULT_MARGIN) -> dict[str, Any]:
    """The traffic situation (``schemaVersion`` 0.2.0, as trafficgen writes it) of a scenario
    case with targets: the own ship from the path's start to its end at ``u_d``, each target
    from its start along its course for the case's duration at its speed, the lengths such
    that the import gives each target's radius back with ``margin``, the frame's origin from
    ``origin_lat``/``origin_lon`` (else 0, 0)."""
    from fmus import model
    from scenarios.scenario import t_end_of

    run, where = sc.config.run, sc.where
    if not sc.targets:
        raise TrafficError(f"{where}: a case without targets is no traffic situation")
    if sc.obstacle is not None:
        raise TrafficError(f"{where}: columns obstacle_x, obstacle_y, obstacle_r: a traffic "
                           "situation has no static obstacle")
    origin = (run.origin_lat or 0.0, run.origin_lon or 0.0)
    L_own = run.own_length or model.L_PP
    beam = run.own_beam or (model.BEAM if run.own_length is None else L_own / 10.0)
    u = sc.config.vs.u_d
    classes = sc.case.classes[len(sc.case.circles) - len(sc.targets):]
    ships = []
    duration = t_end_of(sc)
    for t in sc.targets:
        length = 2.0 * (t.r - margin) - L_own
        if not length > 0:
            raise TrafficError(f"{where}: target {t.name}: radius {t.r:g} m is no more than "
                               f"the margin {margin:g} m plus half the own ship's length "
                               f"{L_own:g} m: no target length gives it back (--margin)")
        vx, vy = t.velocity
        end = (t.x + vx * duration, t.y + vy * duration)
        ships.append(_ship_json(geographic(origin, [(t.x, t.y), end]), t.speed,
                                math.degrees(t.course) % 360, length, length / 6.0,
                                t.name))
    heading = math.degrees(sc.case.heading) % 360
    own = _ship_json(geographic(origin, [sc.start, sc.end]), u, heading, L_own, beam, "own")
    title = ", ".join(CLASS_TITLES.get(t.expected or c, c) for t, c in zip(sc.targets, classes))
    from scenarios import version

    # the schema asks who made the file in trafficgenVersion: the tool and its version
    return {"trafficgenVersion": f"shipcosim {version()}", "schemaVersion": "0.2.0",
            "title": title,
            "description": f"{sc.id}, exported by shipcosim", "ownShip": own,
            "targetShips": ships}


def _ship_json(route: Sequence[tuple[float, float]], speed: float, heading: float,
               length: float, width: float, name: str) -> dict[str, Any]:
    return {"initial": {"heading": heading, "navStatus": "Under way using engine"},
            "waypoints": [{"position": {"lon": lon, "lat": lat}, "leg": {"sog": speed / KNOT}}
                          for lat, lon in route],
            "static": {"id": 1, "name": name,
                       "dimensions": {"length": length, "width": width}}}


def export(path: str | Path, out: str | Path, margin: float = DEFAULT_MARGIN,
           force: bool = False) -> list[Path]:
    """Each case of the scenario file ``path`` with targets as ``out/<id>.json``, written
    atomically; an existing file is replaced only with ``force``."""
    from cosim.files import atomic_write
    from scenarios.scenario import load

    docs = {sc.id: situation_of(sc, margin) for sc in load(path)}
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise TrafficError(f"--out {d}: exists and is not a directory")
    for cid in docs:
        f = d / f"{cid}.json"
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise TrafficError(f"--out {d}: {f} exists and is not a regular file")
        if f.exists() and not force:
            raise TrafficError(f"--out {d}: {f} exists; pass --force to replace it")
    d.mkdir(parents=True, exist_ok=True)
    return [atomic_write(d / f"{cid}.json", _writer(json.dumps(doc, indent=4) + "\n"))
            for cid, doc in docs.items()]
