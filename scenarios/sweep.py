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

import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import re
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.errors import BudgetError, OutputError, UserError
from cosim.files import NotRegularFileError, atomic_write, read_regular, writable_dir
from cosim.units import osp_sidecar
from scenarios import version
from scenarios.config import COLUMNS
from scenarios.outputs import from_json, jsonable
from scenarios.scenario import (
    SUMMARY_ALL,
    Scenario,
    ScenarioError,
    check_consistent,
    load,
    optional_columns,
    select,
)

__all__ = ["sweep", "SweepError", "Run", "plan", "MAX_RUNS", "from_definition"]

SWEEP_TABLE, SWEEP_DEF, RUNS, HEATMAP = "sweep.parquet", "sweep.json", "runs", "heatmap.png"
#: the marker of a folder a sweep wrote (what it wrote there, by name)
SWEEP_MARKER = ".shipcosim-sweep.json"
#: every name a sweep writes in ``--out``
OUR_NAMES = (SWEEP_TABLE, SWEEP_DEF, RUNS, HEATMAP, SWEEP_MARKER)
#: the default of ``--max-runs``: a sweep larger than this is refused before anything is
#: planned (docs/sweeps.md)
MAX_RUNS = 10_000
#: the keys of a sweep definition (``sweep.json``); ``about`` and ``version`` are notes
DEFINITION_KEYS = ("scenarios", "cases", "grid", "random", "samples", "seed", "ship", "ports",
                   "about", "version")
#: a definition or a row file larger than this is no sweep definition [bytes]
_MAX_JSON = 16 * 1024**2


class SweepError(UserError):
    """A sweep definition is invalid: names the flag, the parameter and the value."""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: a case and its parameter values (as scenario cell texts)."""

    run_id: str
    scenario: Scenario
    params: tuple[tuple[str, str], ...]


def run_id(case: str, params: Iterable[tuple[str, str]]) -> str:
    """A stable hash of the case and its parameter values (16 hex digits)."""
    text = json.dumps([case, sorted(params)], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ================================================================== the definition
def parse_grid(specs: Sequence[str]) -> dict[str, list[str]]:
    """``["T_B=25,50", ...]`` -> ``{"T_B": ["25", "50"]}``; names are checked by :func:`plan`."""
    out: dict[str, list[str]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        vals = [v.strip() for v in values.split(",")]
        if not sep or not name or not values.strip() or any(not v for v in vals):
            raise SweepError(f"--grid {spec!r}: write NAME=v1,v2,... (e.g. T_B=25,50,100)")
        if name in out:
            raise SweepError(f"--grid {name}: given twice")
        out[name] = vals
    return out


def parse_random(specs: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``["current_speed=0:1.5"]`` -> ``{"current_speed": (0.0, 1.5)}``."""
    out: dict[str, tuple[float, float]] = {}
    for spec in specs:
        m = re.fullmatch(r"\s*([A-Za-z0-9_:]+)\s*=\s*([^:]+):([^:]+)\s*", spec)
        if not m:
            raise SweepError(f"--random {spec!r}: write NAME=lo:hi (e.g. current_speed=0:1.5)")
        name = m.group(1)
        try:
            lo, hi = float(m.group(2)), float(m.group(3))
        except ValueError:
            raise SweepError(f"--random {spec!r}: lo and hi must be numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SweepError(f"--random {spec!r}: lo and hi must be finite")
        if lo > hi:
            raise SweepError(f"--random {name}: lo = {lo:g} is above hi = {hi:g}")
        if name in out:
            raise SweepError(f"--random {name}: given twice")
        out[name] = (lo, hi)
    return out


def size(n_cases: int, grid: dict[str, list[str]], rand: dict[str, tuple[float, float]],
         samples: int) -> int:
    """How many runs a sweep has: the cases times the grid's product times the samples."""
    n = n_cases * math.prod(len(v) for v in grid.values())
    return n * samples if rand else n


def _points(grid: dict[str, list[str]], rand: dict[str, tuple[float, float]], samples: int,
            seed: int) -> list[dict[str, str]]:
    names = list(grid)
    combos = [dict(zip(names, vals)) for vals in itertools.product(*grid.values())] or [{}]
    if not rand:
        return combos
    rng = np.random.default_rng(seed)
    draws = [{n: repr(float(rng.uniform(lo, hi))) for n, (lo, hi) in sorted(rand.items())}
             for _ in range(samples)]
    return [c | d for c in combos for d in draws]


def check_counts(samples: int, seed: int, rand: Mapping[str, object]) -> None:
    """``--samples`` and ``--seed`` as numbers a sweep can use (one line naming the flag)."""
    for flag, v in (("--samples", samples), ("--seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
            raise SweepError(f"{flag} {v!r}: must be a whole number >= 0")
    if seed >= 2**63:
        raise SweepError(f"--seed {seed}: must be below 2**63")
    if rand and samples < 1:
        raise SweepError(f"--samples {samples}: must be at least 1 with --random")
    if samples and not rand:
        raise SweepError(f"--samples {samples}: draws points for --random axes, and there is "
                         "none (add --random NAME=lo:hi, or leave --samples out)")


def plan(scenarios: Sequence[Scenario], grid: dict[str, list[str]],
         rand: dict[str, tuple[float, float]], samples: int = 0, seed: int = 0,
         max_runs: int = MAX_RUNS) -> list[Run]:
    """Every run of the sweep, each value checked like a scenario cell (an error names the
    flag, the parameter, the value and the case); more than ``max_runs`` runs are refused
    before any is made."""
    for flag, names in (("--grid", grid), ("--random", rand)):
        for n in names:
            if n not in COLUMNS:
                raise SweepError(f"{flag} {n}: unknown parameter (the optional scenario "
                                 f"columns: {', '.join(COLUMNS)})")
            if COLUMNS[n].spec.kind == "path":
                raise SweepError(f"{flag} {n}: a path is not a sweep parameter")
    if set(grid) & set(rand):
        raise SweepError(f"--grid and --random both set {sorted(set(grid) & set(rand))[0]}")
    check_counts(samples, seed, rand)
    total = size(len(scenarios), grid, rand, samples)
    if total > max_runs:
        axes = " x ".join([f"{len(scenarios)} cases"] + [f"{len(v)} {k}" for k, v in
                                                          grid.items()]
                          + ([f"{samples} samples"] if rand else []))
        raise SweepError(f"the sweep has {total:,} runs ({axes}), more than --max-runs "
                         f"{max_runs:,}; raise --max-runs or make the sweep smaller")
    runs = []
    for sc in scenarios:
        for p in _points(grid, rand, samples, seed):
            runs.append(Run(run_id(sc.id, p.items()), _apply(sc, p), tuple(sorted(p.items()))))
    return runs


def _apply(sc: Scenario, params: dict[str, str]) -> Scenario:
    """``sc`` with the optional columns ``params`` set, checked by the scenario format."""
    for name, text in params.items():
        flag = f"--grid {name}={text}" if "," not in text else f"--grid {name}"
        try:
            opts, _ = optional_columns(f"{flag} (case {sc.id})", {name: text})
        except ScenarioError as e:
            raise SweepError(str(e).replace(f"column {name}: ", "")) from None
        sc = dataclasses.replace(sc, opts={**sc.opts, **opts})
    try:
        check_consistent(f"sweep of case {sc.id}", {k: str(v) for k, v in sc.opts.items()}, sc.dt,
                    sc.opts)
    except ScenarioError as e:
        raise SweepError(str(e)) from None
    return sc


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
             timeseries: bool) -> dict[str, Any]:
    """Run one point where this function runs (a Dask worker): returns its summary row and,
    if asked, its time series as Parquet bytes.  Never raises for a bad run: the error is in
    the row."""
    from guidance.ports import PortMap
    from scenarios.scenario import build, run_scenario

    t0 = time.perf_counter()
    try:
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
        # the whole case, building included, as wall_s means in summary.csv
        row["wall_s"] = time.perf_counter() - t0
        data = None
        if timeseries:
            buf = io.BytesIO()
            res.df.to_parquet(buf, index=True, use_dictionary=False)  # 3 x faster for floats
            data = buf.getvalue()
    except Exception as e:
        row = {c: math.nan for c in SUMMARY_ALL}
        row |= {"id": run.scenario.id, "stop_reason": "error", "steps": 0,
                "error": f"{type(e).__name__}: {' '.join(str(e).split())}",
                "wall_s": time.perf_counter() - t0, "vs_safe": False}
        data = None
    return {"row": row, "timeseries": data}


# ================================================================== on the client
def _read_input(path: str | Path, flag: str, what: str = "a file",
                limit: int | None = None) -> bytes:
    """An input file's bytes (a regular file only, at most ``limit`` bytes), or one line
    naming the flag and path."""
    try:
        return read_regular(path, limit)
    except FileNotFoundError:
        raise SweepError(f"{flag} {path}: no such file") from None
    except IsADirectoryError:
        raise SweepError(f"{flag} {path}: is a directory, not {what}") from None
    except OSError as e:
        raise SweepError(f"{flag} {path}: cannot be read ({e.strerror})") from None


def ship_spec(ship: str | Path, ports: str | Path | None, flag: str = "--ship",
              pflag: str = "--ports") -> tuple[ShipSpec, dict[str, bytes]]:
    """The ship of ``--ship``/``--ports`` as a :class:`ShipSpec` and the bytes of its files
    by SHA-256: every ship ``run`` takes (an FMU, an OSP structure or its folder, an SSP
    ``.ssd``/``.ssp``, a port map with ``[plant]``), each file read once here."""
    from cosim.plant_system import discard, from_section, is_structure, load_structure
    from guidance.ports import PortMap

    # the map checked (every problem named, before anything runs), and its text to send
    pm = PortMap.load(ports) if ports is not None else None
    text = _read_input(ports, pflag).decode("utf-8") if ports is not None else None
    if Path(ship).suffix.lower() == ".toml" or (pm is not None and pm.plant is not None):
        if pm is None or pm.plant is None:
            raise SweepError(f"{flag} {ship}: a port map ship needs --ports naming the map "
                             "with its [plant] section")
        structure = from_section(pm.plant, Path(pm.source).parent, pm.source)
    elif is_structure(ship):
        structure = load_structure(ship, flag)
    else:
        from cosim.fmu import read_description

        data = _read_input(ship, flag)
        read_description(ship)  # an FMU this master runs, or one line naming it, before a run
        sha = hashlib.sha256(data).hexdigest()
        return ShipSpec("fmu", Path(ship).name, text, sha), {sha: data}
    try:
        blobs: dict[str, bytes] = {}
        members = []
        for inst in structure.instances:
            data = _read_input(inst.source, f"{structure.source}: instance {inst.name}:")
            sha = hashlib.sha256(data).hexdigest()
            blobs[sha] = data
            side = osp_sidecar(inst.source)
            sidecar = _read_input(side, "sidecar").decode("utf-8") if side.is_file() else None
            members.append((inst.name, inst.source.name, sha, sidecar,
                            tuple(sorted(inst.start.items()))))
    finally:
        discard(structure)
    return ShipSpec("plant", structure.source, text, members=tuple(members),
                    connections=structure.connections), blobs


def _run_dir(root: Path, rid: str) -> Path:
    """``runs/<run_id>`` as a real folder inside ``root`` (never through a link)."""
    base = root / RUNS
    for p in (base, base / rid):
        if p.is_symlink():
            raise OutputError(f"--out {root}: {p} is a symbolic link; shipcosim never writes "
                              "through one (remove it)")
        if p.exists() and not p.is_dir():
            raise OutputError(f"--out {root}: {p} exists and is not a directory")
    (base / rid).mkdir(parents=True, exist_ok=True)
    return base / rid


def _write_run(root: Path, run: Run, out: dict[str, Any]) -> None:
    """``runs/<run_id>/timeseries.parquet`` then ``row.json``, each written aside first; the
    row names its run and parameters, so that a resume can tell it belongs there."""
    d = _run_dir(root, run.run_id)
    for name in ("timeseries.parquet", "row.json"):
        f = d / name
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise OutputError(f"--out {root}: {f} is not a regular file; shipcosim never "
                              "writes through a link or over a folder (remove it)")
    if out["timeseries"] is not None:
        atomic_write(d / "timeseries.parquet", lambda p: p.write_bytes(out["timeseries"]))
    rec = {"run_id": run.run_id, "case": run.scenario.id, "params": dict(run.params),
           "summary": jsonable(out["row"])}
    atomic_write(d / "row.json", lambda p: p.write_text(json.dumps(rec)))


def _row_problem(rec: object, run: Run) -> str | None:
    """Why ``rec`` (a parsed ``row.json``) is not a complete row of ``run``, or ``None``."""
    if not isinstance(rec, dict):
        return f"is a JSON {type(rec).__name__}, not an object"
    if rec.get("run_id") != run.run_id or rec.get("case") != run.scenario.id:
        return (f"names run {rec.get('run_id')!r} of case {rec.get('case')!r}, not run "
                f"{run.run_id} of case {run.scenario.id}")
    if rec.get("params") != dict(run.params):
        return f"has the parameters {rec.get('params')!r}, not {dict(run.params)!r}"
    row = rec.get("summary")
    if not isinstance(row, dict) or row.get("id") != run.scenario.id:
        return "has no summary row of the case"
    return _summary_problem(row)


def _summary_problem(row: dict[str, Any]) -> str | None:
    if not isinstance(row.get("stop_reason"), str):
        return "has no stop_reason"
    for k, v in row.items():
        if k not in SUMMARY_ALL and k != "wall_s":
            return f"has the unknown column {k!r}"
        if v is not None and not isinstance(v, str | int | float):
            return f"column {k}: {v!r} is not a number or a text"
    v = row.get("steps")
    if v is None or isinstance(v, bool) or not isinstance(v, int | float):
        return f"column steps: {v!r} is not a number"
    v = row.get("t_end")  # NaN (None in JSON) in the row of a run that failed to build
    if isinstance(v, bool) or not (v is None or isinstance(v, int | float)):
        return f"column t_end: {v!r} is not a number"
    return None


def _done(root: Path, runs: Sequence[Run], warn: Callable[[str], None]
          ) -> dict[str, dict[str, Any]]:
    """The rows of the runs complete on disk, by run id.  A ``row.json`` is trusted only
    when it proves to be its run's complete row (its run id, case and parameters, a summary
    of the right types); anything else there (damaged, another run's, empty, a link or a
    folder) is one line naming the file, exit 2: ``--force`` reruns every run.  A row of an
    older version (a bare summary, no run id) is named in a warning and its run done again."""
    out: dict[str, dict[str, Any]] = {}
    base = root / RUNS
    if not base.is_dir():
        return out
    for r in runs:
        d = base / r.run_id
        if not (d.exists() or d.is_symlink()):
            continue
        _run_dir(root, r.run_id)  # no link, no file in its place
        f = d / "row.json"
        if not (f.exists() or f.is_symlink()):
            continue
        why, rec = _read_row(f, r)
        if why == "legacy":
            warn(f"{f} is a row of an older version (no run id): run {r.run_id} of case "
                 f"{r.scenario.id} is done again")
            continue
        if why is not None:
            raise OutputError(f"--out {root}: {f} {why}; it is not the row of run {r.run_id}"
                              f" (case {r.scenario.id}): remove the run's folder, or rerun "
                              "every run with --force")
        out[r.run_id] = {k: from_json(v) for k, v in rec["summary"].items()}
    return out


def _read_row(f: Path, r: Run) -> tuple[str | None, Any]:
    """Why ``f`` is not the complete row of ``r`` (``"legacy"``: an older version's), or
    ``None``, with the parsed row."""
    if f.is_symlink():
        return "is a symbolic link", None
    try:
        rec = json.loads(read_regular(f, _MAX_JSON).decode("utf-8"))
    except (NotRegularFileError, IsADirectoryError):
        return "is not a regular file", None
    except OSError as e:
        return f"cannot be read ({e.strerror})", None
    except (ValueError, RecursionError) as e:
        return f"is not JSON ({' '.join(str(e).split())[:80]})", None
    if (isinstance(rec, dict) and "run_id" not in rec and rec.get("id") == r.scenario.id
            and isinstance(rec.get("stop_reason"), str)):
        return "legacy", rec
    return _row_problem(rec, r), rec


def _table(runs: Sequence[Run], rows: dict[str, dict[str, Any]], meta: dict[str, str]
           ) -> pd.DataFrame:
    names = sorted({n for r in runs for n, _ in r.params})
    recs = []
    for r in runs:
        if r.run_id not in rows:
            continue
        p = dict(r.params)
        rec: dict[str, Any] = {"run_id": r.run_id, "case": r.scenario.id}
        rec |= {n: float(p[n]) if n in p and _numeric(n) else p.get(n) for n in names}
        rec |= {c: rows[r.run_id].get(c) for c in SUMMARY_ALL
                if c != "id"}
        rec |= {"version": meta["version"], "fmu_sha256": meta.get(r.run_id, "")}
        recs.append(rec)
    return pd.DataFrame(recs)


def _numeric(name: str) -> bool:
    return COLUMNS[name].spec.kind in ("float", "int")


def _write_table(root: Path, df: pd.DataFrame) -> None:
    atomic_write(root / SWEEP_TABLE, lambda p: df.to_parquet(p, index=False))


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


class _Cluster:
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
        else:
            import dask

            n = workers or os.cpu_count() or 1
            # the workers' statistical profiler samples every 10 ms and costs pure-Python runs
            # about a quarter of their speed (benchmarks/sweep.py): off, as docs/sweeps.md
            # recommends for real workers too
            with dask.config.set(WORKER_CONFIG):
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = Client(self.cluster)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _specs(runs: Sequence[Run], ship: str | Path | None, ports: str | Path | None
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


def prepare_out(out: str | Path, inputs: Iterable[str | Path],
                definition: str | Path | None) -> Path:
    """Check before anything runs that the sweep can write into ``out`` (the rules of
    ``docs/outputs.md``): no name it writes there is a link, the folder is a sweep's (its
    marker, or an older version's ``sweep.json``) or holds none of those names, and no input
    lies where an output goes (the ``--from`` definition may be the folder's own
    ``sweep.json``: it is kept as written).  Creates nothing; returns ``out`` resolved."""
    o = Path(out)
    if o.exists() and not o.is_dir():
        raise SweepError(f"--out {out}: exists and is not a directory")
    root = o.resolve()
    where = _existing(root)
    if not (where.is_dir() and os.access(where, os.W_OK | os.X_OK)):
        raise SweepError(f"--out {out}: cannot create the directory ({where} is not a "
                         "writable directory)")
    _no_links(root, out)
    own = _own_definition(root, definition)
    present = [n for n in OUR_NAMES if (root / n).exists() and not (own and n == SWEEP_DEF)]
    if present and not _ours(root):
        raise OutputError(f"--out {out}: {root / present[0]} exists and was not written by a "
                          "shipcosim sweep (no .shipcosim-sweep.json); move it away or choose "
                          "another --out")
    for p in inputs:
        q = Path(p).resolve()
        for n in OUR_NAMES:
            t = root / n
            if q == t or t in q.parents:
                if own and q == root / SWEEP_DEF:
                    continue
                raise OutputError(f"--out {out}: writing {n} there would displace the input "
                                  f"{q}; choose another --out")
    return root


def _existing(path: Path) -> Path:
    """``path``, or its nearest folder that exists (``--out`` is made only later)."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _own_definition(root: Path, definition: str | Path | None) -> bool:
    """Whether the ``--from`` definition is the output folder's own ``sweep.json`` (kept as
    written, never rewritten)."""
    return definition is not None and Path(definition).resolve() == root / SWEEP_DEF


def _no_links(root: Path, out: str | Path) -> None:
    """No name a sweep writes in ``root`` (``runs/`` and each run's folder and files
    included) is a symbolic link, and each is of its kind."""
    links = [root / n for n in OUR_NAMES]
    if (root / RUNS).is_dir() and not (root / RUNS).is_symlink():
        links += [f for d in (root / RUNS).iterdir()
                  for f in (d, d / "row.json", d / "timeseries.parquet")]
    for f in links:
        if f.is_symlink():
            raise OutputError(f"--out {out}: {f} is a symbolic link; shipcosim never writes "
                              "through one (remove it, or choose another --out)")
    for name in OUR_NAMES:
        f = root / name
        if f.exists() and (name == RUNS) != f.is_dir():
            kind = "a directory" if name == RUNS else "a regular file"
            raise OutputError(f"--out {out}: {f} exists and is not {kind}")


def _ours(root: Path) -> bool:
    """Whether ``root`` holds a sweep's outputs: its marker, or (an older version's) a
    ``sweep.json`` that is a sweep definition with the version that wrote it."""
    if (root / SWEEP_MARKER).is_file():
        return True
    try:
        d = json.loads(read_regular(root / SWEEP_DEF, _MAX_JSON))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(d, dict) and "version" in d and "grid" in d and "scenarios" in d


def _write_marker(root: Path) -> None:
    atomic_write(root / SWEEP_MARKER, lambda p: p.write_text(json.dumps(
        {"written_by": f"shipcosim {version()}", "files": list(OUR_NAMES[:-1])})))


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
    free = shutil.disk_usage(_existing(root)).free
    if disk > free:
        raise BudgetError(f"--out {root}: the sweep's {len(runs):,} runs would write about "
                          f"{gib(disk)}, but only {gib(free)} are free there (try "
                          "--no-timeseries, or fewer runs)")


def check_options(workers: int | None, timeout: float, max_runs: int = MAX_RUNS) -> None:
    """``--workers``, ``--timeout`` and ``--max-runs`` as values a sweep can use."""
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
          warn: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run a sweep (module docstring) and return ``sweep.parquet`` as a DataFrame: one row per
    run, its parameters, then every summary column, the package version and the FMU's
    SHA-256.  Runs already on disk in ``out`` are kept (``force`` reruns them).  Everything is
    checked before the first write: the flags, every value, the sweep's size against
    ``max_runs`` and its budgets, the ship, and the output folder (``prepare_out``);
    ``definition`` is the ``--from`` file, if any."""
    from scenarios.study import DEFAULT_MAX_MEMORY

    check_options(workers, timeout, max_runs)
    g = grid if isinstance(grid, dict) else parse_grid(grid)
    r = random if isinstance(random, dict) else parse_random(random)
    scen = select(load(path), cases, str(path))
    runs = plan(scen, g, r, samples, seed, max_runs)
    if ports is not None and ship is None:
        raise SweepError("--ports needs --ship (the project's plant has its own map)")
    say = warn or (lambda m: None)
    inputs = [Path(path), *(Path(p) for p in (ship, ports, definition) if p is not None)]
    inputs += [sc.file_column(k) for sc in scen for k in ("ship_fmu", "ports") if k in sc.opts]
    root = prepare_out(out, inputs, definition)
    _check_budgets(runs, root, timeseries, max_memory or DEFAULT_MAX_MEMORY)
    specs, blobs = _specs(runs, ship, ports)
    done = {} if force else _done(root, runs, say)
    todo = [x for x in runs if x.run_id not in done]
    meta = {"version": version()} | {rid: (sp.sha or ",".join(sp.blobs))
                                     for rid, sp in specs.items()}
    cl = _Cluster(workers, scheduler, timeout) if todo else None  # reachable before any write
    try:
        root = writable_dir(out, "--out", SweepError)
        _write_marker(root)
        if not _own_definition(root, definition):
            _write_definition(root, path, cases, g, r, samples, seed, ship, ports)
        try:
            if cl is not None:
                _compute(cl, todo, specs, blobs, root, done, timeseries, progress)
        except KeyboardInterrupt as e:
            from cosim.interrupt import requested
            from scenarios.study import RunInterrupted

            raise RunInterrupted(requested() or str(e) or "SIGINT",
                                 [x.run_id for x in runs if x.run_id in done], len(runs), root,
                                 "runs") from None
        finally:
            table = _table(runs, done, meta)
            _write_table(root, table)
    finally:
        if cl is not None:
            cl.close()
    if len(g) == 2 and not r and len(table):
        _heatmap(table, list(g), root)
    table.attrs["computed"] = len(todo)
    return table


def _rel(p: str | Path | None, root: Path) -> str | None:
    """``p`` as the definition stores it: relative to the folder of ``sweep.json``, so that
    the folder can be read back with ``--from`` from anywhere."""
    if p is None:
        return None
    return os.path.relpath(Path(p).resolve(), root)


def _write_definition(root: Path, path: str | Path, cases: Iterable[str] | None,
                      grid: dict[str, list[str]], rand: dict[str, tuple[float, float]],
                      samples: int, seed: int, ship: str | Path | None,
                      ports: str | Path | None) -> None:
    d = {"scenarios": _rel(path, root), "cases": list(cases or []), "grid": grid,
         "random": {k: list(v) for k, v in rand.items()}, "samples": samples, "seed": seed,
         "ship": _rel(ship, root), "ports": _rel(ports, root), "version": version()}
    atomic_write(root / SWEEP_DEF, lambda p: p.write_text(json.dumps(d, indent=1)))


def _compute(cl: _Cluster, todo: list[Run], specs: dict[str, ShipSpec],
             blobs: dict[str, bytes], root: Path, done: dict[str, dict[str, Any]],
             timeseries: bool, progress: bool) -> None:
    """Submit the runs, write each one as it arrives; Ctrl-C cancels the rest."""
    from dask.distributed import as_completed

    from cosim.interrupt import check

    bar = None
    try:
        needed = {h for x in todo for h in specs[x.run_id].blobs}
        remote = {h: cl.client.scatter(blobs[h], broadcast=True) for h in sorted(needed)}
        futs = {}
        for x in todo:
            sp = specs[x.run_id]
            futs[cl.client.submit(run_task, x, sp, {h: remote[h] for h in sp.blobs},
                                  timeseries, pure=False)] = x
        if progress:
            import sys

            from tqdm import tqdm

            bar = tqdm(total=len(futs), desc="sweep", unit="run", file=sys.stderr)
        ac = as_completed(futs)
        while not ac.is_empty():
            # blocks until a run is back: a first SIGINT/SIGTERM only records itself and is
            # acted on here, at the latest one run later (cosim.interrupt)
            for f in ac.next_batch(block=True):
                x, result = futs[f], f.result()
                _write_run(root, x, result)
                done[x.run_id] = result["row"]
                if bar is not None:
                    bar.update(1)
            check()
    except KeyboardInterrupt:
        for f in list(futs):
            f.cancel()
        raise
    finally:
        if bar is not None:
            bar.close()


def _heatmap(table: pd.DataFrame, axes: list[str], root: Path) -> None:
    """``heatmap.png``: min ship clearance and max |tau_N| over the two grid axes (first case
    of the sweep), the feasibility map of docs/equations.md §8."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = table[table["case"] == table["case"].iloc[0]]
    a, b = axes
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, col, label in ((axs[0], "min_clearance_os", "min ship clearance [m]"),
                           (axs[1], "max_abs_tau_N", "max |tau_N| [N·m]")):
        piv = df.pivot_table(index=b, columns=a, values=col, aggfunc="first")
        im = ax.imshow(piv.to_numpy(dtype=float), origin="lower", aspect="auto",
                       cmap="RdYlGn" if col.startswith("min") else "viridis")
        ax.set_xticks(range(len(piv.columns)), [f"{v:g}" for v in piv.columns])
        ax.set_yticks(range(len(piv.index)), [f"{v:g}" for v in piv.index])
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        for (i, j), v in np.ndenumerate(piv.to_numpy(dtype=float)):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7)
        fig.colorbar(im, ax=ax, label=label)
        ax.set_title(f"case {df['case'].iloc[0]}: {label}")
    fig.tight_layout()
    atomic_write(root / "heatmap.png", lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def _read_json(p: Path, flag: str, what: str) -> object:
    """The JSON value of the regular file ``p``; one line naming it otherwise."""
    data = _read_input(p, flag, what, _MAX_JSON)
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SweepError(f"{p}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    except RecursionError:
        raise SweepError(f"{p}: not {what} (nested too deeply)") from None
    except ValueError as e:
        raise SweepError(f"{p}: not {what} (not JSON: {e})") from None


def _def_path(d: dict[str, Any], p: Path, key: str, required: bool = False) -> Path | None:
    v = d.get(key)
    if v is None and not required:
        return None
    if not isinstance(v, str) or not v.strip():
        what = "is missing" if v is None else f"{v!r} is not a path"
        raise SweepError(f"{p}: key {key}: {what} (a file name relative to the definition)")
    q = Path(v)
    return q if q.is_absolute() else p.parent / q


def _def_grid(grid: object, where: str) -> dict[str, list[str]]:
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: {grid!r} is not an object of NAME: [values]")
    g: dict[str, list[str]] = {}
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise SweepError(f"{where}: {k}: {v!r} is not a list of values (write "
                             f'"{k}": ["25", "50"])')
        vals = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, str | int | float) or (
                    isinstance(x, str) and not x.strip()):
                raise SweepError(f"{where}: {k}: {x!r} is not a value")
            vals.append(x.strip() if isinstance(x, str) else repr(x))
        g[k] = vals
    return g


def _def_random(rand: object, where: str) -> dict[str, tuple[float, float]]:
    if not isinstance(rand, dict):
        raise SweepError(f"{where}: {rand!r} is not an object of NAME: [lo, hi]")
    r: dict[str, tuple[float, float]] = {}
    for k, v in rand.items():
        if (not isinstance(v, list) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, int | float) for x in v)):
            raise SweepError(f"{where}: {k}: {v!r} is not [lo, hi] (two numbers)")
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SweepError(f"{where}: {k}: {v!r}: lo and hi must be finite")
        if lo > hi:
            raise SweepError(f"{where}: {k}: lo = {lo:g} is above hi = {hi:g}")
        r[k] = (lo, hi)
    return r


def from_definition(path: str | Path) -> dict[str, Any]:
    """The keyword arguments of :func:`sweep` from a definition file (``sweep.json`` format,
    docs/sweeps.md; ``scenarios``, ``ship`` and ``ports`` relative to the file).  Every key
    is checked: one line names the file, the key and what is wrong."""
    p = Path(path)
    d = _read_json(p, "--from", "a sweep definition")
    if not isinstance(d, dict):
        raise SweepError(f"{p}: not a sweep definition (the root is a JSON "
                         f"{_json_kind(d)}, not an object)")
    for k in d:
        if k not in DEFINITION_KEYS:
            raise SweepError(f"{p}: unknown key {k!r} (keys: {', '.join(DEFINITION_KEYS)})")
    cases = d.get("cases")
    if cases is not None and (not isinstance(cases, list)
                              or not all(isinstance(c, str) and c for c in cases)):
        raise SweepError(f"{p}: key cases: {cases!r} is not a list of case ids")
    counts = {}
    for k in ("samples", "seed"):
        v = d.get(k, 0)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise SweepError(f"{p}: key {k}: {v!r} is not a whole number >= 0")
        counts[k] = v
    return {"path": _def_path(d, p, "scenarios", True), "cases": cases or None,
            "grid": _def_grid(d.get("grid", {}), f"{p}: key grid"),
            "random": _def_random(d.get("random", {}), f"{p}: key random"),
            "samples": counts["samples"], "seed": counts["seed"],
            "ship": _def_path(d, p, "ship"), "ports": _def_path(d, p, "ports")}


def _json_kind(v: object) -> str:
    return {list: "array", str: "string", int: "number", float: "number", bool: "boolean",
            type(None): "null"}.get(type(v), type(v).__name__)
