"""A case resolved once (``docs/design.md``): from a parsed :class:`~scenarios.format.Scenario`
everything after the parser reads the same derived facts, made here and only here: the path
and its heading, the obstacles and targets with the radii the VS sees (the margin added,
``docs/equations.md §12b``) and their modified-obstacle shifts, the COLREG logic and
classes (``docs/equations.md §9b``), and the checks that need them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

from fmus import model
from guidance import barriers
from guidance.colreg import GIVE_WAY, classify
from guidance.margin import Envelope, disturbance_bound, envelope_for, tracking_bound
from guidance.params import modified_sigma
from guidance.path import Path
from guidance.vessels import (
    Obstacle,
)
from scenarios.format import Scenario, ScenarioError
from scenarios.targets import STATIC_NAME


@dataclass(frozen=True)
class Circle:
    """A static obstacle or a target as the case sees it (docs/equations.md §9): its name
    (``static`` for the obstacle), its radius ``r`` and the encounter class, initial
    COLREG logic and whether that logic is fixed (docs/equations.md §9b–9c)."""

    name: str
    r: float
    encounter: str
    logic: int | None
    fixed: bool


@dataclass(frozen=True)
class Case:
    """One scenario resolved once: read by the builder, the metrics, ``encounters.csv`` and
    the report instead of each deriving it again (``docs/design.md``).  Made by
    :func:`resolve`, reached as ``Scenario.case``."""

    scenario: Scenario
    #: the path from start to end, with its unit tangent ``T`` and normal ``N``
    path: Path
    #: the path's heading ``atan2(T)`` [rad]: the own ship's start heading
    heading: float
    #: the static obstacle first (if any), then the targets in file order
    circles: tuple[Circle, ...]

    @functools.cached_property
    def margin(self) -> float:
        """The margin [m] added to every radius the VS sees (``os_margin``, docs/equations.md
        §12b), computed on first use (``auto`` solves the tracking-error bound)."""
        return os_margin(self.scenario)

    def sigma(self, r: float) -> float:
        """The modified obstacle's shift for a circle the VS sees with radius ``r``
        (docs/equations.md §3c): the ``sigma`` column, else ``0.4 r``."""
        return modified_sigma(r, self.scenario.config.vs.sigma)

    @property
    def logic(self) -> list[int | None]:
        return [c.logic for c in self.circles]

    @property
    def fixed(self) -> list[bool]:
        return [c.fixed for c in self.circles]

    @property
    def classes(self) -> list[str]:
        return [c.encounter for c in self.circles]


def resolve(sc: Scenario) -> Case:
    """The case of ``sc`` (:class:`Case`): its path and heading and each obstacle's and
    target's circle with its encounter class and COLREG logic.  With ``colreg`` on (the
    default when the case has targets), head-on and crossing-give-way targets start at
    ``l = -1`` (passing them on the own ship's port side) and keep it (docs/equations.md
    §9c)."""
    p = sc.config.vs
    path = Path(sc.start, sc.end, p.L_p)
    heading = math.atan2(path.T[1], path.T[0])
    on = bool(sc.targets) if p.colreg is None else bool(p.colreg)
    circles = [] if sc.obstacle is None else [
        Circle(STATIC_NAME, sc.obstacle[2], "static", None, False)]
    for t in sc.targets:
        c = classify(sc.start, heading, p.u_d, (t.x, t.y), t.course, t.speed)
        cr = on and c in GIVE_WAY
        circles.append(Circle(t.name, t.r, c, -1 if cr else None, cr))
    return Case(sc, path, heading, tuple(circles))


def check_case(sc: Scenario) -> Scenario:
    """The checks that need a case's configuration and its targets (docs/scenarios.md)."""
    if sc.vessel == "potential":
        if sc.obstacle is None:
            raise ScenarioError(f"{sc.where}: columns obstacle_x, obstacle_y, obstacle_r: the "
                                "potential VS needs a static obstacle")
        if sc.targets:
            raise ScenarioError(f"{sc.target_rows[0]} (id {sc.id}, target "
                                f"{sc.targets[0].name}): the potential VS (log barrier) takes "
                                "no moving targets; use a unicycle or the particle")
    if sc.obstacle is None and not sc.targets:
        raise ScenarioError(f"{sc.where}: columns obstacle_x, obstacle_y, obstacle_r: blank "
                            "and the case has no targets: nothing to avoid (give a static "
                            "obstacle or rows in the targets file)")
    p = sc.config.vs
    case = sc.case
    path = case.path
    t0 = 1.0 / p.omega_sat
    Z = path.T
    for (t, where), c in zip(zip(sc.targets, sc.target_rows), case.circles[len(statics(sc)):]):
        centre, r = (t.x, t.y), t.r
        if sc.barrier == "modified_obstacle":
            sigma = case.sigma(t.r)
            centre = barriers.modified_obstacle(centre, path.N, sigma,
                                                p.initial_logic if c.logic is None else c.logic)
            r = t.r + sigma
        d = math.hypot(sc.start[0] - centre[0], sc.start[1] - centre[1])
        what = "modified circle" if sc.barrier == "modified_obstacle" else "circle"
        if d <= r:
            raise ScenarioError(f"{where} (id {sc.id}, target {t.name}): columns x, y, r: the "
                                f"VS starts inside the target's {what} (distance {d:.6g} m "
                                f"<= {r:.6g} m)")
        if sc.vessel in ("unicycle", "variable_speed_unicycle") and t.t_start == 0.0:
            B, _, _ = barriers.b0(sc.start, Z, centre, r, t0, p.u_d, t.velocity)
            if B > 0.0:
                raise ScenarioError(
                    f"{where} (id {sc.id}, target {t.name}): columns x, y, course, speed: the "
                    f"VS starts closing on the target too fast to be certified (B0 = {B:.6g} "
                    "m > 0, docs/equations.md §9); start it further away")
    return sc


def statics(sc: Scenario) -> list[Obstacle]:
    """The static obstacle of ``sc`` as the list of obstacles (empty for none)."""
    return [] if sc.obstacle is None else [Obstacle(*sc.obstacle)]


def colreg_logic(sc: Scenario) -> tuple[list[int | None], list[bool], list[str]]:
    """Per obstacle and target of ``sc`` (static first): the modified obstacle's initial
    logic (``None``: ``initial_logic``), whether it is fixed, and the encounter class
    (docs/equations.md §9b–9c), as :func:`resolve` made them."""
    case = sc.case
    return case.logic, case.fixed, case.classes


def os_margin(sc: Scenario) -> float:
    """The margin [m] added to every radius the VS sees (``os_margin``, docs/equations.md
    §12b): the metres given, or for ``auto`` the tracking-error bound of
    :func:`guidance.margin.tracking_bound` over the scenario's envelope."""
    m = sc.config.tracking.os_margin
    if m == "auto":
        return auto_margin(sc)[0]
    return float(m)


def margin_envelope(sc: Scenario) -> Envelope:
    """The motion ``os_margin = auto`` assumes (docs/equations.md §12b): the yaw rate of a
    unicycle VS is its ``omega_sat`` and a quarter, of the other VSs 3 deg/s."""
    env = envelope_for(sc.config.vs.u_d)
    if "unicycle" in sc.vessel:
        env = replace(env, r_max=1.25 * sc.config.vs.omega_sat)
    return env


def auto_margin(sc: Scenario) -> tuple[float, Envelope]:
    """``os_margin = auto``: the bound and the envelope it holds in, for the project's plant
    with the scenario's current and the controller's gains; refused (one line naming the
    column) where the design model is not the plant's."""
    tr, pl = sc.config.tracking, sc.config.plant
    if "ship_fmu" in sc.opts:
        raise ScenarioError(f"{sc.where}: column os_margin: 'auto' needs the project's plant "
                            "(its equations bound the unmodelled force); give the margin in "
                            "metres for another ship")
    p = model.defaults()
    design = {"ctrl_M11": p["m"] + p["a11"], "ctrl_M22": p["m"] + p["a22"],
              "ctrl_D11": p["d11"], "ctrl_D22": p["d22"]}
    for col, v in design.items():
        if not math.isclose(getattr(tr, col), v, rel_tol=1e-12):
            raise ScenarioError(f"{sc.where}: column os_margin: 'auto' needs the design model "
                                f"of the plant ({col} = {v:g}, not {getattr(tr, col):g})")
    env = margin_envelope(sc)
    return _bound((p["m"] + p["a11"], p["m"] + p["a22"]), (tr.T1_x, tr.T1_y),
                  (tr.T2_u, tr.T2_v), (tr.KI_x, tr.KI_y),
                  disturbance_bound(p, pl.current_speed, env), env), env


@functools.lru_cache(maxsize=64)
def _bound(M: tuple[float, float], T1: tuple[float, float], T2: tuple[float, float],
           KI: tuple[float, float], w: tuple[float, float], env: Envelope) -> float:
    return tracking_bound(M, T1, T2, KI, w, env)
