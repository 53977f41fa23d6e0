"""A plant of several FMUs (issue 13, ``docs/ports.md`` "A plant of several FMUs"): a thrust
allocator in front of a thruster-driven ship, both built here with PythonFMU, wired by an OSP
``OspSystemStructure.xml``, an SSP ``.ssd`` or a port map's ``[plant]``, run from the CLI
against the same physics in the project's one FMU."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from scenarios.cli import main

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "two_fmu"
HEADER = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
          "obstacle_r,dt,t_end\n")
ROW = "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,0.1,300\n"

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0"
    name="thruster-ship">
  <ssd:System name="plant">
    <ssd:Elements>
{components}
    </ssd:Elements>
    <ssd:Connections>
{connections}
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""
COMPONENT = """      <ssd:Component name="{name}" source="{fmu}">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet
            version="1.0" name="geometry"><ssv:Parameters>
          <ssv:Parameter name="l_main"><ssv:Real value="3.0"/></ssv:Parameter>
          <ssv:Parameter name="l_bow"><ssv:Real value="45.0"/></ssv:Parameter>
        </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>"""

#: the logical ports on instance.variable; the scenario's current through [environment]
MAP = """[forces]
X = "alloc.X"
Y = "alloc.Y"
N = "alloc.N"
[pose]
x = "ship.x"
y = "ship.y"
psi = "ship.psi"
[velocity]
u = "ship.u"
v = "ship.v"
r = "ship.r"
[initial]
x = "ship.x0"
y = "ship.y0"
psi = "ship.psi0"
u = "ship.u0"
[environment]
current_speed = "ship.U_c"
current_direction = "ship.beta_c"
[options]
feedthrough = false
"""


@pytest.fixture(scope="module")
def plant(tmp_path_factory: pytest.TempPathFactory, two_fmus: tuple[Path, Path]) -> Path:
    """A folder with the two FMUs, ``OspSystemStructure.xml``, ``plant.ssd`` and the port
    maps ``system.toml`` (for both) and ``plant.toml`` (the same with ``[plant]``)."""
    d = tmp_path_factory.mktemp("plant")
    for f in two_fmus:
        shutil.copy(f, d / f.name)
    for f in ("OspSystemStructure.xml", "system.toml"):  # the documented example's own
        shutil.copy(EXAMPLE / f, d / f)
    comps = "\n".join(COMPONENT.format(name=n, fmu=f) for n, f in
                      (("alloc", "Allocator.fmu"), ("ship", "ThrusterShip.fmu")))
    ssd_conns = "\n".join(
        f'      <ssd:Connection startElement="alloc" startConnector="T[{k}]" '
        f'endElement="ship" endConnector="T[{k}]"/>' for k in (1, 2, 3))
    (d / "plant.ssd").write_text(SSD.format(components=comps, connections=ssd_conns),
                                 encoding="utf-8")
    # OSP variable groups (sidecars beside the FMUs) and a structure connecting the groups
    for stem, group, kind in (("Allocator", "thrustCommand", "output"),
                              ("ThrusterShip", "thrust", "input")):
        (d / f"{stem}_OspModelDescription.xml").write_text(
            '<OspModelDescription xmlns="https://open-simulation-platform.com/'
            'OspModelDescription/1.0.1" version="1.0"><VariableGroups>'
            f'<Generic name="{group}"><Force name="{group}Force">'
            '<Variable ref="T[1]" unit="N"/><Variable ref="T[2]" unit="N"/>'
            '<Variable ref="T[3]" unit="N"/></Force></Generic>'
            f'</VariableGroups></OspModelDescription><!-- {kind}s -->', encoding="utf-8")
    osp = (d / "OspSystemStructure.xml").read_text(encoding="utf-8")
    head, rest = osp.split("<Connections>", 1)
    tail = rest.split("</Connections>", 1)[1]
    (d / "groups.xml").write_text(
        head + '<Connections><VariableGroupConnection><VariableGroup simulator="alloc" '
        'name="thrustCommand"/><VariableGroup simulator="ship" name="thrust"/>'
        "</VariableGroupConnection></Connections>" + tail, encoding="utf-8")
    # the SSP archive: the description at its root, the FMUs under resources/
    import zipfile

    with zipfile.ZipFile(d / "plant.ssp", "w") as z:
        z.writestr("SystemStructure.ssd", (d / "plant.ssd").read_text(encoding="utf-8")
                   .replace('source="Allocator.fmu"', 'source="resources/Allocator.fmu"')
                   .replace('source="ThrusterShip.fmu"', 'source="resources/ThrusterShip.fmu"'))
        for f in two_fmus:
            z.write(f, f"resources/{f.name}")
    (d / "plant.toml").write_text(MAP + """[plant]
instances = { alloc = "Allocator.fmu", ship = "ThrusterShip.fmu" }
connections = [["alloc.T[1]", "ship.T[1]"], ["alloc.T[2]", "ship.T[2]"],
               ["alloc.T[3]", "ship.T[3]"]]
[plant.start]
"alloc.l_main" = 3.0
"alloc.l_bow" = 45.0
"ship.l_main" = 3.0
"ship.l_bow" = 45.0
""", encoding="utf-8")
    return d


def _run(tmp_path: Path, name: str, *extra: str) -> pd.DataFrame:
    csv = tmp_path / "s.csv"
    if not csv.exists():
        csv.write_text(HEADER + ROW)
    out = tmp_path / name
    assert main(["run", str(csv), "--out", str(out), "--no-progress", "--outputs", "parquet",
                 *extra]) == 0
    return pd.read_parquet(out / "a" / "timeseries.parquet")


@pytest.fixture(scope="module")
def runs(plant: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, pd.DataFrame]:
    tmp = tmp_path_factory.mktemp("runs")
    return {
        "one": _run(tmp, "one"),
        "osp": _run(tmp, "osp", "--ship", str(plant / "OspSystemStructure.xml"), "--ports",
                    str(plant / "system.toml")),
        "folder": _run(tmp, "folder", "--ship", str(plant), "--ports",
                       str(plant / "system.toml")),
        "ssd": _run(tmp, "ssd", "--ship", str(plant / "plant.ssd"), "--ports",
                    str(plant / "system.toml")),
        "section": _run(tmp, "section", "--ports", str(plant / "plant.toml")),
        "groups": _run(tmp, "groups", "--ship", str(plant / "groups.xml"), "--ports",
                       str(plant / "system.toml")),
        "ssp": _run(tmp, "ssp", "--ship", str(plant / "plant.ssp"), "--ports",
                    str(plant / "system.toml")),
    }


def test_the_two_fmu_plant_is_the_one_fmu_plant(runs: dict[str, pd.DataFrame]) -> None:
    """Allocator and thruster ship through the OSP structure follow the case as the
    project's one FMU does (same model, same integrator; the allocation inverts the
    thrusters to rounding): the pose, the forces asked for and the tracking error agree to
    a millionth of their range, and the ship did turn (the bow thruster and the yaw moment
    were used)."""
    one, two = runs["one"], runs["osp"]
    assert len(one) == len(two)
    for c in ("os_x", "os_y", "os_psi", "os_u", "os_r", "tau_X", "tau_Y", "tau_N", "y_e"):
        span = float(np.ptp(one[c]))
        assert span > 0, c
        assert np.max(np.abs(two[c].to_numpy() - one[c].to_numpy())) < 1e-6 * span, c
    assert float(np.ptp(one["os_psi"])) > 0.05


def test_the_structure_formats_and_the_plant_section_build_the_same_plant(
        runs: dict[str, pd.DataFrame]) -> None:
    """The OSP file (its variables or its variable groups connected), its folder, the SSP
    description, the SSP archive and the port map's ``[plant]`` are six spellings of one
    plant: bit-identical runs."""
    for k in ("folder", "ssd", "section", "groups", "ssp"):
        assert runs[k].equals(runs["osp"]), k


@pytest.mark.parametrize(("change", "message"), [
    (("ThrusterShip.fmu", "Missing.fmu"),
     "OspSystemStructure.xml: instance 'ship': FMU {d}/Missing.fmu: no such file"),
    (('<Variable simulator="ship" name="T[2]"/>', '<Variable simulator="ship" name="T[9]"/>'),
     "OspSystemStructure.xml: connection alloc.T[2] -> ship.T[9]: ship.T[9] is not a Real "
     "input of ThrusterShip.fmu"),
    (('<Variable simulator="alloc" name="T[3]"/>', '<Variable simulator="rudder" name="T[3]"/>'),
     "OspSystemStructure.xml: connection rudder.T[3] -> ship.T[3]: no instance 'rudder' "
     "(instances: alloc, ship)"),
    (("<Real value=\"45.0\"/>", "<Real value=\"forty\"/>"),
     "OspSystemStructure.xml: <Simulator name='alloc'> <InitialValue 'l_bow'>: Real value "
     "'forty' is not a number"),
    # the ship's heading fed back into the allocator: both FMUs declare direct feedthrough
    # (PythonFMU writes no dependencies), so the links form an algebraic loop
    (("</Connections>", '<VariableConnection><Variable simulator="ship" name="psi"/>'
      '<Variable simulator="alloc" name="N"/></VariableConnection></Connections>'),
     "OspSystemStructure.xml: algebraic loop: alloc.T[1] -> ship.T[1] -> ship.psi -> "
     "alloc.N (every link has direct feedthrough; break it with a slave without "
     "feedthrough, or declare an FMU's outputs free of feedthrough with feedthrough=False "
     "if it has none)"),
])
def test_a_broken_structure_is_one_line_naming_it(
        plant: Path, tmp_path: Path, capsys: pytest.CaptureFixture, change: tuple[str, str],
        message: str) -> None:
    d = tmp_path / "p"
    shutil.copytree(plant, d)
    st = d / "OspSystemStructure.xml"
    st.write_text(st.read_text(encoding="utf-8").replace(*change, 1), encoding="utf-8")
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    assert main(["run", str(tmp_path / "s.csv"), "--ship", str(st), "--ports",
                 str(d / "system.toml"), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].endswith(message.format(d=d)), err[0]
    assert not (tmp_path / "o").exists()


def test_a_variable_group_no_sidecar_declares_is_one_line(
        plant: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    d = tmp_path / "p"
    shutil.copytree(plant, d)
    st = d / "groups.xml"
    st.write_text(st.read_text(encoding="utf-8").replace('name="thrust"/>', 'name="rudder"/>'),
                  encoding="utf-8")
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    assert main(["run", str(tmp_path / "s.csv"), "--ship", str(st), "--ports",
                 str(d / "system.toml"), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"{st}: <VariableGroup simulator='ship' name='rudder'>: "
                        "ThrusterShip_OspModelDescription.xml has no group 'rudder' (groups: "
                        "thrust, thrustForce)"), err


def test_a_port_map_naming_no_variable_of_the_plant_is_one_line(
        plant: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    pm = tmp_path / "m.toml"
    pm.write_text(MAP.replace('X = "alloc.X"', 'X = "alloc.Fx"'), encoding="utf-8")
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    assert main(["run", str(tmp_path / "s.csv"), "--ship", str(plant), "--ports", str(pm),
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"{pm}: [forces] X = 'alloc.Fx': FMU {plant / 'OspSystemStructure.xml'}"
                        " has no Real input 'alloc.Fx' (inputs: alloc.X, alloc.Y, alloc.N)")


def test_a_ship_without_environment_warns_that_the_current_is_dropped(
        tmp_path: Path, other_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """The scenario's current (1 m/s, the thesis') has nowhere to go in a port map without
    ``[environment]``: a warning names what is dropped."""
    ports = Path(__file__).parent / "data" / "othership.toml"
    (tmp_path / "s.csv").write_text(HEADER + ROW.replace(",300", ",20"))
    assert main(["run", str(tmp_path / "s.csv"), "--ship", str(other_fmu), "--ports",
                 str(ports), "--out", str(tmp_path / "o"), "--no-progress",
                 "--outputs", "parquet"]) == 0
    err = capsys.readouterr().err
    assert (f"shipcosim: warning: {tmp_path / 's.csv'}: row 2 (id a): the scenario's current "
            f"(1 m/s towards 45 deg) is dropped: the port map {ports} of the ship "
            f"{other_fmu.name} has no [environment] section (docs/ports.md)") in err


def test_the_documented_two_fmu_example_runs_as_written(tmp_path: Path) -> None:
    """``docs/ports.md``'s worked example, command for command from a copy of the checkout's
    ``examples/``: build the two FMUs from their sources with PythonFMU's command line, then
    ``shipcosim run`` the example's case through its structure file and port map (exit 0,
    the case at the end of its path, clear of the obstacle)."""
    import subprocess
    import sys

    shutil.copytree(EXAMPLE, tmp_path / "examples" / "two_fmu")
    bin_ = Path(sys.executable).parent
    doc = (EXAMPLE.parent.parent / "docs" / "ports.md").read_text(encoding="utf-8")
    block = doc.split("**A worked example you can run as is**", 1)[1]
    block = block.split("```sh\n", 1)[1].split("```", 1)[0]
    lines = block.strip().splitlines()
    assert len(lines) == 3
    for line in lines:
        words = line.split()
        assert words[0].startswith(".venv/bin/"), line
        words[0] = str(bin_ / words[0].rsplit("/", 1)[1])
        r = subprocess.run(words, cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, (line, r.stderr[-2000:])
    s = pd.read_csv(tmp_path / "results" / "two_fmu" / "summary.csv")
    assert s.loc[0, "stop_reason"] == "end_of_path" and s.loc[0, "min_clearance_os"] > 0


# ================================================================ archives (issue 21)
def _ssp(path: Path, ssd: str, members: dict[str, bytes]) -> Path:
    import zipfile

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _archived_ssd(plant: Path) -> str:
    return ((plant / "plant.ssd").read_text(encoding="utf-8")
            .replace('source="Allocator.fmu"', 'source="resources/Allocator.fmu"')
            .replace('source="ThrusterShip.fmu"', 'source="resources/ThrusterShip.fmu"'))


@pytest.fixture
def scratch_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A ``$TMPDIR`` of the test's own, to see what an ``.ssp`` leaves there."""
    import tempfile

    d = tmp_path / "tmpdir"
    d.mkdir()
    monkeypatch.setenv("TMPDIR", str(d))
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def test_a_zip_bomb_is_refused_before_it_is_unpacked(plant: Path, tmp_path: Path,
                                                     scratch_tmp: Path,
                                                     capsys: pytest.CaptureFixture) -> None:
    """A member that unpacks to more than 200 times its size (here 64 MiB of zeros in 64 KiB)
    is refused with one line naming the archive and the member; nothing is unpacked."""
    bomb = _ssp(tmp_path / "bomb.ssp", _archived_ssd(plant),
                {"resources/Allocator.fmu": b"\0" * (64 * 1024**2),
                 "resources/ThrusterShip.fmu": (plant / "ThrusterShip.fmu").read_bytes()})
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    assert main(["run", str(tmp_path / "s.csv"), "--ship", str(bomb), "--ports",
                 str(plant / "system.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{bomb}: member 'resources/Allocator.fmu' unpacks " in err, err
    assert err.endswith("(more than 200 times): refused as a zip bomb"), err
    assert list(scratch_tmp.iterdir()) == []


def test_only_the_members_the_structure_names_are_unpacked(plant: Path, tmp_path: Path,
                                                           scratch_tmp: Path) -> None:
    from cosim.plant_system import _SCRATCH, SSP_MAX_BYTES, discard, load_structure

    extra = {"resources/unused.bin": os.urandom(1024**2), "docs/readme.txt": b"x"}
    arch = _ssp(tmp_path / "p.ssp", _archived_ssd(plant),
                {f"resources/{n}": (plant / n).read_bytes()
                 for n in ("Allocator.fmu", "ThrusterShip.fmu")} | extra)
    s = load_structure(arch)
    try:
        assert s.scratch in _SCRATCH and Path(s.scratch).parent == scratch_tmp
        got = sorted(p.relative_to(s.scratch).as_posix() for p in Path(s.scratch).rglob("*")
                     if p.is_file())
        assert got == ["resources/Allocator.fmu", "resources/ThrusterShip.fmu"]
        assert SSP_MAX_BYTES == 1024**3
    finally:
        discard(s)
    assert list(scratch_tmp.iterdir()) == []


@pytest.mark.parametrize("what", ["port map", "source", "connection", "encoding"])
def test_an_error_after_unpacking_leaves_nothing_in_tmpdir(
        plant: Path, tmp_path: Path, scratch_tmp: Path, capsys: pytest.CaptureFixture,
        what: str) -> None:
    ssd = _archived_ssd(plant)
    members = {f"resources/{n}": (plant / n).read_bytes()
               for n in ("Allocator.fmu", "ThrusterShip.fmu")}
    ports = plant / "system.toml"
    if what == "port map":
        ports = tmp_path / "m.toml"
        ports.write_text(MAP.replace('X = "alloc.X"', 'X = "alloc.Fx"'), encoding="utf-8")
    elif what == "source":
        ssd = ssd.replace('source="resources/Allocator.fmu"', 'source="/etc/passwd"')
    elif what == "connection":
        ssd = ssd.replace('endConnector="T[2]"', 'endConnector="T[9]"')
    else:
        members["resources/ThrusterShip_OspModelDescription.xml"] = (
            b'<?xml version="1.0" encoding="bogus"?><a/>')
        ssd = ssd.replace("<ssd:Connections>", "<ssd:Connections>", 1)
    arch = _ssp(tmp_path / "p.ssp", ssd, members)
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    code = main(["run", str(tmp_path / "s.csv"), "--ship", str(arch), "--ports", str(ports),
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    if what == "encoding":  # a sidecar is read for its units: it names itself
        assert code == 2 and "ThrusterShip_OspModelDescription.xml: the XML declares an " \
            "encoding Python does not know (unknown encoding: bogus)" in err, err
    else:
        assert code == 2 and len(err.splitlines()) == 1, err
    if what == "source":
        assert err.endswith(f"{arch}: <Component name='alloc'>: its source is not a file in "
                            "the archive"), err
    assert list(scratch_tmp.iterdir()) == []
    assert not (tmp_path / "o").exists()


def test_a_signal_during_a_run_removes_the_unpacked_archive(plant: Path, tmp_path: Path) -> None:
    """SIGTERM while a case runs on an ``.ssp`` plant: exit 143, and its unpacked folder is
    gone from ``$TMPDIR``."""
    import signal
    import subprocess
    import sys
    import time

    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    # long enough that the signal comes while it simulates, however fast this machine is
    (tmp_path / "s.csv").write_text(HEADER + ROW.replace(",2500,", ",250000,")
                                    .replace(",300", ",100000"))
    p = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "run", str(tmp_path / "s.csv"),
                          "--ship", str(plant / "plant.ssp"), "--ports",
                          str(plant / "system.toml"), "--out", str(tmp_path / "o"),
                          "--no-progress"], env=dict(os.environ, TMPDIR=str(tmpdir)),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not list(tmpdir.glob("shipcosim-ssp-*")):
            time.sleep(0.05)
        assert list(tmpdir.glob("shipcosim-ssp-*")), "the archive was never unpacked"
        time.sleep(1.0)  # into the run
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 143, err
    assert list(tmpdir.iterdir()) == []
