"""A case with many kinematic targets through ``shipcosim run`` (issue 21, docs/outputs.md
"Targets"): the wall time of the whole command, set-up, the steps and the post-processing
(clearances, encounters, metrics, the Parquet file) included, for N targets on a ring around
the path; the per-step cost must grow linearly with N.

Prints the seconds per N and the ratio to the smallest N (linear growth: about N / N_min).
``--against REV`` runs the same command with the code of an earlier commit (exported with
``git archive`` into a temporary folder, its own FMU cache), interleaved with this tree on the
same cases, and prints the two side by side with their ratio.

Run: ``python benchmarks/many_targets.py [--targets 100,300,1000] [--steps 50] [--against REV]``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _tree import export

ROOT = Path(__file__).resolve().parent.parent


def write_case(folder: Path, n: int, steps: int) -> Path:
    """``folder/m<n>.csv`` and its targets file: one case of ``steps`` steps of 0.1 s and
    ``n`` targets on a 5 km ring around (3000, 0), each heading out of the ring's centre."""
    csv = folder / f"m{n}.csv"
    csv.write_text("id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,"
                   "obstacle_y,obstacle_r,dt,t_end\n"
                   f"c,unicycle,modified_obstacle,los,0,0,2500,0,,,,0.1,{steps * 0.1:g}\n")
    rows = ["id,target,x,y,course,speed,r,model,t_start"]
    for i in range(n):
        a = 2 * math.pi * i / n
        rows.append(f"c,T{i},{3000 + 5000 * math.cos(a)!r},{5000 * math.sin(a)!r},{a!r},1.0,"
                    "50,kinematic,0")
    (folder / f"m{n}.targets.csv").write_text("\n".join(rows) + "\n")
    return csv


def seconds(tree: Path, csv: Path, out: Path, cache: Path | None = None) -> float:
    """Wall time of ``shipcosim run CSV --outputs parquet`` with the code of ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    if cache is not None:
        env["SHIPCOSIM_CACHE"] = str(cache)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-W", "ignore", "-m", "scenarios.cli", "run", str(csv),
                    "--out", str(out), "--no-progress", "--outputs", "parquet"], env=env,
                   cwd=tree, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", default="100,300,1000", help="the Ns, comma-separated")
    ap.add_argument("--steps", type=int, default=50, help="communication steps per run")
    ap.add_argument("--against", metavar="REV", help="also measure this git revision")
    args = ap.parse_args()
    ns = [int(x) for x in args.targets.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench-targets-") as tmp:
        t = Path(tmp)
        old = None
        if args.against:
            old = export(args.against, t / "tree")
            print(f"{'targets':>8s} {'this [s]':>9s} {'x N_min':>8s} "
                  f"{args.against[:10] + ' [s]':>15s} {'x N_min':>8s} {'ratio':>7s}")
        else:
            print(f"{'targets':>8s} {'this [s]':>9s} {'x N_min':>8s}")
        first: list[float] = []
        for n in ns:
            csv = write_case(t, n, args.steps)
            new = seconds(ROOT, csv, t / f"new{n}")
            if old is None:
                first = first or [new]
                print(f"{n:8d} {new:9.2f} {new / first[0]:8.2f}")
                continue
            was = seconds(old, csv, t / f"old{n}", t / "cache")
            first = first or [new, was]
            print(f"{n:8d} {new:9.2f} {new / first[0]:8.2f} {was:15.2f} "
                  f"{was / first[1]:8.2f} {was / new:7.2f}")


if __name__ == "__main__":
    main()
