"""Hardening (issue 9): a hostile or careless user's inputs and faults, each asserted by its
message or outcome and by the file system afterwards (nothing outside --out, nothing
half-written).  The rules are in docs/outputs.md."""

from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import EXIT_BUG, EXIT_CASE_ERROR, EXIT_USER_ERROR
from fmus import generate, model
from guidance.params import U_D
from scenarios.cli import main
from scenarios.outputs import MARKER
from scenarios.report import FIGURES

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / "scenarios" / "thesis.csv"
HEADER = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,obstacle_r,dt"
ROW = "{id},unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,0.1"
SHORT = ",t_end\n"  # appended to HEADER; rows then end in ",<t_end>"


def tree(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` with its content (None for folders): a snapshot to compare."""
    out: dict[str, bytes | None] = {}
    for p in sorted(root.rglob("*")):
        out[str(p.relative_to(root))] = None if p.is_dir() else p.read_bytes()
    return out


def run_cli(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line(err: str) -> str:
    """The one line that ``err`` holds (blank lines aside); fails if it holds more or none."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def one_error_line(err: str) -> str:
    """:func:`one_line`, an error, without its ``shipcosim: error: `` prefix."""
    line = one_line(err)
    assert line.startswith("shipcosim: error: "), err
    return line[len("shipcosim: error: "):]


# =============================================================== case ids are names, not paths
@pytest.mark.parametrize("victim", ["docs", "victim"])
def test_an_id_climbing_out_of_out_deletes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                  victim: str) -> None:
    (tmp_path / victim).mkdir()
    (tmp_path / victim / "precious.md").write_text("keep me")
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + "\n" + ROW.format(id=f"./../{victim}") + "\n")
    before = tree(tmp_path)
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "results"),
                           "--no-progress")
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == (
        f"{csv}: row 2: column id: './../{victim}' is a path, not a name (no '/', '\\', '.' "
        "or '..')")
    assert tree(tmp_path) == before  # not even --out was created


@pytest.mark.parametrize("rid, why", [
    ("a/b", "is a path, not a name (no '/', '\\', '.' or '..')"),
    ("..", "is a path, not a name (no '/', '\\', '.' or '..')"),
    (".", "is a path, not a name (no '/', '\\', '.' or '..')"),
    ("/tmp/abs", "is a path, not a name (no '/', '\\', '.' or '..')"),
    ("a\\b", "is a path, not a name (no '/', '\\', '.' or '..')"),
    ("a\x00b", "contains a NUL character"),
    ("x" * 300, "is 300 characters long (at most 100)"),
    (".hidden", "must match [A-Za-z0-9][A-Za-z0-9._-]* (letters, digits, '.', '_', '-'; not "
                "starting with '.', '_' or '-')"),
    ("-rf", "must match [A-Za-z0-9][A-Za-z0-9._-]* (letters, digits, '.', '_', '-'; not "
            "starting with '.', '_' or '-')"),
    ("a b", "must match [A-Za-z0-9][A-Za-z0-9._-]* (letters, digits, '.', '_', '-'; not "
            "starting with '.', '_' or '-')"),
    ("summary.csv", "is reserved for an output file of the run"),
    ("SUMMARY.CSV", "is reserved for an output file of the run"),
    ("NUL.txt", "is a reserved device name on Windows"),
    ("a.", "ends with '.'"),
])
def test_bad_ids_are_refused_before_anything_runs(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                  rid: str, why: str) -> None:
    csv = tmp_path / "s.csv"
    # a good case first: the bad id further down must stop everything before any output
    csv.write_text(HEADER + "\n" + ROW.format(id="good") + "\n" + ROW.format(id=rid) + "\n")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"{csv}: row 3: column id: {rid!r} {why}"
    assert not out.exists()


def test_ids_that_differ_only_in_case_are_refused(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + "\n" + ROW.format(id="Case") + "\n" + ROW.format(id="case") + "\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err).endswith(
        "row 3 (id case): column id: duplicate id 'case' (first on row 2 as 'Case'; ids that "
        "differ only in case would share a folder on some file systems)")


def test_out_dot_never_displaces_the_input_file(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    csv = tmp_path / "cases.v1"
    csv.write_text(HEADER + "\n" + ROW.format(id="cases.v1") + "\n")
    monkeypatch.chdir(tmp_path)
    before = tree(tmp_path)
    code, _, err = run_cli(capsys, "run", "cases.v1", "--out", ".", "--no-progress")
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == (f"--out .: writing cases.v1 there would displace the input "
                                   f"{csv.resolve()}; choose another --out")
    assert tree(tmp_path) == before


def _refused_run(tmp_path: Path, capsys: pytest.CaptureFixture, out: Path) -> str:
    """``shipcosim run`` of one short case ``a`` into ``out``: refused with exit 2 before it
    touched anything under ``tmp_path``; returns its one error line."""
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    before = tree(tmp_path)
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert code == EXIT_USER_ERROR
    assert tree(tmp_path) == before
    return one_error_line(err)


def killed_while_writing(path: Path) -> None:
    """A process killed by SIGKILL inside ``atomic_write(path)``, half-way through writing:
    what it leaves beside ``path``."""
    code = ("import os, signal, sys\nfrom cosim.files import atomic_write\n"
            "atomic_write(sys.argv[1], lambda p: (p.write_bytes(b'half'), "
            "os.kill(os.getpid(), signal.SIGKILL)))")
    r = subprocess.run([sys.executable, "-c", code, str(path)], cwd=ROOT)
    assert r.returncode == -signal.SIGKILL


def test_a_folder_the_run_did_not_write_is_never_replaced(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    (out / "a").mkdir(parents=True)
    (out / "a" / "thesis.tex").write_text("months of work")
    assert _refused_run(tmp_path, capsys, out) == (
        f"--out {out}: {out.resolve() / 'a'} exists and is not a case folder written by "
        "shipcosim; move it away or choose another --out")


@pytest.mark.parametrize("name", ["summary.csv", "encounters.csv", "comparison.png",
                                  "report.html"])
def test_a_file_beside_the_cases_that_the_run_did_not_write_is_never_replaced(
        tmp_path: Path, capsys: pytest.CaptureFixture, name: str) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text("months of work")
    assert _refused_run(tmp_path, capsys, out) == (
        f"--out {out}: {out.resolve() / name} exists and was not written by shipcosim run (not "
        "listed in .shipcosim-run.json); move it away or choose another --out")


@pytest.mark.parametrize("kind", ["folder", "link"])
def test_a_run_list_that_is_no_regular_file_is_one_line_before_anything_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture, kind: str) -> None:
    out = tmp_path / "out"
    out.mkdir()
    marker = out / ".shipcosim-run.json"
    if kind == "folder":
        marker.mkdir()
    else:
        (tmp_path / "elsewhere.json").write_text('{"files": []}')
        marker.symlink_to(tmp_path / "elsewhere.json")
    assert _refused_run(tmp_path, capsys, out) == (
        f"--out {out}: {out.resolve() / marker.name} exists and is not a regular file")


def test_a_second_command_into_a_folder_being_written_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Two commands writing into one folder at once would mix their files (two runs race for
    ``summary.csv`` and the list of what they wrote, a sweep's rows land beside a run's): while
    a real ``shipcosim run`` writes into ``--out``, a second run and a sweep are refused at
    once, in one line naming the first's pid, exit 2, and make nothing there; once the first
    has ended, the folder takes the next command."""
    from cosim.files import lock_holder

    csv = tmp_path / "s.csv"
    far = "long,unicycle,modified_obstacle,los,0,0,200000,0,1000,0,100,0.5,20000"
    csv.write_text(HEADER + SHORT + far + "\n" + ROW.format(id="b") + ",5\n")
    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "run", str(csv), "--case",
                              "long", "--out", str(out), "--no-progress", "--outputs", "csv"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while lock_holder(out) != first.pid:
            assert first.poll() is None, first.communicate()[1]
            assert time.monotonic() < deadline
            time.sleep(0.05)
        line = (f"--out {out}: another shipcosim command (pid {first.pid}) is writing into it; "
                "wait for it to end or choose another --out")
        for argv in (["run", str(csv)], ["sweep", str(csv), "--grid", "u_d=1,2", "--workers",
                                         "1"]):
            code, _, err = run_cli(capsys, *argv, "--case", "b", "--out", str(out),
                                   "--no-progress")
            assert (code, one_error_line(err)) == (EXIT_USER_ERROR, line)
        assert first.poll() is None  # (the refusals were made while it held the folder)
        assert not any((out / n).exists() for n in ("b", "sweep.json", ".shipcosim-sweep.json",
                                                    "runs"))
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=120)
    assert lock_holder(out) is None
    code, _, err = run_cli(capsys, "run", str(csv), "--case", "b", "--out", str(out),
                           "--no-progress", "--outputs", "csv")
    assert code == 0, err
    assert (out / "b" / MARKER).is_file()


def test_what_a_run_killed_outright_left_half_written_goes_with_the_next_run(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A run killed by SIGKILL (the out-of-memory killer, a batch system's time limit) while
    it writes a case leaves that case's staging folder ``.<id>.XXXXXXXX.part`` in ``--out``,
    with up to a whole case's time series in it; before, it stayed for ever. The next run
    that writes the case removes it, once it holds the folder, and says so; what is staged
    for a case it does not write, and a link of such a name, are left alone."""
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="c0") + ",100\n")
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "run", str(csv), "--out",
                          str(out), "--no-progress"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (out.is_dir() and list(out.glob(".c0.*.part"))):
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    p.kill()
    p.wait(timeout=60)
    (left,) = [q.name for q in out.glob(".c0.*.part")]
    (out / ".c9.abcdefgh.part").mkdir()  # another case's, as a killed run of it left it
    (tmp_path / "mine").mkdir()
    (out / ".c0.zyxwvuts.part").symlink_to(tmp_path / "mine")
    # a run refused before it starts touches nothing, this either
    before = tree(out)
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress",
                           "--max-memory", "1K")
    assert code == EXIT_USER_ERROR and "--max-memory" in err and tree(out) == before
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress",
                           "--outputs", "csv")
    assert code == 0, err
    assert (f"shipcosim: warning: --out {out}: removed what a run killed before it could "
            f"clean up had left half-written: {left}") in err.splitlines()
    assert not (out / left).exists() and (out / "c0" / MARKER).is_file()
    assert (out / ".c9.abcdefgh.part").is_dir() and (out / ".c0.zyxwvuts.part").is_symlink()
    assert (tmp_path / "mine").is_dir()


@pytest.mark.parametrize("command", ["run", "sweep", "search", "identify"])
def test_an_out_that_can_be_written_but_not_read_is_one_line(tmp_path: Path,
                                                             command: str) -> None:
    """``--out`` of mode ``-wx`` (written, never listed): each command reads back what it
    wrote there, so it is one line, exit 2, before anything runs, and the folder stays empty
    (it was an internal error, exit 3, with a traceback). Run as root, the command runs
    without the two capabilities that let root read any folder (``setpriv``)."""
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    (tmp_path / "s.targets.csv").write_text("id,target,x,y,course,speed,r,model,t_start\n"
                                            "a,T1,800,1200,4.71238898038469,2.0,120,"
                                            "kinematic,0\n")
    argv = {"run": ["run", str(csv)], "identify": ["identify"],
            "sweep": ["sweep", str(csv), "--grid", "u_d=1,2", "--workers", "1"],
            "search": ["search", str(csv), "--case", "a", "--param", "T1.speed=1:2",
                       "--workers", "1"]}[command]
    out = tmp_path / "o"
    out.mkdir(mode=0o300)
    drop = (["setpriv", "--bounding-set=-dac_override,-dac_read_search"]
            if os.geteuid() == 0 else [])
    p = subprocess.run([*drop, sys.executable, "-m", "scenarios.cli", *argv, "--out", "o"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    out.chmod(0o700)
    assert (p.returncode, one_line(p.stderr)) == (EXIT_USER_ERROR, (
        "shipcosim: error: --out o: the directory cannot be read (it is writable, but a "
        "command reads back what it wrote there: give it read permission)")), p.stderr
    assert list(out.iterdir()) == []


def test_a_run_lists_its_files_beside_the_cases_and_replaces_only_those(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.html").write_text("my own report")
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    # a run that writes no report leaves the user's alone, and does not claim it
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress",
                           "--outputs", "csv")
    assert code == 0, err
    assert (out / "report.html").read_text() == "my own report"
    marker = json.loads((out / ".shipcosim-run.json").read_text())
    assert marker["files"] == ["encounters.csv", "summary.csv"]
    # its summary.csv is the run's now, and is rewritten; the report still is not the run's
    run = ("run", str(csv), "--out", str(out), "--no-progress", "--outputs", "csv,report")
    code, _, err = run_cli(capsys, *run)
    assert code == EXIT_USER_ERROR and "report.html exists and was not written" in err
    assert (out / "report.html").read_text() == "my own report"
    (out / "report.html").unlink()
    code, _, err = run_cli(capsys, *run)
    assert code == 0, err
    assert (out / "report.html").read_text().startswith("<!DOCTYPE html>")
    # a folder an older version wrote (no list): its files are the run's, as before
    (out / ".shipcosim-run.json").unlink()
    code, _, err = run_cli(capsys, *run)
    assert code == 0, err
    assert json.loads((out / ".shipcosim-run.json").read_text())["files"] == [
        "encounters.csv", "report.html", "summary.csv"]


def test_a_symlinked_case_folder_is_not_followed(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "timeseries.csv").write_text("not yours")
    out = tmp_path / "out"
    out.mkdir()
    (out / "a").symlink_to(elsewhere)
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert code == EXIT_USER_ERROR and "is not a case folder written by shipcosim" in err
    assert (elsewhere / "timeseries.csv").read_text() == "not yours"


@pytest.mark.parametrize("kind", ["file", "under_a_file"])
def test_a_bad_out_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture, kind: str) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    out = f if kind == "file" else f / "sub"
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert code == EXIT_USER_ERROR
    msg = one_error_line(err)
    assert msg == (f"--out {out}: exists and is not a directory" if kind == "file" else
                   f"--out {out}: cannot create the directory (Not a directory)")
    assert f.read_text() == "x"


# ============================================================================ budgets
@pytest.mark.parametrize("extra, value, steps", [
    (",dt_small", "", math.ceil((3 * 2500 / U_D + 100) / 1e-4 - 1e-9)),  # default t_end
    (",t_end", "1e9", 10_000_000_000),
])
def test_a_run_that_would_not_fit_in_memory_is_refused_with_the_estimate(
        tmp_path: Path, capsys: pytest.CaptureFixture, extra: str, value: str, steps: int) -> None:
    csv = tmp_path / "s.csv"
    if extra == ",dt_small":
        csv.write_text(HEADER + "\n" + ROW.format(id="a").replace(",0.1", ",1e-4") + "\n")
    else:
        csv.write_text(HEADER + extra + "\n" + ROW.format(id="a") + f",{value}\n")
    out = tmp_path / "out"
    t0 = time.perf_counter()
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert time.perf_counter() - t0 < 60  # refused up front, not after a MemoryError
    assert code == EXIT_USER_ERROR
    msg = one_error_line(err)
    assert msg.startswith(f"{csv}: row 2 (id a): columns dt, t_end: {steps:,} steps would "
                          "need about ")
    assert msg.endswith("of memory, above the limit of 4 GiB (raise dt, lower t_end, or raise "
                        "--max-memory)")
    assert list(out.iterdir()) == []


def test_max_memory_flag(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",20\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"),
                           "--max-memory", "100K", "--no-progress")
    assert code == EXIT_USER_ERROR and "above the limit of 0.0977 MiB" in err
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"),
                           "--max-memory", "lots")
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == "--max-memory 'lots': write a size such as 4G, 512M or 2e9"


def _plant_only(fmu: Path):
    from cosim.fmu import FMUSlave
    from cosim.system import SystemBuilder

    b = SystemBuilder()
    b.add(FMUSlave(fmu, "plant", start={"u0": 1.0}))
    return b.build()


def test_the_recorder_grows_with_the_steps_taken_not_with_t_end(fmu2: Path) -> None:
    from cosim.execution import RECORD_CHUNK, Execution, StopCondition

    # a t_end of 1e12 steps would need terabytes if preallocated; the stop comes early
    stop = StopCondition("far_enough", ("plant.x",), lambda x: x >= 0.35)
    res = Execution(_plant_only(fmu2), 0.1, record=["plant.x"], stop=[stop]).run(1e11)
    assert res.stop_reason == "far_enough" and 3 <= len(res.df) <= 6
    # more rows than two chunks: every row is kept, in order
    n = RECORD_CHUNK * 2 + 10
    res = Execution(_plant_only(fmu2), 1e-3, record=["plant.x"]).run(n * 1e-3)
    x = res.df["plant.x"].to_numpy()
    assert len(x) == n + 1 and (x[1:] > x[:-1]).all()
    assert res.df.index[-1] == pytest.approx(n * 1e-3)


@pytest.mark.parametrize("h_int, ratio", [("1e-9", "1e+08"), ("1e-12", "1e+11")])
def test_too_many_sub_steps_is_a_scenario_error(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                h_int: str, ratio: str) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",h_int\n" + ROW.format(id="a") + f",{h_int}\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == (
        f"{csv}: row 2 (id a): column h_int: {h_int} gives {ratio} plant sub-steps per "
        f"communication step dt = 0.1 s (at most {model.MAX_SUBSTEPS})")


@pytest.mark.parametrize("h_int", [1e-9, 1e-12, 5e-324])
def test_the_fmu_refuses_too_many_sub_steps_and_keeps_its_state(fmu2: Path, h_int: float) -> None:
    from cosim.fmu import FMUError, FMUSlave

    s = FMUSlave(fmu2, "plant", start={"h_int": h_int, "u0": 1.0})
    s.setup(0.0)
    try:
        t0 = time.perf_counter()
        with pytest.raises(FMUError) as e:
            s.do_step(0.0, 0.1)
        assert time.perf_counter() - t0 < 5
        assert f"needs {0.1 / h_int:.3g} sub-steps, more than the limit of 100000: raise " \
               "h_int" in str(e.value)
        assert s._get_one("x") == 0.0  # nothing was integrated
    finally:
        s.terminate()


# ================================================================== FMU state, checked
def _fmpy2(fmu: Path, messages: list[str]):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.fmi2 import defaultCallbacks as defaults  # noqa: N813

    md = read_model_description(str(fmu))
    d = extract(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="ShipPlant",
                  instanceName="s")
    cb = fmi2CallbackFunctions()
    f._keep = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg:
                                     messages.append(msg.decode()))
    cb.logger = f._keep
    cb.allocateMemory, cb.freeMemory = defaults.allocateMemory, defaults.freeMemory
    f._cb = cb
    f.instantiate(callbacks=cb)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f, d


@pytest.mark.parametrize("field, value, message", [
    ("mode", 100000, "FMU state: mode 100000 is out of range"),
    ("mode", -1, "FMU state: mode -1 is out of range"),
    ("magic", 7, "FMU state: not a state of this FMU (bad magic number)"),
    ("outputs_valid", 9, "FMU state: outputs_valid = 9 is out of range"),
])
def test_a_crafted_serialized_state_is_refused(fmu2: Path, field: str, value: int,
                                               message: str) -> None:
    from fmpy.fmi1 import FMICallException

    messages: list[str] = []
    f, d = _fmpy2(fmu2, messages)
    try:
        f.doStep(0.0, 0.1)
        state = f.getFMUstate()
        buf = bytearray(f.serializeFMUstate(state))
        head = len(generate.guid()) + 1
        # ShipState: magic, mode, then ShipData (v[NV], s[NS], time, outputs_valid)
        nv = len(generate.variables())
        at = head + {"magic": 0, "mode": 4,
                     "outputs_valid": 8 + 8 * (nv + len(model.STATES) + 1)}[field]
        buf[at:at + 4] = int(value).to_bytes(4, "little", signed=True)
        with pytest.raises(FMICallException):
            f.deSerializeFMUstate(bytes(buf))
        assert messages[-1] == message
        # the instance is unharmed: it still steps from where it was
        f.setFMUstate(state)
        f.doStep(0.1, 0.1)
        f.freeFMUstate(state)
    finally:
        f.terminate()
        f.freeInstance()
        shutil.rmtree(d, ignore_errors=True)


# ================================================================== sanitizers
def test_the_fmu_c_under_address_and_undefined_sanitizers(tmp_path: Path) -> None:
    """Random FMI 2.0 call sequences (free twice, calls after free, corrupted states, random
    values and step sizes) against the generated C compiled with ASan + UBSan: any report
    aborts the harness and fails the test."""
    from fmus.build import CFLAGS
    from fmus.fmi3 import header_dir

    generate.write_sources(tmp_path, 2)
    exe = tmp_path / "fuzz"
    flags = [f for f in CFLAGS if f not in ("-O2", "-fPIC", "-shared", "-fvisibility=default")]
    cmd = ["gcc", *flags, "-O1", "-g", "-fsanitize=address,undefined",
           "-fno-sanitize-recover=all", "-I", str(header_dir()), "-o", str(exe),
           str(ROOT / "tests" / "data" / "fmi2_fuzz.c"), str(tmp_path / "ShipPlant.c"), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    for seed in range(12):
        p = subprocess.run([str(exe), generate.guid(), str(seed), "20000"], env=env,
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, f"seed {seed}:\n{p.stdout}\n{p.stderr[-4000:]}"
        assert "runtime error" not in p.stderr and "ERROR: AddressSanitizer" not in p.stderr
        calls, ok = (int(x) for x in p.stdout.split()[1:4:2])
        assert calls == 20000 and ok > 1000  # the sequences reach step mode, not only errors


def test_calls_after_free_are_errors_through_ctypes(fmu2: Path) -> None:
    f, d = _fmpy2(fmu2, [])
    comp = f.component
    lib = f.dll
    try:
        f.terminate()
        lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
        lib.fmi2FreeInstance.restype = None
        lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                   ctypes.c_int]
        lib.fmi2DoStep.restype = ctypes.c_int
        lib.fmi2FreeInstance(comp)
        assert lib.fmi2DoStep(comp, 0.0, 0.1, 1) == 3  # fmi2Error, not a crash
        lib.fmi2FreeInstance(comp)  # freeing twice is harmless
    finally:
        f.freeLibrary()
        shutil.rmtree(d, ignore_errors=True)


# ============================================================ the FMU cache
def test_a_corrupt_cached_fmu_is_rebuilt(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from fmus import build

    monkeypatch.setenv("SHIPCOSIM_CACHE", str(tmp_path / "cache"))
    fmu = build.cached_fmu()
    good = fmu.read_bytes()
    fmu.write_bytes(good[: len(good) // 2])  # truncated by a full disk or a killed copy
    again = build.cached_fmu()
    assert again == fmu and again.read_bytes() == good
    zipfile.ZipFile(again).testzip()


def test_concurrent_first_runs_build_the_cache_once(tmp_path: Path) -> None:
    env = dict(os.environ, SHIPCOSIM_CACHE=str(tmp_path / "cache"))
    code = ("from fmus.build import cached_fmu, _sha256; p = cached_fmu(); "
            "print(_sha256(p))")
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(6)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0] * 6, [o[1] for o in outs]
    assert len({o[0] for o in outs}) == 1
    leftovers = [p.name for p in (tmp_path / "cache").rglob("*") if p.name.endswith(".part")]
    assert leftovers == []


# ============================================================ the VS's promise, checked
def test_a_vs_inside_the_obstacle_is_flagged(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",u_d\n" + ROW.format(id="fast").replace("modified_obstacle",
                                                                     "synergistic") + ",1000\n")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress",
                           "--no-figures")
    assert code == 0
    lines = err.splitlines()
    assert lines[0] == (f"shipcosim: warning: {csv}: row 2 (id fast): u_d*dt = 100 m is more "
                        "than a tenth of the obstacle radius r = 100 m: the discrete-time "
                        "barrier may not keep the VS outside (reduce dt)")
    summary = pd.read_csv(out / "summary.csv")
    assert summary.loc[0, "min_clearance_vs"] < 0
    assert not summary.loc[0, "vs_safe"]
    assert lines[-1].startswith("shipcosim: warning: case fast: the VS went ")
    n, t0 = summary.loc[0, "infeasible_steps"], summary.loc[0, "t_first_infeasible"]
    assert n > 0  # at 1000 m/s the QP empties: the warning says where the promise ended
    assert lines[-1].endswith(f"m inside the obstacle after {n} infeasible QP steps from t = "
                              f"{t0:.6g} s: the QP could not keep the promise, which holds on "
                              "certified steps only (docs/equations.md §9) (vs_safe = False "
                              "in summary.csv)")


# ============================================================ exit codes
def test_a_case_that_stops_on_a_simulation_error_exits_1_with_its_results(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",os_u0,t_end\n" + ROW.format(id="ok") + ",,5\n"
                   + ROW.format(id="blows") + ",1e150,5\n")
    out = tmp_path / "out"
    code, _, _ = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress",
                         "--no-figures")
    assert code == EXIT_CASE_ERROR
    s = pd.read_csv(out / "summary.csv", dtype={"id": str}).set_index("id")
    assert s.loc["blows", "stop_reason"] == "error"
    assert "non-finite" in s.loc["blows", "error"]
    assert s.loc["ok", "stop_reason"] == "end_time"
    assert len(pd.read_parquet(out / "blows" / "timeseries.parquet")) >= 1


def test_a_bug_exits_3_with_the_traceback(tmp_path: Path, capsys: pytest.CaptureFixture,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import scenarios.study

    def broken(*a: object, **k: object) -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(scenarios.study, "run_file", broken)
    code, _, err = run_cli(capsys, "run", str(THESIS), "--out", str(tmp_path / "o"))
    assert code == EXIT_BUG
    assert "Traceback (most recent call last)" in err and "ZeroDivisionError: a bug" in err
    assert err.rstrip().endswith("shipcosim: internal error (a bug): please report it with "
                                 "the traceback above")


def test_help_documents_the_exit_codes_and_version(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for line in ("0    every case ran", "1    a case stopped on a simulation error",
                 "2    bad input", "3    a bug in shipcosim", "130  interrupted by SIGINT"):
        assert line in text
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("shipcosim 0.")


# ============================================================ bad FMUs, port maps, builds
def _md2(version: str = "2.0", cs: bool = True) -> str:
    iface = ('<CoSimulation modelIdentifier="m"/>' if cs else
             '<ModelExchange modelIdentifier="m"/>')
    return (f'<?xml version="1.0"?><fmiModelDescription fmiVersion="{version}" modelName="m" '
            f'guid="g">{iface}<ModelVariables><ScalarVariable name="x" valueReference="0" '
            'causality="output" variability="continuous" initial="exact"><Real start="0"/>'
            '</ScalarVariable></ModelVariables><ModelStructure><Outputs><Unknown index="1"/>'
            '</Outputs></ModelStructure></fmiModelDescription>')


def _zip(path: Path, files: dict[str, str]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for k, v in files.items():
            z.writestr(k, v)
    return path


def _bad_fmus(d: Path) -> dict[str, tuple[Path, str]]:
    (d / "empty.fmu").write_bytes(b"")
    (d / "text.fmu").write_text("not a zip")
    (d / "dir.fmu").mkdir()
    return {
        "empty": (d / "empty.fmu", "not an FMU (zip) archive (File is not a zip file)"),
        "text": (d / "text.fmu", "not an FMU (zip) archive (File is not a zip file)"),
        "dir": (d / "dir.fmu", "is a directory, not an .fmu file"),
        "no_md": (_zip(d / "nomd.fmu", {"a.txt": "x"}),
                  "the archive has no modelDescription.xml"),
        "bad_xml": (_zip(d / "badxml.fmu", {"modelDescription.xml": "<fmi"}),
                    "invalid modelDescription.xml: Couldn't find end of Start Tag fmi"),
        "fmi4": (_zip(d / "v4.fmu", {"modelDescription.xml": _md2("4.0")}),
                 "invalid modelDescription.xml: Unsupported FMI version: 4.0"),
        "me_only": (_zip(d / "me.fmu", {"modelDescription.xml": _md2(cs=False)}),
                    "has no Co-Simulation interface (Model Exchange only); this master steps "
                    "Co-Simulation FMUs"),
        "win64_only": (_zip(d / "win.fmu", {"modelDescription.xml": _md2(),
                                            "binaries/win64/m.dll": "MZ"}),
                       "no binary for this platform (binaries/linux64/m.so is missing; the "
                       "FMU has binaries for: win64)"),
    }


@pytest.mark.parametrize("which", ["empty", "text", "dir", "no_md", "bad_xml", "fmi4",
                                   "me_only", "win64_only"])
def test_a_bad_ship_fmu_is_one_line_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture,
                                              which: str) -> None:
    fmu, why = _bad_fmus(tmp_path)[which]
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(csv), "--ship", str(fmu), "--ports",
                           str(ROOT / "tests" / "data" / "othership.toml"), "--out", str(out))
    assert code == EXIT_USER_ERROR
    msg = one_error_line(err)
    assert msg.startswith(f"{csv}: row 2 (id a): FMU {fmu}: {why}"), msg
    assert not out.exists()


@pytest.mark.parametrize("text, message", [
    ("options = 5\n", "[options] must be a table (keys: feedthrough), not 5"),
    ("[start]\nU_c = nan\n", "[start] 'U_c' = nan is not a finite number"),
    ("[forces]\nX = { name = 5 }\n", "[forces] X: write a variable name or { name = ..., "
                                      "unit = ..., scale = ..., offset = ... }"),
    ("[forces]\nX = { name = 'X', unit = 5 }\n", "[forces] X: unit = 5 must be a string "
                                                  "such as \"kN\""),
    ("\xff\xfe", "not a UTF-8 text file"),
])
def test_bad_port_maps_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                    other_fmu: Path, text: str, message: str) -> None:
    base = (ROOT / "tests" / "data" / "othership.toml").read_text()
    pm = tmp_path / "p.toml"
    if text.startswith("\xff"):
        pm.write_bytes(b"\xff\xfe[forces]")
    elif text.startswith("options"):
        pm.write_text(text + base.replace("[options]\nfeedthrough = false\n", ""))
    elif text.startswith("[start]"):
        pm.write_text(base.replace("U_c = 1.0", "U_c = nan"))
    else:
        pm.write_text(base.replace('X = { name = "Thrust_d[1]", scale = 1000.0 }',
                                   text.split("\n")[1]))
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--ship", str(other_fmu), "--ports",
                           str(pm), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert message in one_error_line(err) and str(pm) in err
    assert not (tmp_path / "o").exists()


def test_a_directory_as_port_map(tmp_path: Path, capsys: pytest.CaptureFixture,
                                 other_fmu: Path) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + "\n" + ROW.format(id="a") + "\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--ship", str(other_fmu), "--ports",
                           str(tmp_path), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"port map {tmp_path}: is a directory, not a TOML file"


def test_build_fmu_to_a_bad_path_or_without_a_compiler(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = run_cli(capsys, "build-fmu", "--out", str(f))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"--out {f}: exists and is not a directory"
    code, _, err = run_cli(capsys, "build-fmu", "--out", str(f / "sub"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"--out {f / 'sub'}: cannot create the directory (Not a " \
                                  "directory)"
    monkeypatch.setenv("CC", "no-such-cc")
    code, _, err = run_cli(capsys, "build-fmu", "--out", str(tmp_path / "b"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == ("C compiler 'no-such-cc' not found on PATH (set CC or "
                                   "install gcc)")
    assert f.read_text() == "x"


@pytest.mark.parametrize("col, value, message", [
    ("lambda", "1.5", "column lambda: 1.5 must be below 1"),
    ("k1", "2.0", "column k1: 2.0 must be below 1.5708"),
    ("T2_r", "1e9", "columns ctrl_M33, ctrl_D33, T2_r: K2 = M T2^-1 - D_l is not positive "
                    "definite"),
])
def test_range_errors_name_the_column(tmp_path: Path, capsys: pytest.CaptureFixture, col: str,
                                      value: str, message: str) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + f",{col}\n" + ROW.format(id="a").replace("modified_obstacle",
                                                                     "synergistic")
                   + f",{value}\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err).startswith(f"{csv}: row 2 (id a): {message}")


@pytest.mark.parametrize("content, message", [
    (None, "is a directory, not a scenario file"),
    (b"\xff\xfeid", "not a UTF-8 text file (invalid start byte at byte 0)"),
    (b"", "the file is empty (expected a header row)"),
])
def test_unreadable_scenario_files(tmp_path: Path, capsys: pytest.CaptureFixture,
                                   content: bytes | None, message: str) -> None:
    p = tmp_path / "s.csv"
    if content is None:
        p.mkdir()
    else:
        p.write_bytes(content)
    code, _, err = run_cli(capsys, "run", str(p), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"{p}: {message}"


# ============================================================ interruption
def _rows_match_folders(out: Path) -> None:
    s = pd.read_csv(out / "summary.csv", dtype={"id": str})
    folders = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert sorted(s["id"]) == folders
    for _, row in s.iterrows():
        df = pd.read_parquet(out / row["id"] / "timeseries.parquet")
        assert row["min_clearance_os"] == pytest.approx(df["os_clearance"].min(), abs=1e-9)
        assert row["steps"] == len(df) - 1


def test_a_run_killed_outright_leaves_no_drawing_worker_alive(tmp_path: Path) -> None:
    """SIGKILL cannot be caught, so a run killed by it cannot shut down the processes that
    draw its figures; they end by themselves once their parent is gone, instead of waiting
    for ever for work that never comes."""
    import psutil

    csv = tmp_path / "s.csv"
    rows = [ROW.format(id=f"c{i}") + ",500" for i in range(3)]
    csv.write_text(HEADER + ",t_end\n" + "\n".join(rows) + "\n")
    err = tmp_path / "stderr"  # (not a pipe: the workers would hold it open)
    with open(err, "w") as f:
        p = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "run", str(csv), "--out",
                              str(tmp_path / "out"), "--no-progress"],
                             stdout=subprocess.DEVNULL, stderr=f)
    deadline = time.monotonic() + 120
    kids: list = []
    while len(kids) < 3 and time.monotonic() < deadline:  # two drawing, one for the report
        assert p.poll() is None, err.read_text()
        kids = psutil.Process(p.pid).children()
        time.sleep(0.05)
    assert len(kids) == 3, kids
    p.kill()
    p.wait(timeout=60)

    def gone(k: psutil.Process) -> bool:
        try:
            return k.status() == psutil.STATUS_ZOMBIE  # ended, not yet reaped by init
        except psutil.NoSuchProcess:
            return True

    deadline = time.monotonic() + 20
    while not all(gone(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [k for k in kids if not gone(k)]
    for k in left:  # (not left behind by the test either)
        k.kill()
    assert not left


@pytest.mark.parametrize("which", ["figures", "replays"])
def test_a_drawing_worker_that_dies_costs_no_case(tmp_path: Path, which: str) -> None:
    """A process drawing the figures killed while the run goes on (as the out-of-memory killer
    would): one warning, exit 0, every case whole with its figures, and no staging folder left
    (it was an internal error, exit 3, with two staging folders left)."""
    import psutil

    csv = tmp_path / "s.csv"
    rows = [ROW.format(id=f"c{i}") + ",100" for i in range(2)]
    csv.write_text(HEADER + ",t_end\n" + "\n".join(rows) + "\n")
    out, err = tmp_path / "out", tmp_path / "stderr"
    with open(err, "w") as f:
        p = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "run", str(csv), "--out",
                              str(out), "--no-progress", "--outputs",
                              "figures" if which == "figures" else "figures,report"],
                             stdout=subprocess.DEVNULL, stderr=f)
    deadline = time.monotonic() + 120
    kids: list = []
    n = 2 if which == "figures" else 3  # two drawing the figures, one the replays (started last)
    while len(kids) < n and time.monotonic() < deadline:
        assert p.poll() is None, err.read_text()
        kids = psutil.Process(p.pid).children()
        time.sleep(0.05)
    sorted(kids, key=lambda k: k.pid)[0 if which == "figures" else -1].kill()
    assert p.wait(timeout=300) == 0, err.read_text()
    text = err.read_text()
    assert text.count("shipcosim: warning: a worker process drawing the figures ended "
                      "abruptly (") == 1, text
    assert "this run draws the rest itself, more slowly, and loses no case" in text
    s = pd.read_csv(out / "summary.csv")
    assert s["id"].tolist() == ["c0", "c1"]
    for cid in s["id"]:
        assert sorted(q.stem for q in (out / cid / "figures").iterdir()) == sorted(FIGURES)
        if which == "replays":
            assert (out / cid / "replay.json").is_file()
    assert (out / "comparison.png").is_file()
    assert (out / "report.html").is_file() == (which == "replays")
    assert [q.name for q in out.iterdir() if q.name.startswith(".")] == [".shipcosim-run.json"]


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_rerun_leaves_a_consistent_folder(tmp_path: Path, sig: int,
                                                         code: int) -> None:
    out = tmp_path / "out"
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    csv = tmp_path / "s.csv"
    # the first run: quick cases with the current in one direction
    rows = [ROW.format(id=f"c{i}") + ",0.785,50" for i in range(4)]
    csv.write_text(HEADER + ",current_direction,t_end\n" + "\n".join(rows) + "\n")
    env = dict(os.environ, TMPDIR=str(tmp))
    # the time series and the report: the outputs the folder's consistency is about (the
    # figures' drawing pool would only add its start-up)
    cmd = [sys.executable, "-m", "scenarios.cli", "run", str(csv), "--out", str(out),
           "--no-progress", "--outputs", "parquet,report"]
    subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=300)
    _rows_match_folders(out)
    # the rerun changes every case (longer, against the current) and is stopped mid-way
    rows = [ROW.format(id=f"c{i}") + ",-2.356,500" for i in range(4)]
    csv.write_text(HEADER + ",current_direction,t_end\n" + "\n".join(rows) + "\n")
    first = (out / "c0" / MARKER).read_bytes()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            if (out / "c0" / MARKER).read_bytes() != first:
                break
        except FileNotFoundError:  # the moment of the swap
            pass
        time.sleep(0.01)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    name = "SIGINT" if sig == signal.SIGINT else "SIGTERM"
    assert err.strip().splitlines()[-1].startswith(f"shipcosim: interrupted by {name} after ")
    assert "completed in " in err and "c0" in err
    # no .part or .old: the run's list of its own files is the only hidden name
    assert [q.name for q in out.iterdir() if q.name.startswith(".")] == [".shipcosim-run.json"]
    assert list(tmp.iterdir()) == []  # no unpacked FMUs left in the temporary directory
    _rows_match_folders(out)
    s = pd.read_csv(out / "summary.csv", dtype={"id": str}).set_index("id")
    assert s.loc["c0", "steps"] == 5000 and s.loc["c3", "steps"] == 500  # new, and old
    assert oct((out / "c0").stat().st_mode & 0o777) == oct(0o777 & ~_umask())
    assert oct((out / "summary.csv").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_current_speed_the_plant_refuses_is_a_scenario_error(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",current_speed\n" + ROW.format(id="a") + ",-1\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"{csv}: row 2 (id a): column current_speed: -1 must be " \
                                  "non-negative"
    assert not (tmp_path / "o").exists()


# ============================================================ fuzzing the inputs

_VALUES = {
    "id": st.sampled_from(["a", "b", "../x", "", "a/b", ".", "x" * 120, "7.3.1", "summary.csv"]),
    "vessel": st.sampled_from(["particle", "unicycle", "potential", "boat", ""]),
    "barrier": st.sampled_from(["cbf", "synergistic", "modified_obstacle", "log_barrier", "x"]),
    "nominal": st.sampled_from(["tanh_return", "los", "heading", "gradient", "?"]),
    "num": st.sampled_from(["0", "1", "-1", "1000", "2500", "100", "nan", "inf", "1e308", "x",
                            "", "0.1", "1e-300", "-0"]),
    "dt": st.sampled_from(["0.1", "0.5", "0", "-1", "nan", "1e-9", "abc", "1e308"]),
    "t_end": st.sampled_from(["", "2", "5", "0", "-1", "nan", "1e20"]),
}


@st.composite
def scenario_text(draw: st.DrawFn) -> str:
    n = draw(st.integers(1, 3))
    lines = [HEADER + ",t_end"]
    for _ in range(n):
        cells = [draw(_VALUES["id"]), draw(_VALUES["vessel"]), draw(_VALUES["barrier"]),
                 draw(_VALUES["nominal"])]
        cells += [draw(_VALUES["num"]) for _ in range(7)]
        cells += [draw(_VALUES["dt"]), draw(_VALUES["t_end"])]
        if draw(st.booleans()):  # mostly valid geometry, so that some rows really run
            cells[4:11] = ["0", "0", "2500", "0", "1000", "0", "100"]
            cells[11], cells[12] = "0.1", draw(st.sampled_from(["2", "5"]))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _check_outcome(tmp_path: Path, capsys: pytest.CaptureFixture, data: bytes) -> None:
    work = tmp_path / "w"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    (work / "s.csv").write_bytes(data)
    (work / "neighbour").mkdir()
    (work / "neighbour" / "f").write_text("keep")
    before = {k: v for k, v in tree(work).items()}
    code = main(["run", str(work / "s.csv"), "--out", str(work / "out"), "--no-progress",
                 "--no-figures"])
    err = capsys.readouterr().err
    assert code in (0, 1, 2), err
    if code == 2:
        one_error_line(err)
    after = tree(work)
    outside = {k: v for k, v in after.items() if not k.startswith("out")}
    assert outside == before  # nothing outside --out changed
    if code == 2:
        assert not (work / "out").exists()


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.binary(max_size=300))
def test_random_bytes_as_a_scenario_file(tmp_path: Path, capsys: pytest.CaptureFixture,
                                         data: bytes) -> None:
    _check_outcome(tmp_path, capsys, data)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=scenario_text())
def test_random_rows_from_valid_and_invalid_values(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture,
                                                   text: str) -> None:
    _check_outcome(tmp_path, capsys, text.encode())


@settings(max_examples=60, deadline=None)
@given(text=st.one_of(st.text(max_size=200), st.sampled_from([
    "[forces]\nX='a'\nY='b'\nN='c'\n[pose]\nx='q'\ny='r'\npsi='s'\n",
    "[forces]\nX=1\n", "[pose]\nx={name='a',scale=0}\n", "options=[1]\n",
    "[velocity]\nframe='up'\n", "[start]\na=true\n"])))
def test_random_port_maps_raise_only_port_map_errors(text: str) -> None:
    import tomllib

    from guidance.ports import PortMap, PortMapError

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    try:
        PortMap.from_dict(data, "fuzz.toml")
    except PortMapError as e:
        assert str(e).startswith("fuzz.toml: ") and "\n" not in str(e)


# ============================================================ beyond the catalogue
@pytest.mark.parametrize("col, value, message", [
    ("fmu:foo", "1", "column fmu:foo: FMU ShipPlant.fmu has no such variable"),
    ("fmu:x", "1", "column fmu:x: x is an output of FMU ShipPlant.fmu and cannot be given a "
                   "start value (only parameters and inputs)"),
    ("fmu:integrator", "2", "column fmu:integrator: the plant refuses parameter integrator = 2 "
                            "must be 0 (RK4) or 1 (Euler) (integrator == 0 || integrator == 1)"),
])
def test_fmu_columns_are_checked_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                col: str, value: str, message: str) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + f",{col}\n" + ROW.format(id="a") + f",{value}\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"{csv}: row 2 (id a): {message}"
    assert not (tmp_path / "o").exists()


def test_excel_csvs_with_a_byte_order_mark_or_semicolons(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "bom.csv"
    csv.write_bytes(b"\xef\xbb\xbf" + (HEADER + SHORT + ROW.format(id="a") + ",2\n").encode())
    code, _, _ = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"), "--no-figures",
                         "--no-progress")
    assert code == 0 and (tmp_path / "o" / "a" / "timeseries.csv").is_file()
    semi = tmp_path / "semi.csv"
    semi.write_text((HEADER + "\n" + ROW.format(id="a") + "\n").replace(",", ";"))
    code, _, err = run_cli(capsys, "run", str(semi), "--out", str(tmp_path / "o2"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == (f"{semi}: header: the columns are separated by ';': write "
                                   "them comma-separated (a CSV exported with a comma decimal "
                                   "separator needs a '.' one too)")


def test_a_fifo_or_an_unnamed_column(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    code, _, err = run_cli(capsys, "run", str(fifo), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR and one_error_line(err) == f"{fifo}: not a regular file"
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",\n" + ROW.format(id="a") + ",\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    assert one_error_line(err) == f"{csv}: header: column 13 has no name (a trailing comma?)"


def test_a_case_failing_before_its_first_row_still_writes_its_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + ",os_x0,t_end\n" + ROW.format(id="far") + ",1e300,5\n")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert code == EXIT_CASE_ERROR, err
    s = pd.read_csv(out / "summary.csv")
    assert s.loc[0, "stop_reason"] == "error" and "is not finite at t = 0 s" in s.loc[0, "error"]
    assert (out / "far" / "timeseries.parquet").is_file()


def test_a_full_disk_keeps_the_old_results(tmp_path: Path, capsys: pytest.CaptureFixture,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",3\n")
    out = tmp_path / "out"
    assert run_cli(capsys, "run", str(csv), "--out", str(out), "--no-figures",
                   "--no-progress")[0] == 0
    before = tree(out)

    def full(self: pd.DataFrame, path: object, *a: object, **k: object) -> None:
        Path(str(path)).write_bytes(b"PAR1")  # a few bytes made it, then the disk was full
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full)
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-figures",
                           "--no-progress")
    assert code == EXIT_USER_ERROR
    msg = one_error_line(err)
    assert msg.startswith(f"{out.resolve() / 'a'}: cannot write ")
    assert msg.endswith("timeseries.parquet (No space left on device); the folder as it was is "
                        "unchanged, the cases before it stay written")
    assert tree(out) == before  # the old case and its summary, byte for byte; no .part


def test_a_run_that_would_not_fit_on_the_disk_is_refused(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import collections

    import scenarios.study as study

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(study.shutil, "disk_usage", lambda p: usage(10**9, 10**9, 10**6))
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + "\n" + ROW.format(id="a") + "\n")
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "run", str(csv), "--out", str(out), "--no-progress")
    assert code == EXIT_USER_ERROR
    msg = one_error_line(err)
    assert msg.startswith(f"{csv}: row 2 (id a): columns dt, t_end: 33,908 steps would write "
                          "about ") and msg.endswith("but only 0.954 MiB are free in the output "
                                                     "directory")
    assert list(out.iterdir()) == []


def test_a_ship_fmu_declaring_feedthrough_is_one_line_naming_the_port_map_key(
        tmp_path: Path, capsys: pytest.CaptureFixture, other_fmu: Path) -> None:
    """A PythonFMU declares no output dependencies: by the standard every output then depends
    on every input, which closes an algebraic loop through the controller."""
    base = (ROOT / "tests" / "data" / "othership.toml").read_text()
    pm = tmp_path / "p.toml"
    pm.write_text(base.replace("[options]\nfeedthrough = false\n", ""))
    csv = tmp_path / "s.csv"
    csv.write_text(HEADER + SHORT + ROW.format(id="a") + ",5\n")
    code, _, err = run_cli(capsys, "run", str(csv), "--ship", str(other_fmu), "--ports",
                           str(pm), "--out", str(tmp_path / "o"))
    assert code == EXIT_USER_ERROR
    msg = one_error_line(err)
    assert msg.startswith(f"{csv}: row 2 (id a): the ship FMU {other_fmu.name} says its pose "
                          "depends on the forces within the instant")
    assert msg.endswith(f"say so in its port map {pm}: [options] feedthrough = false")
    assert not (tmp_path / "o").exists()
