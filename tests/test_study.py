"""The main job (issue 6): the seven thesis cases end to end through the real FMU, bad
scenario input, and the CLI's files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from guidance.params import U_D
from scenarios.cli import main
from scenarios.report import FIGURES
from scenarios.scenario import SUMMARY_COLUMNS, Result, load
from scenarios.study import run_file

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / "scenarios" / "thesis.csv"
HEADER = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,obstacle_r,dt"
GOOD = "a,unicycle,synergistic,los,0,0,2500,0,1000,0,100,0.1"


@pytest.fixture(scope="module")
def thesis(thesis_results: dict[str, Result]) -> dict[str, Result]:
    return thesis_results


SEVEN = ["7.3.1", "7.3.2", "7.4", "7.5.1", "7.5.2", "7.6.1", "7.6.2"]


def test_thesis_file_holds_the_seven_cases_and_each_with_the_ship_filter() -> None:
    scs = load(THESIS)
    assert [s.id for s in scs] == SEVEN + [f"{c}-ship" for c in SEVEN]
    for a, b in zip(scs[:7], scs[7:]):  # the same case, the ship-level filter on
        assert (a.config.tracking.ship_filter, b.config.tracking.ship_filter) == ("off",
                                                                                 "hocbf")
        assert (a.vessel, a.barrier, a.nominal, a.start, a.obstacle, a.dt) == (
            b.vessel, b.barrier, b.nominal, b.start, b.obstacle, b.dt)


def test_7_3_1_particle_stagnates_and_the_os_settles_inside(thesis: dict) -> None:
    r = thesis["7.3.1"]
    assert r.stop_reason == "stagnation"
    assert r.metrics["stagnation_x"] == pytest.approx(900.0, abs=0.5)
    assert abs(r.metrics["stagnation_y"]) < 1e-6
    assert r.metrics["min_clearance_vs"] >= 0.0
    # no along-track integral action: the OS ends a few metres inside the circle
    assert -10.0 < r.df["os_clearance"].iloc[-1] < -1.0


def test_7_3_2_particle_off_axis_passes_east_with_a_surge_dip(thesis: dict) -> None:
    r = thesis["7.3.2"]
    assert r.stop_reason == "end_of_path"
    assert r.metrics["min_clearance_vs"] >= 0.0 and r.metrics["min_clearance_os"] > 0.0
    assert r.df["vs_y"].max() > 100.0  # the east side
    dip = U_D - r.df.loc[350:500, "os_u"].min()
    assert 1.0 <= dip <= 2.0


def test_7_4_potential_vs_is_infeasible_for_the_ship(thesis: dict) -> None:
    r = thesis["7.4"]
    assert r.stop_reason == "goal_reached"
    assert r.scenario.dt == 0.01
    assert r.metrics["min_clearance_vs"] >= 0.0
    # orders of magnitude above what the unicycle cases need
    ref = thesis["7.5.1"].metrics
    for c in ("max_abs_tau_X", "max_abs_tau_Y", "max_abs_tau_N"):
        assert r.metrics[c] > 1e4 * ref[c]
    assert r.metrics["max_abs_tau_X"] > 1e10
    assert r.metrics["max_abs_y_e"] > 100.0  # and still it cannot follow


@pytest.mark.parametrize("case", ["7.5.1", "7.5.2"])
def test_7_5_synergistic_jumps_on_at_once_and_off_after_closest_approach(thesis: dict,
                                                                         case: str) -> None:
    r = thesis[case]
    assert r.stop_reason == "end_of_path"
    assert r.metrics["min_clearance_vs"] >= 0.0 and r.metrics["min_clearance_os"] > 0.0
    assert r.metrics["jumps"] == 2
    t_on, t_off = r.jump_times
    assert t_on == 0.0
    closest = r.df["vs_clearance"].idxmin()
    assert closest < t_off < closest + 30.0
    assert r.df.loc[:t_off - 0.05, "vs_l0"].eq(1.0).all()
    assert r.df.loc[t_off:, "vs_l0"].eq(0.0).all()


def test_7_5_2_does_not_return_to_the_path(thesis: dict) -> None:
    assert abs(thesis["7.5.2"].df["vs_y"].iloc[-1]) > 50.0
    assert abs(thesis["7.5.1"].df["vs_y"].iloc[-1]) < 10.0


@pytest.mark.parametrize("case", ["7.6.1", "7.6.2"])
def test_7_6_modified_obstacle_passes_without_jumps_and_wider(thesis: dict, case: str) -> None:
    r = thesis[case]
    assert r.stop_reason == "end_of_path"
    assert r.metrics["jumps"] == 0
    twin = "7.5." + case[-1]
    assert r.metrics["min_clearance_vs"] > thesis[twin].metrics["min_clearance_vs"] > 0.0
    assert r.metrics["min_clearance_os"] > thesis[twin].metrics["min_clearance_os"] > 0.0


def test_7_6_2_continues_straight(thesis: dict) -> None:
    df = thesis["7.6.2"].df
    assert abs(df["vs_y"].iloc[-1]) > 50.0
    assert abs(df["vs_psi"].iloc[-1]) < 1e-3  # parallel to the path


def test_timeseries_rows_are_communication_points(thesis: dict) -> None:
    df = thesis["7.5.1"].df
    assert df.index[0] == 0.0
    assert np.allclose(np.diff(df.index), 0.1)
    assert df.attrs["units"]["tau_N"] == "N.m"
    # the forces of row k are those applied over [t_k, t_k+1): the controller's answer at t_k,
    # here the surge feedforward d11 u_d at t = 0 (no delay)
    assert df["tau_X"].iloc[0] == pytest.approx(7.5e4 * U_D, rel=0.01)


# ------------------------------------------------------------------ bad input
def _bad(tmp_path: Path, capsys: pytest.CaptureFixture, text: str) -> str:
    csv = tmp_path / "s.csv"
    csv.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(csv), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()
    return capsys.readouterr().err.strip().replace(str(csv), "s.csv")


@pytest.mark.parametrize(("text", "message"), [
    (HEADER + ",speed\n" + GOOD + ",3\n",
     "header: unknown column 'speed' (required: id, vessel, barrier, nominal, start_x, "
     "start_y, end_x, end_y, dt; the static obstacle: obstacle_x, obstacle_y, obstacle_r; "
     "optional: see docs/scenarios.md)"),
    (HEADER + "\n" + GOOD.replace("1000,0,100", "1000,0,") + "\n",
     "row 2 (id a): column obstacle_r: missing (a static obstacle needs obstacle_x, "
     "obstacle_y and obstacle_r; leave all three blank for none)"),
    (HEADER + "\n" + GOOD.replace("1000,0,100", ",,") + "\n",
     "row 2 (id a): columns obstacle_x, obstacle_y, obstacle_r: blank and the case has no "
     "targets: nothing to avoid (give a static obstacle or rows in the targets file)"),
    (HEADER + "\n" + GOOD.replace(",0.1", ",") + "\n",
     "row 2 (id a): column dt: missing required value"),
    (HEADER + "\n" + GOOD + ",7\n", "row 2: 13 fields but the header has 12"),
    (HEADER + "\n" + GOOD.replace("2500", "25OO") + "\n",
     "row 2 (id a): column end_x: cannot parse '25OO' as a number"),
    (HEADER + "\n" + GOOD.replace("unicycle", "boat") + "\n",
     "row 2 (id a): column vessel: unknown value 'boat' (allowed: particle, unicycle, "
     "variable_speed_unicycle, potential)"),
    (HEADER + "\n" + GOOD + "\n" + GOOD + "\n",
     "row 3 (id a): column id: duplicate id 'a' (first on row 2)"),
    (HEADER + "\n" + GOOD.replace("0,0,2500", "950,10,2500") + "\n",
     "row 2 (id a): columns start_x, start_y: the start (950, 10) is inside the obstacle "
     "(distance 50.9902 m <= r = 100 m)"),
    (HEADER + "\n" + GOOD.replace(",0.1", ",0") + "\n", "row 2 (id a): column dt: 0 must be "
                                                        "positive"),
    (HEADER + "\n" + GOOD.replace(",0.1", ",-0.1") + "\n",
     "row 2 (id a): column dt: -0.1 must be positive"),
    (HEADER + ",integrator\n" + GOOD + ",rk5\n",
     "row 2 (id a): column integrator: unknown value 'rk5' (allowed: rk4, euler)"),
    (HEADER + "\n" + GOOD.replace("los", "tanh_return") + "\n",
     "row 2 (id a): column nominal: 'tanh_return' does not go with unicycle+synergistic "
     "(allowed: los, heading)"),
    (HEADER + ",u_d\n" + GOOD + ",-1\n", "row 2 (id a): column u_d: -1 must be positive"),
])
def test_bad_scenario_input_names_file_row_and_column(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture,
                                                     text: str, message: str) -> None:
    assert _bad(tmp_path, capsys, text) == f"shipcosim: error: s.csv: {message}"


def test_a_later_bad_row_stops_everything_before_any_output(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture
                                                           ) -> None:
    text = HEADER + "\n" + GOOD + "\n" + GOOD.replace("a,", "b,").replace("0.1", "x") + "\n"
    err = _bad(tmp_path, capsys, text)
    assert err == "shipcosim: error: s.csv: row 3 (id b): column dt: cannot parse 'x' as a number"


def test_unknown_case_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    assert main(["run", str(THESIS), "--case", "9.9", "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()
    assert "--case '9.9': no such id (ids: 7.3.1, 7.3.2, 7.4" in capsys.readouterr().err


# ------------------------------------------------------------------ the CLI's files
TS_COLUMNS = ["t", "vs_x", "vs_y", "vs_psi", "os_x", "os_y", "os_psi", "os_u", "os_v", "os_r",
              "tau_X", "tau_Y", "tau_N", "x_e", "y_e", "chi_d", "vs_U1", "vs_U2", "vs_V1",
              "vs_V2", "vs_B", "vs_l0", "vs_l1"]


def test_cli_run_of_one_case_writes_every_file(tmp_path: Path,
                                               capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "res"
    assert main(["run", str(THESIS), "--case", "7.5.1", "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "stop_reason" in printed and "end_of_path" in printed
    case = out / "7.5.1"
    csv = pd.read_csv(case / "timeseries.csv")
    for c in TS_COLUMNS:
        assert c in csv.columns, c
    pq = pd.read_parquet(case / "timeseries.parquet")
    assert pq.index.name == "t"
    assert pq.attrs["units"]["tau_N"] == "N.m" and pq.attrs["units"]["os_psi"] == "rad"
    assert pq.attrs["stop_reason"] == "end_of_path"
    assert np.allclose(pq.reset_index()[TS_COLUMNS].to_numpy(), csv[TS_COLUMNS].to_numpy())
    assert csv["t"].iloc[0] == 0.0
    for name in FIGURES:
        png = case / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns[:len(SUMMARY_COLUMNS)]) == list(SUMMARY_COLUMNS)
    assert summary["id"].astype(str).tolist() == ["7.5.1"]
    assert summary["jumps"].tolist() == [2]
    # no leftovers of the atomic writes; the run lists the files it wrote beside the cases
    assert [p.name for p in out.glob(".*")] == [".shipcosim-run.json"]
    assert json.loads((out / ".shipcosim-run.json").read_text())["files"] == [
        "comparison.png", "encounters.csv", "report.html", "summary.csv"]


def test_run_file_api_returns_results_and_reruns_replace_cases(tmp_path: Path) -> None:
    res = run_file(THESIS, ["7.6.1"], tmp_path, figures=False)
    assert [r.scenario.id for r in res] == ["7.6.1"]
    assert isinstance(res[0].df, pd.DataFrame) and res[0].metrics["jumps"] == 0
    first = (tmp_path / "7.6.1" / "timeseries.csv").read_bytes()
    run_file(THESIS, ["7.6.1"], tmp_path, figures=False)
    assert (tmp_path / "7.6.1" / "timeseries.csv").read_bytes() == first  # deterministic


def test_optional_columns_change_the_run(tmp_path: Path) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",current_speed,t_end,os_lookahead\n" + GOOD + ",0,100,200\n")
    (r,) = run_file(csv, figures=False)
    assert r.stop_reason == "end_time" and r.df.index[-1] == pytest.approx(100.0)
    assert math.isclose(r.scenario.config.tracking.os_lookahead, 200.0)


def test_cli_swaps_in_another_ship_fmu_through_a_port_map(tmp_path: Path, other_fmu: Path,
                                                         capsys: pytest.CaptureFixture
                                                         ) -> None:
    ports = tmp_path / "other.toml"
    text = (ROOT / "tests" / "data" / "othership.toml").read_text()
    ports.write_text(text.replace("u_start = 2.0", f"u_start = {U_D!r}"))
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",t_end\n" + GOOD + ",600\n")
    out = tmp_path / "out"
    assert main(["run", str(csv), "--out", str(out), "--ship", str(other_fmu), "--ports",
                 str(ports), "--no-progress", "--no-figures"]) == 0
    other = pd.read_csv(out / "a" / "timeseries.csv")
    (ours,) = run_file(csv, figures=False)
    for c in ("os_x", "os_y", "os_psi", "tau_N"):
        span = float(np.ptp(ours.df[c]))
        assert np.max(np.abs(other[c].to_numpy() - ours.df[c].to_numpy())) < 1e-6 * span, c
    capsys.readouterr()


def test_ports_without_ship_and_own_plant_columns_with_a_ship_are_errors(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    assert main(["run", str(THESIS), "--ports", "x.toml", "--out", str(out),
                 "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == ("shipcosim: error: --ports needs --ship (the "
                                               "project's plant has its own map), or a "
                                               "[plant] section in the port map")
    # the current goes to another ship through [environment]; the other plant columns are
    # the project's plant's own
    text = HEADER + ",ship_fmu,os_v0\n" + GOOD + ",other.fmu,1\n"
    err = _bad(tmp_path, capsys, text)
    assert err.startswith("shipcosim: error: s.csv: row 2 (id a): column os_v0: applies "
                          "to the project's own plant FMU only")


def test_the_vs_keeps_its_promise_in_every_thesis_case(thesis: dict) -> None:
    for cid, r in thesis.items():
        assert r.metrics["vs_safe"] is (r.metrics["min_clearance_vs"] >= 0), cid
        assert r.metrics["vs_safe"], f"{cid}: VS clearance {r.metrics['min_clearance_vs']}"


def test_progress_without_a_terminal_is_plain_lines(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",t_end\n" + GOOD + ",5\n")
    assert main(["run", str(csv), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    assert err.splitlines() == ["case a: running (about 5 s simulated)",
                                "case a: end_time at t = 5 s"]


def test_times_in_the_summary_are_rounded_to_the_step(thesis: dict) -> None:
    assert thesis["7.3.2"].metrics["t_end"] == 1158.1  # not 1158.1000000000001
    assert repr(thesis["7.3.2"].metrics["t_end"]) == "1158.1"


def test_the_thesis_time_series_are_bit_for_bit_those_before_the_extensions(
        thesis: dict) -> None:
    """Targets, the ship-level filter and the actuator limits are off by default: the seven
    thesis cases give exactly the time series recorded before they existed (fingerprints of
    commit 26256f8 in tests/data/thesis_fingerprints.json)."""
    import hashlib
    import json

    ref = json.loads((ROOT / "tests" / "data" / "thesis_fingerprints.json").read_text())
    for cid, want in ref["cases"].items():
        df = thesis[cid].df
        h = hashlib.sha256(np.ascontiguousarray(df.index.to_numpy(dtype=float)).tobytes())
        h.update(np.ascontiguousarray(df[ref["columns"]].to_numpy(dtype=float)).tobytes())
        assert (len(df), h.hexdigest()) == (want["rows"], want["sha256"]), cid
