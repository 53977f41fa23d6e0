"""The co-simulation master (issue 3): algorithms, recording, swappable plant, errors."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.execution import Execution, SimulationError, StopCondition
from cosim.fmu import FMUError, FMUSlave
from cosim.slave import PythonSlave, SlaveStateError, Variable
from cosim.system import AlgebraicLoopError, System, SystemBuilder, WiringError
from guidance.plant import ShipPlant
from guidance.ports import PortMap, PortMapError
from tests.fmu_raw import RawFMU

H = 0.1
U_REF, PSI_REF = 3.0, 0.5


def control_law(psi: float, u: float, r: float) -> tuple[float, float, float]:
    """A simple speed + heading controller (the fixture of these tests)."""
    X = 2e5 * (U_REF - u) + 7.5e4 * U_REF
    N = -5e7 * math.remainder(psi - PSI_REF, 2 * math.pi) - 2e9 * r
    return X, 0.0, N


class Ctrl(PythonSlave):
    def __init__(self, name: str = "ctrl") -> None:
        super().__init__(name, [
            Variable("psi", "input", "rad", 0.0), Variable("u", "input", "m/s", 0.0),
            Variable("r", "input", "rad/s", 0.0),
            Variable("X", "output", "N", 0.0), Variable("Y", "output", "N", 0.0),
            Variable("N", "output", "N.m", 0.0)])

    def _publish(self, t: float) -> None:
        self.y[:] = control_law(*self.u)

    def _do_step(self, t: float, h: float) -> None:
        pass


def closed_loop(plant, algorithm: str = "gauss-seidel", t_end: float = 60.0,
                record: dict | None = None, stop=(), ctrl_first: bool = False):
    b = SystemBuilder()
    for s in ((Ctrl(), plant) if ctrl_first else (plant, Ctrl())):
        b.add(s)
    for a in ("psi", "u", "r"):
        b.connect(f"plant.{a}", f"ctrl.{a}")
    for a in ("X", "Y", "N"):
        b.connect(f"ctrl.{a}", f"plant.{a}")
    rec = record or {"x": "plant.x", "y": "plant.y", "psi": "plant.psi", "u": "plant.u",
                     "v": "plant.v", "r": "plant.r", "X": "plant.X", "N": "plant.N"}
    return Execution(b.build(), H, algorithm=algorithm, record=rec, stop=stop).run(t_end)


def hand_loop(fmu: Path, delay: bool, n: int = 600) -> np.ndarray:
    """The same loop written directly over FMPy calls: row k = [x, y, psi, u, v, r, X, N]."""
    f = RawFMU(fmu)
    try:
        f.init()
        rows = []
        tau_prev = (0.0, 0.0, 0.0)
        for k in range(n + 1):
            s = f.get(["x", "y", "psi", "u", "v", "r"])
            tau_now = control_law(s[2], s[3], s[5])
            tau = tau_prev if delay else tau_now
            tau_prev = tau_now
            rows.append([*s, tau[0], tau[2]])
            if k == n:
                break
            f.set({"tau_X": tau[0], "tau_Y": tau[1], "tau_N": tau[2]})
            f.step(k * H, H)
        return np.array(rows)
    finally:
        f.close()


COLS = ["x", "y", "psi", "u", "v", "r", "X", "N"]


@pytest.mark.parametrize("ctrl_first", [False, True])
def test_gauss_seidel_matches_a_hand_written_fmpy_loop_exactly(fmu2: Path,
                                                               ctrl_first: bool) -> None:
    # the plant has no feedthrough behind its port map, so either publish order is valid:
    # both must give the loop without delay
    res = closed_loop(ShipPlant(fmu2), ctrl_first=ctrl_first)
    assert res.stop_reason == "end_time" and res.steps == 600
    assert np.array_equal(res.df[COLS].to_numpy(), hand_loop(fmu2, delay=False))


@pytest.mark.parametrize("ctrl_first", [False, True])
def test_jacobi_is_gauss_seidel_with_one_step_delay_and_matches_by_hand(
        fmu2: Path, ctrl_first: bool) -> None:
    jac = closed_loop(ShipPlant(fmu2), algorithm="jacobi", ctrl_first=ctrl_first)
    assert np.array_equal(jac.df[COLS].to_numpy(), hand_loop(fmu2, delay=True))
    gs = closed_loop(ShipPlant(fmu2))
    # the documented difference: the force applied at t_k is the controller's output at t_{k-1}
    assert jac.df["X"].iloc[0] == 0.0
    assert not np.allclose(jac.df["x"], gs.df["x"])


def test_the_order_follows_feedthrough(fmu2: Path) -> None:
    raw = FMUSlave(fmu2, "plant")  # all outputs: tau -> u_dot feeds through, pose does not
    assert raw.feedthrough_outputs == {"u_dot", "v_dot", "r_dot"}
    assert raw.feedthrough_inputs == {"tau_X", "tau_Y", "tau_N"}
    b = SystemBuilder()
    b.add(raw)
    b.add(Ctrl())
    for a in ("psi", "u", "r"):
        b.connect(f"plant.{a}", f"ctrl.{a}")
    for a, f in (("X", "tau_X"), ("Y", "tau_Y"), ("N", "tau_N")):
        b.connect(f"ctrl.{a}", f"plant.{f}")
    assert b.build().order == ["ctrl", "plant"]  # the plant publishes u_dot after the forces
    # behind the port map only pose and velocity are read: no feedthrough is left
    assert ShipPlant(fmu2).feedthrough_outputs == frozenset()


def test_recording_dataframe_units_and_exports(fmu2: Path, tmp_path: Path) -> None:
    res = closed_loop(ShipPlant(fmu2), t_end=5.0)
    df = res.df
    assert df.index.name == "t"
    assert df.index[1] - df.index[0] == pytest.approx(H)
    assert df.index[-1] == pytest.approx(5.0)
    assert df.attrs["units"]["psi"] == "rad" and df.attrs["units"]["N"] == "N.m"
    csv = pd.read_csv(res.to_csv(tmp_path / "ts.csv"), index_col="t")
    assert np.allclose(csv.to_numpy(), df.to_numpy(), rtol=1e-15)
    pq = pd.read_parquet(res.to_parquet(tmp_path / "ts.parquet"))
    assert pq.equals(df)
    assert not list(tmp_path.glob("*.part"))


def test_integer_time_has_no_drift(fmu2: Path) -> None:
    res = closed_loop(ShipPlant(fmu2), t_end=100.0)
    k = np.arange(1001)
    assert np.array_equal(res.df.index.to_numpy(), 0.0 + k * H)  # t = t0 + k h, not t += h
    acc = np.cumsum(np.full(1000, H))
    assert not np.array_equal(res.df.index.to_numpy()[1:], acc)  # which would drift


def test_stop_condition_ends_the_run_with_its_reason(fmu2: Path) -> None:
    stop = [StopCondition("far_enough", ("plant.x",), lambda x: x > 50.0)]
    res = closed_loop(ShipPlant(fmu2), stop=stop)
    assert res.stop_reason == "far_enough"
    assert res.df["x"].iloc[-1] > 50.0 >= res.df["x"].iloc[-2]


# ------------------------------------------------------------------ swappable plant
PORTS = (Path(__file__).parent / "data" / "othership.toml").read_text()
def test_third_party_fmu_swaps_in_through_a_port_map(fmu2: Path, other_fmu: Path,
                                                     tmp_path: Path) -> None:
    (tmp_path / "other.toml").write_text(PORTS)
    other = closed_loop(ShipPlant(other_fmu, tmp_path / "other.toml"), t_end=120.0)
    ours = closed_loop(ShipPlant(fmu2, start={"u0": 2.0, "U_c": 1.0,
                                              "beta_c": math.pi / 4}), t_end=120.0)
    # stated tolerance: 1e-9 relative to the signal's range (the two ships integrate the same
    # model with RK4 at h = 0.1; the port map's kN and degree conversions cost rounding only)
    for c in COLS:
        span = float(np.ptp(ours.df[c])) or 1.0
        assert np.max(np.abs(other.df[c] - ours.df[c])) / span < 1e-9, c
    assert ours.df["x"].iloc[-1] > 200.0


def test_velocity_estimated_from_pose_when_the_map_has_none(fmu2: Path) -> None:
    pm = PortMap.load(ShipPlant.__init__.__globals__["DEFAULT_PORTS"])
    no_vel = PortMap(pm.forces, pm.forces_frame, pm.pose, None, "body")
    est = closed_loop(ShipPlant(fmu2, no_vel, initial_velocity=(0.0, 0.0, 0.0)), t_end=200.0)
    true = closed_loop(ShipPlant(fmu2), t_end=200.0)
    # backward difference: first-order accurate, so it lags half a step behind the truth
    assert np.max(np.abs(est.df["u"] - true.df["u"]).iloc[50:]) < 0.02
    assert abs(est.df["u"].iloc[-1] - true.df["u"].iloc[-1]) < 1e-3  # steady: exact but O(h)
    assert np.max(np.abs(est.df["x"] - true.df["x"])) < 1.0


@pytest.mark.parametrize(("text", "message"), [
    ("[pose]\nx='x'\ny='y'\npsi='psi'\n", "missing section [forces] with keys X, Y, N"),
    (PORTS.replace('frame = "ned"', 'frame = "nedd"'),
     "[forces] frame = 'nedd': must be 'body' or 'ned'"),
    (PORTS.replace('x = "q[1]"', 'x = "q[1]"\nz = "q[4]"'),
     "[pose] unknown key 'z' (keys: x, y, psi)"),
    (PORTS.replace("scale = 1000.0 }\nY", "scale = 0.0 }\nY"),
     "[forces] X: scale must not be zero"),
    (PORTS + "[extra]\n",
     "unknown section [extra] (sections: allocation, applied, design, environment, forces, "
     "initial, limits, observer, options, plant, pose, start, velocity)"),
    (PORTS.replace('x = "x_start"\n', ''), "[initial] is missing 'x'"),
    (PORTS.replace('u = "u_start"', 'w = "u_start"'),
     "[initial] unknown key 'w' (keys: x, y, psi, u)"),
])
def test_port_map_errors_name_file_section_and_key(tmp_path: Path, text: str,
                                                   message: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(PortMapError) as e:
        PortMap.load(p)
    assert str(e.value) == f"{p}: {message}"


def test_initial_start_values_invert_the_scale_and_offset() -> None:
    pm = PortMap.from_dict({**tomllib.loads(PORTS),
                            "initial": {"x": {"name": "a", "scale": 2.0, "offset": 10.0},
                                        "y": "b", "psi": {"name": "c",
                                                          "scale": math.pi / 180.0}}})
    assert pm.initial_start(30.0, -4.0, math.pi / 2, 1.5) == pytest.approx(
        {"a": 10.0, "b": -4.0, "c": 90.0})


def test_an_initial_entry_that_is_no_parameter_of_the_fmu_is_named(other_fmu: Path,
                                                                    tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text(PORTS.replace('x = "x_start"', 'x = "q[1]"'))
    with pytest.raises(PortMapError) as e:
        ShipPlant(other_fmu, p)
    assert str(e.value) == (f"{p}: [initial] x = 'q[1]': FMU {other_fmu.name} has no Real "
                            "parameter 'q[1]'")


def test_port_map_naming_a_missing_fmu_variable(fmu2: Path, tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text(PORTS)
    with pytest.raises(PortMapError, match=r"\[forces\] X = 'Thrust_d\[1\]': FMU ShipPlant.fmu "
                                           r"has no Real input 'Thrust_d\[1\]'"):
        ShipPlant(fmu2, p)


# ------------------------------------------------------------------ other FMI versions
def test_fmi3_fmu_loads_steps_and_records(fmu2: Path, fmu3: Path) -> None:
    r3 = closed_loop(ShipPlant(fmu3), t_end=30.0)
    r2 = closed_loop(ShipPlant(fmu2), t_end=30.0)
    assert r3.steps == 300
    assert r3.df.equals(r2.df)


def test_fmi1_fmu_loads_steps_and_records(fmu1: Path, fmu2: Path) -> None:
    r1 = closed_loop(ShipPlant(fmu1), t_end=30.0)
    r2 = closed_loop(ShipPlant(fmu2), t_end=30.0)
    assert r1.steps == 300
    assert r1.df.equals(r2.df)  # the same model core behind another FMI version
    s = FMUSlave(fmu1, "ship1")
    assert s.fmi_version == 1 and s.feedthrough_outputs == frozenset()


@pytest.mark.parametrize("version", [1, 2, 3])
def test_a_finished_run_leaves_no_copy_of_the_fmus_library_loaded(
        version: int, fmu1: Path, fmu2: Path, fmu3: Path, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Each run unpacks its FMU afresh and loads that copy; once the run ends the copy is
    unloaded, not left mapped from its removed folder (a Dask worker running thousands of
    cases held every one of them)."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where the runs unpack it
    fmu = {1: fmu1, 2: fmu2, 3: fmu3}[version]
    for _ in range(3):
        assert closed_loop(ShipPlant(fmu), t_end=1.0).steps == 10
    assert not list(tmp_path.iterdir())  # (the unpacked folders are gone, as before)
    maps = Path("/proc/self/maps").read_text()
    assert str(tmp_path) not in maps, [ln for ln in maps.splitlines() if str(tmp_path) in ln]


def test_fmi1_errors_become_exceptions_with_the_logged_message(fmu1: Path) -> None:
    s = FMUSlave(fmu1, "ship1", start={"d11": -1.0})
    with pytest.raises(FMUError) as e:
        s.setup(0.0)
    assert str(e.value) == ("FMU ShipPlant-fmi1.fmu (instance 'ship1'): fmiInitializeSlave "
                            "returned Error: parameter d11 = -1 must be non-negative "
                            "(d11 >= 0)")
    s.terminate()


# ------------------------------------------------------------------ errors
class Src(PythonSlave):
    feedthrough = False

    def __init__(self, name: str = "src", unit: str = "m", value: float = 1.0) -> None:
        super().__init__(name, [Variable("y", "output", unit, value)])

    def _do_step(self, t: float, h: float) -> None:
        pass


class Gain(PythonSlave):
    def __init__(self, name: str, unit: str = "m", start: float | None = 0.0) -> None:
        super().__init__(name, [Variable("u", "input", unit, start),
                                Variable("y", "output", unit, 0.0)])

    def _publish(self, t: float) -> None:
        self.y[0] = 2.0 * self.u[0]

    def _do_step(self, t: float, h: float) -> None:
        pass


def _build(*conns: tuple[str, str], slaves=None):
    b = SystemBuilder()
    for s in slaves or [Src(), Gain("a"), Gain("b")]:
        b.add(s)
    for c in conns:
        b.connect(*c)
    return b.build()


@pytest.mark.parametrize(("conns", "message"), [
    ([("nope.y", "a.u")], "connection nope.y -> a.u: unknown slave 'nope' (slaves: src, a, b)"),
    ([("src.z", "a.u")], "connection src.z -> a.u: src.z is not a variable of src; outputs: y"),
    ([("src.y", "a.y")], "connection src.y -> a.y: a.y is an output of a; inputs: u"),
    ([("src.y", "a.u"), ("b.y", "a.u")],
     "input a.u is driven twice: by src.y and by b.y"),
    (["src.y"], "signal 'src.y' must be written 'slave.variable'"),
])
def test_wiring_errors_name_the_variables(conns: list, message: str) -> None:
    with pytest.raises(WiringError) as e:
        if conns == ["src.y"]:
            SystemBuilder().connect("src", "a.u")
        else:
            _build(*conns)
    assert str(e.value) == message.replace("'src.y'", "'src'")


def test_unconnected_input_without_start_is_an_error() -> None:
    with pytest.raises(WiringError, match=r"^input c.u is not connected and has no start "
                                              r"value$"):
        _build(slaves=[Src(), Gain("c", start=None)])


def test_unit_mismatch_is_an_error() -> None:
    with pytest.raises(WiringError) as e:
        _build(("src.y", "a.u"), slaves=[Src(unit="rad"), Gain("a")])
    assert str(e.value) == ("connection src.y -> a.u: unit mismatch, src.y is in 'rad' but a.u "
                            "expects 'm'")


def test_algebraic_loop_names_the_cycle() -> None:
    with pytest.raises(AlgebraicLoopError) as e:
        _build(("a.y", "b.u"), ("b.y", "a.u"))
    assert str(e.value).startswith("algebraic loop: a.y -> b.u -> b.y -> a.u")


class Blow(PythonSlave):
    feedthrough = False

    def __init__(self) -> None:
        super().__init__("blow", [Variable("y", "output", "m", 1.0)])

    def _do_step(self, t: float, h: float) -> None:
        if t >= 0.25:
            self.y[0] = math.inf


def test_non_finite_signal_stops_with_error_and_keeps_partial_results() -> None:
    sys_ = _build(("blow.y", "a.u"), slaves=[Blow(), Gain("a")])
    with pytest.raises(SimulationError) as e:
        Execution(sys_, H, record=["blow.y", "a.y"]).run(10.0)
    assert "signal blow.y = inf is not finite at t = 0.4 s (slave 'blow')" in str(e.value)
    part = e.value.result
    assert part.partial and part.stop_reason == "error"
    assert part.df.attrs["partial"] is True
    assert list(part.df["a.y"]) == [2.0, 2.0, 2.0, 2.0]


class Unplanned(Src):
    """A slave whose fast path cannot be set up: the run fails before its first step."""

    def hot_calls(self):  # type: ignore[no-untyped-def]
        raise RuntimeError("no fast path for unplanned")


def test_a_run_that_fails_before_recording_reports_its_own_error() -> None:
    """The error of the set-up is the one reported (not the recorder's, which has nothing),
    with the recorded columns and no rows."""
    sys_ = _build(("unplanned.y", "a.u"), slaves=[Unplanned("unplanned"), Gain("a")])
    with pytest.raises(SimulationError) as e:
        Execution(sys_, H, record={"ay": "a.y", "uy": "unplanned.y"}).run(10.0)
    assert "no fast path for unplanned" in str(e.value)
    part = e.value.result
    assert part.stop_reason == "error" and list(part.df.columns) == ["ay", "uy"]
    assert len(part.df) == 0


def test_fmu_error_status_becomes_an_exception_naming_fmu_call_and_message(fmu2: Path) -> None:
    s = FMUSlave(fmu2, "ship", start={"m": -1.0})
    with pytest.raises(FMUError) as e:
        s.setup(0.0)
    assert str(e.value) == ("FMU ShipPlant.fmu (instance 'ship'): fmi2ExitInitializationMode "
                            "returned Error: parameter m = -1 must be positive (m > 0)")
    s.terminate()


def test_fmu_error_in_the_loop_keeps_partial_results(fmu2: Path) -> None:
    class Bad(Ctrl):  # finite but absurd forces: the FMU's state overflows inside a step
        def _publish(self, t: float) -> None:
            super()._publish(t)
            if t > 1.0:
                self.y[:] = (1e308, 1e308, 1e308)

    b = _plant_and(ShipPlant(fmu2), Bad())
    with pytest.raises(SimulationError) as e:
        Execution(b.build(), H, record=["plant.x"]).run(10.0)
    msg = str(e.value)
    assert "plant.do_step at t = 1.1 s: FMUError: FMU ShipPlant.fmu (instance 'plant'): " \
           "fmi2DoStep(t=1.1, h=0.1) returned Error: state " in msg
    assert "became non-finite" in msg
    assert len(e.value.result.df) == 12  # rows 0 .. 1.1 s were recorded before the step


def test_lifecycle_is_enforced() -> None:
    g = Gain("g")
    with pytest.raises(SlaveStateError, match=r"g.do_step\(\) called while created; allowed "
                                              r"only when ready"):
        g.do_step(0.0, 0.1)
    g.setup(0.0)
    with pytest.raises(SlaveStateError, match="g.setup"):
        g.setup(0.0)
    g.terminate()
    with pytest.raises(SlaveStateError, match="terminated"):
        g.publish(0.0)


# ---------------------------------------------------------------- subsystems, algorithms
def _plant_and(plant: ShipPlant, ctrl: Ctrl) -> SystemBuilder:
    """A builder holding the plant and a controller wired in a loop."""
    b = SystemBuilder()
    b.add(plant)
    b.add(ctrl)
    for a in ("psi", "u", "r"):
        b.connect(f"plant.{a}", f"ctrl.{a}")
    for a in ("X", "Y", "N"):
        b.connect(f"ctrl.{a}", f"plant.{a}")
    return b


def _loop_block(fmu: Path) -> System:
    """The plant + controller loop as one block exporting the pose and the surge force."""
    b = _plant_and(ShipPlant(fmu), Ctrl())
    b.export_output("north", "plant.x")
    b.export_output("east", "plant.y")
    b.export_output("surge_force", "ctrl.X")
    return b.build()


class Dist(PythonSlave):
    """Distance from the origin of a point it reads (a slave outside the block)."""

    def __init__(self) -> None:
        super().__init__("dist", [Variable("n", "input", "m", 0.0),
                                  Variable("e", "input", "m", 0.0),
                                  Variable("d", "output", "m", 0.0)])

    def _publish(self, t: float) -> None:
        self.y[0] = math.hypot(self.u[0], self.u[1])

    def _do_step(self, t: float, h: float) -> None:
        pass


def test_a_system_is_a_block_with_exported_ports(fmu2: Path) -> None:
    flat = closed_loop(ShipPlant(fmu2), t_end=30.0)
    outer = SystemBuilder()
    outer.add(_loop_block(fmu2), "ship")
    outer.add(Dist())
    outer.connect("ship.north", "dist.n")
    outer.connect("ship.east", "dist.e")
    res = Execution(outer.build(), H, record={"x": "ship.north", "y": "plant.y",
                                              "X": "ship.surge_force", "d": "dist.d"}).run(30.0)
    assert np.array_equal(res.df["x"].to_numpy(), flat.df["x"].to_numpy())  # bit for bit
    assert np.array_equal(res.df["X"].to_numpy(), flat.df["X"].to_numpy())
    np.testing.assert_allclose(res.df["d"], np.hypot(flat.df["x"], flat.df["y"]), rtol=1e-15)


def test_a_system_as_one_slave_steps_as_the_flat_loop(fmu2: Path) -> None:
    """The plant + controller loop as one slave (``System.as_slave``), read by a slave with
    feedthrough outside it: the pose and the controller's force bit for bit those of the flat
    loop, and the reader gets the force of the same instant (the block publishes first)."""
    flat = closed_loop(ShipPlant(fmu2), t_end=30.0)
    ship = _loop_block(fmu2).as_slave("ship")
    assert ship.feedthrough_pairs == frozenset()  # no block input
    assert ship.feedthrough_outputs == frozenset({"surge_force"})  # ctrl computes it at t
    outer = SystemBuilder()
    outer.add(Gain("twice", unit="N"))
    outer.add(ship)
    outer.connect("ship.surge_force", "twice.u")
    res = Execution(outer.build(), H, record={"x": "ship.north", "X": "ship.surge_force",
                                              "2X": "twice.y"}).run(30.0)
    assert np.array_equal(res.df["x"].to_numpy(), flat.df["x"].to_numpy())
    assert np.array_equal(res.df["X"].to_numpy(), flat.df["X"].to_numpy())
    assert np.array_equal(res.df["2X"].to_numpy(), 2.0 * flat.df["X"].to_numpy())


def test_a_blocks_feedthrough_is_the_pairs_joined_inside() -> None:
    """Two gains side by side and a third behind the first: the block's pairs are ua -> ya,
    ua -> yc (through the connection) and ub -> yb, not every input to every output."""
    b = SystemBuilder()
    for n in ("a", "b", "c"):
        b.add(Gain(n))
    b.connect("a.y", "c.u")
    b.export_input("ua", "a.u")
    b.export_input("ub", "b.u")
    for n in ("a", "b", "c"):
        b.export_output(f"y{n}", f"{n}.y")
    blk = b.build().as_slave("blk")
    assert blk.feedthrough_pairs == {("ua", "ya"), ("ua", "yc"), ("ub", "yb")}
    blk.setup(0.0)
    blk.u[:] = [1.5, -2.0]
    blk.publish(0.0)
    assert blk.y == [3.0, -4.0, 6.0]
    blk.terminate()


class OldStyle(Gain):
    """A slave that declares its feedthrough as a set of inputs (before pairs)."""

    def __init__(self) -> None:
        PythonSlave.__init__(self, "old", [Variable("u", "input", "m", 0.0),
                                           Variable("w", "input", "m", 0.0),
                                           Variable("y", "output", "m", 0.0)])

    @property
    def feedthrough_inputs(self) -> frozenset[str]:
        return frozenset({"u"})


def test_a_slave_declaring_feedthrough_inputs_gets_their_pairs() -> None:
    s = OldStyle()
    assert s.feedthrough_pairs == {("u", "y")}
    assert (s.feedthrough_inputs, s.feedthrough_outputs) == ({"u"}, {"y"})


def test_block_errors_name_the_port(fmu2: Path) -> None:
    outer = SystemBuilder()
    outer.add(_loop_block(fmu2), "ship")
    with pytest.raises(WiringError, match=r"subsystem 'ship' exports no output 'psi' "
                                              r"\(exported outputs: north, east, surge_force\)"):
        outer.connect("ship.psi", "dist.n")
    with pytest.raises(WiringError, match="its slave 'plant' has the name of one already"):
        outer.add(_loop_block(fmu2), "twin")
    b = SystemBuilder()
    b.add(Ctrl())
    b.export_output("force", "ctrl.psi")
    with pytest.raises(WiringError, match="exported output 'force': ctrl.psi is an input"):
        b.build()


def test_an_algorithm_is_an_interface(fmu2: Path) -> None:
    from cosim.algorithms import GaussSeidel, Jacobi, algorithm

    assert isinstance(algorithm("jacobi"), Jacobi)
    gs = closed_loop(ShipPlant(fmu2), algorithm="gauss-seidel", t_end=10.0)
    obj = closed_loop(ShipPlant(fmu2), algorithm=GaussSeidel(), t_end=10.0)  # type: ignore[arg-type]
    assert gs.df.equals(obj.df)
    with pytest.raises(ValueError, match="algorithm 'rk4': choose one of gauss-seidel, jacobi"):
        algorithm("rk4")


def test_observers_see_every_step_and_can_stop_the_run(fmu2: Path) -> None:
    from cosim.observers import Observer

    seen: list[tuple[int, float]] = []

    class Counter(Observer):
        def start(self, system, n_steps, t0, h):
            def hook(k: int, t: float) -> str | None:
                seen.append((k, t))
                return "enough" if k == 25 else None
            return hook

    b = SystemBuilder()
    b.add(ShipPlant(fmu2))
    res = Execution(b.build(), H, record=["plant.x"], observers=[Counter()]).run(100.0)
    assert res.stop_reason == "enough" and len(res.df) == 26
    assert [k for k, _ in seen] == list(range(26))
    assert seen[-1][1] == pytest.approx(2.5)


def test_hot_calls_are_refused_outside_the_ready_state() -> None:
    c = Ctrl()
    with pytest.raises(SlaveStateError, match=r"ctrl.hot_calls\(\) called while created"):
        c.hot_calls()
    c.setup(0.0)
    pub, step = c.hot_calls()
    assert pub is not None and step is not None
    c.terminate()
    with pytest.raises(SlaveStateError, match="called while terminated"):
        c.hot_calls()


class _Legacy(PythonSlave):
    """A slave that declares its feedthrough outputs the old way, not as pairs."""

    def __init__(self) -> None:
        super().__init__("legacy", [Variable("a", "input", "m", 0.0),
                                    Variable("b", "input", "m", 0.0),
                                    Variable("y", "output", "m", 0.0),
                                    Variable("z", "output", "m", 0.0)])

    @property
    def feedthrough_outputs(self) -> frozenset[str]:
        return frozenset({"y"})

    def _do_step(self, t: float, h: float) -> None:
        pass


class _Sink(PythonSlave):
    """Inputs and no output: no pair, so no feedthrough input either."""

    def __init__(self) -> None:
        super().__init__("sink", [Variable("u", "input", "m", 0.0)])

    def _do_step(self, t: float, h: float) -> None:
        pass


class _Lag(Gain):
    """An input and an output, and no feedthrough declared."""

    feedthrough = False


def test_the_feedthrough_sets_the_order_uses_are_those_of_the_pairs(fmu2: Path) -> None:
    """The publish order reads each slave's ``feedthrough_inputs`` and
    ``feedthrough_outputs``, made without listing every (input, output) pair where the pairs
    are every pair: for every slave of the project's own cases (a thesis case, the ship-level
    filter, an Imazu case with targets, a case with 40 targets), the raw FMU, the plant behind
    its port map, a block, slaves without feedthrough, with inputs only and one that declares
    its outputs the old way, they are the inputs and outputs of ``feedthrough_pairs``."""
    from scenarios.scenario import build, load

    root = Path(__file__).resolve().parent.parent / "scenarios"
    slaves = [FMUSlave(fmu2, "plant"), ShipPlant(fmu2), Ctrl(), Src(), Gain("g"), _Legacy(),
              _Sink(), _Lag("lag"), _loop_block(fmu2).as_slave("ship")]
    cases = [s for s in load(root / "thesis.csv") if s.id in ("7.3.1", "7.3.1-ship")]
    cases += [s for s in load(root / "imazu.csv") if s.id == "imazu_21"]
    (many,) = [s for s in load(root / "imazu.csv") if s.id == "imazu_1"]
    t0 = many.targets[0]
    cases.append(replace(many, targets=tuple(replace(t0, name=f"T{i}", y=t0.y + 400.0 * i)
                                             for i in range(40))))
    for sc in cases:
        system, _ = build(sc)
        slaves += system.slaves.values()
    for s in slaves:
        ins, outs = s.feedthrough_inputs, s.feedthrough_outputs
        if not isinstance(s, _Legacy) and type(s).__name__ != "Block":
            assert ins == {i for i, _ in s.feedthrough_pairs}, s.name
            assert outs == {o for _, o in s.feedthrough_pairs}, s.name
    legacy = _Legacy()
    assert (legacy.feedthrough_inputs, legacy.feedthrough_outputs) == (frozenset({"a", "b"}),
                                                                       frozenset({"y"}))
    assert legacy.feedthrough_pairs == {("a", "y"), ("b", "y")}
    vs = [s for s in slaves if s.name == "vs"][-1]
    assert len(vs.feedthrough_inputs) >= 40 * 4  # the VS reads every target's state
