"""A ship-level safety filter between the controller and the plant (docs/equations.md §12).

The thesis' barrier keeps the *virtual vessel* safe; the ship only tracks it.  This slave
keeps the ship itself out of every obstacle's circle: for obstacle ``j`` (centre ``p_j``,
velocity ``v_j``, radius ``r_j``) the barrier on the ship's own position

    h_j = |p - p_j| - r_j

has relative degree two in the force ``tau`` through the design model
``M nu_dot = tau - C(nu) nu - D(nu_r) nu_r + M_a nu_c_dot`` (the plant's equations of
docs/equations.md §1 with the parameters and the current as the filter knows them).  The
exponential (high-order) CBF condition

    h_ddot + (a1 + a2) h_dot + a1 a2 h >= 0

is affine in ``[X, Y]`` (``N`` enters only at the third derivative), so the QP

    min (X - X_c)^2 / M11^2 + (Y - Y_c)^2 / M22^2   (the change of acceleration)
    s.t. one row per obstacle, and the actuator limits as bounds

is two-dimensional and solved exactly (:func:`guidance.qp.solve_2d`); ``N`` is the
controller's, clipped to its limits.  ``a1 = a2 = 1/T_h``.  The filter publishes what it did:
``active`` (it changed the force), ``infeasible`` (the rows could not all hold within the
limits: the soft fallback of :mod:`guidance.qp`), ``slack`` and the least ``h_j``.

Inputs: ``X_c, Y_c, N_c`` (the controller's force), the ship's ``x, y, psi, u, v, r`` and per
target ``<name>`` ``tgt_<name>_x, _y, _x_dot, _y_dot``.  Outputs: ``X, Y, N``, ``active``,
``infeasible``, ``slack``, ``h_min``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

from cosim.params import check
from cosim.slave import PythonSlave, Variable
from fmus import model, oracle
from guidance import native
from guidance.params import TrackingParams
from guidance.qp import solve_2d

FILTER_IN = ("X_c", "Y_c", "N_c", "x", "y", "psi", "u", "v", "r")
FILTER_OUT = ("X", "Y", "N", "active", "infeasible", "slack", "h_min")
_UNITS = {"X_c": "N", "Y_c": "N", "N_c": "N.m", "x": "m", "y": "m", "psi": "rad", "u": "m/s",
          "v": "m/s", "r": "rad/s", "X": "N", "Y": "N", "N": "N.m", "active": "",
          "infeasible": "", "slack": "", "h_min": "m"}


def barrier_rates(s: Sequence[float], tau_xy: tuple[float, float], p_j: tuple[float, float],
                  v_j: tuple[float, float], r_j: float, params: Mapping[str, float],
                  nu_dot: tuple[float, float] | None = None
                  ) -> tuple[float, float, float, tuple[float, float]]:
    """``(h, h_dot, h_ddot at tau_xy, d h_ddot / d[X, Y])`` of the ship barrier
    (docs/equations.md §12) at the plant state ``s = [x, y, psi, u, v, r]`` under the design
    model ``params`` (the plant's parameter names), the obstacle moving at ``v_j``.
    ``nu_dot``: the design model's ``[u_dot, v_dot]`` at ``tau_xy`` if already computed (it
    is the same for every obstacle)."""
    x, y, psi, u, v, r = s
    c, sn = math.cos(psi), math.sin(psi)
    ex, ey = x - p_j[0], y - p_j[1]
    rho = math.hypot(ex, ey)
    nx, ny = ex / rho, ey / rho
    Vx, Vy = c * u - sn * v - v_j[0], sn * u + c * v - v_j[1]  # e_dot
    h_dot = nx * Vx + ny * Vy
    ud, vd = nu_dot if nu_dot is not None else surge_sway_rates(s, tau_xy, params)
    # p_ddot = R(psi) ([u_dot, v_dot] + r S [u, v]),  S [u, v] = (-v, u)
    ax, ay = ud - r * v, vd + r * u
    pdd_x, pdd_y = c * ax - sn * ay, sn * ax + c * ay
    h_ddot = nx * pdd_x + ny * pdd_y + (Vx * Vx + Vy * Vy - h_dot * h_dot) / rho
    M11 = params["m"] + params["a11"]
    M22 = params["m"] + params["a22"]
    # d p_ddot / dX = R(psi) [1/M11, 0], / dY = R(psi) [0, 1/M22]
    bX = (nx * c + ny * sn) / M11
    bY = (-nx * sn + ny * c) / M22
    return rho - r_j, h_dot, h_ddot, (bX, bY)


def surge_sway_rates(s: Sequence[float], tau_xy: tuple[float, float],
                     params: Mapping[str, float]) -> tuple[float, float]:
    """``[u_dot, v_dot]`` of the design model at state ``s`` with force ``[X, Y]`` (``N``
    does not enter them)."""
    d = oracle.derivatives(s, (tau_xy[0], tau_xy[1], 0.0), params)
    return d[3], d[4]


class ShipFilter(PythonSlave):
    """The ship-level HOCBF filter (module docstring).  ``obstacles`` are static
    ``(x, y, r)``; ``targets`` ``(name, r)`` read through inputs; ``limits`` the actuator
    limits as the plant's parameters (``X_max`` … ``N_rate_max``, 0 = none); ``params`` the
    design model over the plant's defaults (e.g. the current ``U_c``, ``beta_c``)."""

    def __init__(self, obstacles: Sequence[tuple[float, float, float]] = (),
                 targets: Sequence[tuple[str, float]] = (), T_h: float = TrackingParams.ship_T_h,
                 params: Mapping[str, float] | None = None,
                 limits: Mapping[str, float] | None = None, name: str = "ship_filter") -> None:
        T_h = check(TrackingParams, "ship_T_h", T_h)
        ins = [Variable(k, "input", _UNITS[k], 0.0) for k in FILTER_IN]
        ins += [Variable(f"tgt_{n}_{p}", "input", u, 0.0) for n, _ in targets
                for p, u in zip(("x", "y", "x_dot", "y_dot"), ("m", "m", "m/s", "m/s"))]
        outs = [Variable(k, "output", _UNITS[k], 0.0) for k in FILTER_OUT]
        super().__init__(name, ins + outs)
        self.obstacles = tuple(obstacles)
        self.targets = tuple(targets)
        self.params = model.defaults() | dict(params or {})
        self.limits = {k: 0.0 for k in model.FORCE_NAMES} | dict(limits or {})
        self.alpha = 1.0 / T_h
        self.M11 = self.params["m"] + self.params["a11"]
        self.M22 = self.params["m"] + self.params["a22"]
        self.Q = ((1.0 / self.M11**2, 0.0), (0.0, 1.0 / self.M22**2))
        self._prev: tuple[float, float, float] | None = None
        self._h: float | None = None

    def _bounds(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The force the actuators can apply over the next step (docs/equations.md §11)."""
        lo, hi = [], []
        for j, k in enumerate(model.FORCE_NAMES):
            a, b = -math.inf, math.inf
            rate = self.limits.get(f"{k}_rate_max", 0.0)
            if rate > 0.0 and self._prev is not None and self._h is not None:
                a, b = self._prev[j] - rate * self._h, self._prev[j] + rate * self._h
            mx = self.limits.get(f"{k}_max", 0.0)
            if mx > 0.0:
                a, b = max(a, -mx), min(b, mx)
            lo.append(a)
            hi.append(b)
        return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])

    def _setup(self, t0: float) -> None:
        self._prev = None
        self._h = None

    def _circles(self) -> list[tuple[tuple[float, float], tuple[float, float], float]]:
        out = [((ox, oy), (0.0, 0.0), r) for ox, oy, r in self.obstacles]
        u = self.u
        k = len(FILTER_IN)
        for _, r in self.targets:
            out.append(((u[k], u[k + 1]), (u[k + 2], u[k + 3]), r))
            k += 4
        return out

    def _publish(self, t: float) -> None:
        u = self.u
        Xc, Yc, Nc = u[0], u[1], u[2]
        s = (u[3], u[4], u[5], u[6], u[7], u[8])
        a1 = a2 = self.alpha
        rows = []
        h_min = math.inf
        nu_dot = surge_sway_rates(s, (0.0, 0.0), self.params)  # the same for every obstacle
        for p_j, v_j, r_j in self._circles():
            h, hd, hdd0, (bX, bY) = barrier_rates(s, (0.0, 0.0), p_j, v_j, r_j, self.params,
                                                  nu_dot)
            h_min = min(h_min, h)
            # h_ddot(0) + bX X + bY Y + (a1 + a2) h_dot + a1 a2 h >= 0
            rows.append((-bX, -bY, hdd0 + (a1 + a2) * hd + a1 * a2 * h))
        lo, hi = self._bounds()
        N = min(max(Nc, lo[2]), hi[2])
        feasible, slack = True, 0.0
        X, Y = min(max(Xc, lo[0]), hi[0]), min(max(Yc, lo[1]), hi[1])
        if rows and any(a * X + b * Y > c for a, b, c in rows):
            res = solve_2d((Xc, Yc), self.Q, rows, lo[:2], hi[:2])
            X, Y = res.u
            feasible, slack = res.feasible, res.margin
        active = (X, Y, N) != (Xc, Yc, Nc)
        y = self.y
        y[0], y[1], y[2] = X, Y, N
        y[3], y[4], y[5] = float(active), 0.0 if feasible else 1.0, slack
        y[6] = h_min if math.isfinite(h_min) else 0.0
        self._out = (X, Y, N)

    def _do_step(self, t: float, h: float) -> None:
        self._prev = self._out
        self._h = h

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The compiled publish when the kernels are on (docs/native.md); a step it leaves
        to the reference (a soft QP, the ship at a centre) runs :meth:`_publish`."""
        publish, step = super().hot_calls()
        k = native.kernels()
        if k is None or len(self.obstacles) + len(self.targets) > 60:
            return publish, step
        lim = self.limits
        fixed = (self.alpha, self.M11, self.M22, self.Q[0][0], self.Q[1][1])
        bounds = tuple(float(lim.get(f"{f}_max", 0.0)) for f in model.FORCE_NAMES) + tuple(
            float(lim.get(f"{f}_rate_max", 0.0)) for f in model.FORCE_NAMES)
        radii = (float(len(self.targets)), *(r for _, r in self.targets))
        P = tuple(float(self.params[v.name]) for v in model.PARAMETERS)
        static = tuple(float(x) for o in self.obstacles for x in o)
        prev, out = [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        kernel, reference, u, y = k.shipfilter_publish, self._publish, self.u, self.y

        def fast_publish(t: float) -> None:
            h = math.nan if self._h is None else self._h
            if self._prev is None:
                prev[3] = 0.0
            else:
                prev[0], prev[1], prev[2], prev[3] = *self._prev, 1.0
            if kernel((*fixed, h, *bounds, *radii), P, static, prev, u, y, out):
                self._out = (out[0], out[1], out[2])
            else:  # a step the kernel leaves to the reference
                reference(t)
        return fast_publish, step
