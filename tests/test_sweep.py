"""Sweeps on Dask (issue 14): a real scheduler and real workers started as users start them
(``dask scheduler``, ``dask worker``) as subprocesses on 127.0.0.1; results equal a serial run
bit for bit, also when a worker is killed; resume; bad input."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from scenarios.cli import main
from scenarios.scenario import load, run_scenario, select
from scenarios.sweep import parse_grid, parse_random, plan, run_id
from tests.conftest import DASK, DASK_ENV, free_port, wait_for_workers
from tests.test_hardening import killed_while_writing
from tests.test_plant_system import HEADER as PLANT_HEADER
from tests.test_plant_system import ROW as PLANT_ROW
from tests.test_plant_system import plant  # noqa: F401  (the two-FMU plant fixture)

ROOT = Path(__file__).resolve().parent.parent
THESIS = ROOT / "scenarios" / "thesis.csv"
GRID = ["T_B=30,60,120", "current_speed=0,0.5,1,1.5", "t_end=60"]  # 12 short runs
TIMING = {"wall_s", "steps_per_s"}


def _serial(grid: list[str]) -> dict[str, tuple[pd.DataFrame, dict]]:
    """The same points run one after the other in this process."""
    runs = plan(select(load(THESIS), ["7.6.1"], str(THESIS)), parse_grid(grid), {})
    out = {}
    for r in runs:
        res = run_scenario(r.scenario)
        out[r.run_id] = (res.df, res.metrics)
    return out


@pytest.fixture(scope="module")
def serial() -> dict[str, tuple[pd.DataFrame, dict]]:
    return _serial(GRID)


def _assert_equal_to_serial(out: Path, serial: dict) -> None:
    table = pd.read_parquet(out / "sweep.parquet")
    assert sorted(table["run_id"]) == sorted(serial)  # every run exactly once
    assert table["run_id"].is_unique
    for _, row in table.iterrows():
        df, metrics = serial[row["run_id"]]
        ts = pd.read_parquet(out / "runs" / row["run_id"] / "timeseries.parquet")
        assert ts.equals(df), row["run_id"]  # bit for bit
        for k, v in metrics.items():
            if k in TIMING or k == "id":
                continue
            got = row[k]
            assert (got == v) or (pd.isna(got) and pd.isna(v)) or (k == "error" and not v), k


def test_a_sweep_on_a_real_cluster_equals_the_serial_run(cluster: dict, serial: dict,
                                                         tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sw"
    args = ["sweep", str(THESIS), "--case", "7.6.1", "--out", str(out), "--scheduler",
            cluster["address"], "--no-progress"]
    for g in GRID:
        args += ["--grid", g]
    assert main(args) == 0
    assert "12 runs in" in capsys.readouterr().out
    _assert_equal_to_serial(out, serial)
    table = pd.read_parquet(out / "sweep.parquet")
    assert set(table["fmu_sha256"]) and all(len(s) == 64 for s in table["fmu_sha256"])
    assert list(table.columns[:5]) == ["run_id", "case", "T_B", "current_speed", "t_end"]
    definition = json.loads((out / "sweep.json").read_text())
    assert definition["grid"]["T_B"] == ["30", "60", "120"]
    # the FMU travelled as bytes: each worker cached it under its checksum
    sha = table["fmu_sha256"].iloc[0]
    for i in range(2):
        assert (cluster["logs"] / f"cache{i}" / "fmus" / f"{sha}.fmu").is_file()


#: the environment of a client whose worker a test kills: Dask retries a refused connection
#: for 30 s by default (``distributed.comm.timeouts.connect``), so a client that connects to
#: the worker just killed (to fetch a run it finished, say) before the scheduler has noticed
#: waits that long (seen once: the search's test took 36 s instead of 8); 5 s on loopback
KILL_ENV = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="5s")


@contextlib.contextmanager
def own_cluster(workers: int = 2) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """A scheduler and ``workers`` workers (no nanny: a killed worker stays dead) of one
    test's own, for a test that kills one (it would spoil the shared one) or wants none; all
    killed at the end."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=DASK_ENV)
    ws = [subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny",
                            "--no-dashboard", "--host", "127.0.0.1"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=DASK_ENV)
          for _ in range(workers)]
    try:
        wait_for_workers(address, workers)
        yield address, ws
    finally:
        for q in (*ws, sched):
            q.kill()
            q.wait()


def test_a_killed_worker_loses_no_run_and_duplicates_none(tmp_path: Path) -> None:
    """Its own cluster (the killed worker would spoil the shared one)."""
    grid = ["T_B=30,60,120", "current_speed=0,1", "t_end=200"]
    out = tmp_path / "sw"
    with own_cluster() as (address, ws):
        cmd = [sys.executable, "-m", "scenarios.cli", "sweep", str(THESIS), "--case", "7.6.1",
               "--out", str(out), "--scheduler", address, "--no-progress"]
        for g in grid:
            cmd += ["--grid", g]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=KILL_ENV)
        deadline = time.time() + 120
        while time.time() < deadline and not list((out / "runs").glob("*/row.json")):
            time.sleep(0.02)
        ws[1].send_signal(signal.SIGKILL)  # mid-sweep: runs are still queued on it
        at_kill = len(list((out / "runs").glob("*/row.json")))
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        assert at_kill < 6  # the kill came while runs were still to do
    _assert_equal_to_serial(out, _serial(grid))


def drop_first_files(monkeypatch: pytest.MonkeyPatch) -> list:
    """After the first run is sent, the ship's files it needs are dropped from the cluster
    (as when the worker holding them is killed): Dask cancels that run as having lost its
    dependencies.  Returns the list of the runs sent, in order."""
    from scenarios.resend import Submitter

    real, sent = Submitter.submit, []

    def submit(self: Submitter, key: object, run: object, spec: object) -> object:
        f = real(self, key, run, spec)
        sent.append(run)
        if len(sent) == 1:
            self.client.cancel(list(self.remote.values()), force=True)
        return f

    monkeypatch.setattr(Submitter, "submit", submit)
    return sent


def test_a_run_the_cluster_loses_is_sent_again(tmp_path: Path, cluster: dict,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweep sends the files and the lost run again instead of ending on an internal
    error (``scenarios.resend``)."""
    sent = drop_first_files(monkeypatch)
    out = tmp_path / "sw"
    assert main(["sweep", str(THESIS), "--case", "7.3.1", "--grid", "T_B=30,60", "--grid",
                 "t_end=20", "--out", str(out), "--scheduler", cluster["address"],
                 "--no-progress"]) == 0
    table = pd.read_parquet(out / "sweep.parquet")
    assert len(table) == 2 and (table["stop_reason"] != "error").all()
    ids = [r.run_id for r in sent]
    assert ids.count(ids[0]) >= 2 and set(ids) == set(table["run_id"])


def test_a_rerun_computes_only_the_missing_runs(tmp_path: Path, cluster: dict) -> None:
    out = tmp_path / "sw"
    cmd = [sys.executable, "-m", "scenarios.cli", "sweep", str(THESIS), "--case", "7.6.1",
           "--out", str(out), "--scheduler", cluster["address"], "--no-progress", "--grid",
           "T_B=30,45,60,90,120,180", "--grid", "t_end=300"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while time.time() < deadline and len(list((out / "runs").glob("*/row.json"))) < 2:
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "runs of the sweep; sweep.parquet in" in err
    done = {d.parent.name for d in (out / "runs").glob("*/row.json")}
    assert 2 <= len(done) < 6
    table = pd.read_parquet(out / "sweep.parquet")
    assert set(table["run_id"]) == done  # only complete runs
    assert not list(out.rglob("*.part*"))
    # then a sweep killed outright while it wrote a run's row and the table (SIGKILL: what
    # it leaves is half-written hidden files, which the next sweep removes and names)
    first = sorted(done)[0]
    (out / "runs" / first / "row.json").unlink()
    done.discard(first)
    for f in (out / "runs" / first / "row.json", out / "sweep.parquet"):
        killed_while_writing(f)
    (table_left,) = [q.name for q in out.glob(".sweep.parquet.*.part.parquet")]
    (row_left,) = [f"runs/{first}/{q.name}" for q in (out / "runs" / first).glob(".row.json.*")]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"6 runs in {out}/sweep.parquet: {6 - len(done)} computed, {len(done)} already on " \
           "disk; 0 stopped on an error" in again.stdout
    assert (f"shipcosim: warning: --out {out}: removed what a sweep killed before it could "
            f"clean up had left half-written: {table_left}, {row_left}"
            ) in again.stderr.splitlines(), again.stderr
    assert not list(out.rglob("*.part*"))


def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sw"
    assert main(["sweep", str(THESIS), "--case", "7.6.1", "--out", str(out), "--workers", "1",
                 "--no-progress", "--grid", "os_u0=2,1e150", "--grid", "t_end=20"]) == 1
    assert "2 runs in" in capsys.readouterr().out
    t = pd.read_parquet(out / "sweep.parquet").set_index("os_u0")
    assert t.loc[1e150, "stop_reason"] == "error" and "non-finite" in t.loc[1e150, "error"]
    assert t.loc[2.0, "stop_reason"] == "end_time" and t.loc[2.0, "error"] == ""
    # the failed run's row is a complete row of its run: a rerun trusts both
    assert main(["sweep", str(THESIS), "--case", "7.6.1", "--out", str(out), "--workers", "1",
                 "--no-progress", "--grid", "os_u0=2,1e150", "--grid", "t_end=20"]) == 1
    assert "0 computed, 2 already on disk; 1 stopped on an error" in capsys.readouterr().out
    again = pd.read_parquet(out / "sweep.parquet").set_index("os_u0")
    assert again.equals(t)


@pytest.mark.parametrize("args, message", [
    (["--grid", "T_X=1,2"], "--grid T_X: unknown parameter (the optional scenario columns: "
                            "t_end, u_d, T_B,"),
    (["--grid", "T_B=25,abc"], "--grid T_B=abc (case 7.6.1): cannot parse 'abc' as a number"),
    (["--grid", "T_B=-5"], "--grid T_B=-5 (case 7.6.1): -5 must be positive"),
    (["--grid", "T_B"], "--grid 'T_B': write NAME=v1,v2,... (e.g. T_B=25,50,100)"),
    (["--random", "current_speed=2:1", "--samples", "3"],
     "--random current_speed: lo = 2 is above hi = 1"),
    (["--random", "current_speed=0:1"], "--samples 0: must be at least 1 with --random"),
    (["--scheduler", "tcp://127.0.0.1:9", "--timeout", "2", "--grid", "T_B=30"],
     "--scheduler tcp://127.0.0.1:9: cannot reach a Dask scheduler within 2 s"),
    (["--workers", "4", "--scheduler", "tcp://127.0.0.1:9", "--grid", "T_B=30"],
     "--workers 4 with --scheduler tcp://127.0.0.1:9: give one (--workers starts a cluster "
     "here, --scheduler uses a running one's workers)"),
])
def test_bad_sweep_input_is_one_line_and_writes_nothing(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture,
                                                        args: list[str], message: str) -> None:
    out = tmp_path / "sw"
    t0 = time.perf_counter()
    code = main(["sweep", str(THESIS), "--case", "7.6.1", "--out", str(out), "--no-progress",
                 *args])
    assert time.perf_counter() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"shipcosim: error: {message}"), err[0]
    assert not out.exists()


def test_random_points_depend_only_on_the_seed() -> None:
    scs = select(load(THESIS), ["7.6.1"], str(THESIS))
    r = parse_random(["current_speed=0:1.5", "T_B=20:200"])
    a = plan(scs, {}, r, samples=5, seed=7)
    b = plan(scs, {}, r, samples=5, seed=7)
    c = plan(scs, {}, r, samples=5, seed=8)
    assert [x.params for x in a] == [x.params for x in b] != [x.params for x in c]
    for x in a:
        p = dict(x.params)
        assert 0 <= float(p["current_speed"]) <= 1.5 and 20 <= float(p["T_B"]) <= 200
        assert x.run_id == run_id("7.6.1", x.params)
        assert x.scenario.config.vs.T_B == float(p["T_B"])


def test_the_shipped_study_writes_its_heat_map(tmp_path: Path, cluster: dict,
                                               capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "study"
    study = ROOT / "scenarios" / "studies" / "feasibility.json"
    assert main(["sweep", "--from", str(study), "--out", str(out), "--scheduler",
                 cluster["address"], "--no-progress"]) == 0
    table = pd.read_parquet(out / "sweep.parquet")
    assert len(table) == 16 and (table["stop_reason"] == "end_of_path").all()
    assert (out / "heatmap.png").stat().st_size > 10_000
    # the thesis' answer in numbers: a longer T_B keeps the ship further out, more gently
    by_tb = table.groupby("T_B")[["min_clearance_os", "max_abs_tau_N"]].mean()
    assert by_tb["min_clearance_os"].is_monotonic_increasing
    assert by_tb["max_abs_tau_N"].is_monotonic_decreasing


def test_a_definition_in_its_own_output_folder_is_kept_and_reruns(
        tmp_path: Path, cluster: dict, capsys: pytest.CaptureFixture,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``sweep --from study/sweep.json --out study``: the hand-written definition (with a
    key of its own) stays byte for byte, and the same command then reruns nothing.  A
    sweep given a relative CSV path writes a ``sweep.json`` that ``--from`` reads back from
    anywhere."""
    import shutil

    shutil.copy(THESIS, tmp_path / "thesis.csv")
    study = tmp_path / "study"
    study.mkdir()
    text = json.dumps({"about": "mine", "scenarios": "../thesis.csv", "cases": ["7.6.1"],
                       "grid": {"T_B": ["30"], "t_end": ["20"]}}, indent=3)
    (study / "sweep.json").write_text(text)
    argv = ["sweep", "--from", str(study / "sweep.json"), "--out", str(study), "--scheduler",
            cluster["address"], "--no-progress"]
    assert main(argv) == 0
    assert (study / "sweep.json").read_text() == text
    capsys.readouterr()
    assert main(argv) == 0
    assert (study / "sweep.json").read_text() == text
    assert capsys.readouterr().out.strip().endswith("0 computed, 1 already on disk; 0 stopped "
                                                    "on an error")
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "thesis.csv", "--case", "7.6.1", "--grid", "t_end=20", "--out",
                 "rel", "--scheduler", cluster["address"], "--no-progress"]) == 0
    monkeypatch.chdir(study)
    assert main(["sweep", "--from", str(tmp_path / "rel" / "sweep.json"), "--out",
                 str(tmp_path / "again"), "--scheduler", cluster["address"],
                 "--no-progress"]) == 0
    a = pd.read_parquet(tmp_path / "rel" / "sweep.parquet")
    b = pd.read_parquet(tmp_path / "again" / "sweep.parquet")
    assert list(a["run_id"]) == list(b["run_id"]) and len(a) == 1


@pytest.mark.parametrize("ship", ["OspSystemStructure.xml", "plant.ssp", "."])
def test_a_sweep_takes_every_ship_run_takes(tmp_path: Path, cluster: dict,
                                            plant: Path, ship: str) -> None:  # noqa: F811
    """An OSP structure, an SSP archive or a structure's folder as ``--ship``: each member
    FMU travels to the workers by its checksum (its sidecar beside it) and the run equals
    ``shipcosim run`` of the same ship."""
    csv = tmp_path / "s.csv"
    csv.write_text(PLANT_HEADER + PLANT_ROW.replace(",300", ",40"))
    ports = plant / "system.toml"
    out = tmp_path / "sw"
    assert main(["sweep", str(csv), "--grid", "T_B=50", "--out", str(out), "--ship",
                 str(plant / ship), "--ports", str(ports), "--scheduler",
                 cluster["address"], "--no-progress"]) == 0
    t = pd.read_parquet(out / "sweep.parquet")
    (rid,) = t["run_id"]
    assert t.loc[0, "stop_reason"] == "end_time" and t.loc[0, "error"] == ""
    ran = tmp_path / "ran"
    csv2 = tmp_path / "r.csv"
    csv2.write_text(PLANT_HEADER.replace(",t_end", ",t_end,T_B")
                    + PLANT_ROW.replace(",300\n", ",40,50\n"))
    assert main(["run", str(csv2), "--out", str(ran), "--ship", str(plant / ship), "--ports",
                 str(ports), "--no-progress", "--outputs", "parquet"]) == 0
    a = pd.read_parquet(out / "runs" / rid / "timeseries.parquet")
    b = pd.read_parquet(ran / "a" / "timeseries.parquet")
    assert a.equals(b)


def test_a_row_of_an_older_version_is_done_again_with_a_warning(
        tmp_path: Path, cluster: dict, capsys: pytest.CaptureFixture) -> None:
    """A ``row.json`` as the previous version wrote it (the bare summary row, no run id) is
    no proof of its parameters: a resume names it in a warning and computes its run again."""
    out = tmp_path / "sw"
    argv = ["sweep", str(THESIS), "--case", "7.6.1", "--grid", "t_end=20", "--out", str(out),
            "--scheduler", cluster["address"], "--no-progress"]
    assert main(argv) == 0
    (row,) = (out / "runs").glob("*/row.json")
    row.write_text(json.dumps(json.loads(row.read_text())["summary"]))
    capsys.readouterr()
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert (f"shipcosim: warning: {row.resolve()} is a row of an older version (no run id): "
            f"run {row.parent.name} of case 7.6.1 is done again") in cap.err
    assert "1 computed, 0 already on disk" in cap.out
    assert json.loads(row.read_text())["run_id"] == row.parent.name


def test_a_plugin_file_travels_to_the_workers(tmp_path: Path, cluster: dict,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """``sweep --plugin rel.py``: the workers (other processes, another working folder) get
    the file's text and register it; each run equals ``shipcosim run`` of the same point."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweeper.py").write_text(
        "from guidance.plugin import Command, Nominal\n\n"
        "class Sweeper(Nominal):\n    name = 'sweeper'\n\n"
        "    def command(self, s):\n        return Command(s.path.course + 0.1, s.u_d)\n")
    head = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,dt,t_end"
    (tmp_path / "c.csv").write_text(
        f"{head}\nsw,variable_speed_unicycle,modified_obstacle,sweeper,0,0,1600,0,0.2,200\n")
    (tmp_path / "c.targets.csv").write_text(
        "id,target,x,y,course,speed,r,model,t_start\nsw,T1,1600,0,3.14159,2.0,100,kinematic,0\n")
    assert main(["sweep", "c.csv", "--plugin", "sweeper.py", "--grid", "T_B=30,60", "--out",
                 "sw", "--scheduler", cluster["address"], "--no-progress"]) == 0
    t = pd.read_parquet(tmp_path / "sw" / "sweep.parquet").set_index("T_B")
    assert list(t["error"]) == ["", ""] and set(t["stop_reason"]) == {"end_time"}
    assert set(t["design"]) == {"variable_speed_unicycle+modified_obstacle+sweeper"}
    (tmp_path / "r.csv").write_text(
        f"{head},T_B\nsw,variable_speed_unicycle,modified_obstacle,sweeper,0,0,1600,0,0.2,200,"
        "60\n")
    (tmp_path / "r.targets.csv").write_text((tmp_path / "c.targets.csv").read_text())
    assert main(["run", "r.csv", "--plugin", "sweeper.py", "--out", "ran", "--no-progress",
                 "--outputs", "parquet"]) == 0
    a = pd.read_parquet(tmp_path / "sw" / "runs" / t.loc[60.0, "run_id"] / "timeseries.parquet")
    b = pd.read_parquet(tmp_path / "ran" / "sw" / "timeseries.parquet")
    assert a.equals(b) and b["vs_psi"].iloc[-1] == pytest.approx(0.1, abs=1e-3)


def test_a_heat_map_of_a_metric_the_grid_does_not_change_draws_without_a_warning(
        tmp_path: Path) -> None:
    """Two grid points whose runs both failed (no value to colour), and two with the same
    least clearance and yaw moment (a run too short for the swept time constant to matter):
    each map is drawn, and matplotlib has no singular colour range to warn about."""
    import warnings

    from scenarios.sweepout import write_heatmap

    for clear, tau in ((math.nan, math.nan), (5.0, 0.0)):
        table = pd.DataFrame({"case": ["7.3.1", "7.3.1"], "T_B": [30.0, 60.0],
                              "t_end": [20.0, 20.0], "min_clearance_os": [clear, clear],
                              "max_abs_tau_N": [tau, tau]})
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            write_heatmap(table, ["T_B", "t_end"], tmp_path)
        assert (tmp_path / "heatmap.png").stat().st_size > 1000


def test_a_first_signal_ends_a_wait_for_a_run_that_does_not_come_back(cluster: dict) -> None:
    """A sweep and a search wait for their runs with ``scenarios.resend.next_done``: a first
    SIGINT (which only records itself, cosim.interrupt) ends the wait within a poll, not once
    the run comes back, so a run that never ends (a plug-in whose call never returns) cannot
    hold a Ctrl-C for ever.  Here the run takes 3 s and the signal comes after 0.2 s."""
    import os
    import threading

    from dask.distributed import Client, as_completed, wait

    from cosim import interrupt
    from scenarios.resend import POLL, next_done

    with Client(cluster["address"], timeout="20s") as c:
        g = c.submit(time.sleep, 0.01, pure=False)
        assert next_done(as_completed([g]), {g: None}) is g  # no signal: the run back
        f = c.submit(time.sleep, 3.0, pure=False)
        restore = interrupt.install()
        try:
            threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()
            t0 = time.monotonic()
            with pytest.raises(KeyboardInterrupt, match="SIGINT"):
                next_done(as_completed([f]), {f: None})
            waited = time.monotonic() - t0
        finally:
            restore()
            interrupt.install()()  # the signal forgotten, the handlers as they were
        assert 0.2 <= waited < 0.2 + POLL + 1.2 < 3.0  # (a loaded machine is slow to wake)
        wait(f)  # (the worker is free again for the next test)


def test_a_scheduler_without_workers_is_one_line_and_writes_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A real scheduler that no worker has joined: a sweep and a search each say so in one
    line naming it, exit 2, and make no ``--out`` (the search used to fail on an internal
    error once Dask gave up scattering the ship's files, with its database written)."""
    with own_cluster(0) as (address, _):
        (tmp_path / "c.csv").write_text(
            "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
            "obstacle_r,dt,t_end\ncross,unicycle,modified_obstacle,los,0,0,2000,0,,,,0.5,100\n")
        (tmp_path / "c.targets.csv").write_text(
            "id,target,x,y,course,speed,r,model,t_start\n"
            "cross,T1,800,1200,4.71238898038469,2.0,120,kinematic,0\n")
        for verb, extra in (("sweep", ["--grid", "T_B=30"]),
                            ("search", ["--param", "T1.tcpa=200:500", "--budget", "2"])):
            out = tmp_path / verb
            code = main([verb, str(tmp_path / "c.csv"), "--case", "cross", *extra, "--out",
                         str(out), "--scheduler", address, "--timeout", "1", "--no-progress"])
            err = capsys.readouterr().err.strip().splitlines()
            assert code == 2 and err == [
                f"shipcosim: error: --scheduler {address}: the scheduler has no workers (none "
                f"joined within 1 s; start some with: dask worker {address})"], (verb, err)
            assert not out.exists(), verb
