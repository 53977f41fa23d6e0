"""The ship plant behind a port map (``docs/ports.md``): a ship FMU (or a system structure of
several) whose variables the port map names, seen by guidance and the controller through the
logical ship ports in SI units (``guidance.ports``), with the guards that stop a plant that
behaves like no ship."""


from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from itertools import product
from pathlib import Path
from typing import Any

from cosim.errors import UserError
from cosim.fmu import FMUSlave, read_description
from cosim.slave import Ports, Slave, Variable
from guidance import native
from guidance.adapters import body_to_ned, ned_to_body, velocity_from_pose
from guidance.observer import PoseKalman
from guidance.ports import (
    DEFAULT_PORTS,
    FORCES,
    POSE,
    UNITS,
    VELOCITY,
    PortMap,
    PortMapError,
    check_map,
    with_units,
)

_IN = Ports("input", *((k, UNITS[k]) for k in FORCES))
_OUT = Ports("output", *((k, UNITS[k]) for k in (*POSE, *VELOCITY)))
_X, _Y, _U, _V, _R = _OUT.x, _OUT.y, _OUT.u, _OUT.v, _OUT.r



#: a plant beyond these is stopped as broken (no ship is this fast or this far; the thesis'
#: infeasible case 7.4 reaches 1.2e3 m/s, 37 rad/s and 3.5 km)
MAX_SPEED = 1e5
MAX_RATE = 1e4
MAX_DISTANCE = 1e9
#: seconds of a bit-identical pose under non-zero forces before a plant is stopped as stuck
STUCK_AFTER = 60.0


class PlantError(UserError):
    """The plant behaves like no ship: its states exploded, or it does not move."""


class ShipPlant(Slave):
    """A ship FMU behind a port map: logical ports in, logical ports out (SI, {b} and {n}).

    ``start`` adds FMU start values to the port map's ``[start]`` (scenario settings such as
    the current or the initial state).  ``extra`` names further FMU outputs passed through
    unchanged as outputs of the same name (the project's plant: the applied forces and the
    saturation flag, docs/equations.md §11).  A port map with ``[applied]`` adds the outputs
    ``X_applied, Y_applied, N_applied``: the force the ship reports applying, in {b} and SI
    (docs/ports.md, "The force the ship applied").
    """

    def __init__(self, fmu_path: str | Path, ports: PortMap | str | Path | None = None,
                 name: str = "plant", start: Mapping[str, float] | None = None,
                 initial_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 dimensions: tuple[float, float] | None = None,
                 extra: tuple[str, ...] = (),
                 initial: tuple[float, float, float, float] | None = None,
                 current: tuple[float, float] | None = None) -> None:
        from cosim.fmu_system import FMUSystem
        from cosim.plant_system import from_section, is_structure, load_structure

        pm = ports if isinstance(ports, PortMap) else PortMap.load(ports or DEFAULT_PORTS)
        self.ports = pm
        #: length and beam [m] for drawing the ship, where known
        self.dimensions = dimensions
        starts = dict(pm.start) | dict(start or {})
        system = None
        if Path(fmu_path).suffix.lower() == ".toml" or pm.plant is not None:
            if pm.plant is None:
                raise PortMapError(f"{pm.source}: --ship {fmu_path} is a port map without a "
                                   "[plant] section (docs/ports.md)")
            system = from_section(pm.plant, Path(pm.source).parent, pm.source)
        elif is_structure(fmu_path):
            system = load_structure(fmu_path, "--ship")
        if system is not None:
            plant: Any = FMUSystem(system, name, feedthrough=pm.feedthrough)
            md, declared, label = plant.description(), plant.declared_units(), system.source
        else:
            md = read_description(fmu_path)
            declared, label = None, Path(fmu_path).name
        check_map(pm, md, label, starts)
        pm = self.ports = with_units(pm, md, fmu_path, declared)
        # [initial]'s and [environment]'s parameters in the FMU's own units; the caller's
        # start values (a scenario's fmu:NAME columns) win
        starts = (dict(pm.start) | (pm.initial_start(*initial) if initial else {})
                  | (pm.current_start(*current) if current else {}) | dict(start or {}))
        wanted = {p.name for p in pm.pose.values()}
        wanted |= {p.name for p in (pm.velocity or {}).values()}
        wanted |= {p.name for p in (pm.applied or {}).values()}
        # [applied]: the force the ship reports applying, as X_applied, Y_applied, N_applied
        applied = tuple(f"{k}_applied" for k in FORCES) if pm.applied else ()
        extra = tuple(k for k in extra if k not in applied)
        outs = {v.name for v in md.modelVariables if v.causality == "output"}
        for k in extra:
            if k not in outs or k in _OUT.names:
                raise PortMapError(f"FMU {label} has no output {k!r} to pass through")
        if system is not None:
            plant.add_start(starts)
            self.fmu: Any = plant
        else:
            self.fmu = FMUSlave(fmu_path, name, start=starts, feedthrough=pm.feedthrough,
                                outputs=sorted(wanted | set(extra)),
                                model_description=md)  # what the map uses
        super().__init__(name, _IN.variables()
                         + [Variable(k, "output", UNITS[k], None) for k in _OUT.names]
                         + [Variable(f"{k}_applied", "output", UNITS[k], 0.0)
                            for k in FORCES if applied]
                         + [Variable(k, "output", "", 0.0) for k in extra])
        self._bind(pm, initial_velocity)
        self._extra = tuple((self.output_index[k], self.fmu.output_index[k]) for k in extra)

    def _bind(self, pm: PortMap, initial_velocity: tuple[float, float, float]) -> None:
        """The FMU indices, scales and frames of the logical ports, and their feedthrough."""
        f = self.fmu
        self._alloc = None
        if pm.allocation is not None:
            names, A, f0 = pm.allocation
            self._alloc = tuple((f.input_index[n], a, o) for n, a, o in zip(names, A, f0))
            self._fin = []
        else:
            self._fin = [(f.input_index[pm.forces[k].name], pm.forces[k]) for k in FORCES]
        self._pose = [(f.output_index[pm.pose[k].name], pm.pose[k]) for k in POSE]
        self._vel = ([(f.output_index[pm.velocity[k].name], pm.velocity[k]) for k in VELOCITY]
                     if pm.velocity else None)
        self._fin_fast = tuple((i, p.scale, p.offset) for i, p in self._fin)
        self._pose_fast = tuple((i, p.scale, p.offset) for i, p in self._pose)
        self._vel_fast = tuple((i, p.scale, p.offset) for i, p in (self._vel or ()))
        self._applied = (tuple((f.output_index[pm.applied[k].name], pm.applied[k].scale,
                                pm.applied[k].offset) for k in FORCES)
                         if pm.applied else None)
        self._applied_at = self.output_index.get("X_applied", 0)
        self._ned_applied = pm.applied_frame == "ned"
        self._ned_forces = pm.forces_frame == "ned"
        self._ned_vel = pm.velocity_frame == "ned"
        self._v0 = tuple(float(x) for x in initial_velocity)
        self._prev = (0.0, 0.0, 0.0)
        self._h = 0.0
        # a pose-only ship's velocity: the Kalman filter of [observer], else the backward
        # difference (docs/equations.md §16)
        self._obs = (PoseKalman(pm.observer, pm.design) if pm.velocity is None
                     and pm.observer is not None and pm.observer.kind == "kalman" else None)
        self._tau = (0.0, 0.0, 0.0)
        self._still = 0.0
        ft_in = f.feedthrough_inputs
        ft_out = f.feedthrough_outputs
        if pm.allocation is not None:
            self._ft_in = frozenset(FORCES) if set(pm.allocation[0]) & ft_in else frozenset()
        else:
            self._ft_in = frozenset(k for k in FORCES if pm.forces[k].name in ft_in)
        mapped = [(k, pm.pose[k]) for k in POSE] + [(k, p) for k, p in
                                                   (pm.velocity or {}).items()]
        self._ft_out = frozenset(k for k, p in mapped if p.name in ft_out)
        if not pm.velocity and any(pm.pose[k].name in ft_out for k in POSE):
            self._ft_out |= frozenset(VELOCITY)

    @property
    def feedthrough_pairs(self) -> frozenset[tuple[str, str]]:
        """Every logical force that reaches the FMU's feedthrough inputs, to every logical
        output read from its feedthrough outputs (the allocation and the frames mix them)."""
        return frozenset(product(self._ft_in, self._ft_out))

    @property
    def needs_publish(self) -> bool:
        """Only when a logical output has feedthrough (the forces are written in the step)."""
        return bool(self._ft_out)

    def _forces_to_fmu(self) -> None:
        X, Y, N = self.u[_IN.X], self.u[_IN.Y], self.u[_IN.N]
        fu = self.fmu.u
        if self._alloc is not None:  # f = A [X, Y, N] + f0, in the FMU's units
            for i, (a, b, c), o in self._alloc:
                fu[i] = a * X + b * Y + c * N + o
            return
        if self._ned_forces:
            X, Y = body_to_ned(X, Y, self.y[_OUT.psi])
        (iX, sX, oX), (iY, sY, oY), (iN, sN, oN) = self._fin_fast
        fu[iX] = (X - oX) / sX
        fu[iY] = (Y - oY) / sY
        fu[iN] = (N - oN) / sN

    def _read(self, mode: str) -> None:
        """Logical outputs from the FMU's; ``mode`` is ``init`` (at t0), ``step`` (after a
        step: the backward difference advances) or ``refresh`` (feedthrough re-read)."""
        fy = self.fmu.y
        (ix, sx, ox), (iy, sy, oy), (ip, sp, op) = self._pose_fast
        x, y, psi = fy[ix] * sx + ox, fy[iy] * sy + oy, fy[ip] * sp + op
        out = self.y
        if self._applied is not None:
            self._read_applied(psi)
        if self._vel is not None:
            (iu, su, ou), (iv, sv, ov), (ir, sr, o_r) = self._vel_fast
            a, b, r = fy[iu] * su + ou, fy[iv] * sv + ov, fy[ir] * sr + o_r
            if self._ned_vel:
                a, b = ned_to_body(a, b, psi)
        elif mode == "init":
            a, b, r = self._v0
            if self._obs is not None:
                self._obs.reset((x, y, psi), self._v0)
        elif mode == "refresh":
            out[_OUT.x], out[_OUT.y], out[_OUT.psi] = x, y, psi
            return
        elif self._obs is not None:
            if self._applied is not None:  # the force the ship reports applying
                k = self._applied_at
                self._tau = (out[k], out[k + 1], out[k + 2])
            a, b, r = self._obs.update((x, y, psi), self._tau, self._h)
        else:
            a, b, r = velocity_from_pose(self._prev, (x, y, psi), self._h)
        self._prev = (x, y, psi)
        o = _OUT
        out[o.x], out[o.y], out[o.psi], out[o.u], out[o.v], out[o.r] = x, y, psi, a, b, r
        for i, j in self._extra:
            out[i] = fy[j]

    def _read_applied(self, psi: float) -> None:
        """``X_applied, Y_applied, N_applied`` in {b} from the FMU outputs of ``[applied]``."""
        fy, out = self.fmu.y, self.y
        (iX, sX, oX), (iY, sY, oY), (iN, sN, oN) = self._applied  # type: ignore[misc]
        X, Y = fy[iX] * sX + oX, fy[iY] * sY + oY
        if self._ned_applied:
            X, Y = ned_to_body(X, Y, psi)
        k = self._applied_at
        out[k], out[k + 1], out[k + 2] = X, Y, fy[iN] * sN + oN

    def _setup(self, t0: float) -> None:
        self.fmu.setup(t0)
        pub, self._fmu_step = self.fmu.hot_calls()
        self._fmu_publish = pub or (lambda t: None)
        self._read("init")

    def _publish(self, t: float) -> None:
        self._forces_to_fmu()
        self._fmu_publish(t)
        if self._ft_out:
            self._read("refresh")

    def _do_step(self, t: float, h: float) -> None:
        self._forces_to_fmu()
        self._fmu_step(t, h)
        self._h = h
        if self._obs is not None and self._applied is None:  # the force over this step
            u = self.u
            self._tau = (u[_IN.X], u[_IN.Y], u[_IN.N])
        before = self._prev
        self._read("step")
        y = self.y
        if (before == self._prev or not (abs(y[_U]) + abs(y[_V]) < MAX_SPEED
                                         and abs(y[_R]) < MAX_RATE
                                         and abs(y[_X]) + abs(y[_Y]) < MAX_DISTANCE)):
            self._guard(t + h, h, before)
        else:
            self._still = 0.0

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The compiled step when the kernels are on and the ship is the common kind: one
        FMI 2.0 FMU with Real ports, body-frame forces and velocities, no allocation and no
        feedthrough (docs/native.md); the Python methods otherwise."""
        publish, step = super().hot_calls()
        k = native.kernels()
        fast = getattr(self.fmu, "fmi2_fast", None)
        raw = fast() if k is not None and fast is not None else None
        if (k is None or raw is None or self._alloc is not None or self._ned_forces
                or self._ned_vel or self._vel is None or self._obs is not None
                or self._applied is not None
                or self.needs_publish):
            return publish, step
        io = (MAX_SPEED, MAX_RATE, MAX_DISTANCE,
              *(float(x) for f in (*self._fin_fast, *self._pose_fast, *self._vel_fast)
                for x in f),
              *(float(x) for pair in self._extra for x in pair))
        fmu, kernel, prev = self.fmu, k.plant_step, list(self._prev)
        fu, fy, u, y, messages = fmu.u, fmu.y, self.u, self.y, fmu.messages

        def do_step(t: float, h: float) -> None:
            n0 = len(messages)
            code = kernel(raw, io, fu, fy, u, y, prev, t, h)
            if code == 0:
                self._still = 0.0
            elif code >= 10:
                raise fmu.call_error(("set", "step", "get")[code // 10 - 1], code % 10, n0,
                                     t, h)
            else:
                self._prev = (prev[0], prev[1], prev[2])
                self._guard(t + h, h, self._prev if code == 4 else (math.nan,) * 3)
        return publish, do_step

    def _guard(self, t: float, h: float, before: tuple[float, float, float]) -> None:
        """Stop a plant that cannot be right (docs/ports.md, "Guards"): states beyond any
        ship (or not finite), or a pose that has not changed by a bit for
        :data:`STUCK_AFTER` seconds while forces were applied (parameters left at 0, an
        input that does not reach the dynamics)."""
        y, o = self.y, _OUT
        u, v, r, x, yy = y[o.u], y[o.v], y[o.r], y[o.x], y[o.y]
        if not (abs(u) < MAX_SPEED and abs(v) < MAX_SPEED and abs(r) < MAX_RATE
                and abs(x) < MAX_DISTANCE and abs(yy) < MAX_DISTANCE):
            raise PlantError(
                f"the plant's states left any ship's range at t = {t:g} s (x = {x:.3g} m, "
                f"y = {yy:.3g} m, u = {u:.3g} m/s, v = {v:.3g} m/s, r = {r:.3g} rad/s; "
                f"limits {MAX_DISTANCE:g} m, {MAX_SPEED:g} m/s, {MAX_RATE:g} rad/s): check "
                "its parameters, its port map's units and the controller's gains")
        if before == self._prev and (self.u[_IN.X] or self.u[_IN.Y] or self.u[_IN.N]):
            self._still += h
            if self._still >= STUCK_AFTER:
                raise PlantError(
                    f"the plant has not moved for {self._still:g} s at t = {t:g} s while "
                    f"forces were applied (X = {self.u[_IN.X]:.3g} N, Y = "
                    f"{self.u[_IN.Y]:.3g} N, N = {self.u[_IN.N]:.3g} N.m): are its "
                    "parameters set, and do the mapped inputs drive it? (docs/ports.md)")
        else:
            self._still = 0.0

    def _terminate(self) -> None:
        self.fmu.terminate()
