"""``shipcosim search`` (docs/search.md): the encounter placement against a by-hand CPA, each
method on a synthetic objective with a known minimum, bad specs, the worst suite rerun, a
client killed and resumed and two clients on one SQLite storage (a real scheduler and real
workers on loopback)."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from guidance.targets import Target
from scenarios.cli import main
from scenarios.search import (
    ask,
    check_search,
    fail_stale,
    finished,
    new_client,
    objective,
    open_study,
    tell,
)
from scenarios.searchmethods import method
from scenarios.searchspace import cpa_of, place
from tests.test_hardening import killed_while_writing, one_error_line, one_line, run_cli, tree

HEAD = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,obstacle_r,dt"
PARAMS = ["--param", "T1.tcpa=200:500", "--param", "T1.dcpa=-300:300"]


def _case(tmp: Path, t_end: float = 500.0) -> Path:
    """A short crossing from starboard (thesis design, dt 0.5 s)."""
    csv = tmp / "c.csv"
    csv.write_text(f"{HEAD},t_end\ncross,unicycle,modified_obstacle,los,0,0,2000,0,,,,0.5,"
                   f"{t_end}\n")
    (tmp / "c.targets.csv").write_text("id,target,x,y,course,speed,r,model,t_start\n"
                                       "cross,T1,800,1200,4.71238898038469,2.0,120,kinematic,0\n")
    return csv


# ================================================================ placement by tcpa and dcpa
@settings(max_examples=60, deadline=None)
@given(heading=st.floats(-math.pi, math.pi), u_d=st.floats(0.5, 5.0),
       course=st.floats(-math.pi, math.pi), speed=st.floats(0.2, 6.0),
       tcpa=st.floats(50.0, 2000.0), dcpa=st.floats(-800.0, 800.0),
       t_start=st.sampled_from([0.0, 0.0, 30.0]))
# (found by hypothesis: a grid from t_start = 30 s with no sample at tcpa = 50.875 s missed
# the CPA of a target overtaking along the path at 1 m/s by half a step, 5 mm)
@example(heading=0.0, u_d=1.0, course=0.0, speed=2.0, tcpa=50.875, dcpa=0.0, t_start=30.0)
@example(heading=0.0, u_d=1.0, course=0.0, speed=2.0, tcpa=50.875, dcpa=1.0, t_start=30.0)
def test_a_placed_target_meets_the_own_ship_at_tcpa_with_miss_dcpa(
        heading: float, u_d: float, course: float, speed: float, tcpa: float, dcpa: float,
        t_start: float) -> None:
    """The straight lines sampled by hand every 0.01 s on a grid through ``tcpa`` (40 s either
    side, from the target's start): the least distance comes at ``tcpa`` and is ``|dcpa|``,
    the target ahead of the own ship (along its path) exactly when ``dcpa > 0``; ``cpa_of``
    gives both back."""
    T = (math.cos(heading), math.sin(heading))
    vx, vy = speed * math.cos(course), speed * math.sin(course)
    if math.hypot(vx - u_d * T[0], vy - u_d * T[1]) < 0.05:
        return  # no relative motion to speak of: refused (tested below)
    start = (120.0, -40.0)
    x, y = place(start, T, u_d, course, speed, tcpa, dcpa, t_start)
    ts = tcpa + 0.01 * np.arange(-4000, 4001)
    ts = ts[ts >= t_start]
    ox, oy = start[0] + u_d * T[0] * ts, start[1] + u_d * T[1] * ts
    tx, ty = x + vx * (ts - t_start), y + vy * (ts - t_start)
    d = np.hypot(tx - ox, ty - oy)
    k = int(np.argmin(d))
    assert abs(ts[k] - tcpa) < 0.02 or abs(d[k] - abs(dcpa)) < 1e-6
    assert d[k] == pytest.approx(abs(dcpa), abs=1e-3)
    ahead = (tx[k] - ox[k]) * T[0] + (ty[k] - oy[k]) * T[1]
    if abs(ahead) > 1e-3:
        assert (ahead > 0) == (dcpa > 0)
    tc, dc = cpa_of(start, T, u_d, Target("T", x, y, course, speed, 100.0, t_start=t_start))
    assert tc == pytest.approx(tcpa, rel=1e-9, abs=1e-6)
    assert dc == pytest.approx(dcpa, rel=1e-9, abs=1e-6)


def test_a_target_with_no_relative_motion_cannot_be_placed() -> None:
    from scenarios.searchspace import SearchError

    with pytest.raises(SearchError, match="no relative motion"):
        place((0.0, 0.0), (1.0, 0.0), 2.0, 0.0, 2.0, 300.0, 100.0)


def test_the_colreg_objective_is_the_least_target_score() -> None:
    row = {"stop_reason": "end_of_path", "min_clearance_os": 12.0}
    ok = {"cpa_os": 40.0, "colreg_ok": True}
    assert objective("colreg", row, [ok, {"cpa_os": 25.0, "colreg_ok": True}]) == 25.0
    assert objective("colreg", row, [ok, {"cpa_os": 80.0, "colreg_ok": False}]) == -1.0
    assert objective("colreg", row, [ok, {"cpa_os": -30.0, "colreg_ok": False}]) == -31.0
    assert objective("time_lost", row | {"time_lost": 200.0}, [], 600.0) == 400.0
    assert objective("time_lost", row | {"time_lost": math.nan}, [], 600.0) == -600.0
    # a run that never arrived ranks below every run that did, however late: with t_end
    # 2400 s an arrival loses less than 2400 s (objective above -1800), so it scores -1800
    never = objective("time_lost", row | {"time_lost": math.nan}, [], 600.0, 2400.0)
    assert never == -1800.0
    assert never < objective("time_lost", row | {"time_lost": 2399.0}, [], 600.0, 2400.0)
    assert objective("time_lost", row | {"time_lost": math.nan}, [], 600.0, 900.0) == -600.0
    assert math.isnan(objective("min_clearance_os", {"stop_reason": "error"}, []))


def test_the_horizon_is_the_cases_t_end_at_the_searched_values(tmp_path: Path) -> None:
    """A run that never arrived scores against the case's simulated time: its ``t_end``, the
    searched ``t_end``, or without one 3 path lengths at the searched ``u_d`` plus 100 s."""
    from scenarios.search import horizon

    def search(csv: Path, specs: list[str]) -> Any:
        return check_search(csv, "cross", specs, "time_lost", 4, "random", tmp_path / "o")

    s = search(_case(tmp_path, 700.0), PARAMS[1::2])
    assert horizon(s, {"T1.tcpa": 300.0, "T1.dcpa": 0.0}) == 700.0
    s = search(_case(tmp_path, 700.0), ["t_end=400:900"])
    assert horizon(s, {"t_end": 812.5}) == 812.5
    csv = _case(tmp_path)
    csv.write_text(csv.read_text().replace(",t_end\n", "\n").replace(",500.0\n", "\n"))
    s = search(csv, ["u_d=1:4"])
    assert horizon(s, {"u_d": 2.5}) == pytest.approx(3.0 * 2000.0 / 2.5 + 100.0)


# ================================================================ the methods, synthetic
@pytest.mark.parametrize("name", ["random", "cem", "cmaes", "tpe"])
def test_each_method_finds_the_minimum_of_a_synthetic_objective(tmp_path: Path,
                                                                name: str) -> None:
    """The search's own ask-and-tell on its database, the objective a paraboloid with its
    minimum at T1.tcpa = 320, T1.dcpa = 75 (no simulation): the best point found in 160
    evaluations is within 6 % of the box of it (random: 15 %)."""
    s = check_search(_case(tmp_path), "cross", PARAMS[1::2], "min_clearance_os", 160, name,
                     tmp_path / "o", seed=3, batch=8, storage="memory")
    s.out.mkdir()
    study = open_study(s)
    meth = None if name == "tpe" else method(name, 2, s.seed, s.batch)
    client = new_client()
    batch = 0
    while (n := min(s.batch, s.budget - finished(study)[0])) > 0:
        trials = ask(s, study, meth, n, client, batch)
        vals = []
        for t in trials:
            x = s.point(t.params)
            v = float((x[0] - 0.4) ** 2 + (x[1] - 0.625) ** 2)
            tell(s, study, t, v)
            vals.append(v)
        if meth is not None:
            meth.tell([s.point(t.params) for t in trials], vals)
        batch += 1
    assert finished(study) == (160, 0)
    best = study.best_trial.params
    err = math.hypot((best["T1.tcpa"] - 320.0) / 300.0, (best["T1.dcpa"] - 75.0) / 600.0)
    assert err < (0.15 if name == "random" else 0.06), (name, best)


def test_cem_starts_a_batch_with_the_candidates_nearest_its_elite() -> None:
    """With fewer workers than candidates, the first of a ``cem`` batch run first: they come
    in order of their density under the mixture fitted to the elite, the most likely first,
    so that a batch's first runs are those nearest the failures found so far."""
    meth = method("cem", 2, 7, 8)
    rng = np.random.default_rng(1)
    xs = rng.uniform(size=(24, 2))
    # the objective is lowest near (0.2, 0.8): the elite lies there
    hist = [(i // 8, x, float(np.hypot(x[0] - 0.2, x[1] - 0.8))) for i, x in enumerate(xs)]
    pts = meth.ask(list(range(24, 32)), hist)
    assert len(pts) == 8 and all(np.all((p >= 0.0) & (p <= 1.0)) for p in pts)
    gmm = meth._fit([(x, v) for _, x, v in hist])  # type: ignore[attr-defined]
    dens = gmm.score_samples(np.array(pts))
    assert np.all(np.diff(dens) <= 0.0), dens
    near = [float(np.hypot(p[0] - 0.2, p[1] - 0.8)) for p in pts]
    assert near[0] < np.median(near) <= max(near[-2:])


# ================================================================ bad specs
@pytest.mark.parametrize(("extra", "says"), [
    (["--param", "T9.speed=1:2"], "--param T9.speed: case cross has no target T9 (it has: T1)"),
    (["--param", "T1.tcpa=500:500"], "--param T1.tcpa: lo = 500 must be below hi = 500"),
    (["--param", "nosuch=1:2"], "--param nosuch: unknown parameter"),
    (["--param", "T1.wobble=1:2"], "--param T1.wobble: unknown field 'wobble' of a target"),
    (["--param", "T_B=-5:50"], "--param T_B"),
    (["--param", "T1.t_start=100:200", "--param", "T1.tcpa=50:300"],
     "--param T1.tcpa: lo = 50 is before T1's t_start (up to 200 s): the target would still "
     "wait at its start at the closest approach"),
    (["--param", "T1.x=0:100", "--param", "T1.dcpa=-300:300"],
     "--param T1.x: T1 is placed by its tcpa and dcpa, which set its x and y; search one or "
     "the other"),
    (["--budget", "0"], "--budget 0: must be a whole number >= 1"),
    (["--method", "annealing"], "--method 'annealing': choose one of random, cem, cmaes, tpe"),
    (["--objective", "beauty"], "--objective 'beauty': choose one of"),
    (["--threshold", "5"], "--threshold: only --objective time_lost takes one"),
    (["--objective", "time_lost", "--threshold", "-5"],
     "--threshold -5.0: must be a positive, finite number of seconds"),
    (["--objective", "time_lost", "--threshold", "0"], "--threshold 0.0: must be a positive"),
    (["--objective", "time_lost", "--threshold", "nan"], "--threshold nan: must be a positive"),
    (["--method", "random", "--compare", "random"],
     "--compare random: the search's own --method is random already"),
    (["--storage", "bogus://x"], "--storage bogus://x: cannot be opened (NoSuchModuleError: "
     "Can't load plugin: sqlalchemy.dialects:bogus)"),
    (["--storage", "not a url"], "--storage not a url: cannot be opened (ArgumentError: Could "
     "not parse SQLAlchemy URL from given URL string)"),
    (["--study", ""], "--study '': a name of 1 to 512 characters (leave it out for one made "
     "from the case, the objective, the method and the box)"),
    (["--study", "s" * 513], f"--study '{'s' * 40}'...: a name of 1 to 512 characters"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:9"],
     "--workers 2 with --scheduler tcp://127.0.0.1:9: give one (--workers starts a cluster "
     "here, --scheduler uses a running one's workers)"),
])
def test_a_bad_search_is_one_line_and_writes_nothing(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture,
                                                     extra: list[str], says: str) -> None:
    csv = _case(tmp_path)
    before = tree(tmp_path)
    argv = ["search", str(csv), "--case", "cross", "--out", str(tmp_path / "o"), *extra]
    if not any(a == "--param" for a in extra):
        argv += PARAMS
    code, _, err = run_cli(capsys, *argv)
    assert code == 2
    assert one_error_line(err).startswith(says), err
    assert tree(tmp_path) == before


LINK = ("is a symbolic link; shipcosim never writes through one (remove it, or choose "
        "another --out)")


def test_a_storage_that_cannot_be_opened_is_one_line_and_leaves_no_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """An SQLite ``--storage`` in a folder that does not exist, or at a folder, is refused
    before the cluster starts; a file that is no database is found when the study is opened,
    on the cluster: one line either way, exit 2, and no ``--out`` left behind (it was made,
    empty, for the study)."""
    csv = _case(tmp_path)
    (tmp_path / "adir").mkdir()
    (tmp_path / "notes.db").write_text("months of work\n")
    before = tree(tmp_path)
    for db, why in ((tmp_path / "no" / "s.db", f"{tmp_path / 'no'} is not a folder"),
                    (tmp_path / "adir", f"{tmp_path / 'adir'} is a folder, not a database file"),
                    (tmp_path / "notes.db", "DatabaseError: (sqlite3.DatabaseError) file is not "
                                            "a database")):
        url = f"sqlite:///{db}"
        code, _, err = run_cli(capsys, "search", str(csv), "--case", "cross", *PARAMS,
                               "--storage", url, "--workers", "1", "--out",
                               str(tmp_path / "o"), "--no-progress")
        assert code == 2
        assert one_error_line(err).startswith(f"--storage {url}: cannot be opened ({why}"), err
        assert tree(tmp_path) == before


@pytest.mark.parametrize("name", ["search.db", "search.db-wal", "worst", "progress.png",
                                  "search.parquet", ".search-client"])
def test_a_search_never_writes_through_a_link_in_its_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture, name: str) -> None:
    """A name the search writes in ``--out`` that is a symbolic link (to a folder outside, or
    to a file not there yet, which SQLite or a write would make) is one line before anything
    runs: nothing is made outside, nothing is written in ``--out``."""
    csv = _case(tmp_path)
    out, outside = tmp_path / "o", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    (out / name).symlink_to(outside if name == "worst" else outside / "x")
    code, _, err = run_cli(capsys, "search", str(csv), "--case", "cross", *PARAMS, "--budget",
                           "2", "--workers", "1", "--no-progress", "--out", str(out))
    assert code == 2
    assert one_error_line(err) == f"--out {out}: {out.resolve() / name} {LINK}"
    assert list(outside.iterdir()) == [] and [p.name for p in out.iterdir()] == [name]


@pytest.mark.parametrize(("name", "kind", "says"), [
    ("worst", "file", "exists and is not a directory"),
    ("search.parquet", "dir", "exists and is not a regular file"),
    ("progress.png", "file", "exists and was not written by a shipcosim search (no "
     ".search-client); move it away or choose another --out"),
    ("worst", "dir", "exists and was not written by a shipcosim search"),
])
def test_a_search_never_replaces_what_it_did_not_write(
        tmp_path: Path, capsys: pytest.CaptureFixture, name: str, kind: str,
        says: str) -> None:
    """A file of another kind where an output goes, or one of its outputs in a folder that no
    search wrote (no ``.search-client``): one line, and the user's file is kept as it was."""
    csv = _case(tmp_path)
    out = tmp_path / "o"
    out.mkdir()
    if kind == "dir":
        (out / name).mkdir()
        (out / name / "mine.txt").write_text("my own")
    else:
        (out / name).write_text("my own")
    before = tree(tmp_path)
    code, _, err = run_cli(capsys, "search", str(csv), "--case", "cross", *PARAMS, "--budget",
                           "2", "--workers", "1", "--no-progress", "--out", str(out))
    assert code == 2
    assert one_error_line(err).startswith(f"--out {out}: {out.resolve() / name} {says}"), err
    assert tree(tmp_path) == before


# ================================================================ end to end on a cluster
def test_a_design_that_fails_is_an_error_not_a_pass(tmp_path: Path, cluster: dict,
                                                    capsys: pytest.CaptureFixture) -> None:
    """A plug-in design that raises stops each run on an error: the search says how many,
    exits 1 as a sweep does, and does not print a least objective it does not have."""
    (tmp_path / "boom.py").write_text(
        "from guidance.plugin import Command, Nominal\n"
        "class Boom(Nominal):\n"
        "    name = 'boom_search'\n"
        "    def command(self, s):\n"
        "        if s.t > 10:\n"
        "            raise RuntimeError('kaboom')\n"
        "        return Command(course=s.path.course, speed=s.u_d)\n")
    csv = _case(tmp_path, 100.0)
    csv.write_text(csv.read_text().replace(",los,", ",boom_search,"))
    out = tmp_path / "o"
    code, text, err = run_cli(capsys, "search", str(csv), "--case", "cross", *PARAMS,
                              "--budget", "2", "--batch", "2", "--method", "random", "--keep",
                              "2", "--plugin", str(tmp_path / "boom.py"), "--scheduler",
                              cluster["address"], "--out", str(out), "--no-progress")
    assert code == 1, err
    t = pd.read_parquet(out / "search.parquet")
    assert (t["stop_reason"] == "error").all() and t["objective"].isna().all()
    assert t["error"].str.contains("kaboom").all()
    assert text.strip() == (f"2 runs in {out}/search.parquet; 0 failures (objective < 0); 2 "
                            "stopped on an error (search.parquet, column error); no objective "
                            "(no run finished without an error); no worst suite kept")


def test_time_lost_is_the_threshold_less_the_seconds_lost(
        tmp_path: Path, cluster: dict, capsys: pytest.CaptureFixture) -> None:
    """``--objective time_lost --threshold S``: each run's objective is ``S - time_lost``
    (the summary's column), a failure when it is below 0, and the closing line says that the
    least objective is not the seconds lost."""
    out = tmp_path / "o"
    code, text, err = run_cli(capsys, "search", str(_case(tmp_path, 1400.0)), "--case",
                              "cross", *PARAMS, "--objective", "time_lost", "--threshold",
                              "30", "--budget", "4", "--batch", "4", "--method", "random",
                              "--keep", "0", "--scheduler", cluster["address"], "--out",
                              str(out), "--no-progress")
    assert code == 0, err
    t = pd.read_parquet(out / "search.parquet")
    assert t["time_lost"].notna().all()
    np.testing.assert_allclose(t["objective"], 30.0 - t["time_lost"], rtol=0, atol=1e-9)
    assert f"; {int((t['objective'] < 0).sum())} failures (objective < 0); " in text
    assert (f"least objective {t['objective'].min():.4g} (time_lost: 30 s less the seconds "
            "lost)") in text


def test_the_worst_suite_reruns_to_the_searchs_rows(tmp_path: Path, cluster: dict,
                                                    capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "o"
    code, text, err = run_cli(capsys, "search", str(_case(tmp_path)), "--case", "cross",
                              *PARAMS, "--budget", "8", "--batch", "4", "--method", "cem",
                              "--keep", "2", "--scheduler", cluster["address"], "--out",
                              str(out), "--no-progress")
    assert code == 0, err
    t = pd.read_parquet(out / "search.parquet")
    assert len(t) == 8 and t["objective"].notna().all()
    assert (t["objective"] == t["min_clearance_os"]).all()
    assert set(t["batch"]) == {0, 1} and set(t["method"]) == {"cem"}
    for f in ("worst.csv", "worst.targets.csv", "search.json", "progress.png",
              "worst/report.html"):
        assert (out / f).is_file(), f
    # `shipcosim run worst.csv` gives the search's rows back
    again = tmp_path / "again"
    assert main(["run", str(out / "worst.csv"), "--out", str(again), "--outputs", "csv",
                 "--no-progress"]) == 0
    w = pd.read_csv(again / "summary.csv")
    best = t.sort_values("objective", kind="stable").head(2)
    assert len(w) == 2 and w["id"].is_unique
    for (_, a), (_, b) in zip(best.iterrows(), w.iterrows()):
        assert abs(a["min_clearance_os"] - b["min_clearance_os"]) <= 1e-9
        assert a["steps"] == b["steps"]
    assert f"8 runs in {out}/search.parquet" in text
    # the same search again with a smaller --keep: worst/ holds that suite only, no stale case
    def keep(k: str) -> tuple[int, str, str]:
        return run_cli(capsys, "search", str(tmp_path / "c.csv"), "--case", "cross", *PARAMS,
                       "--budget", "8", "--batch", "4", "--method", "cem", "--keep", k,
                       "--scheduler", cluster["address"], "--out", str(out), "--no-progress")

    (out / ".worst.left").mkdir()  # as a search killed while it swapped worst/ leaves it
    (out / ".worst.left" / "old").mkdir()
    killed_while_writing(out / "search.parquet")  # and one killed while it wrote its table
    (left,) = [q.name for q in out.glob(".search.parquet.*")]
    code, text, err = keep("1")
    assert code == 0, err
    assert not (out / ".worst.left").exists() and not (out / left).exists()
    assert (f"shipcosim: warning: --out {out}: removed what a search killed before it could "
            f"clean up had left half-written: {left}") in err.splitlines()
    assert pd.read_csv(out / "worst" / "summary.csv")["id"].tolist() == ["cross_worst1"]
    assert not (out / "worst" / "cross_worst2").exists()
    assert len(pd.read_csv(out / "worst.csv")) == 1
    code, text, err = keep("0")
    assert code == 0, err
    assert text.rstrip().endswith("; no worst suite kept")
    assert not any((out / n).exists() for n in ("worst", "worst.csv", "worst.targets.csv"))
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".search-client"]


def test_a_random_search_asks_for_more_before_its_batch_ends(
        tmp_path: Path, cluster: dict, capsys: pytest.CaptureFixture) -> None:
    """``random`` keeps the cluster fed: half a batch in flight, half a batch more is asked
    for (batches of 4, 2, 2, 2 for a budget of 10), and still every seeded point is run once:
    the ``n``-th uniform draw of ``(seed, n)`` for n = 0..9, none twice, none skipped, its
    ``candidate`` column ``n``; the database is in write-ahead-log mode."""
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "search", str(_case(tmp_path, 200.0)), "--case", "cross",
                           *PARAMS, "--budget", "10", "--batch", "4", "--method", "random",
                           "--seed", "3", "--keep", "0", "--scheduler", cluster["address"],
                           "--out", str(out), "--no-progress")
    assert code == 0, err
    t = pd.read_parquet(out / "search.parquet")
    assert t.groupby("batch").size().to_dict() == {0: 4, 1: 2, 2: 2, 3: 2}
    want = {(round(200.0 + 300.0 * x[0], 9), round(-300.0 + 600.0 * x[1], 9)) for x in (
        np.random.default_rng([3, n]).uniform(size=2) for n in range(10))}
    got = {(round(a, 9), round(b, 9)) for a, b in zip(t["T1.tcpa"], t["T1.dcpa"])}
    assert got == want
    # each run's `candidate` is the number the method drew it with, whatever order it finished
    for _, row in t.iterrows():
        x = np.random.default_rng([3, int(row["candidate"])]).uniform(size=2)
        assert (row["T1.tcpa"], row["T1.dcpa"]) == pytest.approx(
            (200.0 + 300.0 * x[0], -300.0 + 600.0 * x[1]), abs=1e-9)
    assert sorted(t["candidate"]) == list(range(10))
    with sqlite3.connect(out / "search.db") as db:
        assert db.execute("PRAGMA journal_mode").fetchone() == ("wal",)


def test_a_run_the_cluster_loses_is_sent_again(tmp_path: Path, cluster: dict,
                                              monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture) -> None:
    """The ship's files dropped from the cluster after the first run is sent: the run is sent
    again and every run of the budget finishes (none is recorded as failed)."""
    from tests.test_sweep import drop_first_files

    sent = drop_first_files(monkeypatch)
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "search", str(_case(tmp_path, 200.0)), "--case", "cross",
                           *PARAMS, "--budget", "3", "--batch", "3", "--method", "random",
                           "--keep", "0", "--scheduler", cluster["address"], "--out",
                           str(out), "--no-progress")
    assert code == 0, err
    t = pd.read_parquet(out / "search.parquet")
    assert len(t) == 3 and (t["stop_reason"] != "error").all()
    assert len(sent) >= 4 and sent.count(sent[0]) >= 2
    assert _count(out / "search.db") == {"COMPLETE": 3}


def _count(db: Path) -> dict[str, int]:
    con = sqlite3.connect(db)
    try:
        try:
            rows = con.execute("select state, count(*) from trials group by state").fetchall()
        except sqlite3.OperationalError:  # the first client has not made the schema yet
            return {}
        assert con.execute("pragma integrity_check").fetchone()[0] == "ok"
    finally:
        con.close()
    return {str(k): int(v) for k, v in rows}


def _cli(*argv: str) -> list[str]:
    return [sys.executable, "-m", "scenarios.cli", *argv]


ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))


def _start(argv: list[str], db: Path, complete: int, poll: float = 0.2,
           env: dict[str, str] | None = None) -> subprocess.Popen:
    """A search started as a user starts it (in ``env``, else :data:`ENV`), once its database
    holds ``complete`` finished runs (or after two minutes)."""
    p = subprocess.Popen(argv, env=env or ENV, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:
        if db.is_file() and _count(db).get("COMPLETE", 0) >= complete:
            break
        time.sleep(poll)
    return p


def test_a_killed_search_resumes_losing_at_most_its_batch(tmp_path: Path,
                                                          cluster: dict) -> None:
    out = tmp_path / "o"
    argv = _cli("search", str(_case(tmp_path, 300.0)), "--case", "cross", *PARAMS, "--budget",
                "24", "--batch", "4", "--method", "random", "--scheduler", cluster["address"],
                "--keep", "0", "--out", str(out), "--no-progress")
    db = out / "search.db"
    p = _start(argv, db, 6)
    p.send_signal(signal.SIGKILL)
    p.wait()
    before = _count(db)
    assert before.get("COMPLETE", 0) < 24
    r = subprocess.run(argv, env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    after = _count(db)
    # the killed client's runs in flight are failed (at most one batch), the rest finished
    assert after.get("RUNNING", 0) == 0 and after.get("FAIL", 0) <= 4
    assert after["COMPLETE"] + after.get("FAIL", 0) == 24
    assert after["COMPLETE"] >= before["COMPLETE"]
    t = pd.read_parquet(out / "search.parquet")
    assert len(t) == 24 and t["trial"].is_unique


GATE = """
import os, time
from guidance.plugin import Command, Nominal
class Gate(Nominal):
    name = {name!r}
    def reset(self):  # a run starts once the test has seen both clients in the study
        t0 = time.monotonic()
        while not os.path.exists({release!r}) and time.monotonic() - t0 < 120:
            time.sleep(0.05)
    def command(self, s):
        return Command(course=s.path.los_course, speed=s.u_d)
"""


def _clients_running(db: Path) -> set[str]:
    """The clients that have a running trial in the study's database (``meta.client``)."""
    con = sqlite3.connect(db)
    try:
        rows = con.execute("select a.value_json from trial_user_attributes a join trials t "
                           "on a.trial_id = t.trial_id where a.key = 'meta' and "
                           "t.state = 'RUNNING'").fetchall()
    except sqlite3.OperationalError:  # the first client has not made the schema yet
        return set()
    finally:
        con.close()
    return {json.loads(v)["client"] for (v,) in rows}


def test_two_searches_share_one_sqlite_storage(tmp_path: Path,
                                               cluster: dict) -> None:
    """Two clients on one study in one SQLite file, at the same time: the budget is the
    study's, every trial finished once, the database intact.  The runs wait (in a plug-in's
    ``reset``) until both clients have trials running in the study, so that they overlap
    however slow the machine: the first cannot finish the budget before the second starts."""
    db, release = tmp_path / "shared.db", tmp_path / "release"
    (tmp_path / "gate.py").write_text(GATE.format(release=str(release),
                                                  name="gate_shared_storage"))
    csv = _case(tmp_path, 300.0)
    csv.write_text(csv.read_text().replace(",los,", ",gate_shared_storage,"))
    procs = [subprocess.Popen(_cli("search", str(csv), "--case", "cross",
                                   *PARAMS, "--budget", "16", "--batch", "4", "--method",
                                   "tpe", "--seed", str(k), "--scheduler", cluster["address"],
                                   "--plugin", str(tmp_path / "gate.py"),
                                   "--storage", f"sqlite:///{db}", "--study", "shared",
                                   "--keep", "0", "--out", str(tmp_path / f"o{k}"),
                                   "--no-progress"),
                              env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True) for k in (1, 2)]
    t0 = time.monotonic()
    while len(_clients_running(db)) < 2 and time.monotonic() - t0 < 120:
        assert all(p.poll() is None for p in procs), [p.communicate()[1] for p in procs]
        time.sleep(0.1)
    release.touch()
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    n = _count(db)
    assert n.get("RUNNING", 0) == 0 and n["COMPLETE"] >= 16
    assert n["COMPLETE"] <= 16 + 4  # each asks for what is left; at most one batch more
    a = pd.read_parquet(tmp_path / "o1" / "search.parquet")
    b = pd.read_parquet(tmp_path / "o2" / "search.parquet")
    assert set(a["client"]) == set(b["client"]) and len(set(a["client"])) == 2
    assert a["trial"].is_unique


def test_a_second_search_in_the_same_out_is_one_line_and_leaves_the_first_alone(
        tmp_path: Path, cluster: dict) -> None:
    """A second client started in a folder whose search is still running is refused at once
    (it would otherwise fail the first's ``tpe`` trials in flight as a killed client's, and
    the first's results would be lost); the first finishes every run it asked for."""
    out, release = tmp_path / "o", tmp_path / "release"
    # (a name of its own: the test cluster's workers keep the plug-ins earlier tests loaded)
    (tmp_path / "gate.py").write_text(GATE.format(release=str(release), name="gate_same_out"))
    csv = _case(tmp_path, 300.0)
    csv.write_text(csv.read_text().replace(",los,", ",gate_same_out,"))
    argv = _cli("search", str(csv), "--case", "cross", *PARAMS, "--budget", "4", "--batch",
                "4", "--method", "tpe", "--scheduler", cluster["address"], "--plugin",
                str(tmp_path / "gate.py"), "--keep", "0", "--out", str(out), "--no-progress")
    first = subprocess.Popen(argv, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
    try:
        t0 = time.monotonic()
        db = out / "search.db"  # (not made by the test's look at it: only once it is there)
        while not (db.is_file() and _clients_running(db)) and time.monotonic() - t0 < 120:
            assert first.poll() is None, first.communicate()[1]
            time.sleep(0.1)
        marker = (out / ".search-client").read_text()
        assert first.poll() is None, first.communicate()[1]
        second = subprocess.run(argv, env=ENV, capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert one_error_line(second.stderr) == (
            f"--out {out}: another shipcosim search (pid {first.pid}) is running in it; two "
            "searches of one study need an --out each (and the same --storage)")
        assert (out / ".search-client").read_text() == marker
        assert _count(db) == {"RUNNING": 4}
    finally:
        release.touch()
        _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert _count(out / "search.db") == {"COMPLETE": 4}
    assert len(pd.read_parquet(out / "search.parquet")) == 4


def test_a_folder_lock_is_the_holders_alone_not_its_forked_childrens(tmp_path: Path) -> None:
    """``lock_dir``: another process cannot take the folder while it is held, and can once
    the holder lets it go, although a child forked while it was held (a drawing worker of the
    worst suite) still lives: the child holds no copy of it."""
    import multiprocessing as mp

    from cosim.files import lock_dir, lock_holder, unlock_dir

    probe = [sys.executable, "-c", "import sys; from cosim.files import lock_dir\n"
             "try:\n    lock_dir(sys.argv[1])\nexcept BlockingIOError:\n    sys.exit(3)",
             str(tmp_path)]
    fd = lock_dir(tmp_path)
    assert fd is not None
    child = mp.get_context("fork").Process(target=time.sleep, args=(60,))
    child.start()
    try:
        assert subprocess.run(probe, env=ENV, timeout=60).returncode == 3  # held
        assert lock_holder(tmp_path) == os.getpid()  # what the refused search names
        unlock_dir(fd)
        assert child.is_alive() and lock_holder(tmp_path) is None
        assert subprocess.run(probe, env=ENV, timeout=60).returncode == 0  # free
    finally:
        child.kill()
        child.join()


def test_a_study_is_continued_only_by_the_search_that_made_it(tmp_path: Path) -> None:
    """One ``--study`` on one storage: the same box and objective continue it; another box,
    another objective, or ``time_lost`` with another threshold is refused (their values
    would be mixed in one study, its best and its worst suite)."""
    from scenarios.searchspace import SearchError

    db = f"sqlite:///{tmp_path / 's.db'}"

    def search(obj: str, specs: list[str], threshold: float | None = None,
               study: str = "S") -> Any:
        return check_search(_case(tmp_path), "cross", specs, obj, 4, "random", tmp_path / "o",
                            storage=db, study=study, threshold=threshold)

    both, one = PARAMS[1::2], PARAMS[1:2]
    open_study(search("min_clearance_os", both))
    open_study(search("min_clearance_os", both))  # the same search: continued
    open_study(search("time_lost", both, 300.0, "T"))
    for s, says in [
        (search("time_lost", both), "study S searches the objective min_clearance_os, not "
         "time_lost"),
        (search("min_clearance_os", one), "study S searches [['T1.tcpa', 200.0, 500.0], "
         "['T1.dcpa', -300.0, 300.0]], not [['T1.tcpa', 200.0, 500.0]]"),
        (search("time_lost", both, 600.0, "T"), "study T searches time_lost with the "
         "threshold 300.0, not 600.0"),
    ]:
        with pytest.raises(SearchError) as e:
            open_study(s)
        assert str(e.value) == f"--storage {db}: {says}"


def test_force_starts_the_study_afresh_and_resume_is_the_default(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``--force`` deletes the study's earlier trials (another study in the same storage is
    kept); ``--resume``, the default as in a sweep, is taken and keeps them."""
    import dataclasses

    db = f"sqlite:///{tmp_path / 's.db'}"
    s = check_search(_case(tmp_path), "cross", PARAMS[1::2], "min_clearance_os", 4, "random",
                     tmp_path / "o", storage=db, study="S")
    other = dataclasses.replace(s, study="other")
    for x in (s, other):
        study = open_study(x)
        for t in ask(x, study, method("random", 2, 0, 2), 3, new_client(), 0):
            tell(x, study, t, 5.0)
    assert finished(open_study(s)) == (3, 0)
    assert finished(open_study(dataclasses.replace(s, force=True))) == (0, 0)
    assert finished(open_study(other)) == (3, 0)
    code, _, err = run_cli(capsys, "search", str(_case(tmp_path)), "--case", "cross",
                           "--param", "T1.tcpa=5:1", "--resume", "--out", str(tmp_path / "p"))
    assert code == 2 and one_error_line(err).startswith("--param T1.tcpa: lo = 5 must be")


def test_fail_stale_fails_only_this_folders_previous_client(tmp_path: Path) -> None:
    """``tpe``'s candidates are trials running in the study while they run: the ones this
    folder's previous client left are failed, another client's are left alone.  The other
    methods' candidates enter the study only when finished: a killed one leaves nothing."""
    s = check_search(_case(tmp_path), "cross", PARAMS[1::2], "min_clearance_os", 10,
                     "tpe", tmp_path / "o")
    s.out.mkdir()
    study = open_study(s)
    old, other = new_client(), new_client()
    (s.out / ".search-client").write_text(old + "\n")
    mine = ask(s, study, None, 2, old, 0)
    theirs = ask(s, study, None, 1, other, 0)
    assert finished(study) == (0, 3)
    pending = ask(s, study, method("random", 2, 0, 2), 2, old, 1)
    assert finished(study) == (0, 3) and len(pending) == 2  # nothing entered the study
    fail_stale(s, study, new_client())
    states = {t.number: t.state.name for t in study.get_trials()}
    assert [states[p.trial.number] for p in mine] == ["FAIL", "FAIL"]
    assert states[theirs[0].trial.number] == "RUNNING"


def test_ctrl_c_leaves_a_consistent_database_and_table(tmp_path: Path,
                                                       cluster: dict) -> None:
    """SIGINT during a search: exit 130 with one line saying what is kept, no trial left
    running in the database, search.parquet listing exactly the finished ones."""
    out = tmp_path / "o"
    argv = _cli("search", str(_case(tmp_path, 300.0)), "--case", "cross", *PARAMS, "--budget",
                "40", "--batch", "4", "--method", "cem", "--scheduler", cluster["address"],
                "--keep", "0", "--out", str(out), "--no-progress")
    db = out / "search.db"
    p = _start(argv, db, 4)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("shipcosim: interrupted by SIGINT after ")
    assert "rerun the same command to continue" in lines[0]
    n = _count(db)
    assert n.get("RUNNING", 0) == 0
    t = pd.read_parquet(out / "search.parquet")
    assert len(t) == n["COMPLETE"] + n.get("FAIL", 0)


def test_ctrl_c_while_the_worst_suite_runs_keeps_the_search(tmp_path: Path,
                                                          cluster: dict) -> None:
    """SIGINT once every run has finished, while the worst suite runs: exit 130 with one line
    that says the runs are kept (not "nothing was written", not a staging folder that is
    gone), search.parquet with every run, no staging folder left, no worst/ half made."""
    out = tmp_path / "o"
    argv = _cli("search", str(_case(tmp_path, 300.0)), "--case", "cross", *PARAMS, "--budget",
                "4", "--batch", "4", "--method", "random", "--scheduler", cluster["address"],
                "--keep", "2", "--out", str(out), "--no-progress")
    p = subprocess.Popen(argv, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and not list(out.glob(".worst.*/worst")):
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert one_line(err) == (
        f"shipcosim: interrupted by SIGINT while writing the search's outputs; its 4 runs are "
        f"in search.parquet in {out} and its database, worst/ is as it was; rerun the same "
        "command to write the rest (the search's runs are not run again)")
    assert len(pd.read_parquet(out / "search.parquet")) == 4
    assert _count(out / "search.db") == {"COMPLETE": 4}
    assert sorted(q.name for q in out.iterdir() if q.name.startswith(".")) == [
        ".search-client"]
    assert not (out / "worst").exists()


def test_a_killed_worker_loses_no_run_of_the_search(tmp_path: Path) -> None:
    """Its own scheduler and two workers (no nanny): one is SIGKILLed mid-search; the
    scheduler gives its runs to the other, and the study ends with every run finished once."""
    from tests.test_sweep import KILL_ENV, own_cluster

    out = tmp_path / "o"
    with own_cluster() as (address, ws):
        p = _start(_cli("search", str(_case(tmp_path, 300.0)), "--case", "cross", *PARAMS,
                        "--budget", "16", "--batch", "8", "--method", "cmaes", "--scheduler",
                        address, "--keep", "0", "--out", str(out), "--no-progress"),
                   out / "search.db", 1, 0.05, env=KILL_ENV | {"PYTHONPATH": ENV["PYTHONPATH"]})
        ws[1].send_signal(signal.SIGKILL)
        at_kill = _count(out / "search.db").get("COMPLETE", 0)
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        assert at_kill < 16
    db = out / "search.db"
    n = _count(db)
    assert n == {"COMPLETE": 16}


def test_search_json_names_the_ship_the_runs_ran_on(tmp_path: Path, cluster: dict,
                                                    capsys: pytest.CaptureFixture) -> None:
    """A case whose row names its own ship FMU (``ship_fmu``): ``search.json`` gives that
    file's SHA-256 and name, not the project's plant's (it gave the plant's whatever the
    runs ran on)."""
    import hashlib
    import json
    import zipfile

    from fmus.build import cached_fmu

    ship = tmp_path / "MyShip.fmu"  # the project's plant, with a note: other bytes, same ship
    with zipfile.ZipFile(cached_fmu()) as src, zipfile.ZipFile(ship, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("documentation/notes.txt", "trial hull 7\n")
    csv = _case(tmp_path, 100.0)
    head, row = csv.read_text().splitlines()
    csv.write_text(f"{head},ship_fmu\n{row},MyShip.fmu\n")
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "search", str(csv), "--case", "cross", *PARAMS, "--budget",
                           "2", "--batch", "2", "--method", "random", "--keep", "0",
                           "--scheduler", cluster["address"], "--out", str(out), "--no-progress")
    assert code == 0, err
    meta = json.loads((out / "search.json").read_text())
    want = hashlib.sha256(ship.read_bytes()).hexdigest()
    assert want != hashlib.sha256(Path(cached_fmu()).read_bytes()).hexdigest()
    assert (meta["fmu_sha256"], meta["ship"]) == (want, "MyShip.fmu")


def test_compare_random_runs_the_baseline_on_the_same_budget(
        tmp_path: Path, cluster: dict, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "search", str(_case(tmp_path, 300.0)), "--case", "cross",
                           *PARAMS, "--budget", "4", "--batch", "4", "--method", "tpe",
                           "--compare", "random", "--keep", "0", "--scheduler",
                           cluster["address"], "--out", str(out), "--no-progress")
    assert code == 0, err
    a = pd.read_parquet(out / "search.parquet")
    b = pd.read_parquet(out / "search_random.parquet")
    assert (len(a), len(b)) == (4, 4)
    assert set(a["method"]) == {"tpe"} and set(b["method"]) == {"random"}
    import json

    meta = json.loads((out / "search.json").read_text())
    assert meta["budget"] == 4 and meta["method"] == "tpe" and len(meta["fmu_sha256"]) == 64
    assert meta["ship"] == "the project's plant"
    assert meta["command"][:2] == ["shipcosim", "search"]
