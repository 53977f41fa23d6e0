"""Straight path with a two-dimensional path variable (docs/equations.md §2, thesis 3.1–3.6).

``q = L_p (xi1 T + xi2 N) + d1`` with ``T = (d2 - d1)/|d2 - d1|``, ``N = S T`` and
``q_xi = L_p [T N]``.  The thesis fixes ``L_p = 1 m`` (Table 7.1), so ``xi`` is in metres and
``d2`` sets only the direction and the end of the path (along-path distance
``T^T (d2 - d1)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cosim.errors import UserError
from cosim.params import check
from guidance.params import VSParams


@dataclass(frozen=True)
class Path:
    """The straight segment ``d1 -> d2`` with path scale ``L_p`` [m]."""

    d1: tuple[float, float]
    d2: tuple[float, float]
    L_p: float = 1.0
    T: tuple[float, float] = field(init=False)
    N: tuple[float, float] = field(init=False)
    length: float = field(init=False)

    def __post_init__(self) -> None:
        dx, dy = self.d2[0] - self.d1[0], self.d2[1] - self.d1[1]
        n = math.hypot(dx, dy)
        if not n > 0.0:
            raise UserError(f"path start {self.d1} and end {self.d2} coincide")
        check(VSParams, "L_p", self.L_p)
        object.__setattr__(self, "d1", (float(self.d1[0]), float(self.d1[1])))
        object.__setattr__(self, "d2", (float(self.d2[0]), float(self.d2[1])))
        object.__setattr__(self, "T", (dx / n, dy / n))
        object.__setattr__(self, "N", (-dy / n, dx / n))  # N = S T (3.1)
        object.__setattr__(self, "length", n)

    def q(self, xi1: float, xi2: float) -> tuple[float, float]:
        """Position on the path (3.4)."""
        L, (T1, T2), (N1, N2) = self.L_p, self.T, self.N
        return (L * (xi1 * T1 + xi2 * N1) + self.d1[0], L * (xi1 * T2 + xi2 * N2) + self.d1[1])

    def xi(self, q: tuple[float, float]) -> tuple[float, float]:
        """Path variable of a position (the inverse of (3.4))."""
        ex, ey = q[0] - self.d1[0], q[1] - self.d1[1]
        return ((self.T[0] * ex + self.T[1] * ey) / self.L_p,
                (self.N[0] * ex + self.N[1] * ey) / self.L_p)

    def q_dot(self, U1: float, U2: float) -> tuple[float, float]:
        """``q_dot = q_xi U = L_p [T N] U`` (3.6, 5.15)."""
        L, (T1, T2), (N1, N2) = self.L_p, self.T, self.N
        return (L * (T1 * U1 + N1 * U2), L * (T2 * U1 + N2 * U2))

    def along(self, q: tuple[float, float]) -> float:
        """Along-path distance ``T^T (q - d1)`` [m]."""
        return self.T[0] * (q[0] - self.d1[0]) + self.T[1] * (q[1] - self.d1[1])

    def offset(self, q: tuple[float, float]) -> float:
        """Signed offset ``N^T (q - d1)`` from the nominal path [m]."""
        return self.N[0] * (q[0] - self.d1[0]) + self.N[1] * (q[1] - self.d1[1])
