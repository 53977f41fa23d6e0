"""Parameter sweeps and Monte Carlo on Dask (``shipcosim sweep``, ``docs/sweeps.md``).

A sweep is a set of *runs*: each selected case of a scenario file with values for some of its
optional columns, from ``--grid NAME=v1,v2,...`` axes (their product) and ``--random
NAME=lo:hi`` axes (``--samples N`` uniform points, ``--seed S``; the same seed gives the same
points anywhere).  Every value is checked by the scenario format's own rules before anything
runs.  Runs go to a Dask cluster: an embedded ``LocalCluster`` (``--workers N``) or a running
scheduler (``--scheduler ADDRESS``).  Nothing depends on a path of the client: the scenario rows
travel as data and the plant FMU as bytes, cached on each worker by its SHA-256.  The client
writes each finished run atomically (``runs/<run_id>/timeseries.parquet``, then ``row.json``);
a rerun skips the runs already on disk, a run that raises is recorded with its error, and Ctrl-C
leaves only complete runs and a ``sweep.parquet`` of them.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import itertools
import json
import math
import os
import re
import time
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.errors import UserError
from cosim.files import atomic_write, writable_dir
from scenarios import version
from scenarios.config import COLUMNS
from scenarios.outputs import from_json, jsonable
from scenarios.scenario import (
    SUMMARY_ALL,
    Scenario,
    ScenarioError,
    _consistent,
    _optional,
    _resolve,
    load,
    select,
)

__all__ = ["sweep", "SweepError", "Run", "plan"]

SWEEP_TABLE, SWEEP_DEF, RUNS = "sweep.parquet", "sweep.json", "runs"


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


def _points(grid: dict[str, list[str]], rand: dict[str, tuple[float, float]], samples: int,
            seed: int) -> list[dict[str, str]]:
    names = list(grid)
    combos = [dict(zip(names, vals)) for vals in itertools.product(*grid.values())] or [{}]
    if not rand:
        return combos
    if samples < 1:
        raise SweepError(f"--samples {samples}: must be at least 1 with --random")
    rng = np.random.default_rng(seed)
    draws = [{n: repr(float(rng.uniform(lo, hi))) for n, (lo, hi) in sorted(rand.items())}
             for _ in range(samples)]
    return [c | d for c in combos for d in draws]


def plan(scenarios: Sequence[Scenario], grid: dict[str, list[str]],
         rand: dict[str, tuple[float, float]], samples: int = 0, seed: int = 0) -> list[Run]:
    """Every run of the sweep, each value checked like a scenario cell (an error names the
    flag, the parameter, the value and the case)."""
    for flag, names in (("--grid", grid), ("--random", rand)):
        for n in names:
            if n not in COLUMNS:
                raise SweepError(f"{flag} {n}: unknown parameter (the optional scenario "
                                 f"columns: {', '.join(COLUMNS)})")
            if COLUMNS[n].spec.kind == "path":
                raise SweepError(f"{flag} {n}: a path is not a sweep parameter")
    if set(grid) & set(rand):
        raise SweepError(f"--grid and --random both set {sorted(set(grid) & set(rand))[0]}")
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
            opts, _ = _optional(f"{flag} (case {sc.id})", {name: text})
        except ScenarioError as e:
            raise SweepError(str(e).replace(f"column {name}: ", "")) from None
        sc = dataclasses.replace(sc, opts={**sc.opts, **opts})
    try:
        _consistent(f"sweep of case {sc.id}", {k: str(v) for k, v in sc.opts.items()}, sc.dt,
                    sc.opts)
    except ScenarioError as e:
        raise SweepError(str(e)) from None
    return sc


# ================================================================== on a worker
#: the FMU files this worker process has checked, by checksum
_VERIFIED: dict[str, Path] = {}


def _fmu_on_worker(data: bytes, sha: str) -> Path:
    """The FMU bytes as a file in this machine's cache, by checksum (written once, atomically;
    its content checked once per worker process, its presence every time)."""
    from fmus.build import cache_dir

    known = _VERIFIED.get(sha)
    if known is not None and known.is_file():
        return known
    d = cache_dir() / "fmus"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{sha}.fmu"
    if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != sha:
        atomic_write(path, lambda p: p.write_bytes(data))
    _VERIFIED[sha] = path
    return path


def run_task(run: Run, fmu: bytes, sha: str, own: bool, ports: str | None,
             timeseries: bool) -> dict[str, Any]:
    """Run one point where this function runs (a Dask worker): returns its summary row and,
    if asked, its time series as Parquet bytes.  Never raises for a bad run: the error is in
    the row."""
    from guidance.ports import PortMap
    from scenarios.scenario import build, run_scenario

    t0 = time.perf_counter()
    try:
        path = _fmu_on_worker(fmu, sha)
        if own:
            built = build(run.scenario, own_fmu=path)
            res = run_scenario(run.scenario, built=built)
        else:
            pm = PortMap.from_dict(tomllib.loads(ports), "ports") if ports else None
            res = run_scenario(run.scenario, path, pm)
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
def _fmu_of(run: Run, ship: str | Path | None, ports: str | Path | None,
            own: Callable[[], Path]) -> tuple[Path, bool, str | None]:
    """The FMU file of a run on this machine, whether it is the project's own (``own()``), and
    the port map's text (``None``: the default map)."""
    sc = run.scenario
    if ship is not None:
        return Path(ship), False, Path(ports).read_text() if ports else None
    if "ship_fmu" in sc.opts:
        text = _resolve(sc, "ports").read_text() if "ports" in sc.opts else None
        return _resolve(sc, "ship_fmu"), False, text
    return own(), True, None


def _write_run(root: Path, run: Run, out: dict[str, Any]) -> None:
    """``runs/<run_id>/timeseries.parquet`` then ``row.json``, each written aside first."""
    d = root / RUNS / run.run_id
    d.mkdir(parents=True, exist_ok=True)
    if out["timeseries"] is not None:
        atomic_write(d / "timeseries.parquet", lambda p: p.write_bytes(out["timeseries"]))
    atomic_write(d / "row.json", lambda p: p.write_text(json.dumps(jsonable(out["row"]))))


def _done(root: Path) -> dict[str, dict[str, Any]]:
    """The rows of the runs complete on disk, by run id."""
    out = {}
    base = root / RUNS
    if base.is_dir():
        for d in base.iterdir():
            f = d / "row.json"
            if f.is_file():
                try:
                    out[d.name] = {k: from_json(v) for k, v in json.loads(f.read_text()).items()}
                except ValueError:
                    continue  # a damaged row: the run is redone
    return out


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


class _Cluster:
    """A Dask client: on a running scheduler, or on an embedded ``LocalCluster``."""

    def __init__(self, workers: int | None, scheduler: str | None, timeout: float) -> None:
        import logging

        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if scheduler:
            try:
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


def sweep(path: str | Path, cases: Iterable[str] | None = None, out: str | Path = "sweep",
          grid: Sequence[str] | dict[str, list[str]] = (),
          random: Sequence[str] | dict[str, tuple[float, float]] = (), samples: int = 0,
          seed: int = 0, workers: int | None = None, scheduler: str | None = None,
          timeseries: bool = True, force: bool = False, ship: str | Path | None = None,
          ports: str | Path | None = None, progress: bool = False,
          timeout: float = 10.0) -> pd.DataFrame:
    """Run a sweep (module docstring) and return ``sweep.parquet`` as a DataFrame: one row per
    run, its parameters, then every summary column, the package version and the FMU's
    SHA-256.  Runs already on disk in ``out`` are kept (``force`` reruns them)."""
    g = grid if isinstance(grid, dict) else parse_grid(grid)
    r = random if isinstance(random, dict) else parse_random(random)
    runs = plan(select(load(path), cases, str(path)), g, r, samples, seed)
    if ports is not None and ship is None:
        raise SweepError("--ports needs --ship (the project's plant has its own map)")
    o = Path(out)
    if o.exists() and not o.is_dir():
        raise SweepError(f"--out {out}: exists and is not a directory")
    done = {} if force or not o.is_dir() else _done(o)
    todo = [x for x in runs if x.run_id not in done]
    from fmus.build import cached_fmu

    own = functools.cache(cached_fmu)  # checked and hashed once per sweep, not per run
    payloads = {x.run_id: _fmu_of(x, ship, ports, own) for x in runs}
    data = {p: Path(p).read_bytes() for p, _, _ in set(payloads.values())}
    sha = {p: hashlib.sha256(b).hexdigest() for p, b in data.items()}
    meta = {"version": version()} | {rid: sha[p] for rid, (p, _, _) in payloads.items()}
    cl = _Cluster(workers, scheduler, timeout) if todo else None  # reachable before any write
    try:
        root = writable_dir(out, "--out", SweepError)
        _write_definition(root, path, cases, g, r, samples, seed, ship, ports)
        try:
            if cl is not None:
                _compute(cl, todo, payloads, data, sha, root, done, timeseries, progress)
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


def _write_definition(root: Path, path: str | Path, cases: Iterable[str] | None,
                      grid: dict[str, list[str]], rand: dict[str, tuple[float, float]],
                      samples: int, seed: int, ship: str | Path | None,
                      ports: str | Path | None) -> None:
    d = {"scenarios": str(path), "cases": list(cases or []), "grid": grid,
         "random": {k: list(v) for k, v in rand.items()}, "samples": samples, "seed": seed,
         "ship": str(ship) if ship else None, "ports": str(ports) if ports else None,
         "version": version()}
    atomic_write(root / SWEEP_DEF, lambda p: p.write_text(json.dumps(d, indent=1)))


def _compute(cl: _Cluster, todo: list[Run], payloads: dict[str, tuple[Path, bool, str | None]],
             data: dict[Path, bytes], sha: dict[Path, str], root: Path,
             done: dict[str, dict[str, Any]], timeseries: bool, progress: bool) -> None:
    """Submit the runs, write each one as it arrives; Ctrl-C cancels the rest."""
    from dask.distributed import as_completed

    from cosim.interrupt import check

    bar = None
    try:
        remote = {p: cl.client.scatter(b, broadcast=True) for p, b in data.items()}
        futs = {}
        for x in todo:
            p, own, text = payloads[x.run_id]
            futs[cl.client.submit(run_task, x, remote[p], sha[p], own, text, timeseries,
                                  pure=False)] = x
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


def from_definition(path: str | Path) -> dict[str, Any]:
    """The keyword arguments of :func:`sweep` from a definition file (``sweep.json`` format;
    ``scenarios`` relative to the file)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise SweepError(f"{p}: not a sweep definition ({e})") from None
    scen = Path(d["scenarios"])
    return {"path": scen if scen.is_absolute() else p.parent / scen,
            "cases": d.get("cases") or None, "grid": d.get("grid", {}),
            "random": {k: tuple(v) for k, v in d.get("random", {}).items()},
            "samples": int(d.get("samples", 0)), "seed": int(d.get("seed", 0))}


