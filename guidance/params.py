"""The typed parameters of the ship's guidance and control (``cosim.params``): each default,
unit, meaning and range is written here once.  The virtual vessels, the LOS guidance and the
controller check their arguments against these fields; the scenario format reads its columns,
defaults and ranges from them, and the table in ``docs/scenarios.md`` is generated from them.

Equation numbers are the thesis' (``docs/equations.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cosim.params import param
from fmus import model

#: desired VS speed 0.5 u_crit (Table 7.1; docs/equations.md §3)
U_D = 0.5 * model.u_crit()
#: the unicycle's heading-rate limit, 2 deg/s (Table 7.1)
OMEGA_SAT = 2.0 * math.pi / 180.0


@dataclass(frozen=True)
class VSParams:
    """The virtual vessel and its safety filter (docs/equations.md §2–3)."""

    u_d: float = param(U_D, "m/s", "VS speed", default_text="0.5 u_crit = 2.27913", gt=0)
    T_B: float = param(50.0, "s", "CBF time constant, gamma = 1/T_B", gt=0)
    L_p: float = param(1.0, "m", "path scale of (3.4)", gt=0)
    k: float | None = param(None, "m/s", "particle's return gain in -k tanh(xi2)",
                            default_text="0.1 u_d / L_p")
    Q11: float = param(7.0, "", "particle QP weight on U1", gt=0)
    Q22: float = param(1.0, "", "particle QP weight on U2", gt=0)
    omega_sat: float = param(OMEGA_SAT, "rad/s", "unicycle heading-rate limit",
                             default_text="2 pi/180", gt=0)
    k1: float = param(math.pi / 2.5, "rad", "synergistic shift of the critical orientations",
                      default_text="pi/2.5", gt=0, lt=math.pi / 2)
    Delta: float = param(500.0, "m", "VS LOS look-ahead Delta of (5.34)", gt=0,
                         column="vs_lookahead")
    lam: float = param(0.9, "", "regularization of the LOS nominal (5.36)", gt=0, lt=1,
                       column="lambda")
    sigma: float | None = param(None, "m", "modified-obstacle shift and extra radius",
                                default_text="0.4 r_s", gt=0)
    d_beta: float = param(10.0, "", "modified-obstacle switching distance factor", gt=0)
    d_lim: float | None = param(None, "m", "log-barrier activation distance",
                                default_text="2 r_s", gt=0)
    beta_P: float = param(0.001, "", "potential VS switching tuning", gt=0)
    initial_logic: int = param(1, "", "initial l1 (synergistic) or l (modified obstacle, "
                               "potential)", default_text="+1", choices=(-1, 1))
    initial_l0: int = param(0, "", "initial l0 of the synergistic CBF", choices=(0, 1))
    colreg: int | None = param(None, "", "1: head-on and give-way targets start at l = -1 "
                               "and keep it (docs/equations.md §9c); 0: every target starts at "
                               "initial_logic and switches", default_text="1 with targets",
                               choices=(0, 1), kind="int")
    stand_on_range: float = param(2000.0, "m", "range within which a stand-on or overtaken "
                                  "target may be acted on (COLREG nominal and verdicts)", gt=0)
    u_min: float | None = param(None, "m/s", "least speed of the variable-speed unicycle",
                                default_text="0.2 u_d", gt=0)
    a_max: float = param(0.01, "m/s2", "largest speed rate of the variable-speed unicycle",
                         gt=0)
    colreg_range: float = param(3000.0, "m", "COLREG nominal: targets nearer than this are "
                                "considered", gt=0)
    colreg_horizon: float = param(1200.0, "s", "COLREG nominal: how far ahead straight-line "
                                  "relative motion is checked", gt=0)
    colreg_margin: float = param(50.0, "m", "COLREG nominal: clearance kept beyond every "
                                 "(modified) circle", ge=0)


#: the declared defaults as objects, read by the classes that take them (never retyped)
VS_DEFAULTS = VSParams()

_M = (model.MASS + model.A11, model.MASS + model.A22, model.IZ + model.A33)
_D = (model.D11, model.D22, model.D33)


@dataclass(frozen=True)
class TrackingParams:
    """The own ship's LOS guidance and backstepping controller (docs/equations.md §4–5):
    look-ahead, the time constants of (7.17)–(7.19), the integral gains and the design model
    ``M nu_dot = tau - D_l nu`` (6.18), whose defaults are the thesis ship's."""

    os_lookahead: float = param(100.0, "m", "OS LOS look-ahead Delta_LOS", gt=0)
    T1_x: float = param(30.0, "s", "controller time constant T1 (x)", gt=0)
    T1_y: float = param(10.0, "s", "controller time constant T1 (y)", gt=0)
    T1_psi: float = param(15.0, "s", "controller time constant T1 (psi)", gt=0)
    T2_u: float = param(15.0, "s", "controller time constant T2 (u)", gt=0)
    T2_v: float = param(5.0, "s", "controller time constant T2 (v)", gt=0)
    T2_r: float = param(12.0, "s", "controller time constant T2 (r)", gt=0)
    KI_x: float = param(0.0, "N/(m.s)", "integral gain on the along-track error", ge=0)
    KI_y: float = param(500.0, "N/(m.s)", "integral gain on the cross-track error", ge=0)
    KI_psi: float = param(0.0, "N.m/(rad.s)", "integral gain on the heading error", ge=0)
    ctrl_M11: float = param(_M[0], "kg", "controller's design-model mass M11", gt=0)
    ctrl_M22: float = param(_M[1], "kg", "controller's design-model mass M22", gt=0)
    ctrl_M33: float = param(_M[2], "kg.m2", "controller's design-model inertia M33", gt=0)
    ctrl_D11: float = param(_D[0], "kg/s", "controller's linear damping D11", ge=0)
    ctrl_D22: float = param(_D[1], "kg/s", "controller's linear damping D22", ge=0)
    ctrl_D33: float = param(_D[2], "kg.m2/s", "controller's linear damping D33", ge=0)
    ship_filter: str = param("off", "", "ship-level safety filter between controller and "
                             "plant (docs/equations.md §12)", choices=("off", "hocbf"))
    ship_T_h: float = param(30.0, "s", "ship filter's time constant 1/a1 = 1/a2", gt=0)
    os_margin: float | str = param(0.0, "m", "added to every radius the VS sees: metres, or "
                                   "auto (a tracking-error bound, docs/equations.md §12b)",
                                   kind="margin", ge=0)


#: the own ship's guidance and controller defaults
TRACKING_DEFAULTS = TrackingParams()


def modified_sigma(r: float, sigma: float | None = None) -> float:
    """The modified obstacle's shift and extra radius for a circle of radius ``r``
    (docs/equations.md §3c): ``sigma`` where given (``VSParams.sigma``), else ``0.4 r``."""
    return 0.4 * r if sigma is None else sigma


def log_barrier_reach(r: float, d_lim: float | None = None) -> float:
    """The log barrier's activation distance for a circle of radius ``r``
    (docs/equations.md §3d): ``d_lim`` where given (``VSParams.d_lim``), else ``2 r``."""
    return 2.0 * r if d_lim is None else d_lim

