"""Tracking (issue 5): LOS signs and rates, Lyapunov decrease, current, gain checks — in
closed loop with the plant FMU through the master."""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import numpy as np
import pytest

from cosim.execution import Execution
from guidance.loop import ship_loop
from guidance.params import U_D
from guidance.path import Path
from guidance.plant import ShipPlant
from guidance.tracking import (
    BacksteppingController,
    ControllerParams,
    GainError,
    LOSGuidance,
    los,
    los_vectors,
)
from guidance.vessels import Obstacle, SynergisticVS, stop_conditions

THESIS = Path((0.0, 0.0), (2500.0, 0.0))
OBS = [Obstacle(1000.0, 0.0, 100.0)]
FAR = [Obstacle(50_000.0, 50_000.0, 10.0)]
REC = {"os_x": "plant.x", "os_y": "plant.y", "os_psi": "plant.psi", "os_u": "plant.u",
       "os_v": "plant.v", "os_r": "plant.r", "x_e": "los.x_e", "y_e": "los.y_e",
       "chi_d": "los.chi_d", "chi_d_dot": "los.chi_d_dot", "chi_d_ddot": "los.chi_d_ddot",
       "V2": "ctrl.V2", "tau_N": "plant.N", "omega": "vs.omega", "vs_x": "vs.x"}


def run_loop(fmu: FsPath, vs, start: dict, t_end: float,
             params: ControllerParams | None = None, h: float = 0.1):
    plant = ShipPlant(fmu, start={"h_int": h} | start)
    sys_ = ship_loop(vs, plant, LOSGuidance(), BacksteppingController(params))
    return Execution(sys_, h, record=REC, stop=stop_conditions(vs)).run(t_end)


def test_os_to_starboard_gets_a_port_turning_course_and_along_track_comes_first() -> None:
    # VS at the origin heading north; OS 20 m east (starboard) and 50 m ahead
    x_e, y_e, chi, _, _ = los((50.0, 20.0), (2.0, 0.0), (0, 0), (0.0, 0.0), (2.0, 0.0), (0, 0),
                              (1.0, 0.0), 0.0, 100.0)
    assert (x_e, y_e) == (50.0, 20.0)
    assert chi == pytest.approx(-math.atan(20.0 / 100.0))  # towards port (west)
    # the same with the VS heading east: starboard is then south
    x_e, y_e, chi, _, _ = los((0.0, 50.0), (0, 0), (0, 0), (20.0, 0.0), (0, 0), (0, 0),
                              (0.0, 1.0), 0.0, 100.0)
    assert (x_e, y_e) == (pytest.approx(50.0), pytest.approx(20.0))
    assert chi == pytest.approx(math.pi / 2 - math.atan(0.2))


def test_los_vectors_point_along_the_desired_course() -> None:
    for psi, y_e in ((0.0, 20.0), (1.0, -35.0), (-2.5, 0.0)):
        Z = (math.cos(psi), math.sin(psi))
        p = (y_e * -Z[1], y_e * Z[0])  # the OS y_e to starboard of a VS at the origin
        _, ye, chi, _, _ = los(p, (0, 0), (0, 0), (0.0, 0.0), (0, 0), (0, 0), Z, 0.0, 100.0)
        assert ye == pytest.approx(y_e)
        (a, b), (d1, d2) = los_vectors(ye, Z, 100.0)
        assert math.hypot(a, b) == pytest.approx(1.0) and math.hypot(d1, d2) == pytest.approx(1)
        assert math.atan2(d2, d1) == pytest.approx(chi)  # chi_d = atan2(Z_d2, Z_d1) (6.17)


def test_analytic_course_rates_match_finite_differences_on_smooth_motion() -> None:
    """A VS turning at a constant rate and an OS on a smooth curve: every rate is exact."""
    w, ud, D = 0.01, 2.3, 100.0

    def state(t: float):
        th = w * t
        q = (ud / w * math.sin(th), ud / w * (1 - math.cos(th)))
        qd = (ud * math.cos(th), ud * math.sin(th))
        qdd = (-ud * w * math.sin(th), ud * w * math.cos(th))
        Z = (math.cos(th), math.sin(th))
        p = (q[0] + 30 * math.sin(0.05 * t), q[1] + 40 * math.cos(0.03 * t) - 10)
        pd = (qd[0] + 1.5 * math.cos(0.05 * t), qd[1] - 1.2 * math.sin(0.03 * t))
        pdd = (qdd[0] - 0.075 * math.sin(0.05 * t), qdd[1] - 0.036 * math.cos(0.03 * t))
        return los(p, pd, pdd, q, qd, qdd, Z, w, D)

    eps = 1e-3
    for t in np.linspace(0.0, 600.0, 61):
        _, _, c0, cd, cdd = state(t)
        cp, cm = state(t + eps), state(t - eps)
        fd = math.remainder(cp[2] - cm[2], 2 * math.pi) / (2 * eps)
        assert cd == pytest.approx(fd, rel=1e-6, abs=1e-9)
        assert cdd == pytest.approx((cp[3] - cm[3]) / (2 * eps), rel=1e-5, abs=1e-9)


def test_course_rates_match_finite_differences_along_a_recorded_run(fmu2: FsPath) -> None:
    vs = SynergisticVS(THESIS, OBS, (0.0, 0.0), "los")
    res = run_loop(fmu2, vs, {"u0": U_D, "U_c": 1.0, "beta_c": math.pi / 4}, 800.0)
    df = res.df
    h = 0.1
    chi = np.unwrap(df["chi_d"].to_numpy())
    fd = (chi[2:] - chi[:-2]) / (2 * h)
    ana = df["chi_d_dot"].to_numpy()[1:-1]
    scale = np.max(np.abs(ana))
    assert scale > 1e-3  # the manoeuvre happened
    # the VS heading rate is held over each step: the difference is O(h) of its jumps
    assert np.max(np.abs(fd - ana)) < 0.05 * scale
    assert np.sqrt(np.mean((fd - ana) ** 2)) < 0.005 * scale
    # chi_d_ddot: within a stretch where omega is constant, against the difference of chi_d_dot
    om = df["omega"].to_numpy()
    cdd = df["chi_d_ddot"].to_numpy()
    cd = df["chi_d_dot"].to_numpy()
    steady = [k for k in range(2, len(om) - 2) if np.ptp(om[k - 2:k + 3]) < 1e-12]
    assert len(steady) > 1000
    fd2 = np.array([(cd[k + 1] - cd[k - 1]) / (2 * h) for k in steady])
    ana2 = cdd[steady]
    s2 = np.max(np.abs(ana2))
    assert np.sqrt(np.mean((fd2 - ana2) ** 2)) < 0.02 * s2
    # and no single-sample spikes in the yaw moment (1e8-1e9 N.m with differences,
    # docs/equations.md §5)
    tau = df["tau_N"].to_numpy()
    assert np.max(np.abs(np.diff(tau))) < 1e7  # an order below the spikes; 3e6 at t = 0.1 s


def test_lyapunov_function_decreases_on_the_design_model(fmu2: FsPath) -> None:
    rng = np.random.default_rng(11)
    params = ControllerParams(K_I=(0.0, 0.0, 0.0))
    for _ in range(3):
        start = {"coriolis": 0, "quadratic_damping": 0, "U_c": 0.0,
                 "x0": rng.uniform(-40, 40), "y0": rng.uniform(-40, 40),
                 "psi0": rng.uniform(-0.5, 0.5), "u0": rng.uniform(0.5, 4.0),
                 "v0": rng.uniform(-0.5, 0.5), "r0": rng.uniform(-0.01, 0.01)}
        vs = SynergisticVS(THESIS, FAR, (0.0, 0.0), "heading")
        df = run_loop(fmu2, vs, start, 900.0, params).df
        V = df["V2"].to_numpy()
        assert V[0] > 1e3
        stop = np.argmax(V < 1e-6 * V[0]) or len(V)
        # from the first step on: at t0 the LOS has no OS acceleration yet (it is the mean over
        # the last step), so chi_d_ddot misses that term once and V2 may rise by < 1 %
        assert V[1] < 1.01 * V[0]
        assert np.all(np.diff(V[1:stop]) <= 1e-9 * V[0])
        assert abs(df["x_e"].iloc[-1]) < 1e-2 and abs(df["y_e"].iloc[-1]) < 1e-2


def test_straight_line_with_current_converges_and_crabs(fmu2: FsPath) -> None:
    vs = SynergisticVS(Path((0.0, 0.0), (6000.0, 0.0)), FAR, (0.0, 0.0), "los")
    df = run_loop(fmu2, vs, {"u0": U_D, "U_c": 1.0, "beta_c": math.pi / 4}, 2000.0).df
    tail = df.iloc[-2000:]
    assert tail["y_e"].abs().max() < 0.1
    assert abs(df["y_e"].iloc[-1]) < abs(df["y_e"].iloc[-2000])  # still converging
    crab = np.arctan2(tail["os_v"], tail["os_u"])
    offset = tail["os_psi"] - tail["chi_d"]
    assert np.max(np.abs(offset + crab)) < 2e-3  # heading offset = minus the crab angle
    assert offset.abs().min() > 0.03  # and it is a real offset (0.068 rad here)


def test_k2_is_checked_positive_definite() -> None:
    p = ControllerParams()
    assert p.K2 == pytest.approx((2.75e5, 8.0e5, 6.58e7), rel=2e-3)
    with pytest.raises(GainError) as e:
        ControllerParams(T2=(15.0, 5.0, 20.0))
    assert str(e.value) == ("K2 = M T2^-1 - D_l is not positive definite: K2[3,3] = "
                            "M[3]/T2[3] - D_l[3] = 4.0625e+09/20 - 2.72708e+08 = -6.95827e+07 "
                            "<= 0 (shorten T2[3])")


@pytest.mark.parametrize(("kw", "message"), [
    ({"T1": (30.0, 0.0, 15.0)}, "T1[2] = 0 must be positive"),
    ({"K_I": (0.0, -1.0, 0.0)}, "K_I[2] = -1 must be non-negative"),
    ({"M": (1.0, 2.0)}, "M must have 3 diagonal entries, not 2"),
    ({"D_l": (1.0, math.nan, 1.0)}, "D_l[2] = nan is not finite"),
])
def test_bad_controller_configuration_names_the_entry(kw: dict, message: str) -> None:
    with pytest.raises(GainError) as e:
        ControllerParams(**kw)
    assert str(e.value) == message
