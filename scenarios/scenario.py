"""A case from its row to its result (``docs/design.md``): :func:`load` reads a scenario file
(the format: :mod:`scenarios.format`; each case resolved and checked: :mod:`scenarios.case`),
:func:`build` assembles the closed loop of the thesis (docs/equations.md §6–7) and
:func:`run_scenario` runs it and computes the summary row (docs/equations.md §8).  The names
users import from here (``Scenario``, ``ScenarioError``, ``load``, ``run_scenario``, …) stay
here.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pandas as pd

from cosim.execution import Execution, SimulationError
from cosim.system import AlgebraicLoopError, System, SystemBuilder
from fmus import model
from fmus.build import cached_fmu
from fmus.model import parameter_problem
from guidance.loop import ship_loop
from guidance.margin import premise
from guidance.modified import ModifiedObstacleVS, SpeedUnicycleVS
from guidance.params import TrackingParams, VSParams
from guidance.plant import ShipPlant
from guidance.ports import PortMap
from guidance.potential import PotentialVS
from guidance.shipfilter import ShipFilter
from guidance.stops import stop_conditions
from guidance.targets import KinematicTarget, Target, fmu_target
from guidance.tracking import BacksteppingController, ControllerParams, GainError, LOSGuidance
from guidance.vessels import (
    TARGET_IN,
    Obstacle,
    ParticleVS,
    SynergisticVS,
    VirtualVessel,
)
from scenarios.case import auto_margin as auto_margin
from scenarios.case import (
    check_case,
    statics,
)
from scenarios.case import colreg_logic as colreg_logic
from scenarios.case import margin_envelope as margin_envelope
from scenarios.config import LIMITS, CaseConfig
from scenarios.encounters import add_columns, case_metrics, encounter_rows
from scenarios.format import COMBINATIONS as COMBINATIONS
from scenarios.format import ENUMS as ENUMS
from scenarios.format import OBSTACLE as OBSTACLE
from scenarios.format import REQUIRED as REQUIRED
from scenarios.format import Scenario as Scenario
from scenarios.format import ScenarioError as ScenarioError
from scenarios.format import check_consistent as check_consistent
from scenarios.format import check_id as check_id
from scenarios.format import optional_columns as optional_columns
from scenarios.format import read_cases
from scenarios.format import select as select
from scenarios.nominal import nominal_of
from scenarios.ship import dropped_current as dropped_current
from scenarios.ship import other_ship as other_ship
from scenarios.ship import ship_limits as ship_limits
from scenarios.targets import companion, load_targets


def load(path: str | FsPath, targets: str | FsPath | None = None) -> list[Scenario]:
    """Parse and check a scenario CSV and its targets file (``targets``, else
    ``<stem>.targets.csv`` beside it if there is one); raise a
    :class:`~cosim.errors.UserError` naming file, row and column on the first problem."""
    scenarios = read_cases(path)
    tfile = FsPath(targets) if targets is not None else companion(path)
    if targets is None and not tfile.is_file():
        return [check_case(sc) for sc in scenarios]
    per = load_targets(tfile, [sc.id for sc in scenarios], str(path))
    out = []
    for sc in scenarios:
        rows = per.get(sc.id, [])
        sc = replace(sc, targets=tuple(t for _, t in rows),
                     target_rows=tuple(f"{tfile}: row {line}" for line, _ in rows))
        out.append(check_case(sc))
    return out




# ================================================================================ running
@dataclass
class Result:
    """A finished case: the time series (one row per communication point), the metrics
    (docs/equations.md §8, the columns of ``summary.csv``), how it ended and when the
    logic jumped."""

    scenario: Scenario
    df: pd.DataFrame
    metrics: dict[str, object]
    stop_reason: str
    error: str | None
    jump_times: list[float]
    #: circles the VS steers around beside the obstacles: ``(x, y, r, l)`` (modified obstacle)
    circles: list[tuple[float, float, float, int]] = field(default_factory=list)
    #: the ship's length and beam [m] where the plant says them, else ``None``
    ship_dimensions: tuple[float, float] | None = None
    #: one row per (case, target) for ``encounters.csv`` (docs/equations.md §9d)
    encounters: list[dict[str, object]] = field(default_factory=list)
    #: what the plant FMUs logged (capped), for the case's ``fmu.log``
    log: list[str] = field(default_factory=list)
    #: the ship's actuator limits that are set (:data:`~guidance.ports.LIMIT_KEYS`): the
    #: project's plant's columns, another ship's ``[limits]`` (docs/ports.md)
    ship_limits: dict[str, float] = field(default_factory=dict)


SUMMARY_COLUMNS = ("id", "stop_reason", "t_end", "steps", "min_clearance_vs",
                   "min_clearance_os", "max_abs_x_e", "rms_x_e", "max_abs_y_e", "rms_y_e",
                   "max_abs_tau_X", "max_abs_tau_Y", "max_abs_tau_N", "tv_tau_X", "tv_tau_Y",
                   "tv_tau_N", "max_abs_r", "jumps", "wall_s", "steps_per_s")
#: further columns of summary.csv (docs/equations.md §8)
SUMMARY_EXTRA = ("max_abs_u_err", "stagnation_x", "stagnation_y", "error", "vs_safe",
                 "targets", "infeasible_steps", "t_first_infeasible",
                 "min_clearance_vs_certified", "colreg_violations", "escort_s", "max_offset",
                 "final_offset", "ship_filter_active_steps", "ship_filter_infeasible_steps",
                 "saturated_steps", "os_margin", "os_margin_premise", "fmu_messages",
                 "design", "time_lost", "faster_collisions")
#: every column of summary.csv, in order
SUMMARY_ALL = SUMMARY_COLUMNS + SUMMARY_EXTRA

#: time-series columns -> signals
RECORD = {
    "vs_x": "vs.x", "vs_y": "vs.y", "vs_psi": "vs.psi",
    "os_x": "plant.x", "os_y": "plant.y", "os_psi": "plant.psi",
    "os_u": "plant.u", "os_v": "plant.v", "os_r": "plant.r",
    "tau_X": "plant.X", "tau_Y": "plant.Y", "tau_N": "plant.N",
    "x_e": "los.x_e", "y_e": "los.y_e", "chi_d": "los.chi_d",
    "chi_d_dot": "los.chi_d_dot", "chi_d_ddot": "los.chi_d_ddot",
    "vs_x_dot": "vs.x_dot", "vs_y_dot": "vs.y_dot", "vs_omega": "vs.omega",
    "vs_U1": "vs.U1", "vs_U2": "vs.U2", "vs_V1": "vs.V1", "vs_V2": "vs.V2",
    "vs_B": "vs.B", "vs_l0": "vs.l0", "vs_l1": "vs.l1",
    "vs_qp_active": "vs.qp_active", "vs_qp_feasible": "vs.qp_feasible",
    "vs_jumps": "vs.jumps", "vs_clearance": "vs.clearance", "vs_s": "vs.s",
    "z1_psi": "ctrl.z1_psi", "V2": "ctrl.V2", "qp_slack": "vs.qp_slack",
}
#: per target ``<name>``: time-series column suffix -> output of its slave ``tgt_<name>``
TARGET_RECORD = {"x": "x", "y": "y", "course": "course", "speed": "speed"}


def record_of(sc: Scenario, system: System | None = None) -> dict[str, str]:
    """The recorded columns of a case: :data:`RECORD` and, per target, ``tgt_<name>_x``,
    ``_y``, ``_course``, ``_speed`` and, for the modified obstacle, ``vs_l_<name>`` (its
    logic ``l``); with the project's plant in ``system``, the applied forces
    ``tau_X_applied, tau_Y_applied, tau_N_applied`` and ``saturated``
    (docs/equations.md §11), with another ship's ``[applied]`` the first three; with a
    ship-level filter, its columns (docs/equations.md §12)."""
    rec = dict(RECORD)
    if system is not None and "ship_filter" in system.slaves:
        # tau_* are the filter's force (the plant's input); ctrl_* what the controller asked
        rec |= {"ctrl_X": "ctrl.X", "ctrl_Y": "ctrl.Y", "ctrl_N": "ctrl.N",
                "sf_active": "ship_filter.active", "sf_infeasible": "ship_filter.infeasible",
                "sf_slack": "ship_filter.slack", "sf_h_min": "ship_filter.h_min"}
    plant = system.slaves.get("plant") if system is not None else None
    if plant is not None and "X_applied" in plant.output_index:
        rec |= {"tau_X_applied": "plant.X_applied", "tau_Y_applied": "plant.Y_applied",
                "tau_N_applied": "plant.N_applied"}
        if "saturated" in plant.output_index:
            rec["saturated"] = "plant.saturated"
    first = 0 if sc.obstacle is None else 1
    for j, t in enumerate(sc.targets):
        for col, out in TARGET_RECORD.items():
            rec[f"tgt_{t.name}_{col}"] = f"{t.slave_name()}.{out}"
        if sc.barrier == "modified_obstacle":  # its logic: which way its circle is shifted
            i = first + j
            rec[f"vs_l_{t.name}"] = f"vs.l1{'' if i == 0 else f'_{i + 1}'}"
    return rec


def build(sc: Scenario, fmu: str | FsPath | None = None,
          ports: str | FsPath | PortMap | None = None,
          own_fmu: str | FsPath | None = None) -> tuple[System, VirtualVessel]:
    """The checked closed-loop system for a scenario and its VS.  ``fmu``/``ports`` (the CLI's
    ``--ship``/``--ports``) override the row's ``ship_fmu``/``ports``; ``own_fmu`` is the
    project's plant FMU to use (default: the cached build, ``fmus.build.cached_fmu``)."""
    cfg = sc.config
    if fmu is not None and cfg.tracking.os_margin == "auto":
        raise ScenarioError(f"{sc.where}: column os_margin: 'auto' needs the project's plant "
                            "(its equations bound the unmodelled force), not --ship; give "
                            "the margin in metres")
    vs = virtual_vessel(sc, cfg.vs)
    plant = _plant(sc, cfg, fmu, ports, own_fmu)
    try:
        params = ControllerParams.from_tracking(controller_tracking(sc, plant.ports))
    except GainError as e:
        raise ScenarioError(f"{sc.where}: {_gain_columns(str(e))}: {e}") from None
    try:
        system = ship_loop(vs, plant, LOSGuidance(cfg.tracking.os_lookahead),
                           BacksteppingController(params), ship_filter(sc, fmu, plant.ports))
        if sc.targets:
            system = _with_targets(sc, system, vs, fmu, ports, own_fmu, params)
    except AlgebraicLoopError:
        raise ScenarioError(
            f"{sc.where}: the ship FMU {plant.fmu.path.name} says its pose depends on the "
            "forces within the instant (an output without 'dependencies' in its "
            "modelDescription.xml depends on every input), which closes an algebraic loop "
            "through the controller; if the ship has no direct feedthrough, say so in its "
            f"port map {plant.ports.source}: [options] feedthrough = false") from None
    return system, vs


def ship_filter(sc: Scenario, fmu: str | FsPath | None = None,
                ports: str | FsPath | PortMap | None = None) -> ShipFilter | None:
    """The ship-level filter of a case (docs/equations.md §12), or ``None`` (``ship_filter =
    off``, the default).  Its design model is the project's plant with the case's current
    and actuator limits (for another ship: the project's plant's parameters and the limits of
    its port map's ``[limits]``, docs/ports.md)."""
    cfg = sc.config
    if cfg.tracking.ship_filter == "off":
        return None
    pl = cfg.plant
    own = fmu is None and "ship_fmu" not in sc.opts
    params = {"U_c": pl.current_speed, "beta_c": pl.current_direction} if own else {}
    limits = ship_limits(sc, fmu, ports)
    return ShipFilter(_statics_xyr(sc), [(t.name, t.r) for t in sc.targets],
                      cfg.tracking.ship_T_h, params, limits)


def _statics_xyr(sc: Scenario) -> list[tuple[float, float, float]]:
    return [] if sc.obstacle is None else [sc.obstacle]


def _with_targets(sc: Scenario, own: System, vs: VirtualVessel, fmu: str | FsPath | None,
                  ports: str | FsPath | PortMap | None, own_fmu: str | FsPath | None,
                  params: ControllerParams) -> System:
    """The own ship's loop as a block ``own`` with the case's targets: a kinematic target is
    one slave ``tgt_<name>``; an FMU target a block (``guidance.targets.fmu_target``) of
    another instance of the plant FMU with its own LOS and controller.  The VS reads each
    target's :data:`~guidance.targets.TARGET_OUT` through connections."""
    b = SystemBuilder()
    b.add(own, "own")
    for t, where in zip(sc.targets, sc.target_rows):
        n = t.slave_name()
        if t.model == "kinematic":
            b.add(KinematicTarget(t))
        else:
            plant = _target_plant(sc, t, where, fmu, ports, own_fmu)
            b.add(fmu_target(t, plant, LOSGuidance(sc.config.tracking.os_lookahead,
                                                   name=f"{n}_los"),
                             BacksteppingController(params, name=f"{n}_ctrl")), f"{n}_ship")
        for port in TARGET_IN:
            b.connect(f"{n}.{port}", f"{vs.name}.tgt_{t.name}_{port}")
            if "ship_filter" in own.slaves:
                b.connect(f"{n}.{port}", f"ship_filter.tgt_{t.name}_{port}")
    return b.build()


def _target_plant(sc: Scenario, t: Target, where: str, fmu: str | FsPath | None,
                  ports: str | FsPath | PortMap | None,
                  own_fmu: str | FsPath | None) -> ShipPlant:
    """An FMU target's plant: another instance of the ship FMU (the project's, or ``--ship``
    / ``ship_fmu``), started at the target's position, course and speed (the project's plant
    in the case's current; another ship through its port map's ``[initial]``)."""
    other = other_ship(sc, fmu, ports)
    if other is not None:
        ship, pmap = other
        if not pmap.initial:
            raise ScenarioError(f"{where} (id {sc.id}, target {t.name}): column model: an "
                                f"'fmu' target of the ship {FsPath(ship).name} needs the "
                                f"initial pose: add [initial] with x, y, psi (and u) to its "
                                f"port map {pmap.source} (docs/ports.md)")
        pl = sc.config.plant
        return ShipPlant(ship, pmap, f"{t.slave_name()}_plant", {}, (t.speed, 0.0, 0.0),
                         initial=(t.x, t.y, t.course, t.speed),
                         current=(pl.current_speed, pl.current_direction))
    pl = sc.config.plant
    start = {"U_c": pl.current_speed, "beta_c": pl.current_direction, "x0": t.x, "y0": t.y,
             "psi0": t.course, "u0": t.speed, "v0": 0.0, "r0": 0.0,
             "h_int": sc.dt if pl.h_int is None else pl.h_int,
             "integrator": 1 if pl.integrator == "euler" else 0}
    return ShipPlant(own_fmu or cached_fmu(), None, f"{t.slave_name()}_plant", start,
                     (t.speed, 0.0, 0.0), dimensions=(model.L_PP, model.BEAM))


def virtual_vessel(sc: Scenario, p: VSParams) -> VirtualVessel:
    """The VS of a scenario (docs/equations.md §3 and docs/equations.md §9) with its typed
    parameters; every radius it sees grows by ``os_margin`` (docs/equations.md §12b)."""
    case = sc.case
    m = case.margin
    obs = [Obstacle(o.x, o.y, o.r + m) for o in statics(sc)]
    tg = tuple(replace(t, r=t.r + m) for t in sc.targets) if m else sc.targets
    path = case.path
    if sc.vessel == "particle":
        return ParticleVS(path, obs, sc.start, u_d=p.u_d, T_B=p.T_B, k=p.k, Q11=p.Q11,
                          Q22=p.Q22, targets=tg)
    if sc.barrier == "synergistic":
        return SynergisticVS(path, obs, sc.start, sc.nominal, u_d=p.u_d, T_B=p.T_B,
                             omega_sat=p.omega_sat, k1=p.k1, Delta=p.Delta, lam=p.lam,
                             initial_logic=(int(p.initial_l0), int(p.initial_logic)),
                             targets=tg)
    if sc.barrier in ("modified_obstacle", "none"):
        common: dict[str, Any] = dict(
            u_d=p.u_d, T_B=p.T_B, omega_sat=p.omega_sat, Delta=p.Delta, lam=p.lam,
            sigma=p.sigma, d_beta=p.d_beta, initial_logic=int(p.initial_logic), targets=tg,
            logic=case.logic, fixed=case.fixed, classes=case.classes,
            plugin=nominal_of(sc), own_inputs=True, filtered=sc.barrier != "none")
        if sc.vessel == "variable_speed_unicycle":
            return SpeedUnicycleVS(path, obs, sc.start, sc.nominal, u_min=p.u_min,
                                   a_max=p.a_max, **common)
        return ModifiedObstacleVS(path, obs, sc.start, sc.nominal, u_min=p.u_d, **common)
    return PotentialVS(path, obs, sc.start, u_d=p.u_d, T_B=p.T_B, sigma=p.sigma,
                       d_lim=p.d_lim, beta_P=p.beta_P, initial_logic=int(p.initial_logic))


#: the project's plant's outputs of the force it applied (docs/equations.md §11)
APPLIED = ("X_applied", "Y_applied", "N_applied", "saturated")

#: the own plant's FMU parameters -> the scenario columns that set them
_PLANT_COLUMNS = {"U_c": "current_speed", "beta_c": "current_direction", "h_int": "h_int",
                  "x0": "os_x0", "y0": "os_y0", "psi0": "os_psi0", "u0": "os_u0",
                  "v0": "os_v0", "r0": "os_r0", "integrator": "integrator"} | {
                      k: k for k in LIMITS}


def _plant(sc: Scenario, cfg: CaseConfig, fmu: str | FsPath | None,
           ports: str | FsPath | PortMap | None, own_fmu: str | FsPath | None) -> ShipPlant:
    """The ship plant: the project's FMU set up from the plant columns, or another ship."""
    pl = cfg.plant
    init_vel = (cfg.vs.u_d if pl.os_u0 is None else pl.os_u0, pl.os_v0, pl.os_r0)
    other = other_ship(sc, fmu, ports)
    if other is not None:
        ship, pmap = other
        # a port map with [initial] starts the ship at the VS start, along the path
        d = pmap.design or {}
        dims = (d["length"], d.get("beam", d["length"] / 10.0)) if "length" in d else None
        return ShipPlant(ship, pmap, "plant", sc.fmu_start, init_vel, dimensions=dims,
                         initial=(sc.start[0], sc.start[1], sc.case.heading,
                                  init_vel[0]),
                         current=(pl.current_speed, pl.current_direction))
    start = {
        "U_c": pl.current_speed, "beta_c": pl.current_direction,
        "x0": sc.start[0] if pl.os_x0 is None else pl.os_x0,
        "y0": sc.start[1] if pl.os_y0 is None else pl.os_y0,
        "psi0": sc.case.heading if pl.os_psi0 is None else pl.os_psi0,
        "u0": init_vel[0], "v0": init_vel[1], "r0": init_vel[2],
        "h_int": sc.dt if pl.h_int is None else pl.h_int,
        "integrator": 1 if pl.integrator == "euler" else 0,
    } | {k: getattr(pl, k) for k in LIMITS} | sc.fmu_start
    bad = parameter_problem(start)
    if bad is not None:
        col = f"fmu:{bad[0]}" if bad[0] in sc.fmu_start else _PLANT_COLUMNS.get(
            bad[0], f"fmu:{bad[0]}")
        raise ScenarioError(f"{sc.where}: column {col}: the plant refuses parameter {bad[1]}")
    return ShipPlant(own_fmu or cached_fmu(), ports, "plant", start, init_vel,
                     dimensions=(model.L_PP, model.BEAM), extra=APPLIED)


_DESIGN = (("M", ("ctrl_M11", "ctrl_M22", "ctrl_M33")),
           ("D", ("ctrl_D11", "ctrl_D22", "ctrl_D33")))


def controller_tracking(sc: Scenario, pm: PortMap) -> TrackingParams:
    """The controller's parameters for the case's ship: the scenario's columns where it gives
    them, else from the ship's design model (the port map's ``[design]``): ``M`` and ``D_l``
    as they are and the integral gains scaled by ``M`` from the thesis ship's (``K_I = K_I,thesis
    M / M_thesis``: the same integral time for a 1000 kg boat as for the 5e6 kg ship); the
    time constants ``T1``, ``T2`` are relative already (docs/equations.md §5)."""
    tr = sc.config.tracking
    d = pm.design or {}
    if not d:
        return tr
    change: dict[str, Any] = {}
    for key, cols in _DESIGN:
        for col, v in zip(cols, d.get(key, ())):
            if col not in sc.opts:
                change[col] = v
    M = d.get("M")
    if M is not None:
        base = TrackingParams()
        for col, m, m0 in zip(("KI_x", "KI_y", "KI_psi"), M,
                              (base.ctrl_M11, base.ctrl_M22, base.ctrl_M33)):
            if col not in sc.opts:
                change[col] = getattr(base, col) * (m / m0)
    return replace(tr, **change)


def default_design_warning(sc: Scenario, ship: str | FsPath | None,
                           ports: str | FsPath | PortMap | None) -> str | None:
    """The warning that another ship is controlled with the thesis ship's design model (no
    ``[design]`` in its port map and no ``ctrl_M*`` columns)."""
    if any(c in sc.opts for _, cols in _DESIGN for c in cols):
        return None
    other = other_ship(sc, ship, ports)
    if other is None:
        return None
    ship, pmap = other
    if pmap.design and "M" in pmap.design:
        return None
    return (f"{sc.where}: the ship {FsPath(ship).name} is controlled with the thesis ship's "
            f"design model (M11 = {sc.config.tracking.ctrl_M11:.3g} kg): give its own in "
            f"[design] of the port map {pmap.source} or in the ctrl_M*/ctrl_D* columns "
            "(docs/ports.md)")


def prerun_warnings(sc: Scenario) -> list[str]:
    """What makes the discrete-time safety filter unable to keep its promise for ``sc``
    (``docs/outputs.md``): the VS moves ``u_d dt`` per step with its input held, so the
    continuous-time barrier condition holds only up to a second-order term; warn when one
    step is more than a tenth of the obstacle radius, or ``dt`` more than a tenth of ``T_B``."""
    cfg = sc.config.vs
    radii = [t.r for t in sc.targets] + ([] if sc.obstacle is None else [sc.obstacle[2]])
    u_d, T_B = cfg.u_d, cfg.T_B
    r = min(radii, default=math.inf)
    out = []
    if u_d * sc.dt > 0.1 * r:
        out.append(f"{sc.where}: u_d*dt = {u_d * sc.dt:.4g} m is more than a tenth of the "
                   f"obstacle radius r = {r:g} m: the discrete-time barrier may not keep the VS "
                   "outside (reduce dt)")
    if sc.dt > 0.1 * T_B:
        out.append(f"{sc.where}: dt = {sc.dt:g} s is more than a tenth of T_B = {T_B:g} s: "
                   "the discrete-time barrier may not keep the VS outside (reduce dt)")
    return out


#: the controller's gain entries -> the scenario columns that set them
_GAIN_COLUMNS = {f"{g}[{i + 1}]": c for g, cols in (
    ("M", ("ctrl_M11", "ctrl_M22", "ctrl_M33")), ("D_l", ("ctrl_D11", "ctrl_D22", "ctrl_D33")),
    ("T1", ("T1_x", "T1_y", "T1_psi")), ("T2", ("T2_u", "T2_v", "T2_r")),
    ("K_I", ("KI_x", "KI_y", "KI_psi"))) for i, c in enumerate(cols)}


def _gain_columns(message: str) -> str:
    cols = [c for k, c in _GAIN_COLUMNS.items() if re.search(rf"(?<![\w]){re.escape(k)}",
                                                            message)]
    return ("columns " if len(cols) > 1 else "column ") + ", ".join(cols) if cols else \
        "controller gains"


def t_end_of(sc: Scenario) -> float:
    """The longest simulated time: ``t_end`` or 3 x path length / u_d + 100 s."""
    cfg = sc.config
    if cfg.run.t_end is not None:
        return float(cfg.run.t_end)
    length = math.hypot(sc.end[0] - sc.start[0], sc.end[1] - sc.start[1])
    return 3.0 * length / cfg.vs.u_d + 100.0


def run_scenario(sc: Scenario, fmu: str | FsPath | None = None,
                 ports: str | FsPath | PortMap | None = None,
                 progress: Callable[[float], None] | None = None,
                 built: tuple[System, VirtualVessel] | None = None) -> Result:
    """Run one case through the co-simulation and compute its metrics (docs/equations.md §8).
    A run that stops on an error returns its partial time series with ``stop_reason = "error"``.
    ``built`` is the not yet run result of :func:`build` for the same arguments, if at hand."""
    t0 = time.perf_counter()
    system, vs = built if built is not None else build(sc, fmu, ports)
    ex = Execution(system, sc.dt, record=record_of(sc, system),
                   stop=stop_conditions(vs, sc.dt))
    error = None
    try:
        res = ex.run(t_end_of(sc), progress=progress)
    except SimulationError as e:
        res = e.result
        error = res.error
    df, reason = res.df, res.stop_reason
    df = add_columns(sc, df)
    if "tau_X_applied" in df:
        # the plant reports the force of the step it has just taken: moved up a row, row k
        # holds the force applied over [t_k, t_k+1) like the requested tau_* (none after
        # the last row)
        for c in ("tau_X_applied", "tau_Y_applied", "tau_N_applied", "saturated"):
            if c in df:
                df[c] = df[c].shift(-1)
    enc = encounter_rows(sc, df, sc.case.classes)
    wall = time.perf_counter() - t0
    m = metrics(sc, df, reason, vs.jumps, wall, res.wall_s)
    m["error"] = error or ""
    m.update(case_metrics(sc, df, enc))
    m.update(ship_metrics(sc, df))
    m["design"] = f"{sc.vessel}+{sc.barrier}+{sc.nominal}"
    # the time the case took beyond the path at u_d (a run that reached the path's end)
    m["time_lost"] = (float(df.index[-1]) - sc.case.path.length / sc.config.vs.u_d
                      if reason == "end_of_path" and len(df) else math.nan)
    plant = system.slaves.get("plant")
    dims = getattr(plant, "dimensions", None)
    run = sc.config.run
    if run.own_length is not None:  # the situation's own ship, drawn (docs/dnv.md)
        dims = (run.own_length, run.own_beam if run.own_beam is not None
                else run.own_length / 10.0)
    log, m["fmu_messages"] = _fmu_log(system)
    return Result(sc, df, m, reason, error, list(vs.jump_times), vs.modified_circles(), dims,
                  enc, log, ship_limits(sc, fmu, getattr(plant, "ports", ports)))


def _fmu_log(system: System) -> tuple[list[str], int]:
    """Every plant FMU's log messages, prefixed with its slave, with a line for those not
    kept; and how many there were."""
    out: list[str] = []
    n = 0
    for s in system.slaves.values():
        fmu: Any = getattr(s, "fmu", None)
        kept, dropped = list(getattr(fmu, "messages", ())), int(getattr(fmu, "dropped", 0))
        out += [f"{s.name}: {msg}" for msg in kept]
        if dropped:
            out.append(f"{s.name}: ... and {dropped} more messages, not kept")
        n += len(kept) + dropped
    return out, n


def metrics(sc: Scenario, df: pd.DataFrame, reason: str, jumps: int,
            wall_s: float, loop_s: float) -> dict[str, object]:
    """The summary row of one case (docs/equations.md §8; the columns for targets and
    feasibility are :func:`scenarios.encounters.case_metrics`).  Clearance = distance to the
    nearest obstacle or target minus its radius (negative is a violation); ``tv_`` is total
    variation; ``wall_s`` is the whole case (building, FMU set-up, the loop, metrics) and
    ``steps_per_s`` the co-simulation loop's rate (steps over the execution's wall time,
    set-up included); ``max_abs_u_err`` is ``max |u - u_d|`` of the OS;
    ``stagnation_x/_y`` the VS position where it stagnated."""
    steps = max(len(df) - 1, 0)

    def mx(c: str) -> float:
        return float(df[c].abs().max()) if len(df) else math.nan

    def rms(c: str) -> float:
        return float(np.sqrt(np.mean(df[c].to_numpy() ** 2))) if len(df) else math.nan

    def tv(c: str) -> float:
        return float(np.abs(np.diff(df[c].to_numpy())).sum()) if len(df) else math.nan

    last = df.iloc[-1] if len(df) else pd.Series({"vs_x": math.nan, "vs_y": math.nan})
    return {
        "id": sc.id, "stop_reason": reason,
        # the time of the last row, rounded to what the step resolves (no 1158.1000000000001)
        "t_end": round(float(df.index[-1]), 9) if len(df) else math.nan, "steps": steps,
        "min_clearance_vs": float(df["vs_clearance"].min()),
        "min_clearance_os": float(df["os_clearance"].min()),
        "max_abs_x_e": mx("x_e"), "rms_x_e": rms("x_e"),
        "max_abs_y_e": mx("y_e"), "rms_y_e": rms("y_e"),
        "max_abs_tau_X": mx("tau_X"), "max_abs_tau_Y": mx("tau_Y"), "max_abs_tau_N": mx("tau_N"),
        "tv_tau_X": tv("tau_X"), "tv_tau_Y": tv("tau_Y"), "tv_tau_N": tv("tau_N"),
        "max_abs_r": mx("os_r"), "jumps": int(jumps), "wall_s": wall_s,
        "steps_per_s": steps / loop_s if loop_s > 0 else math.nan,
        "max_abs_u_err": float((df["os_u"] - sc.config.vs.u_d).abs().max()),
        "stagnation_x": float(last["vs_x"]) if reason == "stagnation" else math.nan,
        "stagnation_y": float(last["vs_y"]) if reason == "stagnation" else math.nan,
        # the VS's own promise (docs/outputs.md): its clearance never went negative
        "vs_safe": bool(df["vs_clearance"].min() >= 0.0) if len(df) else False,
    }


def ship_metrics(sc: Scenario, df: pd.DataFrame) -> dict[str, object]:
    """The ship-level columns of ``summary.csv`` (docs/equations.md §11–12): steps on which
    the ship filter changed the force or could not meet its rows, steps on which an actuator
    limit cut the force, and the margin added to the radii the VS sees."""
    def count(c: str) -> int:
        return int((df[c].fillna(0.0) != 0.0).sum()) if c in df else 0

    auto = sc.config.tracking.os_margin == "auto"
    return {"ship_filter_active_steps": count("sf_active"),
            "ship_filter_infeasible_steps": count("sf_infeasible"),
            "saturated_steps": count("saturated"), "os_margin": sc.case.margin,
            "os_margin_premise": premise(df, auto_margin(sc)[1]) if auto else ""}


