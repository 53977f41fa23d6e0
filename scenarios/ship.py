"""Another ship than the project's (``--ship``, or a case's ``ship_fmu``): its port map, its
actuator limits and the warning that it does not get the scenario's current
(docs/ports.md)."""

from __future__ import annotations

import math
from pathlib import Path as FsPath

from guidance.ports import DEFAULT_PORTS, PortMap
from scenarios.config import LIMITS
from scenarios.format import Scenario


def other_ship(sc: Scenario, fmu: str | FsPath | None,
               ports: str | FsPath | PortMap | None) -> tuple[str | FsPath, PortMap] | None:
    """Another ship than the project's, if the case has one (``--ship``, else the row's
    ``ship_fmu``), with its port map (``--ports``, else the row's ``ports``, else the
    default map); ``None`` for the project's own plant."""
    ship = fmu if fmu is not None else (sc.file_column("ship_fmu") if "ship_fmu" in sc.opts
                                        else None)
    if ship is None:
        return None
    pm = ports if ports is not None else (sc.file_column("ports") if "ports" in sc.opts
                                          else None)
    return ship, pm if isinstance(pm, PortMap) else PortMap.load(pm or DEFAULT_PORTS)


def ship_limits(sc: Scenario, fmu: str | FsPath | None = None,
                ports: str | FsPath | PortMap | None = None) -> dict[str, float]:
    """The actuator limits of a case's ship that are set: the project's plant's columns
    (``X_max`` ... ``N_rate_max``, 0 = none, docs/equations.md §11), or another ship's port
    map ``[limits]`` (docs/ports.md), which the ship itself enforces."""
    other = other_ship(sc, fmu, ports)
    if other is not None:
        return dict(other[1].limits or {})
    pl = sc.config.plant
    return {k: float(getattr(pl, k)) for k in LIMITS if getattr(pl, k) > 0}


def dropped_current(sc: Scenario, ship: str | FsPath | None,
                    ports: str | FsPath | PortMap | None) -> str | None:
    """The warning that another ship (``--ship`` or the row's ``ship_fmu``) does not get the
    scenario's current: its port map has no ``[environment]`` (docs/ports.md)."""
    pl = sc.config.plant
    other = other_ship(sc, ship, ports) if pl.current_speed != 0.0 else None
    if other is None:
        return None
    ship, pmap = other
    if pmap.environment:
        return None
    return (f"{sc.where}: the scenario's current ({pl.current_speed:g} m/s towards "
            f"{math.degrees(pl.current_direction):g} deg) is dropped: the port map "
            f"{pmap.source} of the ship {FsPath(ship).name} has no [environment] section "
            "(docs/ports.md)")
