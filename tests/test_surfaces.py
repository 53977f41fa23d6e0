"""Hardening of the surfaces that came after the first hardening (issue 21): sweeps, plant
structures, targets, the report and ``generate``.  Each test is one row of the catalogue in
docs/outputs.md ("The newer surfaces"): the exact one-line message and exit code, and the
file system afterwards (nothing outside ``--out``, nothing of someone else's replaced)."""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import EXIT_OK, EXIT_USER_ERROR, UserError
from scenarios.cli import main
from tests.test_hardening import HEADER, ROW, one_error_line, run_cli, tree

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / "scenarios" / "thesis.csv"


@contextmanager
def bounded(seconds: int = 20) -> Iterator[None]:
    """Fail instead of hanging: SIGALRM after ``seconds`` raises in the test."""
    def fire(signum: int, frame: object) -> None:
        raise TimeoutError(f"still blocked after {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def refused(capsys: pytest.CaptureFixture, *argv: str) -> str:
    """Run the command line: exit 2 with one error line, which is returned."""
    code, _, err = run_cli(capsys, *argv)
    assert code == EXIT_USER_ERROR
    return one_error_line(err)


def _short_csv(tmp: Path, rid: str = "c", t_end: str = "1") -> Path:
    csv = tmp / "s.csv"
    csv.write_text(HEADER + ",t_end\n" + ROW.format(id=rid) + f",{t_end}\n")
    return csv


def _sweep_folder(tmp: Path, csv: Path, grid: str = "T_B=30") -> tuple[Path, str]:
    """A folder as a sweep leaves it (its marker, a run folder with a row of that run), made
    by hand so that no cluster is needed; returns it and the run's id."""
    from scenarios.scenario import load, select
    from scenarios.sweep import SWEEP_MARKER, parse_grid, plan

    out = tmp / "sw"
    (run,) = plan(select(load(csv), None, str(csv)), parse_grid([grid]), {})
    d = out / "runs" / run.run_id
    d.mkdir(parents=True)
    (out / SWEEP_MARKER).write_text("{}")
    row = {"id": run.scenario.id, "stop_reason": "end_of_path", "steps": 10, "t_end": 1.0}
    (d / "row.json").write_text(json.dumps({"run_id": run.run_id, "case": run.scenario.id,
                                            "params": dict(run.params), "summary": row}))
    return out, run.run_id


# ====================================================================== security holes
@pytest.mark.parametrize("link", ["runs", "runs/RID", "runs/RID/row.json", "sweep.parquet"])
@pytest.mark.parametrize("force", [False, True])
def test_a_sweep_never_writes_through_a_symlink(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                link: str, force: bool) -> None:
    csv = _short_csv(tmp_path)
    out, rid = _sweep_folder(tmp_path, csv)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "precious").write_text("keep")
    target = out / link.replace("RID", rid)
    if target.exists():
        moved = tmp_path / "moved"
        os.replace(target, moved)
        if target.name == "row.json":
            (elsewhere / "row.json").write_text(moved.read_text())
        elif target.name == "runs":
            os.replace(moved, elsewhere / "runs")
    target.symlink_to(elsewhere if target.name != "row.json" else elsewhere / "row.json")
    before = tree(elsewhere)
    line = refused(capsys, "sweep", str(csv), "--grid", "T_B=30", "--out", str(out),
                   "--workers", "1", *(["--force"] if force else []))
    assert line == (
        f"--out {out}: {out.resolve() / link.replace('RID', rid)} is a symbolic link; "
        "shipcosim never writes through one (remove it, or choose another --out)")
    assert tree(elsewhere) == before


def test_a_sweep_table_that_is_a_folder_is_refused(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    csv = _short_csv(tmp_path)
    out, _ = _sweep_folder(tmp_path, csv)
    (out / "sweep.parquet").mkdir()
    line = refused(capsys, "sweep", str(csv), "--grid", "T_B=30", "--out", str(out))
    assert line == (f"--out {out}: {out.resolve() / 'sweep.parquet'} exists and "
                    "is not a regular file")


def test_json_in_the_page_cannot_end_its_element() -> None:
    from scenarios.htmlreport import json_in_html

    value = {"error": "x</script><!--<script>alert(1)&amp;", "k<>": ["&"]}
    text = json_in_html(value)
    assert not set("<>&") & set(text)
    assert json.loads(text) == value


def test_the_report_embeds_only_the_figures_the_run_drew(tmp_path: Path) -> None:
    """A figure named to break out of ``alt`` and an SVG with a script, left in a case's
    figures folder, are not in the page; the run's own SVG figures are images."""
    out = tmp_path / "out"
    assert main(["run", str(THESIS), "--case", "7.3.1", "--out", str(out), "--no-progress",
                 "--figure-format", "svg", "--outputs", "parquet,figures,report"]) == 0
    figs = out / "7.3.1" / "figures"
    (figs / 'x" onerror="document.title=\'XSS\'" y=".png').write_bytes(b"\x89PNG\r\n\x1a\n")
    (figs / "evil.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"><script>'
                                   "document.title='XSS'</script></svg>")
    from scenarios.report import write_report_file

    page = write_report_file(out).read_text(encoding="utf-8")
    assert 'onerror="' not in page and "document.title='XSS'" not in page
    drawn = sorted(p.stem for p in figs.glob("*.svg") if p.stem != "evil")
    assert drawn and all(f'alt="{n}" style="max-width:600px" src="data:image/svg+xml;base64,'
                         in page for n in drawn)
    assert "<svg" not in page.split("<body><h1>", 1)[1].split('<script type="application/json"')[0]
    # a folder whose marker lists no files (an older version's) shows the figures the
    # project draws, and still not what someone left beside them
    from scenarios.outputs import MARKER
    from scenarios.report import FIGURES

    m = json.loads((out / "7.3.1" / MARKER).read_text())
    del m["files"]
    (out / "7.3.1" / MARKER).write_text(json.dumps(m))
    page = write_report_file(out).read_text(encoding="utf-8")
    assert all(f'alt="{n}" style' in page for n in FIGURES) and 'alt="evil"' not in page
    assert "document.title='XSS'" not in page


# ====================================================================== hangs
def _fifo(tmp: Path, name: str) -> Path:
    p = tmp / name
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("what", ["ports", "table", "from", "scenarios", "ship"])
def test_a_fifo_is_refused_without_blocking(tmp_path: Path, capsys: pytest.CaptureFixture,
                                            what: str) -> None:
    fifo = _fifo(tmp_path, {"ports": "m.toml", "table": "t.csv", "from": "d.json",
                            "scenarios": "s.csv", "ship": "ship.fmu"}[what])
    argv = {"ports": ["run", str(THESIS), "--ship", str(THESIS), "--ports", str(fifo)],
            "table": ["generate", "imazu", "--table", str(fifo), "--out", str(tmp_path / "g")],
            "from": ["sweep", "--from", str(fifo), "--out", str(tmp_path / "sw")],
            "scenarios": ["run", str(fifo), "--out", str(tmp_path / "o")],
            "ship": ["run", str(THESIS), "--case", "7.3.1", "--ship", str(fifo), "--ports",
                     str(ROOT / "guidance" / "ports" / "shipplant.toml"), "--out",
                     str(tmp_path / "o")]}[what]
    with bounded():
        line = refused(capsys, *argv)
    assert str(fifo) in line and "not a regular file" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == [fifo.name]


@contextmanager
def _server(reply: bytes | None) -> Iterator[int]:
    """A loopback port that accepts and then says nothing (``None``) or ``reply``."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns: list[socket.socket] = []
    stop = threading.Event()

    def serve() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            conns.append(c)
            if reply is not None:
                c.sendall(reply)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        th.join(5)
        for c in conns:
            c.close()
        srv.close()


@pytest.mark.parametrize("reply", [None, b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nhi"],
                         ids=["silent", "http"])
def test_the_scheduler_timeout_bounds_the_whole_handshake(
        tmp_path: Path, capsys: pytest.CaptureFixture, reply: bytes | None) -> None:
    csv = _short_csv(tmp_path)
    with _server(reply) as port, bounded(40):
        line = refused(capsys, "sweep", str(csv), "--grid", "T_B=30", "--out",
                       str(tmp_path / "sw"), "--scheduler", f"tcp://127.0.0.1:{port}",
                       "--timeout", "2")
    assert line.startswith(
        f"--scheduler tcp://127.0.0.1:{port}: cannot reach a Dask scheduler within 2 s")
    assert not (tmp_path / "sw").exists()


def test_a_sweep_past_max_runs_is_refused_with_its_size(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    with bounded():
        line = refused(capsys, "sweep", str(THESIS), "--case", "7.5.1", "--random",
                       "current_speed=0:1", "--samples", "100000000", "--out",
                       str(tmp_path / "mc"))
    assert line == (
        "the sweep has 100,000,000 runs (1 cases x 100000000 samples), more than --max-runs "
        "10,000; raise --max-runs or make the sweep smaller")
    assert not (tmp_path / "mc").exists()


def test_a_sweep_whose_time_series_do_not_fit_the_disk_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",t_end\n" + ROW.format(id="c") + ",1e7\n")
    line = refused(capsys, "sweep", str(csv), "--grid", "T_B=" + ",".join(
        str(30 + i) for i in range(500)), "--max-memory", "1T", "--out", str(tmp_path / "sw"))
    assert line.startswith(f"--out {tmp_path / 'sw'}: the sweep's 500 runs would write about ")
    assert "(try --no-timeseries, or fewer runs)" in line
    assert not (tmp_path / "sw").exists()


def _targets_csv(tmp: Path, n: int, t_end: str = "0.5") -> Path:
    csv = _short_csv(tmp, t_end=t_end)
    rows = ["id,target,x,y,course,speed,r"]
    rows += [f"c,T{i},{5000 + 10 * i},{300 * (i % 7)},3.14159,1,20" for i in range(n)]
    (tmp / "s.targets.csv").write_text("\n".join(rows) + "\n")
    return csv


def test_more_targets_than_a_case_may_have_are_refused_up_front(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from scenarios.targets import MAX_TARGETS

    csv = _targets_csv(tmp_path, MAX_TARGETS + 1)
    line = refused(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert line == (
        f"{tmp_path / 's.targets.csv'}: row {MAX_TARGETS + 2} (id c, target T{MAX_TARGETS}): "
        f"case c has more than {MAX_TARGETS} targets (the most a case may have)")


def test_many_targets_neither_fragment_the_frame_nor_copy_its_units(tmp_path: Path) -> None:
    """The per-target columns are added in one go (a fragmented frame warns), and pandas'
    copies of ``attrs`` share the units instead of copying one entry per column."""
    import copy
    import warnings

    import pandas as pd

    from scenarios.scenario import load, run_scenario

    (sc,) = load(_targets_csv(tmp_path, 150))
    with warnings.catch_warnings():
        warnings.simplefilter("error", pd.errors.PerformanceWarning)
        res = run_scenario(sc)
    assert res.error is None and len(res.df.columns) > 150 * 6
    units = res.df.attrs["units"]
    assert copy.deepcopy(units) is units and res.df[["vs_x"]].attrs["units"] is units
    assert units["tgt_T149_x"] == "m"


# ====================================================================== data loss
def test_a_sweep_never_replaces_files_it_did_not_write(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    csv = _short_csv(tmp_path)
    out = tmp_path / "mine"
    out.mkdir()
    for name in ("sweep.parquet", "sweep.json", "heatmap.png"):
        (out / name).write_text(f"my own {name}")
    before = tree(tmp_path)
    line = refused(capsys, "sweep", str(csv), "--grid", "T_B=30", "--out", str(out),
                   "--workers", "1")
    assert line == (
        f"--out {out}: {out.resolve() / 'sweep.parquet'} exists and was not written by a "
        "shipcosim sweep (no .shipcosim-sweep.json); move it away or choose another --out")
    assert tree(tmp_path) == before


def test_generate_never_overwrites_and_never_its_own_table(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    d = tmp_path / "d"
    d.mkdir()
    (d / "imazu.csv").write_text("my cases\n")
    line = refused(capsys, "generate", "imazu", "--out", str(d))
    assert line == (f"--out {d}: {d / 'imazu.csv'} exists; pass --force to "
                    "replace it, or choose another --out")
    assert (d / "imazu.csv").read_text() == "my cases\n"
    (d / "imazu.csv").write_text("case,courses\n1,180\n")
    line = refused(capsys, "generate", "imazu", "--table", str(d / "imazu.csv"),
                   "--out", str(d), "--force")
    assert line == (f"--out {d}: writing imazu.csv there would replace the "
                    f"input {(d / 'imazu.csv').resolve()}; choose another --out")
    assert (d / "imazu.csv").read_text() == "case,courses\n1,180\n"
    assert run_cli(capsys, "generate", "imazu", "--out", str(d), "--force")[0] == EXIT_OK
    assert (d / "imazu.csv").read_text().startswith("id,vessel")


# ====================================================================== silently wrong
def test_targets_named_vs_and_os_keep_their_own_replay_series(tmp_path: Path) -> None:
    from scenarios.htmlreport import _targets, replay_frames, replay_series
    from scenarios.scenario import load, run_scenario

    csv = _short_csv(tmp_path, t_end="20")
    (tmp_path / "s.targets.csv").write_text(
        "id,target,x,y,course,speed,r\nc,vs,3000,500,3.14,2,50\nc,os,3000,-500,3.14,2,50\n")
    (sc,) = load(csv)
    d = replay_frames(run_scenario(sc).df)
    series = replay_series(d, _targets(d))
    for who in ("vs", "os"):
        assert (series[f"{who}_x"] == d[f"{who}_x"].to_numpy()).all()  # the own ship's
        assert (series[f"tgt_{who}_x"] == d[f"tgt_{who}_x"].to_numpy()).all()
        assert not (series[f"{who}_x"] == series[f"tgt_{who}_x"]).all()


def test_two_ports_on_one_fmu_variable_are_refused() -> None:
    from guidance.ports import PortMap, PortMapError

    data = {"forces": {"X": "thmpc.refx", "Y": "thmpc.refx", "N": "thmpc.n"},
            "pose": {"x": "x", "y": "y", "psi": "psi"}}
    with pytest.raises(PortMapError) as e:
        PortMap.from_dict(data, "m.toml")
    assert str(e.value) == ("m.toml: [forces] Y = 'thmpc.refx': [forces] X already maps that "
                            "FMU variable (each variable can be one port only)")
    data = {"forces": {"X": "X", "Y": "Y", "N": "N"}, "pose": {"x": "x", "y": "x", "psi": "p"}}
    with pytest.raises(PortMapError, match=r"\[pose\] y = 'x': \[pose\] x already maps"):
        PortMap.from_dict(data, "m.toml")


@pytest.mark.parametrize("row, why", [
    ({}, "names run None of case None, not run {rid} of case c"),
    ([1, 2], "is a JSON list, not an object"),
    ("row", "is a JSON str, not an object"),
    ({"run_id": "{rid}", "case": "c", "params": {"T_B": "60"}, "summary": {}},
     "has the parameters {{'T_B': '60'}}, not {{'T_B': '30'}}"),
    ({"run_id": "{rid}", "case": "c", "params": {"T_B": "30"},
      "summary": {"id": "c", "stop_reason": "end_of_path", "steps": "ten", "t_end": 1.0}},
     "column steps: 'ten' is not a number"),
    ({"run_id": "{rid}", "case": "c", "params": {"T_B": "30"},
      "summary": {"id": "c", "stop_reason": "end_of_path", "steps": 1, "t_end": [1]}},
     "column t_end: [1] is not a number or a text"),
    ({"run_id": "{rid}", "case": "c", "params": {"T_B": "30"},
      "summary": {"id": "c", "stop_reason": "end_of_path", "steps": 1, "t_end": "1"}},
     "column t_end: '1' is not a number"),
])
def test_a_resume_trusts_only_the_row_of_its_own_run(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture,
                                                     row: object, why: str) -> None:
    csv = _short_csv(tmp_path)
    out, rid = _sweep_folder(tmp_path, csv)
    f = out / "runs" / rid / "row.json"
    f.write_text(json.dumps(json.loads(json.dumps(row).replace("{rid}", rid))))
    before = tree(tmp_path)
    line = refused(capsys, "sweep", str(csv), "--grid", "T_B=30", "--out", str(out),
                   "--workers", "1")
    assert line == (
        f"--out {out}: {out.resolve() / 'runs' / rid / 'row.json'} {why.format(rid=rid)}; it "
        f"is not the row of run {rid} (case c): remove the run's folder, or rerun every run "
        "with --force")
    assert tree(tmp_path) == before


def test_a_resume_refuses_a_row_that_is_a_folder(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    csv = _short_csv(tmp_path)
    out, rid = _sweep_folder(tmp_path, csv)
    f = out / "runs" / rid / "row.json"
    f.unlink()
    f.mkdir()
    line = refused(capsys, "sweep", str(csv), "--grid", "T_B=30", "--out", str(out))
    assert "row.json is not a regular file; it is not the row of run" in line


@pytest.mark.parametrize("definition, why", [
    ({"scenarios": "s.csv", "grid": {"T_B": "25"}},
     "key grid: T_B: '25' is not a list of values (write \"T_B\": [\"25\", \"50\"])"),
    ({"scenarios": "s.csv", "grid": {"T_B": 25}},
     "key grid: T_B: 25 is not a list of values (write \"T_B\": [\"25\", \"50\"])"),
    ({"grid": {"T_B": ["25"]}},
     "key scenarios: is missing (a file name relative to the definition)"),
    ({"scenarios": 3}, "key scenarios: 3 is not a path (a file name relative to the "
                       "definition)"),
    ([1], "not a sweep definition (the root is a JSON array, not an object)"),
    ({"scenarios": "s.csv", "random": {"current_speed": [1]}},
     "key random: current_speed: [1] is not [lo, hi] (two numbers)"),
    ({"scenarios": "s.csv", "random": {"current_speed": [2, 1]}},
     "key random: current_speed: lo = 2 is above hi = 1"),
    ({"scenarios": "s.csv", "random": {"current_speed": [0, float("inf")]}},
     "key random: current_speed: [0, inf]: lo and hi must be finite"),
    ({"scenarios": "s.csv", "random": {"current_speed": [float("nan"), 1]}},
     "key random: current_speed: [nan, 1]: lo and hi must be finite"),
    ({"scenarios": "s.csv", "samples": "abc"}, "key samples: 'abc' is not a whole number >= 0"),
    ({"scenarios": "s.csv", "seed": -1}, "key seed: -1 is not a whole number >= 0"),
    ({"scenarios": "s.csv", "grids": {}}, "unknown key 'grids' (keys: scenarios, cases, grid, "
                                          "random, samples, seed, ship, ports, about, version)"),
])
def test_a_bad_sweep_definition_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                            definition: object, why: str) -> None:
    f = tmp_path / "d.json"
    f.write_text(json.dumps(definition))
    line = refused(capsys, "sweep", "--from", str(f), "--out", str(tmp_path / "o"))
    assert line == f"{f}: {why}"
    assert not (tmp_path / "o").exists()


def test_the_definitions_ship_is_the_sweeps_ship(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    csv = _short_csv(tmp_path)
    f = tmp_path / "d.json"
    f.write_text(json.dumps({"scenarios": "s.csv", "grid": {"T_B": ["30"]},
                             "ship": "no_such_ship.fmu"}))
    line = refused(capsys, "sweep", "--from", str(f), "--out", str(tmp_path / "o"))
    assert line == f"--ship {tmp_path / 'no_such_ship.fmu'}: no such file"
    assert csv.is_file()


@pytest.mark.parametrize("case, why", [
    ('"1,2"', "'1,2' gives the case id 'imazu_1,2', which must match"),
    ("../../x", "'../../x' gives the case id 'imazu_../../x', which is a path, not a name"),
    ("<script>", "'<script>' gives the case id 'imazu_<script>', which must match"),
    ("9" * 200, f"'{'9' * 200}' gives the case id 'imazu_{'9' * 200}', which is 206 "
                "characters long (at most 100)"),
])
def test_generate_refuses_a_table_whose_suite_run_would_refuse(
        tmp_path: Path, capsys: pytest.CaptureFixture, case: str, why: str) -> None:
    t = tmp_path / "t.csv"
    t.write_text(f"case,courses\n{case},180\n")
    line = refused(capsys, "generate", "imazu", "--table", str(t), "--out",
                   str(tmp_path / "g"))
    assert line.startswith(f"{t}: row 2: column case: {why}")
    assert not (tmp_path / "g").exists()


def test_generate_refuses_a_speed_whose_geometry_overflows(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    line = refused(capsys, "generate", "imazu", "--speed", "1e308", "--out",
                   str(tmp_path / "g"))
    assert line == ("--speed 1e+308, --r 200: the encounter's extent (2 x 1500 s "
                    "x the speed) is not a finite distance")
    assert not (tmp_path / "g").exists()


def test_a_quoted_multi_line_cell_is_refused(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",t_end\n" + ROW.format(id="c") + ',"10\n0"\n')
    line = refused(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert line == (f"{csv}: row 2: column t_end: a quoted cell spans lines "
                    "('10\\n0'); write it on one line")
    t = tmp_path / "t.csv"
    t.write_text('case,courses\n1,"18\n0"\n')
    line = refused(capsys, "generate", "imazu", "--table", str(t), "--out",
                   str(tmp_path / "g"))
    assert line == (f"{t}: row 2: column courses: a quoted cell spans lines "
                    "('18\\n0'); write it on one line")


@pytest.mark.parametrize("flags, message", [
    (["--grid", "T_B=30", "--workers", "0"],
     "--workers 0: must be at least 1 (leave it out for one per core)"),
    (["--grid", "T_B=30", "--workers", "-1"],
     "--workers -1: must be at least 1 (leave it out for one per core)"),
    (["--grid", "T_B=30", "--samples", "5"],
     "--samples 5: draws points for --random axes, and there is none (add --random "
     "NAME=lo:hi, or leave --samples out)"),
    (["--random", "T_B=1:2", "--samples", "2", "--seed", "-1"],
     "--seed -1: must be a whole number >= 0"),
    (["--grid", "T_B=30", "--timeout", "nan"],
     "--timeout nan: must be a positive, finite number of seconds"),
    (["--grid", "T_B=30", "--timeout", "inf"],
     "--timeout inf: must be a positive, finite number of seconds"),
    (["--grid", "T_B=30", "--max-runs", "0"], "--max-runs 0: must be at least 1"),
    (["--grid", "T_B=30", "--ship", str(THESIS)],
     f"FMU {THESIS}: not an FMU (zip) archive (File is not a zip file)"),
])
def test_bad_sweep_flags_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                      flags: list[str], message: str) -> None:
    line = refused(capsys, "sweep", str(_short_csv(tmp_path)), "--out",
                   str(tmp_path / "o"), *flags)
    assert line == message
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag", [["--case", "c"], ["--grid", "T_B=30"],
                                  ["--random", "T_B=1:2"], ["--samples", "3"],
                                  ["--seed", "1"]])
def test_a_definition_takes_no_axes_from_the_command_line(
        tmp_path: Path, capsys: pytest.CaptureFixture, flag: list[str]) -> None:
    f = tmp_path / "d.json"
    f.write_text(json.dumps({"scenarios": "s.csv", "grid": {"T_B": ["30"]}}))
    line = refused(capsys, "sweep", "--from", str(f), "--out", str(tmp_path / "o"),
                   *flag)
    assert line == (f"{flag[0]} and --from: the definition {f} sets the cases "
                    "and axes; edit it, or give SCENARIOS.csv and the flags")
    assert not (tmp_path / "o").exists()


# ====================================================================== tracebacks
_BOGUS = '<?xml version="1.0" encoding="bogus"?>\n<a/>'


@pytest.mark.parametrize("kind", ["osp", "ssd", "ssp", "sidecar"])
def test_an_xml_declaring_an_unknown_encoding_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture, kind: str) -> None:
    if kind == "osp":
        ship = tmp_path / "OspSystemStructure.xml"
        ship.write_text(_BOGUS)
        named = ship
    elif kind == "ssd":
        ship = tmp_path / "plant.ssd"
        ship.write_text(_BOGUS)
        named = ship
    elif kind == "ssp":
        ship = tmp_path / "plant.ssp"
        with zipfile.ZipFile(ship, "w") as z:
            z.writestr("SystemStructure.ssd", _BOGUS)
        named = ship / "SystemStructure.ssd"
    else:
        ship = tmp_path / "OspSystemStructure.xml"
        ship.write_text(
            '<OspSystemStructure><Simulators><Simulator name="a" source="A.fmu"/>'
            '<Simulator name="b" source="B.fmu"/></Simulators><Connections>'
            '<VariableGroupConnection><VariableGroup simulator="a" name="g"/><VariableGroup '
            'simulator="b" name="g"/></VariableGroupConnection></Connections>'
            "</OspSystemStructure>")
        named = tmp_path / "A_OspModelDescription.xml"
        named.write_text(_BOGUS)
    line = refused(capsys, "run", str(THESIS), "--case", "7.3.1", "--ship", str(ship),
                   "--ports", str(ROOT / "guidance" / "ports" / "shipplant.toml"),
                   "--out", str(tmp_path / "o"))
    assert line == (f"{THESIS}: row 2 (id 7.3.1): {named}: the XML declares an "
                    "encoding Python does not know (unknown encoding: bogus)")


def test_a_port_map_nested_too_deeply_is_one_line(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    m = tmp_path / "m.toml"
    m.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    line = refused(capsys, "run", str(THESIS), "--ship", str(THESIS), "--ports",
                   str(m), "--out", str(tmp_path / "o"))
    assert line == f"{m}: not a port map (its TOML is nested too deeply)"


def test_a_table_that_is_not_utf8_is_one_line(tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    t = tmp_path / "t.csv"
    t.write_bytes(b"case,courses\n1,\xff\xfe180\n")
    line = refused(capsys, "generate", "imazu", "--table", str(t), "--out",
                   str(tmp_path / "g"))
    assert line == (f"{t}: not a UTF-8 text file (invalid start byte at byte "
                    "15)")


def test_a_sweep_ship_that_is_a_folder_without_a_structure_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "ship").mkdir()
    line = refused(capsys, "sweep", str(_short_csv(tmp_path)), "--grid", "T_B=30",
                   "--ship", str(tmp_path / "ship"), "--out", str(tmp_path / "o"))
    assert line == (f"--ship {tmp_path / 'ship'}: a folder without "
                    "OspSystemStructure.xml or SystemStructure.ssd")


# ====================================================================== minor
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_structure_start_values_must_be_finite(tmp_path: Path, value: str) -> None:
    from cosim.plant_system import StructureError, from_section, load_structure

    osp = tmp_path / "OspSystemStructure.xml"
    osp.write_text(f'<OspSystemStructure><Simulators><Simulator name="a" source="A.fmu">'
                   f'<InitialValues><InitialValue variable="m"><Real value="{value}"/>'
                   "</InitialValue></InitialValues></Simulator></Simulators>"
                   "</OspSystemStructure>")
    with pytest.raises(StructureError) as e:
        load_structure(osp)
    assert str(e.value) == (f"{osp}: <Simulator name='a'> <InitialValue 'm'>: Real value "
                            f"{value!r} is not a finite number")
    with pytest.raises(StructureError) as e:
        from_section({"instances": {"a": "A.fmu"}, "start": {"a.m": float(value)}}, tmp_path,
                     "m.toml")
    assert str(e.value) == f"m.toml: [plant.start] 'a.m' = {float(value)!r} is not a finite number"


def test_duplicate_simulator_names_are_named_as_such(tmp_path: Path) -> None:
    from cosim.plant_system import StructureError, load_structure

    osp = tmp_path / "OspSystemStructure.xml"
    osp.write_text('<OspSystemStructure><Simulators><Simulator name="a" source="A.fmu"/>'
                   '<Simulator name="a" source="B.fmu"/></Simulators><Connections>'
                   '<VariableGroupConnection><VariableGroup simulator="a" name="g"/>'
                   '<VariableGroup simulator="a" name="h"/></VariableGroupConnection>'
                   "</Connections></OspSystemStructure>")
    with pytest.raises(StructureError) as e:
        load_structure(osp)
    assert str(e.value) == (f"{osp}: <Simulator name='a'> is given twice (simulator names must "
                            "be unique)")


def test_a_replay_of_one_instant_passes_bokehs_validation(caplog: pytest.LogCaptureFixture
                                                          ) -> None:
    import pandas as pd

    from scenarios.htmlreport import replay_item

    cols = ("vs_x", "vs_y", "os_x", "os_y", "os_psi", "os_clearance", "vs_clearance")
    df = pd.DataFrame({c: [1.0] for c in cols}, index=pd.Index([0.0], name="t"))
    with caplog.at_level("WARNING"):
        item = replay_item("c", df, None, {}, (100.0, 10.0))
    assert "doc" in item
    assert not [r for r in caplog.records if "E-1021" in r.getMessage()]


# ====================================================================== fuzzing
_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                     lambda c: st.lists(c, max_size=4)
                     | st.dictionaries(st.text(max_size=8), c, max_size=4), max_leaves=12)
_keys = st.sampled_from(["scenarios", "cases", "grid", "random", "samples", "seed", "ship",
                         "ports", "about", "version"])


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(d=st.dictionaries(_keys, _json, max_size=6) | _json)
def test_fuzzed_sweep_definitions_raise_only_sweep_errors(tmp_path: Path, d: object) -> None:
    from scenarios.sweep import SweepError, from_definition

    f = tmp_path / "d.json"
    f.write_text(json.dumps(d))
    try:
        kw = from_definition(f)
    except SweepError as e:
        assert "\n" not in str(e) and str(f) in str(e)
        return
    assert isinstance(kw["grid"], dict) and all(
        isinstance(v, list) and all(isinstance(x, str) for x in v) for v in kw["grid"].values())


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rec=st.fixed_dictionaries({}, optional={
    "run_id": st.just("RID") | st.text(max_size=4), "case": st.just("c") | _json,
    "params": st.just({"T_B": "30"}) | _json,
    "summary": st.dictionaries(st.sampled_from(["id", "stop_reason", "steps", "t_end", "x"]),
                               _json, max_size=5)}) | _json)
def test_fuzzed_rows_are_trusted_only_when_complete(tmp_path: Path, rec: object) -> None:
    from scenarios.scenario import load, select
    from scenarios.sweep import parse_grid, plan, read_row

    csv = tmp_path / "s.csv"
    if not csv.exists():
        _short_csv(tmp_path)
    (run,) = plan(select(load(csv), None, str(csv)), parse_grid(["T_B=30"]), {})
    f = tmp_path / "row.json"
    f.write_text(json.dumps(rec).replace('"RID"', json.dumps(run.run_id)))
    why, parsed = read_row(f, run)
    if why is None:
        s = parsed["summary"]
        assert parsed["run_id"] == run.run_id and parsed["params"] == {"T_B": "30"}
        assert s["id"] == "c" and isinstance(s["stop_reason"], str)
        assert isinstance(s["steps"], int | float) and not isinstance(s["steps"], bool)


_xml_el = st.sampled_from(["OspSystemStructure", "Simulators", "Simulator", "InitialValues",
                           "InitialValue", "Real", "Connections", "VariableConnection",
                           "Variable", "VariableGroupConnection", "VariableGroup"])
_attr = st.dictionaries(st.sampled_from(["name", "source", "variable", "value", "simulator"]),
                        st.sampled_from(["a", "b", "A.fmu", "nan", "1e400", "x.y", "", "../e"]),
                        max_size=3)
_leaf = st.tuples(_xml_el, _attr, st.just([]))
_mid = st.tuples(_xml_el, _attr, st.lists(_leaf, max_size=3))
_tree = st.tuples(_xml_el, _attr, st.lists(_mid, max_size=3))  # three levels below the root


def _xml(node: tuple) -> str:
    tag, attrs, kids = node
    a = "".join(f' {k}="{v}"' for k, v in attrs.items())
    return f"<{tag}{a}>{''.join(_xml(k) for k in kids)}</{tag}>"


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(root=_tree, raw=st.binary(max_size=60), as_raw=st.booleans(),
       suffix=st.sampled_from([".xml", ".ssd", ".ssp"]))
def test_fuzzed_structure_files_raise_only_structure_errors(
        tmp_path: Path, root: tuple, raw: bytes, as_raw: bool, suffix: str) -> None:
    from cosim.plant_system import _SCRATCH, StructureError, load_structure

    data = raw if as_raw else _xml(("OspSystemStructure", {}, [root])).encode()
    p = tmp_path / f"f{suffix}"
    if suffix == ".ssp":
        with zipfile.ZipFile(p, "w") as z:
            z.writestr("SystemStructure.ssd", data)
    else:
        p.write_bytes(data)
    try:
        load_structure(p)
    except StructureError as e:
        assert "\n" not in str(e).strip()
    assert not _SCRATCH  # nothing unpacked stays behind


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.lists(st.sampled_from(["c", "T1", "vs", "0", "-1", "nan", "1e400", "",
                                                 "kinematic", "fmu", "a b", '"x\ny"', "9" * 70]),
                              min_size=0, max_size=10), max_size=5),
       header=st.sampled_from(["id,target,x,y,course,speed,r",
                               "id,target,x,y,course,speed,r,model,t_start", "id,x", ""]))
def test_fuzzed_targets_files_raise_only_user_errors(tmp_path: Path, rows: list[list[str]],
                                                     header: str) -> None:
    from scenarios.scenario import load

    csv = tmp_path / "s.csv"
    if not csv.exists():
        _short_csv(tmp_path)
    (tmp_path / "s.targets.csv").write_text(header + "\n" + "\n".join(",".join(r)
                                                                       for r in rows) + "\n")
    try:
        (sc,) = load(csv)
    except UserError as e:
        assert "\n" not in str(e)
        return
    assert all(t.r > 0 and t.speed >= 0 for t in sc.targets)
