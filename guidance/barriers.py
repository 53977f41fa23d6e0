"""Barrier functions in closed form (docs/equations.md §3, thesis Ch. 4–5).

Positions and heading vectors are ``(x, y)`` tuples of floats: these functions sit in the inner
loop and stay scalar.  ``S = [[0, -1], [1, 0]]``; ``n = (q - p)/|q - p|``.

* :func:`simple_cbf` — (4.1): ``B = |q - p| - r`` (safe ``B >= 0``) and its gradient ``n``.
* :func:`b0` — non-hybrid CBF (4.19, 4.22, 4.23); with the modified obstacle (4.51–4.53).
* :func:`b1` — synergistic CBF (4.26–4.33).
* :class:`Synergistic` — the hybrid combination ``B(l) = (1-l0) B0 + l0 B1(l1)`` with ``M``,
  the jump set (5.28) and jump map (4.17) (4.37–4.42).
* :func:`modified_obstacle`, :func:`modified_switch` — (4.48) and (5.30), resolved in
  docs/equations.md §3c.
* :func:`log_barrier`, :func:`potential_gradient`, :func:`potential_switch` — (4.43–4.50,
  5.40–5.48) as resolved in docs/equations.md §3d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.errors import RunError

Vec = tuple[float, float]


class BarrierError(RunError):
    """A barrier is undefined where the VS went (it reached an obstacle the barrier keeps
    it from)."""


def _n(q: Vec, p: Vec) -> tuple[float, float, float]:
    dx, dy = q[0] - p[0], q[1] - p[1]
    rho = math.hypot(dx, dy)
    if rho == 0.0:
        raise BarrierError(f"position {q} is at the obstacle centre {p}")
    return dx / rho, dy / rho, rho


def simple_cbf(q: Vec, p: Vec, r: float) -> tuple[float, Vec]:
    """(4.1) ``B = |q - p| - r`` and ``grad B = n``: ``B_dot = n^T q_dot`` (4.2)."""
    nx, ny, rho = _n(q, p)
    return rho - r, (nx, ny)


def b0(q: Vec, Z: Vec, p: Vec, r: float, t0: float, u_d: float,
       v: Vec = (0.0, 0.0)) -> tuple[float, float, float]:
    """(4.19/4.51) ``B0 = r - |q - p| - t0 n^T w`` with ``w = u_d Z - v`` the velocity
    relative to an obstacle moving at ``v`` (docs/equations.md §9; ``v = 0`` is the thesis'
    static obstacle, ``n^T w = u_d n^T Z``), and its Lie derivatives along the unicycle
    ``q_dot = u_d Z``, ``Z_dot = S Z omega`` (4.20–4.21) with ``v`` held:

    ``L_f B0 = -n^T w - t0 (|w|^2 - (n^T w)^2)/|q - p|`` ((4.22) for ``v = 0``) and
    ``L_g B0 = -t0 u_d n^T S Z`` (4.23).  Safe set ``B0 <= 0``.
    """
    nx, ny, rho = _n(q, p)
    b = -nx * Z[1] + ny * Z[0]  # n^T S Z,  S Z = (-Z2, Z1)
    if v[0] == 0.0 and v[1] == 0.0:  # the thesis' form, bit for bit
        a = nx * Z[0] + ny * Z[1]  # n^T Z
        B = r - rho - t0 * u_d * a
        LfB = -u_d * a - t0 * u_d * u_d * (1.0 - a * a) / rho
        return B, LfB, -t0 * u_d * b
    wx, wy = u_d * Z[0] - v[0], u_d * Z[1] - v[1]
    nw = nx * wx + ny * wy
    B = r - rho - t0 * nw
    LfB = -nw - t0 * (wx * wx + wy * wy - nw * nw) / rho
    return B, LfB, -t0 * u_d * b


def b0_speed(q: Vec, Z: Vec, p: Vec, r: float, t0: float, u: float,
             v: Vec = (0.0, 0.0)) -> tuple[float, float, float, float]:
    """``B0`` of :func:`b0` for the variable-speed unicycle (docs/equations.md §10): speed
    ``u`` a state with ``u_dot`` an input, ``w = u Z - v``.  Returns
    ``(B0, L_f B0, L_g B0 for omega, L_g B0 for u_dot)``, the last ``-t0 n^T Z``
    (from ``dw/dt = u_dot Z + u S Z omega``)."""
    nx, ny, rho = _n(q, p)
    a = nx * Z[0] + ny * Z[1]  # n^T Z
    b = -nx * Z[1] + ny * Z[0]  # n^T S Z
    wx, wy = u * Z[0] - v[0], u * Z[1] - v[1]
    nw = nx * wx + ny * wy
    B = r - rho - t0 * nw
    LfB = -nw - t0 * (wx * wx + wy * wy - nw * nw) / rho
    return B, LfB, -t0 * u * b, -t0 * a


def b1(q: Vec, Z: Vec, p: Vec, r: float, t1: float, u_d: float, k1: float,
       l1: int, v: Vec = (0.0, 0.0)) -> tuple[float, float, float]:
    """(4.26–4.33) ``P = n^T R(l1 k1) Z``, ``B1 = r - |q - p| - t1 u_d (P - sin k1)``:

    ``L_f P = (u_d/|q - p|) (n^T S Z)(n^T R S Z)``, ``L_g P = n^T R S Z``,
    ``L_f B1 = -u_d n^T Z - t1 u_d L_f P``, ``L_g B1 = -t1 u_d L_g P``.  With the obstacle
    moving at ``v`` (docs/equations.md §9), ``w = u_d Z - v``:
    ``L_f P = (w^T R Z - (n^T w)(n^T R Z))/|q - p|`` and ``L_f B1 = -n^T w - t1 u_d L_f P``.
    """
    nx, ny, rho = _n(q, p)
    c, s = math.cos(l1 * k1), math.sin(l1 * k1)
    RZx, RZy = c * Z[0] - s * Z[1], s * Z[0] + c * Z[1]  # R Z
    RSZx, RSZy = -RZy, RZx  # R S Z = S R Z
    P = nx * RZx + ny * RZy
    LgP = nx * RSZx + ny * RSZy
    B = r - rho - t1 * u_d * (P - math.sin(k1))
    if v[0] == 0.0 and v[1] == 0.0:  # the thesis' form, bit for bit
        a = nx * Z[0] + ny * Z[1]
        b = -nx * Z[1] + ny * Z[0]
        LfP = u_d / rho * b * LgP
        return B, -u_d * a - t1 * u_d * LfP, -t1 * u_d * LgP
    wx, wy = u_d * Z[0] - v[0], u_d * Z[1] - v[1]
    nw = nx * wx + ny * wy
    LfP = (wx * RZx + wy * RZy - nw * P) / rho
    return B, -nw - t1 * u_d * LfP, -t1 * u_d * LgP


@dataclass(frozen=True)
class Synergistic:
    """The hybrid synergistic CBF of docs/equations.md §3b for one obstacle.

    ``t1 = 1/omega_sat``, ``t0 = t1 (sin k1 + 1)`` (proposition 5 of Marley et al. 2021 needs
    ``t0 > t1 (cos k1 + sin k1)``), synergy gap ``mu = t1 u_d (1 - cos k1)``, ``delta = mu/4``.
    """

    p: Vec
    r: float
    u_d: float
    omega_sat: float = 2.0 * math.pi / 180.0
    k1: float = math.pi / 2.5
    t1: float | None = None
    t0: float | None = None
    delta: float | None = None

    def __post_init__(self) -> None:
        t1 = self.t1 if self.t1 is not None else 1.0 / self.omega_sat
        t0 = self.t0 if self.t0 is not None else t1 * (math.sin(self.k1) + 1.0)
        object.__setattr__(self, "t1", t1)
        object.__setattr__(self, "t0", t0)
        if self.delta is None:
            object.__setattr__(self, "delta", self.mu / 4.0)

    @property
    def mu(self) -> float:
        """Synergy gap ``t1 u_d (1 - cos k1)`` ((58) in Marley et al. 2021)."""
        return self.t1 * self.u_d * (1.0 - math.cos(self.k1))  # type: ignore[operator]

    def value(self, q: Vec, Z: Vec, l0: int, l1: int, p: Vec | None = None,
              v: Vec = (0.0, 0.0)) -> tuple[float, float, float]:
        """``B(l), L_f B(l), L_g B(l)`` of (4.37); ``p``, ``v``: the centre and velocity of
        a moving obstacle (docs/equations.md §9; default the fixed ``self.p``, at rest)."""
        c = self.p if p is None else p
        if l0 == 0:
            return b0(q, Z, c, self.r, self.t0, self.u_d, v)  # type: ignore[arg-type]
        return b1(q, Z, c, self.r, self.t1, self.u_d, self.k1, l1, v)  # type: ignore[arg-type]

    def evaluate(self, q: Vec, Z: Vec, p: Vec | None = None, v: Vec = (0.0, 0.0)
                 ) -> dict[tuple[int, int], tuple[float, float, float]]:
        """``(B, L_f B, L_g B)`` for every ``l`` in ``{0,1} x {-1,1}``, each computed once
        (B0 does not depend on l1); ``p``, ``v`` as in :meth:`value`."""
        c = self.p if p is None else p
        b = b0(q, Z, c, self.r, self.t0, self.u_d, v)  # type: ignore[arg-type]
        out = {(0, -1): b, (0, 1): b}
        for l1 in (-1, 1):
            out[(1, l1)] = b1(q, Z, c, self.r, self.t1, self.u_d, self.k1, l1, v)  # type: ignore[arg-type]
        return out

    def all_values(self, q: Vec, Z: Vec) -> dict[tuple[int, int], float]:
        """``B(l)`` for every ``l`` in ``{0,1} x {-1,1}``."""
        return {k: v[0] for k, v in self.evaluate(q, Z).items()}

    def jump(self, q: Vec, Z: Vec, l0: int, l1: int,
             values: dict[tuple[int, int], float] | None = None) -> tuple[int, int] | None:
        """The jump map: ``None`` in the flow set; in the jump set (5.28)
        ``M - B(l) <= -delta`` the new ``l`` in ``argmin_l B(l)`` (4.17).  ``values`` are
        the ``B(l)`` at ``(q, Z)`` if already computed.

        Ties in the argmin keep the current ``l1`` if it is among the minimisers, else take
        ``l1 = +1``; between ``l0`` values the lower ``B`` wins, ``l0 = 0`` on a tie.
        """
        vals = self.all_values(q, Z) if values is None else values
        M = min(vals.values())
        if M - vals[(l0, l1)] > -self.delta:  # type: ignore[operator]
            return None
        best = [k for k, v in vals.items() if v == M]
        for k in ((0, l1), (1, l1), (0, 1), (1, 1), (0, -1), (1, -1)):
            if k in best:
                return k
        return best[0]  # pragma: no cover - the loop covers every key


def modified_obstacle(p: Vec, N: Vec, sigma: float, l: int) -> Vec:
    """(4.48) ``p_m(l) = p_obs + l sigma N`` (N the path normal)."""
    return (p[0] + l * sigma * N[0], p[1] + l * sigma * N[1])


def modified_delta(r_s: float, sigma: float, t0: float, u_d: float, d_beta: float) -> float:
    """``delta_m = Delta_m/2``, ``Delta_m = sqrt(beta^2 + (2 sigma)^2) - beta``,
    ``beta = d_beta (r_m + t0 u_d)`` (Fig. 5.1; the thesis' ``delta = -Delta/2`` has its sign
    flipped, docs/equations.md §3c)."""
    beta = d_beta * (r_s + sigma + t0 * u_d)
    return 0.5 * (math.sqrt(beta * beta + 4.0 * sigma * sigma) - beta)


def modified_switch(q: Vec, p: Vec, N: Vec, sigma: float, l: int, delta_m: float) -> bool:
    """Jump ``l+ = -l`` when ``|q - p_m(l)| - |q - p_m(-l)| <= -delta_m`` (docs/equations.md
    §3c): the other shift puts the grazing side of the circle clearly nearer the VS."""
    a = modified_obstacle(p, N, sigma, l)
    b = modified_obstacle(p, N, sigma, -l)
    da = math.hypot(q[0] - a[0], q[1] - a[1])
    db = math.hypot(q[0] - b[0], q[1] - b[1])
    return da - db <= -delta_m


def log_barrier(d: float, d_lim: float) -> tuple[float, float]:
    """(4.44, 4.46) ``B(d) = (d - d_lim)^2 ln(d_lim/d)`` for ``0 < d <= d_lim``, else 0, and
    ``dB/dd = (d - d_lim)/d (d_lim - d + 2 d ln(d_lim/d))``.  ``d <= 0`` is undefined."""
    if not d > 0.0:
        raise BarrierError(f"log barrier undefined at d = {d} (the VS reached the obstacle)")
    if d > d_lim:
        return 0.0, 0.0
    lg = math.log(d_lim / d)
    return (d - d_lim) ** 2 * lg, (d - d_lim) / d * (d_lim - d + 2.0 * d * lg)


def potential(q: Vec, goal: Vec, p_m: Vec, r_m: float, d_lim: float) -> float:
    """(5.46) ``P_m = 1/2 |q - goal|^2 + B(d_m(q))`` with ``d_m = |q - p_m| - r_m`` (4.49)."""
    dx, dy = q[0] - goal[0], q[1] - goal[1]
    d = math.hypot(q[0] - p_m[0], q[1] - p_m[1]) - r_m
    return 0.5 * (dx * dx + dy * dy) + log_barrier(d, d_lim)[0]


def barrier_gradient(q: Vec, p_m: Vec, r_m: float, d_lim: float) -> tuple[Vec, float, float]:
    """The gradient of one obstacle's term ``B(d_m(q))`` of ``P_m``: ``dB/dd (q - p_m)/|q - p_m|``
    (4.47); returns ``(grad, d_m, B)``.  ``d_m <= 0`` raises ``ValueError``."""
    dx, dy = q[0] - p_m[0], q[1] - p_m[1]
    rho = math.hypot(dx, dy)
    d = rho - r_m
    B, dB = log_barrier(d, d_lim)
    return (dB * dx / rho, dB * dy / rho), d, B


def potential_gradient(q: Vec, goal: Vec, p_m: Vec, r_m: float,
                       d_lim: float) -> tuple[Vec, float, float]:
    """``grad P_m = (q - goal) + dB/dd n`` (5.44–5.45, 4.47) with the modified distance
    ``d_m``; returns ``(grad, d_m, B)``.  ``d_m <= 0`` raises ``ValueError``."""
    (gx, gy), d, B = barrier_gradient(q, p_m, r_m, d_lim)
    return ((q[0] - goal[0]) + gx, (q[1] - goal[1]) + gy), d, B


def potential_switch(q: Vec, goal: Vec, p_m: Vec, N: Vec, l: int, mu_P: float) -> bool:
    """Jump ``l+ = -l`` when ``|q| > |p_m|`` and ``l q2 > mu_P |q|`` (docs/equations.md
    §3d; positions from the goal, ``q2`` along the normal ``N``; the thesis' ``> -mu_P |q|``
    would chatter)."""
    qx, qy = q[0] - goal[0], q[1] - goal[1]
    nq = math.hypot(qx, qy)
    npm = math.hypot(p_m[0] - goal[0], p_m[1] - goal[1])
    q2 = N[0] * qx + N[1] * qy
    return nq > npm and l * q2 > mu_P * nq
