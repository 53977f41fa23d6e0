"""LOS course guidance and the cascade backstepping controller (docs/equations.md §4–5; thesis
6.14–6.17, 6.41–6.79), as co-simulation slaves.

LOS (docs/equations.md §4), relative to the VS at ``q`` with unit heading ``Z``:
``[x_e, y_e] = [Z, S Z]^T (p - q)`` (along-track first), ``Z_LOS = [Delta, -y_e]/sqrt(...)``,
``Z_d = [Z, S Z] Z_LOS``, ``chi_d = atan2(Z_d2, Z_d1) = psi_Z + atan2(-y_e, Delta)``.

Its rates are computed analytically from the known rates, with ``e = p - q``,
``Z_dot = S Z omega``, ``(S Z)_dot = -Z omega``::

    y_e_dot  = (S Z)^T e_dot - omega x_e
    y_e_ddot = (S Z)^T e_ddot - 2 omega Z^T e_dot - omega_dot x_e - omega^2 y_e
    chi_d_dot  = omega - Delta y_e_dot / (Delta^2 + y_e^2)
    chi_d_ddot = omega_dot - Delta y_e_ddot / D + 2 Delta y_e y_e_dot^2 / D^2,  D = Delta^2 + y_e^2

with ``p_dot = R(psi) [u, v]`` and ``p_ddot = R(psi) ([u_dot, v_dot] + r S [u, v])``.  Two
signals are not known at the instant and are chosen so (the documented smoothing):

* the OS acceleration ``[u_dot, v_dot]`` is the mean over the last communication step, the
  backward difference of ``[u, v]`` (zero at t0): it depends on the force being computed now,
  and the plant is smooth, so the last step's value is the best causal one;
* ``omega_dot = 0``: the VS heading rate is held over each step (zero-order hold), so its
  derivative is a train of impulses; dropping them keeps ``chi_d_ddot`` bounded — a backward
  difference of ``chi_d`` instead gives the 1e8–1e9 N·m single-sample spikes
  (docs/equations.md §5).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from cosim.errors import UserError
from cosim.params import check
from cosim.slave import Ports, PythonSlave
from guidance import native
from guidance.params import TrackingParams

TWO_PI = 2.0 * math.pi


def los(p: Sequence[float], p_dot: Sequence[float], p_ddot: Sequence[float],
        q: Sequence[float], q_dot: Sequence[float], q_ddot: Sequence[float],
        Z: Sequence[float], omega: float, Delta: float,
        omega_dot: float = 0.0) -> tuple[float, float, float, float, float]:
    """``(x_e, y_e, chi_d, chi_d_dot, chi_d_ddot)`` of (6.14–6.17) and their rates (module
    docstring)."""
    Zx, Zy = Z[0], Z[1]
    SZx, SZy = -Zy, Zx
    ex, ey = p[0] - q[0], p[1] - q[1]
    edx, edy = p_dot[0] - q_dot[0], p_dot[1] - q_dot[1]
    eddx, eddy = p_ddot[0] - q_ddot[0], p_ddot[1] - q_ddot[1]
    x_e = Zx * ex + Zy * ey
    y_e = SZx * ex + SZy * ey
    Ze_d = Zx * edx + Zy * edy
    y_e_dot = SZx * edx + SZy * edy - omega * x_e
    y_e_ddot = (SZx * eddx + SZy * eddy - 2.0 * omega * Ze_d - omega_dot * x_e
                - omega * omega * y_e)
    D = Delta * Delta + y_e * y_e
    chi_d = math.remainder(math.atan2(Zy, Zx) + math.atan2(-y_e, Delta), TWO_PI)
    chi_d_dot = omega - Delta * y_e_dot / D
    chi_d_ddot = omega_dot - Delta * y_e_ddot / D + 2.0 * Delta * y_e * y_e_dot * y_e_dot / (D * D)
    return x_e, y_e, chi_d, chi_d_dot, chi_d_ddot


def los_vectors(y_e: float, Z: Sequence[float], Delta: float
                ) -> tuple[tuple[float, float], tuple[float, float]]:
    """``Z_LOS = [Delta, -y_e]/sqrt(Delta^2 + y_e^2)`` (6.15) and ``Z_d = [Z, S Z] Z_LOS``
    (6.16) in {n}."""
    r = math.sqrt(Delta * Delta + y_e * y_e)
    a, b = Delta / r, -y_e / r
    return (a, b), (Z[0] * a - Z[1] * b, Z[1] * a + Z[0] * b)


VS_PORTS = ("vs_x", "vs_y", "vs_Z1", "vs_Z2", "vs_x_dot", "vs_y_dot", "vs_x_ddot", "vs_y_ddot",
            "vs_omega")
VS_UNITS = ("m", "m", "", "", "m/s", "m/s", "m/s2", "m/s2", "rad/s")
OS_PORTS = ("os_x", "os_y", "os_psi", "os_u", "os_v", "os_r")
OS_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")
#: which output of a VS slave / of the ship feeds each port
VS_SOURCES = dict(zip(VS_PORTS, ("x", "y", "Z1", "Z2", "x_dot", "y_dot", "x_ddot", "y_ddot",
                                 "omega")))
OS_SOURCES = dict(zip(OS_PORTS, ("x", "y", "psi", "u", "v", "r")))


LOS_IN = Ports("input", *zip(VS_PORTS + OS_PORTS, VS_UNITS + OS_UNITS))
LOS_OUT = Ports("output", ("x_e", "m"), ("y_e", "m"), ("chi_d", "rad"),
                ("chi_d_dot", "rad/s"), ("chi_d_ddot", "rad/s2"), ("Z_LOS1", "", 1.0),
                ("Z_LOS2", ""), ("Z_d1", "", 1.0), ("Z_d2", ""))


_LOS_READ = LOS_IN.reader("vs_x", "vs_y", "vs_Z1", "vs_Z2", "vs_x_dot", "vs_y_dot",
                          "vs_x_ddot", "vs_y_ddot", "vs_omega", "os_x", "os_y", "os_psi",
                          "os_u", "os_v", "os_r")
_LOS_WRITE = LOS_OUT.writer("x_e", "y_e", "chi_d", "chi_d_dot", "chi_d_ddot", "Z_LOS1",
                            "Z_LOS2", "Z_d1", "Z_d2")
_OS_U, _OS_V = LOS_IN.os_u, LOS_IN.os_v


class LOSGuidance(PythonSlave):
    """LOS course guidance of the OS relative to the VS (docs/equations.md §4), look-ahead ``Delta``
    (``TrackingParams.os_lookahead``).  Direct feedthrough; its one state is the last OS
    velocity."""

    def __init__(self, Delta: float = TrackingParams.os_lookahead, name: str = "los") -> None:
        self.Delta = check(TrackingParams, "os_lookahead", Delta)
        super().__init__(name, LOS_IN.variables() + LOS_OUT.variables())
        #: ``[u, v, have]``: the OS velocity of the last step (``have`` 0 before the first)
        self._prev = [0.0, 0.0, 0.0]
        #: ``[Delta, u_dot, v_dot]``: the look-ahead and the OS acceleration of the last step
        #: (the state the compiled kernel shares, docs/native.md)
        self._st = [self.Delta, 0.0, 0.0]

    def _setup(self, t0: float) -> None:
        self._prev[:] = [0.0, 0.0, 0.0]
        self._st[:] = [self.Delta, 0.0, 0.0]

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The compiled publish when the kernels are on (docs/native.md)."""
        publish, step = super().hot_calls()
        k = native.kernels()
        if k is not None:
            publish = functools.partial(k.los_publish, self._st, self.u, self.y)
            step = functools.partial(k.los_step, self._st, self._prev, self.u)
        return publish, step

    def _publish(self, t: float) -> None:
        (qx, qy, Z1, Z2, qdx, qdy, qddx, qddy, w,
         px, py, psi, su, sv, r) = _LOS_READ(self.u)
        c, s = math.cos(psi), math.sin(psi)
        _, ud, vd = self._st
        ax, ay = ud - r * sv, vd + r * su  # [u_dot, v_dot] + r S [u, v]
        x_e, y_e, chi, chi_dot, chi_ddot = los(
            (px, py), (c * su - s * sv, s * su + c * sv), (c * ax - s * ay, s * ax + c * ay),
            (qx, qy), (qdx, qdy), (qddx, qddy), (Z1, Z2), w, self.Delta)
        (a, b), (zd1, zd2) = los_vectors(y_e, (Z1, Z2), self.Delta)
        _LOS_WRITE(self.y, x_e, y_e, chi, chi_dot, chi_ddot, a, b, zd1, zd2)

    def _do_step(self, t: float, h: float) -> None:
        u = self.u
        su, sv = u[_OS_U], u[_OS_V]
        if self._prev[2]:
            self._st[1] = (su - self._prev[0]) / h
            self._st[2] = (sv - self._prev[1]) / h
        self._prev[:] = [su, sv, 1.0]


# ================================================================================ controller
_T = TrackingParams  # the defaults, written once in guidance.params
_SHIP_M = (_T.ctrl_M11, _T.ctrl_M22, _T.ctrl_M33)
_SHIP_D = (_T.ctrl_D11, _T.ctrl_D22, _T.ctrl_D33)


class GainError(UserError):
    """A controller configuration is invalid; the message names the entry."""


@dataclass(frozen=True)
class ControllerParams:
    """The controller's own knowledge: the control design model ``M nu_dot = tau - D_l nu``
    (6.18) (diagonal ``M``, ``D_l``) and its tuning (docs/equations.md §5, (7.17)–(7.19)).
    Defaults are the thesis ship's; a user with another ship FMU sets them to that ship's.

    ``K1 = T1^-1``, ``K2 = M T2^-1 - D_l`` (checked positive definite), ``K_I`` diagonal.
    """

    M: tuple[float, float, float] = _SHIP_M
    D_l: tuple[float, float, float] = _SHIP_D
    T1: tuple[float, float, float] = (_T.T1_x, _T.T1_y, _T.T1_psi)
    T2: tuple[float, float, float] = (_T.T2_u, _T.T2_v, _T.T2_r)
    K_I: tuple[float, float, float] = (_T.KI_x, _T.KI_y, _T.KI_psi)
    K1: tuple[float, float, float] = field(init=False)
    K2: tuple[float, float, float] = field(init=False)

    def __post_init__(self) -> None:
        for name in ("M", "D_l", "T1", "T2", "K_I"):
            val = getattr(self, name)
            if len(val) != 3:
                raise GainError(f"{name} must have 3 diagonal entries, not {len(val)}")
            for i, x in enumerate(val):
                if not math.isfinite(x):
                    raise GainError(f"{name}[{i + 1}] = {x} is not finite")
            object.__setattr__(self, name, tuple(float(x) for x in val))
        for name, strict in (("M", True), ("T1", True), ("T2", True), ("D_l", False),
                             ("K_I", False)):
            for i, x in enumerate(getattr(self, name)):
                if (x <= 0.0) if strict else (x < 0.0):
                    what = "positive" if strict else "non-negative"
                    raise GainError(f"{name}[{i + 1}] = {x:g} must be {what}")
        object.__setattr__(self, "K1", tuple(1.0 / t for t in self.T1))
        K2 = tuple(m / t - d for m, t, d in zip(self.M, self.T2, self.D_l))
        for i, k in enumerate(K2):
            if not k > 0.0:
                raise GainError(
                    f"K2 = M T2^-1 - D_l is not positive definite: K2[{i + 1},{i + 1}] = "
                    f"M[{i + 1}]/T2[{i + 1}] - D_l[{i + 1}] = {self.M[i]:g}/{self.T2[i]:g} - "
                    f"{self.D_l[i]:g} = {k:g} <= 0 (shorten T2[{i + 1}])")
        object.__setattr__(self, "K2", K2)

    @classmethod
    def from_tracking(cls, p: TrackingParams) -> ControllerParams:
        """The controller's parameters from the typed tracking parameters."""
        return cls(M=(p.ctrl_M11, p.ctrl_M22, p.ctrl_M33),
                   D_l=(p.ctrl_D11, p.ctrl_D22, p.ctrl_D33),
                   T1=(p.T1_x, p.T1_y, p.T1_psi), T2=(p.T2_u, p.T2_v, p.T2_r),
                   K_I=(p.KI_x, p.KI_y, p.KI_psi))


CTRL_IN = OS_PORTS + ("vs_x", "vs_y", "vs_x_dot", "vs_y_dot", "vs_x_ddot", "vs_y_ddot",
                      "x_e", "y_e", "chi_d", "chi_d_dot", "chi_d_ddot")
CTRL_IN_UNITS = OS_UNITS + ("m", "m", "m/s", "m/s", "m/s2", "m/s2", "m", "m", "rad", "rad/s",
                            "rad/s2")
CTRL_OUT = (("X", "N"), ("Y", "N"), ("N", "N.m"), ("z1_x", "m"), ("z1_y", "m"),
            ("z1_psi", "rad"), ("z2_u", "m/s"), ("z2_v", "m/s"), ("z2_r", "rad/s"), ("V2", ""),
            ("eI_x", "m.s"), ("eI_y", "m.s"), ("eI_psi", "rad.s"))
C_IN = Ports("input", *zip(CTRL_IN, CTRL_IN_UNITS))
C_OUT = Ports("output", *CTRL_OUT)
_C_READ = C_IN.reader("os_x", "os_y", "os_psi", "os_u", "os_v", "os_r", "vs_x", "vs_y",
                      "vs_x_dot", "vs_y_dot", "vs_x_ddot", "vs_y_ddot", "chi_d", "chi_d_dot",
                      "chi_d_ddot")
_C_X_E, _C_Y_E, _C_Z1_PSI = C_IN.x_e, C_IN.y_e, C_OUT.z1_psi
_C_WRITE = C_OUT.writer("X", "Y", "N", "z1_x", "z1_y", "z1_psi", "z2_u", "z2_v", "z2_r", "V2",
                        "eI_x", "eI_y", "eI_psi")


class BacksteppingController(PythonSlave):
    """Cascade backstepping with the two-dimensional path variable and integral action
    (docs/equations.md §5; thesis (6.45)–(6.79)), ``psi_d := chi_d``::

        z1p = R2(psi)^T (p - q),  z1psi = wrap(psi - psi_d)
        alpha_p = -K1p z1p + R2^T q_dot,  alpha_psi = -k1psi z1psi + psi_d_dot
        z2 = nu - [alpha_p, alpha_psi]
        alpha_p_dot = K1p (S2(r) z1p - nu_p) + (K1p - S2(r)) R2^T q_dot + R2^T q_ddot
        alpha_psi_dot = -k1psi (r - psi_d_dot) + psi_d_ddot
        tau = -z1 + D_l alpha + M alpha_dot - K2 z2 - K_I e_I,   e_I += [x_e, y_e, z1psi] dt

    ``e_I`` is the sum up to the previous step (rectangle rule, zero at t0).  It publishes
    ``V2 = 1/2 z1^T z1 + 1/2 z2^T M z2`` (6.36) with the errors.
    """

    def __init__(self, params: ControllerParams | None = None, name: str = "ctrl") -> None:
        self.params = params or ControllerParams()
        super().__init__(name, C_IN.variables() + C_OUT.variables())
        self.e_I = [0.0, 0.0, 0.0]

    def _setup(self, t0: float) -> None:
        self.e_I[:] = [0.0, 0.0, 0.0]  # in place: the compiled publish holds this list

    def hot_calls(self) -> tuple[Callable[[float], None] | None, Callable[[float, float], None]]:
        """The compiled publish when the kernels are on (docs/native.md)."""
        publish, step = super().hot_calls()
        k = native.kernels()
        if k is not None:
            P = self.params
            gains = (*P.K1, *P.M, *P.D_l, *P.K2, *P.K_I)
            publish = functools.partial(k.ctrl_publish, gains, self.e_I, self.u, self.y)
            step = functools.partial(k.ctrl_step, self.e_I, self.u, self.y)
        return publish, step

    def _publish(self, t: float) -> None:
        (px, py, psi, u, v, r, qx, qy, qdx, qdy, qddx, qddy,
         chi, chi_dot, chi_ddot) = _C_READ(self.u)
        P = self.params
        k1x, k1y, k1p = P.K1
        m1, m2, m3 = P.M
        d1, d2, d3 = P.D_l
        k21, k22, k23 = P.K2
        ki1, ki2, ki3 = P.K_I
        c, s = math.cos(psi), math.sin(psi)
        ex, ey = px - qx, py - qy
        z1x, z1y = c * ex + s * ey, -s * ex + c * ey  # R2^T (p - q)
        z1p = math.remainder(psi - chi, TWO_PI)
        rqx, rqy = c * qdx + s * qdy, -s * qdx + c * qdy  # R2^T q_dot
        rqax, rqay = c * qddx + s * qddy, -s * qddx + c * qddy  # R2^T q_ddot
        ax, ay = -k1x * z1x + rqx, -k1y * z1y + rqy
        ap = -k1p * z1p + chi_dot
        z2u, z2v, z2r = u - ax, v - ay, r - ap
        # S2(r) z = (-r z_y, r z_x)
        adx = k1x * (-r * z1y - u) + (k1x * rqx + r * rqy) + rqax
        ady = k1y * (r * z1x - v) + (k1y * rqy - r * rqx) + rqay
        adp = -k1p * (r - chi_dot) + chi_ddot
        eI = self.e_I
        _C_WRITE(self.y,
                 -z1x + d1 * ax + m1 * adx - k21 * z2u - ki1 * eI[0],
                 -z1y + d2 * ay + m2 * ady - k22 * z2v - ki2 * eI[1],
                 -z1p + d3 * ap + m3 * adp - k23 * z2r - ki3 * eI[2],
                 z1x, z1y, z1p, z2u, z2v, z2r,
                 0.5 * (z1x * z1x + z1y * z1y + z1p * z1p
                        + m1 * z2u * z2u + m2 * z2v * z2v + m3 * z2r * z2r),
                 eI[0], eI[1], eI[2])

    def _do_step(self, t: float, h: float) -> None:
        eI, ins = self.e_I, self.u
        eI[0] += ins[_C_X_E] * h
        eI[1] += ins[_C_Y_E] * h
        eI[2] += self.y[_C_Z1_PSI] * h
