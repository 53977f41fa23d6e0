"""Units of FMU variables, and of a ship FMU's variables against the logical ports
(``docs/ports.md``, "Units").

A unit is a dimension (exponents of ``kg, m, s, A, K, mol, cd, rad``, as FMI's ``BaseUnit``)
with ``SI = factor * value + offset``.  Where a variable declares its unit, it comes from:

1. the FMU's ``<UnitDefinitions>`` (FMI 2.0/3.0 ``BaseUnit``: exponents, factor, offset);
2. else an OSP sidecar ``<stem>_OspModelDescription.xml`` beside the FMU (its
   ``UnitDefinitions`` and the ``unit`` of each ``Variable`` in its ``VariableGroups``);
3. else the unit's name, parsed from the common symbols below (``kN.m``, ``deg/s``,
   ``m/s2``, ``knot``).

:func:`conversion` then checks a mapped variable against its logical port and returns the
scale and offset to SI, or refuses a mismatch naming both units.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.errors import UserError

BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class Unit:
    """``SI = factor * value + offset``, of dimension ``dims`` (exponents of :data:`BASE`)."""

    name: str
    dims: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0

    def same_kind(self, other: Unit) -> bool:
        """The same dimension; an angle (``rad``) counts as dimensionless against a unit
        that carries none (``1/s`` vs ``rad/s``, as FMI leaves ``rad`` optional)."""
        if self.dims == other.dims:
            return True
        return self.dims[:7] == other.dims[:7] and 0 in (self.dims[7], other.dims[7])


def _d(**e: int) -> tuple[int, ...]:
    return tuple(e.get(b, 0) for b in BASE)


#: symbols a unit name is built from (``.`` multiplies, ``/`` divides, a trailing integer
#: or ``^n`` is an exponent)
SYMBOLS: dict[str, tuple[float, tuple[int, ...]]] = {
    "1": (1.0, _d()), "-": (1.0, _d()),
    "kg": (1.0, _d(kg=1)), "g": (1e-3, _d(kg=1)), "t": (1e3, _d(kg=1)),
    "m": (1.0, _d(m=1)), "km": (1e3, _d(m=1)), "cm": (1e-2, _d(m=1)), "mm": (1e-3, _d(m=1)),
    "nmi": (1852.0, _d(m=1)), "NM": (1852.0, _d(m=1)),
    "s": (1.0, _d(s=1)), "min": (60.0, _d(s=1)), "h": (3600.0, _d(s=1)),
    "N": (1.0, _d(kg=1, m=1, s=-2)), "kN": (1e3, _d(kg=1, m=1, s=-2)),
    "MN": (1e6, _d(kg=1, m=1, s=-2)), "J": (1.0, _d(kg=1, m=2, s=-2)),
    "W": (1.0, _d(kg=1, m=2, s=-3)), "kW": (1e3, _d(kg=1, m=2, s=-3)),
    "rad": (1.0, _d(rad=1)), "deg": (math.pi / 180.0, _d(rad=1)),
    "knot": (1852.0 / 3600.0, _d(m=1, s=-1)), "kn": (1852.0 / 3600.0, _d(m=1, s=-1)),
    "kt": (1852.0 / 3600.0, _d(m=1, s=-1)), "rpm": (2 * math.pi / 60.0, _d(rad=1, s=-1)),
    "Hz": (1.0, _d(s=-1)),
}
_FACTOR = re.compile(r"^([A-Za-z]+|1|-)(?:\^?(-?\d+))?$")


def parse(name: str) -> Unit | None:
    """The unit a name spells (``kN.m``, ``deg/s``, ``m/s2``, ``kg.m2/s``, ``N*m``); ``None``
    for a name of symbols this module does not know."""
    text = name.strip().replace("*", ".").replace("·", ".").replace(" ", "")
    if not text:
        return None
    num, _, den = text.partition("/")
    factor, dims = 1.0, [0] * len(BASE)
    for part, sign in ((num, 1), *((d, -1) for d in den.split("/") if den)):
        for f in part.split("."):
            m = _FACTOR.match(f)
            if not m or m.group(1) not in SYMBOLS:
                return None
            k, e = SYMBOLS[m.group(1)]
            n = sign * int(m.group(2) or 1)
            factor *= k ** n
            dims = [a + n * b for a, b in zip(dims, e)]
    return Unit(name, tuple(dims), factor)


def _base_unit(name: str, el: Any) -> Unit:
    """A ``<BaseUnit>`` element (or fmpy's object of it) as a :class:`Unit`."""
    def get(k: str, default: float) -> float:
        v = el.get(k) if hasattr(el, "get") and not hasattr(el, "kg") else getattr(el, k, None)
        return default if v is None else float(v)

    return Unit(name, tuple(int(get(b, 0)) for b in BASE), get("factor", 1.0),
                get("offset", 0.0))


def declared_units(md: Any, fmu_path: str | Path | None = None) -> dict[str, Unit | str]:
    """Each variable of the model description ``md`` (fmpy's) that declares a unit: its
    :class:`Unit`, or the unit's name where no definition and no known symbols say what it
    is.  An OSP sidecar beside ``fmu_path`` fills in what the FMU does not declare."""
    defs: dict[str, Unit] = {}
    for u in getattr(md, "unitDefinitions", None) or ():
        if getattr(u, "baseUnit", None) is not None:
            defs[u.name] = _base_unit(u.name, u.baseUnit)
    names: dict[str, str] = {}
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) else None)
        if unit:
            names[v.name] = unit
    if fmu_path is not None:
        side_defs, side_names = osp_units(fmu_path)
        for k, u in side_defs.items():
            defs.setdefault(k, u)
        for k, n in side_names.items():
            names.setdefault(k, n)
    out: dict[str, Unit | str] = {}
    for var, n in names.items():
        out[var] = defs.get(n) or parse(n) or n
    return out


def osp_sidecar(fmu_path: str | Path) -> Path:
    """Where OSP keeps an FMU's sidecar: ``<stem>_OspModelDescription.xml`` beside it."""
    p = Path(fmu_path)
    return p.with_name(f"{p.stem}_OspModelDescription.xml")


def osp_units(fmu_path: str | Path) -> tuple[dict[str, Unit], dict[str, str]]:
    """The unit definitions and the variables' units of the OSP sidecar
    ``<stem>_OspModelDescription.xml`` beside an FMU (any namespace); empty without one."""
    side = osp_sidecar(fmu_path)
    if not side.is_file():
        return {}, {}
    from cosim.files import parse_xml

    root = parse_xml(side, UserError)
    defs: dict[str, Unit] = {}
    names: dict[str, str] = {}
    for el in root.iter():
        tag = el.tag.rsplit("}", 1)[-1]
        if tag == "Unit" and el.get("name"):
            base = next((c for c in el if c.tag.rsplit("}", 1)[-1] == "BaseUnit"), None)
            if base is not None:
                defs[el.get("name", "")] = _base_unit(el.get("name", ""), base)
        elif tag == "Variable":
            ref, unit = el.get("ref") or el.get("name"), el.get("unit")
            if ref and unit:
                names[ref] = unit
    return defs, names


class UnitError(UserError):
    """A mapped variable's unit does not fit its port; the message names both units."""


@dataclass(frozen=True)
class Conversion:
    """What :func:`conversion` decided for one port: ``SI = scale * fmu + offset`` and the
    unit it came from (``None``: the FMU declares none, the port map's numbers are used)."""

    scale: float
    offset: float
    unit: str | None


def conversion(where: str, port: str, var: str, declared: Unit | str | None,
               scale: float | None, offset: float | None, stated: str | None,
               port_unit: str) -> Conversion:
    """Check the FMU variable ``var`` mapped to logical ``port`` (whose SI unit is
    ``port_unit``: the caller's table, the engine knows no ship port) and give its conversion
    to SI.

    ``declared`` is the FMU's unit of ``var``; ``stated`` a ``unit = ...`` the port map
    gives; ``scale``/``offset`` the port map's numbers, ``None`` where it gives none.  A unit
    of another kind than the port's, a stated unit that is not the FMU's, or a scale that
    contradicts the declared unit raise :class:`UnitError` naming both units; a declared
    unit with no scale given converts by its own factor (``kN`` -> 1000)."""
    want = parse(port_unit)
    assert want is not None, port_unit
    st = None
    if stated is not None:
        st = parse(stated)
        if st is None:
            raise UnitError(f"{where}: unit = {stated!r} is not a unit shipcosim knows "
                               f"(symbols: {', '.join(sorted(SYMBOLS))})")
    if isinstance(declared, str):  # a name nobody defines: only the port map can say
        if st is None:
            return Conversion(1.0 if scale is None else scale, offset or 0.0, None)
        if stated != declared:
            raise UnitError(f"{where}: the port map says {stated!r} but FMU variable "
                               f"{var!r} is in {declared!r}")
        declared = st
    unit = declared if declared is not None else st
    if unit is None:
        return Conversion(1.0 if scale is None else scale, offset or 0.0, None)
    if not unit.same_kind(want):
        raise UnitError(f"{where}: FMU variable {var!r} is in {unit.name!r}, which is not "
                           f"a unit of {port} ({want.name!r})")
    if declared is not None and st is not None and (
            not st.same_kind(declared) or not math.isclose(st.factor, declared.factor,
                                                         rel_tol=1e-12)):
        raise UnitError(f"{where}: the port map says {stated!r} but FMU variable {var!r} "
                           f"is in {declared.name!r}")
    if scale is not None and not math.isclose(scale, unit.factor, rel_tol=1e-9):
        raise UnitError(f"{where}: scale = {scale:g} contradicts FMU variable {var!r}, which "
                        f"is in {unit.name!r} (to {want.name!r}: scale {unit.factor:.17g}); "
                        "leave scale out, the unit converts itself")
    return Conversion(unit.factor, unit.offset if offset is None else offset, unit.name)


def describe(units: Mapping[str, Unit | str]) -> str:
    """``var [unit]`` pairs, for messages."""
    return ", ".join(f"{k} [{u if isinstance(u, str) else u.name}]" for k, u in units.items())
