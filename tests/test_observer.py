"""The velocity observer of a pose-only ship (``[observer]``, docs/ports.md; docs/equations.md
§16): the steady-state gain against the Riccati recursion iterated by hand, the filter against
an analytic motion measured through noise, the port map's errors, and the closed loop on a
ship FMU whose position sensor is noisy (the backward difference against the filter)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from guidance.adapters import velocity_from_pose
from guidance.observer import ObserverSpec, PoseKalman, steady_gain
from guidance.ports import PortMap, PortMapError
from tests.test_hardening import one_error_line, run_cli

H = 0.1


@pytest.mark.parametrize("pose_sd, acc_sd", [(0.01, 0.02), (1e-4, 0.05), (0.5, 1e-3)])
def test_the_steady_gain_is_the_limit_of_the_riccati_recursion(pose_sd: float,
                                                                acc_sd: float) -> None:
    F = np.array([[1.0, H], [0.0, 1.0]])
    G = np.array([[H * H / 2], [H]])
    Q, R = acc_sd**2 * G @ G.T, pose_sd**2
    P = np.eye(2)
    for _ in range(200_000):  # predict, then correct, until nothing changes
        K = P[:, :1] / (P[0, 0] + R)
        Pn = F @ ((np.eye(2) - K @ np.array([[1.0, 0.0]])) @ P) @ F.T + Q
        if np.allclose(Pn, P, rtol=1e-14, atol=0.0):
            break
        P = Pn
    K = P[:, 0] / (P[0, 0] + R)
    assert steady_gain(H, pose_sd, acc_sd) == pytest.approx((K[0], K[1]), rel=1e-7)


def _turn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A ship turning at a constant rate and speed, crabbing a little: its pose, and its
    body velocity by hand (u = U cos(beta), v = U sin(beta), r = omega)."""
    U, omega, beta, R = 4.0, 0.01, 0.05, 400.0
    chi = omega * t
    psi = chi - beta
    x, y = R * np.sin(chi), R * (1 - np.cos(chi))
    nu = np.column_stack([np.full_like(t, U * math.cos(beta)),
                          np.full_like(t, U * math.sin(beta)), np.full_like(t, omega)])
    assert abs(R * omega - U) < 1e-12
    return np.column_stack([x, y, np.remainder(psi + math.pi, 2 * math.pi) - math.pi]), nu


@pytest.mark.parametrize("sd", [0.0, 0.01, 0.05])
def test_the_filter_recovers_a_turn_measured_through_noise(sd: float) -> None:
    """The body velocity of a steady turn (analytic) from its pose with white noise of
    ``sd`` metres (and sd/100 rad): after a minute the filter's error is a small fraction of
    the backward difference's, and below 1 cm/s (noise-free: 1 mm/s) in u and v."""
    t = np.arange(0.0, 900.0, H)
    pose, nu = _turn(t)
    rng = np.random.default_rng(3)
    meas = pose + rng.normal(size=pose.shape) * np.array([sd, sd, sd / 100])
    kf = PoseKalman(ObserverSpec("kalman", (max(sd, 1e-3),) * 2 + (max(sd, 1e-3) / 100,)))
    kf.reset(meas[0], (0.0, 0.0, 0.0))  # the start velocity unknown
    est = np.array([kf.update(meas[k], (0.0, 0.0, 0.0), H) for k in range(1, len(t))])
    bwd = np.array([velocity_from_pose(meas[k - 1], meas[k], H) for k in range(1, len(t))])
    late = t[1:] > 60.0
    e_kf = np.sqrt(((est - nu[1:])[late] ** 2).mean(axis=0))
    e_bd = np.sqrt(((bwd - nu[1:])[late] ** 2).mean(axis=0))
    assert max(e_kf[:2]) < (1e-3 if sd == 0 else 1e-2), e_kf
    if sd > 0:
        assert (e_kf < 0.1 * e_bd).all(), (e_kf, e_bd)


def _map(**extra: str) -> dict:
    m: dict = {"forces": {"X": "X", "Y": "Y", "N": "N"},
               "pose": {"x": "x_meas", "y": "y_meas", "psi": "psi_meas"}}
    m.update(extra)
    return m


@pytest.mark.parametrize("section, message", [
    ({"kind": "ekf"}, "[observer] kind = 'ekf': one of 'backward', 'kalman'"),
    ({"kind": "kalman", "pose_noise": [0.01, 0.0, 1e-4]},
     "[observer] pose_noise = [0.01, 0.0, 0.0001]: three finite numbers > 0 (standard "
     "deviations of x, y, psi or surge, sway, yaw)"),
    ({"kind": "kalman", "acceleration_noise": [1, 2]},
     "[observer] acceleration_noise = [1, 2]: three finite numbers > 0"),
    ({"kind": "kalman", "gain": 3}, "[observer] unknown key 'gain' (keys: kind, pose_noise, "
     "acceleration_noise, use_design)"),
    ({"kind": "kalman", "use_design": 1}, "[observer] use_design = 1: true or false"),
    ({"kind": "kalman", "use_design": True}, "[observer] use_design = true needs the "
     "[design] model's M and D"),
    ("kalman", "[observer] must be a table (keys: kind, pose_noise, acceleration_noise, "
     "use_design)"),
])
def test_a_bad_observer_section_is_one_line_naming_the_key(section: object,
                                                           message: str) -> None:
    with pytest.raises(PortMapError) as e:
        PortMap.from_dict(_map(observer=section), "p.toml")
    assert str(e.value).startswith(f"p.toml: {message}")


def test_an_observer_beside_measured_velocities_is_refused() -> None:
    m = _map(observer={"kind": "kalman"}, velocity={"u": "u", "v": "v", "r": "r"})
    with pytest.raises(PortMapError) as e:
        PortMap.from_dict(m, "p.toml")
    assert str(e.value) == ("p.toml: [observer] estimates the velocity of a ship without "
                            "[velocity]; this port map has one (keep one)")


PORTS = """[forces]
X = "X"
Y = "Y"
N = "N"
[pose]
x = "x_meas"
y = "y_meas"
psi = "psi_meas"
[initial]
x = "x_start"
y = "y_start"
psi = "psi_start"
u = "u_start"
[start]
pose_noise = 0.02
heading_noise = 2e-4
seed = 7
[options]
feedthrough = false
[design]  # the ship's own model (the project's plant's mass and linear damping)
M = [5.25e6, 6.5e6, 4.0625e9]
D = [7.5e4, 5.0e5, 2.72707695624114e8]
"""
CASE = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
        "obstacle_r,dt,t_end,current_speed\n"
        "n,unicycle,modified_obstacle,los,0,0,2500,0,1000,40,100,0.1,900,0\n")


def test_on_a_noisy_ship_the_filter_calms_the_forces_and_still_tracks(
        tmp_path: Path, noisy_fmu: Path, capsys: pytest.CaptureFixture) -> None:
    """The same case on a ship whose position sensor has 2 cm of noise, through the CLI:
    with the backward difference the controller sees velocities ~0.3 m/s off and its forces
    chatter; with ``[observer] kind = "kalman"`` each force's total variation is a hundredth
    or less, at the cost of a little cross-track error (still below a metre)."""
    (tmp_path / "s.csv").write_text(CASE)
    rows = {}
    for kind in ("backward", "kalman"):
        pm = tmp_path / f"{kind}.toml"
        pm.write_text(PORTS + f'[observer]\nkind = "{kind}"\npose_noise = [0.02, 0.02, 2e-4]\n')
        out = tmp_path / kind
        code, _, err = run_cli(capsys, "run", str(tmp_path / "s.csv"), "--ship", str(noisy_fmu),
                               "--ports", str(pm), "--out", str(out), "--no-progress",
                               "--outputs", "parquet")
        assert code == 0, err
        rows[kind] = pd.read_csv(out / "summary.csv").iloc[0]
        assert rows[kind]["min_clearance_os"] > 0, kind
    b, k = rows["backward"], rows["kalman"]
    for c in ("tv_tau_X", "tv_tau_Y", "tv_tau_N"):  # measured: 190-590 times less
        assert k[c] <= 0.01 * b[c], (c, k[c], b[c])
    # the price, a little lag: measured 0.56 m against 0.44 m
    assert k["max_abs_y_e"] <= 1.5 * b["max_abs_y_e"] and k["max_abs_y_e"] < 1.0


def test_the_cli_names_the_port_map_of_a_bad_observer(tmp_path: Path, noisy_fmu: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "s.csv").write_text(CASE)
    pm = tmp_path / "p.toml"
    pm.write_text(PORTS + '[observer]\nkind = "luenberger"\n')
    code, _, err = run_cli(capsys, "run", str(tmp_path / "s.csv"), "--ship", str(noisy_fmu),
                           "--ports", str(pm), "--out", str(tmp_path / "o"))
    assert code == 2 and not (tmp_path / "o").exists()
    assert one_error_line(err) == (f"{pm}: [observer] kind = 'luenberger': one of 'backward', "
                                   "'kalman'")


def test_the_design_model_helps_where_it_is_the_ship() -> None:
    """``use_design``: a ship that is exactly its design model ``M nu_dot = tau - D nu``
    (integrated at h/4, forces varying) measured through 5 cm of noise: the filter driven by
    the model's acceleration estimates u, v and r better than the one that only assumes a
    steady body velocity."""
    M, D = (5.25e6, 6.5e6, 4.06e9), (7.5e4, 5e5, 2.7e8)
    t = np.arange(0.0, 1200.0, H)
    tau = np.column_stack([3e5 + 2e5 * np.sin(0.01 * t), 1e5 * np.sin(0.02 * t),
                           2e7 * np.sin(0.005 * t)])
    s = np.array([0.0, 0.0, 0.0, 3.0, 0.0, 0.0])
    poses, nus = [], []
    for k in range(len(t)):
        poses.append(s[:3].copy())
        nus.append(s[3:].copy())
        for _ in range(4):  # Euler at h/4 with the step's force held
            x, y, psi, u, v, r = s
            c, sn = math.cos(psi), math.sin(psi)
            d = np.array([c * u - sn * v, sn * u + c * v, r,
                          *((tau[k] - np.array(D) * s[3:]) / np.array(M))])
            s = s + (H / 4) * d
    pose, nu = np.array(poses), np.array(nus)
    rng = np.random.default_rng(5)
    meas = pose + rng.normal(size=pose.shape) * np.array([0.05, 0.05, 5e-4])
    errs = []
    for use in (False, True):
        kf = PoseKalman(ObserverSpec("kalman", (0.05, 0.05, 5e-4), use_design=use),
                        {"M": M, "D": D})
        kf.reset(meas[0], nu[0])
        est = np.array([kf.update(meas[k], tau[k - 1], H) for k in range(1, len(t))])
        errs.append(np.sqrt(((est - nu[1:]) ** 2).mean(axis=0)))
    assert (errs[1] < errs[0]).all(), errs
