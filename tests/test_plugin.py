"""Designs as plug-ins (docs/plugins.md): the protocol through the command line, entry points,
the failures a plug-in can have, the built-ins through the protocol, and the certified promise
of the barrier on top of a nominal that avoids nothing."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from guidance.nominals import LOS
from guidance.plugin import Command, Nominal, Situation, load_plugin, registered
from scenarios.cli import DESIGN_CHOICES
from scenarios.imazu import DESIGNS
from scenarios.scenario import ScenarioError, load, run_scenario
from tests.test_hardening import HEADER, one_error_line, run_cli

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "examples" / "plugins" / "straight.py"
TGT_HEADER = "id,target,x,y,course,speed,r,model,t_start"
U = 2.2791297237327606


def _head_on(tmp: Path, nominal: str, barriers: tuple[str, ...] = ("none", "modified_obstacle"),
             t_end: float | None = None) -> Path:
    """A short head-on encounter (1600 m path, target from its end, r = 100 m), one row per
    barrier."""
    head = HEADER + (",t_end" if t_end is not None else "")
    rows, tg = [head], [TGT_HEADER]
    for b in barriers:
        cid = f"{nominal}_{b}"
        rows.append(f"{cid},variable_speed_unicycle,{b},{nominal},0,0,1600,0,,,,0.2"
                    + (f",{t_end}" if t_end is not None else ""))
        tg.append(f"{cid},T1,1600,0,{math.pi!r},{U!r},100,kinematic,0")
    csv = tmp / f"{nominal}.csv"
    csv.write_text("\n".join(rows) + "\n")
    (tmp / f"{nominal}.targets.csv").write_text("\n".join(tg) + "\n")
    return csv


def _plugin(tmp: Path, name: str, body: str, period: float = 1.0, budget: float = 1.0) -> Path:
    f = tmp / f"{name}.py"
    f.write_text(textwrap.dedent(f"""\
        import math, time
        from guidance.plugin import Command, Nominal

        class P(Nominal):
            name = {name!r}
            period = {period!r}
            budget = {budget!r}

            def command(self, s):
        """) + textwrap.indent(textwrap.dedent(body), " " * 8))
    return f


def test_a_path_follower_collides_alone_and_is_kept_clear_by_the_barrier(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The example plug-in through the command line: unfiltered it runs into the head-on
    target; under the modified-obstacle barrier the same nominal keeps the certified promise."""
    csv = _head_on(tmp_path, "straight")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(csv), "--plugin", str(STRAIGHT), "--out", str(out),
                           "--outputs", "csv", "--no-progress")
    assert code == 0, err
    s = pd.read_csv(out / "summary.csv").set_index("id")
    assert s.loc["straight_none", "min_clearance_vs"] < -50.0  # straight through the circle
    assert s.loc["straight_none", "design"] == "variable_speed_unicycle+none+straight"
    assert s.loc["straight_modified_obstacle", "min_clearance_vs_certified"] >= 0.0
    assert s.loc["straight_modified_obstacle", "infeasible_steps"] == 0
    assert "unfiltered (barrier = none)" in err
    # the unfiltered VS steered exactly the path's course: it never turned
    df = pd.read_csv(out / "straight_none" / "timeseries.csv")
    assert np.abs(df["vs_y"]).max() < 1e-9


def test_an_unknown_nominal_lists_the_known_ones(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    csv = _head_on(tmp_path, "nosuch", ("none",))
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    msg = one_error_line(err)
    assert code == 2 and not (tmp_path / "o").exists()
    assert msg.startswith(f"{csv}: row 2 (id nosuch_none): column nominal: nominal 'nosuch' is "
                          "not registered (known: colreg, heading, los, sbmpc"), msg
    assert "--plugin FILE.py" in msg and "shipcosim.nominals" in msg


def test_a_plugin_may_not_take_a_builtin_name(tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    f = _plugin(tmp_path, "los", "return Command(0.0, 1.0)\n")
    code, _, err = run_cli(capsys, "run", str(_head_on(tmp_path, "los", ("none",))),
                           "--plugin", str(f), "--out", str(tmp_path / "o"))
    assert code == 2
    assert one_error_line(err) == (f"plugin {f}: nominal 'los' is already registered by "
                                   "shipcosim (built in)")


def test_a_broken_plugin_file_names_its_line(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "broken.py"
    f.write_text("import math\n\nraise RuntimeError('no licence')\n")
    code, _, err = run_cli(capsys, "run", str(_head_on(tmp_path, "x", ("none",))),
                           "--plugin", str(f), "--out", str(tmp_path / "o"))
    assert code == 2
    assert one_error_line(err) == f"--plugin {f}: line 3: RuntimeError: no licence"
    code, _, err = run_cli(capsys, "run", str(_head_on(tmp_path, "x", ("none",))),
                           "--plugin", str(tmp_path / "missing.py"), "--out",
                           str(tmp_path / "o"))
    assert code == 2 and one_error_line(err) == f"--plugin {tmp_path / 'missing.py'}: no such file"


@pytest.mark.parametrize(("name", "body", "budget", "says"), [
    ("raiser", "if s.t > 30: raise ValueError('lost the plot')\n"
               "return Command(s.path.course, s.u_d)\n", 1.0,
     "raised ValueError: lost the plot"),
    ("nanner", "return Command(math.nan if s.t > 30 else 0.0, s.u_d)\n", 1.0,
     "returned a command that is not finite (course nan, speed 2.279"),
    ("notacommand", "return (0.0, 1.0) if s.t > 30 else Command(0.0, s.u_d)\n", 1.0,
     "returned tuple, not a Command"),
    ("sleeper", "if s.t > 30: time.sleep(0.5)\nreturn Command(0.0, s.u_d)\n", 0.1,
     "a call took longer than its budget of 0.1 s (stopped)"),
    ("spinner", "while s.t > 30: pass\nreturn Command(0.0, s.u_d)\n", 0.2,
     "a call took longer than its budget of 0.2 s (stopped)"),
])
def test_a_failing_plugin_stops_its_case_and_keeps_what_ran(
        tmp_path: Path, capsys: pytest.CaptureFixture, name: str, body: str, budget: float,
        says: str) -> None:
    """Each failure is one line naming the nominal, its file and the time; exit 1; the time
    series up to the failure is written (a plug-in that never returns is interrupted)."""
    f = _plugin(tmp_path, name, body, budget=budget)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(_head_on(tmp_path, name, ("none",))),
                           "--plugin", str(f), "--out", str(out), "--outputs", "csv",
                           "--no-progress")
    assert code == 1, err
    line = [ln for ln in err.splitlines() if ln.startswith("shipcosim: error: case")]
    assert len(line) == 1, err
    assert f"nominal {name!r} (plugin {f}) at t = 31 s: {says}" in line[0], line[0]
    s = pd.read_csv(out / "summary.csv")
    assert s.loc[0, "stop_reason"] == "error"
    df = pd.read_csv(out / f"{name}_none" / "timeseries.csv")
    assert 150 <= len(df) <= 160 and df["t"].iloc[-1] <= 31.0  # every step up to t = 31 s


def test_an_installed_package_registers_through_its_entry_point(tmp_path: Path) -> None:
    """A real package installed (pip, into a target folder on PYTHONPATH) with an entry point
    in the group shipcosim.nominals: its nominal runs without --plugin."""
    pkg = tmp_path / "src"
    (pkg / "halfspeed").mkdir(parents=True)
    (pkg / "halfspeed" / "__init__.py").write_text(textwrap.dedent("""\
        from guidance.plugin import Command, Nominal

        class Half(Nominal):
            name = "halfspeed"

            def command(self, s):
                return Command(s.path.los_course, 0.5 * s.u_d)
        """))
    (pkg / "pyproject.toml").write_text(textwrap.dedent("""\
        [build-system]
        requires = ["setuptools>=61"]
        build-backend = "setuptools.build_meta"

        [project]
        name = "halfspeed"
        version = "1.0"

        [project.entry-points."shipcosim.nominals"]
        halfspeed = "halfspeed"
        """))
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-index", "--no-build-isolation", "--target", str(site), str(pkg)],
                   check=True, capture_output=True)
    csv = _head_on(tmp_path, "halfspeed", ("none",), t_end=400)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    r = subprocess.run([sys.executable, "-m", "scenarios.cli", "run", str(csv), "--out",
                        str(tmp_path / "out"), "--outputs", "csv", "--no-progress"],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(tmp_path / "out" / "halfspeed_none" / "timeseries.csv")
    speed = np.hypot(df["vs_x_dot"], df["vs_y_dot"])
    # unfiltered, the VS slows from u_d at its largest rate (0.01 m/s2) to 0.5 u_d
    rate = np.diff(speed) / 0.2
    assert speed.iloc[0] == pytest.approx(U) and abs(speed.iloc[-1] - 0.5 * U) < 1e-4
    assert rate.min() >= -0.01 - 1e-12 and rate[:100].max() == pytest.approx(-0.01)


class _Recorder(LOS):
    """The LOS law through the protocol, at every step, keeping what it saw."""

    name = "los_protocol_recorder"

    def reset(self) -> None:
        self.seen: list[Situation] = []

    def command(self, s: Situation) -> Command:
        self.seen.append(s)
        return super().command(s)


def test_los_through_the_protocol_is_the_inline_law_and_sees_the_measured_state(
        tmp_path: Path) -> None:
    """The same case with the inline LOS nominal and with the LOS law through the protocol:
    positions within 1e-9 m.  What the plug-in saw at each t is the recorded state: the own
    ship, the VS and the target as the time series has them at that t."""
    from guidance import plugin

    plugin.register(_Recorder, "tests/test_plugin.py")
    rows = [HEADER]
    tg = [TGT_HEADER]
    for nom in ("los", "los_protocol_recorder"):
        rows.append(f"{nom},variable_speed_unicycle,modified_obstacle,{nom},0,0,1600,0,,,,0.2")
        tg.append(f"{nom},T1,1600,300,{math.pi!r},{U!r},100,kinematic,0")
    (tmp_path / "c.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "c.targets.csv").write_text("\n".join(tg) + "\n")
    inline, proto = load(tmp_path / "c.csv")
    a = run_scenario(inline).df
    from scenarios.scenario import build

    system, vs = build(proto)
    rec = vs.plugin
    b = run_scenario(proto, built=(system, vs)).df
    assert len(a) == len(b)
    for c in ("vs_x", "vs_y", "os_x", "os_y"):
        assert np.abs(a[c].to_numpy() - b[c].to_numpy()).max() <= 1e-9, c
    assert isinstance(rec, _Recorder) and len(rec.seen) == len(b)
    for s in rec.seen[::97]:
        row = b.loc[round(s.t, 9)] if round(s.t, 9) in b.index else b.iloc[
            int(np.argmin(np.abs(b.index.to_numpy() - s.t)))]
        assert (s.own.x, s.own.y, s.own.psi) == (row["os_x"], row["os_y"], row["os_psi"])
        assert (s.vs.x, s.vs.y) == (row["vs_x"], row["vs_y"])
        assert (s.targets[0].x, s.targets[0].y) == (row["tgt_T1_x"], row["tgt_T1_y"])
        assert s.targets[0].encounter == "head_on" and s.targets[0].r == 100.0
        assert s.targets[0].course == pytest.approx(math.pi)


def test_the_designs_the_cli_offers_are_the_generators() -> None:
    assert DESIGN_CHOICES == tuple(DESIGNS)
    assert {"los", "heading", "colreg", "sbmpc"} <= set(registered())


def test_the_committed_sbmpc_suites_are_the_generators_output() -> None:
    from guidance.params import U_D
    from scenarios import imazu

    for design, stem in (("sbmpc", "imazu_sbmpc"), ("sbmpc-unfiltered", "imazu_sbmpc_none")):
        cases = imazu.generate(U_D, 200.0, design=design)
        assert (ROOT / "scenarios" / f"{stem}.csv").read_text() == imazu.scenario_text(cases)
        assert (ROOT / "scenarios" / f"{stem}.targets.csv").read_text() == \
            imazu.targets_text(cases)


@settings(max_examples=4, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(miss=st.floats(-60.0, 60.0), course=st.floats(0.0, 360.0),
       speed=st.floats(0.3, 1.2), tcpa=st.floats(150.0, 400.0))
def test_the_barrier_keeps_its_promise_on_a_nominal_that_avoids_nothing(
        tmp_path: Path, miss: float, course: float, speed: float, tcpa: float) -> None:
    """Random encounters (a target placed to be within ``miss`` of the own path's middle when
    the own ship gets there; starts the scenario format refuses are not encounters), the
    path-following plug-in under the barrier: the clearance stays non-negative up to the
    first infeasible step."""
    load_plugin(str(STRAIGHT))
    chi, sp = math.radians(course), speed * U
    mx, my = U * tcpa, miss
    x, y = mx - tcpa * sp * math.cos(chi), my - tcpa * sp * math.sin(chi)
    d = Path(tempfile.mkdtemp(dir=tmp_path))  # hypothesis may run one example twice
    (d / "c.csv").write_text(HEADER + ",t_end\n" + "rnd,variable_speed_unicycle,"
                             f"modified_obstacle,straight,0,0,{2 * U * tcpa!r},0,,,,0.2,"
                             f"{2 * tcpa + 200!r}\n")
    (d / "c.targets.csv").write_text(TGT_HEADER + f"\nrnd,T1,{x!r},{y!r},{chi!r},{sp!r},80,"
                                     "kinematic,0\n")
    try:
        (sc,) = load(d / "c.csv")
    except ScenarioError:  # a start the format refuses (inside or closing on the circle)
        reject()
    m = run_scenario(sc).metrics
    assert float(m["min_clearance_vs_certified"]) >= -1e-6, m  # type: ignore[arg-type]


def test_the_example_plugin_is_a_registered_nominal() -> None:
    names = load_plugin(str(STRAIGHT))
    assert names == ["straight"]
    cls = registered()["straight"].cls
    assert issubclass(cls, Nominal) and cls.period == 1.0


def test_the_fast_makers_give_the_protocols_own_immutable_instances() -> None:
    """``guidance.plugin.maker``: what the VS builds a situation with equals, hashes and
    pickles as the dataclass's own constructor does, and is as immutable."""
    import dataclasses
    import pickle

    from guidance import plugin as p

    ship = (1.0, 2.0, 0.5, 3.0, 0.1, 0.01, 0.6, 3.1)
    vessel = (1.0, 2.0, 0.5, 3.0, 2.6, 1.4)
    path = ((0.0, 0.0), (100.0, 0.0), 0.0, 10.0, -2.0, 0.1)
    target = ("T1", 5.0, 6.0, 1.0, 2.0, 1.1, 1.7, 150.0, "head_on", (5.0, 6.0, 200.0))
    static = (7.0, 8.0, 50.0, (7.0, 8.0, 60.0))
    for cls, make, values in ((p.ShipState, p.make_ship, ship),
                              (p.VesselState, p.make_vessel, vessel),
                              (p.PathState, p.make_path, path),
                              (p.TargetState, p.make_target, target),
                              (p.StaticObstacle, p.make_static, static)):
        fast, own = make(*values), cls(*values)
        assert type(fast) is cls and fast == own and hash(fast) == hash(own)
        assert repr(fast) == repr(own) and pickle.loads(pickle.dumps(fast)) == own
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(fast, dataclasses.fields(cls)[1].name, 0.0)
    parts = (0.5, 3.0, p.make_ship(*ship), p.make_vessel(*vessel), p.make_path(*path),
             (p.make_target(*target),), (p.make_static(*static),))
    own = Situation(0.5, 3.0, p.ShipState(*ship), p.VesselState(*vessel), p.PathState(*path),
                    (p.TargetState(*target),), (p.StaticObstacle(*static),))
    assert p.make_situation(*parts) == own and type(p.make_situation(*parts)) is Situation
