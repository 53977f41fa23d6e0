"""``shipcosim generate trafficgen``: traffic situations made by DNV's Ship Traffic Generator
(``trafficgen``, the optional extra ``pip install -e '.[traffic]'``) run as a library, then
imported as :mod:`scenarios.traffic` imports any situation file (``docs/dnv.md``).

``--situations`` takes trafficgen's own situation inputs (a file or a folder of them) or a
table in the project's format (``scenarios/dnv_inputs.csv``: one row per encounter with the
columns ``situation, encounter, beta, relative_speed, vector_time``; the encounter types and
parameters of trafficgen's 55 baseline inputs are kept there as facts).  Without
``--own-ship`` and ``--targets`` the ships are those of trafficgen's baseline (their
dimensions, types and largest speeds below); its randomness (where an input leaves a value
open, which target ship to take) is seeded with ``--seed``, so the same inputs and seed give
the same situations.
"""

from __future__ import annotations

import json
import logging
import random
import tempfile
from pathlib import Path

from cosim.errors import UserError
from scenarios.csvfile import number, read_rows, records
from scenarios.traffic import TrafficError, import_situations, write

#: the own ship of trafficgen's baseline situations, where they start, and its speed
OWN_SHIP = {"dimensions": {"length": 122, "width": 20, "height": 8}, "sogMax": 17,
            "name": "BASTO VI", "shipType": "Passenger"}
OWN_INITIAL = {"position": {"lat": 58.763449, "lon": 10.490654}, "sog": 10.0, "cog": 0.0,
               "heading": 0.0, "navStatus": "Under way using engine"}
#: the target ships trafficgen draws from
TARGET_SHIPS = (
    {"dimensions": {"length": 122, "width": 20, "height": 8}, "sogMax": 17,
     "shipType": "Passenger"},
    {"dimensions": {"length": 50, "width": 10, "height": 8}, "sogMax": 15, "shipType": "Cargo"},
    {"dimensions": {"length": 178, "width": 30, "height": 30}, "sogMax": 21,
     "shipType": "Passenger"},
)
#: trafficgen's encounter types and the abbreviations of its titles
TYPES = {"head-on": "HO", "crossing-give-way": "CR-GW", "crossing-stand-on": "CR-SO",
         "overtaking-give-way": "OT-GW", "overtaking-stand-on": "OT-SO"}
TABLE_COLUMNS = ("situation", "encounter", "beta", "relative_speed", "vector_time")


def read_table(path: str | Path) -> list[dict[str, object]]:
    """trafficgen's situation inputs from a table (module docstring), one per situation in
    the order of their numbers; the title names the encounters in order, as trafficgen's
    baseline titles do."""
    p = Path(path)
    rows = read_rows(p, "situation table", UserError)
    header = [h.strip() for h in rows[0]]
    if tuple(header) != TABLE_COLUMNS:
        raise UserError(f"{p}: header: the columns must be {', '.join(TABLE_COLUMNS)}")
    per: dict[int, list[dict[str, object]]] = {}
    for line, cells in records(p, rows, header, UserError):
        where = f"{p}: row {line}"
        n = number(where, "situation", cells["situation"], UserError)
        if not (n == int(n) and 1 <= n <= 999):
            raise UserError(f"{where}: column situation: {cells['situation']} is not a "
                            "number from 1 to 999")
        kind = cells["encounter"]
        if kind not in TYPES:
            raise UserError(f"{where}: column encounter: {kind!r} is none of "
                            f"{', '.join(TYPES)}")
        enc: dict[str, object] = {"desiredEncounterType": kind}
        for col, key in (("beta", "beta"), ("relative_speed", "relativeSpeed"),
                         ("vector_time", "vectorTime")):
            if cells[col]:
                enc[key] = number(where, col, cells[col], UserError)
        per.setdefault(int(n), []).append(enc)
    return [{"title": ", ".join(TYPES[str(e["desiredEncounterType"])] for e in encs),
             "description": f"situation {n} of {p.name}: {len(encs)} target ship(s)",
             "ownShip": {"initial": OWN_INITIAL}, "encounters": encs, "number": n}
            for n, encs in sorted(per.items())]


def generate(situations: str | Path, out: str | Path, own_ship: str | Path | None = None,
             targets: str | Path | None = None, seed: int = 0, design: str = "colreg",
             margin: float = 100.0, force: bool = False) -> tuple[Path, Path]:
    """Run trafficgen on ``situations`` and import what it writes into ``out`` (a scenario
    file and its targets file); the case ids are the situation numbers
    (``traffic_situation_NN``)."""
    try:
        from trafficgen.ship_traffic_generator import generate_traffic_situations
        from trafficgen.write_traffic_situation_to_file import (
            write_traffic_situations_to_json_file,
        )
    except ImportError:
        raise UserError("generate trafficgen needs DNV's trafficgen: pip install -e "
                        "'.[traffic]'") from None
    import trafficgen

    src = Path(situations)
    with tempfile.TemporaryDirectory(prefix="shipcosim-trafficgen-") as tmp:
        work = Path(tmp)
        inputs = _inputs(src, work / "situations")
        own = Path(own_ship) if own_ship else _write_json(work / "own_ship.json", OWN_SHIP)
        tdir = Path(targets) if targets else _targets(work / "targets")
        settings = Path(trafficgen.__file__).parent / "settings" / "encounter_settings.json"
        random.seed(seed)
        logging.getLogger("trafficgen").setLevel(logging.WARNING)  # not its progress notes
        try:
            made = generate_traffic_situations(inputs, own, tdir, settings)
        except Exception as e:  # trafficgen's own errors: one line naming what it said
            said = "; ".join(x.strip() for x in str(e).splitlines()[:3] if x.strip())
            raise UserError(f"generate trafficgen --situations {src}: trafficgen failed: "
                            f"{type(e).__name__}: {said}") from None
        gen = work / "generated"
        gen.mkdir()
        write_traffic_situations_to_json_file(made, gen)
        cases = import_situations([gen], design, margin)
        return write(cases, out, force=force, inputs=[src])


def _inputs(src: Path, folder: Path) -> Path:
    """trafficgen's input folder: the given folder or file as it is, or the table's
    situations written as trafficgen's input files."""
    if src.is_dir():
        return src
    if src.suffix.lower() == ".json":
        folder.mkdir()
        (folder / src.name).write_bytes(src.read_bytes())
        return folder
    if not src.is_file():
        raise TrafficError(f"--situations {src}: no such file or folder")
    folder.mkdir()
    for s in read_table(src):
        n = s.pop("number")
        _write_json(folder / f"situation_{int(n):02d}.json", s)  # type: ignore[call-overload]
    return folder


def _targets(folder: Path) -> Path:
    folder.mkdir()
    for k, t in enumerate(TARGET_SHIPS, start=1):
        _write_json(folder / f"target_ship_{k}.json", t)
    return folder


def _write_json(p: Path, data: object) -> Path:
    p.write_text(json.dumps(data, indent=4), encoding="utf-8")
    return p
