"""Falsification against random sampling (docs/search.md), side by side in one process: a
two-target crossing from both bows with the thesis design (unicycle, modified obstacle), where
an own-ship collision is rare (about 2 % of the box: T1 from starboard, T2 from port, each with
``tcpa`` in 300–1200 s and ``dcpa`` in ±1000 m). For each seed, ``cem`` and ``random`` get the
same budget; printed: the runs each needed to the first own-ship collision (objective
``min_clearance_os`` < 0), counted in the order the runs finished and, in brackets, in the
order the method proposed them (``search.parquet``'s ``candidate``: within a batch the
finishing order changes from one measurement to the next, the proposed order does not), the
failures found, and the medians with their ratio (the target:
``cem`` finds one within 150 runs for at least 4 of 5 seeds, at most half of ``random``'s
median). A method that finds none within the budget counts as budget + 1. With ``--seeds N``
above 5 the figures are printed for seeds 1-5 and for all ``N``: with a collision in about 2 %
of the box, the median of ``random``'s first collision over five seeds is mostly luck (the
geometric distribution's median is about 38 runs; seeds 1-5 give 22, seeds 1-20 give 50).

``--overhead N`` instead measures the cost of searching: a random search of ``N`` runs on the
embedded cluster with two workers against the same ``N`` cases run by two plain processes
(a ``multiprocessing`` pool, each process starting itself and its imports), side by side: both
wall times, their ratio (the target: the search reaches at least 0.95 of the plain processes),
and the scheduling overhead per run against the mean run (target below 5 %), and the client's
own CPU time per run (the study's database and the Dask client: on two cores it is taken from
the workers).  It also measures the overhead per run as ``benchmarks/sweep.py`` measures a
sweep's: the same search on a cluster of one worker, started and warmed up first (the client
and the scheduler then have a core of their own), against the same cases run one after the
other in this process; the search's wall time less the serial loop's, per run, against the
mean serial run.  ``--dt STEP`` runs the case at another time step (0.5 s by default; the
thesis cases step at 0.1 s, five times the steps per run).

``--storage memory`` runs those searches without a database.  ``--trial-cost N`` instead
times what writing one finished run costs the client in CPU: ``N`` trials written as the search
writes them, into the search's SQLite database, Optuna's journal file and memory.

``--against REV`` also measures an earlier commit's tree (``git archive``) the same way, both
trees run by this script in turns (each in a child process whose packages are that tree's),
and prints their figures side by side with the ratio.

Run: ``python benchmarks/search.py [--seeds 5|20] [--budget 150] [--workers 2]`` or
``python benchmarks/search.py --overhead 400 [--dt 0.1] [--storage memory]``, either with
``[--against REV]``; ``python benchmarks/search.py --trial-cost 300``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

from _tree import export

CASE = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
        "obstacle_r,dt,t_end\ncross,unicycle,modified_obstacle,los,0,0,3000,0,,,,0.5,1600\n")
TARGETS = """id,target,x,y,course,speed,r,model,t_start
cross,T1,1000,1500,4.71238898038469,2.0,150,kinematic,0
cross,T2,1000,-1500,1.5707963267948966,2.0,150,kinematic,0
"""
ROOT = Path(__file__).resolve().parent.parent
PARAMS = ["T1.tcpa=300:1200", "T1.dcpa=-1000:1000", "T2.tcpa=300:1200", "T2.dcpa=-1000:1000"]


class First(NamedTuple):
    """One search: the runs to its first failure counted in the order the runs finished
    (budget + 1 if none), the failures found, its wall time [s], and the runs to the first
    failure counted in the order the method proposed them (its ``candidate`` numbers: the same
    for every measurement)."""

    finished: int
    failures: int
    wall: float
    asked: int


def first_failure(method: str, seed: int, budget: int, workers: int, tmp: Path,
                  batch: int = 8) -> First:
    """The :class:`First` of one search of ``method`` with ``seed`` in batches of ``batch``."""
    from scenarios.search import check_search
    from scenarios.searchrun import run_search

    out = tmp / f"{method}-{seed}"
    s = check_search(tmp / "cross.csv", "cross", PARAMS, "min_clearance_os", budget, method,
                     out, seed=seed, batch=batch, keep=0)
    t0 = time.perf_counter()
    t = run_search(s, workers=workers)
    wall = time.perf_counter() - t0
    firsts = []
    for order in ("trial", "candidate"):  # (a tree from before the candidate column: trial)
        v = t.sort_values(order if order in t else "trial")["objective"].to_numpy()
        fails = [i for i, x in enumerate(v, start=1) if x < 0]
        firsts.append(fails[0] if fails else budget + 1)
    return First(firsts[0], len(fails), wall, firsts[1])


def _run_plain(sc: object) -> float:
    from scenarios.scenario import run_scenario

    t0 = time.perf_counter()
    run_scenario(sc)  # type: ignore[arg-type]
    return time.perf_counter() - t0


def overhead(n: int, workers: int, tmp: Path, storage: str | None = None
             ) -> dict[str, float]:
    """The search's (on ``storage``, ``DIR/search.db`` by default) and the plain processes'
    wall times [s] on the same ``n`` cases, the mean plain run and the mean run on a worker
    [s], the client's CPU [s], and :func:`one_worker`'s figures."""
    import multiprocessing

    from scenarios.search import check_search
    from scenarios.searchrun import run_search
    from scenarios.searchspace import apply

    s = check_search(tmp / "cross.csv", "cross", PARAMS, "min_clearance_os", n, "random",
                     tmp / f"overhead-{time.monotonic_ns()}", seed=7, batch=16, keep=0,
                     storage=storage)
    t0, c0 = time.perf_counter(), time.process_time()
    t = run_search(s, workers=workers)
    w_search, client = time.perf_counter() - t0, time.process_time() - c0
    scs = [apply(s.scenario, s.params, {p.name: float(r[p.name]) for p in s.params})
           for _, r in t.iterrows()]
    t0 = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        runs = pool.map(_run_plain, scs, chunksize=1)
    m = {"search": w_search, "plain": time.perf_counter() - t0,
         "mean": statistics.mean(runs), "worker": float(t["wall_s"].mean()),
         "client": client}
    return m | one_worker(s, scs)


def one_worker(s: object, scs: list) -> dict[str, float]:
    """The search ``s`` again as ``benchmarks/sweep.py`` times a sweep: on a cluster of one
    worker, started and warmed up by a search of two runs before the clock starts, and the
    same cases ``scs`` (``s``'s, its seed and box unchanged) one after the other in this
    process (warmed up by one run): both wall times, and the sum of the runs' own times on
    the worker [s]."""
    import dataclasses

    from scenarios.scenario import run_scenario
    from scenarios.searchrun import run_search
    from scenarios.sweep import Cluster

    out = s.out  # type: ignore[attr-defined]
    cl = Cluster(1, None, 10.0)  # the search's own embedded cluster, with one worker
    lc = cl.cluster
    try:
        def at(name: str, budget: int) -> object:  # its own folder and database
            o = out.with_name(f"{out.name}-{name}")
            mem = s.storage == "memory"  # type: ignore[attr-defined]
            return dataclasses.replace(s, budget=budget, out=o, storage="memory" if mem
                                       else f"sqlite:///{o / 'search.db'}")

        run_search(at("warm", 2), scheduler=lc.scheduler_address)  # type: ignore[arg-type]
        again = at("one", s.budget)  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        t = run_search(again, scheduler=lc.scheduler_address)  # type: ignore[arg-type]
        w_one = time.perf_counter() - t0
    finally:
        cl.close()
    run_scenario(scs[0])
    t0 = time.perf_counter()
    for sc in scs:
        run_scenario(sc)
    return {"one": w_one, "serial": time.perf_counter() - t0,
            "one_runs": float(t["wall_s"].sum())}


def trial_cost(n: int, tmp: Path) -> dict[str, float]:
    """The client's CPU [ms] per finished run written as the search writes it (``add_trial``
    with this box's four parameters, the objective and a summary row), ``n`` trials into the
    search's own SQLite database (``open_study``: WAL, as ``DIR/search.db``), into Optuna's
    journal file storage and into memory."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from scenarios.scenario import SUMMARY_ALL
    from scenarios.search import Pending, check_search, open_study, tell

    s = check_search(tmp / "cross.csv", "cross", PARAMS, "min_clearance_os", n, "random",
                     tmp / "cost", keep=0)
    s.out.mkdir()
    p = Pending({q.name: 0.5 * (q.lo + q.hi) for q in s.params},
                {"client": "c" * 32, "batch": 0, "method": "random", "candidate": 0})
    attrs = {"run": {"row": {c: 1.25 for c in SUMMARY_ALL}, "wall_s": 0.15, "rule_broken": ""}}
    out = {}
    for kind in ("sqlite", "journal", "memory"):
        if kind == "sqlite":
            study = open_study(s)
        else:
            st = (JournalStorage(JournalFileBackend(str(tmp / "cost" / "journal.log")))
                  if kind == "journal" else optuna.storages.InMemoryStorage())
            study = optuna.create_study(storage=st, direction="minimize")
        c0 = time.process_time()
        for _ in range(n):
            tell(s, study, p, 1.0, attrs)
        out[kind] = (time.process_time() - c0) / n * 1e3
    return out


def _print_overhead(m: dict[str, float], n: int, workers: int) -> None:
    per = m["search"] * workers / n - m["mean"]
    print(f"{n} runs, {workers} workers: search {m['search']:.1f} s, plain processes "
          f"{m['plain']:.1f} s, plain / search = {m['plain'] / m['search']:.3f} "
          "(target >= 0.95)")
    print(f"mean run {m['mean'] * 1e3:.0f} ms; with two workers the search's cost per run "
          f"beyond it {per * 1e3:.0f} ms = {per / m['mean']:.1%} of a run (target < 5 %)")
    print(f"a run on a worker {m['worker'] * 1e3:.0f} ms; the client's CPU "
          f"{m['client'] / n * 1e3:.0f} ms per run (its database and Dask client)")
    one = (m["one"] - m["serial"]) / n
    print(f"as benchmarks/sweep.py measures it (one warmed-up worker against a serial loop): "
          f"search {m['one']:.1f} s, serial {m['serial']:.1f} s, overhead per run "
          f"{one * 1e3:.1f} ms = {one / (m['serial'] / n):.1%} of a run (target < 5 %)")
    idle = (m["one"] - m["one_runs"]) / n
    print(f"  of which the worker is not running a case (the search's wall time less its runs' "
          f"own): {idle * 1e3:.1f} ms = {idle / (m['serial'] / n):.1%} of a run; the rest: a "
          f"run on the worker {m['one_runs'] / n * 1e3:.0f} ms, in the serial loop "
          f"{m['serial'] / n * 1e3:.0f} ms")


def seeds(args: argparse.Namespace, tmp: Path, echo: bool = True) -> dict[str, list[First]]:
    """Each method's :class:`First` for seeds 1 to ``args.seeds``."""
    methods = args.methods.split(",")
    res: dict[str, list[First]] = {m: [] for m in methods}
    if echo:
        print(f"{'seed':>4} {'cem: first':>11} {'(asked)':>8} {'failures':>9} "
              f"{'random: first':>14} {'(asked)':>8} {'failures':>9}")
    for seed in range(1, args.seeds + 1):
        for m in methods:
            res[m].append(first_failure(m, seed, args.budget, args.workers, tmp, args.batch))
        c, r = (res[m][-1] if m in res else First(0, 0, 0.0, 0) for m in ("cem", "random"))
        if echo:
            print(f"{seed:4d} {c.finished:11d} {c.asked:8d} {c.failures:9d} {r.finished:14d} "
                  f"{r.asked:8d} {r.failures:9d}", flush=True)
    return res


def medians(res: dict[str, list[First]], n: int, budget: int, order: str = "finished"
            ) -> tuple[int, float, float]:
    """Over seeds 1 to ``n``: the seeds on which cem found a failure, both medians (of the
    runs counted in the order they finished, or with ``order="asked"`` proposed)."""
    med = {m: statistics.median(getattr(x, order) for x in v[:n]) for m, v in res.items()}
    return sum(x.finished <= budget for x in res["cem"][:n]), med["cem"], med["random"]


def _print_seeds(res: dict[str, list[First]], args: argparse.Namespace) -> None:
    if set(res) != {"cem", "random"}:
        return
    print()
    for n in sorted({min(5, args.seeds), args.seeds}):
        found, c, r = medians(res, n, args.budget)
        _, ca, ra = medians(res, n, args.budget, order="asked")
        print(f"seeds 1-{n}: cem found a collision within {args.budget} runs for {found} of "
              f"{n}; median runs to the first: cem {c:g}, random {r:g}, ratio {c / r:.3f} "
              f"(target <= 0.5); counted as proposed: cem {ca:g}, random {ra:g}, ratio "
              f"{ca / ra:.3f}")
    walls = [x.wall for v in res.values() for x in v]
    print(f"wall per search: {statistics.mean(walls):.1f} s ({args.budget} runs, "
          f"{args.workers} workers)")


def _measure(args: argparse.Namespace, tmp: Path, echo: bool) -> dict:
    (tmp / "cross.csv").write_text(CASE.replace(",0.5,1600", f",{args.dt!r},1600"))
    (tmp / "cross.targets.csv").write_text(TARGETS)
    if args.trial_cost:
        return trial_cost(args.trial_cost, tmp)
    if args.overhead:
        return overhead(args.overhead, args.workers, tmp, args.storage)
    return seeds(args, tmp, echo)


def _in_tree(tree: Path, argv: list[str], cache: Path) -> dict:
    """This script's measurement with ``tree``'s packages, in a child process (started in
    ``tree``, so that its packages come before the installed ones)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(ROOT / "benchmarks")]),
               SHIPCOSIM_CACHE=str(cache))
    code = "import sys, search; search.main(sys.argv[1:])"
    out = subprocess.run([sys.executable, "-c", code, *argv, "--json"], env=env, cwd=tree,
                         check=True, stdout=subprocess.PIPE, text=True)
    return dict(json.loads(out.stdout.splitlines()[-1]))


def against(args: argparse.Namespace, argv: list[str], tmp: Path) -> None:
    """Both trees measured in turns (``--repeats`` times each for ``--overhead``, the best
    kept), each with a cache of its own made before the first measurement, printed side by
    side."""
    old = export(args.against, tmp / "tree")
    argv = [a for i, a in enumerate(argv) if a != "--against" and argv[i - 1] != "--against"
            and not a.startswith("--against=")]
    trees = {"this": ROOT, args.against[:10]: old}
    got: dict[str, list[dict]] = {k: [] for k in trees}
    for i, tree in enumerate(trees.values()):  # each cache made first: the FMU, the kernels
        _in_tree(tree, ["--overhead", "2", "--workers", "1"], tmp / f"cache-{i}")
    for _ in range(args.repeats if args.overhead else 1):
        for i, (name, tree) in enumerate(trees.items()):
            got[name].append(_in_tree(tree, argv, tmp / f"cache-{i}"))
    a, b = trees
    if args.overhead:
        best = {k: min(v, key=lambda m: m["search"]) for k, v in got.items()}
        print(f"{'tree':12s} {'search s':>9s} {'plain s':>8s} {'plain/search':>13s} "
              f"{'client ms/run':>14s} {'1 worker %':>11s}   ({args.overhead} runs, best of "
              f"{args.repeats}; 1 worker: the overhead per run as benchmarks/sweep.py "
              "measures it)")
        for k, m in best.items():
            one = (f"{(m['one'] - m['serial']) / m['serial']:11.1%}" if "one" in m
                   else f"{'-':>11s}")
            print(f"{k:12s} {m['search']:9.2f} {m['plain']:8.2f} "
                  f"{m['plain'] / m['search']:13.3f} {m['client'] / args.overhead * 1e3:14.1f} "
                  f"{one}")
        print(f"search wall ratio ({b} over this): {best[b]['search'] / best[a]['search']:.3f}")
        return
    print(f"{'tree':12s} {'seeds':>6s} {'cem found':>10s} {'cem median':>11s} "
          f"{'random median':>14s} {'ratio':>7s}   (runs counted as they finished)")
    for k, v in got.items():
        res = {m: [First(*x) for x in r] for m, r in v[0].items()}
        for n in sorted({min(5, args.seeds), args.seeds}):
            found, c, r = medians(res, n, args.budget)
            print(f"{k:12s} {f'1-{n}':>6s} {found:10d} {c:11g} {r:14g} {c / r:7.3f}")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--budget", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8, help="candidates per batch (default 8)")
    ap.add_argument("--methods", default="cem,random", help="which to run (default both)")
    ap.add_argument("--overhead", type=int, metavar="N", help="measure the search's overhead "
                    "on N runs instead")
    ap.add_argument("--dt", type=float, default=0.5, help="the case's time step [s]")
    ap.add_argument("--storage", help="with --overhead: the search's --storage (default "
                    "DIR/search.db; 'memory': no database)")
    ap.add_argument("--trial-cost", type=int, metavar="N", help="instead: the client's CPU "
                    "per finished run written into each kind of Optuna storage, N trials each")
    ap.add_argument("--against", metavar="REV", help="also measure this git revision")
    ap.add_argument("--repeats", type=int, default=2,
                    help="with --against and --overhead: best of N searches per tree")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if args.against:
            against(args, argv, tmp)
            return
        m = _measure(args, tmp, echo=not args.json)
    if args.json:
        print(json.dumps(m))
    elif args.trial_cost:
        print(f"client CPU per finished run written, {args.trial_cost} trials each: "
              + ", ".join(f"{k} {v:.2f} ms" for k, v in m.items()))
    elif args.overhead:
        _print_overhead(m, args.overhead, args.workers)
    else:
        _print_seeds(m, args)


if __name__ == "__main__":
    main()
