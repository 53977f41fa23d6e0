"""The scenario format (``docs/scenarios.md``): a CSV row read into a :class:`Scenario`, with
errors that name the file, the row and the column.

One row per case.  Required columns: :data:`REQUIRED`; optional columns (blank = the
default): :data:`scenarios.config.COLUMNS`, plus ``fmu:NAME`` columns that set any variable
of the plant FMU before initialization.  What needs the case resolved (its targets' circles,
its COLREG logic) is checked by :mod:`scenarios.case`; :func:`scenarios.scenario.load` does
both, for the whole file, before anything runs or is written.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import TYPE_CHECKING

from cosim.errors import UserError
from cosim.params import why
from fmus.model import MAX_SUBSTEPS
from guidance.targets import Target
from scenarios.config import COLUMNS, OWN_PLANT, CaseConfig
from scenarios.csvfile import number, read_rows, records

if TYPE_CHECKING:
    from scenarios.case import Case

REQUIRED = ("id", "vessel", "barrier", "nominal", "start_x", "start_y", "end_x", "end_y", "dt")
#: the static obstacle: all three given, or all three blank (or absent) for none
OBSTACLE = ("obstacle_x", "obstacle_y", "obstacle_r")
ENUMS = {
    "vessel": ("particle", "unicycle", "variable_speed_unicycle", "potential"),
    "barrier": ("cbf", "synergistic", "modified_obstacle", "log_barrier", "none"),
    "nominal": ("tanh_return", "los", "heading", "gradient", "colreg"),
    "integrator": ("rk4", "euler"),
}
#: the (vessel, barrier) pairs that exist, with the nominal laws each takes
COMBINATIONS = {
    ("particle", "cbf"): ("tanh_return",),
    ("unicycle", "synergistic"): ("los", "heading"),
    ("unicycle", "modified_obstacle"): ("los", "heading", "colreg"),
    ("variable_speed_unicycle", "modified_obstacle"): ("colreg", "los", "heading"),
    ("variable_speed_unicycle", "none"): ("colreg", "los", "heading"),
    ("potential", "log_barrier"): ("gradient",),
}
#: the (vessel, barrier) pairs that also take any registered plug-in nominal (docs/plugins.md)
PLUGGABLE = (("unicycle", "modified_obstacle"), ("variable_speed_unicycle", "modified_obstacle"),
             ("variable_speed_unicycle", "none"))


class ScenarioError(UserError):
    """A scenario file is invalid: the message names the file, the row (id) and the column."""


#: a case id is a name, never a path: it becomes the name of the case's output folder
ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
#: names that the outputs of a run (and of the tools built on it) use beside the case folders
RESERVED_IDS = frozenset({"summary.csv", "summary", "encounters.csv", "comparison.png",
                          "comparison.pdf", "comparison.svg", "report.html", "index.html", "runs",
                          "sweep.parquet", "sweep.json", "figures"})
#: names that Windows cannot use for a file, whatever the extension
_WINDOWS = re.compile(r"(con|prn|aux|nul|com[0-9]|lpt[0-9])(\..*)?", re.IGNORECASE)


def check_id(rid: str) -> str | None:
    """Why ``rid`` cannot be a case id, or ``None`` when it can (``docs/scenarios.md``)."""
    if "\x00" in rid:
        return "contains a NUL character"
    if len(rid) > 100:
        return f"is {len(rid)} characters long (at most 100)"
    if rid in (".", "..") or "/" in rid or "\\" in rid:
        return "is a path, not a name (no '/', '\\', '.' or '..')"
    if not ID_PATTERN.fullmatch(rid):
        return ("must match [A-Za-z0-9][A-Za-z0-9._-]* (letters, digits, '.', '_', '-'; "
                "not starting with '.', '_' or '-')")
    if rid.lower() in RESERVED_IDS:
        return "is reserved for an output file of the run"
    if _WINDOWS.fullmatch(rid):
        return "is a reserved device name on Windows"
    if rid.endswith("."):
        return "ends with '.'"
    return None


@dataclass(frozen=True)
class Scenario:
    """One parsed, checked row.  ``opts`` holds the optional columns that were given."""

    id: str
    vessel: str
    barrier: str
    nominal: str
    start: tuple[float, float]
    end: tuple[float, float]
    obstacle: tuple[float, float, float] | None
    dt: float
    opts: dict[str, float | str] = field(default_factory=dict)
    fmu_start: dict[str, float] = field(default_factory=dict)
    source: str = "<scenario>"
    line: int = 0
    #: the moving obstacles and target ships (``scenarios.targets``), in file order
    targets: tuple[Target, ...] = ()
    #: where each target was read: ``file: row N``
    target_rows: tuple[str, ...] = ()

    @functools.cached_property
    def config(self) -> CaseConfig:
        """The typed configuration: the given optional columns over their defaults (derived
        from ``opts`` once; ``dataclasses.replace`` makes a new scenario)."""
        return CaseConfig.from_columns(self.opts)

    @functools.cached_property
    def case(self) -> Case:
        """The case resolved once (:func:`scenarios.case.resolve`): path, heading, circles,
        COLREG logic, margin."""
        from scenarios.case import resolve  # the layer above the format: resolved on use

        return resolve(self)

    @property
    def where(self) -> str:
        """``file: row N (id X)`` for messages."""
        return _where(self.source, self.line, self.id)

    def file_column(self, name: str) -> FsPath:
        """The path a file column (``ship_fmu``, ``ports``) names, relative to the scenario
        file's folder unless absolute."""
        p = FsPath(str(self.opts[name]))
        return p if p.is_absolute() else FsPath(self.source).parent / p


# ================================================================================ parsing
def _where(path: str, line: int, rid: str | None) -> str:
    return f"{path}: row {line}" + (f" (id {rid})" if rid else "")


def read_cases(path: str | FsPath) -> list[Scenario]:
    p = FsPath(path)
    rows = _read_rows(p)
    header = [h.strip() for h in rows[0]]
    _check_header(p, header)
    out: list[Scenario] = []
    ids: dict[str, tuple[int, str]] = {}
    for line, cells in records(p, rows, header, ScenarioError):
        rid = cells["id"]
        for col in REQUIRED:
            if not cells[col]:
                raise ScenarioError(f"{_where(str(p), line, rid or None)}: column {col}: "
                                    "missing required value")
        _check_new_id(p, line, rid, ids)
        out.append(_row(p, line, rid, cells))
    if not out:
        raise ScenarioError(f"{p}: no scenario rows below the header")
    return out


def _read_rows(p: FsPath) -> list[list[str]]:
    return read_rows(p, "scenario file", ScenarioError)


def _check_header(p: FsPath, header: list[str]) -> None:
    for i, col in enumerate(header, start=1):
        if not col:
            raise ScenarioError(f"{p}: header: column {i} has no name (a trailing comma?)")
        if (col not in REQUIRED and col not in OBSTACLE and col not in COLUMNS
                and not col.startswith("fmu:")):
            if len(header) == 1 and ";" in col:
                raise ScenarioError(f"{p}: header: the columns are separated by ';': write "
                                    "them comma-separated (a CSV exported with a comma "
                                    "decimal separator needs a '.' one too)")
            raise ScenarioError(f"{p}: header: unknown column {col!r} (required: "
                                f"{', '.join(REQUIRED)}; the static obstacle: "
                                f"{', '.join(OBSTACLE)}; optional: see docs/scenarios.md)")
        if col == "fmu:":
            raise ScenarioError(f"{p}: header: column 'fmu:' needs an FMU variable name")
        if col in header[: i - 1]:
            raise ScenarioError(f"{p}: header: column {col!r} appears twice")
    for col in REQUIRED:
        if col not in header:
            raise ScenarioError(f"{p}: header: required column {col!r} is missing")


def _check_new_id(p: FsPath, line: int, rid: str, ids: dict[str, tuple[int, str]]) -> None:
    """``rid`` is a valid case id (:func:`check_id`) not used before in the file."""
    reason = check_id(rid)
    if reason is not None:
        raise ScenarioError(f"{_where(str(p), line, None)}: column id: {rid!r} {reason}")
    if rid.casefold() in ids:
        first, other = ids[rid.casefold()]
        more = "" if other == rid else (f" as {other!r}; ids that differ only in case "
                                        "would share a folder on some file systems")
        raise ScenarioError(f"{_where(str(p), line, rid)}: column id: duplicate id {rid!r} "
                            f"(first on row {first}{more})")
    ids[rid.casefold()] = (line, rid)


def _num(where: str, col: str, text: str) -> float:
    return number(where, col, text, ScenarioError)


def _row(p: FsPath, line: int, rid: str, cells: dict[str, str]) -> Scenario:
    where = _where(str(p), line, rid)
    _check_kind(where, cells)
    num = {c: _num(where, c, cells[c]) for c in REQUIRED[4:]}
    given = [c for c in OBSTACLE if cells.get(c, "")]
    if given and len(given) < 3:
        missing = [c for c in OBSTACLE if c not in given]
        raise ScenarioError(f"{where}: column {missing[0]}: missing (a static obstacle needs "
                            "obstacle_x, obstacle_y and obstacle_r; leave all three blank for "
                            "none)")
    for c in given:
        num[c] = _num(where, c, cells[c])
    start, end, obstacle = _geometry(where, cells, num)
    opts, fmu_start = optional_columns(where, cells)
    check_consistent(where, cells, num["dt"], opts)
    return Scenario(rid, cells["vessel"], cells["barrier"], cells["nominal"], start, end,
                    obstacle, num["dt"], opts, fmu_start, str(p), line)


def _check_kind(where: str, cells: dict[str, str]) -> None:
    for col in ("vessel", "barrier"):
        if cells[col] not in ENUMS[col]:
            raise ScenarioError(f"{where}: column {col}: unknown value {cells[col]!r} "
                                f"(allowed: {', '.join(ENUMS[col])})")
    key = (cells["vessel"], cells["barrier"])
    if key not in COMBINATIONS:
        ok = ", ".join(f"{v}+{b}" for v, b in COMBINATIONS)
        raise ScenarioError(f"{where}: columns vessel, barrier: {key[0]} with {key[1]} is not "
                            f"a virtual vessel (choose one of {ok})")
    nom = cells["nominal"]
    if nom in COMBINATIONS[key]:
        return
    if nom not in ENUMS["nominal"]:
        from cosim.errors import UnknownNameError
        from guidance.plugin import lookup

        try:
            lookup(nom)
        except UnknownNameError as e:
            raise ScenarioError(f"{where}: column nominal: {e}") from None
        if key in PLUGGABLE:
            return
        ok = ", ".join(f"{v}+{b}" for v, b in PLUGGABLE)
        raise ScenarioError(f"{where}: column nominal: the plug-in nominal {nom!r} needs a "
                            f"unicycle VS (vessel+barrier one of {ok}), not {key[0]}+{key[1]}")
    raise ScenarioError(f"{where}: column nominal: {nom!r} does not go with "
                        f"{key[0]}+{key[1]} (allowed: {', '.join(COMBINATIONS[key])}"
                        f"{', or a plug-in' if key in PLUGGABLE else ''})")


def _geometry(where: str, cells: dict[str, str], num: dict[str, float]
              ) -> tuple[tuple[float, float], tuple[float, float],
                         tuple[float, float, float] | None]:
    if num["dt"] <= 0:
        raise ScenarioError(f"{where}: column dt: {cells['dt']} must be positive")
    start, end = (num["start_x"], num["start_y"]), (num["end_x"], num["end_y"])
    if start == end:
        raise ScenarioError(f"{where}: columns start_x, start_y, end_x, end_y: the path "
                            "start and end coincide")
    if "obstacle_r" not in num:
        return start, end, None
    if num["obstacle_r"] <= 0:
        raise ScenarioError(f"{where}: column obstacle_r: {cells['obstacle_r']} must be "
                            "positive")
    ox, oy, r = num["obstacle_x"], num["obstacle_y"], num["obstacle_r"]
    dist = math.hypot(start[0] - ox, start[1] - oy)
    if dist <= r:
        raise ScenarioError(f"{where}: columns start_x, start_y: the start ({start[0]:g}, "
                            f"{start[1]:g}) is inside the obstacle (distance {dist:g} m <= "
                            f"r = {r:g} m)")
    return start, end, (ox, oy, r)


def optional_columns(where: str, cells: dict[str, str]
              ) -> tuple[dict[str, float | str], dict[str, float]]:
    """The given optional columns, each checked against its typed field (scenarios.config)."""
    opts: dict[str, float | str] = {}
    fmu_start: dict[str, float] = {}
    for col, text in cells.items():
        if col in REQUIRED or col in OBSTACLE or not text:
            continue
        if col.startswith("fmu:"):
            fmu_start[col[4:]] = _num(where, col, text)
            continue
        spec = COLUMNS[col].spec
        if spec.kind == "path" or (spec.kind == "margin" and text == "auto"):
            opts[col] = text
            continue
        if spec.kind == "enum":
            if text not in spec.choices:  # type: ignore[operator]
                raise ScenarioError(f"{where}: column {col}: unknown value {text!r} "
                                    f"(allowed: {', '.join(spec.choices)})")  # type: ignore[arg-type]
            opts[col] = text
            continue
        x = _num(where, col, text)
        reason = why(spec, int(x) if spec.kind == "int" and x == int(x) else x)
        if reason is not None:
            raise ScenarioError(f"{where}: column {col}: {text} {reason}")
        opts[col] = x
    return opts, fmu_start


def check_consistent(where: str, cells: dict[str, str], dt: float,
                     opts: dict[str, float | str]) -> None:
    """The rules between a row's columns (sub-steps per step, a port map needs a ship, the own
    plant's columns only for the own plant, …); a :class:`ScenarioError` at ``where``."""
    if "h_int" in opts and dt / float(opts["h_int"]) > MAX_SUBSTEPS:
        raise ScenarioError(f"{where}: column h_int: {cells['h_int']} gives "
                            f"{dt / float(opts['h_int']):.3g} plant sub-steps per "
                            f"communication step dt = {dt:g} s (at most {MAX_SUBSTEPS})")
    if "ports" in opts and "ship_fmu" not in opts:
        raise ScenarioError(f"{where}: column ports: given without ship_fmu")
    if "ship_fmu" in opts:
        for col in OWN_PLANT:
            if col in opts and col not in ("current_speed", "current_direction"):
                raise ScenarioError(
                    f"{where}: column {col}: applies to the project's own plant FMU only; with "
                    "ship_fmu set the ship's own variables with fmu:NAME columns or in the "
                    "port map's [start]")


def select(scenarios: Sequence[Scenario], cases: Iterable[str] | None,
           source: str) -> list[Scenario]:
    """The scenarios whose ids are in ``cases`` (all when ``None``), in file order."""
    if not cases:
        return list(scenarios)
    want = list(cases)
    have = {s.id for s in scenarios}
    for c in want:
        if c not in have:
            raise ScenarioError(f"{source}: --case {c!r}: no such id (ids: "
                                f"{', '.join(s.id for s in scenarios)})")
    return [s for s in scenarios if s.id in want]
