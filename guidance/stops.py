"""The stop rules of a virtual vessel's run (docs/equations.md §6) and a VS run by itself."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from cosim.execution import Execution, RunResult, StopCondition
from cosim.system import SystemBuilder
from guidance.vessels import VirtualVessel

#: along-path speed below which the VS has stagnated [m/s] (docs/equations.md §6)
STAGNATION_SPEED = 1e-5
GOAL_RADIUS = 1.0  #: the potential VS has arrived within this distance of the goal [m]


#: with targets: stagnation is along-path progress below this fraction of ``u_d`` ...
STAGNATION_FRACTION = 0.1
STAGNATION_WINDOW = 600.0  #: ... over this window [s] (docs/equations.md §9d)


class WindowedStagnation:
    """True once the along-path progress over the last ``window`` seconds (``steps``
    communication steps) is below ``fraction * u_d * window``: the liveness rule of a VS among
    targets, which a constant-speed unicycle crossing the path meets only by chance in its
    instantaneous form.  One instance per run: it keeps the window's samples."""

    def __init__(self, u_d: float, h: float, window: float = STAGNATION_WINDOW,
                 fraction: float = STAGNATION_FRACTION) -> None:
        self.steps = max(1, round(window / h))
        self.least = fraction * u_d * self.steps * h
        self.buf: deque[float] = deque(maxlen=self.steps + 1)

    def __call__(self, s: float) -> bool:
        buf = self.buf
        buf.append(s)
        return len(buf) > self.steps and s - buf[0] < self.least


def stop_conditions(vs: VirtualVessel, h: float | None = None) -> list[StopCondition]:
    """The stop rules (docs/equations.md §6) for a VS published under ``vs.name``: the end
    of the path (along-path distance), the goal (potential VS, within 1 m), stagnation
    (``|T^T q_dot| < 1e-5``; for a VS with targets and a step ``h``, the windowed rule of
    :class:`WindowedStagnation`)."""
    n = vs.name
    if vs.seeks_goal:
        return [StopCondition("goal_reached", (f"{n}.goal_dist",),
                              lambda d: d < GOAL_RADIUS)]
    length = vs.path.length
    end = StopCondition("end_of_path", (f"{n}.s",), lambda s: s >= length)
    if vs.targets and h is not None:
        return [end, StopCondition("stagnation", (f"{n}.s",), WindowedStagnation(vs.u_d, h))]
    return [end, StopCondition("stagnation", (f"{n}.s_dot",),
                               lambda v: abs(v) < STAGNATION_SPEED)]


def run_alone(vs: VirtualVessel, h: float, t_end: float = 5000.0,
              record: Sequence[str] = ("x", "y", "psi", "clearance", "U1", "U2", "l0", "l1",
                                       "jumps", "s_dot")) -> RunResult:
    """Run a VS by itself through the master (no own-ship) with the stop rules of
    docs/equations.md §6."""
    b = SystemBuilder()
    b.add(vs)
    rec = {k: f"{vs.name}.{k}" for k in record}
    return Execution(b.build(), h, record=rec, stop=stop_conditions(vs)).run(t_end)


