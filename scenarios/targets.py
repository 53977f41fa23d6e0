"""The targets file of a scenario (``docs/scenarios.md``, docs/equations.md §9): one row per
moving obstacle or target ship per case, beside the scenario file ``<stem>.csv`` as
``<stem>.targets.csv`` (or given with ``--targets``).  Every problem is one error that names
the file, the row and the column.
"""

from __future__ import annotations

import re
from pathlib import Path

from cosim.errors import UserError
from guidance.colreg import CLASSES
from guidance.targets import MODELS, NAME_PATTERN, Target
from scenarios.csvfile import number, read_rows, records

REQUIRED = ("id", "target", "x", "y", "course", "speed", "r")
OPTIONAL = ("model", "t_start", "expected")
#: the name the static obstacle of a case goes by in ``encounters.csv``
STATIC_NAME = "obstacle"
#: the most targets a case may have (docs/outputs.md): the run's cost grows linearly with
#: them (a thousand targets over 50 steps take seconds), and no encounter needs more
MAX_TARGETS = 1000
_NAME = re.compile(NAME_PATTERN)


class TargetsError(UserError):
    """A targets file is invalid: the message names the file, the row and the column."""


def companion(scenario_file: str | Path) -> Path:
    """``<stem>.targets.csv`` beside ``<stem>.csv``."""
    p = Path(scenario_file)
    return p.with_name(p.stem + ".targets.csv")


def _where(p: Path, line: int, rid: str | None = None, name: str | None = None) -> str:
    who = ", ".join(x for x in ((f"id {rid}" if rid else ""),
                                (f"target {name}" if name else "")) if x)
    return f"{p}: row {line}" + (f" ({who})" if who else "")


def _num(where: str, col: str, text: str) -> float:
    if not text:
        raise TargetsError(f"{where}: column {col}: missing required value")
    return number(where, col, text, TargetsError)


def load_targets(path: str | Path, ids: list[str], scenario_file: str
                 ) -> dict[str, list[tuple[int, Target]]]:
    """Parse and check a targets file against the case ids of ``scenario_file``: per case id
    the ``(row, Target)`` pairs in file order."""
    p = Path(path)
    rows = read_rows(p, "targets file", TargetsError)  # the scenario file's reading rules
    header = [h.strip() for h in rows[0]]
    _check_header(p, header)
    known = set(ids)
    out: dict[str, list[tuple[int, Target]]] = {}
    for line, cells in records(p, rows, header, TargetsError):
        rid, name = cells["id"], cells["target"]
        if not rid:
            raise TargetsError(f"{_where(p, line)}: column id: missing required value")
        if rid not in known:
            raise TargetsError(f"{_where(p, line, rid, name or None)}: column id: no case "
                               f"{rid!r} in {scenario_file}")
        _check_name(p, line, rid, name, out.get(rid, []))
        if len(out.get(rid, ())) >= MAX_TARGETS:
            raise TargetsError(f"{_where(p, line, rid, name)}: case {rid} has more than "
                               f"{MAX_TARGETS} targets (the most a case may have)")
        out.setdefault(rid, []).append((line, _target(p, line, rid, name, cells)))
    return out


def _check_header(p: Path, header: list[str]) -> None:
    for i, col in enumerate(header, start=1):
        if not col:
            raise TargetsError(f"{p}: header: column {i} has no name (a trailing comma?)")
        if col not in REQUIRED and col not in OPTIONAL:
            raise TargetsError(f"{p}: header: unknown column {col!r} (required: "
                               f"{', '.join(REQUIRED)}; optional: {', '.join(OPTIONAL)})")
        if col in header[: i - 1]:
            raise TargetsError(f"{p}: header: column {col!r} appears twice")
    for col in REQUIRED:
        if col not in header:
            raise TargetsError(f"{p}: header: required column {col!r} is missing")


def _check_name(p: Path, line: int, rid: str, name: str,
                before: list[tuple[int, Target]]) -> None:
    where = _where(p, line, rid, name or None)
    if not name:
        raise TargetsError(f"{where}: column target: missing required value")
    if not _NAME.fullmatch(name) or len(name) > 64:
        raise TargetsError(f"{where}: column target: {name!r} must match {NAME_PATTERN} "
                           "(letters, digits, '_'; at most 64)")
    if name == STATIC_NAME:
        raise TargetsError(f"{where}: column target: {name!r} is the name of the case's "
                           "static obstacle in encounters.csv")
    for first, t in before:
        if t.name == name:
            raise TargetsError(f"{where}: column target: duplicate target {name!r} in case "
                               f"{rid} (first on row {first})")


def _target(p: Path, line: int, rid: str, name: str, cells: dict[str, str]) -> Target:
    where = _where(p, line, rid, name)
    x, y, course, speed, r = (_num(where, c, cells[c])
                              for c in ("x", "y", "course", "speed", "r"))
    if not r > 0.0:
        raise TargetsError(f"{where}: column r: {cells['r']} must be positive")
    if speed < 0.0:
        raise TargetsError(f"{where}: column speed: {cells['speed']} must be >= 0")
    model = cells.get("model", "") or "kinematic"
    if model not in MODELS:
        raise TargetsError(f"{where}: column model: unknown value {model!r} (allowed: "
                           f"{', '.join(MODELS)})")
    t_start = 0.0
    if cells.get("t_start", ""):
        t_start = _num(where, "t_start", cells["t_start"])
        if t_start < 0.0:
            raise TargetsError(f"{where}: column t_start: {cells['t_start']} must be >= 0")
    expected = cells.get("expected", "") or None
    if expected is not None and expected not in CLASSES:
        raise TargetsError(f"{where}: column expected: unknown encounter {expected!r} "
                           f"(allowed: {', '.join(CLASSES)})")
    return Target(name, x, y, course, speed, r, model, t_start, expected)
