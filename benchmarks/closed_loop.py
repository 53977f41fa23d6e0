"""Closed-loop throughput: plant FMU + virtual vessel with its QP + LOS + controller + master
+ recording (every time-series column of ``shipcosim run``), per thesis case and for Imazu
case 21 (three kinematic target slaves, three QP rows) with the thesis design and with the
COLREG design (variable-speed VS, 2-D QP, COLREG nominal), beside the bare plant loop through
FMPy (the FMU's ``doStep`` called by FMPy's own wrapper, nothing else).

Prints communication steps per second of the loop (set-up excluded) for each case with the
compiled kernels (docs/native.md) and with the Python reference (``SHIPCOSIM_NATIVE=0``),
measured in turns in this one process, their ratio, and how many times the bare plant loop's
time a step takes (``x plant``: bare FMPy steps/s over the loop's, the bare loop run in turns
with each case so that a slow stretch of this noisy machine falls on both).  ``--against REV`` also
measures the code of an earlier commit (exported with ``git archive`` into a temporary folder,
its own FMU cache), interleaved case by case with this tree on the same machine, and prints the
two side by side with their ratio.

Run: ``python benchmarks/closed_loop.py [--against REV] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _fmpy_raw import open_fmu2
from _tree import export

from fmus.build import cached_fmu
from guidance import native
from scenarios.scenario import load

BAR = 20_000.0
ROOT = Path(__file__).resolve().parent.parent
CSV = ROOT / "scenarios" / "thesis.csv"
IMAZU = ROOT / "scenarios" / "imazu.csv"
IMAZU_CASE = "imazu_21"
COLREG = ROOT / "scenarios" / "imazu_colreg.csv"
COLREG_CASE = "imazu_colreg_21"

#: the loop's rate, timed by an observer from the first to the last observed step: the set-up
#: (FMU instantiation, code generation) and the teardown are left out, which matters for the
#: short cases (7.4 ends at its goal after some 800 steps).  Run as is by both trees.
_TIMED = """
import time
from cosim.execution import Execution
from cosim.observers import Observer
from scenarios.scenario import build, record_of, t_end_of
# (older trees have it here; newer ones still answer here: importing guidance.stops from an
# older tree would find this tree's through the editable install)
from guidance.vessels import stop_conditions


class _Clock(Observer):
    def start(self, system, n_steps, t0, h):
        self.first = self.last = None
        self.n = 0
        pc = time.perf_counter

        def hook(k, t):
            now = pc()
            if self.first is None:
                self.first = now
            self.last = now
            self.n = k
            return None
        return hook


def loop_rate(sc):
    system, vs = build(sc)
    clock = _Clock()
    ex = Execution(system, sc.dt, record=record_of(sc, system),
                   stop=stop_conditions(vs, sc.dt), observers=[clock])
    ex.run(t_end_of(sc))
    return clock.n / (clock.last - clock.first)
"""
exec(_TIMED)

_OLD = _TIMED + """
import sys
from scenarios.scenario import load
sc = [s for s in load(sys.argv[1]) if s.id == sys.argv[2]][0]
print(max(loop_rate(sc) for _ in range(int(sys.argv[3]))))
"""


def rate(sc, repeats: int = 3) -> tuple[float, float]:
    """Best steps/s of the case and of the bare plant loop, one of each in turn: the two
    rates of ``x plant`` taken side by side, so that a slow stretch of the machine falls on
    both."""
    best = bare = 0.0
    for _ in range(repeats):
        bare = max(bare, bare_fmpy_rate(repeats=1))
        best = max(best, _once(sc))
    return best, bare


def _once(sc) -> float:
    return loop_rate(sc)  # noqa: F821 - defined by exec(_TIMED) above


def both_rates(sc, repeats: int = 3) -> tuple[float, float, float]:
    """Best steps/s with the kernels, with the Python reference and of the bare plant loop,
    measured in turns."""
    fast = ref = bare = 0.0
    for _ in range(repeats):
        bare = max(bare, bare_fmpy_rate(repeats=1))
        with native.use_native(True):
            fast = max(fast, _once(sc))
        with native.use_native(False):
            ref = max(ref, _once(sc))
    return fast, ref, bare


def _old_rate(tree: Path, csv: Path, case: str, repeats: int, cache: Path) -> float:
    # the earlier tree's benchmark imports its helpers (_fmpy_raw) from its own folder
    path = os.pathsep.join([str(tree), str(tree / "benchmarks")])
    env = dict(os.environ, PYTHONPATH=path, SHIPCOSIM_CACHE=str(cache))
    out = subprocess.run([sys.executable, "-c", _OLD, str(csv), case, str(repeats)], env=env,
                         cwd=tree, check=True, capture_output=True, text=True)
    return float(out.stdout.split()[-1])


def bare_fmpy_rate(n: int = 30_000, repeats: int = 3) -> float:
    """``doStep`` of the plant FMU through FMPy's wrapper, h = 0.1 s, steps per second."""
    best = 0.0
    for _ in range(repeats):
        fmu, _ = open_fmu2(str(cached_fmu()), "bare")
        t0 = time.perf_counter()
        for k in range(n):
            fmu.doStep(k * 0.1, 0.1)
        best = max(best, n / (time.perf_counter() - t0))
        fmu.terminate()
        fmu.freeInstance()
    return best


def _cases() -> list:
    return (load(CSV) + [s for s in load(IMAZU) if s.id == IMAZU_CASE]
            + [s for s in load(COLREG) if s.id == COLREG_CASE])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", metavar="REV", help="also measure this git revision")
    ap.add_argument("--repeats", type=int, default=3, help="best of N runs per case")
    args = ap.parse_args()
    if native.kernels() is None:
        sys.exit("the compiled kernels are not available here (docs/native.md)")
    if not args.against:
        _table([(sc.id, *both_rates(sc, args.repeats)) for sc in _cases()],
               ("kernels", "reference"))
        return
    with tempfile.TemporaryDirectory(prefix="bench-old-") as tmp:
        tree = export(args.against, Path(tmp) / "tree")
        rows = []
        for sc in _cases():
            old = _old_rate(tree, Path(sc.source), sc.id, args.repeats, Path(tmp) / "cache")
            new, bare = rate(sc, args.repeats)
            rows.append((sc.id, new, old, bare))
    _table(rows, ("this", args.against[:10]))


def _table(rows: list, heads: tuple[str, str]) -> None:
    """Each case's two rates, their ratio, ``x plant`` (against the bare loop measured in
    turns with the case) and ``x bar``; last, the best bare loop of the run."""
    print(f"{'case':16s} {heads[0]:>10s} {heads[1]:>10s} {'ratio':>7s} {'x plant':>8s} "
          f"{'x bar':>7s}")
    for case, new, old, bare in rows:
        print(f"{case:16s} {new:10.0f} {old:10.0f} {new / old:7.3f} {bare / new:8.1f} "
              f"{new / BAR:7.2f}")
    bare = max(r[3] for r in rows)
    print(f"{'bare FMPy':16s} {bare:10.0f} {'':10s} {'':7s} {1.0:8.1f} {bare / BAR:7.2f}"
          "   (plant doStep alone, the best of the run)")


if __name__ == "__main__":
    main()
