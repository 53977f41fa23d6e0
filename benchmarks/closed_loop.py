"""Closed-loop throughput: plant FMU + virtual vessel with its QP + LOS + controller + master
+ recording (every time-series column of ``shipcosim run``), per thesis case, in one process.

Prints communication steps per second of the loop (set-up excluded) for each case and the
ratio to the 20,000 steps/s bar.  Run: ``python benchmarks/closed_loop.py``.
"""

from __future__ import annotations

from pathlib import Path

from cosim.execution import Execution
from cosim.scenario import RECORD, build, load, t_end_of
from guidance.vessels import stop_conditions

BAR = 20_000.0
CSV = Path(__file__).resolve().parent.parent / "scenarios" / "thesis.csv"


def rate(sc, repeats: int = 3) -> float:  # noqa: ANN001
    best = 0.0
    for _ in range(repeats):
        system, vs = build(sc)
        ex = Execution(system, sc.dt, record=RECORD, stop=stop_conditions(vs))
        res = ex.run(t_end_of(sc))
        best = max(best, res.steps / res.wall_s)
    return best


def main() -> None:
    print(f"{'case':8s} {'steps/s':>10s} {'x bar':>7s}")
    for sc in load(CSV):
        r = rate(sc)
        print(f"{sc.id:8s} {r:10.0f} {r / BAR:7.2f}")


if __name__ == "__main__":
    main()
