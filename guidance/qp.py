"""The minimum-intervention safety-filter QP (docs/equations.md §3, thesis 5.1–5.4, 5.22–5.39).

    minimize   1/2 (U - V)^T Q (U - V)
    subject to a_i^T U <= b_i      (one linear CBF constraint per obstacle)
               lo <= U <= hi       (input bounds, optional per component)

Two solvers give the same answer: an **exact fast path** for the problems that arise here
(:func:`solve_1d` for the unicycle's heading rate, :func:`solve_2d` for the particle's
path-variable rates; closed forms and active-set enumeration, no iteration) used by default,
and :class:`CvxpyFilter`, the same problem formulated once with cvxpy parameters (DPP) and
solved by Clarabel: the cross-check and the general path for any dimension.

**Infeasible problems** (the CBF constraints cannot all hold within the bounds) have one
defined fallback in both: the CBF rows become soft, each unit of normalized violation
``v_i = max(0, a_i^T U - b_i)/|a_i|`` costing ``rho = SOFT_WEIGHT * max eig(Q)``:

    minimize 1/2 (U - V)^T Q (U - V) + rho/2 sum_i v_i^2   subject to  lo <= U <= hi,

a strictly convex problem with a unique, well-conditioned answer close to the bounded input of
least squared violation (in 1-D with one row: the bound that violates least, unless moving
towards ``V`` costs less than ``rho`` times the added violation).  The result is flagged
``feasible = False`` (with the largest violation in ``margin``) and published by the virtual
vessels; never a silent zero.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from cosim.errors import RunError

SOFT_WEIGHT = 1e4
_TOL = 1e-10
#: the cvxpy objectives are weighted by each of these in turn until Clarabel converges: a
#: heavier objective makes its absolute gap tolerance bite deeper (less barrier bias)
OBJ_WEIGHTS = (1e2, 1.0, 1e-2)
Row = tuple[float, float]


class SolverError(RunError):
    """The reference solver (cvxpy + Clarabel) gave no answer the safety filter can use."""


@dataclass(frozen=True)
class QPResult:
    """Solution ``u``, whether the CBF rows were feasible, and whether any row is active."""

    u: tuple[float, ...]
    feasible: bool
    active: bool
    margin: float = 0.0  # largest normalized violation of the fallback (0 when feasible)


# ------------------------------------------------------------------------------- 1-D
def solve_1d(V: float, rows: Sequence[Row], lo: float = -math.inf,
             hi: float = math.inf) -> QPResult:
    """Exact solution of ``min (w - V)^2`` s.t. ``a_i w <= b_i``, ``lo <= w <= hi``.

    ``rows`` are ``(a_i, b_i)``.  The feasible set is an interval; the answer is ``V`` clipped
    to it.  Infeasible: the fallback of the module docstring, in closed form.
    """
    L, H = lo, hi
    zero_bad = 0.0
    for a, b in rows:
        if a > 0.0:
            H = min(H, b / a)
        elif a < 0.0:
            L = max(L, b / a)
        elif b < 0.0:
            zero_bad = max(zero_bad, -b)
    tol = _TOL * (1.0 + abs(L) + abs(H))
    if L <= H + tol and zero_bad == 0.0:
        w = V if L <= V <= H else (L if V < L else H)
        w = min(max(w, lo), hi)
        return QPResult((w,), True, w != V)
    return _soft_1d(V, rows, lo, hi)


def _soft_1d(V: float, rows: Sequence[Row], lo: float, hi: float) -> QPResult:
    """The soft fallback in 1-D: minimize ``1/2 (w - V)^2 + rho/2 sum v_i^2`` on
    ``[lo, hi]``, exactly, piece by piece between the rows' breakpoints."""
    rho = SOFT_WEIGHT
    act = [(a / abs(a), b / abs(a)) for a, b in rows if a != 0.0]
    pts = sorted({lo, hi, *(b / a for a, b in act if lo < b / a < hi)})
    best, best_c = None, math.inf

    def cost(w: float) -> float:
        return 0.5 * (w - V) ** 2 + 0.5 * rho * sum(max(0.0, a * w - b) ** 2 for a, b in act)

    for k in range(len(pts) - 1):
        L, H = pts[k], pts[k + 1]
        mid = 0.5 * (L + H) if math.isfinite(L + H) else (H - 1.0 if math.isfinite(H)
                                                          else L + 1.0 if math.isfinite(L)
                                                          else 0.0)
        viol = [(a, b) for a, b in act if a * mid - b > 0.0]
        num = V + rho * sum(a * b for a, b in viol)
        den = 1.0 + rho * sum(a * a for a, _ in viol)
        w = min(max(num / den, L), H)
        c = cost(w)
        if c < best_c:
            best, best_c = w, c
    if best is None:
        best = min(max(V, lo), hi)
    margin = max((a * best - b for a, b in act), default=0.0)
    return QPResult((best,), False, True, max(margin, 0.0))


# ------------------------------------------------------------------------------- 2-D
def solve_2d(V: Sequence[float], Q: Sequence[Sequence[float]], rows: Sequence[tuple[float,
             float, float]], lo: Sequence[float] = (-math.inf, -math.inf),
             hi: Sequence[float] = (math.inf, math.inf)) -> QPResult:
    """Exact solution of the 2-D QP by active-set enumeration.

    ``rows`` are ``(a1, a2, b)``.  The optimum is the Q-projection of ``V`` onto the affine
    hull of its active constraints, so it is among: ``V``, the projections onto each
    constraint line, and the pairwise intersections; the feasible candidate of least cost is
    the optimum.  ``Q`` must be symmetric positive definite.
    """
    cbf = [(float(a1), float(a2), float(b)) for a1, a2, b in rows]
    u, ok = _qp2(V, Q, cbf, lo, hi)
    if ok:
        return QPResult(u, True, u != (float(V[0]), float(V[1])))
    return _soft_2d(V, Q, cbf, lo, hi)


def _soft_2d(V: Sequence[float], Q: Sequence[Sequence[float]],  # noqa: C901 - enumeration
             cbf: list[tuple[float, float, float]], lo: Sequence[float],
             hi: Sequence[float]) -> QPResult:
    """The soft fallback in 2-D, exactly: enumerate which rows are violated and which bounds
    are active; the unique KKT point of the strictly convex problem is among the candidates
    (the candidate of least cost among those that satisfy the bounds)."""
    v1, v2 = float(V[0]), float(V[1])
    q11, q12, q22 = float(Q[0][0]), float(Q[0][1]), float(Q[1][1])
    rho = SOFT_WEIGHT * max(0.5 * (q11 + q22) + math.hypot(0.5 * (q11 - q22), q12), 1e-300)
    act = []
    for a1, a2, b in cbf:
        n = math.hypot(a1, a2)
        if n > 0.0:
            act.append((a1 / n, a2 / n, b / n))

    def cost(x: float, y: float) -> float:
        dx, dy = x - v1, y - v2
        pen = sum(max(0.0, a1 * x + a2 * y - b) ** 2 for a1, a2, b in act)
        return 0.5 * (q11 * dx * dx + 2 * q12 * dx * dy + q22 * dy * dy) + 0.5 * rho * pen

    def inside(x: float, y: float) -> bool:
        e = 1e-12
        return (lo[0] - e * (1 + abs(lo[0])) <= x <= hi[0] + e * (1 + abs(hi[0]))
                and lo[1] - e * (1 + abs(lo[1])) <= y <= hi[1] + e * (1 + abs(hi[1])))

    fixes: list[tuple[float | None, float | None]] = [(None, None)]
    xs = [x for x in (lo[0], hi[0]) if math.isfinite(x)]
    ys = [y for y in (lo[1], hi[1]) if math.isfinite(y)]
    fixes += [(x, None) for x in xs] + [(None, y) for y in ys]
    fixes += [(x, y) for x in xs for y in ys]
    best, best_c = None, math.inf
    m = len(act)
    for mask in range(1 << m):
        sel = [act[i] for i in range(m) if mask >> i & 1]
        h11 = q11 + rho * sum(a1 * a1 for a1, _, _ in sel)
        h12 = q12 + rho * sum(a1 * a2 for a1, a2, _ in sel)
        h22 = q22 + rho * sum(a2 * a2 for _, a2, _ in sel)
        g1 = q11 * v1 + q12 * v2 + rho * sum(a1 * b for a1, _, b in sel)
        g2 = q12 * v1 + q22 * v2 + rho * sum(a2 * b for _, a2, b in sel)
        for fx, fy in fixes:
            if fx is None and fy is None:
                d = h11 * h22 - h12 * h12
                x, y = (h22 * g1 - h12 * g2) / d, (h11 * g2 - h12 * g1) / d
            elif fy is None and fx is not None:
                x, y = fx, (g2 - h12 * fx) / h22
            elif fx is None and fy is not None:
                x, y = (g1 - h12 * fy) / h11, fy
            else:
                x, y = cast(float, fx), cast(float, fy)  # both fixed here
            if not inside(x, y):
                continue
            x = min(max(x, lo[0]), hi[0])
            y = min(max(y, lo[1]), hi[1])
            c = cost(x, y)
            if c < best_c:
                best, best_c = (x, y), c
    assert best is not None
    margin = max((a1 * best[0] + a2 * best[1] - b for a1, a2, b in act), default=0.0)
    return QPResult(best, False, True, max(margin, 0.0))


def _qp2(V: Sequence[float], Q: Sequence[Sequence[float]],  # noqa: C901 - active sets
         cbf: list[tuple[float, float, float]], lo: Sequence[float],
         hi: Sequence[float]) -> tuple[tuple[float, float], bool]:
    v1, v2 = float(V[0]), float(V[1])
    q11, q12, q22 = float(Q[0][0]), float(Q[0][1]), float(Q[1][1])
    det = q11 * q22 - q12 * q12
    i11, i12, i22 = q22 / det, -q12 / det, q11 / det  # Q^-1
    rows = list(cbf)
    for k, (l_, h_) in enumerate(zip(lo, hi)):
        if math.isfinite(h_):
            rows.append((1.0, 0.0, h_) if k == 0 else (0.0, 1.0, h_))
        if math.isfinite(l_):
            rows.append((-1.0, 0.0, -l_) if k == 0 else (0.0, -1.0, -l_))
    scale = [1.0 + abs(b) for _, _, b in rows]

    def feasible(x: float, y: float) -> bool:
        for (a1, a2, b), s in zip(rows, scale):
            if a1 * x + a2 * y - b > _TOL * s * (1.0 + abs(x) + abs(y)):
                return False
        return True

    for a1, a2, b in rows:
        if a1 == 0.0 and a2 == 0.0 and b < 0.0:
            return (v1, v2), False
    if feasible(v1, v2):
        return (v1, v2), True
    best, best_cost = None, math.inf

    def consider(x: float, y: float) -> None:
        nonlocal best, best_cost
        if feasible(x, y):
            dx, dy = x - v1, y - v2
            c = q11 * dx * dx + 2.0 * q12 * dx * dy + q22 * dy * dy
            if c < best_cost:
                best, best_cost = (x, y), c

    for a1, a2, b in rows:
        g1, g2 = i11 * a1 + i12 * a2, i12 * a1 + i22 * a2  # Q^-1 a
        den = a1 * g1 + a2 * g2
        if den > 0.0:
            lam = (a1 * v1 + a2 * v2 - b) / den
            consider(v1 - lam * g1, v2 - lam * g2)
    n = len(rows)
    for i in range(n):
        a1, a2, b = rows[i]
        for j in range(i + 1, n):
            c1, c2, d = rows[j]
            dt = a1 * c2 - a2 * c1
            if abs(dt) > 1e-14 * (abs(a1 * c2) + abs(a2 * c1)) and dt != 0.0:
                consider((b * c2 - a2 * d) / dt, (a1 * d - b * c1) / dt)
    if best is None:
        return (v1, v2), False
    return best, True


# ------------------------------------------------------------------------------- cvxpy
class CvxpyFilter:
    """The QP for ``n`` inputs and ``m`` CBF rows formulated once with cvxpy parameters (DPP)
    and solved with Clarabel; the same fallback as the fast path.  ``lo``/``hi`` are fixed
    per filter (``±inf`` for none)."""

    def __init__(self, n: int, m: int, Q: np.ndarray | Sequence[Sequence[float]],
                 lo: Sequence[float] | None = None,
                 hi: Sequence[float] | None = None, tol: float = 1e-10) -> None:
        import cvxpy as cp

        self.cp = cp
        self.n, self.m = n, m
        self.Q = np.asarray(Q, dtype=float)
        self.lo = np.full(n, -np.inf) if lo is None else np.asarray(lo, dtype=float)
        self.hi = np.full(n, np.inf) if hi is None else np.asarray(hi, dtype=float)
        self.tol = tol
        # the problem is solved in z = u / s with s set per solve so that the numbers are of
        # order one: Clarabel's tolerances act on the objective, which scales with s^2
        self.u = cp.Variable(n)
        self.V = cp.Parameter(n)
        self.A = cp.Parameter((m, n))
        self.b = cp.Parameter(m)
        self.lo_p = cp.Parameter(n)
        self.hi_p = cp.Parameter(n)
        L = np.linalg.cholesky(self.Q)
        bounds = self._bounds(self.u)
        self.L = L
        self.k = cp.Parameter(nonneg=True)
        self.Lk = cp.Parameter((n, n))  # sqrt(k/2) L^T, so the objective is k/2 |L^T (u - V)|^2
        self.c = cp.Parameter(n)  # sqrt(k/2) L^T V
        self.qp = cp.Problem(cp.Minimize(cp.sum_squares(self.Lk @ self.u - self.c)),
                             [self.A @ self.u <= self.b, *bounds])
        assert self.qp.is_dpp()
        # the soft fallback: normalized rows, squared violations weighted by rho
        self.sv = cp.Variable(m)
        self.An = cp.Parameter((m, n))
        self.bnp = cp.Parameter(m)
        rho = SOFT_WEIGHT * float(np.max(np.linalg.eigvalsh(self.Q)))
        self.soft = cp.Problem(
            cp.Minimize(cp.sum_squares(self.Lk @ self.u - self.c)
                        + 0.5 * rho * self.k * cp.sum_squares(self.sv)),
            [self.An @ self.u - self.bnp <= self.sv, self.sv >= 0, *bounds])
        assert self.soft.is_dpp()

    def _bounds(self, u: Any) -> list[Any]:
        out = []
        for k in range(self.n):
            if np.isfinite(self.hi[k]):
                out.append(u[k] <= self.hi_p[k])
            if np.isfinite(self.lo[k]):
                out.append(u[k] >= self.lo_p[k])
        return out

    def _solve(self, prob: object, feasible: bool = False) -> str:
        """Solve ``prob`` with Clarabel, trying the objective weights of
        :data:`OBJ_WEIGHTS` until one is optimal (or, for a problem that can be infeasible,
        proven infeasible).  ``feasible``: the problem always has a solution (the soft
        fallback, its slack unbounded), so an "infeasible" answer is the solver's numerical
        failure on the tight infeasibility tolerances; it is retried with the next weight
        and then with Clarabel's default infeasibility tolerances."""
        cp, t = self.cp, self.tol
        status = "not solved"
        tries: list[tuple[float, float | None]] = [(k, t) for k in OBJ_WEIGHTS]
        if feasible:
            tries += [(k, None) for k in OBJ_WEIGHTS]
        for k, infeas in tries:
            self.k.value = k
            self.Lk.value = math.sqrt(0.5 * k) * self.L.T
            self.c.value = self.Lk.value @ self.V.value
            opts = {"tol_gap_abs": t, "tol_gap_rel": t, "tol_feas": t, "max_iter": 500}
            if infeas is not None:
                opts |= {"tol_infeas_abs": infeas, "tol_infeas_rel": infeas}
            try:
                with warnings.catch_warnings():  # an inaccurate try is retried, not reported
                    warnings.simplefilter("ignore", UserWarning)
                    prob.solve(solver=cp.CLARABEL, **opts)  # type: ignore[attr-defined]
            except cp.error.SolverError:
                continue
            status = prob.status  # type: ignore[attr-defined]
            if status == cp.OPTIMAL or (status == cp.INFEASIBLE and not feasible):
                break
        return status

    def solve(self, V: Sequence[float], A: Sequence[Sequence[float]],
              b: Sequence[float]) -> QPResult:
        """Solve for nominal ``V`` and rows ``A u <= b``."""
        cp = self.cp
        Vn = np.asarray(V, dtype=float)
        An = np.asarray(A, dtype=float).reshape(self.m, self.n)
        bn = np.asarray(b, dtype=float)
        norms = np.linalg.norm(An, axis=1)
        cand = [np.abs(Vn), np.abs(self.lo[np.isfinite(self.lo)]),
                np.abs(self.hi[np.isfinite(self.hi)]),
                np.abs(bn[norms > 0] / norms[norms > 0])]
        s = max([float(np.max(c)) for c in cand if c.size] + [1e-12])
        self.V.value = Vn / s
        self.A.value = An
        self.b.value = bn / s
        self.lo_p.value = np.where(np.isfinite(self.lo), self.lo / s, 0.0)
        self.hi_p.value = np.where(np.isfinite(self.hi), self.hi / s, 0.0)
        st = self._solve(self.qp)
        if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            sol = tuple(float(x) * s for x in np.asarray(self.u.value))
            act = bool(np.max(np.abs(np.asarray(sol) - Vn)) > 1e-9 * s)
            return QPResult(sol, True, act)
        if st not in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            raise SolverError(f"Clarabel returned status {st!r} for the safety-filter QP")
        ok = norms > 0
        if not ok.all():
            raise SolverError("safety-filter QP: a constraint row with a = 0 and b < 0 "
                               "cannot be relaxed")
        self.An.value = An / norms[:, None]
        self.bnp.value = bn / norms / s
        st = self._solve(self.soft, feasible=True)
        if st not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise SolverError(f"Clarabel returned status {st!r} for the soft fallback QP")
        u = np.asarray(self.u.value, dtype=float) * s
        t = max(0.0, float(np.max(self.An.value @ u - bn / norms)))
        return QPResult(tuple(float(x) for x in u), False, True, t)
