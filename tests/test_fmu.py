"""The plant FMU (docs/equations.md §1): against the Python oracle, physics, standard
compliance, errors."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmus import model, oracle
from fmus.build import build_fmu
from tests.fmu_raw import RawFMU

STATE_PARAMS = ("x0", "y0", "psi0", "u0", "v0", "r0")
ALL_OUT = [v.name for v in model.OUTPUTS]


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmu_path(request: pytest.FixtureRequest, fmu2: Path, fmu3: Path) -> Path:
    return fmu2 if request.param == 2 else fmu3


def _random_state(rng: np.random.Generator) -> list[float]:
    return [rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-4, 4),
            rng.uniform(-3, 6), rng.uniform(-2, 2), rng.uniform(-0.05, 0.05)]


def _random_tau(rng: np.random.Generator) -> list[float]:
    return [rng.uniform(-5e5, 5e5), rng.uniform(-2e5, 2e5), rng.uniform(-5e7, 5e7)]


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300) if b != 0 else abs(a)


@pytest.mark.parametrize("integrator", [0, 1], ids=["rk4", "euler"])
def test_single_steps_match_oracle(fmu_path: Path, integrator: int) -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        s = _random_state(rng)
        tau = _random_tau(rng)
        h = float(rng.choice([0.01, 0.1, 0.5]))
        p = {"integrator": integrator, "h_int": float(rng.choice([h, h / 3, 0.04])),
             "U_c": float(rng.uniform(0, 2)), "beta_c": float(rng.uniform(-3, 3)),
             "coriolis": int(rng.integers(0, 2)), "quadratic_damping": int(rng.integers(0, 2))}
        f = RawFMU(fmu_path)
        try:
            f.init(p | dict(zip(STATE_PARAMS, s)))
            f.set(dict(zip(("tau_X", "tau_Y", "tau_N"), tau)))
            before = f.get(ALL_OUT)
            want = oracle.outputs(s, tau, p)
            for n, got in zip(ALL_OUT, before):
                assert _rel(got, want[n]) < 1e-10, n
            f.step(0.0, h)
            got = f.get(list(model.STATES))
            want_s = oracle.step(s, tau, h, p)
            for n, a, b in zip(model.STATES, got, want_s):
                assert _rel(a, b) < 1e-10, (n, a, b)
        finally:
            f.close()


@pytest.mark.parametrize("integrator", [0, 1], ids=["rk4", "euler"])
def test_thousand_steps_random_tau_match_oracle(fmu_path: Path, integrator: int) -> None:
    rng = np.random.default_rng(7)
    p = {"integrator": integrator, "U_c": 1.0, "beta_c": math.pi / 4, "h_int": 0.05}
    s = [0.0, 0.0, 0.3, 2.0, 0.1, 0.001]
    f = RawFMU(fmu_path)
    try:
        f.init(p | dict(zip(STATE_PARAMS, s)))
        h = 0.1
        for k in range(1000):
            tau = _random_tau(rng)
            f.set(dict(zip(("tau_X", "tau_Y", "tau_N"), tau)))
            f.step(k * h, h)
            s = list(oracle.step(s, tau, h, p))
        got = f.get(list(model.STATES))
        for n, a, b in zip(model.STATES, got, s):
            assert _rel(a, b) < 1e-10, (n, a, b)
    finally:
        f.close()


def test_equations_are_shared_and_in_the_common_subset() -> None:
    model.check_expressions()
    src = (Path(model.__file__).parent / "generate.py").read_text()
    assert "EQUATIONS" in src  # the C generator renders model.EQUATIONS, not its own copy
    bad = model.EQUATIONS
    try:
        model.EQUATIONS = (*bad, ("w", "u ** 2"))  # type: ignore[misc]
        with pytest.raises(ValueError, match="'w': Pow is not C and Python"):
            model.check_expressions()
    finally:
        model.EQUATIONS = bad  # type: ignore[misc]


# ------------------------------------------------------------------ physics, not the oracle
def test_coriolis_and_munk_do_no_work(fmu_path: Path) -> None:
    """nu^T (C_rb(nu) nu + C_a(nu_r) nu_r) = 0: with no damping, current or force,
    nu^T M nu_dot = 0 at any state, read from the FMU's own accelerations."""
    rng = np.random.default_rng(3)
    zero_d = {k: 0.0 for k in ("d11", "d22", "d33", "d11q", "d22q", "d33q")}
    M = np.array([model.MASS + model.A11, model.MASS + model.A22, model.IZ + model.A33])
    for _ in range(10):
        s = _random_state(rng)
        f = RawFMU(fmu_path)
        try:
            f.init(zero_d | dict(zip(STATE_PARAMS, s)))
            ud, vd, rd = f.get(["u_dot", "v_dot", "r_dot"])
            nu = np.array(s[3:])
            power = float(nu @ (M * np.array([ud, vd, rd])))
            scale = float(np.abs(nu) @ (M * np.abs([ud, vd, rd]))) + 1e-12
            assert abs(power) / scale < 1e-12
            assert abs(ud) + abs(vd) + abs(rd) > 0  # the terms are there
        finally:
            f.close()


def test_kinetic_energy_is_conserved_without_damping(fmu_path: Path) -> None:
    zero_d = {k: 0.0 for k in ("d11", "d22", "d33", "d11q", "d22q", "d33q")}
    s = [0, 0, 0, 3.0, 1.0, 0.02]
    M = np.array([model.MASS + model.A11, model.MASS + model.A22, model.IZ + model.A33])
    f = RawFMU(fmu_path)
    try:
        f.init(zero_d | dict(zip(STATE_PARAMS, s)) | {"h_int": 0.01})
        e0 = 0.5 * float(np.array(s[3:]) ** 2 @ M)
        for k in range(2000):
            f.step(k * 0.1, 0.1)
        nu = np.array(f.get(["u", "v", "r"]))
        assert abs(0.5 * float(nu**2 @ M) - e0) / e0 < 1e-8
        assert abs(nu[0] - 3.0) > 1e-3  # energy moved between the axes: the terms acted
    finally:
        f.close()


def test_drifts_with_the_current_exactly(fmu_path: Path) -> None:
    Uc, beta, psi = 1.0, math.pi / 4, 0.6
    s = [10.0, -20.0, psi, Uc * math.cos(beta - psi), Uc * math.sin(beta - psi), 0.0]
    f = RawFMU(fmu_path)
    try:
        f.init({"U_c": Uc, "beta_c": beta} | dict(zip(STATE_PARAMS, s)))
        for k in range(1000):
            f.step(k * 0.1, 0.1)
        x, y, p, u, v, r = f.get(list(model.STATES))
        t = 100.0
        assert x == pytest.approx(10.0 + Uc * math.cos(beta) * t, abs=1e-9)
        assert y == pytest.approx(-20.0 + Uc * math.sin(beta) * t, abs=1e-9)
        assert (p, r) == (pytest.approx(psi, abs=1e-14), pytest.approx(0.0, abs=1e-14))
        assert (u, v) == (pytest.approx(s[3], abs=1e-12), pytest.approx(s[4], abs=1e-12))
    finally:
        f.close()


@pytest.mark.parametrize("X", [1e4, 2e5, 1e6])
def test_constant_surge_force_gives_the_steady_speed(fmu_path: Path, X: float) -> None:
    d11, d11q = model.D11, model.D11Q
    u_ss = (-d11 + math.sqrt(d11**2 + 4 * d11q * X)) / (2 * d11q)  # X = d11 u + d11q u|u|
    f = RawFMU(fmu_path)
    try:
        f.init()
        f.set({"tau_X": X})
        for k in range(600):
            f.step(k * 5.0, 5.0)  # sub-stepped at h_int = 0.1
        u, v, r = f.get(["u", "v", "r"])
        assert u == pytest.approx(u_ss, rel=1e-9)
        assert (v, r) == (0.0, 0.0)
    finally:
        f.close()


def test_critical_speed_from_the_default_parameters() -> None:
    assert model.u_crit() == pytest.approx(4.55826, abs=5e-6)
    M = (model.MASS + model.A11, model.MASS + model.A22, model.IZ + model.A33)
    assert M == pytest.approx((5.25e6, 6.5e6, 4.0625e9))
    D = (model.D11, model.D22, model.D33)
    # docs/equations.md rounds to 6 digits
    assert D == pytest.approx((7.5e4, 5.0e5, 2.72708e8), rel=2e-6)


def test_default_internal_step_is_the_communication_step(fmu_path: Path) -> None:
    s = [0, 0, 0.2, 2.0, 0.3, 0.01]
    f = RawFMU(fmu_path)
    try:
        f.init(dict(zip(STATE_PARAMS, s)))
        f.set({"tau_N": 1e6})
        f.step(0.0, 0.7)  # one RK4 step of 0.7 s, whatever the step
        want = oracle.step(s, (0.0, 0.0, 1e6), 0.7, {"h_int": 0.7})
        assert f.get(list(model.STATES)) == pytest.approx(want, rel=1e-13)
    finally:
        f.close()


def test_substeps_equal_repeated_small_steps(fmu_path: Path) -> None:
    s = [0, 0, 0.2, 2.0, 0.3, 0.01]
    a, b = RawFMU(fmu_path, "a"), RawFMU(fmu_path, "b")
    try:
        a.init(dict(zip(STATE_PARAMS, s)) | {"h_int": 0.025})
        b.init(dict(zip(STATE_PARAMS, s)) | {"h_int": 0.025})
        for f in (a, b):
            f.set({"tau_X": 1e5, "tau_N": 1e6})
        a.step(0.0, 0.1)
        for k in range(4):
            b.step(k * 0.025, 0.025)
        assert a.get(list(model.STATES)) == pytest.approx(b.get(list(model.STATES)), rel=1e-13)
    finally:
        a.close()
        b.close()


# ------------------------------------------------------------------ standard compliance
def test_fmpy_validation_reports_no_problem(fmu_path: Path, fmu1: Path) -> None:
    assert validate_fmu(str(fmu_path)) == []
    assert validate_fmu(str(fmu1)) == []  # and the FMI 1.0 Co-Simulation build


@pytest.mark.parametrize("version", [1, 2, 3])
def test_runs_under_simulate_fmu(version: int, fmu1: Path, fmu2: Path, fmu3: Path) -> None:
    fmu_path = {1: fmu1, 2: fmu2, 3: fmu3}[version]
    res = simulate_fmu(str(fmu_path), stop_time=20.0, output_interval=0.1,
                       start_values={"u0": 2.0, "tau_X": 4e5},  # 2e5 is steady at 2 m/s
                       output=["x", "u"])
    assert len(res) == 201
    assert res["x"][-1] > 40.0
    assert res["u"][-1] > 2.0


def test_archive_layout_and_reproducible_build(tmp_path: Path, fmu2: Path) -> None:
    again = build_fmu(tmp_path, 2)
    assert again.read_bytes() == fmu2.read_bytes()
    names = zipfile.ZipFile(fmu2).namelist()
    assert names == ["modelDescription.xml", "binaries/linux64/ShipPlant.so",
                     "sources/ShipPlant.c"]
    assert not list(tmp_path.glob("*.part"))


def test_two_instances_interleaved_equal_each_alone(fmu_path: Path) -> None:
    pa = {"u0": 2.0, "psi0": 0.3, "U_c": 1.0, "beta_c": 0.7}
    pb = {"u0": -1.0, "r0": 0.02, "integrator": 1}
    ta, tb = {"tau_X": 3e5, "tau_N": 2e6}, {"tau_Y": -1e5}

    def alone(p: dict, tau: dict) -> list[float]:
        f = RawFMU(fmu_path)
        try:
            f.init(p)
            f.set(tau)
            for k in range(200):
                f.step(k * 0.1, 0.1)
            return f.get(list(model.STATES))
        finally:
            f.close()

    a, b = RawFMU(fmu_path, "a"), RawFMU(fmu_path, "b")
    try:
        a.init(pa)
        b.init(pb)
        a.set(ta)
        b.set(tb)
        for k in range(200):
            a.step(k * 0.1, 0.1)
            b.step(k * 0.1, 0.1)
        assert a.get(list(model.STATES)) == alone(pa, ta)
        assert b.get(list(model.STATES)) == alone(pb, tb)
    finally:
        a.close()
        b.close()


def test_fmu_state_rollback(fmu2: Path) -> None:
    f = RawFMU(fmu2)
    try:
        f.init({"u0": 2.0})
        f.set({"tau_N": 1e7})
        state = f.fmu.getFMUstate()
        for k in range(10):
            f.step(k * 0.1, 0.1)
        first = f.get(list(model.STATES))
        blob = f.fmu.serializeFMUstate(state)
        f.fmu.setFMUstate(f.fmu.deSerializeFMUstate(blob))
        for k in range(10):
            f.step(k * 0.1, 0.1)
        assert f.get(list(model.STATES)) == first
        f.fmu.freeFMUstate(state)
    finally:
        f.close()


# ------------------------------------------------------------------ errors, not crashes
def test_non_finite_input_is_an_error_with_message(fmu_path: Path) -> None:
    f = RawFMU(fmu_path)
    try:
        f.init()
        with pytest.raises(FMICallException):
            f.set({"tau_Y": float("nan")})
        assert f.messages[-1] == "input tau_Y = nan is not finite"
        assert f.get(["v"]) == [0.0]  # the instance lives on, nothing was set
        f.step(0.0, 0.1)
    finally:
        f.close()


@pytest.mark.parametrize("h", [0.0, -0.1, float("inf")])
def test_non_positive_step_is_an_error_with_message(fmu_path: Path, h: float) -> None:
    f = RawFMU(fmu_path)
    try:
        f.init()
        with pytest.raises(FMICallException):
            f.step(0.0, h)
        assert f.messages[-1] == f"communication step size {h:g} must be positive and finite"
        f.step(0.0, 0.1)  # still usable
    finally:
        f.close()


def test_call_in_the_wrong_state_is_an_error_with_message(fmu_path: Path) -> None:
    f = RawFMU(fmu_path)
    fn = "fmi2DoStep" if f.version == 2 else "fmi3DoStep"
    try:
        with pytest.raises(FMICallException):
            f.step(0.0, 0.1)
        assert f.messages[-1] == f"{fn} may not be called in instantiated"
        f.init()
        with pytest.raises(FMICallException):
            f.set({"m": 1.0})
        assert f.messages[-1] == "parameter m is fixed and cannot be set in step mode"
        with pytest.raises(FMICallException):
            f.set({"u": 1.0})
        assert f.messages[-1] == "variable u is an output and cannot be set"
    finally:
        f.close()


@pytest.mark.parametrize(("params", "message"), [
    ({"m": -5e6}, "parameter m = -5e+06 must be positive (m > 0)"),
    ({"h_int": -0.1}, "parameter h_int = -0.1 must be non-negative (0 = the communication "
                      "step) (h_int >= 0)"),
    ({"d22q": -1.0}, "parameter d22q = -1 must be non-negative (d22q >= 0)"),
    ({"integrator": 2}, "parameter integrator = 2 must be 0 (RK4) or 1 (Euler) "
                        "(integrator == 0 || integrator == 1)"),
])
def test_non_physical_parameter_is_an_error_with_message(fmu_path: Path, params: dict,
                                                         message: str) -> None:
    f = RawFMU(fmu_path)
    try:
        with pytest.raises(FMICallException):
            f.init(params)
        assert f.messages[-1] == message
    finally:
        f.close()


def test_actuator_limits_apply_inside_the_fmu_as_the_oracle_says(fmu_path: Path) -> None:
    """docs/equations.md §11: with magnitude and rate limits the FMU applies the limited force
    (its X/Y/N_applied outputs, saturated = 1) and its state moves as the oracle's with that
    force, while the inputs keep the requested values."""
    rng = np.random.default_rng(5)
    lim = {"X_max": 2e5, "Y_max": 1e5, "N_max": 2e7, "X_rate_max": 5e4, "Y_rate_max": 0.0,
           "N_rate_max": 1e6}
    P = model.defaults() | lim
    s = _random_state(rng)
    f = RawFMU(fmu_path)
    try:
        f.init(lim | dict(zip(STATE_PARAMS, s)))
        prev = None
        cuts = 0
        for k in range(40):
            tau = tuple(_random_tau(rng))
            h = 0.1
            applied, cut = model.limit(tau, prev, h, P)
            cuts += cut
            f.set(dict(zip(("tau_X", "tau_Y", "tau_N"), tau)))
            f.step(k * h, h)
            s = list(oracle.step(s, applied, h, P))
            got = f.get(["X_applied", "Y_applied", "N_applied", "saturated", *model.STATES,
                         "tau_X"])
            assert got[:3] == pytest.approx(applied, rel=1e-15, abs=0.0)
            assert got[3] == (1.0 if cut else 0.0)
            for n, a, b in zip(model.STATES, got[4:10], s):
                assert _rel(a, b) < 1e-9, n
            assert got[10] == tau[0]  # the input is what was asked for
            prev = applied
        assert cuts > 20  # the limits did act
    finally:
        f.close()


def test_without_limits_the_applied_force_is_the_requested_one(fmu_path: Path) -> None:
    rng = np.random.default_rng(6)
    f = RawFMU(fmu_path)
    try:
        f.init({})
        for k in range(5):
            tau = _random_tau(rng)
            f.set(dict(zip(("tau_X", "tau_Y", "tau_N"), tau)))
            f.step(k * 0.1, 0.1)
            assert f.get(["X_applied", "Y_applied", "N_applied", "saturated"]) == [*tau, 0.0]
    finally:
        f.close()
