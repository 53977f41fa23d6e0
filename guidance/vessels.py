"""The virtual vessels (VS) of docs/equations.md §3 as co-simulation slaves.

A VS has no inputs (trajectory tracking: it does not read the own-ship) and no direct
feedthrough: after :meth:`setup` and after each step its outputs describe the VS at the
current communication point, including the input ``U`` that the next step applies.  Each
evaluation at ``t_k`` does, in this order (docs/equations.md §3): the jump (if the state is
in the jump set, apply the jump map), the nominal input and the safety-filter QP with the logic
after the jump; the step then applies the flow with ``U_k`` (explicit Euler, as the thesis).

Outputs common to every VS (SI units, radians; ``S Z = (-Z2, Z1)``):

===============  =====================================================================
``x, y``         position ``q`` in {n}
``psi``          heading of ``Z`` (``atan2(Z2, Z1)``); ``Z1, Z2`` the unit heading
``x_dot, y_dot`` ``q_dot``
``x_ddot, ...``  ``q_ddot``: ``u_d S Z omega`` for the unicycles; a backward difference of
                 ``q_dot`` over the last step for the particle and the potential VS
``omega``        heading rate, ``Z_dot = S Z omega`` (the input for the unicycles; a wrapped
                 backward difference of ``psi`` otherwise)
``xi1, xi2``     path variable; ``s`` along-path distance, ``s_dot = T^T q_dot``;
                 ``goal_dist = |q - d2|``
``U1, U2``       input applied; ``V1, V2`` nominal input
``B``            barrier value (first obstacle; ``B_2``, ... for more; the static
                 obstacles first, then the targets)
``clearance``    ``min_i |q - p_i| - r_i`` over the original obstacles and every target
                 (negative = violation)
``l0, l1``       logic state of the first obstacle (``l0_2``, ...); 0 where unused
``qp_active``    1 when the filter changed the nominal input; ``qp_feasible`` 0 when the
                 QP fell back (module :mod:`guidance.qp`), ``qp_slack`` its largest
                 normalized violation (in units of the input; 0 when feasible)
``jumps``        number of logic jumps so far (one taken at t0 counts)
===============  =====================================================================

**Moving obstacles** (docs/equations.md §9): a VS built with ``targets`` has, per target
``<name>``, the inputs ``tgt_<name>_x, tgt_<name>_y, tgt_<name>_x_dot, tgt_<name>_y_dot``
(connect them to a :mod:`guidance.targets` slave).  It then has direct feedthrough: it reads
the targets at ``t_k`` and evaluates the jump, nominal and QP in its publish at ``t_k`` (the
step only flows).  Without targets it has no inputs and evaluates at the end of its step, as
the thesis' VS always did (the same numbers, bit for bit).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import guidance.plugin as protocol
from cosim.errors import UserError
from cosim.lazy import moved
from cosim.params import check
from cosim.slave import Ports, PythonSlave, Variable
from guidance import barriers
from guidance.native import vessels as native_vs
from guidance.params import VS_DEFAULTS, VSParams
from guidance.path import Path
from guidance.plugin import Nominal, ShipState, Situation, VesselState, call
from guidance.qp import CvxpyFilter, QPResult, solve_1d, solve_2d
from guidance.targets import Target
from guidance.tracking import los_vectors

_VS = VS_DEFAULTS  # the declared defaults (guidance/params.py), never written again
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Obstacle:
    """A static circular obstacle: centre ``(x, y)`` [m] and safety radius ``r`` [m]."""

    x: float
    y: float
    r: float

    def __post_init__(self) -> None:
        if not self.r > 0.0:
            raise UserError(f"obstacle radius {self.r} must be positive")


_COMMON = [
    ("x", "m"), ("y", "m"), ("psi", "rad"), ("Z1", ""), ("Z2", ""),
    ("x_dot", "m/s"), ("y_dot", "m/s"), ("x_ddot", "m/s2"), ("y_ddot", "m/s2"),
    ("omega", "rad/s"), ("xi1", "m"), ("xi2", "m"), ("s", "m"), ("s_dot", "m/s"),
    ("goal_dist", "m"), ("U1", ""), ("U2", ""), ("V1", ""), ("V2", ""),
    ("clearance", "m"), ("qp_active", ""), ("qp_feasible", ""), ("jumps", ""),
    ("qp_slack", ""),
]


VS_OUT = Ports("output", *_COMMON)  #: the outputs every VS has; per obstacle i follow
PER_OBSTACLE = ("B", "l0", "l1")   #: ``B``, ``l0``, ``l1`` (suffix ``_{i+1}`` from the 2nd)


_WRITE_COMMON = VS_OUT.writer(
    "x", "y", "psi", "Z1", "Z2", "x_dot", "y_dot", "x_ddot", "y_ddot", "omega", "xi1", "xi2",
    "s", "s_dot", "goal_dist", "U1", "U2", "V1", "V2", "clearance", "qp_active",
    "qp_feasible", "jumps", "qp_slack")
#: the inputs a VS has per target ``<name>``: ``tgt_<name>_<port>``
TARGET_IN = ("x", "y", "x_dot", "y_dot")
#: the inputs of a VS with a plug-in nominal: the own ship, ``own_<port>`` (docs/plugins.md)
OWN_IN = (("x", "m"), ("y", "m"), ("psi", "rad"), ("u", "m/s"), ("v", "m/s"), ("r", "rad/s"))


def _suffix(i: int) -> str:
    return "" if i == 0 else f"_{i + 1}"


def obstacle_index(i: int, name: str) -> int:
    """The output index of ``name`` (``B``, ``l0`` or ``l1``) of obstacle ``i``."""
    return len(VS_OUT) + len(PER_OBSTACLE) * i + PER_OBSTACLE.index(name)


class VirtualVessel(PythonSlave):
    """Common machinery; subclasses implement :meth:`_init_state`, :meth:`_evaluate` and
    :meth:`_flow`.  ``solver`` is ``"fast"`` (the exact fast path, default) or ``"cvxpy"``."""

    feedthrough = False
    input_units: tuple[str, str] = ("", "")

    def __init__(self, name: str, path: Path, obstacles: Sequence[Obstacle],
                 u_d: float, T_B: float, solver: str = "fast",
                 targets: Sequence[Target] = (), own_inputs: bool = False) -> None:
        check(VSParams, "u_d", u_d)
        check(VSParams, "T_B", T_B)
        if solver not in ("fast", "cvxpy"):
            raise UserError(f"solver {solver!r}: choose 'fast' or 'cvxpy'")
        self.path = path
        self.obstacles = tuple(obstacles)
        self.targets = tuple(targets)
        if not self.obstacles and not self.targets:
            raise UserError("a virtual vessel needs at least one obstacle or target")
        if len({t.name for t in self.targets}) != len(self.targets):
            raise UserError("target names must be unique")
        #: every circle's centre, velocity and radius: the static obstacles, then the targets
        #: (the targets' entries are read from the inputs at each communication point)
        self._c = [[o.x, o.y] for o in self.obstacles] + [[t.x, t.y] for t in self.targets]
        self._v = [[0.0, 0.0] for _ in self._c]
        self.radii = tuple([o.r for o in self.obstacles] + [t.r for t in self.targets])
        #: whether the VS reads inputs (targets, the own ship) and so evaluates in its publish
        self._reads = bool(self.targets) or own_inputs
        self.feedthrough = self._reads
        self._h: float | None = None
        self.u_d = float(u_d)
        self.T_B = float(T_B)
        self.gamma = 1.0 / self.T_B
        self.solver = solver
        names = list(_COMMON)
        for i in range(len(self._c)):
            names += [(n + _suffix(i), u) for n, u in zip(PER_OBSTACLE, ("m", "", ""))]
        units = dict(names)
        units["U1"], units["U2"] = self.input_units
        units["V1"], units["V2"] = self.input_units
        ins = [Variable(f"tgt_{t.name}_{p}", "input", u, 0.0) for t in self.targets
               for p, u in zip(TARGET_IN, ("m", "m", "m/s", "m/s"))]
        #: the own ship's pose and velocity (``own_x`` ...), read by a plug-in nominal
        self._own_at = len(ins) if own_inputs else None
        if own_inputs:
            ins += [Variable(f"own_{p}", "input", u, 0.0) for p, u in OWN_IN]
        super().__init__(name, ins + [Variable(n, "output", units[n], 0.0) for n, _ in names])
        self._idx = {n: i for i, (n, _) in enumerate(names)}
        #: per obstacle, the output indices of its B, l0, l1
        self._obs_out = [tuple(obstacle_index(i, n) for n in PER_OBSTACLE)
                         for i in range(len(self._c))]
        self._moving = [(len(self.obstacles) + j, 4 * j) for j in range(len(self.targets))]
        #: ``[q_dot x, q_dot y, psi, have]`` of the last evaluation (``have`` 0 before the
        #: first), for the backward differences of :meth:`_velocity_rates`; a list the
        #: compiled kernels share (docs/native.md)
        self._rates = [0.0, 0.0, 0.0, 0.0]
        self.jumps = 0
        self.jump_times: list[float] = []
        self._t = 0.0

    #: a VS that seeks a goal (the potential VS) stops there, not at the path's end
    seeks_goal = False

    # -- helpers ---------------------------------------------------------------------------
    def _clearance(self, qx: float, qy: float) -> float:
        return min(math.hypot(qx - c[0], qy - c[1]) - r for c, r in zip(self._c, self.radii))

    @property
    def needs_publish(self) -> bool:
        """A VS that reads targets (or the own ship) evaluates in its publish (module
        docstring)."""
        return self._reads

    def _publish(self, t: float) -> None:
        u, c, v = self.u, self._c, self._v
        for i, k in self._moving:
            c[i][0], c[i][1], v[i][0], v[i][1] = u[k], u[k + 1], u[k + 2], u[k + 3]
        self._evaluate(self._h)

    def _publish_common(self, qx: float, qy: float, Zx: float, Zy: float, qdx: float,
                        qdy: float, qddx: float, qddy: float, omega: float, U: Sequence[float],
                        V: Sequence[float], res: QPResult | None) -> None:
        p = self.path
        (T1, T2), (N1, N2) = p.T, p.N
        ex, ey = qx - p.d1[0], qy - p.d1[1]
        _WRITE_COMMON(
            self.y, qx, qy, math.atan2(Zy, Zx), Zx, Zy, qdx, qdy, qddx, qddy, omega,
            (T1 * ex + T2 * ey) / p.L_p, (N1 * ex + N2 * ey) / p.L_p,
            T1 * ex + T2 * ey, T1 * qdx + T2 * qdy, math.hypot(qx - p.d2[0], qy - p.d2[1]),
            U[0], U[1], V[0], V[1], self._clearance(qx, qy),
            1.0 if res is not None and res.active else 0.0,
            0.0 if res is not None and not res.feasible else 1.0, float(self.jumps),
            res.margin if res is not None else 0.0)

    def _velocity_rates(self, qdx: float, qdy: float,
                        h: float | None) -> tuple[float, float, float, float, float]:
        """For a VS given by its velocity (particle, potential): the heading ``Z`` (5.17:
        ``q_dot/|q_dot|``, or ``T`` at rest) and the backward differences over the last step
        of ``q_dot`` and of the heading (zero at t0): ``(Z1, Z2, qdd_x, qdd_y, omega)``."""
        sp = math.hypot(qdx, qdy)
        Zx, Zy = (qdx / sp, qdy / sp) if sp > 0.0 else self.path.T
        psi = math.atan2(Zy, Zx)
        prev = self._rates
        if h is None or not prev[3]:
            qddx = qddy = omega = 0.0
        else:
            qddx, qddy = (qdx - prev[0]) / h, (qdy - prev[1]) / h
            omega = math.remainder(psi - prev[2], TWO_PI) / h
        prev[:] = [qdx, qdy, psi, 1.0]
        return Zx, Zy, qddx, qddy, omega

    def modified_circles(self) -> list[tuple[float, float, float, int]]:
        """The shifted circles the VS avoids instead of its obstacles, ``(x, y, r, l)`` for
        each obstacle and both logic values (none for a VS without a modified obstacle)."""
        return []

    def _count_jump(self) -> None:
        self.jumps += 1
        self.jump_times.append(self._t)

    def _setup(self, t0: float) -> None:
        self._t = t0
        self.jumps = 0
        self.jump_times = []
        self._h = None
        for i, t in enumerate(self.targets, start=len(self.obstacles)):
            self._c[i][:] = [t.x, t.y]
            self._v[i][:] = [0.0, 0.0]
        self._init_state()
        if not self._reads:
            self._evaluate(None)

    def _do_step(self, t: float, h: float) -> None:
        self._flow(h)
        self._t = t + h
        if self._reads:
            self._h = h  # evaluated in the next publish, with the targets at t + h
        else:
            self._evaluate(h)

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The compiled evaluation in the fast path when the kernels are on and this VS has
        one (docs/native.md); the Python methods otherwise."""
        return native_vs.hot_calls(self, *super().hot_calls())

    def _native_evaluate(self) -> Callable[[float | None, bool], None] | None:
        """``evaluate(h, flow)`` through the compiled kernel (guidance/native/vessels.py), or
        ``None`` (no kernel for this VS)."""
        return None

    def _init_state(self) -> None:
        raise NotImplementedError

    def _evaluate(self, h: float | None) -> None:
        raise NotImplementedError

    def _flow(self, h: float) -> None:
        raise NotImplementedError


# =============================================================================== 3a
class ParticleVS(VirtualVessel):
    """First-order particle + simple CBF (docs/equations.md §3a; thesis 4.1–4.5, 5.2–5.17).

    Nominal ``V = [sqrt((u_d/L_p)^2 - V2^2), -k tanh(xi2)]`` with ``k = 0.1 u_d/L_p`` ((5.3),
    typo fixed); CBF ``B = |q - p| - r_s >= 0``; QP ``min 1/2 (U-V)^T Q (U-V)`` s.t.
    ``-n^T q_xi U <= gamma B`` (5.13), ``Q = diag(Q11, Q22)``; ``xi += U dt`` (5.16);
    ``Z = q_dot/|q_dot|`` or ``T`` (5.17).
    """

    input_units = ("m/s", "m/s")  # xi rates (xi in metres with L_p = 1 m)

    def __init__(self, path: Path, obstacles: Sequence[Obstacle], start: Sequence[float],
                 u_d: float = _VS.u_d, T_B: float = _VS.T_B, k: float | None = None,
                 Q11: float = _VS.Q11, Q22: float = _VS.Q22, name: str = "vs",
                 solver: str = "fast", targets: Sequence[Target] = ()) -> None:
        super().__init__(name, path, obstacles, u_d=u_d, T_B=T_B, solver=solver,
                         targets=targets)
        check(VSParams, "Q11", Q11)
        check(VSParams, "Q22", Q22)
        self.k = 0.1 * self.u_d / path.L_p if k is None else check(VSParams, "k", k)
        self.Q = ((float(Q11), 0.0), (0.0, float(Q22)))
        self.start = (float(start[0]), float(start[1]))
        self._cvx = (CvxpyFilter(2, len(self._c), [[Q11, 0.0], [0.0, Q22]])
                     if solver == "cvxpy" else None)

    def _init_state(self) -> None:
        self.xi = list(self.path.xi(self.start))
        self._U = [0.0, 0.0]
        self._rates[:] = [0.0, 0.0, 0.0, 0.0]

    def _evaluate(self, h: float | None) -> None:
        p = self.path
        L = p.L_p
        xi1, xi2 = self.xi
        qx, qy = p.q(xi1, xi2)
        ud = self.u_d / L
        V2 = -self.k * math.tanh(xi2)
        V1 = math.sqrt(max(ud * ud - V2 * V2, 0.0))
        (T1, T2), (N1, N2) = p.T, p.N
        rows = []
        Bs = []
        for c, v, r in zip(self._c, self._v, self.radii):
            B, (nx, ny) = barriers.simple_cbf((qx, qy), (c[0], c[1]), r)
            Bs.append(B)
            # -n^T q_xi U <= gamma B - n^T v,  q_xi = L [T N] (docs/equations.md §9)
            rows.append((-L * (nx * T1 + ny * T2), -L * (nx * N1 + ny * N2),
                         self.gamma * B - (nx * v[0] + ny * v[1])))
        if self._cvx is None:
            res = solve_2d((V1, V2), self.Q, rows)
        else:
            res = self._cvx.solve((V1, V2), [r[:2] for r in rows], [r[2] for r in rows])
        U1, U2 = res.u
        self._U[:] = [U1, U2]
        qdx, qdy = p.q_dot(U1, U2)
        Zx, Zy, qddx, qddy, omega = self._velocity_rates(qdx, qdy, h)
        self._publish_common(qx, qy, Zx, Zy, qdx, qdy, qddx, qddy, omega, (U1, U2), (V1, V2),
                             res)
        y = self.y
        for (iB, _, _), B in zip(self._obs_out, Bs):
            y[iB] = B

    def _flow(self, h: float) -> None:
        self.xi[0] += self._U[0] * h
        self.xi[1] += self._U[1] * h

    def _native_evaluate(self) -> Callable[[float | None, bool], None] | None:
        return native_vs.particle(self)


# =============================================================================== unicycles
class UnicycleVS(VirtualVessel):
    """Unicycle ``q_dot = Z u_d``, ``Z_dot = S Z omega`` (5.18–5.20) with a 1-D QP on omega:
    ``min (omega - V1)^2`` s.t. ``L_g B omega <= -gamma B - L_f B``, ``|omega| <= omega_sat``
    (5.22–5.39).  Nominal V1: ``"los"`` — method 1 (5.34–5.37, typo fixed):
    ``Z_LOS = [Delta, -e2]/sqrt(Delta^2 + e2^2)``, ``Z_d = [T N] Z_LOS``,
    ``Ztilde = [Z_d^T Z, (S Z_d)^T Z]``, ``V1 = -omega_sat Ztilde2/sqrt(1 - lambda^2 Ztilde1^2)``;
    ``"heading"`` — method 2 (5.33): ``V1 = -N^T Z``.
    """

    input_units = ("rad/s", "")

    def __init__(self, name: str, path: Path, obstacles: Sequence[Obstacle],
                 start: Sequence[float], nominal: str, u_d: float, T_B: float,
                 omega_sat: float, Delta: float, lam: float, psi0: float | None,
                 solver: str, targets: Sequence[Target] = (),
                 plugin: Nominal | None = None, own_inputs: bool = False) -> None:
        super().__init__(name, path, obstacles, u_d=u_d, T_B=T_B, solver=solver,
                         targets=targets, own_inputs=own_inputs and plugin is not None)
        if plugin is None and nominal not in ("los", "heading"):
            raise UserError(f"nominal {nominal!r}: this VS takes 'los' or 'heading', or a "
                             "plug-in nominal object")
        check(VSParams, "omega_sat", omega_sat)
        check(VSParams, "Delta", Delta)
        check(VSParams, "lam", lam)
        #: the nominal: ``los``/``heading`` inline, anything else through the protocol
        self.nominal = type(plugin).name if plugin is not None else nominal
        self.plugin = plugin
        self.omega_sat = float(omega_sat)
        self.Delta = float(Delta)
        self.lam = float(lam)
        self.start = (float(start[0]), float(start[1]))
        self.heading = math.atan2(path.T[1], path.T[0])
        self.psi0 = self.heading if psi0 is None else float(psi0)
        self._cvx = (CvxpyFilter(1, len(self._c), [[1.0]], [-omega_sat], [omega_sat])
                     if solver == "cvxpy" else None)
        self._held: tuple[float, float] | None = None
        self._next_call = -math.inf

    def _nominal(self, qx: float, qy: float, Zx: float, Zy: float) -> float:
        p = self.path
        N1, N2 = p.N
        plugin = self.plugin
        if plugin is None and self.nominal == "heading":
            return -(N1 * Zx + N2 * Zy)
        e2 = N1 * (qx - p.d1[0]) + N2 * (qy - p.d1[1])
        _, (Zdx, Zdy) = los_vectors(e2, p.T, self.Delta)  # Z_d = [T N] Z_LOS, N = S T
        if plugin is not None:
            psi, self._u_star = self._command(plugin, qx, qy, Zx, Zy, e2,
                                              math.atan2(Zdy, Zdx))
            Zdx, Zdy = math.cos(psi), math.sin(psi)
        zt1 = Zdx * Zx + Zdy * Zy
        zt2 = -Zdy * Zx + Zdx * Zy  # (S Z_d)^T Z
        return -self.omega_sat * zt2 / math.sqrt(1.0 - self.lam * self.lam * zt1 * zt1)

    classes: tuple[str, ...] = ()
    #: whether the barrier filters the nominal (``barrier = none``: it does not)
    filtered = True
    _u_star = 0.0

    def _speed(self) -> float:
        return self.u_d

    def _circle(self, i: int) -> tuple[float, float, float]:
        """The circle the VS steers around for obstacle ``i``: centre and radius."""
        c = self._c[i]
        return c[0], c[1], self.radii[i]

    def _command(self, plugin: Nominal, qx: float, qy: float, Zx: float, Zy: float,
                 e2: float, psi_los: float) -> tuple[float, float]:
        """The plug-in's course and speed, asked for every ``period`` seconds and held in
        between (docs/plugins.md)."""
        if self._held is None or self._t >= self._next_call:
            cmd = call(plugin, self._situation(qx, qy, Zx, Zy, e2, psi_los))
            self._held = (cmd.course, cmd.speed)
            self._next_call = self._t + plugin.period
        return self._held

    def _situation(self, qx: float, qy: float, Zx: float, Zy: float, e2: float,
                   psi_los: float) -> Situation:
        """What the plug-in sees now (docs/plugins.md)."""
        p, u, no = self.path, self._speed(), len(self.obstacles)
        vs = protocol.make_vessel(qx, qy, math.atan2(Zy, Zx), u, u * Zx, u * Zy)
        along = p.T[0] * (qx - p.d1[0]) + p.T[1] * (qy - p.d1[1])
        path = protocol.make_path(p.d1, p.d2, self.heading, along, e2, psi_los)
        static = tuple(protocol.make_static(o.x, o.y, self.radii[i], self._keep_out(i))
                       for i, o in enumerate(self.obstacles))
        cls = self.classes if len(self.classes) == len(self._c) else ("unknown",) * len(self._c)
        tgts = []
        for j, t in enumerate(self.targets):
            i = no + j
            (cx, cy), (vx, vy) = self._c[i], self._v[i]
            tgts.append(protocol.make_target(t.name, cx, cy, math.atan2(vy, vx),
                                             math.hypot(vx, vy), vx, vy, self.radii[i], cls[i],
                                             self._keep_out(i)))
        return protocol.make_situation(self._t, self.u_d, self._own_state(vs), vs, path,
                                       tuple(tgts), static)

    def _keep_out(self, i: int) -> tuple[float, float, float]:
        if self.filtered:
            return self._circle(i)
        c = self._c[i]
        return c[0], c[1], self.radii[i]

    def _own_state(self, vs: VesselState) -> ShipState:
        """The own ship from the inputs, or (a VS run alone) the VS itself."""
        k = self._own_at
        if k is None:
            return protocol.make_ship(vs.x, vs.y, vs.course, vs.speed, 0.0, self.omega,
                                      vs.course, vs.speed)
        x, y, psi, u, v, r = self.u[k:k + 6]
        return protocol.make_ship(x, y, psi, u, v, r, psi + math.atan2(v, u), math.hypot(u, v))

    def _init_state(self) -> None:
        self.q = list(self.start)
        self.Z = [math.cos(self.psi0), math.sin(self.psi0)]
        self.omega = 0.0
        self._held, self._next_call = None, -math.inf
        if self.plugin is not None:
            self.plugin.reset()
        self._init_logic()

    def _init_logic(self) -> None:
        raise NotImplementedError

    def _jump(self, i: int, q: tuple[float, float], Z: tuple[float, float]) -> None:
        raise NotImplementedError

    def _barrier(self, i: int, q: tuple[float, float],
                 Z: tuple[float, float]) -> tuple[float, float, float]:
        raise NotImplementedError

    def _logic_out(self, i: int) -> tuple[float, float]:
        raise NotImplementedError

    def _evaluate(self, h: float | None) -> None:
        qx, qy = self.q
        Zx, Zy = self.Z
        q, Z = (qx, qy), (Zx, Zy)
        n = len(self._c)
        for i in range(n):
            self._jump(i, q, Z)
        V1 = self._nominal(qx, qy, Zx, Zy)
        rows = []
        Bs = []
        g = self.gamma
        for i in range(n):
            B, LfB, LgB = self._barrier(i, q, Z)
            Bs.append(B)
            rows.append((LgB, -g * B - LfB))
        ws = self.omega_sat
        if not self.filtered:  # barrier = none: the nominal as it is (docs/plugins.md)
            res = QPResult((V1,), True, False)
        elif self._cvx is None:
            res = solve_1d(V1, rows, -ws, ws)
        else:
            res = self._cvx.solve((V1,), [[a] for a, _ in rows], [b for _, b in rows])
        w = res.u[0]
        self.omega = w
        ud = self.u_d
        self._publish_common(qx, qy, Zx, Zy, ud * Zx, ud * Zy, -ud * Zy * w, ud * Zx * w, w,
                             (w, 0.0), (V1, 0.0), res)
        self._publish_obstacles(Bs)

    def _publish_obstacles(self, Bs: Sequence[float]) -> None:
        """Each obstacle's barrier value and logic into the outputs."""
        y = self.y
        for i, ((iB, il0, il1), B) in enumerate(zip(self._obs_out, Bs)):
            y[iB] = B
            y[il0], y[il1] = self._logic_out(i)

    def _advance(self, h: float, u: float) -> None:
        """Euler step of ``q_dot = u Z`` and ``Z_dot = S Z omega`` (renormalized)."""
        Zx, Zy = self.Z
        w = self.omega
        self.q[0] += u * Zx * h
        self.q[1] += u * Zy * h
        zx, zy = Zx - Zy * w * h, Zy + Zx * w * h
        nz = math.hypot(zx, zy)
        self.Z[0], self.Z[1] = zx / nz, zy / nz

    def _flow(self, h: float) -> None:
        self._advance(h, self.u_d)


class SynergisticVS(UnicycleVS):
    """Unicycle + synergistic hybrid CBF (docs/equations.md §3b; thesis 4.18–4.42, 5.18–5.39).

    ``t1 = 1/omega_sat``, ``t0 = t1 (sin k1 + 1)``, ``delta = mu/4``,
    ``mu = t1 u_d (1 - cos k1)``; initial logic ``l = (l0, l1)`` (default ``(0, +1)``).
    """

    def __init__(self, path: Path, obstacles: Sequence[Obstacle], start: Sequence[float],
                 nominal: str = "los", u_d: float = _VS.u_d, T_B: float = _VS.T_B,
                 omega_sat: float = _VS.omega_sat, k1: float = _VS.k1,
                 Delta: float = _VS.Delta, lam: float = _VS.lam,
                 initial_logic: tuple[int, int] = (_VS.initial_l0, _VS.initial_logic),
                 psi0: float | None = None,
                 name: str = "vs", solver: str = "fast",
                 targets: Sequence[Target] = ()) -> None:
        super().__init__(name=name, path=path, obstacles=obstacles, start=start,
                         nominal=nominal, u_d=u_d, T_B=T_B, omega_sat=omega_sat, Delta=Delta,
                         lam=lam, psi0=psi0, solver=solver, targets=targets)
        check(VSParams, "k1", k1)
        l0, l1 = initial_logic
        check(VSParams, "initial_l0", l0)
        check(VSParams, "initial_logic", l1)
        self.initial_logic = (int(l0), int(l1))
        self.k1 = float(k1)
        self.cbfs = [barriers.Synergistic((c[0], c[1]), r, self.u_d, self.omega_sat, self.k1)
                     for c, r in zip(self._c, self.radii)]

    def _init_logic(self) -> None:
        self.l = [list(self.initial_logic) for _ in self._c]
        self._vals: list[dict[tuple[int, int], tuple[float, float, float]]] = [
            {} for _ in self._c]

    def _jump(self, i: int, q: tuple[float, float], Z: tuple[float, float]) -> None:
        l0, l1 = self.l[i]
        c, v = self._c[i], self._v[i]  # kept for _barrier at the same (q, Z):
        vals = self.cbfs[i].evaluate(q, Z, (c[0], c[1]), (v[0], v[1]))
        self._vals[i] = vals
        new = self.cbfs[i].jump(q, Z, l0, l1, {k: v[0] for k, v in vals.items()})
        if new is not None and new != (l0, l1):
            self.l[i] = list(new)
            self._count_jump()

    def _barrier(self, i: int, q: tuple[float, float],
                 Z: tuple[float, float]) -> tuple[float, float, float]:
        l0, l1 = self.l[i]
        return self._vals[i][(l0, l1)]

    def _logic_out(self, i: int) -> tuple[float, float]:
        return float(self.l[i][0]), float(self.l[i][1])

    def _native_evaluate(self) -> Callable[[float | None, bool], None] | None:
        return native_vs.synergistic(self)




#: the VS classes that moved to their own modules, still importable from here
__getattr__ = moved(__name__, {  # PEP 562: loaded on first use, no import cycle
    "ModifiedObstacleVS": "guidance.modified", "SpeedUnicycleVS": "guidance.modified",
    "U_MIN_FRACTION": "guidance.modified", "A_MAX": "guidance.modified",
    "PotentialVS": "guidance.potential", "STAGNATION_SPEED": "guidance.stops",
    "GOAL_RADIUS": "guidance.stops", "STAGNATION_FRACTION": "guidance.stops",
    "STAGNATION_WINDOW": "guidance.stops", "WindowedStagnation": "guidance.stops",
    "stop_conditions": "guidance.stops", "run_alone": "guidance.stops"})

