"""Honest failures of a third-party plant (issue 13, ``docs/ports.md`` "Guards"): a ship that
never moves and one whose states explode stop with an error naming the plant (exit 1, one
line), and what its FMU logged goes to the case's ``fmu.log``, capped, not to the terminal."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from cosim.fmu import LOG_CAP
from scenarios.cli import main

HEADER = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
          "obstacle_r,dt,t_end\n")
ROW = "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,0.1,400\n"
MAP = """[forces]
X = "F[1]"
Y = "F[2]"
N = "F[3]"
[pose]
x = "x"
y = "y"
psi = "psi"
[velocity]
u = "u"
v = "v"
r = "r"
[options]
feedthrough = false
"""


def _run(tmp_path: Path, fmu: Path, capsys: pytest.CaptureFixture, start: str = ""
         ) -> tuple[int, str, Path]:
    (tmp_path / "m.toml").write_text(MAP + start, encoding="utf-8")
    (tmp_path / "s.csv").write_text(HEADER + ROW)
    out = tmp_path / "o"
    code = main(["run", str(tmp_path / "s.csv"), "--ship", str(fmu), "--ports",
                 str(tmp_path / "m.toml"), "--out", str(out), "--no-progress", "--outputs",
                 "parquet"])
    return code, capsys.readouterr().err, out


def test_a_plant_that_never_moves_is_an_error_and_its_log_a_file(
        tmp_path: Path, dead_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """Its mass left at 0, the ship holds still whatever force it is given: the case stops
    after a minute with an error naming the plant, exit 1; its thousand-odd error messages
    are in ``fmu.log`` (capped), and none reached the terminal."""
    code, err, out = _run(tmp_path, dead_fmu, capsys)
    assert code == 1, err
    errors = [ln for ln in err.splitlines() if ln.startswith("shipcosim: error:")]
    assert len(errors) == 1
    assert errors[0].startswith("shipcosim: error: case a: plant.do_step at t = 59.9 s: ")
    assert "PlantError: the plant has not moved for 60 s" in errors[0]
    assert "mass is 0" not in err
    s = pd.read_csv(out / "summary.csv", keep_default_na=False)
    assert s.loc[0, "stop_reason"] == "error" and s.loc[0, "fmu_messages"] == 600
    log = (out / "a" / "fmu.log").read_text(encoding="utf-8").splitlines()
    assert log[0] == "plant: mass is 0: the ship cannot move" and len(log) == 600
    assert LOG_CAP == 1000  # 600 kept of at most 1000: nothing dropped here


def test_exploding_states_stop_the_case_naming_the_plant(
        tmp_path: Path, dead_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """A ship that takes forces a million times too strong (a units slip): the controller
    chases it until its speed leaves any ship's range; the error names the plant and its
    states, not a NaN further down the loop."""
    code, err, out = _run(tmp_path, dead_fmu, capsys, "[start]\nmass = 1.0\ngain = 1e6\n")
    assert code == 1, err
    errors = [ln for ln in err.splitlines() if ln.startswith("shipcosim: error:")]
    assert len(errors) == 1 and "case a: plant.do_step at t = " in errors[0]
    assert "PlantError: the plant's states left any ship's range" in errors[0]
    assert not (out / "a" / "fmu.log").exists()  # it logged nothing


def test_the_log_keeps_the_first_thousand_messages_and_counts_the_rest(
        tmp_path: Path, dead_fmu: Path, capsys: pytest.CaptureFixture,
        monkeypatch: pytest.MonkeyPatch) -> None:
    import guidance.plant as plant

    monkeypatch.setattr(plant, "STUCK_AFTER", 150.0)  # 1500 steps, 1500 messages
    code, err, out = _run(tmp_path, dead_fmu, capsys)
    assert code == 1, err
    log = (out / "a" / "fmu.log").read_text(encoding="utf-8").splitlines()
    n = int(pd.read_csv(out / "summary.csv").loc[0, "fmu_messages"])
    assert n >= 1500  # one a step until the plant is stopped as stuck
    assert len(log) == LOG_CAP + 1
    assert log[-1] == f"plant: ... and {n - LOG_CAP} more messages, not kept"


def test_a_1000_kg_boat_is_controlled_from_its_design_model(
        tmp_path: Path, dead_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """The ship of the thesis scaled to about a tonne (its forces 5000 times stronger: the
    same dynamics with ``M`` and ``D`` divided by 5000).  With the thesis ship's gains the
    controller asks 5000 times too much and the loop blows up; with the boat's design model
    in ``[design]`` the gains follow it (``K_I`` scaled by ``M``) and the boat tracks as the
    thesis ship does (a warning said what was missing the first time)."""
    import numpy as np

    from guidance.params import TrackingParams

    base = TrackingParams()
    g = 5000.0
    M = [base.ctrl_M11 / g, base.ctrl_M22 / g, base.ctrl_M33 / g]
    D = [base.ctrl_D11 / g, base.ctrl_D22 / g, base.ctrl_D33 / g]
    start = f"[start]\nmass = 1.0\ngain = {g}\n"
    code, err, _ = _run(tmp_path, dead_fmu, capsys, start)
    assert code == 1 and "controlled with the thesis ship's design model" in err, err
    design = (f"[design]\nM = {M!r}\nD = {D!r}\nlength = 8.0\nbeam = 2.5\n"
              "[initial]\nx = \"x0\"\ny = \"y0\"\npsi = \"psi0\"\nu = \"u0\"\n")
    code, err, out = _run(tmp_path, dead_fmu, capsys, start + design)
    assert code == 0, err
    assert "design model" not in err
    boat = pd.read_parquet(out / "a" / "timeseries.parquet")
    (tmp_path / "own").mkdir()
    # the same case for the project's ship, without current (the boat has none)
    (tmp_path / "own" / "s.csv").write_text(HEADER.replace("\n", ",current_speed\n")
                                            + ROW.replace("\n", ",0\n"))
    assert main(["run", str(tmp_path / "own" / "s.csv"), "--out", str(tmp_path / "own" / "o"),
                 "--no-progress", "--outputs", "parquet", "--case", "a"]) == 0
    ship = pd.read_parquet(tmp_path / "own" / "o" / "a" / "timeseries.parquet")
    err_boat = float(np.hypot(boat["os_x"] - boat["vs_x"], boat["os_y"] - boat["vs_y"]).max())
    err_ship = float(np.hypot(ship["os_x"] - ship["vs_x"], ship["os_y"] - ship["vs_y"]).max())
    assert err_boat < 2.0 * err_ship + 1.0
    np.testing.assert_allclose(boat["tau_X"].abs().max() * g, ship["tau_X"].abs().max(),
                               rtol=0.2)
