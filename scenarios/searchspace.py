"""The space ``shipcosim search`` searches (docs/search.md): ``--param NAME=lo:hi`` over a
case's optional columns, its targets' fields (``T1.speed``) and their encounter geometry
(``T1.tcpa``, ``T1.dcpa``, docs/equations.md §14), and a candidate applied to the case."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from cosim.errors import UserError
from guidance.targets import Target
from scenarios.config import COLUMNS
from scenarios.format import Scenario, ScenarioError, check_consistent, optional_columns
from scenarios.sweepplan import parse_range

#: the fields of a target a search may set, as ``<target>.<field>``
TARGET_FIELDS = ("x", "y", "course", "speed", "r", "t_start")
#: the encounter geometry of a target (docs/equations.md §14)
GEOMETRY = ("tcpa", "dcpa")


class SearchError(UserError):
    """A search is invalid: the message names the flag, the parameter and the value."""


@dataclass(frozen=True)
class Param:
    """One searched parameter: its name as given, its box ``[lo, hi]``, and what it sets: a
    scenario column (``target`` is ``None``), or a ``field`` of the target ``target``."""

    name: str
    lo: float
    hi: float
    target: str | None = None
    field: str | None = None


def parse_params(specs: Sequence[str], sc: Scenario) -> list[Param]:
    """``["T1.tcpa=300:900", "T_B=20:80"]`` for the case ``sc``: every name, box and value
    checked (one line naming the flag, the parameter and what is wrong)."""
    if not specs:
        raise SearchError("search needs at least one --param NAME=lo:hi")
    out: list[Param] = []
    for spec in specs:
        name, lo, hi = parse_range(spec, "--param", "T1.tcpa=300:900", SearchError,
                                   r"[A-Za-z0-9_.]+")
        if not lo < hi:
            raise SearchError(f"--param {name}: lo = {lo:g} must be below hi = {hi:g}")
        if any(p.name == name for p in out):
            raise SearchError(f"--param {name}: given twice")
        out.append(_param(name, lo, hi, sc))
    _moving_at_cpa(out, sc)
    _placed_or_set(out)
    return out


def _placed_or_set(params: Sequence[Param]) -> None:
    """A target placed by ``tcpa``/``dcpa`` has its start (``x``, ``y``) set by the placement
    (docs/equations.md §14): searching its start as well would record values it never had."""
    placed = {p.target for p in params if p.field in GEOMETRY}
    for p in params:
        if p.target in placed and p.field in ("x", "y"):
            raise SearchError(f"--param {p.name}: {p.target} is placed by its tcpa and dcpa, "
                              "which set its x and y; search one or the other")


def _moving_at_cpa(params: Sequence[Param], sc: Scenario) -> None:
    """A target placed by ``tcpa`` must be moving at its closest approach: the box's least
    ``tcpa`` not before its latest ``t_start`` (docs/equations.md §14: before ``t_start`` it
    waits at its start, so the straight-line approach would not happen)."""
    for p in params:
        if p.field != "tcpa":
            continue
        t = next(t for t in sc.targets if t.name == p.target)
        start = next((q.hi for q in params if q.target == p.target and q.field == "t_start"),
                     float(t.t_start))
        if p.lo < start:
            raise SearchError(f"--param {p.name}: lo = {p.lo:g} is before {p.target}'s "
                              f"t_start (up to {start:g} s): the target would still wait at "
                              "its start at the closest approach")


def _param(name: str, lo: float, hi: float, sc: Scenario) -> Param:
    if "." in name:
        return _target_param(name, lo, hi, sc)
    if name not in COLUMNS:
        raise SearchError(f"--param {name}: unknown parameter (the optional scenario columns, "
                          f"or <target>.<field> with a field from "
                          f"{', '.join(TARGET_FIELDS + GEOMETRY)})")
    if COLUMNS[name].spec.kind == "path":
        raise SearchError(f"--param {name}: a path is not a search parameter")
    for v in (lo, hi):
        try:
            optional_columns(f"--param {name}", {name: repr(v)})
        except ScenarioError as e:
            raise SearchError(str(e).replace(f"column {name}: ", "")) from None
    return Param(name, lo, hi)


def _target_param(name: str, lo: float, hi: float, sc: Scenario) -> Param:
    tname, _, field = name.partition(".")
    names = [t.name for t in sc.targets]
    if tname not in names:
        raise SearchError(f"--param {name}: case {sc.id} has no target {tname} (it has: "
                          f"{', '.join(names) or 'none'})")
    if field not in TARGET_FIELDS + GEOMETRY:
        raise SearchError(f"--param {name}: unknown field {field!r} of a target (choose "
                          f"from {', '.join(TARGET_FIELDS + GEOMETRY)})")
    least = {"tcpa": (0.0, "the time to the closest approach must be positive"),
             "r": (0.0, "a target's r must be positive"),
             "speed": (0.0, "a target's speed must be positive")}
    if field in least and not lo > least[field][0]:
        raise SearchError(f"--param {name}: lo = {lo:g}: {least[field][1]}")
    if field == "t_start" and lo < 0:
        raise SearchError(f"--param {name}: lo = {lo:g}: t_start must be >= 0")
    return Param(name, lo, hi, tname, field)


# ============================================================================= placement
def place(start: tuple[float, float], direction: tuple[float, float], u_d: float,
          course: float, speed: float, tcpa: float, dcpa: float,
          t_start: float = 0.0) -> tuple[float, float]:
    """Where a target must start so that, with the own ship on its path from ``start`` along
    the unit ``direction`` at ``u_d`` and the target on a straight line at ``course`` and
    ``speed`` (moving from ``t_start``), their closest approach comes at ``tcpa`` with the
    signed miss distance ``dcpa`` (positive: the target passes ahead of the own ship;
    docs/equations.md §14)."""
    Tx, Ty = direction
    vx, vy = speed * math.cos(course), speed * math.sin(course)
    wx, wy = vx - u_d * Tx, vy - u_d * Ty  # the target's velocity relative to the own ship
    nw = math.hypot(wx, wy)
    if nw < 1e-9:
        raise SearchError("the target moves with the own ship (no relative motion): no "
                          "closest approach to place it by")
    nx, ny = -wy / nw, wx / nw  # a unit normal of w
    ahead = nx * Tx + ny * Ty
    if abs(ahead) < 1e-9:  # w along the path: positive is the own ship's starboard side
        ahead = nx * -Ty + ny * Tx
    if ahead < 0:
        nx, ny = -nx, -ny
    # the miss vector at the CPA, then back along the relative line to t = 0
    rx, ry = dcpa * nx - wx * tcpa, dcpa * ny - wy * tcpa
    # the target's line at t = 0, then where it waits until t_start
    return start[0] + rx + vx * t_start, start[1] + ry + vy * t_start


def apply(sc: Scenario, params: Sequence[Param], values: Mapping[str, float]) -> Scenario:
    """``sc`` with a candidate's ``values`` (by parameter name): the columns set and checked
    like scenario cells, the targets' fields set, then each target with a ``tcpa`` or
    ``dcpa`` placed (the other taken from its placement in the file)."""
    opts = dict(sc.opts)
    for p in params:
        if p.target is None:
            o, _ = optional_columns(f"--param {p.name}", {p.name: repr(float(values[p.name]))})
            opts.update(o)
    targets = list(sc.targets)
    for i, t in enumerate(targets):
        mine = {str(p.field): float(values[p.name]) for p in params if p.target == t.name}
        fields: dict[str, Any] = {k: v for k, v in mine.items() if k in TARGET_FIELDS}
        t = dataclasses.replace(t, **fields)
        if "tcpa" in mine or "dcpa" in mine:
            t = _placed(sc, opts, t, mine)
        targets[i] = t
    out = dataclasses.replace(sc, opts=opts, targets=tuple(targets))
    try:
        check_consistent(f"search of case {sc.id}", {k: str(v) for k, v in opts.items()},
                         sc.dt, opts)
    except ScenarioError as e:
        raise SearchError(str(e)) from None
    return out


def _placed(sc: Scenario, opts: Mapping[str, object], t: Target,
            mine: Mapping[str, float]) -> Target:
    from scenarios.config import CaseConfig

    u_d = CaseConfig.from_columns(dict(opts)).vs.u_d
    L = math.hypot(sc.end[0] - sc.start[0], sc.end[1] - sc.start[1])
    T = ((sc.end[0] - sc.start[0]) / L, (sc.end[1] - sc.start[1]) / L)
    tc, dc = cpa_of(sc.start, T, u_d, t)
    x, y = place(sc.start, T, u_d, t.course, t.speed, mine.get("tcpa", tc),
                 mine.get("dcpa", dc), t.t_start)
    return dataclasses.replace(t, x=x, y=y)


def cpa_of(start: tuple[float, float], direction: tuple[float, float], u_d: float,
           t: Target) -> tuple[float, float]:
    """The time and signed miss distance of a target's closest approach to the own ship on
    straight lines (the inverse of :func:`place`)."""
    vx, vy = t.velocity
    wx, wy = vx - u_d * direction[0], vy - u_d * direction[1]
    ww = wx * wx + wy * wy
    # the target's line at t = 0 (it waits at (x, y) until t_start)
    rx, ry = t.x - vx * t.t_start - start[0], t.y - vy * t.t_start - start[1]
    if ww < 1e-18:
        return 0.0, math.hypot(rx, ry)
    tc = -(rx * wx + ry * wy) / ww
    mx, my = rx + wx * tc, ry + wy * tc
    nw = math.sqrt(ww)
    nx, ny = -wy / nw, wx / nw
    ahead = nx * direction[0] + ny * direction[1]
    if abs(ahead) < 1e-9:
        ahead = -nx * direction[1] + ny * direction[0]
    sign = 1.0 if ahead >= 0 else -1.0
    return tc, sign * (mx * nx + my * ny)
