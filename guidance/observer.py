"""Velocity from the pose for a ship that reports its pose only: the port map's
``[observer]`` (docs/ports.md, "Velocity estimated from the pose"; the filter is
docs/equations.md §16).

* ``kind = "backward"`` (the default): the backward difference over the last step,
  :func:`guidance.adapters.velocity_from_pose`;
* ``kind = "kalman"``: a linear Kalman filter per axis of {n} (north, east, heading), each on
  the state (position, rate) with the measured pose as its measurement; the rate is driven by
  white acceleration noise and by the acceleration of a steady body velocity turning with the
  ship (``R(psi) (r x nu)``, kinematics only), and with ``use_design = true`` also by the
  acceleration the port map's ``[design]`` model gives for the force applied over the step
  (``M nu_dot = tau - D nu``, rotated into {n}).  The gains are the steady-state
  ones for the step ``h`` (the discrete Riccati equation, scipy).  The velocity out is the
  filtered rate of {n} rotated into {b} at the measured heading.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from guidance.adapters import body_to_ned, ned_to_body

KINDS = ("backward", "kalman")
#: the standard deviations the filter assumes when the port map gives none: the pose's noise
#: (x, y [m], psi [rad]) and the unmodelled acceleration (surge, sway [m/s^2], yaw [rad/s^2])
POSE_NOISE = (0.01, 0.01, 1e-4)
ACCELERATION_NOISE = (0.02, 0.02, 2e-4)


@dataclass(frozen=True)
class ObserverSpec:
    """What the port map's ``[observer]`` says (the defaults without one; parsed and checked
    by :class:`guidance.ports.PortMap`)."""

    kind: str = "backward"
    pose_noise: tuple[float, float, float] = POSE_NOISE
    acceleration_noise: tuple[float, float, float] = ACCELERATION_NOISE
    use_design: bool = False


def steady_gain(h: float, pose_sd: float, acc_sd: float) -> tuple[float, float]:
    """The steady-state Kalman gain ``(k_p, k_r)`` of the position-rate filter with the step
    ``h``: state ``[p, p_dot]``, ``F = [[1, h], [0, 1]]``, measurement ``p`` with variance
    ``pose_sd^2``, process noise ``acc_sd^2 G G^T`` with ``G = [h^2/2, h]`` (docs/equations.md
    §16)."""
    import numpy as np
    from scipy.linalg import solve_discrete_are

    F = np.array([[1.0, h], [0.0, 1.0]])
    G = np.array([[h * h / 2.0], [h]])
    H = np.array([[1.0, 0.0]])
    Q = acc_sd**2 * (G @ G.T) + 1e-300 * np.eye(2)
    P = solve_discrete_are(F.T, H.T, Q, np.array([[pose_sd**2]]))  # the predicted covariance
    K = P @ H.T / (H @ P @ H.T + pose_sd**2)
    return float(K[0, 0]), float(K[1, 0])


class PoseKalman:
    """The ``kalman`` observer (module docstring): :meth:`reset` at the start pose and
    velocity, then :meth:`update` after each step with the new pose and the force applied
    over it; it returns ``(u, v, r)``."""

    def __init__(self, spec: ObserverSpec, design: Mapping[str, Any] | None = None) -> None:
        self.spec = spec
        d = design or {}
        self.model = ((tuple(d["M"]), tuple(d["D"])) if spec.use_design and "M" in d
                      and "D" in d else None)
        self._h = math.nan
        self._K: list[tuple[float, float]] = []
        self.state = [0.0] * 6  # north, east, heading (unwrapped) and their rates

    def reset(self, pose: Sequence[float], nu: Sequence[float]) -> None:
        x, y, psi = pose
        u, v, r = nu
        self.state = [x, y, psi, *body_to_ned(u, v, psi), r]

    def body_velocity(self, psi: float) -> tuple[float, float, float]:
        """The filtered velocity in {b} at the heading ``psi``."""
        _, _, _, vn, ve, r = self.state
        return (*ned_to_body(vn, ve, psi), r)

    def _acceleration(self, tau: Sequence[float]) -> tuple[float, float, float]:
        """The acceleration in {n} (and of the heading) at the estimate: a steady body
        velocity turning with the ship, ``d/dt (R nu) = R (nu_dot + r x nu)`` with
        ``nu_dot = 0``, or with ``use_design`` the design model's ``nu_dot``."""
        psi = self.state[2]
        u, v, r = self.body_velocity(psi)
        du, dv, dr = 0.0, 0.0, 0.0
        if self.model is not None:
            (M1, M2, M3), (D1, D2, D3) = self.model
            du, dv, dr = (tau[0] - D1 * u) / M1, (tau[1] - D2 * v) / M2, (tau[2] - D3 * r) / M3
        return (*body_to_ned(du - r * v, dv + r * u, psi), dr)

    def update(self, pose: Sequence[float], tau: Sequence[float], h: float
               ) -> tuple[float, float, float]:
        """One predict-correct step over ``h`` with the force ``tau`` applied over it; the
        heading's innovation is wrapped to (-pi, pi]."""
        if h != self._h:
            self._h = h
            sp, sa = self.spec.pose_noise, self.spec.acceleration_noise
            self._K = [steady_gain(h, sp[j], sa[j]) for j in range(3)]
        a = self._acceleration(tau)
        st = self.state
        for j in range(3):
            p = st[j] + h * st[j + 3] + 0.5 * h * h * a[j]
            rate = st[j + 3] + h * a[j]
            e = pose[j] - p
            if j == 2:
                e = math.remainder(e, 2.0 * math.pi)
            kp, kr = self._K[j]
            st[j], st[j + 3] = p + kp * e, rate + kr * e
        return self.body_velocity(pose[2])
