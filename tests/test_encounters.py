"""Several and moving obstacles, target ships, COLREG classes and the Imazu suite (issue 11,
docs/equations.md §9)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cosim.execution import Execution
from cosim.system import SystemBuilder
from guidance import barriers
from guidance.colreg import classify
from guidance.modified import ModifiedObstacleVS
from guidance.params import OMEGA_SAT, U_D
from guidance.path import Path as GPath
from guidance.qp import solve_1d, solve_2d
from guidance.targets import KinematicTarget, Target
from guidance.vessels import (
    TARGET_IN,
    Obstacle,
    ParticleVS,
    SynergisticVS,
    VirtualVessel,
    WindowedStagnation,
    stop_conditions,
)
from scenarios import imazu
from scenarios.cli import main
from scenarios.encounters import encounter_rows
from scenarios.scenario import Scenario, load
from tests.conftest import clarabel

ROOT = Path(__file__).resolve().parent.parent
HEADER = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,obstacle_r,dt"
THEAD = "id,target,x,y,course,speed,r"


# ------------------------------------------------------------------ Lie derivatives, moving
def _flow(q, Z, p, v, u, w, e):
    """State after ``e`` seconds of the unicycle (speed u, heading rate w) and the obstacle
    (velocity v), exactly (circular arc)."""
    psi = math.atan2(Z[1], Z[0])
    if w == 0.0:
        qx, qy = q[0] + u * e * Z[0], q[1] + u * e * Z[1]
    else:
        R = u / w
        qx = q[0] + R * (math.sin(psi + w * e) - math.sin(psi))
        qy = q[1] - R * (math.cos(psi + w * e) - math.cos(psi))
    return ((qx, qy), (math.cos(psi + w * e), math.sin(psi + w * e)),
            (p[0] + v[0] * e, p[1] + v[1] * e))


def _fd(fun, q, Z, p, v, u, w, e=1e-4):
    a = fun(*_flow(q, Z, p, v, u, w, e))
    b = fun(*_flow(q, Z, p, v, u, w, -e))
    return (a - b) / (2 * e)


def _configs():
    rng = np.random.default_rng(7)
    for _ in range(40):
        q = tuple(rng.uniform(-500, 500, 2))
        p = tuple(rng.uniform(-500, 500, 2))
        psi = rng.uniform(-math.pi, math.pi)
        v = tuple(rng.uniform(-3, 3, 2))
        yield q, (math.cos(psi), math.sin(psi)), p, v, rng.uniform(-0.03, 0.03)


@pytest.mark.parametrize("cfg", list(_configs()))
def test_b0_lie_derivatives_with_a_moving_obstacle_match_finite_differences(cfg) -> None:
    q, Z, p, v, w = cfg
    r, t0, u = 150.0, 1.0 / OMEGA_SAT, U_D
    B, Lf, Lg = barriers.b0(q, Z, p, r, t0, u, v)
    num = _fd(lambda q_, Z_, p_: barriers.b0(q_, Z_, p_, r, t0, u, v)[0], q, Z, p, v, u, w)
    assert Lf + Lg * w == pytest.approx(num, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("cfg", list(_configs())[:20])
@pytest.mark.parametrize("l1", [-1, 1])
def test_b1_lie_derivatives_with_a_moving_obstacle_match_finite_differences(cfg, l1) -> None:
    q, Z, p, v, w = cfg
    r, t1, u, k1 = 150.0, 1.0 / OMEGA_SAT, U_D, math.pi / 2.5
    _, Lf, Lg = barriers.b1(q, Z, p, r, t1, u, k1, l1, v)
    num = _fd(lambda q_, Z_, p_: barriers.b1(q_, Z_, p_, r, t1, u, k1, l1, v)[0], q, Z, p, v,
              u, w)
    assert Lf + Lg * w == pytest.approx(num, rel=1e-6, abs=1e-9)


def test_the_particle_row_with_a_moving_obstacle_is_the_barrier_rate() -> None:
    """``dB/dt = n^T (q_dot - v)``: the row's bound at equality is the barrier's decay."""
    path = GPath((0.0, 0.0), (3000.0, 0.0), 1.0)
    tg = Target("a", 1500.0, 40.0, math.pi, 2.0, 100.0)
    vs = ParticleVS(path, [], (0.0, 0.0), targets=[tg])
    vs.setup(0.0)
    vs.u[:] = [140.0, 10.0, -3.0, 0.5]  # closing fast: the row must act
    vs.publish(0.0)
    U = (vs.y[vs.output_index["U1"]], vs.y[vs.output_index["U2"]])
    qd = path.q_dot(*U)
    q = path.q(*vs.xi)

    def B(e: float) -> float:
        return math.hypot(q[0] + qd[0] * e - (140 - 3 * e), q[1] + qd[1] * e - (10 + .5 * e)) - 100

    rate = (B(1e-4) - B(-1e-4)) / 2e-4
    assert rate >= -vs.gamma * B(0.0) - 1e-9  # the row holds ...
    assert vs.y[vs.output_index["qp_active"]] == 1.0  # ... and is active: at equality
    assert rate == pytest.approx(-vs.gamma * B(0.0), rel=1e-6)


@pytest.mark.parametrize("cfg", list(_configs())[:10])
def test_with_v_zero_the_moving_forms_reduce_to_the_thesis_rows(cfg) -> None:
    q, Z, p, _, _ = cfg
    r, t0, u, k1 = 150.0, 1.0 / OMEGA_SAT, U_D, math.pi / 2.5
    # the thesis' (4.22)-(4.23) written out here as the oracle
    e = np.subtract(q, p)
    rho = np.linalg.norm(e)
    n = e / rho
    a, b = n @ Z, n @ (-Z[1], Z[0])
    oracle = (r - rho - t0 * u * a, -u * a - t0 * u * u * (1 - a * a) / rho, -t0 * u * b)
    assert barriers.b0(q, Z, p, r, t0, u) == pytest.approx(oracle, rel=1e-13)
    tiny = (1e-12, -1e-12)  # the moving branch, continuous at v = 0
    assert barriers.b0(q, Z, p, r, t0, u, tiny) == pytest.approx(oracle, rel=1e-9, abs=1e-9)
    for l1 in (-1, 1):
        assert barriers.b1(q, Z, p, r, t0, u, k1, l1, tiny) == pytest.approx(
            barriers.b1(q, Z, p, r, t0, u, k1, l1), rel=1e-9, abs=1e-9)


# ------------------------------------------------------------------ the VS among targets
def _run(vs: VirtualVessel, targets: list[Target], t_end: float, h: float = 0.1,
         windowed: bool = True) -> pd.DataFrame:
    b = SystemBuilder()
    b.add(vs)
    rec = {"x": "vs.x", "y": "vs.y", "feasible": "vs.qp_feasible", "clear": "vs.clearance",
           "active": "vs.qp_active"}
    for t in targets:
        b.add(KinematicTarget(t))
        for port in TARGET_IN:
            b.connect(f"tgt_{t.name}.{port}", f"vs.tgt_{t.name}_{port}")
        rec[f"{t.name}_x"], rec[f"{t.name}_y"] = f"tgt_{t.name}.x", f"tgt_{t.name}.y"
    stop = stop_conditions(vs, h if windowed else None)
    return Execution(b.build(), h, record=rec, stop=stop).run(t_end).df


def test_a_target_at_rest_steers_the_vs_exactly_as_the_same_static_obstacle() -> None:
    path = GPath((0.0, 0.0), (2500.0, 0.0), 1.0)
    still = Target("still", 1000.0, 0.0, 0.0, 0.0, 100.0)
    for make in (lambda **k: SynergisticVS(path, start=(0.0, 0.0), **k),
                 lambda **k: ModifiedObstacleVS(path, start=(0.0, 0.0), **k),
                 lambda **k: ParticleVS(path, start=(0.0, 0.0), **k)):
        a = _run(make(obstacles=[Obstacle(1000.0, 0.0, 100.0)]), [], 1500.0)
        # the same (instantaneous) stagnation rule for both
        b = _run(make(obstacles=[], targets=[still]), [still], 1500.0, windowed=False)
        assert len(a) == len(b) > 1000
        np.testing.assert_array_equal(a[["x", "y", "clear"]].to_numpy(),
                                      b[["x", "y", "clear"]].to_numpy())


def _encounter(draw_targets: list[tuple[float, float, float, float]]) -> list[Target]:
    """Targets on collision courses with a VS going north at u_d from the origin: each
    reaches the VS's path point (u_d T, 0) at T."""
    out = []
    for j, (T, course, rel_speed, r) in enumerate(draw_targets):
        sp = rel_speed * U_D
        x = U_D * T - T * sp * math.cos(course)
        y = -T * sp * math.sin(course)
        out.append(Target(f"T{j}", x, y, course, sp, r))
    return out


_target = st.tuples(st.floats(500.0, 1200.0), st.floats(0.0, 2 * math.pi),
                    st.floats(0.2, 1.5), st.floats(50.0, 200.0))


@settings(max_examples=16, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_target, min_size=1, max_size=3),
       st.sampled_from(["modified_obstacle", "particle"]))
def test_certified_steps_keep_the_vs_outside_every_target(draws, kind) -> None:
    """Property (docs/equations.md §9): on every step up to the first infeasible one, the
    VS's clearance to every target is >= -1e-6 m."""
    targets = _encounter(draws)
    path = GPath((0.0, 0.0), (2 * U_D * 1500.0, 0.0), 1.0)
    # a VS that would start inside a (modified) circle or closing too fast is refused by the
    # scenario format; skip those draws the same way
    for t in targets:
        if math.hypot(t.x, t.y) <= 1.9 * t.r + 5 * U_D / OMEGA_SAT:
            return
    if kind == "particle":
        vs: VirtualVessel = ParticleVS(path, [], (0.0, 0.0), targets=targets)
    else:
        vs = ModifiedObstacleVS(path, [], (0.0, 0.0), targets=targets)
    # each target is on the VS's path at its T <= 1200 s: 500 s more see each one pass
    df = _run(vs, targets, max(d[0] for d in draws) + 500.0)
    bad = np.nonzero(df["feasible"].to_numpy() == 0)[0]
    upto = bad[0] + 1 if len(bad) else len(df)
    for t in targets:
        c = np.hypot(df["x"] - df[f"{t.name}_x"], df["y"] - df[f"{t.name}_y"]) - t.r
        assert c.to_numpy()[:upto].min() >= -1e-6


# ------------------------------------------------------------------ multi-row QP, oracle
_row1 = st.tuples(st.floats(-3, 3), st.floats(-2, 2))
_row2 = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-2, 2))


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.1, 0.1), st.lists(_row1, min_size=1, max_size=3))
@example(0.0, [(1.0, 0.0), (0.03125, 2.0)])
@example(0.0, [(-2.75, 0.78125), (2.0625, 0.25)])
@example(-0.0625, [(-0.5, 0.0), (1.0, 0.0)])
@example(0.0, [(1.0, 0.0), (-1.0, -7.892754292008807e-218)])
@example(0.0, [(1.0, 0.0), (-1.0, -1.1660222223886647e-12)])
def test_the_exact_1d_qp_with_several_rows_equals_clarabel(V, rows) -> None:
    from guidance.qp import SolverError

    ws = OMEGA_SAT
    rows = [(a, b) for a, b in rows if abs(a) > 1e-3]
    if not rows:
        return
    fast = solve_1d(V, rows, -ws, ws)
    w = fast.u[0]
    assert -ws <= w <= ws
    # by hand: the rows cut [-ws, ws] to [lo, hi]; feasible exactly when lo <= hi, and the
    # answer is then V clipped to it
    lo = max([-ws] + [b / a for a, b in rows if a < 0])
    hi = min([ws] + [b / a for a, b in rows if a > 0])
    if abs(lo - hi) > 1e-9:  # (where the interval is a point, tolerances decide)
        assert fast.feasible == (lo <= hi)
    if fast.feasible:
        # an interval empty by less than the solver's tolerance (1e-10 relative, qp.solve_1d)
        # is taken as the point it nearly is: a row may then be off by that much
        tol = 1e-10 * (1.0 + abs(lo) + abs(hi))
        assert max(a * w - b for a, b in rows) <= 1e-12 + max(abs(a) for a, _ in rows) * tol
        assert w == pytest.approx(min(max(V, lo), hi), abs=1e-12 + tol)
    try:
        ref = clarabel(1, len(rows), [[1.0]], [-ws], [ws]).solve(
            (V,), [[a] for a, _ in rows], [b for _, b in rows])
    except SolverError:
        # Clarabel itself can fail on these degenerate rows at its tight tolerances (V = 0
        # inside [-0.28, 0.12] came back 'user_limit'): the by-hand oracle above decides
        return
    assert fast.feasible == ref.feasible
    if fast.feasible:  # the exact answer is as near V as Clarabel's, to Clarabel's
        # tolerance (on a point interval it may stand 2.6e-12 outside it, nearer V)
        assert abs(w - V) <= abs(ref.u[0] - V) + 1e-9
    # Clarabel stops short of the optimum when V lies on a row (degenerate: V = 0 on the
    # row w <= 0 came back as -6.4e-6, and as -3.9e-5 beside a second, flat row)
    assert w == pytest.approx(ref.u[0], abs=1e-4)


@settings(max_examples=40, deadline=None)
@given(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), st.lists(_row2, min_size=1, max_size=3))
# found by the search: infeasible, so the soft fallback, with V on the row u2 <= 0
@example(V=(0.0, 0.0), rows=[(0.0, 1.0, 0.0), (0.125, 0.0, -1.0)])
def test_the_exact_2d_qp_with_several_rows_equals_clarabel(V, rows) -> None:
    rows = [r for r in rows if math.hypot(r[0], r[1]) > 1e-2]
    if not rows:
        return
    Q = [[7.0, 0.0], [0.0, 1.0]]
    lo, hi = (-3.0, -3.0), (3.0, 3.0)
    fast = solve_2d(V, Q, rows, lo, hi)
    ref = clarabel(2, len(rows), Q, lo, hi).solve(V, [r[:2] for r in rows],
                                                      [r[2] for r in rows])
    assert fast.feasible == ref.feasible
    rho = 1e4 * 7.0  # the soft fallback's weight (guidance/qp.py): SOFT_WEIGHT x max eig Q

    def cost(u) -> float:
        d = np.subtract(u, V)
        viol = [max(0.0, (a1 * u[0] + a2 * u[1] - b) / math.hypot(a1, a2)) for a1, a2, b in rows]
        soft = 0.0 if fast.feasible else 0.5 * rho * sum(v * v for v in viol)
        return 0.5 * (7.0 * d[0] ** 2 + d[1] ** 2) + soft

    assert all(lo[k] - 1e-12 <= fast.u[k] <= hi[k] + 1e-12 for k in (0, 1))
    if fast.feasible:
        assert max(a1 * fast.u[0] + a2 * fast.u[1] - b for a1, a2, b in rows) <= 1e-9
    # the exact answer is at least as good as Clarabel's (whose argmin is only as precise as
    # its gap tolerance allows on degenerate problems) and close to it
    assert cost(fast.u) <= cost(ref.u) + 1e-8 * (1.0 + cost(ref.u))
    # how near Clarabel's argmin can be asserted: 1e-3 when feasible; on the soft fallback its
    # cost is known only to its relative gap (1e-8) of an objective the weight makes large,
    # and the argmin so only to about the root of that (curvature 1: V = 0 on the row u2 <= 0
    # beside an infeasible row came back u2 = -1.1e-3, cost 8.8e5, against the exact 0)
    tol = 1e-3 if fast.feasible else max(1e-3, math.sqrt(2e-8 * (1.0 + cost(ref.u))))
    np.testing.assert_allclose(fast.u, ref.u, atol=tol)


# ------------------------------------------------------------------ classes and metrics
@pytest.mark.parametrize(("tgt", "course", "speed", "cls"), [
    ((3000.0, 0.0), math.pi, 2.0, "head_on"),
    ((3000.0, 3000.0), 1.5 * math.pi, 2.0, "crossing_give_way"),
    ((3000.0, -3000.0), 0.5 * math.pi, 2.0, "crossing_stand_on"),
    ((2000.0, 0.0), 0.0, 1.0, "overtaking"),
    ((-2000.0, 10.0), 0.0, 4.0, "overtaken"),
    # astern and slower: it never comes up on us; we stand on as for one overtaking us
    ((-2000.0, 10.0), 0.0, 1.0, "overtaken"),
    ((2000.0, 0.0), 0.5 * math.pi, 2.0, "crossing_give_way"),  # crossing dead ahead
    ((2000.0, 500.0), 0.0, 0.0, "static"),
])
def test_encounter_classes_follow_rules_13_to_15(tgt, course, speed, cls) -> None:
    assert classify((0.0, 0.0), 0.0, 2.0, tgt, course, speed) == cls


def _straight_df(t, os_xy, os_psi, tgt_xy, tgt_course):
    df = pd.DataFrame({"os_x": os_xy[0], "os_y": os_xy[1], "os_psi": os_psi,
                       "vs_x": os_xy[0], "vs_y": os_xy[1] + 1.0, "vs_psi": os_psi,
                       "vs_x_dot": 2.0, "vs_y_dot": 0.0,
                       "tgt_a_x": tgt_xy[0], "tgt_a_y": tgt_xy[1], "tgt_a_course": tgt_course,
                       "tgt_a_speed": 1.0}, index=pd.Index(t, name="t"))
    return df


@pytest.mark.parametrize(("speed", "ahead"), [(0.1, True), (1.0, False)])
def test_cpa_side_and_crossing_ahead_against_straight_lines(speed: float, ahead: bool) -> None:
    """Own ship north at 2 m/s from the origin; a target from (1000, 100) heading west: a
    slow one is crossed ahead of its bow, a fast one astern.  The CPA is the least distance
    between centres minus r, by hand."""
    t = np.arange(0.0, 1000.0, 0.1)
    os_xy = (2.0 * t, 0.0 * t)
    tg_xy = (np.full_like(t, 1000.0), 100.0 - speed * t)
    sc = Scenario("c", "unicycle", "modified_obstacle", "los", (0.0, 0.0), (2000.0, 0.0), None,
                  0.1, targets=(Target("a", 1000.0, 100.0, 1.5 * math.pi, speed, 30.0),))
    (row,) = encounter_rows(sc, _straight_df(t, os_xy, 0.0 * t, tg_xy, 1.5 * math.pi + 0 * t),
                            ["crossing_give_way"])
    d = np.hypot(os_xy[0] - tg_xy[0], os_xy[1] - tg_xy[1])
    assert row["cpa_os"] == pytest.approx(d.min() - 30.0, abs=1e-9)
    assert row["tcpa_os"] == pytest.approx(t[np.argmin(d)], abs=1e-9)
    k = int(np.argmin(d))  # heading north, east of us is starboard
    assert row["side"] == ("starboard" if tg_xy[1][k] > os_xy[1][k] else "port")
    assert row["side"] == ("starboard" if ahead else "port")
    assert row["crossed_ahead"] is ahead
    assert row["colreg_ok"] is (not ahead and not row["ahead_at_cpa"])


def test_windowed_stagnation_fires_only_on_little_progress_over_the_window() -> None:
    rule = WindowedStagnation(u_d=2.0, h=1.0, window=10.0, fraction=0.1)  # needs >= 2 m / 10 s
    assert not any(rule(float(k) * 2.0) for k in range(50))  # steady progress
    rule = WindowedStagnation(u_d=2.0, h=1.0, window=10.0, fraction=0.1)
    fired = [rule(min(k, 20) * 2.0 + 0.01 * k) for k in range(40)]
    assert not any(fired[:30]) and fired[31]  # stalls at k = 20, seen once 10 s have passed


# ------------------------------------------------------------------ Imazu
def test_the_committed_imazu_files_are_the_generators_output() -> None:
    cases = imazu.generate(U_D, 200.0)
    assert (ROOT / "scenarios" / "imazu.csv").read_text() == imazu.scenario_text(cases)
    assert (ROOT / "scenarios" / "imazu.targets.csv").read_text() == imazu.targets_text(cases)


@pytest.mark.parametrize("u", [1.0, U_D, 7.5])
def test_every_imazu_target_reaches_the_collision_point_with_the_own_ship(u: float) -> None:
    cases = imazu.generate(u, 150.0)
    assert len(cases) == 22 and [len(c.targets) for c in cases] == [
        len(v) for v in imazu.TABLE.values()]
    for c in cases:
        D = 1500.0 * u
        assert c.end == (2 * D, 0.0)
        for t in c.targets:
            x, y = t.position(imazu.TCPA)
            assert math.hypot(x - D, y) < 1e-9 * D
            assert t.r == 150.0


def test_generate_imazu_writes_a_suite_that_loads(tmp_path: Path) -> None:
    assert main(["generate", "imazu", "--speed", "3", "--r", "100", "--out",
                 str(tmp_path)]) == 0
    scs = load(tmp_path / "imazu.csv")
    assert len(scs) == 22 and sum(len(s.targets) for s in scs) == 4 + 7 * 2 + 11 * 3
    assert {t.r for s in scs for t in s.targets} == {100.0}
    assert scs[2].targets[0].speed == pytest.approx(1.2)  # case 3: overtaken at 0.4 x 3


def test_generate_refuses_a_bad_speed(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["generate", "imazu", "--speed", "-1", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == ("shipcosim: error: --speed -1.0: must be a "
                                               "positive number (m/s)")
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ end to end, the CLI
IMAZU = ROOT / "scenarios" / "imazu.csv"


@pytest.fixture(scope="module")
def imazu_run(cli_study: Path) -> Path:
    """Imazu 1 and 21 through the CLI (``cli_study``, beside two thesis cases)."""
    return cli_study


def test_a_head_on_imazu_case_passes_port_to_port_and_says_so(imazu_run: Path) -> None:
    enc = pd.read_csv(imazu_run / "encounters.csv")
    row = enc[enc["id"] == "imazu_1"].iloc[0]
    assert (row["target"], row["encounter"], row["side"]) == ("T1", "head_on", "port")
    assert row["cpa_os"] >= 0.0 and bool(row["colreg_ok"])
    ts = pd.read_parquet(imazu_run / "imazu_1" / "timeseries.parquet")
    for col in ("tgt_T1_x", "tgt_T1_y", "tgt_T1_course", "tgt_T1_speed", "clearance_vs_T1",
                "clearance_os_T1", "qp_infeasible", "qp_slack"):
        assert col in ts
    # the kinematic target is exactly where its course and speed put it
    t = ts.index.to_numpy()
    sc = [s for s in load(IMAZU) if s.id == "imazu_1"][0]
    tg = sc.targets[0]
    np.testing.assert_allclose(ts["tgt_T1_x"], tg.x + t * tg.velocity[0], atol=1e-9)
    # the recorded clearance is the distance between centres minus r, recomputed here
    c = np.hypot(ts["os_x"] - ts["tgt_T1_x"], ts["os_y"] - ts["tgt_T1_y"]) - tg.r
    np.testing.assert_allclose(ts["clearance_os_T1"], c, atol=1e-9)
    assert row["cpa_os"] == pytest.approx(c.min(), abs=1e-9)


def test_infeasibility_is_reported_where_it_happens_and_the_promise_is_certified(
        imazu_run: Path) -> None:
    s = pd.read_csv(imazu_run / "summary.csv").set_index("id")
    r = s.loc["imazu_21"]
    assert r["targets"] == 3
    ts = pd.read_parquet(imazu_run / "imazu_21" / "timeseries.parquet")
    bad = ts.index[ts["qp_infeasible"] == 1]
    assert r["infeasible_steps"] == len(bad) > 0
    assert r["t_first_infeasible"] == pytest.approx(bad[0])
    assert (ts.loc[bad, "qp_slack"] > 0).all() and (ts["qp_slack"][ts["qp_infeasible"] == 0]
                                                     == 0).all()
    upto = ts.loc[: bad[0]]
    assert r["min_clearance_vs_certified"] == pytest.approx(upto["vs_clearance"].min())
    assert r["min_clearance_vs_certified"] >= 0.0  # the certified promise held
    assert r["min_clearance_vs"] < 0.0  # and after the first infeasible step it did not
    least = min(ts[f"clearance_vs_{n}"].min() for n in ("T1", "T2", "T3"))
    assert r["min_clearance_vs"] == pytest.approx(least)
    assert s.loc["imazu_1", "infeasible_steps"] == 0
    assert math.isnan(s.loc["imazu_1", "t_first_infeasible"])
    figs = {p.stem for p in (imazu_run / "imazu_21" / "figures").iterdir()}
    assert {"trajectory", "clearance"} <= figs


def test_the_run_prints_the_cpa_and_colreg_table(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    assert main(["run", str(IMAZU), "--case", "imazu_3", "--out", str(tmp_path / "o"),
                 "--no-progress", "--no-figures"]) == 0
    out = capsys.readouterr().out
    line = [ln for ln in out.splitlines() if ln.split()[:3] == ["imazu_3", "T1", "overtaking"]]
    assert len(line) == 1 and line[0].split()[-1] in ("ok", "FAIL")


def _scenario(tmp_path: Path, targets: str, row: str = "c,unicycle,modified_obstacle,los,"
              "0,0,6000,0,,,,0.1") -> Path:
    (tmp_path / "s.csv").write_text(HEADER + "\n" + row + "\n")
    (tmp_path / "s.targets.csv").write_text(targets)
    return tmp_path / "s.csv"


@pytest.mark.parametrize(("targets", "message"), [
    (THEAD + "\nd,a,3000,0,3.14,2,200\n", "row 2 (id d, target a): column id: no case 'd' in "
     "s.csv"),
    (THEAD + "\nc,a,3000,0,north,2,200\n", "row 2 (id c, target a): column course: cannot "
     "parse 'north' as a number"),
    (THEAD + "\nc,a,3000,0,3.14,2,0\n", "row 2 (id c, target a): column r: 0 must be "
     "positive"),
    (THEAD + "\nc,a,3000,0,3.14,-2,200\n", "row 2 (id c, target a): column speed: -2 must be "
     ">= 0"),
    (THEAD + "\nc,a,3000,0,3.14,2,200\nc,a,4000,0,3.14,2,200\n", "row 3 (id c, target a): "
     "column target: duplicate target 'a' in case c (first on row 2)"),
    (THEAD + "\nc,a b,3000,0,3.14,2,200\n", "row 2 (id c, target a b): column target: 'a b' "
     "must match [A-Za-z0-9_]+ (letters, digits, '_'; at most 64)"),
    (THEAD + ",model\nc,a,3000,0,3.14,2,200,boat\n", "row 2 (id c, target a): column model: "
     "unknown value 'boat' (allowed: kinematic, fmu)"),
    ("id,target,x,y,course,speed\nc,a,3000,0,3.14,2\n", "header: required column 'r' is "
     "missing"),
    (THEAD + "\nc,a,3000,0,3.14,2,200,9\n", "row 2: 8 fields but the header has 7"),
    (THEAD + "\nc,a,100,50,3.14,2,200\n", "row 2 (id c, target a): columns x, y, r: the VS "
     "starts inside the target's modified circle (distance 104.403 m <= 280 m)"),
    # head-on, so l = -1: the modified circle about (380, 0) with r_m = 280; B0 by hand:
    # 280 - 380 - t0 n^T w with n = (-1, 0), w = (u_d + 2, 0)
    (THEAD + "\nc,a,380,80,3.141592653589793,2,200\n", "row 2 (id c, target a): columns x, "
     "y, course, speed: the VS starts closing on the target too fast to be certified (B0 = "
     f"{280 - 380 + (U_D + 2.0) / OMEGA_SAT:.6g} m > 0, docs/equations.md §9); start it "
     "further away"),
])
def test_bad_targets_name_file_row_and_column_and_write_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture, targets: str, message: str) -> None:
    csv = _scenario(tmp_path, targets)
    out = tmp_path / "out"
    assert main(["run", str(csv), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"shipcosim: error: {tmp_path / 's.targets.csv'}: "
                   + message.replace(" s.csv", f" {tmp_path / 's.csv'}"))
    assert not out.exists()


def test_a_missing_targets_file_given_on_the_command_line_is_named(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = _scenario(tmp_path, THEAD + "\nc,a,3000,0,3.14,2,200\n")
    assert main(["run", str(csv), "--targets", str(tmp_path / "nope.csv"), "--out",
                 str(tmp_path / "out"), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (f"shipcosim: error: {tmp_path / 'nope.csv'}: "
                                               "no such targets file")


def test_an_fmu_target_is_a_second_ship_that_holds_its_course(tmp_path: Path) -> None:
    """A target ship made of another instance of the plant FMU with its own LOS and
    controller: it stays on its straight course at about its speed, in the same current."""
    csv = _scenario(tmp_path, THEAD + ",model,t_start\nc,ship,2500,1500,3.9,2,150,fmu,0\n"
                    "c,late,4000,-800,1.57,1.5,150,kinematic,300\n")
    out = tmp_path / "out"
    assert main(["run", str(csv), "--out", str(out), "--no-progress", "--no-figures"]) == 0
    ts = pd.read_parquet(out / "c" / "timeseries.parquet")
    t = ts.index.to_numpy()
    chi = 3.9
    ex, ey = ts["tgt_ship_x"] - 2500.0, ts["tgt_ship_y"] - 1500.0
    lateral = -math.sin(chi) * ex + math.cos(chi) * ey
    assert np.abs(lateral).max() < 10.0  # on its course line
    along = math.cos(chi) * ex + math.sin(chi) * ey
    assert along.iloc[-1] == pytest.approx(2.0 * t[-1], rel=0.02)  # at about its speed
    assert ts["tgt_ship_speed"].iloc[len(ts) // 2] == pytest.approx(2.0, rel=0.05)
    # the kinematic target waits at its start until t_start, then keeps course and speed
    late = ts[["tgt_late_x", "tgt_late_y", "tgt_late_speed"]]
    assert (late.loc[:299.95, "tgt_late_y"] == -800.0).all()
    assert (late.loc[:299.9, "tgt_late_speed"] == 0.0).all()
    k = ts.index.get_indexer([1000.0], method="nearest")[0]
    assert late["tgt_late_y"].iloc[k] == pytest.approx(-800.0 + 1.5 * math.sin(1.57) * 700.0)


def test_escort_and_offsets_on_a_vs_running_beside_a_target() -> None:
    """A VS 190 m east of a target's centre (r = 100 m: 90 m off its circle) at the same
    velocity for 200 s, then pulling away at twice its speed.  With the modified obstacle
    shifted east (l = +1, sigma = 40 m) its circle is 10 m away: 200 s of escort; shifted
    west, or the plain circle, none.  The offsets are the own ship's, by hand."""
    from scenarios.encounters import add_columns, case_metrics

    t = np.round(np.arange(0.0, 400.0, 0.1), 9)
    slow = t < 200.0
    vx = np.where(slow, 2.0, 4.0)
    x = np.concatenate([[0.0], np.cumsum(vx[:-1] * 0.1)])
    df = pd.DataFrame({"vs_x": x, "vs_y": 190.0, "vs_x_dot": vx, "vs_y_dot": 0.0,
                       "os_x": x, "os_y": 5.0 + t / 100.0, "vs_qp_feasible": 1.0,
                       "vs_clearance": 90.0, "tgt_a_x": 2.0 * t, "tgt_a_y": 0.0,
                       "tgt_a_course": 0.0, "tgt_a_speed": 2.0},
                      index=pd.Index(t, name="t"))
    for c in range(6):  # add_columns inserts os_clearance at position 6
        df.insert(c, f"pad{c}", 0.0)
    tg = Target("a", 0.0, 0.0, 0.0, 2.0, 100.0)
    for barrier, logic, expect in (("modified_obstacle", 1.0, 200.0),
                                   ("modified_obstacle", -1.0, 0.0), ("synergistic", 0.0, 0.0)):
        sc = Scenario("c", "unicycle", barrier, "los", (0.0, 0.0), (5000.0, 0.0), None, 0.1,
                      targets=(tg,))
        d = df.copy()
        if barrier == "modified_obstacle":
            d["vs_l_a"] = logic
        d = add_columns(sc, d)
        m = case_metrics(sc, d, [])
        assert m["escort_s"] == pytest.approx(expect, abs=0.11), (barrier, logic)
        assert m["max_offset"] == pytest.approx(5.0 + t[-1] / 100.0)
        assert m["final_offset"] == pytest.approx(5.0 + t[-1] / 100.0)
        assert m["infeasible_steps"] == 0 and math.isnan(m["t_first_infeasible"])


def test_generate_takes_another_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    table = tmp_path / "t.csv"
    table.write_text("case,courses\n21,345 015 270\nA,000*;90\n")
    assert main(["generate", "imazu", "--table", str(table), "--out", str(tmp_path / "o")]) == 0
    scs = load(tmp_path / "o" / "imazu.csv")
    assert [s.id for s in scs] == ["imazu_21", "imazu_A"]
    ref = [s for s in load(ROOT / "scenarios" / "imazu.csv") if s.id == "imazu_21"][0]
    assert scs[0].targets == ref.targets  # the same case as the shipped table's
    assert scs[1].targets[0].speed == pytest.approx(0.4 * U_D)
    table.write_text("case,courses\n1,18O\n")
    capsys.readouterr()
    assert main(["generate", "imazu", "--table", str(table), "--out", str(tmp_path / "p")]) == 2
    assert capsys.readouterr().err.strip() == (f"shipcosim: error: {table}: row 2 (case 1): "
                                               "column courses: cannot parse '18O' as a course "
                                               "in degrees")
    assert not (tmp_path / "p").exists()


def test_an_fmu_target_of_another_ship_starts_where_its_port_map_puts_it(
        tmp_path: Path, other_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """``--ship`` with a port map that has ``[initial]``: the target ship is another instance
    of that FMU, started at its row's position, course and speed; without ``[initial]`` the
    run is refused, naming the port map."""
    ports = ROOT / "tests" / "data" / "othership.toml"
    csv = _scenario(tmp_path, THEAD + ",model\nc,ship,2500,1500,3.9,2,150,fmu\n")
    out = tmp_path / "out"
    assert main(["run", str(csv), "--ship", str(other_fmu), "--ports", str(ports), "--out",
                 str(out), "--no-progress", "--no-figures"]) == 0
    ts = pd.read_parquet(out / "c" / "timeseries.parquet")
    assert (ts["tgt_ship_x"].iloc[0], ts["tgt_ship_y"].iloc[0]) == (2500.0, 1500.0)
    assert ts["tgt_ship_course"].iloc[0] == pytest.approx(3.9 - 2 * math.pi, abs=1e-9)
    assert ts["tgt_ship_speed"].iloc[0] == pytest.approx(2.0)
    lateral = (-math.sin(3.9) * (ts["tgt_ship_x"] - 2500.0)
               + math.cos(3.9) * (ts["tgt_ship_y"] - 1500.0))
    assert np.abs(lateral).max() < 10.0
    # the own ship, the same FMU, starts at the VS start along the path at u_d
    assert (ts["os_x"].iloc[0], ts["os_y"].iloc[0], ts["os_u"].iloc[0]) == pytest.approx(
        (0.0, 0.0, U_D))
    no_initial = tmp_path / "p.toml"
    no_initial.write_text(ports.read_text().split("[initial]")[0] + "[options]\n"
                          "feedthrough = false\n")
    capsys.readouterr()
    assert main(["run", str(csv), "--ship", str(other_fmu), "--ports", str(no_initial),
                 "--out", str(tmp_path / "o2"), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"shipcosim: error: {tmp_path / 's.targets.csv'}: row 2 (id c, target ship): column "
        f"model: an 'fmu' target of the ship {other_fmu.name} needs the initial pose: add "
        f"[initial] with x, y, psi (and u) to its port map {no_initial} (docs/ports.md)")


def test_a_collision_with_a_target_faster_than_the_vessel_is_said_so(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Unfiltered own ships on a northbound path: one run down from astern by a target at
    4 m/s (the vessel's u_d is 2.28 m/s), one run into by a slower head-on target.  Only the
    first collision is a faster target's: ``faster`` in encounters.csv, ``faster_collisions``
    in summary.csv and one warning name it."""
    csv = tmp_path / "s.csv"
    row = ",variable_speed_unicycle,none,los,0,0,3000,0,,,,0.2,600\n"
    csv.write_text(HEADER + ",t_end\n" + "astern" + row + "ahead" + row)
    (tmp_path / "s.targets.csv").write_text(THEAD + "\nastern,T1,-600,0,0,4.0,50\n"
                                            f"ahead,T1,2000,0,{math.pi!r},1.0,50\n")
    out = tmp_path / "o"
    assert main(["run", str(csv), "--out", str(out), "--no-progress",
                 "--outputs", "csv"]) == 0
    err = capsys.readouterr().err
    s = pd.read_csv(out / "summary.csv", keep_default_na=False).set_index("id")
    enc = pd.read_csv(out / "encounters.csv").set_index("id")
    assert s.loc["astern", "min_clearance_os"] < 0 and s.loc["ahead", "min_clearance_os"] < 0
    assert s.loc["astern", "faster_collisions"] == "T1"
    assert s.loc["ahead", "faster_collisions"] == ""
    assert bool(enc.loc["astern", "faster"]) and not bool(enc.loc["ahead", "faster"])
    warned = [ln for ln in err.splitlines() if "faster than the vessel" in ln]
    assert warned == ["shipcosim: warning: case astern: the own ship collided with T1, faster "
                      "than the vessel's u_d = 2.27913 m/s: a target that holds a higher speed "
                      "cannot be outrun (faster_collisions in summary.csv)"]
