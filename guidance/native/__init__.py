"""The compiled kernels of the guidance slaves (docs/native.md).

:func:`kernels` returns the extension built from ``kernels.c`` beside this file (through
:func:`cosim.native.extension`: built on first use into the cache, keyed by its source and
the generated ``ship_rhs.h``), or ``None`` when native kernels are off (``SHIPCOSIM_NATIVE=0``,
:func:`use_native`) or cannot be built here; the slaves then run their Python methods, the
reference.
"""

from __future__ import annotations

import functools
from pathlib import Path
from types import ModuleType

from cosim.native import CFLAGS, NativeBuildError, enabled, extension, use_native

__all__ = ["CFLAGS", "SOURCE", "NativeBuildError", "enabled", "kernels", "ship_rhs_header",
           "spec", "use_native"]

SOURCE = Path(__file__).with_name("kernels.c")
NAME = "_shipcosim_kernels"


def kernels() -> ModuleType | None:
    """The kernel module when native kernels are on and can be built, else ``None``."""
    if not enabled():
        return None
    if not _built:  # looked up once per process: it is asked for in the hot loop
        _built.append(extension(*spec()))
    return _built[0]


def spec() -> tuple[str, Path, dict[str, str]]:
    """The kernels as :func:`cosim.native.extension` and :func:`cosim.native.built` take
    them: name, source and the generated header."""
    return NAME, SOURCE, {"ship_rhs.h": ship_rhs_header()}


#: the kernel module (or ``None`` when it could not be built), once looked up
_built: list[ModuleType | None] = []


@functools.cache
def ship_rhs_header() -> str:
    """``ship_rhs(P, S, T, DS)``: the plant's state derivatives in C, generated from the
    expression strings of :mod:`fmus.model` (those the plant FMU and :mod:`fmus.oracle`
    evaluate); ``P`` in the order of ``model.PARAMETERS``, ``S`` of ``model.STATES``, ``T`` of
    ``model.INPUTS``."""
    from fmus import model

    lines = ["/* Generated from fmus/model.py by guidance/native/__init__.py: do not edit. */",
             f"#define SHIP_NP {len(model.PARAMETERS)}",
             "static void ship_rhs(const double *P_, const double *S_, const double *T_, "
             "double *DS_)", "{"]
    lines += [f"    const double {st} = S_[{i}];" for i, st in enumerate(model.STATES)]
    lines += [f"    const double {v.name} = P_[{j}];" for j, v in enumerate(model.PARAMETERS)]
    lines += [f"    const double {v.name} = T_[{k}];" for k, v in enumerate(model.INPUTS)]
    lines += [f"    const double {name} = {expr};" for name, expr in model.EQUATIONS]
    names = [*model.STATES, *(v.name for v in model.PARAMETERS),
             *(v.name for v in model.INPUTS), *(n for n, _ in model.EQUATIONS)]
    lines += [f"    (void){n};" for n in names]
    lines += [f"    DS_[{i}] = {model.DERIVATIVES[st]};" for i, st in enumerate(model.STATES)]
    return "\n".join([*lines, "}", ""])
