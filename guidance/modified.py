"""The unicycle VS with the CBF of a modified obstacle (docs/equations.md §3c) and its
variable-speed form with the COLREG nominal (docs/equations.md §10): a circle shifted along the
path normal by ``l sigma`` and grown by ``sigma``, a logic ``l`` per obstacle and target that
switches by its jump rule (or, for head-on and give-way targets under COLREG, is fixed
at ``-1``, docs/equations.md §9c)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from cosim.errors import UserError
from cosim.params import check
from guidance import barriers
from guidance.colreg import ColregTuning, classify
from guidance.native import vessels as native_vs
from guidance.params import VS_DEFAULTS, VSParams, modified_sigma
from guidance.path import Path
from guidance.plugin import CaseParams, Nominal
from guidance.qp import CvxpyFilter, QPResult, solve_2d
from guidance.targets import Target
from guidance.vessels import (
    Obstacle,
    UnicycleVS,
)

_VS = VS_DEFAULTS


def builtin_colreg(u_d: float, u_min: float, tuning: ColregTuning,
                   a_max: float = _VS.a_max) -> Nominal:
    """The built-in ``colreg`` nominal (:class:`guidance.nominals.Colreg`) for a VS built
    from the Python API with ``nominal = "colreg"`` (``a_max``: the VS's largest speed
    rate)."""
    from guidance.nominals import Colreg  # the layer above the VS classes

    nom = Colreg(CaseParams({"u_d": u_d, "u_least": u_min, "colreg_range": tuning.range,
                             "colreg_horizon": tuning.horizon, "colreg_margin": tuning.margin,
                             "stand_on_range": tuning.stand_on_range, "a_max": a_max}))
    nom.period = tuning.update
    return nom


class ModifiedObstacleVS(UnicycleVS):
    """Unicycle + CBF with modified obstacle (docs/equations.md §3c; thesis 4.48,
    4.51–4.54, 5.30–5.32).

    ``p_m(l) = p_obs + l sigma N``, ``r_m = r_s + sigma`` (sigma default ``0.4 r_s``),
    ``B0`` of docs/equations.md §3b on ``p_m, r_m`` with ``t0 = 1/omega_sat``; jump
    ``l+ = -l`` when ``|q - p_m(l)| - |q - p_m(-l)| <= -delta_m``, ``delta_m = Delta_m/2``,
    ``Delta_m = sqrt(beta^2 + (2 sigma)^2) - beta``, ``beta = d_beta (r_m + t0 u_d)``.
    """

    def __init__(self, path: Path, obstacles: Sequence[Obstacle], start: Sequence[float],
                 nominal: str = "los", u_d: float = _VS.u_d, T_B: float = _VS.T_B,
                 omega_sat: float = _VS.omega_sat, Delta: float = _VS.Delta, lam: float = _VS.lam,
                 sigma: float | None = None, d_beta: float = _VS.d_beta,
                 initial_logic: int = _VS.initial_logic,
                 t0: float | None = None, psi0: float | None = None, name: str = "vs",
                 solver: str = "fast", targets: Sequence[Target] = (),
                 logic: Sequence[int | None] | None = None,
                 fixed: Sequence[bool] | None = None,
                 classes: Sequence[str] | None = None,
                 colreg: ColregTuning | None = None, u_min: float | None = None,
                 plugin: Nominal | None = None, own_inputs: bool = False,
                 filtered: bool = True) -> None:
        if plugin is None and nominal == "colreg":  # the built-in, through the protocol
            plugin = builtin_colreg(u_d, u_d if u_min is None else u_min,
                                    colreg or ColregTuning())
        super().__init__(name=name, path=path, obstacles=obstacles, start=start,
                         nominal=nominal, u_d=u_d, T_B=T_B, omega_sat=omega_sat, Delta=Delta,
                         lam=lam, psi0=psi0, solver=solver, targets=targets, plugin=plugin,
                         own_inputs=own_inputs)
        self.filtered = bool(filtered)
        check(VSParams, "initial_logic", initial_logic)
        check(VSParams, "d_beta", d_beta)
        self.initial_logic = int(initial_logic)
        n = len(self._c)
        per = list(logic) if logic is not None else [None] * n
        self.fixed = tuple(bool(f) for f in fixed) if fixed is not None else (False,) * n
        if len(per) != n or len(self.fixed) != n:
            raise UserError(f"logic and fixed need one entry per obstacle and target ({n})")
        for lg in per:
            if lg is not None:
                check(VSParams, "initial_logic", lg)
        #: the initial logic of each obstacle (docs/equations.md §9c: COLREG-directed targets
        #: start at l = -1 and keep it, the others start at initial_logic and switch)
        self.initial_logics = tuple(self.initial_logic if lg is None else int(lg) for lg in per)
        self.t0 = 1.0 / self.omega_sat if t0 is None else float(t0)
        self.sigmas = [modified_sigma(r, None if sigma is None else check(VSParams, "sigma",
                                                                        sigma))
                       for r in self.radii]
        self.d_beta = float(d_beta)
        self.deltas = [barriers.modified_delta(r, s_, self.t0, self.u_d, self.d_beta)
                       for r, s_ in zip(self.radii, self.sigmas)]
        heading = math.atan2(path.T[1], path.T[0])
        self.classes = tuple(classes) if classes is not None else (
            ("static",) * len(self.obstacles)
            + tuple(classify(self.start, heading, self.u_d, (t.x, t.y), t.course, t.speed)
                    for t in self.targets))
        if len(self.classes) != n:
            raise UserError(f"classes needs one entry per obstacle and target ({n})")

    def _init_logic(self) -> None:
        self.l = list(self.initial_logics)

    def _circle(self, i: int) -> tuple[float, float, float]:
        c = self._c[i]
        pm = barriers.modified_obstacle((c[0], c[1]), self.path.N, self.sigmas[i], self.l[i])
        return pm[0], pm[1], self.radii[i] + self.sigmas[i]

    def modified_circles(self) -> list[tuple[float, float, float, int]]:
        return [(*barriers.modified_obstacle((o.x, o.y), self.path.N, sg, l), o.r + sg, l)
                for o, sg in zip(self.obstacles, self.sigmas) for l in (1, -1)]

    def _jump(self, i: int, q: tuple[float, float], Z: tuple[float, float]) -> None:
        if self.fixed[i]:
            return
        # barriers.modified_switch, inlined (the inner loop): |q - p_m(l)| - |q - p_m(-l)|
        c, N = self._c[i], self.path.N
        l = self.l[i]
        sl, sm = l * self.sigmas[i], -l * self.sigmas[i]  # the same arithmetic as there
        da = math.hypot(q[0] - (c[0] + sl * N[0]), q[1] - (c[1] + sl * N[1]))
        db = math.hypot(q[0] - (c[0] + sm * N[0]), q[1] - (c[1] + sm * N[1]))
        if da - db <= -self.deltas[i]:
            self.l[i] = -self.l[i]
            self._count_jump()

    def _barrier(self, i: int, q: tuple[float, float],
                 Z: tuple[float, float]) -> tuple[float, float, float]:
        c, v = self._c[i], self._v[i]
        pm = barriers.modified_obstacle((c[0], c[1]), self.path.N, self.sigmas[i], self.l[i])
        return barriers.b0(q, Z, pm, self.radii[i] + self.sigmas[i], self.t0, self.u_d,
                           (v[0], v[1]))

    def _logic_out(self, i: int) -> tuple[float, float]:
        return 0.0, float(self.l[i])

    def _native_evaluate(self) -> Callable[[float | None, bool], None] | None:
        return native_vs.modified(self)


# =============================================================================== 10
#: the variable-speed unicycle's defaults: the least speed as a fraction of u_d, and the
#: largest speed rate [m/s2] (the thesis ship's surge follows it with about 5 % of its
#: thrust, 0.01 m/s2 x M11 = 52 kN)
U_MIN_FRACTION = 0.2
A_MAX = _VS.a_max


class SpeedUnicycleVS(ModifiedObstacleVS):
    """The variable-speed unicycle with the modified-obstacle CBF (docs/equations.md §10):
    ``q_dot = u Z``, ``Z_dot = S Z omega``, ``u_dot = a`` with ``u`` in ``[u_min, u_d]`` and
    ``|a| <= a_max``; the 2-D QP in ``(omega, a)``::

        min  (omega - V1)^2 / omega_sat^2 + (a - V2)^2 / a_max^2
        s.t. L_g,omega B0_j omega + L_g,a B0_j a <= -gamma B0_j - L_f B0_j   (every j)
             |omega| <= omega_sat,  a_lo <= a <= a_hi

    ``a_lo``/``a_hi`` also keep ``u`` within ``[u_min, u_d]`` over the next step (the last
    step's length; at t0 only the sign is bounded at the limits).  Solved exactly by
    active-set enumeration (:func:`guidance.qp.solve_2d`; the fallback when the rows are
    empty uses both inputs, so it slows down too).  ``U1 = omega``, ``U2 = a``; ``V2`` is the
    nominal speed rate: towards the COLREG nominal's speed with time constant ``T_u``
    (``u_d`` for the ``los``/``heading`` nominals).
    """

    input_units = ("rad/s", "m/s2")
    T_u = 20.0  #: s: the nominal speed rate's time constant

    def __init__(self, path: Path, obstacles: Sequence[Obstacle], start: Sequence[float],
                 nominal: str = "colreg", u_d: float = _VS.u_d, T_B: float = _VS.T_B,
                 omega_sat: float = _VS.omega_sat, Delta: float = _VS.Delta, lam: float = _VS.lam,
                 sigma: float | None = None, d_beta: float = _VS.d_beta,
                 initial_logic: int = _VS.initial_logic,
                 psi0: float | None = None, name: str = "vs",
                 targets: Sequence[Target] = (),
                 logic: Sequence[int | None] | None = None,
                 fixed: Sequence[bool] | None = None,
                 classes: Sequence[str] | None = None,
                 colreg: ColregTuning | None = None, u_min: float | None = None,
                 a_max: float = A_MAX, solver: str = "fast", plugin: Nominal | None = None,
                 own_inputs: bool = False, filtered: bool = True) -> None:
        self.u_min = U_MIN_FRACTION * u_d if u_min is None else check(VSParams, "u_min", u_min)
        if not self.u_min <= u_d:
            raise UserError(f"u_min = {self.u_min:g} m/s must not exceed u_d = {u_d:g} m/s")
        self.a_max = check(VSParams, "a_max", a_max)
        if plugin is None and nominal == "colreg":  # the built-in, at this VS's speed rate
            plugin = builtin_colreg(u_d, self.u_min, colreg or ColregTuning(), self.a_max)
        super().__init__(path, obstacles, start, nominal=nominal, u_d=u_d, T_B=T_B,
                         omega_sat=omega_sat, Delta=Delta, lam=lam, sigma=sigma,
                         d_beta=d_beta, initial_logic=initial_logic, psi0=psi0, name=name,
                         targets=targets, logic=logic, fixed=fixed, classes=classes,
                         colreg=colreg, u_min=self.u_min, plugin=plugin,
                         own_inputs=own_inputs, filtered=filtered)
        self.Q = ((1.0 / (self.omega_sat * self.omega_sat), 0.0),
                  (0.0, 1.0 / (self.a_max * self.a_max)))
        self._cvx2 = (CvxpyFilter(2, len(self._c), self.Q, (-self.omega_sat, -self.a_max),
                                  (self.omega_sat, self.a_max)) if solver == "cvxpy" else None)

    def _init_state(self) -> None:
        super()._init_state()
        self.speed = self.u_d
        self.a = 0.0
        self._u_star = self.u_d

    def _speed(self) -> float:
        return self.speed

    def _evaluate(self, h: float | None) -> None:
        qx, qy = self.q
        Zx, Zy = self.Z
        q, Z = (qx, qy), (Zx, Zy)
        for i in range(len(self._c)):
            self._jump(i, q, Z)
        self._u_star = self.u_d
        self._filter(h, self._nominal(qx, qy, Zx, Zy))

    def _filter(self, h: float | None, V1: float) -> None:
        """The rest of :meth:`_evaluate` once the jumps are taken and the nominal heading
        rate ``V1`` is known: the nominal speed rate, the rows, the QP and the outputs."""
        qx, qy = self.q
        Zx, Zy = self.Z
        q, Z = (qx, qy), (Zx, Zy)
        u = self.speed
        am = self.a_max
        V2 = min(max((self._u_star - u) / self.T_u, -am), am)
        rows = []
        Bs = []
        g = self.gamma
        N = self.path.N
        for i, (c, v) in enumerate(zip(self._c, self._v)):
            sl = self.sigmas[i] * self.l[i]
            B, LfB, Lw, La = barriers.b0_speed(q, Z, (c[0] + sl * N[0], c[1] + sl * N[1]),
                                               self.radii[i] + self.sigmas[i], self.t0, u,
                                               (v[0], v[1]))
            Bs.append(B)
            rows.append((Lw, La, -g * B - LfB))
        if h is None:
            lo_a = 0.0 if u <= self.u_min else -am
            hi_a = 0.0 if u >= self.u_d else am
        else:
            lo_a = max(-am, (self.u_min - u) / h)
            hi_a = min(am, (self.u_d - u) / h)
        ws = self.omega_sat
        V2 = min(max(V2, lo_a), hi_a)  # the nominal rate within the speed limits
        if not self.filtered:  # barrier = none: the nominal as it is (docs/plugins.md)
            res = QPResult((V1, V2), True, False)
        elif self._cvx2 is None:
            if -ws <= V1 <= ws and all(a1 * V1 + a2 * V2 <= b for a1, a2, b in rows):
                res = QPResult((V1, V2), True, False)  # the nominal is admissible
            else:
                res = solve_2d((V1, V2), self.Q, rows, (-ws, lo_a), (ws, hi_a))
        else:
            self._cvx2.lo[:] = (-ws, lo_a)
            self._cvx2.hi[:] = (ws, hi_a)
            res = self._cvx2.solve((V1, V2), [r[:2] for r in rows], [r[2] for r in rows])
        w, a = res.u
        self.omega, self.a = w, a
        self._publish_common(qx, qy, Zx, Zy, u * Zx, u * Zy, a * Zx - u * Zy * w,
                             a * Zy + u * Zx * w, w, (w, a), (V1, V2), res)
        self._publish_obstacles(Bs)

    def _flow(self, h: float) -> None:
        u = self.speed
        self._advance(h, u)
        self.speed = min(max(u + self.a * h, self.u_min), self.u_d)

    def _native_evaluate(self) -> Callable[[float | None, bool], None] | None:
        return native_vs.speed(self)
