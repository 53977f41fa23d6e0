"""DNV traffic situations (docs/dnv.md): the frame against pyproj's WGS84 geodesic, both schema
generations, the case each situation becomes, bad files as one line each, and ``run`` of a
situation equal to ``run`` of its import.  The situation files are written here, in the
shapes trafficgen writes (no file of trafficgen's is committed)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod

from scenarios.cli import main
from scenarios.scenario import load as load_scenarios
from scenarios.traffic import (
    KNOT,
    geographic,
    import_situations,
    local,
    read_situation,
)

GEOD = Geod(ellps="WGS84")
ORIGIN = (58.763449, 10.490654)  # (lat, lon), the Oslofjord


def _fwd(origin: tuple[float, float], az: float, d: float) -> tuple[float, float]:
    lon, lat, _ = GEOD.fwd(origin[1], origin[0], az, d)
    return float(lat), float(lon)


def _ship(route: list[tuple[float, float]], sog: float, length: float, name: str,
          heading: float = 0.0) -> dict:
    """A ship as trafficgen 0.9 writes it (schemaVersion 0.2.0)."""
    return {"initial": {"heading": heading, "navStatus": "Under way using engine"},
            "waypoints": [{"position": {"lon": lon, "lat": lat}, "leg": {"sog": sog}}
                          for lat, lon in route],
            "static": {"id": 1, "name": name, "shipType": "Cargo",
                       "dimensions": {"length": length, "width": length / 6}}}


def _situation(tmp: Path, stem: str = "traffic_situation_01", title: str = "HO, CR-GW"
               ) -> Path:
    own_end = _fwd(ORIGIN, 0.0, 9000.0)
    ho = [_fwd(ORIGIN, 2.0, 10000.0), _fwd(ORIGIN, 2.0, 1000.0)]
    gw = [_fwd(ORIGIN, 45.0, 6000.0), _fwd(_fwd(ORIGIN, 45.0, 6000.0), 270.0, 8000.0)]
    doc = {"trafficgenVersion": "0.9.1", "schemaVersion": "0.2.0", "title": title,
           "ownShip": _ship([ORIGIN, own_end], 10.0, 122.0, "own"),
           "targetShips": [_ship(ho, 12.0, 50.0, "target_ship_1", 182.0),
                           _ship(gw, 8.0, 178.0, "target_ship_2", 270.0)]}
    p = tmp / f"{stem}.json"
    p.write_text(json.dumps(doc, indent=2))
    return p


# ------------------------------------------------------------------------------ the frame
@pytest.mark.parametrize("az, d", [(0.0, 1000.0), (90.0, 5000.0), (200.0, 20000.0),
                                   (-45.0, 12345.6), (179.9, 30000.0)])
def test_the_local_frame_keeps_the_geodesic_distance_and_bearing(az: float, d: float) -> None:
    lat, lon = _fwd(ORIGIN, az, d)
    (x, y), = local(ORIGIN, [(lat, lon)])
    assert math.hypot(x, y) == pytest.approx(d, abs=0.5)
    assert math.degrees(math.atan2(y, x)) % 360 == pytest.approx(az % 360, abs=1e-6)
    # north is +x, east is +y
    if az == 0.0:
        assert y == pytest.approx(0.0, abs=1e-6) and x > 0
    if az == 90.0:
        assert x == pytest.approx(0.0, abs=0.5) and y > 0


@settings(max_examples=60, deadline=None)
@given(lat=st.floats(-80, 80), lon=st.floats(-179, 179), az=st.floats(0, 360),
       d=st.floats(1.0, 50_000.0))
def test_the_frame_and_its_inverse_agree_with_pyproj_anywhere(lat: float, lon: float,
                                                              az: float, d: float) -> None:
    origin = (lat, lon)
    p = _fwd(origin, az, d)
    (x, y), = local(origin, [p])
    _, _, dist = GEOD.inv(origin[1], origin[0], p[1], p[0])
    assert math.hypot(x, y) == pytest.approx(dist, abs=0.5)
    (lat2, lon2), = geographic(origin, [(x, y)])
    _, _, back = GEOD.inv(p[1], p[0], lon2, lat2)
    assert back < 0.01  # metres


# ------------------------------------------------------------------------------ one case
def test_a_situation_becomes_a_case_with_si_units_and_the_rules_radii(tmp_path: Path) -> None:
    (case,) = import_situations([_situation(tmp_path)], "colreg", margin=100.0)
    assert case.id == "traffic_situation_01"
    assert case.start == (0.0, 0.0)
    assert case.end[0] == pytest.approx(9000.0, abs=0.5) and abs(case.end[1]) < 1e-6
    assert case.u_d == pytest.approx(10.0 * 1852.0 / 3600.0, rel=1e-15) == 10 * KNOT
    ho, gw = case.targets
    assert (ho.name, gw.name) == ("T1", "T2")
    assert ho.speed == pytest.approx(12 * KNOT) and gw.speed == pytest.approx(8 * KNOT)
    assert ho.r == (122.0 + 50.0) / 2 + 100.0 and gw.r == (122.0 + 178.0) / 2 + 100.0
    # the head-on target comes down from 2 deg off the bow; the crossing one heads west
    assert math.hypot(ho.x, ho.y) == pytest.approx(10000.0, abs=0.5)
    assert math.degrees(ho.course) == pytest.approx(182.0, abs=0.1)
    assert math.degrees(gw.course) == pytest.approx(270.0, abs=0.2)
    assert case.expected == ("head_on", "crossing_give_way")
    assert case.origin == ORIGIN and case.own_dimensions == (122.0, 122.0 / 6)
    assert case.vessel == ("variable_speed_unicycle", "modified_obstacle", "colreg")


def test_an_older_file_with_initial_position_sog_and_cog_reads_alike(tmp_path: Path) -> None:
    """version 0.8.x: the ships' initial.position, initial.sog, initial.cog, no waypoints,
    static.length; the route is 10 km along the course."""
    def old(pos: tuple[float, float], sog: float, cog: float, length: float) -> dict:
        return {"initial": {"position": {"latitude": pos[0], "longitude": pos[1]},
                            "sog": sog, "cog": cog, "heading": cog},
                "static": {"id": "x", "length": length, "width": 10.0}}

    doc = {"version": "0.8.3", "title": "HO",
           "ownShip": old(ORIGIN, 10.0, 0.0, 100.0),
           "targetShips": [old(_fwd(ORIGIN, 0.0, 8000.0), 10.0, 180.0, 60.0)]}
    p = tmp_path / "old_one.json"
    p.write_text(json.dumps(doc))
    sit = read_situation(p)
    (case,) = import_situations([p])
    assert case.end[0] == pytest.approx(10000.0, abs=0.5)
    assert case.targets[0].x == pytest.approx(8000.0, abs=0.5)
    assert math.degrees(case.targets[0].course) == pytest.approx(180.0, abs=1e-6)
    assert case.targets[0].r == 80.0 + 100.0 and sit.expected() == ["head_on"]


# ------------------------------------------------------------------------------ bad files
def _edit(tmp: Path, change) -> Path:  # type: ignore[no-untyped-def]
    p = _situation(tmp)
    doc = json.loads(p.read_text())
    change(doc)
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return p


def _wp(doc: dict, k: int = 0) -> dict:
    return doc["targetShips"][0]["waypoints"][k]


BAD = [
    (lambda d: d.pop("ownShip"), "$.ownShip: missing, or not an object"),
    (lambda d: _wp(d)["leg"].update(sog="fast"),
     '$.targetShips[0].waypoints[0].leg.sog: must be a number, not a string "fast"'),
    (lambda d: _wp(d)["position"].update(lat=91.0),
     "$.targetShips[0].waypoints[0].position.lat: 91 is outside its range ([-90, 90])"),
    (lambda d: _wp(d)["leg"].pop("sog"),
     "$.targetShips[0].waypoints[0].leg.sog: missing"),
    (lambda d: d["ownShip"]["static"]["dimensions"].pop("length"),
     "$.ownShip.static.dimensions.length: missing"),
    (lambda d: d["targetShips"][0]["waypoints"].extend([_wp(d, 1)] * 9998),
     "$.targetShips[0].waypoints: 10000 waypoints: a route of more than two (legs) is not "
     "supported yet; give the first and the last"),
    (lambda d: d.update(targetShips=[]), "$.targetShips: must be a non-empty array of ships"),
]


@pytest.mark.parametrize("change, message", BAD)
def test_a_bad_situation_is_one_line_naming_the_file_and_the_json_path(
        tmp_path: Path, capsys: pytest.CaptureFixture, change, message: str) -> None:  # type: ignore[no-untyped-def]
    p = _edit(tmp_path, change)
    out = tmp_path / "o" / "s.csv"
    assert main(["import", "trafficgen", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"shipcosim: error: {p}: {message}"]
    assert not out.parent.exists()


def test_nan_a_bad_stem_and_a_huge_file_are_one_line_each(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    p = _situation(tmp_path)
    p.write_text(p.read_text().replace('"sog": 12.0', '"sog": NaN', 1))
    assert main(["import", "trafficgen", str(p), "--out", str(tmp_path / "a.csv")]) == 2
    assert capsys.readouterr().err.strip().startswith(f"shipcosim: error: {p}: not JSON (NaN "
                                                      "is not a JSON number")
    bad = _situation(tmp_path, stem="bad stem")
    assert main(["import", "trafficgen", str(bad), "--out", str(tmp_path / "a.csv")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"shipcosim: error: {bad}: the file's stem 'bad stem' is the case id and must match "
        "[A-Za-z0-9][A-Za-z0-9._-]* (letters, digits, '.', '_', '-'; not starting with '.', "
        "'_' or '-')")
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(17 * 1024**2)
    assert main(["import", "trafficgen", str(big), "--out", str(tmp_path / "a.csv")]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"shipcosim: error: {big}: ") and "16 MiB" in line
    assert not (tmp_path / "a.csv").exists()


def test_an_import_never_replaces_a_file_without_force(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    p = _situation(tmp_path)
    out = tmp_path / "s.csv"
    out.write_text("mine\n")
    assert main(["import", "trafficgen", str(p), "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"shipcosim: error: --out {out}: {out} exists; pass --force to replace it, or choose "
        "another --out")
    assert out.read_text() == "mine\n"
    assert main(["import", "trafficgen", str(p), "--out", str(out), "--force"]) == 0
    assert out.read_text().startswith("id,vessel,")


# ------------------------------------------------------------------------------ end to end
def test_encounters_csv_says_what_trafficgen_expected_beside_the_rules_class(
        tmp_path: Path) -> None:
    p = _situation(tmp_path)
    csv = tmp_path / "imp" / "s.csv"
    assert main(["import", "trafficgen", str(p), "--out", str(csv), "--design", "thesis"]) == 0
    text = csv.read_text().splitlines()
    # a shorter run (the verdicts' classes are those at t = 0)
    csv.write_text("\n".join([text[0] + ",t_end", text[1] + ",300"]) + "\n")
    assert main(["run", str(csv), "--out", str(tmp_path / "a"), "--no-progress",
                 "--outputs", "parquet"]) == 0
    enc = pd.read_csv(tmp_path / "a" / "encounters.csv")
    assert list(enc["expected_encounter"]) == ["head_on", "crossing_give_way"]
    assert list(enc["encounter"]) == ["head_on", "crossing_give_way"]
    s = pd.read_csv(tmp_path / "a" / "summary.csv")
    assert s.loc[0, "steps"] == 3000
    # the import is deterministic: the same file again
    again = tmp_path / "imp2" / "s.csv"
    assert main(["import", "trafficgen", str(p), "--out", str(again), "--design",
                 "thesis"]) == 0
    assert again.read_text().splitlines() == text


def test_run_takes_the_situation_file_itself(tmp_path: Path, capsys: pytest.CaptureFixture
                                             ) -> None:
    """``shipcosim run FILE.json`` runs it exactly as the import writes it (the colreg
    design, the default): the same time series as ``run`` of the imported CSV."""
    p = _situation(tmp_path, title="HO")
    doc = json.loads(p.read_text())
    doc["targetShips"] = doc["targetShips"][:1]
    p.write_text(json.dumps(doc))
    assert main(["run", str(p), "--out", str(tmp_path / "direct"), "--no-progress",
                 "--outputs", "parquet"]) == 0
    csv = tmp_path / "imp" / "s.csv"
    assert main(["import", "trafficgen", str(p), "--out", str(csv)]) == 0
    assert main(["run", str(csv), "--out", str(tmp_path / "via"), "--no-progress",
                 "--outputs", "parquet"]) == 0
    a = pd.read_parquet(tmp_path / "direct" / "traffic_situation_01" / "timeseries.parquet")
    b = pd.read_parquet(tmp_path / "via" / "traffic_situation_01" / "timeseries.parquet")
    pd.testing.assert_frame_equal(a, b)
    s = pd.read_csv(tmp_path / "direct" / "summary.csv")
    assert s.loc[0, "stop_reason"] == "end_of_path" and s.loc[0, "min_clearance_os"] > 0


def test_the_committed_dnv_suite_is_what_the_projects_command_makes(tmp_path: Path) -> None:
    """scenarios/dnv.csv + dnv.targets.csv: trafficgen run on the project's table of the 55
    baseline inputs with the recorded seed (0), then imported (docs/dnv.md)."""
    root = Path(__file__).resolve().parent.parent / "scenarios"
    out = tmp_path / "dnv.csv"
    assert main(["generate", "trafficgen", "--situations", str(root / "dnv_inputs.csv"),
                 "--seed", "0", "--out", str(out)]) == 0
    assert out.read_text() == (root / "dnv.csv").read_text()
    assert (tmp_path / "dnv.targets.csv").read_text() == (root / "dnv.targets.csv").read_text()
    s = pd.read_csv(out)
    assert len(s) == 55 and (s["vessel"] == "variable_speed_unicycle").all()


def test_the_import_needs_neither_trafficgen_nor_its_web_dependencies(tmp_path: Path) -> None:
    import subprocess
    import sys

    p = _situation(tmp_path)
    code = ("import sys; from scenarios.traffic import import_situations; "
            f"import_situations([{str(p)!r}]); "
            "print(sorted({'trafficgen', 'flask', 'pydantic', 'folium'} & "
            "{m.split('.')[0] for m in sys.modules}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_export_round_trips_through_trafficgens_own_reader(tmp_path: Path) -> None:
    """The committed suite exported as situation files: trafficgen's reader (its pydantic
    models of the 0.2.0 schema) accepts every one, and importing them gives the cases back."""
    from trafficgen.read_files import read_generated_situation_files

    root = Path(__file__).resolve().parent.parent / "scenarios"
    out = tmp_path / "exp"
    assert main(["export", "trafficgen", str(root / "dnv.csv"), "--out", str(out)]) == 0
    read = read_generated_situation_files(out)
    assert len(read) == 55 and read[0].title == "HO"
    back = {c.id: c for c in import_situations([out])}
    for sc in load_scenarios(root / "dnv.csv"):
        c = back[sc.id]
        assert c.start == (0.0, 0.0)
        assert c.end == pytest.approx(sc.end, abs=1e-6)
        assert c.u_d == pytest.approx(sc.config.vs.u_d, rel=1e-12)
        assert c.expected == tuple(t.expected for t in sc.targets)
        for a, b in zip(c.targets, sc.targets):
            assert (a.x, a.y, a.r) == pytest.approx((b.x, b.y, b.r), abs=1e-6)
            assert a.speed == pytest.approx(b.speed, rel=1e-12)
            assert math.remainder(a.course - b.course, 2 * math.pi) == pytest.approx(0.0,
                                                                                      abs=1e-9)


def test_output_into_a_closed_pipe_ends_quietly(capsys: pytest.CaptureFixture) -> None:
    """A reader that goes away (``| head -1``) ends the command with 141 (128 + SIGPIPE), no
    traceback; what it would still print goes nowhere."""
    from scenarios.cli import boundary

    def printing() -> int:
        raise BrokenPipeError(32, "Broken pipe")

    assert boundary(printing) == 141
    assert capsys.readouterr().err == ""
