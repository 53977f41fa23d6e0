"""Guidance (issue 4): barrier functions, the synergy gap, the QP fast path against cvxpy +
Clarabel, safety as a property, stagnation, hysteresis and symmetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from guidance import barriers
from guidance.modified import ModifiedObstacleVS
from guidance.params import U_D
from guidance.path import Path
from guidance.potential import PotentialVS
from guidance.qp import CvxpyFilter, solve_1d, solve_2d
from guidance.vessels import Obstacle, ParticleVS, SynergisticVS, run_alone

WS = 2 * math.pi / 180
K1 = math.pi / 2.5
T1 = 1 / WS
T0 = T1 * (math.sin(K1) + 1)
P_OBS, R_S = (1000.0, 0.0), 100.0
THESIS = Path((0.0, 0.0), (2500.0, 0.0))
OBS = [Obstacle(1000.0, 0.0, 100.0)]


def _rot(Z: tuple[float, float], e: float) -> tuple[float, float]:
    c, s = math.cos(e), math.sin(e)
    return (c * Z[0] - s * Z[1], s * Z[0] + c * Z[1])


def _lie_fd(f, q, Z, eps: float = 1e-6):
    """Central differences of B along f (q_dot = u_d Z) and along g (Z_dot = S Z)."""
    qp_ = (q[0] + eps * U_D * Z[0], q[1] + eps * U_D * Z[1])
    qm_ = (q[0] - eps * U_D * Z[0], q[1] - eps * U_D * Z[1])
    Lf = (f(qp_, Z) - f(qm_, Z)) / (2 * eps)
    Lg = (f(q, _rot(Z, eps)) - f(q, _rot(Z, -eps))) / (2 * eps)
    return Lf, Lg


def _random_states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        ang, rho = rng.uniform(-math.pi, math.pi), rng.uniform(20.0, 600.0)
        q = (P_OBS[0] + rho * math.cos(ang), P_OBS[1] + rho * math.sin(ang))
        psi = rng.uniform(-math.pi, math.pi)
        yield q, (math.cos(psi), math.sin(psi))


def test_b0_lie_derivatives_match_finite_differences() -> None:
    for q, Z in _random_states(200, 1):
        B, Lf, Lg = barriers.b0(q, Z, P_OBS, R_S, T0, U_D)
        fLf, fLg = _lie_fd(lambda q_, Z_: barriers.b0(q_, Z_, P_OBS, R_S, T0, U_D)[0], q, Z)
        assert Lf == pytest.approx(fLf, rel=1e-6, abs=1e-7)
        assert Lg == pytest.approx(fLg, rel=1e-6, abs=1e-7)


@pytest.mark.parametrize("l1", [-1, 1])
def test_b1_lie_derivatives_match_finite_differences(l1: int) -> None:
    for q, Z in _random_states(200, 2):
        B, Lf, Lg = barriers.b1(q, Z, P_OBS, R_S, T1, U_D, K1, l1)
        fLf, fLg = _lie_fd(lambda q_, Z_: barriers.b1(q_, Z_, P_OBS, R_S, T1, U_D, K1, l1)[0],
                           q, Z)
        assert Lf == pytest.approx(fLf, rel=1e-6, abs=1e-7)
        assert Lg == pytest.approx(fLg, rel=1e-6, abs=1e-7)


def test_modified_obstacle_b0_lie_derivatives_match_finite_differences() -> None:
    sigma = 0.4 * R_S
    for l in (-1, 1):
        pm = barriers.modified_obstacle(P_OBS, (0.0, 1.0), sigma, l)
        assert pm == (1000.0, l * sigma)
        for q, Z in _random_states(100, 3 + l):
            B, Lf, Lg = barriers.b0(q, Z, pm, R_S + sigma, T1, U_D)
            fLf, fLg = _lie_fd(lambda q_, Z_, pm=pm: barriers.b0(q_, Z_, pm, R_S + sigma, T1,
                                                                 U_D)[0], q, Z)
            assert (Lf, Lg) == (pytest.approx(fLf, rel=1e-6, abs=1e-7),
                                pytest.approx(fLg, rel=1e-6, abs=1e-7))


def test_simple_cbf_gradient_matches_finite_differences() -> None:
    eps = 1e-5
    for q, _ in _random_states(100, 4):
        B, (gx, gy) = barriers.simple_cbf(q, P_OBS, R_S)
        fx = (barriers.simple_cbf((q[0] + eps, q[1]), P_OBS, R_S)[0]
              - barriers.simple_cbf((q[0] - eps, q[1]), P_OBS, R_S)[0]) / (2 * eps)
        fy = (barriers.simple_cbf((q[0], q[1] + eps), P_OBS, R_S)[0]
              - barriers.simple_cbf((q[0], q[1] - eps), P_OBS, R_S)[0]) / (2 * eps)
        assert (gx, gy) == (pytest.approx(fx, abs=1e-8), pytest.approx(fy, abs=1e-8))


def test_log_barrier_and_potential_gradient_match_finite_differences() -> None:
    d_lim, sigma = 2 * R_S, 0.4 * R_S
    rng = np.random.default_rng(5)
    for _ in range(200):
        d = rng.uniform(1.0, 1.2 * d_lim)
        B, dB = barriers.log_barrier(d, d_lim)
        eps = 1e-6 * d
        fd = (barriers.log_barrier(d + eps, d_lim)[0] - barriers.log_barrier(d - eps, d_lim)[0])
        assert dB == pytest.approx(fd / (2 * eps), rel=1e-5, abs=1e-6)
    pm = barriers.modified_obstacle(P_OBS, (0.0, 1.0), sigma, 1)
    for _ in range(200):
        ang, rho = rng.uniform(-math.pi, math.pi), rng.uniform(R_S + sigma + 5, 500)
        q = (pm[0] + rho * math.cos(ang), pm[1] + rho * math.sin(ang))
        (gx, gy), d, _ = barriers.potential_gradient(q, (0.0, 0.0), pm, R_S + sigma, d_lim)
        eps = 1e-4

        def P(x: float, y: float) -> float:
            return barriers.potential((x, y), (0.0, 0.0), pm, R_S + sigma, d_lim)

        fx = (P(q[0] + eps, q[1]) - P(q[0] - eps, q[1])) / (2 * eps)
        fy = (P(q[0], q[1] + eps) - P(q[0], q[1] - eps)) / (2 * eps)
        assert (gx, gy) == (pytest.approx(fx, rel=1e-6, abs=1e-5),
                            pytest.approx(fy, rel=1e-6, abs=1e-5))
    with pytest.raises(barriers.BarrierError, match="undefined at d = 0"):
        barriers.log_barrier(0.0, d_lim)


def test_path_parametrization_with_two_path_variables() -> None:
    rng = np.random.default_rng(12)
    for _ in range(50):
        d1, d2 = tuple(rng.uniform(-1e3, 1e3, 2)), tuple(rng.uniform(-1e3, 1e3, 2))
        L = float(rng.uniform(0.5, 3.0))
        p = Path(d1, d2, L)
        (T1, T2), (N1, N2) = p.T, p.N
        assert (N1, N2) == pytest.approx((-T2, T1))  # N = S T (3.1)
        xi = tuple(rng.uniform(-500, 500, 2))
        q = p.q(*xi)
        assert p.xi(q) == pytest.approx(xi)
        # q_dot = q_xi U = L [T N] U (3.5-3.6), against a difference of q(xi)
        U, eps = tuple(rng.normal(size=2)), 1e-6
        fd = np.subtract(p.q(xi[0] + eps * U[0], xi[1] + eps * U[1]), q) / eps
        assert p.q_dot(*U) == pytest.approx(tuple(fd), rel=1e-6, abs=1e-6)
    with pytest.raises(ValueError, match="coincide"):
        Path((1.0, 2.0), (1.0, 2.0))


# ------------------------------------------------------------------ synergy gap
def test_synergy_gap_numerical_infimum_matches_mu() -> None:
    cbf = barriers.Synergistic(P_OBS, R_S, U_D, WS, K1)
    mu = T1 * U_D * (1 - math.cos(K1))
    assert cbf.mu == pytest.approx(mu)
    assert cbf.delta == pytest.approx(mu / 4)
    assert T0 > T1 * (math.cos(K1) + math.sin(K1)) > 0  # proposition 5's condition
    gaps = []
    rng = np.random.default_rng(6)
    for _ in range(60):
        ang, rho = rng.uniform(-math.pi, math.pi), rng.uniform(30.0, 800.0)
        q = (P_OBS[0] + rho * math.cos(ang), P_OBS[1] + rho * math.sin(ang))
        for l in ((0, 1), (1, -1), (1, 1)):
            def Lg(a: float, l=l, q=q) -> float:
                return cbf.value(q, (math.cos(a), math.sin(a)), *l)[2]

            grid = np.linspace(-math.pi, math.pi, 721)
            vals = [Lg(a) for a in grid]
            for a0, a1, v0, v1 in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
                if v0 == 0 or v0 * v1 < 0:
                    a = brentq(Lg, a0, a1, xtol=1e-14) if v0 != 0 else a0
                    Z = (math.cos(a), math.sin(a))
                    B, Lf, _ = cbf.value(q, Z, *l)
                    if Lf >= 0:  # the critical set psi_v (4.39)
                        gaps.append(B - min(cbf.all_values(q, Z).values()))
    assert len(gaps) > 100
    assert min(gaps) == pytest.approx(mu, rel=1e-9)


# ------------------------------------------------------------------ QP fast path vs cvxpy
def test_fast_1d_qp_matches_cvxpy_clarabel() -> None:
    rng = np.random.default_rng(7)
    for m in (1, 2):
        f = CvxpyFilter(1, m, np.eye(1), [-WS], [WS])
        n_inf = 0
        for _ in range(200):
            V = rng.normal() * 0.05
            A, b = rng.normal(size=m), rng.normal(size=m) * 0.05
            fast = solve_1d(V, list(zip(A, b)), -WS, WS)
            ref = f.solve([V], A.reshape(m, 1), b)
            assert fast.feasible == ref.feasible
            assert fast.u[0] == pytest.approx(ref.u[0], abs=1e-7)
            n_inf += not fast.feasible
        assert 15 < n_inf < 185  # both kinds were exercised


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("bounded", [False, True])
def test_fast_2d_qp_matches_cvxpy_clarabel(m: int, bounded: bool) -> None:
    rng = np.random.default_rng(8 + m + 10 * bounded)
    Q = np.diag([7.0, 1.0])
    lo, hi = ((-1.0, -1.0), (1.0, 1.0)) if bounded else ((-np.inf,) * 2, (np.inf,) * 2)
    f = CvxpyFilter(2, m, Q, lo if bounded else None, hi if bounded else None)
    n_inf = 0
    for _ in range(120):
        V, A, b = rng.normal(size=2), rng.normal(size=(m, 2)), rng.normal(size=m)
        fast = solve_2d(V, Q, [(*A[k], b[k]) for k in range(m)], lo, hi)
        ref = f.solve(V, A, b)
        assert fast.feasible == ref.feasible
        assert fast.u == pytest.approx(ref.u, abs=1e-7)
        n_inf += not fast.feasible
    if m > 2 or bounded:  # two random half-planes almost always intersect
        assert n_inf > 5


def test_infeasible_qp_falls_back_and_says_so() -> None:
    # the CBF asks omega >= 0.1 rad/s, the bound allows 0.0349: least violation is +omega_sat
    r = solve_1d(0.0, [(-1.0, -0.1)], -WS, WS)
    assert not r.feasible and r.active
    assert r.u[0] == pytest.approx(WS)
    assert r.margin == pytest.approx(0.1 - WS)


def test_vs_with_cvxpy_path_equals_fast_path() -> None:
    """Both solvers over the stretch where the barrier acts (the VS starts 400 m before the
    obstacle's centre: the synergistic VS swerves, the particle slows) give the same track."""
    start, t_end, h = (600.0, 0.0), 120.0, 0.2  # (the step does not matter here: 600 QPs)
    fast = run_alone(SynergisticVS(THESIS, OBS, start, "los"), h, t_end)
    slow = run_alone(SynergisticVS(THESIS, OBS, start, "los", solver="cvxpy"), h, t_end)
    assert np.abs(fast.df["y"]).max() > 10.0  # it swerved: the QP's row was active
    assert np.max(np.abs(fast.df["y"] - slow.df["y"])) < 1e-6
    assert np.max(np.abs(fast.df["x"] - slow.df["x"])) < 1e-6
    fast = run_alone(ParticleVS(THESIS, OBS, start), h, t_end)
    slow = run_alone(ParticleVS(THESIS, OBS, start, solver="cvxpy"), h, t_end)
    assert fast.df["U1"].min() < 0.5 * fast.df["U1"].max()  # it slowed: the row was active
    assert np.max(np.abs(fast.df["x"] - slow.df["x"])) < 1e-6


# ------------------------------------------------------------------ safety as a property
PROP = settings(max_examples=12, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


@PROP
@given(oy=st.floats(-60, 60), r=st.floats(30, 150), ox=st.floats(700, 1500),
       sy=st.floats(-20, 20))
def test_particle_vs_never_enters_the_obstacle(oy: float, r: float, ox: float,
                                                sy: float) -> None:
    path = Path((0.0, sy), (2500.0, sy))
    res = run_alone(ParticleVS(path, [Obstacle(ox, oy, r)], (0.0, sy)), 0.1, 2000.0)
    assert res.df["clearance"].min() >= -1e-6


@PROP
@given(oy=st.floats(-60, 60), r=st.floats(30, 150), ox=st.floats(900, 1500),
       nominal=st.sampled_from(["los", "heading"]), l1=st.sampled_from([-1, 1]))
def test_synergistic_vs_never_enters_the_obstacle(oy: float, r: float, ox: float,
                                                  nominal: str, l1: int) -> None:
    vs = SynergisticVS(THESIS, [Obstacle(ox, oy, r)], (0.0, 0.0), nominal,
                       initial_logic=(0, l1))
    res = run_alone(vs, 0.1, 2000.0)
    assert res.df["clearance"].min() >= -1e-6


@PROP
@given(oy=st.floats(-60, 60), r=st.floats(30, 150), ox=st.floats(900, 1500),
       nominal=st.sampled_from(["los", "heading"]), l=st.sampled_from([-1, 1]))
def test_modified_obstacle_vs_never_enters_the_obstacle(oy: float, r: float, ox: float,
                                                        nominal: str, l: int) -> None:
    vs = ModifiedObstacleVS(THESIS, [Obstacle(ox, oy, r)], (0.0, 0.0), nominal,
                            initial_logic=l)
    res = run_alone(vs, 0.1, 2000.0)
    assert res.df["clearance"].min() >= -1e-6


# ------------------------------------------------------------------ stagnation
def test_particle_on_the_axis_stagnates_at_the_boundary() -> None:
    res = run_alone(ParticleVS(THESIS, OBS, (0.0, 0.0)), 0.1, 3000.0)
    assert res.stop_reason == "stagnation"
    last = res.df.iloc[-1]
    assert last["x"] == pytest.approx(900.0, abs=0.5) and abs(last["y"]) < 1e-9
    assert math.hypot(last["U1"], last["U2"]) < 1e-4  # U -> 0
    assert res.df["clearance"].min() >= 0.0


def test_particle_two_metres_off_the_axis_passes() -> None:
    path = Path((0.0, 2.0), (2500.0, 2.0))
    res = run_alone(ParticleVS(path, OBS, (0.0, 2.0)), 0.1, 3000.0)
    assert res.stop_reason == "end_of_path"
    assert res.df["y"].max() > 100.0  # around the east side
    assert res.df["clearance"].min() >= 0.0


# ------------------------------------------------------------------ hysteresis, symmetry
def _max_jumps_in_window(jump_times: list[float], window: float = 10.0) -> int:
    return max((sum(1 for u in jump_times if t <= u < t + window) for t in jump_times),
               default=0)


@pytest.mark.parametrize("cls", [SynergisticVS, ModifiedObstacleVS])
@pytest.mark.parametrize("nominal", ["los", "heading"])
def test_no_logic_chattering_on_the_thesis_cases(cls: type, nominal: str) -> None:
    vs = cls(THESIS, OBS, (0.0, 0.0), nominal)
    res = run_alone(vs, 0.1)
    assert res.stop_reason == "end_of_path"
    assert _max_jumps_in_window(vs.jump_times) <= 1
    assert res.df["jumps"].iloc[-1] == len(vs.jump_times)


@pytest.mark.parametrize("make", [
    lambda o, s, m: ParticleVS(Path((0.0, s), (2500.0, s)), [o], (0.0, s)),
    lambda o, s, m: SynergisticVS(THESIS, [o], (0.0, s), "los", initial_logic=(0, m)),
    lambda o, s, m: ModifiedObstacleVS(THESIS, [o], (0.0, s), "heading", initial_logic=m),
    lambda o, s, m: PotentialVS(Path((2500.0, s), (0.0, 0.0)), [o], initial_logic=m),
], ids=["particle", "synergistic", "modified", "potential"])
def test_mirroring_obstacle_and_start_mirrors_the_vs_path(make) -> None:
    h = 0.01 if isinstance(make(Obstacle(1000, 1, 100), 0.0, 1), PotentialVS) else 0.1
    a = run_alone(make(Obstacle(1000.0, 30.0, 100.0), 3.0, 1), h, 1500.0)
    b = run_alone(make(Obstacle(1000.0, -30.0, 100.0), -3.0, -1), h, 1500.0)
    assert len(a.df) == len(b.df)
    assert np.allclose(a.df["x"], b.df["x"], atol=1e-8)
    assert np.allclose(a.df["y"], -b.df["y"], atol=1e-8)
    assert np.ptp(a.df["y"]) > 10.0  # it did swerve


def test_the_potential_vs_descends_the_tested_potential_with_two_obstacles() -> None:
    """q_dot of the potential VS is -grad P_m, P_m = 1/2|q - goal|^2 + sum_i B(d_m,i)
    (docs/equations.md §3d), checked against central differences of barriers.potential."""
    from guidance import barriers
    from guidance.path import Path as GPath
    from guidance.potential import PotentialVS
    from guidance.vessels import Obstacle

    obs = [Obstacle(1000.0, 0.0, 100.0), Obstacle(1500.0, 150.0, 60.0)]
    q0 = (1260.0, 120.0)
    vs = PotentialVS(GPath((2500.0, 0.0), (0.0, 0.0)), obs, start=q0)
    vs.setup(0.0)
    qd = (vs.get("x_dot"), vs.get("y_dot"))
    circles = [(vs._pm(i), o.r + vs.sigmas[i], vs.d_lims[i]) for i, o in enumerate(obs)]

    def P(x: float, y: float) -> float:
        return 0.5 * (x * x + y * y) + sum(
            barriers.potential((x, y), (0.0, 0.0), pm, rm, dl) - 0.5 * (x * x + y * y)
            for pm, rm, dl in circles)

    e = 1e-4
    gx = (P(q0[0] + e, q0[1]) - P(q0[0] - e, q0[1])) / (2 * e)
    gy = (P(q0[0], q0[1] + e) - P(q0[0], q0[1] - e)) / (2 * e)
    assert any(barriers.log_barrier(math.hypot(q0[0] - pm[0], q0[1] - pm[1]) - rm, dl)[0] > 0
               for pm, rm, dl in circles)  # a barrier term is active here
    assert qd == pytest.approx((-gx, -gy), rel=1e-6, abs=1e-6)
