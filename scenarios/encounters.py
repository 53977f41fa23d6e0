"""What a run with obstacles and targets reports (docs/equations.md §9d, ``docs/outputs.md``):
per-target time-series columns, the rows of ``encounters.csv`` and the case's safety and
liveness figures for ``summary.csv``.

Clearance is the distance between centres minus the target's (or obstacle's) radius:
negative is inside the circle.  Positions are in {n} (x north, y east); bearings clockwise from
north.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

import numpy as np
import pandas as pd

from scenarios.targets import STATIC_NAME

if TYPE_CHECKING:
    from guidance.targets import Target
    from scenarios.scenario import Scenario

#: columns of encounters.csv, in order
ENCOUNTER_COLUMNS = ("id", "target", "encounter", "cpa_os", "tcpa_os", "cpa_vs", "tcpa_vs",
                     "side", "crossed_ahead", "ahead_at_cpa", "colreg_ok",
                     "expected_encounter", "faster")
ESCORT_DISTANCE = 20.0  #: m: within this of a circle ...
ESCORT_SPEED = 0.1  #: ... with relative speed below this fraction of u_d: running alongside
STAND_ON_HEADING = math.radians(5.0)  #: a stand-on VS keeps its heading within this ...
STAND_ON_SPEED = 0.05  #: ... and its speed within this fraction of nominal


def add_columns(sc: Scenario, df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with ``clearance_vs_<t>``, ``clearance_os_<t>`` per target, ``qp_infeasible`` and
    ``os_clearance`` (the least over every obstacle and target) added: a new frame built in
    one go (no column inserted one at a time: with a thousand targets that fragments the
    frame and costs time quadratic in the targets), ``os_clearance`` at position 6."""
    vx, vy = df["vs_x"].to_numpy(), df["vs_y"].to_numpy()
    ox_, oy_ = df["os_x"].to_numpy(), df["os_y"].to_numpy()
    os_all, vs_all = [], []
    if sc.obstacle is not None:
        ox, oy, r = sc.obstacle
        os_all.append(np.hypot(ox_ - ox, oy_ - oy) - r)
    new: dict[str, np.ndarray] = {}
    for t in sc.targets:
        tx, ty = df[f"tgt_{t.name}_x"].to_numpy(), df[f"tgt_{t.name}_y"].to_numpy()
        new[f"clearance_vs_{t.name}"] = c_vs = np.hypot(vx - tx, vy - ty) - t.r
        new[f"clearance_os_{t.name}"] = c_os = np.hypot(ox_ - tx, oy_ - ty) - t.r
        os_all.append(c_os)
        vs_all.append(c_vs)
    cols = {str(c): df[c].to_numpy() for c in df.columns}
    names = list(cols)
    data = {k: cols[k] for k in names[:6]}
    data["os_clearance"] = np.minimum.reduce(os_all)
    data |= {k: cols[k] for k in names[6:]}
    data |= new
    if sc.config.tracking.os_margin != 0.0:
        # the VS sees radii grown by the margin; its clearance here is to the real circles
        if sc.obstacle is not None:
            ox, oy, r = sc.obstacle
            vs_all.append(np.hypot(vx - ox, vy - oy) - r)
        data["vs_clearance"] = np.minimum.reduce(vs_all)
    data["qp_infeasible"] = (cols["vs_qp_feasible"] == 0.0).astype(np.int8)
    out = pd.DataFrame(data, index=df.index)
    out.attrs = df.attrs
    return out


def case_metrics(sc: Scenario, df: pd.DataFrame,
                 encounters: list[dict[str, object]]) -> dict[str, object]:
    """The safety and liveness columns of ``summary.csv`` (docs/equations.md §9d)."""
    t = df.index.to_numpy()
    infeasible = df["qp_infeasible"].to_numpy() != 0
    first = int(np.argmax(infeasible)) if infeasible.any() else None
    vs_c = df["vs_clearance"].to_numpy()
    # certified: the unbroken run of feasible steps from the start; the row where the first
    # infeasible step is taken was still reached by a feasible one
    certified = vs_c if first is None else vs_c[: first + 1]
    d1, N = sc.case.path.d1, sc.case.path.N
    offset = (df["os_x"].to_numpy() - d1[0]) * N[0] + (df["os_y"].to_numpy() - d1[1]) * N[1]
    return {
        "targets": len(sc.targets),
        "infeasible_steps": int(infeasible.sum()),
        "t_first_infeasible": round(float(t[first]), 9) if first is not None else math.nan,
        "min_clearance_vs_certified": float(certified.min()) if len(certified) else math.nan,
        "colreg_violations": sum(1 for e in encounters if not e["colreg_ok"]),
        # the own ship ran down by a target it cannot outrun: said, not left to be guessed
        "faster_collisions": ";".join(str(e["target"]) for e in encounters
                                      if e.get("faster") and cast(float, e["cpa_os"]) < 0.0),
        "escort_s": _escort(sc, df),
        "max_offset": float(np.abs(offset).max()) if len(offset) else math.nan,
        "final_offset": float(offset[-1]) if len(offset) else math.nan,
    }


def _steered_clearance(sc: Scenario, df: pd.DataFrame, tg: Target) -> np.ndarray:
    """The VS's clearance to the circle it steers around for target ``tg``: the target's
    circle grown by the margin (``r + m``, docs/equations.md §12b), or for the modified
    obstacle its modified circle ``p + l sigma N``, ``r + m + sigma`` with the recorded logic
    ``vs_l_<name>`` and ``sigma`` that of the grown circle (docs/equations.md §3c)."""
    n = tg.name
    case = sc.case
    r = tg.r + case.margin
    if sc.barrier != "modified_obstacle" or f"vs_l_{n}" not in df:
        return df[f"clearance_vs_{n}"].to_numpy() - case.margin
    sigma = case.sigma(r)
    N = case.path.N
    sl = sigma * df[f"vs_l_{n}"].to_numpy()
    cx = df[f"tgt_{n}_x"].to_numpy() + sl * N[0]
    cy = df[f"tgt_{n}_y"].to_numpy() + sl * N[1]
    return np.hypot(df["vs_x"].to_numpy() - cx, df["vs_y"].to_numpy() - cy) - (r + sigma)


def _escort(sc: Scenario, df: pd.DataFrame) -> float:
    """Seconds the VS spent within 20 m of the circle it steers around (the target's, or
    its modified circle) with a relative speed below 0.1 u_d (running alongside a target);
    each communication step counts ``dt`` (docs/equations.md §9d)."""
    if not sc.targets or not len(df):
        return 0.0
    u_d = sc.config.vs.u_d
    alongside = np.zeros(len(df), dtype=bool)
    for tg in sc.targets:
        n = tg.name
        co, sp = df[f"tgt_{n}_course"].to_numpy(), df[f"tgt_{n}_speed"].to_numpy()
        wx = df["vs_x_dot"].to_numpy() - sp * np.cos(co)
        wy = df["vs_y_dot"].to_numpy() - sp * np.sin(co)
        near = _steered_clearance(sc, df, tg) <= ESCORT_DISTANCE
        alongside |= near & (np.hypot(wx, wy) < ESCORT_SPEED * u_d)
    return float(alongside[:-1].sum() * sc.dt)


def _cpa(df: pd.DataFrame, who: str, cx: np.ndarray, cy: np.ndarray,
         r: float) -> tuple[int, float]:
    c = np.hypot(df[f"{who}_x"].to_numpy() - cx, df[f"{who}_y"].to_numpy() - cy) - r
    k = int(np.argmin(c))
    return k, float(c[k])


def encounter_rows(sc: Scenario, df: pd.DataFrame, classes: list[str]
                   ) -> list[dict[str, object]]:
    """One row of ``encounters.csv`` per static obstacle and target (docs/equations.md
    §9d)."""
    if not len(df):
        return []
    t = df.index.to_numpy()
    rows = []
    k = 0
    if sc.obstacle is not None:
        ox, oy, r = sc.obstacle
        cx, cy = np.full(len(df), ox), np.full(len(df), oy)
        rows.append(_row(sc, df, t, STATIC_NAME, classes[0], cx, cy, r, None))
        k = 1
    for tg, cls in zip(sc.targets, classes[k:]):
        n = tg.name
        cx, cy = df[f"tgt_{n}_x"].to_numpy(), df[f"tgt_{n}_y"].to_numpy()
        top = float(np.nanmax(df[f"tgt_{n}_speed"].to_numpy()))
        rows.append(_row(sc, df, t, n, cls, cx, cy, tg.r, df[f"tgt_{n}_course"].to_numpy())
                    | {"expected_encounter": tg.expected or "",
                       "faster": bool(top > sc.config.vs.u_d)})
    return rows


def _row(sc: Scenario, df: pd.DataFrame, t: np.ndarray, name: str, cls: str, cx: np.ndarray,
         cy: np.ndarray, r: float, course: np.ndarray | None) -> dict[str, object]:
    k_os, cpa_os = _cpa(df, "os", cx, cy, r)
    k_vs, cpa_vs = _cpa(df, "vs", cx, cy, r)
    ox, oy = df["os_x"].to_numpy(), df["os_y"].to_numpy()
    # side: where the target is, seen from the own ship's heading at CPA
    brg = math.atan2(cy[k_os] - oy[k_os], cx[k_os] - ox[k_os]) - float(df["os_psi"].iloc[k_os])
    side = "starboard" if math.sin(brg) > 0.0 else "port"
    crossed_ahead = ahead_at_cpa = False
    if course is not None:
        dx, dy = np.cos(course), np.sin(course)
        ex, ey = ox - cx, oy - cy
        along = dx * ex + dy * ey  # own ship ahead (> 0) of the target's beam
        lateral = dx * ey - dy * ex  # which side of the target's course line
        flips = np.nonzero(np.sign(lateral[1:]) != np.sign(lateral[:-1]))[0] + 1
        crossed_ahead = bool(np.any(along[flips] > 0.0))
        ahead_at_cpa = bool(along[k_os] > 0.0)
    ok = cpa_os >= 0.0 and _colreg(sc, df, cls, side, crossed_ahead, ahead_at_cpa, cx, cy)
    return {"id": sc.id, "target": name, "encounter": cls, "cpa_os": cpa_os,
            "tcpa_os": round(float(t[k_os]), 9), "cpa_vs": cpa_vs,
            "tcpa_vs": round(float(t[k_vs]), 9),
            "side": side, "crossed_ahead": crossed_ahead, "ahead_at_cpa": ahead_at_cpa,
            "colreg_ok": bool(ok), "expected_encounter": "", "faster": False}


def _colreg(sc: Scenario, df: pd.DataFrame, cls: str, side: str, crossed_ahead: bool,
            ahead_at_cpa: bool, cx: np.ndarray, cy: np.ndarray) -> bool:
    """The class's COLREG verdict beside ``cpa_os >= 0`` (docs/equations.md §9d)."""
    if cls == "head_on":
        return side == "port"
    if cls == "crossing_give_way":
        return not crossed_ahead and not ahead_at_cpa
    if cls in ("crossing_stand_on", "overtaken"):
        return _stood_on(sc, df, cx, cy)
    return True  # overtaking: keep clear, either side; static: clear


def _stood_on(sc: Scenario, df: pd.DataFrame, cx: np.ndarray, cy: np.ndarray) -> bool:
    """The VS kept its nominal heading (the LOS course to the path at its position) within
    5° and its speed within 5 % of ``u_d`` until the target came within the stand-on
    range."""
    p = sc.config.vs
    vx, vy = df["vs_x"].to_numpy(), df["vs_y"].to_numpy()
    far = np.hypot(vx - cx, vy - cy) > p.stand_on_range
    upto = int(np.argmin(far)) if not far.all() else len(far)
    if upto == 0:
        return True
    path = sc.case.path
    d1, N = path.d1, path.N
    e2 = (vx[:upto] - d1[0]) * N[0] + (vy[:upto] - d1[1]) * N[1]
    nominal = sc.case.heading + np.arctan2(-e2, p.Delta)
    dpsi = np.angle(np.exp(1j * (df["vs_psi"].to_numpy()[:upto] - nominal)))
    speed = np.hypot(df["vs_x_dot"].to_numpy()[:upto], df["vs_y_dot"].to_numpy()[:upto])
    return bool(np.all(np.abs(dpsi) <= STAND_ON_HEADING)
                and np.all(np.abs(speed - p.u_d) <= STAND_ON_SPEED * p.u_d))
