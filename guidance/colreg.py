"""Encounter classification by COLREG rules 13–15, seen from the own ship
(docs/equations.md §9b).

Bearings are clockwise from north in {n} (x north, y east): ``bearing(a, b) =
atan2(b_y - a_y, b_x - a_x)``.  At the start of a case, for each target, ``beta`` is the
relative bearing of the target from the own ship's heading and ``alpha`` that of the own ship
from the target's heading, both in ``[0°, 360°)``; the first matching row of
:data:`CLASSES` names the encounter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from guidance import native

#: the encounter classes, in the order they are tried; ``static`` is a target at rest
CLASSES = ("overtaken", "overtaking", "head_on", "crossing_give_way", "crossing_stand_on")
ENCOUNTERS = (*CLASSES, "static")
#: the classes whose target the own ship passes on its port side (turning to starboard) or
#: astern of: the modified obstacle starts with the logic that does so (docs/equations.md §9c)
GIVE_WAY = ("head_on", "crossing_give_way")


@dataclass(frozen=True)
class Sectors:
    """The classification thresholds [deg] (NTNU colav-simulator's evaluator's defaults)."""

    stern: tuple[float, float] = (112.5, 247.5)  #: the stern sector, relative bearing
    head_on: float = 13.0  #: both relative bearings within this of dead ahead


def relative_bearing(frm: tuple[float, float], heading: float,
                     to: tuple[float, float]) -> float:
    """The bearing of ``to`` from ``frm`` relative to ``heading``, clockwise, in degrees in
    ``[0, 360)``."""
    b = math.atan2(to[1] - frm[1], to[0] - frm[0]) - heading
    deg = math.degrees(b) % 360.0
    return 0.0 if deg >= 360.0 else deg


def classify(own: tuple[float, float], own_heading: float, own_speed: float,
             tgt: tuple[float, float], tgt_course: float, tgt_speed: float,
             sectors: Sectors = Sectors()) -> str:
    """The encounter class of a target (module docstring; docs/equations.md §9b)."""
    if tgt_speed == 0.0:
        return "static"
    beta = relative_bearing(own, own_heading, tgt)
    alpha = relative_bearing(tgt, tgt_course, own)
    lo, hi = sectors.stern
    if lo <= beta <= hi and tgt_speed > own_speed:
        return "overtaken"
    if lo <= alpha <= hi:
        return "overtaking"
    ho = sectors.head_on
    if (beta <= ho or beta >= 360.0 - ho) and (alpha <= ho or alpha >= 360.0 - ho):
        return "head_on"
    if 0.0 < beta < lo:
        return "crossing_give_way"
    if beta > hi:
        return "crossing_stand_on"
    if lo <= beta <= hi:
        # astern of us and not faster: it will not come up on us; the own ship stands on,
        # as for a target overtaking it
        return "overtaken"
    # dead ahead (beta = 0) but neither head-on nor overtaking: a target crossing our bow
    # line; the starboard convention of rule 15 (give way) is the cautious choice
    return "crossing_give_way"


# ============================================================================ the nominal
#: the classes a COLREG nominal passes on the own ship's port side (turning to starboard,
#: or slowing to let a crossing ship pass ahead): head-on, crossing give-way
PASS_PORT = GIVE_WAY
#: the classes left alone (stand on) until they come within the stand-on range
STAND_ON = ("crossing_stand_on", "overtaken")


@dataclass(frozen=True)
class ColregTuning:
    """The COLREG nominal's tuning (docs/equations.md §10b); the defaults are the ones the
    Imazu suite was run with."""

    range: float = 3000.0  #: m: targets nearer than this are considered
    horizon: float = 1200.0  #: s: how far ahead straight-line relative motion is checked
    margin: float = 50.0  #: m: kept beyond every (modified) circle
    #: when no candidate keeps ``margin`` and the rules, the share of ``margin`` tried next:
    #: a candidate that keeps it and the rules is taken before one that breaks a rule
    least_margin: float = 0.5
    stand_on_range: float = 2000.0  #: m: a stand-on target is acted on only within this
    heading_step: float = 1.0  #: deg: the candidate headings, all round
    speeds: tuple[float, ...] = (1.0, 0.75, 0.5, 0.2)  #: candidate speeds, fractions of u_d
    speed_cost: float = 60.0  #: deg of heading change one full unit of speed fraction costs
    #: ... when every target near is one we overtake (or static): slowing down behind a
    #: slower ship is not how it is overtaken (rule 13), so a turn out past it is preferred
    overtake_speed_cost: float = 240.0
    port_factor: float = 1.5  #: a turn to port costs this many times a turn to starboard
    hysteresis: float = 3.0  #: deg: the last choice is kept unless another is this much better
    update: float = 1.0  #: s: how often the choice is made
    escort_distance: float = 50.0  #: m: a circle this near ...
    escort_speed: float = 0.2  #: ... with relative speed below this fraction of u_d: slow down
    escort_hold: float = 120.0  #: s: ... and stay slow this long after it was last seen


class ColregNominal:
    """Chooses the heading and speed closest to the path's LOS course whose straight-line
    relative motion keeps every relevant target clear over the horizon and passes head-on and
    give-way targets on the required side (docs/equations.md §10b).  ``u_min`` is the least
    speed the VS can take (``speeds`` below it are raised to it), ``a_max`` the largest rate
    at which it changes its speed: a candidate's speed is reached only after
    ``|U - u| / a_max`` seconds, which its scores count (``inf``: at once)."""

    def __init__(self, u_d: float, u_min: float, tuning: ColregTuning = ColregTuning(),
                 a_max: float = math.inf) -> None:
        self.t = tuning
        self.u_d = u_d
        self.a_max = float(a_max)
        k = np.arange(-180.0, 180.0, tuning.heading_step)
        sp = np.array(sorted({max(f * u_d, u_min) for f in tuning.speeds}, reverse=True))
        dpsi, U = np.meshgrid(np.radians(k), sp)  # rows: speeds, columns: headings
        self.dpsi, self.U = dpsi.ravel(), U.ravel()
        #: the candidate speeds, fastest first
        self._speeds = [float(v) for v in sp]
        self._n, self._step = k.size, math.radians(tuning.heading_step)
        turn = np.abs(np.degrees(self.dpsi)) * np.where(self.dpsi < 0.0, tuning.port_factor, 1.0)
        self.cost = turn + tuning.speed_cost * (1.0 - self.U / u_d)
        self._cos, self._sin = np.cos(self.dpsi), np.sin(self.dpsi)
        self._order = np.argsort(self.cost, kind="stable")
        #: the costs and their order when only targets we overtake are near
        self._overtake_cost = turn + tuning.overtake_speed_cost * (1.0 - self.U / u_d)
        self._overtake_order = np.argsort(self._overtake_cost, kind="stable")
        n = self.U.size
        self._chunks = ((0, min(n, 160)), (min(n, 160), min(n, 640)), (min(n, 640), n))
        for arr in (self.U, self.dpsi, self.cost, self._cos, self._sin, self._order,
                    self._overtake_cost, self._overtake_order):
            arr.flags.writeable = False  # the kernels hold their addresses (docs/native.md)
        #: the addresses the kernel reads: (order, cost), plain and overtaking; U, cos, sin
        self._ranked: dict[bool, tuple[int, int]] = {
            False: (self._order.ctypes.data, self.cost.ctypes.data),
            True: (self._overtake_order.ctypes.data, self._overtake_cost.ctypes.data)}
        self._uvw = (self.U.ctypes.data, self._cos.ctypes.data, self._sin.ctypes.data)
        self.choice: int | None = None
        self.next_t = -math.inf
        self.escort_until = -math.inf
        self.held = (0.0, u_d)

    def _scores(self, idx: NDArray[np.intp], q: tuple[float, float], psi_los: float,
                near: list[tuple[float, float, float, float, float, str, float]],
                u: float | None = None, port_of: tuple[float, float] | None = None,
                margin: float | None = None) -> NDArray[np.float64]:
        """The worst clearance score of the candidates ``idx`` over the ``near`` circles:
        the least distance of the relative motion over the horizon minus the circle's radius
        and the margin, the VS at its speed ``u`` (``None``: at each candidate's own) turned to
        the candidate's heading and reaching the candidate's speed at ``a_max`` (two straight
        legs, docs/equations.md §10b); ``-1`` at most for a head-on or give-way target that
        would pass on our starboard side while closing, and for a heading to port of the
        course ``port_of`` (when a give-way ship closes from starboard, :func:`no_port_of`).
        ``margin``: another than the tuning's.  Through the compiled kernel when the kernels
        are on (docs/native.md), element by element the same."""
        tu = self.t
        k = native.kernels()
        if k is not None and 0 < len(near) <= 64:
            idx = np.ascontiguousarray(idx, dtype=np.intp)
            out = np.empty(idx.size)
            k.colreg_scores(out.ctypes.data, idx.ctypes.data, idx.size, *self._uvw,
                            *self._situation(q, psi_los, near, u, port_of, margin))
            return out
        c, s = math.cos(psi_los), math.sin(psi_los)
        U, co, si = self.U[idx], self._cos[idx], self._sin[idx]
        dx, dy = c * co - s * si, s * co + c * si
        u0 = U if u is None else float(u)
        # the first leg: until the candidate's speed is reached, at the mean of the two
        tau = np.minimum(np.abs(u0 - U) / self.a_max, tu.horizon)[None, :]
        v1 = 0.5 * (u0 + U)
        # every near circle at once: rows are circles, columns candidates
        arr = np.array([cr[:5] for cr in near])
        ex = (q[0] - arr[:, 0])[:, None]
        ey = (q[1] - arr[:, 1])[:, None]
        tvx, tvy = arr[:, 3][:, None], arr[:, 4][:, None]
        wx, wy = v1 * dx - tvx, v1 * dy - tvy
        ew = ex * wx + ey * wy
        d1 = _least(ex, ey, wx, wy, ew, tau)
        # the second: from where the first ends, at the candidate's speed to the horizon
        fx, fy = ex + wx * tau, ey + wy * tau
        gx, gy = U * dx - tvx, U * dy - tvy
        fg = fx * gx + fy * gy
        d2 = _least(fx, fy, gx, gy, fg, tu.horizon - tau)
        d = np.minimum(d1, d2)
        m = tu.margin if margin is None else margin
        score = np.sqrt(np.maximum(d, 0.0)) - (arr[:, 2] + m)[:, None]
        port = np.array([cr[5] in PASS_PORT for cr in near])
        if port.any():  # closing: the target must pass on our port side, (S w)^T e > 0,
            # on the first leg that lasts (the second when the speed is the candidate's)
            first = tau > 0.0
            px, py, pe = np.where(first, wx, gx), np.where(first, wy, gy), np.where(first, ew, fg)
            wrong = port[:, None] & (pe < 0.0) & (ey * px - ex * py <= 0.0)
            score = np.where(wrong, np.minimum(score, -1.0), score)
        worst = score.min(axis=0)
        if port_of is not None:  # no heading to port of the course port_of
            to_port = dx * port_of[1] - dy * port_of[0] > 0.0
            worst = np.where(to_port, np.minimum(worst, -1.0), worst)
        return worst

    def _situation(self, q: tuple[float, float], psi_los: float,
                   near: list[tuple[float, float, float, float, float, str, float]],
                   u: float | None, port_of: tuple[float, float] | None,
                   margin: float | None = None) -> tuple[Any, ...]:
        """What both kernels take after the candidates: the VS's position, the LOS course,
        the circles, the horizon and margin, its speed and ``a_max``, the course whose port
        side is closed (NaN for none given)."""
        tu = self.t
        return (float(q[0]), float(q[1]), float(psi_los), _kernel_circles(near),
                float(tu.horizon), float(tu.margin if margin is None else margin),
                math.nan if u is None else float(u),
                self.a_max, *(port_of or (math.nan, math.nan)))

    def _pick(self, overtaking: bool, held: int | None, q: tuple[float, float],
              psi_los: float, near: list[tuple[float, float, float, float, float, str, float]],
              u: float | None = None, port_of: tuple[float, float] | None = None,
              margin: float | None = None) -> int:
        """The cheapest candidate (by the overtaking costs when ``overtaking``) whose worst
        score is not negative, tried in order of cost a chunk at a time with the held
        candidate (its cost less the hysteresis); if none clears everything, the cheapest of
        those that violate least (docs/equations.md §10b).  Through the compiled kernel when
        the kernels are on (docs/native.md), the same choice."""
        tu = self.t
        kern = native.kernels()
        if kern is not None and len(near) <= 64:
            order_at, cost_at = self._ranked[overtaking]
            return int(kern.colreg_pick(
                order_at, self._chunks, -1 if held is None else held, tu.hysteresis,
                cost_at, self.U.size, *self._uvw,
                *self._situation(q, psi_los, near, u, port_of, margin)))
        every_cost, order = ((self._overtake_cost, self._overtake_order) if overtaking else
                             (self.cost, self._order))
        for a, b in self._chunks:
            idx = order[a:b] if held is None else np.append(order[a:b], held)
            worst = self._scores(idx, q, psi_los, near, u, port_of, margin)
            cost = every_cost[idx]
            if held is not None:
                cost[-1] -= tu.hysteresis
            ok = worst >= 0.0
            if ok.any():
                return int(idx[int(np.argmin(np.where(ok, cost, np.inf)))])
        idx = np.arange(self.U.size)
        worst = self._scores(idx, q, psi_los, near, u, port_of, margin)
        return int(np.argmin(np.where(worst >= worst.max() - 1e-9, every_cost, np.inf)))

    def _pick_ruled(self, overtaking: bool, held: int | None, q: tuple[float, float],
                    psi_los: float,
                    near: list[tuple[float, float, float, float, float, str, float]],
                    u: float, port_of: tuple[float, float] | None) -> int:
        """:meth:`_pick`; when no candidate keeps the margin and the rules, the cheapest that
        keeps ``least_margin`` of the margin and the rules, if there is one
        (docs/equations.md §10b): a narrower pass is taken before a rule is broken."""
        k = self._pick(overtaking, held, q, psi_los, near, u, port_of)
        least = self.t.least_margin * self.t.margin
        one = np.array([k], dtype=np.intp)
        if least >= self.t.margin or self._scores(one, q, psi_los, near, u, port_of)[0] >= 0.0:
            return k
        k2 = self._pick(overtaking, held, q, psi_los, near, u, port_of, least)
        one[0] = k2
        return k2 if self._scores(one, q, psi_los, near, u, port_of, least)[0] >= 0.0 else k

    def _escorting(self, t: float, q: tuple[float, float], qd: tuple[float, float],
                   near: list[tuple[float, float, float, float, float, str, float]]) -> bool:
        """Whether the VS runs alongside a target (a circle within ``escort_distance``, the
        relative speed below ``escort_speed u_d``), or did so less than ``escort_hold`` ago
        (docs/equations.md §10b)."""
        tu = self.t
        for px, py, rm, tvx, tvy, _, _ in near:
            rel = math.hypot(qd[0] - tvx, qd[1] - tvy)
            if (math.hypot(q[0] - px, q[1] - py) - rm < tu.escort_distance
                    and rel < tu.escort_speed * self.u_d):
                self.escort_until = t + tu.escort_hold
        return t < self.escort_until

    def choose(self, t: float, q: tuple[float, float], u: float, Z: tuple[float, float],
               psi_los: float, circles: list[tuple[float, float, float, float, float, str, float]],
               velocity: tuple[float, float] | None = None,
               ships: list[tuple[float, float]] | None = None) -> tuple[float, float]:
        """The desired heading and speed at ``t``.  ``circles``: per obstacle and target the
        modified (or plain) circle's centre and radius, its velocity, its class and the
        distance between centres.  Between updates the last choice is held (as an absolute
        heading).  The candidates are tried in order of cost, a chunk at a time (the
        cheapest admissible one is in the first chunk that has one), the held one always
        with the first: the answer is the same as trying them all at once.  ``velocity`` is
        the VS's velocity in {n} (default ``u Z``); ``ships`` the position of the ship or
        obstacle of each circle (default the circles' centres: a modified circle's is shifted
        off the ship), which the side a give-way ship is on is judged from."""
        if self.choice is not None and t < self.next_t:
            return self.held
        tu = self.t
        self.next_t = t + tu.update
        seen = [i for i, cr in enumerate(circles)
                if cr[6] <= (tu.stand_on_range if cr[5] in STAND_ON else tu.range)]
        near = [circles[i] for i in seen]
        held = None
        if self.choice is not None:  # the candidate nearest the held heading and speed
            off = math.remainder(self.held[0] - psi_los, 2.0 * math.pi)
            j = int(round((off + math.pi) / self._step)) % self._n
            dev = [abs(v - self.held[1]) for v in self._speeds]
            held = dev.index(min(dev)) * self._n + j  # np.argmin: the first least
        overtaking = bool(near) and all(cr[5] in ("overtaking", "static") for cr in near)
        qd = velocity if velocity is not None else (u * Z[0], u * Z[1])
        port_of = no_port_of(q, qd, Z, near,
                             None if ships is None else [ships[i] for i in seen])
        # nothing to keep clear of: the path's LOS course at full speed
        k = (self._pick_ruled(overtaking, held, q, psi_los, near, u, port_of) if near
             else int(self._order[0]))
        self.choice = k
        speed = float(self.U[k])
        if self._escorting(t, q, qd, near):  # slow down and let it go
            speed = float(self.U.min())
        #: the choice held until the next update: absolute heading [rad] and speed [m/s]
        self.held = (psi_los + float(self.dpsi[k]), speed)
        return self.held


def no_port_of(q: tuple[float, float], qd: tuple[float, float], Z: tuple[float, float],
               near: list[tuple[float, float, float, float, float, str, float]],
               ships: list[tuple[float, float]] | None = None) -> tuple[float, float] | None:
    """The VS's course ``Z`` when a crossing give-way ship among ``near`` is on its
    starboard side forward of its beam and closing (``(p - q) . (v - qd) < 0``): no candidate
    may then head to port of it (rule 15: the give-way ship avoids crossing ahead of the
    other, which a turn to port towards a ship on the starboard side leads to;
    docs/equations.md §10b); else ``None``.  The side and the closing are the ship's
    (``ships``, its position for each circle; default the circle's centre): a modified
    circle's centre is shifted off the ship and may lie on the other side of the VS's course
    while the ship is still to starboard (DNV situation 07, docs/dnv.md).  Abeam or abaft, a
    turn to port is a turn away from the ship, and the one to starboard the rule would leave
    is the one that crosses ahead of it."""
    for k, (px, py, _, vx, vy, cls, _) in enumerate(near):
        sx, sy = (px, py) if ships is None else ships[k]
        rx, ry = sx - q[0], sy - q[1]
        starboard, ahead = ry * Z[0] - rx * Z[1] > 0.0, rx * Z[0] + ry * Z[1] > 0.0
        if (cls == "crossing_give_way" and starboard and ahead
                and rx * (vx - qd[0]) + ry * (vy - qd[1]) < 0.0):
            return (float(Z[0]), float(Z[1]))
    return None


def _least(ex: NDArray[np.float64], ey: NDArray[np.float64], wx: NDArray[np.float64],
           wy: NDArray[np.float64], ew: NDArray[np.float64], span: Any) -> NDArray[np.float64]:
    """The least squared distance ``|e + w t|^2`` over ``0 <= t <= span`` (``ew = e . w``)."""
    ww = wx * wx + wy * wy + 1e-12
    ts = np.clip(-ew / ww, 0.0, span)
    return (ex * ex + ey * ey) + ts * (2.0 * ew + ts * ww)


def _kernel_circles(near: list[tuple[float, float, float, float, float, str, float]]
                    ) -> tuple[tuple[float, ...], ...]:
    """The near circles as the COLREG kernels read them: centre, radius, velocity and 1.0
    for a class passed on the own ship's port side (:data:`PASS_PORT`), else 0.0."""
    return tuple((float(cr[0]), float(cr[1]), float(cr[2]), float(cr[3]), float(cr[4]),
                  1.0 if cr[5] in PASS_PORT else 0.0) for cr in near)
