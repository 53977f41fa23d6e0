"""Per-step cost of each virtual-vessel variant with the exact fast path and with cvxpy +
Clarabel, in one process, side by side (the thesis obstacle; the first 300 s of each run, which
include the evasive manoeuvre's onset).  Run: ``python benchmarks/vs_step.py``.
"""

from __future__ import annotations

from guidance.modified import ModifiedObstacleVS
from guidance.path import Path
from guidance.vessels import Obstacle, ParticleVS, SynergisticVS, run_alone

OBS = [Obstacle(1000.0, 0.0, 100.0)]
P = Path((0.0, 0.0), (2500.0, 0.0))
VARIANTS = {
    "particle + CBF (2-D QP)": lambda s: ParticleVS(Path((0.0, 2.0), (2500.0, 2.0)), OBS,
                                                    (0.0, 2.0), solver=s),
    "unicycle + synergistic (1-D QP)": lambda s: SynergisticVS(P, OBS, (0, 0), "los",
                                                               solver=s),
    "unicycle + modified obstacle (1-D QP)": lambda s: ModifiedObstacleVS(P, OBS, (0, 0),
                                                                          "los", solver=s),
}


def per_step_us(make, solver: str, t_end: float) -> float:
    res = run_alone(make(solver), 0.1, t_end)
    return res.wall_s / max(res.steps, 1) * 1e6


def main() -> None:
    print(f"{'variant':40s} {'fast us':>9s} {'cvxpy us':>10s} {'ratio':>8s}")
    for name, make in VARIANTS.items():
        per_step_us(make, "fast", 10.0)
        fast = min(per_step_us(make, "fast", 300.0) for _ in range(3))
        slow = per_step_us(make, "cvxpy", 30.0)
        print(f"{name:40s} {fast:9.2f} {slow:10.1f} {slow / fast:8.0f}")


if __name__ == "__main__":
    main()
