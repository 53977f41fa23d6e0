"""Falsification against random sampling (docs/search.md), side by side in one process: a
two-target crossing from both bows with the thesis design (unicycle, modified obstacle), where
an own-ship collision is rare (about 2 % of the box: T1 from starboard, T2 from port, each with
``tcpa`` in 300–1200 s and ``dcpa`` in ±1000 m). For each seed, ``cem`` and ``random`` get the
same budget; printed: the runs each needed to the first own-ship collision (objective
``min_clearance_os`` < 0), the failures found, and the medians with their ratio (the target:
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
the workers).  ``--dt STEP`` runs the case at another time step (0.5 s by default; the thesis
cases step at 0.1 s, five times the steps per run).

Run: ``python benchmarks/search.py [--seeds 5|20] [--budget 150] [--workers 2]`` or
``python benchmarks/search.py --overhead 400 [--dt 0.1]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from scenarios.search import check_search
from scenarios.searchrun import run_search

CASE = ("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,"
        "obstacle_r,dt,t_end\ncross,unicycle,modified_obstacle,los,0,0,3000,0,,,,0.5,1600\n")
TARGETS = """id,target,x,y,course,speed,r,model,t_start
cross,T1,1000,1500,4.71238898038469,2.0,150,kinematic,0
cross,T2,1000,-1500,1.5707963267948966,2.0,150,kinematic,0
"""
PARAMS = ["T1.tcpa=300:1200", "T1.dcpa=-1000:1000", "T2.tcpa=300:1200", "T2.dcpa=-1000:1000"]


def first_failure(method: str, seed: int, budget: int, workers: int, tmp: Path
                  ) -> tuple[int, int, float]:
    """Runs to the first failure (budget + 1 if none), failures found, wall time [s]."""
    out = tmp / f"{method}-{seed}"
    s = check_search(tmp / "cross.csv", "cross", PARAMS, "min_clearance_os", budget, method,
                     out, seed=seed, batch=8, keep=0)
    t0 = time.perf_counter()
    t = run_search(s, workers=workers)
    wall = time.perf_counter() - t0
    v = t.sort_values("trial")["objective"].to_numpy()
    fails = [i for i, x in enumerate(v, start=1) if x < 0]
    return (fails[0] if fails else budget + 1), len(fails), wall


def _run_plain(sc: object) -> float:
    from scenarios.scenario import run_scenario

    t0 = time.perf_counter()
    run_scenario(sc)  # type: ignore[arg-type]
    return time.perf_counter() - t0


def overhead(n: int, workers: int, tmp: Path) -> None:
    import multiprocessing

    from scenarios.searchspace import apply

    s = check_search(tmp / "cross.csv", "cross", PARAMS, "min_clearance_os", n, "random",
                     tmp / "overhead", seed=7, batch=16, keep=0)
    t0, c0 = time.perf_counter(), time.process_time()
    t = run_search(s, workers=workers)
    w_search, client = time.perf_counter() - t0, time.process_time() - c0
    scs = [apply(s.scenario, s.params, {p.name: float(r[p.name]) for p in s.params})
           for _, r in t.iterrows()]
    t0 = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        runs = pool.map(_run_plain, scs, chunksize=1)
    w_plain = time.perf_counter() - t0
    mean = statistics.mean(runs)
    per = w_search * workers / n - mean
    print(f"{n} runs, {workers} workers: search {w_search:.1f} s, plain processes "
          f"{w_plain:.1f} s, plain / search = {w_plain / w_search:.3f} (target >= 0.95)")
    print(f"mean run {mean * 1e3:.0f} ms; the search's cost per run beyond it {per * 1e3:.0f} ms "
          f"= {per / mean:.1%} of a run (target < 5 %)")
    print(f"a run on a worker {t['wall_s'].mean() * 1e3:.0f} ms; the "
          f"client's CPU {client / n * 1e3:.0f} ms per run (its database and Dask client)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--budget", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default="cem,random", help="which to run (default both)")
    ap.add_argument("--overhead", type=int, metavar="N", help="measure the search's overhead "
                    "on N runs instead")
    ap.add_argument("--dt", type=float, default=0.5, help="the case's time step [s]")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        (tmp / "cross.csv").write_text(CASE.replace(",0.5,1600", f",{args.dt!r},1600"))
        (tmp / "cross.targets.csv").write_text(TARGETS)
        if args.overhead:
            overhead(args.overhead, args.workers, tmp)
            return
        methods = args.methods.split(",")
        res: dict[str, list[tuple[int, int, float]]] = {m: [] for m in methods}
        print(f"{'seed':>4} {'cem: first':>11} {'failures':>9} {'random: first':>14} "
              f"{'failures':>9}")
        for seed in range(1, args.seeds + 1):
            for m in methods:
                res[m].append(first_failure(m, seed, args.budget, args.workers, tmp))
            c, r = (res[m][-1] if m in res else (0, 0, 0.0) for m in ("cem", "random"))
            print(f"{seed:4d} {c[0]:11d} {c[1]:9d} {r[0]:14d} {r[1]:9d}", flush=True)
        if methods != ["cem", "random"]:
            return
    print()
    for n in sorted({min(5, args.seeds), args.seeds}):
        med = {m: statistics.median(x[0] for x in v[:n]) for m, v in res.items()}
        found = sum(x[0] <= args.budget for x in res["cem"][:n])
        print(f"seeds 1-{n}: cem found a collision within {args.budget} runs for {found} of {n}; "
              f"median runs to the first: cem {med['cem']:g}, random {med['random']:g}, "
              f"ratio {med['cem'] / med['random']:.3f} (target <= 0.5)")
    walls = [x[2] for v in res.values() for x in v]
    print(f"wall per search: {statistics.mean(walls):.1f} s ({args.budget} runs, "
          f"{args.workers} workers)")


if __name__ == "__main__":
    main()
