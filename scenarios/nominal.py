"""A case's nominal (docs/plugins.md): the registered plug-in its ``nominal`` column names,
made with the case's parameters."""

from __future__ import annotations

from typing import Any

from guidance.modified import U_MIN_FRACTION
from guidance.plugin import BUILTIN, CaseParams, Nominal, lookup
from scenarios.case import statics
from scenarios.config import COLUMNS
from scenarios.format import Scenario, ScenarioError


def case_params(sc: Scenario) -> CaseParams:
    """A case's parameters as a plug-in nominal receives them (docs/plugins.md): every typed
    column under its name (its default where not given), ``id``, ``vessel``, ``barrier``,
    ``nominal``, ``dt``, ``start``, ``end``, ``r`` (the first obstacle's or target's safety
    radius, with ``os_margin``), ``targets`` (name -> safety radius) and ``u_least`` (the
    least speed the VS can take)."""
    cfg = sc.config
    vals: dict[str, Any] = {col: getattr(getattr(cfg, c.group), c.field)
                            for col, c in COLUMNS.items()}
    m = sc.case.margin
    radii = [o.r + m for o in statics(sc)] + [t.r + m for t in sc.targets]
    p = cfg.vs
    least = ((p.u_min if p.u_min is not None else U_MIN_FRACTION * p.u_d)
             if sc.vessel == "variable_speed_unicycle" else p.u_d)
    vals.update(id=sc.id, vessel=sc.vessel, barrier=sc.barrier, nominal=sc.nominal,
                dt=sc.dt, start=sc.start, end=sc.end, r=radii[0] if radii else None,
                targets={t.name: t.r + m for t in sc.targets}, u_least=least)
    return CaseParams(vals)


def nominal_of(sc: Scenario) -> Nominal | None:
    """The case's nominal as a plug-in object, or ``None`` for ``los`` and ``heading``
    (computed inline by the VS, docs/plugins.md)."""
    if sc.nominal in ("los", "heading") and lookup(sc.nominal).origin == BUILTIN:
        return None
    cls = lookup(sc.nominal).cls
    try:
        return cls(case_params(sc))
    except Exception as e:  # a plug-in's constructor: named, never a traceback
        raise ScenarioError(f"{sc.where}: column nominal: {sc.nominal!r} could not be made "
                            f"for this case: {type(e).__name__}: {e}") from None
