"""One typed case configuration (``cosim.params``): every optional scenario column is a typed
field of one of five dataclasses, which carries its default, unit, meaning and range once.

* :class:`~guidance.params.VSParams` — the virtual vessel and its safety filter;
* :class:`~guidance.params.TrackingParams` — the own ship's LOS guidance and controller;
* :class:`PlantOptions` — the project's own plant FMU: current and initial state;
* :class:`RunOptions` — how long, and which ship FMU and port map;
* :class:`~guidance.sbmpc.SBMPCParams` — the SB-MPC nominal's tuning.

The scenario parser takes its columns, defaults and range checks from :data:`COLUMNS`; the
constructors check their arguments against the same fields; the table of optional columns in
``docs/scenarios.md`` is :func:`markdown_table` (``python -m scenarios.config`` prints it, and
a test keeps the page equal to it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from cosim.params import Spec, param, specs
from guidance.params import TrackingParams, VSParams
from guidance.ports import LIMIT_KEYS
from guidance.sbmpc import SBMPCParams


@dataclass(frozen=True)
class PlantOptions:
    """The project's own plant FMU (``fmus/model.py``): current and initial state."""

    current_speed: float = param(1.0, "m/s", "current speed U_c", ge=0)
    current_direction: float = param(math.pi / 4, "rad", "direction the current flows "
                                     "towards, from north", default_text="pi/4")
    os_x0: float | None = param(None, "m", "OS initial north position", default_text="start_x")
    os_y0: float | None = param(None, "m", "OS initial east position", default_text="start_y")
    os_psi0: float | None = param(None, "rad", "OS initial heading",
                                  default_text="along the path")
    os_u0: float | None = param(None, "m/s", "OS initial surge velocity", default_text="u_d")
    os_v0: float = param(0.0, "m/s", "OS initial sway velocity")
    os_r0: float = param(0.0, "rad/s", "OS initial yaw rate")
    integrator: str = param("rk4", "", "plant integrator", choices=("rk4", "euler"))
    h_int: float | None = param(None, "s", "plant internal step; dt / h_int at most 100,000 "
                                "sub-steps", default_text="dt", gt=0)
    X_max: float = param(0.0, "N", "largest |X| the actuators deliver (0: no limit)", ge=0)
    Y_max: float = param(0.0, "N", "largest |Y| the actuators deliver (0: no limit)", ge=0)
    N_max: float = param(0.0, "N.m", "largest |N| the actuators deliver (0: no limit)", ge=0)
    X_rate_max: float = param(0.0, "N/s", "largest rate of X (0: no limit)", ge=0)
    Y_rate_max: float = param(0.0, "N/s", "largest rate of Y (0: no limit)", ge=0)
    N_rate_max: float = param(0.0, "N.m/s", "largest rate of N (0: no limit)", ge=0)


@dataclass(frozen=True)
class RunOptions:
    """The run: how long it may last, and another ship FMU with its port map."""

    t_end: float | None = param(None, "s", "longest simulated time",
                                default_text="3 x path length / u_d + 100", gt=0)
    ship_fmu: str | None = param(None, "", "another plant FMU (path relative to the CSV)",
                                 default_text="the project's", kind="path")
    ports: str | None = param(None, "", "its port map TOML (path relative to the CSV)",
                              default_text="guidance/ports/shipplant.toml", kind="path")
    origin_lat: float | None = param(None, "deg", "WGS84 latitude of the local frame's origin "
                                     "(an imported traffic situation, docs/dnv.md)",
                                     ge=-90, le=90)
    origin_lon: float | None = param(None, "deg", "WGS84 longitude of the local frame's "
                                     "origin", ge=-180, le=180)
    own_length: float | None = param(None, "m", "the own ship's length as the situation "
                                     "gives it (figures and replay; the plant stays the "
                                     "case's)", default_text="the plant's", gt=0)
    own_beam: float | None = param(None, "m", "the own ship's beam as the situation gives it",
                                   default_text="the plant's", gt=0)


#: columns that configure the project's own plant FMU (errors with ``ship_fmu``)
OWN_PLANT = ("current_speed", "current_direction", "os_x0", "os_y0", "os_psi0", "os_u0",
             "os_v0", "os_r0", "integrator", "h_int", "X_max", "Y_max", "N_max", "X_rate_max",
             "Y_rate_max", "N_rate_max")
#: the actuator-limit columns, named as the plant FMU's parameters (and as a port map's
#: ``[limits]``, docs/ports.md)
LIMITS = LIMIT_KEYS


class Column(NamedTuple):
    """An optional scenario column: the group (a :class:`CaseConfig` attribute), its field and
    the field's spec."""

    group: str
    field: str
    default: Any
    spec: Spec


def _columns() -> dict[str, Column]:
    groups = {"vs": VSParams, "tracking": TrackingParams, "plant": PlantOptions,
              "run": RunOptions, "sbmpc": SBMPCParams}
    every = {g: [(n, d, sp) for n, d, sp in specs(cls)] for g, cls in groups.items()}

    def take(g: str, names: tuple[str, ...] | None = None) -> list[tuple[str, Column]]:
        return [((sp.column or n), Column(g, n, d, sp)) for n, d, sp in every[g]
                if names is None or n in names]

    # the order of the documentation table: run length, VS, OS guidance, plant, controller,
    # ship swap, where an imported situation is on the globe
    order = (take("run", ("t_end",)) + take("vs") + take("sbmpc")
             + take("tracking", ("os_lookahead",))
             + take("plant") + [c for c in take("tracking") if c[0] != "os_lookahead"]
             + take("run", ("ship_fmu", "ports"))
             + take("run", ("origin_lat", "origin_lon", "own_length", "own_beam")))
    return dict(order)


#: every optional column, in documentation order
COLUMNS: dict[str, Column] = _columns()


@dataclass(frozen=True)
class CaseConfig:
    """The optional part of one case, typed: the given columns over the defaults."""

    vs: VSParams = dataclasses.field(default_factory=VSParams)
    tracking: TrackingParams = dataclasses.field(default_factory=TrackingParams)
    plant: PlantOptions = dataclasses.field(default_factory=PlantOptions)
    run: RunOptions = dataclasses.field(default_factory=RunOptions)
    sbmpc: SBMPCParams = dataclasses.field(default_factory=SBMPCParams)

    @classmethod
    def from_columns(cls, values: dict[str, Any]) -> CaseConfig:
        """From ``{column: value}`` of already checked values."""
        per: dict[str, dict[str, Any]] = {"vs": {}, "tracking": {}, "plant": {}, "run": {},
                                          "sbmpc": {}}
        for col, v in values.items():
            c = COLUMNS[col]
            per[c.group][c.field] = v
        return cls(VSParams(**per["vs"]), TrackingParams(**per["tracking"]),
                   PlantOptions(**per["plant"]), RunOptions(**per["run"]),
                   SBMPCParams(**per["sbmpc"]))


def markdown_table() -> str:
    """The table of optional columns for ``docs/scenarios.md``."""
    rows = ["| column | unit | meaning | range | default |", "|---|---|---|---|---|"]
    for col, c in COLUMNS.items():
        sp = c.spec
        default = sp.default_text if sp.default_text is not None else (
            f"{c.default:g}" if isinstance(c.default, float) else str(c.default))
        rng = "a path" if sp.kind == "path" else sp.range_text()
        rows.append(f"| `{col}` | {sp.unit or '–'} | {sp.meaning} | {rng} | {default} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(markdown_table(), end="")
