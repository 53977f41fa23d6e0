"""A bound on the own ship's tracking error ``|p - q|`` for ``os_margin = auto``
(docs/equations.md §12b).

The backstepping controller (docs/equations.md §5) knows only the design model
``M nu_dot = tau - D_l nu``; the plant adds the current, quadratic damping and Coriolis
forces, the *unmodelled force* ``w``.  With the design model's ``M`` and ``D_l`` equal to the
plant's, the errors ``z1 = R(psi)^T (p - q)``, ``z2 = nu_p - alpha_p`` and the cross-track
integral obey, exactly in continuous time,

    z1' = -K1 z1 - S(r) z1 + z2
    z2' = -M^-1 z1 - T2^-1 z2 - M^-1 K_I e + M^-1 w
    e'  = R(beta) z1                 (beta = psi - psi_Z: heading against the VS frame)

a linear system whose matrix depends on ``r`` and ``beta`` only.  Over an *envelope* of the
motion (a box of ``u, v, r`` and ``|beta|``) :func:`disturbance_bound` bounds ``|w|`` per axis
from the plant's equations (docs/equations.md §1), and :func:`tracking_bound` finds an
ellipsoid that every vertex of the envelope leaves invariant under that disturbance
(``V = x^T Q^-1 x``, ``V' <= -alpha (V - 1)``: linear matrix inequalities solved by Clarabel
through cvxpy); the largest ``|z1| = |p - q|`` on it is the bound.  It holds as long as the
run stays in the envelope, which :func:`premise` checks afterwards on the recorded rows.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Envelope:
    """The motion the bound assumes: ``u`` in ``[u_lo, u_hi]`` m/s, ``|v| <= v_max`` m/s,
    ``|r| <= r_max`` rad/s, ``|psi - psi_Z| <= beta_max`` rad, and the ship starting on the
    VS with its velocity (``z1 = z2 = 0``)."""

    u_lo: float
    u_hi: float
    v_max: float
    r_max: float
    beta_max: float


def envelope_for(u_d: float) -> Envelope:
    """The envelope ``os_margin = auto`` assumes for a VS speed ``u_d``: the thesis cases
    that a ship can follow stay inside it with room (docs/equations.md §12b gives what they
    reach)."""
    return Envelope(u_lo=-0.5, u_hi=u_d + 0.8, v_max=0.6, r_max=math.radians(3.0),
                    beta_max=math.radians(25.0))


def disturbance_bound(p: Mapping[str, float], current: float, env: Envelope
                      ) -> tuple[float, float]:
    """Upper bounds [N] of the surge and sway unmodelled force ``w = M nu_dot_plant - tau +
    D_l nu`` over the envelope and a current of ``current`` m/s from any direction: each term
    of the plant's equations (docs/equations.md §1) bounded by the triangle inequality."""
    m, a11, a22 = p["m"], p["a11"], p["a22"]
    d11, d22, d11q, d22q = p["d11"], p["d22"], p["d11q"], p["d22q"]
    q = float(p.get("quadratic_damping", 1.0))
    c = float(p.get("coriolis", 1.0))
    uc, U = current, max(abs(env.u_lo), abs(env.u_hi))
    V, R = env.v_max, env.r_max
    # w_X = d11 u_c - d11q |u_r| u_r + m v r + a22 v_r r + a11 U_c r sin(beta_c - psi)
    wx = d11 * uc + q * d11q * (U + uc) ** 2 + c * (m * V * R + a22 * (V + uc) * R) + a11 * uc * R
    # w_Y = d22 v_c - d22q |v_r| v_r - m u r - a11 u_r r - a22 U_c r cos(beta_c - psi)
    wy = d22 * uc + q * d22q * (V + uc) ** 2 + c * (m * U * R + a11 * (U + uc) * R) + a22 * uc * R
    return wx, wy


def unmodelled_force(s: Sequence[float], tau: Sequence[float], p: Mapping[str, float]
                     ) -> tuple[float, float]:
    """The surge and sway unmodelled force [N] of the plant at state ``s`` with input ``tau``
    (the oracle plant's ``nu_dot``; for tests of :func:`disturbance_bound`)."""
    from fmus import model, oracle

    d = oracle.derivatives(s, tau, p)
    full = model.defaults() | dict(p)
    return ((full["m"] + full["a11"]) * d[3] - tau[0] + full["d11"] * s[3],
            (full["m"] + full["a22"]) * d[4] - tau[1] + full["d22"] * s[4])


def error_matrices(M: Sequence[float], T1: Sequence[float], T2: Sequence[float],
                   KI: Sequence[float], r: float, cos_b: float, sin_b: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the surge/sway error system above at yaw rate ``r`` and
    ``(cos beta, sin beta)``; the states are ``z1 (2), z2 (2)`` and, per axis with an integral
    gain, ``eta = K_I e / M`` (scaled so that all are of order one); the inputs are
    ``w / M`` per axis."""
    axes = [i for i in (0, 1) if KI[i] > 0]
    n = 4 + len(axes)
    A = np.zeros((n, n))
    A[0:2, 0:2] = [[-1 / T1[0], r], [-r, -1 / T1[1]]]  # -K1 z1 - S(r) z1
    A[0:2, 2:4] = np.eye(2)
    for i in (0, 1):
        A[2 + i, i] = -1.0 / M[i]
        A[2 + i, 2 + i] = -1.0 / T2[i]
    rot = np.array([[cos_b, -sin_b], [sin_b, cos_b]])
    for k, i in enumerate(axes):
        A[2 + i, 4 + k] = -1.0
        A[4 + k, 0:2] = KI[i] / M[i] * rot[i]
    B = np.zeros((n, 2))
    B[2, 0] = B[3, 1] = 1.0
    return A, B


def tracking_bound(M: Sequence[float], T1: Sequence[float], T2: Sequence[float],
                   KI: Sequence[float], w: Sequence[float], env: Envelope,
                   alphas: Sequence[float] | None = None) -> float:
    """The least ``sup |z1| = sup |p - q|`` [m] this invariant-ellipsoid test proves for
    ``|w_i| <= w[i]`` over the envelope, the ship starting on the VS with its velocity (the
    LMIs of the module's docstring at every vertex ``r = +-r_max``, ``beta`` in a box around
    its arc; a line search over the decay rate ``alpha``).  ``inf`` when none is found."""
    import cvxpy as cp

    a = np.array([w[0] / M[0], w[1] / M[1]])
    if not np.any(a > 0):
        return 0.0
    W = np.diag(np.maximum(a, 1e-300))
    cb, sb = math.cos(env.beta_max), math.sin(env.beta_max)
    vertices = [error_matrices(M, T1, T2, KI, r, c, s)
                for r in (-env.r_max, env.r_max) for c in (cb, 1.0) for s in (-sb, sb)]
    n = vertices[0][0].shape[0]
    # states scaled by their steady response to the largest disturbance (r = beta = 0):
    # the solver then sees numbers of order one (z1 in tens of metres, eta in 1e-1 m/s2)
    A0, B0 = error_matrices(M, T1, T2, KI, 0.0, 1.0, 0.0)
    dc = np.abs(np.linalg.solve(A0, -B0 @ W @ np.ones(2)))
    S = np.diag(np.where(dc > 0, dc, 1.0))
    Si = np.diag(1.0 / np.diag(S))
    vertices = [(Si @ A @ S, Si @ B) for A, B in vertices]
    out = S[0:2, 0:2]
    best = math.inf
    rates = alphas if alphas is not None else np.geomspace(1e-4, 0.1, 16)
    for alpha in rates:
        Q = cp.Variable((n, n), symmetric=True)
        mu = cp.Variable(2, nonneg=True)
        t = cp.Variable()
        cons = [Q >> 1e-9 * np.eye(n), out @ Q[0:2, 0:2] @ out << t * np.eye(2),
                cp.sum(mu) == 1]
        for A, B in vertices:
            BW = B @ W
            lmi = cp.bmat([[A @ Q + Q @ A.T + alpha * Q, BW], [BW.T, -alpha * cp.diag(mu)]])
            cons.append((lmi + lmi.T) / 2 << 0)
        prob = cp.Problem(cp.Minimize(t), cons)
        try:
            with warnings.catch_warnings():  # an inaccurate solution is checked below anyway
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            continue
        if prob.status == cp.OPTIMAL and Q.value is not None and mu.value is not None:
            best = min(best, _certified(vertices, W, Q.value, np.asarray(mu.value), alpha,
                                            out))
    return best


def _certified(vertices: list[tuple[np.ndarray, np.ndarray]], W: np.ndarray, Q: np.ndarray,
               mu: np.ndarray, alpha: float, out: np.ndarray) -> float:
    """The bound of a solver's ``Q`` and multipliers ``mu`` checked in floating point, not
    taken from the solver.  With ``L = A Q + Q A^T + alpha Q``, the vertex condition
    ``[L, BW; (BW)^T, -alpha diag(mu)] <= 0`` is (Schur) ``L + BW diag(mu)^-1 (BW)^T / alpha
    <= 0``; ``k Q`` meets it for every vertex once ``L < 0`` and ``k >= lambda_max((-L)^-1/2
    BW diag(mu)^-1 (BW)^T (-L)^-1/2) / alpha``.  Then ``V = x^T (k Q)^-1 x`` obeys
    ``V' <= -alpha (V - sum mu_i (w_i/w_max,i)^2) <= -alpha (V - 1)``, ``V <= 1`` is invariant
    and holds at the start (``x = 0``), and ``|z1| <= sqrt(k lambda_max(Q_z1))`` (``out``:
    the scale of the ``z1`` states)."""
    Q = (Q + Q.T) / 2
    mu = np.maximum(mu, 1e-12)
    if np.linalg.eigvalsh(Q).min() <= 0:
        return math.inf
    k = 0.0
    for A, B in vertices:
        BW = B @ W
        L = A @ Q + Q @ A.T + alpha * Q
        ev, vec = np.linalg.eigh((L + L.T) / 2)
        if ev.max() >= 0:
            return math.inf
        Li = vec @ np.diag(1.0 / np.sqrt(-ev)) @ vec.T
        G = Li @ BW @ np.diag(1.0 / mu) @ BW.T @ Li
        k = max(k, float(np.linalg.eigvalsh((G + G.T) / 2).max()) / alpha)
    k *= 1.0 + 1e-9
    Z = out @ Q[0:2, 0:2] @ out
    return math.sqrt(k * float(np.linalg.eigvalsh((Z + Z.T) / 2).max()))


#: what :func:`premise` reads, by its own names (the caller maps its columns onto them):
#: the own ship's pose and velocity, the VS's position, heading and velocity, and optionally
#: ``saturated`` (an actuator limit cut the force) and ``sf_active`` (the ship filter acted)
PREMISE_SIGNALS = ("os_x", "os_y", "os_psi", "os_u", "os_v", "os_r", "vs_x", "vs_y",
                   "vs_psi", "vs_x_dot", "vs_y_dot")


def premise(df: pd.DataFrame, env: Envelope) -> str:
    """Whether a run stayed where its bound holds: ``held``, or ``left at t = ... s: ...``
    naming the first quantity outside the envelope (``u, v, r, beta``, a saturated force, the
    ship filter acting, a start off the VS).  ``df``: time-indexed, with the columns
    :data:`PREMISE_SIGNALS` (and ``saturated``, ``sf_active`` where recorded)."""
    if not len(df):
        return "held"
    t = df.index.to_numpy()
    f = df.iloc[0]
    c, sn = math.cos(f["os_psi"]), math.sin(f["os_psi"])
    off = math.hypot(f["os_x"] - f["vs_x"], f["os_y"] - f["vs_y"])
    slip = math.hypot(f["os_u"] - (c * f["vs_x_dot"] + sn * f["vs_y_dot"]),
                      f["os_v"] - (-sn * f["vs_x_dot"] + c * f["vs_y_dot"]))
    if off > 1e-6 or slip > 1e-6:
        return (f"left at t = {t[0]:g} s: the ship does not start on the VS with its velocity "
                f"(|p - q| = {off:.3g} m, |nu - R^T q_dot| = {slip:.3g} m/s)")
    beta = np.abs(np.angle(np.exp(1j * (df["os_psi"].to_numpy() - df["vs_psi"].to_numpy()))))
    checks = [
        ("u", df["os_u"].to_numpy(), lambda x: (x < env.u_lo - 1e-9) | (x > env.u_hi + 1e-9),
         f"outside [{env.u_lo:g}, {env.u_hi:.3g}] m/s"),
        ("|v|", np.abs(df["os_v"].to_numpy()), lambda x: x > env.v_max + 1e-9,
         f"above {env.v_max:g} m/s"),
        ("|r|", np.abs(df["os_r"].to_numpy()), lambda x: x > env.r_max + 1e-12,
         f"above {math.degrees(env.r_max):g} deg/s"),
        ("|psi - psi_Z|", beta, lambda x: x > env.beta_max + 1e-12,
         f"above {math.degrees(env.beta_max):g} deg"),
    ]
    for col, what in (("saturated", "an actuator limit cut the force"),
                      ("sf_active", "the ship filter changed the force")):
        if col in df:
            checks.append((what, df[col].fillna(0.0).to_numpy(), lambda x: x != 0.0, ""))
    first: tuple[float, str] | None = None
    for name, x, bad, rule in checks:
        k = np.flatnonzero(bad(x))
        if len(k) and (first is None or t[k[0]] < first[0]):
            v = x[k[0]]
            shown = (f"{math.degrees(v):.3g} deg/s" if name == "|r|" else
                     f"{math.degrees(v):.3g} deg" if name.startswith("|psi") else
                     f"{v:.3g} m/s")
            first = (float(t[k[0]]), f"{name} = {shown} {rule}" if rule else name)
    return "held" if first is None else f"left at t = {first[0]:g} s: {first[1]}"
