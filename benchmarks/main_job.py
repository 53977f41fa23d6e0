"""The main job end to end: ``shipcosim run scenarios/thesis.csv`` with every output, its wall
time split into simulation (the cases' ``wall_s`` in ``summary.csv``: building and running
each case) and the rest (start-up, writing the folders, figures, comparison and report), and
the ratio to the simulation time (bar: under 2).  ``--against REV`` also runs an earlier
commit's tree (``git archive``) the same way, interleaved, in the same process.  Each tree's
first run starts from an empty cache (``SHIPCOSIM_CACHE``): the first run of a fresh clone,
the plant FMU's build and the kernels' compilation included (``cold``); the best of the
``--repeats`` runs after it is ``warm``.

Run: ``python benchmarks/main_job.py [--against REV] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import site
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
from _tree import export

ROOT = Path(__file__).resolve().parent.parent
BAR = 2.0
_RUN = """
import sys
sys.path[:0] = [sys.argv[1]]
sys.path += sys.argv[2].split(":")
from scenarios.cli import main
sys.exit(main(["run", sys.argv[1] + "/scenarios/thesis.csv", "--out", sys.argv[3],
               "--no-progress"]))
"""


def run(tree: Path, cache: Path | None = None) -> tuple[float, float, int]:
    """Wall time of the main job of ``tree``, the sum of its cases' ``wall_s``, and the number
    of cases (``python -S``: the tree's own packages, not an installed copy)."""
    env = dict(os.environ)
    if cache is not None:
        env["SHIPCOSIM_CACHE"] = str(cache)
    paths = ":".join(site.getsitepackages())
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-S", "-c", _RUN, str(tree), paths, out + "/res"],
                       env=env, cwd=tree, check=True, capture_output=True)
        wall = time.perf_counter() - t0
        s = pd.read_csv(Path(out) / "res" / "summary.csv")
    return wall, float(s["wall_s"].sum()), len(s)


def _line(name: str, wall: float, sim: float, n: int) -> str:
    return (f"{name:17s} {n:5d} {wall:8.2f} {sim:8.2f} {wall - sim:8.2f} {wall / sim:7.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", metavar="REV", help="also run this git revision")
    ap.add_argument("--repeats", type=int, default=2, help="best of N runs")
    args = ap.parse_args()
    print(f"{'tree':17s} {'cases':>5s} {'wall s':>8s} {'sim s':>8s} {'rest s':>8s} "
          f"{'x sim':>7s}   (bar: x sim < {BAR:g})")
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this": ROOT}
        if args.against:
            trees[args.against[:12]] = export(args.against, Path(tmp) / "old")
        # the first run of a fresh clone: an empty cache, so the plant FMU and (where the tree
        # has them) the compiled kernels are built inside the measured time
        cold = {name: run(tree, Path(tmp) / f"cache-{i}") for i, (name, tree)
                in enumerate(trees.items())}
        best: dict[str, tuple[float, float, int]] = {}
        for _ in range(args.repeats):
            for i, (name, tree) in enumerate(trees.items()):
                r = run(tree, Path(tmp) / f"cache-{i}")
                if name not in best or r[0] < best[name][0]:
                    best[name] = r
        for name in trees:
            print(_line(f"{name} cold", *cold[name]))
            print(_line(f"{name} warm", *best[name]))
        if args.against:
            a, b = trees
            print(f"wall ratio ({b} over this): cold {cold[b][0] / cold[a][0]:.2f}, "
                  f"warm {best[b][0] / best[a][0]:.2f}")


if __name__ == "__main__":
    main()
