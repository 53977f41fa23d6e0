"""What a nominal costs the closed loop: Imazu case 21 (three targets) with the COLREG design and
with SB-MPC under the barrier, in one process, side by side (docs/plugins.md).

Prints, per design, the loop's communication steps per second (set-up excluded, best of
``--repeats``), the number of nominal calls and their mean and worst wall time, and the ratio of
the SB-MPC loop's rate to the COLREG loop's (the target: at least 0.5).

Run: ``python benchmarks/nominals.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from cosim.execution import Execution
from guidance.plugin import Command, Nominal, Situation
from guidance.stops import stop_conditions
from scenarios.scenario import build, load, record_of, t_end_of

ROOT = Path(__file__).resolve().parent.parent
CASES = (("colreg", ROOT / "scenarios" / "imazu_colreg.csv", "imazu_colreg_21"),
         ("sbmpc", ROOT / "scenarios" / "imazu_sbmpc.csv", "imazu_sbmpc_21"))


class _Timed:
    """Wraps a nominal's ``command`` to time every call."""

    def __init__(self, nominal: Nominal) -> None:
        self.calls: list[float] = []
        inner = nominal.command

        def command(s: Situation) -> Command:
            t0 = time.perf_counter()
            out = inner(s)
            self.calls.append(time.perf_counter() - t0)
            return out

        nominal.command = command  # type: ignore[method-assign]


def measure(csv: Path, case: str, repeats: int) -> tuple[float, list[float]]:
    sc = next(s for s in load(csv) if s.id == case)
    best, calls = 0.0, []
    for _ in range(repeats):
        system, vs = build(sc)
        timer = _Timed(vs.plugin) if vs.plugin is not None else None
        ex = Execution(system, sc.dt, record=record_of(sc, system),
                       stop=stop_conditions(vs, sc.dt))
        res = ex.run(t_end_of(sc))
        r = res.steps / res.wall_s
        if r > best:
            best, calls = r, (timer.calls if timer else [])
    return best, calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    rates = {}
    print(f"{'design':8} {'steps/s':>9} {'calls':>6} {'mean call':>10} {'worst call':>11}")
    for name, csv, case in CASES:
        r, calls = measure(csv, case, args.repeats)
        rates[name] = r
        mean = sum(calls) / len(calls) if calls else 0.0
        print(f"{name:8} {r:9.0f} {len(calls):6d} {mean * 1e3:8.3f} ms {max(calls) * 1e3:8.3f} ms")
    print(f"\nSB-MPC / COLREG steps per second: {rates['sbmpc'] / rates['colreg']:.3f} "
          "(target >= 0.5)")


if __name__ == "__main__":
    main()
