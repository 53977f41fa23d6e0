"""The adapters between logical ports and real vessels (issue 13, ``docs/ports.md``
"Allocation and adapters"): frames, velocity from pose, linear and azimuth allocation, and a
thruster ship driven through the port map's ``[allocation]``."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.adapters import (
    AzimuthAllocation,
    LinearAllocation,
    VelocityFromPose,
    allocate_azimuth,
    azimuth_configuration,
    body_to_ned,
    ned_to_body,
)
from scenarios.cli import main

finite = st.floats(-1e6, 1e6)
angle = st.floats(-10.0, 10.0)


@given(finite, finite, angle)
def test_body_and_ned_are_inverse_rotations(X: float, Y: float, psi: float) -> None:
    n, e = body_to_ned(X, Y, psi)
    assert math.hypot(n, e) == pytest.approx(math.hypot(X, Y), rel=1e-12, abs=1e-6)
    back = ned_to_body(n, e, psi)
    assert back == pytest.approx((X, Y), rel=1e-12, abs=1e-6)
    # heading north, the body's forward is north; heading east, forward is east
    assert body_to_ned(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, 1.0), abs=1e-15)


@given(st.floats(-5, 5), st.floats(-5, 5), angle, st.floats(0.01, 1.0))
def test_velocity_from_pose_recovers_a_straight_motion(u: float, v: float, psi: float,
                                                       h: float) -> None:
    """A ship moving straight at body velocity ``(u, v)``, heading held: the backward
    difference of its pose is its velocity, and ``r = 0``."""
    s = VelocityFromPose()
    s.setup(0.0)
    n, e = body_to_ned(u, v, psi)
    for k in range(3):
        s.set_many({"x": 10 + n * k * h, "y": -5 + e * k * h, "psi": psi})
        s.do_step(k * h, h)
    assert [s.get(k) for k in ("u", "v", "r")] == pytest.approx([u, v, 0.0], abs=1e-8)


def test_a_linear_allocation_slave_is_its_matrix() -> None:
    A = [[0.5, 0.0, 0.2], [0.5, 0.0, -0.2], [0.0, 1.0, 0.0]]
    s = LinearAllocation(["T1", "T2", "T3"], A, [1.0, 0.0, -1.0])
    s.setup(0.0)
    s.set_many({"X": 100.0, "Y": -20.0, "N": 50.0})
    s.publish(0.0)
    assert [s.get(k) for k in ("T1", "T2", "T3")] == pytest.approx([61.0, 40.0, -21.0])
    with pytest.raises(ValueError, match="must be 2 x 3"):
        LinearAllocation(["a", "b"], A)


POSITIONS = [(-40.0, -5.0), (-40.0, 5.0), (35.0, 0.0)]


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-5e7, 5e7)))
def test_azimuth_allocation_without_limits_is_the_least_norm_exact_solution(
        tau: tuple[float, float, float]) -> None:
    """``B f = tau`` exactly (to rounding), and no other solution is shorter: ``f`` lies in
    the row space of ``B`` (orthogonal to its null space)."""
    B = azimuth_configuration(POSITIONS)
    f = allocate_azimuth(tau, POSITIONS)
    np.testing.assert_allclose(B @ f, tau, rtol=1e-9, atol=1e-6 * (1 + max(map(abs, tau))))
    null = np.linalg.svd(B)[2][3:]
    assert np.abs(null @ f).max() <= 1e-9 * (1 + np.abs(f).max())


@settings(max_examples=60, deadline=None)
@given(st.tuples(st.floats(-4e5, 4e5), st.floats(-4e5, 4e5), st.floats(-2e7, 2e7)),
       st.lists(st.floats(5e4, 3e5), min_size=3, max_size=3))
def test_azimuth_allocation_under_limits_is_the_nearest_force_they_allow(
        tau: tuple[float, float, float], limits: list[float]) -> None:
    """Under limits every thruster stays within its own, the force delivered is at least as
    near ``tau`` as the unlimited solution clipped thruster by thruster, and as near as the
    optimum of the same convex problem solved by Clarabel (to a thousandth of ``|tau|``)."""
    import cvxpy as cp

    B = azimuth_configuration(POSITIONS)
    w = np.array([1.0, 1.0, 1.0 / 40.0])
    f = allocate_azimuth(tau, POSITIONS, limits, weights=w)
    mag = np.hypot(f[0::2], f[1::2])
    assert (mag <= np.asarray(limits) * (1 + 1e-9)).all()
    free = allocate_azimuth(tau, POSITIONS)
    fm = np.hypot(free[0::2], free[1::2])
    clip = free * np.repeat(np.minimum(1.0, np.asarray(limits) / np.maximum(fm, 1e-300)), 2)
    miss = np.linalg.norm(w * (B @ f - tau))
    assert miss <= np.linalg.norm(w * (B @ clip - tau)) * (1 + 1e-9) + 1e-6
    x = cp.Variable(6)  # in 1e5 N, numbers of order one for the solver
    k = 1e5
    cons = [cp.norm(x[2 * i:2 * i + 2]) <= limits[i] / k for i in range(3)]
    cp.Problem(cp.Minimize(cp.sum_squares(cp.multiply(w, B @ x - np.asarray(tau) / k))),
               cons).solve(solver=cp.CLARABEL)
    assert x.value is not None
    best = np.linalg.norm(w * (B @ (k * x.value) - tau))
    assert miss <= best + 1e-3 * (1 + np.linalg.norm(w * np.asarray(tau)))


def test_the_azimuth_slave_gives_thrust_and_direction() -> None:
    s = AzimuthAllocation(POSITIONS)
    s.setup(0.0)
    s.set_many({"X": 3e5, "Y": 0.0, "N": 0.0})
    s.publish(0.0)
    T = [s.get(f"T{i}") for i in (1, 2, 3)]
    assert sum(T) == pytest.approx(3e5) and all(
        abs(s.get(f"alpha{i}")) < 1e-12 for i in (1, 2, 3))


HEADER = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
          "obstacle_r,dt,t_end\n")
ROW = "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,0.1,300\n"


def test_a_thruster_ship_alone_driven_through_its_allocation_matrix(
        tmp_path: Path, two_fmus: tuple[Path, Path]) -> None:
    """The thruster ship without an allocation FMU: ``[allocation]`` holds the inverse of
    its layout (``l_main = 3 m``, ``l_bow = 45 m``, set in ``[start]``), and the case runs as
    it does with the project's one FMU."""
    ship = tmp_path / "ThrusterShip.fmu"
    shutil.copy(two_fmus[1], ship)
    lm, lb = 3.0, 45.0
    # T1 = X/2 + (N - lb Y)/(2 lm), T2 = X/2 - (N - lb Y)/(2 lm), T3 = Y
    rows = [[0.5, -lb / (2 * lm), 1 / (2 * lm)], [0.5, lb / (2 * lm), -1 / (2 * lm)],
            [0.0, 1.0, 0.0]]
    (tmp_path / "m.toml").write_text(f"""[allocation]
inputs = ["T[1]", "T[2]", "T[3]"]
matrix = {rows!r}
[pose]
x = "x"
y = "y"
psi = "psi"
[velocity]
u = "u"
v = "v"
r = "r"
[initial]
x = "x0"
y = "y0"
psi = "psi0"
u = "u0"
[environment]
current_speed = "U_c"
current_direction = "beta_c"
[start]
l_main = {lm}
l_bow = {lb}
[options]
feedthrough = false
""", encoding="utf-8")
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ROW)
    dfs = []
    for extra in ([], ["--ship", str(ship), "--ports", str(tmp_path / "m.toml")]):
        out = tmp_path / f"o{len(extra)}"
        assert main(["run", str(csv), "--out", str(out), "--no-progress", "--outputs",
                     "parquet", *extra]) == 0
        dfs.append(pd.read_parquet(out / "a" / "timeseries.parquet"))
    one, alloc = dfs
    for c in ("os_x", "os_y", "os_psi", "tau_N"):
        span = float(np.ptp(one[c]))
        assert np.max(np.abs(alloc[c].to_numpy() - one[c].to_numpy())) < 1e-6 * span, c
