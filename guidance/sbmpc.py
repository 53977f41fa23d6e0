"""Scenario-based MPC (SB-MPC), the field's baseline collision avoidance, as the built-in
nominal ``sbmpc`` (docs/equations.md §13b; Johansen, Perez, Cristofaro 2016, *Ship collision
avoidance and COLREGS compliance using simulation-based control behavior selection with
predictive hazard assessment*, IEEE T-ITS 17(12)).

Every ``sbmpc_period`` seconds a finite set of *control behaviours* is tried: a course offset
``chi`` from :data:`OFFSETS` added to the VS's LOS course and a speed factor ``P`` from
:data:`SPEEDS` times ``u_d``.  Each behaviour's straight-line motion is predicted over
``sbmpc_horizon`` seconds at steps of ``sbmpc_step``, every target straight ahead at its
measured velocity, and scored by the worst, over targets and predicted instants, of a
collision risk weighted by how soon and how deep, a COLREG-violation penalty and a
transitional penalty, plus the cost of deviating from the path's course and speed and of
changing the last decision.  The least-cost behaviour is commanded and held until the next
re-plan.  Its parameters are the typed ``sbmpc_*`` columns (:class:`SBMPCParams`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cosim.params import param
from guidance.plugin import CaseParams, Command, Nominal, Situation

#: course offsets [deg] of the behaviours (the paper's, -90 to +90 in 15 degree steps)
OFFSETS = tuple(float(d) for d in range(-90, 91, 15))
#: speed factors of the behaviours: nominal, half, stop (times u_d; the VS's least speed
#: bounds the prediction from below)
SPEEDS = (1.0, 0.5, 0.0)
#: the encounter classes whose target must not be passed by a turn to port (rules 14, 15)
GIVE_WAY = ("head_on", "crossing_give_way")


@dataclass(frozen=True)
class SBMPCParams:
    """SB-MPC's tuning (docs/equations.md §13b); each field is a scenario column."""

    sbmpc_period: float = param(5.0, "s", "SB-MPC: time between re-plans", gt=0)
    sbmpc_horizon: float = param(600.0, "s", "SB-MPC: prediction horizon", gt=0)
    sbmpc_step: float = param(10.0, "s", "SB-MPC: prediction step", gt=0)
    sbmpc_margin: float = param(50.0, "m", "SB-MPC: d_safe = a target's safety radius + "
                                "this", ge=0)
    sbmpc_d_close: float = param(2000.0, "m", "SB-MPC: distance within which the COLREG "
                                 "and transitional penalties apply", gt=0)
    sbmpc_k_coll: float = param(2.0, "s2/m2", "SB-MPC: collision cost per squared relative "
                                "speed, K_coll", gt=0)
    sbmpc_p: float = param(0.5, "", "SB-MPC: exponent of the time weight 1/t^p", ge=0)
    sbmpc_q: float = param(4.0, "", "SB-MPC: exponent of the depth weight (d_safe/d)^q",
                           ge=1)
    sbmpc_kappa: float = param(3.0, "", "SB-MPC: COLREG-violation penalty kappa", ge=0)
    sbmpc_lambda: float = param(1.0, "", "SB-MPC: transitional penalty lambda", ge=0)
    sbmpc_k_p: float = param(2.5, "", "SB-MPC: cost of a full stop, k_P (1 - P)", ge=0)
    sbmpc_k_chi: float = param(1.3, "1/rad2", "SB-MPC: cost of a starboard offset, k_chi "
                               "chi^2", ge=0)
    sbmpc_k_chi_port: float = param(1.6, "1/rad2", "SB-MPC: cost of a port offset", ge=0)
    sbmpc_k_dp: float = param(0.5, "", "SB-MPC: cost of changing the speed factor, per unit",
                              ge=0)
    sbmpc_k_dchi: float = param(0.9, "1/rad2", "SB-MPC: cost of changing the offset to "
                                "starboard, per rad^2", ge=0)
    sbmpc_k_dchi_port: float = param(1.2, "1/rad2", "SB-MPC: cost of changing the offset to "
                                     "port, per rad^2", ge=0)
    sbmpc_phi_ahead: float = param(68.5, "deg", "SB-MPC: half-width of the sector counted "
                                   "as ahead", gt=0, lt=180)


@dataclass(frozen=True)
class Costs:
    """The parts of each behaviour's cost (one entry per behaviour, in the order of
    :attr:`SBMPC.chi` and :attr:`SBMPC.P`): the hazard ``max_i max_t [C R + kappa mu +
    lambda tau]`` (``tau`` at the closest approach), the deviation ``f`` and the change ``g``;
    ``total`` is their sum."""

    hazard: NDArray[np.float64]
    f: NDArray[np.float64]
    g: NDArray[np.float64]

    @property
    def total(self) -> NDArray[np.float64]:
        return self.hazard + self.f + self.g


class SBMPC(Nominal):
    """SB-MPC (module docstring; docs/equations.md §13b)."""

    name = "sbmpc"
    period = SBMPCParams.sbmpc_period

    def __init__(self, case: CaseParams) -> None:
        super().__init__(case)
        self.p = SBMPCParams(**{k: case[k] for k in SBMPCParams.__dataclass_fields__})
        self.period = self.p.sbmpc_period
        self.u_d, self.u_least = float(case.u_d), float(case.u_least)
        chi, P = np.meshgrid(np.radians(OFFSETS), np.array(SPEEDS))
        self.chi, self.P = chi.ravel(), P.ravel()  #: the behaviours
        n = max(1, math.ceil(self.p.sbmpc_horizon / self.p.sbmpc_step - 1e-9))
        self.t = self.p.sbmpc_step * np.arange(1, n + 1)  #: the predicted instants [s]
        self.reset()

    def reset(self) -> None:
        self.last = (0.0, 1.0)  # (chi, P) of the last decision: straight on at full speed

    def speeds(self) -> NDArray[np.float64]:
        """The speed each behaviour is predicted at: ``max(P u_d, u_least)`` [m/s]."""
        return np.maximum(self.P * self.u_d, self.u_least)

    def costs(self, s: Situation) -> Costs:
        """Every behaviour's cost in situation ``s`` (docs/equations.md §13b)."""
        p = self.p
        course = s.path.los_course + self.chi  # (K,)
        U = self.speeds()
        vx, vy = U * np.cos(course), U * np.sin(course)
        f = (p.sbmpc_k_p * (1.0 - self.P)
             + np.where(self.chi < 0.0, p.sbmpc_k_chi_port, p.sbmpc_k_chi) * self.chi ** 2)
        chi0, P0 = self.last
        dchi = self.chi - chi0
        g = (p.sbmpc_k_dp * np.abs(self.P - P0)
             + np.where(dchi < 0.0, p.sbmpc_k_dchi_port, p.sbmpc_k_dchi) * dchi ** 2)
        # each circle as the barrier keeps the VS out of it (the plain one when unfiltered)
        obs = [(*t.keep_out[:2], t.x_dot, t.y_dot, t.keep_out[2], t.encounter)
               for t in s.targets]
        obs += [(*o.keep_out[:2], 0.0, 0.0, o.keep_out[2], "static") for o in s.static]
        hazard = np.zeros_like(f)
        if obs:
            hazard = self._hazard(s, course, vx, vy, obs)
        return Costs(hazard, f, g)

    def _hazard(self, s: Situation, course: NDArray[np.float64], vx: NDArray[np.float64],
                vy: NDArray[np.float64],
                obs: list[tuple[float, float, float, float, float, str]]
                ) -> NDArray[np.float64]:
        """``max_i (max_t [C_i R_i + kappa mu_i] + lambda tau_i)`` per behaviour."""
        p, t = self.p, self.t
        a = np.array([o[:5] for o in obs])  # (M, 5)
        # relative position target - own at each instant: (K, M, T)
        ex = (a[:, 0] - s.vs.x)[None, :, None] + t * (a[:, 2][None, :, None]
                                                      - vx[:, None, None])
        ey = (a[:, 1] - s.vs.y)[None, :, None] + t * (a[:, 3][None, :, None]
                                                      - vy[:, None, None])
        d = np.hypot(ex, ey)
        d_safe = (a[:, 4] + p.sbmpc_margin)[None, :, None]
        with np.errstate(divide="ignore"):
            depth = np.where(d <= d_safe, (d_safe / np.maximum(d, 1e-9)) ** p.sbmpc_q, 0.0)
        R = depth / t ** p.sbmpc_p
        C = p.sbmpc_k_coll * ((vx[:, None] - a[:, 2][None, :]) ** 2
                              + (vy[:, None] - a[:, 3][None, :]) ** 2)  # (K, M)
        close = d <= p.sbmpc_d_close
        ahead = math.radians(p.sbmpc_phi_ahead)
        # the target's bearing from the own ship relative to the behaviour's course
        beta = np.angle(np.exp(1j * (np.arctan2(ey, ex) - course[:, None, None])))
        starboard_or_ahead = (beta > -ahead) & (beta < math.pi)
        give_way = np.array([o[5] in GIVE_WAY for o in obs])[None, :, None]
        port = (self.chi < 0.0)[:, None, None]
        # still closing at t (the relative motion is a straight line: until its CPA)
        wx, wy = a[:, 2][None, :, None] - vx[:, None, None], a[:, 3][None, :, None] - vy[:, None,
                                                                                         None]
        closing = ex * wx + ey * wy < 0.0
        mu = close & starboard_or_ahead & give_way & port & closing
        # crossing a give-way target's bow: at the predicted closest approach, within
        # d_close, the own ship is ahead of the target's beam (in front of it)
        n = np.argmin(d, axis=2)[:, :, None]  # (K, M, 1): the instant of the CPA
        cx, cy = np.take_along_axis(ex, n, 2), np.take_along_axis(ey, n, 2)
        front = -(cx * a[:, 2][None, :, None] + cy * a[:, 3][None, :, None]) > 0.0
        crossing = np.array([o[5] == "crossing_give_way" for o in obs])[None, :, None]
        tau = (np.take_along_axis(d, n, 2) <= p.sbmpc_d_close) & crossing & front
        cost = (C[:, :, None] * R + p.sbmpc_kappa * mu).max(axis=2) + p.sbmpc_lambda * tau[
            :, :, 0]
        return np.asarray(cost.max(axis=1), dtype=np.float64)

    def command(self, s: Situation) -> Command:
        total = self.costs(s).total
        k = int(np.argmin(total))  # ties: the first, i.e. the largest speed, most to port
        self.last = (float(self.chi[k]), float(self.P[k]))
        return Command(s.path.los_course + float(self.chi[k]), float(self.P[k]) * self.u_d)
