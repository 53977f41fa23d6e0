"""Target ships and moving obstacles as co-simulation slaves (docs/equations.md §9).

Every target publishes :data:`TARGET_OUT` in {n} (x north, y east, course from north):
``x, y`` its centre, ``x_dot, y_dot`` its velocity over ground, ``course`` and ``speed``.  The
virtual vessel reads them through connections at each communication point (ideal sensing,
docs/equations.md §9) and takes the velocity constant over the step.

* :class:`KinematicTarget` keeps its course and speed: ``p(t) = p0 + (t - t_start) v`` from
  ``t_start`` on; before it, it waits at ``p0`` (speed 0).  It also publishes the outputs of a
  virtual vessel that the LOS guidance reads (``Z1, Z2, x_ddot, y_ddot, omega``), so it can be
  the reference of a target ship.
* :func:`fmu_target` is a target ship: another instance of a ship plant FMU with its own LOS
  guidance and backstepping controller tracking a :class:`KinematicTarget` along its straight
  course, so it turns and slows like a ship; :class:`GroundTrack` turns the plant's pose and
  body velocity into :data:`TARGET_OUT`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

from cosim.slave import Ports, PythonSlave
from cosim.system import System, SystemBuilder
from guidance import native
from guidance.loop import ship_loop
from guidance.tracking import BacksteppingController, LOSGuidance

#: the outputs every target publishes (and the VS reads)
TARGET_OUT = Ports("output", ("x", "m"), ("y", "m"), ("x_dot", "m/s"), ("y_dot", "m/s"),
                   ("course", "rad"), ("speed", "m/s"))
#: the target's name: a Python identifier without dots, unique in its case
NAME_PATTERN = r"[A-Za-z0-9_]+"
MODELS = ("kinematic", "fmu")


@dataclass(frozen=True)
class Target:
    """One target of a case: ``name``, start ``(x, y)`` [m], ``course`` [rad from north],
    ``speed`` [m/s], safety radius ``r`` [m], ``model`` (``kinematic`` | ``fmu``) and the time
    ``t_start`` [s] it starts to move."""

    name: str
    x: float
    y: float
    course: float
    speed: float
    r: float
    model: str = "kinematic"
    t_start: float = 0.0
    #: the encounter a situation file says this is (``expected`` column), or ``None``
    expected: str | None = None

    @property
    def velocity(self) -> tuple[float, float]:
        """Its velocity once under way, ``speed (cos course, sin course)``."""
        return self.speed * math.cos(self.course), self.speed * math.sin(self.course)

    def position(self, t: float) -> tuple[float, float]:
        """Where a kinematic target is at ``t``."""
        dt = max(0.0, t - self.t_start)
        vx, vy = self.velocity
        return self.x + vx * dt, self.y + vy * dt

    def slave_name(self) -> str:
        """The name of the slave that publishes it: ``tgt_<name>``."""
        return f"tgt_{self.name}"


_KIN_OUT = Ports("output", *[(n, u) for n, u in zip(TARGET_OUT.names, TARGET_OUT.units)],
                 ("Z1", ""), ("Z2", ""), ("x_ddot", "m/s2"), ("y_ddot", "m/s2"),
                 ("omega", "rad/s"))
_KIN_WRITE = _KIN_OUT.writer("x", "y", "x_dot", "y_dot", "course", "speed", "Z1", "Z2")


class KinematicTarget(PythonSlave):
    """A target at constant course and speed from ``t_start`` (module docstring); exact at
    every communication point (``p0 + k h v``, no accumulated round-off).  No inputs."""

    feedthrough = False

    def __init__(self, target: Target, name: str | None = None) -> None:
        self.target = target
        super().__init__(name or target.slave_name(), _KIN_OUT.variables())
        self._v = target.velocity
        self._Z = (math.cos(target.course), math.sin(target.course))

    def _write(self, t: float) -> None:
        tg = self.target
        if t >= tg.t_start:
            vx, vy = self._v
            dt = t - tg.t_start
            _KIN_WRITE(self.y, tg.x + vx * dt, tg.y + vy * dt, vx, vy, tg.course, tg.speed,
                       *self._Z)
        else:
            _KIN_WRITE(self.y, tg.x, tg.y, 0.0, 0.0, tg.course, 0.0, *self._Z)

    def _setup(self, t0: float) -> None:
        self._write(t0)

    def _do_step(self, t: float, h: float) -> None:
        self._write(t + h)

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The compiled step when the kernels are on (docs/native.md)."""
        publish, step = super().hot_calls()
        k = native.kernels()
        if k is not None:
            tg = self.target
            cfg = (tg.x, tg.y, *self._v, tg.course, tg.speed, *self._Z, tg.t_start)
            step = functools.partial(k.kinematic_step, tuple(float(x) for x in cfg), self.y)
        return publish, step


_TRACK_IN = Ports("input", ("ship_x", "m"), ("ship_y", "m"), ("ship_psi", "rad"),
                  ("ship_u", "m/s"), ("ship_v", "m/s"))
_TRACK_READ = _TRACK_IN.reader("ship_x", "ship_y", "ship_psi", "ship_u", "ship_v")
_TRACK_WRITE = TARGET_OUT.writer("x", "y", "x_dot", "y_dot", "course", "speed")


class GroundTrack(PythonSlave):
    """A ship's pose and body velocity (inputs ``ship_x, ship_y, ship_psi, ship_u, ship_v``)
    to :data:`TARGET_OUT`: ``p_dot = R(psi) [u, v]``,
    course ``atan2(y_dot, x_dot)`` (the heading at rest), speed ``|p_dot|``."""

    def __init__(self, name: str) -> None:
        super().__init__(name, _TRACK_IN.variables() + TARGET_OUT.variables())

    def _publish(self, t: float) -> None:
        x, y, psi, u, v = _TRACK_READ(self.u)
        c, s = math.cos(psi), math.sin(psi)
        xd, yd = c * u - s * v, s * u + c * v
        sp = math.hypot(xd, yd)
        _TRACK_WRITE(self.y, x, y, xd, yd, math.atan2(yd, xd) if sp > 0.0 else psi, sp)

    def _do_step(self, t: float, h: float) -> None:
        pass


def fmu_target(target: Target, plant: PythonSlave | object,
               los: LOSGuidance | None = None,
               ctrl: BacksteppingController | None = None) -> System:
    """The target ship ``target`` as a block: ``plant`` (a ``guidance.plant.ShipPlant`` named
    ``tgt_<name>_plant``) with its LOS guidance and controller tracking a
    :class:`KinematicTarget` along the target's straight course, and a :class:`GroundTrack`
    named ``tgt_<name>`` that publishes :data:`TARGET_OUT`."""
    n = target.slave_name()
    ref = KinematicTarget(target, f"{n}_ref")
    loop = ship_loop(ref, plant,  # type: ignore[arg-type]
                     los or LOSGuidance(name=f"{n}_los"),
                     ctrl or BacksteppingController(name=f"{n}_ctrl"))
    b = SystemBuilder()
    b.add(loop, f"{n}_loop")
    track = GroundTrack(n)
    b.add(track)
    for port in ("x", "y", "psi", "u", "v"):
        b.connect(f"{n}_loop.os_{port}", f"{n}.ship_{port}")
    for port in TARGET_OUT.names:
        b.export_output(port, f"{n}.{port}")
    return b.build()
