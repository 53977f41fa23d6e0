"""Typed parameters: a dataclass field carries its default, unit, meaning and range once, and
everything else (a constructor's checks, a file parser, a documentation table) reads them
from there.

    @dataclass(frozen=True)
    class Barrier:
        T_B: float = param(50.0, "s", "CBF time constant, gamma = 1/T_B", gt=0)

``check(Barrier, "T_B", x)`` returns ``x`` as a float or raises :class:`ParamError`
(``T_B = -1 must be positive``); :func:`why` gives the reason without raising, for parsers
that add the file, row and column; :func:`specs` lists the fields with their :class:`Spec`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from cosim.errors import UnknownNameError, UserError


class ParamError(UserError):
    """A parameter is out of its range; the message names it and the range."""


@dataclass(frozen=True)
class Spec:
    """What a parameter is: unit, meaning, how its default reads, its range or choices, and
    the column that sets it in a scenario file (``None``: the field name)."""

    unit: str
    meaning: str
    default_text: str | None = None
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[Any, ...] | None = None
    kind: str = "float"  # float | int | enum | path | margin (a float or "auto")
    column: str | None = None

    def range_text(self) -> str:
        """The range for a documentation table (``> 0``, ``(0, 1)``, ``rk4, euler``)."""
        if self.choices is not None:
            return ", ".join(_fmt(c) for c in self.choices)
        lo = f"> {_fmt(self.gt)}" if self.gt is not None else (
            f">= {_fmt(self.ge)}" if self.ge is not None else "")
        hi = f"< {_fmt(self.hi_value)}" if self.lt is not None else (
            f"<= {_fmt(self.le)}" if self.le is not None else "")
        if self.kind == "margin":
            return f"{lo or 'any'} or auto"
        if lo and hi:
            left = "(" if self.gt is not None else "["
            right = ")" if self.lt is not None else "]"
            low = self.gt if self.gt is not None else self.ge
            return f"{left}{_fmt(low)}, {_fmt(self.hi_value)}{right}"
        return lo or hi or "any"

    @property
    def hi_value(self) -> float | None:
        return self.lt if self.lt is not None else self.le


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        if x == math.pi / 2:
            return "pi/2"
        return f"{x:g}"
    return str(x)


def param(default: Any, unit: str, meaning: str, *, default_text: str | None = None,
          gt: float | None = None, ge: float | None = None, lt: float | None = None,
          le: float | None = None, choices: tuple[Any, ...] | None = None,
          kind: str | None = None, column: str | None = None) -> Any:
    """A dataclass field with its :class:`Spec` in the metadata (``default = None`` with a
    ``default_text`` for a default derived from other values)."""
    if kind is None:
        kind = "int" if isinstance(default, int) and not isinstance(default, bool) else (
            "enum" if choices is not None and isinstance(default, str) else "float")
    spec = Spec(unit, meaning, default_text, gt, ge, lt, le, choices, kind, column)
    return dataclasses.field(default=default, metadata={"spec": spec})


def specs(cls: type) -> Iterator[tuple[str, Any, Spec]]:
    """``(field name, default, spec)`` of every typed field of the dataclass ``cls``."""
    for f in dataclasses.fields(cls):
        if "spec" in f.metadata:
            yield f.name, f.default, f.metadata["spec"]


def spec_of(cls: type, name: str) -> Spec:
    """The :class:`Spec` of field ``name`` of ``cls``."""
    for n, _, sp in specs(cls):
        if n == name:
            return sp
    raise UnknownNameError(f"{cls.__name__} has no typed field {name!r}")


def why(spec: Spec, x: Any) -> str | None:
    """Why ``x`` is not a valid value for ``spec``, or ``None``."""
    if spec.kind == "margin" and x == "auto":
        return None
    if spec.kind in ("float", "int", "margin"):
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            return "is not a finite number"
        if spec.kind == "int" and x != int(x):
            return "is not an integer"
    if spec.choices is not None and x not in spec.choices:
        return "must be one of " + ", ".join(_fmt(c) for c in spec.choices)
    if spec.kind not in ("float", "int", "margin"):
        return None
    return _out_of_range(spec, x)


def _out_of_range(spec: Spec, x: float) -> str | None:
    for bound, ok, text in ((spec.gt, lambda b: x > b, "above"), (spec.ge, lambda b: x >= b,
                                                                   "at least"),
                            (spec.lt, lambda b: x < b, "below"), (spec.le, lambda b: x <= b,
                                                                  "at most")):
        if bound is not None and not ok(bound):
            if bound == 0 and text == "above":
                return "must be positive"
            if bound == 0 and text == "at least":
                return "must be non-negative"
            return f"must be {text} {bound:.6g}"
    return None


def check(cls: type, name: str, x: Any) -> Any:
    """``x`` if it is a valid value of field ``name`` of ``cls`` (as a float for numbers),
    else :class:`ParamError` naming the parameter (by its scenario column)."""
    spec = spec_of(cls, name)
    reason = why(spec, x)
    if reason is not None:
        shown = f"{x:g}" if isinstance(x, float) else repr(x) if isinstance(x, str) else x
        raise ParamError(f"{spec.column or name} = {shown} {reason}")
    return float(x) if spec.kind == "float" or (spec.kind == "margin" and x != "auto") else x


def check_all(obj: Any) -> None:
    """:func:`check` every typed field of the dataclass instance ``obj`` that is not
    ``None`` (a derived default)."""
    for name, _, _ in specs(type(obj)):
        v = getattr(obj, name)
        if v is not None:
            check(type(obj), name, v)
