"""The Imazu problem (docs/equations.md §9e): 22 encounters of one to three target ships on a
collision course with the own ship, as a scenario file and its targets file.

``generate(u, r)`` builds the cases from :data:`TABLE` (or any table of the same shape) for an
own-ship speed ``u`` and safety radius ``r``; ``write(out, ...)`` writes
``imazu.csv`` and ``imazu.targets.csv`` (``shipcosim generate imazu``).  The committed
``scenarios/imazu.csv`` and ``scenarios/imazu.targets.csv`` are its output at the thesis ship's
``u_d`` and ``r = 200 m``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from cosim.errors import UserError
from cosim.files import atomic_write
from guidance.params import U_D
from guidance.targets import Target
from scenarios.scenario import check_id

#: the encounter time: every target reaches the collision point with the own ship after it [s]
TCPA = 1500.0
#: the speed of a target we overtake, as a fraction of the own ship's
OVERTAKEN_SPEED = 0.4
DEFAULT_R = 200.0

#: Imazu (1987) as tabulated by Sawada et al. (2021): per case, the targets' courses in
#: degrees; ``True`` marks a target the own ship overtakes (it runs at 0.4 x the own speed)
TABLE: dict[str, tuple[tuple[float, bool], ...]] = {
    "1": ((180, False),),
    "2": ((270, False),),
    "3": ((0, True),),
    "4": ((45, False),),
    "5": ((180, False), (270, False)),
    "6": ((350, False), (315, False)),
    "7": ((0, True), (315, False)),
    "8": ((180, False), (270, False)),
    "9": ((330, False), (270, False)),
    "10": ((270, False), (15, False)),
    "11": ((90, False), (330, False)),
    "12": ((180, False), (315, False), (350, False)),
    "13": ((180, False), (10, False), (45, False)),
    "14": ((350, False), (315, False), (270, False)),
    "15": ((0, True), (315, False), (270, False)),
    "16": ((45, False), (90, False), (270, False)),
    "17": ((0, True), (10, False), (315, False)),
    "18": ((225, False), (345, False), (330, False)),
    "19": ((15, False), (345, False), (225, False)),
    "20": ((0, True), (345, False), (270, False)),
    "21": ((345, False), (15, False), (270, False)),
    "22": ((0, True), (315, False), (270, False)),
}

#: the scenario columns of every generated case (the own ship's VS and its filter), per
#: design: the thesis' (the constant-speed unicycle with the modified obstacle and the LOS
#: nominal) and the COLREG one (docs/equations.md §10: the variable-speed unicycle with the
#: COLREG nominal); with the case-id prefix and the file stem of each
DESIGNS = {
    "thesis": (("unicycle", "modified_obstacle", "los"), "imazu_", "imazu"),
    "colreg": (("variable_speed_unicycle", "modified_obstacle", "colreg"), "imazu_colreg_",
               "imazu_colreg"),
    # SB-MPC (docs/equations.md §13) under the barrier, and alone
    "sbmpc": (("variable_speed_unicycle", "modified_obstacle", "sbmpc"), "imazu_sbmpc_",
              "imazu_sbmpc"),
    "sbmpc-unfiltered": (("variable_speed_unicycle", "none", "sbmpc"), "imazu_sbmpc_none_",
                         "imazu_sbmpc_none"),
}
VESSEL = DESIGNS["thesis"][0]
DT = 0.1


@dataclass(frozen=True)
class Case:
    """One generated encounter: the own path and the targets."""

    id: str
    start: tuple[float, float]
    end: tuple[float, float]
    targets: tuple[Target, ...]
    vessel: tuple[str, str, str] = VESSEL


def generate(u: float = U_D, r: float = DEFAULT_R,
             table: Mapping[str, Sequence[tuple[float, bool]]] = TABLE,
             design: str = "thesis") -> list[Case]:
    """The cases of ``table`` for own-ship speed ``u`` [m/s] and radius ``r`` [m]
    (docs/equations.md §9e): own path from (0, 0) north to ``(2 D, 0)``, ``D = TCPA u``; each
    target starts where, keeping its course and speed, it reaches ``(D, 0)`` at ``TCPA``."""
    if not (u > 0 and math.isfinite(u)):
        raise UserError(f"--speed {u!r}: must be a positive number (m/s)")
    if not (r > 0 and math.isfinite(r)):
        raise UserError(f"--r {r!r}: must be a positive number (m)")
    if design not in DESIGNS:
        raise UserError(f"--design {design!r}: choose one of {', '.join(DESIGNS)}")
    vessel, prefix, _ = DESIGNS[design]
    D = TCPA * u
    if not math.isfinite(2.0 * D + 2.0 * r):
        raise UserError(f"--speed {u:g}, --r {r:g}: the encounter's extent (2 x {TCPA:g} s x "
                        "the speed) is not a finite distance")
    out = []
    for cid, row in table.items():
        targets = []
        for j, (course_deg, overtaken) in enumerate(row, start=1):
            chi = math.radians(course_deg)
            sp = OVERTAKEN_SPEED * u if overtaken else u
            x = D - TCPA * sp * math.cos(chi)
            y = -TCPA * sp * math.sin(chi)
            targets.append(Target(f"T{j}", _clean(x), _clean(y), chi, sp, r))
        out.append(Case(f"{prefix}{cid}", (0.0, 0.0), (2.0 * D, 0.0), tuple(targets),
                        vessel))
    return out


def _clean(x: float) -> float:
    """Round-off of ``cos``/``sin`` at multiples of 90° to zero (a target due east at
    ``y = -1e-13`` reads badly and changes nothing)."""
    return 0.0 if abs(x) < 1e-9 else x


def scenario_text(cases: Sequence[Case]) -> str:
    """The scenario file of ``cases`` (no static obstacle)."""
    lines = ["id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
             "obstacle_r,dt"]
    for c in cases:
        nums = ",".join(repr(float(v)) for v in (*c.start, *c.end))
        lines.append(f"{c.id},{','.join(c.vessel)},{nums},,,,{DT!r}")
    return "\n".join(lines) + "\n"


def targets_text(cases: Sequence[Case]) -> str:
    """The targets file of ``cases``."""
    lines = ["id,target,x,y,course,speed,r,model,t_start"]
    for c in cases:
        for t in c.targets:
            nums = ",".join(repr(float(v)) for v in (t.x, t.y, t.course, t.speed, t.r))
            lines.append(f"{c.id},{t.name},{nums},{t.model},{float(t.t_start)!r}")
    return "\n".join(lines) + "\n"


def read_table(path: str | Path) -> dict[str, tuple[tuple[float, bool], ...]]:
    """A table like :data:`TABLE` from a CSV file with the columns ``case,courses``: the
    courses in degrees separated by spaces or ``;``, ``*`` after a target we overtake, e.g.
    ``7,000* 315``.  Errors name the file, row and column."""
    from scenarios.csvfile import read_rows

    p = Path(path)
    rows = read_rows(p, "table", UserError)
    if [h.strip() for h in rows[0]] != ["case", "courses"]:
        raise UserError(f"{p}: header: expected the columns case,courses")
    out: dict[str, tuple[tuple[float, bool], ...]] = {}
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        if len(row) != 2 or not row[0].strip():
            raise UserError(f"{p}: row {line}: expected a case id and its courses")
        cid, cells = row[0].strip(), row[1].replace(";", " ").split()
        for _, prefix, _ in DESIGNS.values():
            why = check_id(f"{prefix}{cid}")
            if why is not None:
                raise UserError(f"{p}: row {line}: column case: {cid!r} gives the case id "
                                f"{prefix + cid!r}, which {why}")
        if cid in out:
            raise UserError(f"{p}: row {line}: column case: duplicate case {cid!r}")
        where = f"{p}: row {line} (case {cid}): column courses"
        if not cells:
            raise UserError(f"{where}: no target")
        out[cid] = tuple((_course(where, c), c.endswith("*")) for c in cells)
    if not out:
        raise UserError(f"{p}: no cases below the header")
    return out


def _course(where: str, c: str) -> float:
    try:
        deg = float(c.rstrip("*"))
    except ValueError:
        raise UserError(f"{where}: cannot parse {c!r} as a course in degrees") from None
    if not math.isfinite(deg):
        raise UserError(f"{where}: {c!r} is not a finite course")
    return deg


def write(out: str | Path, u: float = U_D, r: float = DEFAULT_R,
          table: Mapping[str, Sequence[tuple[float, bool]]] = TABLE,
          design: str = "thesis", force: bool = False,
          inputs: Sequence[str | Path] = ()) -> tuple[Path, Path]:
    """Write ``<out>/<stem>.csv`` and ``<out>/<stem>.targets.csv`` (each atomically): the
    stem is ``imazu`` for the thesis design, ``imazu_colreg`` for the COLREG one.  The suite
    is first read back by the scenario format's own rules (what ``run`` would refuse is
    refused here); an existing file is replaced only with ``force``, and an input (``inputs``,
    the ``--table`` file) never."""
    cases = generate(u, r, table, design)
    stem = DESIGNS[design][2]
    texts = {f"{stem}.csv": scenario_text(cases), f"{stem}.targets.csv": targets_text(cases)}
    _validate(texts, stem, u, r)
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise UserError(f"--out {d}: exists and is not a directory")
    ins = {Path(p).resolve() for p in inputs}
    for name in texts:
        f = d / name
        if f.resolve() in ins:
            raise UserError(f"--out {d}: writing {name} there would replace the input "
                            f"{f.resolve()}; choose another --out")
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise UserError(f"--out {d}: {f} exists and is not a regular file")
        if f.exists() and not force:
            raise UserError(f"--out {d}: {f} exists; pass --force to replace it, or choose "
                            "another --out")
    def writer(t: str) -> Callable[[Path], object]:
        return lambda p: p.write_text(t, encoding="utf-8")

    try:
        d.mkdir(parents=True, exist_ok=True)
        a, b = (atomic_write(d / name, writer(t)) for name, t in texts.items())
    except OSError as e:
        raise UserError(f"--out {d}: cannot write ({e.strerror})") from None
    return a, b


def _validate(texts: Mapping[str, str], stem: str, u: float, r: float) -> None:
    """Read the generated files back with :func:`scenarios.scenario.load` (in a scratch
    folder): a suite ``run`` would refuse is one line here, before anything is written."""
    import tempfile

    from scenarios.scenario import load

    with tempfile.TemporaryDirectory(prefix="shipcosim-generate-") as tmp:
        for name, t in texts.items():
            (Path(tmp) / name).write_text(t, encoding="utf-8")
        try:
            load(Path(tmp) / f"{stem}.csv")
        except UserError as e:
            msg = str(e).replace(f"{tmp}/", "")
            raise UserError(f"generate imazu --speed {u:g} --r {r:g}: the suite would not run "
                            f"({msg})") from None


if __name__ == "__main__":  # regenerate the committed files: python -m scenarios.imazu
    for name in DESIGNS:
        write(Path(__file__).parent, design=name, force=True)
