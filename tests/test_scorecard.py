"""``shipcosim scorecard`` against a table worked out by hand, and its refusals."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd
import pytest

from tests.test_hardening import one_error_line, run_cli, tree

SUMMARY = """\
id,stop_reason,min_clearance_vs,min_clearance_os,infeasible_steps,min_clearance_vs_certified,escort_s,final_offset,time_lost,design
a,end_of_path,12.5,10.0,0,12.5,0.0,3.0,100.0,vsu+mo+x
b,end_of_path,-3.0,-1.0,40,0.2,61.0,-150.0,500.0,vsu+mo+x
c,stagnation,4.0,2.0,0,4.0,30.0,101.0,,vsu+mo+x
"""
ENCOUNTERS = """\
id,target,encounter,colreg_ok
a,T1,head_on,True
b,T1,head_on,False
b,T2,crossing_give_way,True
c,T1,overtaking,True
"""


def _run(root: Path, summary: str = SUMMARY, encounters: str | None = ENCOUNTERS) -> Path:
    root.mkdir()
    (root / "summary.csv").write_text(summary)
    if encounters is not None:
        (root / "encounters.csv").write_text(encounters)
    return root


def test_the_scorecard_is_the_hand_computed_table(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    a = _run(tmp_path / "design_a")
    b = _run(tmp_path / "design_b", SUMMARY.replace("-3.0,-1.0,40", "3.0,1.0,0"), None)
    out = tmp_path / "card.csv"
    code, text, err = run_cli(capsys, "scorecard", str(a), str(b), "--out", str(out))
    assert code == 0, err
    t = pd.read_csv(out).set_index("run")
    want_a = {"design": "vsu+mo+x", "cases": 3, "collisions_vs": 1, "collisions_os": 1,
              "infeasible_cases": 1, "infeasible_steps": 40, "least_certified_clearance": 0.2,
              "escorts_over_60s": 1, "time_lost_mean": 300.0, "time_lost_worst": 500.0,
              "worst_case": "b", "not_at_end": 1, "final_offset_over_100m": 2,
              "colreg_ok_overtaking": "1 / 1", "colreg_ok_head_on": "1 / 2",
              "colreg_ok_crossing_give_way": "1 / 1"}
    got_a = t.loc[str(a)].to_dict()
    assert got_a == want_a
    got_b = t.loc[str(b)].to_dict()
    assert (got_b["collisions_vs"], got_b["collisions_os"], got_b["infeasible_cases"]) == (0, 0,
                                                                                          0)
    assert all(isinstance(got_b[c], float) and math.isnan(got_b[c])
               for c in ("colreg_ok_head_on", "colreg_ok_overtaking"))  # no encounters.csv
    # printed: one row per run folder, in the order given, under the table's columns
    lines = text.splitlines()
    assert lines[0].split() == ["run", *t.columns]
    assert [ln.split()[0] for ln in lines[1:]] == [str(a), str(b)]
    code, md, _ = run_cli(capsys, "scorecard", str(a), str(b), "--markdown")
    rows = md.splitlines()
    assert code == 0 and len(rows) == 4 and rows[2].startswith(f"| {a} | vsu+mo+x | 3 | 1 | 1 |")


def test_the_scorecard_refuses_to_touch_what_it_reads(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    a = _run(tmp_path / "a")
    before = tree(tmp_path)
    for bad, says in ((a / "summary.csv", "is one of the runs' own files"),
                      (a, "is a symbolic link or a folder")):
        code, _, err = run_cli(capsys, "scorecard", str(a), "--out", str(bad), "--force")
        assert code == 2 and says in one_error_line(err)
    target = tmp_path / "elsewhere.csv"
    target.write_text("keep me\n")
    link = tmp_path / "link.csv"
    os.symlink(target, link)
    code, _, err = run_cli(capsys, "scorecard", str(a), "--out", str(link), "--force")
    assert code == 2 and "symbolic link" in one_error_line(err)
    assert target.read_text() == "keep me\n"
    code, _, err = run_cli(capsys, "scorecard", str(a), "--out", str(target))
    assert code == 2 and one_error_line(err) == (f"--out {target}: exists; pass --force to "
                                                 "replace it")
    after = tree(tmp_path)
    assert {k: v for k, v in after.items() if k not in ("link.csv", "elsewhere.csv")} == before


def test_a_folder_that_is_not_a_run_is_one_line(tmp_path: Path,
                                                capsys: pytest.CaptureFixture) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli(capsys, "scorecard", str(empty))
    assert code == 2 and one_error_line(err) == (
        f"{empty}: no summary.csv (not the folder of a finished 'shipcosim run')")
    old = _run(tmp_path / "old", SUMMARY.replace(",time_lost", ",lost"))
    code, _, err = run_cli(capsys, "scorecard", str(old))
    assert code == 2 and one_error_line(err) == (
        f"{old / 'summary.csv'}: column time_lost: missing (written by an older shipcosim? "
        "rerun the cases)")
