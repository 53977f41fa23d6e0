"""Safety for the ship (issue 15, docs/equations.md §11–12): actuator limits, the ship-level
HOCBF filter, the margin."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fmus import model, oracle
from guidance.shipfilter import barrier_rates
from scenarios.cli import main
from scenarios.scenario import load, run_scenario

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / "scenarios" / "thesis.csv"
HEADER = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,obstacle_r,dt"


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield ([rng.uniform(-400, 400), rng.uniform(-400, 400), rng.uniform(-3, 3),
                rng.uniform(0, 5), rng.uniform(-1, 1), rng.uniform(-0.03, 0.03)],
               (rng.uniform(-4e5, 4e5), rng.uniform(-3e5, 3e5), rng.uniform(-3e7, 3e7)),
               (rng.uniform(-50, 50), rng.uniform(-50, 50)), tuple(rng.uniform(-2, 2, 2)),
               {"U_c": rng.uniform(0, 1.5), "beta_c": rng.uniform(-3, 3)})


@pytest.mark.parametrize("case", list(_states(25, 11)))
def test_the_ship_barriers_rates_match_finite_differences_of_the_oracle_plant(case) -> None:
    """h_dot and h_ddot (affine in [X, Y]) of docs/equations.md §12 against central
    differences in time of h along the oracle plant's own trajectory (RK4 with tiny steps),
    with a moving obstacle and the current."""
    s, tau, p0, v, P = case
    p = model.defaults() | P
    r_j = 30.0

    def h_at(t: float) -> float:
        x = oracle.step(s, tau, abs(t), p | {"h_int": abs(t) / 4}) if t else tuple(s)
        if t < 0:  # backwards: integrate the same dynamics with negative time
            x = _back(s, tau, -t, p)
        return math.hypot(x[0] - (p0[0] + v[0] * t), x[1] - (p0[1] + v[1] * t)) - r_j

    h, hd, hdd0, (bX, bY) = barrier_rates(s, (0.0, 0.0), p0, v, r_j, p)
    assert h == pytest.approx(h_at(0.0), abs=1e-12)

    def d1(e: float) -> float:
        return (h_at(e) - h_at(-e)) / (2 * e)

    def d2(e: float) -> float:
        return (h_at(e) - 2 * h_at(0.0) + h_at(-e)) / (e * e)

    e = 0.02  # central differences with one Richardson step: O(e^4)
    fd1 = (4 * d1(e / 2) - d1(e)) / 3
    fd2 = (4 * d2(e / 2) - d2(e)) / 3
    assert hd == pytest.approx(fd1, rel=1e-6, abs=1e-8)
    assert hdd0 + bX * tau[0] + bY * tau[1] == pytest.approx(fd2, rel=1e-4, abs=1e-6)
    # and the tau dependence is exactly the model's: N enters not at all
    _, _, hdd_n, _ = barrier_rates(s, (0.0, 0.0), p0, v, r_j, p)
    assert hdd_n == hdd0


def _back(s, tau, t, p):
    """The plant integrated backwards in time over ``t`` (RK4, 200 steps)."""
    x = list(s)
    n = 200
    dt = -t / n
    for _ in range(n):
        k1 = oracle.derivatives(x, tau, p)
        k2 = oracle.derivatives([a + 0.5 * dt * b for a, b in zip(x, k1)], tau, p)
        k3 = oracle.derivatives([a + 0.5 * dt * b for a, b in zip(x, k2)], tau, p)
        k4 = oracle.derivatives([a + dt * b for a, b in zip(x, k3)], tau, p)
        x = [a + dt / 6 * (b + 2 * c + 2 * d + f) for a, b, c, d, f in zip(x, k1, k2, k3, k4)]
    return x


@pytest.fixture(scope="module")
def ship_runs(thesis_results: dict, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every thesis case with the ship-level filter on, with the thesis current and with
    none (the design model is then the plant exactly, both ways: our FMU's equations)."""
    from tests.conftest import shared

    def still() -> dict:
        return {f"{sc.id}-still": run_scenario(replace(sc, id=sc.id + "-still",
                                                       opts=sc.opts | {"current_speed": 0.0}))
                for sc in load(THESIS) if sc.id.endswith("-ship")}

    out = {k: v for k, v in thesis_results.items() if k.endswith("-ship")}
    return out | shared(tmp_path_factory, "ship_still", still)


def test_the_ship_filter_keeps_the_ship_outside_in_every_thesis_case(ship_runs: dict) -> None:
    """docs/equations.md §12: on every step where its QP was feasible (all of them here) the
    ship's clearance is >= -1e-3 m, in the thesis current and without it."""
    assert len(ship_runs) == 14
    for cid, r in ship_runs.items():
        df = r.df
        ok = df["sf_infeasible"].to_numpy() == 0
        assert ok.all(), cid
        assert df["os_clearance"].to_numpy()[ok].min() >= -1e-3, cid
        assert r.metrics["ship_filter_infeasible_steps"] == 0


def test_the_filter_changes_the_force_only_where_the_ship_would_get_too_near(
        ship_runs: dict) -> None:
    r = ship_runs["7.3.1-ship"]
    df = r.df
    active = df["sf_active"].to_numpy() != 0
    assert r.metrics["ship_filter_active_steps"] == active.sum() > 0
    # where it is off, the plant gets the controller's force unchanged
    np.testing.assert_array_equal(df["tau_X"].to_numpy()[~active], df["ctrl_X"].to_numpy()[~active])
    # without the filter the same case ends 4.9 m inside (the thesis' finding)
    plain = run_scenario([s for s in load(THESIS) if s.id == "7.3.1"][0])
    assert plain.metrics["min_clearance_os"] < -4.0
    assert r.metrics["min_clearance_os"] >= -1e-3


_enc = st.tuples(st.floats(-30.0, 30.0), st.floats(600.0, 1500.0), st.floats(-60.0, 60.0),
                 st.floats(60.0, 150.0), st.sampled_from(["unicycle", "particle"]))


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_enc)
def test_the_ship_filter_holds_on_random_encounters(tmp_path_factory, enc) -> None:
    """Hypothesis: random start offsets and obstacle positions, no current (design model =
    plant): the ship's clearance >= -1e-3 m on every step where the filter's QP was
    feasible."""
    y0, ox, oy, r, vessel = enc
    if math.hypot(ox, oy - y0) <= r + 50.0:
        return
    kind = "cbf,tanh_return" if vessel == "particle" else "modified_obstacle,los"
    d = tmp_path_factory.mktemp("enc")
    end = ox + r + 300.0  # the path ends once the obstacle is behind the ship
    (d / "e.csv").write_text(HEADER + ",ship_filter,current_speed,t_end\n"
                             f"e,{vessel},{kind},0,{y0},{end},{y0},{ox},{oy},{r},0.1,hocbf,0,"
                             "1500\n")
    r_ = run_scenario(load(d / "e.csv")[0])
    df = r_.df
    ok = df["sf_infeasible"].to_numpy() == 0
    assert df["os_clearance"].to_numpy()[ok].min() >= -1e-3


def test_a_saturated_run_records_the_applied_forces_not_the_requested(
        tmp_path: Path) -> None:
    """Actuator limits (docs/equations.md §11) from scenario columns: the time series holds
    the force the plant applied (within the limits) beside the one asked for, the summary
    counts the saturated steps."""
    (tmp_path / "s.csv").write_text(
        HEADER + ",X_max,Y_max,N_max,N_rate_max\n"
        "a,unicycle,synergistic,los,0,0,2500,0,1000,0,100,0.1,1.5e5,4e5,5e6,1e6\n")
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "s.csv"), "--out", str(out), "--no-progress",
                 "--no-figures"]) == 0
    df = pd.read_parquet(out / "a" / "timeseries.parquet")
    sat = df["saturated"].to_numpy()[:-1] == 1.0
    assert sat.sum() > 10
    app = df[["tau_X_applied", "tau_Y_applied", "tau_N_applied"]].to_numpy()[:-1]
    req = df[["tau_X", "tau_Y", "tau_N"]].to_numpy()[:-1]
    assert np.abs(app[:, 0]).max() <= 1.5e5 and np.abs(app[:, 1]).max() <= 4e5
    assert np.abs(app[:, 2]).max() <= 5e6
    assert np.abs(np.diff(app[:, 2])).max() <= 1e6 * 0.1 * (1 + 1e-12)
    assert (np.abs(req) > [1.5e5, 4e5, 5e6]).any()  # it asked for more than it got
    # where nothing was cut, applied = requested exactly
    np.testing.assert_array_equal(app[~sat], req[~sat])
    s = pd.read_csv(out / "summary.csv")
    assert s.loc[0, "saturated_steps"] == sat.sum()
    assert math.isnan(df["saturated"].iloc[-1])  # no step followed the last row


def test_os_margin_in_metres_grows_every_radius_the_vs_sees(tmp_path: Path) -> None:
    (tmp_path / "s.csv").write_text(HEADER + ",os_margin\n"
                                    "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,"
                                    "0.1,25\nb,unicycle,modified_obstacle,los,0,0,2500,0,1000,"
                                    "0,100,0.1,\n")
    a, b = (run_scenario(sc) for sc in load(tmp_path / "s.csv"))
    assert a.metrics["os_margin"] == 25.0 and b.metrics["os_margin"] == 0.0
    # the VS keeps the margin beyond the real circle (its own circle is 25 m larger)
    assert a.metrics["min_clearance_vs"] >= 25.0 - 1e-6
    assert a.metrics["min_clearance_vs"] > b.metrics["min_clearance_vs"] + 20.0
    assert a.metrics["min_clearance_os"] > b.metrics["min_clearance_os"]


def test_os_margin_auto_with_another_ship_is_refused_with_one_line(
        tmp_path: Path, other_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """``auto`` bounds the unmodelled force from the project's plant's equations
    (docs/equations.md §12b): another ship's FMU has none it could use."""
    (tmp_path / "s.csv").write_text(HEADER + ",os_margin\n"
                                    "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,"
                                    "0.1,auto\n")
    ports = ROOT / "tests" / "data" / "othership.toml"
    assert main(["run", str(tmp_path / "s.csv"), "--out", str(tmp_path / "o"), "--ship",
                 str(other_fmu), "--ports", str(ports), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"shipcosim: error: {tmp_path / 's.csv'}: row 2 (id a): column os_margin: 'auto' "
        "needs the project's plant (its equations bound the unmodelled force), not --ship; "
        "give the margin in metres")
    assert not (tmp_path / "o").exists()
