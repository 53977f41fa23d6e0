"""SB-MPC's cost against scenarios computed by hand (docs/equations.md §13b)."""

from __future__ import annotations

import math

import pytest

from guidance.plugin import (
    CaseParams,
    PathState,
    ShipState,
    Situation,
    StaticObstacle,
    TargetState,
    VesselState,
)
from guidance.sbmpc import OFFSETS, SBMPC, SPEEDS, SBMPCParams

U = 2.0
DEFAULTS = {k: f.default for k, f in SBMPCParams.__dataclass_fields__.items()}


def _nominal(**over: float) -> SBMPC:
    return SBMPC(CaseParams(DEFAULTS | {"u_d": U, "u_least": 0.4} | over))


def _situation(targets: tuple[TargetState, ...] = (),
               static: tuple[StaticObstacle, ...] = ()) -> Situation:
    """The VS at the origin on a path due north (course 0), at u_d."""
    vs = VesselState(0.0, 0.0, 0.0, U, U, 0.0)
    own = ShipState(0.0, 0.0, 0.0, U, 0.0, 0.0, 0.0, U)
    path = PathState((0.0, 0.0), (10000.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    return Situation(0.0, U, own, vs, path, targets, static)


def _target(x: float, y: float, course: float, speed: float, enc: str,
            r: float = 100.0, shift: float = 0.0) -> TargetState:
    """A target; its ``keep_out`` circle shifted ``shift`` to the east and grown by it (as the
    modified obstacle does)."""
    vx, vy = speed * math.cos(course), speed * math.sin(course)
    return TargetState("T1", x, y, course, speed, vx, vy, r, enc, (x, y + shift, r + shift))


def _k(chi_deg: float, P: float) -> int:
    return SPEEDS.index(P) * len(OFFSETS) + OFFSETS.index(chi_deg)


def _by_hand(chi_deg: float, P: float, tgt: TargetState, u_least: float = 0.4) -> float:
    """The hazard of one behaviour against one target, written out from the equations, one
    instant at a time."""
    p = SBMPCParams()
    chi = math.radians(chi_deg)
    Uk = max(P * U, u_least)
    vx, vy = Uk * math.cos(chi), Uk * math.sin(chi)
    C = p.sbmpc_k_coll * ((vx - tgt.x_dot) ** 2 + (vy - tgt.y_dot) ** 2)
    kx, ky, kr = tgt.keep_out  # the circle the barrier keeps the VS out of
    d_safe = kr + p.sbmpc_margin
    worst, cpa = 0.0, (math.inf, 0.0, 0.0)
    n = math.ceil(p.sbmpc_horizon / p.sbmpc_step)
    for i in range(1, n + 1):
        t = i * p.sbmpc_step
        ox, oy = vx * t, vy * t
        tx, ty = kx + tgt.x_dot * t, ky + tgt.y_dot * t
        d = math.hypot(tx - ox, ty - oy)
        R = (d_safe / max(d, 1e-9)) ** p.sbmpc_q / t ** p.sbmpc_p if d <= d_safe else 0.0
        beta = math.remainder(math.atan2(ty - oy, tx - ox) - chi, 2 * math.pi)
        ahead = math.radians(p.sbmpc_phi_ahead)
        closing = (tx - ox) * (tgt.x_dot - vx) + (ty - oy) * (tgt.y_dot - vy) < 0
        mu = (d <= p.sbmpc_d_close and -ahead < beta < math.pi and closing
              and tgt.encounter in ("head_on", "crossing_give_way") and chi < 0)
        worst = max(worst, C * R + p.sbmpc_kappa * mu)
        if d < cpa[0]:
            cpa = (d, ox - tx, oy - ty)
    # tau: at the closest approach, within d_close, the own ship in front of the target's beam
    front = cpa[1] * tgt.x_dot + cpa[2] * tgt.y_dot > 0
    tau = cpa[0] <= p.sbmpc_d_close and tgt.encounter == "crossing_give_way" and front
    return worst + p.sbmpc_lambda * tau


HEAD_ON = _target(1500.0, 0.0, math.pi, U, "head_on")
CROSSING = _target(900.0, 900.0, -math.pi / 2, U, "crossing_give_way")  # from starboard
SHIFTED = _target(1500.0, 0.0, math.pi, U, "head_on", shift=80.0)


@pytest.mark.parametrize("tgt", [HEAD_ON, CROSSING, SHIFTED],
                         ids=["head_on", "crossing", "keep_out"])
@pytest.mark.parametrize(("chi", "P"), [(0.0, 1.0), (-30.0, 1.0), (45.0, 0.5), (90.0, 0.0),
                                        (-90.0, 0.5), (15.0, 1.0)])
def test_the_hazard_of_a_behaviour_is_the_hand_computed_one(tgt: TargetState, chi: float,
                                                            P: float) -> None:
    costs = _nominal().costs(_situation((tgt,)))
    assert costs.hazard[_k(chi, P)] == pytest.approx(_by_hand(chi, P, tgt), rel=1e-12, abs=1e-12)


def test_the_deviation_and_change_costs_are_the_hand_computed_ones() -> None:
    nom = _nominal()
    nom.last = (math.radians(30.0), 0.5)  # the last decision: 30 degrees to starboard, half
    c = nom.costs(_situation())
    p = SBMPCParams()
    for chi, P in ((-30.0, 0.5), (60.0, 1.0), (0.0, 0.0)):
        r = math.radians(chi)
        f = p.sbmpc_k_p * (1 - P) + (p.sbmpc_k_chi_port if chi < 0 else p.sbmpc_k_chi) * r * r
        dchi = r - math.radians(30.0)
        g = (p.sbmpc_k_dp * abs(P - 0.5)
             + (p.sbmpc_k_dchi_port if dchi < 0 else p.sbmpc_k_dchi) * dchi * dchi)
        assert c.f[_k(chi, P)] == pytest.approx(f, rel=1e-14)
        assert c.g[_k(chi, P)] == pytest.approx(g, rel=1e-14)
        assert c.hazard[_k(chi, P)] == 0.0  # nothing around


def test_with_nothing_around_it_follows_the_path_at_full_speed() -> None:
    cmd = _nominal().command(_situation())
    assert (cmd.course, cmd.speed) == (0.0, U)


def test_a_head_on_target_is_passed_to_starboard_and_a_port_turn_pays_the_colreg_penalty(
        ) -> None:
    nom = _nominal()
    s = _situation((HEAD_ON,))
    c = nom.costs(s)
    assert c.hazard[_k(0.0, 1.0)] > 1.0  # straight on is a collision course
    # turning to port breaks rule 14 within d_close: kappa is part of its hazard
    assert c.hazard[_k(-45.0, 1.0)] >= SBMPCParams().sbmpc_kappa
    cmd = nom.command(s)
    assert cmd.course > 0.0  # to starboard
    k = int(min(range(len(c.total)), key=lambda i: c.total[i]))
    assert cmd.course == pytest.approx(nom.chi[k]) and cmd.speed == pytest.approx(nom.P[k] * U)
    assert nom.last == (float(nom.chi[k]), float(nom.P[k]))


def test_a_crossing_give_way_target_is_not_passed_ahead() -> None:
    """The target from starboard crosses the path ahead; cutting its bow costs the
    transitional penalty, so the chosen behaviour turns to starboard or slows down and the
    predicted own ship stays out of the target's forward sector within d_close."""
    nom = _nominal()
    cmd = nom.command(_situation((CROSSING,)))
    chi, P = nom.last
    assert chi >= 0.0 and (chi > 0.0 or P < 1.0)
    assert _by_hand(math.degrees(chi), P, CROSSING) < SBMPCParams().sbmpc_lambda
    assert cmd.speed == pytest.approx(P * U)


def test_a_static_obstacle_on_the_path_is_avoided() -> None:
    rock = StaticObstacle(800.0, 0.0, 100.0, (800.0, 0.0, 100.0))
    nom = _nominal()
    cmd = nom.command(_situation(static=(rock,)))
    assert cmd.course != 0.0
    # the chosen straight line clears d_safe = r + margin from the rock's centre
    U_k = max(nom.last[1] * U, 0.4)
    ux, uy = math.cos(cmd.course), math.sin(cmd.course)
    along = 800.0 * ux
    assert abs(800.0 * uy) > 150.0 or along < 0 or U_k * 600.0 < along
