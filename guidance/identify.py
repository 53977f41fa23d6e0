"""Identifying a ship's 3-DOF design model from its motion (docs/equations.md §15): the
velocities and accelerations from recorded signals by a Savitzky–Golay smoothing
differentiator, the stacked least-squares fit of ``M`` (diagonal), linear and quadratic
damping with the Coriolis and Munk terms that share the masses, its standard errors and
condition number, and the fitted model's simulation of a held-out manoeuvre with its NRMSE.

With ``nu = (u, v, r)`` and ``tau = (X, Y, N)`` the model is linear in its parameters
``theta = (m11, m22, m33, d11, d22, d33, d11q, d22q, d33q, bX, bY, bN)``::

    X = m11 u_dot - m22 v r + d11 u + d11q |u| u - bX
    Y = m22 v_dot + m11 u r + d22 v + d22q |v| v - bY
    N = m33 r_dot + (m22 - m11) u v + d33 r + d33q |r| r - bN

``(bX, bY, bN)``: a steady force and moment the ship feels with no command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.signal import savgol_filter

Array = NDArray[np.float64]
#: the parameters of the fit, in order
NAMES = ("m11", "m22", "m33", "d11", "d22", "d33", "d11q", "d22q", "d33q", "bX", "bY", "bN")


def derivative(t: Array, y: Array, window: float = 2.0, order: int = 3) -> tuple[Array, Array]:
    """``(y_smooth, y_dot)`` of a signal sampled at the even times ``t`` by a Savitzky–Golay
    filter over ``window`` seconds (an odd number of samples, at least ``order + 2``)."""
    h = float(t[1] - t[0])
    n = max(order + 2, int(round(window / h)) | 1)
    if n % 2 == 0:
        n += 1
    n = min(n, len(y) - (1 - len(y) % 2))
    return (savgol_filter(y, n, order, mode="interp"),
            savgol_filter(y, n, order, deriv=1, delta=h, mode="interp"))


def body_velocity(t: Array, x: Array, y: Array, psi: Array,
                  window: float = 2.0) -> tuple[Array, Array, Array]:
    """``(u, v, r)`` from the pose alone: the smoothed rates of ``x, y`` rotated into {b},
    and of the unwrapped heading."""
    _, xd = derivative(t, x, window)
    _, yd = derivative(t, y, window)
    _, r = derivative(t, np.unwrap(psi), window)
    c, s = np.cos(psi), np.sin(psi)
    return c * xd + s * yd, -s * xd + c * yd, r


def regressors(u: Array, v: Array, r: Array, ud: Array, vd: Array,
               rd: Array) -> tuple[Array, Array, Array]:
    """The rows of the X, Y and N equations (module docstring), columns :data:`NAMES`."""
    z, one = np.zeros_like(u), -np.ones_like(u)
    ax = np.column_stack([ud, -v * r, z, u, z, z, np.abs(u) * u, z, z, one, z, z])
    ay = np.column_stack([u * r, vd, z, z, v, z, z, np.abs(v) * v, z, z, one, z])
    an = np.column_stack([-u * v, u * v, rd, z, z, r, z, z, np.abs(r) * r, z, z, one])
    return ax, ay, an


@dataclass(frozen=True)
class Fit:
    """A least-squares fit: the parameters (:data:`NAMES`), their standard errors, the
    condition number of the scaled problem, the residuals' RMS per equation and the number
    of samples."""

    theta: dict[str, float]
    stderr: dict[str, float]
    condition: float
    rms: tuple[float, float, float]
    samples: int

    def design(self) -> tuple[list[float], list[float]]:
        """``M`` and the linear ``D`` as ``[design]`` takes them."""
        th = self.theta
        return [th["m11"], th["m22"], th["m33"]], [th["d11"], th["d22"], th["d33"]]


def fit(u: Array, v: Array, r: Array, ud: Array, vd: Array, rd: Array, X: Array, Y: Array,
        N: Array, keep: NDArray[np.bool_] | None = None) -> Fit:
    """The stacked least-squares fit of one record (:func:`solve`); ``keep`` selects the
    samples used."""
    sel: NDArray[np.bool_] = np.ones(len(u), dtype=bool) if keep is None else keep
    blocks = regressors(u[sel], v[sel], r[sel], ud[sel], vd[sel], rd[sel])
    return solve(blocks, (X[sel], Y[sel], N[sel]))


def lowpass(blocks: tuple[Array, Array, Array], rhs: tuple[Array, Array, Array],
            cutoff: float, h: float) -> tuple[tuple[Array, Array, Array],
                                              tuple[Array, Array, Array], NDArray[np.bool_]]:
    """Every regressor column and every force of one record through the same zero-phase
    low-pass filter (a 4th-order Butterworth run forwards and backwards, ``cutoff`` Hz): the
    model is linear in its parameters, so the filtered equations hold with the same
    parameters, and what the ship does faster than its own dynamics (a sea state, an
    allocator's ripple) leaves the regressors.  Returns the filtered rows and the samples
    clear of the filter's start and end transients (``1 / cutoff`` seconds at each end)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, min(cutoff * 2 * h, 0.5), output="sos")
    fb = tuple(sosfiltfilt(sos, b, axis=0) for b in blocks)
    fr = tuple(sosfiltfilt(sos, y) for y in rhs)
    n = len(rhs[0])
    keep = np.ones(n, dtype=bool)
    edge = min(int(math.ceil(1.0 / (cutoff * h))), n // 4)
    keep[:edge] = False
    keep[n - edge:] = False
    return fb, fr, keep


#: the parameters that cannot be negative: masses and damping (a negative one makes the
#: model unstable where the ship is not)
PHYSICAL = frozenset(NAMES[:9])


def solve(blocks: tuple[Array, Array, Array], rhs: tuple[Array, Array, Array]) -> Fit:
    """The stacked least-squares fit (each equation weighted by the inverse of its force's
    RMS, each column scaled to unit norm), masses and damping bounded below by 0
    (:data:`PHYSICAL`, scipy's bounded linear least squares)."""
    from scipy.optimize import lsq_linear

    w = [1.0 / max(float(np.sqrt(np.mean(b * b))), 1e-300) for b in rhs]
    A = np.vstack([a * wi for a, wi in zip(blocks, w)])
    b = np.concatenate([y * wi for y, wi in zip(rhs, w)])
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    As = A / scale
    lo = np.array([0.0 if n in PHYSICAL else -np.inf for n in NAMES])
    sol = lsq_linear(As, b, bounds=(lo, np.inf), method="bvls").x
    theta = sol / scale
    res = b - As @ sol
    dof = max(len(b) - len(theta), 1)
    sigma2 = float(res @ res) / dof
    cov = sigma2 * np.linalg.pinv(As.T @ As)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0)) / scale
    sv = np.linalg.svd(As, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    n = len(rhs[0])
    rms = tuple(float(np.sqrt(np.mean((res[k * n:(k + 1) * n] / w[k]) ** 2))) for k in range(3))
    return Fit(dict(zip(NAMES, map(float, theta))), dict(zip(NAMES, map(float, se))), cond,
               rms, n)  # type: ignore[arg-type]


#: a simulated speed [m/s] or yaw rate [rad/s] beyond this: the model diverges (the
#: integration stops there instead of chasing the blow-up)
DIVERGED = 1e3


def simulate(theta: dict[str, float], t: Array, tau: Array, nu0: Array) -> Array:
    """The fitted model's velocities ``(u, v, r)`` at ``t`` driven by the recorded forces
    ``tau`` (held over each sample interval), from ``nu0``."""
    th = theta
    m11, m22, m33 = th["m11"], th["m22"], th["m33"]

    def f(tt: float, nu: Array) -> Array:
        k = min(int(np.searchsorted(t, tt, side="right")) - 1, len(t) - 1)
        X, Y, N = tau[max(k, 0)]
        u, v, r = nu
        return np.array([
            (X + th["bX"] + m22 * v * r - th["d11"] * u - th["d11q"] * abs(u) * u) / m11,
            (Y + th["bY"] - m11 * u * r - th["d22"] * v - th["d22q"] * abs(v) * v) / m22,
            (N + th["bN"] - (m22 - m11) * u * v - th["d33"] * r - th["d33q"] * abs(r) * r)
            / m33])

    def runaway(tt: float, nu: Array) -> float:  # beyond any ship: the model diverges
        return DIVERGED - float(np.max(np.abs(nu)))

    runaway.terminal = True  # type: ignore[attr-defined]
    h = float(t[1] - t[0])
    sol = solve_ivp(f, (float(t[0]), float(t[-1])), nu0, t_eval=t, max_step=h,
                    rtol=1e-8, atol=1e-10, events=runaway)
    # a model whose motion diverges stops the integration early: the samples it did not
    # reach are nan (a prediction that fails, not a shorter one)
    out = np.full((len(t), 3), np.nan)
    y = np.asarray(sol.y.T, dtype=np.float64)
    out[:len(y)] = y
    return out


def nrmse(measured: Array, predicted: Array) -> float:
    """The RMS error over the measured signal's range (0 for a perfect prediction; inf where
    the prediction failed or the signal never moved)."""
    span = float(np.max(measured) - np.min(measured))
    if span <= 0 or not np.all(np.isfinite(predicted)):
        return math.inf
    return float(np.sqrt(np.mean((measured - predicted) ** 2))) / span
