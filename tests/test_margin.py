"""``os_margin = auto`` (issue 15, docs/equations.md §12b): the unmodelled-force bound against
the oracle plant, the tracking-error bound against simulations of its error system, and the
bound against the measured tracking error of every thesis case with the thesis current."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fmus import model
from guidance.margin import (
    Envelope,
    _certified,
    disturbance_bound,
    error_matrices,
    tracking_bound,
    unmodelled_force,
)
from scenarios.cli import main
from scenarios.scenario import load, run_scenario

ROOT = Path(__file__).resolve().parent.parent
P = model.defaults()
M = (P["m"] + P["a11"], P["m"] + P["a22"])
T1, T2, KI = (30.0, 10.0), (15.0, 5.0), (0.0, 500.0)
ENV = Envelope(-0.5, 3.08, 0.6, math.radians(2.5), math.radians(25.0))


@settings(max_examples=300, deadline=None)
@given(u=st.floats(ENV.u_lo, ENV.u_hi), v=st.floats(-ENV.v_max, ENV.v_max),
       r=st.floats(-ENV.r_max, ENV.r_max), psi=st.floats(-math.pi, math.pi),
       beta_c=st.floats(-math.pi, math.pi), tau=st.tuples(*[st.floats(-1e7, 1e7)] * 3))
def test_the_unmodelled_force_of_the_plant_stays_within_its_bound(
        u: float, v: float, r: float, psi: float, beta_c: float,
        tau: tuple[float, float, float]) -> None:
    """``w = M nu_dot - tau + D_l nu`` of the oracle plant (the FMU's own equations) with a
    1 m/s current from anywhere, at any state of the envelope and any force."""
    p = {"U_c": 1.0, "beta_c": beta_c}
    wx, wy = unmodelled_force((0.0, 0.0, psi, u, v, r), tau, p)
    bx, by = disturbance_bound(P, 1.0, ENV)
    assert abs(wx) <= bx * (1 + 1e-12) and abs(wy) <= by * (1 + 1e-12)


def test_the_unmodelled_force_bound_is_reached_within_a_third() -> None:
    """Not vacuous: the corner of the envelope (full speed into the current, turning) comes
    within a third of each bound."""
    bx, by = disturbance_bound(P, 1.0, ENV)
    corners = [(u, v, r, bc) for u in (ENV.u_lo, ENV.u_hi) for v in (-ENV.v_max, ENV.v_max)
               for r in (-ENV.r_max, ENV.r_max) for bc in np.linspace(-math.pi, math.pi, 73)]
    w = np.array([unmodelled_force((0, 0, 0, u, v, r), (0, 0, 0), {"U_c": 1.0, "beta_c": bc})
                  for u, v, r, bc in corners])
    assert np.abs(w[:, 0]).max() > bx / 3 and np.abs(w[:, 1]).max() > by / 3


@pytest.fixture(scope="module")
def small() -> tuple[Envelope, tuple[float, float], float]:
    env = Envelope(-0.5, 3.08, 0.4, math.radians(1.0), math.radians(10.0))
    w = disturbance_bound(P, 1.0, env)
    return env, w, tracking_bound(M, T1, T2, KI, w, env)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_no_motion_in_the_envelope_takes_the_error_beyond_the_bound(
        small: tuple[Envelope, tuple[float, float], float], seed: int) -> None:
    """The error system of docs/equations.md §12b simulated (RK4, 0.5 s) for 3000 s from
    rest under piecewise-constant yaw rate, heading offset and unmodelled force, each switched
    at random within the envelope (the force mostly at its bounds): ``|z1|`` stays below the
    bound."""
    env, w, bound = small
    rng = np.random.default_rng(seed)
    x = np.zeros(5)
    peak, h = 0.0, 0.5
    a = np.array([w[0] / M[0], w[1] / M[1]])
    for _ in range(60):  # 60 segments of 50 s
        r = rng.uniform(-env.r_max, env.r_max)
        b = rng.uniform(-env.beta_max, env.beta_max)
        A, B = error_matrices(M, T1, T2, KI, r, math.cos(b), math.sin(b))
        d = B @ (a * rng.choice([-1.0, 1.0], 2) * rng.choice([1.0, 1.0, 0.5], 2))
        for _ in range(100):
            k1 = A @ x + d
            k2 = A @ (x + h / 2 * k1) + d
            k3 = A @ (x + h / 2 * k2) + d
            k4 = A @ (x + h * k3) + d
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            peak = max(peak, float(np.hypot(x[0], x[1])))
    assert peak <= bound
    assert peak > 0.05 * bound  # the runs do push the error


def test_the_bound_of_the_steady_surge_error_is_its_own_steady_state() -> None:
    """With no turning, no heading offset and no integral, a constant surge force ``w`` gives
    the steady error ``w / (1 + M/(T1 T2))`` (docs/equations.md §12b); the proven bound is at
    least that and within a factor of two of it."""
    env = Envelope(0.0, 1.0, 0.0, 0.0, 0.0)
    w = (1e5, 0.0)
    steady = w[0] / (1 + M[0] / (T1[0] * T2[0]))
    b = tracking_bound(M, T1, T2, (0.0, 0.0), w, env)
    assert steady <= b <= 2 * steady


def test_a_matrix_that_proves_nothing_is_refused() -> None:
    """The bound comes from the floating-point check of the solver's matrix, not from the
    solver: the identity is no Lyapunov matrix of this system."""
    A, B = error_matrices(M, T1, T2, KI, 0.0, 1.0, 0.0)
    W = np.diag([1e5 / M[0], 1e5 / M[1]])
    assert _certified([(A, B)], W, np.eye(5), np.array([0.5, 0.5]), 0.01,
                      np.eye(2)) == math.inf


def test_the_auto_margin_holds_on_every_thesis_case(tmp_path: Path) -> None:
    """Every thesis case with the thesis current (1 m/s) and ``os_margin = auto``: where the
    run stayed in the envelope (all but 7.4, whose VS starts at 2500 m/s) the largest
    ``|p - q|`` is below the margin; the summary says which."""
    rows = (ROOT / "scenarios" / "thesis.csv").read_text(encoding="utf-8").splitlines()
    seven = [r for r in rows[1:] if not r.split(",")[0].endswith("-ship")]
    # 7.4's VS starts at 2500 m/s: the premise is left at t = 0, so 100 s prove it (its
    # whole run is 34,000 s of a VS that never settles)
    (tmp_path / "a.csv").write_text("\n".join(
        [rows[0] + ",os_margin,t_end"]
        + [r + (",auto,100" if r.startswith("7.4,") else ",auto,") for r in seven]) + "\n")
    held = {}
    for sc in load(tmp_path / "a.csv"):
        assert sc.config.plant.current_speed == 1.0
        res = run_scenario(sc)
        err = float(np.hypot(res.df["os_x"] - res.df["vs_x"],
                             res.df["os_y"] - res.df["vs_y"]).max())
        premise = res.metrics["os_margin_premise"]
        held[sc.id] = premise == "held"
        if held[sc.id]:
            assert err <= res.metrics["os_margin"], sc.id
        # the clearances in the outputs are to the real circles
        assert res.metrics["min_clearance_vs"] >= res.metrics["os_margin"] - 1e-3 or \
            not held[sc.id]
    assert [k for k, v in held.items() if not v] == ["7.4"]


def test_auto_is_refused_where_the_design_model_is_not_the_plant(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    header = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
              "obstacle_r,dt,os_margin,ctrl_M11\n")
    (tmp_path / "s.csv").write_text(header + "a,unicycle,modified_obstacle,los,0,0,2500,0,"
                                    "1000,0,100,0.1,auto,5e6\n")
    assert main(["run", str(tmp_path / "s.csv"), "--out", str(tmp_path / "o"),
                 "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"shipcosim: error: {tmp_path / 's.csv'}: row 2 (id a): column os_margin: 'auto' "
        "needs the design model of the plant (ctrl_M11 = 5.25e+06, not 5e+06)")
    assert not (tmp_path / "o").exists()


def test_the_summary_names_the_margin_and_its_premise(tmp_path: Path) -> None:
    header = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
              "obstacle_r,dt,os_margin\n")
    (tmp_path / "s.csv").write_text(header + "a,unicycle,modified_obstacle,los,0,0,2500,0,"
                                    "1000,0,100,0.1,auto\nb,unicycle,modified_obstacle,los,0,"
                                    "0,2500,0,1000,0,100,0.1,12\n")
    assert main(["run", str(tmp_path / "s.csv"), "--out", str(tmp_path / "o"),
                 "--no-progress", "--outputs", "parquet"]) == 0
    s = pd.read_csv(tmp_path / "o" / "summary.csv", keep_default_na=False)
    assert s["os_margin_premise"].tolist() == ["held", ""]
    assert float(s["os_margin"][0]) > 100 and float(s["os_margin"][1]) == 12.0


def test_the_time_series_carries_every_signal_the_premise_reads_by_its_name() -> None:
    """guidance.margin names what it reads (PREMISE_SIGNALS); the study layer's record must
    provide those names, so the tie points down, from scenarios to guidance."""
    from guidance.margin import PREMISE_SIGNALS
    from scenarios.scenario import APPLIED, RECORD

    assert set(PREMISE_SIGNALS) <= set(RECORD)
    assert "saturated" in APPLIED
