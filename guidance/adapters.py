"""Adapters between the logical ship ports and what a real vessel FMU takes and gives
(``docs/ports.md``, "Allocation and adapters"): each a function and a slave of its own, so
that a plant can be assembled from them, and :class:`~guidance.plant.ShipPlant` uses the same
functions inside its fast path.

* :func:`body_to_ned`: ``[F_north, F_east] = R(psi) [X, Y]``, ``N`` unchanged, and back;
* :class:`VelocityFromPose`: ``[u, v] = R(psi_k)^T (p_k - p_{k-1}) / h``,
  ``r = wrap(psi_k - psi_{k-1}) / h`` for a ship that reports its pose only;
* :class:`LinearAllocation`: ``f = A [X, Y, N]^T + f_0``, a matrix from the port map's
  ``[allocation]`` (a thruster layout, fixed inputs held at their values);
* :class:`AzimuthAllocation`: azimuth thrusters at ``(l_x, l_y)`` with their largest thrust:
  the least-norm thrust vectors that give ``[X, Y, N]`` (pseudo-inverse of the extended
  thrust configuration), or, where that asks more than a thruster has, the force nearest
  ``[X, Y, N]`` within the limits (projected gradient on the thrust discs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cosim.errors import UserError
from cosim.slave import PythonSlave, Variable


def body_to_ned(X: float, Y: float, psi: float) -> tuple[float, float]:
    """The body-frame force ``(X, Y)`` in {n}: ``R(psi) [X, Y]``."""
    c, s = math.cos(psi), math.sin(psi)
    return c * X - s * Y, s * X + c * Y


def ned_to_body(Fn: float, Fe: float, psi: float) -> tuple[float, float]:
    """The {n} vector ``(F_north, F_east)`` in {b}: ``R(psi)^T [F_north, F_east]``."""
    c, s = math.cos(psi), math.sin(psi)
    return c * Fn + s * Fe, -s * Fn + c * Fe


def velocity_from_pose(prev: tuple[float, float, float], now: tuple[float, float, float],
                       h: float) -> tuple[float, float, float]:
    """``(u, v, r)`` from two poses ``(x, y, psi)`` ``h`` apart: the backward difference
    rotated into {b} at the newer heading."""
    (px, py, ppsi), (x, y, psi) = prev, now
    u, v = ned_to_body((x - px) / h, (y - py) / h, psi)
    return u, v, math.remainder(psi - ppsi, 2.0 * math.pi) / h


class BodyToNED(PythonSlave):
    """Inputs ``X, Y, N, psi``; outputs ``F_north, F_east, N_out`` (direct feedthrough)."""

    def __init__(self, name: str = "body_to_ned") -> None:
        super().__init__(name, [Variable(k, "input", u, 0.0) for k, u in
                                (("X", "N"), ("Y", "N"), ("N", "N.m"), ("psi", "rad"))]
                         + [Variable(k, "output", u, 0.0) for k, u in
                            (("F_north", "N"), ("F_east", "N"), ("N_out", "N.m"))])

    def _publish(self, t: float) -> None:
        X, Y, N, psi = self.u
        self.y[0], self.y[1] = body_to_ned(X, Y, psi)
        self.y[2] = N

    def _do_step(self, t: float, h: float) -> None:
        self._publish(t + h)


class VelocityFromPose(PythonSlave):
    """Inputs ``x, y, psi`` (the pose a ship reports); outputs ``u, v, r``, the backward
    difference over the last step (``initial`` until the first step)."""

    feedthrough = False

    def __init__(self, name: str = "velocity_from_pose",
                 initial: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__(name, [Variable(k, "input", u, 0.0) for k, u in
                                (("x", "m"), ("y", "m"), ("psi", "rad"))]
                         + [Variable(k, "output", u, v) for (k, u), v in
                            zip((("u", "m/s"), ("v", "m/s"), ("r", "rad/s")), initial)])
        self._prev: tuple[float, float, float] | None = None

    def _do_step(self, t: float, h: float) -> None:
        now = (self.u[0], self.u[1], self.u[2])
        if self._prev is not None:
            self.y[:] = velocity_from_pose(self._prev, now, h)
        self._prev = now


class LinearAllocation(PythonSlave):
    """``f = A [X, Y, N] + f0``: inputs ``X, Y, N``; outputs one per row of ``A``, named
    ``names`` (direct feedthrough)."""

    def __init__(self, names: Sequence[str], matrix: Sequence[Sequence[float]],
                 fixed: Sequence[float] | None = None, name: str = "allocation") -> None:
        A = np.asarray(matrix, dtype=float)
        if A.ndim != 2 or A.shape != (len(names), 3):
            raise UserError(f"allocation matrix must be {len(names)} x 3 (one row per "
                             f"output: X, Y, N), not {A.shape}")
        self.A = A
        self.f0 = np.zeros(len(names)) if fixed is None else np.asarray(fixed, dtype=float)
        super().__init__(name, [Variable(k, "input", u, 0.0) for k, u in
                                (("X", "N"), ("Y", "N"), ("N", "N.m"))]
                         + [Variable(n, "output", "", 0.0) for n in names])

    def _publish(self, t: float) -> None:
        self.y[:] = (self.A @ np.asarray(self.u) + self.f0).tolist()

    def _do_step(self, t: float, h: float) -> None:
        self._publish(t + h)


def azimuth_configuration(positions: Sequence[tuple[float, float]]) -> np.ndarray:
    """The 3 x 2n matrix ``B`` with ``[X, Y, N] = B f``, ``f = [F_x1, F_y1, F_x2, ...]``
    the thrust vectors in {b} of thrusters at ``(l_x, l_y)``: ``N = l_x F_y - l_y F_x``."""
    B = np.zeros((3, 2 * len(positions)))
    for i, (lx, ly) in enumerate(positions):
        B[:, 2 * i] = (1.0, 0.0, -ly)
        B[:, 2 * i + 1] = (0.0, 1.0, lx)
    return B


def allocate_azimuth(tau: Sequence[float], positions: Sequence[tuple[float, float]],
                     limits: Sequence[float] | None = None,
                     weights: Sequence[float] | None = None, iterations: int = 400
                     ) -> np.ndarray:
    """The thrust vectors ``f`` (``2n``, ``[F_x1, F_y1, ...]``) for ``tau = [X, Y, N]``.

    Without limits, or where it keeps them, the least-norm solution of ``B f = tau`` (the
    pseudo-inverse).  Otherwise the force nearest ``tau`` that the limits allow: the least
    ``|W (B f - tau)|^2`` over ``|f_i| <= limit_i`` (``W = diag(weights)``, by default ``1, 1,
    1/l`` with ``l`` the largest lever arm, so that a moment counts as the force that makes
    it), found by projected gradient steps from the clipped pseudo-inverse (each step
    projects every thrust vector back onto its disc; the best iterate is kept, so the answer
    is never worse than clipping)."""
    B = azimuth_configuration(positions)
    target = np.asarray(tau, dtype=float)
    f = np.linalg.pinv(B) @ target
    if limits is None:
        return f
    lim = np.asarray(limits, dtype=float)
    if (np.hypot(f[0::2], f[1::2]) <= lim).all():
        return f
    lever = max((math.hypot(*p) for p in positions), default=1.0) or 1.0
    w = np.asarray(weights if weights is not None else (1.0, 1.0, 1.0 / lever), dtype=float)
    WB = w[:, None] * B
    wt = w * target
    step = 1.0 / (2.0 * float(np.linalg.eigvalsh(WB.T @ WB).max()))

    def project(g: np.ndarray) -> np.ndarray:
        m = np.hypot(g[0::2], g[1::2])
        k = np.repeat(np.minimum(1.0, lim / np.maximum(m, 1e-300)), 2)
        return g * k

    def cost(g: np.ndarray) -> float:
        r = WB @ g - wt
        return float(r @ r)

    f = project(f)
    best, best_cost = f, cost(f)
    z, prev, t = f.copy(), f, 1.0
    for _ in range(iterations):
        g = project(z - step * 2.0 * (WB.T @ (WB @ z - wt)))
        c = cost(g)
        if c < best_cost:
            best, best_cost = g, c
        t_next = (1.0 + math.sqrt(1.0 + 4.0 * t * t)) / 2.0
        z = g + (t - 1.0) / t_next * (g - prev)
        prev, t = g, t_next
    return best


class AzimuthAllocation(PythonSlave):
    """Inputs ``X, Y, N``; outputs per thruster ``T<i>`` (its thrust, N) and ``alpha<i>``
    (its direction in {b}, rad from forward), :func:`allocate_azimuth` (feedthrough)."""

    def __init__(self, positions: Sequence[tuple[float, float]],
                 limits: Sequence[float] | None = None, name: str = "azimuth") -> None:
        self.positions = [tuple(map(float, p)) for p in positions]
        self.limits = None if limits is None else [float(x) for x in limits]
        outs = []
        for i in range(1, len(positions) + 1):
            outs += [Variable(f"T{i}", "output", "N", 0.0),
                     Variable(f"alpha{i}", "output", "rad", 0.0)]
        super().__init__(name, [Variable(k, "input", u, 0.0) for k, u in
                                (("X", "N"), ("Y", "N"), ("N", "N.m"))] + outs)

    def _publish(self, t: float) -> None:
        f = allocate_azimuth(self.u, self.positions, self.limits)  # type: ignore[arg-type]
        for i in range(len(self.positions)):
            fx, fy = f[2 * i], f[2 * i + 1]
            self.y[2 * i] = math.hypot(fx, fy)
            self.y[2 * i + 1] = math.atan2(fy, fx)

    def _do_step(self, t: float, h: float) -> None:
        self._publish(t + h)
