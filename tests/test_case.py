"""A case resolved once (docs/design.md): ``Scenario.case`` holds the path, its heading, the
circles with their encounter classes and COLREG logic and the margin; the VS, the metrics
and the encounters read them from there and see the same circles."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from guidance.colreg import classify
from guidance.params import modified_sigma
from scenarios.scenario import load, virtual_vessel

ROOT = Path(__file__).resolve().parent.parent
HEADER = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
          "obstacle_r,dt,os_margin")
def _case(tmp_path: Path, margin: str = "25") -> object:
    # a path to the south-west of north (x north, y east), not along an axis
    L = math.hypot(7000.0, 6000.0)
    T, N = (7000.0 / L, -6000.0 / L), (6000.0 / L, 7000.0 / L)  # N = S T: to starboard
    heading = math.atan2(T[1], T[0])
    ho = (6000.0 * T[0], 6000.0 * T[1])  # on the path ahead, coming down it
    gw = (3000.0 * T[0] + 2500.0 * N[0], 3000.0 * T[1] + 2500.0 * N[1])  # starboard bow
    (tmp_path / "s.csv").write_text(
        HEADER + f"\na,unicycle,modified_obstacle,los,0,0,7000,-6000,2000,-1700,100,0.1,"
        f"{margin}\n")
    (tmp_path / "s.targets.csv").write_text(
        "id,target,x,y,course,speed,r\n"
        f"a,HO,{ho[0]!r},{ho[1]!r},{heading + math.pi!r},2,150\n"
        f"a,GW,{gw[0]!r},{gw[1]!r},{heading - math.pi / 2!r},2,120\n")
    return load(tmp_path / "s.csv")[0]


def test_the_case_is_resolved_once_and_a_changed_scenario_resolves_anew(tmp_path: Path
                                                                         ) -> None:
    sc = _case(tmp_path)
    assert sc.case is sc.case
    moved = replace(sc, end=(7000.0, 6000.0))
    assert moved.case is not sc.case
    assert moved.case.heading == pytest.approx(math.atan2(6000.0, 7000.0), abs=1e-15)


def test_heading_classes_and_colreg_logic_are_those_of_the_rules(tmp_path: Path) -> None:
    sc = _case(tmp_path)
    case = sc.case
    T = case.path.T
    assert case.heading == math.atan2(T[1], T[0])
    assert T == pytest.approx((7000 / math.hypot(7000, 6000), -6000 / math.hypot(7000, 6000)),
                              abs=1e-15)
    # the static obstacle first, then the targets in file order, each classified by the
    # rules at t = 0 (docs/equations.md §9b)
    assert [c.name for c in case.circles] == ["obstacle", "HO", "GW"]
    want = [classify(sc.start, case.heading, sc.config.vs.u_d, (t.x, t.y), t.course, t.speed)
            for t in sc.targets]
    assert case.classes == ["static", *want] == ["static", "head_on", "crossing_give_way"]
    # COLREG on (targets given): head-on and give-way start at l = -1 and keep it
    # (docs/equations.md §9c)
    assert case.logic == [None, -1, -1] and case.fixed == [False, True, True]
    assert [c.r for c in case.circles] == [100.0, 150.0, 120.0]


def test_the_vs_sees_the_circles_the_case_describes_margin_included(tmp_path: Path) -> None:
    """The radii the VS steers by are the case's plus its margin, and each modified circle's
    shift is the case's sigma of that grown radius: the escort metric measures the circle
    the VS really steers around (before, it took 0.4 r of the bare radius)."""
    sc = _case(tmp_path, "25")
    case = sc.case
    assert case.margin == 25.0
    vs = virtual_vessel(sc, sc.config.vs)
    assert list(vs.radii) == [c.r + 25.0 for c in case.circles]
    assert vs.sigmas == [case.sigma(c.r + 25.0) for c in case.circles]
    assert vs.sigmas == [modified_sigma(c.r + 25.0) for c in case.circles]
    assert vs.sigmas[1] == pytest.approx(0.4 * 175.0)
    assert list(vs.initial_logics)[1:] == [-1, -1]


def test_the_escort_metric_measures_the_circle_the_vs_steers_around(tmp_path: Path) -> None:
    """_steered_clearance against the VS's own modified circle, computed here by hand from
    the VS's centre shift and radius, on a recorded series of VS and target positions."""
    import pandas as pd

    from scenarios.encounters import _steered_clearance

    sc = _case(tmp_path, "25")
    vs = virtual_vessel(sc, sc.config.vs)
    tg = sc.targets[0]
    rng = np.random.default_rng(3)
    n = 50
    df = pd.DataFrame({"vs_x": rng.uniform(0, 7000, n), "vs_y": rng.uniform(-6000, 0, n),
                       f"tgt_{tg.name}_x": rng.uniform(0, 7000, n),
                       f"tgt_{tg.name}_y": rng.uniform(-6000, 0, n),
                       f"vs_l_{tg.name}": rng.choice([-1.0, 1.0], n),
                       f"clearance_vs_{tg.name}": np.zeros(n)})
    got = _steered_clearance(sc, df, tg)
    sg, r, N = vs.sigmas[1], vs.radii[1], vs.path.N
    cx = df[f"tgt_{tg.name}_x"] + df[f"vs_l_{tg.name}"] * sg * N[0]
    cy = df[f"tgt_{tg.name}_y"] + df[f"vs_l_{tg.name}"] * sg * N[1]
    want = np.hypot(df["vs_x"] - cx, df["vs_y"] - cy) - (r + sg)
    np.testing.assert_allclose(got, want.to_numpy(), rtol=0, atol=1e-9)
