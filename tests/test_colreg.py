"""COLREG-compliant avoidance (issue 12, docs/equations.md §10): the variable-speed unicycle,
its 2-D QP, the COLREG nominal and its verdicts."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from guidance import barriers
from guidance.colreg import ColregNominal, ColregTuning
from guidance.modified import SpeedUnicycleVS
from guidance.params import OMEGA_SAT, U_D
from guidance.path import Path as GPath
from guidance.qp import SOFT_WEIGHT, solve_2d
from scenarios import imazu
from scenarios.cli import main
from tests.conftest import clarabel
from tests.test_encounters import _encounter, _run

ROOT = Path(__file__).resolve().parent.parent
A_MAX = 0.01


# ------------------------------------------------------------------ the barrier with speed
def _rng_states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (tuple(rng.uniform(-600, 600, 2)), rng.uniform(-math.pi, math.pi),
               rng.uniform(0.4, 2.3), tuple(rng.uniform(-600, 600, 2)),
               tuple(rng.uniform(-3, 3, 2)), rng.uniform(-0.03, 0.03), rng.uniform(-0.01, 0.01))


@pytest.mark.parametrize("state", list(_rng_states(30, 3)))
def test_b0_with_speed_as_a_state_matches_finite_differences(state) -> None:
    """dB0/dt along q_dot = u Z, Z_dot = S Z omega, u_dot = a and p_dot = v, from central
    differences of B0 in every state variable, equals L_f + L_g,omega omega + L_g,a a."""
    q, psi, u, p, v, w, a = state
    r, t0 = 180.0, 1.0 / OMEGA_SAT

    def B(qx, qy, ps, uu, px, py):
        return barriers.b0_speed((qx, qy), (math.cos(ps), math.sin(ps)), (px, py), r, t0, uu,
                                 v)[0]

    x = np.array([q[0], q[1], psi, u, p[0], p[1]])
    rate = np.array([u * math.cos(psi), u * math.sin(psi), w, a, v[0], v[1]])
    grad = np.zeros(6)
    for i in range(6):
        e = np.zeros(6)
        e[i] = 1e-5 * max(1.0, abs(x[i]))
        grad[i] = (B(*(x + e)) - B(*(x - e))) / (2 * e[i])
    _, Lf, Lw, La = barriers.b0_speed(q, (math.cos(psi), math.sin(psi)), p, r, t0, u, v)
    assert Lf + Lw * w + La * a == pytest.approx(grad @ rate, rel=1e-6, abs=1e-8)
    # at u = u_d it is the constant-speed barrier of docs/equations.md §9
    B0, Lf0, Lg0 = barriers.b0(q, (math.cos(psi), math.sin(psi)), p, r, t0, u, v)
    assert (B0, Lf0, Lg0) == pytest.approx(barriers.b0_speed(
        q, (math.cos(psi), math.sin(psi)), p, r, t0, u, v)[:3], rel=1e-12, abs=1e-12)


# ------------------------------------------------------------------ the 2-D QP, oracle
_state = st.tuples(st.floats(-800, 800), st.floats(-800, 800), st.floats(-math.pi, math.pi),
                   st.floats(0.46, 2.28), st.floats(-3, 3), st.floats(-3, 3),
                   st.floats(150, 400))


@settings(max_examples=60, deadline=None)
@given(st.lists(_state, min_size=1, max_size=3), st.floats(-OMEGA_SAT, OMEGA_SAT),
       st.floats(-A_MAX, A_MAX), st.floats(5.0, 100.0))
# found by a fresh clone's run: Clarabel called the soft fallback (always feasible)
# infeasible on its tight tolerances; it now retries, and must agree
@example(obstacles=[(0.0, 242.75, -1.4375, 2.27734375, 1.75, 1.90625, 357.27473081401047),
                    (0.0, 240.0, -1.5, 2.28, 2.5, 2.0, 356.0),
                    (0.0, -800.0, 1.5, 1.125, 0.0, 2.9375, 319.0)],
         V1=0.009469163465779626, V2=0.0, T_B=5.0)
def test_the_vs_2d_qp_equals_clarabel_feasible_or_not(obstacles, V1, V2, T_B) -> None:
    """The variable-speed VS's QP, rows from random relative states (docs/equations.md §10):
    the exact active-set answer is feasible exactly when Clarabel's is, and at least as good
    (same objective, the soft fallback's when infeasible)."""
    t0 = 1.0 / OMEGA_SAT
    rows = []
    for qx, qy, psi, u, vx, vy, r in obstacles:
        if math.hypot(qx, qy) < 1.0:
            return
        B, Lf, Lw, La = barriers.b0_speed((qx, qy), (math.cos(psi), math.sin(psi)), (0.0, 0.0),
                                          r, t0, u, (vx, vy))
        rows.append((Lw, La, -B / T_B - Lf))
    Q = [[1.0 / OMEGA_SAT**2, 0.0], [0.0, 1.0 / A_MAX**2]]
    lo, hi = (-OMEGA_SAT, -A_MAX), (OMEGA_SAT, A_MAX)
    fast = solve_2d((V1, V2), Q, rows, lo, hi)
    ref = clarabel(2, len(rows), Q, lo, hi).solve((V1, V2), [r_[:2] for r_ in rows],
                                                      [r_[2] for r_ in rows])
    assert fast.feasible == ref.feasible
    rho = SOFT_WEIGHT * max(Q[0][0], Q[1][1])

    def cost(x) -> float:
        dz = ((x[0] - V1) / OMEGA_SAT, (x[1] - V2) / A_MAX)
        soft = 0.0
        if not fast.feasible:
            soft = 0.5 * rho * sum(max(0.0, (a1 * x[0] + a2 * x[1] - b) / math.hypot(a1, a2))
                                   ** 2 for a1, a2, b in rows)
        return 0.5 * (dz[0] ** 2 + dz[1] ** 2) + soft

    assert all(lo[k] - 1e-15 <= fast.u[k] <= hi[k] + 1e-15 for k in (0, 1))
    if fast.feasible:
        assert max(a1 * fast.u[0] + a2 * fast.u[1] - b for a1, a2, b in rows) <= 1e-9
    assert cost(fast.u) <= cost(ref.u) + 1e-7 * (1.0 + cost(ref.u))


# ------------------------------------------------------------------ random encounters
_target = st.tuples(st.floats(500.0, 1200.0), st.floats(0.0, 2 * math.pi),
                    st.floats(0.2, 1.0), st.floats(50.0, 200.0))


#: found by hypothesis (docs/equations.md §10c): a slow target dead ahead that the VS
#: overtakes and a give-way crossing from the starboard bow empty the QP for 88 s
SQUEEZED = [(1200.0, 3.9705131876529243, 0.8719495965291599, 50.0),
            (1031.3042224420028, 0.0, 0.35372362321567996, 120.0)]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_target, min_size=1, max_size=3))
@example(draws=SQUEEZED)
def test_targets_no_faster_than_the_vs_keep_it_outside_on_every_certified_step(draws) -> None:
    """Property (docs/equations.md §9 for the promise, docs/equations.md §10 for the design):
    the variable-speed VS with the COLREG nominal among 1-3 targets on collision courses, none
    faster than it: on every step up to the first infeasible one the clearance to every
    target is >= -1e-6 m.  (That the QP is never empty does not hold: ``SQUEEZED`` empties
    it, docs/equations.md §10c.)"""
    targets = _encounter(draws)
    for t in targets:  # the starts the scenario format refuses (inside a circle, B0 > 0)
        if math.hypot(t.x, t.y) <= 1.9 * t.r + 5 * U_D / OMEGA_SAT:
            return
    path = GPath((0.0, 0.0), (2 * U_D * 1500.0, 0.0), 1.0)
    vs = SpeedUnicycleVS(path, [], (0.0, 0.0), "colreg", targets=targets)
    # each target is on the VS's path at its T <= 1200 s: 500 s more see each one pass
    df = _run(vs, targets, max(d[0] for d in draws) + 500.0)
    bad = np.nonzero(df["feasible"].to_numpy() != 1.0)[0]
    upto = bad[0] + 1 if len(bad) else len(df)
    for t in targets:
        c = np.hypot(df["x"] - df[f"{t.name}_x"], df["y"] - df[f"{t.name}_y"]) - t.r
        assert c.to_numpy()[:upto].min() >= -1e-6


# ------------------------------------------------------------------ the nominal alone
def test_the_nominal_passes_a_head_on_target_port_to_port_and_keeps_the_path_when_clear() -> None:
    nom = ColregNominal(U_D, 0.2 * U_D)
    far = [(9000.0, 0.0, 280.0, -U_D, 0.0, "head_on", 9000.0)]
    assert nom.choose(0.0, (0.0, 0.0), U_D, (1.0, 0.0), 0.0, far) == (0.0, U_D)
    near = [(2500.0, 0.0, 280.0, -U_D, 0.0, "head_on", 2500.0)]
    psi, u = nom.choose(10.0, (0.0, 0.0), U_D, (1.0, 0.0), 0.0, near)
    assert psi > 0.0  # a turn to starboard (east of north), not to port
    # the straight-line relative track then keeps the circle plus the margin clear, by hand
    w = np.array([u * math.cos(psi) + U_D, u * math.sin(psi)])
    e = np.array([-2500.0, 0.0])
    ts = min(max(-(e @ w) / (w @ w), 0.0), 1200.0)
    assert np.linalg.norm(e + ts * w) >= 280.0 + 50.0 - 1e-9
    # and a stand-on target beyond the stand-on range is left alone
    stand = [(1500.0, -2100.0, 280.0, 0.0, U_D, "crossing_stand_on", 2600.0)]
    assert nom.choose(20.0, (0.0, 0.0), U_D, (1.0, 0.0), 0.0, stand) == (0.0, U_D)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), u=st.floats(0.2 * U_D, U_D),
       a_max=st.sampled_from([0.005, 0.01, 0.05, math.inf]))
def test_the_scores_count_the_speed_change_the_vs_can_make(seed: int, u: float,
                                                            a_max: float) -> None:
    """Each candidate's score is the least clearance of the motion the VS can make: from its
    speed ``u`` to the candidate's at ``a_max`` on the mean of the two, then at the
    candidate's to the horizon, sampled every 0.05 s by hand (docs/equations.md §10b); with
    ``a_max = inf`` every candidate runs at its own speed from the start."""
    rnd = np.random.default_rng(seed)
    nom = ColregNominal(U_D, 0.2 * U_D, a_max=a_max)
    idx = np.sort(rnd.choice(nom.U.size, 12, replace=False))
    near = [(*rnd.uniform(-2000, 2000, 2), rnd.uniform(50, 300), *rnd.uniform(-4, 4, 2),
             "static", 0.0) for _ in range(2)]
    q, psi = tuple(rnd.uniform(-200, 200, 2)), float(rnd.uniform(-math.pi, math.pi))
    got = nom._scores(idx, q, psi, near, u)
    H = nom.t.horizon
    t = np.linspace(0.0, H, int(H / 0.05) + 1)
    for k, score in zip(idx, got):
        U, heading = nom.U[k], psi + nom.dpsi[k]
        tau = min(abs(u - U) / a_max, H)
        # distance along the heading: the mean speed until tau, the candidate's after
        s = np.where(t <= tau, 0.5 * (u + U) * t, 0.5 * (u + U) * tau + U * (t - tau))
        worst = math.inf
        for x, y, r, vx, vy, _, _ in near:
            dx = q[0] + s * math.cos(heading) - (x + vx * t)
            dy = q[1] + s * math.sin(heading) - (y + vy * t)
            worst = min(worst, float(np.hypot(dx, dy).min()) - r - nom.t.margin)
        assert score == pytest.approx(worst, abs=0.5)


def test_a_give_way_ship_closing_from_starboard_forbids_a_turn_to_port() -> None:
    """The VS heads north at full speed, its path's LOS course 34° to port (it is starboard
    of its path); a ship crosses from the starboard bow heading west.  Free of the rule, the
    cheapest admissible candidate is the LOS course at a fifth of the speed (the VS cannot
    slow that fast, and the ship is passed ahead); with it, no heading to port of north is
    admissible and the VS turns to starboard at full speed.  Once the ship is on the port
    side, or opening, the rule is off."""
    from guidance.colreg import no_port_of

    nom = ColregNominal(U_D, 0.2 * U_D, a_max=0.01)
    c = math.radians(270.0)
    gw = (1200.0, 1400.0, 280.0, U_D * math.cos(c), U_D * math.sin(c), "crossing_give_way",
          math.hypot(1200.0, 1400.0))
    q, Z, qd = (0.0, 0.0), (1.0, 0.0), (U_D, 0.0)
    assert no_port_of(q, qd, Z, [gw]) == Z
    free = nom._pick(False, None, q, -0.6, [gw], U_D, None)
    ruled = nom._pick(False, None, q, -0.6, [gw], U_D, Z)
    assert nom.dpsi[free] == 0.0 and nom.U[free] < 0.5 * U_D  # the LOS course, slowly
    assert -0.6 + nom.dpsi[ruled] > 0.0 and nom.U[ruled] == U_D  # to starboard
    port = np.nonzero(np.sin(-0.6 + nom.dpsi) < -1e-12)[0]  # headings west of north
    assert (nom._scores(port, q, -0.6, [gw], U_D, Z) <= -1.0).all()
    # the same ship on the port side, or moving away: no restriction
    assert no_port_of(q, qd, Z, [(1200.0, -1400.0, *gw[2:])]) is None
    assert no_port_of(q, qd, Z, [(1200.0, 1400.0, 280.0, 0.0, U_D, *gw[5:])]) is None


def test_the_side_of_a_give_way_ship_is_the_ships_not_its_modified_circles() -> None:
    """The rule against a turn to port reads where the ship is, not the centre of the circle
    the VS steers around: a modified circle is shifted off the ship (docs/equations.md §9c)
    and its centre may lie to port of the VS's course while the ship is on the starboard bow
    (DNV situation 07, docs/dnv.md).  And it holds only while the ship is forward of the VS's
    beam: once it is abeam or abaft, a turn to port is a turn away from it, and a turn to
    starboard would cross ahead of it."""
    from guidance.colreg import no_port_of

    c = math.radians(263.5)
    v = (4.1 * math.cos(c), 4.1 * math.sin(c))
    q, Z, qd = (0.0, 0.0), (math.cos(0.2), math.sin(0.2)), (U_D * math.cos(0.2),
                                                           U_D * math.sin(0.2))
    ship = (805.0, 250.0)  # 7 deg to starboard of the course, closing
    shifted = (805.0, 90.0, 260.0, *v, "crossing_give_way", 820.0)  # its centre to port
    assert shifted[1] * Z[0] - shifted[0] * Z[1] < 0.0 < ship[1] * Z[0] - ship[0] * Z[1]
    assert no_port_of(q, qd, Z, [shifted]) is None  # judged from the centre: wrongly free
    assert no_port_of(q, qd, Z, [shifted], [ship]) == Z
    # the same ship abaft the beam, still closing (it comes up from the starboard quarter)
    behind = (-300.0, 400.0)
    fast = (-300.0, 90.0, 260.0, 3.0, -12.0, "crossing_give_way", 500.0)
    assert behind[0] * (fast[3] - qd[0]) + behind[1] * (fast[4] - qd[1]) < 0.0  # closing
    assert no_port_of(q, qd, Z, [fast], [behind]) is None
    # the nominal passes the ships' positions through: a choice with them differs
    nom = ColregNominal(U_D, 0.2 * U_D, a_max=0.01)
    with_ship = nom.choose(0.0, q, U_D, Z, -0.6, [shifted], velocity=qd, ships=[ship])
    nom2 = ColregNominal(U_D, 0.2 * U_D, a_max=0.01)
    without = nom2.choose(0.0, q, U_D, Z, -0.6, [shifted], velocity=qd)
    assert math.sin(0.2 - with_ship[0]) <= 0.0 < math.sin(0.2 - without[0])  # port without


def test_a_narrower_pass_is_taken_before_a_rule_is_broken() -> None:
    """A give-way ship closes from the starboard bow and the margin is wider than any pass
    astern of it leaves: no candidate keeps the margin and the rules.  The nominal then takes
    the cheapest candidate that keeps the rules and half the margin (``least_margin``), not
    one that crosses ahead of the ship or turns to port of the course (DNV situation 13,
    docs/dnv.md); with ``least_margin = 1`` it falls back to a rule breaker, as before."""
    c = math.radians(270.0)
    gw = (1200.0, 1400.0, 280.0, U_D * math.cos(c), U_D * math.sin(c), "crossing_give_way",
          math.hypot(1200.0, 1400.0))
    q, Z, qd = (0.0, 0.0), (1.0, 0.0), (U_D, 0.0)
    probe = ColregNominal(U_D, 0.2 * U_D, a_max=0.01)
    every = np.arange(probe.U.size)
    # a rule broken scores -1 whatever the margin: a margin of -1e6 m leaves only the rules
    keeps_rules = probe._scores(every, q, 0.0, [gw], U_D, Z, -1e6) > -1.0
    clear = probe._scores(every, q, 0.0, [gw], U_D, Z, 0.0)  # clearance beyond the circle
    best = float(clear[keeps_rules].max())
    assert best > 100.0 and (~keeps_rules).any()
    margin = best / 0.75  # kept by no rule-keeping candidate; half of it by some
    choices = {}
    for share in (0.5, 1.0):
        nom = ColregNominal(U_D, 0.2 * U_D, ColregTuning(margin=margin, least_margin=share),
                            a_max=0.01)
        psi, speed = nom.choose(0.0, q, U_D, Z, 0.0, [gw], velocity=qd)
        choices[share] = k = int(nom.choice)  # type: ignore[arg-type]
        assert nom.dpsi[k] == pytest.approx(psi) and nom.U[k] == speed
    narrow, before = choices[0.5], choices[1.0]
    assert keeps_rules[narrow] and clear[narrow] >= 0.5 * margin
    assert not keeps_rules[before]
    # the narrow pass is the cheapest that keeps the rules and half the margin
    ok = keeps_rules & (clear >= 0.5 * margin)
    assert probe.cost[narrow] == probe.cost[ok].min()


def test_the_overtaking_weight_applies_only_when_every_ship_near_is_overtaken() -> None:
    """With a head-on ship near as well, the choice is the ordinary weights' whatever the
    overtaking weight (the give-way action may be to slow down); the overtaking weight's own
    effect is the end-to-end verdict below (it overtakes a 0.4 u_d ship, < 200 s lost)."""
    slow = (2500.0, 0.0, 280.0, 0.4 * U_D, 0.0, "overtaking", 2500.0)
    # a ship crossing from starboard, 272 degrees: the ordinary choice is to slow down hard
    c = math.radians(272.0)
    give_way = (769.0, 2149.0, 280.0, U_D * math.cos(c), U_D * math.sin(c),
                "crossing_give_way", math.hypot(769.0, 2149.0))
    got = [ColregNominal(U_D, 0.2 * U_D, ColregTuning(overtake_speed_cost=w)).choose(
        0.0, (0.0, 0.0), U_D, (1.0, 0.0), 0.0, [slow, give_way]) for w in (60.0, 240.0, 1e4)]
    assert got[0] == got[1] == got[2] and got[0][1] < 0.5 * U_D


# ------------------------------------------------------------------ verdicts end to end
SINGLE = {  # one target per class, on a collision course (courses in degrees)
    "head_on": (180.0, 1.0), "give_way": (270.0, 1.0), "stand_on": (45.0, 1.0),
    "overtaking": (0.0, 0.4), "overtaken": (0.0, 1.6),
}


def test_each_colreg_class_on_a_single_target_gets_colreg_ok(tmp_path: Path) -> None:
    table = tmp_path / "t.csv"
    lines = ["case,courses"]
    for name, (course, _) in SINGLE.items():
        # a target on the own course starts at the own ship unless the generator slows it
        # ('*', overtaken); its speed is set below either way
        lines.append(f"{name},{course:g}" + ("*" if course % 360 == 0 else ""))
    table.write_text("\n".join(lines) + "\n")
    imazu.write(tmp_path, U_D, 200.0, imazu.read_table(table), design="colreg")
    # the speeds of the table: overtaking 0.4 u_d (the generator's), overtaken faster
    tfile = tmp_path / "imazu_colreg.targets.csv"
    rows = tfile.read_text().splitlines()
    out = [rows[0]]
    for row in rows[1:]:
        f = row.split(",")
        case = f[0].removeprefix("imazu_colreg_")
        course, rel = SINGLE[case]
        sp = rel * U_D
        D = 1500.0 * U_D
        f[2] = repr(D - 1500.0 * sp * math.cos(math.radians(course)))
        f[3] = repr(-1500.0 * sp * math.sin(math.radians(course)))
        f[5] = repr(sp)
        out.append(",".join(f))
    tfile.write_text("\n".join(out) + "\n")
    # each verdict holds at a coarser step too (the suite's 0.1 s is not what makes it)
    cases = tmp_path / "imazu_colreg.csv"
    rows = cases.read_text().splitlines()
    dtcol = rows[0].split(",").index("dt")
    cases.write_text("\n".join([rows[0]] + [",".join(f[:dtcol] + ["0.5"] + f[dtcol + 1:])
                                            for f in (r.split(",") for r in rows[1:])]) + "\n")
    res = tmp_path / "out"
    assert main(["run", str(tmp_path / "imazu_colreg.csv"), "--out", str(res), "--no-progress",
                 "--outputs", "parquet"]) == 0
    enc = pd.read_csv(res / "encounters.csv").set_index("id")
    want = {"head_on": "head_on", "give_way": "crossing_give_way",
            "stand_on": "crossing_stand_on", "overtaking": "overtaking",
            "overtaken": "overtaken"}
    for case, cls in want.items():
        row = enc.loc[f"imazu_colreg_{case}"]
        assert row["encounter"] == cls
        assert bool(row["colreg_ok"]), (case, row.to_dict())
    s = pd.read_csv(res / "summary.csv").set_index("id")
    assert (s["infeasible_steps"] == 0).all() and (s["min_clearance_vs"] > 0).all()
    assert (s["stop_reason"] == "end_of_path").all()
    # it overtakes the slow ship rather than following it (Imazu 3 lost 2513 s so)
    assert s.loc["imazu_colreg_overtaking", "time_lost"] < 200.0


def test_the_committed_colreg_suite_is_the_generators_output() -> None:
    cases = imazu.generate(U_D, 200.0, design="colreg")
    assert (ROOT / "scenarios" / "imazu_colreg.csv").read_text() == imazu.scenario_text(cases)
    assert (ROOT / "scenarios" / "imazu_colreg.targets.csv").read_text() == \
        imazu.targets_text(cases)


def test_the_exact_qp_and_clarabel_steer_the_variable_speed_vs_alike() -> None:
    """The same encounter with the exact 2-D QP and with cvxpy + Clarabel as the solver: the
    same track to within Clarabel's tolerance, with the filter active on some steps."""
    targets = _encounter([(400.0, math.pi, 1.0, 150.0)])  # head-on, close: the rows act
    path = GPath((0.0, 0.0), (2 * U_D * 400.0, 0.0), 1.0)
    runs = []
    for solver in ("fast", "cvxpy"):
        vs = SpeedUnicycleVS(path, [], (0.0, 0.0), "los", targets=targets, solver=solver)
        runs.append(_run(vs, targets, 300.0, h=0.5))
    a, b = runs
    assert len(a) == len(b) and (a["active"] == 1.0).sum() > 10
    np.testing.assert_allclose(a[["x", "y"]].to_numpy(), b[["x", "y"]].to_numpy(), atol=1e-3)
