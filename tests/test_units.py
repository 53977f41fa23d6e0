"""Units of a ship FMU's variables (issue 13, ``docs/ports.md`` "Units"): read from the FMU's
unit definitions or an OSP sidecar, converted where known (kN, deg), refused with both units
named where they do not fit the logical port."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.fmu import read_description
from cosim.units import BASE, declared_units, parse
from fmus.build import cached_fmu
from guidance.params import U_D
from scenarios.cli import main

ROOT = Path(__file__).resolve().parent.parent
HEADER = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
          "obstacle_r,dt,t_end\n")
ROW = "a,unicycle,synergistic,los,0,0,2500,0,1000,0,100,0.1,300\n"


@pytest.mark.parametrize(("name", "factor", "dims"), [
    ("N", 1.0, {"kg": 1, "m": 1, "s": -2}),
    ("kN", 1e3, {"kg": 1, "m": 1, "s": -2}),
    ("kN.m", 1e3, {"kg": 1, "m": 2, "s": -2}),
    ("N*m", 1.0, {"kg": 1, "m": 2, "s": -2}),
    ("deg", math.pi / 180, {"rad": 1}),
    ("deg/s", math.pi / 180, {"rad": 1, "s": -1}),
    ("knot", 1852 / 3600, {"m": 1, "s": -1}),
    ("m/s2", 1.0, {"m": 1, "s": -2}),
    ("kg.m2/s", 1.0, {"kg": 1, "m": 2, "s": -1}),
])
def test_unit_names_parse_to_their_si_factor_and_dimension(name: str, factor: float,
                                                           dims: dict[str, int]) -> None:
    u = parse(name)
    assert u is not None
    assert u.factor == pytest.approx(factor, rel=1e-15)
    assert u.dims == tuple(dims.get(b, 0) for b in BASE)


def test_a_unit_of_unknown_symbols_is_none() -> None:
    assert parse("furlong/fortnight") is None and parse("") is None


def test_our_fmu_declares_si_base_units_for_every_port() -> None:
    """The project's plant writes ``BaseUnit`` exponents: a tool reading only the FMU (not
    our names) knows ``N.m`` and ``rad/s``; they agree with the names' own parse."""
    units = declared_units(read_description(cached_fmu()))
    for var, name in (("tau_X", "N"), ("tau_N", "N.m"), ("psi", "rad"), ("r", "rad/s"),
                      ("u", "m/s")):
        u = units[var]
        assert not isinstance(u, str) and u.name == name
        ref = parse(name)
        assert ref is not None and u.dims == ref.dims and u.factor == 1.0


_SIDECAR = """<?xml version="1.0" encoding="utf-8"?>
<OspModelDescription xmlns="https://open-simulation-platform.com/OspModelDescription/1.0.0"
                     version="1.0">
  <UnitDefinitions>
    <Unit name="kN"><BaseUnit kg="1" m="1" s="-2" factor="1000.0"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kN.m"><BaseUnit kg="1" m="2" s="-2" factor="1000.0"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
    <Unit name="deg/s"><BaseUnit rad="1" s="-1" factor="0.017453292519943295"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
  </UnitDefinitions>
  <VariableGroups>
    <Generic name="thrust">
      <Variable ref="Thrust_d[1]" unit="{force}"/>
      <Variable ref="Thrust_d[2]" unit="{force}"/>
      <Variable ref="Thrust_d[3]" unit="{force}.m"/>
    </Generic>
    <Generic name="pose">
      <Variable ref="q[3]" unit="{angle}"/>
      <Variable ref="nu[3]" unit="deg/s"/>
      <Variable ref="psi_start_deg" unit="deg"/>
    </Generic>
  </VariableGroups>
</OspModelDescription>
"""


def _ship(tmp_path: Path, other_fmu: Path, force: str = "kN", angle: str = "deg") -> Path:
    d = tmp_path / "ship"
    d.mkdir()
    fmu = d / other_fmu.name
    shutil.copy(other_fmu, fmu)
    (d / f"{fmu.stem}_OspModelDescription.xml").write_text(
        _SIDECAR.replace("{force}", force).replace("{angle}", angle), encoding="utf-8")
    return fmu


def _map(tmp_path: Path, scales: bool, extra: str = "") -> Path:
    """The othership port map, with its kN/deg scales or with names only."""
    text = (ROOT / "tests" / "data" / "othership.toml").read_text(encoding="utf-8")
    text = text.replace("u_start = 2.0", f"u_start = {U_D!r}")
    if not scales:
        for k in ("1", "2", "3"):
            text = text.replace(f'{{ name = "Thrust_d[{k}]", scale = 1000.0 }}',
                                f'"Thrust_d[{k}]"')
        for n in ("q[3]", "nu[3]", "psi_start_deg"):
            text = text.replace(f'{{ name = "{n}", scale = 0.017453292519943295 }}', f'"{n}"')
    p = tmp_path / ("scaled.toml" if scales else "named.toml")
    p.write_text(text + extra, encoding="utf-8")
    return p


def test_declared_kn_and_degrees_convert_themselves(tmp_path: Path, other_fmu: Path) -> None:
    """With the OSP sidecar's units, a port map of bare names runs the same case as the map
    that spells the scales out: the units converted kN and deg."""
    ship = _ship(tmp_path, other_fmu)
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    runs = {}
    for scales in (True, False):
        out = tmp_path / f"out{scales}"
        assert main(["run", str(tmp_path / "s.csv"), "--ship", str(ship), "--ports",
                     str(_map(tmp_path, scales)), "--out", str(out), "--no-progress",
                     "--outputs", "parquet"]) == 0
        runs[scales] = pd.read_parquet(out / "a" / "timeseries.parquet")
    a, b = runs[True], runs[False]
    for c in ("os_x", "os_y", "os_psi", "os_r", "tau_X"):
        np.testing.assert_allclose(b[c].to_numpy(), a[c].to_numpy(), rtol=1e-12, atol=1e-9)
    assert a["os_psi"].abs().max() > 0.01  # the heading did move: degrees were converted


@pytest.mark.parametrize(("force", "angle", "scales", "extra", "message"), [
    # the map's kN scale against a force the FMU says is in N
    ("N", "deg", True, "", "[forces] X = 'Thrust_d[1]': scale = 1000 contradicts FMU variable "
     "'Thrust_d[1]', which is in 'N' (to 'N': scale 1); leave scale out, the unit converts "
     "itself"),
    # the map states kN, the FMU says N
    ("N", "deg", False, "", "[forces] X = 'Thrust_d[1]': the port map says 'kN' but FMU "
     "variable 'Thrust_d[1]' is in 'N'"),
    # a heading in metres
    ("kN", "m", False, "", "[pose] psi = 'q[3]': FMU variable 'q[3]' is in 'm', which is not "
     "a unit of psi ('rad')"),
])
def test_a_unit_that_does_not_fit_is_one_line_naming_both(
        tmp_path: Path, other_fmu: Path, capsys: pytest.CaptureFixture, force: str,
        angle: str, scales: bool, extra: str, message: str) -> None:
    ship = _ship(tmp_path, other_fmu, force, angle)
    pm = _map(tmp_path, scales, extra)
    if "says 'kN'" in message:
        text = pm.read_text(encoding="utf-8").replace(
            'X = "Thrust_d[1]"', 'X = { name = "Thrust_d[1]", unit = "kN" }')
        pm.write_text(text, encoding="utf-8")
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    assert main(["run", str(tmp_path / "s.csv"), "--ship", str(ship), "--ports", str(pm),
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"shipcosim: error: {tmp_path / 's.csv'}: row 2 (id a): {pm}: {message}"
    assert not (tmp_path / "o").exists()


def test_the_current_reaches_the_ship_in_its_own_convention() -> None:
    """``[environment]``: a current of 2 m/s flowing towards the east (the scenario's
    convention), given as speed and the direction it comes *from* in degrees, or as north
    and east components."""
    from guidance.ports import Port, PortMap, with_units

    pm = PortMap.from_dict({
        "forces": {"X": "a", "Y": "b", "N": "c"}, "pose": {"x": "x", "y": "y", "psi": "p"},
        "environment": {"current_speed": "Vc",
                        "current_direction": {"name": "Vc_dir", "unit": "deg"},
                        "current_north": "vN", "current_east": "vE", "convention": "from"}})
    assert pm.environment is not None and isinstance(pm.environment["current_speed"], Port)
    md = type("MD", (), {"modelVariables": [], "unitDefinitions": []})()
    start = with_units(pm, md, "ship.fmu").current_start(2.0, math.pi / 2)
    assert start["Vc"] == 2.0
    assert start["Vc_dir"] == pytest.approx(-90.0)  # it comes from the west
    assert start["vN"] == pytest.approx(0.0, abs=1e-15) and start["vE"] == pytest.approx(2.0)
