"""``shipcosim identify`` (docs/ports.md, *Identify your ship*; docs/equations.md §15): the
least-squares fit on synthetic data with known parameters, the smoothing differentiator on
analytic signals, the project's plant and a thruster ship of another scale identified through
their port maps, the honest refusals, and the written port map read back."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

if TYPE_CHECKING:
    import pandas as pd

from fmus import model
from guidance.identify import NAMES, body_velocity, derivative, fit
from guidance.ports import DEFAULT_PORTS, PortMap
from scenarios.cli import main
from scenarios.identify import IdentifyError, check_result
from tests.test_guards import MAP
from tests.test_hardening import one_error_line, run_cli

TRUE = {"m11": model.MASS + model.A11, "m22": model.MASS + model.A22,
        "m33": model.IZ + model.A33, "d11": model.D11, "d22": model.D22, "d33": model.D33,
        "d11q": model.D11Q, "d22q": model.D22Q, "d33q": model.D33Q, "bX": 0.0, "bY": 0.0,
        "bN": 0.0}


def _forces(th: dict[str, float], u, v, r, ud, vd, rd):  # type: ignore[no-untyped-def]
    """The model's forces written out by hand (docs/equations.md §15)."""
    X = (th["m11"] * ud - th["m22"] * v * r + th["d11"] * u + th["d11q"] * abs(u) * u
         - th["bX"])
    Y = (th["m22"] * vd + th["m11"] * u * r + th["d22"] * v + th["d22q"] * abs(v) * v
         - th["bY"])
    N = (th["m33"] * rd + (th["m22"] - th["m11"]) * u * v + th["d33"] * r
         + th["d33q"] * abs(r) * r - th["bN"])
    return X, Y, N


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(1e-3, 1e3), seed=st.integers(0, 2**31), noise=st.floats(0.0, 0.01))
def test_the_fit_recovers_known_parameters_from_noisy_forces(scale: float, seed: int,
                                                             noise: float) -> None:
    """Random states and rates, the forces of a ship ``scale`` times the thesis ship's with a
    steady bias force and moment (a thruster offset, wind), noise of ``noise`` of each force's
    RMS: every parameter within 6 standard errors of the truth (and within 1e-9 relative
    without noise)."""
    rng = np.random.default_rng(seed)
    th = {k: v * scale for k, v in (TRUE | {"bX": -2e4, "bY": 5e3, "bN": 3e6}).items()}
    n = 4000
    u, v, r = rng.uniform(0, 4, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-0.03, 0.03, n)
    ud, vd, rd = (rng.normal(0, s, n) for s in (0.02, 0.02, 5e-4))
    X, Y, N = _forces(th, u, v, r, ud, vd, rd)
    X, Y, N = (f + noise * np.sqrt(np.mean(f * f)) * rng.standard_normal(n) for f in (X, Y, N))
    f = fit(u, v, r, ud, vd, rd, X, Y, N)
    for k in NAMES:
        if noise == 0.0:
            assert f.theta[k] == pytest.approx(th[k], rel=1e-9), k
        else:
            assert abs(f.theta[k] - th[k]) <= 6 * f.stderr[k] + 1e-12 * abs(th[k]), k
    assert f.condition < 1e3


def test_the_smoother_differentiates_analytic_signals() -> None:
    """A sine and a circle sailed at constant speed: the Savitzky-Golay derivative and the
    body velocities from the pose alone match the analytic ones (the ends excepted)."""
    t = np.arange(0, 600, 0.1)
    w = 2 * math.pi / 120
    y, yd = derivative(t, np.sin(w * t))
    assert np.abs(yd[30:-30] - w * np.cos(w * t[30:-30])).max() < 1e-5
    assert np.abs(y - np.sin(w * t)).max() < 1e-6
    R, om = 400.0, 0.01  # a circle to starboard at R om = 4 m/s
    psi = om * t
    u, v, r = body_velocity(t, R * np.sin(psi), R * (1 - np.cos(psi)), np.angle(np.exp(1j * psi)))
    assert np.abs(u[30:-30] - R * om).max() < 1e-6 and np.abs(v[30:-30]).max() < 1e-6
    assert np.abs(r[30:-30] - om).max() < 1e-8  # across the heading's wraps too


def test_the_projects_plant_is_identified_from_its_pose(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    """The project's FMU through a port map without [velocity]: M and D within 3 % of the
    model's own values (here within 1 %), the held-out zig-zag predicted within 2 %
    (NRMSE); --write puts [design] into the map, every other line kept, and it reads back."""
    from fmus.build import cached_fmu

    src = DEFAULT_PORTS
    text = src.read_text().split("[velocity]")[0] + "# pose only\n[options]\nfeedthrough = false\n"
    pm = tmp_path / "ship.toml"
    pm.write_text(text)
    code, out, err = run_cli(capsys, "identify", "--ship", str(cached_fmu()), "--ports", str(pm),
                             "--out", str(tmp_path / "o"), "--write", "--duration", "1500")
    assert code == 0, err
    import json

    doc = json.loads((tmp_path / "o" / "identify.json").read_text())
    assert doc["from_pose"] is True
    # --duration: the four manoeuvres last 1500 s together (each sampled to its last step)
    assert sum(doc["manoeuvres"]["durations_s"].values()) == pytest.approx(1500.0, abs=0.5)
    for k in ("m11", "m22", "m33", "d11", "d22", "d33"):
        assert doc["estimates"][k] == pytest.approx(TRUE[k], rel=0.01), k
    assert max(doc["zigzag_nrmse"].values()) < 0.02
    assert (tmp_path / "o" / "identify.png").stat().st_size > 10_000
    written = pm.read_text()
    assert written.startswith(text)  # the map as it was, [design] after it
    d = PortMap.load(pm).design
    assert d is not None
    assert d["M"] == pytest.approx(doc["design"]["M"], rel=1e-5)
    assert d["D"] == pytest.approx(doc["design"]["D"], rel=1e-5)
    assert out.startswith("[design]")


def test_a_thruster_ship_of_another_scale_is_identified(tmp_path: Path,
                                                        dead_fmu: Path) -> None:
    """A PythonFMU ship with other names (``F[1..3]``) taking its forces 5000 times as
    strong: it moves like a 1050 kg boat with the thesis ship's shape, and identify finds
    M and D of that boat within 3 %."""
    pm = tmp_path / "boat.toml"
    pm.write_text(MAP + "[start]\nmass = 1.0\ngain = 5000.0\n")
    from scenarios.identify import identify

    res = identify(str(dead_fmu), str(pm), speed=2.0)
    check_result(res)
    M, D = res["fit"].design()
    want_M = [TRUE[k] / 5000 for k in ("m11", "m22", "m33")]
    want_D = [TRUE[k] / 5000 for k in ("d11", "d22", "d33")]
    assert M == pytest.approx(want_M, rel=0.03) and D == pytest.approx(want_D, rel=0.03)


def test_a_ship_that_drifts_by_itself_is_probed_beyond_its_drift(tmp_path: Path,
                                                                 dead_fmu: Path) -> None:
    """The thesis ship pushed astern by a steady 5 kN and turned by 0.2 MN.m (a thruster
    offset): left alone it drifts past what the first 1 kN probe is asked to reach, the
    wrong way.  The probes answer beyond that drift (each gain positive), and the fit finds
    M and D within 3 % and the bias within 10 %."""
    pm = tmp_path / "drift.toml"
    pm.write_text(MAP + "[start]\nmass = 1.0\nbias_X = -5000.0\nbias_N = 2.0e5\n")
    from scenarios.identify import identify

    res = identify(str(dead_fmu), str(pm), speed=2.0)
    check_result(res)
    assert all(p.gain > 0 for p in res["probes"]), res["probes"]
    M, D = res["fit"].design()
    assert M == pytest.approx([TRUE[k] for k in ("m11", "m22", "m33")], rel=0.03)
    assert D == pytest.approx([TRUE[k] for k in ("d11", "d22", "d33")], rel=0.03)
    th = res["fit"].theta
    assert th["bX"] == pytest.approx(-5000.0, rel=0.1)
    assert th["bN"] == pytest.approx(2.0e5, rel=0.1)


def test_a_ship_that_does_not_move_is_refused(tmp_path: Path, dead_fmu: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    pm = tmp_path / "dead.toml"
    pm.write_text(MAP)
    before = pm.read_text()
    code, out, err = run_cli(capsys, "identify", "--ship", str(dead_fmu), "--ports", str(pm),
                             "--write", "--out", str(tmp_path / "o"))
    assert code == 1
    lines = [ln for ln in err.splitlines() if ln.startswith("shipcosim:")]
    assert len(lines) == 1 and "failed a manoeuvre" in lines[0]
    assert "has not moved for 60 s" in lines[0]
    assert pm.read_text() == before and not (tmp_path / "o").exists() and out == ""


def test_a_refused_fit_leaves_the_map_and_keeps_what_it_found(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """The project's plant held to an NRMSE no fit reaches: exit 1 with one line, the port
    map byte for byte, no [design] printed, and --out's identify.json saying why."""
    import json

    import scenarios.identify as si
    from fmus.build import cached_fmu

    monkeypatch.setattr(si, "MAX_NRMSE", 1e-12)
    pm = tmp_path / "ship.toml"
    pm.write_text((Path(__file__).resolve().parents[1] / "guidance" / "ports"
                   / "shipplant.toml").read_text())
    before = pm.read_bytes()
    code, out, err = run_cli(capsys, "identify", "--ship", str(cached_fmu()), "--ports", str(pm),
                             "--write", "--out", str(tmp_path / "o"), "--duration", "600")
    assert code == 1 and out == "" and pm.read_bytes() == before
    msg = one_error_line("\n".join(ln for ln in err.splitlines()
                                   if not ln.startswith("identify: ")))  # the progress lines
    assert msg.startswith("the model predicts the held-out zig-zag poorly (")
    assert msg.endswith(f"nothing written (what was found: {tmp_path / 'o'}/identify.json)")
    doc = json.loads((tmp_path / "o" / "identify.json").read_text())
    assert doc["refused"] == msg.split(" (what was found")[0]
    assert doc["estimates"]["m11"] == pytest.approx(TRUE["m11"], rel=0.03)
    # the folder is identify's now: the next identification may write into it again
    assert si.check_out(tmp_path / "o") == (tmp_path / "o").resolve()


@pytest.mark.parametrize("name", ["identify.json", "identify.png", "manoeuvres.parquet"])
def test_an_out_holding_files_identify_did_not_write_is_refused_before_the_manoeuvres(
        tmp_path: Path, capsys: pytest.CaptureFixture, name: str) -> None:
    """One line, exit 2, before the manoeuvres run (no progress line), the file as it was."""
    out = tmp_path / "o"
    out.mkdir()
    (out / name).write_text("months of work")
    if name != "identify.json":  # beside a JSON of another tool's: still not identify's
        (out / "identify.json").write_text('{"estimates": {}}')
    code, printed, err = run_cli(capsys, "identify", "--out", str(out))
    first = "identify.json" if name != "identify.json" else name
    assert code == 2 and printed == ""
    assert one_error_line(err) == (f"--out {out}: {out.resolve() / first} exists and was not "
                                   "written by shipcosim identify; move it away or choose "
                                   "another --out")
    assert (out / name).read_text() == "months of work"
    assert {p.name for p in out.iterdir()} <= {name, "identify.json"}


def test_an_out_that_is_a_file_is_one_line_before_the_manoeuvres(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "o").write_text("months of work")
    code, _, err = run_cli(capsys, "identify", "--out", str(tmp_path / "o"))
    assert code == 2 and one_error_line(err).startswith(f"--out {tmp_path / 'o'}: ")
    assert (tmp_path / "o").read_text() == "months of work"


def test_an_ill_conditioned_fit_is_refused() -> None:
    """A data set with no yaw in it cannot separate m33, d33, d33q: the condition number says
    so and nothing is written."""
    rng = np.random.default_rng(1)
    n = 2000
    u, v = rng.uniform(1, 3, n), rng.uniform(-0.3, 0.3, n)
    r = rd = np.zeros(n)
    ud, vd = rng.normal(0, 0.02, n), rng.normal(0, 0.02, n)
    X, Y, N = _forces(TRUE, u, v, r, ud, vd, rd)
    f = fit(u, v, r, ud, vd, rd, X, Y, N + rng.normal(0, 1.0, n))
    assert f.condition > 1e5
    with pytest.raises(IdentifyError, match="ill-conditioned"):
        check_result({"fit": f, "nrmse": {"u": 0.0, "v": 0.0, "r": 0.0}})


@pytest.mark.parametrize("value", ["100", "nan", "-5"])
def test_a_duration_too_short_to_excite_is_refused(capsys: pytest.CaptureFixture,
                                                   value: str) -> None:
    code, _, err = run_cli(capsys, "identify", "--duration", value)
    assert code == 2
    assert one_error_line(err) == (f"--duration {float(value)!r}: must be at least 200 s (the "
                                   "four manoeuvres together)")


@pytest.mark.parametrize("value", ["1e12", "inf", "268436"])
def test_a_duration_whose_records_would_not_fit_in_memory_is_refused(
        capsys: pytest.CaptureFixture, value: str) -> None:
    """(``--duration 1e12`` ran for ever, its records growing until the machine ran out of
    memory; ``inf`` was said to be under 200 s.)  268,436 s is the first whole second over."""
    code, _, err = run_cli(capsys, "identify", "--duration", value)
    assert code == 2
    assert one_error_line(err) == (f"--duration {float(value)!r}: the manoeuvres' records would "
                                   "need more than the 4 GiB of memory a run may use (about 16 "
                                   "kB per simulated second; at most 268,435 s)")


def test_write_needs_a_port_map(capsys: pytest.CaptureFixture) -> None:
    code, _, err = run_cli(capsys, "identify", "--write")
    assert code == 2 and one_error_line(err) == ("--write needs --ports (the port map to write "
                                                 "[design] into)")
    assert main(["identify", "--speed", "-1"]) == 2


CASE = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
        "obstacle_r,dt,t_end,current_speed\n"
        "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,0.1,600,0\n")


def _track(tmp: Path, capsys: pytest.CaptureFixture, *ship: str) -> float:
    """The largest distance between the ship and its virtual vessel over the case."""
    import pandas as pd

    (tmp / "s.csv").write_text(CASE)
    code, _, err = run_cli(capsys, "run", str(tmp / "s.csv"), *ship, "--out", str(tmp / "o"),
                           "--no-progress", "--outputs", "parquet")
    assert code == 0, err
    ts = pd.read_parquet(tmp / "o" / "a" / "timeseries.parquet")
    return float(np.hypot(ts["os_x"] - ts["vs_x"], ts["os_y"] - ts["vs_y"]).max())


@pytest.mark.parametrize("ship", ["other conventions", "1000 kg boat"])
def test_an_identified_ship_tracks_as_the_thesis_ship_does(
        tmp_path: Path, ship: str, other_fmu: Path, dead_fmu: Path,
        capsys: pytest.CaptureFixture) -> None:
    """identify --write, then run, nothing tuned by hand: the PythonFMU ship with kN, degrees
    and north/east forces, and the thesis ship scaled to a tonne (its forces 5000 times as
    strong), each with the model identify wrote into its port map, keep within twice the
    thesis ship's own largest tracking error on the same case (the same hull: the same
    metres)."""
    if ship == "other conventions":
        fmu = other_fmu
        text = (Path(__file__).parent / "data" / "othership.toml").read_text()
        # the current off while identifying, as identify asks (this map has no [environment])
        text = text.replace("U_c = 1.0\n", "").replace("beta_c = 0.7853981633974483\n", "")
    else:
        fmu = dead_fmu  # with the parameters that start it where the case starts it
        text = (MAP + "[start]\nmass = 1.0\ngain = 5000.0\n"
                '[initial]\nx = "x0"\ny = "y0"\npsi = "psi0"\nu = "u0"\n')
    pm = tmp_path / "ship.toml"
    pm.write_text(text)
    code, _, err = run_cli(capsys, "identify", "--ship", str(fmu), "--ports", str(pm), "--out",
                           str(tmp_path / "id"), "--write", "--speed", "2.0")
    assert code == 0, err
    assert PortMap.load(pm).design is not None
    (tmp_path / "theirs").mkdir()
    (tmp_path / "ours").mkdir()
    theirs = _track(tmp_path / "theirs", capsys, "--ship", str(fmu), "--ports", str(pm))
    ours = _track(tmp_path / "ours", capsys)
    assert theirs < 2.0 * ours, (theirs, ours)


def test_a_model_whose_prediction_diverges_is_refused_naming_it() -> None:
    """A fit whose quadratic yaw damping came out negative (its linear model, M and D, looks
    physical): its simulation of the zig-zag blows up;
    the prediction is nan from there on (not a shorter array), and the result is refused in
    one line that gives the model and when it diverged."""
    from guidance.identify import Fit, nrmse, simulate

    th = dict(TRUE) | {"d33q": -1e12}
    t = np.arange(0.0, 300.0, 0.1)
    tau = np.tile([2e5, 0.0, 5e6], (len(t), 1))
    pred = simulate(th, t, tau, np.array([2.0, 0.0, 0.001]))
    assert pred.shape == (len(t), 3) and np.isnan(pred[-1]).all()
    assert nrmse(np.linspace(0, 1, len(t)), pred[:, 2]) == math.inf
    f = Fit(th, dict.fromkeys(NAMES, 0.0), 10.0, (0.0, 0.0, 0.0), len(t))
    z = {"t": t}
    with pytest.raises(IdentifyError) as e:
        check_result({"fit": f, "nrmse": {"u": math.inf, "v": math.inf, "r": math.inf},
                      "zigzag": (z, pred)})
    msg = str(e.value)
    assert msg.startswith("the identified model (M = [5.25e+06, 6.5e+06, 4.062e+09], D = "
                          "[7.5e+04, 5e+05, 2.727e+08]) cannot predict the held-out zig-zag: its "
                          "motion diverges ")
    assert msg.endswith(" s into it; nothing written")


LAGGING = ("[start]\nX_rate_max = 2000.0\nY_rate_max = 10000.0\nN_rate_max = 500000.0\n")
APPLIED = '[applied]\nX = "X_applied"\nY = "Y_applied"\nN = "N_applied"\n'


def test_a_ship_whose_thrusters_lag_is_identified_from_the_force_it_applied(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The project's FMU with rate limits on its forces (the command reaches the hull late,
    as through an allocator): fitted to the command, the lag goes into the masses (M22 and
    M33 more than 10 % off); with ``[applied]`` naming the force the plant applied, M and D
    come out within 1 % and the manoeuvres are kept with both forces."""
    import json

    import pandas as pd

    from fmus.build import cached_fmu
    from scenarios.identify import identify

    src = DEFAULT_PORTS
    late = tmp_path / "late.toml"
    late.write_text(src.read_text() + LAGGING)
    res = identify(str(cached_fmu()), str(late), speed=2.0, duration=1500.0)
    assert res["forces"] == "commanded"
    off = [abs(res["fit"].theta[k] / TRUE[k] - 1) for k in ("m22", "m33")]
    assert min(off) > 0.10, off
    told = tmp_path / "told.toml"
    told.write_text(src.read_text() + LAGGING + APPLIED)
    code, out, err = run_cli(capsys, "identify", "--ship", str(cached_fmu()), "--ports",
                             str(told), "--out", str(tmp_path / "o"), "--duration", "1500")
    assert code == 0, err
    doc = json.loads((tmp_path / "o" / "identify.json").read_text())
    assert doc["forces"] == "applied"
    for k in ("m11", "m22", "m33", "d11", "d22", "d33"):
        assert doc["estimates"][k] == pytest.approx(TRUE[k], rel=0.01), k
    df = pd.read_parquet(tmp_path / "o" / "manoeuvres.parquet")
    assert set(df["manoeuvre"]) == {"surge", "multisine", "turn", "zigzag"}
    z = df[df["manoeuvre"] == "zigzag"]
    # the rate limit shows: the applied yaw moment lags the switched command
    assert (z["tau_N"] - z["tau_N_applied"]).abs().max() > 0.5 * z["tau_N"].abs().max()


@pytest.mark.parametrize(("section", "message"), [
    ('[applied]\nX = "X_applied"\nY = "Y_applied"\nN = "tau_N"\n',
     "[applied] N = 'tau_N': FMU ShipPlant.fmu has no Real output 'tau_N'"),
    ('[applied]\nX = "X_applied"\nY = "Y_applied"\nN = "psi"\n',
     "[applied] N = 'psi': [pose] psi already maps that FMU variable"),
    ('[applied]\nX = "X_applied"\nY = "Y_applied"\n', "[applied] is missing 'N'"),
])
def test_a_bad_applied_section_is_one_line_naming_it(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture,
                                                    section: str, message: str) -> None:
    """``[applied]`` names outputs of the ship, each once; else one line naming the map."""
    from fmus.build import cached_fmu

    src = DEFAULT_PORTS
    pm = tmp_path / "ship.toml"
    pm.write_text(src.read_text() + section)
    code, out, err = run_cli(capsys, "identify", "--ship", str(cached_fmu()), "--ports",
                             str(pm))
    assert code == 2
    assert message in one_error_line(err)
    assert str(pm) in err


def test_identify_sets_calm_water_through_the_map() -> None:
    """``[environment]``: identify's conditions are no current and, where the map names the
    wave height, no waves, in the FMU's own units (``FMU = (SI - offset) / scale``)."""
    pm = PortMap.from_dict({
        "forces": {"X": "a", "Y": "b", "N": "c"}, "pose": {"x": "x", "y": "y", "psi": "p"},
        "environment": {"current_north": "vn", "current_east": "ve",
                        "wave_height": {"name": "Hs_ft", "scale": 0.3048, "offset": 0.5}}})
    assert pm.calm_start() == {"vn": 0.0, "ve": 0.0, "Hs_ft": pytest.approx(-0.5 / 0.3048)}


def _turning_run(tmp: Path, capsys: pytest.CaptureFixture, extra: str,
                 t_end: int) -> pd.DataFrame:
    """Our FMU through its port map plus ``extra``, on a path east while the ship starts
    heading north (it has to turn), for ``t_end`` seconds: the case's time series."""
    import pandas as pd

    from fmus.build import cached_fmu

    src = DEFAULT_PORTS
    pm = tmp / "ship.toml"
    pm.write_text(src.read_text() + extra)
    (tmp / "s.csv").write_text(CASE.replace("0,0,2500,0,1000,0,", "0,0,0,2500,0,1000,")
                               .replace(",600,", f",{t_end},"))
    code, _, err = run_cli(capsys, "run", str(tmp / "s.csv"), "--ship", str(cached_fmu()),
                           "--ports", str(pm), "--out", str(tmp / "o"), "--no-progress",
                           "--outputs", "parquet")
    assert code == 0, err
    return pd.read_parquet(tmp / "o" / "a" / "timeseries.parquet")


def test_a_run_records_the_force_a_ship_reports_applying(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    """A ship whose map has ``[applied]`` (the project's FMU under a yaw-rate limit, through
    a port map): each case records ``tau_*_applied``, row k the force over [t_k, t_k+1),
    which is what the plant's own limit makes of the request: never faster than its rate."""
    ts = _turning_run(tmp_path, capsys, "[start]\nN_rate_max = 20000.0\n" + APPLIED, 60)
    assert "saturated" not in ts
    a, req = ts["tau_N_applied"].to_numpy()[:-1], ts["tau_N"].to_numpy()[:-1]
    assert np.max(np.abs(np.diff(a))) <= 20000.0 * 0.1 * (1 + 1e-9)
    assert np.max(np.abs(req - a)) > 1e5  # the request jumps further than the limit allows
    assert ts["tau_X_applied"].to_numpy()[:-1] == pytest.approx(ts["tau_X"].to_numpy()[:-1])


def test_an_applied_force_in_ned_is_rotated_into_the_body_frame(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``[applied] frame = "ned"``: the reported force is taken as north/east and rotated into
    {b} by the heading reported after the step, ``R(psi)^T [F_n, F_e]``.  Our FMU reports its
    body force; declared as north/east, it comes back rotated by exactly that."""
    ts = _turning_run(tmp_path, capsys,
                      APPLIED.replace("[applied]\n", '[applied]\nframe = "ned"\n'), 30)
    X, Y = ts["tau_X"].to_numpy()[:-1], ts["tau_Y"].to_numpy()[:-1]
    psi = ts["os_psi"].to_numpy()[1:]  # the heading after the step, where it was read
    assert np.ptp(psi) > 0.05  # the ship turns: the rotation is not the identity
    c, s = np.cos(psi), np.sin(psi)
    assert ts["tau_X_applied"].to_numpy()[:-1] == pytest.approx(c * X + s * Y, abs=1e-6)
    assert ts["tau_Y_applied"].to_numpy()[:-1] == pytest.approx(-s * X + c * Y, abs=1e-6)
