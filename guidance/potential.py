"""The potential-field VS with a log barrier around a modified obstacle (docs/equations.md
§3d): the gradient of an attractive goal potential plus the log barrier, with the switching
logic of the modified obstacle."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from cosim.errors import UserError
from cosim.params import check
from guidance import barriers
from guidance.native import vessels as native_vs
from guidance.params import VS_DEFAULTS, VSParams, log_barrier_reach, modified_sigma
from guidance.path import Path
from guidance.qp import QPResult
from guidance.vessels import (
    Obstacle,
    VirtualVessel,
)

_VS = VS_DEFAULTS


class PotentialVS(VirtualVessel):
    """Potential function + log barrier with modified obstacle (docs/equations.md §3d;
    thesis 4.43–4.50, 5.40–5.48).  The goal is the path end ``d2``; ``q_dot = -grad P_m``,
    ``q += q_dot dt``.

    ``P_m = 1/2 |q - d2|^2 + sum_i B(d_m,i)``; ``p_m = p_obs + l sigma N_p`` with
    ``N_p = S (d1 - d2)/|d1 - d2|`` (``= -N``); ``d_lim = 2 r_s``; switch ``l+ = -l`` when
    ``|q| > |p_m|`` and ``l q2 > mu_P |q|`` (from the goal), ``mu_P = beta_P sigma/|p_m|``.
    Reaching ``d_m = 0`` stops the run with an error.  ``V = -grad P_0`` (no barrier) and
    ``U = q_dot`` are in m/s.
    """

    seeks_goal = True

    input_units = ("m/s", "m/s")

    def __init__(self, path: Path, obstacles: Sequence[Obstacle],
                 start: Sequence[float] | None = None, u_d: float = _VS.u_d, T_B: float = _VS.T_B,
                 sigma: float | None = None, d_lim: float | None = None,
                 beta_P: float = _VS.beta_P, initial_logic: int = _VS.initial_logic,
                 name: str = "vs") -> None:
        super().__init__(name, path, obstacles, u_d=u_d, T_B=T_B)
        if not self.obstacles:
            raise UserError("the potential VS needs a static obstacle")
        check(VSParams, "initial_logic", initial_logic)
        self.start = path.d1 if start is None else (float(start[0]), float(start[1]))
        self.goal = path.d2
        self.Np = (-path.N[0], -path.N[1])
        sigma = None if sigma is None else check(VSParams, "sigma", sigma)
        d_lim = None if d_lim is None else check(VSParams, "d_lim", d_lim)
        self.sigmas = [modified_sigma(o.r, sigma) for o in self.obstacles]
        self.d_lims = [log_barrier_reach(o.r, d_lim) for o in self.obstacles]
        self.beta_P = check(VSParams, "beta_P", beta_P)
        self.initial_logic = int(initial_logic)

    def modified_circles(self) -> list[tuple[float, float, float, int]]:
        return [(*barriers.modified_obstacle((o.x, o.y), self.Np, sg, l), o.r + sg, l)
                for o, sg in zip(self.obstacles, self.sigmas) for l in (1, -1)]

    def _pm(self, i: int) -> tuple[float, float]:
        o = self.obstacles[i]
        return barriers.modified_obstacle((o.x, o.y), self.Np, self.sigmas[i], self.l[i])

    def _init_state(self) -> None:
        self.q = list(self.start)
        self.l = [self.initial_logic for _ in self.obstacles]
        self._qd = [0.0, 0.0]
        self._rates[:] = [0.0, 0.0, 0.0, 0.0]

    def _evaluate(self, h: float | None) -> None:
        qx, qy = self.q
        q = (qx, qy)
        gx, gy = self.goal
        for i in range(len(self.obstacles)):
            pm = self._pm(i)
            mu_P = self.beta_P * self.sigmas[i] / math.hypot(pm[0] - gx, pm[1] - gy)
            if barriers.potential_switch(q, self.goal, pm, self.Np, self.l[i], mu_P):
                self.l[i] = -self.l[i]
                self._count_jump()
        grad_x, grad_y = qx - gx, qy - gy
        Bs = []
        for i, o in enumerate(self.obstacles):
            pm = self._pm(i)
            d = math.hypot(qx - pm[0], qy - pm[1]) - (o.r + self.sigmas[i])
            if not d > 0.0:
                raise barriers.BarrierError(
                    f"potential VS reached the modified obstacle {i + 1} (d_m = {d:.6g} m at "
                    f"q = ({qx:.6g}, {qy:.6g})): the log barrier is undefined there")
            (gbx, gby), _, B = barriers.barrier_gradient(q, pm, o.r + self.sigmas[i],
                                                         self.d_lims[i])
            grad_x += gbx
            grad_y += gby
            Bs.append(B)
        qdx, qdy = -grad_x, -grad_y
        self._qd[:] = [qdx, qdy]
        Zx, Zy, qddx, qddy, omega = self._velocity_rates(qdx, qdy, h)
        active = any(B > 0.0 for B in Bs)
        res = QPResult((qdx, qdy), True, active)
        self._publish_common(qx, qy, Zx, Zy, qdx, qdy, qddx, qddy, omega, (qdx, qdy),
                             (gx - qx, gy - qy), res)
        y = self.y
        for i, ((iB, _, il1), B) in enumerate(zip(self._obs_out, Bs)):
            y[iB] = B
            y[il1] = float(self.l[i])

    def _flow(self, h: float) -> None:
        self.q[0] += self._qd[0] * h
        self.q[1] += self._qd[1] * h

    def _native_evaluate(self) -> Callable[[float | None, bool], None] | None:
        return native_vs.potential(self)
