"""Parameter sweeps and Monte Carlo on Dask (``shipcosim sweep``, ``docs/sweeps.md``).

A sweep is a set of *runs*: each selected case of a scenario file with values for some of its
optional columns, from ``--grid NAME=v1,v2,...`` axes (their product) and ``--random
NAME=lo:hi`` axes (``--samples N`` uniform points, ``--seed S``; the same seed gives the same
points anywhere).  Every value is checked by the scenario format's own rules before anything
runs.  Runs go to a Dask cluster: an embedded ``LocalCluster`` (``--workers N``) or a running
scheduler (``--scheduler ADDRESS``).  Nothing depends on a path of the client: the scenario rows
travel as data and the plant FMU as bytes, cached on each worker by its SHA-256.  The client
writes each finished run atomically (``runs/<run_id>/timeseries.parquet``, then ``row.json``);
a rerun skips the runs already on disk (a row is trusted only when it names its run and its
parameters), a run that raises is recorded with its error, and Ctrl-C leaves only complete
runs and a ``sweep.parquet`` of them.  What a sweep writes follows the output rules of
``docs/outputs.md``: inside ``--out``, never through a symbolic link, never over a file that
shipcosim did not write (the folder's marker ``.shipcosim-sweep.json``), never over an input.
"""


from __future__ import annotations

import hashlib
import io
import math
import os
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from cosim.errors import BudgetError
from cosim.files import (
    FolderHold,
    atomic_write,
    existing_outputs,
    read_regular,
    writable_dir,
)
from cosim.units import osp_sidecar
from scenarios import version
from scenarios.outputs import say_removed
from scenarios.resend import Submitter, next_done
from scenarios.scenario import (
    SUMMARY_ALL,
    load,
    select,
)
from scenarios.sweepout import (
    HEATMAP,
    OUR_NAMES,
    RUNS,
    SWEEP_DEF,
    SWEEP_MARKER,
    SWEEP_TABLE,
    is_own_definition,
    prepare_out,
    read_row,
    remove_stale_writes,
    runs_on_disk,
    sweep_table,
    write_definition,
    write_heatmap,
    write_marker,
    write_run,
    write_table,
)
from scenarios.sweepplan import (
    DEFINITION_KEYS,
    MAX_RUNS,
    Run,
    SweepError,
    check_counts,
    from_definition,
    parse_grid,
    parse_random,
    plan,
    read_input,
    run_id,
    size,
)

#: what users and the command line import from here (the plan and the output folder are in
#: scenarios.sweepplan and scenarios.sweepout)
__all__ = ["sweep", "SweepError", "Run", "plan", "MAX_RUNS", "from_definition", "parse_grid",
           "parse_random", "run_id", "size", "check_counts", "check_options", "prepare_out",
           "ship_spec", "ShipSpec", "run_task", "WORKER_CONFIG", "SWEEP_MARKER", "SWEEP_TABLE",
           "SWEEP_DEF", "RUNS", "HEATMAP", "OUR_NAMES", "DEFINITION_KEYS", "read_row"]


# ================================================================== on a worker
#: the FMU files this worker process has checked, by checksum
_VERIFIED: dict[str, Path] = {}


def _fmu_on_worker(data: bytes, sha: str, name: str | None = None) -> Path:
    """The FMU bytes as a file in this machine's cache, by checksum (written once, atomically;
    its content checked once per worker process, its presence every time): ``<sha>.fmu``,
    or ``<sha>/<name>`` for a member of a plant (its own file name, so that its OSP sidecar
    can lie beside it)."""
    from fmus.build import cache_dir

    key = f"{sha}/{name}" if name else sha
    known = _VERIFIED.get(key)
    if known is not None and known.is_file():
        return known
    d = cache_dir() / "fmus"
    if name:
        d = d / sha
    d.mkdir(parents=True, exist_ok=True)
    path = d / (name or f"{sha}.fmu")
    if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != sha:
        atomic_write(path, lambda p: p.write_bytes(data))
    _VERIFIED[key] = path
    return path


@dataclass(frozen=True)
class ShipSpec:
    """The ship of a run as data: ``own`` (the project's plant), ``fmu`` (one FMU, by the
    SHA-256 of its bytes) or ``plant`` (a plant of several FMUs: each member's file name and
    SHA-256, its OSP sidecar's text, start values and the connections), with the port map's
    TOML text (``None``: the default map) and the label that names the ship in messages."""

    kind: str
    label: str
    ports: str | None = None
    sha: str = ""
    members: tuple[tuple[str, str, str, str | None, tuple[tuple[str, float], ...]], ...] = ()
    connections: tuple[tuple[str, str, str, str], ...] = ()

    @property
    def blobs(self) -> tuple[str, ...]:
        """The SHA-256 of every file this ship needs on a worker."""
        return (self.sha,) if self.kind != "plant" else tuple(m[2] for m in self.members)


def _plant_map(spec: ShipSpec, blobs: Mapping[str, bytes]) -> Any:
    """The port map of a ``plant`` ship on this worker: its ``[plant]`` section made from the
    members cached here (the map's own ``[plant]``, if it had one, is this one)."""
    from guidance.ports import PortMap

    data = dict(tomllib.loads(spec.ports)) if spec.ports else {}
    inst: dict[str, str] = {}
    start: dict[str, float] = {}
    for name, fname, sha, sidecar, values in spec.members:
        path = _fmu_on_worker(blobs[sha], sha, fname)
        if sidecar is not None:
            side = osp_sidecar(path)
            if not side.is_file() or side.read_text(encoding="utf-8") != sidecar:
                _write_text(side, sidecar)
        inst[name] = str(path)
        start |= {f"{name}.{k}": v for k, v in values}
    data["plant"] = {"instances": inst, "start": start,
                     "connections": [[f"{a}.{x}", f"{b}.{y}"] for a, x, b, y in
                                     spec.connections]}
    return PortMap.from_dict(data, spec.label)


def _write_text(path: Path, text: str) -> None:
    def write(p: Path) -> None:
        p.write_text(text, encoding="utf-8")

    atomic_write(path, write)


def run_task(run: Run, spec: ShipSpec, blobs: Mapping[str, bytes],
             timeseries: bool, plugins: tuple[tuple[str, str | None], ...] = ()
             ) -> dict[str, Any]:
    """Run one point where this function runs (a Dask worker): returns its summary row and,
    if asked, its time series as Parquet bytes.  Never raises for a bad run: the error is in
    the row.  ``plugins`` are registered here first (:func:`guidance.plugin.sources`)."""
    from guidance.plugin import load_sources
    from guidance.ports import PortMap
    from scenarios.scenario import build, run_scenario

    t0 = time.perf_counter()
    try:
        load_sources(plugins)
        if spec.kind == "own":
            path = _fmu_on_worker(blobs[spec.sha], spec.sha)
            res = run_scenario(run.scenario, built=build(run.scenario, own_fmu=path))
        elif spec.kind == "fmu":
            path = _fmu_on_worker(blobs[spec.sha], spec.sha)
            pm = PortMap.from_dict(tomllib.loads(spec.ports), spec.label) if spec.ports else None
            res = run_scenario(run.scenario, path, pm)
        else:
            res = run_scenario(run.scenario, spec.label, _plant_map(spec, blobs))
        row = dict(res.metrics)
        enc: list[dict[str, Any]] = list(res.encounters)
        # the whole case, building included, as wall_s means in summary.csv
        row["wall_s"] = time.perf_counter() - t0
        data = None
        if timeseries:
            buf = io.BytesIO()
            res.df.to_parquet(buf, index=True, use_dictionary=False)  # 3 x faster for floats
            data = buf.getvalue()
    except Exception as e:
        return failed(run, f"{type(e).__name__}: {e}", time.perf_counter() - t0)
    return {"row": row, "timeseries": data, "encounters": enc}


def failed(run: Run, error: str, wall: float = 0.0) -> dict[str, Any]:
    """The result of a run that did not run through: every summary column NaN, the error on
    one line (docs/sweeps.md)."""
    row: dict[str, Any] = {c: math.nan for c in SUMMARY_ALL}
    row |= {"id": run.scenario.id, "stop_reason": "error", "steps": 0,
            "error": " ".join(error.split()), "wall_s": wall, "vs_safe": False}
    return {"row": row, "timeseries": None, "encounters": []}


def ship_spec(ship: str | Path, ports: str | Path | None, flag: str = "--ship",
              pflag: str = "--ports") -> tuple[ShipSpec, dict[str, bytes]]:
    """The ship of ``--ship``/``--ports`` as a :class:`ShipSpec` and the bytes of its files
    by SHA-256: every ship ``run`` takes (an FMU, an OSP structure or its folder, an SSP
    ``.ssd``/``.ssp``, a port map with ``[plant]``), each file read once here."""
    from cosim.plant_system import discard, from_section, is_structure, load_structure
    from guidance.ports import PortMap

    # the map checked (every problem named, before anything runs), and its text to send
    pm = PortMap.load(ports) if ports is not None else None
    text = read_input(ports, pflag).decode("utf-8") if ports is not None else None
    if Path(ship).suffix.lower() == ".toml" or (pm is not None and pm.plant is not None):
        if pm is None or pm.plant is None:
            raise SweepError(f"{flag} {ship}: a port map ship needs --ports naming the map "
                             "with its [plant] section")
        structure = from_section(pm.plant, Path(pm.source).parent, pm.source)
    elif is_structure(ship):
        structure = load_structure(ship, flag)
    else:
        from cosim.fmu import read_description

        data = read_input(ship, flag)
        read_description(ship)  # an FMU this master runs, or one line naming it, before a run
        sha = hashlib.sha256(data).hexdigest()
        return ShipSpec("fmu", Path(ship).name, text, sha), {sha: data}
    try:
        blobs: dict[str, bytes] = {}
        members = []
        for inst in structure.instances:
            data = read_input(inst.source, f"{structure.source}: instance {inst.name}:")
            sha = hashlib.sha256(data).hexdigest()
            blobs[sha] = data
            side = osp_sidecar(inst.source)
            sidecar = read_input(side, "sidecar").decode("utf-8") if side.is_file() else None
            members.append((inst.name, inst.source.name, sha, sidecar,
                            tuple(sorted(inst.start.items()))))
    finally:
        discard(structure)
    return ShipSpec("plant", structure.source, text, members=tuple(members),
                    connections=structure.connections), blobs


#: worker settings for pure-Python runs that hold the GIL (benchmarks/sweep.py): no
#: statistical profiler (it samples every 10 ms), glibc's default malloc trim threshold (dask's
#: 64 KiB makes the allocation-heavy loop trim and refault memory), and the periodic
#: housekeeping callbacks less often (each one takes the GIL from the run)
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 128 * 1024,
    "distributed.admin.tick.interval": "2s",
    "distributed.worker.memory.monitor-interval": "2s",
    "distributed.admin.system-monitor.interval": "5s",
    # runs of one sweep are alike: the scheduler's work stealing (every 100 ms) only wakes
    # the processes that compete with the runs for the cores
    "distributed.scheduler.work-stealing": False,
}


def _probe(address: str, timeout: float) -> None:
    """Ask ``address`` who it is, the whole exchange (connect, Dask's handshake, the answer)
    bounded by ``timeout`` seconds: a port that accepts and never answers, or answers in
    another protocol, is a :class:`TimeoutError` or :class:`OSError` here, not a hang."""
    import asyncio

    from distributed.comm import connect

    async def ask() -> object:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> object:
        return await asyncio.wait_for(ask(), timeout)

    try:
        who = asyncio.run(bounded())
    except TimeoutError:
        raise TimeoutError(f"no answer within {timeout:g} s") from None
    except (OSError, ValueError):
        raise
    except Exception as e:  # a peer that speaks another protocol: any decoding error
        raise OSError(f"not a Dask scheduler ({type(e).__name__}: {e})") from None
    if not isinstance(who, dict) or who.get("type") != "Scheduler":
        raise OSError("it answered, but is not a Dask scheduler")


class Cluster:
    """A Dask client: on a running scheduler, or on an embedded ``LocalCluster``."""

    def __init__(self, workers: int | None, scheduler: str | None, timeout: float) -> None:
        import logging

        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if scheduler:
            try:
                _probe(scheduler, timeout)
                self.client = Client(scheduler, timeout=f"{timeout}s")
            except (OSError, TimeoutError, ValueError) as e:
                raise SweepError(f"--scheduler {scheduler}: cannot reach a Dask scheduler "
                                 f"within {timeout:g} s ({' '.join(str(e).split())[:200]})"
                                 ) from None
            try:  # a scheduler without workers would take the runs and never run them
                self.client.wait_for_workers(1, timeout=timeout)
            except TimeoutError:
                self.client.close()
                raise SweepError(f"--scheduler {scheduler}: the scheduler has no workers (none "
                                 f"joined within {timeout:g} s; start some with: dask worker "
                                 f"{scheduler})") from None
        else:
            import dask

            n = workers or os.cpu_count() or 1
            # the workers' statistical profiler samples every 10 ms and costs pure-Python runs
            # about a quarter of their speed (benchmarks/sweep.py): off, as docs/sweeps.md
            # recommends for real workers too; no dashboard (its Bokeh pages cost every
            # embedded cluster a second to start, and nothing prints its address: a user who
            # wants one starts a scheduler and passes --scheduler).  The scheduler's own HTTP
            # server (health, metrics) still starts: on a free port, not on 8787, which a
            # second cluster on the machine would find taken
            with dask.config.set(WORKER_CONFIG):
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0",
                                            scheduler_kwargs={"dashboard": False},
                                            silence_logs=logging.ERROR)
            self.client = Client(self.cluster)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def ship_specs(runs: Sequence[Run], ship: str | Path | None, ports: str | Path | None
           ) -> tuple[dict[str, ShipSpec], dict[str, bytes]]:
    """Each run's ship (``--ship``/``--ports``, else the row's ``ship_fmu``/``ports``, else the
    project's plant), each ship read and checked once, and the bytes of every file by
    SHA-256."""
    from fmus.build import cached_fmu

    specs: dict[tuple[str, str], ShipSpec] = {}
    blobs: dict[str, bytes] = {}
    out = {}
    for x in runs:
        sc = x.scenario
        args: tuple[str | Path, str | Path | None, str, str] | None = None
        if ship is not None:
            key, args = (str(ship), str(ports)), (ship, ports, "--ship", "--ports")
        elif "ship_fmu" in sc.opts:
            pp = sc.file_column("ports") if "ports" in sc.opts else None
            key = (str(sc.file_column("ship_fmu")), str(pp))
            args = (sc.file_column("ship_fmu"), pp, f"{sc.where}: column ship_fmu:",
                    f"{sc.where}: column ports:")
        else:
            key = ("", "")
        if key not in specs:
            if args is not None:
                spec, b = ship_spec(*args)
            else:
                data = read_regular(cached_fmu())
                sha = hashlib.sha256(data).hexdigest()
                spec, b = ShipSpec("own", "plant", sha=sha), {sha: data}
            specs[key] = spec
            blobs |= b
        out[x.run_id] = specs[key]
    return out, blobs


def _check_budgets(runs: Sequence[Run], root: Path, timeseries: bool,
                   max_memory: int) -> None:
    """The sweep's memory (per run, on a worker) and disk (every time series, and the rows)
    against the limits, before anything runs; a refusal names the estimate."""
    import shutil

    from scenarios.scenario import record_of
    from scenarios.study import budget, gib

    disk = 0
    per: dict[tuple[str, float, object], Any] = {}  # the same case and steps: one estimate
    for x in runs:
        sc = x.scenario
        key = (sc.id, sc.dt, sc.opts.get("t_end"))
        if key not in per:
            per[key] = budget(sc, len(record_of(sc)) + 8 * len(sc.targets) + 16)
        b = per[key]
        if b.memory > max_memory:
            at = ", ".join(f"{k}={v}" for k, v in x.params) or "no parameters"
            raise BudgetError(f"sweep of case {sc.id} ({at}): {b.steps:,} steps would need "
                              f"about {gib(b.memory)} of memory on a worker, above the "
                              f"limit of {gib(max_memory)} (raise dt, lower t_end, or raise "
                              "--max-memory)")
        disk += (b.disk // 3 if timeseries else 0) + 4096  # Parquet only, and the row
    free = shutil.disk_usage(existing_outputs(root)).free
    if disk > free:
        raise BudgetError(f"--out {root}: the sweep's {len(runs):,} runs would write about "
                          f"{gib(disk)}, but only {gib(free)} are free there (try "
                          "--no-timeseries, or fewer runs)")


def check_options(workers: int | None, timeout: float, max_runs: int = MAX_RUNS,
                  ship: str | Path | None = None, ports: str | Path | None = None,
                  scheduler: str | None = None) -> None:
    """``--workers``, ``--timeout``, ``--max-runs`` and ``--ports`` as a sweep (and a search)
    can use them; ``--workers`` with ``--scheduler`` would be ignored (docs/sweeps.md)."""
    if workers is not None and scheduler:
        raise SweepError(f"--workers {workers} with --scheduler {scheduler}: give one (--workers "
                         "starts a cluster here, --scheduler uses a running one's workers)")
    if ports is not None and ship is None:
        raise SweepError("--ports needs --ship (the project's plant has its own map)")
    if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 1:
        raise SweepError(f"--max-runs {max_runs}: must be at least 1")
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise SweepError(f"--workers {workers}: must be at least 1 (leave it out for one "
                         "per core)")
    if not (isinstance(timeout, int | float) and math.isfinite(timeout) and timeout > 0):
        raise SweepError(f"--timeout {timeout}: must be a positive, finite number of seconds")


def sweep(path: str | Path, cases: Iterable[str] | None = None, out: str | Path = "sweep",
          grid: Sequence[str] | dict[str, list[str]] = (),
          random: Sequence[str] | dict[str, tuple[float, float]] = (), samples: int = 0,
          seed: int = 0, workers: int | None = None, scheduler: str | None = None,
          timeseries: bool = True, force: bool = False, ship: str | Path | None = None,
          ports: str | Path | None = None, progress: bool = False,
          timeout: float = 10.0, max_runs: int = MAX_RUNS,
          max_memory: int | None = None, definition: str | Path | None = None,
          warn: Callable[[str], None] | None = None,
          plugins: Sequence[str] = ()) -> pd.DataFrame:
    """Run a sweep (module docstring) and return ``sweep.parquet`` as a DataFrame: one row per
    run, its parameters, then every summary column, the package version and the FMU's
    SHA-256.  Runs already on disk in ``out`` are kept (``force`` reruns them).  Everything is
    checked before the first write: the flags, every value, the sweep's size against
    ``max_runs`` and its budgets, the ship, and the output folder (``prepare_out``);
    ``definition`` is the ``--from`` file; ``plugins`` are registered here and on each worker."""
    from guidance.plugin import sources
    from scenarios.study import DEFAULT_MAX_MEMORY

    check_options(workers, timeout, max_runs, ship, ports, scheduler)
    srcs = sources(plugins)
    g = grid if isinstance(grid, dict) else parse_grid(grid)
    r = random if isinstance(random, dict) else parse_random(random)
    runs = plan(select(load(path), cases, str(path)), g, r, samples, seed, max_runs)
    scen = [x.scenario for x in runs]
    inputs = [Path(path), *(Path(p) for p in (ship, ports, definition) if p is not None)]
    inputs += [sc.file_column(k) for sc in scen for k in ("ship_fmu", "ports") if k in sc.opts]
    root = prepare_out(out, inputs, definition)
    _check_budgets(runs, root, timeseries, max_memory or DEFAULT_MAX_MEMORY)
    specs, blobs = ship_specs(runs, ship, ports)
    # one command at a time writes into a folder (docs/outputs.md, One command per folder):
    # held from here when it exists, else from when it is made
    with FolderHold(root, "--out", out, SweepError) as hold:
        done = {} if force else runs_on_disk(root, runs, warn or (lambda m: None))
        todo = [x for x in runs if x.run_id not in done]
        meta = {"version": version()} | {rid: (sp.sha or ",".join(sp.blobs))
                                         for rid, sp in specs.items()}
        cl = Cluster(workers, scheduler, timeout) if todo else None  # reachable before writes
        try:
            root = writable_dir(out, "--out", SweepError)
            hold.take()
            if hold.fd is not None:  # held: what a killed sweep left half-written can go
                say_removed(remove_stale_writes(root, todo), out, "sweep", warn)
            write_marker(root)
            if not is_own_definition(root, definition):
                write_definition(root, path, cases, g, r, samples, seed, ship, ports)
            table = _run_and_write(cl, todo, specs, blobs, root, done, runs, meta,
                                   timeseries, progress, srcs)
        finally:
            if cl is not None:
                cl.close()
        if len(g) == 2 and not r and len(table):
            write_heatmap(table, list(g), root)
    table.attrs["computed"] = len(todo)
    return table


def _run_and_write(cl: Cluster | None, todo: list[Run], specs: dict[str, ShipSpec],
                   blobs: dict[str, bytes], root: Path, done: dict[str, dict[str, Any]],
                   runs: list[Run], meta: dict[str, str], timeseries: bool, progress: bool,
                   plugins: tuple[tuple[str, str | None], ...]) -> pd.DataFrame:
    """The runs ``todo`` computed (:func:`_compute`), then ``sweep.parquet`` written with every
    run on disk, however the computing ends; Ctrl-C is :class:`RunInterrupted`."""
    try:
        if cl is not None:
            _compute(cl, todo, specs, blobs, root, done, timeseries, progress, plugins)
    except KeyboardInterrupt as e:
        from cosim.interrupt import requested
        from scenarios.study import RunInterrupted

        raise RunInterrupted(requested() or str(e) or "SIGINT",
                             [x.run_id for x in runs if x.run_id in done], len(runs), root,
                             "runs") from None
    finally:
        table = sweep_table(runs, done, meta)
        write_table(root, table)
    return table


def _compute(cl: Cluster, todo: list[Run], specs: dict[str, ShipSpec],
             blobs: dict[str, bytes], root: Path, done: dict[str, dict[str, Any]],
             timeseries: bool, progress: bool,
             plugins: tuple[tuple[str, str | None], ...] = ()) -> None:
    """Submit the runs, write each one as it arrives; Ctrl-C cancels the rest.  A run the
    cluster loses is sent again; one lost every time, or one that kills the workers it runs
    on, is a failed row (:mod:`scenarios.resend`, docs/sweeps.md)."""
    from dask.distributed import as_completed

    from cosim.interrupt import check

    bar = None
    sub = Submitter(cl.client, blobs, run_task, timeseries, plugins)
    try:
        for x in todo:
            sub.submit(x, x, specs[x.run_id])
        bar = _bar(len(sub.futs)) if progress else None
        ac = as_completed(list(sub.futs))
        # waits until a run is back, and acts on a first SIGINT/SIGTERM meanwhile (within
        # scenarios.resend.POLL) or between two runs (cosim.interrupt)
        while (f := next_done(ac, sub.futs)) is not None:
            x = sub.futs.pop(f)
            result = sub.outcome(f, x.run_id)
            if result is None:  # lost by the cluster: its inputs again, and the run
                ac.add(sub.submit(x, x, specs[x.run_id]))
                continue
            if isinstance(result, str):
                result = failed(x, result)
            write_run(root, x, result)
            done[x.run_id] = result["row"]
            if bar is not None:
                bar.update(1)
            check()
    except KeyboardInterrupt:
        for f in list(sub.futs):
            f.cancel()
        raise
    finally:
        if bar is not None:
            bar.close()


def _bar(total: int) -> Any:
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc="sweep", unit="run", file=sys.stderr)
